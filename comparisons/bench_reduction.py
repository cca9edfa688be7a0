"""Benchmark: our Craig-Bampton reduction against Exudyn's Hurty-Craig-Bampton modes.

    python -m comparisons.bench_reduction [--quick] [--repeats N] [--modes N] [--out DIR]

Both codes get the *same* matrices: a structured box mesh (2 m x 0.4 m x 0.1 m aluminium,
hex27 or hex8i) assembled once by ``sadacs.fe``, two RBE2 interfaces (faces x- and x+), the
same number of fixed-interface modes. Timed, per size, alternating the codes within every
repeat, median of the repeats (wall time, ``time.perf_counter``):

* ``ours`` : ``sadacs.craig_bampton.reduce_component(comp)``: constraint modes, fixed-interface
  modes, reduced M and K, interface and sensor maps, exact rigid mass properties (what the fast
  solver uses);
* ``ours_shapes`` : the same with ``keep_shapes=True``: also the full nodal basis (3N x n), the
  product Exudyn returns;
* ``exudyn`` : ``FEMinterface.ComputeHurtyCraigBamptonModes(..., RBE2, useSparseSolver=True)``
  (through ``reference.exudyn_model.exudyn_component_modes``): static and eigen modes as a full
  nodal basis (3N x n); no reduced matrices (``ObjectFFRFreducedOrderInterface`` computes those
  later, not timed here).

Every case also checks that the fixed-interface frequencies agree (``max_rel_freq_diff``).
Writes ``DIR/bench_reduction.csv`` and ``DIR/bench_reduction.md`` (default DIR = reports).

BLAS threads: run as a script, the benchmark sets ``OPENBLAS_NUM_THREADS`` / ``OMP_NUM_THREADS``
to 1 unless they are already set (before numpy is imported). On a shared 2-core machine the
multithreaded OpenBLAS made ARPACK's internal orthogonalisation (``dsaupd``) ~50x slower for
*both* codes (5.3 s instead of 1.1 s for a 5335-node reduction) and the timings erratic.
"""
from __future__ import annotations

import os

if __name__ == "__main__":
    for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_v, "1")

import argparse
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

# (element, divisions) with node counts from ~600 to ~20,000 (same node grids for both elements)
CASES = {
    "hex27": [(20, 2, 1), (28, 3, 1), (36, 4, 2), (48, 5, 2), (60, 6, 3), (80, 8, 3)],
    "hex8i": [(40, 4, 2), (56, 6, 2), (72, 8, 4), (96, 10, 4), (120, 12, 6), (160, 16, 6)],
}
QUICK = {"hex27": [(20, 2, 1), (36, 4, 2)], "hex8i": [(40, 4, 2), (72, 8, 4)]}
SIZE = [2.0, 0.4, 0.1]
CORNER = [0.0, -0.2, -0.05]


