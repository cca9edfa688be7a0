"""The rigid motion's velocity-product inertial loads on the flexible model
(``solver.inertial_loads``; off by default: the paper omits them).

The paper (p. 88-94) drops "accelerations due to products of the angular rates with themselves
(centrifugal and gyroscopic effects)" from the flexible equations: its FB is driven by the
applied loads only. The rigid tree knows those accelerations. Every point x of body b (component
axes, about the body origin) of the undeformed rigid tree accelerates as

    a(x) = a_O + alpha x x + w x (w x x)

and the part of (a_O, alpha) linear in the generalised accelerations is a motion of the
mechanism (a zero-frequency mode of the merged model, mass-orthogonal to every flexible mode,
so it loads none: exactly at the merge angles; between mode updates the modes are those of a
configuration up to one threshold away, and a leak of order (angle change) x (generalised
accelerations) remains, as for every load the FB sees). What remains, the field at zero
generalised accelerations (``J_dot q_dot``),
is held by internal forces that deform the structure: for each body the twelve numbers

    w_b = [a_O (3) | alpha (3) | (w w' - |w|^2 I) as six coefficients of the symmetric fields]

(body axes) with the loads ``-accel_loads_b @ w_b`` on its coordinates
(``ReducedComponent.accel_loads``). They enter the plant as inputs (``plant.InputLayout.inertial``)
that only the flexible model reads: the modal forces, eq 23's quasi-static residual, the mode
updates' equilibrium. The rigid solver has them already. Left out still: the Coriolis and
centrifugal terms of the deformation itself (first order in it: ``2 w x u_dot``, the
softening ``w x (w x u)``), geometric stiffening, and the deformation's effect on the rigid
motion (the rigid tree has the undeformed bodies' mass properties).

The loads act through each body's component modes: a Craig-Bampton model that keeps no
stretching shape (a beam whose fixed-interface modes are all bending and torsion) carries no
stretch, and eq 23 does not make up for component modes that were never kept. A delivered
Craig-Bampton model has no nodes: only its rigid columns are known, and its centrifugal field
``w x (w x x)`` is dropped (a run warns). :func:`inertial_coverage` measures the first, per
spin axis, in ``sadacs modes``.

The velocity-product accelerations are the rigid kernels' ``C = V_parent x_m (S q_dot)`` terms
summed from the root (whose own is zero: the root's body-frame twist held constant), in the
root frame's Plücker coordinates; a point's classical acceleration is then
``a_lin + alpha x p + w x (u + w x p)``.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from .jitcache import stamp_dependencies as _stamp_dependencies
from .rigid.kernels import _kin, body_pose_in_root
from .rigid.model import _C, _V

_JIT = dict(cache=True, error_model="numpy")

#: inputs per body
N_FIELD = 12


@nb.njit(inline="always", **_JIT)
def _fields_into(I, F, W, nl, rows, avp, R, p, wb, u, c0):
    """Write the velocity-product fields ``w_b`` (module docstring) of the bodies at rigid rows
    ``rows`` into ``u[c0 + 12 j : c0 + 12 (j + 1)]``, from the link kinematics with velocities in
    W (:func:`sadacs.rigid.kernels._kin`). Scratch: ``avp`` (nl, 6), the links' [alpha, a_lin];
    R (3, 3), p (3), wb (3)."""
    for k in range(6):
        avp[0, k] = 0.0
    for i in range(1, nl):
        lam = I[i, 0]
        for k in range(6):
            avp[i, k] = avp[lam, k] + W[i, _C + k]
    for j in range(rows.shape[0]):
        b = rows[j]
        L = I[nl + b, 0]
        body_pose_in_root(I, F, W, nl, b, R, p)        # R = R_L R0, p = p_L + R_L p0
        wx, wy, wz = W[L, _V], W[L, _V + 1], W[L, _V + 2]
        al0, al1, al2 = avp[L, 0], avp[L, 1], avp[L, 2]
        # velocity of the body origin, then its velocity-product acceleration
        vx = W[L, _V + 3] + wy * p[2] - wz * p[1]
        vy = W[L, _V + 4] + wz * p[0] - wx * p[2]
        vz = W[L, _V + 5] + wx * p[1] - wy * p[0]
        ax = avp[L, 3] + al1 * p[2] - al2 * p[1] + wy * vz - wz * vy
        ay = avp[L, 4] + al2 * p[0] - al0 * p[2] + wz * vx - wx * vz
        az = avp[L, 5] + al0 * p[1] - al1 * p[0] + wx * vy - wy * vx
        o = c0 + 12 * j
        for c in range(3):
            u[o + c] = R[0, c] * ax + R[1, c] * ay + R[2, c] * az
            u[o + 3 + c] = R[0, c] * al0 + R[1, c] * al1 + R[2, c] * al2
            wb[c] = R[0, c] * wx + R[1, c] * wy + R[2, c] * wz
        ww = wb[0] * wb[0] + wb[1] * wb[1] + wb[2] * wb[2]
        u[o + 6] = wb[0] * wb[0] - ww
        u[o + 7] = wb[1] * wb[1] - ww
        u[o + 8] = wb[2] * wb[2] - ww
        u[o + 9] = wb[0] * wb[1]
        u[o + 10] = wb[0] * wb[2]
        u[o + 11] = wb[1] * wb[2]


@nb.njit(**_JIT)
def fields_at(I, F, W, nl, q, v, rows, u, c0):
    """The fields at the state (q, v) (computes the link kinematics into W first)."""
    _kin(I, F, q[7:], v, W, nl, True)
    _fields_into(I, F, W, nl, rows, np.empty((nl, 6)), np.empty((3, 3)), np.empty(3), np.empty(3), u, c0)


def spin_field(axis) -> np.ndarray:
    """The 12 field coefficients of a unit spin about ``axis`` (body axes): ``w w' - I``."""
    e = np.asarray(axis, float) / np.linalg.norm(axis)
    A = np.outer(e, e) - np.eye(3)
    w = np.zeros(N_FIELD)
    w[6:] = [A[0, 0], A[1, 1], A[2, 2], A[0, 1], A[0, 2], A[1, 2]]
    return w


