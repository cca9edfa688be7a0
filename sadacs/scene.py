"""The scene of a scenario: what the fast solver and both references share, built once.

A :class:`Scene` holds the built system, the rigid tree (packed for the compiled kernels) with
its initial state, the plant (:mod:`sadacs.plant`: the input and output layouts, the open-loop
terms), and the sampled-data schedule every code follows: the open-loop inputs tabulated at the
RK stage times of each sample interval, the steps split at the load profiles' breakpoints, the
body wrenches of an input vector, and the controller laws as functions of the total motion they
sense. The fast solver (:class:`sadacs.simulate.Simulator`) is a scene with a flexible model and
a time loop; the Exudyn and Pinocchio references build a scene and nothing of the fast loop, so
an edit of the loop, the modes or the mode updates leaves their cached results valid.
"""
from __future__ import annotations

import numpy as np

from . import rigid as rb
from .loads import command_value
from .memo import by_identity
from .plant import build_plant
from .rotations import exp_so3, log_so3, quat_to_matrix
from .scenario import Scenario
from .system import System, build_system

_TREES: dict = {}


def rigid_tree(system: System) -> rb.RigidTree:
    """The RB model: bodies in tree order (root first), one gimbal joint per non-root body.
    Body k of the tree is scenario body ``system.order[k]``; free axes in the global order of
    ``system.free_axes``."""
    pos = {b: k for k, b in enumerate(system.order)}
    bodies = []
    for b in system.order:
        c = system.comps[b]
        bodies.append(rb.RigidBody(system.scenario.bodies[b].name, float(c.mass), c.com.copy(), c.inertia.copy()))
    joints = []
    for b in system.order[1:]:
        hd = system.hinges[system.hinge_of[b]]
        joints.append(rb.GimbalJoint(
            hd.name, pos[hd.p_body], pos[b], system.comps[hd.p_body].interface_points[hd.port].copy(),
            hd.p_triad.copy(), system.comps[b].interface_points[hd.inboard].copy(), hd.q_triad.copy(),
            hd.sequence, hd.free.copy(), hd.angles.copy(), hd.stiffness.copy(), hd.damping.copy()))
    return rb.RigidTree(tuple(bodies), tuple(joints))


def initial_state(system: System) -> tuple[np.ndarray, np.ndarray]:
    """(q0, v0) of the RB from the scenario (root pose and rates, hinge angles and rates)."""
    root = system.scenario.bodies[system.order[0]]
    quat = np.array(root.orientation if root.orientation is not None else [1.0, 0, 0, 0])
    R = quat_to_matrix(quat)
    r = np.array(root.position if root.position is not None else [0.0, 0, 0])
    vN = np.array(root.velocity if root.velocity is not None else [0.0, 0, 0])
    w = np.array(root.angular_velocity if root.angular_velocity is not None else [0.0, 0, 0])
    th = np.array([system.hinges[h].angles[a] for h, a in system.free_axes])
    thd = np.array([system.hinges[h].rates[a] for h, a in system.free_axes])
    return np.concatenate([r, quat / np.linalg.norm(quat), th]), np.concatenate([R.T @ vN, w, thd])


def scene_spin(sc) -> float:
    """The largest spin rate (rad/s) a scenario starts with or is driven to: a body's initial
    angular velocity, a hinge's initial rates, a ``spin_up`` command's rate (of any controller);
    0 for a scene at rest. ``modes`` and ``linearize`` say their frequencies are at rest when it
    is not 0, and a run's physics check names the spin among the causes of a divergence (an
    appendage spun by its hinge's rates, or by an inverse-inertia spin-up, got neither)."""
    w = [float(np.linalg.norm(b.angular_velocity)) for b in getattr(sc, "bodies", ())
         if getattr(b, "angular_velocity", None) is not None]
    w += [float(np.abs(h.rates).max(initial=0.0)) for h in getattr(sc, "hinges", ())]
    w += [abs(float(c.command.rate)) for c in getattr(sc, "controllers", ()) if c.command.kind == "spin_up"]
    return max(w, default=0.0)


