"""Linear models for control design: poles and zeros against independent results."""
from __future__ import annotations

import functools
import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sadacs import rigid as rb
from sadacs.linear import CANCELLATION_TOL, NOISE_FLOOR, linearize, linearize_json
from sadacs.merge import merge
from sadacs.modes import system_modes
from sadacs.scenario import load_scenario
from sadacs.simulate import Simulator
from sadacs.system import build_system

from .test_merge import HUB_BEAM, hub_beam_scene
from .test_scenario import HUB_PLATE, LIB


def hz(z):
    return np.sort(np.abs(np.asarray(z).imag[np.asarray(z).imag > 1e-6])) / (2 * np.pi)


def locked_frequencies(overrides=(), variant=None):
    sc = load_scenario(HUB_PLATE, ["hinges.shoulder.free=[false,false,false]", "loads=[]", *overrides], variant)
    s = build_system(sc)
    return system_modes(merge(s), s).hz


def transfer_ss(lm, s):
    """C (sI - A)^-1 B + D straight from the state space (independent of the partial fractions)."""
    return lm.C @ np.linalg.solve(s * np.eye(lm.A.shape[0]) - lm.A, lm.B) + lm.D


@functools.lru_cache(maxsize=None)
def hub_plate_ci(*overrides):
    sc = load_scenario(HUB_PLATE, list(overrides), "ci")
    sim = Simulator(sc)
    lm = linearize(sim)
    return sc, sim, lm, linearize_json(sim, lm)


def test_collocated_zeros_are_the_locked_system_frequencies():
    """The zeros of gimbal torque -> gimbal angle are the natural frequencies of the system
    with that gimbal locked (all modes kept and undamped: exact). The locked frequencies of
    the modes that do not move the gimbal (the plate's in-plane bending and torsion) are poles
    of the free system too: in the minimal realisation they cancel, listed as cancelled."""
    lm = linearize(Simulator(load_scenario(HUB_PLATE, ["solver.cutoff_hz=1e6", "solver.modal_damping=0.0"])))
    i = lm.outputs.index("hinge.shoulder.angle2")
    j = lm.inputs.index("hinge.shoulder.torque2")
    pm = lm.pair(i, j)
    z, gone = hz(pm.zeros), hz(pm.cancelled)
    f_locked = locked_frequencies()
    np.testing.assert_allclose(np.sort(np.concatenate([z, gone])), f_locked, rtol=1e-6)
    assert len(z) == 5 and len(gone) == 3
    poles = hz(lm.poles())
    assert all(np.min(np.abs(poles / f - 1)) < 1e-9 for f in gone)


def test_residual_correction_places_the_zeros():
    """The paper: without eq 23 the transfer-function zeros are 'made highly inaccurate'. With
    one retained mode (cutoff 30 Hz) the first zero is 0.08 % off with the residual and 27 % off
    without it (measured: 5.792 and 7.372 Hz against 5.787 Hz)."""
    exact = locked_frequencies()[0]
    errs = {}
    for resid in ("true", "false"):
        lm = linearize(Simulator(load_scenario(HUB_PLATE, [f"solver.residual={resid}", "solver.modal_damping=0.0"])))
        z = hz(lm.zeros(lm.outputs.index("hinge.shoulder.angle2"), lm.inputs.index("hinge.shoulder.torque2")))
        errs[resid] = abs(z[0] / exact - 1)
    assert errs["true"] < 2e-3
    assert errs["false"] > 0.1


@pytest.mark.parametrize("model", ["system", "components"])
def test_poles_are_system_modes_and_rigid_double_integrators(model):
    """Flexible poles -zeta w +- i w sqrt(1 - zeta^2): modulus the system mode's w, damping
    ratio the FB's (the scenario's modal damping with the "system" damping model); the rigid
    motions are exact double poles at 0."""
    sc = load_scenario(HUB_PLATE, [f'solver.damping_model="{model}"'])
    sim = Simulator(sc)
    lm = linearize(sim)
    p = lm.poles()
    n_rigid = 6 + sim.system.n_free
    assert np.sum(np.abs(p) == 0) == 2 * n_rigid
    flex = p[p.imag > 1e-6]
    flex = flex[np.argsort(np.abs(flex))]
    np.testing.assert_allclose(np.abs(flex), sim.fb.omega, rtol=1e-9)
    np.testing.assert_allclose(-flex.real / np.abs(flex), sim.fb.zeta, rtol=1e-7, atol=1e-12)
    if model == "system":
        np.testing.assert_allclose(sim.fb.zeta, sc.solver.modal_damping, rtol=1e-12)


