"""The CI validation gate: ``sadacs gate``.

For every scenario named in the thresholds file (``comparisons/gate_thresholds.toml``,
versioned with the code) the gate runs the fast solver, the scene's rigid-only response and the
truth at the scenario's CI variant: the Exudyn reference at ``reference.step`` (or, for
``truth = "beam"``, the geometrically exact beam of the spin-up case, where the floating-frame
reference is known to diverge). It computes the comparison metrics (comparisons/metrics.py:
flexible-part metrics normalised by the flexible excursion) and checks

1. that every run is alive (comparisons/health.py): a diverged or truncated run fails;
2. each gated (column pattern, metric) against its absolute limit (``checks``); a gated column
   whose flexible part (or total motion, for total metrics) is below the noise floor fails too:
   it cannot measure anything;
3. that the truth can measure the limit: its own error on each gated column, estimated from the
   same reference at half the step (``2 |y(h) - y(h/2)|``: valid for any order >= 1; the
   sampled-control scenes converge at first order, the reference's held torques lagging by O(h)),
   is at most a third of the limit;
4. each gated metric against the committed baseline (``reports/gate_baseline.json``): an error
   may not grow beyond ``baseline * (1 + allowance_rel) + allowance_abs``;
4b. the fast solver's output itself against the committed baseline output
   (``reports/gate_baseline/<scenario>.npz``): on every column with flexible signal the change,
   ``flex_nrms`` of the new output against the old, may not exceed ``output_tolerance`` (1 % of
   the flexible excursion). Against the reference a gate can only catch a change larger than the
   method's own error; against its own baseline it catches any change of the physics (a mutant
   that moves a channel by 8 % where the method's error is 49 % is caught here);
5. the cost counters (steps, RB evaluations, eigensolutions, mode updates) against the
   baseline: they may not grow beyond ``counter_allowance_rel``. Wall time is never gated.

Every failure is one line naming the scenario, the column, the metric, the old and the new
value. ``--update-baseline`` rewrites the baseline from this run (a reviewed change).

**Mutation testing** (``sadacs gate --mutants``, and tests/test_gate.py): a gate is only real if
it fails on a broken solver. ``MUTANTS`` switch off one part of the method each (the flexible
solution, eq 23, mode updates, half the retained modes); every mutant that changes the physics
of a scenario must make the gate fail on it, naming scenario, column and metric. The table
(scenario x mutant: caught / not applicable / MISSED) is written to ``reports/gate.md``.
"""
from __future__ import annotations

import fnmatch
import json
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd

from sadacs.scenario import load_scenario

from .compare import _retained, early_window, rigid_response, run_fast
from .health import check_run
from .metrics import compare_tables, scene_size

ROOT = Path(__file__).resolve().parent
THRESHOLDS = ROOT / "gate_thresholds.toml"
BASELINE = ROOT.parent / "reports" / "gate_baseline.json"
GATE_REPORT = ROOT.parent / "reports" / "gate.md"
OUTPUTS = ROOT.parent / "reports" / "gate_baseline"
COUNTERS = ("steps", "rhs_evals", "eigensolutions", "mode_updates", "retained_modes")
#: counters that must equal the baseline's: another number of mode updates is another solution
#: (a threshold or trigger changed: paper-tree-slew at 15 deg had its worst column at 0.436, as
#: without the flexible part, and passed every absolute limit), fewer retained modes another model
#: (paper-chain4 at a 1 Hz cutoff, 0 of 52 modes, left the gated metrics unchanged); the others
#: may fall (a cache, fewer steps) but not grow
EXACT_COUNTERS = ("mode_updates", "retained_modes")
REF_MARGIN = 3.0


def load_thresholds(path: Path = THRESHOLDS) -> dict:
    cfg = tomllib.loads(Path(path).read_text())
    if cfg.get("version") != 2:
        raise ValueError(f"{path}: version must be 2")
    return cfg


def _truth(sc, spec: dict, reference_fn, cache_dir=None):
    """(truth table, truth at half the step or None, causes)."""
    if spec.get("truth") == "beam":
        from reference.beam_truth import spin_up_truth_for
        return (spin_up_truth_for(sc, step=2e-3, cache_dir=cache_dir),
                spin_up_truth_for(sc, step=1e-3, cache_dir=cache_dir), [])
    if reference_fn is None:
        from reference.exudyn_run import run_reference as reference_fn
    h = sc.reference.step if sc.reference.step != "auto" else sc.solver.step / 4
    try:
        a = reference_fn(sc, step=h, progress=False, cache_dir=cache_dir).result.to_frame()
        b = reference_fn(sc, step=h / 2, progress=False, cache_dir=cache_dir).result.to_frame()
    except RuntimeError as e:
        return None, None, [f"reference failed: {e}"]
    return a, b, []


