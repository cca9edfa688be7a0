"""The time integration of the Exudyn reference at a fixed step (:func:`run_fixed`): the
integration segments (:func:`_segments`), Exudyn's solver settings (:func:`_settings`), the
samples, the sampled controllers and the output table.

Time: the samples ``t_k = k * solver.step`` are the control and output instants; the step is
``solver.step / n_sub`` with ``n_sub = ceil(solver.step / step)`` (at most the step asked), so the
samples are step boundaries. Samples are read in the pre-step call (the state is then that of
the step start, ``t - h``); the controllers are evaluated there on the total motion measured in
Exudyn and their torques held until the next sample (ZOH).

Generalised-alpha carries its acceleration variable across steps, so a jump of the load inside
one integration costs an O(h) error: the new value enters the first step only partly, like a
lag of about h/2. For the open-loop profiles' breakpoints (bang-bang switches, starts and ends)
the integrator is therefore restarted there with consistent initial accelerations (Exudyn's
``InitializeSolverInitialConditions``; the solver data stay); that keeps second order through a
bang-bang switch (``tests/test_exudyn_transient.py``), as the fast solver keeps its order by
splitting steps. A breakpoint inside a sample interval splits it (and restarts at both of its
ends, so that every segment from a sample time lands on the samples). Within a segment
[a, b] the open-loop inputs are evaluated at ``t`` clamped to ``[a, b - 1e-9 (b - a)]``: the
right limit at a, the left limit at b. The held controller torques change at every sample:
restarting there too is possible (``ReferenceSettings.zoh_restart``) but off by default (see
there); their lag of ~h/2 (h <= solver.step / 4 in "auto") is the one first-order term.

Integrator: Exudyn's generalised-alpha (index 3, Arnold-Bruls form), spectral radius 0.9,
modified Newton (Jacobian kept while the contraction is good), Newton tolerances relative 1e-8 /
absolute 1e-10 (Exudyn's defaults: 6e-8 of the outputs from a full Newton at 1e-12 on hub-plate;
1e-6 changes them by 4e-6 for 10 % less time; full Newton is 4-7x slower), dense LU (the systems
have 20-100 coordinates; dense is also what Exudyn needs for initial accelerations with initial
velocities), ``exudynCPPfast`` when available. No graphics, no solution file, no sensors; the
sensor channels are computed from the nodal and modal coordinates (``reference.exudyn_probe``).
"""
from __future__ import annotations

import math
import time

import numpy as np

from sadacs.results import SimulationResult
from sadacs.scene import Scene

from .exudyn_probe import _Probe
from .exudyn_scene import _build
from .exudyn_settings import (DEFAULT_SETTINGS, ReferenceFailed, ReferenceRun, ReferenceSettings, _exudyn,
                              exudyn_module_name, substeps)


# ---------------------------------------------------------------------------------------------
# one fixed-step run
# ---------------------------------------------------------------------------------------------

def _segments(times: np.ndarray, breakpoints, restart_every_sample: bool) -> list[tuple]:
    """Integration segments (a, b, k): each is one integrator start (consistent accelerations at
    a); k is the sample index when a is a sample time (else None). Restarts at every breakpoint of
    the open-loop inputs, and at every sample when controllers act (ZOH); a breakpoint inside a
    sample interval also restarts at both ends of that interval, so that the steps of every
    segment starting at a sample time land on the samples."""
    N = len(times) - 1
    ss = times[1] - times[0]
    restart = {0}
    if restart_every_sample:
        restart.update(range(N))
    inner: dict[int, list[float]] = {}
    for bp in breakpoints:
        if not 0.0 < bp < times[-1]:
            continue
        k = int(round(bp / ss))
        if abs(bp - times[k]) <= 1e-9 * ss:
            restart.add(k)
            continue
        k = int(np.floor(bp / ss))
        if times[k] + 1e-9 * ss < bp < times[k + 1] - 1e-9 * ss:
            inner.setdefault(k, []).append(float(bp))
            restart.add(k)
            if k + 1 < N:
                restart.add(k + 1)
    marks = sorted(r for r in restart if r < N) + [N]
    out = []
    for r0, r1 in zip(marks[:-1], marks[1:]):
        if r0 in inner:
            edges = [times[r0], *sorted(set(inner[r0])), times[r0 + 1]]
            out.append((edges[0], edges[1], r0))
            out.extend((a, b, None) for a, b in zip(edges[1:-1], edges[2:]))
            if r1 > r0 + 1:            # cannot happen (r0 + 1 is a restart), kept for safety
                out.append((times[r0 + 1], times[r1], r0 + 1))
        else:
            out.append((times[r0], times[r1], r0))
    return out