def test_a_sprung_axis_sees_the_residual_flexibility():
    """A gimbal spring acts through the flexible angle the loop computes, eq 23 included: its
    torque -k theta_rigid is an input of the FB, whose residual D softens the spring (the
    truncated modes in series). So the sprung axis's pole is the system mode with the spring
    (all modes) to the first order of that series flexibility, with the residual on: 2.19188 Hz
    on hub-plate (ci) with 3000 N m/rad, as the simulated response's 2.1919 Hz; the retained
    modes alone give 2.2717 Hz, which linearize reported with the residual on as well until it
    closed the springs' loop through D."""
    spring = "hinges.shoulder.stiffness=[0.0,3000.0,0.0]"
    sc = load_scenario(HUB_PLATE, [spring], "ci")
    s = build_system(sc)
    physical = system_modes(merge(s, springs=True), s).hz[0]         # the spring axis's mode
    got = {}
    for resid in ("true", "false"):
        lm = linearize(Simulator(load_scenario(HUB_PLATE, [spring, f"solver.residual={resid}"], "ci")))
        got[resid] = hz(lm.poles())[0]
    assert got["true"] == pytest.approx(physical, rel=2e-4)
    assert got["false"] / physical - 1 > 0.03                          # the retained modes alone


@pytest.mark.parametrize("J", [0.1, 1.0, 10.0])
def test_hub_beam_poles_and_zeros(J):
    """Poles of the hub-beam system follow its frequency equation (ratio to the clamped FE
    frequency, as in test_merge); the zeros of hub torque -> hub angle are the clamped-beam
    frequencies whatever J (lambda_1 = 3.5160)."""
    d = hub_beam_scene(J).model_dump()
    d["outputs"] = {"channels": ["hinge.axle.angle2"]}
    d["solver"]["cutoff_hz"] = 1e6
    from sadacs.scenario import parse_scenario
    sim = Simulator(parse_scenario(d))
    lm = linearize(sim)
    clamped = sim.system.comps[2].fixed_interface_hz[0]
    assert hz(lm.poles())[0] / clamped == pytest.approx(HUB_BEAM[J] / 3.5160, rel=5e-3)
    z = hz(lm.zeros(lm.outputs.index("hinge.axle.angle2"), lm.inputs.index("hinge.axle.torque2")))
    assert z[0] == pytest.approx(clamped, rel=1e-4)


def test_cli_json_contract():
    out = subprocess.run([sys.executable, "-m", "sadacs.cli", "linearize", str(HUB_PLATE), "--json"],
                         capture_output=True, text=True, check=True).stdout
    d = json.loads(out)
    for k in ("poles", "inputs", "outputs", "D", "zeros"):
        assert k in d
    assert all(len(p) == 2 for p in d["poles"])
    assert np.array(d["D"]).shape == (len(d["outputs"]), len(d["inputs"]))
    assert "hinge.shoulder.torque2 -> hinge.shoulder.angle2" in d["zeros"]
    assert d["cancellation_tol"] == CANCELLATION_TOL and d["noise_floor"] == NOISE_FLOOR
    pairs = {f"{u} -> {o}" for u in d["inputs"] for o in d["outputs"]}
    assert set(d["zeros"]) | set(d["no_signal"]) == pairs and not set(d["zeros"]) & set(d["no_signal"])
    assert set(d["cancelled"]) <= set(d["zeros"])


def test_rigid_scene_sensor_outputs_are_the_rigid_kinematics():
    """A rigid-only scene: the linear sensor position/rotation rows equal finite differences of
    the rigid solver's kinematics."""
    from .test_simulate import rigid_only_scene
    from sadacs import rigid as rb
    d = rigid_only_scene().model_dump()
    d["outputs"]["channels"] = ["sensor.panel.tip.pos", "sensor.panel.tip.rot"]
    from sadacs.scenario import parse_scenario
    sim = Simulator(parse_scenario(d))
    lm = linearize(sim)
    n = lm.A.shape[0] // 2
    nv = sim.packed.nv
    kb = sim.pos[1]
    pt = sim.system.comps[1].sensor_points[0]
    h = 1e-7
    for j in range(nv):
        v = np.zeros(nv)
        v[j] = 1.0
        kin = rb.forward_kinematics(sim.packed, sim.q0, v)
        w_N = kin.R[kb] @ kin.twist[kb, 3:]
        vel_N = kin.R[kb] @ (kin.twist[kb, :3] + np.cross(kin.twist[kb, 3:], pt))
        np.testing.assert_allclose(lm.C[:3, j], vel_N, atol=1e-12)
        np.testing.assert_allclose(lm.C[3:6, j], w_N, atol=1e-12)
    del h, n


