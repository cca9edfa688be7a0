"""Pinocchio model of a :class:`sadacs.rigid.RigidTree`, for cross-checking the rigid solver.

The model is built directly from the :class:`RigidTree` with Pinocchio's own SE3/Inertia algebra
(independently of :func:`sadacs.rigid.compile_tree`):

* joint 1 is a ``JointModelFreeFlyer`` carrying ``bodies[0]``;
* every free Euler axis of a gimbal is one revolute joint (``JointModelRX/RY/RZ``) about the
  coordinate axis of its sequence, placed at the p-triad (first axis) or directly on the previous
  axis (later axes); a locked Euler rotation is folded into the next placement;
* the joints between the axes of one gimbal carry no inertia (massless intermediate bodies);
  the outboard body q is appended to the last free axis of its gimbal, or to its parent's joint
  when the gimbal has no free axis;
* gravity is zero;
* one OP_FRAME per body (named after the body) gives the body frames for kinematic checks.

Coordinate maps (sadacs -> pinocchio): ``q_pin = [r, qx, qy, qz, qw, theta...]`` (sadacs
``[r, qw, qx, qy, qz, theta...]``); ``v``, ``a`` and ``tau`` have the same meaning (free-flyer
LOCAL velocity, linear first; revolute rate = Euler-angle rate).  The revolute joints are added
to the Pinocchio model in depth-first order of the body tree (Pinocchio needs contiguous subtree
indices), so the free coordinates are permuted: always convert with :func:`q_to_pin`,
:func:`v_to_pin`, :func:`v_from_pin`, :func:`matrix_from_pin` (``maps.v_index``).
``pinocchio.crba`` fills only the upper triangle: use :func:`crba_full`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from sadacs import gimbal
from sadacs.rigid import RigidTree

_REVOLUTE = (pin.JointModelRX, pin.JointModelRY, pin.JointModelRZ)


@dataclass
class PinocchioMaps:
    body_joint: list        # pinocchio joint id carrying each body
    body_placement: list    # SE3 joint <- body for each body
    body_frame: list        # frame id of each body
    dof_joint: list         # pinocchio joint id of each free axis (sadacs dof order)
    v_index: np.ndarray     # (nv,) pinocchio v index of every sadacs v index
    nq: int
    nv: int


def _dfs_joint_order(tree):
    """Joint indices in depth-first order of the body tree (children in joint order).

    Pinocchio's algorithms (e.g. crba, which works on ``nvSubtree`` blocks) need every subtree
    to occupy contiguous velocity indices, i.e. joints added depth first; sadacs orders the
    free coordinates joint by joint, which need not be depth first, hence a permutation."""
    children = {}
    for j, jt in enumerate(tree.joints):
        children.setdefault(jt.parent, []).append(j)
    order, stack = [], list(reversed(children.get(0, [])))
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(children.get(tree.joints[j].child, [])))
    return order


def build_pinocchio_model(tree: RigidTree):
    """-> (model, data, maps) for ``tree`` (see the module docstring)."""
    model = pin.Model()
    model.gravity = pin.Motion.Zero()  # spacecraft: no gravity (sadacs has none)
    root = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "root")
    nb = len(tree.bodies)
    body_joint = [None] * nb
    body_place = [None] * nb
    body_joint[0] = root
    body_place[0] = pin.SE3.Identity()
    # sadacs dof offset of every joint (joint by joint, axis 1..3)
    offset, k = [], 0
    for jt in tree.joints:
        offset.append(k)
        k += int(np.count_nonzero(jt.free))
    nf = k
    dof_joint = [None] * nf

    def inertia(b):
        return pin.Inertia(float(b.mass), np.asarray(b.com, float), np.asarray(b.inertia, float))

    model.appendBodyToJoint(root, inertia(tree.bodies[0]), pin.SE3.Identity())
    for j in _dfs_joint_order(tree):
        jt = tree.joints[j]
        p, c = jt.parent, jt.child
        axes = gimbal.sequence_axes(jt.sequence)
        parent_j = body_joint[p]
        M = body_place[p] * pin.SE3(np.asarray(jt.p_triad, float), np.asarray(jt.p_point, float))
        kk = offset[j]
        for ax in range(3):
            if jt.free[ax]:
                jid = model.addJoint(parent_j, _REVOLUTE[axes[ax]](), M, f"{jt.name}_ax{ax + 1}")
                dof_joint[kk] = jid
                kk += 1
                parent_j, M = jid, pin.SE3.Identity()
            else:
                M = M * pin.SE3(gimbal.rot_axis(axes[ax], float(jt.locked_angles[ax])), np.zeros(3))
        body_joint[c] = parent_j
        body_place[c] = M * pin.SE3(np.asarray(jt.q_triad, float), np.asarray(jt.q_point, float)).inverse()
        model.appendBodyToJoint(parent_j, inertia(tree.bodies[c]), body_place[c])
    body_frame = []
    for b, body in enumerate(tree.bodies):
        body_frame.append(model.addFrame(pin.Frame(f"body_{body.name}_{b}", body_joint[b], body_place[b],
                                                   pin.FrameType.OP_FRAME)))
    v_index = np.arange(6 + nf)
    for kk, jid in enumerate(dof_joint):
        assert model.joints[jid].nv == 1 and model.joints[jid].idx_q == model.joints[jid].idx_v + 1
        v_index[6 + kk] = model.joints[jid].idx_v
    assert sorted(v_index) == list(range(model.nv))
    data = model.createData()
    maps = PinocchioMaps(body_joint, body_place, body_frame, dof_joint, v_index, model.nq, model.nv)
    return model, data, maps


def q_to_pin(maps: PinocchioMaps, q):
    """sadacs q [r, qw, qx, qy, qz, theta] -> pinocchio q [r, qx, qy, qz, qw, theta (DFS order)]."""
    q = np.asarray(q, dtype=float)
    out = np.empty(maps.nq)
    out[:3] = q[:3]
    out[3:6] = q[4:7]
    out[6] = q[3]
    out[maps.v_index[6:] + 1] = q[7:]
    return out


def q_from_pin(maps: PinocchioMaps, q_pin):
    q_pin = np.asarray(q_pin, dtype=float)
    out = np.empty(maps.nq)
    out[:3] = q_pin[:3]
    out[3] = q_pin[6]
    out[4:7] = q_pin[3:6]
    out[7:] = q_pin[maps.v_index[6:] + 1]
    return out


def v_to_pin(maps: PinocchioMaps, v):
    """sadacs v (or a, tau) -> pinocchio order (same LOCAL free-flyer convention, linear first)."""
    out = np.empty(maps.nv)
    out[maps.v_index] = np.asarray(v, dtype=float)
    return out


def v_from_pin(maps: PinocchioMaps, v_pin):
    """pinocchio v / a / tau -> sadacs order."""
    return np.asarray(v_pin, dtype=float)[maps.v_index]


tau_to_pin, tau_from_pin = v_to_pin, v_from_pin


def matrix_from_pin(maps: PinocchioMaps, M_pin):
    """(nv, nv) pinocchio-ordered matrix -> sadacs order."""
    M_pin = np.asarray(M_pin, dtype=float)
    return M_pin[np.ix_(maps.v_index, maps.v_index)]


def fext_to_pin(model, maps: PinocchioMaps, f_ext):
    """sadacs f_ext (nb, 6) [force, torque about body origin] in body frames -> pinocchio list of
    joint-local Forces (one per joint, universe included)."""
    fs = [pin.Force.Zero() for _ in range(model.njoints)]
    for b, w in enumerate(np.asarray(f_ext, dtype=float)):
        fs[maps.body_joint[b]] += maps.body_placement[b].act(pin.Force(w[:3], w[3:]))
    return pin.StdVec_Force(fs) if hasattr(pin, "StdVec_Force") else fs


def crba_full(model, data, q_pin):
    """Symmetrised pinocchio.crba (which fills only the upper triangle), pinocchio order."""
    M = np.array(pin.crba(model, data, q_pin))
    return np.triu(M) + np.triu(M, 1).T


def nle(model, data, q_pin, v, f_ext_pin=None):
    """Nonlinear effects (RNEA with zero acceleration), optionally with external forces."""
    if f_ext_pin is None:
        return np.array(pin.nonLinearEffects(model, data, q_pin, v))
    return np.array(pin.rnea(model, data, q_pin, v, np.zeros(model.nv), f_ext_pin))


def aba(model, data, q_pin, v, tau, f_ext_pin=None):
    if f_ext_pin is None:
        return np.array(pin.aba(model, data, q_pin, v, tau))
    return np.array(pin.aba(model, data, q_pin, v, tau, f_ext_pin))


def body_poses(model, data, maps: PinocchioMaps, q_pin):
    """(R_{N<-b} (nb,3,3), origins (nb,3)) from pinocchio frame placements."""
    pin.framesForwardKinematics(model, data, q_pin)
    R = np.array([data.oMf[f].rotation for f in maps.body_frame])
    r = np.array([data.oMf[f].translation for f in maps.body_frame])
    return R, r
