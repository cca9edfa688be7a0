"""Solid finite-element models from users' tetrahedral or hexahedral mesh files.

The file is read with meshio (any format it knows: gmsh ``.msh`` 2.2/4.1, Abaqus ``.inp``,
VTK/VTU, MED, ...) and the linear-elastic stiffness and consistent mass are assembled with
scikit-fem (``skfem``).  Both are optional dependencies, imported only when a mesh is built::

    pip install meshio scikit-fem

Units and frames
----------------
The mesh frame is the component frame.  Coordinates are in m after multiplication by
``scale`` (``scale=1e-3`` for a file in mm); E in Pa, rho in kg/m^3, so M is in kg and K in N/m.

Elements
--------
``"tet10"``
    Quadratic (P2) tetrahedra.  On a 4-node ``tetra`` mesh scikit-fem adds one node at the
    midpoint of every edge (straight-sided elements); a 10-node ``tetra10`` mesh keeps its own
    mid-edge nodes, which may be curved (isoparametric).  Quadrature exact for the stiffness
    and mass of straight-sided elements (order 4).
``"tet4"``
    Linear (P1) tetrahedra.  Constant strain: they lock in bending and are far too stiff on
    the meshes one would use for tet10; kept for checks only.  On a ``tetra10`` mesh the
    mid-edge nodes are ignored.
``"hex27"``
    Triquadratic Lagrange hexahedra (scikit-fem ``ElementHex2``), 3x3x3 Gauss, the same element
    as ``sadacs.fe``'s ``hex27``.  On an 8-node ``hexahedron`` mesh the mid-edge, mid-face and
    centre nodes are added.
``"hex8"``
    Trilinear hexahedra (``ElementHex1``), 2x2x2 Gauss; locks in bending like tet4.
``"auto"``
    tet10 for tetrahedra, hex27 for hexahedra.

Nodes and DOF order
-------------------
The component's nodes are the element's DOF locations (scikit-fem ``basis.doflocs``): first
the file's points that are nodes of the model, in the file's order, then the nodes added by
the element (mid-edge, mid-face, centre), in scikit-fem's order.  Points referenced by no
volume element (construction points, nodes of other parts, mid-edge nodes a linear element
ignores) are dropped silently.  ``node_ids`` are 1-based positions in the file's point list
(meshio keeps the file's node order but not gmsh's node tags; the two agree when the tags run
1..N in file order, as gmsh usually writes them); added nodes are numbered on from
``len(points) + 1``.  DOF ``3*i + j`` is the displacement (m) of node ``i``
along axis ``j`` (node-major), as in :mod:`sadacs.fe`.

scikit-fem numbers its vector DOFs per mesh entity (vertices, then edges, facets, element
interiors), the three components of one scalar DOF consecutively; this module derives the
permutation to node-major order from the element DOF tables rather than assuming it.

Cost
----
scikit-fem evaluates the weak form once per pair of element basis functions (30 x 30 for
tet10, 81 x 81 for hex27), each time vectorised over all elements: about 1.5 s per 1000 tet10
elements on a laptop-class core, plus a fixed few seconds for hex27.

Named groups
------------
A group (gmsh physical group, meshio ``cell_sets`` / ``point_sets``) becomes the node set
lying on its cells: for a surface group all nodes on its faces, including the mid-edge and
mid-face nodes the element adds; for a line group the nodes on its edges; for a volume group
all nodes of its elements; for a point set the listed points that are nodes of the model.
"""
from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from .fe_import import ImportedFE, file_digest

__all__ = ["ELEMENTS", "VOLUME_CELL_TYPES", "read_mesh", "mesh_fe"]

#: Element names accepted by :func:`read_mesh` and :func:`mesh_fe` (besides ``"auto"``).
ELEMENTS = ("tet10", "tet4", "hex27", "hex8")

#: meshio volume cell types read: name -> (family, nodes per cell).
VOLUME_CELL_TYPES = {
    "tetra": ("tet", 4),
    "tetra10": ("tet", 10),
    "hexahedron": ("hex", 8),
    "hexahedron27": ("hex", 27),
}

