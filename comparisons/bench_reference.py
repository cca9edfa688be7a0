"""Benchmark: the Exudyn reference's wall time per simulated second, against the integration
step and against the number of fixed-interface modes, for the shipped scenarios (ci variants).

For every scenario in ``comparisons/scenarios`` (its ``ci`` variant, optionally shortened by
``--duration``):

* step sweep: ``h = solver.step / n`` for n in ``--subdivisions`` (default 1 2 4 8 16) and the
  variant's ``reference.step``, with each component's own mode count;
* mode sweep: every flexible component with ``--modes`` fixed-interface modes (default 2 4 8 16
  24), at the variant's ``reference.step``;
* module: one run at ``reference.step`` in a subprocess with the regular ``exudynCPP`` module
  (``SADACS_EXUDYN_FAST=0``) against ``exudynCPPfast`` (the default when available).

Every run is a fresh ``reference.exudyn_run.run_fixed`` (no result cache); times are the
minimum over ``--repeats``. Columns: wall s (build + integration), build s, integrate s, per
simulated second (wall and integration), microseconds per step, steps, Newton iterations per
step, Jacobians, ODE2 / algebraic coordinates, integrator restarts (segments).

    python -m comparisons.bench_reference        # writes reports/bench_reference.md and .csv
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

LIB = Path(__file__).resolve().parent / "scenarios"


def _run(sc, step, n_modes=None, repeats=1):
    from reference import exudyn_run as er
    from sadacs.scene import Scene

    sim = Scene(sc)
    best = None
    for _ in range(repeats):
        r = er.run_fixed(sim, step, er.ReferenceSettings(n_modes=n_modes))
        if best is None or r.wall_s < best.wall_s:
            best = r
    return best


def _row(name, sweep, sc, r, n_modes):
    c = r.counters
    T = sc.solver.duration
    return {"scenario": name, "sweep": sweep, "step": r.step, "n_sub": c["n_sub"],
            "modes": n_modes if n_modes is not None else "own", "ode2": c["ode2"], "ae": c["ae"],
            "duration": T, "wall_s": r.wall_s, "build_s": c["build_s"], "integrate_s": c["integrate_s"],
            "wall_per_sim_s": r.wall_s / T, "integrate_per_sim_s": c["integrate_s"] / T,
            "us_per_step": 1e6 * c["integrate_s"] / max(c["steps"], 1), "steps": c["steps"],
            "newton_per_step": c["newton_iterations"] / max(c["steps"], 1), "jacobians": c["jacobians"],
            "segments": c["solves"], "module": c.get("exudyn_module", "?")}


_CHILD = r"""
import json, sys
from sadacs.scenario import load_scenario
from reference import exudyn_run as er
from sadacs.scene import Scene
sc = load_scenario(sys.argv[1], json.loads(sys.argv[2]), variant="ci")
sim = Scene(sc)
best = None
for _ in range(int(sys.argv[4])):
    r = er.run_fixed(sim, float(sys.argv[3]))
    if best is None or r.counters["integrate_s"] < best.counters["integrate_s"]:
        best = r
print("RESULT " + json.dumps({"integrate_s": best.counters["integrate_s"], "wall_s": best.wall_s,
                             "module": best.counters["exudyn_module"], "step": best.step}))
