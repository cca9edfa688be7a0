"""Mode updates against the truth: the fast solver's error, each update's projection residual and
the residual vibration after the drive, as the update threshold is refined.

    python -m comparisons.update_study comparisons/scenarios/paper-chain4.toml --variant ci \\
        --channel sensor.app4.tip.disp.z                                       # ~2 min

A mode update re-merges at the rigid angles and carries the flexible state onto the new modes
(``sadacs.flexible.map_state``). What the new retained modes cannot represent is lost; its
mass-weighted share of the carried motion is the update's **projection residual** (displacement
and velocity), first order in the angle moved since the last update. Each case runs the file's
scene with ``solver.update_threshold_deg`` set, against one truth (the reference refined h, h/2,
h/4 from ``reference.step``: ``comparisons.convergence.refine``, its error bar in the report):

* ``channel error``: ``flex_nrms`` of ``--channel`` (default: the column whose error moves most
  between the cases), its change from the finest case's;
* ``headline``: the worst ``flex_nrms`` over the columns with flexible signal;
* ``residual``: the largest per-update projection residual (displacement or velocity), and of
  it the part off the new configuration's rigid motions (``residual_*_flexible``: what the
  truncation loses; the rigid part no flexible mode may carry);
* ``vibration ratio``: the rms of the channel's flexible part (minus the rigid-only response)
  after the drive ends (the last load profile's or slew's end), over the truth's.

Outputs (``--out``, default ``reports/update-study/<scenario>``): ``cases.csv``, ``report.md``.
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

THRESHOLDS = (5.0, 2.0, 1.0, 0.5, 0.25)
#: the issue's acceptance: the channel within 10 % of its finest-threshold value, the vibration
#: after the drive within 10 % of the truth's, every update's projection residual <= 1 %
CHANNEL_TOL, VIBRATION_TOL, RESIDUAL_TOL = 0.10, 0.10, 0.01


def vibration_rms(df, rigid_df, col: str, t0: float) -> float:
    """rms of the flexible part of ``col`` (the table minus the rigid-only response, one time grid)
    over t >= t0."""
    t = df["t"].to_numpy()
    r = np.interp(t, rigid_df["t"].to_numpy(), rigid_df[col].to_numpy())
    f = df[col].to_numpy() - r
    m = t >= t0 - 1e-12
    return float(np.sqrt(np.mean(f[m] ** 2))) if m.sum() else math.nan


#: the update schemes compared: sadacs's (the merge centred on the coming interval, the motion
#: about the quasi-static equilibrium carried) and the paper's plain form (the merge at the
#: rigid angles, the total displacement carried), as Simulator keywords
SCHEMES = {"centred, deviation": {"update_ahead": 1.0, "update_carry": "deviation"},
           "at the rigid angles, total": {"update_ahead": 0.0, "update_carry": "total"}}


def run_case(sc, truth, rigid_df, ew, size, scheme="centred, deviation", system=None) -> dict:
    """One fast run (``system``: the scene's built system, shared by the cases) against the truth."""
    t0 = time.perf_counter()
    res = Simulator(sc, system=system, update_diagnostics=True, **SCHEMES[scheme]).run(progress=False)
    wall = time.perf_counter() - t0
    fast = res.to_frame()
    rows = compare_tables(fast, truth, ew, rigid_df=rigid_df, size=size)
    err, col, _ = headline(rows)
    ups = res.updates
    rd = [u["residual_disp"] for u in ups]
    rv = [u["residual_vel"] for u in ups]
    return {"scheme": scheme, "threshold_deg": sc.solver.update_threshold_deg, "mode_updates": len(ups),
            "headline": err, "headline_column": col,
            "residual_disp_max": max(rd, default=0.0), "residual_vel_max": max(rv, default=0.0),
            "residual_median": float(np.median(np.maximum(rd, rv))) if ups else 0.0, "wall_s": wall,
            "residual_flexible_max": max((max(u.get("residual_disp_flexible", np.nan),
                                              u.get("residual_vel_flexible", np.nan)) for u in ups), default=0.0),
            "by_column": {r["column"]: float(r["flex_nrms"]) for r in rows
                          if r.get("flex_signal") and np.isfinite(r["flex_nrms"])},
            "fast": fast}


def run(path, variant=None, overrides=(), out=None, channel=None, thresholds=THRESHOLDS,
        progress=print) -> dict:
    from reference.exudyn_run import run_reference
    t_start = time.perf_counter()
    sc = load_scenario(path, list(overrides), variant)
    rigid_df, system = rigid_response(sc)
    ew, size = early_window(sc), scene_size(system)
    ref = refine(sc, lambda h: run_reference(sc, step=h, progress=False), rigid_df, ew, None,
                 size=size, progress=progress)
    truth = ref.truth
    t_drive = drive_end(sc)
    cases = []
    for scheme in SCHEMES:
        for thr in sorted(set(float(x) for x in thresholds), reverse=True):
            progress(f"fast solver ({scheme}) at update_threshold_deg = {thr:g}")
            sc_t = load_scenario(path, list(overrides) + [f"solver.update_threshold_deg={thr!r}"], variant)
            cases.append(run_case(sc_t, truth, rigid_df, ew, size, scheme, system))
    # the channel's own reference: sadacs's scheme at the finest threshold
    finest = cases[len(cases) // len(SCHEMES) - 1]
    if channel is None:
        cols = [c for c in finest["by_column"] if all(c in k["by_column"] for k in cases)]
        channel = max(cols, key=lambda c: np.ptp([k["by_column"][c] for k in cases]))
    if channel not in finest["by_column"]:
        raise SystemExit(f"{sc.name}: channel {channel!r} has no flexible signal (or is not an output); "
                         f"measured: {sorted(finest['by_column'])}")
    vib_truth = vibration_rms(truth, rigid_df, channel, t_drive)
    ref_fine = finest["by_column"][channel]
    rows = []
    fine_df = finest["fast"]
    for k in cases:
        e = k["by_column"][channel]
        fast = k.pop("fast")
        vib = vibration_rms(fast, rigid_df, channel, t_drive)
        # self-convergence: the worst column against the finest run (the threshold's own error)
        self_err, self_col, _ = headline(compare_tables(fast, fine_df, ew, rigid_df=rigid_df, size=size))
        res_max = max(k["residual_disp_max"], k["residual_vel_max"])
        rows.append({**{x: k[x] for x in k if x != "by_column"}, "channel": channel, "channel_error": e,
                     "channel_change": abs(e - ref_fine) / ref_fine if ref_fine > 0 else math.nan,
                     "vibration_rms": vib, "vibration_ratio": vib / vib_truth if vib_truth > 0 else math.nan,
                     "residual_max": res_max, "self_error": self_err, "self_error_column": self_col})
    df = pd.DataFrame(rows)
    df["channel_ok"] = df["channel_change"] <= CHANNEL_TOL
    df["vibration_ok"] = (df["vibration_ratio"] - 1.0).abs() <= VIBRATION_TOL
    df["residual_ok"] = df["residual_max"] <= RESIDUAL_TOL
    out = Path(out) if out else Path("reports") / "update-study" / sc.name
    out.mkdir(parents=True, exist_ok=True)
    df.to_csv(out / "cases.csv", index=False)
    summary = {"scenario": sc.name, "variant": variant, "channel": channel, "drive_end_s": t_drive,
               "file_threshold_deg": float(sc.solver.update_threshold_deg),
               "truth_step": ref.steps[-1], "truth_error_bar": ref.ref_error,
               "truth_error_bar_channel": float(np.ravel(ref.est.get(channel, math.nan))[0]),
               "truth_vibration_rms": vib_truth, "wall_s": time.perf_counter() - t_start}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    write_report(out, summary, df)
    return {"summary": summary, "cases": df}


def write_report(out: Path, s: dict, df) -> None:
    yn = lambda b: "yes" if b else "**no**"
    lines = [f"# Mode updates against the truth: {s['scenario']}" + (f" ({s['variant']})" if s["variant"] else ""), "",
             f"Generated by `python -m comparisons.update_study` in {s['wall_s']:.0f} s. The fast solver at each "
             f"`solver.update_threshold_deg` (the file sets {s['file_threshold_deg']:g}), against one truth: the "
             f"reference at step {s['truth_step']:.4g} s, error bar {s['truth_error_bar']:.2g} on the headline "
             f"metric ({s['truth_error_bar_channel']:.2g} on the channel). Channel: `{s['channel']}`; the drive ends "
             f"at {s['drive_end_s']:g} s; the truth's flexible vibration after it: rms {s['truth_vibration_rms']:.3g}.",
             "",
             f"Acceptance (issue 11): channel error within {CHANNEL_TOL:.0%} of the finest case's; vibration "
             f"after the drive within {VIBRATION_TOL:.0%} of the truth's; every update's projection residual "
             f"<= {RESIDUAL_TOL:.0%}.", "",
             "`self error`: the worst `flex_nrms` against sadacs's own run at the finest threshold (the "
             "threshold's own error, free of the method's other errors; its column in the CSV). Schemes: "
             "**centred, deviation** (sadacs: the merge centred on the coming interval, the motion about the "
             "quasi-static equilibrium carried; `sadacs.simulate`, item 4) and **at the rigid angles, total** "
             "(the paper's plain form, the previous sadacs: the merge at the rigid angles, the total "
             "displacement carried).", "",
             "`off rigid`: the largest residual's part off the new configuration's rigid motions (along the "
             "truncated modes, or outside what the new merge represents; `sadacs.flexible.map_state`).", "",
             "| scheme | threshold deg | updates | channel error | change from finest | vibration / truth | max residual "
             "(disp, vel) | off rigid | median residual | self error | headline | headline column | wall s | channel | "
             "vibration | residual |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for _, r in df.iterrows():
        lines.append(f"| {r['scheme']} | {r['threshold_deg']:g} | {r['mode_updates']} | {r['channel_error']:.4g} | "
                     f"{r['channel_change']:.1%} | {r['vibration_ratio']:.3f} | {r['residual_max']:.3g} "
                     f"({r['residual_disp_max']:.3g}, {r['residual_vel_max']:.3g}) | {r['residual_flexible_max']:.3g} | "
                     f"{r['residual_median']:.3g} | "
                     f"{r['self_error']:.3g} | "
                     f"{r['headline']:.4g} | `{r['headline_column']}` | {r['wall_s']:.3f} | "
                     f"{yn(r['channel_ok'])} | {yn(r['vibration_ok'])} | {yn(r['residual_ok'])} |")
    lines += ["", "Errors below the truth's error bar measure nothing finer than it; sadacs's finest case is the "
              "channel's and the self error's reference (0 by definition).", ""]
    (out / "report.md").write_text("\n".join(lines))


def main(argv=None):
    p = scenario_parser("Mode updates against the truth: error, projection residual and residual vibration "
                        "as the update threshold is refined.")
    p.add_argument("--channel", help="the column to follow (default: the one whose error moves most)")
    p.add_argument("--thresholds", default=",".join(f"{x:g}" for x in THRESHOLDS),
                   help="comma-separated update thresholds, degrees")
    a = p.parse_args(argv)
    thr = [float(x) for x in a.thresholds.split(",") if x.strip()]
    if not thr or min(thr) <= 0:
        raise SystemExit("--thresholds: positive degrees, comma-separated")
    r = run(a.scenario, a.variant, a.sets, a.out, a.channel, thr)
    cols = ["scheme", "threshold_deg", "mode_updates", "channel_error", "channel_change", "vibration_ratio",
            "residual_max", "self_error"]
    print(r["cases"][cols].to_string(index=False))


if __name__ == "__main__":
    main()
