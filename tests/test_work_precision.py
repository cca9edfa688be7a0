"""The reading of work-precision fronts (comparisons.work_precision): Pareto fronts keep exactly
the undominated runs, and a matched-accuracy speedup is the ratio of the two codes' least times
to reach an error level both reach."""
from __future__ import annotations

import numpy as np
import pytest

from comparisons.work_precision import _front_below, pareto, speedups, time_at


def pts(*pairs):
    return [{"error": e, "wall_s": t} for e, t in pairs]


def test_pareto_front_keeps_the_undominated_runs_in_time_order():
    runs = pts((0.3, 1.0), (0.1, 2.0), (0.2, 3.0), (0.05, 4.0), (0.05, 5.0), (np.nan, 0.1))
    front = pareto(runs)
    assert [(p["error"], p["wall_s"]) for p in front] == [(0.3, 1.0), (0.1, 2.0), (0.05, 4.0)]
    # every run is dominated by (or is) a front point
    for r in runs:
        if np.isfinite(r["error"]):
            assert any(p["error"] <= r["error"] and p["wall_s"] <= r["wall_s"] for p in front)


def test_matched_accuracy_speedup_is_the_ratio_of_least_times_at_each_level():
    fast = pareto(pts((0.2, 0.01), (0.05, 0.04), (0.01, 0.2)))
    ref = pareto(pts((0.1, 1.0), (0.02, 4.0), (0.005, 20.0)))
    sp = speedups(fast, ref, n_levels=4)
    levels = [s["error_level"] for s in sp]
    assert levels[0] == pytest.approx(0.01) and levels[-1] == pytest.approx(0.1)   # both reach these
    for s in sp:
        assert s["speedup"] == pytest.approx(time_at(ref, s["error_level"]) / time_at(fast, s["error_level"]))
    assert sp[0]["speedup"] == pytest.approx(20.0 / 0.2)
    assert _front_below(fast, ref) is True
    # a fast solver slower than the reference somewhere is not below it, and its speedup there is < 1
    slow = pareto(pts((0.2, 0.01), (0.02, 10.0)))
    assert _front_below(slow, ref) is False
    assert min(s["speedup"] for s in speedups(slow, ref)) < 1


def test_fronts_without_overlap_are_matched_at_the_less_accurate_code_s_best():
    """Every reference configuration more accurate than the fast solver's best: the only level
    both reach is the fast solver's best error, matched by the reference's fastest run."""
    fast = pareto(pts((0.12, 0.03), (0.3, 0.02)))
    ref = pareto(pts((0.03, 0.28), (0.016, 0.8)))
    sp = speedups(fast, ref)
    assert len(sp) == 1 and sp[0]["error_level"] == pytest.approx(0.12)
    assert sp[0]["speedup"] == pytest.approx(0.28 / 0.03)


def test_a_front_is_not_below_where_the_other_is_faster_between_its_own_points():
    """The reference reaches 0.5 in 5 s where the fast solver needs its 10 s point: not below,
    although at each of the fast front's own errors (1.0, 0.1) the reference is slower."""
    fast = pareto(pts((1.0, 1.0), (0.1, 10.0)))
    ref = pareto(pts((0.5, 5.0), (0.05, 100.0)))
    assert _front_below(fast, ref) is False
    assert min(s["speedup"] for s in speedups(fast, ref)) == pytest.approx(0.5)


def test_within_the_error_bar_errors_closer_than_it_are_equal_for_both_codes():
    """Two fast settings 2e-4 apart with a truth error bar of 0.02: strictly, the lowest level is
    reached only by the slow one (0.18 at 0.05 s); within the error bar both reach it, and so does
    the reference's 0.19 run, so the reading is the two codes' fastest runs within the bar."""
    fast = pareto(pts((0.1802, 0.015), (0.1800, 0.05)))
    ref = pareto(pts((0.19, 0.6), (0.165, 0.9), (0.03, 2.0)))
    strict = speedups(fast, ref)
    assert strict[0]["error_level"] == pytest.approx(0.18)
    assert strict[0]["speedup"] == pytest.approx(0.9 / 0.05)
    res = speedups(fast, ref, resolution=0.02)
    assert res[0]["speedup_resolved"] == pytest.approx(0.6 / 0.015)
    assert res[0]["speedup"] == pytest.approx(strict[0]["speedup"])     # the strict reading unchanged
    # no resolution: the two readings agree
    assert all(s["speedup_resolved"] == s["speedup"] for s in speedups(fast, ref))
    # the levels are the strict reading's whatever the resolution
    assert [x["error_level"] for x in speedups(fast, ref, resolution=0.02)] == \
        [x["error_level"] for x in speedups(fast, ref)]


def test_the_reference_grid_lists_the_steps_the_reference_runs_at():
    """The reference integrates a whole number of steps per sample (``solver.step / ceil(solver.step
    / step)``): the grid lists those steps, each once (hub-plate's 4 ms request ran at 2.5 ms, and
    paper-tree-slew's 8 ms and 5 ms requests were one run listed twice)."""
    from types import SimpleNamespace

    from comparisons.work_precision import _ref_grid
    sc = SimpleNamespace(solver=SimpleNamespace(step=0.01))
    grid = list(_ref_grid(sc, [2e-3, 1e-3, 5e-4], quick=False))
    steps = sorted({g["step"] for g in grid}, reverse=True)
    # requested 10, 5, 8, 4, 2, 1 ms: 8 ms runs at 5 ms (two per sample), 4 ms at 3.33 ms (three);
    # and 80, 40, 20 ms, one step per sample of that length
    assert steps == pytest.approx([0.08, 0.04, 0.02, 0.01, 0.005, 0.01 / 3, 0.002, 0.001])
    for g in grid:
        assert g["sample"] == pytest.approx(max(g["step"], 0.01))
        assert abs(g["sample"] / g["step"] - round(g["sample"] / g["step"])) < 1e-9   # whole steps per sample
    assert max(g["step"] for g in _ref_grid(sc, [2e-3, 1e-3, 5e-4], quick=True)) == pytest.approx(0.01)
    # the loose Newton tolerance at the steps next to the sample period, not at the coarsest
    for tol in (1e-5, 1e-3):
        assert sorted(g["step"] for g in grid if g["relative_tolerance"] == tol) == pytest.approx([0.01, 0.02])
    assert len(grid) == len({(g["step"], g["spectral_radius"], g["relative_tolerance"]) for g in grid})
