"""The SADACS time loop: linear limit, rigid limit, mode updates, convergence, conservation."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from sadacs import rigid as rb
from sadacs.flexible import map_state
from sadacs.loads import profile_value
from sadacs.scenario import load_scenario, parse_scenario
from sadacs.simulate import Simulator, simulate

from .test_scenario import HUB_PLATE, raw


# hub-plate ships 0.5 % modal damping; the identities below are stated for the undamped model
UNDAMPED = "solver.modal_damping=0.0"


def small(peak=1e-3, kind="bang_bang", duration=1.0, extra=()):
    return load_scenario(HUB_PLATE, [UNDAMPED, f"loads.0.profile.peak={peak}", f'loads.0.profile.kind="{kind}"',
                                     f"loads.0.profile.duration={duration}", *extra])


def direct_linear(sc):
    """The full merged component-mode model M x'' + K x = B u(t) (all component modes, rigid
    modes included, no system-mode truncation) integrated exactly as one coupled first-order
    system: the input is piecewise constant (bang-bang), so each sample step is one matrix
    exponential of the augmented coupled system, independent of the modal decomposition."""
    sim = Simulator(sc, cache_dir=False)
    merged = sim.fb.merged
    B = sim._input_map(merged)
    C = sim._output_map(merged)
    M, K = merged.M, merged.K            # K includes the gimbal springs
    Minv = np.linalg.inv(M)
    nx = merged.nx
    Cd = np.zeros((nx, nx))              # gimbal dampers on the flexible-angle coordinates
    Cd[merged.theta_index, merged.theta_index] = sim.c_axis
    h = sc.solver.step
    n = int(round(sc.solver.duration / h))
    t_out = h * np.arange(n + 1)
    X = np.zeros((n + 1, 2 * nx))
    cache = {}
    for k in range(n):
        u = sim.u_open(np.array([t_out[k] + 0.5 * h]))[0]   # constant over the step
        key = tuple(np.round(u, 15))
        if key not in cache:
            A = np.zeros((2 * nx + 1, 2 * nx + 1))
            A[:nx, nx:2 * nx] = np.eye(nx)
            A[nx:2 * nx, :nx] = -Minv @ K
            A[nx:2 * nx, nx:2 * nx] = -Minv @ Cd
            A[nx:2 * nx, -1] = Minv @ (B @ u)
            cache[key] = sla.expm(A * h)
        E = cache[key]
        X[k + 1] = E[:-1, :-1] @ X[k] + E[:-1, -1]
    out = {"hinge.shoulder.angle2": X[:, merged.theta_index[0]]}
    r0 = sim.disp_rows[("panel", "tip")]
    out["sensor.panel.tip.disp.z"] = X[:, :nx] @ C[r0 + 2]
    return t_out, out


def test_linear_limit_equals_direct_integration_of_merged_model():
    sc = small(extra=["solver.cutoff_hz=1e6", "solver.duration=2.0"])   # all system modes retained
    res = simulate(sc, cache_dir=False)
    t, ref = direct_linear(sc)
    for name, y in ref.items():
        err = np.max(np.abs(res.column(name) - y)) / np.max(np.abs(y))
        assert err < 1e-5, (name, err)


@pytest.mark.parametrize("k,c,tol", [(100.0, 0.0, 5e-4), (0.0, 0.2, 2e-3), (100.0, 0.2, 2e-3)])
def test_linear_limit_with_gimbal_spring_and_damper(k, c, tol):
    """Springs/dampers split between RB and FB as the linear model does (simulate.py
    docstring): the total response follows the exact coupled model. Measured: a 100 N m/rad
    spring 1.3e-4 at step 5 ms, 2.5e-5 at 1 ms (the held cross term is first order in h); a
    damper's flexible part enters the modal damping by its diagonal only, an error that grows
    with c and not with h: 9e-4 at c = 0.2 N m s/rad, 8e-3 at c = 2."""
    sc = small(extra=["solver.cutoff_hz=1e6", "solver.duration=3.0", f"hinges.shoulder.stiffness=[0,{k},0]",
                      f"hinges.shoulder.damping=[0,{c},0]"])
    res = simulate(sc, cache_dir=False)
    t, ref = direct_linear(sc)
    for name, y in ref.items():
        err = np.max(np.abs(res.column(name) - y)) / np.max(np.abs(y))
        assert err < tol, (name, err)


def test_truncation_with_residual_converges_as_cutoff_rises():
    """Sensor deflection error against the all-modes run: falls as the cutoff rises, and the
    residual correction (eq 23) always helps."""
    full = simulate(load_scenario(HUB_PLATE, [UNDAMPED, "loads.0.profile.peak=1e-3", "solver.duration=2.0",
                                              "solver.cutoff_hz=1e6"]), cache_dir=False)
    ch = "sensor.panel.tip.disp.z"
    errs = []
    for cut in (20.0, 70.0, 150.0):
        for resid in (True, False):
            sc = load_scenario(HUB_PLATE, [UNDAMPED, "loads.0.profile.peak=1e-3", "solver.duration=2.0",
                                           f"solver.cutoff_hz={cut}", f"solver.residual={str(resid).lower()}"])
            r = simulate(sc, cache_dir=False)
            errs.append((cut, resid, np.max(np.abs(r.column(ch) - full.column(ch))) / np.max(np.abs(full.column(ch)))))
    e = {(c, r): v for c, r, v in errs}
    assert e[(20.0, True)] > e[(70.0, True)] > e[(150.0, True)]
    for cut in (20.0, 70.0, 150.0):
        assert e[(cut, True)] < e[(cut, False)]


def rigid_only_scene():
    d = raw()
    d["components"]["plate"] = {"shape": "rigid", "mass": 21.6, "com": [1.0, 0, 0],
                                "inertia": [[0.07, 0, 0], [0, 7.2, 0], [0, 0, 7.27]],
                                "interfaces": {"root": {"point": [0.0, 0, 0]}},
                                "sensors": {"tip": {"point": [2.0, 0, 0]}, "mid": {"point": [1.0, 0, 0]}}}
    d["loads"][0]["profile"] = {"kind": "versine_bang_bang", "peak": 20.0, "start": 0.0, "duration": 1.0}
    d["solver"]["duration"] = 2.0
    return parse_scenario(d)


def test_rigid_only_scene_reproduces_rigid_solver_and_skips_the_flexible_machinery():
    sc = rigid_only_scene()
    sim = Simulator(sc, cache_dir=False)
    res = sim.run()
    assert res.counters["eigensolutions"] == 0 and res.counters["merges"] == 0
    assert sim.fb is None
    h = sc.solver.step
    n = int(round(sc.solver.duration / h))
    prof = sc.loads[0].profile
    nv = sim.packed.nv

    def tau_fn(t):
        tau = np.zeros(nv)
        tau[6] = profile_value(prof, t)
        return tau
    t, Q, V = rb.integrate(sim.tree, sim.q0, sim.v0, h, n, tau_fn)
    np.testing.assert_allclose(res.column("hinge.shoulder.angle2"), Q[:, 7], rtol=0, atol=1e-13)
    np.testing.assert_allclose(res.column("hinge.shoulder.rigid2"), Q[:, 7], rtol=0, atol=1e-13)
    assert np.all(res.column("sensor.panel.tip.disp.z") == 0.0)


def test_mode_update_where_nothing_moved_changes_nothing():
    sim = Simulator(small(), cache_dir=False)
    fb = sim.fb
    rng = np.random.default_rng(1)
    eta, v = rng.normal(size=fb.r), rng.normal(size=fb.r)
    sim.mode_cache.clear()
    again = sim.flexible_at(sim.system.initial_angles())
    assert again is not fb
    e2, v2, info = map_state(fb, again, sim.system.comps, eta, v)
    np.testing.assert_allclose(e2, eta, rtol=0, atol=1e-12)
    np.testing.assert_allclose(v2, v, rtol=0, atol=1e-12)
    assert info["residual_disp"] < 1e-12 and abs(info["energy_after"] / info["energy_before"] - 1) < 1e-12


def slew_scene():
    """A 90 degree PD slew. The controller is sampled at solver.step (ZOH): modes retained
    above the control Nyquist frequency (50 Hz here) with this much rate feedback make the
    sampled-data loop unstable (seen at cutoff 80 Hz with step 0.01, stable at step 0.002), so
    the cutoff stays below it."""
    d = raw()
    d["loads"] = []
    d["controllers"] = [{"kind": "gimbal_pd", "hinge": "shoulder", "axis": 2, "kp": 400.0, "kd": 300.0,
                         "command": {"kind": "slew", "angle": np.pi / 2, "start": 0.0, "duration": 8.0}}]
    d["solver"].update({"duration": 10.0, "step": 0.01, "cutoff_hz": 30.0})
    sc = parse_scenario(d)
    return sc


def test_90_degree_slew_mode_updates_keep_flexible_energy():
    res = simulate(slew_scene(), cache_dir=False)
    ang = res.column("hinge.shoulder.angle2")
    assert abs(ang[-1] - np.pi / 2) < 0.02
    # centred merges (the model half an interval ahead): an interval spans up to 2 thresholds
    assert res.counters["mode_updates"] >= 8
    for u in res.updates:
        # the motion about the quasi-static equilibrium is what an update carries
        assert abs(u["dynamic_energy_after"] - u["dynamic_energy_before"]) <= 1e-3 * u["dynamic_energy_before"], u
        assert u["residual_disp"] < 0.05


def test_rigid_step_convergence_order_4():
    """RB channels converge at the RK4(-Munthe-Kaas) order when the rigid substeps are refined
    (same sample period, so the sampled controller is the same system)."""
    errs = []
    sc0 = slew_scene()
    d = sc0.model_dump()
    # rigid channels only: no flexible modes or residual in the loop, coarse samples
    d["solver"].update({"duration": 4.0, "step": 0.04, "rigid_substeps": 64, "cutoff_hz": 0.0,
                        "residual": False})
    ref = simulate(parse_scenario(d), cache_dir=False, mode_updates=False)
    for sub in (1, 2, 4):
        d["solver"]["rigid_substeps"] = sub
        r = simulate(parse_scenario(d), cache_dir=False, mode_updates=False)
        errs.append(np.max(np.abs(r.column("hinge.shoulder.rigid2") - ref.column("hinge.shoulder.rigid2"))))
    p = np.polyfit(np.log([1, 0.5, 0.25]), np.log(errs), 1)[0]
    assert 3.6 < p < 4.6, (errs, p)


def test_flexible_step_convergence_order_2_for_smooth_loads():
    """The FB is exact for held (ZOH) and piecewise-linear inputs; for a smooth load its first-
    order hold makes the flexible response second order in the step."""
    errs = []
    hs = (0.02, 0.01, 0.005)
    base = ["loads.0.profile.peak=1e-3", 'loads.0.profile.kind="versine_bang_bang"', "solver.duration=1.6",
            "solver.cutoff_hz=1e6", "solver.rigid_substeps=4"]
    ref = simulate(load_scenario(HUB_PLATE, [UNDAMPED] + base + ["solver.step=0.00125"]), cache_dir=False)
    ch = "sensor.panel.tip.disp.z"
    for h in hs:
        r = simulate(load_scenario(HUB_PLATE, [UNDAMPED] + base + [f"solver.step={h}"]), cache_dir=False)
        k = int(round(h / 0.00125))
        errs.append(np.max(np.abs(r.column(ch) - ref.column(ch)[::k])))
    p = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert 1.8 < p < 2.4, (errs, p)


def test_free_floating_momentum_and_fb_energy():
    d = raw()
    d["bodies"][0]["angular_velocity"] = [0.05, -0.02, 0.1]
    d["bodies"][0]["velocity"] = [0.3, 0.0, -0.1]
    d["loads"][0]["profile"] = {"kind": "versine_bang_bang", "peak": 20.0, "start": 0.0, "duration": 1.0}
    d["solver"].update({"duration": 3.0, "mode_updates": False, "modal_damping": 0.0})   # energy: undamped
    sc = parse_scenario(d)
    sim = Simulator(sc, cache_dir=False)
    sim.run()
    p0, L0 = rb.momentum(sim.tree, sim.q0, sim.v0)
    p1, L1 = rb.momentum(sim.tree, sim.final_state["q"], sim.final_state["v"])
    assert np.linalg.norm(L1 - L0) <= 1e-9 * np.linalg.norm(L0)
    assert np.linalg.norm(p1 - p0) <= 1e-9 * np.linalg.norm(p0)
    # FB energy is constant once the load has ended (undamped, no update)
    energies = []
    for dur in (1.5, 3.0):
        d["solver"]["duration"] = dur
        s2 = Simulator(parse_scenario(d), cache_dir=False)
        s2.run()
        f = s2.final_state
        energies.append(f["fb"].energy(f["eta"], f["etad"]))
    assert energies[0] > 0
    assert abs(energies[1] / energies[0] - 1) < 1e-12


def test_rigid_mass_matrix_equals_merged_rigid_subspace():
    """The RB model and the structural merge describe the same rigid system: the linearised
    RB mass matrix equals R^T M R of the merged model's rigid basis."""
    for sc in (small(), load_scenario(HUB_PLATE, [UNDAMPED, "hinges.shoulder.angles=[0.2, 0.4, -0.3]",
                                                 'hinges.shoulder.sequence="312"',
                                                 "hinges.shoulder.free=[true, true, false]"])):
        sim = Simulator(sc, cache_dir=False)
        m = sim.fb.merged
        R = m.rigid_basis
        Mrb = rb.mass_matrix(sim.packed, sim.q0)
        # to the rounding of the Craig-Bampton constraint modes (~1e-9, test_craig_bampton)
        np.testing.assert_allclose(R.T @ m.M @ R, Mrb, rtol=1e-8, atol=1e-8 * np.abs(Mrb).max())


