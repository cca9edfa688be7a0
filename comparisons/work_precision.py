"""Work-precision fronts: run time against error for the fast solver and the Exudyn reference.

    python -m comparisons.work_precision comparisons/scenarios/hub-plate.toml --variant ci
    sadacs bench comparisons/scenarios/hub-plate.toml --variant ci        # the same

Both codes are run over a grid of their settings and every run is measured against one truth on
the flexible-part headline metric (``comparisons.metrics.headline`` of the flexible parts, as in
``sadacs compare``):

* **truth**: the reference refined three times from ``reference.step`` (h, h/2, h/4; Richardson
  error bar, ``comparisons.convergence.refine``); every error below is the headline error against
  the finest run **plus** that error bar, so no point claims more accuracy than the truth has;
* **fast solver**: ``solver.step`` x ``cutoff_hz`` x ``residual`` x ``update_threshold_deg``;
  wall time = ``Simulator(...)`` + ``run()`` with the reduction cache warm (what a user's second
  invocation costs: merge, eigensolutions, mode updates and the loop all included), median of
  ``--repeats`` (spread = max / min);
* **reference**: Exudyn's generalised-alpha at several steps, spectral radii and Newton
  tolerances (1e-8; 1e-5 and 1e-3 at the steps next to the sample period): the integrators this
  model admits. Its hinges are joints, i.e. algebraic constraints, and Exudyn's explicit solvers
  (RK44, ODE23, DOPRI5 with step control) are "in general only applicable for systems without
  constraints (i.e., no joints!)" (Exudyn docs, ExplicitSolvers.rst). Wall time = the run (scene
  build and integration) with Exudyn's component modes already computed (warm), median of
  ``--ref-repeats``; the first run's cold time (modes included) is kept too.

Outputs (``--out``, default ``reports/work-precision/<scenario>``): ``points.csv`` (every run: code,
settings, error, times), ``fronts.png`` (log-log error against warm wall time, both Pareto
fronts), ``report.md`` (the fronts, and the speedup at matched accuracy read off the two fronts at
error levels both reach: at each level, the fastest reference configuration with error <= the
level against the fastest fast-solver configuration with error <= the level).
"""
from __future__ import annotations

import argparse
import itertools
import json
import time
from pathlib import Path

import numpy as np

from reference.exudyn_settings import substeps
from sadacs.scenario import load_scenario
from sadacs.simulate import Simulator

from .compare import early_window, rigid_response
from .convergence import refine
from .metrics import scene_size


def pareto(points: list[dict], time_key: str = "wall_s") -> list[dict]:
    """The points no other point beats in both time and error, by increasing time."""
    front, best = [], np.inf
    for p in sorted(points, key=lambda p: (p[time_key], p["error"])):
        if np.isfinite(p["error"]) and p["error"] < best:
            front.append(p)
            best = p["error"]
    return front


def time_at(front: list[dict], level: float, time_key: str = "wall_s") -> float:
    """Least time of a front's points with error <= level (inf if none reaches it)."""
    ok = [p[time_key] for p in front if p["error"] <= level]
    return min(ok) if ok else np.inf


def speedups(fast_front, ref_front, n_levels: int = 6, time_key: str = "wall_s",
             resolution: float = 0.0) -> list[dict]:
    """Matched-accuracy speedups at error levels both fronts reach. A front reaches a level E
    when one of its points has error <= E, so the levels start at the larger of the two best
    errors; they run (log-spaced) up to the smaller of the two worst errors, or are that one level
    when the worst error of one front is below the other's best (every configuration of one code
    is more accurate than the other's best: then only the other's best can be matched).

    ``resolution`` (the truth's error bar): each level is also read with errors that differ by
    less than it taken as equal (a point reaches E when its error <= E + resolution, for both
    codes alike): ``*_resolved``. The strict reading ranks errors a thousandth of the error bar
    apart (two update thresholds whose histories differ by 2e-4 of the flexible excursion)."""
    if not fast_front or not ref_front:
        return []
    lo = max(min(p["error"] for p in fast_front), min(p["error"] for p in ref_front))
    hi = max(lo, min(max(p["error"] for p in fast_front), max(p["error"] for p in ref_front)))
    if not np.isfinite(lo):
        return []
    levels = np.geomspace(lo, hi, n_levels) if hi > lo * (1 + 1e-12) else np.array([lo])
    out = []
    for E in levels:
        tf, tr = time_at(fast_front, E, time_key), time_at(ref_front, E, time_key)
        tfr, trr = time_at(fast_front, E + resolution, time_key), time_at(ref_front, E + resolution, time_key)
        out.append({"error_level": float(E), "fast_s": tf, "reference_s": tr, "speedup": tr / tf,
                    "fast_s_resolved": tfr, "reference_s_resolved": trr, "speedup_resolved": trr / tfr})
    return out


