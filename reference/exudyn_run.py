"""The Exudyn reference run: a scenario integrated fully nonlinearly (``sadacs reference FILE``).

The scene is :func:`reference.exudyn_model.build_exudyn` (FFRF bodies carrying Exudyn's HCB modes
of the same components, rigid bodies, hinges as revolute joints, ring bodies for 2-3 free axes).
This module adds the loads, the controllers, the time integration and the output channels, with
the same definitions as the fast solver (``sadacs.simulate.Simulator``: input layout, open-loop
inputs ``u_open``, command tables ``tabulate``, controller law ``control_law``).

Inputs u (``Simulator._layout_inputs``): [gimbal torques on the free axes | root wrench (6) |
one 6-wrench per (body, sensor) pair], realised as

* free axis k of a hinge: one ``ObjectConnectorTorsionalSpringDamper`` on the two markers of
  its revolute joint (marker 0 inboard), with a ``NodeGenericData`` so that its ``Rotation``
  output is continuous beyond +-pi (no wrap). Its torque ``k (theta - 0) + c theta_dot + tau_c``
  acts about the joint axis with minus sign on the outboard side: ``stiffness = k``,
  ``damping = c`` (the gimbal spring/damper ``-k theta - c theta_dot``, ``spring_reference =
  "zero"``, continuous in time and in Exudyn's jacobian) and ``tau_c = -u_k``, so that ``u_k`` is
  the generalised force conjugate to the Euler angle theta_k (the revolute's angle *is*
  theta_k). The same connector measures theta_k and theta_k-dot (``Rotation``,
  ``AngularVelocityLocal``).
* root wrench (force at the root frame origin, torque about it, root frame):
  ``LoadForceVector`` / ``LoadTorqueVector`` with ``bodyFixed=True`` on the root body. Rigid root:
  at its origin. Flexible root: on its floating-frame node (the reference interface, where
  sadacs' FB applies it), the torque transported: ``torque + (origin - interface) x force``.
* body loads (force and torque in the body frame at the sensor point): body-fixed loads on a
  ``MarkerBodyRigid`` at the sensor point (rigid body) or on a ``MarkerSuperElementRigid`` over
  the sensor patch with uniform weights, offset to the sensor point (flexible body; its frame
  follows the patch's small flexible rotation as well, a second-order difference).

The parameters carrying u (``torque``, ``loadVector``) are set in a ``preStepUserFunction`` to
``u(t_{n+1})``, the time at which generalised-alpha evaluates every force of the step
(``t`` of the pre-step call): identical to a user function evaluated at the current time, at one
Python call per step instead of one per residual and jacobian column.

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

Channels (SCENARIOS.md), all from the Exudyn state at the sample times:

* ``hinge.<h>.angle<k>`` / ``rigid<k>``: the connector's continuous angle (the reference has
  no rigid/flexible split, so both hold the total); ``rate<k>``: its rate. Locked axes: their
  fixed value and 0.
* ``body.<b>.attitude``: ``matrix_to_quat`` (w >= 0) of the body reference frame (FFRF:
  floating-frame node = reference interface with component axes; rigid: component frame);
  ``body.<b>.rate``: its angular velocity in that frame.
* ``sensor.<b>.<s>``: for an FFRF body, the least-squares rigid fit of the patch's modal
  displacements (the definition of ``MarkerSuperElementRigid`` with uniform weights and of
  sadacs' sensor maps), ``d = F Phi_patch q`` (6,): ``disp = d[:3]`` (the modes vanish on the
  reference interface, so this is relative to the body reference frame, in that frame);
  ``pos = r + R (p_s - origin + d[:3])`` with ``p_s`` the sensor point and ``origin`` the mesh
  shift (reference interface point); ``rot = log(R exp(d[3:]))``. Rigid body: ``disp = 0``,
  ``pos = r + R p_s``, ``rot = log(R)``.

Integrator: Exudyn's generalised-alpha (index 3, Arnold-Bruls form), spectral radius 0.9,
modified Newton (Jacobian kept while the contraction is good), Newton tolerances relative 1e-8 /
absolute 1e-10 (Exudyn's defaults: 6e-8 of the outputs from a full Newton at 1e-12 on hub-plate;
1e-6 changes them by 4e-6 for 10 % less time; full Newton is 4-7x slower), dense LU (the systems
have 20-100 coordinates; dense is also what Exudyn needs for initial accelerations with initial
velocities), ``exudynCPPfast`` when available. No graphics, no solution file, no sensors; the
sensor channels are computed from the nodal and modal coordinates. Structural damping: see
``ReferenceSettings.modal_damping``.
"""
from __future__ import annotations