# -- honest transfer functions: cancellation, no-signal pairs, every channel ----------------------

def test_no_reported_zero_cancels_a_pole_of_its_pair():
    """hub-plate ci: poles 0 (7 rigid motions, double) and the 18.37 Hz mode. No reported zero
    lies within ``cancellation_tol * max(|p|, w1)`` of a pole (of the model, so of its pair):
    cancelled pairs are removed. The gimbal's rigid part sees its double integrator alone,
    ``rigid2 / torque2 = [M_rb^-1]_(theta theta) / s^2`` exactly: no zeros (it used to report
    a zero pair exactly at the 18.37 Hz pole). The collocated zeros keep the locked-system
    frequencies (all modes, undamped: exact to 1e-6)."""
    sc, sim, lm, d = hub_plate_ci()
    tol = d.get("cancellation_tol", CANCELLATION_TOL)
    assert tol == pytest.approx(1.49e-5, rel=1e-3)
    poles = np.array([complex(*p) for p in d["poles"]])
    w1 = np.min(np.abs(poles[np.abs(poles) > 0]))
    assert w1 / (2 * np.pi) == pytest.approx(18.37, rel=1e-3)
    for k, zs in d["zeros"].items():
        for x in zs:
            dist = np.min(np.abs(poles - complex(*x)) / np.maximum(np.abs(poles), w1))
            assert dist > tol, f"{k}: zero {x} cancels a pole (distance {dist:.1e})"
    key = "hinge.shoulder.torque2 -> hinge.shoulder.rigid2"
    assert d["zeros"][key] == []
    i, j = lm.outputs.index("hinge.shoulder.rigid2"), lm.inputs.index("hinge.shoulder.torque2")
    theta = 6 + sim.system.hinges[sim.system.hinge_index("shoulder")].free_index[1]
    m_inv = np.linalg.inv(rb.mass_matrix(sim.packed, sim.q0))[theta, theta]
    for s in (0.3j * w1, 2.0 * w1 * np.exp(0.7j), 5.0 * w1):
        assert transfer_ss(lm, s)[i, j] * s ** 2 == pytest.approx(m_inv, rel=1e-9)
    # the partial fractions behind the reduction are the state space's transfer functions
    for s in (0.5j * w1, 1.3 * w1 * np.exp(1.2j)):
        G = transfer_ss(lm, s)
        np.testing.assert_allclose(lm.transfer(s), G, rtol=0, atol=1e-10 * np.abs(G).max())
    # and per pair, against the pair's own (minimal) poles
    for i in range(len(lm.outputs)):
        for j in range(len(lm.inputs)):
            pm = lm.pair(i, j)
            for z in pm.zeros:
                assert np.min(np.abs(pm.poles - z) / np.maximum(np.abs(pm.poles), w1)) > tol
    # collocated: the locked-system frequencies (the ci mesh, every mode, no damping), those of
    # modes that leave the gimbal alone cancelled with the same poles of the free system
    _, _, lm2, d2 = hub_plate_ci("solver.cutoff_hz=1e6", "solver.modal_damping=0.0")
    key = "hinge.shoulder.torque2 -> hinge.shoulder.angle2"
    z = hz([complex(*x) for x in d2["zeros"][key]])
    gone = hz([complex(*x) for x in d2["cancelled"].get(key, [])])
    np.testing.assert_allclose(np.sort(np.concatenate([z, gone])), locked_frequencies(variant="ci"), rtol=1e-6)
    assert len(z) >= 4