def _fast_grid(sc, quick: bool):
    h, cut = sc.solver.step, sc.solver.cutoff_hz
    # up to 8 sample periods coarser: where the error is the method's floor, the cheapest way to
    # it may sample less often (the error is measured at the run's own samples, as for any step)
    steps = [2 * h, h, h / 2] if quick else [8 * h, 4 * h, 2 * h, h, h / 2, h / 4]
    cuts = [cut / 2, cut, 2 * cut] if cut else [None]
    rstep = sc.reference.step
    # update thresholds coarser than the default too: where the error is the method's floor (full
    # paper-tree-slew: 0.527 at every setting), the cheapest way to it has the fewest updates
    thresholds = (5.0, 1.0) if quick else (40.0, 20.0, 10.0, 5.0, 1.0)
    for st, c, res, thr in itertools.product(steps, cuts, (True, False), thresholds):
        sets = [f"solver.step={st:.10g}", f"solver.residual={'true' if res else 'false'}",
                f"solver.update_threshold_deg={thr:g}"]
        if rstep != "auto" and float(rstep) > st:
            sets.append(f"reference.step={st:.10g}")     # (the schema asks reference.step <= solver.step)
        if c is not None:
            sets.append(f"solver.cutoff_hz={c:.10g}")
        yield {"step": st, "cutoff_hz": c, "residual": res, "update_threshold_deg": thr}, sets


def _ref_grid(sc, truth_steps, quick: bool):
    """Steps from eight sample periods down to twice the truth's, each as the reference runs it:
    ``solver.step / ceil(solver.step / step)`` (a whole number of steps per sample; a 4 ms request
    at a 5 ms sample runs at 2.5 ms), requests that run at one step taken once (they were listed
    under the requested steps, one run twice). The reference takes at most one step per sample, so
    the steps of 2, 4 and 8 sample periods (not in ``quick``) run with the samples that far apart
    (``sample``: the sample period it runs with), as the fast solver's coarse steps do: both codes
    are searched over the same range of steps (at full size paper-tree-slew's reference was more
    accurate at 20 ms than at 10 ms, and faster)."""
    h0, hs = float(truth_steps[0]), float(sc.solver.step)
    cand = [hs, hs / 2, 4 * h0, 2 * h0, h0, h0 / 2] if not quick else [hs, 2 * h0, h0]
    runs = {round(hs / substeps(hs, s), 12) for s in cand}
    steps = sorted({s for s in runs if hs * (1 + 1e-9) >= s >= 2 * truth_steps[-1] * (1 - 1e-9)}, reverse=True)
    if not quick:
        steps = [8 * hs, 4 * hs, 2 * hs] + steps
    # loose Newton tolerances at the two steps nearest the sample period (the coarsest the
    # reference takes at the scene's own samples, and the one above it): at full paper-tree-slew
    # 1e-5 there was the fastest reference at the fast solver's errors (1.9 s against 2.4 s)
    loose = [s for s in steps if s <= 2 * hs * (1 + 1e-9)][:2]
    for st, rho, tol in [(s, 0.9, 1e-8) for s in steps] + [(s, 0.6, 1e-8) for s in steps] + \
                         [(s, 0.9, t) for t in (1e-5, 1e-3) for s in loose]:
        yield {"step": st, "spectral_radius": rho, "relative_tolerance": tol, "sample": max(st, hs)}


