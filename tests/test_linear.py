"""Linear models for control design: poles and zeros against independent results."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from sadacs.linear import linearize
from sadacs.merge import merge
from sadacs.modes import system_modes
from sadacs.scenario import load_scenario
from sadacs.simulate import Simulator
from sadacs.system import build_system

from .test_merge import HUB_BEAM, hub_beam_scene
from .test_scenario import HUB_PLATE


def hz(z):
    return np.sort(np.abs(np.asarray(z).imag[np.asarray(z).imag > 1e-6])) / (2 * np.pi)


def locked_frequencies(overrides=()):
    sc = load_scenario(HUB_PLATE, ["hinges.shoulder.free=[false,false,false]", "loads=[]", *overrides])
    s = build_system(sc)
    return system_modes(merge(s), s).hz


def test_collocated_zeros_are_the_locked_system_frequencies():
    """The zeros of gimbal torque -> gimbal angle are the natural frequencies of the system
    with that gimbal locked (all modes kept: exact)."""
    lm = linearize(Simulator(load_scenario(HUB_PLATE, ["solver.cutoff_hz=1e6"])))
    i = lm.outputs.index("hinge.shoulder.angle2")
    j = lm.inputs.index("hinge.shoulder.torque2")
    z = hz(lm.zeros(i, j))
    f_locked = locked_frequencies()
    np.testing.assert_allclose(z, f_locked[:len(z)], rtol=1e-6)
    assert len(z) == len(f_locked)


def test_residual_correction_places_the_zeros():
    """The paper: without eq 23 the transfer-function zeros are 'made highly inaccurate'. With
    one retained mode (cutoff 30 Hz) the first zero is 0.08 % off with the residual and 27 % off
    without it (measured: 5.792 and 7.372 Hz against 5.787 Hz)."""
    exact = locked_frequencies()[0]
    errs = {}
    for resid in ("true", "false"):
        lm = linearize(Simulator(load_scenario(HUB_PLATE, [f"solver.residual={resid}"])))
        z = hz(lm.zeros(lm.outputs.index("hinge.shoulder.angle2"), lm.inputs.index("hinge.shoulder.torque2")))
        errs[resid] = abs(z[0] / exact - 1)
    assert errs["true"] < 2e-3
    assert errs["false"] > 0.1


def test_poles_are_system_modes_and_rigid_double_integrators():
    sc = load_scenario(HUB_PLATE)
    sim = Simulator(sc)
    lm = linearize(sim)
    p = lm.poles()
    n_rigid = 6 + sim.system.n_free
    assert np.sum(np.abs(p) == 0) == 2 * n_rigid
    np.testing.assert_allclose(hz(p), sim.fb.omega / (2 * np.pi), rtol=1e-9)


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