def _settings(opts: ReferenceSettings):
    exu = _exudyn()
    st = exu.SimulationSettings()
    st.solution.file.write = False
    st.solution.sensors.active = False
    st.show.globalTimers = False
    st.show.computationTime = False
    st.linearSolver.solverType = getattr(exu.LinearSolverType, opts.linear_solver)
    ti = st.timeIntegration
    ti.verboseMode = 0
    ti.adaptiveStep = False
    ti.automaticStepSize = False
    ti.generalizedAlpha.spectralRadius = opts.spectral_radius
    ti.generalizedAlpha.computeInitialAccelerations = True
    nw = ti.newton
    nw.useModifiedNewton = opts.modified_newton
    nw.relativeTolerance = opts.relative_tolerance
    nw.absoluteTolerance = opts.absolute_tolerance
    nw.maxIterations = opts.max_iterations
    return st


def run_fixed(sim: Scene, step: float, opts: ReferenceSettings = DEFAULT_SETTINGS,
              modes_cache: dict | None = None, progress: bool = False, callback=None) -> ReferenceRun:
    """One reference run at a fixed step (at most ``step``: ``solver.step / ceil(solver.step /
    step)``, so that the samples are step boundaries). ``callback(k, t, run, probe)``, if given, is
    called at every sample after the channels are recorded (diagnostics, e.g. momentum)."""
    exu = _exudyn()
    t_start = time.perf_counter()
    sc = sim.sc
    modes_cache = {} if modes_cache is None else modes_cache
    run = _build(sim, opts, modes_cache)
    mbs = run.scene.mbs
    sd = mbs.systemData
    CT = exu.ConfigurationType
    probe = _Probe(sim, run)
    inputs = run.inputs

    ss = sc.solver.step
    N = int(round(sc.solver.duration / ss))
    times = ss * np.arange(N + 1)
    n_sub = substeps(ss, step)
    h = ss / n_sub
    # sampled controllers (ZOH); analog servos (gimbal_pd sampled = false) are already in the
    # connector: their gains in the hinge stiffness/damping (sadacs.system), the moving set point
    # kp theta_c(t) + kd theta_c'(t) in the open-loop inputs
    has_ctrl = any((c.kind == "gimbal_pd" and c.sampled) or c.kind == "attitude_pd" for c in sc.controllers)
    segments = _segments(times, sim.breakpoints, has_ctrl and opts.zoh_restart)
    st = _settings(opts)
    ti = st.timeIntegration
    solver = exu.MainSolverImplicitSecondOrder()
    root = sim.system.order[0]
    out = np.empty((N + 1, len(sim.columns)))
    counters = {"steps": 0, "newton_iterations": 0, "jacobians": 0, "solves": 0}
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=N, unit="sample", mininterval=0.5, leave=False, desc=f"{sc.name} h={h:.3g}")

    ctl = {"cmds": None, "k0": 0, "k1": 0}

    last = {"k": -1}

    def sample(k):
        """Record sample k from the current state; close the loops there (ZOH from t_k on)."""
        probe.reset()
        th, thd = probe.axes()
        probe.record(out[k], th, thd)
        last["k"] = k
        if callback is not None:
            callback(k, times[k], run, probe)
        if bar is not None and k:
            bar.update(1)
        if has_ctrl and k < N:
            if ctl["cmds"] is None or k >= ctl["k1"]:
                ctl["k0"], ctl["k1"] = k, min(N, k + 2048)
                _, ctl["cmds"] = sim.tabulate(ctl["k0"], ctl["k1"], times, 1)
            R_root = w_root = None
            if sim.attitude_ctrl:
                _, R_root, w_root, _ = probe.body(root)
            inputs.set_hold(sim.control_law(k - ctl["k0"], ctl["cmds"], th, thd, R_root, w_root))

    seg = {"a": 0.0, "h": h, "k": None}   # current segment: start, step, first sample index (aligned)

    def pre_step(mbs_, t):
        if seg["k"] is not None:
            m = int(round((t - seg["a"]) / seg["h"])) - 1      # the state is at a + m h
            if m > 0 and m % n_sub == 0:
                sample(seg["k"] + m // n_sub)
        inputs.apply(mbs_, t)
        return True

    mbs.SetPreStepUserFunction(pre_step)
    t_loop = time.perf_counter()
    first = True
    for a, b, ka in segments:
        if ka is not None:                   # a is sample time t_ka
            sample(ka)
        kb = int(round(b / ss))
        if ka is not None and abs(b - times[kb]) <= 1e-9 * ss:      # from sample ka to sample kb
            n = n_sub * (kb - ka)
            seg.update(a=float(a), h=(b - a) / n, k=ka)
        else:                                # a piece of a sample interval cut by a breakpoint
            n = max(1, int(math.ceil((b - a) / h - 1e-6)))
            seg.update(a=float(a), h=(b - a) / n, k=None)
        inputs.interval(a, b)
        inputs.apply(mbs, a)                 # u(a+) for the initial accelerations
        if not first:
            sd.SetSystemState(sd.GetSystemState(CT.Current), CT.Initial)
        ti.startTime = float(a)
        ti.endTime = float(b)
        ti.numberOfSteps = n
        try:
            if first:
                ok = solver.InitializeSolver(mbs, st)
            else:      # restart: initial conditions (consistent accelerations) only; solver data stay
                solver.InitializeSolverInitialConditions(mbs, st)
                ok = True
            first = False
            ok = ok and solver.SolveSteps(mbs, st)
        except Exception as e:   # Exudyn raises on a failed Newton when steps may not adapt
            ok, why = False, str(e)
        else:
            why = "Newton did not converge"
        if not ok:
            k = last["k"]
            partial = SimulationResult(times[:k + 1], list(sim.columns), out[:k + 1].copy(), {}, [])
            raise ReferenceFailed(
                f"{sc.name}: Exudyn reference failed at step {h:.3g} s after t = {times[max(k, 0)]:.6g} s (the "
                f"last sample it reached; {why}). If the motion grows before that (see the partial table), "
                f"the scene diverged; otherwise try a smaller reference.step", partial) from None
        counters["steps"] += n
        counters["solves"] += 1
    sample(N)
    if not first:
        counters["newton_iterations"] = int(solver.it.newtonStepsCount)   # totals since InitializeSolver
        counters["jacobians"] = int(solver.it.newtonJacobiCount)
        solver.FinalizeSolver(mbs, st)
    if bar is not None:
        bar.close()
    t_end = time.perf_counter()
    if not np.all(np.isfinite(out)):
        k = int(np.argmax(~np.all(np.isfinite(out), axis=1)))
        raise ReferenceFailed(f"{sc.name}: the Exudyn reference produced non-finite outputs at t = {times[k]:.6g} s "
                              f"(step {h:.3g} s): the run diverged",
                              SimulationResult(times[:k], list(sim.columns), out[:k].copy(), {}, []))
    counters.update({
        "wall_s": t_end - t_start, "build_s": run.build_s, "integrate_s": t_end - t_loop,
        "step": h, "n_sub": n_sub, "ode2": int(sd.ODE2Size()), "ae": int(sd.AEsize()),
        "input_evaluations": inputs.calls, "cached": False, "exudyn_version": exu.__version__,
        "exudyn_module": exudyn_module_name(),
        "integrator": f"generalised-alpha rho_inf={opts.spectral_radius}, "
                      f"{'modified' if opts.modified_newton else 'full'} Newton "
                      f"rtol={opts.relative_tolerance:g} atol={opts.absolute_tolerance:g}",
        "backend": "exudyn",
    })
    res = SimulationResult(times, list(sim.columns), out, dict(counters), [])
    return ReferenceRun(res, h, counters["wall_s"], counters)
