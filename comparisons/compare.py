"""DISCOS-style comparison of one scenario: sadacs against a converged high-fidelity reference.

``compare_scenario(path, out_dir)``:

1. the rigid-only response of the scene (the rigid tree alone, same loads and controllers): the
   baseline of every flexible-part metric (comparisons/metrics.py);
2. the fast solver, timed cold (empty reduction cache: all set-up included) and warm (cache
   filled), median of ``repeats`` runs each with the spread;
3. the Exudyn reference refined (comparisons/convergence.py) until its own estimated error on
   the headline metric is at most a tenth of the fast solver's, or ``reference.min_step`` is
   reached, which the report then says plainly. The finest run is the truth; the production
   reference is the coarsest refinement step whose error (against the truth, plus the truth's
   error bar) is within that tenth;
4. every run checked alive (comparisons/health.py): a run that diverged, stopped early or left
   the small-motion models makes the report FAILED with the cause, and no speedup is computed;
5. the ablations of the paper's discussion: flexible part off (the rigid tree alone), eq 23 off
   (where modes are truncated), half the retained modes, no mode updates (where there are any);
6. the matched-accuracy reference: the step whose error against the truth is closest to, and
   not above, the fast solver's, searched from the production step in both directions;
7. the reference timed like the fast solver (cold: Exudyn's component modes computed afresh;
   warm: reused), median of ``repeats`` runs, never from the result cache;

and writes ``table.csv`` / ``table.md``, ``reference.csv``, ``speedup.csv`` / ``speedup.md``,
figures ``fig_*.png`` and ``report.md`` to ``out_dir``.
"""
from __future__ import annotations

import json
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sadacs.scenario import Scenario, load_scenario
from sadacs.simulate import SimulationResult, Simulator

from .health import check_run
from .convergence import RunFailed
from .metrics import (FLEX_METRICS, METRICS, NOISE_FLOOR_REL, UNITS, compare_tables, flexible_part_defined, headline,
                      measured, no_signal, quantity, scene_size)


class ComparisonFailed(RunFailed):
    """A run of the comparison diverged, stopped early or left its physics (``causes``)."""


@dataclass
class Run:
    """result : the (last warm) run's table; setup_s, loop_s : medians of the warm runs (s);
    timing : {"cold": [s, ...], "warm": [s, ...]} total wall times of every timed run."""
    label: str
    result: SimulationResult
    setup_s: float
    loop_s: float
    timing: dict = field(default_factory=dict)

    @property
    def wall_s(self) -> float:
        return self.setup_s + self.loop_s


def _spread(x) -> dict:
    x = np.asarray(x, float)
    return {"median": float(np.median(x)), "min": float(x.min()), "max": float(x.max()), "n": int(len(x))}


def run_fast(sc: Scenario, label="sadacs", repeats: int = 3, cache_dir=None, cold: bool = False,
             **kw) -> Run:
    """The fast solver, ``repeats`` warm runs (reduction cache as given, filled by a first untimed
    run when ``cold``); with ``cold``, also ``repeats`` cold runs, each with an empty temporary
    reduction cache (FE assembly and Craig-Bampton reduction included). The cold runs follow one
    untimed cold run: the process's one-off costs (loading the compiled kernels of the FE,
    merge and mode code, imports) are not a run's. The first cold run of a fresh process took
    2.0 s on closed-loop-slew (ci), the next ones 0.09-0.18 s: with one repeat its cold speedup
    read 2x instead of ~90x."""
    timing = {"cold": [], "warm": []}
    if cold:
        with tempfile.TemporaryDirectory(prefix="sadacs-cold-") as tmp:
            Simulator(sc, tmp, **kw).run(progress=False)
        for _ in range(max(1, repeats)):
            with tempfile.TemporaryDirectory(prefix="sadacs-cold-") as tmp:
                t0 = time.perf_counter()
                Simulator(sc, tmp, **kw).run(progress=False)
                timing["cold"].append(time.perf_counter() - t0)
    setups, loops, res = [], [], None
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        sim = Simulator(sc, cache_dir, **kw)
        t1 = time.perf_counter()
        res = sim.run(progress=False)
        t2 = time.perf_counter()
        setups.append(t1 - t0)
        loops.append(t2 - t1)
        timing["warm"].append(t2 - t0)
    return Run(label, res, float(np.median(setups)), float(np.median(loops)), timing)


def rigid_response(sc: Scenario, cache_dir=None):
    """(table, system): the scene's rigid-only response (the rigid tree alone, same loads and
    controllers), the baseline of the flexible-part metrics, and the system it was built from."""
    sim = Simulator(sc, cache_dir, flexible=False)
    df = sim.run(progress=False).to_frame()
    df.attrs["flexible"] = bool(sim.system.flexible)     # no flexible body: no flexible part (metrics)
    return df, sim.system


def _retained(sc: Scenario, cache_dir=None) -> tuple[int, int]:
    """(retained, flexible system modes in total) at the initial configuration."""
    sim = Simulator(sc, cache_dir)
    if sim.fb is None:
        return 0, 0
    return sim.fb.r, sim.fb.modes.Z.shape[1]


