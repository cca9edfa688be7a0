"""Scale laws: cost per simulated second of both codes as the problem grows, with fitted
growth exponents.

    python -m comparisons.scale_laws              # writes reports/scale_laws.{md,csv,png}
    python -m comparisons.scale_laws --quick      # fewer sizes, no reference

Scenes come from a generator (:func:`chain`): a rigid hub carrying a chain of thin aluminium
plates, each on a one-axis gimbal at the previous one's tip (axes alternating out of plane and
in plane), driven by a bang-bang torque at the first hinge; the tip of the last plate is
recorded. Three families:

* **bodies** 2 .. 20 (plates 1 .. 19, 6 fixed-interface modes each, every system mode up to
  60 Hz retained);
* **modes** one plate with 5 .. 200 fixed-interface modes, all retained (cutoff far above);
* **mesh** one plate of 600 .. 20,000 nodes (hex27), 8 modes: set-up (FE assembly and the
  Craig-Bampton reduction, no cache) and loop apart.

Per point: the fast solver's set-up (warm reduction cache except in the mesh family), its loop
per simulated second (compiled loop, mode updates from a cold mode cache included), and the
Exudyn reference's wall time per simulated second at a fixed step (``reference.step``; the
bodies and modes families). Exponents are least-squares slopes of log(cost) on log(size) over
the points beyond the smallest (where fixed costs dominate less).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from sadacs import from_dict
from sadacs.simulate import Simulator

AL = {"E": 70e9, "nu": 0.33, "rho": 2700.0}


def chain(n_plates: int, modes: int = 6, divisions=(12, 1, 1), cutoff_hz: float = 60.0,
          duration: float = 2.0, step: float = 0.01, ref_step: float = 2.5e-3) -> dict:
    """A scene dict: hub + ``n_plates`` plates (1 m x 0.2 m x 10 mm) in a chain."""
    comp = {"shape": "box", "size": [1.0, 0.2, 0.01], "corner": [0.0, -0.1, -0.005],
            "divisions": list(divisions), "element": "hex27", "material": "al",
            "fixed_interface_modes": modes, "interfaces": {"root": {"face": "x-"}, "tip": {"face": "x+"}},
            "sensors": {"end": {"point": [1.0, 0.0, 0.0]}}}
    bodies = [{"name": "hub", "component": "bus"}]
    hinges = []
    for i in range(n_plates):
        bodies.append({"name": f"p{i}", "component": "plate"})
        inboard = "hub.port" if i == 0 else f"p{i - 1}.tip"
        hinges.append({"name": f"h{i}", "inboard": inboard, "outboard": f"p{i}.root", "sequence": "123",
                       "free": [False, True, False] if i % 2 == 0 else [False, False, True]})
    return {
        "name": f"chain-{n_plates + 1}b-{modes}m", "materials": {"al": AL},
        "components": {"plate": comp, "bus": {"shape": "rigid", "mass": 200.0, "com": [0, 0, 0],
                                              "inertia": [[40.0, 0, 0], [0, 40.0, 0], [0, 0, 40.0]],
                                              "interfaces": {"port": {"point": [0.5, 0, 0]}},
                                              "sensors": {"c": {"point": [0, 0, 0]}}}},
        "bodies": bodies, "hinges": hinges,
        "loads": [{"kind": "gimbal_torque", "hinge": "h0", "axis": 2,
                   "profile": {"kind": "bang_bang", "peak": 2.0, "start": 0.0, "duration": 1.0}}],
        "outputs": {"channels": [f"sensor.p{n_plates - 1}.end.disp", "hinge.h0.angle2"]},
        "solver": {"duration": duration, "step": step, "cutoff_hz": cutoff_hz, "residual": True,
                   "modal_damping": 0.005, "update_threshold_deg": 5.0},
        "reference": {"step": ref_step, "tolerance": 1e-3},
    }


def _fast(sc, repeats: int, cache_dir=None) -> dict:
    t0 = time.perf_counter()
    sim = Simulator(sc, cache_dir)
    setup = time.perf_counter() - t0
    sim.run(progress=False)
    loops = []
    for _ in range(repeats):
        sim.mode_cache.clear()
        res = sim.run(progress=False)
        loops.append(res.counters["loop_s"])
    # the sample loop alone (no mode updates: a merge and an eigensolution each, cubic in the
    # merged size), to tell the two apart
    still = Simulator(sc, cache_dir, mode_updates=False)
    still.run(progress=False)
    bare = [still.run(progress=False).counters["loop_s"] for _ in range(repeats)]
    r = sim.fb.r if sim.fb is not None else 0
    return {"setup_s": setup, "fast_s_per_s": float(np.median(loops)) / sc.solver.duration, "retained": r,
            "nx": sim.fb.merged.nx if sim.fb is not None else 0, "mode_updates": int(res.counters["mode_updates"]),
            "loop_only_s_per_s": float(np.median(bare)) / sc.solver.duration}


def _reference(sc) -> tuple[float, float]:
    """Exudyn's integration time per simulated second at reference.step, halving the step (at
    most three times) where Newton fails; nan if it never runs."""
    from reference.exudyn_run import run_reference
    h = float(sc.reference.step)
    for _ in range(4):
        try:
            r = run_reference(sc, step=h, use_cache=False, modes_cache={})
            return r.counters.get("integrate_s", r.wall_s) / sc.solver.duration, r.step
        except RuntimeError as e:
            print(f"  reference of {sc.name} at step {h:g} s failed ({str(e)[:80]}...): halving", flush=True)
            h /= 2
    return float("nan"), float("nan")


def exponent(x, y) -> float:
    x, y = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    if len(x) < 2:
        return float("nan")
    return float(np.polyfit(x, y, 1)[0])


def local_slopes(x, y) -> np.ndarray:
    """The slopes of log(y) on log(x) between successive sizes (a fitted exponent can hide a
    steep last step)."""
    x, y = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    return np.diff(y) / np.diff(x)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-reference", action="store_true")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--ref-max-modes", type=int, default=100,
                    help="no reference above this many modes (at 200 its Newton needs steps below 0.6 ms: many minutes)")
    ap.add_argument("--out", default="reports/scale_laws")
    ap.add_argument("--reuse", action="store_true", help="no runs: rewrite the report from OUT.csv")
    a = ap.parse_args(argv)
    import tempfile

    import pandas as pd
    if a.reuse:
        return report(pd.read_csv(Path(a.out).with_suffix(".csv")), Path(a.out))
    with_ref = not (a.quick or a.no_reference)
    rows = []
    # one untimed run first: the process's one-off costs (loading the compiled kernels) are no
    # point's (the first point's set-up read 0.34 s against 0.003 s for the next)
    with tempfile.TemporaryDirectory() as tmp:
        _fast(from_dict(chain(1)), 1, cache_dir=Path(tmp))
    bodies = [2, 3, 5, 8, 12, 20] if not a.quick else [2, 3, 5]
    modes = [5, 10, 20, 50, 100, 200] if not a.quick else [5, 10, 20]
    nodes_div = [(24, 2, 1), (48, 4, 1), (96, 6, 1), (160, 10, 1)] if not a.quick else [(24, 2, 1), (48, 4, 1)]
    # every point's set-up from an empty reduction cache (FE assembly and reduction included; a warm
    # cache made the set-up column the cache's: a modes "exponent" of -1.1)
    for n in bodies:
        sc = from_dict(chain(n - 1))
        with tempfile.TemporaryDirectory() as tmp:
            row = {"family": "bodies", "size": n, **_fast(sc, a.repeats, cache_dir=Path(tmp))}
        if with_ref:
            row["reference_s_per_s"], row["reference_step"] = _reference(sc)
        rows.append(row)
        print(row, flush=True)
    for m in modes:
        sc = from_dict(chain(1, modes=m, divisions=(40, 4, 1), cutoff_hz=1e6))
        with tempfile.TemporaryDirectory() as tmp:
            row = {"family": "modes", "size": m, **_fast(sc, a.repeats, cache_dir=Path(tmp))}
        if with_ref and m <= a.ref_max_modes:
            row["reference_s_per_s"], row["reference_step"] = _reference(sc)
        rows.append(row)
        print(row, flush=True)
    for div in nodes_div:
        sc = from_dict(chain(1, modes=8, divisions=div))
        nodes = (2 * div[0] + 1) * (2 * div[1] + 1) * (2 * div[2] + 1)
        with tempfile.TemporaryDirectory() as tmp:
            row = {"family": "mesh", "size": nodes, **_fast(sc, a.repeats, cache_dir=Path(tmp))}
        rows.append(row)
        print(row, flush=True)
    df = pd.DataFrame(rows)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    df.to_csv(out.with_suffix(".csv"), index=False, float_format="%.5g")
    return report(df, out)


def _footing(d, col: str):
    """The rows of a family on one footing for ``col``: for the reference, those at the family's
    usual step (a point whose Newton iteration needed a smaller step costs more for that reason:
    the 100- and 200-mode points ran at 1/4 and 1/8 of the step, and fitting them made the
    modes exponent 2.32 where the points at one step give 1.87)."""
    d = d.dropna(subset=[col])
    if col == "reference_s_per_s" and "reference_step" in d and len(d):
        d = d[np.isclose(d["reference_step"], d["reference_step"].max())]
    return d


def report(df, out: Path) -> None:
    """The figure and the Markdown report of a table of measurements."""
    def fit(fam, col):
        d = _footing(df[df.family == fam], col) if col in df else df.iloc[0:0]
        d = d.iloc[1:] if len(d) > 2 else d
        return exponent(d["size"], d[col]) if len(d) >= 2 else float("nan")

    def steepest(fam, col):
        d = _footing(df[df.family == fam], col) if col in df else df.iloc[0:0]
        if len(d) < 2:
            return ""
        sl = local_slopes(d["size"], d[col])
        i = int(np.argmax(sl))
        return f"{sl[i]:.2f} ({int(d['size'].iloc[i])} -> {int(d['size'].iloc[i + 1])})"

    ex = {(f, c): fit(f, c) for f in ("bodies", "modes", "mesh")
          for c in ("fast_s_per_s", "setup_s", "reference_s_per_s", "loop_only_s_per_s")}
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axs = plt.subplots(1, 3, figsize=(13, 4))
    for ax, fam, xl in zip(axs, ("bodies", "modes", "mesh"), ("bodies", "fixed-interface modes (all retained)",
                                                              "mesh nodes")):
        d = df[df.family == fam]
        ax.loglog(d["size"], d["fast_s_per_s"], "o-", label=f"sadacs loop (exp {ex[(fam, 'fast_s_per_s')]:.2f})")
        ax.loglog(d["size"], d["setup_s"], "^--", label=f"sadacs set-up s (exp {ex[(fam, 'setup_s')]:.2f})")
        if "reference_s_per_s" in d and d["reference_s_per_s"].notna().any():
            ax.loglog(d["size"], d["reference_s_per_s"], "s-",
                      label=f"Exudyn integrate (exp {ex[(fam, 'reference_s_per_s')]:.2f})")
        ax.set_xlabel(xl)
        ax.set_ylabel("wall s per simulated s (set-up: s)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out.with_suffix(".png"), dpi=110)
    has_bare = "loop_only_s_per_s" in df
    lines = ["# Scale laws", "",
             "Generated by `python -m comparisons.scale_laws` (the scene generator and the method: its docstring). "
             "Exponents: least-squares slope of log(cost) on log(size), the smallest size left out; the Exudyn "
             "exponent over the points at one step only (those whose Newton iteration needed a smaller step are "
             "listed, not fitted). Steepest: the largest slope between successive sizes. The sadacs loop includes "
             "its mode updates (each a merge and an eigensolution, cubic in the merged size)"
             + ("; the sample loop alone (no updates) is measured beside it." if has_bare else "."), "",
             "| family | sadacs loop exponent | steepest | " + ("sample loop alone | " if has_bare else "")
             + "sadacs set-up exponent | Exudyn exponent | target (loop) |",
             "|---|---|---|" + ("---|" if has_bare else "") + "---|---|---|"]
    for fam in ("bodies", "modes", "mesh"):
        tgt = "<= 1.2" if fam != "mesh" else "-"
        e = ex[(fam, "fast_s_per_s")]
        met = "" if fam == "mesh" else (" met" if e <= 1.2 else " **not met**")
        bare = (f"{ex[(fam, 'loop_only_s_per_s')]:.2f} (steepest {steepest(fam, 'loop_only_s_per_s')}) | "
                if has_bare else "")
        lines.append(f"| {fam} | {e:.2f}{met} | {steepest(fam, 'fast_s_per_s')} | {bare}{ex[(fam, 'setup_s')]:.2f} | "
                     f"{ex[(fam, 'reference_s_per_s')]:.2f} | {tgt} |")
    lines += ["", "Exudyn at `reference.step` = 2.5 ms, halved where its Newton iteration fails (the step is listed: "
                  "such points are not on the same footing).", "",
              "| family | size | retained modes | merged dofs | sadacs set-up s | sadacs loop s/s | "
              + ("mode updates | sample loop alone s/s | " if has_bare else "") + "Exudyn s/s | Exudyn step s |",
              "|---|---|---|---|---|---|" + ("---|---|" if has_bare else "") + "---|---|"]
    for _, r in df.iterrows():
        ref = r.get("reference_s_per_s", float("nan"))
        rs = r.get("reference_step", float("nan"))
        extra = f"{int(r['mode_updates'])} | {r['loop_only_s_per_s']:.3g} | " if has_bare else ""
        lines.append(f"| {r['family']} | {int(r['size'])} | {int(r['retained'])} | {int(r['nx'])} | {r['setup_s']:.3g} | "
                     f"{r['fast_s_per_s']:.3g} | {extra}{ref:.3g} | {rs:.3g} |")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    import json
    summary = {fam: {"loop": ex[(fam, "fast_s_per_s")], "loop_steepest": steepest(fam, "fast_s_per_s"),
                     "sample_loop_alone": ex[(fam, "loop_only_s_per_s")] if has_bare else None,
                     "setup": ex[(fam, "setup_s")], "reference": ex[(fam, "reference_s_per_s")]}
               for fam in ("bodies", "modes", "mesh")}
    out.with_suffix(".json").write_text(json.dumps(summary, indent=2, default=float))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