import contextlib
import io
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from sadacs.craig_bampton import CACHE_VERSION as CB_VERSION
from sadacs.craig_bampton import fit_operator
from sadacs.flexible import clamped_damping
from sadacs.rotations import exp_so3, log_so3, matrix_to_quat
from sadacs.scenario import Scenario
from sadacs.simulate import SimulationResult, Simulator

from . import result_cache
from .exudyn_model import build_exudyn, fe_components

CODE_VERSION = "exudyn-run-2"   # bump when the results of a run change


@dataclass(frozen=True)
class ReferenceSettings:
    """Integrator settings of the reference.

    spectral_radius : generalised-alpha rho_inf (1: no numerical damping; < 1 damps the highest
        frequencies, which the component modes do not resolve at large steps anyway).
    modified_newton : reuse the Jacobian across iterations and steps (Exudyn updates it when the
        contraction is poor); ``False``: full Newton, one Jacobian per iteration.
    relative_tolerance, absolute_tolerance : Newton tolerances.
    max_iterations : Newton iterations per step before Exudyn gives up.
    linear_solver : "EXUdense" or "EigenSparse".
    n_modes : fixed-interface modes per component (None: each component's own count).
    modal_damping : damping ratio of every mode of each flexible body clamped at its reference
        interface (None: the scenario's ``solver.modal_damping``). The fast solver gives that
        ratio to every *system* mode; a per-body damping matrix cannot do exactly that (system
        modes mix bodies and change with the gimbal angles), so a system mode's ratio in the
        reference is a participation-weighted mix of its bodies' ratios (equal to zeta when all
        bodies' modes get zeta and the system mode is close to one body's clamped mode).
    ring_mass, ring_inertia : of the ring bodies of 2-3 axis hinges.
    zoh_restart : also restart the integrator at every sample when controllers act (then the
        held torque also enters the acceleration at t_k: exact ZOH, second order). Off by
        default: Exudyn's restart (accelerations from its initial-condition solve) done 1000
        times injects a spurious motion; on closed-loop-slew made rigid (E x 1e4) it grew out of
        the slew plane to 1.5e-5 rad/s in 10 s at h = solver.step / 4 (falling like h^2.7),
        where the motion must stay planar (Pinocchio: 0). Without it the error is the O(h) ZOH
        lag of the module docstring: 2.9e-7 rad there, halving with h.
    """
    spectral_radius: float = 0.9
    modified_newton: bool = True
    relative_tolerance: float = 1e-8
    absolute_tolerance: float = 1e-10
    max_iterations: int = 25
    linear_solver: str = "EXUdense"
    n_modes: int | None = None
    modal_damping: float | None = None
    ring_mass: float = 1e-4
    ring_inertia: float = 1e-8
    zoh_restart: bool = False

    def version(self) -> str:
        return ";".join(f"{k}={v}" for k, v in sorted(asdict(self).items()))


DEFAULT_SETTINGS = ReferenceSettings()


class ReferenceFailed(RuntimeError):
    """The reference could not integrate the scene (Newton failed, non-finite state). ``partial``:
    the output table up to the last sample it reached (a ``SimulationResult``), for diagnosis."""

    def __init__(self, message: str, partial=None):
        super().__init__(message)
        self.partial = partial


