"""reports/performance.md: every speed target of the issues with its measured number, met or not,
and the machine it ran on, from one command.

    python -m comparisons.performance            # ~10 min on a 2-core machine
    python -m comparisons.performance --points 200 --repeats 1      # quicker, for a look
    python -m comparisons.performance --reuse    # rewrite the report from the last measurements

It runs :mod:`comparisons.bench_simulate` (100 s of every shipped scenario, compiled and Python
loops, mode updates) and a gain sweep of closed-loop-slew (ci) through ``sadacs sweep`` as a user
runs it (a subprocess, start-up included), on one process and on two Dask workers, and reads the
work-precision fronts (``reports/work-precision/*/summary.json``, written by ``sadacs bench``) and
the scale laws (``reports/scale_laws.csv``, ``python -m comparisons.scale_laws``) where they have
been run. The measurements are kept in ``reports/performance.json``.
"""
from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from . import bench_simulate

ROOT = Path(__file__).resolve().parent.parent
CLS = ROOT / "comparisons" / "scenarios" / "closed-loop-slew.toml"


def sweep_time(points: int, workers: int) -> float:
    """Wall time (s) of ``sadacs sweep`` over ``points`` kp values of closed-loop-slew (ci)."""
    kps = np.linspace(100.0, 600.0, points)
    vary = "controllers.0.kp=[" + ",".join(f"{k:.6g}" for k in kps) + "]"
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sweep.csv"
        cmd = [sys.executable, "-m", "comparisons.cli", "sweep", str(CLS), "--variant", "ci", "--vary", vary,
               "-o", str(out), "-q"]
        if workers > 1:
            cmd += ["--workers", str(workers)]
        t0 = time.perf_counter()
        r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        dt = time.perf_counter() - t0
        if r.returncode != 0:
            raise RuntimeError(f"sweep failed ({r.returncode}): {r.stderr[-2000:]}")
    return dt


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, {platform.system()}"


def machine_probe(repeats: int = 5) -> dict:
    """Fixed workloads that none of our code is in, timed (best of ``repeats``) in the same run as
    the targets: the machine's phase (these shared VMs vary by up to 2x between hours), so that
    reports of different runs can be compared. ``python_ms``: a 10^6-iteration pure Python
    loop; ``eigh_ms``: 100 dense symmetric eigensolutions of order 54 on one BLAS thread (a
    mode update's size on paper-tree-slew)."""
    from threadpoolctl import threadpool_limits

    def best(f):
        out = []
        for _ in range(repeats):
            t = time.perf_counter()
            f()
            out.append(time.perf_counter() - t)
        return 1e3 * min(out)

    def py():
        x = 0.0
        for i in range(1_000_000):
            x += i * 0.5
        return x

    A = np.random.default_rng(0).standard_normal((54, 54))
    A = A @ A.T
    with threadpool_limits(1, "blas"):
        eig = best(lambda: [np.linalg.eigh(A) for _ in range(100)])
    return {"python_ms": best(py), "eigh_ms": eig}


def _probe_lines(m: dict) -> list[str]:
    """The machine probe's figures (before and after the measurements), if the run has them."""
    a, b = m.get("probe_before"), m.get("probe_after")
    if not a or not b:
        return []
    return [f"Machine phase (fixed workloads outside our code, best of 5, before / after the measurements; "
            f"compare with another report's to tell code from machine): a 10^6-iteration Python loop "
            f"{a['python_ms']:.0f} / {b['python_ms']:.0f} ms, 100 eigensolutions of order 54 on one BLAS thread "
            f"{a['eigh_ms']:.0f} / {b['eigh_ms']:.0f} ms.", ""]


