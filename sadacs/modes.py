"""System modes of the merged model (paper eqs 21-23).

One real symmetric generalised eigensolution ``K phi = omega^2 M phi`` of the undamped merged
model. Its zero-frequency modes (6 free-floating motions plus one per free gimbal axis
without a spring) are the rigid solver's business and are removed; the flexible modes ``S_F``
are mass-normalised (``S_F^T M S_F = I``, ``S_F^T K S_F = diag(omega^2)``) and automatically
M-orthogonal to the rigid motions. Modes up to the cutoff are retained (eq 22); the others are
kept quasi-statically (eq 23) through the residual flexibility

    G_res = G_e - S_R diag(omega_R^-2) S_R^T,

where ``G_e`` is the elastic (inertia-relief) flexibility on the M-orthogonal complement of
the rigid motions, computed by one Cholesky solve on that complement, never from the truncated
modes: with ``subset=True`` only the retained eigenpairs are computed at all.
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
    rigid motions removed. retained : count of modes at or below the cutoff.
    Z : (nx, nx - n_rigid) basis of the M-orthogonal complement of the removed rigid motions;
    Kz_chol : Cholesky factor of ``Z^T K Z`` (for the residual flexibility)."""
    omega: np.ndarray
    shapes: np.ndarray
    n_rigid: int
    retained: int
    Z: np.ndarray
    Kz_chol: tuple
    complete: bool

    @property
    def hz(self) -> np.ndarray:
        return self.omega / (2 * np.pi)


def expected_rigid_count(merged: Merged, system) -> int:
    """6 + free axes; with springs in K, only the free axes without a spring."""
    return len(_rigid_columns(merged, system, "unsprung"))


def _rigid_columns(merged: Merged, system, remove: str) -> list[int]:
    cols = list(range(6))
    for hd in system.hinges:
        for a in np.flatnonzero(hd.free):
            if remove == "all" or not (merged.springs and hd.stiffness[a] > 0):
                cols.append(6 + int(hd.free_index[a]))
    return cols


def system_modes(merged: Merged, system, cutoff_hz: float | None = None, count: int | None = None,
                 subset: bool = False, remove: str = "unsprung") -> SystemModes:
    """Eigensolution of the merged model on the M-orthogonal complement of its rigid motions.

    The rigid motions are known exactly (``merged.rigid_basis``), so they are removed before the
    eigensolution rather than recognised afterwards by a threshold: with ``Z`` a basis of the
    null space of ``(M R)^T``, solve ``Z^T K Z v = omega^2 Z^T M Z v`` and ``S = Z v``.
    ``remove="unsprung"``: the 6 free-floating motions and the free axes without a spring (the
    physical system modes when K has springs); ``"all"``: every free axis (the FB of the time
    loop, whose rigid solver integrates all gimbal angles). A zero eigenvalue left in the
    complement is a mechanism and is refused."""
    M, K = merged.M, merged.K
    cols = _rigid_columns(merged, system, remove)
    n_r = len(cols)
    MR = M @ merged.rigid_basis[:, cols]
    Q, _ = np.linalg.qr(MR, mode="complete")
    Z = Q[:, n_r:]
    Kz = Z.T @ K @ Z
    Mz = Z.T @ M @ Z
    Kz = 0.5 * (Kz + Kz.T)
    Mz = 0.5 * (Mz + Mz.T)
    n = Kz.shape[0]
    if n == 0:
        return SystemModes(np.zeros(0), np.zeros((M.shape[0], 0)), n_r, 0, Z, (np.zeros((0, 0)), False), True)
    complete = True
    if subset and count is None and cutoff_hz is not None:
        hi = (2 * np.pi * cutoff_hz * 1.5) ** 2 + 1.0
        lam, V = sla.eigh(Kz, Mz, subset_by_value=(-np.inf, hi), driver="gvx")
        complete = False
    elif subset and count is not None:
        lam, V = sla.eigh(Kz, Mz, subset_by_index=(0, min(n - 1, count)), driver="gvx")
        complete = False
    else:
        lam, V = sla.eigh(Kz, Mz)
    d = np.diag(Mz)
    lam_max = max(float(lam[-1]) if complete and len(lam) else 0.0,
                  float(np.max(np.diag(Kz) / d)) if np.all(d > 0) else 0.0)
    tau = 1e5 * np.finfo(float).eps * max(lam_max, 1e-300)
    if len(lam) and lam[0] <= tau:
        raise ModeError(
            f"the merged model has a zero-energy motion besides its {n_r} rigid motions (6 "
            f"free-floating + free gimbal axes{' without springs' if remove == 'unsprung' else ''}): "
            f"the structure has a mechanism or an interface is not connected. Lowest frequencies "
            f"in the complement: {np.sqrt(np.abs(lam[:3])).tolist()} rad/s")
    try:
        chol = sla.cho_factor(Kz)
    except np.linalg.LinAlgError:
        raise ModeError("the merged stiffness is not positive definite on the complement of the "
                        "rigid motions (a mechanism)") from None
    S = Z @ V
    S = S / np.sqrt(np.einsum("ij,ij->j", S, M @ S))
    omega = np.sqrt(np.maximum(lam, 0.0))
    if count is not None:
        retained = min(count, len(omega))
    elif cutoff_hz is not None:
        retained = int(np.sum(omega <= 2 * np.pi * cutoff_hz * (1 + 1e-12)))
    else:
        retained = len(omega)
    return SystemModes(omega, S, n_r, retained, Z, chol, complete)


def elastic_flexibility(merged: Merged, modes: SystemModes, B: np.ndarray) -> np.ndarray:
    """G_e @ B (nx, k): static flexible response to loads B (nx, k) on the M-orthogonal
    complement of the removed rigid motions, ``Z (Z^T K Z)^-1 Z^T B``. Without springs this is
    the inertia-relief flexibility (loads balanced by the rigid-body d'Alembert forces); it
    equals the sum over all flexible modes of ``phi phi^T / omega^2``."""
    if modes.Z.shape[1] == 0:
        return np.zeros_like(B)
    return modes.Z @ sla.cho_solve(modes.Kz_chol, modes.Z.T @ B)


def residual_flexibility(merged: Merged, modes: SystemModes, B: np.ndarray,
                         retained: int | None = None) -> np.ndarray:
    """G_res @ B (nx, k): quasi-static response of the truncated modes (eq 23)."""
    r = modes.retained if retained is None else retained
    S = modes.shapes[:, :r]
    w2 = modes.omega[:r] ** 2
    return elastic_flexibility(merged, modes, B) - S @ ((S.T @ B) / w2[:, None])
