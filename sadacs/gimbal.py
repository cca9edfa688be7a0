"""Gimbal kinematics: paper eqs 4-11 for the 12 Euler sequences.

A hinge joins an inboard body p and an outboard body q. A p triad is fixed in p, a q triad in q.
Three Euler angles TH1, TH2, TH3 about the axes ``a1, a2, a3`` of the sequence (e.g. "123":
x, then the new y, then the newest z) rotate the p triad into the q triad.

Paper notation and ours:

* ``T_k`` : direction-cosine matrix of the k-th elementary rotation (passive: components in the
  rotated triad are ``T_k @`` components in the previous one).
* ``T321 = T3 T2 T1`` (eq 4): ``v_q = T321 @ v_p``.  Its transpose ``R_pq = T321.T`` is the
  orientation of the q triad in the p triad (``v_p = R_pq @ v_q``).
* ``Pi`` (eq 5): ``w_p = Pi @ THdot``, relative angular velocity of q w.r.t. p in p-triad
  components. Column k is the k-th gimbal axis (unit vector) in the p triad; these columns are
  the non-orthogonal gimbal basis G (eq 6).
* ``Qi = T321 @ Pi`` (eq 9): ``w_q = Qi @ THdot``, the same rate in q-triad components.

Sequences whose middle angle makes the first and last axes parallel (proper Euler sequences
such as 313 at TH2 = 0, Tait-Bryan sequences such as 123 at TH2 = +-90 deg) make ``Pi``
singular: :func:`check_regular` detects this for the free axes of a hinge.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

SEQUENCES = ("121", "123", "131", "132", "212", "213", "231", "232", "312", "313", "321", "323")


def sequence_axes(sequence: str) -> tuple[int, int, int]:
    """'123' -> (0, 1, 2): zero-based axis index of each Euler rotation."""
    if sequence not in SEQUENCES:
        raise ValueError(f"unknown Euler sequence {sequence!r}; expected one of {', '.join(SEQUENCES)}")
    return tuple(int(c) - 1 for c in sequence)


def rot_axis(axis: int, angle: float) -> np.ndarray:
    """Active rotation matrix (3, 3) by ``angle`` rad about coordinate axis ``axis`` (0, 1, 2).

    The paper's direction-cosine matrix of the same elementary rotation is its transpose.
    """
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros((3, 3))          # (np.eye costs ~20x more than this whole function's arithmetic)
    i, j = (axis + 1) % 3, (axis + 2) % 3
    R[axis, axis] = 1.0
    R[i, i] = c
    R[j, j] = c
    R[i, j] = -s
    R[j, i] = s
    return R


def euler_and_Pi(axes, angles) -> tuple[np.ndarray, np.ndarray]:
    """(``R_pq``, ``Pi``) of :func:`euler_matrix` and :func:`Pi_matrix` from one set of elementary
    rotations (a mode update needs both at every hinge)."""
    return _euler_and_Pi(int(axes[0]), int(axes[1]), int(axes[2]),
                         float(angles[0]), float(angles[1]), float(angles[2]))


@nb.njit(cache=True)
def _rot_into(axis, angle, R):
    c, s = math.cos(angle), math.sin(angle)
    i, j = (axis + 1) % 3, (axis + 2) % 3
    R[:, :] = 0.0
    R[axis, axis] = 1.0
    R[i, i] = c
    R[j, j] = c
    R[i, j] = -s
    R[j, i] = s


@nb.njit(cache=True)
def _euler_and_Pi(a0, a1, a2, t0, t1, t2):
    """Compiled :func:`euler_and_Pi` (R1 R2 R3 and the gimbal axes R1 e_a2, R1 R2 e_a3): a mode
    update computes it at every hinge, and as small numpy products it was a fifth of a merge."""
    R1 = np.empty((3, 3))
    R2 = np.empty((3, 3))
    R3 = np.empty((3, 3))
    _rot_into(a0, t0, R1)
    _rot_into(a1, t1, R2)
    _rot_into(a2, t2, R3)
    R12 = np.zeros((3, 3))
    E = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            R12[i, j] = R1[i, 0] * R2[0, j] + R1[i, 1] * R2[1, j] + R1[i, 2] * R2[2, j]
    for i in range(3):
        for j in range(3):
            E[i, j] = R12[i, 0] * R3[0, j] + R12[i, 1] * R3[1, j] + R12[i, 2] * R3[2, j]
    P = np.zeros((3, 3))
    P[a0, 0] = 1.0
    for i in range(3):
        P[i, 1] = R1[i, a1]
        P[i, 2] = R12[i, a2]
    return E, P


def euler_matrix(axes, angles) -> np.ndarray:
    """``R_pq`` (3, 3): orientation of the q triad in the p triad, ``= T321.T``."""
    return rot_axis(axes[0], angles[0]) @ rot_axis(axes[1], angles[1]) @ rot_axis(axes[2], angles[2])


def T321(axes, angles) -> np.ndarray:
    """Paper eq 4: ``v_q = T321 @ v_p`` (3, 3)."""
    return euler_matrix(axes, angles).T


def Pi_matrix(axes, angles) -> np.ndarray:
    """Paper eq 5: ``w_p = Pi @ THdot`` (3, 3), columns are the gimbal axes in the p triad."""
    return euler_and_Pi(axes, angles)[1]


def Qi_matrix(axes, angles) -> np.ndarray:
    """Paper eq 9: ``Qi = T321 @ Pi``, ``w_q = Qi @ THdot`` (3, 3)."""
    E, P = euler_and_Pi(axes, angles)
    return E.T @ P


def Pi_dot_thdot(axes, angles, rates) -> np.ndarray:
    """``d(Pi)/dt @ THdot`` (3,) in the p triad: the velocity-product part of the relative angular
    acceleration, ``alpha_p = Pi @ THddot + Pi_dot_thdot``.

    With ``g_k`` the columns of Pi: ``th1' th2' (g1 x g2) + th3' (th1' g1 + th2' g2) x g3``.
    """
    P = Pi_matrix(axes, angles)
    g1, g2, g3 = P[:, 0], P[:, 1], P[:, 2]
    return rates[0] * rates[1] * np.cross(g1, g2) + rates[2] * np.cross(rates[0] * g1 + rates[1] * g2, g3)


def singularity_measure(axes, angles, free, Pi=None) -> float:
    """Smallest singular value of the free columns of Pi (1 = orthogonal axes, 0 = gimbal lock).
    ``Pi``: the hinge's Pi at ``angles`` if the caller has it.

    The columns are unit vectors, so one column has singular value 1 and two columns
    ``sqrt(1 - |g_i . g_j|)`` (the eigenvalues of their Gram matrix are ``1 +- g_i . g_j``)."""
    free = np.asarray(free, dtype=bool)
    k = int(free.sum())
    if k <= 1:
        return 1.0
    P = (Pi_matrix(axes, angles) if Pi is None else Pi)[:, free]
    if k == 2:
        return float(np.sqrt(max(1.0 - abs(float(P[:, 0] @ P[:, 1])), 0.0)))
    return float(np.linalg.svd(P, compute_uv=False)[-1])


def check_regular(name: str, sequence: str, angles, free, tol: float = 1e-3, Pi=None) -> None:
    """Refuse a configuration in which the free gimbal axes of hinge ``name`` are degenerate.

    Raises ValueError naming the hinge, the sequence and a remedy. ``Pi``: as in
    :func:`singularity_measure`.
    """
    axes = sequence_axes(sequence)
    if Pi is not None and bool(np.all(free)):
        # three unit columns: s_min = |det Pi| / (s_max s_mid), and s_max s_mid <= (s_max^2 +
        # s_mid^2) / 2 <= 3 / 2 (the squares sum to |Pi|_F^2 = 3), so a determinant of at least
        # 1.5 tol is regular without the SVD (a mode update checks every hinge)
        (a, b, c), (d, e, f), (g, h, i) = Pi.tolist()
        if abs(a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)) >= 1.5 * tol:
            return
    elif Pi is not None:
        cols = [k for k, f in enumerate(np.asarray(free, bool).tolist()) if f]
        if len(cols) == 2:
            # two unit columns: s_min = sqrt(1 - |g_i . g_j|) (singularity_measure), from Python floats
            (i, j), P = cols, Pi.tolist()
            dot = P[0][i] * P[0][j] + P[1][i] * P[1][j] + P[2][i] * P[2][j]
            if 1.0 - abs(dot) >= tol * tol:
                return
    s = singularity_measure(axes, angles, free, Pi)
    if s < tol:
        kind = "proper Euler" if axes[0] == axes[2] else "Tait-Bryan"
        bad = "0 or 180 deg" if axes[0] == axes[2] else "+-90 deg"
        raise ValueError(
            f"hinge {name!r}: gimbal lock, sequence {sequence} ({kind}) with middle angle "
            f"{np.degrees(angles[1]):.3f} deg ({bad} is singular); the free gimbal axes are "
            f"parallel (smallest singular value of Pi {s:.2e}). Rotate the p_triad/q_triad so the "
            f"nominal pose is away from the singular middle angle, or choose another sequence.")