def run(path, variant=None, overrides=(), out=None, repeats: int = 3, ref_repeats: int = 1,
        quick: bool = False, progress=print) -> dict:
    from reference.exudyn_run import DEFAULT_SETTINGS, run_reference
    import dataclasses
    sc = load_scenario(path, list(overrides), variant)
    out = Path(out or f"reports/work-precision/{sc.name}")
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    rigid_df, system = rigid_response(sc)
    ew, size = early_window(sc), scene_size(system)

    def run_at(h):
        return run_reference(sc, step=h, progress=False)

    progress(f"[{sc.name}] truth: the reference refined from step {sc.reference.step}")
    truth = refine(sc, run_at, rigid_df, ew, None, size=size, progress=progress)
    progress(f"[{sc.name}] truth at step {truth.steps[-1]:.4g} s, error bar {truth.ref_error:.3g}")
    points = []

    # the fast solver
    Simulator(sc).run(progress=False)               # compile and warm the reduction cache
    for settings, sets in _fast_grid(sc, quick):
        try:
            s2 = load_scenario(path, [*overrides, *sets], variant)
        except ValueError as e:
            points.append({"code": "sadacs", **settings, "error": np.nan, "wall_s": np.nan,
                           "status": f"invalid: {e}"[:200]})
            continue
        walls, res = [], None
        for _ in range(repeats):
            t0 = time.perf_counter()
            try:
                res = Simulator(s2).run(progress=False)
            except RuntimeError as e:
                res = e
                break
            walls.append(time.perf_counter() - t0)
        if isinstance(res, Exception):
            points.append({"code": "sadacs", **settings, "error": np.nan, "wall_s": np.nan,
                           "status": f"failed: {res}"[:200]})
            continue
        err = truth.error_of(res.to_frame())
        points.append({"code": "sadacs", **settings, "error": err, "wall_s": float(np.median(walls)),
                       "wall_spread": float(max(walls) / min(walls)), "cold_s": float(walls[0]),
                       "steps": res.counters["steps"], "mode_updates": res.counters["mode_updates"],
                       "status": "ok"})
        progress(f"  sadacs {settings}: error {err:.3g}, {points[-1]['wall_s']:.3g} s")

    # the reference
    modes_cache: dict = {}
    for settings in _ref_grid(sc, truth.steps, quick):
        opts = dataclasses.replace(DEFAULT_SETTINGS, spectral_radius=settings["spectral_radius"],
                                   relative_tolerance=settings["relative_tolerance"])
        walls, r = [], None
        cold = not modes_cache          # the first run also computes Exudyn's component modes
        s_ref = sc
        if settings["sample"] > float(sc.solver.step) * (1 + 1e-9):
            try:
                s_ref = load_scenario(path, [*overrides, f"solver.step={settings['sample']:.10g}",
                                             f"reference.step={settings['step']:.10g}"], variant)
            except ValueError as e:         # (e.g. a duration that is no whole number of that step)
                points.append({"code": "exudyn", **settings, "error": np.nan, "wall_s": np.nan,
                               "status": f"invalid: {e}"[:200]})
                continue
        try:
            for _ in range(ref_repeats):
                r = run_reference(s_ref, step=settings["step"], settings=opts, use_cache=False,
                                  modes_cache=modes_cache)
                walls.append(r.wall_s)
        except RuntimeError as e:
            points.append({"code": "exudyn", **settings, "error": np.nan, "wall_s": np.nan,
                           "status": f"failed: {e}"[:200]})
            progress(f"  exudyn {settings}: failed")
            continue
        err = truth.error_of(r.result.to_frame())
        settings = {**settings, "step": float(r.step)}          # the step it ran at
        points.append({"code": "exudyn", **settings, "error": err, "wall_s": float(np.median(walls)),
                       "wall_spread": float(max(walls) / min(walls)), "cold_s": float(walls[0]) if cold else np.nan,
                       "integrate_s": float(r.counters.get("integrate_s", np.nan)),
                       "steps": r.counters.get("steps"), "status": "ok"})
        progress(f"  exudyn {settings}: error {err:.3g}, {points[-1]['wall_s']:.3g} s")

    import pandas as pd
    df = pd.DataFrame(points)
    df.to_csv(out / "points.csv", index=False, float_format="%.6g")
    summary = {"scenario": sc.name, "variant": variant, "truth_steps": list(truth.steps),
               "truth_error_bar": truth.ref_error, "points": len(points), "wall_s": time.perf_counter() - t_start}
    return write_outputs(out, summary, points)


