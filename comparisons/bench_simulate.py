"""Benchmark: wall time of the fast solver, setup, loop and mode updates apart, compiled and
Python loops side by side in one run.

For every shipped scenario (full size), ``--duration`` s simulated (default 100) at the
scenario's own settings; each figure is the median of ``--repeats`` runs, the two loops and the
cold/warm runs interleaved so that the shared machine's load falls on all alike:

* ``setup`` : ``Simulator(...)`` with a warm reduction cache (merge + eigensolution at t = 0);
* ``loop cold`` : a run on a fresh simulator (every mode update merges and solves);
* ``loop warm`` : the same simulator run again (mode updates from its cache): the sample loop;
* ``python`` : the Python loop (``run(loop="python")``) over ``--python-duration`` s, per step;
* ``update`` : one mode update as the run does it, at each configuration the run updated at,
  cache cleared, median: the model at the new angles (merge, eigensolution, residual
  flexibility, input/output maps; column ``model ms``) and the flexible state carried across.

    python -m comparisons.bench_simulate        # writes reports/bench_simulate.md and .csv
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from sadacs.scenario import load_scenario
from sadacs.flexible import map_state
from sadacs.simulate import Simulator, one_blas_thread

LIB = Path(__file__).resolve().parent / "scenarios"


def _update_ms(sim, result, n_max=40) -> tuple[float, float]:
    """Median wall time (ms) of a mode update at the run's update configurations, timed as the
    run does it (inside its one-BLAS-thread context; entering that context costs 0.05 ms and a
    run enters it once): (the model at the new angles: merge, eigensolution, residual
    flexibility, input/output maps; that plus carrying the flexible state across,
    ``map_state``, i.e. all a run spends on an update outside the sample loop)."""
    s = sim.system
    base = s.initial_angles()
    configs = [base.copy()]               # the run's first model: at the initial angles
    for u in result.updates[:n_max]:
        angles = base.copy()
        for i, (h, a) in enumerate(s.free_axes):
            angles[h, a] = u.get("model_angles", u["free_angles"])[i]     # where the run merged
        configs.append(angles)
    model, whole = [], []
    with one_blas_thread():
        for prev, angles in zip(configs[:-1], configs[1:]):
            sim.mode_cache.clear()
            old = sim.flexible_at(prev)
            old.merged.L_stack                      # (the run has it from the update before)
            eta = np.full(old.r, 1e-3)
            u_in = np.ones(old.Bm.shape[1])
            sim.mode_cache.clear()
            t0 = time.perf_counter()
            new = sim.flexible_at(angles, keep=old.r)
            t1 = time.perf_counter()
            map_state(old, new, s.comps, eta, 2 * eta, u_in, carry=sim.update_carry)
            t2 = time.perf_counter()
            model.append(t1 - t0)
            whole.append(t2 - t0)
    if not model:
        return float("nan"), float("nan")
    return 1e3 * float(np.median(model)), 1e3 * float(np.median(whole))


def bench(path: Path, duration: float, py_duration: float, repeats: int) -> dict:
    sc = load_scenario(path, [f"solver.duration={duration}"])
    sc_py = load_scenario(path, [f"solver.duration={py_duration}"])
    Simulator(sc).run(progress=False)             # compile / warm every cache once
    setup, cold, warm, py, py_steps = [], [], [], [], 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        sim = Simulator(sc)
        setup.append(time.perf_counter() - t0)
        r = sim.run(progress=False)
        cold.append(r.counters["loop_s"])
        warm.append(sim.run(progress=False).counters["loop_s"])
        sp = Simulator(sc_py)
        rp = sp.run(progress=False, loop="python")
        py.append(rp.counters["loop_s"] / max(rp.counters["steps"], 1))
        py_steps = rp.counters["steps"]
    steps = r.counters["steps"]
    upd_model, upd = _update_ms(sim, r)
    rigid = Simulator(sc, flexible=False)
    rigid.run(progress=False)
    rig = float(np.median([rigid.run(progress=False).counters["loop_s"] for _ in range(repeats)]))
    med = lambda x: float(np.median(x))  # noqa: E731
    return {"scenario": sc.name, "simulated_s": duration, "step_s": sc.solver.step, "steps": steps,
            "setup_s": med(setup), "loop_cold_s": med(cold), "loop_warm_s": med(warm),
            "us_per_step_cold": 1e6 * med(cold) / steps, "us_per_step_warm": 1e6 * med(warm) / steps,
            "us_per_step_rigid_only": 1e6 * rig / steps,
            "us_per_step_python": 1e6 * med(py), "python_steps": py_steps,
            "speedup_vs_python": med(py) / (med(warm) / steps),
            "mode_updates": r.counters["mode_updates"], "update_ms": upd, "update_model_ms": upd_model,
            "modes": sim.fb.r if sim.fb is not None else 0, "n_out": sim.n_out, "n_in": sim.n_in}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=100.0)
    ap.add_argument("--python-duration", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default="reports/bench_simulate")
    args = ap.parse_args(argv)
    import pandas as pd

    rows = []
    for path in sorted(LIB.glob("*.toml")):
        rows.append(bench(path, args.duration, args.python_duration, args.repeats))
        print({k: (round(v, 4) if isinstance(v, float) else v) for k, v in rows[-1].items()}, flush=True)
    df = pd.DataFrame(rows)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    df.to_csv(out.with_suffix(".csv"), index=False, float_format="%.4g")
    lines = ["# Fast solver wall time", "",
             f"Generated by `python -m comparisons.bench_simulate`: {args.duration:g} s simulated per scenario (full "
             f"size) at its own step and cutoff, median of {args.repeats} interleaved runs on this 2-core machine "
             f"(shared: expect +-30 % between runs; ratios within one run are firmer). Loop cold: fresh simulator, "
             "every mode update merges and solves; warm: the same simulator again (updates from its cache), i.e. the "
             f"sample loop itself; Python: the Python loop (`run(loop=\"python\")`, {args.python_duration:g} s). "
             "Update: one mode update at the run's update configurations, cache cleared, timed as the run does it "
             "(model ms: merge, eigensolution, residual flexibility and maps; update ms: that and the state carried "
             "across).", "",
             "| scenario | step s | steps | setup s | loop cold s | loop warm s | us/step warm | us/step rigid only | "
             "us/step Python | compiled / Python | mode updates | model ms | update ms | modes |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scenario']} | {r['step_s']:g} | {r['steps']} | {r['setup_s']:.3f} | {r['loop_cold_s']:.3f} | "
                     f"{r['loop_warm_s']:.3f} | {r['us_per_step_warm']:.1f} | {r['us_per_step_rigid_only']:.1f} | "
                     f"{r['us_per_step_python']:.0f} | {r['speedup_vs_python']:.0f}x | {r['mode_updates']} | "
                     f"{r['update_model_ms']:.2f} | {r['update_ms']:.2f} | {r['modes']} |")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    return rows


if __name__ == "__main__":
    main()
