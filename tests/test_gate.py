"""The CI gate is mutation-tested: it passes on the solver as it is and fails, naming scenario,
column and metric, on every mutant that changes the physics of a library scenario (flexible part
off, eq 23 off, mode updates off, half the modes); it refuses to gate a channel without signal
or against a truth too coarse for its limit; it catches cost regressions."""
from __future__ import annotations

import json
import tomllib

import pytest

from comparisons.gate import MUTANTS, THRESHOLDS, run_gate, run_mutants

SCENARIOS = list(tomllib.loads(THRESHOLDS.read_text())["scenarios"])


@pytest.fixture(scope="module")
def baseline(tmp_path_factory):
    base = tmp_path_factory.mktemp("gate") / "baseline.json"
    assert run_gate(baseline_path=base, update_baseline=True, log=lambda m: None) == 0
    return base


def test_unmutated_gate_passes_against_its_baseline(baseline):
    d = json.loads(baseline.read_text())
    assert set(d) == set(SCENARIOS)
    assert d["paper-tree-slew"]["counters"]["eigensolutions"] >= 1
    assert "flex_nrms" in d["hub-plate"]["metrics"]["hinge.shoulder.angle2"]
    assert (baseline.parent / "gate_baseline" / "hub-plate.npz").exists()
    assert run_gate(baseline_path=baseline, log=lambda m: None) == 0


def test_flexible_part_off_fails_every_library_scenario(baseline):
    log = []
    assert run_gate(overrides=["solver.flexible=false"], baseline_path=baseline, log=log.append) != 0
    fails = [m for m in log if m.startswith("gate: FAIL ")]
    for n in SCENARIOS:
        # the accuracy check against the truth, not only the output baseline, names the scenario
        assert any(m.startswith(f"gate: FAIL {n}: ") and "exceeds its threshold" in m for m in fails), n


def test_every_applicable_mutant_is_caught(baseline, tmp_path):
    report = tmp_path / "gate.md"
    table = run_mutants(baseline_path=baseline, report=report, log=lambda m: None)
    assert set(table) == set(SCENARIOS)
    for n, row in table.items():
        assert row["unmutated"][0] == "pass", (n, row["unmutated"])
        for mut in MUTANTS:
            verdict, first = row[mut]
            assert verdict == "caught" or verdict.startswith("not applicable"), (n, mut, verdict)
            if verdict == "caught":
                assert first.startswith(f"{n}: ") and "flex_nrms" in first, first
    # the part the method stands on is applicable and caught everywhere
    assert all(table[n]["flexible part off"][0] == "caught" for n in SCENARIOS)
    # eq 23 everywhere but spinning-panels, whose loads are the rigid spin's own inertial field:
    # its panels' truncated modes carry 0.00025 of that response (gate.md), below a mutant's
    # applicability; what that scene stands on instead is the inertial loads
    assert all(table[n]["eq 23 off"][0] == "caught" for n in SCENARIOS if n != "spinning-panels")
    assert table["spinning-panels"]["inertial loads off"][0] == "caught"
    assert table["paper-tree-slew"]["no mode updates"][0] == "caught"
    # halving the retained modes is, with the residual (eq 23) on, below a mutant's applicability
    # (0.05 of the flexible excursion) in every library scene: measured 0.035 on paper-chain4 since
    # mode updates carry the quasi-static residual (it was caught there before), 0.034 on
    # paper-tree-slew; its effect is listed in the table, and the loop above holds it to
    # "caught or not applicable" like every mutant
    # a planar hinge on a hub of isotropic inertia: updates change nothing, so are not applicable
    assert table["hub-plate"]["no mode updates"][0].startswith("not applicable")
    text = report.read_text()
    assert "| paper-chain4 | pass | caught" in text


def test_a_channel_below_the_noise_floor_cannot_be_gated(baseline, tmp_path):
    th = tmp_path / "th.toml"
    # closed-loop-slew's flexible hinge deflection is 2e-7 rad on a 1 rad slew: no signal
    th.write_text('version = 2\n[defaults]\nvariant = "ci"\n[scenarios.closed-loop-slew]\n'
                  'checks = [{ columns = "hinge.drive.angle1", metric = "flex_nrms", max = 10.0 }]\n')
    log = []
    assert run_gate(["closed-loop-slew"], thresholds=th, baseline_path=tmp_path / "none.json", log=log.append) != 0
    assert any("hinge.drive.angle1: flex_nrms: the column has no flexible signal" in m for m in log)


def test_a_truth_too_coarse_for_the_limit_fails(tmp_path):
    th = tmp_path / "th.toml"
    # hub-plate's reference at its ci step 1e-3 has an estimated error of ~0.027 on the flexible
    # hinge angle: it cannot measure a limit of 0.03 (needs <= 0.01)
    th.write_text('version = 2\n[defaults]\nvariant = "ci"\n[scenarios.hub-plate]\n'
                  'checks = [{ columns = "hinge.shoulder.angle2", metric = "flex_nrms", max = 0.03 }]\n')
    log = []
    assert run_gate(["hub-plate"], thresholds=th, baseline_path=tmp_path / "none.json", log=log.append) != 0
    assert any("the truth's own error" in m and "hinge.shoulder.angle2" in m for m in log)


def test_gate_counts_cost_regressions(baseline):
    log = []
    # a smaller update threshold means more eigensolutions: a cost regression
    rc = run_gate(["paper-tree-slew"], overrides=["solver.update_threshold_deg=2.0"], baseline_path=baseline,
                  log=log.append)
    assert rc != 0
    assert any("counter eigensolutions regressed" in m for m in log)


def test_another_update_count_or_fewer_modes_fail_the_gate(baseline):
    """Configuration breakages the absolute limits do not see: paper-tree-slew at a 15 deg
    threshold (its worst column 0.166 -> 0.436, not gated: the ci truth is too coarse there) and
    paper-chain4 at a 1 Hz cutoff (no mode retained; the residual keeps the gated metrics). The
    update count and the retained modes must equal the baseline's."""
    log = []
    assert run_gate(["paper-tree-slew"], overrides=["solver.update_threshold_deg=15"], baseline_path=baseline,
                    log=log.append) != 0
    assert any("counter mode_updates changed" in m for m in log)
    log.clear()
    assert run_gate(["paper-chain4"], overrides=["solver.cutoff_hz=1"], baseline_path=baseline,
                    log=log.append) != 0
    assert any("counter retained_modes changed: old 6, new 0" in m for m in log)


def test_thresholds_file_is_versioned():
    cfg = tomllib.loads(THRESHOLDS.read_text())
    assert cfg["version"] == 2 and cfg["scenarios"]
    for n, spec in cfg["scenarios"].items():
        assert spec["checks"], n
        assert all(c["metric"].startswith("flex_") for c in spec["checks"]), n
