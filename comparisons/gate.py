"""The CI validation gate: ``sadacs gate``.

For every scenario named in the thresholds file (``comparisons/gate_thresholds.toml``,
versioned with the code) the gate runs the fast solver and the reference at the scenario's CI
variant, computes the comparison metrics (comparisons/metrics.py) and checks

1. each metric against its absolute threshold (``checks``);
2. each metric against the committed baseline (``reports/gate_baseline.json``): an error may not
   grow beyond ``baseline * (1 + allowance_rel) + allowance_abs`` (accuracy regression);
3. the cost counters (steps, RB evaluations, eigensolutions, mode updates) against the
   baseline: they may not grow beyond ``counter_allowance_rel``. Wall time is never gated.

Every failure is one line naming the scenario, the column, the metric, the old and the new
value. ``--update-baseline`` rewrites the baseline from this run (a reviewed change).
"""
from __future__ import annotations

import fnmatch
import json
import tomllib
from pathlib import Path

from sadacs.scenario import load_scenario

from .compare import early_window, run_fast
from .metrics import compare_tables

ROOT = Path(__file__).resolve().parent
THRESHOLDS = ROOT / "gate_thresholds.toml"
BASELINE = ROOT.parent / "reports" / "gate_baseline.json"
COUNTERS = ("steps", "rhs_evals", "eigensolutions", "mode_updates")


def load_thresholds(path: Path = THRESHOLDS) -> dict:
    cfg = tomllib.loads(Path(path).read_text())
    if cfg.get("version") != 1:
        raise ValueError(f"{path}: version must be 1")
    return cfg


def evaluate(name: str, spec: dict, defaults: dict, overrides=(), reference_fn=None) -> dict:
    """Run one scenario; return its metrics per column and its counters."""
    if reference_fn is None:
        from reference.exudyn_run import run_reference as reference_fn
    path = ROOT / "scenarios" / f"{spec.get('file', name)}.toml"
    sc = load_scenario(path, list(overrides), spec.get("variant", defaults.get("variant", "ci")))
    fast = run_fast(sc, repeats=1)
    ref = reference_fn(sc, progress=False)
    rows = compare_tables(fast.result.to_frame(), ref.result.to_frame(), early_window(sc))
    return {"metrics": {r["column"]: {k: v for k, v in r.items() if k != "column"} for r in rows},
            "counters": {k: int(fast.result.counters.get(k, 0)) for k in COUNTERS}}


def check(name: str, spec: dict, defaults: dict, result: dict, baseline: dict | None) -> list[str]:
    """Failure messages of one scenario (empty: it passes)."""
    fails = []
    metrics = result["metrics"]
    for chk in spec.get("checks", []):
        cols = [c for c in metrics if fnmatch.fnmatch(c, chk["columns"])]
        if not cols:
            fails.append(f"{name}: no column matches {chk['columns']!r}")
        for c in cols:
            v = metrics[c][chk["metric"]]
            if not v <= chk["max"]:
                fails.append(f"{name}: {c}: {chk['metric']} = {v:.4g} exceeds its threshold {chk['max']:.4g}")
    if baseline is not None:
        rel = float(defaults.get("allowance_rel", 0.25))
        ab = float(defaults.get("allowance_abs", 1e-4))
        # regressions are checked on the gated (column, metric) pairs: the other columns' metrics
        # are recorded in the baseline for information; some are ratios of rounding noise (a
        # component that does not move) and differ between runs and platforms
        gated = [(chk["columns"], chk["metric"]) for chk in spec.get("checks", [])]
        for c, ms in baseline.get("metrics", {}).items():
            mets = {m for pat, m in gated if fnmatch.fnmatch(c, pat)}
            if not mets:
                continue
            if c not in metrics:
                fails.append(f"{name}: {c}: column missing (in the baseline)")
                continue
            for m, old in ms.items():
                if m not in mets:
                    continue
                new = metrics[c].get(m)
                if new is None or not new <= old * (1 + rel) + ab:
                    fails.append(f"{name}: {c}: {m} regressed: old {old:.4g}, new {new:.4g} "
                                 f"(allowed {old * (1 + rel) + ab:.4g})")
        crel = float(defaults.get("counter_allowance_rel", 0.0))
        for k, old in baseline.get("counters", {}).items():
            new = result["counters"].get(k, 0)
            if new > old * (1 + crel):
                fails.append(f"{name}: counter {k} regressed: old {old}, new {new}")
    return fails


def run_gate(scenarios=None, overrides=(), thresholds: Path = THRESHOLDS, baseline_path: Path = BASELINE,
             update_baseline: bool = False, reference_fn=None, log=print) -> int:
    cfg = load_thresholds(thresholds)
    defaults = cfg.get("defaults", {})
    specs = cfg.get("scenarios", {})
    names = list(scenarios) if scenarios else list(specs)
    unknown = [n for n in names if n not in specs]
    if unknown:
        log(f"gate: unknown scenario(s) {unknown} (in {thresholds}: {sorted(specs)})")
        return 2
    baseline = json.loads(Path(baseline_path).read_text()) if Path(baseline_path).exists() else {}
    results, fails = {}, []
    for n in names:
        log(f"gate: {n} ...")
        results[n] = evaluate(n, specs[n], defaults, overrides, reference_fn)
        f = check(n, specs[n], defaults, results[n], None if update_baseline else baseline.get(n))
        fails += f
        log(f"gate: {n}: {'PASS' if not f else 'FAIL'}")
    for f in fails:
        log(f"gate: FAIL {f}")
    if update_baseline and not fails:
        merged = dict(baseline)
        merged.update(results)
        Path(baseline_path).parent.mkdir(parents=True, exist_ok=True)
        Path(baseline_path).write_text(json.dumps(merged, indent=1, sort_keys=True, default=float) + "\n")
        log(f"gate: baseline written to {baseline_path}")
    return 1 if fails else 0