def make_component(element: str, divisions, n_modes: int):
    from sadacs.components import box_component
    from sadacs.scenario import BoxComponent, Material, Patch
    spec = BoxComponent(shape="box", size=SIZE, corner=CORNER, divisions=list(divisions), element=element,
                        material="aluminium", fixed_interface_modes=n_modes,
                        interfaces={"root": Patch(face="x-"), "tip": Patch(face="x+")},
                        sensors={"mid": Patch(point=[1.0, 0.0, 0.0])})
    mat = Material(E=70e9, nu=0.33, rho=2700.0)
    t0 = time.perf_counter()
    comp = box_component("bench", spec, mat)
    return comp, time.perf_counter() - t0


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def run(cases: dict, repeats: int, n_modes: int, progress=print) -> list[dict]:
    from sadacs.craig_bampton import reduce_component
    from reference.exudyn_model import exudyn_component_modes
    rows = []
    for element, divs in cases.items():
        for d in divs:
            comp, t_asm = make_component(element, d, n_modes)
            # warm-up (imports, caches) on the smallest problem only costs once; do one untimed run
            if not rows:
                reduce_component(comp)
                exudyn_component_modes(comp)
            t = {"ours": [], "ours_shapes": [], "exudyn": []}
            rep = repeats if comp.n_nodes < 8000 else max(1, min(repeats, 3))
            for i in range(rep):
                order = ["ours", "exudyn", "ours_shapes"] if i % 2 == 0 else ["exudyn", "ours_shapes", "ours"]
                for name in order:
                    if name == "ours":
                        rc, s = _timed(lambda: reduce_component(comp))
                    elif name == "ours_shapes":
                        _, s = _timed(lambda: reduce_component(comp, keep_shapes=True))
                    else:
                        em, s = _timed(lambda: exudyn_component_modes(comp))
                    t[name].append(s)
            dfreq = float(np.max(np.abs(em.fixed_interface_hz / rc.fixed_interface_hz - 1.0)))
            row = {"element": element, "divisions": "x".join(map(str, d)), "nodes": comp.n_nodes,
                   "dofs": 3 * comp.n_nodes, "interfaces": len(comp.interfaces), "modes": n_modes,
                   "repeats": rep, "assembly_s": t_asm,
                   "ours_s": statistics.median(t["ours"]),
                   "ours_shapes_s": statistics.median(t["ours_shapes"]),
                   "exudyn_s": statistics.median(t["exudyn"]),
                   "max_rel_freq_diff": dfreq}
            row["speedup"] = row["exudyn_s"] / row["ours_s"]
            row["speedup_shapes"] = row["exudyn_s"] / row["ours_shapes_s"]
            rows.append(row)
            progress(f"{element:6s} {row['divisions']:>9s} {row['nodes']:6d} nodes  ours {row['ours_s']:.3f} s  "
                     f"ours+shapes {row['ours_shapes_s']:.3f} s  exudyn {row['exudyn_s']:.3f} s  "
                     f"speedup {row['speedup']:.2f} / {row['speedup_shapes']:.2f}  dfreq {dfreq:.1e}")
    return rows


def _environment() -> dict:
    import scipy
    try:
        import exudyn
        exv = exudyn.__version__
    except Exception:  # pragma: no cover
        exv = "?"
    return {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
            "exudyn": exv, "cpus": os.cpu_count(), "machine": platform.machine(),
            "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS", "unset"),
            "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "unset")}