def test_run_is_reentrant_with_per_run_counters():
    """Two runs of one Simulator give the same table and the same step counts (the counters are
    per run; the mode cache kept across runs only adds hits)."""
    from sadacs.scenario import load_scenario
    from sadacs.simulate import Simulator
    sim = Simulator(load_scenario("comparisons/scenarios/paper-tree-slew.toml", variant="ci"))
    a = sim.run(progress=False)
    b = sim.run(progress=False)
    assert np.array_equal(a.data, b.data)
    for k in ("steps", "rhs_evals", "mode_updates"):
        assert a.counters[k] == b.counters[k], k
    assert b.counters["eigensolutions"] <= a.counters["eigensolutions"]


def chain4_update(extra=(), degrees=5.0):
    """paper-chain4 (ci): its simulator, the system, and the flexible models at the initial angles
    and with the first free axis moved by ``degrees`` (a mode update's old and new models)."""
    sc = load_scenario("comparisons/scenarios/paper-chain4.toml", list(extra), variant="ci")
    sim = Simulator(sc)
    s = sim.system
    a0 = s.initial_angles().copy()
    a1 = a0.copy()
    h, ax = s.free_axes[0]
    a1[h, ax] += np.radians(degrees)
    return sim, s, sim.flexible_at(a0), sim.flexible_at(a1)


