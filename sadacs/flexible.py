"""The flexible-body (FB) solver: retained system modes as uncoupled oscillators (eq 22) plus
the quasi-static residual of the truncated ones (eq 23), in input/output form.

For a configuration (one merge + one eigensolution) the FB is

    eta_i'' + 2 zeta_i omega_i eta_i' + omega_i^2 eta_i = (B_m u)_i           (eq 22)
    y = C_m eta + D u,        D = C G_res B                                 (eq 21 + eq 23)

with u the generalised inputs (gimbal torques, wrenches on bodies), y the flexible output
rows the scene needs (flexible gimbal angles, sensor motions relative to the rigid frames).
Each mode is advanced *exactly* over a step with a first-order-hold input (matrix
exponential of the 4x4 augmented oscillator), so there is no step-size stability limit and
free vibration has no integration error.

Mode updates map the flexible state through the invariant component coordinates: the
physical flexible motion ``z_b = L_b S eta`` of every body is projected onto the new modes
with the new mass matrix, ``eta' = S'^T sum_b L_b'^T M_b z_b``.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numba as nb
import numpy as np
import scipy.linalg as sla
from scipy.linalg import lapack

from .damping import clamped_damping
from .memo import by_identity
from .merge import Merged, dense_to_csr
from .modes import SystemModes, residual_flexibility, rigid_coordinates


@dataclass(frozen=True)
class Discretization:
    """Exact one-step maps per mode for step h (all (r,) arrays):
    ``eta+ = a11 eta + a12 v + g0x f0 + g1x f1``, ``v+ = a21 eta + a22 v + g0v f0 + g1v f1``
    with modal force f varying linearly from f0 (start) to f1 (end)."""
    h: float
    a11: np.ndarray
    a12: np.ndarray
    a21: np.ndarray
    a22: np.ndarray
    g0x: np.ndarray
    g1x: np.ndarray
    g0v: np.ndarray
    g1v: np.ndarray


_JIT = dict(cache=True, error_model="numpy")


@nb.njit(**_JIT)
def _expm4_into(w, z, h, E):
    """E = exp(A h), A the augmented oscillator [x, v, f, f'] (``x' = v``, ``v' = -w^2 x - 2 z w v
    + f``, ``f' = f'``, ``f'' = 0``), by scaling and squaring of a Taylor series: the scaled
    matrix has norm <= 1/2 and 18 terms leave a remainder below 1e-19 (exact for any zeta)."""
    A = np.zeros((4, 4))
    A[0, 1] = h
    A[1, 0] = -w * w * h
    A[1, 1] = -2.0 * z * w * h
    A[1, 2] = h
    A[2, 3] = h
    nrm = max(abs(A[1, 0]) + abs(A[1, 1]) + abs(A[1, 2]), h)
    sq = 0
    while nrm > 0.5:
        nrm *= 0.5
        sq += 1
    sc = 0.5 ** sq
    for i in range(4):
        for j in range(4):
            A[i, j] *= sc
    T = np.eye(4)
    for i in range(4):
        for j in range(4):
            E[i, j] = T[i, j]
    P = np.empty((4, 4))
    for k in range(1, 19):
        for i in range(4):
            for j in range(4):
                acc = 0.0
                for m in range(4):
                    acc += T[i, m] * A[m, j]
                P[i, j] = acc / k
        for i in range(4):
            for j in range(4):
                T[i, j] = P[i, j]
                E[i, j] += P[i, j]
    for _ in range(sq):
        for i in range(4):
            for j in range(4):
                acc = 0.0
                for m in range(4):
                    acc += E[i, m] * E[m, j]
                P[i, j] = acc
        for i in range(4):
            for j in range(4):
                E[i, j] = P[i, j]


@nb.njit(**_JIT)
def _discretize_into(omega, zeta, h, out):
    """out (8, r) = [a11, a12, a21, a22, g0x, g1x, g0v, g1v] of :func:`discretize`."""
    E = np.empty((4, 4))
    for i in range(omega.shape[0]):
        w = omega[i]
        z = zeta[i]
        if w * h < 0.05 or z >= 1.0 - 1e-6:
            # near-rigid modes (the closed form cancels digits) and critically or over-damped
            # ones (no oscillation: the closed form's wd is 0 or imaginary)
            _expm4_into(w, z, h, E)
            g1x = E[0, 3] / h           # f(s) = f0 + (f1 - f0) s / h: f(0) = f0, f' = (f1 - f0) / h
            g1v = E[1, 3] / h
            out[0, i], out[1, i], out[2, i], out[3, i] = E[0, 0], E[0, 1], E[1, 0], E[1, 1]
            out[4, i], out[5, i], out[6, i], out[7, i] = E[0, 2] - g1x, g1x, E[1, 2] - g1v, g1v
            continue
        wd = w * math.sqrt(1.0 - z * z)
        e = math.exp(-z * w * h)
        c = math.cos(wd * h)
        sn = math.sin(wd * h)
        a12 = e * sn / wd
        a11 = e * c + z * w * a12
        a22 = e * c - z * w * a12
        a21 = -w * w * a12
        xs = (1.0 - a11) / (w * w)            # unit step, zero initial state
        vs = a12
        ar = 1.0 / (h * w * w)                 # unit ramp s/h: particular a s + b
        br = -2.0 * z * ar / w
        xr = ar * h + br - a11 * br - a12 * ar
        vr = ar - a21 * br - a22 * ar
        out[0, i], out[1, i], out[2, i], out[3, i] = a11, a12, a21, a22
        out[4, i], out[5, i], out[6, i], out[7, i] = xs - xr, xr, vs - vr, vr


def discretize(omega: np.ndarray, zeta: np.ndarray, h: float) -> Discretization:
    """Exact FOH discretisation of ``x'' + 2 zeta omega x' + omega^2 x = f(t)``, f linear on [0, h].

    Closed form for each underdamped mode (``wd = omega sqrt(1 - zeta^2)``): the homogeneous
    transition, the response to a unit step and to a unit ramp ``s / h`` (particular solution
    ``(s - 2 zeta / omega) / (h omega^2)``); modes with ``omega h < 0.05`` (where the closed form
    cancels digits) and critically or over-damped modes (``zeta >= 1``, reachable through the
    gimbal dampers' share of the modal damping) use the matrix exponential of the augmented
    4x4 system instead (compiled: a mode update pays microseconds for it)."""
    omega = np.ascontiguousarray(omega, dtype=float)
    zeta = np.ascontiguousarray(np.broadcast_to(np.asarray(zeta, float), omega.shape))
    if np.any(omega <= 0) or np.any(zeta < 0) or not (h > 0):
        raise ValueError("discretize: frequencies must be > 0, damping ratios >= 0 and the step > 0")
    out = np.empty((8, omega.shape[0]))
    _discretize_into(omega, zeta, float(h), out)
    return Discretization(float(h), *out)


@dataclass
class FlexibleModel:
    """The FB at one configuration (mutable only through :meth:`step`'s state arguments).

    omega, zeta : (r,) retained modes. Bm : (r, n_in). Cm : (n_out, r). D : (n_out, n_in).
    S : (nx, r) retained shapes. merged, modes: what it was built from. disc: step maps.
    """
    merged: Merged
    modes: SystemModes
    omega: np.ndarray
    zeta: np.ndarray
    S: np.ndarray
    Bm: np.ndarray
    Cm: np.ndarray
    D: np.ndarray
    disc: dict | None = None
    X: np.ndarray | None = None     # (nx, n_in) residual flexibility G_res B (eq 23), None without it

    @functools.cached_property
    def omega2(self) -> np.ndarray:
        """omega^2 (r,), kept: the validity envelope reads it at every sample, the carry at each update."""
        return self.omega ** 2

    @property
    def r(self) -> int:
        return len(self.omega)

    def discretized(self, h: float) -> Discretization:
        """Step maps for step h (cached per step length, exactly)."""
        if self.disc is None:
            self.disc = {}
        key = float(h)
        d = self.disc.get(key)
        if d is None:
            d = self.disc[key] = discretize(self.omega, self.zeta, h)
        return d

    def energy(self, eta: np.ndarray, v: np.ndarray) -> float:
        """Modal energy 0.5 sum(v^2 + omega^2 eta^2) (J, mass-normalised modes)."""
        return 0.5 * float(v @ v + self.omega2 @ (eta ** 2))


def component_damping(comps, reference_interface, zeta: float) -> np.ndarray:
    """The bodies' structural damping in their stacked reduced coordinates, block-diagonal: each
    flexible body's modes clamped at its reference interface (the eigenmodes of its reduced model
    with that interface's 6 coordinates held) get the damping ratio ``zeta``,
    ``C_k`` (:func:`clamped_damping` of their M, K) on the other coordinates taken relative to the held
    interface's rigid motion (``V^T M_r V = I``); zero on rigid bodies: no rigid motion of a body
    is damped. The damping the reference (Exudyn, ``reference.exudyn_run``) gives each
    floating-frame body: its frame is attached at that interface and its modal coordinates are
    the others' motion relative to it."""
    n = sum(c.n for c in comps)
    out = np.zeros((n, n))
    o = 0
    for c, ref in zip(comps, reference_interface):
        if not c.rigid and zeta > 0:
            held = c.n_fixed + 6 * int(ref) + np.arange(6)
            keep = np.setdiff1d(np.arange(c.n), held)
            Ck = clamped_damping(c.M[np.ix_(keep, keep)], c.K[np.ix_(keep, keep)], zeta)
            # the floating frame's coordinates are relative to the reference interface's rigid
            # motion: z_rel = P z with P = I - G E_ref (G: the body's rigid motions carried by that
            # interface), so the damping is P^T C P, which no rigid motion of the body excites
            # (the other interfaces' coordinates are absolute; held out alone, a rigid motion of a
            # body with several interfaces would be damped)
            G = rigid_coordinates(c, int(ref))
            P = np.eye(c.n)
            P[:, held] -= G
            Cb = np.zeros((c.n, c.n))
            Cb[np.ix_(keep, keep)] = Ck
            out[o:o + c.n, o:o + c.n] = P.T @ Cb @ P
        o += c.n
    return out


def build_flexible(merged: Merged, modes: SystemModes, B: np.ndarray, C: np.ndarray,
                   zeta: float, residual: bool, retained: int | None = None,
                   axis_damping: np.ndarray | None = None,
                   structural: np.ndarray | None = None) -> FlexibleModel:
    """Assemble the FB from a merged model, its modes, input map B (nx, n_in) and output map
    C (n_out, nx).

    The modal damping model: ``zeta`` (the scenario's ``modal_damping``) on every retained mode
    (``damping_model = "system"``), or, with ``structural`` (the bodies' damping matrix in their
    stacked reduced coordinates, :func:`component_damping`: ``damping_model = "components"``),
    its diagonal on the system modes, ``zeta_i = phi_i^T L^T C L phi_i / (2 omega_i)``; plus the
    gimbal dampers' action on the flexible angles by its diagonal,
    ``zeta_i += sum_a c_a phi_ia^2 / (2 omega_i)`` (``axis_damping``: c per free axis, N m s/rad,
    in the order of ``merged.theta_index``). Diagonals: the usual approximation of
    non-proportional damping, exact to first order in the damping for separated frequencies."""
    r = modes.retained if retained is None else retained
    S = modes.shapes[:, :r]
    omega = modes.omega[:r]
    X = None
    if residual and B.shape[1] and C.shape[0]:
        X = residual_flexibility(merged, modes, B, retained=r)
        D = C @ X
    else:
        D = np.zeros((C.shape[0], B.shape[1]))
    if structural is not None:
        Y = merged.L_stack @ S                              # the modes in the bodies' coordinates
        z = np.einsum("ij,ij->j", Y, structural @ Y) / (2.0 * omega) if r else np.zeros(0)
    else:
        z = np.full(r, float(zeta))
    if axis_damping is not None and r and np.any(np.asarray(axis_damping) > 0):
        phi = S[merged.theta_index]                         # (n_free, r)
        z = z + (np.asarray(axis_damping, float) @ phi ** 2) / (2.0 * omega)
    return FlexibleModel(merged, modes, omega.copy(), z, S, S.T @ B, C @ S, D, X=X)


def step_modal(d: Discretization, eta, v, f0, f1, eta_out, v_out) -> None:
    """Advance (eta, v) over one step with modal forces f0 -> f1 (all (r,)); writes outputs."""
    eta_out[:] = d.a11 * eta + d.a12 * v + d.g0x * f0 + d.g1x * f1
    v_out[:] = d.a21 * eta + d.a22 * v + d.g0v * f0 + d.g1v * f1


_BLOCKS: dict = {}


def _block_diagonal(comps, which: str) -> np.ndarray:
    """The bodies' reduced M or K (``which``) as one block-diagonal matrix, kept per tuple of
    components (a system's; its components are immutable)."""
    return by_identity(_BLOCKS, (comps,), lambda: sla.block_diag(*[getattr(c, which) for c in comps]), which)


#: what a mode update may carry (``map_state``'s ``carry``)
CARRY_MODES = ("deviation", "total")

_MASS_FACTORS: dict = {}         # Cholesky factors of merged mass matrices, per merged model


def _mass_factor(merged: Merged) -> np.ndarray:
    """Upper Cholesky factor of ``merged.M``, once per merged model. (LAPACK directly: scipy's
    cho_factor checks cost 10x the factorisation of these small matrices, 0.24 ms at
    paper-tree-slew's 64 coordinates.)"""
    def factor():
        c, info = lapack.dpotrf(merged.M, lower=0, clean=1)
        if info != 0:
            raise ValueError("the merged mass matrix is not positive definite")
        return c
    return by_identity(_MASS_FACTORS, (merged,), factor)


_CSR: dict = {}


def _sparse_of(key_obj, which: str, dense) -> tuple:
    """The CSR form of ``dense()`` kept per object (the bodies' block-diagonal M and K)."""
    return by_identity(_CSR, (key_obj,), lambda: dense_to_csr(dense()), which)


@nb.njit(**_JIT)
def _spmv(indptr, indices, data, x, out, sign):
    """out += sign * A @ x, A in CSR."""
    for i in range(len(indptr) - 1):
        t = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            t += data[k] * x[indices[k]]
        out[i] += sign * t


@nb.njit(**_JIT)
def _spmtv(indptr, indices, data, x, out):
    """out = A^T @ x, A in CSR."""
    out[:] = 0.0
    for i in range(len(indptr) - 1):
        xi = x[i]
        for k in range(indptr[i], indptr[i + 1]):
            out[indices[k]] += data[k] * xi


@nb.njit(**_JIT)
def _mv(A, x, out, sign):
    """out += sign * A @ x, A dense."""
    for i in range(A.shape[0]):
        t = 0.0
        for j in range(A.shape[1]):
            t += A[i, j] * x[j]
        out[i] += sign * t


@nb.njit(**_JIT)
def _mtv(A, x, out):
    """out = A^T @ x, A dense."""
    out[:] = 0.0
    for i in range(A.shape[0]):
        xi = x[i]
        for j in range(A.shape[1]):
            out[j] += A[i, j] * xi


@nb.njit(**_JIT)
def _mass_square(Mb_p, Mb_i, Mb_d, a, w):
    """``a^T Mb a``, leaving ``w = Mb a``."""
    w[:] = 0.0
    _spmv(Mb_p, Mb_i, Mb_d, a, w, 1.0)
    return a @ w


@nb.njit(**_JIT)
def _onto_new_modes(Ln_p, Ln_i, Ln_d, Sn, w, z, w2n, stiffness, q, dz, x, y):
    """One projection onto the new retained modes, from ``w`` = W z (W the bodies' K or M):
    ``q = S'^T L'^T w`` (over ``omega'^2`` in the stiffness inner product) and what of z they do
    not hold, ``dz = z - L' S' q`` (``x``, ``y``: scratch of the merged size)."""
    _spmtv(Ln_p, Ln_i, Ln_d, w, y)
    _mtv(Sn, y, q)
    if stiffness:
        for i in range(len(q)):
            q[i] /= max(w2n[i], 1e-300)
    x[:] = 0.0
    _mv(Sn, q, x, 1.0)
    dz[:] = z
    _spmv(Ln_p, Ln_i, Ln_d, x, dz, -1.0)


@nb.njit(**_JIT)
def _carry_kernel(Lo_p, Lo_i, Lo_d, Ln_p, Ln_i, Ln_d, Kb_p, Kb_i, Kb_d, Mb_p, Mb_i, Mb_d,
                  So, Sn, Xo, Xn, w2o, w2n, eq_old, eq_new, vd_old, vd_new, eta, v, u, quasi, about_eq,
                  eta_n, v_n, dz_x, dz_v, norms, energies):
    """The two projections of :func:`map_state` in one compiled call (its docstring states them):
    the displacement ``eta_n`` in the stiffness inner product, the velocity ``v_n`` in the mass
    one, their remainders ``dz_x``, ``dz_v`` in the bodies' coordinates, and ``norms`` = the
    mass-weighted squares [projected_x, remainder_x, projected_v, remainder_v]; ``energies`` = the
    modal energies before and after, of the whole motion and (``about_eq``) of the motion about
    the quasi-static motions (``eq_old``, ``eq_new`` and their rates ``vd_old``, ``vd_new``;
    ``w2o``, ``w2n``: the squared frequencies). The squares are of what is projected and of what
    of it the new modes do not hold. The body maps
    ``L`` (old, new) and the bodies' ``Kb``, ``Mb`` in CSR (indptr, indices, data): a few dozen
    small products, whose calls from Python were most of an update's carry."""
    nz = len(Lo_p) - 1
    nx = So.shape[0]
    x = np.zeros(nx)
    y = np.zeros(nx)
    before = np.zeros(nz)          # the whole displacement (the total carry)
    z = np.zeros(nz)
    w = np.zeros(nz)
    # displacement: what is projected (the deviation from the old equilibrium, or the total)
    if about_eq:
        _mv(So, eta - eq_old, x, 1.0)
        _spmv(Lo_p, Lo_i, Lo_d, x, z, 1.0)
    else:
        _mv(So, eta, x, 1.0)
        if quasi:
            _mv(Xo, u, x, 1.0)
        _spmv(Lo_p, Lo_i, Lo_d, x, before, 1.0)
        z[:] = before
        if quasi:
            x[:] = 0.0
            _mv(Xn, u, x, 1.0)
            _spmv(Ln_p, Ln_i, Ln_d, x, z, -1.0)
    _spmv(Kb_p, Kb_i, Kb_d, z, w, 1.0)
    _onto_new_modes(Ln_p, Ln_i, Ln_d, Sn, w, z, w2n, True, eta_n, dz_x, x, y)
    if about_eq:
        eta_n += eq_new
    norms[0] = _mass_square(Mb_p, Mb_i, Mb_d, z, w)
    norms[1] = _mass_square(Mb_p, Mb_i, Mb_d, dz_x, w)
    # velocity, in the mass inner product: what is projected (its deviation from the old
    # quasi-static velocity, or the whole)
    x[:] = 0.0
    _mv(So, v - vd_old if about_eq else v, x, 1.0)
    z[:] = 0.0
    _spmv(Lo_p, Lo_i, Lo_d, x, z, 1.0)
    norms[2] = _mass_square(Mb_p, Mb_i, Mb_d, z, w)          # (w = Mb z: the mass projection's)
    _onto_new_modes(Ln_p, Ln_i, Ln_d, Sn, w, z, w2n, False, v_n, dz_v, x, y)
    if about_eq:
        v_n += vd_new
    norms[3] = _mass_square(Mb_p, Mb_i, Mb_d, dz_v, w)
    energies[0] = 0.5 * (v @ v + w2o @ (eta * eta))
    energies[1] = 0.5 * (v_n @ v_n + w2n @ (eta_n * eta_n))
    d_o = eta - eq_old
    d_n = eta_n - eq_new
    e_o = v - vd_old
    e_n = v_n - vd_new
    energies[2] = 0.5 * (e_o @ e_o + w2o @ (d_o * d_o))
    energies[3] = 0.5 * (e_n @ e_n + w2n @ (d_n * d_n))


def map_state(old: FlexibleModel, new: FlexibleModel, comps, eta, v, u=None, carry: str = "deviation",
              split: bool = False, u_rate=None):
    """Carry the flexible state across a mode update through the component coordinates.

    The physical flexible motion ``z_b = L_b S eta`` of every body (its component coordinates,
    the configuration-invariant quantity) is projected onto the new retained modes: the
    displacement in the stiffness inner product (``eta'_i = phi_i'^T sum_b L_b'^T K_b z_b /
    omega_i'^2``, which keeps the strain energy it can represent), the velocity in the mass
    inner product (``v' = S'^T sum_b L_b'^T M_b zdot_b``, which keeps the kinetic energy).
    Both reduce to the identity when nothing moved. ``comps`` are the bodies' reduced
    components; ``u`` the input held at the update.

    ``carry = "deviation"`` (with ``u``): what is projected is the displacement's deviation from
    the old model's quasi-static equilibrium under ``u`` (``eta - Omega^-2 Bm u``; the truncated
    modes' share, eq 23's ``X u``, is quasi-static by construction), and the new model's own
    equilibrium ``Omega'^-2 Bm' u`` is added back. Between updates a model's equilibrium is
    that of its merge angles while the structure's moves with the angles; carrying the total
    displacement (``carry = "total"``: ``z_b = L_b (S eta + X u) - L_b' X' u``) keeps the stale
    equilibrium's error and releases it as vibration about the new one. Measured on
    paper-chain4 (ci, 5 deg updates merged at the rigid angles, against the converged
    reference): appendage-4 tip 0.067 -> 0.039 of its flexible excursion (0.046 at 0.25 deg),
    vibration after the loads 2.97 -> 1.29 x the reference's (``reports/update-study``: the
    centred merges of ``sadacs.simulate`` beside it). With ``u_rate`` (the input's slope over
    the last step, its first-order hold) the velocity is carried the same way: its deviation
    from the old quasi-static velocity ``Omega^-2 Bm u_rate`` is projected and the new model's
    ``Omega'^-2 Bm' u_rate`` added back (and the equilibrium is then a damped mode's under a
    ramp, lagging by ``2 zeta Omega^-3 Bm u_rate``). Carried whole, the old quasi-static velocity, which
    the new model's does not match, is released as free vibration at every update made while
    the loads change: on paper-chain4 (ci, 5 deg, centred) the vibration after the loads was
    0.36 x the reference's, and is 0.94 x with the rate (appendage-4 tip 9 % -> 4 % off its
    value at 0.25 deg, same 4 updates; the energy the projections lose is 2 %, and frequencies
    corrected after the loads change it by 0.3 %: neither was the cause).

    Returns (eta_new, v_new, info): energies before/after (with ``"deviation"`` also those of the
    motion about the quasi-static motion, ``dynamic_energy_*``) and the projection residuals of
    displacement and velocity (``residual_disp``, ``residual_vel``): the mass-weighted norm of
    what the new retained modes cannot represent of what is projected, over that of what is
    projected (with ``"deviation"``, the motion about the quasi-static one, which the carry keeps:
    the quasi-static motion is the new model's own, not projected; over the whole motion, a
    deviation larger than a motion near rest read 6.6 on the twin-plates stress case whose
    updates kept the energy to 1.5e-3; with ``"total"``, the flexible displacement, modal plus
    ``X u``, less the new model's ``X' u``, and the velocity). Part of it lies
    along the new configuration's rigid motions, which flexible modes may not carry (they are
    mass-orthogonal to them: no momentum; the rigid solver's motion is the system's); the rest,
    ``residual_*_flexible``, is what the truncation loses (along the truncated modes, or outside
    what the new merge can represent; computed with ``split``: a run's updates skip it, a third
    of the carry's cost, and ``comparisons.update_study`` asks for it)."""
    if carry not in CARRY_MODES:
        raise ValueError(f"carry must be one of {CARRY_MODES}, got {carry!r}")
    # the component matrices block-diagonal and the body maps stacked: the sums over bodies
    # below are then single products (z = L x for all bodies at once)
    Mb = _block_diagonal(comps, "M")
    Kb = _block_diagonal(comps, "K")
    quasi = u is not None and old.X is not None and new.X is not None
    about_eq = carry == "deviation" and u is not None and old.r > 0
    eta = np.asarray(eta, float)
    v = np.asarray(v, float)
    w2o, w2n = old.omega2, new.omega2
    eq_old, eq_new, vd_old, vd_new = np.zeros(old.r), np.zeros(new.r), np.zeros(old.r), np.zeros(new.r)
    if about_eq:
        eq_old = (old.Bm @ u) / np.maximum(w2o, 1e-300)
        eq_new = (new.Bm @ u) / np.maximum(w2n, 1e-300)
        if u_rate is not None:
            vd_old = (old.Bm @ u_rate) / np.maximum(w2o, 1e-300)
            vd_new = (new.Bm @ u_rate) / np.maximum(w2n, 1e-300)
            # a damped mode follows a ramp ``f = f0 + f' t`` lagging by 2 zeta / omega: its
            # particular solution is ``f / omega^2 - 2 zeta f' / omega^3`` (the rate is unchanged)
            eq_old = eq_old - 2.0 * old.zeta * vd_old / np.maximum(old.omega, 1e-300)
            eq_new = eq_new - 2.0 * new.zeta * vd_new / np.maximum(new.omega, 1e-300)
    nx, nz = old.merged.nx, Mb.shape[0]
    uu = np.zeros(old.Bm.shape[1]) if u is None else np.asarray(u, float)
    Xo, Xn = (old.X, new.X) if quasi else (np.zeros((nx, len(uu))), np.zeros((nx, len(uu))))
    eta_n, v_n = np.empty(new.r), np.empty(new.r)
    dz_x, dz_v = np.empty(nz), np.empty(nz)
    norms, energies = np.empty(4), np.empty(4)
    _carry_kernel(*old.merged.L_csr, *new.merged.L_csr,
                  *_sparse_of(comps, "K", lambda: Kb), *_sparse_of(comps, "M", lambda: Mb),
                  old.S, new.S, Xo, Xn, w2o, w2n, eq_old, eq_new, vd_old, vd_new, eta, v, uu,
                  quasi, about_eq, eta_n, v_n, dz_x, dz_v, norms, energies)

    def residuals(dz, num, rem):
        if num <= 0:
            return 0.0, 0.0
        if not split:
            return np.sqrt(rem / num), np.nan
        # what of dz lies along the new configuration's rigid motions: the flexible modes are
        # mass-orthogonal to them (they carry no momentum), so no carry can keep that part; what
        # lies outside the merged coordinates' range or along the truncated modes is lost by the
        # truncation. x = argmin |dz - Ln x|_Mb solves M' x = Ln^T Mb dz (M' = Ln^T Mb Ln); its
        # part off the rigid motions has the coordinates Z^T M' x (Z: the M'-orthonormal
        # complement), of which S'^T M' x along the retained modes (zero for the velocity, the
        # mass-weighted projection; not for the displacement, stiffness-weighted)
        Ln = new.merged.L_stack
        x, _ = lapack.dpotrs(_mass_factor(new.merged), Ln.T @ (Mb @ dz))
        off = Ln @ x
        outside = float((dz - off) @ (Mb @ (dz - off)))
        Mx = new.merged.M @ x
        y = new.modes.Z.T @ Mx
        c = new.S.T @ Mx
        flexible_part = float(y @ y) - float(c @ c)
        return np.sqrt(rem / num), np.sqrt(max(outside + flexible_part, 0.0) / num)

    res_x, flex_x = residuals(dz_x, norms[0], norms[1])
    res_v, flex_v = residuals(dz_v, norms[2], norms[3])
    info = {"energy_before": float(energies[0]), "energy_after": float(energies[1]),
            "residual_disp": res_x, "residual_vel": res_v}
    if split:
        info.update(residual_disp_flexible=flex_x, residual_vel_flexible=flex_v)
    if about_eq:
        # the energy of the motion about the equilibrium: what the projection keeps
        info["dynamic_energy_before"] = float(energies[2])
        info["dynamic_energy_after"] = float(energies[3])
    return eta_n, v_n, info
