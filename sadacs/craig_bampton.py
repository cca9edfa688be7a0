"""Craig-Bampton component reduction (paper eqs 1-3) and the reduced component type.

For a flexible component with interfaces 1..m (rigid spiders, 6 DOF each at a reference point):

* slave nodes S (all spider nodes) follow their interface rigidly: ``d_S = T q_C`` with
  ``T`` rows ``[I, -skew(x_n - p_i)]``;
* interior DOFs I: ``d_I = Phi q_F + Psi q_C`` with constraint modes
  ``Psi = -K_II^-1 K_IS T`` (static shapes of unit interface motions, eq 1) and fixed-interface
  modes ``Phi`` (all interfaces clamped, mass-normalised, the lowest ``n_F`` kept).

Reduced coordinates ``z = [q_F (n_F); q_C (6 m)]``; ``q_C`` block i is interface i's motion
``[u (3) m, theta (3) rad]`` at its reference point, component axes. Then (eqs 2, 3)
``M_FF = I``, ``K_FF = diag(omega^2)``, ``K_FC = 0``, ``M_FC``, ``M_CC``, ``K_CC`` full; with one
interface the constraint modes are the rigid motions and ``K_CC = 0``.

A rigid component reduces to the 6 coordinates of its rigid motion at the component origin
(``n_F = 0``); its interfaces and sensors are rigid transports of it.
"""
from __future__ import annotations

from collections import OrderedDict
import contextlib
import functools
import hashlib
import json
import logging
import os
import re
import secrets
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .jitcache import source_digest  # noqa: F401 (public here too: the caches' code versions)
from .components import (FEComponent, RigidComponentModel, fit_operator,  # noqa: F401 (public here too)
                         mass_properties_from_rigid_mass, patch_dofs, patch_operator, rigid_mass_matrix,
                         rigid_modes, transport)

#: hand-maintained part of the reduction code version (see :func:`reduction_code_version`)
CACHE_VERSION = "cb-2"


@dataclass(frozen=True)
class ReducedComponent:
    """A component in reduced coordinates ``z`` (n,).

    M, K : (n, n) kg / N/m (mixed units per coordinate).
    n_fixed : n_F, number of fixed-interface modes (0 for rigid components).
    omega_fixed : (n_F,) rad/s, fixed-interface natural frequencies.
    interface_names, interface_points (m, 3) m.
    interface_maps : (m, 6, n): interface motion [u, theta] at its reference point = map @ z.
    sensor_names, sensor_points (s, 3) m.
    sensor_maps : (s, 6, n): least-squares rigid fit [u, theta] of the sensor patch, at the
        sensor point, = map @ z (rigid components: the rigid transport).
    mass kg, com (3,) m, inertia (3, 3) kg m^2 about the com: exact rigid properties.
    shapes : (3N, n) or None: full nodal shapes of the coordinates (for the Exudyn reference).
    n_nodes : N (0 for a rigid component).
    rigid : bool.
    accel_loads : (n, 12): the generalised inertia forces ``T^T M a_j`` of twelve unit
        acceleration fields of the undeformed body (component axes, about its origin): j = 0-2 a
        uniform translation e_j, 3-5 a rotation e_j x x, 6-11 the symmetric linear fields
        ``E x`` with E = e0e0', e1e1', e2e2', e0e1'+e1e0', e0e2'+e2e0', e1e2'+e2e1' (a rigid
        rotation's centrifugal field ``w x (w x x) = (w w' - |w|^2 I) x`` is one of these).
        The rigid motion's velocity-product loads on the flexible model
        (``solver.inertial_loads``, :mod:`sadacs.inertial`) are ``-accel_loads @ w``. A delivered
        Craig-Bampton model has no nodes: only its rigid columns (0-5) are known, the others 0.
    accel_static : (2, 12, 12) or None: the static compliances of those fields' loads on the
        interior with the interfaces held, complete (``f^T K_II^-1 f``) and through the kept
        fixed-interface modes (``f^T Phi Omega^-2 Phi^T f``): how much of a field's static
        response the component's modes carry (:func:`sadacs.inertial.inertial_coverage`); None
        for rigid and delivered components.
    """
    name: str
    M: np.ndarray
    K: np.ndarray
    n_fixed: int
    omega_fixed: np.ndarray
    interface_names: tuple[str, ...]
    interface_points: np.ndarray
    interface_maps: np.ndarray
    sensor_names: tuple[str, ...]
    sensor_points: np.ndarray
    sensor_maps: np.ndarray
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    n_nodes: int
    rigid: bool
    shapes: np.ndarray | None = None
    accel_loads: np.ndarray | None = None
    accel_static: np.ndarray | None = None

    @property
    def n(self) -> int:
        return self.M.shape[0]

    def interface_index(self, name: str) -> int:
        return self.interface_names.index(name)

    def sensor_index(self, name: str) -> int:
        return self.sensor_names.index(name)

    @property
    def size(self) -> float:
        """Characteristic length (m): twice the largest distance of an interface or sensor point
        from the centre of mass, at least the radius of gyration (the scale against which a
        deflection is small or not)."""
        pts = [np.asarray(p, float).reshape(-1, 3) for p in (self.interface_points, self.sensor_points)]
        P = np.vstack([p for p in pts if len(p)] or [np.zeros((1, 3))])
        d = float(np.max(np.linalg.norm(P - np.asarray(self.com, float), axis=1)))
        rg = float(np.sqrt(np.trace(np.asarray(self.inertia, float)) / max(float(self.mass), 1e-300)))
        return max(2.0 * d, rg)

    @property
    def fixed_interface_hz(self) -> np.ndarray:
        return self.omega_fixed / (2 * np.pi)