def test_total_carry_keeps_the_quasi_static_displacement():
    """``carry = "total"``: a state that is purely quasi-static in the truncated modes (eta = 0,
    a held input u: the displacement is the residual D u of eq 23) across a 5 deg mode update:
    carried with u, the outputs after the update (Cm' eta' + D' u) stay closer to those before
    (D u) than when the residual is dropped (eta' = 0, outputs D' u); with nothing moved the map
    is the identity. (On paper-chain4 (ci) this took the appendage-4 tip error at 5 deg from
    0.0755 to 0.0668; the default "deviation" carry, next test, to 0.039.)"""
    sim, s, old, new = chain4_update()
    rng = np.random.default_rng(1)
    u = rng.standard_normal(sim.n_in)
    z = np.zeros(old.r)
    before = old.D @ u
    eta_n, _, _ = map_state(old, new, s.comps, z, z, u, carry="total")
    with_u = new.Cm @ eta_n + new.D @ u
    dropped = new.D @ u
    # measured 4.4e-7 against 6.7e-7 (the retained modes cannot hold all of the difference)
    assert np.linalg.norm(with_u - before) < 0.8 * np.linalg.norm(dropped - before)
    same, _, _ = map_state(old, old, s.comps, z, z, u, carry="total")
    assert np.allclose(same, 0.0, atol=1e-12 * max(1.0, np.abs(before).max()))


