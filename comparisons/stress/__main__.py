"""The stress suite: ``python -m comparisons.stress [--full] [--out reports]``.

Each case pushes the fast solver (and, where it is affordable, the Exudyn reference) to an edge
of its numerics or of its method and records what held and what broke, with the numbers:

* ``envelope``: the spin-up beam over its spin rate (error against the geometrically exact
  beam, the monitor's rate ratio, whether it warned) and a slew rate x flexibility grid of
  hub-plate against the Exudyn reference (comparisons.stress.envelope);
* ``long``: 1e3 s (ci; 1e4 s with --full) of a torque-free spinning hub-plate (rigid momentum)
  and of a passive sprung gimbal (total energy through the RB/FB split);
* ``lock``: a PD slew of a 3-free-axis gimbal into gimbal lock;
* ``twins``: twin symmetric appendages (repeated frequencies) slewed through many mode updates:
  the update log's flexible energy before/after each update, against the run's largest;
* ``stiff``: a 1e9 N m/rad gimbal spring (beyond the RB step; with rigid_substeps);
* ``scale``: the hub-plate scene scaled to 10 mm and 100 m: frequencies x length must be
  invariant (geometric similarity, E and rho fixed), runs finite;
* ``modes``: hundreds of retained modes;
* ``sampled``: closed-loop-slew at control steps from 2 to 12 ms: the pre-run stability check
  against the run's outcome.

Writes ``OUT/stress.md`` and ``OUT/stress.csv``. Small in CI sizes by default (minutes); ``--full``
runs longer and finer. Every case is independent: one that crashes is recorded as such.
"""
from __future__ import annotations

import argparse
import json
import platform
import time
import traceback
from pathlib import Path

import numpy as np

HUB = "comparisons/scenarios/hub-plate.toml"
CLS = "comparisons/scenarios/closed-loop-slew.toml"
TREE = "comparisons/scenarios/paper-tree-slew.toml"


def _run(sc):
    """(result, None) or (None, SimulationFailed) of the fast solver."""
    import sadacs
    from sadacs.simulate import Simulator
    try:
        return Simulator(sc).run(progress=False), None
    except sadacs.SimulationFailed as e:
        return None, e


def _reference(sc, step):
    """(ReferenceRun, None) or (None, cause) of the Exudyn reference."""
    try:
        from reference.exudyn_run import ReferenceFailed, run_reference
    except ImportError as e:                                   # pragma: no cover
        return None, f"not run ({e})"
    try:
        return run_reference(sc, step=step), None
    except ReferenceFailed as e:
        return None, str(e)[:200]


def case_envelope(full: bool):
    from .envelope import spin_up_grid
    rows = []
    for r in spin_up_grid(rates=(1.0, 2.0, 4.0, 6.0, 8.0, 10.0) if full else (2.0, 4.0, 6.0, 8.0, 10.0),
                          variant=None if full else "ci", progress=None):
        if "stopped" in r:
            rows.append({"case": "envelope", "what": f"spin-up {r['case']}", "sadacs": "stopped (exit 3)",
                         "reference": "geometrically exact beam", "numbers": f"t = {r['stopped_at']:.3g} s: {r['stopped']}"})
            continue
        held = "held" if r["flex_nrms"] <= 0.05 else "error > 5 %"
        rows.append({"case": "envelope", "what": f"spin-up {r['case']}",
                     "sadacs": held + (", warned" if r["warned"] else ", silent"),
                     "reference": f"exact beam (bar {r['truth_error']:.1e})",
                     "numbers": f"rate ratio {r['rate_ratio']:.3f}, flex_nrms {r['flex_nrms']:.4f}",
                     "rate_ratio": r["rate_ratio"], "flex_nrms": r["flex_nrms"], "warned": r["warned"]})
    rows += slew_grid(full)
    return rows


