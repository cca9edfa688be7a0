"""The rigid tree's model: bodies, gimbal joints, the tree, and its packed form (constant
arrays the kernels read; the Pinocchio split of a constant model and a scratch data object:
``PackedTree.I``/``F`` are the model, ``work``/``scratch`` the data). See :mod:`sadacs.rigid`."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import gimbal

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

    def with_own_scratch(self) -> "PackedTree":
        """The same constant model (tree, I, F, index tables shared) with its own scratch and
        zero arrays: what a second user of one tree needs instead of packing it again."""
        pt = PackedTree()
        for k in self.__slots__:
            setattr(pt, k, getattr(self, k))
        pt.work = np.zeros_like(self.work)
        pt.scratch = np.zeros_like(self.scratch)
        pt.zero_fext = np.zeros_like(self.zero_fext)
        pt.zero_fext3 = np.zeros_like(self.zero_fext3)
        pt.zero_taus = np.zeros_like(self.zero_taus)
        return pt


_I3 = np.eye(3)


def _close(a, b, atol: float) -> bool:
    """``np.allclose(a, b, atol=atol)`` (rtol 1e-5) for finite arrays, without its overhead (it
    cost a third of packing a tree: 10 calls of ~50 us for a four-body tree)."""
    return bool((np.abs(a - b) <= atol + 1e-5 * np.abs(b)).all())


def _det3(M) -> float:
    (a, b, c), (d, e, f), (g, h, i) = M.tolist()
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)


def _check_rotation(R, what):
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not _close(R.T @ R, _I3, 1e-9) or _det3(R) < 0:
        raise ValueError(f"{what} must be a proper rotation matrix (3, 3)")
    return R


def _positive_definite3(S) -> bool:
    """A symmetric 3 x 3 matrix is positive definite iff its leading principal minors are
    positive (Sylvester's criterion)."""
    (a, b, _), (_, e, _) = S.tolist()[:2]
    return a > 0 and a * e - b * b > 0 and _det3(S) > 0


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
        if not _close(I3, I3.T, 1e-12 * max(1.0, np.abs(I3).max())) or not _positive_definite3(I3):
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
