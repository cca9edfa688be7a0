"""The Exudyn reference in time (``reference.exudyn_run.run_reference``): physics it must obey.

* rigid limit: every flexible component 1e4 times stiffer -> the Pinocchio rigid tree;
* conservation: free floating with internal gimbal torques only -> linear and angular momentum;
* convergence: generalised-alpha is second order, also through a bang-bang switch (the integrator
  restarts at breakpoints); ``step="auto"`` stops where it says;
* every shipped scenario runs at its CI size and follows the fast solver's gimbal angles;
* agreement with the fast solver on hub-plate, and where and why it ends (modes above the cutoff);
* closed-loop-slew's sampled loop needs its 500 Hz rate once all structural modes are present.

Measured values are quoted next to every threshold (Exudyn 1.13.6; exudynCPP and exudynCPPfast
give the same numbers).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("exudyn")

from reference import exudyn_run as er  # noqa: E402
from reference.pinocchio_run import run_rigid  # noqa: E402
from sadacs.scenario import channel_columns, load_scenario  # noqa: E402
from sadacs.simulate import SimulationFailed, Simulator, simulate  # noqa: E402

LIB = Path(__file__).resolve().parents[1] / "comparisons" / "scenarios"
SCENARIOS = sorted(p.stem for p in LIB.glob("*.toml"))


def scen(name, *overrides):
    return load_scenario(LIB / f"{name}.toml", list(overrides), variant="ci")


def with_cutoff(sc, hz):
    return sc.model_copy(update={"solver": sc.solver.model_copy(update={"cutoff_hz": hz})})


# ---------------------------------------------------------------------------------------------
# 1. rigid limit
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["hub-plate", "closed-loop-slew"])
def test_rigid_limit_matches_pinocchio(name):
    """E x 1e4: flexible frequencies x 100 (hub-plate: 18-328 Hz -> 1.8-33 kHz). No smaller step
    and no damping are needed: generalised-alpha (rho_inf = 0.9) damps the unresolved stiff modes
    and their static deflections are 1e-4 of the nominal ones. Over the CI durations (hub-plate
    3 s, closed-loop-slew 10 s, with its attitude and gimbal PD loops at 500 Hz) at
    solver.step / 4, the channels follow Pinocchio's rigid tree: measured max |diff| 2.1e-6 rad
    (hub-plate angle; 7.2e-7 rad hub rotation) and 5.3e-8 rad (closed-loop-slew drive angle,
    2.3e-8 rad/s bus rate); the sensor disp (elastic, 0 in the rigid tree) is 4.3e-7 m /
    3.2e-10 m, the 1e-4-scaled flexibility itself."""
    sc = scen(name, "materials.aluminium.E=70e13")
    ref = er.run_reference(sc, step=sc.solver.step / 4, cache_dir=False)
    rig = run_rigid(sc)
    assert ref.result.columns == rig.columns
    assert np.allclose(ref.result.t, rig.t, rtol=0, atol=1e-12)
    err = np.max(np.abs(ref.result.data - rig.data), axis=0)
    for c, e in zip(rig.columns, err):
        if ".disp." in c:
            assert e < 1e-6, (c, e)           # m: the residual (1e-4 x) flexibility
        elif ".pos." in c:
            assert e < 1e-5, (c, e)           # m
        else:
            assert e < 1e-5, (c, e)           # rad, rad/s, quaternion components


def test_rigid_limit_off_grid_breakpoints():
    """Bang-bang switches between samples (start 0.0123 s, switch 0.51085 s, end 1.0094 s): the
    sample intervals holding them are split and the integrator restarts at the switch. Against
    sadacs' rigid solver (RKMK4, which splits its steps at breakpoints too): measured 8.7e-7 rad
    at h = solver.step / 4, 2.0e-7 at / 8 (the stiffened plate's own flexibility). Pinocchio's
    run_rigid does not split (its RK4 stages straddle the switch: 1.5e-3 rad at 8 substeps), so
    it is not the yardstick here."""
    sc = scen("hub-plate", "materials.aluminium.E=70e13", "loads.0.profile.start=0.0123",
              "loads.0.profile.duration=0.9971")
    rig = simulate(sc, flexible=False)
    for f, tol in ((4, 3e-6), (1, 1e-3)):      # also n_sub = 1: partial intervals only
        ref = er.run_reference(sc, step=sc.solver.step / f, cache_dir=False)
        assert np.allclose(ref.result.t, rig.t, rtol=0, atol=1e-12)
        e = np.abs(ref.result.column("hinge.shoulder.angle2") - rig.column("hinge.shoulder.angle2")).max()
        assert e < tol, (f, e)


def _with_body_loads(E):
    """hub-plate CI plus body loads on both bodies (forces and torques at sensor points, body
    frame; bang-bang, pulse, versine, step): a tumbling 3-D motion."""
    import tomllib

    from sadacs.scenario import apply_override, parse_scenario
    raw = tomllib.loads((LIB / "hub-plate.toml").read_text())
    for o in raw.pop("variants")["ci"]["overrides"]:
        apply_override(raw, o)
    apply_override(raw, f"materials.aluminium.E={E}")
    raw["loads"] += [
        {"kind": "body_force", "body": "panel", "sensor": "tip", "vector": [0.1, 0.2, 0.4],
         "profile": {"kind": "bang_bang", "peak": 1.0, "start": 0.2, "duration": 1.0}},
        {"kind": "body_torque", "body": "hub", "sensor": "center", "vector": [0.2, 0.6, -0.4],
         "profile": {"kind": "pulse", "peak": 1.0, "start": 0.1, "duration": 0.7}},
        {"kind": "body_force", "body": "hub", "sensor": "center", "vector": [2.0, -1.0, 0.5],
         "profile": {"kind": "versine_bang_bang", "peak": 1.0, "start": 0.0, "duration": 2.0}},
        {"kind": "body_torque", "body": "panel", "sensor": "mid", "vector": [0.06, -0.04, 0.08],
         "profile": {"kind": "step", "peak": 1.0, "start": 0.3}}]
    raw["outputs"]["channels"] = ["hinge.shoulder.angle2", "sensor.panel.tip.pos", "sensor.panel.tip.rot",
                                  "sensor.hub.center.pos", "body.hub.attitude", "body.panel.attitude",
                                  "sensor.panel.tip.disp"]
    return parse_scenario(raw)


def test_rigid_limit_with_body_loads():
    """Body forces and torques (at the tip and mid sensor patches of the plate, at the hub
    centre) in the rigid limit: the reference applies them on a MarkerSuperElementRigid of the
    patch / a MarkerBodyRigid at the point, the rigid tree as a body wrench about the origin.
    Measured against Pinocchio (16 substeps): rotations 5e-6 rad, tip position 1.1e-5 m (at
    2.5 m), hub position 1.9e-6 m; Pinocchio's own error (8 vs 32 substeps) is of that order.
    Rate channels are left out here: right after a load jump the unresolved 1.8-33 kHz modes
    of the stiffened plate leave a velocity transient (2e-2 rad/s at h = 1.25e-3) that decays by
    rho_inf per step; angles and positions do not see it."""
    sc = _with_body_loads("70e13")
    ref = er.run_reference(sc, step=sc.solver.step / 4, cache_dir=False)
    rig = run_rigid(sc, substeps=16)
    err = np.max(np.abs(ref.result.data - rig.data), axis=0)
    for c, e in zip(rig.columns, err):
        tol = 1e-6 if ".disp." in c else 2e-5 if ".pos." in c else 1e-5
        assert e < tol, (c, e)


def test_a_body_force_off_its_patch_centroid_acts_at_its_point():
    """A body force at the plate's tip sensor (its node patch, the last element, has its centroid
    half an element inboard) equals, in the reference, the same force at a sensor at that centroid
    (the same patch) plus the torque d x F there: the force acts at its point. Exudyn applies a
    load on a MarkerSuperElementRigid at the patch's fit whatever the marker's localHT says, and
    the tip force's moment was lost to the deformation (tip deflection 13 % off on an outside
    user's two-panel scene; the rigid limit above does not see it). The fast solver, which applies
    the wrench at the point, is the same in both forms to rounding."""
    import tomllib

    from reference.exudyn_model import fe_components
    from sadacs.scenario import apply_override, parse_scenario

    F = np.array([0.0, 0.0, 20.0])

    def scene(centroid=None):
        raw = tomllib.loads((LIB / "hub-plate.toml").read_text())
        for o in raw.pop("variants")["ci"]["overrides"]:
            apply_override(raw, o)
        pulse = {"kind": "pulse", "peak": 1.0, "start": 0.05, "duration": 0.1}
        force = {"kind": "body_force", "body": "panel", "vector": F.tolist(), "profile": pulse}
        raw["loads"] = [{**force, "sensor": "tip"}]
        if centroid is not None:
            lever = np.asarray(raw["components"]["plate"]["sensors"]["tip"]["point"], float) - centroid
            raw["components"]["plate"]["sensors"]["fit"] = {"point": centroid.tolist()}
            raw["loads"] = [{**force, "sensor": "fit"},
                            {"kind": "body_torque", "body": "panel", "sensor": "fit",
                             "vector": np.cross(lever, F).tolist(), "profile": pulse}]
        raw["outputs"]["channels"] = ["sensor.panel.tip.disp", "sensor.hub.center.rot"]
        return parse_scenario(raw)

    a = scene()
    fc = fe_components(a)["plate"]
    tip = next(x.nodes for x in fc.sensors if x.name == "tip")
    c = fc.nodes[tip].mean(axis=0)
    b = scene(c)
    fit = next(x.nodes for x in fe_components(b)["plate"].sensors if x.name == "fit")
    assert sorted(tip) == sorted(fit) and abs(c[0] - 2.0) > 0.05        # the same patch, off the point
    ra, rb = (er.run_reference(x, step=1e-3, cache_dir=False).result for x in (a, b))
    col = ra.columns.index("sensor.panel.tip.disp.z")
    scale = np.abs(rb.data[:, col]).max()
    assert scale > 1e-4
    assert np.abs(ra.data - rb.data).max() <= 1e-9 * scale        # measured 0
    fa, fb = simulate(a, cache_dir=False), simulate(b, cache_dir=False)
    assert np.abs(fa.data - fb.data).max() <= 1e-9 * scale


# ---------------------------------------------------------------------------------------------
# 2. momentum
# ---------------------------------------------------------------------------------------------

def _drift(sc, step):
    """Max over the run of |L(t) - L(0)| / |L(0)| and |H(t) - H(0)| / |H(0)|, both from
    :func:`reference.exudyn_run.momentum` (FFRF bodies: FE mass matrix times the nodal velocities
    of the reduced kinematics, i.e. the momentum of the kinetic energy Exudyn integrates; rigid
    and ring bodies: m v_c, r_c x m v_c + R J_c R^T w), about the N origin."""
    sim = Simulator(sc, flexible=False)
    Ls, Hs = [], []

    def cb(k, t, run, probe):
        L, H = er.momentum(run)
        Ls.append(L)
        Hs.append(H)

    er.run_fixed(sim, step, callback=cb)
    Ls, Hs = np.array(Ls), np.array(Hs)
    assert len(Ls) == int(round(sc.solver.duration / sc.solver.step)) + 1
    return (np.abs(Ls - Ls[0]).max() / np.linalg.norm(Ls[0]),
            np.abs(Hs - Hs[0]).max() / np.linalg.norm(Hs[0]))


SPIN_HUB = ["bodies.hub.velocity=[0.05,-0.02,0.03]", "bodies.hub.angular_velocity=[0.02,-0.03,0.05]"]


def test_momentum_conserved_internal_torques():
    """Free floating, initial translation and tumble (so L, H != 0), only internal gimbal
    torques. hub-plate with the smooth versine torque at the CI step 1e-3: measured drift
    3.1e-8 (L), 2.7e-8 (H). paper-chain4 (two-interface flexible bodies, 2-axis gimbal with a
    ring body, locked 3-axis hinges, proper-Euler 313 hinge), 3 s at its CI step: 1.6e-7,
    7.9e-8."""
    dL, dH = _drift(scen("hub-plate", *SPIN_HUB, 'loads.0.profile.kind="versine_bang_bang"'), 1e-3)
    assert dL < 1e-6 and dH < 1e-6, (dL, dH)
    sc = scen("paper-chain4", "solver.duration=3.0", "bodies.body1.velocity=[0.05,-0.02,0.03]",
              "bodies.body1.angular_velocity=[0.02,-0.03,0.05]")
    dL, dH = _drift(sc, sc.reference.step)
    assert dL < 1e-6 and dH < 1e-6, (dL, dH)


def test_momentum_drift_with_bang_bang_is_a_second_order_discretisation_error():
    """The shipped bang-bang torque (jumps of 20-40 N m) sets the 57-328 Hz modes ringing, which
    steps of 1e-3 s do not resolve (omega h up to 2): the drift is then the integrator's
    discretisation error, not a leak in the model. Measured 5.5e-4 / 9.7e-5 / 2.6e-5 (L) and
    3.0e-4 / 5.5e-5 / 1.8e-5 (H) at h = 1e-3 / 5e-4 / 2.5e-4: it falls like h^2 (factor 5.6
    then 3.7 per halving)."""
    sc = scen("hub-plate", *SPIN_HUB)
    d1 = _drift(sc, 1e-3)
    d2 = _drift(sc, 5e-4)
    assert d1[0] / d2[0] > 3.0 and d1[1] / d2[1] > 3.0, (d1, d2)
    assert max(d2) < 3e-4, d2


# ---------------------------------------------------------------------------------------------
# 3. convergence in the step
# ---------------------------------------------------------------------------------------------

def test_second_order_convergence_through_bang_bang():
    """hub-plate CI (bang-bang torque, switches at 0.5 s and 1.0 s) with 5 % modal damping, error
    = max over columns of max |x_h - x_fine| / channel scale against h_fine = solver.step / 128.
    Measured at h = solver.step / 4, 8, 16: 1.70e-2, 3.99e-3, 1.01e-3; log-log slopes 2.09,
    1.97 (generalised-alpha is second order; the restarts at the switches keep it so).

    Why damping: undamped, the 241-328 Hz system modes ring for the whole run and their phase
    error (omega^3 h^2 t / 24) stays above 1 rad down to h ~ 2e-5 over 3 s, so pointwise errors
    are pre-asymptotic at every affordable step (measured: 0.54, 0.64, 0.71 at h = 1.25e-3 ...
    3.1e-4 with 2 modes per component; with 8, a floor near 1e-4 from h = 3e-4)."""
    sc = scen("hub-plate", "solver.modal_damping=0.05")
    sim = Simulator(sc, flexible=False)
    mc: dict = {}
    ss = sc.solver.step
    fine = er.run_fixed(sim, ss / 128, modes_cache=mc)
    hs, errs = [], []
    for f in (4, 8, 16):
        r = er.run_fixed(sim, ss / f, modes_cache=mc)
        assert r.step == pytest.approx(ss / f)
        hs.append(r.step)
        errs.append(er.output_change(r.result, fine.result))
    slopes = np.diff(np.log(errs)) / np.diff(np.log(hs))
    assert np.all((slopes > 1.7) & (slopes < 2.4)), (errs, slopes)
    fit = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert 1.7 < fit < 2.4, fit


def test_auto_step_stops_where_it_says(tmp_path):
    """``step="auto"``: solver.step / 4, halved until two successive runs differ by less than
    reference.tolerance (here 5e-3 on the damped hub-plate, 1 s). Measured changes: 1.35e-2 at
    solver.step / 8 (above), 2.97e-3 at solver.step / 16 (below): stops at solver.step / 16.
    The result is cached: a second call returns the same table with the original wall time."""
    sc = scen("hub-plate", "solver.modal_damping=0.05", "solver.duration=1.0", 'reference.step="auto"',
              "reference.tolerance=5e-3")
    r = er.run_reference(sc, cache_dir=tmp_path)
    log = r.counters["auto"]
    assert r.counters["auto_converged"]
    assert log[0]["step"] == pytest.approx(sc.solver.step / 4) and log[0]["change"] is None
    assert [e["step"] for e in log] == pytest.approx([sc.solver.step / 4 / 2 ** k for k in range(len(log))])
    assert log[-1]["change"] < sc.reference.tolerance
    assert all(e["change"] >= sc.reference.tolerance for e in log[1:-1])
    assert len(log) >= 3                       # the previous step was above the tolerance
    assert r.step == pytest.approx(log[-1]["step"])
    assert r.counters["auto_total_wall_s"] >= r.wall_s
    again = er.run_reference(sc, cache_dir=tmp_path)
    assert again.counters["cached"] and not r.counters["cached"]
    assert again.wall_s == pytest.approx(r.wall_s)
    assert again.step == r.step
    assert np.array_equal(again.result.data, r.result.data) and again.result.columns == r.result.columns
    # the fixed-step runs of the refinement are cached too: asking for one is free
    fixed = er.run_reference(sc, step=log[-1]["step"], cache_dir=tmp_path)
    assert fixed.counters["cached"] and np.array_equal(fixed.result.data, r.result.data)
    assert list((tmp_path / "reference").glob("*.npz"))


# ---------------------------------------------------------------------------------------------
# 4. the scenario library
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", SCENARIOS)
def test_every_scenario_runs_at_ci_size(name):
    """Each shipped scenario at its ``ci`` variant and reference.step: the fast solver's table
    (same sample times and columns), finite, and gimbal angles within 1 % of their channel's
    size of the fast solver's (measured worst angle: hub-plate 0.23 %, paper-chain4 0.025 %,
    paper-tree-slew 0.16 % (hinge_c.angle2, 0.1 rad), closed-loop-slew 7e-5 %, spin-up-beam
    0.006 %)."""
    sc = scen(name)
    ref = er.run_reference(sc, cache_dir=False)
    sim = Simulator(sc, flexible=False)
    assert ref.result.columns == sim.columns == [c for ch in sc.outputs.channels for c in channel_columns(ch)]
    n = int(round(sc.solver.duration / sc.solver.step))
    assert np.allclose(ref.result.t, sc.solver.step * np.arange(n + 1), rtol=0, atol=1e-12)
    assert np.all(np.isfinite(ref.result.data))
    assert ref.step <= sc.reference.step * (1 + 1e-12)
    assert ref.counters["steps"] >= n and ref.wall_s > 0 and not ref.counters["cached"]
    fast = simulate(sc, progress=False)
    for j, c in enumerate(ref.result.columns):
        if c.startswith("hinge.") and ".angle" in c:
            scale = max(np.abs(ref.result.data[:, j]).max(), 1e-3)
            err = np.abs(ref.result.data[:, j] - fast.data[:, j]).max()
            assert err < 1e-2 * scale, (c, err, scale)


def test_closed_loop_slew_needs_its_500_hz_control_rate():
    """closed-loop-slew closes its PD loops on the total motion at solver.step = 0.002 s. At
    0.01 s (Nyquist 50 Hz, below the coupled modes at 59.8, 71, 82, 83 Hz...) the sampled loop
    is unstable once every structural mode is in it: in the reference the bus rate, 1e-4 rad/s
    in sadacs (20 Hz cutoff, higher modes quasi-static), runs away to ~1 rad/s by 2.5 s (at
    h = 1e-3 and 2.5e-3; Newton gives up near 3 s at 2.5e-3), and sadacs itself runs away when all
    its system modes are retained: its monitor stops it at 1.77 s, the array tip deflected 0.38 m
    (above a tenth of the 3.1 m array), naming the Nyquist frequency (it used to go on to non-finite
    values at 1.99 s). At the shipped 500 Hz the reference follows
    the fast solver over 4 s: drive angle within 1e-3 of its excursion (measured 9e-6), bus
    rate within 1 % of its peak (measured 0.09 % of 1.05e-4 rad/s)."""
    sc = scen("closed-loop-slew", "solver.duration=2.5", "solver.step=0.01")
    sim = Simulator(sc, flexible=False)
    rates = []

    def cb(k, t, run, probe):
        rates.append(np.abs(probe.body(0)[2]).max())

    try:
        er.run_fixed(sim, 1e-3, callback=cb)
    except RuntimeError:       # Newton may give up once the motion has run away: same finding
        pass
    fast = simulate(sc, progress=False)
    w_fast = np.abs(fast.data[:, [fast.columns.index(f"body.bus.rate.{x}") for x in "xyz"]]).max()
    assert max(rates) > 1000 * w_fast, (max(rates), w_fast)
    with pytest.raises(SimulationFailed, match="Nyquist") as e:
        simulate(with_cutoff(sc, 1e4), progress=False)
    assert e.value.where == "sensor.array.tip.disp" and 1.0 < e.value.time < 2.0

    sc5 = scen("closed-loop-slew", "solver.duration=4.0")
    assert sc5.solver.step == 0.002
    ref = er.run_reference(sc5, cache_dir=False)
    fast = simulate(sc5, progress=False)
    a_ref, a_fast = ref.result.column("hinge.drive.angle1"), fast.column("hinge.drive.angle1")
    assert np.abs(a_ref - a_fast).max() < 1e-3 * np.abs(a_fast).max()
    w_ref, w_f = ref.result.column("body.bus.rate.y"), fast.column("body.bus.rate.y")
    assert np.abs(w_ref - w_f).max() < 0.01 * np.abs(w_f).max()


# ---------------------------------------------------------------------------------------------
# 5. agreement with the fast solver on hub-plate
# ---------------------------------------------------------------------------------------------

def test_agreement_with_fast_solver_hub_plate():
    """hub-plate CI (bang-bang 20 N m; undamped: the file ships 0.5 % damping), reference at its CI step (1e-3 s):
    the gimbal angle is within 1 % of its excursion of sadacs' (measured 0.23 %: 8.7e-4 rad of
    0.376 rad). The tip sensor disp is not within a few %: pointwise 27-34 % of its peak, and it
    does not shrink with the reference step, because the bang-bang switches set the system modes
    above the 30 Hz cutoff (57-328 Hz) ringing undamped in the reference while sadacs keeps them
    quasi-static (the residual). The next two checks locate the difference there:

    * same loads, first 0.1 s, reference at solver.step / 512 (phase error of the 328 Hz mode
      < 0.01 rad): sadacs with *all* system modes retained follows the reference tip disp within
      3 % of its peak (measured 1.4 %); the default cutoff is off by > 10 % (measured 18 %);
    * a smooth torque (versine bang-bang, same peak) barely excites those modes: tip disp within
      1 % of its peak at the CI step (measured 0.12 %), angle within 0.01 % of its excursion
      (measured 0.003 %)."""
    sc = scen("hub-plate", "solver.modal_damping=0.0")
    ref = er.run_reference(sc, cache_dir=False)
    fast = simulate(sc, progress=False)
    a_ref, a_fast = ref.result.column("hinge.shoulder.angle2"), fast.column("hinge.shoulder.angle2")
    assert np.abs(a_ref - a_fast).max() < 0.01 * np.abs(a_ref).max()
    d_ref, d_fast = ref.result.column("sensor.panel.tip.disp.z"), fast.column("sensor.panel.tip.disp.z")
    assert np.abs(d_ref - d_fast).max() > 0.1 * np.abs(d_ref).max()      # the ringing modes

    short = scen("hub-plate", "solver.modal_damping=0.0", "solver.duration=0.1")
    fine = er.run_reference(short, step=short.solver.step / 512, cache_dir=False)
    d = fine.result.column("sensor.panel.tip.disp.z")
    all_modes = simulate(with_cutoff(short, 1e6), progress=False).column("sensor.panel.tip.disp.z")
    default = simulate(short, progress=False).column("sensor.panel.tip.disp.z")
    assert np.abs(all_modes - d).max() < 0.03 * np.abs(d).max()
    assert np.abs(default - d).max() > 0.1 * np.abs(d).max()

    smooth = scen("hub-plate", "solver.modal_damping=0.0", 'loads.0.profile.kind="versine_bang_bang"')
    ref = er.run_reference(smooth, cache_dir=False)
    fast = simulate(smooth, progress=False)
    for c, tol in (("sensor.panel.tip.disp.z", 0.01), ("hinge.shoulder.angle2", 1e-4)):
        y = ref.result.column(c)
        assert np.abs(y - fast.column(c)).max() < tol * np.abs(y).max(), c


def test_damping_like_the_reference_gives_its_residual_vibration():
    """hub-plate CI, a 1.25 N m bang-bang (linear regime), 2 % damping: the tip's residual
    vibration (rms over t >= 1.5 s, the load ends at 1 s) with ``damping_model = "components"``
    (the reference's model: each body's modes clamped at its reference interface get the ratio) is
    within 10 % of the reference's (measured 2.5 %); with ``"system"`` (every system mode 2 %) it
    is 11 times the reference's: the 18 Hz pinned-free system mode has 2.75 times the ratio in the
    reference's model (hub-plate's flexible-part error at small amplitude 0.056 -> 0.019)."""
    sets = ["loads.drive.profile.peak=1.25", "solver.modal_damping=0.02"]
    ref = er.run_reference(scen("hub-plate", *sets), cache_dir=False)
    late = ref.result.t >= 1.5
    rms = lambda r: float(np.sqrt(np.mean(r.column("sensor.panel.tip.disp.z")[late] ** 2)))
    r_ref = rms(ref.result)
    like = simulate(scen("hub-plate", *sets, 'solver.damping_model="components"'), progress=False)
    other = simulate(scen("hub-plate", *sets, 'solver.damping_model="system"'), progress=False)
    assert abs(rms(like) / r_ref - 1) < 0.1
    assert rms(other) / r_ref > 5


# ---------------------------------------------------------------------------------------------
# API
# ---------------------------------------------------------------------------------------------

def test_api(tmp_path):
    from reference.exudyn_run import run_reference

    sc = scen("hub-plate", "solver.duration=0.05")
    r = run_reference(sc, step=1e-3, progress=True, cache_dir=tmp_path)
    assert r.step == pytest.approx(1e-3) and r.wall_s > 0
    for k in ("steps", "newton_iterations", "wall_s", "build_s", "integrate_s"):
        assert k in r.counters
    assert r.counters["steps"] == 50 and r.counters["newton_iterations"] >= 50
    df = r.result.to_frame()
    assert list(df.columns) == ["t", *r.result.columns] and len(df) == 11
    # a step that does not divide the sample period is reduced to one that does
    r2 = run_reference(sc, step=2e-3, cache_dir=False)
    assert r2.step == pytest.approx(sc.solver.step / 3)