def slew_grid(full: bool):
    """hub-plate: bang-bang peak x plate thickness against the Exudyn reference (error bar from
    one halving of its step)."""
    import sadacs
    from comparisons.compare import rigid_response
    from comparisons.metrics import compare_tables, headline, scene_size
    peaks = (5.0, 20.0, 80.0) if full else (20.0, 80.0)
    thick = (0.02, 0.01) if full else (0.02,)
    rows = []
    for hz in thick:
        for peak in peaks:
            ov = [f"loads.drive.profile.peak={peak}", "solver.duration=1.5",
                  f"components.plate.size=[2.0,0.2,{hz}]", f"components.plate.corner=[0.0,-0.1,{-hz / 2}]"]
            sc = sadacs.load(HUB, variant="ci", overrides=ov)
            res, fail = _run(sc)
            what = f"hub-plate slew peak {peak:g} N m, plate {1000 * hz:g} mm"
            if fail is not None:
                rows.append({"case": "envelope", "what": what, "sadacs": "stopped", "reference": "-",
                             "numbers": fail.cause[:120]})
                continue
            fast = res.to_frame()
            r1, c1 = _reference(sc, 1e-3)
            r2, c2 = _reference(sc, 5e-4)
            if r2 is None or r1 is None:
                rows.append({"case": "envelope", "what": what, "sadacs": "ran", "reference": f"failed: {c1 or c2}",
                             "numbers": ""})
                continue
            rigid_df, system = rigid_response(sc)
            size = scene_size(system)
            truth = r2.result.to_frame()
            m = compare_tables(fast, truth, 0.5, rigid_df=rigid_df, size=size)
            bar = compare_tables(r1.result.to_frame(), truth, 0.5, rigid_df=rigid_df, size=size)
            hv, hcol, _ = headline(m)
            h = {"flex_nrms": hv, "column": hcol}
            hb = max((b["flex_nrms"] for b in bar if b["column"] == hcol), default=float("nan")) / 3.0
            env = res.counters["envelope"]
            rows.append({"case": "envelope", "what": what,
                         "sadacs": ("held" if h["flex_nrms"] <= 0.2 else "error > 20 %") + (", warned" if res.warnings else ", silent"),
                         "reference": f"converged (bar {hb:.1e})" if hb < 0.1 * h["flex_nrms"] else f"bar {hb:.2g}",
                         "numbers": f"rate ratio {env['rate_ratio']:.4f}, flex rotation {env['flex_rotation_rad']:.2e} rad, "
                                    f"flex_nrms {h['flex_nrms']:.4f} ({h['column']})",
                         "rate_ratio": env["rate_ratio"], "flex_nrms": h["flex_nrms"], "warned": bool(res.warnings)})
    return rows


def case_long(full: bool):
    import sadacs
    from sadacs import rigid as rb
    from sadacs.simulate import Simulator
    D = 1e4 if full else 1e3
    rows = []
    # torque-free spin of the flexible scene: the rigid tree's momentum (monitored) and its energy
    sc = sadacs.load(HUB, variant="ci", overrides=[
        "loads=[]", "bodies.hub.angular_velocity=[0.05,0.2,0.1]", f"solver.duration={D}", "solver.step=0.01",
        'outputs.channels=["hinge.shoulder.angle2"]'])
    t0 = time.perf_counter()
    sim = Simulator(sc)
    try:
        sim.run(progress=False)
        f = sim.final_state
        p0, L0 = rb.momentum(sim.packed, sim.q0, sim.v0)
        p1, L1 = rb.momentum(sim.packed, f["q"], f["v"])
        dL = float(np.linalg.norm(L1 - L0) / np.linalg.norm(L0))
        rows.append({"case": "long", "what": f"torque-free spin, {D:g} s at 10 ms", "sadacs": "held",
                     "reference": f"not run ({D / 1e-3:.0e} Exudyn steps)",
                     "numbers": f"angular momentum drift {dL:.2e} (monitor limit 1e-6), {time.perf_counter() - t0:.1f} s wall"})
    except sadacs.SimulationFailed as e:
        rows.append({"case": "long", "what": f"torque-free spin, {D:g} s", "sadacs": "stopped", "reference": "-",
                     "numbers": e.cause[:160]})
    # passive sprung gimbal: total energy through the split
    sc = sadacs.load(HUB, variant="ci", overrides=[
        "hinges.shoulder.stiffness=[0.0,50.0,0.0]", "hinges.shoulder.rates=[0.0,0.3,0.0]", "loads=[]",
        f"solver.duration={D}", "solver.step=0.01", "solver.modal_damping=0.0", "solver.residual=false",
        'outputs.channels=["hinge.shoulder.angle2"]'])
    sim = Simulator(sc)
    sim.run(progress=False)
    f = sim.final_state
    E0 = sim.total_energy(sim.q0, sim.v0, np.zeros(sim.fb.r), np.zeros(sim.fb.r), sim.fb)
    E1 = sim.total_energy(f["q"], f["v"], f["eta"], f["etad"], f["fb"])
    rows.append({"case": "long", "what": f"passive sprung gimbal, {D:g} s at 10 ms (residual off)",
                 "sadacs": "held" if abs(E1 / E0 - 1) < 1e-3 else "energy drift",
                 "reference": "not run", "numbers": f"total energy drift {(E1 - E0) / E0:.2e}"})
    return rows