def reduce_component(comp: FEComponent, keep_shapes: bool = False) -> ReducedComponent:
    """Craig-Bampton reduction of a finite-element component (our own, scipy sparse)."""
    n_nodes = comp.n_nodes
    d = int(comp.dofs_per_node)
    ndof = d * n_nodes
    m = len(comp.interfaces)
    n_c = 6 * m
    is_slave = np.zeros(ndof, dtype=bool)
    # T: slave DOFs (in slave order) x constraint coordinates
    slave_dofs, rows, cols, vals = [], [], [], []
    r0 = 0
    for i, itf in enumerate(comp.interfaces):
        for node in itf.nodes:
            x = comp.nodes[node] - itf.point
            dofs = d * node + np.arange(d)
            slave_dofs.extend(dofs)
            is_slave[dofs] = True
            # u = u_i + theta_i x x  ->  [I, -skew(x)]; a nodal rotation (d = 6) = theta_i -> [0, I]
            blk = np.hstack([np.eye(3), -np.array([[0, -x[2], x[1]], [x[2], 0, -x[0]], [-x[1], x[0], 0]])])
            if d == 6:
                blk = np.vstack([blk, np.hstack([np.zeros((3, 3)), np.eye(3)])])
            rr, cc = np.nonzero(blk)
            rows.extend(r0 + rr)
            cols.extend(6 * i + cc)
            vals.extend(blk[rr, cc])
            r0 += d
    slave_dofs = np.asarray(slave_dofs)
    interior = np.flatnonzero(~is_slave)
    T = sp.csr_matrix((vals, (rows, cols)), shape=(len(slave_dofs), n_c))

    K, M = comp.K.tocsr(), comp.M.tocsr()
    K_II = K[interior][:, interior].tocsc()
    M_II = M[interior][:, interior].tocsc()
    K_IS = K[interior][:, slave_dofs]
    M_IS = M[interior][:, slave_dofs]
    K_SS = K[slave_dofs][:, slave_dofs]
    M_SS = M[slave_dofs][:, slave_dofs]

    lu = spla.splu(K_II)
    KIB = (K_IS @ T).toarray()
    Psi = -lu.solve(KIB)                                   # (nI, n_c)
    Psi -= lu.solve(K_II @ Psi + KIB)                      # one step of iterative refinement
    # A rigid motion of the interfaces moves the interior rigidly: Psi Gc = G_I exactly (Gc: the
    # interfaces' motions under a rigid motion at the origin, G_I: the interior DOF's). The solve
    # meets it only to ~eps cond(K_II) (8e-7 of a thin plate's rotary inertia, measured), which
    # would enter the mass properties and M_CC; restore the identity by the least change.
    Gc = np.vstack([transport(itf.point) for itf in comp.interfaces])       # (6m, 6) rigid motions
    G_I = rigid_modes(comp.nodes, d)[interior]
    Psi += (G_I - Psi @ Gc) @ np.linalg.solve(Gc.T @ Gc, Gc.T)

    n_f = int(comp.fixed_interface_modes)
    n_f = min(n_f, len(interior))
    if n_f > 0 and (n_f >= len(interior) - 1 or len(interior) <= 600):
        # small interior (or all modes asked for): dense generalised eigensolution, in the
        # inverse form M phi = (1/omega^2) K phi (Cholesky of the clamped K_II): the lowest modes
        # are then the best-conditioned ones. The direct form K phi = omega^2 M phi loses
        # eps * max(omega^2) / omega_1^2 of them (1e-4 relative on a 100-element frame with
        # rotational DOF, against 1e-9 here)
        nI = len(interior)
        mu, Phi = sla.eigh(M_II.toarray(), K_II.toarray(), subset_by_index=(nI - n_f, nI - 1))
        mu, Phi = mu[::-1], Phi[:, ::-1]
        Phi /= np.sqrt(np.einsum("ij,ij->j", Phi, M_II @ Phi))
        w2 = 1.0 / mu
        big = np.abs(Phi).argmax(axis=0)
        Phi *= np.sign(Phi[big, np.arange(n_f)])
        w2 = np.maximum(w2, 0.0)
    elif n_f > 0:
        op = spla.LinearOperator(K_II.shape, matvec=lu.solve, dtype=float)
        # deterministic but generic start vector: the same inputs give the same modes, bit for
        # bit, without the extra iterations a smooth start vector costs
        v0 = np.random.default_rng(12345).standard_normal(len(interior))
        w2, Phi = spla.eigsh(K_II, k=n_f, M=M_II.tocsr(), sigma=0.0, which="LM", OPinv=op, v0=v0)
        order = np.argsort(w2)
        w2, Phi = w2[order], Phi[:, order]
        # sign convention: the largest-magnitude entry of each mode is positive
        big = np.abs(Phi).argmax(axis=0)
        Phi *= np.sign(Phi[big, np.arange(n_f)])
        # mass-normalise (eigsh returns M-orthonormal vectors; renormalise for rounding)
        Phi /= np.sqrt(np.einsum("ij,ij->j", Phi, M_II @ Phi))
        w2 = np.maximum(w2, 0.0)
    else:
        w2, Phi = np.zeros(0), np.zeros((len(interior), 0))

    Td = T.toarray()
    MPsi = M_II @ Psi + M_IS @ Td                          # M_I,* applied to constraint shapes
    M_CC = Td.T @ (M_SS @ Td + M_IS.T @ Psi) + Psi.T @ MPsi
    K_CC = Td.T @ (K_SS @ Td + K_IS.T @ Psi)
    M_FC = Phi.T @ MPsi
    n = n_f + n_c
    Mr = np.zeros((n, n))
    Kr = np.zeros((n, n))
    Mr[:n_f, :n_f] = np.eye(n_f)
    Mr[:n_f, n_f:] = M_FC
    Mr[n_f:, :n_f] = M_FC.T
    Mr[n_f:, n_f:] = 0.5 * (M_CC + M_CC.T)
    Kr[:n_f, :n_f] = np.diag(w2)
    # K_CC annihilates the rigid motions exactly in exact arithmetic; rounding of the sparse
    # solve leaves ~1e-13 |K| there, which would act as a spurious gimbal stiffness. Project it
    # out (with one interface K_CC is then zero to rounding of the projection).
    Pc = np.eye(n_c) - Gc @ np.linalg.solve(Gc.T @ Gc, Gc.T)
    K_CC = Pc @ (0.5 * (K_CC + K_CC.T)) @ Pc
    if m == 1:
        K_CC = np.zeros_like(K_CC)
    Kr[n_f:, n_f:] = 0.5 * (K_CC + K_CC.T)

    # full nodal shapes, only rows that are needed (sensors) unless asked for all
    pos_I = np.full(ndof, -1)
    pos_I[interior] = np.arange(len(interior))
    pos_S = np.full(ndof, -1)
    pos_S[slave_dofs] = np.arange(len(slave_dofs))

    def shapes_at(dofs: np.ndarray) -> np.ndarray:
        """Nodal values (len(dofs), n) of the reduced coordinates' shapes at the given DOFs."""
        out = np.zeros((len(dofs), n))
        i_rows = np.flatnonzero(pos_I[dofs] >= 0)
        s_rows = np.flatnonzero(pos_S[dofs] >= 0)
        out[i_rows, :n_f] = Phi[pos_I[dofs[i_rows]]]
        out[i_rows, n_f:] = Psi[pos_I[dofs[i_rows]]]
        out[s_rows, n_f:] = Td[pos_S[dofs[s_rows]]]
        return out

    imaps = np.zeros((m, 6, n))
    for i in range(m):
        imaps[i, :, n_f + 6 * i:n_f + 6 * i + 6] = np.eye(6)
    smaps = np.zeros((len(comp.sensors), 6, n))
    for s, sen in enumerate(comp.sensors):
        F, dofs = patch_operator(comp.nodes, sen.nodes, d, sen.point)
        smaps[s] = F @ shapes_at(dofs)

    G = rigid_modes(comp.nodes, d)
    mass, com, inertia = mass_properties_from_rigid_mass(G.T @ (M @ G))
    # the inertia forces of the twelve unit acceleration fields, T^T M X (T: the reduction's
    # nodal shapes: interior rows [Phi, Psi], slave rows [0, Td])
    X_lin = linear_fields(comp.nodes, d)
    MX = M @ np.hstack([G, X_lin])
    _lumped_linear_fields(comp, X_lin, MX)
    acc = np.zeros((n, 12))
    acc[:n_f] = Phi.T @ MX[interior]
    acc[n_f:] = Psi.T @ MX[interior] + Td.T @ MX[slave_dofs]
    # the fields' static interior responses with the interfaces held: complete (K_II^-1) and
    # through the kept fixed-interface modes (Phi Omega^-2 Phi^T), as compliance matrices
    fI = MX[interior]
    stat = np.zeros((2, 12, 12))
    stat[0] = fI.T @ lu.solve(fI)
    P = acc[:n_f] / np.sqrt(np.where(w2 > 0, w2, np.inf))[:, None]
    stat[1] = P.T @ P
    # full shapes: the nodal translations (3N, n), whatever the DOF per node
    shapes = shapes_at(patch_dofs(np.arange(n_nodes), d, translations_only=True)) if keep_shapes else None
    return ReducedComponent(
        comp.name, Mr, Kr, n_f, np.sqrt(w2),
        tuple(i.name for i in comp.interfaces), np.array([i.point for i in comp.interfaces]), imaps,
        tuple(s.name for s in comp.sensors),
        np.array([s.point for s in comp.sensors]).reshape(-1, 3), smaps,
        mass, com, inertia, n_nodes, False, shapes, acc, 0.5 * (stat + stat.transpose(0, 2, 1)))


