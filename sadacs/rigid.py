"""Nonlinear rigid-body tree solver (the SADACS "MBDY" role): a free-floating root body carrying a
tree of bodies joined by 1-3 axis Euler-sequence gimbals with springs and dampers.

Model
-----
:class:`RigidTree` holds :class:`RigidBody` objects (``bodies[0]`` is the free-floating root) and
one :class:`GimbalJoint` per non-root body, in topological order.  A gimbal joins the inboard body
``p`` and the outboard body ``q``; with the conventions of :mod:`sadacs.gimbal` and
:mod:`sadacs.rotations` (``R_ab`` maps b components to a components)::

    R_{N<-q} = R_{N<-p} @ p_triad @ gimbal.euler_matrix(axes, angles) @ q_triad.T
    r_q + R_{N<-q} @ q_point = r_p + R_{N<-p} @ p_point          (the joint points coincide)

``angles`` are the free Euler angles where ``free`` and ``locked_angles`` elsewhere.  The relative
angular velocity of q w.r.t. p, in the p triad, is ``Pi[:, free] @ theta_dot_free``.

Coordinates (all arrays float64)
--------------------------------
* ``q  = [r (3), quat (4), theta_free (nf)]``, ``nq = 7 + nf``: ``r`` root-origin position in N,
  ``quat = [w, x, y, z]`` the root attitude (body -> N, i.e. ``quat_to_matrix(quat) = R_{N<-root}``),
  ``theta_free`` the free Euler angles, joint by joint (joint order of ``tree.joints``) and axis
  1..3 within a joint.
* ``v  = [v_lin (3), omega (3), theta_dot_free (nf)]``, ``nv = 6 + nf``: root-origin velocity and
  root angular velocity, both in root-body components (Pinocchio free-flyer LOCAL convention,
  linear first); then the Euler-angle rates.  ``a = dv/dt`` (body-frame component derivatives).
* ``tau`` (nv): force on the root at its origin and torque about its origin, both in root-body
  components, then the gimbal torques, each the generalised force conjugate to its Euler angle
  (acting + on q and - on p).
* ``f_ext`` (nbodies, 6): ``[force (3), torque about the body origin (3)]`` on each body, in that
  body's frame.
* body twists returned by :func:`forward_kinematics`: ``[velocity of the body origin (3), angular
  velocity (3)]`` in body components.

Springs and dampers are *not* part of :func:`rnea`, :func:`nonlinear_effects` or
:func:`forward_dynamics`: the caller adds :func:`passive_torques` to ``tau``.  The integrators
(:func:`step_rk4`, :func:`integrate`) add them themselves inside every Runge-Kutta stage.

Implementation
--------------
:func:`compile_tree` decomposes every gimbal into a chain of single-axis revolute "links" (a
locked Euler rotation is folded into the next constant placement; the links between the axes of
one gimbal are massless; a body whose gimbal has no free axis is welded to its parent's link).
The resulting link tree is packed once into two flat arrays; numba kernels (``cache=True``) work
on those with a preallocated work array, so a call allocates only its output.

All spatial quantities are expressed in the instantaneous root-body frame, about the root origin
(a "world-frame" formulation whose world is the root).  Without gravity the accelerations in
these coordinates do not depend on the root pose, no per-link coordinate transform of an
articulated inertia is needed, and the numbers stay well scaled however far the spacecraft is from
the N origin.

Forward dynamics uses the articulated-body algorithm (ABA, O(n)) rather than CRBA + Cholesky
(O(n^2) to build, O(n^3) to factor): for the trees of interest (nv ~ 10-30, mostly one-axis
links with coordinate axes) ABA needs fewer operations, touches no n x n matrix and has no
dense factorisation apart from the 6 x 6 root block, which is what makes the per-state batched
cost small.  CRBA is provided separately (:func:`mass_matrix`) for linearisation and checks.
No gimbal-lock check is made in the kernels (a singular gimbal gives inf/nan accelerations);
:func:`check_regular` applies :func:`gimbal.check_regular` to every joint.

:func:`forward_dynamics_batch` runs a second implementation of the same ABA, laid out as
structure-of-arrays over blocks of 32 states so that LLVM vectorises it across states (with a
polynomial sincos, since libm calls do not vectorise); it matches :func:`forward_dynamics` to
round-off (tested) and spreads blocks over a few threads (GIL released).

Integrator
----------
:func:`step_rk4` is one Runge-Kutta-Munthe-Kaas step with the classical RK4 tableau.  Position,
Euler angles and velocities are ordinary RK4.  The attitude is written ``R = R0 exp(phi)`` with
``phi' = dexpinv_so3(phi, omega)``, ``phi(0) = 0``, and ``phi`` is integrated by the same tableau
(stage attitudes ``R0 exp(phi_i)``), so the attitude is 4th order and stays exactly on SO(3).
The closed forms are those of :func:`rotations.exp_so3` / :func:`rotations.dexpinv_so3`,
re-coded allocation-free for numba (tested equal).  Loads are sampled at t, t+h/2, t+h; springs
and dampers are evaluated from every stage state.  Measured (tests/test_rigid.py, 3-gimbal
spacecraft, 100 s): momentum drift 1.5e-11 relative at h = 2.5e-3 with internal torques,
energy drift 1.2e-11 relative at h = 1e-3 with springs only; fitted order 4.0 (attitude and
angles).
"""
from __future__ import annotations

import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import NamedTuple

import numba as nb
import numpy as np

from . import gimbal, rotations

__all__ = [
    "RigidBody", "GimbalJoint", "RigidTree", "PackedTree", "Kinematics", "compile_tree",
    "forward_kinematics", "mass_matrix", "nonlinear_effects", "rnea", "passive_torques",
    "forward_dynamics", "forward_dynamics_batch", "energy", "momentum", "energy_momentum", "step_rk4", "integrate",
    "check_regular", "make_gimbal", "nq_nv",
]


# --------------------------------------------------------------------------------------------
# model
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RigidBody:
    name: str
    mass: float            # kg, > 0
    com: np.ndarray        # (3,) m, centre of mass in the body frame
    inertia: np.ndarray    # (3,3) kg m^2 about the centre of mass, body axes


@dataclass(frozen=True)
class GimbalJoint:         # joins parent body p (inboard) and child body q (outboard)
    name: str
    parent: int            # index into bodies (< child)
    child: int
    p_point: np.ndarray    # (3,) joint point in the p body frame, m
    p_triad: np.ndarray    # (3,3) R_{p<-ptriad}: columns are the p triad axes in the p body frame
    q_point: np.ndarray    # (3,) the same physical point in the q body frame, m
    q_triad: np.ndarray    # (3,3) R_{q<-qtriad}
    sequence: str          # one of gimbal.SEQUENCES
    free: np.ndarray       # (3,) bool, which Euler angles are degrees of freedom
    locked_angles: np.ndarray  # (3,) rad, values of the locked angles (entries of free axes ignored)
    stiffness: np.ndarray  # (3,) N m/rad spring on each free axis (torque -k*theta)
    damping: np.ndarray    # (3,) N m s/rad damper on each free axis (torque -c*theta_dot)


@dataclass(frozen=True)
class RigidTree:
    bodies: tuple[RigidBody, ...]   # bodies[0] is the free-floating root
    joints: tuple[GimbalJoint, ...] # exactly one per non-root body, in topological order (parent before child)


def make_gimbal(name, parent, child, sequence="123", free=(True, True, True), *, p_point=(0, 0, 0),
                q_point=(0, 0, 0), p_triad=None, q_triad=None, locked_angles=(0, 0, 0),
                stiffness=(0, 0, 0), damping=(0, 0, 0)) -> GimbalJoint:
    """Convenience constructor of a :class:`GimbalJoint` with identity triads by default."""
    f = lambda x: np.asarray(x, dtype=float).copy()
    return GimbalJoint(name, int(parent), int(child), f(p_point),
                       np.eye(3) if p_triad is None else f(p_triad), f(q_point),
                       np.eye(3) if q_triad is None else f(q_triad), sequence,
                       np.asarray(free, dtype=bool).copy(), f(locked_angles), f(stiffness), f(damping))


# --------------------------------------------------------------------------------------------
# packing
# --------------------------------------------------------------------------------------------
# float-table columns, link rows (0 .. nl-1)
_F_R0 = 0     # (9) R_{parent link <- joint frame}, row major (body rows: R_{link <- body})
_F_P0 = 9     # (3) joint-frame origin in the parent link frame (body rows: body origin in link)
_F_M = 12     # mass of the link (sum of the bodies on it), 0 for intermediate gimbal links
_F_H = 13     # (3) first moment of mass about the link origin, link frame
_F_IO = 16    # (9) inertia about the link origin, link frame
_F_K = 25     # spring stiffness of the link's axis
_F_D = 26     # damper of the link's axis
_NFC = 27
# work-array columns (one row per link)
_R = 0        # (9) R_{root <- link}
_P = 9        # (3) link origin in root frame
_S = 12       # (6) joint motion axis [ang, lin] about the root origin
_V = 18       # (6) link spatial velocity [w, v_O]
_C = 24       # (6) velocity-product acceleration  V x (S qd)
_IA = 30      # (36) articulated / composite inertia, row major
_PA = 66      # (6) articulated bias force / link force
_U = 72       # (6) IA S
_DI = 78      # 1 / (S' IA S)
_UU = 79      # tau - S' pA
_A = 80       # (6) spatial acceleration
_IN = 86      # (9) rigid inertia of the link about the root origin, root axes
_H = 95       # (3) first moment of the link about the root origin
_G = 98       # (u - U'c) / D            (batched kernel)
_UD = 99      # (6) U / D                (batched kernel)
_NW = 105


class PackedTree:
    """A :class:`RigidTree` decomposed into revolute links and packed into flat arrays.

    Attributes: ``tree``, ``nb`` bodies, ``nl`` links (= 1 + nf), ``nf`` free axes, ``nq``,
    ``nv``; ``I`` (nl+nb, 2) int64 [link rows: parent link, axis; body rows: link, 0];
    ``F`` (nl+nb, 27) float64 (see ``_F_*`` columns); ``work`` (nl, 105) scratch;
    ``dof_joint``/``dof_axis`` (nf,) which joint / Euler axis (0..2) each free coordinate is.
    """

    __slots__ = ("tree", "nb", "nl", "nf", "nq", "nv", "I", "F", "work", "zero_fext",
                 "zero_fext3", "zero_taus", "scratch", "dof_joint", "dof_axis", "joint_axes")

    def __repr__(self):
        return f"PackedTree(nb={self.nb}, nf={self.nf}, nq={self.nq}, nv={self.nv})"


