"""DISCOS-style comparison of one scenario: sadacs against the high-fidelity reference.

``compare_scenario(path, out_dir)`` runs

* the fast solver at the scenario's settings (repeated, median wall time, setup and loop apart);
* the ablations of the paper's discussion: residual correction (eq 23) off, half the retained
  modes, no mode updates;
* the Exudyn reference at its step (``reference.step``, or ``"auto"``: halved until the outputs
  change less than ``reference.tolerance``), cached by scene hash and settings;
* for the matched-accuracy speedup, the reference at coarser steps (2x, 4x, ...) until its own
  error against the converged reference exceeds the fast solver's;

and writes ``table.csv`` / ``table.md`` (metrics per run and column), ``speedup.csv`` /
``speedup.md``, overlay and error figures (``fig_*.png``) and ``report.md`` to ``out_dir``.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sadacs.scenario import Scenario, load_scenario
from sadacs.simulate import SimulationResult, Simulator

from .metrics import METRICS, compare_tables


@dataclass
class Run:
    label: str
    result: SimulationResult
    setup_s: float
    loop_s: float

    @property
    def wall_s(self) -> float:
        return self.setup_s + self.loop_s


def run_fast(sc: Scenario, label="sadacs", repeats: int = 3, cache_dir=None, **kw) -> Run:
    """Median of ``repeats`` runs (setup with the reduction cache warm, loop)."""
    setups, loops, res = [], [], None
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        sim = Simulator(sc, cache_dir, **kw)
        t1 = time.perf_counter()
        res = sim.run(progress=False)
        t2 = time.perf_counter()
        setups.append(t1 - t0)
        loops.append(t2 - t1)
    return Run(label, res, float(np.median(setups)), float(np.median(loops)))


def ablations(sc: Scenario, fast: Run):
    """(label, scenario, simulator keywords) of the ablation runs."""
    out = [("no residual (eq 23 off)", sc, {"residual": False})]
    retained = _retained(sc)
    if retained > 1:
        out.append((f"half the modes ({retained // 2} of {retained})", sc, {"retained": retained // 2}))
    if fast.result.counters.get("mode_updates", 0) > 0:
        out.append(("no mode updates", sc, {"mode_updates": False}))
    return out


def _retained(sc: Scenario) -> int:
    sim = Simulator(sc)
    return sim.fb.r if sim.fb is not None else 0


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


def accuracy(rows: list[dict]) -> float:
    """One number per run: the largest nrms over its columns."""
    vals = [r["nrms"] for r in rows if np.isfinite(r["nrms"])]
    return float(max(vals)) if vals else 0.0


def compare_scenario(path, out_dir=None, overrides=(), variant=None, repeats: int = 3,
                     matched: bool = True, cache_dir=None, progress=print) -> dict:
    from reference.exudyn_run import run_reference   # the high-fidelity side

    sc = load_scenario(path, overrides, variant)
    out_dir = Path(out_dir or Path("reports") / sc.name)
    out_dir.mkdir(parents=True, exist_ok=True)
    ew = early_window(sc)

    progress(f"[{sc.name}] fast solver x{repeats}")
    fast = run_fast(sc, repeats=repeats, cache_dir=cache_dir)
    progress(f"[{sc.name}] reference (step {sc.reference.step})")
    ref = run_reference(sc, progress=False)
    ref_df = ref.result.to_frame()
    fast_df = fast.result.to_frame()
    rows = []
    for m in compare_tables(fast_df, ref_df, ew):
        rows.append({"run": "sadacs", **m})
    acc = accuracy([r for r in rows if r["run"] == "sadacs"])
    truth_df = None
    if any(c.command.kind == "spin_up" for c in sc.controllers):
        # the case the method is known to get wrong: a geometrically exact beam is the truth,
        # and both the fast solver and the constant-stiffness FFRF reference are measured on it
        from reference.beam_truth import spin_up_truth_for
        progress(f"[{sc.name}] geometrically exact truth")
        truth_df = spin_up_truth_for(sc)
        cols = [c for c in truth_df.columns if c != "t" and c in fast_df.columns]
        for label, df in (("sadacs vs geometrically exact", fast_df), ("FFRF reference vs geometrically exact", ref_df)):
            for m in compare_tables(df, truth_df, ew, columns=cols):
                rows.append({"run": label, **m})
    abl_runs = []
    for label, s2, kw in ablations(sc, fast):
        progress(f"[{sc.name}] ablation: {label}")
        r2 = run_fast(s2, label, repeats=1, cache_dir=cache_dir, **kw)
        abl_runs.append(r2)
        for m in compare_tables(r2.result.to_frame(), ref_df, ew):
            rows.append({"run": label, **m})

    speed = [{"kind": "production", "reference_step": ref.step, "reference_wall_s": ref.wall_s,
              "sadacs_setup_s": fast.setup_s, "sadacs_loop_s": fast.loop_s,
              "speedup_total": ref.wall_s / fast.wall_s, "speedup_loop": ref.wall_s / fast.loop_s,
              "reference_error": 0.0, "sadacs_error": acc}]
    if matched:
        step = ref.step
        best = None
        for k in range(1, 7):
            s = step * 2 ** k
            if s >= sc.solver.step * 1.0001:
                break
            progress(f"[{sc.name}] reference at {s:g} for the matched-accuracy speedup")
            rk = run_reference(sc, step=s, progress=False)
            err = accuracy(compare_tables(rk.result.to_frame(), ref_df, ew))
            if err <= acc:
                best = (s, rk.wall_s, err)
            else:
                break
        if best is not None:
            speed.append({"kind": "matched accuracy", "reference_step": best[0], "reference_wall_s": best[1],
                          "sadacs_setup_s": fast.setup_s, "sadacs_loop_s": fast.loop_s,
                          "speedup_total": best[1] / fast.wall_s, "speedup_loop": best[1] / fast.loop_s,
                          "reference_error": best[2], "sadacs_error": acc})
        else:
            speed.append({"kind": "matched accuracy", "reference_step": ref.step, "reference_wall_s": ref.wall_s,
                          "sadacs_setup_s": fast.setup_s, "sadacs_loop_s": fast.loop_s,
                          "speedup_total": ref.wall_s / fast.wall_s, "speedup_loop": ref.wall_s / fast.loop_s,
                          "reference_error": 0.0, "sadacs_error": acc,
                          "note": "no coarser reference step reached the fast solver's error"})
    summary = write_report(sc, out_dir, rows, speed, fast, ref, ref_df, abl_runs, ew, truth_df)
    return summary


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


def write_report(sc, out_dir: Path, rows, speed, fast: Run, ref, ref_df, abl_runs, ew, truth_df=None) -> dict:
    import pandas as pd

    table = pd.DataFrame(rows)[["run", "column", *METRICS, "scale"]]
    table.to_csv(out_dir / "table.csv", index=False, float_format="%.6g")
    sp = pd.DataFrame(speed)
    sp.to_csv(out_dir / "speedup.csv", index=False, float_format="%.6g")
    figs = _figures(sc, out_dir, fast, ref_df, abl_runs, truth_df)
    figs += _early_figure(sc, out_dir, fast, ref_df, abl_runs, ew)
    (out_dir / "table.md").write_text(_md_table(table) + "\n")
    (out_dir / "speedup.md").write_text(_md_table(sp) + "\n")
    c = fast.result.counters
    extremes = ""
    if truth_df is not None:
        tip = "sensor.beam.tip.disp.y"
        ext = {"sadacs": float(fast.result.to_frame()[tip].min()), "FFRF reference": float(ref_df[tip].min()),
               "geometrically exact": float(truth_df[tip].min())}
        extremes = ("Minimum tip deflection (m): " + ", ".join(f"{k} {v:.4g}" for k, v in ext.items())
                    + ". The fast solver has no Omega^2 terms at all (the 'drop all Omega^2 terms' value);"
                    " the FFRF reference keeps the centrifugal softening but has no geometric stiffening,"
                    " so it diverges once W exceeds the first clamped frequency (3.80 rad/s).\n")
        summary_extremes = ext
    lines = [f"# {sc.name}: sadacs against the reference", "", sc.description.strip(), "", extremes,
             "Generated by `sadacs compare`; do not edit.", "",
             "## Errors", "",
             "Metrics (comparisons/metrics.py): normalised by the reference's excursion "
             f"max|b - b(0)|; early window [0, {ew:g}] s; envelope window 0.5 s.", "",
             _md_table(table), "",
             "## Speed", "",
             f"sadacs: {c['steps']} steps, {c['rhs_evals']} RB evaluations, {c['eigensolutions']} "
             f"eigensolutions, {c['mode_updates']} mode updates (median of repeated runs; setup with a "
             f"warm reduction cache). Reference: step {ref.step:g} s, {ref.counters.get('steps', '?')} steps.", "",
             _md_table(sp), "", "## Figures", ""]
    lines += [f"![{f.stem}]({f.name})" for f in figs]
    if fast.result.updates:
        lines += ["", "## Mode updates", "",
                  _md_table(pd.DataFrame(fast.result.updates)[["time", "hinge", "axis", "angle_change_deg",
                                                               "energy_before", "energy_after", "residual_disp"]])]
    (out_dir / "report.md").write_text("\n".join(lines) + "\n")
    summary = {"scenario": sc.name, "accuracy_nrms_max": accuracy([r for r in rows if r["run"] == "sadacs"]),
               "speed": speed, "counters": c}
    if truth_df is not None:
        summary["min_tip_deflection"] = summary_extremes
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
    return summary


def _early_figure(sc, out_dir: Path, fast: Run, ref_df, abl_runs, ew: float) -> list[Path]:
    """The paper's fig. 6: the early flexible response enlarged, sadacs and the reference drawn
    apart by an offset so the flexible oscillations can be compared, and the run without the
    residual correction (eq 23) beside them. One panel per component of the sensor rotation
    channels (or of every channel when there is none)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    df = fast.result.to_frame()
    rot = [c for c in df.columns if ".rot." in c and c in ref_df.columns]
    cols = rot or [c for c in df.columns if c != "t" and c in ref_df.columns]
    cols = [c for c in cols if np.ptp(ref_df[c][ref_df["t"] <= ew]) > 0][:6]
    if not cols:
        return []
    no_res = next((r.result.to_frame() for r in abl_runs if r.label.startswith("no residual")), None)
    fig, axes = plt.subplots(len(cols), 1, figsize=(8, 2.2 * len(cols) + 0.6), squeeze=False)
    for ax, c in zip(axes[:, 0], cols):
        m = df["t"] <= ew
        mr = ref_df["t"] <= ew
        span = float(np.ptp(ref_df[c][mr]))
        ax.plot(ref_df["t"][mr], ref_df[c][mr], "k-", lw=1.4, label="reference (Exudyn)")
        ax.plot(df["t"][m], df[c][m] + 0.5 * span, "r-", lw=1.0, label="sadacs (offset +span/2)")
        if no_res is not None:
            ax.plot(no_res["t"][m], no_res[c][m] - 0.5 * span, color="tab:blue", lw=0.9,
                    label="eq 23 off (offset -span/2)")
        ax.set_ylabel(c.split(".", 1)[1], fontsize=8)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, loc="best")
    axes[-1, 0].set_xlabel("t (s)")
    fig.suptitle(f"{sc.name}: early flexible response (0 to {ew:g} s)", fontsize=10)
    fig.tight_layout()
    p = out_dir / "fig_early_response.png"
    fig.savefig(p, dpi=90)
    plt.close(fig)
    return [p]