def test_deviation_carry_takes_an_equilibrium_to_the_new_equilibrium():
    """``carry = "deviation"`` (the default): a state at rest in the old model's quasi-static
    equilibrium under the held input (eta = Omega^-2 Bm u, v = 0) becomes exactly the new model's
    equilibrium after a 5 deg update (nothing is released as vibration), and any state, with any
    input, maps to itself when nothing moved."""
    sim, s, old, new = chain4_update()
    rng = np.random.default_rng(2)
    u = rng.standard_normal(sim.n_in)
    eq_old, eq_new = old.Bm @ u / old.omega ** 2, new.Bm @ u / new.omega ** 2
    z = np.zeros(old.r)
    eta_n, v_n, info = map_state(old, new, s.comps, eq_old, z, u)
    np.testing.assert_allclose(eta_n, eq_new, rtol=0, atol=1e-12 * np.abs(eq_new).max())
    assert np.all(v_n == 0) and info["dynamic_energy_after"] == 0.0
    # the total carry would start the new model off its equilibrium: the case differs
    tot, _, _ = map_state(old, new, s.comps, eq_old, z, u, carry="total")
    assert np.abs(tot - eq_new).max() > 1e-3 * np.abs(eq_new).max()
    eta, v = rng.standard_normal(old.r), rng.standard_normal(old.r)
    e2, v2, _ = map_state(old, old, s.comps, eta, v, u)
    np.testing.assert_allclose(e2, eta, rtol=0, atol=1e-10)
    np.testing.assert_allclose(v2, v, rtol=0, atol=1e-10)


