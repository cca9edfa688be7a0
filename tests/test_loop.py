"""The compiled sample loop (sadacs/loop.py) is the Python loop's arithmetic: both give the same
history to rounding, the same counters, mode updates, envelope and failures, on every kind of
scene (controllers, springs, wrenches, breakpoints inside steps, mode updates, every channel
kind); its own monitor stops what the Python one stops."""
from __future__ import annotations

import tomllib

import numpy as np
import pytest

from sadacs.scenario import load_scenario, parse_scenario
from sadacs.simulate import SimulationFailed, Simulator

LIB = "comparisons/scenarios"


def same_run(sim, rtol=1e-9):
    """(rounding differences, 1e-16 an operation, grow along a lightly damped closed loop: 1.1e-11
    of a column after 10 s of closed-loop-slew)"""
    a = sim.run(progress=False, loop="python")
    b = sim.run(progress=False, loop="compiled")
    assert a.columns == b.columns and np.array_equal(a.t, b.t)
    scale = np.maximum(np.abs(a.data).max(axis=0), 1e-300)
    dev = (np.abs(a.data - b.data).max(axis=0) / scale).max()
    assert dev < rtol, f"compiled and Python loops differ by {dev:.3g} of a column's scale"
    for key in ("steps", "rhs_evals", "mode_updates"):        # (the second run hits the mode cache)
        assert a.counters[key] == b.counters[key], key
    assert [u["time"] for u in a.updates] == [u["time"] for u in b.updates]
    ea, eb = a.counters["envelope"], b.counters["envelope"]
    assert (ea is None) == (eb is None)
    if ea is not None:
        for key in ea:
            assert eb[key] == pytest.approx(ea[key], rel=1e-9, abs=1e-300), key
    assert a.warnings == b.warnings
    return a, b


@pytest.mark.parametrize("name, dur", [("hub-plate", 1.5), ("closed-loop-slew", 10.0), ("paper-chain4", 3.0),
                                       ("paper-tree-slew", 3.0), ("spin-up-beam", 2.0)])
def test_compiled_loop_equals_the_python_loop_on_the_library(name, dur):
    """Sampled PD (closed-loop-slew), analog servo and springs (spin-up-beam), inverse-inertia
    feed-forward (paper-tree-slew), mode updates (all but spin-up-beam)."""
    sc = load_scenario(f"{LIB}/{name}.toml", [f"solver.duration={dur}"], "ci")
    a, b = same_run(Simulator(sc))
    assert b.counters["steps"] == int(round(dur / sc.solver.step))
    if name != "spin-up-beam":
        assert b.counters["mode_updates"] > 0


def hub_raw():
    with open(f"{LIB}/hub-plate.toml", "rb") as f:
        raw = tomllib.load(f)
    raw.pop("variants", None)
    raw["components"]["plate"]["divisions"] = [10, 1, 1]
    raw["solver"]["duration"] = 1.2
    return raw