def write_report(rows: list[dict], out: Path, repeats: int, n_modes: int) -> None:
    import pandas as pd
    out.mkdir(parents=True, exist_ok=True)
    df = pd.DataFrame(rows)
    df.to_csv(out / "bench_reduction.csv", index=False)
    env = _environment()
    lines = [
        "# Component reduction: sadacs Craig-Bampton vs Exudyn HCB",
        "",
        "Generated by `python -m comparisons.bench_reduction`. Same matrices for both codes: a box "
        f"{SIZE[0]} x {SIZE[1]} x {SIZE[2]} m (aluminium) assembled by `sadacs.fe`, two RBE2 interfaces "
        f"(faces x-, x+), {n_modes} fixed-interface modes. Wall times, median of up to {repeats} repeats "
        "(3 above 8000 nodes), the codes alternating within each repeat.",
        "",
        "- `ours`: `reduce_component(comp)`: modes, reduced M/K, interface/sensor maps, mass properties.",
        "- `ours+shapes`: the same with `keep_shapes=True` (also the full 3N x n nodal basis).",
        "- `exudyn`: `ComputeHurtyCraigBamptonModes(RBE2, useSparseSolver=True)`: the full nodal basis "
        "only (reduced matrices are formed later by `ObjectFFRFreducedOrderInterface`, not timed).",
        "- speedup = exudyn time / our time (> 1: ours faster). `dfreq`: largest relative difference "
        "of the fixed-interface frequencies between the two codes.",
        "",
        "| element | divisions | nodes | DOFs | assembly s | ours s | ours+shapes s | exudyn s | speedup | speedup (shapes) | dfreq |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        lines.append(f"| {r['element']} | {r['divisions']} | {r['nodes']} | {r['dofs']} | {r['assembly_s']:.3f} | "
                     f"{r['ours_s']:.3f} | {r['ours_shapes_s']:.3f} | {r['exudyn_s']:.3f} | "
                     f"{r['speedup']:.2f} | {r['speedup_shapes']:.2f} | {r['max_rel_freq_diff']:.1e} |")
    slow = [r for r in rows if r["speedup"] < 1.0]
    slow_s = [r for r in rows if r["speedup_shapes"] < 1.0]
    lines += ["", "## Verdict", ""]
    if not slow:
        lines.append(f"Ours (`reduce_component`) is no slower than Exudyn's HCB at every size "
                     f"(speedup {df['speedup'].min():.2f} to {df['speedup'].max():.2f}).")
    else:
        lines.append("Ours is SLOWER than Exudyn's HCB at: " +
                     ", ".join(f"{r['element']} {r['nodes']} nodes ({r['speedup']:.2f})" for r in slow) + ".")
    if not slow_s:
        lines.append(f"With the full nodal basis kept (`keep_shapes=True`, Exudyn's product) ours is also no "
                     f"slower (speedup {df['speedup_shapes'].min():.2f} to {df['speedup_shapes'].max():.2f}).")
    else:
        lines.append("With `keep_shapes=True` ours is slower at: " +
                     ", ".join(f"{r['element']} {r['nodes']} nodes ({r['speedup_shapes']:.2f})" for r in slow_s) + ".")
    lines += ["", "## Where the time goes", "",
              "Both codes factorise K_II with SuperLU and run ARPACK shift-invert (`eigsh(sigma=0)`) with "
              "the same settings; Exudyn factorises K_II twice (inside `eigsh` and again for the static "
              "modes), ours once, reused as the shift-invert operator. The ARPACK iterations dominate "
              "(e.g. hex27, 5335 nodes, one thread: 0.25 s per factorisation, 0.5-0.6 s for the 65-77 "
              "shift-invert solves, plus ARPACK's own work), so the number of solves decides.",
              "",
              "Measured while writing this benchmark (hex27, 615 nodes, 20 modes, counted solves): "
              "`reduce_component` uses the deterministic start vector `v0 = linspace(1, 2, n_I)`, with "
              "which ARPACK needs 75 solves where a generic start vector (ARPACK's own random one, or "
              "`default_rng(12345).standard_normal(n_I)`, equally deterministic) needs 64. With the "
              "latter start vector ours measured 1.05-1.33x faster than Exudyn at 615-5335 nodes "
              "(hex27 and hex8i) instead of 0.80-1.07x. Also `M_II` is kept in CSC format, whose "
              "matrix-vector product is slower than CSR's (ARPACK applies M at every iteration).",
              "",
              "BLAS threads: this run uses " + env["OPENBLAS_NUM_THREADS"] + " OpenBLAS thread(s). "
              "On this shared 2-core machine, multithreaded OpenBLAS made ARPACK's `dsaupd` ~50x "
              "slower for both codes (a 5335-node reduction: 5.3 s instead of 1.1 s).",
              "", "Environment: " + ", ".join(f"{k} {v}" for k, v in env.items()), ""]
    (out / "bench_reduction.md").write_text("\n".join(lines))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="two sizes per element only")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--modes", type=int, default=20, help="fixed-interface modes")
    ap.add_argument("--out", default="reports")
    ap.add_argument("--from-csv", default=None, help="rewrite the report from an earlier CSV, no timing")
    args = ap.parse_args(argv)
    if args.from_csv:
        import pandas as pd
        rows = pd.read_csv(args.from_csv, dtype={"divisions": str}).to_dict("records")
        write_report(rows, Path(args.out), args.repeats, int(rows[0]["modes"]))
        print(f"wrote {Path(args.out) / 'bench_reduction.md'} and .csv")
        return 0
    cases = QUICK if args.quick else CASES
    rows = run(cases, args.repeats, args.modes)
    write_report(rows, Path(args.out), args.repeats, args.modes)
    print(f"wrote {Path(args.out) / 'bench_reduction.md'} and .csv")
    return 0


if __name__ == "__main__":
    sys.exit(main())
