"""The full ``sadacs`` command line: the fast solver's commands (``sadacs.cli``) plus the
verification commands, which need the reference and the comparison framework:
``sadacs reference``, ``sadacs compare``, ``sadacs gate`` and ``sadacs bench``. It lives here so that the solver
package imports neither ``reference`` nor ``comparisons`` (the layering of DESIGN.md)."""
from __future__ import annotations

import sys
from pathlib import Path

from sadacs.cli import add_common, cache_arg, count_option, incomplete_path, output_path, build_parser, run


def cmd_reference(args) -> int:
    from sadacs.scenario import load_scenario
    from sadacs.results import write_table

    from sadacs.scenario import ScenarioError

    out = output_path(args)
    overrides = list(args.overrides)
    if args.step is not None:
        # --step is reference.step given on the command line: the file's rules apply to it (a
        # step of 0 was a ZeroDivisionError, -1, inf or one longer than solver.step ran silently
        # at solver.step)
        step = args.step.strip()
        if step != "auto":
            try:
                step = repr(float(step))        # (TOML for what Python reads: .001, 1., inf, nan)
            except ValueError:
                raise ScenarioError(f"{args.file}: --step: a step in seconds or \"auto\", got {args.step!r}") from None
        overrides.append('reference.step="auto"' if step == "auto" else f"reference.step={step}")
    try:
        sc = load_scenario(args.file, overrides, args.variant)
    except ScenarioError as e:
        raise ScenarioError(f"{e} (from --step {args.step})" if args.step is not None and "reference.step" in str(e)
                            else str(e)) from None
    if args.rigid:
        from reference.pinocchio_run import run_rigid
        res = run_rigid(sc, cache_dir=cache_arg(args))
        write_table(res.to_frame(), out)
        print(f"{sc.name}: Pinocchio rigid run, {res.counters['steps']} steps, "
              f"{res.counters['wall_s']:.3f} s -> {out}", file=sys.stderr)
        return 0
    from reference.exudyn_run import ReferenceFailed, run_reference
    try:
        ref = run_reference(sc, progress=not args.quiet, cache_dir=cache_arg(args),
                            use_cache=not args.no_cache)
    except ReferenceFailed as e:
        # keep what was computed, as `simulate` does: the table up to the failure, marked incomplete
        if e.partial is not None:
            part = incomplete_path(out)
            write_table(e.partial.to_frame(), part)
            t_end = float(e.partial.t[-1]) if len(e.partial.t) else 0.0
            print(f"error: {e}", file=sys.stderr)
            print(f"{sc.name}: INCOMPLETE reference: table up to t = {t_end:.6g} s -> {part}", file=sys.stderr)
            return 3
        raise
    write_table(ref.result.to_frame(), out)
    # the physics check compare applies (comparisons.health, without the rigid baseline): a run
    # that went outside the linear elastic model is written for inspection but is a failed run,
    # exit 3 as simulate's monitor makes it (an outside user's diverged gimbal, its plate tip
    # moved 0.56 m on 1.2 m, and the spin-up beam at W = 10, 105 m on 10 m, were plain successes)
    from sadacs.system import build_system
    from comparisons.health import check_run
    try:
        causes = check_run(ref.result.to_frame(), sc, build_system(sc, cache_arg(args)), None, "reference")
    except Exception as e:  # noqa: BLE001 - the table is written: a check that cannot run says so
        print(f"warning: {sc.name}: the physics check could not run ({type(e).__name__}: {e})", file=sys.stderr)
        causes = []
    if causes:
        for cause in causes:
            print(f"error: {sc.name}: {cause}", file=sys.stderr)
        print(f"{sc.name}: the Exudyn reference FAILED its physics check (its table, written for inspection: "
              f"{out})", file=sys.stderr)
        return 3
    how = (f"from the result cache (not run now; the original run took {ref.wall_s:.3f} s)"
           if ref.counters.get("cached") else f"{ref.wall_s:.3f} s")
    auto = ref.counters.get("auto")
    if auto:
        steps = ", ".join(f"{e['step']:.4g} s" + ("" if e["change"] is None else f" (change {e['change']:.3g})")
                          for e in auto)
        verdict = ("converged" if ref.counters.get("auto_converged") else
                   f"NOT converged: reference.min_step = {sc.reference.min_step:g} s reached")
        print(f"{sc.name}: step \"auto\": {steps}; tolerance {ref.counters.get('auto_tolerance'):g}, {verdict}",
              file=sys.stderr)
    print(f"{sc.name}: Exudyn reference, step {ref.step:g} s, {how} -> {out}", file=sys.stderr)
    return 0