def _update_lines(line) -> list[str]:
    """paper-chain4's mode-update targets (issue 11) at the file's threshold, from
    ``reports/update-study/paper-chain4`` (``python -m comparisons.update_study``), and the
    largest threshold of the study that meets each."""
    import json

    import pandas as pd
    d = ROOT / "reports" / "update-study" / "paper-chain4"
    if not (d / "summary.json").is_file():
        return [line("paper-chain4 mode updates at the default setting (tip within 10 % of 0.25 deg, residual "
                     "<= 1 %, vibration within 10 % of the reference)", "not measured", False,
                     "`python -m comparisons.update_study` not run")]
    s = json.loads((d / "summary.json").read_text())
    df = pd.read_csv(d / "cases.csv")
    if "scheme" in df:
        df = df[df["scheme"] == "centred, deviation"].reset_index(drop=True)      # sadacs's own
    at = df[np.isclose(df["threshold_deg"], s["file_threshold_deg"])]
    if at.empty:
        return [line("paper-chain4 mode updates at the default setting", "the file's threshold not in the study",
                     False, "reports/update-study/paper-chain4")]
    r = at.iloc[0]
    fine = df["threshold_deg"].min()
    how = f"reports/update-study/paper-chain4 ({s['variant'] or 'full'} size, {s['file_threshold_deg']:g} deg)"

    def largest(ok):
        good = df[df[ok]]["threshold_deg"]
        return f"; met from {good.max():g} deg down" if len(good) and bool(df[df["threshold_deg"] <= good.max()][ok].all()) \
            else ("; met at " + ", ".join(f"{x:g}" for x in good) + " deg" if len(good) else "; not met at any threshold studied")
    return [
        line(f"paper-chain4 at the default update setting: `{s['channel']}` within 10 % of its value at {fine:g} deg",
             f"{r['channel_change']:.1%} off ({r['channel_error']:.4g} against {df.iloc[-1]['channel_error']:.4g})"
             + largest("channel_ok"), bool(r["channel_ok"]), how),
        line("paper-chain4 at the default update setting: per-update projection residual <= 1 %",
             f"{r['residual_max']:.1%} (largest of {int(r['mode_updates'])} updates)" + largest("residual_ok"),
             bool(r["residual_ok"]), how),
        *([f"| (the same residual off the new configuration's rigid motions, which no flexible mode may carry) | "
           f"{r['residual_flexible_max']:.1%} | reading | {how} |"] if "residual_flexible_max" in r else []),
        line("paper-chain4 at the default update setting: residual vibration after the loads within 10 % of the "
             "reference's rms", f"{r['vibration_ratio']:.2f} x the reference's" + largest("vibration_ok"),
             bool(r["vibration_ok"]), how)]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default="reports/performance.md")
    ap.add_argument("--reuse", action="store_true", help="no new measurements: reports/performance.json")
    args = ap.parse_args(argv)
    import json
    store = Path(args.out).with_suffix(".json")
    if args.reuse:
        m = json.loads(store.read_text())
    else:
        m = {"probe_before": machine_probe(),
             "bench": bench_simulate.main(["--repeats", str(args.repeats)]),
             "sweep_1": sweep_time(args.points, 1), "sweep_2": sweep_time(args.points, 2),
             "points": args.points, "machine": machine(), "date": time.strftime("%Y-%m-%d"),
             "probe_after": machine_probe()}
        store.write_text(json.dumps(m, indent=1, default=float))
    rows = {r["scenario"]: r for r in m["bench"]}
    s1, s2 = m["sweep_1"], m["sweep_2"]
    args.points = m["points"]
    scale = 1000.0 / args.points

    def line(target, value, ok, how):
        return f"| {target} | {value} | {'met' if ok else '**not met**'} | {how} |"

    hp, sp, pt = rows["hub-plate"], rows["spin-up-beam"], rows["paper-tree-slew"]
    pt_total = pt["loop_cold_s"]
    best_sweep = min(s1, s2) * scale
    lines = [
        "# Performance against the targets", "",
        f"Generated by `python -m comparisons.performance` on {m['date']}; machine: {m['machine']} "
        "(a shared virtual machine: figures vary by +-30 % between runs; ratios measured side by side are firmer). "
        "Details: `reports/bench_simulate.md`.", "",
        *_probe_lines(m), 
        "## Issue 11: one plant, one compiled loop", "",
        "| target | measured | | how |", "|---|---|---|---|",
        line("fast loop <= 5 us/step on hub-plate (recording included)", f"{hp['us_per_step_warm']:.1f} us/step",
             hp["us_per_step_warm"] <= 5, "bench_simulate, loop warm (mode updates from the cache)"),
        line("fast loop <= 5 us/step on the hub-plus-strip class (spin-up-beam)", f"{sp['us_per_step_warm']:.1f} us/step",
             sp["us_per_step_warm"] <= 5, "same"),
        line("100 s of full-size paper-tree-slew <= 0.1 s including mode updates", f"{pt_total:.3f} s "
             f"({pt['mode_updates']} updates)", pt_total <= 0.1, "bench_simulate, loop cold (every update merges and solves)"),
        line("a mode update <= 1 ms on paper-tree-slew", f"{pt['update_ms']:.2f} ms (the model at the new angles "
             f"{pt['update_model_ms']:.2f} ms, the state carried across the rest)", pt["update_ms"] <= 1.0,
             "median over the run's update configurations, timed as the run does it") if "update_model_ms" in pt else
        line("a mode update <= 1 ms on paper-tree-slew", f"{pt['update_ms']:.2f} ms", pt["update_ms"] <= 1.0,
             "median over the run's update configurations (the model at the new angles, outside the run's context)"),
        line("1,000 gain variants of closed-loop-slew (ci) <= 1 min", f"{best_sweep:.0f} s "
             f"(1 process {s1 * scale:.0f} s, 2 workers {s2 * scale:.0f} s)", best_sweep <= 60,
             f"`sadacs sweep` over {args.points} kp values" + (", scaled to 1,000" if args.points != 1000 else "")),
        *_update_lines(line),
        "", "Compiled against Python loop, per step (same run): " + ", ".join(
            f"{r['scenario']} {r['speedup_vs_python']:.0f}x" for r in rows.values()) + ".", "",
        "## Issue 12: run time against error", "",
        "| target | measured | | how |", "|---|---|---|---|",
        line("1,000-point gain sweep of closed-loop-slew (ci) within 5 min on 2 cores", f"{s2 * scale:.0f} s",
             s2 * scale <= 300, "`sadacs sweep --workers 2`"),
    ]
    for name, need in (("paper-tree-slew", 300.0), ("hub-plate", 30.0)):
        # the target is at full size (`sadacs bench FILE --out reports/work-precision/NAME-full`);
        # the ci-size fronts (`--variant ci`) are reported beside it
        found = False
        for d in (f"{name}-full", name):
            f = ROOT / "reports" / "work-precision" / d / "summary.json"
            if not f.is_file():
                continue
            found = True
            w = json.loads(f.read_text())
            size = w.get("variant") or "full"
            sp = [x["speedup"] for x in w["speedups"]]
            val = (f"{min(sp):.0f}x - {max(sp):.0f}x at {len(sp)} levels" if sp else "no shared error level")
            lines.append(line(f"matched-accuracy speedup >= {need:.0f}x on {name} (target: full size) at every level "
                              f"both fronts reach", val + f" ({size} size)",
                              size == "full" and bool(sp) and min(sp) >= need, f"reports/work-precision/{d}"))
            spr = [x["speedup_resolved"] for x in w["speedups"] if "speedup_resolved" in x]
            if spr:     # the same levels, errors closer than the truth's error bar taken as equal:
                        # a reading beside the target's, not the target's status
                lines.append(f"| (the same levels read with errors within the truth's error bar, "
                             f"{w['truth_error_bar']:.2g}, taken as equal) | {min(spr):.0f}x - {max(spr):.0f}x "
                             f"({size} size) | reading | reports/work-precision/{d} |")
            rng = w.get("fast_front_errors")
            where = ""
            if rng:
                # the range it holds over: one level when the fast front's errors lie within the
                # truth's error bar of each other (full-size paper-tree-slew: all at its floor)
                one = rng[1] - rng[0] <= w["truth_error_bar"]
                where = (f" at the one error level the fast front reaches ({rng[0]:.3g}: its errors lie within "
                         f"the truth's bar)" if one else f" over the fast front's errors {rng[0]:.3g} - {rng[1]:.3g}")
            lines.append(line(f"sadacs front below Exudyn's on {name} ({size} size)", str(w["fast_front_below"]) + where,
                              bool(w["fast_front_below"]), f"reports/work-precision/{d}"))
        if not found:
            lines.append(f"| matched-accuracy speedup >= {need:.0f}x on {name} | not measured | **not met** | "
                         f"`sadacs bench` not run |")
    sl = ROOT / "reports" / "scale_laws.json"
    if sl.is_file():
        ex = json.loads(sl.read_text())
        for fam in ("bodies", "modes"):
            e = ex[fam]
            alone = (f"; the sample loop alone {e['sample_loop_alone']:.2f}" if e.get("sample_loop_alone") is not None
                     else "")
            lines.append(line(f"loop cost growth exponent <= 1.2 in {fam}",
                              f"{e['loop']:.2f}, steepest {e['loop_steepest']}{alone} (Exudyn {e['reference']:.2f})",
                              e["loop"] <= 1.2, "reports/scale_laws.md"))
    else:
        lines.append("| loop cost growth exponent <= 1.2 in retained modes and bodies | not measured | **not met** | "
                     "`python -m comparisons.scale_laws` not run |")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