def linear_fields(points: np.ndarray, dofs_per_node: int = 3) -> np.ndarray:
    """The six symmetric linear displacement fields ``E x`` (d n, 6) of points (n, 3), E in the
    order of ``ReducedComponent.accel_loads`` (columns 6-11); their nodal rotations (d = 6) are
    the fields' rotation, the skew part of E: zero."""
    n, d = points.shape[0], int(dofs_per_node)
    X = np.zeros((d * n, 6))
    for k, (i, j) in enumerate(((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))):
        X[i::d, k] += points[:, j]
        if i != j:
            X[j::d, k] += points[:, i]
    return X


def _lumped_linear_fields(comp: FEComponent, X_lin: np.ndarray, MX: np.ndarray) -> None:
    """Correct ``MX = M X`` (ndof, 12) in place for the lumped masses M holds as ``F^T M_p F``
    (:func:`sadacs.components.with_lumped_masses`). A mass rides on its patch's rigid fit, exact
    for the rigid fields, but the fit of a linear field ``E x`` has no rotation (E is
    symmetric), which would leave out the mass's own spin term and add a spurious one. Its
    inertia forces under ``E x`` are those of a rigid body about its point p: the force ``m E p``
    and the moment ``eps (S_p E)``, ``S_p = tr(J)/2 I - J`` (:func:`rigid_accel_loads`), applied
    through ``F^T``."""
    for dofs, F, point, mass, inertia in comp.lumped:
        Mp = rigid_mass_matrix(mass, np.zeros(3), inertia)
        MX[dofs, 6:] -= F.T @ (Mp @ (F @ X_lin[dofs]))
        # the rigid body's closed form about its own point (coordinates relative to p), with the
        # field E x = E p + E (x - p): the uniform part is a translation of the mass
        about = rigid_accel_loads(Mp)                       # (6, 12), fields about p
        for k in range(6):
            w = np.zeros(12)
            w[6 + k] = 1.0
            E = _SYM[k]
            w[:3] = E @ point                                # E p: uniform over the mass
            MX[dofs, 6 + k] += F.T @ (about @ w)