def sampled_loops(sc) -> bool:
    """Whether a scenario closes a sampled loop: a sampled ``gimbal_pd``, or an ``attitude_pd``
    (always sampled). :attr:`Scene.has_sampled_control` of a built scene; the physics check
    names it among a divergence's causes."""
    return any((c.kind == "gimbal_pd" and c.sampled) or c.kind == "attitude_pd"
               for c in getattr(sc, "controllers", ()))


def spin_up_reached(sc):
    """(the ``spin_up`` command, the rate its root reaches by the end of the run) of a scenario,
    or (None, 0.0): a run shorter than the spin-up (the spin-up beam's ci variant, 8 s of 15)
    never spins at the command's rate, and its rows and reports say so."""
    cmd = next((c.command for c in getattr(sc, "controllers", ()) if c.command.kind == "spin_up"), None)
    if cmd is None:
        return None, 0.0
    return cmd, float(command_value(cmd, np.array([sc.solver.duration]))[1][0])


#: the loads of an interval's first and last RK stages are read this far (x the sample period)
#: inside it, so that a profile's value at a breakpoint that ends the interval is the one from the
#: interval's side: more than the 1e-9 within which a breakpoint counts as on a sample time
#: (:meth:`Scene.segment_ends`). ``nextafter`` of the end was not enough: ``t_k + j hs + hs`` rounds
#: to either side of a sample time, and a bang-bang's switch at one was read from its far side by
#: whichever substep count rounded past it (a rate error of 3e-5-1e-4 rad/s after the switch,
#: erratic in the substeps; first order in them for a switch inside a sample, split there)
STAGE_EDGE = 4e-9


def stage_times(a, hs, h):
    """The RK stage times of the (sub)step [a, a + hs] of a sample period h at which the loads are
    read: its start and end moved :data:`STAGE_EDGE` h inside (at most a tenth of hs), and its
    middle. ``a`` may be an array (the stages on a new last axis)."""
    d = min(STAGE_EDGE * h, 0.1 * hs)
    a = np.asarray(a, float)
    return np.stack([a + d, a + 0.5 * hs, a + hs - d], axis=-1)


class _StepBreakpoints(dict):
    """step index -> the breakpoints inside that step; a step without any reads as ``[]``."""

    def __missing__(self, k):
        return []