def _check_rotation(R, what):
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
        raise ValueError(f"{what} must be a proper rotation matrix (3, 3)")
    return R


def compile_tree(tree: RigidTree) -> PackedTree:
    """Validate ``tree`` and pack it (see :class:`PackedTree`). Cached on the tree object."""
    if isinstance(tree, PackedTree):
        return tree
    cached = tree.__dict__.get("_sadacs_packed")
    if cached is not None:
        return cached
    bodies, joints = tuple(tree.bodies), tuple(tree.joints)
    nb = len(bodies)
    if nb < 1:
        raise ValueError("a RigidTree needs at least the root body")
    if len(joints) != nb - 1:
        raise ValueError(f"{nb} bodies need exactly {nb - 1} joints, got {len(joints)}")
    for b in bodies:
        I3 = np.asarray(b.inertia, dtype=float)
        if not b.mass > 0:
            raise ValueError(f"body {b.name!r}: mass must be > 0")
        if np.asarray(b.com).shape != (3,) or I3.shape != (3, 3):
            raise ValueError(f"body {b.name!r}: com must be (3,), inertia (3, 3)")
        if not np.allclose(I3, I3.T, atol=1e-12 * max(1.0, np.abs(I3).max())) or np.linalg.eigvalsh(I3)[0] <= 0:
            raise ValueError(f"body {b.name!r}: inertia must be symmetric positive definite")

    link_parent, link_axis, link_R0, link_p0, link_k, link_c = [-1], [-1], [np.eye(3)], [np.zeros(3)], [0.0], [0.0]
    body_link = np.full(nb, -1, dtype=np.int64)
    body_R = np.zeros((nb, 3, 3))
    body_p = np.zeros((nb, 3))
    body_link[0] = 0
    body_R[0] = np.eye(3)
    dof_joint, dof_axis, joint_axes = [], [], []
    for j, jt in enumerate(joints):
        p, c = int(jt.parent), int(jt.child)
        if not (0 <= p < c < nb):
            raise ValueError(f"joint {jt.name!r}: need 0 <= parent < child < {nb}, got {p}, {c}")
        if body_link[c] >= 0:
            raise ValueError(f"joint {jt.name!r}: body {c} already has an inboard joint")
        if body_link[p] < 0:
            raise ValueError(f"joint {jt.name!r}: joints must be in topological order "
                             f"(the joint of body {p} must come before joint {jt.name!r})")
        axes = gimbal.sequence_axes(jt.sequence)
        joint_axes.append(axes)
        free = np.asarray(jt.free, dtype=bool)
        locked = np.asarray(jt.locked_angles, dtype=float)
        k = np.asarray(jt.stiffness, dtype=float)
        d = np.asarray(jt.damping, dtype=float)
        if free.shape != (3,) or locked.shape != (3,) or k.shape != (3,) or d.shape != (3,):
            raise ValueError(f"joint {jt.name!r}: free, locked_angles, stiffness, damping must be (3,)")
        pt = _check_rotation(jt.p_triad, f"joint {jt.name!r} p_triad")
        qt = _check_rotation(jt.q_triad, f"joint {jt.name!r} q_triad")
        cur = int(body_link[p])
        Rc = body_R[p] @ pt
        pc = body_p[p] + body_R[p] @ np.asarray(jt.p_point, dtype=float)
        for ax in range(3):
            if free[ax]:
                link_parent.append(cur)
                link_axis.append(axes[ax])
                link_R0.append(Rc)
                link_p0.append(pc)
                link_k.append(float(k[ax]))
                link_c.append(float(d[ax]))
                dof_joint.append(j)
                dof_axis.append(ax)
                cur = len(link_parent) - 1
                Rc, pc = np.eye(3), np.zeros(3)
            else:
                Rc = Rc @ gimbal.rot_axis(axes[ax], locked[ax])
        body_link[c] = cur
        body_R[c] = Rc @ qt.T
        body_p[c] = pc - body_R[c] @ np.asarray(jt.q_point, dtype=float)

    nl = len(link_parent)
    Itab = np.zeros((nl + nb, 2), dtype=np.int64)
    Ftab = np.zeros((nl + nb, _NFC))
    for i in range(nl):
        Itab[i] = (link_parent[i], link_axis[i])
        Ftab[i, _F_R0:_F_R0 + 9] = link_R0[i].ravel()
        Ftab[i, _F_P0:_F_P0 + 3] = link_p0[i]
        Ftab[i, _F_K] = link_k[i]
        Ftab[i, _F_D] = link_c[i]
    for b, body in enumerate(bodies):
        L, Rb, pb = body_link[b], body_R[b], body_p[b]
        Itab[nl + b, 0] = L
        Ftab[nl + b, _F_R0:_F_R0 + 9] = Rb.ravel()
        Ftab[nl + b, _F_P0:_F_P0 + 3] = pb
        m = float(body.mass)
        cl = pb + Rb @ np.asarray(body.com, dtype=float)
        Io = Rb @ np.asarray(body.inertia, dtype=float) @ Rb.T + m * ((cl @ cl) * np.eye(3) - np.outer(cl, cl))
        Ftab[L, _F_M] += m
        Ftab[L, _F_H:_F_H + 3] += m * cl
        Ftab[L, _F_IO:_F_IO + 9] += Io.ravel()

    pt = PackedTree()
    pt.tree = tree
    pt.nb, pt.nl, pt.nf = nb, nl, nl - 1
    pt.nq, pt.nv = 7 + pt.nf, 6 + pt.nf
    pt.I, pt.F = Itab, Ftab
    pt.work = np.zeros((nl, _NW))
    pt.zero_fext = np.zeros((nb, 6))
    pt.zero_fext3 = np.zeros((3, nb, 6))
    pt.zero_taus = np.zeros((3, pt.nv))
    pt.scratch = np.zeros((16, max(pt.nv, 12)))
    pt.dof_joint = np.array(dof_joint, dtype=np.int64)
    pt.dof_axis = np.array(dof_axis, dtype=np.int64)
    pt.joint_axes = tuple(joint_axes)
    try:
        object.__setattr__(tree, "_sadacs_packed", pt)
    except (AttributeError, TypeError):  # pragma: no cover - e.g. a slotted tree type
        pass
    return pt


def nq_nv(tree) -> tuple[int, int]:
    pt = compile_tree(tree)
    return pt.nq, pt.nv


# --------------------------------------------------------------------------------------------
# numba kernels
# --------------------------------------------------------------------------------------------
_JIT = dict(cache=True, error_model="numpy")


@nb.njit(**_JIT)
def _kin(I, F, th, v, W, nl, with_vel):
    """Link poses in the root frame, motion axes, rigid inertias about the root origin and
    (if with_vel) spatial velocities and velocity-product accelerations."""
    for i in range(nl):
        if i == 0:
            for k in range(9):
                W[0, _R + k] = 0.0
            W[0, _R] = 1.0
            W[0, _R + 4] = 1.0
            W[0, _R + 8] = 1.0
            for k in range(3):
                W[0, _P + k] = 0.0
            for k in range(6):
                W[0, _S + k] = 0.0
                W[0, _C + k] = 0.0
            if with_vel:
                for k in range(3):
                    W[0, _V + k] = v[3 + k]
                    W[0, _V + 3 + k] = v[k]
        else:
            lam = I[i, 0]
            ax = I[i, 1]
            # M = R_lam @ R0 ; p = p_lam + R_lam @ p0
            for r in range(3):
                acc = W[lam, _P + r]
                for k in range(3):
                    acc += W[lam, _R + 3 * r + k] * F[i, _F_P0 + k]
                W[i, _P + r] = acc
                for c in range(3):
                    s = 0.0
                    for k in range(3):
                        s += W[lam, _R + 3 * r + k] * F[i, _F_R0 + 3 * k + c]
                    W[i, _R + 3 * r + c] = s
            # axis (invariant under the joint rotation) and the rotation of the two other columns
            sx = W[i, _R + ax]
            sy = W[i, _R + 3 + ax]
            sz = W[i, _R + 6 + ax]
            cj = (ax + 1) % 3
            ck = (ax + 2) % 3
            ct = math.cos(th[i - 1])
            st = math.sin(th[i - 1])
            for r in range(3):
                mj = W[i, _R + 3 * r + cj]
                mk = W[i, _R + 3 * r + ck]
                W[i, _R + 3 * r + cj] = mj * ct + mk * st
                W[i, _R + 3 * r + ck] = mk * ct - mj * st
            px = W[i, _P]
            py = W[i, _P + 1]
            pz = W[i, _P + 2]
            W[i, _S] = sx
            W[i, _S + 1] = sy
            W[i, _S + 2] = sz
            W[i, _S + 3] = py * sz - pz * sy
            W[i, _S + 4] = pz * sx - px * sz
            W[i, _S + 5] = px * sy - py * sx
            if with_vel:
                qd = v[5 + i]
                wx = W[lam, _V]
                wy = W[lam, _V + 1]
                wz = W[lam, _V + 2]
                ux = W[lam, _V + 3]
                uy = W[lam, _V + 4]
                uz = W[lam, _V + 5]
                ax_ = W[i, _S] * qd
                ay_ = W[i, _S + 1] * qd
                az_ = W[i, _S + 2] * qd
                bx_ = W[i, _S + 3] * qd
                by_ = W[i, _S + 4] * qd
                bz_ = W[i, _S + 5] * qd
                W[i, _V] = wx + ax_
                W[i, _V + 1] = wy + ay_
                W[i, _V + 2] = wz + az_
                W[i, _V + 3] = ux + bx_
                W[i, _V + 4] = uy + by_
                W[i, _V + 5] = uz + bz_
                # C = V_lam x_m (S qd) = [w x a ; w x b + u x a]
                W[i, _C] = wy * az_ - wz * ay_
                W[i, _C + 1] = wz * ax_ - wx * az_
                W[i, _C + 2] = wx * ay_ - wy * ax_
                W[i, _C + 3] = wy * bz_ - wz * by_ + uy * az_ - uz * ay_
                W[i, _C + 4] = wz * bx_ - wx * bz_ + uz * ax_ - ux * az_
                W[i, _C + 5] = wx * by_ - wy * bx_ + ux * ay_ - uy * ax_
        # rigid inertia of the link about the root origin, root axes
        m = F[i, _F_M]
        if m > 0.0:
            # Io_r = R Io R^T, h_r = R h
            for r in range(3):
                s = 0.0
                for k in range(3):
                    s += W[i, _R + 3 * r + k] * F[i, _F_H + k]
                W[i, _H + r] = s
            for r in range(3):
                for c in range(r, 3):
                    s = 0.0
                    for k in range(3):
                        t = 0.0
                        for l in range(3):
                            t += F[i, _F_IO + 3 * k + l] * W[i, _R + 3 * c + l]
                        s += W[i, _R + 3 * r + k] * t
                    W[i, _IN + 3 * r + c] = s
            px = W[i, _P]
            py = W[i, _P + 1]
            pz = W[i, _P + 2]
            hx = W[i, _H]
            hy = W[i, _H + 1]
            hz = W[i, _H + 2]
            pp = px * px + py * py + pz * pz
            ph = px * hx + py * hy + pz * hz
            dg = m * pp + 2.0 * ph
            pv = (px, py, pz)
            hv = (hx, hy, hz)
            for r in range(3):
                for c in range(r, 3):
                    val = W[i, _IN + 3 * r + c] - m * pv[r] * pv[c] - pv[r] * hv[c] - hv[r] * pv[c]
                    if r == c:
                        val += dg
                    W[i, _IN + 3 * r + c] = val
                    W[i, _IN + 3 * c + r] = val
            W[i, _H] = hx + m * px
            W[i, _H + 1] = hy + m * py
            W[i, _H + 2] = hz + m * pz
        else:
            for k in range(9):
                W[i, _IN + k] = 0.0
            for k in range(3):
                W[i, _H + k] = 0.0