def write_outputs(out: Path, summary: dict, points: list[dict]) -> dict:
    """Fronts, speedups, figure, summary.json and report.md from the measured points."""
    ok = [p for p in points if p["status"] == "ok"]
    fast_front = pareto([p for p in ok if p["code"] == "sadacs"])
    ref_front = pareto([p for p in ok if p["code"] == "exudyn"])
    sp = speedups(fast_front, ref_front, resolution=float(summary["truth_error_bar"]))
    below = _front_below(fast_front, ref_front)
    _figure(out / "fronts.png", ok, fast_front, ref_front, summary["truth_error_bar"], summary["scenario"])
    fe = [p["error"] for p in fast_front]
    summary = {**summary, "speedups": sp, "fast_front_below": below,
               "fast_front_errors": [float(min(fe)), float(max(fe))] if fe else None}
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    _report(out / "report.md", summary, fast_front, ref_front, sp, below, points)
    return summary


def rewrite(out, sample_step: float | None = None) -> dict:
    """Rewrite a report folder's fronts, speedups, figure and report from its points.csv and
    summary.json (no run). ``sample_step``: the scene's ``solver.step``; given, the reference's
    points are labelled with the step they ran at (``sample_step / ceil(sample_step / step)``:
    reports written before December 22 carry the requested step)."""
    import pandas as pd
    out = Path(out)
    summary = json.loads((out / "summary.json").read_text())
    if "truth_steps" not in summary:                      # (the first reports' layout)
        summary["truth_steps"] = [summary.pop("truth_step")]
    points = pd.read_csv(out / "points.csv").to_dict("records")
    for p in points:
        if p["code"] == "sadacs":
            p["residual"] = bool(p["residual"])
        elif sample_step and np.isfinite(p.get("step", np.nan)) and p["step"] <= sample_step * (1 + 1e-9):
            p["step"] = float(sample_step / substeps(sample_step, p["step"]))
    if sample_step:
        pd.DataFrame(points).to_csv(out / "points.csv", index=False, float_format="%.6g")
    keep = ("scenario", "variant", "truth_steps", "truth_error_bar", "points", "wall_s")
    return write_outputs(out, {k: summary[k] for k in keep if k in summary}, points)


def _front_below(fast_front, ref_front) -> bool | None:
    """Whether the fast front is below (faster at equal error than) the reference's over the
    whole error range the fast solver reaches within the reference's range."""
    if not fast_front or not ref_front:
        return None
    # both fronts are step functions of the error level, stepping at their own points: compare them
    # at every point of either
    for E in {p["error"] for p in fast_front + ref_front}:
        tf, tr = time_at(fast_front, E), time_at(ref_front, E)
        if np.isfinite(tf) and np.isfinite(tr) and tr <= tf:
            return False
    return True


