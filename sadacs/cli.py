"""Command line: ``sadacs modes|simulate|linearize|sweep`` (and, from ``comparisons.cli``,
``reference|compare|gate``).

The contract is ``../shared/SCENARIOS.md`` (README: "Command line"). A scenario or override
that breaks the contract is refused before any work, naming the file, the key and the reason
(exit code 2).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def add_common(p: argparse.ArgumentParser) -> None:
    """The arguments every scenario command takes: FILE, --set, --variant, --cache-dir."""
    p.add_argument("file", help="scenario TOML file")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one key of the file (TOML value); repeatable")
    # collected, so that a repeated --variant is refused (run: _one_variant), not the last one kept
    p.add_argument("--variant", action="append", default=None,
                   help="apply a variant shipped in the file, e.g. 'ci' (one)")
    p.add_argument("--cache-dir", default=None,
                   help="cache root: reductions, reference results, beam truths (default $SADACS_CACHE_DIR or ~/.cache/sadacs); 'none' disables")


def cache_arg(args):
    """``--cache-dir`` as the ``cache_dir`` argument of the library: None (default), False
    (``none``: no caching) or a path."""
    if args.cache_dir is None:
        return None
    return False if args.cache_dir.lower() == "none" else Path(args.cache_dir)


def count_option(value: int, flag: str) -> int:
    """A count option (``--repeats``, ``--workers``...) checked before any work: at least 1
    (ValueError, exit code 2); 0 and negative counts were silently taken as 1."""
    if value < 1:
        raise ValueError(f"{flag} {value}: must be a positive integer (at least 1)")
    return value


def at_rest_notes(sc) -> list[str]:
    """Notes for ``modes`` and ``linearize``, which are about rest at the initial configuration:
    a scene that starts spinning (a body's initial angular velocity, a hinge's initial rates) or
    is spun up by a command gets frequencies without the spin's effect, which the method leaves
    out (no geometric stiffening nor centrifugal softening: a cantilever spun flapwise at gamma =
    Omega sqrt(rho A L^4 / EI) = 6 has lambda_1 = 7.36 with stiffening, 3.516 here whatever gamma;
    an acceptance trial found no word of it)."""
    from .scene import scene_spin
    w = scene_spin(sc)
    if w <= 0:
        return []
    return [f"the scene spins (up to {w:.4g} rad/s): these frequencies are those at rest, without the spin's "
            f"effect on the stiffness (the method has no geometric stiffening nor centrifugal softening; a "
            f"cantilever spun flapwise at gamma = Omega sqrt(rho A L^4 / EI) = 6 has lambda_1 = 7.36 with "
            f"stiffening against 3.516 at rest, and these give 3.516 at every spin)"]


def _parse_angles(sc, items: list[str]) -> np.ndarray:
    """The initial angles with ``--angles HINGE=a1,a2,a3`` applied: (n_hinges, 3) rad. Checked
    before the system is built, as the file's own angles are (ValueError, exit code 2): a hinge
    of the scenario given once, three finite numbers, none beyond 2 pi (radians; the hint of
    :func:`sadacs.scenario._radians`)."""
    from .scenario import _radians

    angles = np.array([h.angles for h in sc.hinges], float).reshape(-1, 3)
    names = [h.name for h in sc.hinges]
    seen = set()
    for item in items:
        if "=" not in item:
            raise ValueError(f"--angles {item!r}: expected HINGE=a1,a2,a3 (rad)")
        name, vals = item.split("=", 1)
        if name not in names:
            raise ValueError(f"--angles {item!r}: unknown hinge {name!r} (hinges: {names})")
        if name in seen:
            raise ValueError(f"--angles {item!r}: hinge {name!r} given twice")
        seen.add(name)
        try:
            v = [float(x) for x in vals.split(",")]
        except ValueError:
            raise ValueError(f"--angles {item!r}: angles must be numbers (rad)") from None
        if len(v) != 3:
            raise ValueError(f"--angles {item!r}: give three angles a1,a2,a3 (rad), got {len(v)}")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"--angles {item!r}: angles must be finite numbers (rad)")
        for k, a in enumerate(v):
            try:
                _radians(a, f"angle {k + 1}")     # "angle 3 = 90 is beyond 2 pi ... did you mean 1.5708?"
            except ValueError as e:
                raise ValueError(f"--angles {item!r}: {e}") from None
        angles[names.index(name)] = v
    return angles


def cmd_modes(args) -> int:
    from .merge import merge
    from .modes import DIRECTIONS, component_effective_mass, system_modes, system_participation
    from .inertial import inertial_coverage, spin_field
    from .scenario import load_scenario
    from .system import build_system

    sc = load_scenario(args.file, args.overrides, args.variant)
    angles = _parse_angles(sc, args.angles)
    plot_dir = Path(args.plot) if args.plot else None
    if plot_dir is not None and plot_dir.exists() and not plot_dir.is_dir():
        raise ValueError(f"--plot {plot_dir}: exists and is not a directory")
    system = build_system(sc, cache_arg(args), keep_shapes=plot_dir is not None)
    comps = {}
    for b, c in zip(sc.bodies, system.comps):
        if b.component in comps:
            continue
        # (about the first interface: a rigid body joined to nothing has none, and no modes)
        em = component_effective_mass(c, 0) if len(c.interface_points) else None
        comps[b.component] = {
            "nodes": int(c.n_nodes), "mass": float(c.mass), "com": (c.com + 0.0).tolist(),   # (no -0.0)
            "inertia": (c.inertia + 0.0).tolist(), "fixed_interface_hz": c.fixed_interface_hz.tolist(),
            "rigid": bool(c.rigid), "coordinates": int(c.n),
            # effective masses of the fixed-interface modes about the first interface: kg
            # (translation), kg m^2 about the interface point (rotation); fraction/residual per
            # direction [tx, ty, tz, rx, ry, rz]
            "effective_mass": None if em is None else {
                "interface": em.interface, "point": em.point.tolist(), "hz": em.hz.tolist(),
                "translation": em.effective[:, :3].tolist(), "rotation": em.effective[:, 3:].tolist(),
                "total": em.total.tolist(), "fraction": em.fraction.tolist(),
                "residual": em.residual.tolist()},
            # the share of the static response to a unit spin about each component axis that the
            # kept modes carry (solver.inertial_loads acts through them; None: rigid or delivered)
            "spin_load_coverage": None if c.accel_static is None else
            [inertial_coverage(c, spin_field(e)) for e in np.eye(3)]}
    merged = merge(system, angles, springs=True)
    m = system_modes(merged, system, cutoff_hz=sc.solver.cutoff_hz, count=sc.solver.retained_modes)
    sp = system_participation(merged, system, m)
    participation = []
    for k in range(m.retained):
        participation.append({
            "hz": float(sp.hz[k]),
            "gimbal": {a: float(sp.gimbal[k, i]) for i, a in enumerate(sp.axes)},
            "root": sp.root[k].tolist(),
            "gimbal_gain": {a: float(sp.gimbal_gain[k, i]) for i, a in enumerate(sp.axes)},
            "root_gain": sp.root_gain[k].tolist(),
            "gimbal_flexibility": {a: float(sp.gimbal_flexibility[k, i]) for i, a in enumerate(sp.axes)},
            "root_flexibility": sp.root_flexibility[k].tolist()})
    kept_g = sp.gimbal_flexibility.sum(axis=0)
    kept_r = sp.root_flexibility.sum(axis=0)
    out = {"components": comps,
           "system": {"rigid_modes": int(m.n_rigid), "flexible_hz": m.hz.tolist(),
                      "retained": int(m.retained), "merged_coordinates": int(merged.nx),
                      "angles": {h.name: angles[i].tolist() for i, h in enumerate(system.hinges)},
                      "participation": participation,
                      "participation_kept": {
                          "gimbal_flexibility": {a: float(kept_g[i]) for i, a in enumerate(sp.axes)},
                          "root_flexibility": kept_r.tolist()}}}
    files = []
    if plot_dir is not None:
        from .modes import plot_system_modes
        files = plot_system_modes(system, merged, m, plot_dir)
        out["plots"] = [str(f) for f in files]
    out["notes"] = at_rest_notes(sc)
    for n in out["notes"]:
        print(f"note: {sc.name}: {n}", file=sys.stderr)
    if args.json:
        print(json.dumps(out))
    else:
        print(f"scenario {sc.name}: {len(sc.bodies)} bodies, {len(sc.hinges)} hinges")
        for name, c in comps.items():
            kind = "rigid" if c["rigid"] else f"{c['nodes']} nodes"
            print(f"  component {name}: {kind}, mass {c['mass']:.6g} kg, com {(np.round(c['com'], 6) + 0.0).tolist()}")
            if c["fixed_interface_hz"]:
                print("    fixed-interface Hz: " + ", ".join(f"{f:.4g}" for f in c["fixed_interface_hz"]))
                e = c["effective_mass"]
                print(f"    effective mass kept about {e['interface']} (" + " ".join(DIRECTIONS) + "): "
                      + " ".join(f"{x:.1%}" for x in e["fraction"]))
                if c["spin_load_coverage"] is not None:
                    print("    static response to a spin about x y z carried by the kept modes "
                          "(solver.inertial_loads): " + " ".join(f"{x:.1%}" for x in c["spin_load_coverage"]))
        s = out["system"]
        print(f"  system: {s['merged_coordinates']} merged coordinates, {s['rigid_modes']} rigid modes, "
              f"{s['retained']} retained (cutoff {sc.solver.cutoff_hz} Hz)")
        print("    flexible Hz: " + ", ".join(f"{f:.4g}" for f in s["flexible_hz"][:20])
              + (" ..." if len(s["flexible_hz"]) > 20 else ""))
        if participation:
            labels = list(sp.axes) + [f"root.{d}" for d in DIRECTIONS]
            print("    participation (share of the collocated elastic flexibility; largest 3):")
            for k in range(m.retained):
                share = np.concatenate([sp.gimbal_flexibility[k], sp.root_flexibility[k]])
                top = [i for i in np.argsort(-share)[:3] if share[i] >= 5e-4]
                items = ", ".join(f"{labels[i]} {share[i]:.1%}" for i in top) or "none"
                sprung = [f"{a} Gamma^2 {sp.gimbal[k, i] ** 2:.3g}" for i, a in enumerate(sp.axes)
                          if sp.gimbal[k, i] ** 2 > 1e-9 * max(sp.gimbal_total[i], 1e-300)]
                print(f"      mode {k + 1:2d} {sp.hz[k]:9.4g} Hz: {items}" + ("; " + ", ".join(sprung) if sprung else ""))
            allk = np.concatenate([kept_g, kept_r])
            print("      kept by the retained modes: " + ", ".join(f"{labels[i]} {allk[i]:.1%}" for i in range(len(labels))))
        if files:
            print(f"  plots: {len(files)} PNG files -> {plot_dir}")
    return 0


def checked_output(path, suffixes: tuple[str, ...], scenario_file=None, force: bool = False,
                   flag: str = "-o") -> Path:
    """An output path checked before any work: its suffix, not the scenario file itself, not a
    directory, not an existing file unless ``force``; its folder is created. Refusals are
    ``ValueError`` (exit code 2)."""
    out = Path(path)
    if out.is_dir():
        raise ValueError(f"{flag} {out}: is a directory; give a file name ending in {' or '.join(suffixes)}")
    if out.suffix not in suffixes:
        raise ValueError(f"{flag} {out}: must end in {' or '.join(suffixes)}")
    if scenario_file is not None and Path(scenario_file).exists() and out.exists() \
            and out.resolve() == Path(scenario_file).resolve():
        raise ValueError(f"{flag} {out}: is the scenario file itself; it would be overwritten")
    if out.exists() and not force:
        raise ValueError(f"{flag} {out}: exists; pass --force to overwrite it")
    writable_folder(out.parent, flag, out)
    return out


def writable_folder(folder, flag: str, what=None) -> None:
    """Create ``folder`` (with its parents) and check a file can be written in it, before any work:
    a read-only folder was found only after the whole run, as a PermissionError traceback."""
    import tempfile
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".sadacs-write-test-"):
            pass
    except OSError as e:
        raise ValueError(f"{flag} {what if what is not None else folder}: cannot write in {folder} "
                         f"({e.strerror or type(e).__name__})") from None


def output_path(args) -> Path:
    """``-o`` of a table-writing command, checked (:func:`checked_output`)."""
    return checked_output(args.output, (".csv", ".parquet"), args.file, getattr(args, "force", False))


def incomplete_path(out: Path) -> Path:
    """Where a run that stopped early keeps its table: ``OUT.incomplete.<suffix>``."""
    return out.with_name(f"{out.stem}.incomplete{out.suffix}")


def _write_json(path: Path, obj) -> None:
    from .results import replace_atomically
    replace_atomically(path, lambda tmp: tmp.write_text(json.dumps(obj, indent=1, default=float)))


def cmd_simulate(args) -> int:
    from .scenario import load_scenario
    from .simulate import SimulationFailed, SimulationInterrupted, Simulator
    from .stability import check_sampled_loop

    out = output_path(args)
    log = checked_output(args.log, (".json",), args.file, args.force, "--log") if args.log else None
    if log is not None and log.resolve() == out.resolve():
        raise ValueError(f"--log {log}: is the output table")
    sc = load_scenario(args.file, args.overrides, args.variant)
    sim = Simulator(sc, cache_arg(args))
    stability = check_sampled_loop(sc, system=sim.system) if sim.has_sampled_control else None
    if stability is not None and (stability.hidden or not stability.retained.stable):
        print(f"warning: {sc.name}: {stability.message()}", file=sys.stderr)
    try:
        res = sim.run(None if not args.quiet else False)
    except (SimulationInterrupted, SimulationFailed) as e:
        # keep what was computed: the table and the log up to where the run stopped, marked
        # incomplete (Ctrl-C or a run that left its physics)
        part = incomplete_path(out)
        e.partial.write(part)
        log = log or out.with_name(f"{out.stem}.incomplete.json")
        if isinstance(e, SimulationInterrupted):
            _write_json(log, {"complete": False, "interrupted": {"time": e.time},
                              "counters": e.partial.counters, "updates": e.partial.updates,
                              "solver": sc.solver.model_dump(mode="json")})
            print(f"{sc.name}: INTERRUPTED: table up to t = {e.time:.6g} s -> {part}, log -> {log}", file=sys.stderr)
            return 130
        _write_json(log, {"complete": False, "failure": {"time": e.time, "where": e.where, "cause": e.cause},
                          "counters": e.partial.counters, "updates": e.partial.updates,
                          "warnings": e.partial.warnings,
                          "sampled_loop": stability.to_dict() if stability else None,
                          "solver": sc.solver.model_dump(mode="json")})
        print(f"error: {e}", file=sys.stderr)
        print(f"{sc.name}: INCOMPLETE run: table up to t = {e.time:.6g} s -> {part}, log -> {log}", file=sys.stderr)
        return 3
    res.write(out)
    for w in res.warnings:
        print(f"warning: {sc.name}: {w}", file=sys.stderr)
    c = res.counters
    if not args.quiet:
        print(f"{sc.name}: {c['steps']} steps, {c['rhs_evals']} RB evaluations, {c['eigensolutions']} "
              f"eigensolutions, {c['mode_updates']} mode updates; setup {c['setup_s']:.3f} s, "
              f"loop {c['loop_s']:.3f} s"
              + (f", numba compilation {c['compile_s']:.1f} s" if c.get("compile_s", 0.0) >= 0.05 else "")
              + (f", numba start-up and cached loop {c['load_s']:.2f} s" if c.get("load_s", 0.0) >= 0.01
                 else "")
              + f" -> {out}", file=sys.stderr)
    if log is not None:
        _write_json(log, {"complete": True, "counters": c, "updates": res.updates, "warnings": res.warnings,
                          "sampled_loop": stability.to_dict() if stability else None,
                          "solver": sc.solver.model_dump(mode="json")})
    return 0


def cmd_linearize(args) -> int:
    from .linear import linearize, linearize_json
    from .scenario import load_scenario
    from .simulate import Simulator

    sc = load_scenario(args.file, args.overrides, args.variant)
    sim = Simulator(sc, cache_arg(args))
    lm = linearize(sim)
    out = linearize_json(sim, lm)
    out["notes"] = at_rest_notes(sc)
    if sc.controllers:
        # (an attitude_pd scene read 12 zero poles, the PD not closed, without a word)
        kinds = ", ".join(sorted({c.kind + ("" if c.kind != "gimbal_pd" or c.sampled else " (analog)")
                                  for c in sc.controllers}))
        out["notes"].append(f"the model is the open-loop plant: the scenario's {len(sc.controllers)} "
                            f"controller(s) ({kinds}) are not closed in it; its inputs are where they act "
                            f"(close the loops on it, e.g. python-control's feedback on to_control())")
    for n in out["notes"]:
        print(f"note: {sc.name}: {n}", file=sys.stderr)
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{sc.name}: {out['states']} states, {len(lm.inputs)} inputs, {len(lm.outputs)} outputs")
        flex = sorted({abs(p[1]) / (2 * np.pi) for p in out["poles"] if abs(p[1]) > 1e-9})
        print("  flexible poles (Hz): " + ", ".join(f"{f:.4g}" for f in flex[:15]))
        print(f"  {len(out['zeros'])} input -> output pairs with signal, {len(out['no_signal'])} without "
              f"(noise floor {out['noise_floor']:.2g}); pole-zero pairs within "
              f"{out['cancellation_tol']:.3g} x |pole| cancelled; poles removed from {len(out['cancelled'])} pairs")
        shown = list(out["zeros"].items())[:LINEARIZE_PAIRS_SHOWN]
        for k, z in shown:
            # one entry per conjugate pair (its frequency) or real zero (its value)
            zz = [f"{x[1] / (2 * np.pi):.4g}" if x[1] > 0 else f"real {x[0] / (2 * np.pi):.4g}"
                  for x in z if x[1] > 0 or x[1] == 0]
            more = f" (+{len(zz) - 8} more)" if len(zz) > 8 else ""
            print(f"  zeros {k} (Hz): " + (", ".join(zz[:8]) or "none") + more)
        if len(out["zeros"]) > len(shown):
            print(f"  ... {len(out['zeros']) - len(shown)} more pairs with signal: --json lists every pair")
        if len(flex) > 15:
            print(f"  ({len(flex) - 15} more flexible poles: --json)")
    return 0


#: input -> output pairs whose zeros ``sadacs linearize`` prints (``--json``: all)
LINEARIZE_PAIRS_SHOWN = 12


def cmd_sweep(args) -> int:
    """``sadacs sweep``: the table of every point to ``-o OUT`` (.csv or .parquet) or stdout.

    Every finished point goes at once to a journal (``sadacs.sweep``, module doc): with ``-o OUT``
    at ``OUT.journal.jsonl`` (or ``--journal PATH``); without ``-o`` only if ``--journal PATH`` is
    given (stdout mode is otherwise not resumable). Rerunning the same command resumes: the points
    in the journal (ok or failed: a failed point is a result) are not rerun, and the complete
    table is written in the original point order; the journal is then deleted. An existing
    ``OUT`` is refused unless ``--force`` or a journal of this sweep is next to it (an output left
    partial by an interruption). ``--force`` overwrites ``OUT`` and discards the journal. A
    journal of other scenario content or another variant is refused (exit code 2) unless
    ``--force``.

    Exit codes: 0 complete (failed points are rows whose ``status`` says why, and the summary
    line counts them); 2 refused (a bad point, an existing output, a foreign journal);
    130 interrupted by SIGINT (Ctrl-C): no point is launched after it, the finished ones are kept
    in the journal and written to ``OUT`` (or printed, stdout mode) as a partial table, and stderr
    says how many of how many finished and how to resume.
    """
    import signal
    import threading

    from .sweep import Sweep, default_journal, parse_vary

    count_option(args.workers, "--workers")

    def say(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    def finish(s) -> int:
        """Write (or print) the table of the finished points of sweep ``s``; 0 if complete (the
        journal is then deleted), else 130 (partial; how to resume on stderr)."""
        from .simulate import write_table
        df = s.table()
        complete = s.done == s.total
        if args.output and len(df):
            write_table(df, Path(args.output))
        elif not args.output:
            print(df.to_csv(index=False, float_format="%.12g") if len(df) else "", end="", flush=True)
        if complete:
            s.close(remove_journal=True)
            runs = f"{len(df)} runs" + (f" ({s.resumed} from the journal, {s.ran} run now)" if s.resumed else "")
            # a failed point is a result (its row says why), but the summary says how many there
            # are: "sweep: 4 runs" hid one that stopped
            failed = int((df["status"] != "ok").sum()) if "status" in df.columns and len(df) else 0
            if failed:
                first = str(df.loc[df["status"] != "ok", "status"].iloc[0])
                runs += f", {failed} of them failed (see the status column; the first: {first[:160]})"
            say(f"sweep: {runs} -> {args.output or 'stdout'}")
            return 0
        where = (f" -> {args.output} (partial)" if args.output and len(df) else
                 f"; nothing written to {args.output}" if args.output else " (partial table on stdout)")
        how = (f"; rerun the same command to resume (journal {s.journal.path})" if s.journal is not None
               else "; not resumable: give -o OUT or --journal PATH to keep a journal")
        say(f"sweep: interrupted: {s.done} of {s.total} points finished{where}{how}")
        return 130

    # Ctrl-C raises KeyboardInterrupt once; later ones are ignored, so that the table of the
    # finished points is written whole
    armed = [True]

    def on_sigint(signum, frame):
        if armed[0]:
            armed[0] = False
            raise KeyboardInterrupt

    previous = None
    if threading.current_thread() is threading.main_thread() and callable(signal.getsignal(signal.SIGINT)):
        previous = signal.signal(signal.SIGINT, on_sigint)
    s = None
    try:
        try:
            vary = parse_vary(args.vary)
            if not vary:
                raise SystemExit("sweep: give at least one --vary KEY=[v1, v2, ...]")
            journal = Path(args.journal) if args.journal else (default_journal(args.output) if args.output else None)
            if journal is not None:
                for other, what in ((args.output, "the output"), (args.file, "the scenario file")):
                    if other and journal.resolve() == Path(other).resolve():
                        raise ValueError(f"--journal {journal}: is {what}; give another path")
            if args.output:
                # an output next to a journal is a partial table of this sweep: resuming rewrites it
                resuming = journal is not None and journal.exists() and Path(args.output).exists()
                checked_output(args.output, (".csv", ".parquet"), args.file, args.force or resuming)
            # a journal holding points of another sweep is refused (before the resume message):
            # this one would overwrite the output and delete the journal once complete, and the
            # other sweep's finished points with it
            s = Sweep(args.file, vary, args.overrides, args.variant, journal=journal, force=args.force, log=say,
                      keep_foreign=False)
        except KeyboardInterrupt:
            say("sweep: interrupted before any point ran")
            return 130
        try:
            s.run(workers=args.workers, scheduler=args.scheduler, cache_dir=cache_arg(args),
                  progress=not args.quiet)
        except KeyboardInterrupt:
            pass
        try:
            armed[0] = False
            return finish(s)
        except KeyboardInterrupt:       # raised once only, in the instant before disarming
            return finish(s)
    finally:
        if s is not None:
            s.close()
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


def build_parser():
    """The parser of the fast solver's commands (modes, simulate, linearize, sweep). The
    verification commands (reference, compare, gate) are added by ``comparisons.cli``, so that
    this package imports neither ``reference`` nor ``comparisons``."""
    ap = argparse.ArgumentParser(prog="sadacs", description="Fast flexible-multibody simulation (SADACS) and its verification against a high-fidelity reference.")
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("modes", help="component and system modes at the initial configuration")
    add_common(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--angles", action="append", default=[], metavar="HINGE=a1,a2,a3",
                   help="evaluate at these Euler angles (rad) instead of the initial ones")
    p.add_argument("--plot", default=None, metavar="DIR",
                   help="write one PNG per retained system mode (deformed shapes, 3 projections) to DIR")
    p.set_defaults(func=cmd_modes)

    p = sub.add_parser("simulate", help="the fast SADACS solver")
    add_common(p)
    p.add_argument("-o", "--output", required=True, help="output table, .csv or .parquet")
    p.add_argument("--log", help="write counters and the mode-update log to this JSON file")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("linearize", help="state-space model at the initial configuration: poles, zeros, D")
    add_common(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_linearize)

    p = sub.add_parser("sweep", help="a parameter study over scenario variants (locally or on Dask)",
                       description="A parameter study: the Cartesian product of the --vary keys. Each finished point "
                                   "is journalled at once (OUT.journal.jsonl or --journal); rerunning the same "
                                   "command resumes, running only the missing points (failed points are results, "
                                   "kept). Ctrl-C stops launching points, writes the finished ones to OUT "
                                   "(partial) and exits 130.")
    add_common(p)
    p.add_argument("--vary", action="append", default=[], metavar="KEY=[v1,v2,...]",
                   help="a key and its values (TOML array); repeatable: the Cartesian product is run")
    p.add_argument("-o", "--output", default=None, help="table of results (.csv or .parquet); default stdout")
    p.add_argument("--force", action="store_true",
                   help="overwrite an existing output file and discard its journal (start over)")
    p.add_argument("--journal", default=None, metavar="PATH",
                   help="journal of finished points (JSON Lines; resumed when rerun); default OUT.journal.jsonl "
                        "next to -o OUT, none in stdout mode unless given")
    p.add_argument("--workers", type=int, default=1, help="local Dask worker processes (1: sequential)")
    p.add_argument("--scheduler", default=None, help="address of a Dask distributed scheduler")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_sweep)

    return ap, sub


def run(ap, argv=None) -> int:
    """Parse and dispatch; a scenario that breaks the contract exits 2 with its message."""
    from .scenario import ScenarioError

    args = ap.parse_args(argv)
    _progress_log(not getattr(args, "quiet", False))
    try:
        _one_variant(args)
        return args.func(args)
    except (KeyboardInterrupt, SystemError) as e:   # Ctrl-C in a command without its own handling
        if not isinstance(e, KeyboardInterrupt):
            from .simulate import by_interrupt
            if not by_interrupt(e):                  # (inside numba's dispatcher it is a SystemError)
                raise
        print(f"{getattr(args, 'command', None) or 'sadacs'}: interrupted (outputs are written whole or not at all; "
              f"a compare folder holds report.md and summary.json only once complete)", file=sys.stderr)
        return 130
    except ScenarioError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except ValueError as e:  # geometric refusals (gimbal lock, patches...) found while building
        print(f"error: {args.file}: {e}", file=sys.stderr)
        return 2
    except RuntimeError as e:  # a run that left its physics (sadacs.simulate.SimulationFailed, ...)
        from .simulate import SimulationFailed
        if not isinstance(e, SimulationFailed) and type(e).__name__ != "ReferenceFailed":
            raise
        print(f"error: {e}", file=sys.stderr)
        return 3


def _one_variant(args) -> None:
    """``--variant`` (collected by :func:`add_common`) as one name or None; given more than once
    it is refused (ValueError, exit code 2): the last one was silently kept."""
    given = getattr(args, "variant", None)
    if not isinstance(given, list):
        return
    if len(given) > 1:
        raise ValueError(f"--variant given {len(given)} times ({', '.join(map(repr, given))}): "
                         f"give one (a run applies one variant; add --set KEY=VALUE for more)")
    args.variant = given[0]


def _progress_log(on: bool) -> None:
    """The progress messages of long work (the ``sadacs`` logger: component reductions) on stderr,
    unless ``-q``."""
    import logging
    log = logging.getLogger("sadacs")
    if not any(getattr(h, "_sadacs_cli", False) for h in log.handlers):
        h = logging.StreamHandler(sys.stderr)
        h.setFormatter(logging.Formatter("%(message)s"))
        h._sadacs_cli = True
        log.addHandler(h)
    log.setLevel(logging.INFO if on else logging.WARNING)


def main(argv: list[str] | None = None) -> int:
    """The fast solver's commands alone (``python -m sadacs.cli``). The ``sadacs`` console
    script is ``comparisons.cli:main``: these plus reference, compare and gate."""
    ap, _ = build_parser()
    return run(ap, argv)


if __name__ == "__main__":
    sys.exit(main())