@nb.njit(**_JIT)
def _inertia_apply(W, i, m, x, y, out):
    """out[0:6] = I_i @ [x (ang), y (lin)] for the rigid link inertia (A, h, m) in W row i."""
    hx = W[i, _H]
    hy = W[i, _H + 1]
    hz = W[i, _H + 2]
    for r in range(3):
        out[r] = W[i, _IN + 3 * r] * x[0] + W[i, _IN + 3 * r + 1] * x[1] + W[i, _IN + 3 * r + 2] * x[2]
    # + h x y
    out[0] += hy * y[2] - hz * y[1]
    out[1] += hz * y[0] - hx * y[2]
    out[2] += hx * y[1] - hy * y[0]
    # m y - h x x
    out[3] = m * y[0] - (hy * x[2] - hz * x[1])
    out[4] = m * y[1] - (hz * x[0] - hx * x[2])
    out[5] = m * y[2] - (hx * x[1] - hy * x[0])


@nb.njit(**_JIT)
def _bias_force(W, i, m, out):
    """out = V_i x_f (I_i V_i) (velocity-product force of the rigid link)."""
    w0 = W[i, _V]
    w1 = W[i, _V + 1]
    w2 = W[i, _V + 2]
    u0 = W[i, _V + 3]
    u1 = W[i, _V + 4]
    u2 = W[i, _V + 5]
    hx = W[i, _H]
    hy = W[i, _H + 1]
    hz = W[i, _H + 2]
    n0 = W[i, _IN] * w0 + W[i, _IN + 1] * w1 + W[i, _IN + 2] * w2 + hy * u2 - hz * u1
    n1 = W[i, _IN + 3] * w0 + W[i, _IN + 4] * w1 + W[i, _IN + 5] * w2 + hz * u0 - hx * u2
    n2 = W[i, _IN + 6] * w0 + W[i, _IN + 7] * w1 + W[i, _IN + 8] * w2 + hx * u1 - hy * u0
    f0 = m * u0 - (hy * w2 - hz * w1)
    f1 = m * u1 - (hz * w0 - hx * w2)
    f2 = m * u2 - (hx * w1 - hy * w0)
    out[0] = w1 * n2 - w2 * n1 + u1 * f2 - u2 * f1
    out[1] = w2 * n0 - w0 * n2 + u2 * f0 - u0 * f2
    out[2] = w0 * n1 - w1 * n0 + u0 * f1 - u1 * f0
    out[3] = w1 * f2 - w2 * f1
    out[4] = w2 * f0 - w0 * f2
    out[5] = w0 * f1 - w1 * f0


@nb.njit(**_JIT)
def _add_fext(I, F, fext, W, nl, nb_, col, sign):
    """W[link, col:col+6] += sign * (body wrenches of fext mapped to the root frame, about the
    root origin, [torque, force])."""
    for b in range(nb_):
        nz = False
        for k in range(6):
            if fext[b, k] != 0.0:
                nz = True
        if not nz:
            continue
        L = I[nl + b, 0]
        # R_rb = R_L @ Rb ; p_rb = p_L + R_L @ pb
        Rrb = np.empty(9)
        prb = np.empty(3)
        for r in range(3):
            acc = W[L, _P + r]
            for k in range(3):
                acc += W[L, _R + 3 * r + k] * F[nl + b, _F_P0 + k]
            prb[r] = acc
            for c in range(3):
                s = 0.0
                for k in range(3):
                    s += W[L, _R + 3 * r + k] * F[nl + b, _F_R0 + 3 * k + c]
                Rrb[3 * r + c] = s
        fr = np.empty(3)
        nr = np.empty(3)
        for r in range(3):
            fr[r] = Rrb[3 * r] * fext[b, 0] + Rrb[3 * r + 1] * fext[b, 1] + Rrb[3 * r + 2] * fext[b, 2]
            nr[r] = Rrb[3 * r] * fext[b, 3] + Rrb[3 * r + 1] * fext[b, 4] + Rrb[3 * r + 2] * fext[b, 5]
        nr[0] += prb[1] * fr[2] - prb[2] * fr[1]
        nr[1] += prb[2] * fr[0] - prb[0] * fr[2]
        nr[2] += prb[0] * fr[1] - prb[1] * fr[0]
        for k in range(3):
            W[L, col + k] += sign * nr[k]
            W[L, col + 3 + k] += sign * fr[k]


@nb.njit(**_JIT)
def _aba_core(I, F, th, v, tau, fext, has_fext, W, out):
    nl = v.shape[0] - 5
    _kin(I, F, th, v, W, nl, True)
    tmp = W[0, _UD:_UD + 6]         # scratch (columns the serial kernels do not use otherwise)
    for i in range(nl):
        m = F[i, _F_M]
        if m > 0.0:
            for r in range(3):
                for c in range(3):
                    W[i, _IA + 6 * r + c] = W[i, _IN + 3 * r + c]
                    W[i, _IA + 6 * (r + 3) + c + 3] = m if r == c else 0.0
            hx = W[i, _H]
            hy = W[i, _H + 1]
            hz = W[i, _H + 2]
            # upper right = skew(h), lower left = skew(h)^T
            W[i, _IA + 3] = 0.0
            W[i, _IA + 4] = -hz
            W[i, _IA + 5] = hy
            W[i, _IA + 9] = hz
            W[i, _IA + 10] = 0.0
            W[i, _IA + 11] = -hx
            W[i, _IA + 15] = -hy
            W[i, _IA + 16] = hx
            W[i, _IA + 17] = 0.0
            for r in range(3):
                for c in range(3):
                    W[i, _IA + 6 * (r + 3) + c] = W[i, _IA + 6 * c + r + 3]
            _bias_force(W, i, m, tmp)
            for k in range(6):
                W[i, _PA + k] = tmp[k]
        else:
            for k in range(36):
                W[i, _IA + k] = 0.0
            for k in range(6):
                W[i, _PA + k] = 0.0
    if has_fext:
        _add_fext(I, F, fext, W, nl, fext.shape[0], _PA, -1.0)
    # backward pass
    for i in range(nl - 1, 0, -1):
        lam = I[i, 0]
        D = 0.0
        sp = 0.0
        for r in range(6):
            s = 0.0
            for c in range(6):
                s += W[i, _IA + 6 * r + c] * W[i, _S + c]
            W[i, _U + r] = s
            D += W[i, _S + r] * s
            sp += W[i, _S + r] * W[i, _PA + r]
        Dinv = 1.0 / D
        u = tau[5 + i] - sp
        W[i, _DI] = Dinv
        W[i, _UU] = u
        # Ia = IA - U U^T / D ; pa = pA + Ia c + U u / D
        uc = 0.0
        for r in range(6):
            uc += W[i, _U + r] * W[i, _C + r]
        g = (u - uc) * Dinv
        for r in range(6):
            s = 0.0
            for c in range(6):
                s += W[i, _IA + 6 * r + c] * W[i, _C + c]
            W[lam, _PA + r] += W[i, _PA + r] + s + W[i, _U + r] * g
        for r in range(6):
            ur = W[i, _U + r] * Dinv
            for c in range(6):
                W[lam, _IA + 6 * r + c] += W[i, _IA + 6 * r + c] - ur * W[i, _U + c]
    # root: IA0 a0 = [torque; force] - pA0, solved by Cholesky in place
    b = tmp
    for k in range(3):
        b[k] = tau[3 + k] - W[0, _PA + k]
        b[3 + k] = tau[k] - W[0, _PA + 3 + k]
    for j in range(6):
        s = W[0, _IA + 7 * j]
        for k in range(j):
            s -= W[0, _IA + 6 * j + k] ** 2
        d = math.sqrt(s)
        W[0, _IA + 7 * j] = d
        for r in range(j + 1, 6):
            s = W[0, _IA + 6 * r + j]
            for k in range(j):
                s -= W[0, _IA + 6 * r + k] * W[0, _IA + 6 * j + k]
            W[0, _IA + 6 * r + j] = s / d
    for r in range(6):
        s = b[r]
        for k in range(r):
            s -= W[0, _IA + 6 * r + k] * b[k]
        b[r] = s / W[0, _IA + 7 * r]
    for r in range(5, -1, -1):
        s = b[r]
        for k in range(r + 1, 6):
            s -= W[0, _IA + 6 * k + r] * b[k]
        b[r] = s / W[0, _IA + 7 * r]
    for k in range(6):
        W[0, _A + k] = b[k]
    for k in range(3):
        out[k] = b[3 + k]
        out[3 + k] = b[k]
    # forward pass
    for i in range(1, nl):
        lam = I[i, 0]
        ua = 0.0
        for k in range(6):
            ap = W[lam, _A + k] + W[i, _C + k]
            W[i, _A + k] = ap
            ua += W[i, _U + k] * ap
        qdd = (W[i, _UU] - ua) * W[i, _DI]
        out[5 + i] = qdd
        for k in range(6):
            W[i, _A + k] += W[i, _S + k] * qdd