class Scene:
    """One scenario's system, rigid tree, plant, sampling schedule and controller laws."""

    def __init__(self, scenario: Scenario, cache_dir=None, system: System | None = None):
        """``system``: a built system of this scenario (else built here)."""
        self.sc = sc = scenario
        self.system = system or build_system(sc, cache_dir)
        s = self.system
        self.opts = sc.solver            # (the sample period and the rigid sub-steps)
        # the RB model is the system's: packed once per system (the points of a sweep share it),
        # each scene with its own scratch
        self.tree = by_identity(_TREES, (s,), lambda: rigid_tree(s))
        self.packed = rb.compile_tree(self.tree).with_own_scratch()
        self.q0, self.v0 = initial_state(s)
        self.pos = {b: k for k, b in enumerate(s.order)}
        self._layout()
        self.wrench_targets = [(self.pos[s.body_index(b)],
                                s.comps[s.body_index(b)].sensor_points[s.comps[s.body_index(b)].sensor_index(n)])
                               for b, n in self.wrench_pairs]
        self.has_sampled_control = sampled_loops(sc)
        self.k_axis = np.array([s.hinges[h].stiffness[a] for h, a in s.free_axes])
        self.c_axis = np.array([s.hinges[h].damping[a] for h, a in s.free_axes])

    # -- the plant's layouts (sadacs.plant), under the names the loops use ---------------------------
    def _layout(self):
        s, sc = self.system, self.sc
        self.plant = build_plant(s, sc, lambda: rb.mass_matrix(self.packed, self.q0))
        pi, po = self.plant.inputs, self.plant.outputs
        self.n_free, self.i_root, self.n_in = s.n_free, pi.i_root, pi.n_in
        self.wrench_pairs = list(pi.wrench_pairs)
        self.channels = po.names
        self.columns = po.columns
        self.sensor_rows, self.disp_rows, self.root_rows, self.n_out = \
            po.sensor_rows, po.disp_rows, po.root_rows, po.n_out
        self.attitude_ctrl = [c for c in sc.controllers if c.kind == "attitude_pd"]
        self.breakpoints = self.plant.breakpoints

    def u_open(self, t) -> np.ndarray:
        """Open-loop inputs (len(t), n_in) at times t (array)."""
        return self.plant.u_open(t)


    def body_wrenches(self, U, out) -> None:
        """Body-load inputs of U (..., n_in) as rigid-solver external wrenches, written into out
        (..., nb, 6): force, and torque about the body origin (sensor point p: torque + p x F),
        in the body frame."""
        out[...] = 0.0
        for jj, (kb, p) in enumerate(self.wrench_targets):
            c0 = self.i_root + 6 + 6 * jj
            F = U[..., c0:c0 + 3]
            out[..., kb, :3] += F
            out[..., kb, 3:] += U[..., c0 + 3:c0 + 6] + np.cross(p, F)

    def segment_ends(self, times) -> "_StepBreakpoints":
        """Per step k of the sample grid ``times``, the load-profile breakpoints strictly inside
        it (the loop splits those steps there, so discontinuous profiles cost no order): a
        mapping k -> list, ``[]`` for the (many) steps without one."""
        h = self.opts.step
        N = len(times) - 1
        ends = _StepBreakpoints()
        for b in self.breakpoints:
            k = int(np.floor(b / h))
            if 0 <= k < N and times[k] + 1e-9 * h < b < times[k + 1] - 1e-9 * h:
                ends.setdefault(k, []).append(float(b))
        return ends

    def tabulate(self, k0, k1, times, nsub):
        """Open-loop inputs at the RK stage times of steps k0..k1-1 without inner breakpoints
        (N, nsub, 3, n_in), and the controllers' commands at the sample times."""
        h = self.opts.step
        hs = h / nsub
        base = times[k0:k1, None] + hs * np.arange(nsub)[None, :]
        T3 = stage_times(base, hs, h)
        U3 = self.u_open(T3.ravel()).reshape(k1 - k0, nsub, 3, self.n_in)
        cmds = [command_value(c.command, times[k0:k1]) if c.kind == "gimbal_pd" and c.sampled else None
                for c in self.sc.controllers]
        return U3, cmds

    # -- controllers (held over a step) ------------------------------------------------------------
    def control_from_state(self, j, cmds, q, v, y, yd) -> np.ndarray:
        """Controller torques at the j-th sample of the current table (``cmds``), from the total
        motion: rigid state (q, v) plus the FB outputs (y, yd)."""
        theta = q[7:] + y[:self.n_free]
        theta_dot = v[6:] + yd[:self.n_free]
        R_root = w_root = None
        if self.attitude_ctrl:
            r0 = self.root_rows
            R_root = quat_to_matrix(q[3:7]) @ exp_so3(y[r0 + 3:r0 + 6])
            w_root = v[3:6] + yd[r0 + 3:r0 + 6]
        return self.control_law(j, cmds, theta, theta_dot, R_root, w_root)

    def control_law(self, j, cmds, theta, theta_dot, R_root=None, w_root=None) -> np.ndarray:
        """The controllers of the scenario as a function of the total motion they sense (shared
        with the reference, so both codes close the same loops):

        theta, theta_dot : (n_free,) total Euler angles and rates of the free axes (rad, rad/s).
        R_root : (3, 3) total attitude R_{N<-root reference frame}; w_root : (3,) its angular
        velocity in that frame (needed by ``attitude_pd`` only).
        ``gimbal_pd``: ``kp (theta_c - theta) + kd (rate_c - theta_dot)`` on its axis, with
        theta_c = initial angle + command. ``attitude_pd``: torque ``-kp log(R_c^T R) - kd w`` on
        the root (root frame). Returns the input vector u (n_in,)."""
        s = self.system
        u = np.zeros(self.n_in)
        for c, cmd in zip(self.sc.controllers, cmds):
            if c.kind == "gimbal_pd" and c.sampled:
                h = s.hinge_index(c.hinge)
                i = s.hinges[h].free_index[c.axis - 1]
                ref = s.hinges[h].angles[c.axis - 1] + cmd[0][j]
                u[i] += c.kp * (ref - theta[i]) + c.kd * (cmd[1][j] - theta_dot[i])
            elif c.kind == "attitude_pd":
                err = log_so3(quat_to_matrix(c.attitude).T @ R_root)
                u[self.i_root + 3:self.i_root + 6] += -c.kp * err - c.kd * w_root
        return u