def case_lock(full: bool):
    import sadacs
    sc = sadacs.load(HUB, variant="ci", overrides=[
        "hinges.shoulder.free=[true,true,true]", "loads=[]", "solver.duration=2.0",
        'controllers=[{kind="gimbal_pd",hinge="shoulder",axis=2,kp=400.0,kd=200.0,'
        'command={kind="slew",angle=1.6,start=0.0,duration=2.0}}]'])
    res, fail = _run(sc)
    ref, cause = _reference(sc, 1e-3)
    rows = [{"case": "lock", "what": "PD slew of a 3-free-axis gimbal by 1.6 rad (middle axis to 91.7 deg)",
             "sadacs": "stopped cleanly (exit 3)" if fail is not None and "gimbal lock" in fail.cause
             else ("ran" if fail is None else "stopped: " + fail.where),
             "reference": "ran (joints have no Euler singularity)" if ref is not None else f"failed: {cause}",
             "numbers": (f"t = {fail.time:.3g} s: {fail.cause[:110]}" if fail is not None else "")}]
    return rows


def _twins_scene():
    """A hub with two identical plates on opposite sides on 1-axis gimbals (repeated modes)."""
    plate = {"shape": "box", "size": [2.0, 0.2, 0.02], "corner": [0.0, -0.1, -0.01], "divisions": [10, 1, 1],
             "element": "hex27", "material": "al", "fixed_interface_modes": 6,
             "interfaces": {"root": {"face": "x-"}}, "sensors": {"tip": {"point": [2.0, 0.0, 0.0]}}}
    return {
        "name": "twins", "materials": {"al": {"E": 70e9, "nu": 0.33, "rho": 2700.0}},
        "components": {"plate": plate, "bus": {
            "shape": "rigid", "mass": 300.0, "inertia": [[50, 0, 0], [0, 50, 0], [0, 0, 50]],
            "interfaces": {"left": {"point": [0.5, 0.0, 0.0]}, "right": {"point": [-0.5, 0.0, 0.0]}}}},
        "bodies": [{"name": "hub", "component": "bus"}, {"name": "a", "component": "plate"},
                   {"name": "b", "component": "plate"}],
        "hinges": [{"name": "ha", "inboard": "hub.left", "outboard": "a.root", "free": [True, False, False]},
                   {"name": "hb", "inboard": "hub.right", "outboard": "b.root", "free": [True, False, False],
                    "q_triad": [0.0, 0.0, 0.0, 1.0]}],
        "loads": [{"name": "da", "kind": "gimbal_torque", "hinge": "ha", "axis": 1,
                   "profile": {"kind": "versine_bang_bang", "peak": 2.0, "start": 0.0, "duration": 10.0}},
                  {"name": "db", "kind": "gimbal_torque", "hinge": "hb", "axis": 1,
                   "profile": {"kind": "versine_bang_bang", "peak": 2.0, "start": 0.0, "duration": 10.0}}],
        "outputs": {"channels": ["hinge.ha.angle1", "hinge.hb.angle1", "sensor.a.tip.disp", "sensor.b.tip.disp"]},
        "solver": {"duration": 12.0, "step": 0.005, "cutoff_hz": 60.0, "update_threshold_deg": 2.0},
    }