@nb.njit(**_JIT)
def _fd_entry(I, F, q, v, tau, fext, has_fext, W, out):
    nl = I.shape[0] - fext.shape[0]
    if q.ndim != 1 or v.ndim != 1 or tau.ndim != 1:
        raise ValueError("q, v, tau must be 1-D")
    if q.shape[0] != nl + 6 or v.shape[0] != nl + 5 or tau.shape[0] != nl + 5:
        raise ValueError("q, v, tau have the wrong lengths for this tree (nq = 7 + nf, nv = 6 + nf)")
    _aba_core(I, F, q[7:], v, tau, fext, has_fext, W, out)


@nb.njit(**_JIT)
def _rnea_core(I, F, th, v, a, fext, has_fext, W, out):
    nl = v.shape[0] - 5
    _kin(I, F, th, v, W, nl, True)
    for k in range(3):
        W[0, _A + k] = a[3 + k]
        W[0, _A + 3 + k] = a[k]
    for i in range(1, nl):
        lam = I[i, 0]
        qdd = a[5 + i]
        for k in range(6):
            W[i, _A + k] = W[lam, _A + k] + W[i, _S + k] * qdd + W[i, _C + k]
    tmp = np.empty(6)
    tmp2 = np.empty(6)
    for i in range(nl):
        m = F[i, _F_M]
        if m > 0.0:
            x = (W[i, _A], W[i, _A + 1], W[i, _A + 2])
            y = (W[i, _A + 3], W[i, _A + 4], W[i, _A + 5])
            _inertia_apply(W, i, m, x, y, tmp)
            _bias_force(W, i, m, tmp2)
            for k in range(6):
                W[i, _PA + k] = tmp[k] + tmp2[k]
        else:
            for k in range(6):
                W[i, _PA + k] = 0.0
    if has_fext:
        _add_fext(I, F, fext, W, nl, fext.shape[0], _PA, -1.0)
    for i in range(nl - 1, 0, -1):
        lam = I[i, 0]
        s = 0.0
        for k in range(6):
            s += W[i, _S + k] * W[i, _PA + k]
            W[lam, _PA + k] += W[i, _PA + k]
        out[5 + i] = s
    for k in range(3):
        out[k] = W[0, _PA + 3 + k]
        out[3 + k] = W[0, _PA + k]


@nb.njit(**_JIT)
def _crba_core(I, F, th, W, M):
    nl = th.shape[0] + 1
    _kin(I, F, th, th, W, nl, False)
    for i in range(nl):
        m = F[i, _F_M]
        hx = W[i, _H]
        hy = W[i, _H + 1]
        hz = W[i, _H + 2]
        for r in range(3):
            for c in range(3):
                W[i, _IA + 6 * r + c] = W[i, _IN + 3 * r + c]
                W[i, _IA + 6 * (r + 3) + c + 3] = m if r == c else 0.0
        W[i, _IA + 3] = 0.0
        W[i, _IA + 4] = -hz
        W[i, _IA + 5] = hy
        W[i, _IA + 9] = hz
        W[i, _IA + 10] = 0.0
        W[i, _IA + 11] = -hx
        W[i, _IA + 15] = -hy
        W[i, _IA + 16] = hx
        W[i, _IA + 17] = 0.0
        for r in range(3):
            for c in range(3):
                W[i, _IA + 6 * (r + 3) + c] = W[i, _IA + 6 * c + r + 3]
    for i in range(nl - 1, 0, -1):
        lam = I[i, 0]
        for k in range(36):
            W[lam, _IA + k] += W[i, _IA + k]
    # root block, reordered to [lin, ang]
    for r in range(3):
        for c in range(3):
            M[r, c] = W[0, _IA + 6 * (r + 3) + c + 3]
            M[r, 3 + c] = W[0, _IA + 6 * (r + 3) + c]
            M[3 + r, c] = W[0, _IA + 6 * r + c + 3]
            M[3 + r, 3 + c] = W[0, _IA + 6 * r + c]
    Fv = np.empty(6)
    for i in range(1, nl):
        for r in range(6):
            s = 0.0
            for c in range(6):
                s += W[i, _IA + 6 * r + c] * W[i, _S + c]
            Fv[r] = s
        d = 5 + i
        s = 0.0
        for k in range(6):
            s += W[i, _S + k] * Fv[k]
        M[d, d] = s
        j = I[i, 0]
        while j > 0:
            s = 0.0
            for k in range(6):
                s += W[j, _S + k] * Fv[k]
            M[d, 5 + j] = s
            M[5 + j, d] = s
            j = I[j, 0]
        for k in range(3):
            M[k, d] = Fv[3 + k]
            M[d, k] = Fv[3 + k]
            M[3 + k, d] = Fv[k]
            M[d, 3 + k] = Fv[k]


@nb.njit(**_JIT)
def _energy_momentum_core(I, F, th, v, W, out):
    """out = [kinetic energy, spring energy, h_ang (3, about root origin), h_lin (3)], root axes."""
    nl = v.shape[0] - 5
    _kin(I, F, th, v, W, nl, True)
    tmp = np.empty(6)
    ke = 0.0
    for k in range(6):
        out[2 + k] = 0.0
    for i in range(nl):
        m = F[i, _F_M]
        if m > 0.0:
            x = (W[i, _V], W[i, _V + 1], W[i, _V + 2])
            y = (W[i, _V + 3], W[i, _V + 4], W[i, _V + 5])
            _inertia_apply(W, i, m, x, y, tmp)
            for k in range(6):
                ke += W[i, _V + k] * tmp[k]
                out[2 + k] += tmp[k]
    pe = 0.0
    for i in range(1, nl):
        pe += 0.5 * F[i, _F_K] * th[i - 1] * th[i - 1]
    out[0] = 0.5 * ke
    out[1] = pe


@nb.njit(**_JIT)
def _fk_core(I, F, q, v, with_vel, W, Rout, pout, twist):
    nl = q.shape[0] - 6
    nb_ = Rout.shape[0]
    th = q[7:]
    _kin(I, F, th, v, W, nl, with_vel)
    w0 = q[3]
    x = q[4]
    y = q[5]
    z = q[6]
    n = math.sqrt(w0 * w0 + x * x + y * y + z * z)
    w0 /= n
    x /= n
    y /= n
    z /= n
    R0 = np.empty((3, 3))
    R0[0, 0] = 1 - 2 * (y * y + z * z)
    R0[0, 1] = 2 * (x * y - w0 * z)
    R0[0, 2] = 2 * (x * z + w0 * y)
    R0[1, 0] = 2 * (x * y + w0 * z)
    R0[1, 1] = 1 - 2 * (x * x + z * z)
    R0[1, 2] = 2 * (y * z - w0 * x)
    R0[2, 0] = 2 * (x * z - w0 * y)
    R0[2, 1] = 2 * (y * z + w0 * x)
    R0[2, 2] = 1 - 2 * (x * x + y * y)
    Rrb = np.empty((3, 3))
    prb = np.empty(3)
    w = np.empty(3)
    u = np.empty(3)
    for b in range(nb_):
        L = I[nl + b, 0]
        for r in range(3):
            acc = W[L, _P + r]
            for k in range(3):
                acc += W[L, _R + 3 * r + k] * F[nl + b, _F_P0 + k]
            prb[r] = acc
            for c in range(3):
                s = 0.0
                for k in range(3):
                    s += W[L, _R + 3 * r + k] * F[nl + b, _F_R0 + 3 * k + c]
                Rrb[r, c] = s
        for r in range(3):
            acc = q[r]
            for k in range(3):
                acc += R0[r, k] * prb[k]
            pout[b, r] = acc
            for c in range(3):
                s = 0.0
                for k in range(3):
                    s += R0[r, k] * Rrb[k, c]
                Rout[b, r, c] = s
        if with_vel:
            for k in range(3):
                w[k] = W[L, _V + k]
            # velocity of the body origin = v_O + w x p
            u[0] = W[L, _V + 3] + w[1] * prb[2] - w[2] * prb[1]
            u[1] = W[L, _V + 4] + w[2] * prb[0] - w[0] * prb[2]
            u[2] = W[L, _V + 5] + w[0] * prb[1] - w[1] * prb[0]
            for c in range(3):
                su = 0.0
                sw = 0.0
                for k in range(3):
                    su += Rrb[k, c] * u[k]
                    sw += Rrb[k, c] * w[k]
                twist[b, c] = su
                twist[b, 3 + c] = sw


# ---- SO(3) helpers (allocation-free versions of rotations.exp_so3 / dexpinv_so3) -------------
@nb.njit(**_JIT)
def _exp_so3_into(px, py, pz, E):
    """E = rotations.exp_so3([px, py, pz]) (same formula, same small-angle branch)."""
    th2 = px * px + py * py + pz * pz
    if th2 < 1e-12:
        a = 1.0
        b = 0.5
    else:
        th = math.sqrt(th2)
        a = math.sin(th) / th
        b = (1.0 - math.cos(th)) / th2
    # I + a K + b K K,  K K = p p^T - th2 I
    E[0, 0] = 1.0 + b * (px * px - th2)
    E[1, 1] = 1.0 + b * (py * py - th2)
    E[2, 2] = 1.0 + b * (pz * pz - th2)
    E[0, 1] = -a * pz + b * px * py
    E[1, 0] = a * pz + b * px * py
    E[0, 2] = a * py + b * px * pz
    E[2, 0] = -a * py + b * px * pz
    E[1, 2] = -a * px + b * py * pz
    E[2, 1] = a * px + b * py * pz


@nb.njit(**_JIT)
def _dexpinv_into(px, py, pz, wx, wy, wz, out, o):
    """out[o:o+3] = rotations.dexpinv_so3([px,py,pz], [wx,wy,wz])."""
    th2 = px * px + py * py + pz * pz
    cx = py * wz - pz * wy
    cy = pz * wx - px * wz
    cz = px * wy - py * wx
    if th2 < 1e-8:
        coef = 1.0 / 12.0 + th2 / 720.0
    else:
        th = math.sqrt(th2)
        coef = (1.0 - 0.5 * th / math.tan(0.5 * th)) / th2
    out[o] = wx + 0.5 * cx + coef * (py * cz - pz * cy)
    out[o + 1] = wy + 0.5 * cy + coef * (pz * cx - px * cz)
    out[o + 2] = wz + 0.5 * cz + coef * (px * cy - py * cx)


@nb.njit(**_JIT)
def _quat_to_R(q, R):
    w0 = q[3]
    x = q[4]
    y = q[5]
    z = q[6]
    n2 = w0 * w0 + x * x + y * y + z * z
    s = 2.0 / n2
    R[0, 0] = 1 - s * (y * y + z * z)
    R[0, 1] = s * (x * y - w0 * z)
    R[0, 2] = s * (x * z + w0 * y)
    R[1, 0] = s * (x * y + w0 * z)
    R[1, 1] = 1 - s * (x * x + z * z)
    R[1, 2] = s * (y * z - w0 * x)
    R[2, 0] = s * (x * z - w0 * y)
    R[2, 1] = s * (y * z + w0 * x)
    R[2, 2] = 1 - s * (x * x + y * y)