def _figure(path, ok, fast_front, ref_front, bar, name):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 5))
    for code, mk, col in (("sadacs", "o", "C0"), ("exudyn", "s", "C3")):
        pts = [p for p in ok if p["code"] == code]
        ax.scatter([p["wall_s"] for p in pts], [p["error"] for p in pts], marker=mk, color=col, alpha=0.35,
                   label=f"{code}: all settings")
    for front, col, lab in ((fast_front, "C0", "sadacs front"), (ref_front, "C3", "Exudyn front")):
        if front:
            ax.step([p["wall_s"] for p in front], [p["error"] for p in front], where="post", color=col, lw=2,
                    label=lab)
    ax.axhline(bar, color="k", ls=":", lw=1, label=f"truth's error bar {bar:.2g}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("wall time (s), warm")
    ax.set_ylabel("flexible-part headline error (+ truth's error bar)")
    ax.set_title(f"{name}: work-precision")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _report(path, summary, fast_front, ref_front, sp, below, points):
    def row(p):
        keys = [k for k in ("step", "cutoff_hz", "residual", "update_threshold_deg", "spectral_radius",
                            "relative_tolerance") if k in p and p[k] == p[k]]
        return (f"| {p['code']} | " + ", ".join(f"{k}={p[k]:g}" if isinstance(p[k], float) else f"{k}={p[k]}"
                                                for k in keys) +
                f" | {p['error']:.3g} | {p['wall_s']:.4g} | {p.get('wall_spread', float('nan')):.2f} |")
    variant, steps = summary.get("variant"), summary["truth_steps"]
    lines = [f"# Work-precision: {summary['scenario']}" + (f" ({variant})" if variant else ""), "",
             f"Generated by `python -m comparisons.work_precision` in {summary['wall_s']:.0f} s. Truth: the reference "
             f"at step {steps[-1]:.4g} s (refined h, h/2, h/4 from " +
             (f"{steps[0]:.4g} s" if len(steps) > 1 else "`reference.step`") + "), error bar "
             f"{summary['truth_error_bar']:.3g} on the flexible-part headline; every error below includes it. "
             f"{len(points)} runs ({sum(p['status'] != 'ok' for p in points)} failed); figure `fronts.png`, all points "
             "`points.csv`.", "",
             "## Speedup at matched accuracy (read off the fronts)", ""]
    if sp:
        lines += ["Strict: a code reaches a level when one of its settings has error <= the level. Within the "
                  f"truth's error bar ({summary['truth_error_bar']:.3g}): errors closer than it are taken as equal "
                  "(error <= level + error bar, both codes alike), since the truth cannot rank them.", "",
                  "| error level | fastest sadacs s | fastest Exudyn s | speedup | within the error bar: sadacs s | "
                  "Exudyn s | speedup |", "|---|---|---|---|---|---|---|"]
        lines += [f"| {s['error_level']:.4g} | {s['fast_s']:.4g} | {s['reference_s']:.4g} | {s['speedup']:.0f}x | "
                  f"{s.get('fast_s_resolved', float('nan')):.4g} | {s.get('reference_s_resolved', float('nan')):.4g} | "
                  f"{s.get('speedup_resolved', float('nan')):.0f}x |" for s in sp]
    else:
        lines.append("The fronts share no error level (no matched-accuracy speedup can be read).")
    lines += ["", f"sadacs front below Exudyn's over the shared error range: {below}.", "",
              "## Fronts", "", "| code | settings | error | wall s (median) | spread max/min |", "|---|---|---|---|---|"]
    lines += [row(p) for p in fast_front] + [row(p) for p in ref_front]
    Path(path).write_text("\n".join(lines) + "\n")


def scenario_parser(description: str) -> argparse.ArgumentParser:
    """The command line of a study of one scenario (this module's, the floor study's): the
    scenario file, ``--variant``, ``--set KEY=VALUE`` (repeatable, into ``sets``), ``--out``."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("scenario")
    ap.add_argument("--variant")
    ap.add_argument("--set", action="append", default=[], dest="sets")
    ap.add_argument("--out")
    return ap


def main(argv=None):
    ap = scenario_parser(__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--ref-repeats", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="a smaller grid of both codes")
    ap.add_argument("--rewrite", action="store_true", help="no runs: rewrite --out's report from its points.csv")
    a = ap.parse_args(argv)
    if a.rewrite:
        s = rewrite(a.out, load_scenario(a.scenario, a.sets, a.variant).solver.step)
        print(json.dumps({k: v for k, v in s.items() if k != "speedups"}, default=float))
        return 0
    s = run(a.scenario, a.variant, a.sets, a.out, a.repeats, a.ref_repeats, a.quick)
    print(json.dumps({k: v for k, v in s.items() if k != "speedups"}, default=float))
    for x in s["speedups"]:
        print(f"error {x['error_level']:.3g}: speedup {x['speedup']:.0f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
