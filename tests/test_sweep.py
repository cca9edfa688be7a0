"""sadacs sweep: the Cartesian product of varied keys, validated before any run."""
from __future__ import annotations

import pytest

from sadacs.scenario import ScenarioError
from sadacs.sweep import parse_vary, sweep

from .test_scenario import HUB_PLATE


def test_sweep_runs_every_point_and_summarises():
    df = sweep(HUB_PLATE, parse_vary(["solver.cutoff_hz=[10.0, 60.0]", "solver.residual=[true, false]"]),
               ["solver.duration=0.5"], "ci", progress=False)
    assert len(df) == 4 and set(df["status"]) == {"ok"}
    # the rigid angle does not depend on the flexible settings; the sensor deflection does
    assert df["hinge.shoulder.rigid2.final"].nunique() == 1
    assert df["sensor.panel.tip.disp.z.max"].nunique() > 1


def test_bad_point_refuses_the_whole_sweep_before_running():
    with pytest.raises(ScenarioError, match="solver.cutof"):
        sweep(HUB_PLATE, parse_vary(["solver.cutof=[1, 2]"]), [], "ci", progress=False)
    with pytest.raises(ScenarioError, match="TOML array"):
        parse_vary(["solver.cutoff_hz=[1,"])