def test_centred_merges_converge_faster_in_the_threshold():
    """The update schemes against a 0.1 deg run of the same scheme family (paper-tree-slew, ci:
    a 120 deg slew of one appendage, the others free): merged at the RB angles the error is
    first order in the threshold; centred on the coming interval (``update_ahead = 1``, the
    default) it is several times smaller at each threshold, with half the updates, and the
    two schemes converge to the same answer. Measured (worst flex_nrms against the fine run):
    at the RB angles 0.155 / 0.067 at 1 / 0.5 deg, centred 0.039 / 0.016."""
    from comparisons.compare import early_window, rigid_response
    from comparisons.metrics import compare_tables, headline, scene_size
    path = "comparisons/scenarios/paper-tree-slew.toml"
    sc0 = load_scenario(path, variant="ci")
    rigid_df, system = rigid_response(sc0)
    ew, size = early_window(sc0), scene_size(system)

    def run(thr, ahead):
        sc = load_scenario(path, [f"solver.update_threshold_deg={thr}"], variant="ci")
        res = Simulator(sc, system=system, update_ahead=ahead).run(progress=False)
        return res.to_frame(), res.counters["mode_updates"]

    fine, _ = run(0.1, 0.0)
    err = {}
    for ahead in (0.0, 1.0):
        for thr in (1.0, 0.5):
            df, n = run(thr, ahead)
            err[ahead, thr] = (headline(compare_tables(df, fine, ew, rigid_df=rigid_df, size=size))[0], n)
    for thr in (1.0, 0.5):
        assert err[1.0, thr][0] < 0.4 * err[0.0, thr][0], err
        assert err[1.0, thr][1] < 0.7 * err[0.0, thr][1], err
    # both converge: halving the threshold halves (at least) the error of each
    assert err[0.0, 0.5][0] < 0.6 * err[0.0, 1.0][0] and err[1.0, 0.5][0] < 0.6 * err[1.0, 1.0][0], err


def test_deviation_carry_takes_a_quasi_static_motion_to_the_new_one():
    """With the input's rate (``u_rate``), the deviation carry also subtracts the quasi-static
    velocity: a state moving with the old model's quasi-static response to a changing input
    (eta = Omega^-2 Bm u, v = Omega^-2 Bm u_dot) becomes exactly the new model's after a 5 deg
    update, with no energy about it (nothing released as vibration); without the rate, the old
    quasi-static velocity is carried whole and the new model starts off its own."""
    sim, s, old, new = chain4_update()
    rng = np.random.default_rng(4)
    u, ud = rng.standard_normal(sim.n_in), rng.standard_normal(sim.n_in)
    eq = lambda m, x: m.Bm @ x / m.omega ** 2
    eta_n, v_n, info = map_state(old, new, s.comps, eq(old, u), eq(old, ud), u, u_rate=ud)
    np.testing.assert_allclose(eta_n, eq(new, u), rtol=0, atol=1e-12 * np.abs(eq(new, u)).max())
    np.testing.assert_allclose(v_n, eq(new, ud), rtol=0, atol=1e-12 * np.abs(eq(new, ud)).max())
    assert info["dynamic_energy_after"] <= 1e-24 * info["energy_before"], info
    _, v_whole, info_whole = map_state(old, new, s.comps, eq(old, u), eq(old, ud), u)
    assert np.abs(v_whole - eq(new, ud)).max() > 1e-3 * np.abs(eq(new, ud)).max()
    assert info_whole["residual_vel"] > 1e-3, info_whole
    # with a motion about the quasi-static one, the residual is that motion's alone: the same as
    # carrying the deviation by itself (no input, the whole carry), which the quasi-static part
    # does not enter
    d_eta, d_v = 1e-3 * rng.standard_normal(old.r), 1e-3 * rng.standard_normal(old.r)
    _, _, dev = map_state(old, new, s.comps, eq(old, u) + d_eta, eq(old, ud) + d_v, u, u_rate=ud)
    _, _, alone = map_state(old, new, s.comps, d_eta, d_v)
    for q in ("disp", "vel"):
        assert dev[f"residual_{q}"] == pytest.approx(alone[f"residual_{q}"], rel=1e-9), (q, dev, alone)


