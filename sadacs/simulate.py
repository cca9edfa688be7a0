"""The SADACS time loop (paper fig. 4): rigid (RB) and flexible (FB) solutions side by side.

Sampled-data frame at ``solver.step`` (the control and output period):

1. at each sample ``t_k`` the total motion (RB + FB, the flexible gimbal angles added to the
   rigid Euler angles, eq 10 for small rotations) is recovered for the requested channels and
   for the controllers;
2. controllers compute torques from the total motion; they are held over the step (ZOH);
3. the RB tree is advanced by a 4th-order Runge-Kutta-Munthe-Kaas step (``rigid_substeps``
   per sample) with open-loop loads evaluated at the stage times and the held control torques;
   the FB modes are advanced exactly with a first-order hold of their modal force (exact for
   the held torques and for piecewise-linear loads). Steps are split at the breakpoints of the
   load profiles, so discontinuous profiles (bang-bang) cost no order;
4. if a free gimbal angle moved more than ``update_threshold_deg`` from the angles of the last
   merge, the system is merged again, its modes recomputed (or taken from the cache of
   configurations already seen), and the flexible state carried across (flexible.map_state:
   the motion about the quasi-static one is projected, displacement about the equilibrium
   ``Omega^-2 Bm u`` and velocity about its rate ``Omega^-2 Bm u_dot``, and the quasi-static
   motion is the new model's). The merge is **centred on the coming interval**: at the RB angles extrapolated
   half an interval ahead along the gimbal rates (``update_ahead`` x the threshold for the
   fastest axis, no further than the last interval's duration at today's rates), so that a
   model is used on both sides of its angles and its first-order error changes sign within
   the interval instead of growing from 0 to the threshold (``update_ahead = 0``: at the RB
   angles, as the paper states it). Measured (``reports/update-study``): on paper-tree-slew
   (ci), the worst column against a 0.1 deg run is 0.47 / 0.16 / 0.067 at 5 / 1 / 0.5 deg at
   the RB angles and 0.085 / 0.039 / 0.016 centred, with half the updates.

Gimbal springs and dampers split exactly as the linear model does. With ``x = R y + S eta``
(R the rigid motions the RB integrates: 6 free-floating + every free axis; S the flexible modes,
M-orthogonal to R): the RB carries ``-k theta_rigid - c theta_dot_rigid`` inside its stages and
receives the flexible part ``-k y_theta - c y_theta_dot`` as a held torque; the FB modes are
computed with the springs in K on the complement of R, so the spring's action on the flexible
angle is inside the modes; the FB receives the rigid part ``-k theta_rigid - c theta_dot_rigid``
with a first-order hold between the RB states at both ends of the step; the dampers' action on
the flexible angles enters the modal damping by its diagonal (``zeta_i += c phi_i^2 /
(2 omega_i)``, the usual approximation of non-proportional damping).

Open loop, RB and FB are independent: the FB sees only the loads (gimbal torques, wrenches),
the RB only the loads and the controllers. Nothing the scene does not need is built: no
flexible body -> no merge, no eigensolution, no FB; no free axis -> no updates; only the
requested channels are recovered.
"""
from __future__ import annotations

import contextlib
import logging
import time

import numpy as np

from . import loop as _loop
from . import rigid as rb
from .rigid.so3 import quat_of, rotvec_of_composition
from .inertial import inertial_inputs, inertial_warnings
from .flexible import CARRY_MODES, FlexibleModel, build_flexible, component_damping, map_state, step_modal
from .memo import by_identity
from .merge import merge
from .modes import system_modes
from .results import SimulationFailed, SimulationInterrupted, SimulationResult, write_table  # noqa: F401 (the public names' old home)
from .rotations import quat_to_matrix
from .scenario import Scenario
from .scene import Scene, initial_state, rigid_tree, stage_times  # noqa: F401 (likewise)
from .system import System

_log = logging.getLogger("sadacs")       # progress of long work (the CLI shows INFO on stderr)


#: a gimbal whose first and third free axes are this close to parallel (|cos| or |sin| of the
#: middle angle) stops the run: the Euler rates blow up as 1 / that measure
LOCK_MEASURE = 0.05
#: a sensor's elastic displacement beyond this fraction of its component's size stops the run
DEFLECTION_LIMIT = 0.1
#: explicit RK4 is stable for |lambda h| below 2.83 on the imaginary axis (2 sqrt 2: an undamped
#: spring) and 2.785 on the negative real axis; the bound used is the smaller, for either
RK4_LIMIT = 2.78
#: a scene without external loads (gimbal torques, springs and gimbal controllers are internal)
#: conserves the rigid tree's linear and angular momentum; a drift beyond this fraction of the
#: momentum scale (the larger of |p0|, |H0| and sqrt(2 KE_max m) / sqrt(2 KE_max I), KE_max
#: followed at every sample; also the impulse of the gimbal torques so far, the momentum they
#: exchanged, which a motion faster than the samples can hide from KE_max: for the linear momentum
#: over the radius of gyration sqrt(I / m)) stops
#: the run. RK4 keeps it to ~1e-11 (sadacs.rigid), so 1e-6 is a failed integration, not rounding
MOMENTUM_TOL = 1e-6
#: the momentum is checked every this many samples (and at the last)
MOMENTUM_EVERY = 16
#: a passive scene's rigid energy may exceed its initial value by at most this fraction (the
#: exchange with the flexible modes: their energy is ~1e-3 of it in the library; RK4 keeps the
#: rigid tree's own to ~1e-11)
ENERGY_GROWTH = 0.05
#: validity envelope (warnings, not failures): the method has no geometric stiffening or
#: centrifugal softening, so its error grows with the angular rate of a flexible body over its
#: first flexible frequency. The ratio is the largest rate the run reached over the lowest
#: frequency of the FB's modes (those of the time loop, every free axis among the rigid motions:
#: on the spin-up beam 9.8 rad/s, the beam on a free hub, where the beam clamped to a held hub
#: has 3.79 rad/s). Calibrated on the spin-up beam (ci: 8 s of the 15 s spin-up, so the rate
#: reaches 0.57 of the commanded W = 1..8 rad/s; against the geometrically exact beam;
#: comparisons/stress, reports/stress.md): flexible-part error of the tip 0.021 (ratio 0.058; a
#: rate-independent floor of the ci mesh), 0.028 (ratio 0.231), 0.0503 (0.347), 0.0835 (0.462):
#: it passes 5 % at a ratio of 0.346. The warning starts a little before, at 0.3 (error ~4 %). A
#: run that fails beyond it says so in its failure.
ENVELOPE_RATE_RATIO = 0.3
#: the same missing centrifugal softening shifts a free vibration perpendicular to a body's rotation
#: axis from omega to sqrt(omega^2 - Omega^2) (the floating-frame reference has it): over a run its
#: phase drifts by int Omega^2 dt / (2 omega), growing linearly at a steady spin, so an undamped
#: free vibration's rms difference is about that phase / sqrt(3) while it is small. A beam kicked
#: on a hub spinning at 5, 10 and 25 rad/s (0.048, 0.096 and 0.24 x its first frequency, no rate
#: warning): phase 0.24, 0.96 and 5.97 rad after 2 s, flexible-part error 0.088, 0.35 and 0.91
#: against the reference (0.37 x the phase while it is small; damping 0.005). ``spin_phase_rad``
#: integrates the fastest flexible body's rate squared times the share of the FB's motion that is
#: free vibration (about the quasi-static response to the input, which does not drift), over twice
#: the FB's first frequency: a bound (no drift along the rotation axis). The warning starts at 0.1 rad; the library reads 6e-5-0.012 on the paper
#: scenes, 0.003 on the spin-up beam (ci; its deformation is quasi-static), 0.67-1.46 on
#: spinning-panels (errors 0.05-0.08: its panels vibrate mostly along the spin axis)
ENVELOPE_SPIN_PHASE = 0.1
#: flexible models kept in a shared (sweep) mode cache, oldest dropped first
SHARED_MODES_MAX = 64
#: the bodies' structural damping matrices (damping_model "components"), per system's components and ratio
_STRUCTURAL: dict = {}
#: flexible rotations (rad) of a gimbal angle beyond which the small-rotation (linear) flexible
#: model loses accuracy at the percent level (theta^2 / 6 > 0.2 %)
ENVELOPE_FLEX_ROTATION = 0.1