@nb.njit(**_JIT)
def _step_core(I, F, q, v, h, taus, fexts, has_fext, W, Z, qout, vout):
    """One RKMK4 step (classical RK4 tableau; root attitude on SO(3) via dexpinv).

    Scratch rows of Z (16, max(nv, 12)): 0-3 stage accelerations, 4-7 stage velocities, 8 stage
    velocity, 9 stage angles, 10 stage tau, 11 stage phi, 12-13 K_phi / K_r (4 x 3 each)."""
    nv = v.shape[0]
    nf = nv - 6
    S3 = np.empty((3, 3, 3))        # one allocation per step: R0, exp(phi), R0 exp(phi)
    R0 = S3[0]
    E = S3[1]
    Rs = S3[2]
    _quat_to_R(q, R0)
    for st in range(4):
        if st == 0:
            c = 0.0
        elif st == 3:
            c = h
        else:
            c = 0.5 * h
        li = 0 if st == 0 else (2 if st == 3 else 1)
        # stage state
        for k in range(nv):
            Z[8, k] = v[k] + (c * Z[st - 1, k] if st > 0 else 0.0)
        for k in range(nf):
            Z[9, k] = q[7 + k] + (c * Z[4 + st - 1, 6 + k] if st > 0 else 0.0)
        for k in range(3):
            Z[11, k] = c * Z[12, 3 * (st - 1) + k] if st > 0 else 0.0
        # stage loads incl. springs and dampers
        for k in range(6):
            Z[10, k] = taus[li, k]
        for k in range(nf):
            Z[10, 6 + k] = taus[li, 6 + k] - F[1 + k, _F_K] * Z[9, k] - F[1 + k, _F_D] * Z[8, 6 + k]
        _aba_core(I, F, Z[9, :nf], Z[8, :nv], Z[10, :nv], fexts[li], has_fext, W, Z[st, :nv])
        for k in range(nv):
            Z[4 + st, k] = Z[8, k]
        # K_phi = dexpinv(phi, omega) ; K_r = R0 exp(phi) v_lin
        px = Z[11, 0]
        py = Z[11, 1]
        pz = Z[11, 2]
        _dexpinv_into(px, py, pz, Z[8, 3], Z[8, 4], Z[8, 5], Z[12], 3 * st)
        _exp_so3_into(px, py, pz, E)
        for r in range(3):
            for cc in range(3):
                Rs[r, cc] = R0[r, 0] * E[0, cc] + R0[r, 1] * E[1, cc] + R0[r, 2] * E[2, cc]
        for r in range(3):
            Z[13, 3 * st + r] = Rs[r, 0] * Z[8, 0] + Rs[r, 1] * Z[8, 1] + Rs[r, 2] * Z[8, 2]
    h6 = h / 6.0
    for k in range(nv):
        vout[k] = v[k] + h6 * (Z[0, k] + 2.0 * Z[1, k] + 2.0 * Z[2, k] + Z[3, k])
    for k in range(nf):
        qout[7 + k] = q[7 + k] + h6 * (Z[4, 6 + k] + 2.0 * Z[5, 6 + k] + 2.0 * Z[6, 6 + k] + Z[7, 6 + k])
    for k in range(3):
        qout[k] = q[k] + h6 * (Z[13, k] + 2.0 * Z[13, 3 + k] + 2.0 * Z[13, 6 + k] + Z[13, 9 + k])
    px = h6 * (Z[12, 0] + 2.0 * Z[12, 3] + 2.0 * Z[12, 6] + Z[12, 9])
    py = h6 * (Z[12, 1] + 2.0 * Z[12, 4] + 2.0 * Z[12, 7] + Z[12, 10])
    pz = h6 * (Z[12, 2] + 2.0 * Z[12, 5] + 2.0 * Z[12, 8] + Z[12, 11])
    # quat_new = quat0 * rotvec_to_quat(phi)  (rotations.rotvec_to_quat formula)
    th = math.sqrt(px * px + py * py + pz * pz)
    if th < 1e-12:
        dw = 1.0
        s = 0.5
    else:
        dw = math.cos(0.5 * th)
        s = math.sin(0.5 * th) / th
    bw = dw
    bx = s * px
    by = s * py
    bz = s * pz
    aw = q[3]
    ax_ = q[4]
    ay = q[5]
    az = q[6]
    nw = aw * bw - ax_ * bx - ay * by - az * bz
    nx = aw * bx + ax_ * bw + ay * bz - az * by
    ny = aw * by - ax_ * bz + ay * bw + az * bx
    nz = aw * bz + ax_ * by - ay * bx + az * bw
    n = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    qout[3] = nw / n
    qout[4] = nx / n
    qout[5] = ny / n
    qout[6] = nz / n


@nb.njit(**_JIT)
def _step_entry(I, F, q, v, h, taus, fexts, has_fext, W, Z, qout, vout):
    nbod = fexts.shape[1]
    nl = I.shape[0] - nbod
    if q.ndim != 1 or v.ndim != 1 or q.shape[0] != nl + 6 or v.shape[0] != nl + 5:
        raise ValueError("q, v have the wrong shapes for this tree (nq = 7 + nf, nv = 6 + nf)")
    if taus.ndim != 2 or taus.shape[0] != 3 or taus.shape[1] != nl + 5:
        raise ValueError("tau_stages must have shape (3, nv)")
    if fexts.ndim != 3 or fexts.shape[0] != 3 or fexts.shape[2] != 6:
        raise ValueError("f_ext_stages must have shape (3, nbodies, 6)")
    _step_core(I, F, q, v, h, taus, fexts, has_fext, W, Z, qout, vout)


@nb.njit(**_JIT)
def _integrate_free(I, F, q0, v0, h, n, W, Z, Q, V):
    """n RKMK4 steps with no applied loads (springs and dampers only)."""
    nv = v0.shape[0]
    nb_ = I.shape[0] - (nv - 5)
    taus = np.zeros((3, nv))
    fexts = np.zeros((3, nb_, 6))
    Q[0] = q0
    V[0] = v0
    for s in range(n):
        _step_core(I, F, Q[s], V[s], h, taus, fexts, False, W, Z, Q[s + 1], V[s + 1])


# ---- batched ABA: structure-of-arrays over blocks of states, SIMD across states -------------
def _split_pio2():
    """pi/2 = PIO2_HI + PIO2_LO with PIO2_HI carrying 33 significant bits (k * PIO2_HI exact)."""
    import struct
    from decimal import Decimal, getcontext
    getcontext().prec = 60
    pio2 = Decimal("3.14159265358979323846264338327950288419716939937510") / 2
    bits = struct.unpack("<Q", struct.pack("<d", float(pio2)))[0] & ~((1 << 20) - 1)
    hi = struct.unpack("<d", struct.pack("<Q", bits))[0]
    return hi, float(pio2 - Decimal(hi)), float(1 / pio2)


_PIO2_HI, _PIO2_LO, _TWO_OVER_PI = _split_pio2()
# Taylor coefficients (-1)^k/(2k+1)! and (-1)^k/(2k)!; truncation < 1e-18 on |r| <= pi/4
_S1, _S2, _S3, _S4, _S5, _S6, _S7, _S8 = (
    (-1) ** k / math.factorial(2 * k + 1) for k in range(1, 9))
_C1, _C2, _C3, _C4, _C5, _C6, _C7, _C8, _C9 = (
    (-1) ** k / math.factorial(2 * k) for k in range(1, 10))
_BL = 32  # states per SIMD block
_MIN_BLOCKS_PER_THREAD = 4


@nb.njit(**_JIT)
def _sincos_block(x, c, s):
    """c, s = cos(x), sin(x) elementwise, vectorisable (libm calls are not; no SVML here).

    Cody-Waite reduction by pi/2 and Taylor polynomials on |r| <= pi/4: absolute error
    ~1e-16 for |x| < 1e5; larger arguments fall back to math.cos/sin."""
    big = False
    for j in range(x.shape[0]):
        xx = x[j]
        k = np.floor(xx * _TWO_OVER_PI + 0.5)
        r = (xx - k * _PIO2_HI) - k * _PIO2_LO
        z = r * r
        sp = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * (_S6 + z * (_S7 + z * _S8)))))))
        cp = 1.0 + z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * (_C6 + z * (_C7 + z * (_C8 + z * _C9))))))))
        m = k - 4.0 * np.floor(0.25 * k)
        odd = m == 1.0 or m == 3.0
        sv = cp if odd else sp
        cv = sp if odd else cp
        if m >= 2.0:
            sv = -sv
        if m == 1.0 or m == 2.0:
            cv = -cv
        s[j] = sv
        c[j] = cv
        big = big or abs(xx) > 1e5
    if big:
        for j in range(x.shape[0]):
            if abs(x[j]) > 1e5:
                c[j] = math.cos(x[j])
                s[j] = math.sin(x[j])