def test_physically_zero_pairs_are_no_signal():
    """hub-plate is mirror-symmetric about the hub's x-z plane and the gimbal turns about y:
    the pitch torque can neither roll nor yaw the hub (rot.x, rot.z, attitude.x, z) nor bend
    the plate in its plane (tip disp.y); the hub's roll torque cannot turn the gimbal. Those
    transfer functions are rounding (below 1e-6 of the pitch response, from the state space
    directly; normalised gains below 1e-8) and are listed as no signal, with no zeros; the
    pitch channels are not."""
    sc, sim, lm, d = hub_plate_ci()
    no_signal = set(d.get("no_signal", []))
    pitch = "hinge.shoulder.torque2"
    zero = [f"{pitch} -> {o}" for o in ("sensor.hub.center.rot.x", "sensor.hub.center.rot.z",
                                        "body.hub.attitude.x", "body.hub.attitude.z",
                                        "sensor.panel.tip.disp.y")]
    zero.append("body.hub.torque.x -> hinge.shoulder.angle2")
    live = [f"{pitch} -> {o}" for o in ("hinge.shoulder.angle2", "hinge.shoulder.rigid2",
                                        "sensor.hub.center.rot.y", "body.hub.attitude.y",
                                        "sensor.panel.tip.disp.z")]
    for k in zero:
        assert k in no_signal and k not in d["zeros"], k
    for k in live:
        assert k in d["zeros"] and k not in no_signal, k
    j = lm.inputs.index(pitch)
    ref = lm.outputs.index("sensor.hub.center.rot.y")
    w1 = lm.modal["w1"]
    for s in (0.2j * w1, 1.5 * w1 * np.exp(0.5j), 4.0 * w1 * np.exp(1.4j)):
        G = transfer_ss(lm, s)
        for o in ("sensor.hub.center.rot.x", "sensor.hub.center.rot.z"):
            assert abs(G[lm.outputs.index(o), j]) < 1e-6 * abs(G[ref, j])
    gains = {f"{lm.inputs[j]} -> {o}": lm.gains[i, j] for i, o in enumerate(lm.outputs) for j in range(len(lm.inputs))}
    assert max(gains[k] for k in zero) < 1e-8 < 1e-3 < min(gains[k] for k in live)


def test_every_requested_channel_is_an_output():
    """On every library scenario (ci), every channel of ``[outputs]`` is in ``outputs`` with its
    components (hinge channels one, the others x, y, z; a quaternion attitude as its small
    rotation vector), and C, D have one row per output."""
    for f in sorted(LIB.glob("*.toml")):
        sc = load_scenario(f, [], "ci")
        lm = linearize(Simulator(sc))
        d = linearize_json(None, lm)
        for ch in sc.outputs.channels:
            mine = [o for o in d["outputs"] if o == ch or o.startswith(ch + ".")]
            assert mine == ([ch] if ch.startswith("hinge.") else [f"{ch}.{a}" for a in "xyz"]), (f.name, ch)
        assert lm.C.shape[0] == lm.D.shape[0] == len(d["outputs"])


def test_attitude_outputs_are_the_small_rotation_vector():
    """``body.<b>.attitude.x|y|z``: R(q) = exp([dtheta x]) R(q0), N frame, from the rigid
    coordinates only. Columns: root translation 0; root rotation (root frame) R0 = I here; the
    gimbal angle: the panel turns about the hinge's y axis, the hub not at all (finite
    differences of the rigid kinematics)."""
    sc, sim, lm, d = hub_plate_ci("outputs.channels=[\"body.hub.attitude\", \"body.panel.attitude\"]")
    n = lm.A.shape[0] // 2
    theta = 6 + sim.system.hinges[sim.system.hinge_index("shoulder")].free_index[1]
    for b in ("hub", "panel"):
        rows = [lm.outputs.index(f"body.{b}.attitude.{a}") for a in "xyz"]
        P = lm.C[rows, :n]
        np.testing.assert_array_equal(lm.C[rows, n:], 0.0)
        np.testing.assert_array_equal(lm.D[rows], 0.0)
        np.testing.assert_allclose(P[:, :3], 0.0, atol=1e-15)
        np.testing.assert_allclose(P[:, 3:6], np.eye(3), atol=1e-12)
        np.testing.assert_allclose(P[:, 7:], 0.0, atol=1e-15)      # no flexible part
        kb = sim.pos[sim.system.body_index(b)]
        h = 1e-6
        q = sim.q0.copy()
        q[7 + theta - 6] += h
        R0 = rb.forward_kinematics(sim.packed, sim.q0).R[kb]
        R1 = rb.forward_kinematics(sim.packed, q).R[kb]
        fd = Rotation.from_matrix(R1 @ R0.T).as_rotvec() / h
        np.testing.assert_allclose(P[:, theta], fd, atol=1e-8)
        np.testing.assert_allclose(P[:, theta], [0, 1, 0] if b == "panel" else [0, 0, 0], atol=1e-8)


def test_to_control_gives_python_control_the_same_system():
    """``to_control()`` (the README's API) builds a python-control StateSpace: same matrices, same
    DC-free response, the signal names with '.' written '_' (python-control refuses dots; the
    call failed on every scene before)."""
    pytest.importorskip("control")
    _, _, lm, _ = hub_plate_ci()
    sys_ = lm.to_control()
    assert sys_.ninputs == len(lm.inputs) and sys_.noutputs == len(lm.outputs)
    assert sys_.input_labels[0] == lm.inputs[0].replace(".", "_")
    s = 7.0j
    np.testing.assert_allclose(sys_(s), transfer_ss(lm, s), rtol=1e-12, atol=0)