@dataclass
class ReferenceRun:
    """result : the output table (``SimulationResult``); step : integration step used (s);
    wall_s : wall time of build + integration (s) of this run (for ``step="auto"``: of the
    converged run; the whole refinement is in ``counters["auto"]``); counters : steps,
    newton_iterations, jacobians, solves, wall_s, build_s, integrate_s, ode2, ae, cached..."""
    result: SimulationResult
    step: float
    wall_s: float
    counters: dict = field(default_factory=dict)


def _exudyn():
    """Exudyn, preferably its ``exudynCPPfast`` module (the same code without range checks, same
    results; up to ~1.9x faster on the 87-89 coordinate scenes, no gain on the small ones:
    ``reports/bench_reference.md``). The choice is made at the first import of exudyn in the
    process, so it only applies when nothing imported exudyn before; ``SADACS_EXUDYN_FAST=0`` (or
    an explicit ``sys.exudynFast``) opts out. Exudyn announces the fast module on stdout:
    silenced."""
    if "exudyn" not in sys.modules and not hasattr(sys, "exudynFast") \
            and os.environ.get("SADACS_EXUDYN_FAST", "1").strip() != "0":
        sys.exudynFast = True
        with contextlib.redirect_stdout(io.StringIO()):
            import exudyn  # noqa: F401
    import exudyn
    return exudyn


def exudyn_module_name() -> str:
    """"exudynCPPfast" or "exudynCPP": the compiled module the reference runs on."""
    return str(getattr(_exudyn(), "_compiledModuleName", "exudynCPP"))


# ---------------------------------------------------------------------------------------------
# inputs
# ---------------------------------------------------------------------------------------------



class _Inputs:
    """u(t) = open-loop inputs (at t clamped to the current interval) + held control torques.
    Terms of load profiles that are constant between breakpoints (step, pulse, bang-bang) are
    evaluated once per integration segment (segments end at every breakpoint); the others at
    every step."""

    def __init__(self, sim: Simulator):
        self.terms = []            # (callable, indices, values, constant between breakpoints)
        for term in sim.plant.terms:
            idx = np.flatnonzero(term.column)
            self.terms.append((term.value, idx, term.column[idx], term.constant_between_breakpoints))
        self.varying = [t for t in self.terms if not t[3]]
        self.n_in = sim.n_in
        self.hold = np.zeros(self.n_in)
        self.base = np.zeros(self.n_in)       # hold + constant terms of the current segment
        self.a = 0.0
        self.b_minus = 0.0
        self._t = None
        self._u = np.zeros(self.n_in)
        self._applied = None
        self.calls = 0
        self.connectors: list = []   # (connector, free-axis index)
        self.loads: list = []        # (load, first input index of its 3-vector, lever or None)

    def _rebase(self) -> None:
        tm = 0.5 * (self.a + self.b_minus)    # inside the segment: its constant value
        u = self.hold.copy()
        for f, idx, val, const in self.terms:
            if const:
                u[idx] += float(f(tm)) * val
        self.base = u
        self._t = None

    def interval(self, a: float, b: float) -> None:
        self.a = a
        self.b_minus = b - 1e-9 * (b - a)
        self._rebase()

    def set_hold(self, u) -> None:
        self.hold = np.asarray(u, float)
        self._rebase()

    def at(self, t: float) -> np.ndarray:
        if t == self._t:
            return self._u
        self.calls += 1
        if self.varying:
            te = min(max(t, self.a), self.b_minus)
            u = self.base.copy()
            for f, idx, val, _ in self.varying:
                u[idx] += float(f(te)) * val
        else:
            u = self.base
        self._t, self._u = t, u
        return u

    def apply(self, mbs, t: float) -> None:
        """Set the Exudyn parameters that carry u(t) (only when u changed): connector ``torque``
        (= -u_k: Exudyn's spring-damper torque convention) and load vectors (body frame)."""
        u = self.at(t)
        if u is self._applied:
            return
        for con, gi in self.connectors:
            mbs.SetObjectParameter(con, "torque", -float(u[gi]))
        for load, c0, lever in self.loads:
            v = u[c0:c0 + 3]
            if lever is not None:
                v = v + np.cross(lever, u[c0 - 3:c0])
            mbs.SetLoadParameter(load, "loadVector", [float(v[0]), float(v[1]), float(v[2])])
        self._applied = u


