"""The reference's own error, by step refinement: a truth with an error bar.

A reference is the truth only where it is converged. ``refine`` runs the reference at steps
``h, h/2, h/4`` (cached), and estimates the error of the finest run per column from the two
successive differences, measured with the headline's metric (comparisons/metrics.py): the
flexible-part ``flex_nrms`` (RMS difference over the truth's flexible excursion), or, in a scene
without flexible signal (a rigid scene, whose headline is the total motion), ``nrms`` (over the
total excursion):

    d1 = ||y(h) - y(h/2)||,  d2 = ||y(h/2) - y(h/4)||,  p_obs = log2(d1 / d2),
    err(h/4) ~ d2 / (2^p - 1)  with  p = clip(p_obs, P_MIN, ORDER)

(Richardson). ``ORDER = 2`` is the generalised-alpha order: an observed order above it is not
trusted (it would shrink the error bar); below ``P_MIN = 0.5`` the sequence is not in its
asymptotic range and the bar is ``d2 / (2^0.5 - 1) = 2.4 d2`` with ``asymptotic = False``.

The refinement goes on (``h/8``, ...) until the estimated error of the finest run on the
headline metric (its worst column among those with flexible signal) is at most
``target_ratio`` (0.1) times the fast solver's headline error against that run, or the next
step would be below ``reference.min_step``; then ``converged`` says which happened.

The error of any reference run ``s`` against the truth is measured directly (its headline
metric against the finest run) plus the truth's own error bar: ``error_of(s)``. The production
step is the coarsest refinement step whose error is within the target; matched accuracy
(comparisons/compare.py) searches from there in both directions.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .metrics import HEADLINE_METRIC, compare_tables, headline, measured

ORDER = 2.0
P_MIN = 0.5
TARGET_RATIO = 0.1


@dataclass
class Refinement:
    """steps : (k,) s, coarse to fine; runs : the ReferenceRun of each step; truth : the finest
    run's table; est : per column, the estimated error of the truth (in ``metric`` units: flex_nrms,
    or nrms for a scene without flexible signal, as its headline); order :
    per column, the observed order; asymptotic : per column; ref_error : the truth's error on the
    headline metric (worst est over the columns with flexible signal) and ``ref_error_column``;
    target : the error the truth had to reach (``target_ratio`` x the fast solver's headline),
    converged : whether it did; log : one dict per step (step, wall_s, cached, error against the
    truth plus its bar); errors : the same per step; production_step : the coarsest step whose
    error is within the target (the truth's step when not converged)."""
    steps: list
    runs: list
    truth: object
    est: dict
    order: dict
    asymptotic: dict
    ref_error: float
    ref_error_column: str
    target: float
    converged: bool
    log: list = field(default_factory=list)
    rigid_df: object = None
    early_window: float = 0.0
    size: float = 0.0
    errors: dict = field(default_factory=dict)
    metric: str = HEADLINE_METRIC

    def error_of(self, df) -> float:
        """Headline error of a reference table against the truth, plus the truth's error bar."""
        rows = compare_tables(df, self.truth, self.early_window, rigid_df=self.rigid_df, size=self.size)
        return headline(rows)[0] + self.ref_error


def estimate(coarse, mid, fine, rigid_df, early_window: float, size: float = 0.0, metric: str = HEADLINE_METRIC):
    """Per-column (est, p_obs, asymptotic) of the finest of three tables at h, h/2, h/4, in the
    units of ``metric``: ``flex_nrms`` (over the flexible excursion) or ``nrms`` (over the total
    excursion: the headline of a scene without flexible signal)."""
    scale = "flex_scale" if metric == HEADLINE_METRIC else "scale"
    r1 = {r["column"]: r for r in compare_tables(coarse, mid, early_window, rigid_df=rigid_df, size=size)}
    r2 = compare_tables(mid, fine, early_window, rigid_df=rigid_df, size=size)
    out = {}
    for r in r2:
        c = r["column"]
        d2 = r[metric]
        # both differences over the finest run's excursion
        d1 = r1[c][metric] * r1[c][scale] / r[scale] if r[scale] > 0 else r1[c][metric]
        if not (np.isfinite(d1) and np.isfinite(d2)):
            out[c] = (float("inf"), float("nan"), False)
            continue
        if d2 == 0.0:
            out[c] = (0.0, float("inf"), True)
            continue
        p_obs = float(np.log2(d1 / d2)) if d1 > 0 else float("-inf")
        p = float(np.clip(p_obs, P_MIN, ORDER))
        out[c] = (d2 / (2.0 ** p - 1.0), p_obs, bool(p_obs >= 1.0))
    return out, r2


class RunFailed(RuntimeError):
    """A reference run diverged, stopped early or left its physics (``causes``).
    ``step_dependent``: whether a smaller step may cure it (a divergence, a Newton failure, a run
    that left its physics; not a model that cannot be built)."""

    def __init__(self, causes: list[str], step_dependent: bool = True):
        super().__init__("; ".join(causes))
        self.causes = causes
        self.step_dependent = step_dependent


#: how many times a failing start of the refinement is halved before the failure stands
START_RETRIES = 3


def refine(sc, run_at, rigid_df, early_window: float, fast_error=None, start=None,
           target_ratio: float = TARGET_RATIO, progress=lambda m: None, size: float = 0.0,
           start_retries: int = START_RETRIES) -> Refinement:
    """Step refinement of the reference until its error bar is ``target_ratio`` of the fast
    solver's error.

    run_at(h) -> ReferenceRun (cached by the caller's runner); fast_error(truth_df) -> the fast
    solver's headline error against a truth (None: refine only to three steps); start : the
    coarsest step (default ``reference.step``, or ``solver.step / 4`` for "auto"). A start at
    which ``run_at`` raises :class:`RunFailed` is halved, at most ``start_retries`` times and only
    while the refinement's three steps stay within ``reference.min_step``; the log lists the
    failed steps."""
    h0 = start if start is not None else (sc.reference.step if sc.reference.step != "auto"
                                          else sc.solver.step / 4)
    hmin = sc.reference.min_step
    runs, log = [], []
    # a start too coarse for the reference (it diverges there: a stiff sampled loop at the
    # generalised-alpha step, while finer steps run and agree) is halved, down to min_step; a
    # failure once the refinement has started is the comparison's failure
    earlier: list[str] = []
    while True:
        try:
            progress(f"reference at step {h0:.4g} s (error bar by refinement)")
            runs.append(run_at(h0))
            break
        except RunFailed as e:
            if (not e.step_dependent or start_retries <= 0
                    or h0 / 8 < hmin * (1 - 1e-9)):                  # (its three steps within min_step)
                if not earlier:
                    raise
                raise type(e)(earlier + e.causes) from None          # every start that failed
            earlier += e.causes
            start_retries -= 1
            progress(f"reference at step {h0:.4g} s failed ({e.causes[-1]}): starting at {h0 / 2:.4g} s")
            log.append({"step": float(h0), "failed": e.causes[-1]})
            h0 = h0 / 2
    log.append({"step": runs[-1].step, "wall_s": runs[-1].wall_s,
                "cached": bool(runs[-1].counters.get("cached", False))})
    steps = [float(h0), h0 / 2, h0 / 4]
    for h in steps[1:]:
        progress(f"reference at step {h:.4g} s (error bar by refinement)")
        runs.append(run_at(h))
        log.append({"step": runs[-1].step, "wall_s": runs[-1].wall_s,
                    "cached": bool(runs[-1].counters.get("cached", False))})
    while True:
        truth = runs[-1].result.to_frame()
        dfs = [r.result.to_frame() for r in runs[-3:]]
        # the headline's metric: the flexible part, or the total motion of a scene without
        # flexible signal (a rigid scene: its flexible parts are rounding noise, and an error bar
        # in their units measured noise over noise, 0.8 at every step)
        est, rows = estimate(*dfs, rigid_df, early_window, size)
        meas = measured(rows, True)
        metric = HEADLINE_METRIC
        if not meas:
            metric = "nrms"
            est, rows = estimate(*dfs, rigid_df, early_window, size, metric=metric)
            meas = measured(rows, False)
        worst = max(meas, key=lambda r: est[r["column"]][0], default=None)
        ref_error = est[worst["column"]][0] if worst is not None else 0.0
        target = float("nan")
        converged = True
        if fast_error is not None:
            target = target_ratio * fast_error(truth)
            converged = ref_error <= target
        if converged or fast_error is None:
            break
        h_next = runs[-1].step / 2
        if h_next < hmin * (1 - 1e-9):
            converged = False
            break
        # (the error bar is that of the finest step so far, which the halving is to bring down)
        progress(f"reference at step {h_next:.4g} s (the error bar at {runs[-1].step:.4g} s is {ref_error:.3g}, "
                 f"above the target {target:.3g})")
        runs.append(run_at(h_next))
        steps.append(h_next)
        log.append({"step": runs[-1].step, "wall_s": runs[-1].wall_s,
                    "cached": bool(runs[-1].counters.get("cached", False))})
    ref = Refinement(steps=[r.step for r in runs], runs=runs, truth=truth,
                     est={c: v[0] for c, v in est.items()}, order={c: v[1] for c, v in est.items()},
                     asymptotic={c: v[2] for c, v in est.items()}, ref_error=float(ref_error),
                     ref_error_column=worst["column"] if worst is not None else "", target=target,
                     converged=bool(converged), log=log, rigid_df=rigid_df, early_window=early_window,
                     size=size, metric=metric)
    for r, e in zip(runs, [e for e in log if "failed" not in e]):
        ref.errors[r.step] = ref.error_of(r.result.to_frame()) if r is not runs[-1] else ref.ref_error
        e["error"] = ref.errors[r.step]
    # production: the coarsest step within the target (not converged: the truth itself)
    ok = [s for s in ref.steps if ref.converged and ref.errors[s] <= (ref.target if fast_error else ref.ref_error)]
    ref.production_step = max(ok) if ok else ref.steps[-1]
    return ref