def test_compiled_loop_with_wrenches_attitude_control_breakpoints_and_every_channel():
    """Body force and torque at sensor points, an attitude PD on the root, a bang-bang whose
    switch falls inside a step (split there by the Python path), springs and dampers on two free
    axes, and every channel kind."""
    raw = hub_raw()
    hinge = raw["hinges"][0]
    hinge["free"] = [True, True, False]
    hinge["stiffness"] = [50.0, 0.0, 0.0]
    hinge["damping"] = [2.0, 0.5, 0.0]
    raw["loads"][0]["profile"] = {"kind": "bang_bang", "peak": 20.0, "start": 0.0123, "duration": 0.5}
    raw["loads"] += [
        {"kind": "body_force", "body": "panel", "sensor": "tip", "vector": [0.0, 0.0, 2.0],
         "profile": {"kind": "pulse", "peak": 1.0, "start": 0.2017, "duration": 0.3}},
        {"kind": "body_torque", "body": "hub", "sensor": "center", "vector": [0.5, 0.0, 1.0],
         "profile": {"kind": "step", "peak": 1.0, "start": 0.1}}]
    raw["controllers"] = [{"kind": "attitude_pd", "kp": 400.0, "kd": 300.0,
                           "attitude": [0.9998, 0.0, 0.02, 0.0]}]
    raw["outputs"]["channels"] = [
        "hinge.shoulder.angle1", "hinge.shoulder.angle2", "hinge.shoulder.angle3", "hinge.shoulder.rigid2",
        "hinge.shoulder.rate1", "hinge.shoulder.rate3", "sensor.panel.tip.disp", "sensor.panel.tip.pos",
        "sensor.panel.tip.rot", "sensor.hub.center.rot", "sensor.hub.center.disp", "body.panel.attitude",
        "body.hub.rate", "body.panel.rate"]
    sim = Simulator(parse_scenario(raw))
    assert sim.wrench_pairs and sim.attitude_ctrl and len(sim.segment_ends(0.005 * np.arange(241))[2]) == 1
    a, b = same_run(sim)
    assert np.abs(b.column("sensor.panel.tip.disp.z")).max() > 1e-6
    assert np.abs(b.column("hinge.shoulder.rate1")).max() > 1e-4


def test_compiled_loop_of_a_rigid_scene():
    sc = load_scenario(f"{LIB}/hub-plate.toml", ["solver.duration=1.0"], "ci")
    same_run(Simulator(sc, flexible=False))


def failure(sim, loop):
    with pytest.raises(SimulationFailed) as e:
        sim.run(progress=False, loop=loop)
    return e.value


@pytest.mark.parametrize("sets", [
    ["hinges.shoulder.free=[true,true,true]", "loads.0.profile.peak=100"],           # gimbal lock
    ["hinges.shoulder.stiffness=[0,1e9,0]", "solver.duration=0.5"],                  # divergence
])
def test_compiled_loop_fails_where_and_as_the_python_loop_does(sets):
    sim = Simulator(load_scenario(f"{LIB}/hub-plate.toml", sets, "ci"))
    fa, fb = failure(sim, "python"), failure(sim, "compiled")
    assert (fa.time, fa.where, fa.cause) == (fb.time, fb.where, fb.cause)
    assert np.allclose(fa.partial.data, fb.partial.data, rtol=1e-10, atol=1e-300, equal_nan=True)


def test_compiled_monitor_catches_momentum_and_energy_drift(monkeypatch):
    """The compiled loop checks momentum and energy itself: a reference off by 1e-5 of the
    momentum scale (as a leaking integrator would be after a while), or an initial energy 10 %
    lower (as a pumping one), stops the run naming the cause; the true references do not."""
    sc = load_scenario(f"{LIB}/hub-plate.toml", ["loads=[]", "hinges.shoulder.rates=[0.0,0.5,0.0]",
                                                "solver.duration=0.5"], "ci")
    sim = Simulator(sc)
    assert sim.run(progress=False).counters["steps"] == 100
    plan = Simulator._momentum_plan

    def shifted(self, key, factor):
        mom = plan(self)
        scale = np.sqrt(2 * mom["ke_max"] * mom["inertia"])
        if key == "H0":
            mom["H0"] = mom["H0"] + np.array([1e-5 * scale, 0.0, 0.0])
        else:
            mom["E0"] = mom["E0"] * factor
        return mom

    monkeypatch.setattr(Simulator, "_momentum_plan", lambda self: shifted(self, "H0", 1.0))
    f = failure(sim, "compiled")
    assert "angular momentum drifted" in f.cause and f.time == 0.0
    monkeypatch.setattr(Simulator, "_momentum_plan", lambda self: shifted(self, "E0", 0.9))
    f = failure(sim, "compiled")
    assert "rigid energy grew" in f.cause and f.where == "rigid tree"


