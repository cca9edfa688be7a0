"""The rigid tree's Python API (validated arguments, allocated outputs) over the kernels."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .. import gimbal, rotations
from .kernels import (_crba_core, _energy_momentum_core, forward_dynamics_kernel, _fk_core, _integrate_free, _rnea_core,
                      _step_core, _step_entry)
from .model import _F_D, _F_K, PackedTree, compile_tree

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
        forward_dynamics_kernel(pt.I, pt.F, q, v, tau, pt.zero_fext, False, pt.work, out)
    else:
        forward_dynamics_kernel(pt.I, pt.F, q, v, tau, _fext_arg(pt, f_ext)[0], True, pt.work, out)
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
        _step_core(pt.I, pt.F, Q[s], V[s], h, taus, fx, has, pt.work, pt.scratch, Q[s + 1], V[s + 1], False)
    return t, Q, V