@nb.njit(**_JIT)
def _aba_block(I, F, TH, VB, TAUB, FXB, has_fext, WB, CS, SN, OUTB):
    """ABA for a block of _BL states, every array indexed [..., state] (state innermost, so the
    inner loops vectorise). TH (nf, BL), VB/TAUB/OUTB (nv, BL), FXB (nb, 6, BL), WB (nl, NW, BL).
    Articulated inertias keep only their upper triangle (IA[r, c], c >= r)."""
    nv = VB.shape[0]
    nl = nv - 5
    BL = _BL
    W0 = WB[0]
    for k in range(9):
        val = 1.0 if (k == 0 or k == 4 or k == 8) else 0.0
        for s in range(BL):
            W0[_R + k, s] = val
    for k in range(3):
        for s in range(BL):
            W0[_P + k, s] = 0.0
            W0[_V + k, s] = VB[3 + k, s]
            W0[_V + 3 + k, s] = VB[k, s]
    for j in range(nl - 1):
        _sincos_block(TH[j], CS[j], SN[j])
    for i in range(nl):
        Wi = WB[i]
        if i > 0:
            lam = I[i, 0]
            ax = I[i, 1]
            Wl = WB[lam]
            r00 = F[i, _F_R0]
            r01 = F[i, _F_R0 + 1]
            r02 = F[i, _F_R0 + 2]
            r10 = F[i, _F_R0 + 3]
            r11 = F[i, _F_R0 + 4]
            r12 = F[i, _F_R0 + 5]
            r20 = F[i, _F_R0 + 6]
            r21 = F[i, _F_R0 + 7]
            r22 = F[i, _F_R0 + 8]
            b0 = F[i, _F_P0]
            b1 = F[i, _F_P0 + 1]
            b2 = F[i, _F_P0 + 2]
            for r in range(3):
                for s in range(BL):
                    l0 = Wl[_R + 3 * r, s]
                    l1 = Wl[_R + 3 * r + 1, s]
                    l2 = Wl[_R + 3 * r + 2, s]
                    Wi[_R + 3 * r, s] = l0 * r00 + l1 * r10 + l2 * r20
                    Wi[_R + 3 * r + 1, s] = l0 * r01 + l1 * r11 + l2 * r21
                    Wi[_R + 3 * r + 2, s] = l0 * r02 + l1 * r12 + l2 * r22
                    Wi[_P + r, s] = Wl[_P + r, s] + l0 * b0 + l1 * b1 + l2 * b2
            cj = _R + (ax + 1) % 3
            ck = _R + (ax + 2) % 3
            cs = CS[i - 1]
            sn = SN[i - 1]
            for r in range(3):
                for s in range(BL):
                    mj = Wi[cj + 3 * r, s]
                    mk = Wi[ck + 3 * r, s]
                    Wi[cj + 3 * r, s] = mj * cs[s] + mk * sn[s]
                    Wi[ck + 3 * r, s] = mk * cs[s] - mj * sn[s]
            ca = _R + ax
            for s in range(BL):
                sx = Wi[ca, s]
                sy = Wi[ca + 3, s]
                sz = Wi[ca + 6, s]
                px = Wi[_P, s]
                py = Wi[_P + 1, s]
                pz = Wi[_P + 2, s]
                Wi[_S, s] = sx
                Wi[_S + 1, s] = sy
                Wi[_S + 2, s] = sz
                lx = py * sz - pz * sy
                ly = pz * sx - px * sz
                lz = px * sy - py * sx
                Wi[_S + 3, s] = lx
                Wi[_S + 4, s] = ly
                Wi[_S + 5, s] = lz
                qd = VB[5 + i, s]
                wx = Wl[_V, s]
                wy = Wl[_V + 1, s]
                wz = Wl[_V + 2, s]
                ux = Wl[_V + 3, s]
                uy = Wl[_V + 4, s]
                uz = Wl[_V + 5, s]
                ax_ = sx * qd
                ay_ = sy * qd
                az_ = sz * qd
                bx_ = lx * qd
                by_ = ly * qd
                bz_ = lz * qd
                Wi[_V, s] = wx + ax_
                Wi[_V + 1, s] = wy + ay_
                Wi[_V + 2, s] = wz + az_
                Wi[_V + 3, s] = ux + bx_
                Wi[_V + 4, s] = uy + by_
                Wi[_V + 5, s] = uz + bz_
                Wi[_C, s] = wy * az_ - wz * ay_
                Wi[_C + 1, s] = wz * ax_ - wx * az_
                Wi[_C + 2, s] = wx * ay_ - wy * ax_
                Wi[_C + 3, s] = wy * bz_ - wz * by_ + uy * az_ - uz * ay_
                Wi[_C + 4, s] = wz * bx_ - wx * bz_ + uz * ax_ - ux * az_
                Wi[_C + 5, s] = wx * by_ - wy * bx_ + ux * ay_ - uy * ax_
        else:
            for k in range(6):
                for s in range(BL):
                    Wi[_C + k, s] = 0.0
        m = F[i, _F_M]
        if m > 0.0:
            # h_r = R h ; T = R Io (in the IN slots) ; A = T R^T (upper triangle, IA slots)
            h0 = F[i, _F_H]
            h1 = F[i, _F_H + 1]
            h2 = F[i, _F_H + 2]
            o00 = F[i, _F_IO]
            o01 = F[i, _F_IO + 1]
            o02 = F[i, _F_IO + 2]
            o10 = F[i, _F_IO + 3]
            o11 = F[i, _F_IO + 4]
            o12 = F[i, _F_IO + 5]
            o20 = F[i, _F_IO + 6]
            o21 = F[i, _F_IO + 7]
            o22 = F[i, _F_IO + 8]
            for r in range(3):
                for s in range(BL):
                    l0 = Wi[_R + 3 * r, s]
                    l1 = Wi[_R + 3 * r + 1, s]
                    l2 = Wi[_R + 3 * r + 2, s]
                    Wi[_H + r, s] = l0 * h0 + l1 * h1 + l2 * h2
                    Wi[_IN + 3 * r, s] = l0 * o00 + l1 * o10 + l2 * o20
                    Wi[_IN + 3 * r + 1, s] = l0 * o01 + l1 * o11 + l2 * o21
                    Wi[_IN + 3 * r + 2, s] = l0 * o02 + l1 * o12 + l2 * o22
            for r in range(3):
                for s in range(BL):
                    t0 = Wi[_IN + 3 * r, s]
                    t1 = Wi[_IN + 3 * r + 1, s]
                    t2 = Wi[_IN + 3 * r + 2, s]
                    for c in range(r, 3):
                        Wi[_IA + 6 * r + c, s] = t0 * Wi[_R + 3 * c, s] + t1 * Wi[_R + 3 * c + 1, s] + t2 * Wi[_R + 3 * c + 2, s]
            for s in range(BL):
                px = Wi[_P, s]
                py = Wi[_P + 1, s]
                pz = Wi[_P + 2, s]
                hx = Wi[_H, s]
                hy = Wi[_H + 1, s]
                hz = Wi[_H + 2, s]
                dg = m * (px * px + py * py + pz * pz) + 2.0 * (px * hx + py * hy + pz * hz)
                a00 = Wi[_IA + 0, s] - m * px * px - 2.0 * px * hx + dg
                a01 = Wi[_IA + 1, s] - m * px * py - px * hy - hx * py
                a02 = Wi[_IA + 2, s] - m * px * pz - px * hz - hx * pz
                a11 = Wi[_IA + 7, s] - m * py * py - 2.0 * py * hy + dg
                a12 = Wi[_IA + 8, s] - m * py * pz - py * hz - hy * pz
                a22 = Wi[_IA + 14, s] - m * pz * pz - 2.0 * pz * hz + dg
                hx = hx + m * px
                hy = hy + m * py
                hz = hz + m * pz
                # rigid spatial inertia, upper triangle: [[A, skew(h)], [., m 1]]
                Wi[_IA + 0, s] = a00
                Wi[_IA + 1, s] = a01
                Wi[_IA + 2, s] = a02
                Wi[_IA + 7, s] = a11
                Wi[_IA + 8, s] = a12
                Wi[_IA + 14, s] = a22
                Wi[_IA + 3, s] = 0.0
                Wi[_IA + 4, s] = -hz
                Wi[_IA + 5, s] = hy
                Wi[_IA + 9, s] = hz
                Wi[_IA + 10, s] = 0.0
                Wi[_IA + 11, s] = -hx
                Wi[_IA + 15, s] = -hy
                Wi[_IA + 16, s] = hx
                Wi[_IA + 17, s] = 0.0
                Wi[_IA + 21, s] = m
                Wi[_IA + 22, s] = 0.0
                Wi[_IA + 23, s] = 0.0
                Wi[_IA + 28, s] = m
                Wi[_IA + 29, s] = 0.0
                Wi[_IA + 35, s] = m
                # bias force  V x_f (I V)
                w0 = Wi[_V, s]
                w1 = Wi[_V + 1, s]
                w2 = Wi[_V + 2, s]
                u0 = Wi[_V + 3, s]
                u1 = Wi[_V + 4, s]
                u2 = Wi[_V + 5, s]
                n0 = a00 * w0 + a01 * w1 + a02 * w2 + hy * u2 - hz * u1
                n1 = a01 * w0 + a11 * w1 + a12 * w2 + hz * u0 - hx * u2
                n2 = a02 * w0 + a12 * w1 + a22 * w2 + hx * u1 - hy * u0
                f0 = m * u0 - (hy * w2 - hz * w1)
                f1 = m * u1 - (hz * w0 - hx * w2)
                f2 = m * u2 - (hx * w1 - hy * w0)
                Wi[_PA, s] = w1 * n2 - w2 * n1 + u1 * f2 - u2 * f1
                Wi[_PA + 1, s] = w2 * n0 - w0 * n2 + u2 * f0 - u0 * f2
                Wi[_PA + 2, s] = w0 * n1 - w1 * n0 + u0 * f1 - u1 * f0
                Wi[_PA + 3, s] = w1 * f2 - w2 * f1
                Wi[_PA + 4, s] = w2 * f0 - w0 * f2
                Wi[_PA + 5, s] = w0 * f1 - w1 * f0
        else:
            for r in range(6):
                for c in range(r, 6):
                    for s in range(BL):
                        Wi[_IA + 6 * r + c, s] = 0.0
                for s in range(BL):
                    Wi[_PA + r, s] = 0.0
    if has_fext:
        for b in range(FXB.shape[0]):
            L = I[nl + b, 0]
            WL = WB[L]
            fb = FXB[b]
            # R_rb = R_L Rb (use the U slots), p_rb = p_L + R_L pb (the A slots)
            for r in range(3):
                for c in range(3):
                    a0 = F[nl + b, _F_R0 + c]
                    a1 = F[nl + b, _F_R0 + 3 + c]
                    a2 = F[nl + b, _F_R0 + 6 + c]
                    for s in range(BL):
                        WL[_IN + 3 * r + c, s] = WL[_R + 3 * r, s] * a0 + WL[_R + 3 * r + 1, s] * a1 + WL[_R + 3 * r + 2, s] * a2
                b0 = F[nl + b, _F_P0]
                b1 = F[nl + b, _F_P0 + 1]
                b2 = F[nl + b, _F_P0 + 2]
                for s in range(BL):
                    WL[_A + r, s] = WL[_P + r, s] + WL[_R + 3 * r, s] * b0 + WL[_R + 3 * r + 1, s] * b1 + WL[_R + 3 * r + 2, s] * b2
            for s in range(BL):
                fr0 = WL[_IN, s] * fb[0, s] + WL[_IN + 1, s] * fb[1, s] + WL[_IN + 2, s] * fb[2, s]
                fr1 = WL[_IN + 3, s] * fb[0, s] + WL[_IN + 4, s] * fb[1, s] + WL[_IN + 5, s] * fb[2, s]
                fr2 = WL[_IN + 6, s] * fb[0, s] + WL[_IN + 7, s] * fb[1, s] + WL[_IN + 8, s] * fb[2, s]
                nr0 = WL[_IN, s] * fb[3, s] + WL[_IN + 1, s] * fb[4, s] + WL[_IN + 2, s] * fb[5, s]
                nr1 = WL[_IN + 3, s] * fb[3, s] + WL[_IN + 4, s] * fb[4, s] + WL[_IN + 5, s] * fb[5, s]
                nr2 = WL[_IN + 6, s] * fb[3, s] + WL[_IN + 7, s] * fb[4, s] + WL[_IN + 8, s] * fb[5, s]
                px = WL[_A, s]
                py = WL[_A + 1, s]
                pz = WL[_A + 2, s]
                WL[_PA, s] -= nr0 + py * fr2 - pz * fr1
                WL[_PA + 1, s] -= nr1 + pz * fr0 - px * fr2
                WL[_PA + 2, s] -= nr2 + px * fr1 - py * fr0
                WL[_PA + 3, s] -= fr0
                WL[_PA + 4, s] -= fr1
                WL[_PA + 5, s] -= fr2
    # backward pass
    for i in range(nl - 1, 0, -1):
        Wi = WB[i]
        Wl = WB[I[i, 0]]
        for r in range(6):
            k0 = _IA + (6 * r if r <= 0 else r)
            k1 = _IA + (6 * r + 1 if r <= 1 else 6 + r)
            k2 = _IA + (6 * r + 2 if r <= 2 else 12 + r)
            k3 = _IA + (6 * r + 3 if r <= 3 else 18 + r)
            k4 = _IA + (6 * r + 4 if r <= 4 else 24 + r)
            k5 = _IA + 6 * r + 5
            for s in range(BL):
                Wi[_U + r, s] = (Wi[k0, s] * Wi[_S, s] + Wi[k1, s] * Wi[_S + 1, s] + Wi[k2, s] * Wi[_S + 2, s]
                                 + Wi[k3, s] * Wi[_S + 3, s] + Wi[k4, s] * Wi[_S + 4, s] + Wi[k5, s] * Wi[_S + 5, s])
        for s in range(BL):
            D = 0.0
            sp = 0.0
            uc = 0.0
            for k in range(6):
                D += Wi[_S + k, s] * Wi[_U + k, s]
                sp += Wi[_S + k, s] * Wi[_PA + k, s]
                uc += Wi[_U + k, s] * Wi[_C + k, s]
            Dinv = 1.0 / D
            u = TAUB[5 + i, s] - sp
            Wi[_DI, s] = Dinv
            Wi[_UU, s] = u
            Wi[_G, s] = (u - uc) * Dinv
        for r in range(6):
            k0 = _IA + (6 * r if r <= 0 else r)
            k1 = _IA + (6 * r + 1 if r <= 1 else 6 + r)
            k2 = _IA + (6 * r + 2 if r <= 2 else 12 + r)
            k3 = _IA + (6 * r + 3 if r <= 3 else 18 + r)
            k4 = _IA + (6 * r + 4 if r <= 4 else 24 + r)
            k5 = _IA + 6 * r + 5
            for s in range(BL):
                Wl[_PA + r, s] += (Wi[_PA + r, s] + Wi[_U + r, s] * Wi[_G, s]
                                   + Wi[k0, s] * Wi[_C, s] + Wi[k1, s] * Wi[_C + 1, s] + Wi[k2, s] * Wi[_C + 2, s]
                                   + Wi[k3, s] * Wi[_C + 3, s] + Wi[k4, s] * Wi[_C + 4, s] + Wi[k5, s] * Wi[_C + 5, s])
        for r in range(6):
            for s in range(BL):
                Wi[_UD + r, s] = Wi[_U + r, s] * Wi[_DI, s]
            for c in range(r, 6):
                kk = _IA + 6 * r + c
                for s in range(BL):
                    Wl[kk, s] += Wi[kk, s] - Wi[_UD + r, s] * Wi[_U + c, s]
    # root: Cholesky of the 6x6 articulated inertia (upper triangle = L^T), per state
    W0 = WB[0]
    for k in range(3):
        for s in range(BL):
            W0[_A + k, s] = TAUB[3 + k, s] - W0[_PA + k, s]
            W0[_A + 3 + k, s] = TAUB[k, s] - W0[_PA + 3 + k, s]
    for j in range(6):
        jj = _IA + 7 * j
        for k in range(j):
            kj = _IA + 6 * k + j
            for s in range(BL):
                W0[jj, s] -= W0[kj, s] * W0[kj, s]
        for s in range(BL):
            W0[jj, s] = math.sqrt(W0[jj, s])
        for r in range(j + 1, 6):
            jr = _IA + 6 * j + r
            for k in range(j):
                for s in range(BL):
                    W0[jr, s] -= W0[_IA + 6 * k + r, s] * W0[_IA + 6 * k + j, s]
            for s in range(BL):
                W0[jr, s] /= W0[jj, s]
    for r in range(6):
        for k in range(r):
            for s in range(BL):
                W0[_A + r, s] -= W0[_IA + 6 * k + r, s] * W0[_A + k, s]
        for s in range(BL):
            W0[_A + r, s] /= W0[_IA + 7 * r, s]
    for r in range(5, -1, -1):
        for k in range(r + 1, 6):
            for s in range(BL):
                W0[_A + r, s] -= W0[_IA + 6 * r + k, s] * W0[_A + k, s]
        for s in range(BL):
            W0[_A + r, s] /= W0[_IA + 7 * r, s]
    for k in range(3):
        for s in range(BL):
            OUTB[k, s] = W0[_A + 3 + k, s]
            OUTB[3 + k, s] = W0[_A + k, s]
    # forward pass
    for i in range(1, nl):
        Wi = WB[i]
        Wl = WB[I[i, 0]]
        for s in range(BL):
            ua = 0.0
            for k in range(6):
                ua += Wi[_U + k, s] * (Wl[_A + k, s] + Wi[_C + k, s])
            qdd = (Wi[_UU, s] - ua) * Wi[_DI, s]
            OUTB[5 + i, s] = qdd
            for k in range(6):
                Wi[_A + k, s] = Wl[_A + k, s] + Wi[_C + k, s] + Wi[_S + k, s] * qdd