# ---------------------------------------------------------------------------------------------
# the scene with loads and measurement handles
# ---------------------------------------------------------------------------------------------

def _modal_damping_matrix(modes, zeta: float) -> np.ndarray:
    """Reduced damping matrix D = M_r V diag(2 zeta w) V^T M_r of an FFRF body, with (w^2, V) the
    mass-normalised modes of its reduced model clamped at the reference interface (the floating
    frame: every Exudyn mode vanishes there): every such mode gets the damping ratio zeta."""
    Phi = modes.mode_basis
    return clamped_damping(Phi.T @ (modes.fem.massMatrix @ Phi), Phi.T @ (modes.fem.stiffnessMatrix @ Phi), zeta)


@dataclass
class _Run:
    scene: object
    connectors: list            # per global free axis
    inputs: _Inputs
    sensor_ops: dict            # (body index, sensor name) -> (6, n_modes) fit of the modal coords
    build_s: float


def _build(sim: Simulator, opts: ReferenceSettings, modes_cache: dict) -> _Run:
    exu = _exudyn()
    import exudyn.itemInterface as eii

    t0 = time.perf_counter()
    s, sc = sim.system, sim.sc
    scene = build_exudyn(s, n_modes=opts.n_modes, ring_mass=opts.ring_mass, ring_inertia=opts.ring_inertia,
                         springs=False, modes_cache=modes_cache)
    mbs = scene.mbs
    inputs = _Inputs(sim)

    # structural damping: modal damping of each flexible body clamped at its reference interface
    zeta = sc.solver.modal_damping if opts.modal_damping is None else float(opts.modal_damping)
    if zeta > 0:
        for bh in scene.bodies:
            if bh.kind == "ffrf":
                mbs.SetObjectParameter(bh.object, "dampingMatrixReduced", _modal_damping_matrix(bh.modes, zeta))

    # free axes: spring-damper + gimbal torque + measurement, one connector each
    connectors = []
    for gi, (h, a) in enumerate(s.free_axes):
        hd = s.hinges[h]
        m0, m1 = scene.hinges[h].axis_markers[a]
        # the data coordinate is the last continuous angle (the output is the measured angle
        # + 2 pi n nearest to it): start it at the initial angle, which may exceed pi
        nd = mbs.AddNode(eii.NodeGenericData(initialCoordinates=[float(hd.angles[a])], numberOfDataCoordinates=1))
        con = mbs.AddObject(eii.ObjectConnectorTorsionalSpringDamper(
            markerNumbers=[m0, m1], nodeNumber=nd, stiffness=float(hd.stiffness[a]),
            damping=float(hd.damping[a]), offset=0.0, torque=0.0))
        connectors.append(con)
        if sim.plant.drives([gi]) or sim.sc.controllers:
            inputs.connectors.append((con, gi))

    # root wrench, only if something ever drives it
    ir = sim.i_root
    root_used = sim.plant.drives(slice(ir, ir + 6)) or bool(sim.attitude_ctrl)
    root = s.order[0]
    rb_ = scene.bodies[root]
    if root_used:
        if rb_.kind == "rigid":
            mk = mbs.AddMarker(eii.MarkerBodyRigid(bodyNumber=rb_.object, localPosition=[0.0, 0.0, 0.0]))
            lever = np.zeros(3)
        else:
            mk = mbs.AddMarker(eii.MarkerNodeRigid(nodeNumber=rb_.node))
            lever = -np.asarray(rb_.origin, float)      # component origin - reference interface point
        inputs.loads.append((mbs.AddLoad(eii.LoadForceVector(markerNumber=mk, bodyFixed=True)), ir, None))
        inputs.loads.append((mbs.AddLoad(eii.LoadTorqueVector(markerNumber=mk, bodyFixed=True)), ir + 3,
                             lever if np.any(lever) else None))

    # body loads at sensor points
    fe = fe_components(sc)
    for j, (bname, sname) in enumerate(sim.wrench_pairs):
        b = s.body_index(bname)
        bh = scene.bodies[b]
        comp = s.comps[b]
        p = comp.sensor_points[comp.sensor_index(sname)]
        if bh.kind == "rigid":
            mk = mbs.AddMarker(eii.MarkerBodyRigid(bodyNumber=bh.object, localPosition=list(map(float, p))))
        else:
            fc = fe[sc.bodies[b].component]
            ids = next(x.nodes for x in fc.sensors if x.name == sname)
            xs = fc.nodes[ids] - bh.origin
            offset = (p - bh.origin) - xs.mean(axis=0)
            mk = mbs.AddMarker(eii.MarkerSuperElementRigid(
                bodyNumber=bh.object, meshNodeNumbers=[int(k) for k in ids],
                weightingFactors=[1.0 / len(ids)] * len(ids), localHT=exu.HT(translation=offset)))
        c0 = ir + 6 + 6 * j
        inputs.loads.append((mbs.AddLoad(eii.LoadForceVector(markerNumber=mk, bodyFixed=True)), c0, None))
        inputs.loads.append((mbs.AddLoad(eii.LoadTorqueVector(markerNumber=mk, bodyFixed=True)), c0 + 3, None))

    # sensor fit operators on the modal coordinates of FFRF bodies
    sensor_ops = {}
    for ch in sim.plant.outputs.channels:
        if ch.kind != "sensor":
            continue
        b = s.body_index(ch.owner)
        bh = scene.bodies[b]
        if bh.kind != "ffrf" or (b, ch.sensor) in sensor_ops:
            continue
        fc = fe[sc.bodies[b].component]
        ids = next(x.nodes for x in fc.sensors if x.name == ch.sensor)
        comp = s.comps[b]
        ps = comp.sensor_points[comp.sensor_index(ch.sensor)]
        F = fit_operator(fc.nodes[ids] - bh.origin, ps - bh.origin)
        rows = (3 * np.asarray(ids)[:, None] + np.arange(3)[None, :]).ravel()
        sensor_ops[(b, ch.sensor)] = F @ bh.modes.mode_basis[rows]
    mbs.Assemble()
    return _Run(scene, connectors, inputs, sensor_ops, time.perf_counter() - t0)


