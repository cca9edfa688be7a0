"""The structural damping shared by the fast solver and the reference: a clamped body's damping
matrix with one ratio on every mode (the fast solver projects the bodies' matrices on its system
modes, ``sadacs.flexible.component_damping``; the reference gives each floating-frame body the
same matrix)."""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla


def clamped_damping(M: np.ndarray, K: np.ndarray, zeta: float) -> np.ndarray:
    """``D = M V diag(2 zeta w) V^T M`` with ``(w^2, V)`` the mass-normalised modes of (K, M):
    the damping matrix that gives every mode of a clamped model the ratio ``zeta`` (M, K
    symmetrised first; D symmetric)."""
    M, K = 0.5 * (M + M.T), 0.5 * (K + K.T)
    lam, V = sla.eigh(K, M)
    MV = M @ V
    D = (MV * (2.0 * zeta * np.sqrt(np.clip(lam, 0.0, None)))) @ MV.T
    return 0.5 * (D + D.T)
