"""Benchmark of the rigid-tree forward dynamics: sadacs.rigid vs pinocchio.aba (both from Python).

    python -m comparisons.bench_rigid [--repeats 15] [--batch 1000] [--out reports]

Cases: (a) hub + two 3-axis gimbals carrying one body each; (b) hub + six 1-axis appendages.
For each: the per-call time of ``rigid.forward_dynamics`` and of ``pinocchio.aba`` on the same
tree and state (medians of interleaved repeated runs), the per-state cost of
``rigid.forward_dynamics_batch`` over ``--batch`` states (all threads and one thread), and the
per-step time of ``rigid.step_rk4``.  Writes ``reports/bench_rigid.md`` and ``.csv``.  A short
probe records how much parallel speedup the machine actually offered during the run.

Targets (from the issue): per call within 3x of Pinocchio; batched per-state cost at least 20x
below one single call.
"""
from __future__ import annotations

import argparse
import os
import platform
import timeit
from pathlib import Path

import numba
import numpy as np
import pandas as pd
import pinocchio as pin

from reference import pinocchio_model as pm
from sadacs import gimbal, rigid, rotations


def _body(name, m, J, com=(0.0, 0.0, 0.0)):
    return rigid.RigidBody(name, float(m), np.asarray(com, float), np.asarray(J, float))


def tree_gimbals() -> rigid.RigidTree:
    """(a) hub + two 3-axis gimbals (321 and 123) with a payload each."""
    hub = _body("hub", 500.0, [[200, 5, -3], [5, 250, 4], [-3, 4, 180]], (0.02, -0.01, 0.05))
    p1 = _body("payload1", 30.0, np.diag([2.0, 3.0, 2.5]), (0.1, 0.0, 0.2))
    p2 = _body("payload2", 25.0, np.diag([1.5, 2.0, 2.2]), (0.0, 0.1, 0.15))
    j1 = rigid.make_gimbal("gim1", 0, 1, "321", (1, 1, 1), p_point=(0.8, 0.0, 1.0), q_point=(0, 0, -0.3),
                           p_triad=rotations.exp_so3([0.1, 0.0, 0.2]), stiffness=(5, 5, 5), damping=(0.5, 0.5, 0.5))
    j2 = rigid.make_gimbal("gim2", 0, 2, "123", (1, 1, 1), p_point=(-0.8, 0.0, 1.0), q_point=(0, 0, -0.25),
                           q_triad=rotations.exp_so3([0.0, 0.3, 0.0]), stiffness=(5, 5, 5), damping=(0.5, 0.5, 0.5))
    return rigid.RigidTree((hub, p1, p2), (j1, j2))


def tree_appendages() -> rigid.RigidTree:
    """(b) hub + six 1-axis appendages (solar-array / antenna hinges) around the hub."""
    hub = _body("hub", 500.0, [[200, 5, -3], [5, 250, 4], [-3, 4, 180]], (0.02, -0.01, 0.05))
    bodies, joints = [hub], []
    for k in range(6):
        ang = 2 * np.pi * k / 6
        bodies.append(_body(f"app{k}", 10.0 + k, np.diag([0.5, 4.0 + k, 4.4 + k]), (1.0, 0.0, 0.0)))
        free = [False, False, False]
        free[k % 3] = True
        joints.append(rigid.make_gimbal(f"hinge{k}", 0, k + 1, "123", free,
                                        p_point=(1.2 * np.cos(ang), 1.2 * np.sin(ang), 0.1 * k),
                                        p_triad=gimbal.rot_axis(2, ang), q_point=(-0.2, 0, 0),
                                        stiffness=(20, 20, 20), damping=(1, 1, 1)))
    return rigid.RigidTree(tuple(bodies), tuple(joints))