# ---------------------------------------------------------------------------------------------
# measurements
# ---------------------------------------------------------------------------------------------

class _Probe:
    """Reads the Exudyn state once per sample (cached per body) for channels and controllers."""

    def __init__(self, sim: Simulator, run: _Run):
        exu = _exudyn()
        self.OV = exu.OutputVariableType
        self.sim, self.run = sim, run
        self.mbs = run.scene.mbs
        self._bodies = {}
        self._plan = None

    def reset(self):
        self._bodies = {}

    def body(self, b: int):
        """(r (3,), R (3, 3), w body frame (3,), q modal or None)."""
        got = self._bodies.get(b)
        if got is not None:
            return got
        bh = self.run.scene.bodies[b]
        OV, mbs = self.OV, self.mbs
        r = np.asarray(mbs.GetNodeOutput(bh.node, OV.Position))
        R = np.asarray(mbs.GetNodeOutput(bh.node, OV.RotationMatrix)).reshape(3, 3)
        w = np.asarray(mbs.GetNodeOutput(bh.node, OV.AngularVelocityLocal))
        q = np.asarray(mbs.GetNodeOutput(bh.modal_node, OV.Coordinates)) if bh.kind == "ffrf" else None
        got = (r, R, w, q)
        self._bodies[b] = got
        return got

    def axes(self):
        """(theta, theta_dot) of the free axes (n_free,)."""
        OV, mbs = self.OV, self.mbs
        th = np.array([mbs.GetObjectOutput(c, OV.Rotation) for c in self.run.connectors], float).reshape(-1)
        thd = np.array([mbs.GetObjectOutput(c, OV.AngularVelocityLocal) for c in self.run.connectors],
                       float).reshape(-1)
        return th, thd

    def _make_plan(self):
        """Per channel, what to read, resolved once (no name lookups per sample)."""
        sim, s = self.sim, self.sim.system
        plan = []
        for ch in sim.plant.outputs.channels:
            if ch.kind == "hinge":
                hd = s.hinges[s.hinge_index(ch.owner)]
                a = ch.axis - 1
                i = int(hd.free_index[a])
                rate = ch.quantity == "rate"
                plan.append(("rate" if rate else "angle", i, 0.0 if rate else float(hd.angles[a])))
                continue
            b = s.body_index(ch.owner)
            if ch.kind == "body":
                plan.append(("attitude" if ch.quantity == "attitude" else "rate3", b))
                continue
            bh = self.run.scene.bodies[b]
            comp = s.comps[b]
            ps = np.asarray(comp.sensor_points[comp.sensor_index(ch.sensor)], float)
            if bh.kind == "ffrf":
                plan.append(("f" + ch.quantity, b, self.run.sensor_ops[(b, ch.sensor)], ps - bh.origin))
            else:
                plan.append(("r" + ch.quantity, b, None, ps))
        return plan

    def record(self, row: np.ndarray, th: np.ndarray, thd: np.ndarray) -> None:
        if self._plan is None:
            self._plan = self._make_plan()
        col = 0
        for item in self._plan:
            kind = item[0]
            if kind == "angle":
                row[col] = th[item[1]] if item[1] >= 0 else item[2]
                col += 1
                continue
            if kind == "rate":
                row[col] = thd[item[1]] if item[1] >= 0 else 0.0
                col += 1
                continue
            r, R, w, q = self.body(item[1])
            if kind == "attitude":
                row[col:col + 4] = matrix_to_quat(R)
                col += 4
                continue
            if kind == "rate3":
                row[col:col + 3] = w
            elif kind == "fdisp":
                row[col:col + 3] = item[2][:3] @ q
            elif kind == "fpos":
                row[col:col + 3] = r + R @ (item[3] + item[2][:3] @ q)
            elif kind == "frot":
                row[col:col + 3] = log_so3(R @ exp_so3(item[2][3:] @ q))
            elif kind == "rdisp":
                row[col:col + 3] = 0.0
            elif kind == "rpos":
                row[col:col + 3] = r + R @ item[3]
            else:
                row[col:col + 3] = log_so3(R)
            col += 3