def evaluate(name: str, spec: dict, defaults: dict, overrides=(), reference_fn=None, cache_dir=None,
             outputs_dir=None) -> dict:
    """Run one scenario; return its metrics per column, its counters, the truth's error per
    column (``ref_error``), the causes of a dead run (``failed``), the fast solver's table
    (``fast_df``) and its change against the baseline output in ``outputs_dir`` per column
    (``output_drift``, flex_nrms; None without a baseline output)."""
    path = ROOT / "scenarios" / f"{spec.get('file', name)}.toml"
    sc = load_scenario(path, list(overrides), spec.get("variant", defaults.get("variant", "ci")))
    ew = early_window(sc)
    rigid_df, system = rigid_response(sc, cache_dir)
    failed = []
    try:
        fast = run_fast(sc, repeats=1, cache_dir=cache_dir)
    except RuntimeError as e:
        return {"metrics": {}, "counters": {}, "ref_error": {}, "failed": [f"sadacs failed: {e}"]}
    fast_df = fast.result.to_frame()
    size = scene_size(system)
    failed += check_run(fast_df, sc, system, rigid_df, "sadacs")
    truth, half, causes = _truth(sc, spec, reference_fn, cache_dir)
    failed += causes
    if truth is None:
        return {"metrics": {}, "counters": {}, "ref_error": {}, "failed": failed}
    if spec.get("truth") != "beam":
        failed += check_run(truth, sc, system, rigid_df, "reference")
    cols = [c for c in truth.columns if c != "t" and c in fast_df.columns]
    rows = compare_tables(fast_df, truth, ew, columns=cols, rigid_df=rigid_df, size=size)
    d = {r["column"]: r for r in compare_tables(truth, half, ew, columns=cols, rigid_df=rigid_df, size=size)}
    keys = [k for k in rows[0] if k not in ("column", "quantity")] if rows else []
    ref_error = {c: {m: 2.0 * d[c][m] for m in ("flex_nrms", "flex_peak", "flex_early", "nrms", "peak",
                                                       "early", "first_half")} for c in d}
    if outputs_dir is not None and (Path(outputs_dir) / f"{name}.npz").exists():
        with np.load(Path(outputs_dir) / f"{name}.npz", allow_pickle=False) as z:
            old = pd.DataFrame(z["data"], columns=[str(c) for c in z["columns"]])
            old.insert(0, "t", z["t"])
        common = [c for c in cols if c in old.columns]
        drift = {r["column"]: r["flex_nrms"] for r in compare_tables(fast_df, old, ew, columns=common,
                                                                      rigid_df=rigid_df, size=size)}
    else:
        drift = None
    return {"metrics": {r["column"]: {k: r[k] for k in keys} for r in rows},
            "counters": {k: int(fast.result.counters.get(k, 0)) for k in COUNTERS},
            "ref_error": ref_error, "failed": failed, "output_drift": drift, "fast_df": fast_df}