_FAMILY_OF_ELEMENT = {"tet10": "tet", "tet4": "tet", "hex27": "hex", "hex8": "hex"}
_AUTO_ELEMENT = {"tet": "tet10", "hex": "hex27"}
_CORNERS = {"tet": 4, "hex": 8}
#: Quadrature order per element: exact stiffness and mass on straight-sided / parallelepiped
#: cells (hex: scikit-fem's default for ElementHex2 would be 7x7x7 points).
_INTORDER = {"tet10": 4, "tet4": 2, "hex27": 4, "hex8": 2}

#: meshio cell types usable as (parts of) groups -> (topological dimension, corner vertices).
_GROUP_CELLS = {
    "vertex": (0, 1),
    "line": (1, 2), "line3": (1, 2),
    "triangle": (2, 3), "triangle6": (2, 3),
    "quad": (2, 4), "quad8": (2, 4), "quad9": (2, 4),
    "tetra": (3, 4), "tetra10": (3, 4),
    "hexahedron": (3, 8), "hexahedron20": (3, 8), "hexahedron27": (3, 8),
}

#: A flat or folded element: |det J| below this times (element size)^3 counts as degenerate.
_DEGENERATE_TOL = 1e-9


# --------------------------------------------------------------------------------------
# optional dependencies
# --------------------------------------------------------------------------------------
def _require(module: str):
    """Import meshio or skfem, or raise an ImportError saying how to install them."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            f"sadacs.mesh_import needs meshio and scikit-fem ({module!r} is missing): "
            f"pip install meshio scikit-fem") from exc


# --------------------------------------------------------------------------------------
# public API
# --------------------------------------------------------------------------------------
def read_mesh(path: str | Path, E: float, nu: float, rho: float, element: str = "auto",
              scale: float = 1.0) -> ImportedFE:
    """Read a tetrahedral or hexahedral mesh file and assemble its linear-elastic M and K.

    Parameters
    ----------
    path : a mesh file meshio can read (format from the file extension).
    E : Pa, Young's modulus > 0.    nu : Poisson's ratio in (-1, 0.5).
    rho : kg/m^3, density > 0.
    element : ``"auto"`` or one of :data:`ELEMENTS` (see the module docstring).
    scale : m per file length unit (1.0 for a file in m, 1e-3 for mm), > 0.

    Returns
    -------
    ImportedFE with ``dofs_per_node = 3``, nodes (n, 3) in m, M (kg) and K (N/m) in node-major
    DOF order, ``neighbours`` (nodes sharing an element), ``groups`` (the file's named groups,
    see the module docstring) and ``source`` = {"format": "mesh", "file", "sha256", "element",
    "E", "nu", "rho", "scale"}.

    The file must hold volume cells of exactly one of the types in :data:`VOLUME_CELL_TYPES`
    (cells split over several blocks, as gmsh writes one block per entity, are joined; cells
    repeated verbatim, as msh 2.2 writes an element once per physical group, are kept once).
    Lower-dimensional cells only define groups.  Raises ValueError for a file without volume
    cells, with several or unsupported volume cell types, or with inverted / degenerate
    elements.
    """
    meshio = _require("meshio")
    path = Path(path)
    scale = float(scale)
    if not (np.isfinite(scale) and scale > 0.0):
        raise ValueError(f"scale must be a positive number (m per file unit), got {scale}")
    mesh = meshio.read(path)
    cell_type, cells = _volume_cells(mesh, path.name)
    cells = _drop_repeated_rows(cells)
    points = np.asarray(mesh.points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"{path.name}: points must be 3-D, got shape {points.shape}")
    model = mesh_fe(points * scale, cells, cell_type, E, nu, rho, element=element,
                    groups=_file_groups(mesh))
    source = {"format": "mesh", "file": path.name, "sha256": file_digest(path),
              "element": model.source["element"], "E": float(E), "nu": float(nu),
              "rho": float(rho), "scale": scale}
    return dataclasses.replace(model, source=source)


def mesh_fe(points: np.ndarray, cells: np.ndarray, cell_type: str, E: float, nu: float,
            rho: float, element: str = "auto", groups: dict | None = None) -> ImportedFE:
    """Assemble the linear-elastic M and K of an in-memory tetrahedral or hexahedral mesh.

    Parameters
    ----------
    points : (np, 3) float, m, mesh (= component) frame.
    cells : (ne, k) int, point indices per cell in meshio's (VTK's) local node order, with
        positive orientation (right-handed: for a tetra, (p1-p0) x (p2-p0) . (p3-p0) > 0; for a
        hexahedron, face 0-1-2-3 counter-clockwise seen from face 4-5-6-7).
    cell_type : one of :data:`VOLUME_CELL_TYPES` (k = 4, 10, 8, 27).
    E, nu, rho : Pa, -, kg/m^3.
    element : ``"auto"`` or one of :data:`ELEMENTS`, of the cells' family.
    groups : name -> node set, given as a 1-D int array of point indices, a pair
        ``(meshio cell type, (m, k) int array of point indices)`` of vertex / line / triangle /
        quad / volume cells, or a list of such pairs.  Cells must be entities of the volume
        mesh (faces of its elements, ...).

    Returns
    -------
    ImportedFE: node_ids, nodes (n, 3) m, M kg and K N/m as (3n, 3n) csr in node-major DOF
    order (DOF 3*i + j = displacement of node i along axis j), neighbours (n, n) csr
    (nonzero where two nodes share an element, diagonal included), groups name -> sorted row
    indices, source {"format": "arrays", "cell_type", "sha256" (of points and cells),
    "element", "E", "nu", "rho"}.

    Points that no cell references are dropped silently (see the module docstring).  Raises
    ValueError for bad shapes or indices, an unknown element name, an element of the other
    family, repeated elements, and inverted or degenerate elements (det J <= 0 at a quadrature
    point or a corner).
    """
    skfem = _require("skfem")
    _require("meshio")  # scikit-fem's meshio bridge supplies the hexahedron node maps
    E, nu, rho = _check_material(E, nu, rho)
    points, cells, family = _check_arrays(points, cells, cell_type)
    element = _check_element(element, family, cell_type)
    digest = hashlib.sha256(np.ascontiguousarray(points).tobytes()
                            + np.ascontiguousarray(cells, dtype=np.int64).tobytes()).hexdigest()
    source = {"format": "arrays", "cell_type": cell_type, "sha256": digest,
              "element": element, "E": E, "nu": nu, "rho": rho}

    # a linear element uses the corners only; its mid-side points become unreferenced
    if element in ("tet4", "hex8") and cells.shape[1] > _CORNERS[family]:
        cells = cells[:, :_CORNERS[family]]
        cell_type = "tetra" if family == "tet" else "hexahedron"
    _check_repeated_elements(cells[:, :_CORNERS[family]])

    used = np.unique(cells)  # referenced points, in file order
    local = np.full(points.shape[0], -1, dtype=np.int64)
    local[used] = np.arange(used.size)
    p_used, c_used = points[used], local[cells]

    mesh, perm = _skfem_mesh(skfem, p_used, c_used, cell_type)
    _check_jacobians(skfem, mesh, family)

    scalar = {"tet10": skfem.ElementTetP2, "tet4": skfem.ElementTetP1,
              "hex27": skfem.ElementHex2, "hex8": skfem.ElementHex1}[element]()
    basis = skfem.Basis(mesh, skfem.ElementVector(scalar), intorder=_INTORDER[element])
    dofs = skfem.assembly.Dofs(mesh, scalar)
    sdofs = dofs.element_dofs  # (k_el, ne) scalar DOFs per element
    n = int(dofs.N)

    vec_of = _vector_dof_table(basis.element_dofs, sdofs, n)  # (n, 3) skfem vector DOFs
    point_of = _point_of_dof(sdofs, c_used, perm, n)          # (n,) used point or -1
    doflocs = basis.doflocs[:, vec_of[:, 0]].T                # (n, 3) m
    has_point = point_of >= 0
    tol = 1e-9 * max(float(np.ptp(p_used, axis=0).max()), 1e-300)
    if not np.allclose(doflocs[has_point], p_used[point_of[has_point]], rtol=0.0, atol=tol):
        raise RuntimeError("scikit-fem's DOF locations do not match the mesh points: "
                           "the node-order convention assumed here does not hold")

    order, row_of = _node_order(point_of)  # row i is scalar DOF order[i]
    nodes = doflocs[order].copy()
    n_file = int(has_point.sum())
    nodes[:n_file] = p_used[point_of[order[:n_file]]]  # the file's own coordinates
    node_ids = np.concatenate([used[point_of[order[:n_file]]] + 1,
                               points.shape[0] + 1 + np.arange(n - n_file)]).astype(np.int64)

    # assembly, then node-major reordering: DOF 3*row + j <- skfem DOF vec_of[dof, j]
    K = skfem.asm(_stiffness_form(skfem, E, nu), basis)
    M = skfem.asm(_mass_form(skfem, rho), basis)
    perm_nm = vec_of[order].reshape(-1)
    K = _symmetric(sp.csr_matrix(K)[perm_nm][:, perm_nm])
    M = _symmetric(sp.csr_matrix(M)[perm_nm][:, perm_nm])

    rows = row_of[sdofs]  # (k_el, ne) node rows per element
    neighbours = _neighbours(rows, n)
    node_groups = {name: _group_rows(name, g, mesh, dofs, local, point_of, row_of)
                   for name, g in (groups or {}).items()}
    return ImportedFE(node_ids, nodes, M, K, 3, neighbours, node_groups, source)


# --------------------------------------------------------------------------------------
# input checks
# --------------------------------------------------------------------------------------
def _check_material(E, nu, rho) -> tuple[float, float, float]:
    E, nu, rho = float(E), float(nu), float(rho)
    if not (np.isfinite(E) and E > 0.0):
        raise ValueError(f"Young's modulus E must be > 0 Pa, got {E}")
    if not (-1.0 < nu < 0.5):
        raise ValueError(f"Poisson's ratio nu must lie in (-1, 0.5), got {nu}")
    if not (np.isfinite(rho) and rho > 0.0):
        raise ValueError(f"density rho must be > 0 kg/m^3, got {rho}")
    return E, nu, rho


def _check_arrays(points, cells, cell_type) -> tuple[np.ndarray, np.ndarray, str]:
    if cell_type not in VOLUME_CELL_TYPES:
        raise ValueError(f"unsupported cell type {cell_type!r}; supported volume cells: "
                         f"{', '.join(VOLUME_CELL_TYPES)}")
    family, k = VOLUME_CELL_TYPES[cell_type]
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or not np.all(np.isfinite(points)):
        raise ValueError(f"points must be a finite (n, 3) array in m, got shape {points.shape}")
    cells = np.asarray(cells)
    if cells.ndim != 2 or cells.shape[1] != k or cells.shape[0] == 0:
        raise ValueError(f"{cell_type} cells must be a non-empty (ne, {k}) array, "
                         f"got shape {cells.shape}")
    if not np.issubdtype(cells.dtype, np.integer):
        raise ValueError(f"cells must hold integer point indices, got dtype {cells.dtype}")
    cells = cells.astype(np.int64)
    if cells.min() < 0 or cells.max() >= points.shape[0]:
        raise ValueError(f"cells refer to point indices outside 0..{points.shape[0] - 1}")
    return points, cells, family


def _check_element(element, family: str, cell_type: str) -> str:
    if element == "auto":
        return _AUTO_ELEMENT[family]
    if element not in ELEMENTS:
        raise ValueError(f"unknown element {element!r}; expected 'auto' or one of {ELEMENTS}")
    if _FAMILY_OF_ELEMENT[element] != family:
        raise ValueError(f"element {element!r} does not fit {cell_type} cells "
                         f"(use one of the {family} elements)")
    return element


def _check_repeated_elements(corners: np.ndarray) -> None:
    """Two cells on the same corner set would count the material twice."""
    key = np.sort(corners, axis=1)
    if len(np.unique(key, axis=0)) < len(key):
        raise ValueError("the mesh repeats elements (cells with the same corner nodes); "
                         "the material would be counted twice")


def _check_jacobians(skfem, mesh, family: str) -> None:
    """Refuse inverted or degenerate cells: det J <= 0 at a quadrature point or corner.

    det J is evaluated with scikit-fem's own geometric mapping (isoparametric for curved
    cells) in scikit-fem's node order, whose sign for a correctly oriented meshio cell is
    +1 for tetrahedra and -1 for hexahedra (scikit-fem's hexahedron is numbered left-handed).
    """
    from skfem.quadrature import get_quadrature

    sign = {"tet": 1.0, "hex": -1.0}[family]
    Xq, _ = get_quadrature(mesh.elem.refdom, 4)
    X = np.hstack([Xq, type(mesh).init_refdom().p])  # reference points (3, nq)
    with np.errstate(all="ignore"):
        DF = mesh.mapping().DF(X)  # (3, 3, ne, nq)
        det = sign * np.linalg.det(np.moveaxis(DF, (0, 1), (-2, -1)))  # (ne, nq)
    corners = mesh.p[:, mesh.t]  # (3, nc, ne)
    size = np.ptp(corners, axis=1).max(axis=0)  # m, longest bounding-box edge per element
    bad_det = ~(det > _DEGENERATE_TOL * size[:, None] ** 3)
    bad = np.flatnonzero(bad_det.any(axis=1))
    if bad.size:
        inverted = np.flatnonzero((det < -_DEGENERATE_TOL * size[:, None] ** 3).any(axis=1))
        raise ValueError(
            f"{bad.size} of {mesh.nelements} elements have a non-positive Jacobian "
            f"determinant ({inverted.size} inverted - nodes in left-handed order or folded - "
            f"the others degenerate/flat); first bad element indices: {bad[:10].tolist()}")


# --------------------------------------------------------------------------------------
# scikit-fem mesh and DOF tables
# --------------------------------------------------------------------------------------
def _skfem_mesh(skfem, points: np.ndarray, cells: np.ndarray, cell_type: str):
    """The scikit-fem mesh of meshio-ordered cells, and the local node permutation.

    Returns (mesh, perm): local node r of scikit-fem's element (row r of its DOF table
    ``Dofs.element_dofs``, for r below the number of nodes per input cell) is input node
    ``perm[r]`` of the meshio cell.  scikit-fem's own meshio reader uses the same maps.
    """
    from skfem.io.meshio import INV_HEX_MAPPING

    mesh_class, perm = {
        "tetra": (skfem.MeshTet1, np.arange(4)),
        "tetra10": (skfem.MeshTet2, np.arange(10)),
        "hexahedron": (skfem.MeshHex1, np.asarray(INV_HEX_MAPPING[:8])),
        "hexahedron27": (skfem.MeshHex2, np.asarray(INV_HEX_MAPPING)),
    }[cell_type]
    p = np.ascontiguousarray(points.T)
    t = np.ascontiguousarray(cells[:, perm].T)
    return mesh_class(p, t), perm


def _vector_dof_table(vec_edofs: np.ndarray, scalar_edofs: np.ndarray, n: int) -> np.ndarray:
    """(n, 3) table: skfem vector DOF of component j at scalar DOF s.

    ``ElementVector`` numbers its local DOFs scalar-DOF-major: local DOF 3a + j is component j
    of the element's scalar DOF a.  Built from the two element DOF tables and checked to be a
    consistent one-to-one map.
    """
    k, ne = scalar_edofs.shape
    v = vec_edofs.reshape(k, 3, ne)  # v[a, j, e]
    table = np.full((n, 3), -1, dtype=np.int64)
    for j in range(3):
        table[scalar_edofs.ravel(), j] = v[:, j, :].ravel()
    consistent = all(np.array_equal(table[scalar_edofs, j], v[:, j, :]) for j in range(3))
    if (not consistent or table.min() < 0
            or not np.array_equal(np.sort(table.ravel()), np.arange(3 * n))):
        raise RuntimeError("unexpected scikit-fem vector DOF numbering")
    return table


def _point_of_dof(scalar_edofs: np.ndarray, cells: np.ndarray, perm: np.ndarray,
                  n: int) -> np.ndarray:
    """(n,) input point index of each scalar DOF, -1 for the nodes the element adds."""
    k_in = min(len(perm), scalar_edofs.shape[0])
    d = scalar_edofs[:k_in]            # (k_in, ne)
    pts = cells[:, perm[:k_in]].T      # (k_in, ne)
    point_of = np.full(n, -1, dtype=np.int64)
    point_of[d.ravel()] = pts.ravel()
    if not np.array_equal(point_of[d], pts):
        raise RuntimeError("scikit-fem's element DOF table does not match the cells' nodes")
    return point_of


def _stiffness_form(skfem, E: float, nu: float):
    """Isotropic linear elasticity, lam div(u) div(v) + 2 mu eps(u) : eps(v) (N/m per m^3).

    The same bilinear form as ``skfem.models.elasticity.linear_elasticity(lam, mu)`` (Lame
    parameters from ``lame_parameters(E, nu)``), written without building the stress tensor:
    scikit-fem evaluates a form once per pair of element basis functions, and this spelling
    assembles about three times faster (the test suite checks that both agree).
    """
    from skfem.helpers import ddot, div, sym_grad
    from skfem.models.elasticity import lame_parameters

    lam, mu = lame_parameters(E, nu)

    @skfem.BilinearForm
    def stiffness(u, v, w):
        return lam * div(u) * div(v) + 2.0 * mu * ddot(sym_grad(u), sym_grad(v))

    return stiffness


def _mass_form(skfem, rho: float):
    """Consistent mass, rho u . v (rho in kg/m^3)."""
    from skfem.helpers import dot

    @skfem.BilinearForm
    def mass(u, v, w):
        return rho * dot(u, v)

    return mass


def _node_order(point_of: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Node rows: the DOFs at the file's points first, in the file's order, then the nodes the
    element adds, in scikit-fem's order.  Returns (order, row_of): row i is scalar DOF
    ``order[i]``, scalar DOF s is row ``row_of[s]``."""
    has_point = point_of >= 0
    order = np.concatenate([np.flatnonzero(has_point)[np.argsort(point_of[has_point])],
                            np.flatnonzero(~has_point)])
    row_of = np.empty(len(order), dtype=np.int64)
    row_of[order] = np.arange(len(order))
    return order, row_of