def case_twins(full: bool):
    import sadacs
    sc = sadacs.from_dict(_twins_scene())
    res, fail = _run(sc)
    if fail is not None:
        return [{"case": "twins", "what": "twin appendages", "sadacs": "stopped", "reference": "-", "numbers": fail.cause}]
    ups = res.updates
    # an update's energy jump and residual measured against the run's largest flexible energy and
    # motion: relative to the motion at that update they read large where that motion is tiny
    # (the first version of this case reported a 5.8 % "jump" that was 1e-5 of the run's energy)
    eb = np.array([u["energy_before"] for u in ups]) if ups else np.zeros(0)
    ea = np.array([u["energy_after"] for u in ups]) if ups else np.zeros(0)
    e_max = float(eb.max(initial=0.0))
    jump = np.abs(ea - eb) / max(e_max, 1e-300)
    rel = np.abs(ea - eb) / np.maximum(eb, 1e-300)
    # the residual is over what an update projects (the motion about the quasi-static one): read at
    # the updates carrying at least 1 % of the largest such energy
    ed = np.array([u.get("dynamic_energy_before", u["energy_before"]) for u in ups]) if ups else np.zeros(0)
    big = ed >= 0.01 * float(ed.max(initial=0.0))
    resid = [max(u["residual_disp"], u["residual_vel"]) for u, b in zip(ups, big) if b]
    df = res.to_frame()
    sym = float(np.max(np.abs(df["sensor.a.tip.disp.z"] + df["sensor.b.tip.disp.z"]))) / max(
        float(np.max(np.abs(df["sensor.a.tip.disp.z"]))), 1e-300)
    held = not ups or (float(jump.sum()) < 0.05 and float(jump.max()) < 0.01)
    return [{"case": "twins", "what": f"twin plates (repeated modes) through {len(ups)} mode updates",
             "sadacs": "held" if held else "energy jumps",
             "reference": "not run",
             "numbers": f"largest energy jump {jump.max(initial=0.0):.1e} and all jumps {jump.sum():.1e} of the largest "
                        f"flexible energy (largest relative to its own update {rel.max(initial=0.0):.1e}); largest "
                        f"projection residual {max(resid, default=0.0):.2e} over the updates carrying >= 1 % of the largest "
                        f"energy about the quasi-static motion; "
                        f"tip symmetry defect {sym:.1e}"}]


def case_stiff(full: bool):
    import sadacs
    rows = []
    for sub in (1, 200):
        sc = sadacs.load(HUB, variant="ci", overrides=["hinges.shoulder.stiffness=[0.0,1e9,0.0]",
                                                     f"solver.rigid_substeps={sub}", "solver.duration=0.5"])
        t0 = time.perf_counter()
        res, fail = _run(sc)
        rows.append({"case": "stiff", "what": f"1e9 N m/rad gimbal spring, rigid_substeps = {sub}",
                     "sadacs": "ran" if fail is None else "stopped cleanly (exit 3)",
                     "reference": "-", "numbers": (fail.cause[:70] + " ... " + fail.cause[-150:] if fail is not None
                                                  else f"{time.perf_counter() - t0:.2f} s wall")})
    return rows