def check(name: str, spec: dict, defaults: dict, result: dict, baseline: dict | None) -> list[str]:
    """Failure messages of one scenario (empty: it passes)."""
    fails = [f"{name}: {c}" for c in result.get("failed", [])]
    metrics = result["metrics"]
    for chk in spec.get("checks", []):
        cols = [c for c in metrics if fnmatch.fnmatch(c, chk["columns"])]
        if not cols and not fails:
            fails.append(f"{name}: no column matches {chk['columns']!r}")
        m = chk["metric"]
        sig = "flex_signal" if m.startswith("flex_") else "signal"
        for c in cols:
            if not metrics[c][sig]:
                fails.append(f"{name}: {c}: {m}: the column has no {'flexible ' if sig == 'flex_signal' else ''}"
                             f"signal (below the noise floor): a gate on it measures nothing")
                continue
            v = metrics[c][m]
            if not v <= chk["max"]:
                fails.append(f"{name}: {c}: {m} = {v:.4g} exceeds its threshold {chk['max']:.4g}")
            re = result.get("ref_error", {}).get(c, {}).get(m)
            if re is not None and not re <= chk["max"] / REF_MARGIN:
                fails.append(f"{name}: {c}: {m}: the truth's own error {re:.3g} is above a third of the "
                             f"threshold {chk['max']:.4g}: refine reference.step of the gated variant")
    if baseline is not None:
        rel = float(defaults.get("allowance_rel", 0.25))
        ab = float(defaults.get("allowance_abs", 1e-4))
        # regressions are checked on the gated (column, metric) pairs only: the other metrics are
        # recorded for information (some are ratios of rounding noise and differ between runs)
        gated = [(chk["columns"], chk["metric"]) for chk in spec.get("checks", [])]
        for c, ms in baseline.get("metrics", {}).items():
            mets = {m for pat, m in gated if fnmatch.fnmatch(c, pat)}
            if not mets:
                continue
            if c not in metrics:
                if not result.get("failed"):
                    fails.append(f"{name}: {c}: column missing (in the baseline)")
                continue
            for m, old in ms.items():
                if m not in mets:
                    continue
                new = metrics[c].get(m)
                if new is None or not new <= old * (1 + rel) + ab:
                    fails.append(f"{name}: {c}: {m} regressed: old {old:.4g}, new {new:.4g} "
                                 f"(allowed {old * (1 + rel) + ab:.4g})")
        tol = float(defaults.get("output_tolerance", 0.01))
        for c, v in (result.get("output_drift") or {}).items():
            if metrics.get(c, {}).get("flex_signal") and not v <= tol:
                fails.append(f"{name}: {c}: flex_nrms against the baseline output = {v:.4g} exceeds "
                             f"{tol:g}: the fast solver's output changed")
        crel = float(defaults.get("counter_allowance_rel", 0.0))
        for k, old in baseline.get("counters", {}).items():
            new = result["counters"].get(k, 0)
            if k in EXACT_COUNTERS and new != old:
                fails.append(f"{name}: counter {k} changed: old {old}, new {new} (another solution: review it, "
                             f"then --update-baseline)")
            elif new > old * (1 + crel):
                fails.append(f"{name}: counter {k} regressed: old {old}, new {new}")
    return fails


def run_gate(scenarios=None, overrides=(), thresholds: Path = THRESHOLDS, baseline_path: Path = BASELINE,
             update_baseline: bool = False, reference_fn=None, log=print, cache_dir=None,
             outputs_dir=None) -> int:
    """The gate (module docstring); 0 when it passes. ``outputs_dir``: the baseline outputs
    (default ``<baseline file's folder>/gate_baseline``)."""
    outputs_dir = Path(baseline_path).parent / "gate_baseline" if outputs_dir is None else Path(outputs_dir)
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
        results[n] = evaluate(n, specs[n], defaults, overrides, reference_fn, cache_dir,
                              None if update_baseline else outputs_dir)
        f = check(n, specs[n], defaults, results[n], None if update_baseline else baseline.get(n))
        fails += f
        log(f"gate: {n}: {'PASS' if not f else 'FAIL'}")
    for f in fails:
        log(f"gate: FAIL {f}")
    if update_baseline and not fails:
        merged = dict(baseline)
        merged.update({n: {k: r[k] for k in ("metrics", "counters")} for n, r in results.items()})
        Path(baseline_path).parent.mkdir(parents=True, exist_ok=True)
        Path(baseline_path).write_text(json.dumps(merged, indent=1, sort_keys=True, default=float) + "\n")
        outputs_dir.mkdir(parents=True, exist_ok=True)
        for n, r in results.items():
            df = r["fast_df"]
            tmp = outputs_dir / f"{n}.part.npz"
            np.savez_compressed(tmp, t=df["t"].to_numpy(), columns=np.array([c for c in df.columns if c != "t"]),
                                data=df.drop(columns="t").to_numpy())
            tmp.replace(outputs_dir / f"{n}.npz")
        log(f"gate: baseline written to {baseline_path}")
    return 1 if fails else 0


# ---------------------------------------------------------------------------------------------
# mutation testing of the gate
# ---------------------------------------------------------------------------------------------

MUTANT_EFFECT = 0.05


