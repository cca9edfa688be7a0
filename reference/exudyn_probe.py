"""What the Exudyn reference reads out of a running Exudyn system: the output channels at the
sample times and the controllers' measurements (:class:`_Probe`), and the momentum of the scene
(:func:`momentum`, a diagnostic).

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
"""
from __future__ import annotations

import numpy as np

from sadacs.rotations import exp_so3, log_so3, matrix_to_quat
from sadacs.scene import Scene

from .exudyn_scene import _Run
from .exudyn_settings import _exudyn


# ---------------------------------------------------------------------------------------------
# measurements
# ---------------------------------------------------------------------------------------------

class _Probe:
    """Reads the Exudyn state once per sample (cached per body) for channels and controllers."""

    def __init__(self, sim: Scene, run: _Run):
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
