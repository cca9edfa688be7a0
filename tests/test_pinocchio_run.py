"""The same scenario through sadacs' rigid solver and through Pinocchio (independent dynamics,
kinematics and integrator): the same channel histories within the integration tolerance."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from reference.pinocchio_run import run_rigid
from sadacs.scenario import load_scenario
from sadacs.simulate import simulate

LIB = Path(__file__).resolve().parents[1] / "comparisons" / "scenarios"


@pytest.mark.parametrize("name", ["closed-loop-slew", "paper-tree-slew", "paper-chain4", "hub-plate"])
def test_rigid_histories_agree_with_pinocchio(name):
    sc = load_scenario(LIB / f"{name}.toml", ["solver.duration=4.0"], variant="ci")
    fast = simulate(sc, flexible=False)
    ref = run_rigid(sc, substeps=8)
    assert fast.columns == ref.columns
    scale = np.maximum(np.max(np.abs(ref.data), axis=0), 1e-3)
    err = np.max(np.abs(fast.data - ref.data), axis=0) / scale
    # RKMK4 at the sample step against Pinocchio's RK4 (2nd order on the attitude) at 1/8 of it
    assert np.all(err < 1e-6), dict(zip(fast.columns, err))