# ---------------------------------------------------------------------------------------------
# the simulator
# ---------------------------------------------------------------------------------------------

class Simulator(Scene):
    """Setup (everything a configuration determines) and the time loop of one scenario: its
    :class:`~sadacs.scene.Scene` (system, rigid tree, plant, sampling, controller laws) with the
    flexible model and the loop."""

    def __init__(self, scenario: Scenario, cache_dir=None, system: System | None = None,
                 retained: int | None = None, residual: bool | None = None,
                 mode_updates: bool | None = None, flexible: bool = True, shared_modes: dict | None = None,
                 damping_model: str | None = None, update_ahead: float = 1.0,
                 update_carry: str = "deviation", inertial_loads: bool | None = None,
                 update_diagnostics: bool = False):
        """``system``: a built system of this scenario (else built here). ``shared_modes``: a
        dict of flexible models by exact configuration, shared with other simulators of the same
        plant (same :func:`plant_key`: their FB at a configuration is identical), e.g. the points
        of a gain sweep, which all start at the same configuration. Exact keys, so a shared entry
        gives the FB this simulator would compute (the own cache, by rounded angles, is not
        shared: it would make a run's result depend on what ran before it). ``update_ahead``: how
        far ahead of the RB angles a mode update merges, in thresholds along the gimbal rates
        (module docstring, item 4; 0: at the RB angles). ``update_carry``: what an update
        projects (``flexible.map_state``'s ``carry``: "deviation" from the quasi-static
        equilibrium, or the "total" displacement). ``inertial_loads``: override
        ``solver.inertial_loads`` (the rigid motion's velocity-product loads on the FB).
        ``update_diagnostics``: record in each update's entry the part of its projection residual
        off the new rigid motions (``map_state``'s ``split``; for studies, it costs a third of
        the carry)."""
        t0 = time.perf_counter()
        if inertial_loads is not None and not isinstance(inertial_loads, (bool, np.bool_)):
            raise TypeError(f"inertial_loads must be True, False or None, got {inertial_loads!r}")
        if inertial_loads is not None and bool(inertial_loads) != scenario.solver.inertial_loads:
            scenario = scenario.model_copy(update={"solver": scenario.solver.model_copy(
                update={"inertial_loads": bool(inertial_loads)})})
        Scene.__init__(self, scenario, cache_dir, system)
        sc, s = self.sc, self.system
        self.residual = sc.solver.residual if residual is None else residual
        self.updates_enabled = (sc.solver.mode_updates if mode_updates is None else mode_updates) and s.n_free > 0
        if not (np.isfinite(update_ahead) and 0.0 <= update_ahead <= 1.0):
            raise ValueError(f"update_ahead must be in [0, 1] (thresholds ahead of the RB angles), got {update_ahead!r}")
        self.update_ahead = float(update_ahead)
        if update_carry not in CARRY_MODES:
            raise ValueError(f"update_carry must be one of {CARRY_MODES}, got {update_carry!r}")
        self.update_carry = update_carry
        self.update_diagnostics = bool(update_diagnostics)
        self.retained_override = retained if retained is not None else sc.solver.retained_modes
        self.counters = {"steps": 0, "rhs_evals": 0, "merges": 0, "eigensolutions": 0,
                         "mode_updates": 0, "mode_cache_hits": 0,
                         "reductions": s.stats.get("reductions", 0),
                         "reduction_cache_hits": s.stats.get("cache_hits", 0)}
        # damping_model "components": the bodies' damping matrix (their clamped modes, the
        # reference's model), projected on the system modes at each merge; "system": None
        self.structural_damping = None
        self.damping_model = sc.solver.damping_model if damping_model is None else damping_model
        if self.damping_model not in ("system", "components"):
            raise ValueError(f"damping_model: expected 'system' or 'components', got {self.damping_model!r}")
        if self.damping_model == "components" and sc.solver.modal_damping > 0:
            def build():
                C = component_damping(s.comps, s.reference_interface, sc.solver.modal_damping)
                C.setflags(write=False)            # shared by the simulators of this system
                return C
            self.structural_damping = by_identity(_STRUCTURAL, (s.comps, s.reference_interface), build,
                                                  float(sc.solver.modal_damping))
        self.flexible = s.flexible and flexible and sc.solver.flexible
        # the bodies whose velocity-product fields drive the FB (solver.inertial_loads): rigid rows
        self.inl_rows = np.array([self.pos[b] for b in self.plant.inputs.inertial], np.int64)
        #: warnings every run of this setup carries (what the inertial loads cannot load)
        self.setup_warnings = (((inertial_warnings(s) if len(self.inl_rows) else []) + undeformable_bodies(s)
                                if self.flexible else []) + null_loads(sc) + no_outputs(sc))
        self.mode_cache: dict = {}
        self._kept_modes: dict = {}        # per (base model, retained count): the model keeping more modes
        self.shared_modes = shared_modes
        self.fb: FlexibleModel | None = None
        if self.flexible:
            self.fb = self.flexible_at(s.initial_angles())
        self.counters["setup_s"] = time.perf_counter() - t0
        self._setup_counters = dict(self.counters)

    def _input_map(self, merged) -> np.ndarray:
        return self.plant.inputs.input_map(self.system, merged)

    def _output_map(self, merged) -> np.ndarray:
        return self.plant.outputs.output_map(self.system, merged)

    def flexible_at(self, angles, keep: int = 0) -> FlexibleModel:
        """FB at a configuration: merge + eigensolution + residual, cached by rounded angles.

        ``keep``: the least number of modes to retain (within those computed, up to 1.5 x the
        cutoff). A mode update passes the count the run integrates: a retained mode whose
        frequency drifts above ``cutoff_hz`` as the angles change stays retained, because
        dropping it would drop its motion with it (paper-chain4, ci, 1 deg updates: a 24.9 Hz
        mode rising past the 25 Hz cutoff took 2 % of the flexible energy, a velocity projection
        residual of 0.38, at one update; the residual does not shrink with the threshold)."""
        base = self._flexible_at(angles)
        if keep <= base.r or base.r >= len(base.modes.omega):
            return base
        r = min(int(keep), len(base.modes.omega))

        def build():
            with one_blas_thread():
                return build_flexible(base.merged, base.modes, self._input_map(base.merged),
                                      self._output_map(base.merged), self.opts.modal_damping, self.residual,
                                      retained=r, axis_damping=self.c_axis, structural=self.structural_damping)
        return by_identity(self._kept_modes, (base,), build, r)

    def _flexible_at(self, angles) -> FlexibleModel:
        thr = np.radians(self.opts.update_threshold_deg)
        if not np.all(np.isfinite(angles)):
            raise RuntimeError(f"{self.sc.name}: non-finite gimbal angles at a mode update (the run diverged)")
        # the merged model depends on the angles through rotations only: angles a turn apart share
        # an entry (9 turns of a free gimbal took 545 eigensolutions without the wrap)
        wrapped = np.mod(np.asarray(angles, float).ravel() + np.pi, 2 * np.pi) - np.pi
        key = tuple(np.round(wrapped / (thr / 20)).astype(int).tolist())
        hit = self.mode_cache.get(key)
        if hit is not None:
            self.counters["mode_cache_hits"] += 1
            return hit
        exact = None
        if self.shared_modes is not None:
            exact = np.asarray(angles, float).tobytes()
            hit = self.shared_modes.get(exact)
            if hit is not None:
                self.counters["mode_cache_hits"] += 1
                self.mode_cache[key] = hit
                return hit
        with one_blas_thread():
            merged = merge(self.system, angles, springs=True)
            self.counters["merges"] += 1
            cut = self.opts.cutoff_hz
            modes = system_modes(merged, self.system, cutoff_hz=cut, count=self.retained_override,
                                 subset=True, remove="all")
            self.counters["eigensolutions"] += 1
            fb = build_flexible(merged, modes, self._input_map(merged), self._output_map(merged),
                                self.opts.modal_damping, self.residual, axis_damping=self.c_axis,
                                structural=self.structural_damping)
        self.mode_cache[key] = fb
        if exact is not None:
            self.shared_modes[exact] = fb
            while len(self.shared_modes) > SHARED_MODES_MAX:
                self.shared_modes.pop(next(iter(self.shared_modes)))
        return fb

    CHUNK = 4096   # steps whose open-loop inputs and commands are tabulated at once

    def run(self, progress: bool | None = None, loop: str = "compiled") -> SimulationResult:
        """One run from the initial state (re-entrant: the counters are this run's, on top of
        the setup's; the mode cache is kept across runs).

        ``loop="compiled"`` (default) runs the samples between segment boundaries (input
        tables, steps with a load breakpoint inside, mode updates) in one numba call
        (:func:`sadacs.loop.run_samples`); ``loop="python"`` runs every sample here, the
        readable statement of the same arithmetic (tests hold the two equal to rounding).
        ``counters["compile_s"]``: numba's compilations in this run (the compiled loop's first
        in a fresh installation), ``counters["load_s"]``: the compiled loop's machine code loaded
        from numba's disk cache (its first use in a process); neither is in ``loop_s``."""
        if loop not in ("compiled", "python"):
            raise ValueError(f"loop must be 'compiled' or 'python', not {loop!r}")
        from numba.core import event

        # numba's compilations in the run (the first in a fresh installation; none once its disk
        # cache holds the kernels) are timed apart: loop_s is the simulation's time
        timer = event.TimingListener()
        with one_blas_thread(), event.install_listener("numba:compile", timer):
            start = self._start_numba()
            res = self._run(progress, loop)
        comp = timer.duration if timer.done else 0.0
        inside = self.counters.get("load_s", 0.0)         # (the start-up is before the loop's clock)
        for c in (res.counters, self.counters):
            c["compile_s"] = comp
            c["load_s"] = start + inside
            c["loop_s"] = max(c.get("loop_s", 0.0) - comp - inside, 0.0)
        return res

    def _run(self, progress, loop) -> SimulationResult:
        t_start = time.perf_counter()
        self.counters = dict(self._setup_counters)
        sc, s = self.sc, self.system
        h = self.opts.step
        N = int(round(self.opts.duration / h))
        times = h * np.arange(N + 1)
        nsub = self.opts.rigid_substeps
        seg_ends = self.segment_ends(times)
        split_steps = sorted(seg_ends)
        q, v = self.q0.copy(), self.v0.copy()
        fb = self.fb
        r = fb.r if fb is not None else 0
        eta, etad = np.zeros(r), np.zeros(r)
        eta_n, etad_n = np.zeros(r), np.zeros(r)
        out = np.empty((N + 1, len(self.columns)))
        u_prev = np.zeros(self.n_in)         # total input held just before the current sample
        u_rate = np.zeros(self.n_in)         # its slope there (the FOH of the last step)
        nb_, nv = self.packed.nb, self.packed.nv
        nf, ir = self.n_free, self.i_root
        taus = np.zeros((3, nv))
        fext = np.zeros((3, nb_, 6))
        has_wrench = bool(self.wrench_pairs)
        merge_free = np.array([s.hinges[hh].angles[a] for hh, a in s.free_axes])
        thr = np.radians(self.opts.update_threshold_deg)
        updates = []
        bar = _progress(N, progress)
        y = np.zeros(self.n_out)
        ydm = np.zeros(self.n_out)
        yd = np.zeros(self.n_out)
        passive = any(np.any(hd.stiffness[hd.free] > 0) or np.any(hd.damping[hd.free] > 0) for hd in s.hinges)
        has_ctrl = self.has_sampled_control
        u_hold = np.zeros(self.n_in)
        U3 = cmds = None
        k0 = 0

        def rb_step(q, v, U, hs):
            if mom is not None and nf:
                # internal momentum exchanged by the gimbal torques (Simpson over the stage loads):
                # a floor of the angular-momentum scale for motions between samples
                mom["impulse"] += hs * float(np.sum(np.abs(U[0, :nf]) + 4.0 * np.abs(U[1, :nf]) + np.abs(U[2, :nf]))) / 6.0
            taus[:, 6:] = U[:, :nf]
            taus[:, :6] = U[:, ir:ir + 6]
            if has_wrench:
                self.body_wrenches(U, fext)
                return rb.step_rk4(self.packed, q, v, hs, taus, fext)
            return rb.step_rk4(self.packed, q, v, hs, taus)

        inl_c0 = self.plant.inputs.i_inertial

        def inl(q, v):
            """The inputs' velocity-product fields at (q, v) (sadacs.inertial), zero elsewhere."""
            if fb is None or not len(self.inl_rows):
                return 0.0
            w = np.zeros(self.n_in)
            inertial_inputs(self.packed, q, v, self.inl_rows, w, inl_c0)
            return w

        watch = self._monitor_plan()
        mom = self._momentum_plan()
        P_env = self._envelope_plan() if fb is not None else None
        env_acc = np.zeros(3)                 # [max body rate, max flexible gimbal rotation, int rate^2 dt]
        w1_min = float(fb.omega[0]) if fb is not None and fb.r else np.inf
        fast = self._kernel_plan(watch, mom, P_env) if loop == "compiled" else None

        def envelope():
            if P_env is None:
                return None
            return {"max_body_rate": float(env_acc[0]), "first_flexible_hz": w1_min / (2 * np.pi),
                    "rate_ratio": float(env_acc[0]) / w1_min if np.isfinite(w1_min) else 0.0,
                    "flex_rotation_rad": float(env_acc[1]),
                    "spin_phase_rad": float(env_acc[2]) / (2.0 * w1_min) if np.isfinite(w1_min) else 0.0}

        def failed(k_good, t, where, cause):
            # a run beyond the method's validity envelope when it failed says so: that is then the
            # likely cause (the spin-up beam past its first frequency diverges without stiffening)
            env = envelope()
            warn = self.envelope_warnings(env)
            if warn:
                cause = cause + ". Before this, the run had left the method's validity envelope: " + "; ".join(warn)
            counters = dict(self.counters)
            counters["envelope"] = env
            part = SimulationResult(times[:k_good + 1], list(self.columns), out[:k_good + 1].copy(),
                                    counters, list(updates), warn)
            return SimulationFailed(f"{sc.name}: the run stopped at t = {t:.6g} s ({where}): {cause}",
                                    float(t), where, cause, part)

        t_last = [0.0]                        # when the last merge was (the first: at the start)

        def mode_update(k, free_now, rates):
            """After step k: re-merge at the RB angles ``free_now`` moved ``update_ahead`` half
            intervals ahead along their ``rates`` (module docstring, item 4), carry the flexible
            state across."""
            nonlocal fb, eta, etad, eta_n, etad_n, merge_free, w1_min
            dev = np.abs(free_now - merge_free)
            t_now = float(times[k + 1])
            at = free_now
            w = float(np.abs(rates).max(initial=0.0))
            if self.update_ahead > 0 and w > 0 and np.isfinite(w):
                # the fastest axis moves `update_ahead` thresholds at today's rates, no further
                # than the last interval's duration takes it (a motion slowing down to a stop
                # is not extrapolated past where it stops by much)
                tau = min(thr / w, t_now - t_last[0])
                at = free_now + rates * (self.update_ahead * tau)
            t_last[0] = t_now
            angles = s.initial_angles().copy()
            for i, (hh, a) in enumerate(s.free_axes):
                angles[hh, a] = at[i]
            new = self.flexible_at(angles, keep=fb.r)
            self.counters["mode_updates"] += 1
            eta_new, etad_new, info = map_state(fb, new, s.comps, eta, etad, u_prev, carry=self.update_carry,
                                                      split=self.update_diagnostics, u_rate=u_rate)
            i_max = int(np.argmax(dev))
            hh, a = s.free_axes[i_max]
            info.update({"time": t_now, "hinge": s.hinges[hh].name, "axis": a + 1,
                         "angle_change_deg": float(np.degrees(dev[i_max])),
                         "model_change_deg": float(np.degrees(np.abs(at - merge_free).max())),
                         "free_angles": free_now.tolist(), "model_angles": np.asarray(at, float).tolist()})
            updates.append(info)
            fb = new
            if fb.r:
                w1_min = min(w1_min, float(fb.omega[0]))
            eta, etad = eta_new, etad_new
            eta_n, etad_n = np.zeros(fb.r), np.zeros(fb.r)
            merge_free = np.array(at, float)

        k = 0
        warned = [False]
        try:
            while True:
                if k < N and (U3 is None or k >= k0 + len(U3)):
                    k0 = k
                    U3, cmds = self.tabulate(k, min(N, k + self.CHUNK), times, nsub)
                    if fast is not None:
                        fast["gp_ang"], fast["gp_rate"] = self._command_tables(cmds, len(U3), fast["gp_index"])
                if fast is not None and (k == N or not seg_ends[k]):
                    nxt = next((kk for kk in split_steps if kk >= k), N)
                    k_stop = min(k0 + len(U3), nxt) if k < N else N + 1
                    if k_stop == N:
                        k_stop = N + 1
                    if not warned[0]:
                        if _loop_needs_compiling():
                            _log.info("compiling the sample loop (numba, once per installation: about a minute; "
                                      "kept in sadacs/__pycache__) ...")
                        warned[0] = True
                    code, kk, nsteps = self._run_kernel(fast, k, k_stop, N, times, q, v, U3, k0, fb, eta, etad,
                                                        u_prev, u_rate, passive, has_ctrl, merge_free, thr, env_acc,
                                                        out)
                    self.counters["steps"] += nsteps
                    self.counters["rhs_evals"] += 4 * nsub * nsteps
                    if bar is not None:
                        bar.update(nsteps)
                    if code == _loop.MONITOR or code == _loop.MOMENTUM:
                        if fb is not None:
                            y = fb.Cm @ eta + fb.D @ u_prev
                        bad = self._monitor(watch, q, y) if code == _loop.MONITOR else self._momentum_check(mom, q, v)
                        raise failed(kk, times[kk], *(bad or ("monitor", "a run-time bound was crossed at rounding level")))
                    if code == _loop.NONFINITE:
                        raise failed(kk, times[kk + 1], "state", "non-finite state (the run diverged). "
                                     + self._divergence_hint())
                    if code == _loop.UPDATE:
                        mode_update(kk, q[7:].copy(), v[6:].copy())
                        k = kk + 1
                        continue
                    if kk >= N:
                        break
                    k = kk
                    continue
                if fb is not None:
                    # eq 23 for displacements and rates: the residual of the input just before t_k
                    # (what the structure carries at t_k) and its slope (the FOH of the last step)
                    y = fb.Cm @ eta + fb.D @ u_prev
                    ydm = fb.Cm @ etad
                    yd = ydm + fb.D @ u_rate
                self._record(out[k], q, v, y, yd)
                bad = self._monitor(watch, q, y)
                if mom is not None:
                    # the kinetic energy's maximum (the momentum scale) is followed at every sample
                    em = rb.energy_momentum(self.packed, q, v)
                    mom["ke_max"] = max(mom["ke_max"], em[0])
                    if bad is None and (k % MOMENTUM_EVERY == 0 or k == N):
                        bad = self._momentum_check(mom, q, v, em)
                if bad is not None:
                    raise failed(k, times[k], *bad)
                if P_env is not None:
                    spd = float(np.sqrt(v[3] * v[3] + v[4] * v[4] + v[5] * v[5]))
                    if nf:
                        spd += float((P_env @ np.abs(v[6:])).max())
                        env_acc[1] = max(env_acc[1], float(np.abs(y[:nf]).max()))
                    env_acc[0] = max(env_acc[0], spd)
                    if k < N:
                        # (P_env: an FB is there)
                        env_acc[2] += spd * spd * h * _loop._vibration_share(True, fb.Bm, u_prev, eta, etad, fb.omega2)
                if k == N:
                    break
                u_ctrl = self.control_from_state(k - k0, cmds, q, v, y, yd) if has_ctrl else u_hold
                w_a = inl(q, v)                  # the velocity-product fields at t_k (FB inputs, or 0)
                u_rb = u_ctrl
                if passive:
                    # flexible part of the spring/damper torques to the RB, at the RK stage times: the
                    # flexible angle extrapolated linearly from t_k (y + tau y_dot), so that the torque
                    # and the energy exchanged with the FB are second order in the step (a held
                    # -k y(t_k) lags by h/2: measured 2.1 % energy loss in 1000 s at h = 10 ms, first
                    # order); the damper part is held
                    y_f, yd_f = y[:nf].copy(), ydm[:nf].copy()
                    # (its residual part D u_prev is held, without its rate D u_rate: extrapolating it
                    # with u_dot = -k theta_dot would close the loop -k D explicitly, unstable where
                    # k D ~ 1, e.g. spin-up-beam's 1e6 N m/rad servo on 1e-6 rad/(N m) of residual
                    # flexibility)
                    sp_a = self._spring_rigid(q, v)

                    def u_stage(t0):
                        """(3, n_in): u_ctrl plus the flexible spring/damper torques at t_k + t0 + (0, hs/2, hs)."""
                        tau = t0 + np.array([0.0, 0.5 * hs, hs])[:, None]
                        U = np.broadcast_to(u_ctrl, (3, len(u_ctrl))).copy()
                        U[:, :nf] += -self.k_axis * (y_f + tau * yd_f) - self.c_axis * yd_f
                        return U
                if not seg_ends[k]:
                    Uk = U3[k - k0]
                    hs = h / nsub
                    for j in range(nsub):
                        q, v = rb_step(q, v, Uk[j] + (u_stage(j * hs) if passive else u_rb), hs)
                    self.counters["rhs_evals"] += 4 * nsub
                    if fb is not None:
                        w_b = inl(q, v)
                        u_a = Uk[0, 0] + u_ctrl + w_a
                        u_b = Uk[-1, 2] + u_ctrl + w_b
                        if passive:
                            # rigid part of the spring/damper torques, first-order hold, to the FB
                            sp_b = self._spring_rigid(q, v)
                            u_a = u_a + sp_a
                            u_b = u_b + sp_b
                            sp_a = sp_b
                        step_modal(fb.discretized(h), eta, etad, fb.Bm @ u_a, fb.Bm @ u_b, eta_n, etad_n)
                        eta, eta_n, etad, etad_n = eta_n, eta, etad_n, etad
                        u_prev = u_b
                        u_rate = (u_b - u_a) / h
                else:
                    edges = [times[k]] + seg_ends[k] + [times[k + 1]]
                    for a, b in zip(edges[:-1], edges[1:]):
                        hs = (b - a) / nsub
                        for j in range(nsub):
                            a_j = a + j * hs
                            T = stage_times(a_j, hs, h)
                            q, v = rb_step(q, v, self.u_open(T) + (u_stage(a_j - times[k]) if passive else u_rb), hs)
                        self.counters["rhs_evals"] += 4 * nsub
                        if fb is not None:
                            w_b = inl(q, v)
                            Tab = stage_times(a, b - a, h)          # (the interval's ends, read inside it)
                            u_a = self.u_open(Tab[:1])[0] + u_ctrl + w_a
                            u_b = self.u_open(Tab[2:])[0] + u_ctrl + w_b
                            w_a = w_b
                            if passive:
                                sp_b = self._spring_rigid(q, v)
                                u_a = u_a + sp_a
                                u_b = u_b + sp_b
                                sp_a = sp_b
                            step_modal(fb.discretized(b - a), eta, etad, fb.Bm @ u_a, fb.Bm @ u_b, eta_n, etad_n)
                            eta, eta_n, etad, etad_n = eta_n, eta, etad_n, etad
                            u_prev = u_b
                            u_rate = (u_b - u_a) / (b - a)
                u_prev, u_rate = np.array(u_prev), np.array(u_rate)     # (the compiled loop writes them in place)
                self.counters["steps"] += 1
                if not np.isfinite(q[7:].sum() + q[3] + v.sum()) or (fb is not None and not np.isfinite(eta.sum())):
                    raise failed(k, times[k + 1], "state", "non-finite state (the run diverged). " + self._divergence_hint())
                if bar is not None:
                    bar.update(1)
                if fb is not None and self.updates_enabled and np.abs(q[7:] - merge_free).max(initial=0.0) > thr:
                    mode_update(k, q[7:].copy(), v[6:].copy())
                k += 1
        except (KeyboardInterrupt, SystemError) as e:
            # Ctrl-C: the samples recorded so far are the run's partial table (rows before k)
            if not by_interrupt(e):
                raise
            if bar is not None:
                bar.close()
            part = SimulationResult(times[:k], list(self.columns), out[:k].copy(), dict(self.counters),
                                    list(updates))
            raise SimulationInterrupted(float(times[max(k - 1, 0)]), part) from None
        if bar is not None:
            bar.close()
        self.counters["loop_s"] = time.perf_counter() - t_start
        self.final_state = {"q": q, "v": v, "eta": eta, "etad": etad, "fb": fb}
        env = envelope()
        counters = dict(self.counters)
        counters["envelope"] = env
        # the modes the run integrated from its start (a mode update may keep more, never fewer)
        counters["retained_modes"] = int(self.fb.r) if self.fb is not None else 0
        return SimulationResult(times, list(self.columns), out, counters, updates,
                                self.envelope_warnings(env) + list(self.setup_warnings))

    # -- the compiled loop's static arguments --------------------------------------------------------
    def _kernel_plan(self, watch, mom, P_env) -> dict:
        """Everything :func:`sadacs.loop.run_samples` needs that a run does not change, as arrays."""
        s, sc = self.system, self.sc
        if getattr(self, "_plan", None) is None:
            self._record_plan()
        codes = {"hangle": 0, "hrigid": 1, "hrate": 2, "attitude": 3, "rate": 4, "disp": 5, "pos": 6, "rot": 7}
        n = len(self._plan)
        kind, col, idx, r0 = (np.zeros(n, np.int64) for _ in range(4))
        pt, extra = np.zeros((n, 3)), np.zeros(n)
        for c, (kd, cl, ix, ex) in enumerate(self._plan):
            kind[c], col[c] = codes[kd], cl
            if kd in ("hangle", "hrigid", "hrate"):
                idx[c], extra[c] = ix, ex
            elif kd in ("attitude", "rate"):
                idx[c] = ix
            elif kd == "disp":
                r0[c] = -1 if ix is None else ix
            else:
                idx[c], r0[c], pt[c] = ix, ex[0], ex[1]
        gp_index = [i for i, c in enumerate(sc.controllers) if c.kind == "gimbal_pd" and c.sampled]
        gp = [sc.controllers[i] for i in gp_index]
        gp_i = np.array([s.hinges[s.hinge_index(c.hinge)].free_index[c.axis - 1] for c in gp], np.int64)
        gp_ref0 = np.array([s.hinges[s.hinge_index(c.hinge)].angles[c.axis - 1] for c in gp], float)
        at = self.attitude_ctrl
        locks, disp = watch
        mom_ref = np.full(9, np.nan)
        if mom is not None:
            mom_ref[0] = np.nan if mom["E0"] is None else mom["E0"]
            mom_ref[1:4], mom_ref[4:7] = mom["p0"], mom["H0"]
            mom_ref[7], mom_ref[8] = mom["mass"], mom["inertia"]
        f64 = lambda x, *shape: np.ascontiguousarray(np.asarray(x, float).reshape(shape))  # noqa: E731
        return {
            "wr_kb": np.array([kb for kb, _ in self.wrench_targets], np.int64),
            "wr_p": f64([p for _, p in self.wrench_targets], -1, 3),
            "wr_c0": np.array([self.i_root + 6 + 6 * j for j in range(len(self.wrench_targets))], np.int64),
            "gp_i": gp_i, "gp_kp": f64([c.kp for c in gp], -1), "gp_kd": f64([c.kd for c in gp], -1),
            "gp_ref0": gp_ref0, "gp_index": gp_index,
            "at_kp": f64([c.kp for c in at], -1), "at_kd": f64([c.kd for c in at], -1),
            "at_RcT": f64([quat_to_matrix(c.attitude).T for c in at], -1, 3, 3),
            "root_rows": -1 if self.root_rows is None else int(self.root_rows),
            "needs_kin": bool(self._needs_kin), "rec_kind": kind, "rec_col": col, "rec_idx": idx,
            "rec_r0": r0, "rec_pt": pt, "rec_extra": extra,
            "lock_mid": np.array([-1 if m is None else m for _, _, _, m, _ in locks], np.int64),
            "lock_fixed": f64([f for *_, f in locks], -1),
            "lock_proper": np.array([p for _, _, p, _, _ in locks], np.bool_),
            "disp_r0": np.array([d[1] for d in disp], np.int64), "disp_lim": f64([d[2] for d in disp], -1),
            "has_mom": mom is not None, "mom_ref": mom_ref, "mom": mom,
            "env_on": P_env is not None,
            "P_env": np.ascontiguousarray(P_env if P_env is not None else np.zeros((0, self.n_free)), dtype=float),
            "k_axis": f64(self.k_axis, -1), "c_axis": f64(self.c_axis, -1),
            "no_fb": (np.zeros(0), np.zeros((0, self.n_in)), np.zeros((self.n_out, 0)),
                      np.zeros((self.n_out, self.n_in))),
        }

    @staticmethod
    def _command_tables(cmds, n, idx) -> tuple[np.ndarray, np.ndarray]:
        """(angle, rate) commands of the sampled gimbal controllers ``idx`` (their positions in
        ``scenario.controllers``) over a table, (len(idx), n)."""
        ang = np.zeros((len(idx), n))
        rate = np.zeros((len(idx), n))
        for j, i in enumerate(idx):
            ang[j], rate[j] = cmds[i][0], cmds[i][1]
        return ang, rate

    def _run_kernel(self, fp, k, k_stop, N, times, q, v, U3, k0, fb, eta, etad, u_prev, u_rate, passive,
                    has_ctrl, merge_free, thr, env_acc, out):
        pk = self.packed
        if fb is not None:
            d = fb.discretized(self.opts.step)
            fbargs = (True, d.a11, d.a12, d.a21, d.a22, d.g0x, d.g1x, d.g0v, d.g1v,
                      np.ascontiguousarray(fb.Bm), np.ascontiguousarray(fb.Cm), np.ascontiguousarray(fb.D))
        else:
            e, Bm, Cm, D = fp["no_fb"]
            fbargs = (False, e, e, e, e, e, e, e, e, Bm, Cm, D)
        mom_state = np.array([fp["mom"]["ke_max"], fp["mom"]["impulse"]] if fp["mom"] is not None else [0.0, 0.0])
        args = (
            k, k_stop, N, float(self.opts.step), int(self.opts.rigid_substeps), times,
            pk.I, pk.F, pk.work, pk.scratch, q, v,
            U3, k0, self.n_free, self.i_root, fp["wr_kb"], fp["wr_p"], fp["wr_c0"],
            *fbargs, eta, etad, u_prev, u_rate,
            bool(passive), fp["k_axis"], fp["c_axis"],
            fp["gp_i"], fp["gp_kp"], fp["gp_kd"], fp["gp_ref0"], fp["gp_ang"], fp["gp_rate"],
            fp["at_kp"], fp["at_kd"], fp["at_RcT"], fp["root_rows"], bool(has_ctrl),
            fp["needs_kin"], fp["rec_kind"], fp["rec_col"], fp["rec_idx"], fp["rec_r0"], fp["rec_pt"],
            fp["rec_extra"], out,
            fp["lock_mid"], fp["lock_fixed"], fp["lock_proper"], LOCK_MEASURE, fp["disp_r0"], fp["disp_lim"],
            fp["has_mom"], MOMENTUM_EVERY, fp["mom_ref"], mom_state, MOMENTUM_TOL, ENERGY_GROWTH,
            bool(self.updates_enabled), np.ascontiguousarray(merge_free, dtype=float), float(thr),
            fp["env_on"], fp["P_env"], env_acc, self.inl_rows, self.plant.inputs.i_inertial,
            fb.omega2 if fb is not None else fp["no_fb"][0])
        if not _loop.run_samples.overloads:        # (a dict: `.signatures` builds a list, 30 us)
            self._load_loop(args)
        res = _loop.run_samples(*args)
        if fp["mom"] is not None:
            fp["mom"]["ke_max"], fp["mom"]["impulse"] = float(mom_state[0]), float(mom_state[1])
        return res

    # -- validity envelope: where the method's approximations hold ----------------------------------
    def _envelope_plan(self) -> np.ndarray:
        """(n_flexible_bodies, n_free) 0/1: the free axes between the root and each flexible body,
        so that |w_root| + P |theta_dot| bounds each flexible body's angular speed."""
        s = self.system
        rows = []
        for b, c in enumerate(s.comps):
            if c.rigid:
                continue
            row = np.zeros(s.n_free)
            cur = b
            while s.hinge_of[cur] >= 0:
                hd = s.hinges[s.hinge_of[cur]]
                row[hd.free_index[hd.free]] = 1.0
                cur = hd.p_body
            rows.append(row)
        return np.array(rows, dtype=float).reshape(len(rows), s.n_free)

    def _start_numba(self) -> float:
        """numba's start-up in this process (its typing and target registries, 0.25 s here, paid
        at the first compiled call of any kernel): done before the run and timed in
        ``counters["load_s"]`` when the run would pay it (a single-body scene's setup calls no
        kernel, and its first run's 50 steps read 'loop 0.29 s')."""
        global _NUMBA_STARTED
        if _NUMBA_STARTED:
            return 0.0
        from numba.core.registry import cpu_target
        t0 = time.perf_counter()
        cpu_target.typing_context.refresh()
        cpu_target.target_context.refresh()
        _NUMBA_STARTED = True
        return time.perf_counter() - t0

    def _load_loop(self, args) -> None:
        """The compiled loop's first use in this process: its machine code loaded from numba's
        disk cache (or compiled, in a fresh installation) before the call, timed apart in
        ``counters["load_s"]`` (a compilation is ``compile_s``'s): the load is 0.25-0.5 s, and
        a 50-step run's first call had read 'loop 0.29 s' in the command line."""
        import numba
        from numba.core import event
        timer = event.TimingListener()
        t0 = time.perf_counter()
        with event.install_listener("numba:compile", timer):
            _loop.run_samples.compile(tuple(numba.typeof(a) for a in args))
        dt = time.perf_counter() - t0
        self.counters["load_s"] = self.counters.get("load_s", 0.0) + max(dt - (timer.duration if timer.done else 0.0), 0.0)

    @staticmethod
    def envelope_warnings(env: dict | None) -> list[str]:
        """The run's validity warnings, with the numbers: a flexible body turning at a rate
        comparable to its first flexible frequency (the method has no geometric stiffening: its
        error grows as the square of the ratio, passing 5 % near :data:`ENVELOPE_RATE_RATIO` on
        the spin-up beam), the phase a free vibration can lose to the missing centrifugal softening
        over the run (:data:`ENVELOPE_SPIN_PHASE`), and flexible gimbal rotations beyond the
        small-rotation model (:data:`ENVELOPE_FLEX_ROTATION`)."""
        if not env:
            return []
        out = []
        if env["rate_ratio"] > ENVELOPE_RATE_RATIO:
            out.append(f"a flexible body turned at up to {env['max_body_rate']:.4g} rad/s, "
                       f"{env['rate_ratio']:.3g} x its first flexible frequency "
                       f"({2 * np.pi * env['first_flexible_hz']:.4g} rad/s): beyond the method's envelope "
                       f"(ratio {ENVELOPE_RATE_RATIO:g}), where the missing geometric stiffening and "
                       f"centrifugal softening make its flexible-part error pass ~5 % (spin-up beam); expect "
                       f"errors growing as the ratio squared")
        if env.get("spin_phase_rad", 0.0) > ENVELOPE_SPIN_PHASE:
            out.append(f"the flexible bodies turned enough that the centrifugal softening the method leaves "
                       f"out can shift the phase of their vibration by up to {env['spin_phase_rad']:.3g} rad over "
                       f"the run (the integral of the rate squared over twice the first flexible frequency, "
                       f"{2 * np.pi * env['first_flexible_hz']:.4g} rad/s; warned from {ENVELOPE_SPIN_PHASE:g}): "
                       f"a free vibration perpendicular to the rotation axis then differs from the floating-frame "
                       f"reference's by up to about that phase / sqrt(3) in rms (none along the axis; quasi-static "
                       f"deformation under the spin does not drift)")
        if env["flex_rotation_rad"] > ENVELOPE_FLEX_ROTATION:
            out.append(f"flexible gimbal rotations reached {env['flex_rotation_rad']:.3g} rad, beyond the "
                       f"small-rotation flexible model's {ENVELOPE_FLEX_ROTATION:g} rad")
        return out

    # -- momentum: conserved when no external load acts -----------------------------------------------
    def _momentum_plan(self):
        """None unless the scene conserves the rigid tree's momentum (only gimbal torques, springs,
        dampers and gimbal controllers: internal); else the initial momentum and the scales."""
        sc = self.sc
        if any(ld.kind != "gimbal_torque" for ld in sc.loads) or \
                any(c.kind not in ("gimbal_pd",) for c in sc.controllers):
            return None
        passive = not sc.loads and not sc.controllers
        ke, pe, p, L = rb.energy_momentum(self.packed, self.q0, self.v0)
        M = rb.mass_matrix(self.packed, self.q0)
        return {"H0": L, "p0": p, "mass": float(M[0, 0]),
                "inertia": float(np.linalg.eigvalsh(M[3:6, 3:6])[-1]), "ke_max": ke, "impulse": 0.0,
                "E0": ke + pe if passive else None}

    def total_energy(self, q, v, eta, etad, fb) -> float:
        """Energy of the split state (J): the rigid tree's (kinetic, and the springs on the rigid
        angles), the retained modes' (with the springs on the flexible angles inside them), and
        the springs' cross term ``k theta_rigid y`` (y: the flexible angles, the first output rows).
        Conserved by a passive scene; the residual's quasi-static energy is not included."""
        ke, pe, _, _ = rb.energy_momentum(self.packed, q, v)
        y = (fb.Cm @ eta)[:self.n_free]
        return ke + pe + fb.energy(eta, etad) + float(self.k_axis @ (q[7:] * y))

    def _momentum_check(self, mom, q, v, em=None):
        """(where, cause) if the momentum or the passive energy left its bound at (q, v), else
        None; ``em``: ``rigid.energy_momentum`` at (q, v) if the caller has it."""
        ke, pe, p, L = rb.energy_momentum(self.packed, q, v) if em is None else em
        mom["ke_max"] = max(mom["ke_max"], ke)
        if mom["E0"] is not None:
            # a passive scene (no load, no controller) cannot gain energy: springs keep it, dampers
            # and the exchange with the flexible modes (at most their own energy) lower it
            E = ke + pe
            if E > mom["E0"] * (1.0 + ENERGY_GROWTH) + 1e-300:
                return ("rigid tree", f"the rigid energy grew to {E / mom['E0']:.4g} x its initial value in a "
                        f"passive scene (no loads, no controllers; tolerance {ENERGY_GROWTH:g}): the integration "
                        f"is unstable. " + self._divergence_hint())
        # floors: the gimbal torques' impulse, and for the linear momentum that impulse over the radius
        # of gyration sqrt(I / m) (the linear momentum an angular one of that size carries)
        lin_floor = mom["impulse"] * np.sqrt(mom["mass"] / max(mom["inertia"], 1e-300))
        for label, now, ref, m, floor in (("angular", L, mom["H0"], mom["inertia"], mom["impulse"]),
                                          ("linear", p, mom["p0"], mom["mass"], lin_floor)):
            scale = max(float(np.linalg.norm(ref)), float(np.sqrt(2.0 * mom["ke_max"] * m)), floor, 1e-300)
            drift = float(np.linalg.norm(now - ref)) / scale
            if drift > MOMENTUM_TOL:
                return ("rigid tree", f"{label} momentum drifted by {drift:.3g} of its scale in a scene "
                        f"without external loads, which conserves it (tolerance {MOMENTUM_TOL:g}): the rigid "
                        f"integration failed. " + self._divergence_hint())
        return None

    # -- run-time monitor: stop where the physics is left -------------------------------------------
    def _monitor_plan(self):
        """What the per-sample monitor watches: (a) hinges whose first and third Euler axes are
        both free (only they can lock: the free columns of Pi become parallel when the middle
        angle reaches 0/180 deg for proper Euler sequences, +-90 deg for Tait-Bryan ones), with
        the index of the middle angle in q[7:] (or its locked value); (b) requested elastic
        displacement rows with their component's size."""
        s = self.system
        locks = []
        for hd in s.hinges:
            if hd.free[0] and hd.free[2]:
                axes = hd.sequence
                proper = axes[0] == axes[2]
                mid = int(hd.free_index[1]) if hd.free[1] else None
                locks.append((hd.name, hd.sequence, proper, mid, float(hd.angles[1])))
        disp = []
        for (bname, sname), r0 in self.disp_rows.items():
            c = s.comps[s.body_index(bname)]
            if not c.rigid:
                disp.append((f"sensor.{bname}.{sname}.disp", r0, DEFLECTION_LIMIT * c.size, c.name, c.size))
        return locks, disp

    def _monitor(self, watch, q, y):
        """(where, cause) if the state at this sample left the physics, else None."""
        locks, disp = watch
        for name, seq, proper, mid, fixed in locks:
            th2 = q[7 + mid] if mid is not None else fixed
            m = abs(np.sin(th2)) if proper else abs(np.cos(th2))
            if m < LOCK_MEASURE:
                bad = "0 or 180 deg" if proper else "+-90 deg"
                return (f"hinge {name!r}", f"gimbal lock approached: middle angle {np.degrees(th2):.2f} deg of "
                        f"sequence {seq} ({bad} is singular; measure {m:.3g} < {LOCK_MEASURE:g}), where the Euler "
                        f"rates of the free first and third axes grow without bound. Rotate the hinge's "
                        f"p_triad/q_triad so the motion stays away from the singular middle angle, choose "
                        f"another sequence, or lock an axis")
        for ch, r0, lim, cname, size in disp:
            d = float(np.sqrt(y[r0] ** 2 + y[r0 + 1] ** 2 + y[r0 + 2] ** 2))
            if not d <= lim:
                return (ch, f"elastic deflection {d:.3g} m, above {DEFLECTION_LIMIT:g} x the {size:.3g} m size of "
                        f"component {cname!r}: beyond what the linear flexible model can mean. "
                        + self._divergence_hint())
        return None

    def _divergence_hint(self) -> str:
        """The most likely cause of a divergence in this scene, with the setting that addresses it."""
        h, nsub = self.opts.step, self.opts.rigid_substeps
        hints = []
        if np.any(self.k_axis > 0):
            M = rb.mass_matrix(self.packed, self.q0)
            for i, (hh, a) in enumerate(self.system.free_axes):
                if self.k_axis[i] > 0:
                    w = float(np.sqrt(self.k_axis[i] / max(M[6 + i, 6 + i], 1e-300)))
                    if w * h / nsub > 0.5 * RK4_LIMIT:
                        need = int(np.ceil(w * h / (0.5 * RK4_LIMIT)))
                        hints.append(f"hinge {self.system.hinges[hh].name!r} axis {a + 1}: its spring "
                                     f"({self.k_axis[i]:.3g} N m/rad, about {w:.3g} rad/s on the rigid tree) is "
                                     f"beyond the rigid step's stability (omega h = {w * h / nsub:.3g}, RK4 "
                                     f"limit {RK4_LIMIT}): set solver.rigid_substeps >= {need} or lower solver.step")
        if self.has_sampled_control:
            hints.append(f"with feedback control, retained modes near or above the control Nyquist frequency "
                         f"({0.5 / h:.4g} Hz at solver.step = {h}) can destabilise the sampled loop: lower "
                         f"solver.cutoff_hz or solver.step")
        if not hints:
            hints.append("check the loads (units, peaks) and very light or very stiff components; a smaller "
                         "solver.step or more solver.rigid_substeps shows whether it is numerical")
        return "; ".join(hints)

    def _spring_rigid(self, q, v) -> np.ndarray:
        """Spring/damper torques of the rigid angles as an input vector (for the FB)."""
        u = np.zeros(self.n_in)
        u[:self.n_free] = -self.k_axis * q[7:] - self.c_axis * v[6:]
        return u

    # -- channel recovery --------------------------------------------------------------------------
    def _record_plan(self):
        """Per channel: (kind, first column, indices) resolved once, so the per-sample recovery
        does no name lookups."""
        s = self.system
        plan, col = [], 0
        for ch in self.plant.outputs.channels:
            if ch.kind == "hinge":
                hd = s.hinges[s.hinge_index(ch.owner)]
                a = ch.axis - 1
                plan.append(("h" + ch.quantity, col, int(hd.free_index[a]), float(hd.angles[a])))
                col += 1
                continue
            b = s.body_index(ch.owner)
            kb = self.pos[b]
            if ch.kind == "body":
                plan.append((ch.quantity, col, kb, None))
                col += 4 if ch.quantity == "attitude" else 3
                continue
            c = s.comps[b]
            key = (ch.owner, ch.sensor)
            if ch.quantity == "disp":
                plan.append(("disp", col, None if c.rigid else self.disp_rows[key], None))
            else:
                plan.append((ch.quantity, col, kb, (self.sensor_rows[key], c.sensor_points[c.sensor_index(ch.sensor)])))
            col += 3
        self._plan = plan
        self._needs_kin = any(k[0] in ("attitude", "rate", "pos", "rot") for k in plan)

    def _record(self, row, q, v, y, yd) -> None:
        if getattr(self, "_plan", None) is None:
            self._record_plan()
        kin = rb.forward_kinematics(self.packed, q, v) if self._needs_kin else None
        for kind, col, idx, extra in self._plan:
            if kind == "hangle":
                row[col] = q[7 + idx] + y[idx] if idx >= 0 else extra
            elif kind == "hrigid":
                row[col] = q[7 + idx] if idx >= 0 else extra
            elif kind == "hrate":
                row[col] = v[6 + idx] + yd[idx] if idx >= 0 else 0.0
            elif kind == "attitude":
                quat_of(kin.R[idx], row[col:col + 4])
            elif kind == "rate":
                row[col:col + 3] = kin.twist[idx, 3:]
            elif kind == "disp":
                row[col:col + 3] = 0.0 if idx is None else y[idx:idx + 3]
            elif kind == "pos":
                r0, pt = extra
                row[col:col + 3] = kin.r[idx] + kin.R[idx] @ (pt + y[r0:r0 + 3])
            else:   # rot: log(R exp(phi))
                r0 = extra[0]
                rotvec_of_composition(kin.R[idx], y[r0 + 3:r0 + 6], row[col:col + 3])