def test_a_damped_mode_on_its_ramp_response_maps_to_the_new_one():
    """With modal damping a mode under a ramp f = f0 + f' t lags the static value: its
    particular solution is eta = f / omega^2 - 2 zeta f' / omega^3, eta' = f' / omega^2 (it
    solves eta'' + 2 zeta omega eta' + omega^2 eta = f exactly). A state on it maps to the new
    model's across a 5 deg update, with no energy about it (without the lag term the carry
    released 2 zeta f' / omega^3 as vibration: 1e-2 of the velocity fix's energy at zeta = 0.05)."""
    sim, s, old, new = chain4_update(["solver.modal_damping=0.05"])
    assert np.all(old.zeta > 0.04)
    rng = np.random.default_rng(5)
    u, ud = rng.standard_normal(sim.n_in), rng.standard_normal(sim.n_in)
    part = lambda m: (m.Bm @ u / m.omega ** 2 - 2 * m.zeta * (m.Bm @ ud) / m.omega ** 3, m.Bm @ ud / m.omega ** 2)
    eta_n, v_n, info = map_state(old, new, s.comps, *part(old), u, u_rate=ud)
    e_new, v_new = part(new)
    np.testing.assert_allclose(eta_n, e_new, rtol=0, atol=1e-12 * np.abs(e_new).max())
    np.testing.assert_allclose(v_n, v_new, rtol=0, atol=1e-12 * np.abs(v_new).max())
    assert info["dynamic_energy_after"] <= 1e-24 * info["energy_before"], info


def test_coarse_updates_keep_the_vibration_after_the_loads():
    """paper-chain4 (ci): the appendage-4 tip's flexible vibration after the drive ends (4 s) at
    the default 5 deg updates (4 of them) against sadacs's own run at 0.25 deg (66): measured
    0.90 of it with the quasi-static velocity carried as the displacement is (0.35 when the
    velocity was carried whole, which released the old model's quasi-static velocity as free
    vibration at each update during the drive)."""
    from comparisons.compare import rigid_response
    from comparisons.update_study import vibration_rms
    path = "comparisons/scenarios/paper-chain4.toml"
    rigid_df, system = rigid_response(load_scenario(path, variant="ci"))
    vib = {}
    for thr in (5.0, 0.25):
        sc = load_scenario(path, [f"solver.update_threshold_deg={thr}"], variant="ci")
        vib[thr] = vibration_rms(Simulator(sc, system=system).run(progress=False).to_frame(), rigid_df,
                                 "sensor.app4.tip.disp.z", 4.0)
    assert 0.8 < vib[5.0] / vib[0.25] < 1.2, vib


def test_a_mode_rising_past_the_cutoff_stays_retained_across_updates():
    """paper-chain4 (ci) at 1 deg updates: a 24.9 Hz system mode rises past the 25 Hz cutoff as
    the shoulder moves. Dropping it at that update takes its motion with it (measured: velocity
    projection residual 0.38, 2 % of the flexible energy, at one update, where every other update
    leaves <= 0.07 at 1 deg); kept, the update's residual stays first order in the angle moved. The retained
    count never falls during a run, and the run does reach a model whose last retained mode is
    above the cutoff (the case this states)."""
    sc = load_scenario("comparisons/scenarios/paper-chain4.toml", ["solver.update_threshold_deg=1.0"],
                       variant="ci")
    sim = Simulator(sc)
    seen = []
    orig = sim.flexible_at

    def spy(angles, keep=0):
        fb = orig(angles, keep)
        seen.append((keep, fb.r, float(fb.omega[fb.r - 1]) / (2 * np.pi)))
        return fb
    sim.flexible_at = spy
    res = sim.run(progress=False)
    assert res.counters["mode_updates"] >= 12
    assert all(r >= keep for keep, r, _ in seen)
    assert any(f > sc.solver.cutoff_hz for _, _, f in seen)
    # per degree the model moved: measured <= 0.057 kept (0.12 at a 2.1 deg move); dropped: 0.23
    worst = max(u["residual_vel"] / u["model_change_deg"] for u in res.updates)
    assert worst < 0.09, worst