def ablations(sc: Scenario, fast: Run, cache_dir=None):
    """(label, simulator keywords) of the ablation runs that change the physics of this scene:
    the flexible part off (any flexible scene); eq 23 off where modes are truncated; half the
    retained modes where more than one is retained; no mode updates where the run updates; the
    other damping model where the scene is damped."""
    retained, total = _retained(sc, cache_dir)
    if total == 0:
        return []
    out = [("flexible part off (rigid tree only)", {"flexible": False})]
    if sc.solver.residual and retained < total:
        out.append(("no residual (eq 23 off)", {"residual": False}))
    if retained > 1:
        out.append((f"half the modes ({retained // 2} of {retained})", {"retained": retained // 2}))
    if fast.result.counters.get("mode_updates", 0) > 0:
        out.append(("no mode updates", {"mode_updates": False}))
    # the velocity-product (centrifugal, gyroscopic) loads the paper omits: the other setting
    if sc.solver.inertial_loads:
        out.append(("no inertial loads (the paper's FB)", {"inertial_loads": False}))
    else:
        out.append(("with the inertial loads (solver.inertial_loads)", {"inertial_loads": True}))
    if sc.solver.modal_damping > 0:
        # the reference damps each body's clamped modes ("components"); "system" damps every
        # system mode: the row shows what the difference of the two models weighs
        other = "system" if sc.solver.damping_model == "components" else "components"
        label = {"system": "damping on every system mode (not the reference's model)",
                 "components": "damping as the reference's (the bodies' clamped modes)"}[other]
        out.append((label, {"damping_model": other}))
    return out


def drive_end(sc: Scenario) -> float:
    """When the drive is over: the latest end of a load profile with a duration or of a slew
    command (0 when the scene has none: its whole run is then 'after the drive'). The one
    definition of "after the loads" of the floor and update studies."""
    ends = [ld.profile.start + ld.profile.duration for ld in sc.loads
            if getattr(ld.profile, "duration", None) is not None]
    ends += [c.command.start + c.command.duration for c in sc.controllers
             if getattr(c, "command", None) is not None and c.command.kind == "slew"]
    return float(max(ends, default=0.0))


def early_window(sc: Scenario) -> float:
    """End of the early flexible response: the end of the first load pulse or command, capped
    at a fifth of the run."""
    ends = []
    for ld in sc.loads:
        if ld.profile.duration is not None:
            ends.append(ld.profile.start + ld.profile.duration)
    for c in sc.controllers:
        if c.command.kind == "slew":
            ends.append(c.command.start + 0.25 * c.command.duration)
    T = sc.solver.duration
    return float(min(min(ends) if ends else 0.2 * T, 0.2 * T))


def _reference_runner(sc, cache_dir, failures: list, system=None, rigid_df=None, diagnosis=None):
    """run_at(h): the reference at step h; a run that fails raises :class:`ComparisonFailed` with
    ``failures`` (the comparison's so far) and its own causes, ``diagnosis`` first (sadacs' own
    finding that the scene's sampled loop is unstable) and the failure itself last; only a
    failure of the integration (:class:`reference.exudyn_run.ReferenceFailed`) is one a smaller
    step may cure. ``failures`` itself is left alone: a failed start the refinement recovers from
    is not a cause of a later failure."""
    from reference.exudyn_run import ReferenceFailed, run_reference

    def run_at(h):
        try:
            r = run_reference(sc, step=h, cache_dir=cache_dir, progress=False)
        except RuntimeError as e:
            causes = [f"sadacs: {diagnosis}"] if diagnosis else []
            causes.append(f"reference at step {h:.4g} s failed: {e}")
            partial = getattr(e, "partial", None)
            if partial is not None and len(partial.t):
                # what the motion did before it stopped: a divergence, or a numerical failure
                causes.extend(check_run(partial.to_frame(), sc, system, rigid_df,
                                        f"reference at step {h:.4g} s (before it stopped)", partial=True))
            raise ComparisonFailed(failures + causes, step_dependent=isinstance(e, ReferenceFailed)) from None
        return r
    return run_at


def _time_reference(sc, step, repeats, cache_dir_warm):
    """Cold and warm wall times (s) of the reference at ``step``, never from the result cache:
    Exudyn's build (its HCB on the same FE matrices) plus the integration. Cold: component modes
    computed afresh; warm: reused across runs."""
    from reference.exudyn_run import run_reference
    out = {"cold": [], "warm": []}
    for _ in range(max(1, repeats)):
        r = run_reference(sc, step=step, cache_dir=cache_dir_warm, use_cache=False)
        out["cold"].append(r.counters["wall_s"])
    modes: dict = {}
    run_reference(sc, step=step, cache_dir=cache_dir_warm, use_cache=False, modes_cache=modes)
    for _ in range(max(1, repeats)):
        r = run_reference(sc, step=step, cache_dir=cache_dir_warm, use_cache=False, modes_cache=modes)
        out["warm"].append(r.counters["wall_s"])
    return out


def _matched_step(sc, refi, run_at, E: float, progress) -> tuple[float, float]:
    """The reference step whose error against the truth (plus its bar) is the largest not above
    the fast solver's headline error E, searched from the production step in both directions
    (coarser while the error stays below E, up to solver.step; finer until it is, down to the
    truth's step). Returns (step, error)."""
    errors = dict(refi.errors)

    def err(h):
        """(the step the reference really takes for a request h, its error)."""
        for s, e in errors.items():
            if abs(s - h) <= 1e-9 * h:
                return s, e
        progress(f"reference at step {h:.4g} s (matched accuracy)")
        r = run_at(h)
        errors[r.step] = refi.error_of(r.result.to_frame())
        # (listed in reference.csv with the refinement's runs: the search is checkable from it)
        if getattr(refi, "log", None) is not None:
            refi.log.append({"step": r.step, "wall_s": getattr(r, "wall_s", float("nan")),
                             "cached": bool(getattr(r, "counters", {}).get("cached", False)),
                             "error": errors[r.step], "role": "matched-accuracy search"})
        return r.step, errors[r.step]

    failed = [f["step"] for f in getattr(refi, "log", []) if "failed" in f]
    s, e = err(refi.production_step)
    if e <= E:
        while s * 2 <= sc.solver.step * (1 + 1e-9):
            if any(abs(2 * s - f) <= 1e-9 * f for f in failed):     # (the refinement's start failed there)
                break
            try:
                s2, e2 = err(s * 2)
            except RunFailed as x:           # a coarser step the reference fails at matches nothing
                progress(f"reference at step {2 * s:.4g} s failed ({x.causes[-1]}): the matched step is {s:.4g} s")
                break
            if e2 > E or s2 <= s:
                break
            s, e = s2, e2
    else:
        while e > E and s / 2 >= refi.steps[-1] * (1 - 1e-9):
            s, e = err(s / 2)
    return s, e


def default_folder(name: str) -> Path:
    """``runs/<name>``: a scenario's name is user input, so only as a safe file name (letters,
    digits, ``-``, ``_``; at most 80 characters); nothing is written outside ``runs/``."""
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in name)[:80].strip("_") or "scenario"
    return Path("runs") / safe


def compare_scenario(path, out_dir=None, overrides=(), variant=None, repeats: int = 3,
                     matched: bool = True, cache_dir=None, progress=print) -> dict:
    """Run the comparison and write the report; returns the summary (``summary["failed"]``: the
    causes, empty when every run is alive)."""
    sc = load_scenario(path, overrides, variant)
    out_dir = Path(out_dir) if out_dir else default_folder(sc.name)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"--out {out_dir}: is a file, not a folder")
    from sadacs.cli import writable_folder
    writable_folder(out_dir, "--out")           # (creates it)
    # a scene the reference cannot model (a 6-DOF-per-node FE model, a delivered Craig-Bampton
    # model) is refused before any run, not after the rigid baseline and the fast solver
    from reference.exudyn_model import check_supported
    check_supported(sc)
    ew = early_window(sc)
    failures: list[str] = []
    try:
        return _compare(sc, out_dir, ew, repeats, matched, cache_dir, progress, failures)
    except ComparisonFailed as e:
        return write_failed(sc, out_dir, e.causes)


def _compare(sc, out_dir, ew, repeats, matched, cache_dir, progress, failures) -> dict:
    progress(f"[{sc.name}] rigid-only response (baseline of the flexible parts)")
    rigid_df, system = rigid_response(sc, cache_dir)
    progress(f"[{sc.name}] fast solver, cold and warm x{repeats}")
    try:
        fast = run_fast(sc, repeats=repeats, cache_dir=cache_dir, cold=True)
    except RuntimeError as e:
        raise ComparisonFailed([f"sadacs failed: {e}"]) from None
    fast_df = fast.result.to_frame()
    size = scene_size(system)
    failures += check_run(fast_df, sc, system, rigid_df, "sadacs")
    if failures:
        raise ComparisonFailed(failures)

    # the sampled loop with every mode (sadacs.stability): where it is unstable the reference is
    # expected to diverge, and its failure is reported with that diagnosis rather than retried
    # at finer steps (an outside user's FAILED report gave generic advice where this check had
    # the cause)
    from sadacs.stability import check_sampled_loop
    loop = check_sampled_loop(sc, system=system, cache_dir=cache_dir)
    unstable = loop is not None and (loop.hidden or not loop.retained.stable)
    spin = any(c.command.kind == "spin_up" for c in sc.controllers)
    raw_run = _reference_runner(sc, cache_dir, failures, system, rigid_df,
                                diagnosis=loop.message() if unstable else None)
    run_at = raw_run
    notes = []
    if spin:
        # the case the method is known to get wrong: a geometrically exact beam is the truth;
        # the constant-stiffness FFRF reference is measured on it too (and is expected to fail)
        refi, ref_df, truth_rows = _spin_up_truth(sc, ew, rigid_df, run_at, system, notes, progress, size,
                                                  cache_dir)
    else:
        def fast_error(truth):
            return headline(compare_tables(fast_df, truth, ew, rigid_df=rigid_df, size=size))[0]

        def checked(h):
            r = raw_run(h)
            causes = check_run(r.result.to_frame(), sc, system, rigid_df, f"reference at step {r.step:.4g} s")
            if causes:
                raise ComparisonFailed(failures + ([f"sadacs: {loop.message()}"] if unstable else []) + causes)
            return r

        refi = _refinement(sc, checked, rigid_df, ew, fast_error, progress, size, retries=0 if unstable else None)
        run_at = checked                     # the matched-accuracy runs are checked alive too
        ref_df = refi.truth
        truth_rows = []
    # spin-up: the truth's root angle is its prescribed input, not a measurement: compare sensors
    cols = [c for c in ref_df.columns if c != "t" and (not spin or c.startswith("sensor."))]
    rows = [{"run": "sadacs", **m, "ref_error": refi.est.get(m["column"], float("nan"))}
            for m in compare_tables(fast_df, ref_df, ew, columns=cols, rigid_df=rigid_df, size=size)]
    rows += truth_rows
    E, E_col, E_metric = headline([r for r in rows if r["run"] == "sadacs"])

    abl_runs = []
    for label, kw in ablations(sc, fast, cache_dir):
        progress(f"[{sc.name}] ablation: {label}")
        r2 = run_fast(sc, label, repeats=1, cache_dir=cache_dir, **kw)
        abl_runs.append(r2)
        for m in compare_tables(r2.result.to_frame(), ref_df, ew, columns=cols, rigid_df=rigid_df, size=size):
            rows.append({"run": label, **m, "ref_error": refi.est.get(m["column"], float("nan"))})

    speed = []
    nothing = not E_col               # no channel of sadacs has signal: nothing was measured
    if spin and not nothing:
        notes.append(NO_SPIN_UP_SPEEDUP)
    if not spin and not nothing:
        with tempfile.TemporaryDirectory(prefix="sadacs-ref-timing-") as tmp:
            progress(f"[{sc.name}] timing the production reference (step {refi.production_step:.4g} s)")
            t_prod = _time_reference(sc, refi.production_step, repeats, tmp)
            speed.append(_speed_row("production", refi.production_step, refi.errors[refi.production_step],
                                    E, fast, t_prod, refi.converged))
            if matched:
                s, e = _matched_step(sc, refi, run_at, E, progress)
                progress(f"[{sc.name}] timing the matched-accuracy reference (step {s:.4g} s)")
                t_m = t_prod if abs(s - refi.production_step) <= 1e-12 * s else _time_reference(sc, s, repeats, tmp)
                speed.append(_speed_row("matched accuracy", s, e, E, fast, t_m, refi.converged))
    summary = write_report(sc, out_dir, rows, speed, fast, refi, ref_df, rigid_df, abl_runs, ew, (E, E_col, E_metric),
                           notes)
    return summary


def _refinement(sc, run_at, rigid_df, ew, fast_error, progress, size, retries=None):
    from .convergence import START_RETRIES, refine
    return refine(sc, run_at, rigid_df, ew, fast_error, progress=progress, size=size,
                  start_retries=START_RETRIES if retries is None else retries)


def _spin_up_truth(sc, ew, rigid_df, run_at, system, notes, progress, size, cache_dir=None):
    """Truth of a spin-up scene: the geometrically exact beam; its error bar from halving its step.
    The FFRF reference is run once and measured on it (its failure is the expected result)."""
    from types import SimpleNamespace

    from reference.beam_truth import spin_up_truth_for
    progress(f"[{sc.name}] geometrically exact truth (steps 2e-3 and 1e-3)")
    t1 = spin_up_truth_for(sc, step=2e-3, cache_dir=cache_dir)
    t2 = spin_up_truth_for(sc, step=1e-3, cache_dir=cache_dir)
    cols = [c for c in t2.columns if c.startswith("sensor.")]     # the root angle is the input
    d = compare_tables(t1, t2, ew, columns=cols, rigid_df=rigid_df, size=size)
    est = {r["column"]: r["flex_nrms"] / 3.0 for r in d}     # second order in time
    rows = []
    ffrf = None
    try:
        ffrf = run_at(sc.reference.step if sc.reference.step != "auto" else sc.solver.step / 4)
    except ComparisonFailed as e:
        notes.append(f"FFRF reference: {e.causes[-1]}")
    if ffrf is not None:
        fdf = ffrf.result.to_frame()
        causes = check_run(fdf, sc, system, rigid_df, "FFRF reference")
        notes += [f"{c} (expected: a constant-stiffness floating frame has no geometric stiffening)"
                  for c in causes]
        for m in compare_tables(fdf, t2, ew, columns=[c for c in cols if c in fdf.columns], rigid_df=rigid_df, size=size):
            rows.append({"run": "FFRF reference vs geometrically exact", **m, "ref_error": est.get(m["column"])})
    refi = SimpleNamespace(ffrf_df=None if ffrf is None else ffrf.result.to_frame(), truth=t2, est=est,
                           truth_name="the geometrically exact beam, error bar from halving its step", ref_error=max(est.values(), default=0.0),
                           ref_error_column=max(est, key=est.get) if est else "", converged=True,
                           target=float("nan"), steps=[1e-3], log=[{"step": 1e-3, "truth": "geometrically exact beam"}],
                           production_step=None, errors={}, asymptotic={}, order={})
    return refi, t2, rows


def _speed_row(kind, step, ref_err, E, fast: Run, t_ref: dict, converged: bool) -> dict:
    rc, rw = _spread(t_ref["cold"]), _spread(t_ref["warm"])
    fc, fw = _spread(fast.timing["cold"]), _spread(fast.timing["warm"])
    return {"kind": kind, "reference_step": step, "reference_error": ref_err, "sadacs_error": E,
            "reference_converged": converged,
            "reference_cold_s": rc["median"], "reference_cold_range": f"{rc['min']:.3g}-{rc['max']:.3g}",
            "reference_warm_s": rw["median"], "reference_warm_range": f"{rw['min']:.3g}-{rw['max']:.3g}",
            "sadacs_cold_s": fc["median"], "sadacs_cold_range": f"{fc['min']:.3g}-{fc['max']:.3g}",
            "sadacs_warm_s": fw["median"], "sadacs_warm_range": f"{fw['min']:.3g}-{fw['max']:.3g}",
            "sadacs_setup_s": fast.setup_s, "sadacs_loop_s": fast.loop_s,
            "speedup_cold": rc["median"] / fc["median"], "speedup_warm": rw["median"] / fw["median"],
            "repeats": rc["n"]}


def _md_table(df) -> str:
    cols = list(df.columns)
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in df.iterrows():
        cells = []
        for c in cols:
            v = r[c]
            cells.append(f"{v:.3g}" if isinstance(v, (float, np.floating)) else str(v))
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


#: said by a report (and the command line) whose sadacs outputs all lie below the noise floor
NOTHING_MEASURED = ("Nothing was measured: no output channel of sadacs has signal above the noise floor, in its "
                    "flexible part or in its total motion (does the scene move? are its loads, commands and "
                    "outputs the intended ones?). No error, no convergence of the reference and no speedup is "
                    "claimed.")
#: said by a spin-up report: its truth is not the Exudyn reference, and that reference diverges
NO_SPIN_UP_SPEEDUP = ("No speedup is reported (no speedup.csv / speedup.md): the truth of a spin-up scene is the "
                      "geometrically exact beam, not the Exudyn reference, whose constant-stiffness floating frame "
                      "is expected to fail here; a speed ratio against a code that does not solve the problem "
                      "would measure nothing.")


#: an observed refinement order below this (first order: the sampled loops' lag) is said in the report
SLOW_ORDER = 0.8


def write_failed(sc, out_dir: Path, causes: list[str]) -> dict:
    """A report headed FAILED with the causes; no speedup."""
    lines = [f"# FAILED: {sc.name}", "", "The comparison did not produce a measurement: a run it needs "
             "diverged, stopped early or left its physics. No error or speedup is reported.", "",
             "## Causes", ""] + [f"- {c}" for c in causes] + ["", "Generated by `sadacs compare`; do not edit."]
    (out_dir / "report.md").write_text("\n".join(lines) + "\n")
    for stale in ("table.csv", "table.md", "speedup.csv", "speedup.md", "reference.csv"):
        (out_dir / stale).unlink(missing_ok=True)
    for f in out_dir.glob("fig_*.png"):
        f.unlink()
    summary = {"scenario": sc.name, "failed": causes, "speed": [], "headline": None}
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
    return summary


def convergence_sentence(refi, sc) -> str:
    """Whether the truth converged and, if not, where its refinement stopped: at the step the next
    halving of which would pass ``reference.min_step``, or already below it, where the first
    three steps end (they always run: the report had said "stopped at reference.min_step" of a
    truth run at half of it)."""
    if refi.converged:
        return "converged: its estimated error is at most a tenth of sadacs' headline error"
    finest, hmin = refi.steps[-1], sc.reference.min_step
    stopped = (f"the refinement's three steps (from {refi.steps[0]:g} s, halved twice) already end below "
               f"reference.min_step = {hmin:g} s, at {finest:g} s" if finest < hmin * (1 - 1e-9) else
               f"the refinement stopped at {finest:g} s, where the next halving would pass reference.min_step = "
               f"{hmin:g} s")
    return f"NOT converged to a tenth of sadacs' error: {stopped}; the estimated error there is {refi.ref_error:.3g}"


def write_report(sc, out_dir: Path, rows, speed, fast: Run, refi, ref_df, rigid_df, abl_runs, ew, head,
                 notes=()) -> dict:
    import pandas as pd

    # the report and its summary are written last: an earlier run's are removed first, so a folder
    # interrupted while being rewritten has no report claiming to be whole (it had the old one
    # beside new tables: 18.7x in speedup.csv, 23.2x in the speedup.md beside it)
    for f in ("report.md", "summary.json", "speedup.md", "table.md"):
        (out_dir / f).unlink(missing_ok=True)
    E, E_col, E_metric = head
    table = pd.DataFrame(rows)
    table["signal"] = table["signal"].map(lambda v: "yes" if v else "no signal")
    table["flex_signal"] = [("yes" if v else "no signal") if flexible_part_defined(c) else "total only"
                            for c, v in zip(table["column"], table["flex_signal"])]
    total_only = table["flex_signal"] == "total only"
    table.loc[total_only, [*FLEX_METRICS, "ref_error", "flex_scale"]] = np.nan
    table = table[["run", "column", "flex_signal", *FLEX_METRICS, "ref_error", "signal", *METRICS,
                   "flex_scale", "scale", "comparable", "own_signal"]]
    table.to_csv(out_dir / "table.csv", index=False, float_format="%.6g")
    sp = pd.DataFrame(speed)
    if len(sp):
        sp.to_csv(out_dir / "speedup.csv", index=False, float_format="%.6g")
    else:
        (out_dir / "speedup.csv").unlink(missing_ok=True)
    reflog = pd.DataFrame(refi.log)
    if len(reflog):
        reflog["role"] = (reflog["role"] if "role" in reflog.columns else pd.Series(index=reflog.index, dtype=object))
        reflog["role"] = reflog["role"].fillna("refinement")
    reflog.to_csv(out_dir / "reference.csv", index=False, float_format="%.6g")
    sad_rows = [r for r in rows if r["run"] == "sadacs"]
    silent = no_signal(sad_rows)
    figs = _figures(sc, out_dir, fast, ref_df, rigid_df, abl_runs, sad_rows)
    figs += _early_figure(sc, out_dir, fast, ref_df, rigid_df, abl_runs, ew, sad_rows)
    shown = table[table["comparable"] & table["own_signal"]].drop(columns=["comparable", "own_signal"])
    (out_dir / "table.md").write_text(_md_table(shown) + "\n")
    if len(sp):
        (out_dir / "speedup.md").write_text(_md_table(sp) + "\n")
    c = fast.result.counters
    conv = convergence_sentence(refi, sc)
    lines = [f"# {sc.name}: sadacs against the reference", "", sc.description.strip(), "",
             "Generated by `sadacs compare`; do not edit.", "",
             "## Headline", ""]
    if not E_col:
        lines += [f"**{NOTHING_MEASURED}**", ""]
    else:
        lines += [
             ("Worst flexible-part error of sadacs: " if E_metric != "nrms" else
              "Worst error of sadacs (total motion: the scene has no flexible signal): ")
             + f"**{E:.3g}** ({E_metric}, `{E_col}`), against the truth "
             f"({getattr(refi, 'truth_name', 'the Exudyn reference at its finest step')}, "
             f"{refi.steps[-1]:.4g} s) with an estimated error of **{refi.ref_error:.3g}** "
             f"(`{refi.ref_error_column}`); the truth is {conv}.", ""]
    col = getattr(refi, "ref_error_column", "")
    p_obs = getattr(refi, "order", {}).get(col, float("nan")) if col else float("nan")
    if E_col and np.isfinite(p_obs) and p_obs < SLOW_ORDER:
        from .convergence import ORDER, P_MIN
        factor = 1.0 / (2.0 ** float(np.clip(p_obs, P_MIN, ORDER)) - 1.0)
        notes.append(
            f"The truth's error bar on `{col}` comes from a refinement slower than first order: its last "
            f"three steps converge at an observed order {p_obs:.2g}, so the bar ({factor:.2g} x the last "
            f"difference) is an extrapolation and may understate the error where the convergence is erratic "
            f"(an outside user's sampled-PD chain: differences 1.2, 1.1, 0.96, 0.68 over its flexible "
            f"excursion); a finer `reference.step` or `reference.min_step` tells.")
    if sc.solver.modal_damping > 0:
        notes.append(
            f"Damping: {sc.solver.modal_damping:g} with `solver.damping_model = \"{sc.solver.damping_model}\"`"
            + (" (each body's modes clamped at its reference interface: the damping the reference applies)."
               if sc.solver.damping_model == "components" else
               " (every system mode; the reference can only damp each body's clamped modes, so the errors include "
               "the difference of the two damping models).")
            + " The ablation row with the other model shows what the difference weighs.")
    warned = list(getattr(fast.result, "warnings", []) or [])
    if warned:
        # what `sadacs simulate` would have printed: the run left the method's validity envelope
        notes.append("The fast solver's run warned (what `sadacs simulate` prints; the envelope's indicators "
                     "are in `counters.envelope`): "
                     + "; ".join(warned) + ".")
    lines += [f"- {n}" for n in notes]
    extremes = None
    tip = "sensor.beam.tip.disp.y"
    if hasattr(refi, "ffrf_df") and tip in ref_df.columns:
        extremes = {"sadacs": float(fast.result.to_frame()[tip].min()), "geometrically exact": float(ref_df[tip].min())}
        if refi.ffrf_df is not None:
            extremes["FFRF reference"] = float(refi.ffrf_df[tip].min())
        from sadacs.scene import spin_up_reached
        spin, reached = spin_up_reached(sc)
        span = ""
        if spin is not None:
            span = (f" over the run's {sc.solver.duration:g} s, spun up to W = {spin.rate:g} rad/s" if
                    reached >= spin.rate * (1 - 1e-9) else
                    f" over the run's {sc.solver.duration:g} s, which end before the {spin.start + spin.duration:g} s "
                    f"spin-up does: the root reaches {reached:.3g} rad/s, not W = {spin.rate:g} rad/s (a published "
                    f"minimum is that of the whole spin-up)")
        lines += ["", f"Minimum tip deflection (m){span}: " + ", ".join(f"{k} {v:.4g}" for k, v in extremes.items())
                  + ". The fast solver has no Omega^2 terms at all (the 'drop all Omega^2 terms' value); the FFRF "
                  "reference keeps the centrifugal softening but has no geometric stiffening, so it diverges once "
                  "W exceeds the first clamped frequency (3.80 rad/s)."]
    lines += ["", "## Errors", "",
              "Flexible-part metrics (comparisons/metrics.py): the difference to the truth normalised by the "
              "truth's flexible excursion (its motion minus the scene's rigid-only response). `ref_error` is the "
              "truth's own estimated error in the same units (step refinement"
              + ("; this scene has no flexible signal, so its headline and the error bar are in total-motion `nrms` "
                 "units" if getattr(refi, "metric", "flex_nrms") == "nrms" else "") + "). Total-motion metrics are "
              f"normalised by the truth's total excursion. Early window [0, {ew:g}] s; envelope window 0.5 s. "
              f"Noise floor: {NOISE_FLOOR_REL:g} x the scene's scale of each quantity. The table lists the "
              "components with signal of their own (`flex_signal`: 'total only' for `body.*`, the rigid motion in sadacs); "
              "`table.csv` has every column.", "",
              _md_table(shown), ""]
    if silent:
        lines += ["No signal (below the noise floor; left out of headlines, gates, matched accuracy and figures): "
                  + ", ".join(f"`{s}`" for s in silent), ""]
    lines += ["## Reference convergence", "", _md_table(reflog), ""]
    if len(sp):
        lines += ["## Speed", "",
                  f"sadacs: {c['steps']} steps, {c['rhs_evals']} RB evaluations, {c['eigensolutions']} "
                  f"eigensolutions, {c['mode_updates']} mode updates. Both codes timed the same way, median of "
                  f"{sp['repeats'].iloc[0]} runs with the range: cold (sadacs: empty reduction cache, FE assembly "
                  "and reduction included; reference: Exudyn's component modes computed afresh) and warm (caches "
                  "filled). Reference times are Exudyn's build and integration, never a cached result.", "",
                  _md_table(sp), ""]
    lines += ["## Figures", ""] + [f"![{f.stem}]({f.name})" for f in figs]
    if fast.result.updates:
        lines += ["", "## Mode updates", "",
                  _md_table(pd.DataFrame(fast.result.updates)[["time", "hinge", "axis", "angle_change_deg",
                                                               "energy_before", "energy_after", "residual_disp"]])]
    (out_dir / "report.md").write_text("\n".join(lines) + "\n")
    summary = {"scenario": sc.name, "failed": [],
               "headline": {"value": E if E_col else None, "column": E_col, "metric": E_metric},
               "nothing_measured": not E_col,
               "reference": {"truth_step": refi.steps[-1], "error": refi.ref_error,
                             "error_column": refi.ref_error_column, "converged": refi.converged,
                             "target": refi.target, "production_step": refi.production_step,
                             "order": float(getattr(refi, "order", {}).get(refi.ref_error_column, float("nan")))},
               "no_signal": silent, "speed": speed, "counters": c, "notes": list(notes), "warnings": warned}
    if extremes is not None:
        summary["min_tip_deflection"] = extremes
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
    return summary


def _label(column: str) -> str:
    return f"{column.split('.', 1)[1]} ({UNITS[quantity(column)]})"


def _early_figure(sc, out_dir: Path, fast: Run, ref_df, rigid_df, abl_runs, ew: float, rows) -> list[Path]:
    """The paper's fig. 6: the early *flexible* response enlarged (each code's motion minus the
    rigid-only response), sadacs and the reference drawn apart by an offset so the flexible
    oscillations can be compared, and the run without the residual correction (eq 23) beside them.
    One panel per component with flexible signal of the sensor rotation channels (or of every
    channel when there is none)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    df = fast.result.to_frame()
    good = {r["column"] for r in measured(rows, True) if r["own_flex_signal"]}
    rot = [c for c in df.columns if ".rot." in c and c in good]
    cols = rot or [c for c in df.columns if c in good]
    t = df["t"].to_numpy()
    m = t <= ew
    rig = {c: np.interp(t, rigid_df["t"], rigid_df[c]) for c in cols}
    ref = {c: np.interp(t, ref_df["t"], ref_df[c]) - rig[c] for c in cols}
    cols = [c for c in cols if np.ptp(ref[c][m]) > 0][:6]
    if not cols:
        return []
    no_res = next((r.result.to_frame() for r in abl_runs if r.label.startswith("no residual")), None)
    fig, axes = plt.subplots(len(cols), 1, figsize=(8, 2.2 * len(cols) + 0.6), squeeze=False)
    for ax, c in zip(axes[:, 0], cols):
        span = float(np.ptp(ref[c][m]))
        ax.plot(t[m], ref[c][m], "k-", lw=1.4, label="reference (Exudyn)")
        ax.plot(t[m], df[c].to_numpy()[m] - rig[c][m] + 0.5 * span, "r-", lw=1.0, label="sadacs (offset +span/2)")
        if no_res is not None:
            ax.plot(t[m], no_res[c].to_numpy()[m] - rig[c][m] - 0.5 * span, color="tab:blue", lw=0.9,
                    label="eq 23 off (offset -span/2)")
        ax.set_ylabel("flexible part of\n" + _label(c), fontsize=8)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, loc="best")
    axes[-1, 0].set_xlabel("t (s)")
    fig.suptitle(f"{sc.name}: early flexible response (motion minus the rigid-only response, 0 to {ew:g} s)",
                 fontsize=10)
    fig.tight_layout()
    p = out_dir / "fig_early_response.png"
    fig.savefig(p, dpi=90)
    plt.close(fig)
    return [p]


def _figures(sc, out_dir: Path, fast: Run, ref_df, rigid_df, abl_runs, rows) -> list[Path]:
    """Per output channel with signal: the total motion (reference, sadacs, eq 23 off), its
    flexible part (each minus the rigid-only response) and the error, one row per component with
    signal; no-signal components are not drawn."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    df = fast.result.to_frame()
    t = df["t"].to_numpy()
    by_col = {r["column"]: r for r in rows}
    figs = []
    for f in out_dir.glob("fig_*.png"):
        f.unlink()
    no_res = next((r for r in abl_runs if r.label.startswith("no residual")), None)
    for ch in sc.outputs.channels:
        cols = [c for c in df.columns if (c.startswith(ch + ".") or c == ch) and c in by_col]
        cols = [c for c in cols if by_col[c]["comparable"] and by_col[c]["own_signal"]]
        if not cols:
            continue
        fig, axes = plt.subplots(len(cols), 3, figsize=(14, 2.2 * len(cols) + 0.6), squeeze=False)
        for i, c in enumerate(cols):
            ax, axf, axe = axes[i]
            b = np.interp(t, ref_df["t"], ref_df[c])
            r = np.interp(t, rigid_df["t"], rigid_df[c])
            ax.plot(t, b, "k-", lw=1.6, label="reference (Exudyn)")
            ax.plot(t, df[c], "r--", lw=1.0, label="sadacs")
            if no_res is not None:
                ax.plot(t, no_res.result.to_frame()[c], ":", color="tab:blue", lw=0.9, label=no_res.label)
            ax.set_ylabel(_label(c), fontsize=8)
            if by_col[c]["own_flex_signal"]:
                axf.plot(t, b - r, "k-", lw=1.4)
                axf.plot(t, df[c].to_numpy() - r, "r--", lw=0.9)
                if no_res is not None:
                    axf.plot(t, no_res.result.to_frame()[c].to_numpy() - r, ":", color="tab:blue", lw=0.9)
            else:
                axf.text(0.5, 0.5, "flexible part: no signal" if flexible_part_defined(c) else
                         "flexible part: not defined\n(sadacs: rigid motion)", transform=axf.transAxes, ha="center")
            axf.set_ylabel("flexible part (" + UNITS[quantity(c)] + ")", fontsize=8)
            axe.plot(t, df[c] - b, "r-", lw=0.8)
            axe.set_ylabel("sadacs - ref (" + UNITS[quantity(c)] + ")", fontsize=8)
            for a in (ax, axf, axe):
                a.grid(alpha=0.3)
            if i == 0:
                ax.legend(fontsize=7, loc="best")
                ax.set_title("total motion", fontsize=9)
                axf.set_title("flexible part (minus the rigid-only response)", fontsize=9)
                axe.set_title("error", fontsize=9)
        for a in axes[-1]:
            a.set_xlabel("t (s)")
        fig.suptitle(f"{sc.name}: {ch}", fontsize=10)
        fig.tight_layout()
        p = out_dir / f"fig_{ch.replace('.', '_')}.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        figs.append(p)
    return figs