def case_scale(full: bool):
    """Geometric similarity: every length x s, masses x s^3, inertias x s^5, times x s, torques
    x s^3 (E, rho fixed): frequencies x 1/s, and the hinge angle and the tip deflection / s must
    repeat the unscaled histories sample by sample. Conditioning at 10 mm and 100 m shows."""
    import sadacs
    rows, base = [], None
    for s in (1.0, 0.005, 50.0):
        L, w, t = 2.0 * s, 0.2 * s, 0.02 * s
        ov = [f"components.plate.size=[{L},{w},{t}]", f"components.plate.corner=[0.0,{-w / 2},{-t / 2}]",
              f"components.plate.sensors.tip.point=[{L},0.0,0.0]", f"components.plate.sensors.mid.point=[{L / 2},0.0,0.0]",
              f"components.bus.interfaces.port.point=[{0.5 * s},0.0,0.0]", f"components.bus.mass={300.0 * s ** 3}",
              f"components.bus.inertia=[[{50 * s ** 5},0,0],[0,{50 * s ** 5},0],[0,0,{50 * s ** 5}]]",
              f"loads.drive.profile.peak={20.0 * s ** 3}", f"loads.drive.profile.duration={1.0 * s}",
              f"solver.duration={1.5 * s}", f"solver.step={0.005 * s}", f"solver.cutoff_hz={30.0 / s}",
              f"reference.step={0.001 * s}", f"reference.min_step={1e-5 * s}"]
        sc = sadacs.load(HUB, variant="ci", overrides=ov)
        rep = sadacs.mode_report(sc)
        fl = rep.system.hz[:3] * s
        res, fail = _run(sc)
        if fail is not None:
            rows.append({"case": "scale", "what": f"hub-plate scaled x{s:g} (plate {L:g} m)", "sadacs": "stopped",
                         "reference": "-", "numbers": fail.cause[:160]})
            continue
        df = res.to_frame()
        hist = np.column_stack([df["hinge.shoulder.angle2"], df["sensor.panel.tip.disp.z"] / s])
        if base is None:
            base = (fl, hist)
            rows.append({"case": "scale", "what": "hub-plate as shipped (ci), the similarity baseline", "sadacs": "ran",
                         "reference": "-", "numbers": f"f1 = {fl[0]:.6g} Hz"})
            continue
        df_f = float(np.max(np.abs(fl / base[0] - 1)))
        dh = np.max(np.abs(hist - base[1]), axis=0) / np.max(np.abs(base[1]), axis=0)
        ok = df_f < 1e-6 and dh.max() < 1e-5
        rows.append({"case": "scale", "what": f"hub-plate scaled x{s:g} (plate {L:g} m, {1.5 * s:g} s)",
                     "sadacs": "similar (held)" if ok else "NOT similar",
                     "reference": "-", "numbers": f"f s off by {df_f:.1e}; angle and tip/s histories off by "
                                                  f"{dh[0]:.1e}, {dh[1]:.1e} of their excursions"})
    return rows


def case_modes(full: bool):
    import sadacs
    n = 300 if full else 120
    sc = sadacs.load(HUB, variant="ci", overrides=[f"components.plate.fixed_interface_modes={n}",
                                                 f"solver.retained_modes={n}", "solver.duration=1.0"])
    t0 = time.perf_counter()
    res, fail = _run(sc)
    return [{"case": "modes", "what": f"{n} retained modes (hub-plate ci)",
             "sadacs": "ran" if fail is None else "stopped", "reference": "-",
             "numbers": (f"{time.perf_counter() - t0:.2f} s wall, loop {res.counters['loop_s']:.2f} s"
                         if fail is None else fail.cause[:160])}]


def case_sampled(full: bool):
    import sadacs
    from sadacs.stability import check_sampled_loop
    rows = []
    for h in ((0.002, 0.004, 0.006, 0.008, 0.01, 0.012) if full else (0.002, 0.006, 0.01)):
        sc = sadacs.load(CLS, variant="ci", overrides=[f"solver.step={h}", "solver.cutoff_hz=1e9", "solver.duration=3.0"])
        chk = check_sampled_loop(sc)
        res, fail = _run(sc)
        agree = chk.complete.stable == (fail is None)
        rows.append({"case": "sampled", "what": f"closed-loop-slew, all modes, control step {1000 * h:g} ms",
                     "sadacs": ("ran" if fail is None else "stopped") + (", as predicted" if agree else ", NOT as predicted"),
                     "reference": "-",
                     "numbers": f"predicted radius {chk.complete.rho:.5f}" + (f"; stopped at t = {fail.time:.3g} s" if fail else "")})
    return rows