def momentum(run: _Run) -> tuple[np.ndarray, np.ndarray]:
    """(linear momentum (3,) kg m/s, angular momentum about the N origin (3,) kg m^2/s), N frame,
    of the whole Exudyn scene in its current state (diagnostic).

    FFRF body: from the FE mass matrix M (body frame) and the nodal velocities of the reduced
    kinematics, ``v_i = R^T v_ref + w x X_i + (Phi qdot)_i`` with ``X_i = x0_i + (Phi q)_i``:
    ``f = M v`` (consistent nodal momenta), ``L = R sum f_i``, ``H = r_ref x L + R sum X_i x f_i``.
    This is exactly the momentum of the kinetic energy ``v^T M v / 2`` that Exudyn's
    ``ObjectFFRFreducedOrder`` integrates. Rigid bodies and ring bodies: ``m v_c`` and
    ``r_c x m v_c + R J_c R^T w``."""
    exu = _exudyn()
    OV = exu.OutputVariableType
    mbs = run.scene.mbs
    s = run.scene.system
    L = np.zeros(3)
    H = np.zeros(3)

    def rigid(node, m, com, J):
        nonlocal L, H
        r = np.asarray(mbs.GetNodeOutput(node, OV.Position))
        v = np.asarray(mbs.GetNodeOutput(node, OV.Velocity))
        R = np.asarray(mbs.GetNodeOutput(node, OV.RotationMatrix)).reshape(3, 3)
        w = R @ np.asarray(mbs.GetNodeOutput(node, OV.AngularVelocityLocal))
        rc = r + R @ com
        p = m * (v + np.cross(w, R @ com))
        L += p
        H += np.cross(rc, p) + R @ (J @ (R.T @ w))

    for b, bh in enumerate(run.scene.bodies):
        comp = s.comps[b]
        if bh.kind == "rigid":
            rigid(bh.node, comp.mass, np.asarray(comp.com, float), np.asarray(comp.inertia, float))
            continue
        fem = bh.modes.fem
        Phi = bh.modes.mode_basis
        X0 = np.asarray(fem.nodes["Position"], float)
        r = np.asarray(mbs.GetNodeOutput(bh.node, OV.Position))
        v = np.asarray(mbs.GetNodeOutput(bh.node, OV.Velocity))
        R = np.asarray(mbs.GetNodeOutput(bh.node, OV.RotationMatrix)).reshape(3, 3)
        w = np.asarray(mbs.GetNodeOutput(bh.node, OV.AngularVelocityLocal))
        q = np.asarray(mbs.GetNodeOutput(bh.modal_node, OV.Coordinates))
        qd = np.asarray(mbs.GetNodeOutput(bh.modal_node, OV.Coordinates_t))
        X = X0 + (Phi @ q).reshape(-1, 3)
        vb = (R.T @ v)[None, :] + np.cross(w[None, :], X) + (Phi @ qd).reshape(-1, 3)
        f = (fem.massMatrix @ vb.ravel()).reshape(-1, 3)
        Lb = R @ f.sum(axis=0)
        L += Lb
        H += np.cross(r, Lb) + R @ np.cross(X, f).sum(axis=0)
    sc_ = run.scene
    for hh in sc_.hinges:
        for node in hh.ring_nodes:
            rigid(node, sc_.ring_mass, np.zeros(3), sc_.ring_inertia * np.eye(3))
    return L, H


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