def test_projection_residual_split_off_the_rigid_motions():
    """An update's projection residual (what the new retained modes do not represent) splits
    mass-orthogonally into a part along the new configuration's rigid motions, which flexible
    modes may not carry, and the rest, ``residual_*_flexible`` (along the truncated modes, or
    outside what the new merge represents): that rest is never larger than the whole, both
    vanish when nothing moved, and retaining every mode removes the truncated-mode share
    (paper-chain4, ci, a 5 deg move: displacement 0.041 with 6 modes, 0.008 with all 52)."""
    out = {}
    for extra in ([], ["solver.retained_modes=52"]):
        sim, s, old, new = chain4_update(extra)
        rng = np.random.default_rng(3)
        eta, v, u = rng.standard_normal(old.r), rng.standard_normal(old.r), rng.standard_normal(sim.n_in)
        _, _, moved = map_state(old, new, s.comps, eta, v, u, split=True)
        _, _, still = map_state(old, old, s.comps, eta, v, u, split=True)
        for q in ("disp", "vel"):
            assert 0.0 <= moved[f"residual_{q}_flexible"] <= moved[f"residual_{q}"] + 1e-15
            assert still[f"residual_{q}"] < 1e-10 and still[f"residual_{q}_flexible"] < 1e-10
        out[old.r] = moved
    assert out[52]["residual_disp_flexible"] < 0.3 * out[6]["residual_disp_flexible"], out


def test_a_body_that_cannot_deform_is_said():
    """No fixed-interface modes and one interface: the Craig-Bampton model is rigid (exactly zero
    deflection); the run says so, and does not when the body has modes."""
    from sadacs.scenario import load_scenario
    from sadacs.simulate import Simulator
    still = "tests/data/still_beam.toml"
    w0 = Simulator(load_scenario(still, ["components.beam.fixed_interface_modes=0"]), cache_dir=False).setup_warnings
    assert len(w0) == 1 and "cannot deform" in w0[0] and "components.beam.fixed_interface_modes" in w0[0]
    assert Simulator(load_scenario(still), cache_dir=False).setup_warnings == []


@pytest.mark.parametrize("start", [0.5, 0.50025], ids=["switch-on-a-sample", "switch-inside-a-sample"])
def test_a_bang_bang_switch_is_read_from_the_side_of_each_step(start):
    """hub-plate's rigid tree under its bang-bang torque, 1 ms samples (the switch at 1.5 s: on a
    sample time, or a quarter of a sample later, where the step is split): 1, 2 and 4 rigid substeps
    agree with 32 to rounding through the switch. The loads' end stage was read at ``nextafter``
    of the end, and ``t_k + j hs + hs`` rounds to either side of a sample time: the switch was
    read from its far side by some substep counts (1.1e-4 rad/s with 4 here), and to first order
    in the substeps inside a sample (3.3e-4, 1.6e-4, 7.4e-5 with 1, 2, 4)."""
    sc = lambda n: load_scenario(HUB_PLATE, [f"loads.0.profile.start={start}", "solver.flexible=false",  # noqa: E731
                                       "loads.0.profile.duration=2.0", "solver.step=0.001",
                                       "solver.duration=2.0", f"solver.rigid_substeps={n}",
                                       'outputs.channels=["hinge.shoulder.rate2"]'], "ci")
    runs = {n: Simulator(sc(n)).run(progress=False).to_frame() for n in (1, 2, 4, 32)}
    col = "hinge.shoulder.rate2"
    err = {n: np.abs(runs[n][col].to_numpy() - runs[32][col].to_numpy()).max() for n in (1, 2, 4)}
    scale = np.abs(runs[32][col].to_numpy()).max()
    # (this rigid tree is smooth enough between the switches that RK4 is exact to rounding)
    assert max(err.values()) < 1e-10 * scale, (err, scale)