_SYM = []
for _i, _j in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)):
    _E = np.zeros((3, 3))
    _E[_i, _j] = _E[_j, _i] = 1.0
    _SYM.append(_E)


def rigid_accel_loads(M6: np.ndarray) -> np.ndarray:
    """``accel_loads`` (6, 12) of a rigid body in its coordinates [u, theta] at the origin, from
    its 6x6 mass matrix there: the rigid columns are M6; a linear field ``E x`` gives the force
    ``E h`` (h = m c, the first moment) and the moment ``int x x (E x) dm``, whose component i is
    ``eps_ijk (S E)_jk`` with S = int x x' dm = tr(J_O)/2 I - J_O."""
    m = float(M6[0, 0])
    Sk = M6[3:, :3]                                   # m skew(c)
    h = np.array([Sk[2, 1], Sk[0, 2], Sk[1, 0]])
    J = M6[3:, 3:]
    S = 0.5 * np.trace(J) * np.eye(3) - J
    out = np.zeros((6, 12))
    out[:, :6] = M6
    for k, (i, j) in enumerate(((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))):
        E = np.zeros((3, 3))
        E[i, j] = E[j, i] = 1.0
        SE = S @ E
        out[:3, 6 + k] = E @ h
        out[3:, 6 + k] = [SE[1, 2] - SE[2, 1], SE[2, 0] - SE[0, 2], SE[0, 1] - SE[1, 0]]
    return out


