"""System modes of the merged model (paper eqs 21-23).

One real symmetric generalised eigensolution ``K phi = omega^2 M phi`` of the undamped merged
model. Its zero-frequency modes (6 free-floating motions plus one per free gimbal axis
without a spring) are the rigid solver's business and are removed; the flexible modes ``S_F``
are mass-normalised (``S_F^T M S_F = I``, ``S_F^T K S_F = diag(omega^2)``) and automatically
M-orthogonal to the rigid motions. Modes up to the cutoff are retained (eq 22); the others are
kept quasi-statically (eq 23) through the residual flexibility

    G_res = G_e - S_R diag(omega_R^-2) S_R^T,

where ``G_e`` is the elastic (inertia-relief) flexibility on the M-orthogonal complement of
the rigid motions. ``G_e`` is computed by one Cholesky solve of ``K + alpha M R R^T M`` (R the
M-orthonormal rigid basis), never from the truncated modes: with ``subset=True`` only the
retained eigenpairs are computed at all.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from .merge import Merged


class ModeError(RuntimeError):
    pass


@dataclass(frozen=True)
class SystemModes:
    """omega : (n_modes,) rad/s flexible frequencies computed (all, or those up to the cutoff
    plus a margin when ``subset``). shapes : (nx, n_modes) mass-normalised. n_rigid : number of
    zero-frequency modes removed. retained : count of modes at or below the cutoff.
    rigid_hat : (nx, n_rigid_basis) M-orthonormal linearised rigid basis (6 + n_free)."""
    omega: np.ndarray
    shapes: np.ndarray
    n_rigid: int
    retained: int
    rigid_hat: np.ndarray
    complete: bool

    @property
    def hz(self) -> np.ndarray:
        return self.omega / (2 * np.pi)


def expected_rigid_count(merged: Merged, system) -> int:
    """6 + free axes; with springs in K, only the free axes without a spring."""
    n = 6
    for hd in system.hinges:
        for a in np.flatnonzero(hd.free):
            if not (merged.springs and hd.stiffness[a] > 0):
                n += 1
    return n


def system_modes(merged: Merged, system, cutoff_hz: float | None = None, count: int | None = None,
                 subset: bool = False) -> SystemModes:
    """Eigensolution of the merged model; rigid modes removed and checked against the expected
    count (a mismatch means a mechanism or an ill-posed scene, and is refused)."""
    M, K = merged.M, merged.K
    nx = M.shape[0]
    n_r = expected_rigid_count(merged, system)
    if subset and cutoff_hz is not None and count is None:
        hi = (2 * np.pi * cutoff_hz * 1.5) ** 2 + 1.0
        lam, V = sla.eigh(K, M, subset_by_value=(-np.inf, hi), driver="gvx")
        complete = False
    elif subset and count is not None:
        lam, V = sla.eigh(K, M, subset_by_index=(0, min(nx - 1, n_r + count)), driver="gvx")
        complete = False
    else:
        lam, V = sla.eigh(K, M)
        complete = True
    # rounding puts the "zero" eigenvalues of the rigid modes at ~eps * lambda_max, so they are
    # told apart from the flexible ones by a threshold on that scale (lambda_max estimated from
    # the diagonal when only a subset is computed)
    d = np.diag(M)
    lam_max = max(float(lam[-1]) if complete else 0.0,
                  float(np.max(np.diag(K)[d > 0] / d[d > 0])) if np.any(d > 0) else 0.0)
    tau = 1e5 * np.finfo(float).eps * max(lam_max, 1e-300)
    ok = len(lam) >= n_r and (n_r == 0 or abs(lam[n_r - 1]) <= tau) and (len(lam) == n_r or lam[n_r] > tau)
    if not ok:
        n_zero = int(np.sum(np.abs(lam) <= tau))
        raise ModeError(
            f"the merged model does not have the {n_r} rigid modes expected (6 free-floating + "
            f"free gimbal axes without springs) but {n_zero} near-zero modes: the structure has "
            f"a mechanism or an interface is not connected. Lowest frequencies: "
            f"{np.sqrt(np.abs(lam[:n_r + 2])).tolist()} rad/s")
    lam_f = lam[n_r:]
    S = V[:, n_r:]
    S = S / np.sqrt(np.einsum("ij,ij->j", S, M @ S))
    omega = np.sqrt(np.maximum(lam_f, 0.0))
    if count is not None:
        retained = min(count, len(omega))
    elif cutoff_hz is not None:
        retained = int(np.sum(omega <= 2 * np.pi * cutoff_hz * (1 + 1e-12)))
    else:
        retained = len(omega)
    R = merged.rigid_basis
    Rm = R.T @ M @ R
    Rhat = R @ np.linalg.inv(np.linalg.cholesky(Rm)).T
    return SystemModes(omega, S, n_r, retained, Rhat, complete)


def elastic_flexibility(merged: Merged, modes: SystemModes, B: np.ndarray) -> np.ndarray:
    """G_e @ B (nx, k): static flexible response to loads B (nx, k) with inertia relief
    (loads balanced by the rigid-body d'Alembert forces), M-orthogonal to the rigid motions.

    ``u = Pi (K + alpha (M R)(M R)^T)^-1 Pi^T B``, ``Pi = I - R R^T M`` (R M-orthonormal).
    Exact in exact arithmetic for any alpha > 0; alpha is set near the first flexible
    eigenvalue for conditioning.
    """
    M, K = merged.M, merged.K
    R = modes.rigid_hat
    if merged.springs:
        raise ModeError("elastic flexibility is defined for the spring-free merged model")
    MR = M @ R
    alpha = modes.omega[0] ** 2 if len(modes.omega) else float(np.trace(K) / np.trace(M))
    Kaug = K + alpha * (MR @ MR.T)
    Bb = B - MR @ (R.T @ B)
    c = sla.cho_factor(Kaug)
    U = sla.cho_solve(c, Bb)
    return U - R @ (MR.T @ U)


def residual_flexibility(merged: Merged, modes: SystemModes, B: np.ndarray,
                         retained: int | None = None) -> np.ndarray:
    """G_res @ B (nx, k): quasi-static response of the truncated modes (eq 23)."""
    r = modes.retained if retained is None else retained
    S = modes.shapes[:, :r]
    w2 = modes.omega[:r] ** 2
    return elastic_flexibility(merged, modes, B) - S @ ((S.T @ B) / w2[:, None])