def random_states(tree, n, rng):
    pt = rigid.compile_tree(tree)
    Q = np.empty((n, pt.nq))
    k = 0
    while k < n:
        q = np.concatenate([rng.normal(size=3), rotations.matrix_to_quat(rotations.exp_so3(rng.normal(size=3))),
                            rng.uniform(-1.2, 1.2, pt.nf)])
        try:
            rigid.check_regular(pt, q, tol=0.05)
        except ValueError:
            continue
        Q[k] = q
        k += 1
    return Q, 0.5 * rng.normal(size=(n, pt.nv)), rng.normal(size=(n, pt.nv))


@numba.njit(nogil=True, cache=True)
def _spin(n):
    acc = 0.0
    for i in range(n):
        acc += (i % 7) * 1e-9
    return acc


def parallel_probe(n_threads, n=100_000_000):
    """Effective parallel speedup the machine offers right now: a GIL-free busy loop run once
    on one thread and then on n_threads threads at the same time (ideal = n_threads)."""
    import threading
    import time
    _spin(10)
    t = time.perf_counter()
    _spin(n)
    t1 = time.perf_counter() - t
    ths = [threading.Thread(target=_spin, args=(n,)) for _ in range(n_threads)]
    t = time.perf_counter()
    for th in ths:
        th.start()
    for th in ths:
        th.join()
    tn = time.perf_counter() - t
    return n_threads * t1 / tn


@numba.njit(cache=True)
def _scalar_loop(I, F, Q, V, T, FX, W, OUT):
    """The single-state kernel of forward_dynamics over many states, without Python in between."""
    for s in range(Q.shape[0]):
        rigid.forward_dynamics_kernel(I, F, Q[s], V[s], T[s], FX, False, W, OUT[s])


def _per_call(fn, number):
    return timeit.timeit(fn, number=number) / number


def bench_case(name, tree, repeats, n_batch, rng):
    pt = rigid.compile_tree(tree)
    model, data, maps = pm.build_pinocchio_model(tree)
    Q, V, TAU = random_states(tree, n_batch, rng)
    q, v, tau = Q[0].copy(), V[0].copy(), TAU[0].copy()
    qp, vp, taup = pm.q_to_pin(maps, q), pm.v_to_pin(maps, v), pm.tau_to_pin(maps, tau)
    # correctness of what is timed
    a = rigid.forward_dynamics(pt, q, v, tau)
    a_pin = pm.v_from_pin(maps, pin.aba(model, data, qp, vp, taup))
    err = float(np.linalg.norm(a - a_pin) / np.linalg.norm(a_pin))
    A = rigid.forward_dynamics_batch(pt, Q, V, TAU)
    err_b = float(max(np.linalg.norm(A[s] - rigid.forward_dynamics(pt, Q[s], V[s], TAU[s])) for s in range(n_batch))
                  / np.abs(A).max())
    taus = np.array([tau, tau, tau])
    rigid.step_rk4(pt, q, v, 1e-3, taus)
    rigid.forward_dynamics_batch(pt, Q, V, TAU, n_threads=1)

    f_ours = lambda: rigid.forward_dynamics(pt, q, v, tau)
    f_pin = lambda: pin.aba(model, data, qp, vp, taup)
    f_batch = lambda: rigid.forward_dynamics_batch(pt, Q, V, TAU)
    f_batch1 = lambda: rigid.forward_dynamics_batch(pt, Q, V, TAU, n_threads=1)
    f_step = lambda: rigid.step_rk4(pt, q, v, 1e-3, taus)
    OUT = np.empty_like(V)
    f_kernel = lambda: _scalar_loop(pt.I, pt.F, Q, V, TAU, pt.zero_fext, pt.work, OUT)
    f_kernel()
    t = {k: [] for k in ("ours", "pin", "batch", "batch1", "step", "kernel")}
    for _ in range(repeats):  # interleaved, so that load changes hit all alike
        t["ours"].append(_per_call(f_ours, 20000))
        t["pin"].append(_per_call(f_pin, 20000))
        t["batch"].append(_per_call(f_batch, 20) / n_batch)
        t["batch1"].append(_per_call(f_batch1, 20) / n_batch)
        t["step"].append(_per_call(f_step, 5000))
        t["kernel"].append(_per_call(f_kernel, 20) / n_batch)
    med = {k: float(np.median(x)) for k, x in t.items()}
    return {
        "case": name, "nbodies": pt.nb, "nv": pt.nv, "revolute_links": pt.nf,
        "ours_call_us": med["ours"] * 1e6, "pinocchio_call_us": med["pin"] * 1e6,
        "ours_over_pinocchio": med["ours"] / med["pin"],
        "batch_ns_per_state": med["batch"] * 1e9, "batch_threads": os.cpu_count(),
        "batch_1thread_ns_per_state": med["batch1"] * 1e9,
        "single_over_batch": med["ours"] / med["batch"],
        "step_rk4_us": med["step"] * 1e6,
        "scalar_kernel_ns_per_state": med["kernel"] * 1e9,
        "simd_gain_per_core": med["kernel"] / med["batch1"],
        "ours_call_us_min": min(t["ours"]) * 1e6, "pinocchio_call_us_min": min(t["pin"]) * 1e6,
        "batch_ns_per_state_min": min(t["batch"]) * 1e9,
        "rel_err_vs_pinocchio": err, "rel_err_batch_vs_single": err_b,
        "target_call_within_3x": med["ours"] <= 3 * med["pin"],
        "target_batch_20x": med["ours"] / med["batch"] >= 20,
    }