def delivered_component(name: str, M, K, interface_names, interface_points, sensor_names=(),
                        sensor_points=None, output=None, coordinates: str = "boundary_first",
                        n_keep: int | None = None, where: str | None = None) -> ReducedComponent:
    """A Craig-Bampton model delivered by a structures team, as a :class:`ReducedComponent`.

    M, K : (6 m + q) reduced mass and stiffness over the boundary DOF (6 per interface node:
        [u, theta] at its point, component axes, interfaces in order) and q fixed-interface modal
        coordinates; ``coordinates`` = "boundary_first" (NASTRAN's a-set order: boundary, then
        modes) or "modes_first".
    output : (6 s, 6 m + q) output transformation matrix, rows [u, theta] of each sensor at its
        point, same column order; required when there are sensors.
    n_keep : modal coordinates kept (lowest frequencies first); None keeps all.

    The modal block is brought to the form our reduction has (``M_FF = I``,
    ``K_FF = diag(omega^2)``, by its own generalised eigensolution, a change of the modal
    coordinates only), so it enters the merge exactly as our reductions do. Refused: sizes that
    disagree, unsymmetric or non-finite matrices, M not positive definite, a stiffness coupling
    between modes and boundary (not Craig-Bampton form), a boundary stiffness that does not
    annihilate the rigid motions."""
    where = where or f"components.{name}"
    M, K = np.asarray(M, float), np.asarray(K, float)
    m = len(interface_names)
    nb = 6 * m
    n = M.shape[0]
    if M.shape != K.shape or M.shape != (n, n) or n < nb:
        raise ValueError(f"{where}: M is {M.shape[0]} x {M.shape[1]} and K {K.shape[0]} x {K.shape[1]}; both "
                         f"must be the same square size, at least 6 x {m} interface(s) = {nb}")
    for label, A in (("mass", M), ("stiffness", K)):
        if not np.isfinite(A).all():
            raise ValueError(f"{where}.{label}: non-finite entries")
        amax = float(np.abs(A).max()) or 1.0
        asym = float(np.abs(A - A.T).max()) / amax
        if asym > 1e-10:
            raise ValueError(f"{where}.{label}: not symmetric (max |A - A^T| = {asym:.3g} of max |A|)")
    M, K = 0.5 * (M + M.T), 0.5 * (K + K.T)
    q = n - nb
    order = (np.r_[nb:n, 0:nb] if coordinates == "boundary_first" else np.arange(n))
    M, K = M[np.ix_(order, order)], K[np.ix_(order, order)]
    lo = float(sla.eigvalsh(M, subset_by_index=(0, 0))[0])
    if lo <= 0:
        raise ValueError(f"{where}.mass: M is not positive definite (smallest eigenvalue {lo:.4g})")
    Kqb = K[:q, q:]
    if q and np.abs(Kqb).max() > 1e-8 * np.abs(K).max():
        raise ValueError(f"{where}.stiffness: modal and boundary coordinates are coupled by stiffness "
                         f"(max |K_qb| = {np.abs(Kqb).max():.3g} of max |K| {np.abs(K).max():.3g}): not a "
                         f"Craig-Bampton model with {m} interface(s) (check 'coordinates' and the interface count)")
    if q:
        w2, V = sla.eigh(K[:q, :q], M[:q, :q])
        if w2[0] <= 0:
            raise ValueError(f"{where}.stiffness: a fixed-interface mode has zero or negative stiffness "
                             f"({w2[0]:.4g}); fixed-interface modes are the clamped structure's")
    else:
        w2, V = np.zeros(0), np.zeros((0, 0))
    n_f = q if n_keep is None else int(n_keep)
    if n_f > q:
        raise ValueError(f"{where}.fixed_interface_modes: {n_f} asked, but the model has {q} modal coordinates")
    V = V[:, :n_f]
    # coordinates z = [eta (n_f); boundary]: the modal change q = V eta
    T = np.zeros((n, n_f + nb))
    T[:q, :n_f] = V
    T[q:, n_f:] = np.eye(nb)
    Mr, Kr = T.T @ M @ T, T.T @ K @ T
    Mr[:n_f, :n_f] = np.eye(n_f)
    Kr[:n_f, :n_f] = np.diag(w2[:n_f])
    Kr[:n_f, n_f:] = Kr[n_f:, :n_f] = 0.0
    pts = np.asarray(interface_points, float).reshape(m, 3)
    Gc = np.vstack([transport(p) for p in pts])                 # rigid motion at the origin
    Mbb, Kbb = Mr[n_f:, n_f:], Kr[n_f:, n_f:]
    rq = float(sla.eigvalsh(Gc.T @ Kbb @ Gc, Gc.T @ Mbb @ Gc)[-1])
    first = float(w2[0]) if q else float(np.max(np.diag(Kbb) / np.maximum(np.diag(Mbb), 1e-300)))
    if rq > 1e-6 * first:
        raise ValueError(f"{where}.stiffness: the boundary stiffness does not annihilate the rigid motions "
                         f"of the interface points (largest eigenvalue on them {rq:.4g} (rad/s)^2 against "
                         f"{first:.4g} for the first fixed-interface mode): a grounded model, or interface "
                         f"points that do not match the matrices")
    Pc = np.eye(nb) - Gc @ np.linalg.solve(Gc.T @ Gc, Gc.T)
    Kbb = np.zeros((nb, nb)) if m == 1 else Pc @ Kbb @ Pc
    Kr[n_f:, n_f:] = 0.5 * (Kbb + Kbb.T)
    Mr = 0.5 * (Mr + Mr.T)
    s = len(sensor_names)
    if s and output is None:
        raise ValueError(f"{where}.output: the model has sensors, so it needs an output transformation "
                         f"matrix (6 rows per sensor)")
    smaps = np.zeros((s, 6, n_f + nb))
    if s:
        O = np.asarray(output, float)
        if O.shape != (6 * s, n):
            raise ValueError(f"{where}.output: the matrix is {O.shape[0]} x {O.shape[1]}; {s} sensor(s) x 6 rows "
                             f"by {n} coordinates expected")
        smaps = (O[:, order] @ T).reshape(s, 6, n_f + nb)
    imaps = np.zeros((m, 6, n_f + nb))
    for i in range(m):
        imaps[i, :, n_f + 6 * i:n_f + 6 * i + 6] = np.eye(6)
    mass, com, inertia = mass_properties_from_rigid_mass(Gc.T @ Mbb @ Gc)
    return ReducedComponent(
        name, Mr, Kr, n_f, np.sqrt(w2[:n_f]), tuple(interface_names), pts, imaps,
        tuple(sensor_names), np.asarray(sensor_points if s else np.zeros((0, 3)), float).reshape(-1, 3),
        smaps, mass, com, inertia, 0, False, None, _delivered_accel_loads(Mr, Gc, n_f))


