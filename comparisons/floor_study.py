"""Where the fast solver's error floor comes from: its flexible-part error under scalings of the
scene's drive that separate the method's omitted terms from its settings.

    python -m comparisons.floor_study comparisons/scenarios/hub-plate.toml        # ~10 min
    python -m comparisons.floor_study comparisons/scenarios/paper-tree-slew.toml --variant ci

The SADACS method linearises the flexible motion about the rigid one and drops the terms of the
acceleration equations that are products of angular rates (paper, "structural merge"; DESIGN.md
section 1). Of those, the **velocity-product inertial loads of the rigid motion** (centrifugal
``omega x (omega x r)`` on the undeformed bodies, the bias accelerations of the tree) are of
order zero in the deformation: they load the structure as the angular accelerations do. For a
slew of angle ``theta`` in time ``T``, ``Omega^2 ~ theta^2 / T^2`` against ``alpha ~ theta / T^2``:
their ratio ~ ``theta``, whatever ``T``. The terms first order in the deformation (Coriolis
``2 Omega x u_dot``, the centrifugal softening ``Omega^2 u``) scale with ``Omega / omega_flex``
and ``(Omega / omega_flex)^2``. Each case below changes one of these and keeps the others:

* ``amplitude a`` (1, 1/2, 1/4, 1/16): the drive (load peak, or slew angle) times ``a``: the linear
  flexible response ~ a, the velocity-product loads ~ a^2; the error they cause, measured in
  the flexible excursion, ~ a (exponent 1 in the table; an effect of the excursion's geometry
  on the flexible response grows at least as fast), an error of the settings ~ a^0;
* ``time scale s = 2``: the drive's duration and the run times 2, its load over 4 (the same
  angle; rates / 2, accelerations / 4): velocity-product loads over the linear response
  unchanged (exponent 0), Coriolis-type terms / 2 (exponent -1), centrifugal softening / 4;
* ``settings``: step / 4, cutoff x 3 (the truncation and the time discretisation) at a = 1.

Every case gets its own truth: the reference refined h, h/2, h/4 from ``reference.step``
(``comparisons.convergence.refine``), its error bar listed beside the error. Outputs (``--out``,
default ``reports/floor-study/<scenario>``): ``cases.csv`` and ``report.md``.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import pandas as pd

from sadacs.scenario import load_scenario
from sadacs.simulate import Simulator

from .compare import drive_end, early_window, rigid_response
from .convergence import refine
from .metrics import compare_tables, headline, scene_size
from .work_precision import scenario_parser

AMPLITUDES = (1.0, 0.5, 0.25, 0.0625)
TIME_SCALE = 2.0


def drive(sc) -> dict:
    """The scene's drive: the first load with a peaked profile, else the first slew command.
    Returns the override keys of its amplitude and duration, their values, and how the
    amplitude must scale for a time scaling s (a load: 1/s^2 keeps the angle; a slew: 1)."""
    for ld in sc.loads:
        p = ld.profile
        if getattr(p, "peak", None) is not None and getattr(p, "duration", None) is not None:
            return {"what": f"load {ld.name!r} ({p.kind})", "amp_key": f"loads.{ld.name}.profile.peak",
                    "amp": float(p.peak), "dur_key": f"loads.{ld.name}.profile.duration",
                    "dur": float(p.duration), "start_key": f"loads.{ld.name}.profile.start",
                    "start": float(p.start), "amp_power": -2.0}
    for c in sc.controllers:
        cmd = getattr(c, "command", None)
        if cmd is not None and cmd.kind == "slew":
            return {"what": f"controller {c.name!r} (slew command)", "amp_key": f"controllers.{c.name}.command.angle",
                    "amp": float(cmd.angle), "dur_key": f"controllers.{c.name}.command.duration",
                    "dur": float(cmd.duration), "start_key": f"controllers.{c.name}.command.start",
                    "start": float(cmd.start), "amp_power": 0.0}
    raise ValueError(f"{sc.name}: no drive to scale (a load with a peak and a duration, or a slew command)")


def cases(sc) -> list[tuple[str, float, float, list[str]]]:
    """(label, amplitude factor, time factor, overrides) of the study."""
    d = drive(sc)
    out = []
    for a in AMPLITUDES:
        out.append((f"amplitude {a:g}", a, 1.0, [f"{d['amp_key']}={d['amp'] * a!r}"]))
    s = TIME_SCALE
    out.append((f"time scale {s:g}", 1.0, s,
                [f"{d['amp_key']}={d['amp'] * s ** d['amp_power']!r}", f"{d['dur_key']}={d['dur'] * s!r}",
                 f"{d['start_key']}={d['start'] * s!r}", f"solver.duration={sc.solver.duration * s!r}"]))
    h, cut = sc.solver.step, sc.solver.cutoff_hz
    sets = [f"solver.step={h / 4!r}"]
    if cut:
        sets.append(f"solver.cutoff_hz={3 * cut!r}")
    if sc.reference.step != "auto" and float(sc.reference.step) > h / 4:
        sets.append(f"reference.step={h / 4!r}")
    out.append(("settings: step / 4, cutoff x 3", 1.0, 1.0, sets))
    return out


def run_case(path, variant, overrides, progress=print) -> dict:
    from reference.exudyn_run import run_reference
    sc = load_scenario(path, list(overrides), variant)
    rigid_df, system = rigid_response(sc)
    ew, size = early_window(sc), scene_size(system)
    truth = refine(sc, lambda h: run_reference(sc, step=h, progress=False), rigid_df, ew, None,
                   size=size, progress=progress)
    res = Simulator(sc).run(progress=False)
    fast = res.to_frame()
    rows = compare_tables(fast, truth.truth, ew, rigid_df=rigid_df, size=size)
    err, col, _ = headline(rows)
    by = {r["column"]: r for r in rows}
    out = {"error": err, "column": col, "early": float(by[col]["flex_early"]) if col else math.nan,
           "flex_scale": float(by[col]["flex_scale"]) if col else math.nan,
           "truth_step": truth.steps[-1], "truth_error_bar": truth.ref_error,
           "reference_error_column": truth.ref_error_column, "mode_updates": res.counters["mode_updates"]}
    out["by_column"] = {r["column"]: float(r["flex_nrms"]) for r in rows
                        if r.get("flex_signal") and np.isfinite(r["flex_nrms"])}
    if col:
        dr = late_drift(truth.truth, fast, rigid_df, col, drive_end(sc))
        if dr:
            # the headline metric of that column once the two lines' difference is taken out
            fixed = fast.copy()
            fixed[col] = fixed[col].to_numpy() - dr.pop("line_difference")
            again = compare_tables(fixed, truth.truth, ew, columns=[col], rigid_df=rigid_df, size=size)
            dr["error_without_drift"] = float(again[0]["flex_nrms"])
        out.update(dr)
    return out


def late_drift(truth, fast, rigid_df, col: str, t_end: float) -> dict:
    """The flexible parts' drift after the drive: slopes of straight lines fitted to the truth's and
    the fast solver's flexible part of ``col`` over the last (T - t_end) / 2 of the run (per
    second, the column's unit), the difference of the two lines after the drive
    (``line_difference``, zero before it: what a secular drift of the rigid motion, which the
    rigid tree with undeformed mass properties cannot produce, adds to the fast solver's error),
    and ``error_without_drift``: the rms of the error with it taken out over the truth's largest
    flexible excursion of the column (``run_case`` replaces it by the headline metric itself).
    The three tables are on one time grid (the solver's samples)."""
    t = truth["t"].to_numpy()
    if not (len(t) == len(fast) == len(rigid_df) and np.allclose(fast["t"].to_numpy(), t)
            and np.allclose(rigid_df["t"].to_numpy(), t)):
        raise ValueError("late_drift: the tables must share one time grid")
    ft = truth[col].to_numpy() - rigid_df[col].to_numpy()
    fs = fast[col].to_numpy() - rigid_df[col].to_numpy()
    m = t >= t_end + 0.5 * (t[-1] - t_end)
    if m.sum() < 3:
        return {}
    pt, ps = np.polyfit(t[m], ft[m], 1), np.polyfit(t[m], fs[m], 1)
    d = np.where(t >= t_end, np.polyval(ps, t) - np.polyval(pt, t), 0.0)
    scale = float(np.max(np.abs(ft)))
    rms = lambda x: float(np.sqrt(np.mean(x ** 2)))
    return {"truth_drift_per_s": float(pt[0]), "fast_drift_per_s": float(ps[0]),
            "window_s": float(t[-1] - t[m][0]), "line_difference": d,
            "error_without_drift": rms(fs - ft - d) / scale if scale > 0 else math.nan}


def exponents(df, key: str = "error") -> dict:
    """Observed exponents of the error (``key``: a column of ``df``) in the amplitude (each
    amplitude against the next) and in the time scale (s = 2 against 1)."""
    e = dict(zip(df["case"], df[key]))
    out = {}
    a = [f"amplitude {x:g}" for x in AMPLITUDES]
    for (x0, k0), (x1, k1) in zip(zip(AMPLITUDES, a), zip(AMPLITUDES[1:], a[1:])):
        if k0 in e and k1 in e:
            out[f"amplitude {x0:g} : {x1:g}"] = math.log(e[k0] / e[k1]) / math.log(x0 / x1)
    t = f"time scale {TIME_SCALE:g}"
    if t in e and a[0] in e:
        out["time scale 2 : 1"] = math.log(e[t] / e[a[0]]) / math.log(TIME_SCALE)
    return out


def write_report(out: Path, sc, d: dict, df, expo: dict, wall: float) -> None:
    lines = [f"# Error floor study: {sc.name}", "",
             f"Generated by `python -m comparisons.floor_study` in {wall:.0f} s. Drive: {d['what']} "
             f"(`{d['amp_key']}` = {d['amp']:g}, `{d['dur_key']}` = {d['dur']:g} s). The fast solver at the "
             f"file's settings; each case against its own truth (the reference refined three times). "
             "Error: the flexible-part headline (worst `flex_nrms`: the difference over the truth's "
             "flexible excursion); `early`: the same column's error in the early window.", "",
             "`drift`: slopes of lines fitted to the truth's and the fast solver's flexible part of that column "
             "over the second half of the time after the drive ends (per second); `without drift`: the error "
             "with the difference of the two lines taken out after the drive.", "",
             f"`error of {df['base_column'].iloc[0]}`: that column (the first case's headline) in every case, "
             "for exponents of one quantity. Errors below the truth's error bar measure nothing finer than it.", "",
             "| case | amplitude | time scale | error | column | error of the first case's column | early | "
             "flexible excursion | truth drift /s | sadacs drift /s | fit window s | without drift | truth step s | "
             "truth error bar | mode updates |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for _, r in df.iterrows():
        lines.append(f"| {r['case']} | {r['amplitude']:g} | {r['time_scale']:g} | {r['error']:.3g} | "
                     f"`{r['column']}` | {r['base_column_error']:.3g} | {r['early']:.3g} | {r['flex_scale']:.3g} | "
                     f"{r.get('truth_drift_per_s', math.nan):.3g} | {r.get('fast_drift_per_s', math.nan):.3g} | "
                     f"{r.get('window_s', math.nan):.3g} | {r.get('error_without_drift', math.nan):.3g} | "
                     f"{r['truth_step']:.4g} | {r['truth_error_bar']:.3g} | {r['mode_updates']} |")
    lines += ["", "Observed exponents of the error (log ratio of two cases over log ratio of their factors):", ""]
    lines += [f"- {k}: {v:.2f}" for k, v in expo.items()]
    lines += ["", "Reading (module docstring): an error of the step or the truncation moves with the settings "
              "case and does not depend on the amplitude (exponent 0); the terms the method drops that are "
              "first order in the deformation times a rate shrink with the time scale (Coriolis: exponent -1, "
              "centrifugal softening: -2); the velocity-product loads of the rigid motion on the undeformed "
              "bodies, and effects of the excursion's geometry, do not (exponent 0) and grow with the "
              "amplitude (exponent >= 1). Cases whose error is below the truth's error bar measure nothing "
              "finer than that bar.", ""]
    (out / "report.md").write_text("\n".join(lines))


def run(path, variant=None, overrides=(), out=None, progress=print) -> dict:
    t0 = time.perf_counter()
    sc = load_scenario(path, list(overrides), variant)
    d = drive(sc)
    out = Path(out or f"reports/floor-study/{sc.name}{'-' + variant if variant else ''}")
    out.mkdir(parents=True, exist_ok=True)
    rows, base_col = [], None
    for label, a, s, sets in cases(sc):
        progress(f"[{sc.name}] {label}: {' '.join(sets)}")
        r = run_case(path, variant, [*overrides, *sets], progress=lambda m: None)
        by = r.pop("by_column")
        base_col = base_col or r["column"]          # the first case's (amplitude 1) headline column
        rows.append({"case": label, "amplitude": a, "time_scale": s, "overrides": " ".join(sets), **r,
                     "base_column": base_col, "base_column_error": by.get(base_col, math.nan)})
        progress(f"  error {r['error']:.3g} ({r['column']}), truth error bar {r['truth_error_bar']:.3g}")
        pd.DataFrame(rows).to_csv(out / "cases.csv", index=False, float_format="%.6g")   # kept as it goes
    df = pd.DataFrame(rows)
    expo = {**{f"headline, {k}": v for k, v in exponents(df).items()},
            **{f"`{base_col}`, {k}": v for k, v in exponents(df, "base_column_error").items()}}
    write_report(out, sc, d, df, expo, time.perf_counter() - t0)
    return {"scenario": sc.name, "exponents": expo, "errors": dict(zip(df["case"], df["error"]))}


def main(argv=None):
    a = scenario_parser(__doc__.splitlines()[0]).parse_args(argv)
    print(json.dumps(run(a.scenario, a.variant, a.sets, a.out), default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