def _applicable(name: str, spec: dict, defaults: dict, cache_dir=None) -> dict[str, tuple]:
    """Per mutant: (overrides, effect). A mutant is a candidate where the scene uses that part
    (flexible bodies; truncated modes for eq 23; more than one retained mode; mode updates in the
    run), and applicable where it changes the physics: its fast-solver output differs from the
    unmutated one by more than ``MUTANT_EFFECT`` (5 %) of the flexible excursion on some column
    with flexible signal (``effect``: that largest flex_nrms difference). A mutant that changes
    nothing (e.g. mode updates of a planar hinge on a hub whose inertia the rotation does not
    change) cannot and need not be caught. Overrides None: not applicable."""
    from sadacs.simulate import Simulator

    from .metrics import measured
    path = ROOT / "scenarios" / f"{spec.get('file', name)}.toml"
    variant = spec.get("variant", defaults.get("variant", "ci"))
    sc = load_scenario(path, [], variant)
    retained, total = _retained(sc, cache_dir)
    base = Simulator(sc, cache_dir).run(progress=False) if total else None
    cands = {
        "flexible part off": ["solver.flexible=false"] if total else None,
        "eq 23 off": ["solver.residual=false"] if total and sc.solver.residual and retained < total else None,
        "no mode updates": ["solver.mode_updates=false"] if base is not None and base.counters.get("mode_updates", 0) else None,
        "half the modes": [f"solver.retained_modes={retained // 2}"] if retained > 1 else None,
        "inertial loads off": ["solver.inertial_loads=false"] if sc.solver.inertial_loads else None,
    }
    out = {}
    if base is None:
        return {k: (None, 0.0) for k in cands}
    rigid_df, rigid_system = rigid_response(sc, cache_dir)
    base_df = base.to_frame()
    size = scene_size(rigid_system)
    ew = early_window(sc)
    for k, ovr in cands.items():
        if ovr is None:
            out[k] = (None, 0.0)
            continue
        m = Simulator(load_scenario(path, ovr, variant), cache_dir).run(progress=False).to_frame()
        rows = measured(compare_tables(m, base_df, ew, rigid_df=rigid_df, size=size), True)
        effect = max((r["flex_nrms"] for r in rows), default=0.0)
        out[k] = (ovr if effect > MUTANT_EFFECT else None, effect)
    return out


MUTANTS = ("flexible part off", "eq 23 off", "no mode updates", "half the modes", "inertial loads off")


def run_mutants(scenarios=None, thresholds: Path = THRESHOLDS, baseline_path: Path = BASELINE,
                report: Path | None = GATE_REPORT, reference_fn=None, log=print, cache_dir=None) -> dict:
    """Run the gate on every applicable mutant of every gated scenario; returns
    {scenario: {mutant: ("caught" | "MISSED" | "not applicable", first failure line)}} and writes
    the table to ``report``. The unmutated gate is run first and must pass."""
    cfg = load_thresholds(thresholds)
    defaults, specs = cfg.get("defaults", {}), cfg.get("scenarios", {})
    names = list(scenarios) if scenarios else list(specs)
    table: dict = {}
    for n in names:
        lines: list[str] = []
        rc = run_gate([n], (), thresholds, baseline_path, reference_fn=reference_fn, log=lines.append,
                      cache_dir=cache_dir)
        table[n] = {"unmutated": ("pass" if rc == 0 else "FAIL", next((m for m in lines if "FAIL " in m), ""))}
        for mut, (ovr, effect) in _applicable(n, specs[n], defaults, cache_dir).items():
            if ovr is None:
                table[n][mut] = ("not applicable" + (f" (effect {effect:.2g})" if effect else ""), "")
                continue
            lines = []
            rc = run_gate([n], ovr, thresholds, baseline_path, reference_fn=reference_fn, log=lines.append,
                          cache_dir=cache_dir)
            first = next((m.replace("gate: FAIL ", "") for m in lines if m.startswith("gate: FAIL ")), "")
            table[n][mut] = ("caught" if rc != 0 else "MISSED", first)
            log(f"gate mutants: {n}: {mut} ({' '.join(ovr)}): {table[n][mut][0]}")
    if report is not None:
        out = ["# Gate mutation table", "",
               "Generated by `sadacs gate --mutants`; do not edit. Each mutant switches off one part of the "
               "method (`--set` overrides of the fast solver); the gate must fail on every mutant that changes "
               "the physics of a scenario. 'not applicable': the scene does not use that part (no truncated "
               "modes, no mode update, one retained mode) or the mutant changes the fast solver's output by "
               f"at most {MUTANT_EFFECT:g} of the flexible excursion (the effect is given). The cell gives the "
               "first failure the gate named.", "",
               "| scenario | unmutated | " + " | ".join(MUTANTS) + " |", "|---|---|" + "---|" * len(MUTANTS)]
        for n, row in table.items():
            cells = [row["unmutated"][0]]
            for mut in MUTANTS:
                v, first = row[mut]
                cells.append(v + (f": `{first[:110]}`" if first else ""))
            out.append(f"| {n} | " + " | ".join(cells) + " |")
        Path(report).parent.mkdir(parents=True, exist_ok=True)
        Path(report).write_text("\n".join(out) + "\n")
    return table