def write_report(rows, out_dir: Path, repeats, n_batch, load_before, load_after, probe):
    out_dir.mkdir(parents=True, exist_ok=True)
    df = pd.DataFrame(rows)
    df.to_csv(out_dir / "bench_rigid.csv", index=False)
    lines = [
        "# Rigid-tree forward dynamics: sadacs.rigid vs Pinocchio",
        "",
        "Generated by `python -m comparisons.bench_rigid`. Medians of "
        f"{repeats} interleaved repeats; single calls from Python on one state, batch over {n_batch} states.",
        "",
        "| case | nv | ours / call (us) | pinocchio.aba / call (us) | ours / pin | batch (ns/state, "
        f"{rows[0]['batch_threads']} thr) | batch (ns/state, 1 thr) | single / batch | scalar kernel "
        "(ns/state, no Python) | step_rk4 (us) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['case']} | {r['nv']} | {r['ours_call_us']:.2f} | {r['pinocchio_call_us']:.2f} | "
                     f"{r['ours_over_pinocchio']:.2f}x | {r['batch_ns_per_state']:.0f} | "
                     f"{r['batch_1thread_ns_per_state']:.0f} | {r['single_over_batch']:.1f}x | "
                     f"{r['scalar_kernel_ns_per_state']:.0f} | {r['step_rk4_us']:.2f} |")
    lines += ["", "## Targets", ""]
    for r in rows:
        call = "met" if r["target_call_within_3x"] else "MISSED"
        batch = "met" if r["target_batch_20x"] else "MISSED"
        lines.append(f"* {r['case']}: per call within 3x of Pinocchio: **{call}** "
                     f"({r['ours_over_pinocchio']:.2f}x); batched per-state cost 20x below a single call: "
                     f"**{batch}** ({r['single_over_batch']:.1f}x"
                     + ("" if r["target_batch_20x"] else f", short by a factor {20 / r['single_over_batch']:.1f}")
                     + ").")
    nt = rows[0]["batch_threads"]
    lines += [
        "",
        "## Notes",
        "",
        "* Both single calls include the Python call overhead (argument checks, numba dispatch and "
        "output allocation for ours; boost.python conversion for Pinocchio), a large part of a call "
        "at this size; Pinocchio's C++ ABA alone is not what is compared.",
        "* The batch runs blocks of 32 states in structure-of-arrays layout so that the ABA "
        "vectorises across states (AVX2 doubles, with a polynomial sincos since libm calls do not "
        f"vectorise); the compiled block loop releases the GIL and the blocks are split over {nt} "
        "threads (this one plus a worker pool).",
        f"* Effective parallel speedup the machine offered, probed at the start of the run (GIL-free "
        f"integer busy loop on {nt} threads vs 1; ideal {nt}): **{probe:.2f}x**"
        + ("; other processes were using the CPUs. " if probe < 0.8 * nt else ". ")
        + "The threaded batch itself reached "
        + ", ".join(f"{r['batch_1thread_ns_per_state'] / r['batch_ns_per_state']:.2f}x" for r in rows)
        + " over one thread: this floating-point and load/store-heavy kernel scales much less than the "
        "integer probe on these vCPUs (with two raw threads on 20,000 states we measured ~1.3x), which "
        "suggests they share a physical core's execution units and L1. The 1-thread column is the "
        "per-core cost of the SIMD kernel.",
        "* Why the 20x target is hard: it is relative to one *single call*, Python overhead included, "
        "and our single call is cheap (Python overhead "
        + ", ".join(f"{r['ours_call_us'] - r['scalar_kernel_ns_per_state'] * 1e-3:.2f}" for r in rows)
        + " us over the compiled kernel). For (b), 20x means "
        f"{rows[-1]['ours_call_us'] * 1e3 / 20:.0f} ns per state; the SIMD kernel needs "
        f"{rows[-1]['batch_1thread_ns_per_state']:.0f} ns per state on one core (7 links: trig, pose, "
        "inertia to the root frame, bias force, backward pass with 6x6 articulated inertias, 6x6 root "
        f"Cholesky, forward pass), so it would take about "
        f"{20 * rows[-1]['batch_1thread_ns_per_state'] / (rows[-1]['ours_call_us'] * 1e3):.0f} fully "
        "available cores. Per core the SIMD layout gains "
        + ", ".join(f"{r['simd_gain_per_core']:.2f}x" for r in rows)
        + " over the single-state kernel (column 'scalar kernel'); the runtime alias checks and the "
        "memory traffic between its many short vector loops limit the gain below the 4x of AVX2.",
        "* Single call = compiled kernel (the 'scalar kernel' column) + Python overhead (the rest).",
        "* Accuracy of what was timed: relative difference to pinocchio.aba "
        + ", ".join(f"{r['rel_err_vs_pinocchio']:.1e}" for r in rows)
        + "; batch vs single "
        + ", ".join(f"{r['rel_err_batch_vs_single']:.1e}" for r in rows) + ".",
        "",
        "## Environment",
        "",
        f"* CPU: {platform.processor() or platform.machine()}, {os.cpu_count()} logical CPUs",
        f"* load average before / after: {load_before:.2f} / {load_after:.2f} (the machine may be shared; "
        "timings under load are pessimistic for both codes)",
        f"* numpy {np.__version__}, numba {numba.__version__}, pinocchio {pin.__version__}, "
        f"python {platform.python_version()}",
        "",
    ]
    (out_dir / "bench_rigid.md").write_text("\n".join(lines))
    return df


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--batch", type=int, default=1000)
    ap.add_argument("--out", type=Path, default=Path("reports"))
    args = ap.parse_args(argv)
    rng = np.random.default_rng(2024)
    load_before = os.getloadavg()[0]
    probe = parallel_probe(os.cpu_count() or 1)
    rows = [bench_case("(a) hub + 2 three-axis gimbals", tree_gimbals(), args.repeats, args.batch, rng),
            bench_case("(b) hub + 6 one-axis appendages", tree_appendages(), args.repeats, args.batch, rng)]
    load_after = os.getloadavg()[0]
    df = write_report(rows, args.out, args.repeats, args.batch, load_before, load_after, probe)
    with pd.option_context("display.width", 200, "display.max_columns", 30):
        print(df[["case", "ours_call_us", "pinocchio_call_us", "ours_over_pinocchio", "batch_ns_per_state",
                  "batch_1thread_ns_per_state", "single_over_batch", "scalar_kernel_ns_per_state",
                  "step_rk4_us"]].to_string(index=False))
    print(f"parallel speedup available: {probe:.2f}x of {os.cpu_count()}")
    print(f"wrote {args.out / 'bench_rigid.md'} and {args.out / 'bench_rigid.csv'}")


if __name__ == "__main__":
    main()