@nb.njit(nogil=True, **_JIT)
def _aba_batch_blocks(I, F, Q, V, TAU, FEXT, has_fext, OUT, blk_lo, blk_hi):
    """Forward dynamics of the states in blocks [blk_lo, blk_hi) of _BL states each (SoA, SIMD).
    Releases the GIL, so that several threads can run disjoint block ranges."""
    B = Q.shape[0]
    nv = V.shape[1]
    nl = nv - 5
    nf = nl - 1
    nbod = FEXT.shape[1]
    BL = _BL
    WB = np.zeros((nl, _NW, BL))
    TH = np.zeros((max(nf, 1), BL))
    CS = np.zeros((max(nf, 1), BL))
    SN = np.zeros((max(nf, 1), BL))
    VB = np.zeros((nv, BL))
    TB = np.zeros((nv, BL))
    FB = np.zeros((nbod, 6, BL))
    OB = np.zeros((nv, BL))
    for blk in range(blk_lo, blk_hi):
        b0 = blk * BL
        n = min(BL, B - b0)
        for s in range(BL):
            src = b0 + (s if s < n else 0)  # pad a partial block with its first state
            for k in range(nf):
                TH[k, s] = Q[src, 7 + k]
            for k in range(nv):
                VB[k, s] = V[src, k]
                TB[k, s] = TAU[src, k]
            if has_fext:
                for b in range(nbod):
                    for k in range(6):
                        FB[b, k, s] = FEXT[src, b, k]
        _aba_block(I, F, TH, VB, TB, FB, has_fext, WB, CS, SN, OB)
        for s in range(n):
            for k in range(nv):
                OUT[b0 + s, k] = OB[k, s]


_POOL = None
_POOL_LOCK = threading.Lock()