def _symmetric(A: sp.spmatrix) -> sp.csr_matrix:
    A = sp.csr_matrix(0.5 * (A + A.T))
    A.sort_indices()
    return A


def _neighbours(rows: np.ndarray, n: int) -> sp.csr_matrix:
    """(n, n) csr, 1 where two node rows share an element (``rows``: (k, ne))."""
    k, ne = rows.shape
    elem = np.broadcast_to(np.arange(ne), (k, ne))
    B = sp.csr_matrix((np.ones(k * ne, dtype=np.int32), (elem.ravel(), rows.ravel())),
                      shape=(ne, n))
    A = (B.T @ B).tocsr()
    A.data[:] = 1
    return A.astype(np.int8)


# --------------------------------------------------------------------------------------
# groups
# --------------------------------------------------------------------------------------
def _match_rows(table: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Index into ``table`` (m, k) of each row of ``query`` (q, k), both read as unordered
    vertex sets; -1 where a query row is absent."""
    a, b = np.sort(table, axis=1), np.sort(query, axis=1)
    _, inv = np.unique(np.vstack([a, b]), axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    where = np.full(inv.max() + 1, -1, dtype=np.int64)
    where[inv[:len(a)]] = np.arange(len(a))
    return where[inv[len(a):]]


def _group_rows(name, spec, mesh, dofs, local, point_of, row_of) -> np.ndarray:
    """Sorted node rows of one group (see :func:`mesh_fe` for the forms of ``spec``)."""
    n_pts_used = int(local.max()) + 1
    dof_of_point = np.full(n_pts_used, -1, dtype=np.int64)
    dof_of_point[point_of[point_of >= 0]] = np.flatnonzero(point_of >= 0)
    if isinstance(spec, tuple):
        parts = [spec]
    elif isinstance(spec, list) and spec and all(isinstance(p, tuple) for p in spec):
        parts = spec
    else:
        parts = [np.asarray(spec, dtype=np.int64).ravel()]  # a point set
    found = []
    for part in parts:
        if not isinstance(part, tuple):  # a point set
            pts = part
            if pts.size and (pts.min() < 0 or pts.max() >= local.size):
                raise ValueError(f"group {name!r}: point index out of range")
            lp = local[pts]
            lp = lp[lp >= 0]
            d = dof_of_point[lp]
            found.append(d[d >= 0])  # points that are not nodes of the model are left out
            continue
        ctype, cells = part
        if ctype not in _GROUP_CELLS:
            raise ValueError(f"group {name!r}: unsupported cell type {ctype!r} "
                             f"(supported: {', '.join(_GROUP_CELLS)})")
        dim, nc = _GROUP_CELLS[ctype]
        cells = np.asarray(cells, dtype=np.int64).reshape(-1, np.shape(cells)[-1])
        if cells.size == 0:
            continue
        lc = local[cells[:, :nc]]
        # the mesh's vertices are scalar DOFs 0..nvertices-1 (vertex v carries DOF v)
        vert = np.where(lc >= 0, dof_of_point[np.maximum(lc, 0)], -1)
        if (vert < 0).any() or (vert >= mesh.nvertices).any():
            raise ValueError(f"group {name!r}: its {ctype} cells use points that are not "
                             f"vertices of the volume mesh")
        if dim == 0:
            found.append(vert.ravel())
            continue
        table = {1: mesh.edges, 2: mesh.facets, 3: mesh.t}[dim].T
        idx = _match_rows(table, vert)
        if (idx < 0).any():
            what = {1: "edges", 2: "faces", 3: "elements"}[dim]
            raise ValueError(f"group {name!r}: {int((idx < 0).sum())} of {len(idx)} {ctype} "
                             f"cells are not {what} of the volume mesh")
        if dim == 1:
            found.append(mesh.edges[:, idx].ravel())
            if dofs.edge_dofs.size:
                found.append(dofs.edge_dofs[:, idx].ravel())
        elif dim == 2:
            found.append(dofs.get_facet_dofs(idx).all())
        else:
            found.append(dofs.element_dofs[:, idx].ravel())
    d = np.concatenate(found) if found else np.zeros(0, dtype=np.int64)
    return np.unique(row_of[d.astype(np.int64)])


def _volume_cells(mesh, fname: str) -> tuple[str, np.ndarray]:
    """The volume cells of a meshio mesh: (cell type, (ne, k) int), blocks of a type joined."""
    vol = [b for b in mesh.cells if b.dim == 3]
    if not vol:
        found = sorted({b.type for b in mesh.cells}) or ["none"]
        raise ValueError(
            f"{fname}: no volume cells (tetra, tetra10, hexahedron, hexahedron27); found cell "
            f"types: {', '.join(found)}. (gmsh writes only the elements of physical groups once "
            f"any is defined: add a physical volume, or set Mesh.SaveAll = 1.)")
    types = sorted({b.type for b in vol})
    unsupported = [t for t in types if t not in VOLUME_CELL_TYPES]
    if unsupported:
        raise ValueError(f"{fname}: unsupported volume cells {', '.join(unsupported)} "
                         f"(supported: {', '.join(VOLUME_CELL_TYPES)})")
    if len(types) > 1:
        raise ValueError(f"{fname}: mixes volume cell types {', '.join(types)}; a model must "
                         f"use one type")
    return types[0], np.concatenate([np.asarray(b.data) for b in vol], axis=0)


def _drop_repeated_rows(cells: np.ndarray) -> np.ndarray:
    """Keep one copy of cells repeated verbatim, in first-appearance order."""
    _, first = np.unique(cells, axis=0, return_index=True)
    return cells[np.sort(first)]


def _file_groups(mesh) -> dict:
    """Named groups of a meshio mesh as :func:`mesh_fe` ``groups``.

    * ``cell_sets`` (gmsh 4.1 physical groups, Abaqus element sets, ...): name -> per cell
      block the indices of its cells; keys starting with ``gmsh:`` are meshio's bookkeeping.
    * gmsh physical groups seen only as ``field_data`` name -> [tag, dim] plus the per-block
      cell data ``gmsh:physical`` (msh 2.2): the cells of dimension dim tagged tag.
    * ``point_sets`` (Abaqus node sets, ...): name -> point indices.
    """
    groups: dict = {}
    for name, per_block in (mesh.cell_sets or {}).items():
        if name.startswith("gmsh:"):
            continue
        parts = [(b.type, np.asarray(b.data)[np.asarray(idx, dtype=np.int64)])
                 for b, idx in zip(mesh.cells, per_block)
                 if idx is not None and len(idx) and b.type in _GROUP_CELLS]
        if parts:
            groups[name] = parts
    physical = (mesh.cell_data or {}).get("gmsh:physical")
    if physical is not None and len(physical) == len(mesh.cells):
        for name, value in (mesh.field_data or {}).items():
            value = np.asarray(value).ravel()
            if name in groups or value.size < 2:
                continue
            tag, dim = value[:2]
            parts = [(b.type, np.asarray(b.data)[np.asarray(tags) == tag])
                     for b, tags in zip(mesh.cells, physical)
                     if b.dim == dim and b.type in _GROUP_CELLS]
            parts = [p for p in parts if len(p[1])]
            if parts:
                groups[name] = parts
    for name, pts in (mesh.point_sets or {}).items():
        groups.setdefault(name, np.asarray(pts, dtype=np.int64).ravel())
    return groups