def _figures(sc, out_dir: Path, fast: Run, ref_df, abl_runs, truth_df=None) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    df = fast.result.to_frame()
    t = df["t"].to_numpy()
    figs = []
    for ch in sc.outputs.channels:
        cols = [c for c in df.columns if c.startswith(ch + ".") or c == ch]
        cols = [c for c in cols if c in ref_df.columns]
        if not cols:
            continue
        fig, axes = plt.subplots(len(cols), 2, figsize=(11, 2.2 * len(cols) + 0.6), squeeze=False)
        for i, c in enumerate(cols):
            ax, ax2 = axes[i]
            ax.plot(ref_df["t"], ref_df[c], "k-", lw=1.6, label="reference (Exudyn)")
            ax.plot(t, df[c], "r--", lw=1.0, label="sadacs")
            if truth_df is not None and c in truth_df.columns:
                ax.plot(truth_df["t"], truth_df[c], "g-", lw=1.0, label="geometrically exact beam")
            for r in abl_runs:
                if r.label.startswith("no residual"):
                    ax.plot(t, r.result.to_frame()[c], ":", color="tab:blue", lw=0.9, label=r.label)
            ax.set_ylabel(c.split(".", 1)[1], fontsize=8)
            ax.grid(alpha=0.3)
            b = np.interp(t, ref_df["t"], ref_df[c])
            ax2.plot(t, df[c] - b, "r-", lw=0.8)
            ax2.set_ylabel("sadacs - ref", fontsize=8)
            ax2.grid(alpha=0.3)
            if i == 0:
                ax.legend(fontsize=7, loc="best")
        axes[-1][0].set_xlabel("t (s)")
        axes[-1][1].set_xlabel("t (s)")
        fig.suptitle(f"{sc.name}: {ch}", fontsize=10)
        fig.tight_layout()
        p = out_dir / f"fig_{ch.replace('.', '_')}.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        figs.append(p)
    return figs