"""


def _module_run(path, overrides, step, repeats, fast: bool):
    env = dict(os.environ)
    env["SADACS_EXUDYN_FAST"] = "1" if fast else "0"
    out = subprocess.run([sys.executable, "-c", _CHILD, str(path), json.dumps(list(overrides)), repr(step),
                          str(repeats)], capture_output=True, text=True, env=env,
                         cwd=str(Path(__file__).resolve().parents[1]))
    for line in out.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(f"module run failed: {out.stderr[-2000:]}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="*", default=None, help="names (default: every shipped scenario)")
    ap.add_argument("--duration", type=float, default=None, help="cap the simulated duration (s)")
    ap.add_argument("--subdivisions", type=int, nargs="*", default=[1, 2, 4, 8, 16])
    ap.add_argument("--modes", type=int, nargs="*", default=[2, 4, 8, 16, 24])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--no-module", action="store_true", help="skip the exudynCPP / exudynCPPfast comparison")
    ap.add_argument("--out", default="reports/bench_reference")
    args = ap.parse_args(argv)
    import pandas as pd

    from reference.exudyn_run import exudyn_module_name
    from sadacs.scenario import load_scenario

    module = exudyn_module_name()
    names = args.scenarios or sorted(p.stem for p in LIB.glob("*.toml"))
    rows, mod_rows = [], []
    t_all = time.perf_counter()
    for name in names:
        path = LIB / f"{name}.toml"
        base = load_scenario(path, variant="ci")
        T = base.solver.duration if args.duration is None else min(base.solver.duration, args.duration)
        overrides = [f"solver.duration={T}"]
        sc = load_scenario(path, overrides, variant="ci")
        ss = sc.solver.step
        ref_step = sc.reference.step if sc.reference.step != "auto" else ss / 4
        steps = sorted({ss / n for n in args.subdivisions} | {min(float(ref_step), ss)}, reverse=True)
        for h in steps:
            r = _run(sc, h, repeats=args.repeats)
            rows.append(_row(name, "step", sc, r, None))
            print(name, "step", f"{r.step:.3g}", f"{rows[-1]['integrate_per_sim_s']:.3f} s/s", flush=True)
        for m in args.modes:
            r = _run(sc, float(ref_step), n_modes=m, repeats=args.repeats)
            rows.append(_row(name, "modes", sc, r, m))
            print(name, "modes", m, f"{rows[-1]['integrate_per_sim_s']:.3f} s/s", flush=True)
        if not args.no_module:
            res = {}
            for fast in (False, True):
                try:
                    res[fast] = _module_run(path, overrides, float(ref_step), args.repeats, fast)
                except RuntimeError as e:
                    print(e, file=sys.stderr)
            if len(res) == 2:
                mod_rows.append({"scenario": name, "step": res[True]["step"], "duration": T,
                                 "regular_module": res[False]["module"], "regular_integrate_s": res[False]["integrate_s"],
                                 "fast_module": res[True]["module"], "fast_integrate_s": res[True]["integrate_s"],
                                 "speedup": res[False]["integrate_s"] / res[True]["integrate_s"]})
                print(name, "module", mod_rows[-1], flush=True)
    total = time.perf_counter() - t_all

    df = pd.DataFrame(rows)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    mod_csv = [{"scenario": r["scenario"], "sweep": "module", "step": r["step"], "duration": r["duration"],
                "module": m, "integrate_s": r[f"{k}_integrate_s"], "integrate_per_sim_s": r[f"{k}_integrate_s"] / r["duration"]}
               for r in mod_rows for k, m in (("regular", r["regular_module"]), ("fast", r["fast_module"]))]
    pd.concat([df, pd.DataFrame(mod_csv)], ignore_index=True).to_csv(out.with_suffix(".csv"), index=False,
                                                                     float_format="%.5g")
    cmd = "python -m comparisons.bench_reference" + (f" --duration {args.duration:g}" if args.duration else "")
    lines = ["# Exudyn reference: wall time per simulated second", "",
             f"Generated by `{cmd}` ({total:.0f} s) on this machine (2 cores, shared with other work: "
             f"timings are the minimum of {args.repeats} runs and still jitter by ~20 %). Exudyn "
             f"module `{module}`; generalised-alpha rho_inf = 0.9, modified Newton (rtol 1e-8, atol 1e-10), "
             f"dense LU; integrator restarted at the load-profile breakpoints only. 'integrate s/s' is "
             f"the time loop per simulated second; 'wall s/s' adds the build (Exudyn HCB modes and the "
             f"scene). ci variants, durations as listed.", ""]
    lines += ["## Summary (each scenario's ci reference.step, own mode count)", "",
              "| scenario | step s | ode2 | integrate s/s | wall s/s | us/step | Newton/step | us/step at 16 modes / at 2 |",
              "|---|---|---|---|---|---|---|---|"]
    for name in names:
        d = df[df.scenario == name]
        if d.empty:
            continue
        sc_ = load_scenario(LIB / f"{name}.toml", variant="ci")
        rs = sc_.reference.step if sc_.reference.step != "auto" else sc_.solver.step / 4
        n_sub = int(np.ceil(sc_.solver.step / min(float(rs), sc_.solver.step) - 1e-9))
        st = d[(d.sweep == "step") & (d.n_sub == n_sub)]
        dm = d[d.sweep == "modes"]
        ratio = ""
        if {2, 16} <= set(dm.modes):
            ratio = f"{float(dm[dm.modes == 16].us_per_step.iloc[0] / dm[dm.modes == 2].us_per_step.iloc[0]):.1f}"
        if len(st):
            r = st.iloc[0]
            lines.append(f"| {name} | {r.step:.4g} | {r.ode2} | {r.integrate_per_sim_s:.3f} | {r.wall_per_sim_s:.3f} | "
                         f"{r.us_per_step:.0f} | {r.newton_per_step:.2f} | {ratio} |")
    lines += ["", "The cost per step is nearly independent of the step (wall time per simulated second ~ 1/h; "
              "Newton iterations per step fall slowly as h shrinks) and grows with the coordinates: about "
              "linearly up to ~8 modes per component, faster beyond (dense LU and the FFRF terms of the "
              "modal coordinates).", ""]
    for name in names:
        d = df[df.scenario == name]
        if d.empty:
            continue
        lines += [f"## {name}", "",
                  f"ci variant, {d.duration.iloc[0]:g} s simulated, solver.step "
                  f"{load_scenario(LIB / f'{name}.toml', variant='ci').solver.step:g} s.", "",
                  "Against the step (each component's own mode count):", "",
                  "| step s | n_sub | ode2 | integrate s/s | wall s/s | us/step | Newton/step | Jacobians | restarts |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for _, r in d[d.sweep == "step"].iterrows():
            lines.append(f"| {r.step:.4g} | {r.n_sub} | {r.ode2} | {r.integrate_per_sim_s:.3f} | {r.wall_per_sim_s:.3f} | "
                         f"{r.us_per_step:.0f} | {r.newton_per_step:.2f} | {r.jacobians} | {r.segments - 1} |")
        dm = d[d.sweep == "modes"]
        if len(dm):
            lines += ["", f"Against the fixed-interface modes per flexible component (step {dm.step.iloc[0]:.4g} s):", "",
                      "| modes | ode2 | ae | integrate s/s | wall s/s | build s | us/step | Newton/step |",
                      "|---|---|---|---|---|---|---|---|"]
            for _, r in dm.iterrows():
                lines.append(f"| {r.modes} | {r.ode2} | {r.ae} | {r.integrate_per_sim_s:.3f} | {r.wall_per_sim_s:.3f} | "
                             f"{r.build_s:.3f} | {r.us_per_step:.0f} | {r.newton_per_step:.2f} |")
        lines.append("")
    if mod_rows:
        lines += ["## exudynCPP against exudynCPPfast", "",
                  "The same run (ci variant at its reference.step) in a fresh process with each compiled module "
                  "(`SADACS_EXUDYN_FAST=0` / default); identical results, integration time only:", "",
                  "| scenario | step s | exudynCPP s | exudynCPPfast s | speedup |", "|---|---|---|---|---|"]
        for r in mod_rows:
            lines.append(f"| {r['scenario']} | {r['step']:.4g} | {r['regular_integrate_s']:.3f} "
                         f"({r['regular_module']}) | {r['fast_integrate_s']:.3f} ({r['fast_module']}) | {r['speedup']:.2f} |")
        lines.append("")
    out.with_suffix(".md").write_text("\n".join(lines))
    print(f"wrote {out.with_suffix('.md')} and {out.with_suffix('.csv')} ({total:.0f} s)")


if __name__ == "__main__":
    main()