def test_compiled_loop_is_reentrant_and_reuses_the_mode_cache():
    sc = load_scenario(f"{LIB}/paper-chain4.toml", ["solver.duration=2.5"], "ci")
    sim = Simulator(sc)
    r1 = sim.run(progress=False)
    r2 = sim.run(progress=False)
    assert np.array_equal(r1.data, r2.data) and r1.counters["mode_updates"] > 0
    assert r2.counters["mode_updates"] == r1.counters["mode_updates"] == r2.counters["mode_cache_hits"]
    assert r2.counters["eigensolutions"] == sim._setup_counters["eigensolutions"]


@pytest.mark.parametrize("loop", ["python", "compiled"])
def test_rate_outputs_carry_the_residual_rate_eq23(loop):
    """eq 23 for rates: the hinge rate is the time derivative of the hinge angle, residual part
    included (``D u_dot``, the FOH slope of the input). On the spin-up beam (a 1e6 N m/rad servo
    whose residual flexible angle follows the spin-up) the central difference of the angle
    matches the rate to 5e-6 of its rms (the difference's own O(h^2) error); without the
    residual's rate they differ by 5e-3."""
    sc = load_scenario(f"{LIB}/spin-up-beam.toml", [], "ci")
    r = Simulator(sc).run(progress=False, loop=loop)
    ang, rate = r.column("hinge.hub.angle3"), r.column("hinge.hub.rate3")
    h = r.t[1] - r.t[0]
    mismatch = (ang[2:] - ang[:-2]) / (2 * h) - rate[1:-1]
    assert np.sqrt(np.mean(mismatch ** 2)) < 1e-4 * np.sqrt(np.mean(rate ** 2))


def test_a_flexible_scene_without_free_axes_and_a_tabulated_body_torque_runs_in_both_loops():
    """No free gimbal axis (every hinge locked): no mode updates, no flexible angles; a table
    profile (breakpoints inside steps). Both loops used to stop at the envelope plan's reshape."""
    raw = hub_raw()
    raw["hinges"][0]["free"] = [False, False, False]
    raw["loads"] = [{"kind": "body_torque", "body": "hub", "sensor": "center", "vector": [0.0, 3.0, 1.0],
                     "profile": {"kind": "table", "times": [0.0, 0.3012, 0.7, 1.0], "values": [0.0, 1.0, -1.0, 0.0]}}]
    raw["outputs"]["channels"] = ["hinge.shoulder.angle2", "sensor.panel.tip.disp", "sensor.panel.tip.pos",
                                  "body.hub.rate"]
    sim = Simulator(parse_scenario(raw))
    assert sim.n_free == 0
    a, b = same_run(sim)
    assert np.abs(b.column("sensor.panel.tip.disp.z")).max() > 1e-5
    assert np.all(b.column("hinge.shoulder.angle2") == 0.0)


@pytest.mark.parametrize("loop", ["python", "compiled"])
def test_the_momentum_scale_sees_motions_between_the_checks(loop):
    """A slew at a 0.1 s sample period is checked for momentum only at samples 0 and 15; its
    kinetic energy peaks in between. The scale follows KE at every sample and the gimbal torques'
    impulse, so RK4's ordinary drift is not called a failed integration (it was: 3.5e-6 of a
    collapsed scale); a one-step rest-to-rest pulse (no sample sees it moving) likewise."""
    sc = load_scenario(f"{LIB}/hub-plate.toml", ["solver.step=0.1", "solver.duration=1.5", "reference.step=1e-3"], "ci")
    r = Simulator(sc).run(progress=False, loop=loop)
    assert r.counters["steps"] == 15
    raw = hub_raw()
    raw["solver"]["duration"] = 0.01
    raw["loads"][0]["profile"] = {"kind": "bang_bang", "peak": 0.2, "start": 0.0, "duration": 0.005}
    r = Simulator(parse_scenario(raw)).run(progress=False, loop=loop)
    assert r.counters["steps"] == 2