def inertial_coverage(comp, w) -> float:
    """The share (0..1) of the static interior response to the field ``w`` (12 coefficients) that
    the component's kept fixed-interface modes carry, in compliance (energy); nan without the
    integrals (rigid and delivered components)."""
    st = getattr(comp, "accel_static", None)
    if st is None:
        return float("nan")
    full = float(w @ st[0] @ w)
    return float(w @ st[1] @ w) / full if full > 0 else 1.0


def inertial_warnings(system) -> list[str]:
    """What ``solver.inertial_loads`` cannot load in this system: delivered Craig-Bampton bodies
    (no nodes: their centrifugal field is dropped). Which spins a body's kept modes can follow is
    ``sadacs modes``' business (:func:`inertial_coverage` per axis): a slender body's bending
    modes carry none of its stretch, 1e-4 of its bending compliance under a tilted spin, which a
    run-time warning would report on every beam and panel."""
    out = []
    for b, c in enumerate(system.comps):
        if c.rigid or c.accel_static is not None:
            continue
        name = system.scenario.bodies[b].name
        cname = system.scenario.bodies[b].component
        out.append(f"inertial loads: body {name!r} (component {cname!r}) is a delivered Craig-Bampton "
                   f"model without nodes: its centrifugal field w x (w x x) is not loaded, only its "
                   f"origin's acceleration")
    return out


def inertial_inputs(packed, q, v, rows, out, c0: int) -> None:
    """Write the bodies' fields at (q, v) into ``out[c0:]`` (Python loop; ``rows``: their rigid
    body rows, int64)."""
    fields_at(packed.I, packed.F, packed.work, packed.nl, np.ascontiguousarray(q, float),
              np.ascontiguousarray(v, float), rows, out, int(c0))


_stamp_dependencies(__name__, globals(), ("sadacs.rigid.kernels", "sadacs.rigid.so3", "sadacs.rigid.model"))