def _delivered_accel_loads(Mr, Gc, n_f) -> np.ndarray:
    """accel_loads of a delivered model: the rigid columns exactly (a rigid motion is the
    boundary's, modal coordinates 0), the linear fields unknown without nodes (zero)."""
    R = np.zeros((Mr.shape[0], 6))
    R[n_f:] = Gc
    out = np.zeros((Mr.shape[0], 12))
    out[:, :6] = Mr @ R
    return out


def reduce_rigid(comp: RigidComponentModel) -> ReducedComponent:
    """A rigid component in its 6 rigid coordinates [u, theta] at the component origin."""
    M = rigid_mass_matrix(comp.mass, comp.com, comp.inertia)
    imaps = np.array([transport(i.point) for i in comp.interfaces]).reshape(-1, 6, 6)
    smaps = np.array([transport(s.point) for s in comp.sensors]).reshape(-1, 6, 6)
    return ReducedComponent(
        comp.name, M, np.zeros((6, 6)), 0, np.zeros(0),
        tuple(i.name for i in comp.interfaces), np.array([i.point for i in comp.interfaces]), imaps,
        tuple(s.name for s in comp.sensors), np.array([s.point for s in comp.sensors]).reshape(-1, 3),
        smaps, comp.mass, comp.com.copy(), comp.inertia.copy(), 0, True, None, rigid_accel_loads(M))


# ---------------------------------------------------------------------------------------------
# on-disk cache of reductions: npz without pickle, keyed by a hash of the inputs
# ---------------------------------------------------------------------------------------------
#
# Every entry stores the full key it was made from: ``cache_key`` (sha256 hex digest),
# ``cache_key_text`` (the canonical JSON the digest was computed from, which names the code
# version) and ``cache_version``. An entry is used only when all three equal the requested ones;
# a foreign entry (e.g. a file renamed to another entry's name), an entry made by other code, or
# one without a key is treated as absent: recomputed and overwritten. An unreadable or
# inconsistent entry is deleted and recomputed. The file name (a sanitised component name and
# the digest's first 32 hex digits) only locates the entry; it is never trusted.
#
# The helpers below (code version, name sanitising, key verification, atomic writes) are shared
# with the reference-side caches (``reference.result_cache``, ``reference.beam_truth``).

#: modules whose source determines a reduction: their bytes are hashed into the code version
REDUCTION_MODULES = ("sadacs.fe", "sadacs.components", "sadacs.craig_bampton")
#: the arrays of an entry that hold its key
KEY_FIELDS = ("cache_key", "cache_key_text", "cache_version")

_UNSAFE = re.compile(r"[^A-Za-z0-9_-]+")


