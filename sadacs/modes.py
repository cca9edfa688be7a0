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
from scipy.linalg import blas, lapack

from .memo import by_identity
from .merge import Merged


class ModeError(RuntimeError):
    pass


_EPS = float(np.finfo(float).eps)

#: complements up to this dimension are solved completely (then sliced): faster than a subset
FULL_EIG_MAX = 200


@dataclass(frozen=True)
class SystemModes:
    """omega : (n_modes,) rad/s flexible frequencies computed (all, or those up to the cutoff
    plus a margin when ``subset``). shapes : (nx, n_modes) mass-normalised. n_rigid : number of
    rigid motions removed. retained : count of modes at or below the cutoff.
    Z : (nx, nx - n_rigid) M-orthonormal basis (Z^T M Z = I) of the M-orthogonal complement of
        the removed rigid motions;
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


_RIGID_COLUMNS: dict = {}


def _rigid_columns(merged: Merged, system, remove: str) -> list[int]:
    """Columns of ``merged.rigid_basis`` that are removed: the 6 free-floating motions, then the
    free axes (all, or those without a spring in K); kept per system (a mode update asks each time)."""
    def build():
        cols = list(range(6))
        for hd in system.hinges:
            for a in np.flatnonzero(hd.free):
                if remove == "all" or not (merged.springs and hd.stiffness[a] > 0):
                    cols.append(6 + int(hd.free_index[a]))
        return tuple(cols)
    return list(by_identity(_RIGID_COLUMNS, (system,), build, (remove, bool(merged.springs))))


def system_modes(merged: Merged, system, cutoff_hz: float | None = None, count: int | None = None,
                 subset: bool = False, remove: str = "unsprung") -> SystemModes:
    """Eigensolution of the merged model on the M-orthogonal complement of its rigid motions.

    The rigid motions are known exactly (``merged.rigid_basis``), so they are removed before the
    eigensolution rather than recognised afterwards by a threshold: with ``Z`` an M-orthonormal
    basis of the null space of ``(M R)^T``, solve ``Z^T K Z v = omega^2 v`` and ``S = Z v``.
    ``remove="unsprung"``: the 6 free-floating motions and the free axes without a spring (the
    physical system modes when K has springs); ``"all"``: every free axis (the FB of the time
    loop, whose rigid solver integrates all gimbal angles). A zero eigenvalue left in the
    complement is a mechanism and is refused."""
    # equilibrated coordinates x = x' / sqrt(diag M): the merged coordinates mix metres and
    # radians (and kg with kg m^2), whose scales part as the square of the structure's size; in
    # the balanced basis the eigensolution keeps its accuracy at any size (hub-plate scaled to
    # 10 mm: frequencies 3e-5 off without it)
    dsc = 1.0 / np.sqrt(np.maximum(np.diag(merged.M), 1e-300))
    dd = np.outer(dsc, dsc)
    M = merged.M * dd
    K = merged.K * dd
    cols = _rigid_columns(merged, system, remove)
    n_r = len(cols)
    # an M-orthonormal basis of the complement in one Cholesky factor of M: with M = Lc Lc^T and
    # y = Lc^T x the mass inner product is Euclidean, the rigid motions are Lc^T R, and the
    # trailing columns Q2 of their complete QR are an orthonormal basis of the complement, so
    # Z = Lc^-T Q2 has Z^T M R = 0 and Z^T M Z = I; the eigenproblem is then in standard form,
    # Z^T K Z v = omega^2 v, S = Z v (one factorisation of order nx instead of the complement's
    # Gram matrix and its factor: 0.1 ms of a paper-tree-slew mode update). The dense
    # factorisations call LAPACK and BLAS directly: on these small matrices (54-dimensional
    # complement of paper-tree-slew) the wrappers' checks and copies were a quarter of the
    # eigensolution; the results are the same routines'
    Lc, info = lapack.dpotrf(M, lower=1, clean=1)
    if info != 0:
        raise ModeError("the merged mass matrix is not positive definite")
    R = merged.rigid_basis[:, cols] / dsc[:, None]
    Z = _complement(blas.dtrmm(1.0, Lc, R, side=0, lower=1, trans_a=1))       # complement of Lc^T R
    n = Z.shape[1]
    if n == 0:
        return SystemModes(np.zeros(0), np.zeros((M.shape[0], 0)), n_r, 0, np.zeros((M.shape[0], 0)),
                           (np.zeros((0, 0)), False), True)
    Z = blas.dtrsm(1.0, Lc, Z, side=0, lower=1, trans_a=1)                     # Lc^-T Q2
    Kz = Z.T @ K @ Z
    Kz = 0.5 * (Kz + Kz.T)
    if not np.isfinite(Kz).all():       # (LAPACK's factorisations do not refuse NaN themselves)
        raise ModeError("the merged model has non-finite entries (NaN or inf angles or matrices)")
    # Below FULL_EIG_MAX the complete divide-and-conquer solution is faster than the subset
    # drivers (54-dimensional complement of paper-tree-slew: 0.8 ms against 1.6 ms for the first
    # third by RRR, 1.2 ms by generalised bisection), and the subset is sliced
    want_value = subset and count is None and cutoff_hz is not None
    want_index = subset and count is not None
    hi = (2 * np.pi * cutoff_hz * 1.5) ** 2 + 1.0 if want_value else np.inf
    if n <= FULL_EIG_MAX or not (want_value or want_index):
        lam, V, info = lapack.dsyevd(Kz, compute_v=1, lower=1)  # (np.linalg.eigh's driver)
        if info != 0:
            raise ModeError(f"the eigensolution of the merged model did not converge (LAPACK dsyevd info {info})")
        if want_value:
            keep = int(np.searchsorted(lam, hi, side="right"))
            lam, V = lam[:keep], V[:, :keep]
        elif want_index:
            lam, V = lam[:min(n - 1, count) + 1], V[:, :min(n - 1, count) + 1]
    elif want_value:
        lam, V = sla.eigh(Kz, subset_by_value=(-np.inf, hi), driver="evr")
    else:
        lam, V = sla.eigh(Kz, subset_by_index=(0, min(n - 1, count)), driver="evr")
    complete = not (want_value or want_index)
    lam_max = max(float(lam[-1]) if complete and len(lam) else 0.0, float(Kz.diagonal().max()))
    tau = 1e5 * _EPS * max(lam_max, 1e-300)
    if len(lam) and lam[0] <= tau:
        raise ModeError(
            f"the merged model has a zero-energy motion besides its {n_r} rigid motions (6 "
            f"free-floating + free gimbal axes{' without springs' if remove == 'unsprung' else ''}): "
            f"the structure has a mechanism or an interface is not connected. Lowest frequencies "
            f"in the complement: {np.sqrt(np.abs(lam[:3])).tolist()} rad/s")
    c, info = lapack.dpotrf(Kz, lower=0)                      # (scipy's cho_factor, upper)
    if info != 0:
        raise ModeError("the merged stiffness is not positive definite on the complement of the "
                        "rigid motions (a mechanism)")
    chol = (c, False)
    S = (Z @ V) * dsc[:, None]                 # back to the merged coordinates (S^T M S = I: Z^T M Z = I)
    Z = Z * dsc[:, None]                       # Z^T K Z and Z^T M R are unchanged by the scaling
    omega = np.sqrt(np.maximum(lam, 0.0))
    if count is not None:
        retained = min(count, len(omega))
    elif cutoff_hz is not None:
        retained = int(np.searchsorted(omega, 2 * np.pi * cutoff_hz * (1 + 1e-12), side="right"))
    else:
        retained = len(omega)
    return SystemModes(omega, S, n_r, retained, Z, chol, complete)


def _complement(W: np.ndarray) -> np.ndarray:
    """(n, n - k) orthonormal basis of the orthogonal complement of the columns of W (n, k):
    the trailing columns of the complete Householder Q of W (``np.linalg.qr(W, "complete")``)."""
    n, k = W.shape
    if k == 0:
        return np.eye(n)
    qr, tau, _, info = lapack.dgeqrf(W)
    A = np.zeros((n, n), order="F")
    A[:, :k] = qr
    Q, _, info2 = lapack.dorgqr(A, tau)
    if info != 0 or info2 != 0:
        raise ModeError(f"QR of the rigid motions failed (LAPACK info {info}, {info2})")
    return Q[:, k:]


def elastic_flexibility(merged: Merged, modes: SystemModes, B: np.ndarray) -> np.ndarray:
    """G_e @ B (nx, k): static flexible response to loads B (nx, k) on the M-orthogonal
    complement of the removed rigid motions, ``Z (Z^T K Z)^-1 Z^T B``. Without springs this is
    the inertia-relief flexibility (loads balanced by the rigid-body d'Alembert forces); it
    equals the sum over all flexible modes of ``phi phi^T / omega^2``."""
    if modes.Z.shape[1] == 0:
        return np.zeros_like(B)
    c, lower = modes.Kz_chol
    y, info = lapack.dpotrs(c, modes.Z.T @ B, lower=int(lower))  # (scipy's cho_solve)
    if info != 0:
        raise ModeError(f"the elastic flexibility solve failed (LAPACK dpotrs info {info})")
    return modes.Z @ y


def residual_flexibility(merged: Merged, modes: SystemModes, B: np.ndarray,
                         retained: int | None = None) -> np.ndarray:
    """G_res @ B (nx, k): quasi-static response of the truncated modes (eq 23)."""
    r = modes.retained if retained is None else retained
    S = modes.shapes[:, :r]
    w2 = modes.omega[:r] ** 2
    return elastic_flexibility(merged, modes, B) - S @ ((S.T @ B) / w2[:, None])


# ---------------------------------------------------------------------------------------------
# modal participation: component effective masses, system-mode participation, mode plots
# ---------------------------------------------------------------------------------------------

#: direction labels of the 6 rigid motions [u, theta]
DIRECTIONS = ("tx", "ty", "tz", "rx", "ry", "rz")


@dataclass(frozen=True)
class EffectiveMass:
    """Modal effective masses of a component's fixed-interface modes about one interface.

    interface : name of the interface whose reference point ``point`` (3,) m (component frame)
        carries the rigid motion r = [u, theta] (directions :data:`DIRECTIONS`).
    hz : (n_F,) fixed-interface frequencies, Hz.
    L : (n_F, 6) participation factors ``M_FC @ G`` (sqrt(kg) for translations, sqrt(kg) m
        for rotations; the modes are mass-normalised, ``M_FF = I``).
    effective : (n_F, 6) ``L**2``: kg (translations), kg m^2 about ``point`` (rotations).
    M_rr : (6, 6) rigid mass matrix about ``point`` of the reduced model, ``G^T M_CC G``.
    total : (6,) ``diag(M_rr)``: the mass and the inertias about ``point``.
    fraction : (6,) ``sum_k effective[k] / total``, the share the kept modes carry.
    residual : (6,) ``total - sum_k effective[k]`` (what the interface carries: the boundary's
        residual mass plus the truncated modes).
    rigid_check : largest difference between ``M_rr`` and ``rigid_mass_matrix(mass, com -
        point, inertia)`` (the exact FE rigid mass), relative to ``sqrt(M_ii M_jj)``.
    """
    interface: str
    point: np.ndarray
    hz: np.ndarray
    L: np.ndarray
    effective: np.ndarray
    M_rr: np.ndarray
    total: np.ndarray
    fraction: np.ndarray
    residual: np.ndarray
    rigid_check: float

    @property
    def cumulative(self) -> np.ndarray:
        """(n_F, 6) cumulative fraction after each mode."""
        return np.cumsum(self.effective, axis=0) / np.where(self.total > 0, self.total, 1.0)


def rigid_coordinates(rc, interface: int = 0) -> np.ndarray:
    """(n, 6) reduced coordinates of the component moving rigidly by [u, theta] given at
    interface ``interface``'s reference point: ``q_F = 0``, interface block i =
    ``transport(p_i - p_ref)`` (exact: with one rigid spider per interface the constraint modes
    reproduce a rigid motion of all interfaces exactly); rigid component: ``transport(-p_ref)``
    (its coordinates are the motion at its origin)."""
    from .components import transport
    p = np.asarray(rc.interface_points[interface], float)
    if rc.rigid:
        return transport(-p)
    G = np.zeros((rc.n, 6))
    for i, q in enumerate(rc.interface_points):
        G[rc.n_fixed + 6 * i: rc.n_fixed + 6 * i + 6] = transport(np.asarray(q, float) - p)
    return G


def component_effective_mass(rc, interface: int = 0) -> EffectiveMass:
    """Effective masses of ``rc``'s fixed-interface modes for a rigid motion of its interface
    ``interface`` (index; the component's first by default).

    With ``G`` = :func:`rigid_coordinates`, ``L = (M G)[:n_F] = M_FC G_C`` (n_F, 6) and
    ``M_rr = G^T M G = G_C^T M_CC G_C``. For a complete set of modes
    ``sum_k L_k^T L_k = M_IR^T M_II^-1 M_IR`` (``Phi Phi^T = M_II^-1``), so
    ``M_rr - sum_k L_k^T L_k`` is the boundary's residual mass: the identity checked in
    ``tests/test_modal_mass.py``. A rigid component has no modes: fraction 0, residual = total.
    """
    from .components import rigid_mass_matrix
    G = rigid_coordinates(rc, interface)
    MG = rc.M @ G
    nF = rc.n_fixed
    L = MG[:nF].copy()
    Mrr = G.T @ MG
    Mrr = 0.5 * (Mrr + Mrr.T)
    point = np.asarray(rc.interface_points[interface], float).copy()
    exact = rigid_mass_matrix(rc.mass, np.asarray(rc.com, float) - point, rc.inertia)
    d = np.sqrt(np.abs(np.outer(np.diag(exact), np.diag(exact))))
    check = float(np.max(np.abs(Mrr - exact) / np.where(d > 0, d, 1.0)))
    eff = L ** 2
    total = np.diag(Mrr).copy()
    kept = eff.sum(axis=0)
    fraction = kept / np.where(total > 0, total, 1.0)
    return EffectiveMass(rc.interface_names[interface], point, np.asarray(rc.fixed_interface_hz, float).copy(),
                         L, eff, Mrr, total, fraction, total - kept, check)


@dataclass(frozen=True)
class SystemParticipation:
    """Participation of flexible system modes in the free gimbal axes and the root's rigid
    motions (see :func:`system_participation`). Arrays are (n_modes, n_free) or (n_modes, 6).

    hz : (n_modes,) Hz. axes : ``"<hinge>.axis<k>"`` per free axis (k = 1, 2, 3; global order).
    gimbal, root : ``Gamma = phi_k^T M r`` (momentum participation); their squares are the
        effective inertias (kg m^2 about the hinge axis; root: kg, kg m^2 about the root origin).
    gimbal_total, root_total : ``r^T M r``; gimbal_rigid, root_rigid: ``r^T M P r`` the part the
        removed rigid motions carry (P the M-orthogonal projector on them). Over a complete set
        of flexible modes, ``sum_k Gamma^2 = total - rigid``.
    gimbal_gain, root_gain : ``phi_k^T b``, the modal gain of a unit gimbal torque / root force
        or torque (and of the collocated gimbal angle / root motion): the residue of mode k in the
        collocated transfer function is ``gain^2``.
    gimbal_flexibility, root_flexibility : ``gain^2 / omega_k^2 / (b^T G_e b)``, the share of
        the collocated elastic (inertia-relief) static flexibility mode k carries; over a
        complete set of flexible modes they sum to 1.
    gimbal_static, root_static : ``b^T G_e b`` (rad/(N m); m/N, rad/(N m)), from the Cholesky
        factor on the complement, independent of the eigenvectors.
    """
    hz: np.ndarray
    axes: tuple[str, ...]
    gimbal: np.ndarray
    root: np.ndarray
    gimbal_total: np.ndarray
    gimbal_rigid: np.ndarray
    root_total: np.ndarray
    root_rigid: np.ndarray
    gimbal_gain: np.ndarray
    root_gain: np.ndarray
    gimbal_flexibility: np.ndarray
    root_flexibility: np.ndarray
    gimbal_static: np.ndarray
    root_static: np.ndarray

    @property
    def gimbal_effective(self) -> np.ndarray:
        return self.gimbal ** 2

    @property
    def root_effective(self) -> np.ndarray:
        return self.root ** 2


def axis_names(system) -> tuple[str, ...]:
    """``"<hinge>.axis<k>"`` (k = 1, 2, 3) of each free axis, in the global free-axis order."""
    return tuple(f"{system.hinges[h].name}.axis{a + 1}" for h, a in system.free_axes)


def root_force_map(merged: Merged, system) -> np.ndarray:
    """(nx, 6) generalised merged forces of a unit force (3) / torque (3) on the root at its
    origin, root frame (its transpose maps x to the root's rigid motion [u, theta] at its origin,
    through its reference interface if flexible): the simulator's root input columns."""
    from .components import transport
    root = system.order[0]
    c = system.comps[root]
    if c.rigid:
        A = np.eye(6)
    else:
        i = system.reference_interface[root]
        A = transport(-c.interface_points[i]) @ c.interface_maps[i]
    return merged.L[root].T @ A.T


def removed_rigid_columns(merged: Merged, system, modes: SystemModes) -> list[int]:
    """Columns of ``merged.rigid_basis`` the eigensolution removed (from ``modes.n_rigid``)."""
    cols = _rigid_columns(merged, system, "unsprung")
    return cols if len(cols) == modes.n_rigid else _rigid_columns(merged, system, "all")


def system_participation(merged: Merged, system, modes: SystemModes,
                         count: int | None = None) -> SystemParticipation:
    """Participation of the first ``count`` flexible modes (default: the retained ones).

    Momentum participation ``Gamma_k = phi_k^T M r``. The gimbal angles are coordinates of the
    merged model (``merged.theta_index``), but a unit merged coordinate ``e_theta`` is not a rigid
    motion (the body's other interface blocks stay put), so ``r`` is the linearised rigid motion
    of ``merged.rigid_basis``: for a free axis, the outboard subtree rotating rigidly by 1 rad
    about the hinge axis (everything inboard at rest); for the root, the whole tree moving by a
    unit root translation / rotation at the root origin (root frame). Flexible modes are
    M-orthogonal to every rigid motion the eigensolution removed (the free-floating motions and
    the free axes without a spring): for those ``Gamma`` is zero to rounding (a free-free mode
    carries no momentum, an unsprung hinge transmits no torque about its axis); it is non-zero for
    a sprung axis (and would be for a constrained root). The identity
    ``sum_(all flexible k) Gamma_k^2 = r^T M r - r^T M R (R^T M R)^-1 R^T M r`` holds for every r.

    Gains ``phi_k^T b``: ``b = e_theta`` for a gimbal torque (the generalised force of a torque
    pair about the free axis is the unit merged coordinate), :func:`root_force_map` for the
    root. With ``Phi Phi^T = M^-1 - R (R^T M R)^-1 R^T`` over all flexible modes, the gains satisfy
    ``sum_k gain^2 / omega_k^2 = b^T G_e b`` (:func:`elastic_flexibility`) and
    ``sum_k gain^2 = b^T M^-1 b - b^T R (R^T M R)^-1 R^T b``."""
    r = modes.retained if count is None else min(int(count), modes.shapes.shape[1])
    S = modes.shapes[:, :r]
    w = modes.omega[:r]
    M = merged.M
    nfree = system.n_free
    Rb = merged.rigid_basis
    MR_all = M @ Rb                                   # (nx, 6 + n_free)
    Gam = S.T @ MR_all                                # (r, 6 + n_free)
    tot = np.einsum("ij,ij->j", Rb, MR_all)
    cols = removed_rigid_columns(merged, system, modes)
    Rr = Rb[:, cols]
    MRr = M @ Rr
    A = Rr.T @ MRr
    rig = np.einsum("ij,ij->j", Rb, MRr @ np.linalg.solve(A, MRr.T @ Rb))   # r^T M R A^-1 R^T M r
    B = np.zeros((merged.nx, nfree + 6))
    B[merged.theta_index, np.arange(nfree)] = 1.0
    B[:, nfree:] = root_force_map(merged, system)
    gain = S.T @ B                                    # (r, n_free + 6)
    static = np.einsum("ij,ij->j", B, elastic_flexibility(merged, modes, B))
    with np.errstate(divide="ignore", invalid="ignore"):
        flex = gain ** 2 / np.where(w > 0, w, np.inf)[:, None] ** 2
        tiny = 1e-14 * max(float(np.max(np.abs(static))) if static.size else 0.0, 1e-300)
        flex = np.where(static > tiny, flex / np.where(static > tiny, static, 1.0), 0.0)
    return SystemParticipation(
        w / (2 * np.pi), axis_names(system), Gam[:, 6:], Gam[:, :6], tot[6:], rig[6:], tot[:6], rig[:6],
        gain[:, :nfree], gain[:, nfree:], flex[:, :nfree], flex[:, nfree:], static[:nfree], static[nfree:])


# -- mode plots ---------------------------------------------------------------------------------

def body_poses(system, angles: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """(R_{N<-b} (3, 3), origin (3,) m in N) of each body's component frame at ``angles``: the
    root at its scenario pose (identity/origin if none given), every other body placed by its
    hinge so that its inboard interface point meets the parent's port point."""
    from .merge import hinge_rotation
    from .rotations import quat_to_matrix
    rb = system.scenario.bodies[system.order[0]]
    R0 = quat_to_matrix(rb.orientation) if rb.orientation is not None else np.eye(3)
    o0 = np.asarray(rb.position if rb.position is not None else [0.0, 0.0, 0.0], float)
    poses: list = [None] * system.n_bodies
    poses[system.order[0]] = (R0, o0)
    for b in system.order[1:]:
        h = system.hinge_of[b]
        hd = system.hinges[h]
        Rp, op = poses[hd.p_body]
        Rq = Rp @ hinge_rotation(system, h, angles[h]).T
        P = system.comps[hd.p_body].interface_points[hd.port]
        Q = system.comps[b].interface_points[hd.inboard]
        poses[b] = (Rq, op + Rp @ P - Rq @ Q)
    return poses


def _body_points(system, b: int):
    """(points (k, 3) component frame, disp map (3k, n_b), edges list of index arrays, kind)."""
    from .components import transport
    c = system.comps[b]
    cname = system.scenario.bodies[b].component
    spec = system.scenario.components[cname]
    nodes = None
    if not c.rigid and c.shapes is not None and c.n_nodes > 0:
        if getattr(spec, "shape", None) == "box":          # the mesh alone, no assembly
            from . import fe
            nodes, _ = fe.box_mesh(spec.size, spec.corner, spec.divisions, spec.element)
        else:                                               # an imported FE model: read it again
            try:
                from . import system as _system
                nodes = _system.fe_component(cname, system.scenario).nodes
            except (ImportError, AttributeError, ValueError, OSError):
                nodes = None
    if nodes is not None:
        nodes = np.asarray(nodes, float)
        if nodes.shape == (c.n_nodes, 3) and c.shapes.shape[0] == 3 * c.n_nodes:
            lo, hi = nodes.min(axis=0), nodes.max(axis=0)
            tol = 1e-9 * max(float(np.max(hi - lo)), 1e-300)
            edges = []
            for a in range(3):                          # the 12 box edges: axis a varies
                o1, o2 = [k for k in range(3) if k != a]
                for v1 in (lo[o1], hi[o1]):
                    for v2 in (lo[o2], hi[o2]):
                        ids = np.flatnonzero((np.abs(nodes[:, o1] - v1) <= tol) & (np.abs(nodes[:, o2] - v2) <= tol))
                        if len(ids) >= 2:
                            edges.append(ids[np.argsort(nodes[ids, a])])
            return nodes, c.shapes, edges, "nodes"
    pts, maps = [], []
    if c.rigid:
        for p in list(c.interface_points) + list(c.sensor_points) + [c.com]:
            pts.append(np.asarray(p, float))
            maps.append(transport(p)[:3])
    else:
        for p, mp in zip(list(c.interface_points) + list(c.sensor_points),
                         list(c.interface_maps) + list(c.sensor_maps)):
            pts.append(np.asarray(p, float))
            maps.append(mp[:3])
    P = np.array(pts).reshape(-1, 3)
    D = np.vstack(maps) if maps else np.zeros((0, c.n))
    return P, D, [np.arange(len(P))] if c.rigid and len(P) > 1 else [], "points"


def plot_system_modes(system, merged: Merged, modes: SystemModes, out_dir, count: int | None = None,
                      amplitude: float = 0.1) -> list:
    """One PNG per flexible system mode (the first ``count``; default the retained ones) in
    ``out_dir``: ``mode_<k>.png``. Three projections (x-y, x-z, y-z of the root body's scenario
    frame N) of every body at the merge's configuration, undeformed (light) and deformed by the
    mode, scaled so that the largest displacement is ``amplitude`` x the scene size. Flexible
    box bodies of a system built with ``keep_shapes=True``: all FE nodes (mesh rebuilt with
    ``sadacs.fe.box_mesh``) and the 12 box edges; otherwise (rigid bodies, no shapes) the
    interface and sensor points (and a rigid body's centre of mass), joined by a line."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from pathlib import Path

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    r = modes.retained if count is None else min(int(count), modes.shapes.shape[1])
    poses = body_poses(system, merged.angles)
    bodies = []
    for b in range(system.n_bodies):
        P, D, edges, kind = _body_points(system, b)
        R, o = poses[b]
        bodies.append((system.scenario.bodies[b].name, o + P @ R.T, R, D, edges, kind))
    allp = np.vstack([x[1] for x in bodies])
    scene = float(np.max(allp.max(axis=0) - allp.min(axis=0))) or 1.0
    views = ((0, 1), (0, 2), (1, 2))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    files = []
    for k in range(r):
        phi = modes.shapes[:, k]
        disp = []
        for b, (_, X, R, D, _, _) in enumerate(bodies):
            z = merged.L[b] @ phi
            disp.append((D @ z).reshape(-1, 3) @ R.T if len(X) else np.zeros((0, 3)))
        dmax = max((float(np.max(np.linalg.norm(d, axis=1))) for d in disp if len(d)), default=0.0)
        s = amplitude * scene / dmax if dmax > 0 else 0.0
        fig, axs = plt.subplots(1, 3, figsize=(15, 5))
        for ax, (i, j) in zip(axs, views):
            for b, (name, X, _, _, edges, kind) in enumerate(bodies):
                col = colors[b % len(colors)]
                Y = X + s * disp[b]
                ms = 2 if kind == "nodes" else 5
                ax.plot(X[:, i], X[:, j], ".", color="0.8", ms=ms)
                for e in edges:
                    ax.plot(X[e, i], X[e, j], "-", color="0.8", lw=1)
                    ax.plot(Y[e, i], Y[e, j], "-", color=col, lw=1.2)
                ax.plot(Y[:, i], Y[:, j], "." if kind == "nodes" else "o", color=col, ms=ms,
                        label=name if (i, j) == views[0] else None)
            ax.set_xlabel("xyz"[i] + " (m)")
            ax.set_ylabel("xyz"[j] + " (m)")
            ax.set_aspect("equal", adjustable="datalim")
            ax.grid(True, lw=0.3)
        axs[0].legend(loc="best", fontsize=8)
        fig.suptitle(f"system mode {k + 1}: {modes.omega[k] / (2 * np.pi):.4g} Hz "
                     f"(largest displacement scaled to {amplitude:.0%} of the scene)")
        fig.tight_layout()
        path = out_dir / f"mode_{k + 1:02d}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        files.append(path)
    return files