def cmd_compare(args) -> int:
    from comparisons.compare import compare_scenario

    count_option(args.repeats, "--repeats")
    summary = compare_scenario(args.file, args.out, args.overrides, args.variant, repeats=args.repeats,
                               matched=not args.no_matched, cache_dir=cache_arg(args),
                               progress=(lambda m: None) if args.quiet else (lambda m: print(m, file=sys.stderr)))
    if summary["failed"]:
        print(f"{summary['scenario']}: FAILED: " + "; ".join(summary["failed"]))
        return 3
    h, ref = summary["headline"], summary["reference"]
    if summary.get("nothing_measured"):
        from comparisons.compare import NOTHING_MEASURED
        print(f"{summary['scenario']}: {NOTHING_MEASURED}")
        return 0
    sp = {s["kind"]: s for s in summary["speed"]}
    what = "worst error (total motion, no flexible signal)" if h["metric"] == "nrms" else "worst flexible-part error"
    speed = ("speedup " + ", ".join(f"{k} {v['speedup_warm']:.3g}x warm / {v['speedup_cold']:.3g}x cold"
                                    for k, v in sp.items())) if sp else "no speedup (see the report)"
    print(f"{summary['scenario']}: {what} {h['value']:.3g} ({h['metric']}, {h['column']}); "
          f"reference error {ref['error']:.3g} ({'converged' if ref['converged'] else 'NOT converged'}); {speed}")
    return 0


def cmd_gate(args) -> int:
    from comparisons.gate import BASELINE, GATE_REPORT, THRESHOLDS, run_gate, run_mutants

    if args.mutants:
        table = run_mutants(args.scenario or None, Path(args.thresholds or THRESHOLDS),
                            Path(args.baseline or BASELINE), GATE_REPORT,
                            log=lambda m: print(m, file=sys.stderr), cache_dir=cache_arg(args))
        bad = [f"{n}: {m}" for n, row in table.items() for m, (v, _) in row.items()
               if v in ("MISSED", "FAIL")]
        for b in bad:
            print(f"gate mutants: {b}", file=sys.stderr)
        print(f"gate mutants: table written to {GATE_REPORT}", file=sys.stderr)
        return 1 if bad else 0
    return run_gate(args.scenario or None, args.overrides, Path(args.thresholds or THRESHOLDS),
                    Path(args.baseline or BASELINE), args.update_baseline,
                    log=lambda m: print(m, file=sys.stderr), cache_dir=cache_arg(args))


def cmd_bench(args) -> int:
    from comparisons.work_precision import run as work_precision

    count_option(args.repeats, "--repeats")
    count_option(args.ref_repeats, "--ref-repeats")
    s = work_precision(args.file, args.variant, args.overrides, args.out, args.repeats, args.ref_repeats, args.quick,
                       progress=(lambda m: None) if args.quiet else (lambda m: print(m, file=sys.stderr)))
    for x in s["speedups"]:
        print(f"{s['scenario']}: error {x['error_level']:.3g}: sadacs {x['fast_s']:.4g} s, Exudyn "
              f"{x['reference_s']:.4g} s, speedup {x['speedup']:.0f}x")
    if not s["speedups"]:
        print(f"{s['scenario']}: the two fronts share no error level")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap, sub = build_parser()
    p = sub.add_parser("reference", help="the high-fidelity reference (Exudyn), or --rigid (Pinocchio)")
    add_common(p)
    p.add_argument("-o", "--output", required=True, help="output table, .csv or .parquet")
    p.add_argument("--rigid", action="store_true", help="the rigid tree through Pinocchio")
    p.add_argument("--step", default=None, help='override reference.step (s, or "auto"); the file\'s rules apply')
    p.add_argument("--no-cache", action="store_true", help="run the reference even if its result is cached")
    p.add_argument("--force", action="store_true", help="overwrite an existing output file")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_reference)

    p = sub.add_parser("compare", help="fast solver against the reference: tables, figures, report")
    add_common(p)
    p.add_argument("--out", default=None, help="report folder (default runs/<scenario name>; the committed reports/ are written by python -m comparisons.report_all)")
    p.add_argument("--repeats", type=int, default=3, help="timed repeats of the fast solver (median)")
    p.add_argument("--no-matched", action="store_true", help="skip the matched-accuracy reference sweep")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("gate", help="CI validation gate over the scenario library")
    p.add_argument("--scenario", action="append", default=[], help="only this scenario (repeatable)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a key in every gated scenario (e.g. to check the gate fails)")
    p.add_argument("--thresholds", default=None, help="thresholds file (default comparisons/gate_thresholds.toml)")
    p.add_argument("--baseline", default=None, help="baseline file (default reports/gate_baseline.json)")
    p.add_argument("--update-baseline", action="store_true", help="rewrite the baseline from this run")
    p.add_argument("--cache-dir", default=None,
                   help="cache root (default $SADACS_CACHE_DIR or ~/.cache/sadacs); 'none' disables")
    p.add_argument("--mutants", action="store_true",
                   help="mutation-test the gate: every applicable mutant must fail it (writes reports/gate.md)")
    p.set_defaults(func=cmd_gate, file="(gate)")

    p = sub.add_parser("bench", help="work-precision fronts of sadacs and the reference (time against error)")
    add_common(p)
    p.add_argument("--out", default=None, help="report folder (default reports/work-precision/<scenario>)")
    p.add_argument("--repeats", type=int, default=3, help="timed repeats of each fast-solver setting")
    p.add_argument("--ref-repeats", type=int, default=1, help="timed repeats of each reference setting")
    p.add_argument("--quick", action="store_true", help="a smaller grid of both codes")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_bench)

    return run(ap, argv)


if __name__ == "__main__":
    sys.exit(main())
