"""The CI gate passes on the solver as it is and fails, naming scenario, column, metric and
values, on a deliberately degraded one (residual correction off)."""
from __future__ import annotations

import json

from comparisons.gate import THRESHOLDS, run_gate


def test_gate_passes_then_catches_a_degraded_solver(tmp_path):
    base = tmp_path / "baseline.json"
    log = []
    assert run_gate(["paper-tree-slew"], baseline_path=base, update_baseline=True, log=log.append) == 0
    d = json.loads(base.read_text())
    assert "hinge.hinge_a.angle2" in d["paper-tree-slew"]["metrics"]
    assert d["paper-tree-slew"]["counters"]["eigensolutions"] >= 1
    log = []
    assert run_gate(["paper-tree-slew"], baseline_path=base, log=log.append) == 0
    log = []
    rc = run_gate(["paper-tree-slew"], overrides=["solver.residual=false"], baseline_path=base, log=log.append)
    assert rc != 0
    text = "\n".join(log)
    assert "paper-tree-slew: hinge.hinge_a.angle2: early" in text and "exceeds its threshold" in text
    assert "regressed: old" in text      # against the baseline too, with old and new values


def test_gate_counts_cost_regressions(tmp_path):
    base = tmp_path / "baseline.json"
    assert run_gate(["paper-tree-slew"], baseline_path=base, update_baseline=True, log=lambda m: None) == 0
    log = []
    # a smaller update threshold means more eigensolutions: a cost regression
    rc = run_gate(["paper-tree-slew"], overrides=["solver.update_threshold_deg=2.0"], baseline_path=base,
                  log=log.append)
    assert rc != 0
    assert any("counter eigensolutions regressed" in m for m in log)


def test_thresholds_file_is_versioned():
    import tomllib
    cfg = tomllib.loads(THRESHOLDS.read_text())
    assert cfg["version"] == 1 and cfg["scenarios"]