_BLAS = None
_NUMBA_STARTED = False        # numba's registries loaded in this process (Simulator._start_numba)


def by_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` is a Ctrl-C: a KeyboardInterrupt, or an error with one among its causes.
    The signal handler's KeyboardInterrupt, raised while numba's dispatcher is in C (choosing or
    loading a compiled function), comes out of the call as a SystemError caused by it."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def _loop_needs_compiling() -> bool:
    """Whether the compiled loop's first call will compile it: no signature in this process and
    no entry for the current sources in numba's disk cache (numba's private cache API; False
    when it cannot tell)."""
    d = _loop.run_samples
    if d.overloads:
        return False
    try:
        return not d._cache._cache_file._load_index()
    except Exception:           # noqa: BLE001 - a numba without this API: say nothing
        return False


def _blas_controller():
    """One threadpoolctl controller per process (creating one scans the loaded libraries)."""
    global _BLAS
    if _BLAS is None:
        from threadpoolctl import ThreadpoolController
        _BLAS = ThreadpoolController()
    return _BLAS


_ONE_BLAS_DEPTH = 0


def no_outputs(sc) -> list[str]:
    """A warning for a scenario without output channels (``[outputs]`` missing or empty): its
    table holds the time only (it was written so silently)."""
    if sc.outputs.channels:
        return []
    return ["the scenario names no output channels ([outputs] channels): the table holds the time only"]


def null_loads(sc) -> list[str]:
    """Warnings for loads that apply nothing: a zero vector, or a profile that is zero at every
    time (``peak`` 0, its default, or a table of zeros). A step torque written without ``peak``
    moved nothing, silently: the run was one of a body at rest."""
    out = []
    for i, ld in enumerate(sc.loads):
        p = ld.profile
        zero_profile = (all(float(v) == 0.0 for v in p.values) if p.kind == "table" else float(p.peak) == 0.0)
        zero_vector = ld.vector is not None and all(float(v) == 0.0 for v in ld.vector)
        if zero_profile or zero_vector:
            why = (f"its {p.kind} profile is zero at every time" + (" (peak 0, the default)" if p.kind != "table" else "")
                   if zero_profile else "its vector is zero")
            out.append(f"load {ld.name if ld.name is not None else i!r} applies nothing: {why}")
    return out


def undeformable_bodies(system) -> list[str]:
    """Warnings for flexible bodies that cannot deform: no fixed-interface modes and a single
    interface, so the Craig-Bampton model is the one constraint-mode block of that interface, a
    rigid body (a cantilever with ``fixed_interface_modes = 0`` read exactly zero deflection,
    without a word)."""
    out = []
    for b, c in enumerate(system.comps):
        if c.rigid or c.n_fixed > 0 or len(c.interface_points) > 1:
            continue
        body = system.scenario.bodies[b]
        out.append(f"body {body.name!r} (component {body.component!r}) cannot deform: it has no "
                   f"fixed-interface modes and one interface, so its Craig-Bampton model is that "
                   f"interface's rigid motion only (set components.{body.component}.fixed_interface_modes)")
    return out


@contextlib.contextmanager
def one_blas_thread():
    """BLAS on one thread inside (re-entrant: an inner use costs nothing). The merged models are
    small dense problems, for which one thread is faster than several (a 54-dimensional eigh:
    0.7 ms on one thread, 1.3-2.3 ms on two here), and a sweep's worker processes would
    otherwise oversubscribe the cores with BLAS threads (2 workers were no faster than 1)."""
    global _ONE_BLAS_DEPTH
    if _ONE_BLAS_DEPTH:
        yield
        return
    with _blas_controller().limit(limits=1, user_api="blas"):
        _ONE_BLAS_DEPTH += 1
        try:
            yield
        finally:
            _ONE_BLAS_DEPTH -= 1


def _progress(n, progress):
    if progress is False or (progress is None and n < 20000):
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        return None
    return tqdm(total=n, unit="step", mininterval=0.5, leave=False)


def plant_key(sc: Scenario) -> str:
    """A digest of everything the flexible plant of a scenario depends on (its system, its FB at
    every configuration, the input and output layouts): the scenario less what only the open
    loop and the sampled controllers use (load profiles and vectors, sampled gains and commands,
    the attitude set point, the duration, the reference's settings), plus the content of the
    files it reads. Two scenarios with one key can share a system and a mode cache."""
    import hashlib
    import json
    from .scenario import file_digests
    d = sc.model_dump(mode="json")
    d["solver"].pop("duration", None)
    for k in ("reference", "variants", "name", "description"):
        d.pop(k, None)
    for ld in d.get("loads") or []:
        for k in ("profile", "vector", "name"):
            ld.pop(k, None)
    for c in d.get("controllers") or []:
        if c.get("kind") in ("attitude_pd", "inverse_inertia") or (c.get("kind") == "gimbal_pd" and c.get("sampled", True)):
            for k in ("kp", "kd", "command", "attitude", "name"):
                c.pop(k, None)
    d["files"] = file_digests(sc)
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()


def simulate(scenario: Scenario, cache_dir=None, progress=None, **kw) -> SimulationResult:
    """Set up and run the fast solver on a scenario."""
    sim = Simulator(scenario, cache_dir, **kw)
    return sim.run(progress)