def _thread_pool(n):
    """A lazily created pool of worker threads (idle workers block; they do not spin)."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is None or _POOL._max_workers < n:
            old = _POOL
            _POOL = ThreadPoolExecutor(max_workers=n, thread_name_prefix="sadacs-rigid")
            if old is not None:
                old.shutdown(wait=False)
        return _POOL


# --------------------------------------------------------------------------------------------
# Python API
# --------------------------------------------------------------------------------------------
_F64 = np.dtype(np.float64)


def _f64(x):
    """x as a float64 ndarray (no copy when it already is one; any memory layout is accepted)."""
    if type(x) is np.ndarray and x.dtype is _F64:
        return x
    return np.ascontiguousarray(x, dtype=np.float64)


def _check_len(x, n, what):
    if x.shape != (n,):
        raise ValueError(f"{what} must have shape ({n},), got {x.shape}")


def _fext_arg(pt, f_ext):
    if f_ext is None:
        return pt.zero_fext, False
    f = _f64(f_ext)
    if f.shape != (pt.nb, 6):
        raise ValueError(f"f_ext must have shape ({pt.nb}, 6), got {f.shape}")
    return f, True


class Kinematics(NamedTuple):
    R: np.ndarray        # (nb, 3, 3) R_{N<-b}
    r: np.ndarray        # (nb, 3) body origins in N
    twist: np.ndarray | None  # (nb, 6) [v_origin, omega] in body frames (None if v not given)


def forward_kinematics(tree, q, v=None) -> Kinematics:
    """Body rotations ``R_{N<-b}`` (nb, 3, 3), body origins in N (nb, 3) and, if ``v`` is given,
    body twists (nb, 6) ``[velocity of the body origin, angular velocity]`` in body frames."""
    pt = compile_tree(tree)
    q = _f64(q)
    _check_len(q, pt.nq, "q")
    with_vel = v is not None
    vv = _f64(v) if with_vel else np.zeros(pt.nv)
    _check_len(vv, pt.nv, "v")
    R = np.empty((pt.nb, 3, 3))
    r = np.empty((pt.nb, 3))
    tw = np.empty((pt.nb, 6))
    _fk_core(pt.I, pt.F, q, vv, with_vel, pt.work, R, r, tw)
    return Kinematics(R, r, tw if with_vel else None)


def mass_matrix(tree, q) -> np.ndarray:
    """Generalised mass matrix (nv, nv), full and symmetric (composite-rigid-body algorithm)."""
    pt = compile_tree(tree)
    q = _f64(q)
    _check_len(q, pt.nq, "q")
    M = np.zeros((pt.nv, pt.nv))
    _crba_core(pt.I, pt.F, q[7:], pt.work, M)
    return M


def rnea(tree, q, v, a, f_ext=None) -> np.ndarray:
    """Inverse dynamics: ``tau = M(q) a + h(q, v) - J^T f_ext`` (recursive Newton-Euler).
    Springs and dampers are not included (see :func:`passive_torques`)."""
    pt = compile_tree(tree)
    q, v, a = _f64(q), _f64(v), _f64(a)
    _check_len(q, pt.nq, "q")
    _check_len(v, pt.nv, "v")
    _check_len(a, pt.nv, "a")
    fx, has = _fext_arg(pt, f_ext)
    out = np.empty(pt.nv)
    _rnea_core(pt.I, pt.F, q[7:], v, a, fx, has, pt.work, out)
    return out


def nonlinear_effects(tree, q, v, f_ext=None) -> np.ndarray:
    """``rnea(q, v, 0, f_ext)``: velocity-product terms minus the generalised external loads."""
    pt = compile_tree(tree)
    return rnea(pt, q, v, np.zeros(pt.nv), f_ext)


def passive_torques(tree, q, v) -> np.ndarray:
    """Spring and damper generalised forces (nv,): zero on the root, ``-k theta - c theta_dot``
    on the free gimbal axes."""
    pt = compile_tree(tree)
    q, v = _f64(q), _f64(v)
    _check_len(q, pt.nq, "q")
    _check_len(v, pt.nv, "v")
    out = np.zeros(pt.nv)
    out[6:] = -pt.F[1:pt.nl, _F_K] * q[7:] - pt.F[1:pt.nl, _F_D] * v[6:]
    return out


def forward_dynamics(tree, q, v, tau, f_ext=None) -> np.ndarray:
    """Generalised acceleration ``a = dv/dt`` (nv,) by the articulated-body algorithm.

    ``tau`` must already contain any spring/damper torques (:func:`passive_torques`).  Pass a
    :class:`PackedTree` (from :func:`compile_tree`) and float64 arrays for the fastest call; no
    gimbal-lock check is made here (see :func:`check_regular`)."""
    pt = tree if type(tree) is PackedTree else compile_tree(tree)
    # (the lengths are checked inside the compiled entry)
    if type(q) is not np.ndarray or q.dtype is not _F64:
        q = _f64(q)
    if type(v) is not np.ndarray or v.dtype is not _F64:
        v = _f64(v)
    if type(tau) is not np.ndarray or tau.dtype is not _F64:
        tau = _f64(tau)
    out = np.empty(pt.nv)
    if f_ext is None:
        _fd_entry(pt.I, pt.F, q, v, tau, pt.zero_fext, False, pt.work, out)
    else:
        _fd_entry(pt.I, pt.F, q, v, tau, _fext_arg(pt, f_ext)[0], True, pt.work, out)
    return out


def forward_dynamics_batch(tree, Q, V, TAU, F_EXT=None, n_threads=None) -> np.ndarray:
    """Forward dynamics of B independent states: Q (B, nq), V (B, nv), TAU (B, nv) [, F_EXT
    (B, nb, 6)] -> (B, nv).

    The states are processed in blocks of ``_BL`` (32) in structure-of-arrays layout so that the
    ABA vectorises across states (SIMD, including a polynomial sincos, since libm calls do not
    vectorise).  The compiled block loop releases the GIL; the blocks are split among
    ``n_threads`` threads (default ``os.cpu_count()``, at most one per 4 blocks): this thread
    plus a small pool of worker threads.  A thread pool is used rather than numba ``prange``
    because the OpenMP layer's spin-waiting workers slow down everything else in the process
    (e.g. the single-threaded integrator) on a loaded machine; idle pool threads just block.
    Same results as :func:`forward_dynamics` to round-off."""
    pt = compile_tree(tree)
    Q, V, TAU = _f64(Q), _f64(V), _f64(TAU)
    B = Q.shape[0]
    if Q.shape != (B, pt.nq) or V.shape != (B, pt.nv) or TAU.shape != (B, pt.nv):
        raise ValueError(f"Q, V, TAU must be (B, {pt.nq}), (B, {pt.nv}), (B, {pt.nv})")
    if F_EXT is None:
        FX, has = pt.zero_fext[None], False
    else:
        FX, has = _f64(F_EXT), True
        if FX.shape != (B, pt.nb, 6):
            raise ValueError(f"F_EXT must be (B, {pt.nb}, 6)")
    out = np.empty((B, pt.nv))
    nblk = (B + _BL - 1) // _BL
    nt = (os.cpu_count() or 1) if n_threads is None else int(n_threads)
    nt = max(1, min(nt, nblk // _MIN_BLOCKS_PER_THREAD))
    if nt == 1:
        _aba_batch_blocks(pt.I, pt.F, Q, V, TAU, FX, has, out, 0, nblk)
        return out
    bounds = [(c * nblk // nt, (c + 1) * nblk // nt) for c in range(nt)]
    pool = _thread_pool(nt - 1)
    futs = [pool.submit(_aba_batch_blocks, pt.I, pt.F, Q, V, TAU, FX, has, out, lo, hi) for lo, hi in bounds[1:]]
    _aba_batch_blocks(pt.I, pt.F, Q, V, TAU, FX, has, out, *bounds[0])  # this thread takes chunk 0
    for f in futs:
        f.result()
    return out


def _energy_momentum(pt, q, v):
    q, v = _f64(q), _f64(v)
    _check_len(q, pt.nq, "q")
    _check_len(v, pt.nv, "v")
    out = np.empty(8)
    _energy_momentum_core(pt.I, pt.F, q[7:], v, pt.work, out)
    return q, out


def energy(tree, q, v) -> float:
    """Kinetic energy plus spring potential ``sum 0.5 k theta^2`` (J)."""
    pt = compile_tree(tree)
    _, out = _energy_momentum(pt, q, v)
    return float(out[0] + out[1])


def momentum(tree, q, v) -> tuple[np.ndarray, np.ndarray]:
    """(linear momentum (3), angular momentum about the N origin (3)), both in N components."""
    return energy_momentum(tree, q, v)[2:]


def energy_momentum(tree, q, v) -> tuple[float, float, np.ndarray, np.ndarray]:
    """(kinetic energy J, spring energy J, linear momentum (3), angular momentum about the N
    origin (3)) from one pass of the kernel; momenta in N components. ``tree`` may be packed."""
    pt = compile_tree(tree)
    q, out = _energy_momentum(pt, q, v)
    R = rotations.quat_to_matrix(q[3:7])
    p = R @ out[5:8]
    L = R @ out[2:5] + np.cross(q[:3], p)
    return float(out[0]), float(out[1]), p, L


def check_regular(tree, q, tol: float = 1e-3) -> None:
    """Raise ValueError (via :func:`gimbal.check_regular`) if any gimbal is near gimbal lock."""
    pt = compile_tree(tree)
    q = _f64(q)
    k = 0
    for j, jt in enumerate(pt.tree.joints):
        free = np.asarray(jt.free, dtype=bool)
        ang = np.asarray(jt.locked_angles, dtype=float).copy()
        nfj = int(free.sum())
        ang[free] = q[7 + k:7 + k + nfj]
        k += nfj
        if nfj:
            gimbal.check_regular(jt.name, jt.sequence, ang, free, tol)


def step_rk4(tree, q, v, h, tau_stages=None, f_ext_stages=None) -> tuple[np.ndarray, np.ndarray]:
    """One Runge-Kutta-Munthe-Kaas step of order 4 (classical RK4 tableau).

    ``tau_stages`` (3, nv) and ``f_ext_stages`` (3, nb, 6) are the applied loads at t, t+h/2,
    t+h (None = zero). Spring/damper torques are evaluated inside every stage from the stage
    state.  Position, angles and velocities are ordinary RK4; the attitude is
    ``R0 exp(phi)`` with ``phi' = dexpinv_so3(phi, omega)`` integrated by the same tableau, so
    it is 4th order and exactly on SO(3) (unit quaternion). Returns (q_new, v_new)."""
    pt = tree if type(tree) is PackedTree else compile_tree(tree)
    if type(q) is not np.ndarray or q.dtype is not _F64:
        q = _f64(q)
    if type(v) is not np.ndarray or v.dtype is not _F64:
        v = _f64(v)
    if tau_stages is None:
        taus = pt.zero_taus
    elif type(tau_stages) is not np.ndarray or tau_stages.dtype is not _F64:
        taus = _f64(tau_stages)
    else:
        taus = tau_stages
    if f_ext_stages is None:
        fx, has = pt.zero_fext3, False
    else:
        fx, has = _f64(f_ext_stages), True
    qn = np.empty(pt.nq)
    vn = np.empty(pt.nv)
    _step_entry(pt.I, pt.F, q, v, float(h), taus, fx, has, pt.work, pt.scratch, qn, vn)
    return qn, vn


def integrate(tree, q0, v0, h, n_steps, tau_fn=None):
    """Integrate ``n_steps`` RKMK4 steps of size ``h`` from (q0, v0).

    ``tau_fn(t) -> tau (nv,)`` or ``(tau, f_ext)`` gives the applied loads as functions of time
    (sampled at t, t+h/2, t+h of every step); None means no applied loads (a fully compiled
    loop). Springs and dampers are always included. Returns (t (n+1,), Q (n+1, nq), V (n+1, nv)).
    """
    pt = compile_tree(tree)
    q0, v0 = _f64(q0), _f64(v0)
    _check_len(q0, pt.nq, "q0")
    _check_len(v0, pt.nv, "v0")
    n = int(n_steps)
    h = float(h)
    t = h * np.arange(n + 1)
    Q = np.empty((n + 1, pt.nq))
    V = np.empty((n + 1, pt.nv))
    if tau_fn is None:
        _integrate_free(pt.I, pt.F, q0, v0, h, n, pt.work, pt.scratch, Q, V)
        return t, Q, V
    Q[0], V[0] = q0, v0
    taus = np.empty((3, pt.nv))
    fx = np.zeros((3, pt.nb, 6))
    for s in range(n):
        has = False
        for k, tk in enumerate((t[s], t[s] + 0.5 * h, t[s] + h)):
            r = tau_fn(tk)
            if isinstance(r, tuple):
                taus[k] = r[0]
                if r[1] is None:
                    fx[k] = 0.0
                else:
                    fx[k] = r[1]
                    has = True
            else:
                taus[k] = r
                fx[k] = 0.0
        _step_core(pt.I, pt.F, Q[s], V[s], h, taus, fx, has, pt.work, pt.scratch, Q[s + 1], V[s + 1])
    return t, Q, V
