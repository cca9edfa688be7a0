"""The scene of the Exudyn reference: the model of ``reference.exudyn_model`` with the inputs,
their loads and the measurement handles attached (:func:`_build`).

Inputs u (``sadacs.plant.InputLayout``): [gimbal torques on the free axes | root wrench (6) |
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

Structural damping: see ``ReferenceSettings.modal_damping`` (:func:`_modal_damping_matrix`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from sadacs.craig_bampton import fit_operator
from sadacs.damping import clamped_damping
from sadacs.scene import Scene

from .exudyn_model import build_exudyn, fe_components
from .exudyn_settings import ReferenceSettings, _exudyn


# ---------------------------------------------------------------------------------------------
# inputs
# ---------------------------------------------------------------------------------------------



class _Inputs:
    """u(t) = open-loop inputs (at t clamped to the current interval) + held control torques.
    Terms of load profiles that are constant between breakpoints (step, pulse, bang-bang) are
    evaluated once per integration segment (segments end at every breakpoint); the others at
    every step."""

    def __init__(self, sim: Scene):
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


def _build(sim: Scene, opts: ReferenceSettings, modes_cache: dict) -> _Run:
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

    # body loads at sensor points. On an FFRF body the marker is the patch's rigid fit, at the
    # patch's centroid; the load's point is the sensor point, off the centroid by `offset` (half
    # an element at a tip or corner): the force acts at the centroid and the torque load carries
    # its moment offset x F. (The marker's localHT translation does not move where Exudyn applies
    # a load: with it, a tip force's moment was lost, 13 % of a panel's tip deflection against
    # the same wrench given at the centroid; tests/test_exudyn_transient.py)
    fe = fe_components(sc)
    for j, (bname, sname) in enumerate(sim.wrench_pairs):
        b = s.body_index(bname)
        bh = scene.bodies[b]
        comp = s.comps[b]
        p = comp.sensor_points[comp.sensor_index(sname)]
        lever = None
        if bh.kind == "rigid":
            mk = mbs.AddMarker(eii.MarkerBodyRigid(bodyNumber=bh.object, localPosition=list(map(float, p))))
        else:
            fc = fe[sc.bodies[b].component]
            ids = next(x.nodes for x in fc.sensors if x.name == sname)
            xs = fc.nodes[ids] - bh.origin
            offset = (p - bh.origin) - xs.mean(axis=0)
            mk = mbs.AddMarker(eii.MarkerSuperElementRigid(
                bodyNumber=bh.object, meshNodeNumbers=[int(k) for k in ids],
                weightingFactors=[1.0 / len(ids)] * len(ids)))
            lever = offset if np.any(offset) else None
        c0 = ir + 6 + 6 * j
        inputs.loads.append((mbs.AddLoad(eii.LoadForceVector(markerNumber=mk, bodyFixed=True)), c0, None))
        inputs.loads.append((mbs.AddLoad(eii.LoadTorqueVector(markerNumber=mk, bodyFixed=True)), c0 + 3, lever))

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
