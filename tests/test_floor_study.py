"""The floor study's scalings and diagnostics (comparisons.floor_study): the time scaling keeps
the drive's angle (a bang-bang of peak P over T turns a rigid hinge by ~P T^2: P / s^2 over s T
is the same angle), the amplitude scales it, and the late-drift removal takes out exactly a
difference of straight lines after the drive and nothing before it."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from comparisons.floor_study import cases, drive, exponents, late_drift
from sadacs.scenario import load_scenario
from sadacs.simulate import Simulator

LIB = Path(__file__).resolve().parents[1] / "comparisons" / "scenarios"


def test_time_scaling_keeps_the_angle_and_amplitude_scales_it():
    path = LIB / "hub-plate.toml"
    sc = load_scenario(path, ["solver.duration=2.0"], "ci")
    final = {}
    for label, a, s, sets in cases(sc):
        if label.startswith("settings"):
            continue
        r = Simulator(load_scenario(path, ["solver.duration=2.0", *sets], "ci"), flexible=False).run(progress=False)
        final[(a, s)] = r.column("hinge.shoulder.angle2")[int(round(1.5 * s / sc.solver.step))]
    base = final[(1.0, 1.0)]
    # the rigid hinge angle at the same scaled time: the same for s = 2 (rigid dynamics under a
    # load scaled by 1/s^2 is the same motion in time scaled by s, exactly), a times it for
    # amplitude a to first order (measured 0.45 % off at a = 1/2: the hinge is off the hub's centre)
    assert final[(1.0, 2.0)] == pytest.approx(base, rel=1e-9)
    assert final[(0.5, 1.0)] == pytest.approx(0.5 * base, rel=0.01)
    assert final[(0.5, 1.0)] != pytest.approx(0.5 * base, rel=1e-4)
    d = drive(sc)
    assert d["amp_power"] == -2.0 and d["amp_key"] == "loads.drive.profile.peak"
    slew = drive(load_scenario(LIB / "paper-tree-slew.toml", [], "ci"))
    assert slew["amp_power"] == 0.0 and slew["amp_key"].endswith("command.angle")


def test_late_drift_removes_a_difference_of_lines_after_the_drive_only():
    t = np.linspace(0.0, 10.0, 1001)
    osc = 1e-4 * np.sin(7 * t)
    rigid = pd.DataFrame({"t": t, "c": 0.0 * t})
    t_end = 4.0
    truth = pd.DataFrame({"t": t, "c": osc + np.where(t >= t_end, 2e-4 * (t - t_end), 0.0)})
    fast = pd.DataFrame({"t": t, "c": osc})
    out = late_drift(truth, fast, rigid, "c", t_end)
    assert out["truth_drift_per_s"] == pytest.approx(2e-4, rel=0.05)
    assert abs(out["fast_drift_per_s"]) < 1e-5
    assert out["error_without_drift"] < 0.02
    # an error before the drive is not a drift: exactly it stays, and only the line difference
    # after the drive is taken out (a removal extended backwards would change it)
    offset = np.where(t < t_end, 5e-4, 0.0)
    fast2 = pd.DataFrame({"t": t, "c": osc + offset})
    out2 = late_drift(truth, fast2, rigid, "c", t_end)
    expected = np.sqrt(np.mean(offset ** 2)) / np.abs(truth["c"]).max()
    assert out2["error_without_drift"] == pytest.approx(expected, rel=0.03)
    assert np.all(out2["line_difference"][t < t_end] == 0.0)
    with pytest.raises(ValueError, match="time grid"):
        late_drift(truth, fast2.iloc[::2], rigid, "c", t_end)


def test_exponents_are_log_ratios():
    df = pd.DataFrame({"case": ["amplitude 1", "amplitude 0.5", "amplitude 0.25", "amplitude 0.0625", "time scale 2"],
                       "error": [0.4, 0.1, 0.05, 0.05, 0.4]})
    e = exponents(df.assign(other=2 * df["error"]), "error")
    assert exponents(df.assign(other=2 * df["error"]), "other") == pytest.approx(e)
    assert e["amplitude 1 : 0.5"] == pytest.approx(2.0)
    assert e["amplitude 0.5 : 0.25"] == pytest.approx(1.0)
    assert e["amplitude 0.25 : 0.0625"] == pytest.approx(0.0, abs=1e-12)
    assert e["time scale 2 : 1"] == pytest.approx(0.0, abs=1e-12)