def default_cache_dir() -> Path:
    env = os.environ.get("SADACS_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "sadacs"


@functools.lru_cache(maxsize=None)
def reduction_code_version() -> str:
    """Version of the code that makes a reduction: the hand constant, a hash of the source of
    ``REDUCTION_MODULES`` and the numpy/scipy versions. Once per process."""
    return (f"{CACHE_VERSION};src={source_digest(REDUCTION_MODULES)[:24]};"
            f"numpy={np.__version__};scipy={scipy.__version__}")


def safe_name(name, max_len: int = 40) -> str:
    """A user-given name as a file-name tag: only ``[A-Za-z0-9_-]`` (every other run of characters
    becomes one ``_``), no leading/trailing ``_``/``-``, at most ``max_len`` characters, never
    empty. Not unique: the key digest next to it in a file name carries the identity."""
    tag = _UNSAFE.sub("_", str(name)).strip("_-")[:max_len].rstrip("_-")
    return tag or "x"


def canonical_json(d) -> str:
    """The canonical text of a key: sorted keys, no whitespace, arrays as lists."""
    return json.dumps(d, sort_keys=True, separators=(",", ":"), default=_json_default)


def key_digest(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def key_arrays(key: str, key_text: str, version: str) -> dict:
    """The arrays that record an entry's key (unicode, loadable without pickle)."""
    return {"cache_key": np.array(key), "cache_key_text": np.array(key_text),
            "cache_version": np.array(version)}


def stored_key(z) -> tuple[str, str, str] | None:
    """(key, key text, version) stored in an open npz, or None for an entry without a key."""
    if not all(f in z.files for f in KEY_FIELDS):
        return None
    return tuple(str(z[f][()]) for f in KEY_FIELDS)


def atomic_savez(path: Path, arrays: dict) -> None:
    """Write an ``.npz`` to a temporary file unique to this writer (pid and a random token, in the
    same directory, created exclusively) and rename it over ``path`` (``os.replace``, atomic):
    readers see the old entry or the new one, never a partial one, and concurrent writers of one
    entry cannot mix their bytes (the last rename wins, each file whole)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{secrets.token_hex(8)}.tmp")
    try:
        with open(tmp, "xb") as f:
            np.savez(f, **arrays)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def _json_default(x):
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (set, frozenset)):
        return sorted(x, key=repr)
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON-able in a cache key: {type(x).__name__}")


def _array_digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


_log = logging.getLogger("sadacs")       # progress of long work (the CLI shows INFO on stderr)
_UNUSABLE_WARNED: set = set()


def cache_unusable(cache_dir, error: OSError) -> None:
    """Say once per process and folder that a cache cannot be written (the run goes on without
    it, recomputing what it would have kept): a read-only folder, or a SADACS_CACHE_DIR that is a
    file, left every run uncached and silent."""
    import warnings
    key = str(cache_dir)
    if key in _UNUSABLE_WARNED:
        return
    _UNUSABLE_WARNED.add(key)
    warnings.warn(f"the cache {cache_dir} cannot be written ({error.strerror or type(error).__name__}): running "
                  f"without it, so reductions and references are recomputed every run; set SADACS_CACHE_DIR or "
                  f"--cache-dir to a writable folder", RuntimeWarning, stacklevel=2)


def reduction_key_text(comp: FEComponent, keep_shapes: bool = False, version: str | None = None) -> str:
    """Canonical JSON of everything that determines the reduction: component name, mesh spec (or,
    without one, a digest of the matrices and nodes), node count, interface and sensor names,
    points and node sets, mode count, whether full shapes are kept, and the code version."""
    d = {"cache": "reduction",
         "version": reduction_code_version() if version is None else version,
         "name": comp.name, "n_nodes": int(comp.n_nodes),
         "fixed_interface_modes": int(comp.fixed_interface_modes), "keep_shapes": bool(keep_shapes),
         "dofs_per_node": int(comp.dofs_per_node)}
    if comp.spec:
        d["spec"] = comp.spec
    else:
        M, K = comp.M.tocsr(), comp.K.tocsr()
        d["matrices"] = _array_digest(M.indptr, M.indices, M.data, K.indptr, K.indices, K.data,
                                      np.asarray(comp.nodes, float))
    for label, group in (("interfaces", comp.interfaces), ("sensors", comp.sensors)):
        d[label] = [{"name": s.name, "point": [float(x) for x in np.asarray(s.point, float).ravel()],
                     "nodes": _array_digest(np.asarray(s.nodes, np.int64)), "count": int(len(s.nodes))}
                    for s in group]
    return canonical_json(d)


def reduction_key(comp: FEComponent, keep_shapes: bool = False) -> str:
    """sha256 hex digest of :func:`reduction_key_text` (the identity of a reduction)."""
    return key_digest(reduction_key_text(comp, keep_shapes))


def reduction_path(cache_dir: Path, comp: FEComponent, key: str) -> Path:
    """Where an entry lives: ``<cache_dir>/<sanitised name>-<digest[:32]>.npz`` (never outside
    ``cache_dir``, whatever the component's name)."""
    return Path(cache_dir) / f"{safe_name(comp.name)}-{key[:32]}.npz"


class StaleEntry(LookupError):
    """A readable cache entry that was made from another key (or without one): not to be used."""


_FIELDS = ("M", "K", "omega_fixed", "interface_points", "interface_maps", "sensor_points",
           "sensor_maps", "com", "inertia", "accel_loads")


def save_reduced(path: Path, rc: ReducedComponent, key: str | None = None,
                 key_text: str | None = None, version: str | None = None) -> None:
    """Write an entry atomically; with ``key``/``key_text`` it records the key it was made from
    (``version`` default: the current reduction code version)."""
    arrays = {f: getattr(rc, f) for f in _FIELDS}
    arrays["meta"] = np.array(json.dumps({
        "name": rc.name, "n_fixed": rc.n_fixed, "interface_names": rc.interface_names,
        "sensor_names": rc.sensor_names, "mass": rc.mass, "n_nodes": rc.n_nodes, "rigid": rc.rigid}))
    if rc.shapes is not None:
        arrays["shapes"] = rc.shapes
    if rc.accel_static is not None:
        arrays["accel_static"] = rc.accel_static
    if key is not None:
        if key_text is None or key_digest(key_text) != key:
            raise ValueError("save_reduced: key must be the sha256 of key_text")
        arrays.update(key_arrays(key, key_text, reduction_code_version() if version is None else version))
    atomic_savez(Path(path), arrays)


def load_reduced(path: Path, key: str | None = None, key_text: str | None = None,
                 version: str | None = None) -> ReducedComponent:
    """Read an entry. With ``key`` (and ``key_text``; ``version`` default: the current code
    version), the stored key must equal the requested one, else :class:`StaleEntry`; any other
    error means the entry is unreadable or inconsistent (corrupt)."""
    with np.load(path, allow_pickle=False) as z:
        got = stored_key(z)
        if key is not None:
            want = (key, key_text, reduction_code_version() if version is None else version)
            if got != want:
                raise StaleEntry(f"{path}: made from another key" if got else f"{path}: no key stored")
        meta = json.loads(str(z["meta"]))
        kw = {f: z[f] for f in _FIELDS}
        shapes = z["shapes"] if "shapes" in z.files else None
        stat = z["accel_static"] if "accel_static" in z.files else None
    rc = ReducedComponent(
        name=meta["name"], n_fixed=meta["n_fixed"], interface_names=tuple(meta["interface_names"]),
        sensor_names=tuple(meta["sensor_names"]), mass=meta["mass"], n_nodes=meta["n_nodes"],
        rigid=meta["rigid"], shapes=shapes, accel_static=stat, **kw)
    _check_consistent(rc)
    return rc


def _check_consistent(rc: ReducedComponent) -> None:
    """Shapes of a loaded entry agree with each other (a truncated/garbled entry fails here)."""
    n, m, s = rc.M.shape[0], len(rc.interface_names), len(rc.sensor_names)
    ok = (rc.M.shape == (n, n) and rc.K.shape == (n, n) and rc.omega_fixed.shape == (rc.n_fixed,)
          and n == rc.n_fixed + (6 if rc.rigid else 6 * m)
          and rc.interface_points.shape == (m, 3) and rc.interface_maps.shape == (m, 6, n)
          and rc.sensor_points.shape == (s, 3) and rc.sensor_maps.shape == (s, 6, n)
          and rc.com.shape == (3,) and rc.inertia.shape == (3, 3)
          and (rc.shapes is None or rc.shapes.shape == (3 * rc.n_nodes, n))
          and rc.accel_loads is not None and rc.accel_loads.shape == (n, 12)
          and (rc.accel_static is None or rc.accel_static.shape == (2, 12, 12))
          and all(np.isfinite(a).all() for a in (rc.M, rc.K, rc.omega_fixed)))
    if not ok:
        raise ValueError(f"inconsistent reduction entry for {rc.name!r}")


# hash the sources now, at import, so that the version describes the code this process runs
# (not a later edit of the files)
source_digest(REDUCTION_MODULES)


#: entries this process has read, by (path, mtime_ns, size, key): a sweep or a benchmark builds
#: the same components many times; a rewritten or replaced file has another stamp and is read anew
_LOADED: OrderedDict = OrderedDict()
_LOADED_LIMIT = 64
_LOADED_LOCK = threading.Lock()


def _read_only(rc: ReducedComponent) -> ReducedComponent:
    """The entry's arrays made read-only: one object is shared by every simulator of the process."""
    for f in (*_FIELDS, "shapes", "accel_static"):
        a = getattr(rc, f)
        if isinstance(a, np.ndarray):
            a.setflags(write=False)
    return rc


def reduce_cached(comp: FEComponent, cache_dir: Path | None = None, keep_shapes: bool = False,
                  stats: dict | None = None, build=None) -> ReducedComponent:
    """:func:`reduce_component` through the on-disk cache (``cache_dir=False`` disables it;
    None: :func:`default_cache_dir`). An entry is used only if the key stored in it equals this
    component's (:func:`reduction_key_text`, code version included); ``stats`` counts
    ``reductions``, ``cache_hits`` and ``cache_rejected`` (entries present under the name but made
    from another key, which are then overwritten).

    ``comp`` may be a shell (a ``spec``, node sets, no matrices) with ``build()`` returning the
    full component: the key is the shell's, the assembly happens only on a miss. An entry read
    once is kept in memory (read-only arrays) while its file is unchanged."""
    if cache_dir is False:
        return reduce_component(build() if build is not None else comp, keep_shapes)
    cache_dir = Path(cache_dir) if cache_dir else default_cache_dir()
    version = reduction_code_version()
    key_text = reduction_key_text(comp, keep_shapes, version)
    key = key_digest(key_text)
    path = reduction_path(cache_dir, comp, key)
    try:
        st = path.stat()
    except OSError:
        st = None
    if st is not None:
        stamp = (str(path), st.st_mtime_ns, st.st_size, key)
        with _LOADED_LOCK:
            rc = _LOADED.get(stamp)
        try:
            if rc is None:
                rc = _read_only(load_reduced(path, key, key_text, version))
            if (rc.name, rc.n_nodes, rc.interface_names, rc.sensor_names) != (
                    comp.name, comp.n_nodes, tuple(i.name for i in comp.interfaces),
                    tuple(s.name for s in comp.sensors)) or (keep_shapes and rc.shapes is None):
                raise ValueError("entry does not describe this component")
        except StaleEntry:      # made from another key: absent; recomputed and overwritten below
            if stats is not None:
                stats["cache_rejected"] = stats.get("cache_rejected", 0) + 1
        except Exception:       # a corrupt entry is deleted and recomputed, never trusted
            with contextlib.suppress(OSError):
                path.unlink()
        else:
            if rc.shapes is None:       # (full shapes can be large: not kept)
                with _LOADED_LOCK:
                    _LOADED[stamp] = rc
                    _LOADED.move_to_end(stamp)
                    while len(_LOADED) > _LOADED_LIMIT:
                        _LOADED.popitem(last=False)
            if stats is not None:
                stats["cache_hits"] = stats.get("cache_hits", 0) + 1
            return rc
    # a reduction is the long part of a first run (a 30,000-node plate: 47 s): say what is going on
    _log.info("component %s: assembling and reducing %d nodes (Craig-Bampton, %d fixed-interface modes; "
              "cached for the next runs) ...", comp.name, comp.n_nodes, comp.fixed_interface_modes)
    t0 = time.perf_counter()
    if build is not None:
        comp = build()
    rc = _read_only(reduce_component(comp, keep_shapes))     # as a hit returns it
    _log.info("component %s: reduced in %.1f s", comp.name, time.perf_counter() - t0)
    if stats is not None:
        stats["reductions"] = stats.get("reductions", 0) + 1
    try:
        save_reduced(path, rc, key, key_text, version)
    except OSError as e:
        cache_unusable(cache_dir, e)
    return rc