def run_fixed(sim: Simulator, step: float, opts: ReferenceSettings = DEFAULT_SETTINGS,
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
    n_sub = max(1, int(math.ceil(ss / float(step) - 1e-9)))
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


# ---------------------------------------------------------------------------------------------
# output change metric (step refinement)
# ---------------------------------------------------------------------------------------------

def channel_scales(columns: list[str], data: np.ndarray, floor: float = 1e-9) -> np.ndarray:
    """Per column, the largest |value| over time and over the components of its channel (so a
    component that stays ~0 is measured against its channel's size), at least ``floor`` (SI units:
    1 nrad, 1 nm; a channel that stays at round-off level does not block a refinement)."""
    groups: dict[str, list[int]] = {}
    for j, c in enumerate(columns):   # hinge columns are scalars; others <channel>.<component>
        groups.setdefault(c if c.startswith("hinge.") else c.rsplit(".", 1)[0], []).append(j)
    sc = np.empty(len(columns))
    amax = np.max(np.abs(data), axis=0) if len(data) else np.zeros(len(columns))
    for idx in groups.values():
        sc[idx] = max(float(amax[idx].max()), floor)
    return sc


def output_change(a: SimulationResult, b: SimulationResult) -> float:
    """max over columns of max_t |a - b| / scale (scales of ``b``, see :func:`channel_scales`)."""
    if a.columns != b.columns or a.data.shape != b.data.shape:
        raise ValueError("output_change: the runs have different tables")
    sc = channel_scales(b.columns, b.data)
    return float(np.max(np.max(np.abs(a.data - b.data), axis=0) / sc)) if a.data.size else 0.0


# ---------------------------------------------------------------------------------------------
# the public entry point (with the result cache and the "auto" refinement)
# ---------------------------------------------------------------------------------------------

def _version(opts: ReferenceSettings) -> str:
    try:
        exv = _exudyn().__version__
    except Exception:  # pragma: no cover
        exv = "?"
    return f"{CODE_VERSION};exudyn={exv};cb={CB_VERSION};{opts.version()}"


def _from_cache(root, sc: Scenario, step, opts):
    if root is None:
        return None, None
    key = result_cache.result_key(sc, step, _version(opts))
    path = result_cache.entry_path(root, key, sc.name)
    got = result_cache.load_entry(path)
    if got is None:
        return None, path
    t, cols, data, h, meta = got
    counters = dict(meta.get("counters", {}))
    counters["cached"] = True
    res = SimulationResult(t, cols, data, dict(counters), [])
    return ReferenceRun(res, h, float(meta.get("wall_s", counters.get("wall_s", 0.0))), counters), path


def _to_cache(path, run: ReferenceRun) -> None:
    if path is None:
        return
    try:
        result_cache.save_entry(path, run.result.t, run.result.columns, run.result.data, run.step,
                                {"counters": run.counters, "wall_s": run.wall_s})
    except OSError:
        pass


def run_reference(sc: Scenario, step=None, progress: bool = False, cache_dir=None, *,
                  use_cache: bool = True, settings: ReferenceSettings | None = None,
                  simulator: Simulator | None = None, modes_cache: dict | None = None) -> ReferenceRun:
    """Run a validated scenario in Exudyn, fully nonlinearly; same output table as the fast solver
    (samples ``k * solver.step``, columns ``channel_columns(ch)`` for every output channel).

    step : integration step (s), ``"auto"`` or None (``sc.reference.step``). A fixed step is used
        as ``solver.step / ceil(solver.step / step)``. ``"auto"``: start at ``solver.step / 4`` and
        halve until the outputs change (:func:`output_change`) less than
        ``reference.tolerance`` between two successive steps, not below ``reference.min_step``;
        the finer run of the converged pair is returned and ``counters["auto"]`` lists every
        step with its change and its cost.
    cache_dir : root of the caches (the reduction cache and ``<root>/reference`` for results);
        None: ``$SADACS_CACHE_DIR`` or ``~/.cache/sadacs``; False: no caching at all.
    use_cache : False recomputes (and refreshes the entry); a cached result keeps the original
        run's wall time and counters and says ``cached: True``.
    settings : :class:`ReferenceSettings` (integrator, Newton, modes), default ``DEFAULT_SETTINGS``.
    modes_cache : a dict that keeps Exudyn's component modes (HCB) across calls (a warm start for
        timing); None: computed afresh in this call (a cold start).
    """
    opts = settings or DEFAULT_SETTINGS
    step = sc.reference.step if step is None else step
    root = result_cache.cache_root(cache_dir)
    if use_cache:
        got, _ = _from_cache(root, sc, step, opts)
        if got is not None:
            return got
    sim = simulator or Simulator(sc, cache_dir, flexible=False)
    modes_cache = {} if modes_cache is None else modes_cache

    def fixed(h):
        if use_cache:
            got, path = _from_cache(root, sc, h, opts)
            if got is not None:
                return got
        else:
            path = None if root is None else result_cache.entry_path(
                root, result_cache.result_key(sc, h, _version(opts)), sc.name)
        r = run_fixed(sim, h, opts, modes_cache, progress)
        _to_cache(path, r)
        return r

    if step != "auto":
        return fixed(float(step))

    ss = sc.solver.step
    tol, hmin = sc.reference.tolerance, sc.reference.min_step
    h = ss / 4
    prev = fixed(h)
    log = [{"step": prev.step, "change": None, "wall_s": prev.wall_s, "cached": prev.counters.get("cached", False)}]
    converged = False
    while True:
        h_next = prev.step / 2
        if h_next < hmin * (1 - 1e-9):
            break
        cur = fixed(h_next)
        ch = output_change(prev.result, cur.result)
        log.append({"step": cur.step, "change": ch, "wall_s": cur.wall_s,
                    "cached": cur.counters.get("cached", False)})
        prev = cur
        if ch < tol:
            converged = True
            break
    counters = dict(prev.counters)
    counters.update({"auto": log, "auto_converged": converged, "auto_tolerance": tol,
                     "auto_total_wall_s": float(sum(e["wall_s"] for e in log)), "cached": False})
    if not converged:
        import warnings
        warnings.warn(f"{sc.name}: reference step refinement stopped at min_step {hmin:g} s without the "
                      f"outputs changing less than {tol:g} (last change {log[-1]['change']})")
    out = ReferenceRun(replace(prev.result, counters=dict(counters)), prev.step, prev.wall_s, counters)
    if root is not None:
        _to_cache(result_cache.entry_path(root, result_cache.result_key(sc, "auto", _version(opts)), sc.name), out)
    return out
