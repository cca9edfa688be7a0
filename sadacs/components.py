"""Components: the finite-element or rigid models of the bodies (paper: "Definition of the
Structural Model").

One component type per source, one reduced type for all:

* :class:`FEComponent`: nodes, sparse M and K (3 or 6 DOF per node), interface spiders and
  sensor patches. Builders: :func:`box_component` (structured solid mesh, ``sadacs.fe``),
  :func:`imported_component` (a user's FE model, :class:`sadacs.fe_import.ImportedFE`: Matrix
  Market files, NASTRAN, solid meshes; its matrices checked first) and
  :func:`matrix_component` (nodes + M, K from Python).
* :class:`RigidComponentModel`: mass, centre of mass, inertia, interface and sensor points.
* :class:`ReducedComponent` (``sadacs.craig_bampton``): what the rest of the code uses.

Frames: everything here is in the component frame (m).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import fe


@dataclass(frozen=True)
class NodeSet:
    """An interface spider or a sensor patch on a mesh.

    name : str
    point : (3,) m, component frame. Interface: the spider's reference point (face centre, or
        the given point). Sensor: where the fitted displacement/rotation is reported.
    nodes : (k,) int, mesh node ids of the patch.
    """
    name: str
    point: np.ndarray
    nodes: np.ndarray


@dataclass(frozen=True)
class FEComponent:
    """A flexible component as a finite-element model.

    nodes : (n, 3) m, component frame.
    M, K : (d n, d n) csr, mass (kg, kg m, kg m^2) and stiffness (N/m, N, N m/rad); DOF d*i+j
        is component j of node i: ux uy uz (d = 3), then rx ry rz (d = 6, small rotations).
        None in a shell (``box_component(..., matrices=False)``: what the cache key needs).
    interfaces : rigid spiders (RBE2: every DOF of their nodes follows the interface's rigid
        motion), 6 DOF each at their reference point, disjoint node sets; with d = 6 one node
        may be an interface on its own (its 6 DOF are the boundary).
    sensors : patches for output recovery.
    fixed_interface_modes : number of Craig-Bampton fixed-interface modes to keep.
    spec : a JSON-able description of what built it (hashed for the reduction cache).
    dofs_per_node : d, 3 or 6.
    """
    name: str
    nodes: np.ndarray
    M: sp.csr_matrix
    K: sp.csr_matrix
    interfaces: tuple[NodeSet, ...]
    sensors: tuple[NodeSet, ...]
    fixed_interface_modes: int
    elements: np.ndarray | None = None
    spec: dict = field(default_factory=dict)
    dofs_per_node: int = 3
    lumped: tuple = ()      # (dofs, F, point, mass, inertia) of each lumped mass in M (with_lumped_masses)

    @property
    def n_nodes(self) -> int:
        return self.nodes.shape[0]

    @property
    def n_dofs(self) -> int:
        return self.dofs_per_node * self.n_nodes


@dataclass(frozen=True)
class RigidComponentModel:
    """A rigid component. com (3,) m; inertia (3, 3) kg m^2 about the centre of mass."""
    name: str
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    interfaces: tuple[NodeSet, ...]
    sensors: tuple[NodeSet, ...]


def _patch_nodes(nodes, elements, patch, what: str) -> np.ndarray:
    if getattr(patch, "face", None) is not None:
        ids = fe.face_nodes(nodes, patch.face)
    elif patch.radius is not None:
        d = np.linalg.norm(nodes - np.asarray(patch.point), axis=1)
        ids = np.flatnonzero(d <= patch.radius)
    else:
        nearest = int(np.argmin(np.linalg.norm(nodes - np.asarray(patch.point), axis=1)))
        ids = fe.element_nodes_around(elements, nearest)
    _check_fittable(nodes, ids, what, "a rigid fit", "a larger radius or a face")
    return np.asarray(ids, dtype=np.int64)


def _check_fittable(nodes, ids, what: str, fit: str, remedy: str) -> None:
    """A patch whose nodal translations determine a rigid motion: at least 3 nodes, not collinear."""
    if len(ids) < 3:
        raise ValueError(f"{what}: the patch has {len(ids)} node(s); {fit} needs at least 3 "
                         f"non-collinear nodes (give a larger radius)")
    r = nodes[ids] - nodes[ids].mean(axis=0)
    sv = np.linalg.svd(r, compute_uv=False)
    if sv[1] <= 1e-9 * max(sv[0], 1e-300):
        raise ValueError(f"{what}: the patch's {len(ids)} nodes are collinear, so a rotation about "
                         f"their line is undefined (give {remedy})")


def box_component(name: str, spec, material, matrices: bool = True) -> FEComponent:
    """Build a structured solid box component from a scenario ``BoxComponent`` and ``Material``.

    ``matrices=False`` builds its shell: mesh, interface and sensor node sets (all checked) and
    the ``spec`` that identifies it, with ``M = K = None``: what the reduction cache's key needs,
    without the assembly (most of a cached set-up's time)."""
    nodes, elements = fe.box_mesh(spec.size, spec.corner, spec.divisions, spec.element)
    M = K = None
    if matrices:
        M, K = fe.assemble(nodes, elements, spec.element, material.E, material.nu, material.rho)

    def node_sets(kind: str, at_node: bool) -> list[NodeSet]:
        """Interfaces (reference point: the face centre or the given point) or sensors
        (reported at the face centre or at the node nearest the given point)."""
        out = []
        for pname, p in getattr(spec, kind).items():
            ids = _patch_nodes(nodes, elements, p, f"components.{name}.{kind}.{pname}")
            if p.face is not None:
                point = _face_centre(spec, p.face)
            elif at_node:
                point = nodes[int(np.argmin(np.linalg.norm(nodes - np.asarray(p.point), axis=1)))].copy()
            else:
                point = np.asarray(p.point, dtype=float)
            out.append(NodeSet(pname, point, ids))
        return out

    interfaces = node_sets("interfaces", at_node=False)
    sensors = node_sets("sensors", at_node=True)
    _check_disjoint(name, interfaces)
    comp = FEComponent(name, nodes, M, K, tuple(interfaces), tuple(sensors),
                       spec.fixed_interface_modes, elements,
                       spec={"kind": "box", "component": spec.model_dump(),
                             "material": material.model_dump()})
    masses = [LumpedMass(np.asarray(m.point, float), float(m.mass), np.asarray(m.inertia, float),
                         _patch_nodes(nodes, elements, m, f"components.{name}.masses.{i}"))
              for i, m in enumerate(getattr(spec, "masses", []))]
    return with_lumped_masses(comp, masses) if matrices else comp


def _face_centre(spec, face: str) -> np.ndarray:
    lo = np.asarray(spec.corner, dtype=float)
    c = lo + 0.5 * np.asarray(spec.size, dtype=float)
    ax = "xyz".index(face[0])
    c[ax] = lo[ax] if face[1] == "-" else lo[ax] + spec.size[ax]
    return c


def _check_disjoint(name, interfaces, node_ids=None):
    seen: dict[int, str] = {}
    for s in interfaces:
        for n in s.nodes:
            if int(n) in seen:
                nid = int(n) if node_ids is None else int(node_ids[int(n)])
                raise ValueError(f"components.{name}.interfaces.{s.name}: shares node {nid} with "
                                 f"interface {seen[int(n)]!r}; interface spiders must be disjoint")
            seen[int(n)] = s.name


def matrix_component(name: str, nodes, M, K, interfaces: dict[str, tuple], sensors: dict[str, tuple],
                     fixed_interface_modes: int, spec: dict | None = None) -> FEComponent:
    """A component from user-supplied nodes (n, 3) and sparse M, K (3n, 3n).

    interfaces / sensors: name -> (point (3,), node ids). ``spec`` should identify the source
    (e.g. file names and their hashes) for the reduction cache.
    """
    nodes = np.asarray(nodes, dtype=float)
    n = nodes.shape[0]
    M, K = sp.csr_matrix(M), sp.csr_matrix(K)
    if M.shape != (3 * n, 3 * n) or K.shape != (3 * n, 3 * n):
        raise ValueError(f"component {name!r}: M and K must be ({3 * n}, {3 * n}) for {n} nodes")
    ifs = tuple(NodeSet(k, np.asarray(p, float), np.asarray(ids, np.int64)) for k, (p, ids) in interfaces.items())
    ss = tuple(NodeSet(k, np.asarray(p, float), np.asarray(ids, np.int64)) for k, (p, ids) in sensors.items())
    _check_disjoint(name, ifs)
    return FEComponent(name, nodes, M, K, ifs, ss, int(fixed_interface_modes), None, spec or {})


def fit_operator(points: np.ndarray, at: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """(6, 3k) least-squares rigid fit of nodal displacements of ``points`` (k, 3):
    returns [u at ``at``, theta] minimising sum w_i |u_i - (u_c + theta x r_i)|^2 (equal
    weights by default; ``weights`` sum to 1). Exact on rigid displacement fields, whatever the
    weights; the position field u_i = x_i maps to [weighted centroid, 0]."""
    k = points.shape[0]
    w = np.full(k, 1.0 / k) if weights is None else np.asarray(weights, float)
    c = w @ points
    r = points - c
    A = (w * (r * r).sum(axis=1)).sum() * np.eye(3) - (r * w[:, None]).T @ r
    Ainv = np.linalg.pinv(A)
    F = np.zeros((6, 3 * k))
    for i in range(k):
        F[:3, 3 * i:3 * i + 3] = w[i] * np.eye(3)
        rx = np.array([[0, -r[i, 2], r[i, 1]], [r[i, 2], 0, -r[i, 0]], [-r[i, 1], r[i, 0], 0]])
        F[3:, 3 * i:3 * i + 3] = w[i] * (Ainv @ rx)
    # transport from the centroid to the requested point: u_at = u_c + theta x (at - c)
    d = np.asarray(at, float) - c
    Dx = np.array([[0, -d[2], d[1]], [d[2], 0, -d[0]], [-d[1], d[0], 0]])
    F[:3] -= Dx @ F[3:]
    return F


def centred_weights(points: np.ndarray, at, what: str) -> np.ndarray:
    """Weights w (k,), sum 1, with weighted centroid ``at``, closest to equal weights.

    A lumped mass at ``at`` carried by its patch through the fit with these weights has, in M,
    both the exact kinetic energy of every rigid motion and the first moment ``m at`` that the
    floating-frame formulation reads off ``1^T M x_ref`` (Exudyn's ``ObjectFFRFreducedOrder``
    takes the centre of mass from it); with equal weights that first moment would sit at the
    patch's centroid instead. Refused if ``at`` is not in the patch's affine hull."""
    k = points.shape[0]
    C = np.vstack([np.ones(k), points.T])                     # (4, k)
    b = np.r_[1.0, np.asarray(at, float)]
    w0 = np.full(k, 1.0 / k)
    dw, *_ = np.linalg.lstsq(C, b - C @ w0, rcond=None)
    w = w0 + dw
    if np.linalg.norm(C @ w - b) > 1e-9 * max(1.0, float(np.abs(points).max())):
        raise ValueError(f"{what}: the point {np.asarray(at, float).tolist()} is not surrounded by its patch of "
                         f"{k} nodes (outside their plane or line), so the mass cannot be carried with its "
                         f"first moment; give a radius that encloses the point")
    return w


def patch_dofs(ids: np.ndarray, dofs_per_node: int, translations_only: bool = False) -> np.ndarray:
    """DOF numbers of nodes ``ids`` (node-major: all DOF of the first node, then the next)."""
    k = 3 if translations_only else int(dofs_per_node)
    return (int(dofs_per_node) * np.asarray(ids, np.int64)[:, None] + np.arange(k)).ravel()


def patch_operator(nodes: np.ndarray, ids: np.ndarray, dofs_per_node: int, at) -> tuple[np.ndarray, np.ndarray]:
    """The rigid motion ``[u at at, theta]`` (6,) of a patch as a linear map of its nodal DOF.

    Returns (F (6, k), dofs (k,)): with 3 DOF per node the least-squares rigid fit of the nodes'
    translations (:func:`fit_operator`, the definition of Exudyn's ``MarkerSuperElementRigid``);
    with 6 DOF per node the fit of translations and rotations (:func:`fit_operator6`; a single
    node is its own rigid motion, transported to ``at``)."""
    ids = np.asarray(ids, np.int64)
    at = np.asarray(at, float)
    if int(dofs_per_node) == 6:
        return fit_operator6(nodes[ids], at), patch_dofs(ids, 6)
    return fit_operator(nodes[ids], at), patch_dofs(ids, dofs_per_node, translations_only=True)


def fit_operator6(points: np.ndarray, at) -> np.ndarray:
    """(6, 6k) least-squares rigid fit of 6-DOF nodes ``[u_i, psi_i]`` at ``points`` (k, 3):
    ``[u at at, theta]`` minimising ``sum |u_i - (u_c + theta x r_i)|^2 + l^2 |psi_i - theta|^2``
    (``l``: the patch's RMS radius, 1 m for a single node, so both residuals are lengths). Exact
    on rigid motions; one node gives its own motion; collinear nodes (a beam's) fix the rotation
    about their line through their nodal rotations."""
    k = points.shape[0]
    c = points.mean(axis=0)
    r = points - c
    ell2 = float(np.mean(np.sum(r * r, axis=1))) or 1.0
    G = np.zeros((6 * k, 6))
    W = np.ones(6 * k)
    for i in range(k):
        G[6 * i:6 * i + 3, :3] = np.eye(3)
        G[6 * i:6 * i + 3, 3:] = -np.array([[0, -r[i, 2], r[i, 1]], [r[i, 2], 0, -r[i, 0]], [-r[i, 1], r[i, 0], 0]])
        G[6 * i + 3:6 * i + 6, 3:] = np.eye(3)
        W[6 * i + 3:6 * i + 6] = ell2
    GtW = G.T * W
    Fc = np.linalg.solve(GtW @ G, GtW)                  # [u_c, theta] at the centroid
    return transport(np.asarray(at, float) - c) @ Fc


def with_lumped_masses(comp: FEComponent, masses) -> FEComponent:
    """``comp`` with lumped masses added to M (batteries, electronics, balance masses).

    masses : items with ``point`` (3,) m, ``mass`` kg, ``inertia`` (3, 3) kg m^2 about the point
        (component axes) and their patch ``ids`` (the nodes they are attached to). A mass moves
        with its patch's rigid motion ``r = F d`` (:func:`patch_operator`), so its kinetic energy
        ``r_dot^T M_p r_dot / 2`` adds ``F^T M_p F`` to M over the patch's DOF; for a rigid motion
        of the component the fit is exact, so the mass properties from M gain exactly the lumped
        mass and inertia. The fit is weighted so that its centroid is the mass's point
        (:func:`centred_weights`): then ``1^T M x_ref`` also gains exactly ``m point``, as the
        floating-frame reference reads it."""
    if not masses:
        return comp
    add = sp.lil_matrix((comp.n_dofs, comp.n_dofs))
    lumped = []
    for k, lm in enumerate(masses):
        if comp.dofs_per_node == 6:
            F, dofs = patch_operator(comp.nodes, lm.ids, 6, lm.point)
        else:
            pts = comp.nodes[lm.ids]
            F = fit_operator(pts, lm.point, centred_weights(pts, lm.point, f"components.{comp.name}.masses.{k}"))
            dofs = patch_dofs(lm.ids, comp.dofs_per_node, translations_only=True)
        Mp = rigid_mass_matrix(lm.mass, np.zeros(3), lm.inertia)
        add[np.ix_(dofs, dofs)] = add[np.ix_(dofs, dofs)].toarray() + F.T @ Mp @ F
        lumped.append((np.asarray(dofs), F, np.asarray(lm.point, float), float(lm.mass),
                       np.asarray(lm.inertia, float)))
    M = (comp.M + add.tocsr()).tocsr()
    return FEComponent(comp.name, comp.nodes, 0.5 * (M + M.T).tocsr(), comp.K, comp.interfaces,
                       comp.sensors, comp.fixed_interface_modes, comp.elements, comp.spec,
                       comp.dofs_per_node, comp.lumped + tuple(lumped))


def rigid_component(name: str, spec) -> RigidComponentModel:
    """Build a rigid component from a scenario ``RigidComponent`` (its lumped masses, point
    masses with an inertia about their point, added to its mass properties)."""
    mass, com, inertia = float(spec.mass), np.asarray(spec.com, float), np.asarray(spec.inertia, float)
    if getattr(spec, "masses", None):
        M6 = rigid_mass_matrix(mass, com, inertia)
        for m in spec.masses:
            M6 = M6 + rigid_mass_matrix(float(m.mass), np.asarray(m.point, float), np.asarray(m.inertia, float))
        mass, com, inertia = mass_properties_from_rigid_mass(M6)
    return RigidComponentModel(
        name, mass, com, inertia,
        tuple(NodeSet(k, np.asarray(p.point, float), np.zeros(0, np.int64)) for k, p in spec.interfaces.items()),
        tuple(NodeSet(k, np.asarray(p.point, float), np.zeros(0, np.int64)) for k, p in spec.sensors.items()),
    )


def rigid_modes(points: np.ndarray, dofs_per_node: int = 3) -> np.ndarray:
    """Rigid-body displacement fields (d n, 6) of points (n, 3) about the origin:
    columns 0-2 unit translations, 3-5 small rotations (u = theta x X; with d = 6 the nodal
    rotations equal theta)."""
    n, d = points.shape[0], int(dofs_per_node)
    G = np.zeros((d * n, 6))
    for j in range(3):
        G[j::d, j] = 1.0
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    # theta x X for theta = e_x, e_y, e_z
    G[1::d, 3], G[2::d, 3] = -z, y
    G[0::d, 4], G[2::d, 4] = z, -x
    G[0::d, 5], G[1::d, 5] = -y, x
    if d == 6:
        for j in range(3):
            G[3 + j::6, 3 + j] = 1.0
    return G


def mass_properties_from_rigid_mass(Mrr: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """From the 6x6 rigid mass matrix about the origin ([u, theta] coordinates) to
    (mass kg, com (3,) m, inertia about the com (3, 3) kg m^2)."""
    m = float(Mrr[0, 0])
    S = Mrr[3:, :3] / m  # = skew(com)
    com = np.array([S[2, 1], S[0, 2], S[1, 0]])
    J_O = Mrr[3:, 3:]
    J_c = J_O - m * (com @ com * np.eye(3) - np.outer(com, com))
    return m, com, 0.5 * (J_c + J_c.T)


def rigid_mass_matrix(mass: float, com, inertia) -> np.ndarray:
    """6x6 rigid mass matrix about the origin in [u, theta] coordinates."""
    com = np.asarray(com, float)
    S = np.array([[0, -com[2], com[1]], [com[2], 0, -com[0]], [-com[1], com[0], 0]])
    M = np.zeros((6, 6))
    M[:3, :3] = mass * np.eye(3)
    M[:3, 3:] = -mass * S
    M[3:, :3] = mass * S
    M[3:, 3:] = np.asarray(inertia, float) + mass * (com @ com * np.eye(3) - np.outer(com, com))
    return M


def transport(point) -> np.ndarray:
    """6x6 map of a rigid motion [u0, theta] at the origin to [u, theta] at ``point``."""
    p = np.asarray(point, float)
    T = np.eye(6)
    T[:3, 3:] = -np.array([[0, -p[2], p[1]], [p[2], 0, -p[0]], [-p[1], p[0], 0]])
    return T


# ---------------------------------------------------------------------------------------------
# a user's FE model: checks of the matrices, then interfaces, sensors and lumped masses
# ---------------------------------------------------------------------------------------------

#: relative asymmetry max|A - A^T| / max|A| above which a matrix is refused
SYMMETRY_TOL = 1e-10
#: zero-frequency threshold, relative to the stiffest DOF's K_ii / M_ii (an upper bound of
#: the largest eigenvalue): ~1e4 x the rounding of assembled double-precision matrices
ZERO_EIG_REL = 1e-12
#: largest relative residual |K G| / (|K| |G|) of the rigid motions G, entry by entry, of a
#: free-free model: the relative precision of the data (doubles: ~1e-16; text matrices of 9
#: significant digits: ~5e-10). A 1e3 N/m spring to ground leaves 3.6e-5 at the root of a 2 m
#: frame strip and 8.9e-8 on the hub-plate's hex27 plate (rigid heave at 1.1 Hz against 26 Hz),
#: so the tolerance is 1e-8: files need ~9 significant digits
NULL_SPACE_TOL = 1e-8


def check_fe_matrices(M, K, nodes, dofs_per_node: int, where: str, node_ids=None) -> dict:
    """Refuse (ValueError ``where: reason``) matrices that cannot be a free-free structure:
    sizes that disagree, non-finite or unsymmetric entries, an M that is not positive definite,
    a K whose null space is not exactly the 6 rigid motions of the nodes (grounded or
    constrained, or node coordinates or DOF order that do not match K: the rigid motions leave
    forces, :data:`NULL_SPACE_TOL`; a mechanism: more zero-frequency modes than 6, counted at the
    rigid motions' own rounding level).

    Returns what it measured: ``asymmetry_M``, ``asymmetry_K``, ``rigid_rayleigh`` (largest
    eigenvalue of K on the rigid motions, (rad/s)^2), ``lowest`` (the 8 lowest eigenvalues of
    (K, M), (rad/s)^2), ``null_space_residual``."""
    d = int(dofs_per_node)
    n = nodes.shape[0]
    if d not in (3, 6):
        raise ValueError(f"{where}.dofs_per_node: {d}; expected 3 (ux uy uz) or 6 (ux uy uz rx ry rz)")
    for label, A in (("mass", M), ("stiffness", K)):
        if A.shape != (d * n, d * n):
            raise ValueError(f"{where}.{label}: the matrix is {A.shape[0]} x {A.shape[1]}, but {n} nodes x "
                             f"{d} DOF per node need {d * n} x {d * n}")
        if not np.isfinite(A.data).all():
            raise ValueError(f"{where}.{label}: the matrix has non-finite entries")
    out = {}
    for label, A in (("mass", M), ("stiffness", K)):
        amax = float(abs(A).max()) if A.nnz else 0.0
        if amax == 0.0:
            raise ValueError(f"{where}.{label}: the matrix is zero")
        asym = float(abs(A - A.T).max()) / amax if (A - A.T).nnz else 0.0
        out[f"asymmetry_{'M' if label == 'mass' else 'K'}"] = asym
        if asym > SYMMETRY_TOL:
            raise ValueError(f"{where}.{label}: the matrix is not symmetric (max |A - A^T| = {asym:.3g} "
                             f"of max |A|, tolerance {SYMMETRY_TOL:g})")
    M = (0.5 * (M + M.T)).tocsc()
    K = (0.5 * (K + K.T)).tocsc()
    _check_positive_definite(M, f"{where}.mass")
    diagM, diagK = M.diagonal(), K.diagonal()
    lam_max = float(np.max(diagK[diagM > 0] / diagM[diagM > 0]))
    tau = ZERO_EIG_REL * lam_max
    G = rigid_modes(np.asarray(nodes, float), d)
    rq = float(sla.eigvalsh(G.T @ (K @ G), G.T @ (M @ G))[-1])
    out.update(rigid_rayleigh=rq)
    # the rigid motions in K's null space, entry by entry: |K G| against |K| |G| is the relative
    # rounding of the matrices' data (eps for doubles, ~1e-8 for 8-digit text), O(1) where the
    # model is grounded or its coordinates / DOF order do not match K
    res = np.abs(K @ G)
    scl = abs(K) @ np.abs(G)
    rel = np.where(scl > 0, res / np.where(scl > 0, scl, 1.0), 0.0)
    worst = np.unravel_index(int(np.argmax(rel)), rel.shape)
    out["null_space_residual"] = float(rel[worst])
    if rel[worst] > NULL_SPACE_TOL:
        dof, mode = int(worst[0]), int(worst[1])
        kind = ("translation " + "xyz"[mode]) if mode < 3 else ("rotation about " + "xyz"[mode - 3])
        raise ValueError(f"{where}.stiffness: the rigid motions of the nodes are not in K's null space: the rigid "
                         f"{kind} leaves a force {rel[worst]:.3g} of the stiffness it meets at DOF {dof} (node "
                         f"{dof // d if node_ids is None else int(node_ids[dof // d])}, component {dof % d + 1}) "
                         f"(tolerance {NULL_SPACE_TOL:g}): the model is grounded or "
                         f"constrained (a free-free K is needed: interfaces are attached by the scenario), its "
                         f"node coordinates or DOF order do not match K, or its entries carry fewer than ~9 "
                         f"significant digits")
    noise = max(tau, 10.0 * abs(rq))         # the rigid motions' own rounding level
    lam = _lowest_eigenvalues(K, M, 8, noise)
    out["lowest"] = lam.tolist()
    hz = np.sqrt(np.maximum(lam, 0)) / (2 * np.pi)
    if lam[0] < -noise:
        raise ValueError(f"{where}.stiffness: K is not positive semi-definite (lowest eigenvalue {lam[0]:.4g} "
                         f"(rad/s)^2, beyond the rounding level {noise:.3g} of its rigid motions). If the "
                         f"model is sound, its file may carry too few digits for its conditioning (thin or "
                         f"slender solids need more than 11 significant digits): write M and K at full "
                         f"precision (17 digits; NASTRAN: OP4 ascii or binary rather than a DMIG punch)")
    n_zero = int(np.sum(lam <= noise))
    lows = np.round(hz[:min(len(hz), max(n_zero, 6) + 1)], 6).tolist()
    if n_zero > 6:
        raise ValueError(f"{where}.stiffness: K has {n_zero} zero-frequency modes, more than the 6 rigid "
                         f"motions: the model has a mechanism (lowest frequencies {lows} Hz)")
    return out


#: an M whose pivot falls below this fraction of its diagonal entry is singular to rounding
#: (consistent and lumped mass matrices of sound meshes: ratios above ~1e-4)
MASS_PIVOT_TOL = 1e-10
_SWAP_HINT = ("; or the mass and stiffness given the other way round (a free-free K is singular: its six "
              "rigid motions)")


def _check_positive_definite(M, where: str) -> None:
    """M symmetric positive definite: a symmetric-mode LU without row interchanges is M's
    L D L^T (P M P^T = L D L^T), whose pivots have M's inertia (Sylvester's law)."""
    n = M.shape[0]
    try:
        lu = spla.splu(M, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                       options={"SymmetricMode": True})
        piv = lu.U.diagonal()
        symmetric = bool(np.array_equal(lu.perm_r, lu.perm_c))
    except RuntimeError:            # exactly singular
        raise ValueError(f"{where}: M is singular, not positive definite (a DOF without mass? "
                         f"with 6 DOF per node every node needs rotary inertia){_SWAP_HINT}") from None
    if not symmetric:               # pivoting happened: decide on the eigenvalues
        if n > 6000:
            lo = float(spla.eigsh(M, k=1, which="SA", return_eigenvectors=False)[0])
        else:
            lo = float(sla.eigvalsh(M.toarray(), subset_by_index=(0, 0))[0])
        bad = lo <= 0
        detail = f"smallest eigenvalue {lo:.4g}"
    else:
        bad = bool(np.any(piv <= 0))
        detail = f"{int(np.sum(piv <= 0))} non-positive pivot(s) of {n}"
        if not bad:
            # a singular M (a free-free K given as M: its rigid motions) keeps positive pivots of
            # rounding size; a pivot is at most its diagonal entry (a Schur complement of an SPD
            # matrix), so compare each with its own
            diag = M.diagonal()[lu.perm_c.argsort()]
            ratio = piv / np.where(diag > 0, diag, np.inf)
            k = int(np.sum(ratio < MASS_PIVOT_TOL))
            if k:
                raise ValueError(
                    f"{where}: M is singular to rounding ({k} pivot(s) below {MASS_PIVOT_TOL:g} of their "
                    f"diagonal entries, the smallest {float(ratio.min()):.2g}): a DOF without mass?{_SWAP_HINT}")
    if bad:
        raise ValueError(f"{where}: M is not positive definite ({detail}): a DOF without mass? (with 6 "
                         f"DOF per node every node needs rotary inertia; a lumped M with zero rotary "
                         f"inertia is not accepted){_SWAP_HINT}")


def _lowest_eigenvalues(K, M, k: int, tau: float) -> np.ndarray:
    """The ``k`` lowest eigenvalues of (K, M), (rad/s)^2, for classifying the zero-frequency modes:
    dense for small models, else shift-invert about ``-tau`` (an LU: K + tau M may be indefinite
    when rounding makes the rigid eigenvalues slightly negative)."""
    n = K.shape[0]
    k = min(k, n)
    sigma = -max(tau, 1e-300)
    if n <= 1500:      # direct form (M is positive definite; K may be indefinite from rounding)
        return sla.eigh(K.toarray(), M.toarray(), eigvals_only=True, subset_by_index=(0, k - 1))
    lu = spla.splu((K - sigma * M).tocsc())
    op = spla.LinearOperator(K.shape, matvec=lu.solve, dtype=float)
    v0 = np.random.default_rng(12345).standard_normal(n)
    lam = spla.eigsh(K, k=k, M=M, sigma=sigma, which="LM", OPinv=op, v0=v0, return_eigenvectors=False)
    return np.sort(lam)


def _neighbourhood(fe_model, row: int) -> np.ndarray:
    """A node and the nodes sharing an element with it: from the reader's adjacency, or else from
    K's sparsity (nodes coupled by K share an element)."""
    if fe_model.neighbours is not None:
        A = sp.csr_matrix(fe_model.neighbours)
        ids = A.indices[A.indptr[row]:A.indptr[row + 1]]
    else:
        d = int(fe_model.dofs_per_node)
        K = fe_model.K.tocsr()
        cols = np.concatenate([K.indices[K.indptr[r]:K.indptr[r + 1]] for r in range(d * row, d * row + d)])
        ids = cols // d
    return np.unique(np.append(ids, row)).astype(np.int64)


def _imported_patch(fe_model, p, what: str, interface: bool) -> tuple[np.ndarray, np.ndarray]:
    """(node rows, reference point) of an interface or sensor patch on an imported model.

    ``node``: that node (6 DOF: on its own; 3 DOF: a sensor takes the nodes of the elements
    around it, an interface is refused); ``group``: a named node set of the model; ``face``: the
    nodes on that face of the bounding box; ``point`` with ``radius``: the nodes within it;
    ``point`` alone: the nearest node (6 DOF) or it and the nodes of the elements around it."""
    nodes, d = fe_model.nodes, int(fe_model.dofs_per_node)
    point = None if p.point is None else np.asarray(p.point, float)
    if p.node is not None:
        rows = np.flatnonzero(fe_model.node_ids == p.node)
        if len(rows) == 0:
            raise ValueError(f"{what}.node: no node with id {p.node} in the model "
                             f"(ids {int(fe_model.node_ids.min())} .. {int(fe_model.node_ids.max())})")
        row = int(rows[0])
        if d == 3 and interface:
            raise ValueError(f"{what}.node: a node with 3 DOF cannot carry an interface's rotation; "
                             f"give a patch (point with radius, group or face) for a rigid spider")
        ids = np.array([row]) if d == 6 else _neighbourhood(fe_model, row)
        point = nodes[row].copy()
    elif p.group is not None:
        if p.group not in fe_model.groups:
            raise ValueError(f"{what}.group: the model has no node set {p.group!r} "
                             f"(named sets: {sorted(fe_model.groups)})")
        ids = np.unique(np.asarray(fe_model.groups[p.group], np.int64))
        point = nodes[ids].mean(axis=0) if point is None else point
    elif p.face is not None:
        ids = fe.face_nodes(nodes, p.face, tol=1e-9 * float(np.ptp(nodes, axis=0).max()))
        lo, hi = nodes[ids].min(axis=0), nodes[ids].max(axis=0)
        point = 0.5 * (lo + hi)
    elif p.radius is not None:
        ids = np.flatnonzero(np.linalg.norm(nodes - point, axis=1) <= p.radius)
    else:
        row = int(np.argmin(np.linalg.norm(nodes - point, axis=1)))
        ids = np.array([row]) if d == 6 else _neighbourhood(fe_model, row)
        if not interface:
            point = nodes[row].copy()
    if len(ids) == 0:
        raise ValueError(f"{what}: the patch holds no node (give a larger radius)")
    if d == 3:          # with 6 DOF per node the nodal rotations carry the patch's rotation
        _check_fittable(nodes, ids, what, "a rigid fit of nodal translations", "a larger radius, a group or a face")
    return np.asarray(ids, np.int64), point


@dataclass(frozen=True)
class LumpedMass:
    """A lumped mass attached to a patch: point (3,) m, mass kg, inertia (3, 3) kg m^2 about the
    point (component axes), ids: the nodes of its patch."""
    point: np.ndarray
    mass: float
    inertia: np.ndarray
    ids: np.ndarray


def imported_component(name: str, fe_model, spec, where: str | None = None) -> FEComponent:
    """A component from a user's FE model (:class:`sadacs.fe_import.ImportedFE`) and its
    scenario spec (``interfaces``, ``sensors``, ``masses``, ``fixed_interface_modes``): the
    matrices checked (:func:`check_fe_matrices`), the patches attached, the lumped masses added."""
    where = where or f"components.{name}"
    nodes = np.asarray(fe_model.nodes, float)
    ids = np.asarray(fe_model.node_ids)
    if len(np.unique(ids)) != len(ids):
        u, c = np.unique(ids, return_counts=True)
        raise ValueError(f"{where}.nodes: node id(s) {u[c > 1][:10].tolist()} appear more than once")
    M, K = sp.csr_matrix(fe_model.M, dtype=float), sp.csr_matrix(fe_model.K, dtype=float)
    check_fe_matrices(M, K, nodes, fe_model.dofs_per_node, where, ids)
    M, K = (0.5 * (M + M.T)).tocsr(), (0.5 * (K + K.T)).tocsr()

    def node_sets(kind: str) -> list[NodeSet]:
        out = []
        for pname, p in getattr(spec, kind).items():
            rows, point = _imported_patch(fe_model, p, f"{where}.{kind}.{pname}", kind == "interfaces")
            out.append(NodeSet(pname, point, rows))
        return out

    interfaces, sensors = node_sets("interfaces"), node_sets("sensors")
    _check_disjoint(name, interfaces, ids)
    n_interior = int(fe_model.dofs_per_node) * (len(nodes) - len(set().union(*[set(i.nodes.tolist()) for i in interfaces])))
    if spec.fixed_interface_modes > n_interior:
        raise ValueError(f"{where}.fixed_interface_modes: {spec.fixed_interface_modes} asked, but the model "
                         f"has only {n_interior} interior degrees of freedom, so at most {n_interior} "
                         f"fixed-interface modes exist")
    comp = FEComponent(name, nodes, M, K, tuple(interfaces), tuple(sensors), int(spec.fixed_interface_modes),
                       None, {"kind": "imported", "source": fe_model.source, "component": spec.model_dump()},
                       int(fe_model.dofs_per_node))
    masses = [LumpedMass(np.asarray(m.point, float), float(m.mass), np.asarray(m.inertia, float),
                         _imported_patch(fe_model, m, f"{where}.masses.{i}", False)[0])
              for i, m in enumerate(getattr(spec, "masses", []))]
    return with_lumped_masses(comp, masses)