CASES = {"envelope": case_envelope, "long": case_long, "lock": case_lock, "twins": case_twins,
         "stiff": case_stiff, "scale": case_scale, "modes": case_modes, "sampled": case_sampled}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m comparisons.stress", description=__doc__.split("\n\n")[0])
    ap.add_argument("--full", action="store_true", help="longer runs and finer grids (hours)")
    ap.add_argument("--out", default="reports", help="folder for stress.md and stress.csv")
    ap.add_argument("--only", action="append", default=[], choices=sorted(CASES))
    args = ap.parse_args(argv)
    import pandas as pd
    rows = []
    for name, fn in CASES.items():
        if args.only and name not in args.only:
            continue
        t0 = time.perf_counter()
        print(f"stress: {name} ...", flush=True)
        try:
            got = fn(args.full)
        except Exception as e:                      # noqa: BLE001 - a crashed case is a result
            got = [{"case": name, "what": "(the case itself)", "sadacs": "CRASHED", "reference": "-",
                    "numbers": f"{type(e).__name__}: {e}"[:300]}]
            traceback.print_exc()
        for r in got:
            r["wall_s"] = time.perf_counter() - t0
        rows += got
        for r in got:
            print(f"  {r['what']}: {r['sadacs']} | {r['reference']} | {r['numbers']}", flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    df = pd.DataFrame(rows)
    df.to_csv(out / "stress.csv", index=False)
    lines = ["# Stress suite", "",
             f"`python -m comparisons.stress{' --full' if args.full else ''}` on {platform.node()} "
             f"({platform.machine()}, {platform.python_version()}), {time.strftime('%Y-%m-%d')}; "
             f"{'full' if args.full else 'CI'} sizes. Each row: what was tried, what the fast solver did, what the "
             f"reference did (where run), the numbers.", "",
             "| case | what | sadacs | reference | numbers |", "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['case']} | {r['what']} | {r['sadacs']} | {r['reference']} | {str(r['numbers']).replace('|', '/')} |")
    env = [r for r in rows if r.get("case") == "envelope" and "rate_ratio" in r and r["what"].startswith("spin-up")]
    if len(env) >= 2:
        lines += ["", "## Validity envelope", "",
                  "Spin-up beam: flexible-part error of the tip deflection against the geometrically exact beam "
                  "versus the monitor's rate ratio (angular rate of a flexible body / its first flexible frequency). "
                  "`sadacs.simulate.ENVELOPE_RATE_RATIO` warns from 0.3 on.", "",
                  "| rate ratio | flex_nrms | warned |", "|---|---|---|"]
        for r in env:
            lines.append(f"| {r['rate_ratio']:.3f} | {r['flex_nrms']:.4f} | {r['warned']} |")
        try:
            import matplotlib.pyplot as plt
            fig, ax = plt.subplots(figsize=(5, 3.5))
            pts = [r for r in rows if "rate_ratio" in r and r.get("rate_ratio", 0) > 0]
            for grid, mk in (("spin-up", "o"), ("hub-plate", "s")):
                sel = [r for r in pts if r["what"].startswith(grid)]
                if sel:
                    ax.loglog([r["rate_ratio"] for r in sel], [r["flex_nrms"] for r in sel], mk, label=grid)
            ax.axhline(0.05, color="gray", lw=0.8, ls="--")
            from sadacs.simulate import ENVELOPE_RATE_RATIO
            ax.axvline(ENVELOPE_RATE_RATIO, color="red", lw=0.8, ls=":")
            ax.set_xlabel("angular rate / first flexible frequency")
            ax.set_ylabel("flexible-part error (flex_nrms)")
            ax.legend()
            fig.tight_layout()
            fig.savefig(out / "stress_envelope.png", dpi=110)
            lines += ["", "![envelope](stress_envelope.png)"]
        except Exception:                           # noqa: BLE001 - the figure is optional
            pass
    slews = [r for r in rows if r.get("case") == "envelope" and r["what"].startswith("hub-plate") and "flex_nrms" in r]
    if slews:
        lines += ["", "Slew grid (hub-plate against the converged Exudyn reference): the flexible-part error "
                  "against the slew's size. Its rate ratio stays small, so the envelope warning is silent here; "
                  "where the error grows in proportion to the amplitude, the method's linearisation about the "
                  "undeformed configuration (not the rate) is what limits it.", "",
                  "| case | rate ratio | flexible rotation (rad) | flex_nrms | flex_nrms / flexible rotation |",
                  "|---|---|---|---|---|"]
        for r in slews:
            fr = float(str(r["numbers"]).split("flex rotation ")[1].split(" rad")[0])
            lines.append(f"| {r['what']} | {r['rate_ratio']:.4f} | {fr:.2e} | {r['flex_nrms']:.4f} | {r['flex_nrms'] / fr:.1f} |")
    (out / "stress.md").write_text("\n".join(lines) + "\n")
    (out / "stress.json").write_text(json.dumps(rows, indent=1, default=str))
    print(f"stress: {len(rows)} rows -> {out / 'stress.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
