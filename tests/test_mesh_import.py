"""Tests of :mod:`sadacs.mesh_import`: solid FE models from tetrahedral / hexahedral meshes.

Notation: nodes X (n, 3) m; DOF 3*i + j = displacement of node i along axis j; M (kg), K (N/m)
the assembled consistent mass and stiffness (3n, 3n).  G (3n, 6) holds the rigid motions about
the frame origin: columns 0..2 the translations e_j, columns 3..5 the small rotations e_k x X.

Meshes are built in the tests: tetrahedra by scikit-fem's ``MeshTet.init_tensor`` (each box
cell split in 6 tets, then reoriented right-handed as meshio / gmsh expect), hexahedra by
``sadacs.fe.box_mesh``, whose hex8 node order is meshio's (VTK's).
"""
from __future__ import annotations

import subprocess
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

meshio = pytest.importorskip("meshio")
skfem = pytest.importorskip("skfem")

from sadacs import fe  # noqa: E402
from sadacs import mesh_import  # noqa: E402
from sadacs.fe_import import file_digest  # noqa: E402
from sadacs.mesh_import import mesh_fe, read_mesh  # noqa: E402

E_AL, NU_AL, RHO_AL = 70e9, 0.33, 2700.0  # aluminium: Pa, -, kg/m^3
PLATE_SIZE = (2.0, 0.2, 0.02)             # m
PLATE_CORNER = (0.0, -0.1, -0.01)         # m: root face x = 0, mid-plane z = 0

#: meshio (VTK) tetra10 mid-edge nodes 4..9: the corner pairs of their edges.
TETRA10_EDGES = ((0, 1), (1, 2), (0, 2), (0, 3), (1, 3), (2, 3))


# --------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------
from .test_fe import rigid_modes  # noqa: E402  (the tests' own rigid fields, independent of sadacs)


def dofs_of(rows) -> np.ndarray:
    return (3 * np.asarray(rows)[:, None] + np.arange(3)).ravel()


def tet_box(size, corner, divisions) -> tuple[np.ndarray, np.ndarray]:
    """4-node tetrahedral mesh of a box: points (n, 3) m, cells (ne, 4), right-handed."""
    axes = [c + s * np.linspace(0.0, 1.0, d + 1) for s, c, d in zip(size, corner, divisions)]
    m = skfem.MeshTet.init_tensor(*axes)
    points, cells = m.p.T.copy(), m.t.T.copy()
    a, b, c, d = (points[cells[:, i]] for i in range(4))
    left = np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a) < 0.0
    cells[left] = cells[left][:, [0, 2, 1, 3]]  # skfem orients half its tets left-handed
    return points, cells


def hex_box(size, corner, divisions) -> tuple[np.ndarray, np.ndarray]:
    """8-node hexahedral mesh of a box in meshio order (= sadacs.fe's hex8 order)."""
    return fe.box_mesh(size, corner, divisions, "hex8")


def tetra10_of(points, cells) -> tuple[np.ndarray, np.ndarray]:
    """The straight-sided 10-node version of a 4-node mesh, mid-edge nodes in meshio order,
    built from the VTK/meshio convention independently of scikit-fem."""
    edges = np.concatenate([np.sort(cells[:, list(e)], axis=1) for e in TETRA10_EDGES])
    uniq, inv = np.unique(edges, axis=0, return_inverse=True)
    mids = 0.5 * (points[uniq[:, 0]] + points[uniq[:, 1]])
    mid_ids = len(points) + inv.reshape(len(TETRA10_EDGES), len(cells)).T
    return np.vstack([points, mids]), np.hstack([cells, mid_ids])


#: meshio (VTK) hexahedron27 node -> offsets (i, j, k) in {0, 1, 2}^3 of the 3x3x3 grid of a
#: cell: corners, the edges (0-1, 1-2, 2-3, 3-0, 4-5, 5-6, 6-7, 7-4, 0-4, 1-5, 2-6, 3-7), the
#: faces (x-, x+, y-, y+, z-, z+), the centre.
HEX27_VTK_OFFSETS = np.array([
    [0, 0, 0], [2, 0, 0], [2, 2, 0], [0, 2, 0], [0, 0, 2], [2, 0, 2], [2, 2, 2], [0, 2, 2],
    [1, 0, 0], [2, 1, 0], [1, 2, 0], [0, 1, 0], [1, 0, 2], [2, 1, 2], [1, 2, 2], [0, 1, 2],
    [0, 0, 1], [2, 0, 1], [2, 2, 1], [0, 2, 1],
    [0, 1, 1], [2, 1, 1], [1, 0, 1], [1, 2, 1], [1, 1, 0], [1, 1, 2], [1, 1, 1],
])


def hexahedron27_box(size, corner, divisions) -> tuple[np.ndarray, np.ndarray]:
    """27-node hexahedral mesh of a box in meshio order, from sadacs.fe's hex27 mesh (whose
    local node a = i + 3 j + 9 k sits at grid offset (i, j, k))."""
    nodes, elements = fe.box_mesh(size, corner, divisions, "hex27")
    o = HEX27_VTK_OFFSETS
    return nodes, elements[:, o[:, 0] + 3 * o[:, 1] + 9 * o[:, 2]]


def write_msh22(path, points, blocks, physical=None, names=None):
    """Write a gmsh msh 2.2 file with meshio: blocks [(cell type, cells)], physical tags per
    block (0 = none, gmsh's convention), names {name: [tag, dim]} (meshio's field_data)."""
    physical = physical or [0] * len(blocks)
    mio = meshio.Mesh(points, blocks, field_data=names or {}, cell_data={
        "gmsh:physical": [np.full(len(c), t) for (_, c), t in zip(blocks, physical)],
        "gmsh:geometrical": [np.full(len(c), 1) for _, c in blocks]})
    meshio.write(path, mio, file_format="gmsh22", binary=False)


def match_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """idx with a[idx] == b (coincident points), asserted."""
    from scipy.spatial import cKDTree

    dist, idx = cKDTree(a).query(b)
    assert dist.max() < 1e-12
    return idx


def clamped_frequencies(nodes, M, K, clamped_rows, k: int) -> np.ndarray:
    """Lowest k natural frequencies (Hz) with every DOF of ``clamped_rows`` fixed."""
    free = np.setdiff1d(np.arange(K.shape[0]), dofs_of(clamped_rows))
    Kf, Mf = K[free][:, free].tocsc(), M[free][:, free].tocsc()
    w2 = spla.eigsh(Kf, k=k, M=Mf, sigma=0.0, which="LM", return_eigenvectors=False)
    return np.sqrt(np.sort(w2)) / (2.0 * np.pi)


def box_inertia(size, corner, rho):
    """(mass kg, centre of mass m, inertia about it kg m^2) of a homogeneous box."""
    a, b, c = size
    m = rho * a * b * c
    com = np.asarray(corner) + 0.5 * np.asarray(size)
    return m, com, m / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])


SMALL_BOX = dict(size=(0.3, 0.2, 0.1), corner=(0.1, -0.2, 0.05))


@lru_cache(maxsize=None)
def small_model(kind: str):
    """A coarse box model: (points, cells, cell type, element), and its ImportedFE."""
    size, corner = SMALL_BOX["size"], SMALL_BOX["corner"]
    if kind in ("tet10", "tet4"):
        p, c = tet_box(size, corner, (3, 2, 2))
        args = (p, c, "tetra", kind)
    elif kind == "tetra10":
        p, c = tetra10_of(*tet_box(size, corner, (3, 2, 2)))
        args = (p, c, "tetra10", "tet10")
    elif kind in ("hex27", "hex8"):
        p, c = hex_box(size, corner, (3, 2, 2))
        args = (p, c, "hexahedron", kind)
    else:  # hexahedron27
        p, c = hexahedron27_box(size, corner, (3, 2, 2))
        args = (p, c, "hexahedron27", "hex27")
    return args, mesh_fe(args[0], args[1], args[2], E_AL, NU_AL, RHO_AL, element=args[3])


KINDS = ("tet10", "tet4", "tetra10", "hex27", "hex8", "hexahedron27")


# --------------------------------------------------------------------------------------
# 1. identities: rigid null space, mass and inertia, DOF order
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", KINDS)
def test_rigid_motions_are_the_null_space_of_K(kind):
    _, model = small_model(kind)
    K, M = model.K.toarray(), model.M.toarray()
    G = rigid_modes(model.nodes)
    # K G = 0 to round-off (node-major DOF order and node coordinates consistent with K)
    assert np.abs(K @ G).max() <= 1e-9 * np.abs(K).max() * np.abs(G).max()
    lam = sla.eigh(K, M, eigvals_only=True)  # (rad/s)^2
    # exactly 6 zero eigenvalues: the 7th (the first elastic mode, > 1 kHz for this 0.3 m
    # aluminium block) is clearly nonzero
    assert np.all(np.abs(lam[:6]) <= 1e-8 * lam[6]), lam[:8]
    assert lam[6] > (2 * np.pi * 1000.0) ** 2, lam[:8]


@pytest.mark.parametrize("kind", KINDS)
def test_box_mass_and_inertia_are_exact(kind):
    _, model = small_model(kind)
    G = rigid_modes(model.nodes)
    Mrr = G.T @ (model.M @ G)  # 6x6 rigid mass about the origin, [u, theta]
    m_ref, com_ref, J_ref = box_inertia(SMALL_BOX["size"], SMALL_BOX["corner"], RHO_AL)
    m = Mrr[0, 0]
    assert m == pytest.approx(m_ref, rel=1e-12)
    np.testing.assert_allclose(Mrr[:3, :3], m_ref * np.eye(3), rtol=0, atol=1e-12 * m_ref)
    S = Mrr[3:, :3] / m  # skew(com)
    com = np.array([S[2, 1], S[0, 2], S[1, 0]])
    np.testing.assert_allclose(com, com_ref, rtol=0, atol=1e-12)
    J_c = Mrr[3:, 3:] - m * (com @ com * np.eye(3) - np.outer(com, com))
    np.testing.assert_allclose(J_c, J_ref, rtol=0, atol=1e-11 * np.abs(J_ref).max())


@pytest.mark.parametrize("kind", KINDS)
def test_matrices_symmetric_and_node_ids(kind):
    (points, cells, _, _), model = small_model(kind)
    assert model.dofs_per_node == 3
    n = len(model.nodes)
    assert model.M.shape == model.K.shape == (3 * n, 3 * n)
    for A in (model.M, model.K):
        assert abs(A - A.T).max() == 0.0
    # the file's points come first, in the file's order, with ids 1..; added nodes after
    k = len(points)  # all referenced
    np.testing.assert_array_equal(model.node_ids[:k], np.arange(1, k + 1))
    np.testing.assert_array_equal(model.nodes[:k], points[:k])
    assert len(np.unique(model.node_ids)) == n
    assert model.source["element"] == {"tetra10": "tet10", "hexahedron27": "hex27"}.get(kind, kind)


def test_hex27_equals_sadacs_fe_hex27():
    """skfem's ElementHex2 with 3x3x3 Gauss is our hex27: the same matrices, entry by entry,
    once the nodes are matched (a check of the DOF reordering independent of rigid motions)."""
    size, corner, div = (0.4, 0.1, 0.05), (0.0, -0.05, 0.0), (3, 2, 1)
    points, cells = hex_box(size, corner, div)
    model = mesh_fe(points, cells, "hexahedron", E_AL, NU_AL, RHO_AL, element="hex27")
    nodes27, el27 = fe.box_mesh(size, corner, div, "hex27")
    M0, K0 = fe.assemble(nodes27, el27, "hex27", E_AL, NU_AL, RHO_AL)
    p = dofs_of(match_rows(nodes27, model.nodes))
    assert abs(K0[p][:, p] - model.K).max() <= 1e-12 * abs(K0).max()
    assert abs(M0[p][:, p] - model.M).max() <= 1e-12 * abs(M0).max()


@pytest.mark.parametrize("quadratic, linear", [("tetra10", "tet10"), ("hexahedron27", "hex27")])
def test_quadratic_cells_equal_added_nodes(quadratic, linear):
    """Straight-sided 10 / 27-node cells written in meshio's order (tables in this file, from
    the VTK convention) give the same model as the element adding the nodes itself."""
    _, a = small_model(quadratic)
    _, b = small_model(linear)
    assert len(a.nodes) == len(b.nodes)
    p = dofs_of(match_rows(b.nodes, a.nodes))
    assert abs(b.K[p][:, p] - a.K).max() <= 1e-9 * abs(a.K).max()
    assert abs(b.M[p][:, p] - a.M).max() <= 1e-12 * abs(a.M).max()


def test_stiffness_form_is_skfems_linear_elasticity():
    from skfem.models.elasticity import lame_parameters, linear_elasticity

    points, cells = tet_box((0.2, 0.1, 0.1), (0, 0, 0), (2, 1, 1))
    mesh = skfem.MeshTet1(points.T, cells.T)
    basis = skfem.Basis(mesh, skfem.ElementVector(skfem.ElementTetP2()), intorder=4)
    K_ours = skfem.asm(mesh_import._stiffness_form(skfem, E_AL, NU_AL), basis)
    K_lib = skfem.asm(linear_elasticity(*lame_parameters(E_AL, NU_AL)), basis)
    assert abs(K_ours - K_lib).max() <= 1e-13 * abs(K_lib).max()


def test_neighbours_are_the_nodes_sharing_an_element():
    _, model = small_model("tet10")
    A = sp.csr_matrix(model.neighbours)
    n = len(model.nodes)
    assert A.shape == (n, n) and abs(A - A.T).nnz == 0 and np.all(A.diagonal() != 0)
    # nodes coupled by K are exactly the nodes sharing an element (no exact zeros here)
    Kb = sp.csr_matrix(abs(model.K))
    blocks = sp.csr_matrix((Kb.data, Kb.indices // 3, Kb.indptr), shape=(3 * n, n))
    node_coupling = sp.csr_matrix(np.add.reduceat(blocks.toarray(), np.arange(0, 3 * n, 3)))
    assert (A != 0).sum() == (node_coupling != 0).sum()
    assert ((A != 0) != (node_coupling != 0)).nnz == 0


def test_unreferenced_points_are_dropped():
    points, cells = tet_box((0.2, 0.1, 0.1), (0, 0, 0), (2, 1, 1))
    extra = np.vstack([[[5.0, 5.0, 5.0]], points])  # a construction point first
    a = mesh_fe(points, cells, "tetra", E_AL, NU_AL, RHO_AL)
    b = mesh_fe(extra, cells + 1, "tetra", E_AL, NU_AL, RHO_AL)
    assert len(b.nodes) == len(a.nodes)
    np.testing.assert_array_equal(b.node_ids[:len(points)], np.arange(2, len(points) + 2))
    assert abs(a.K - b.K).max() == 0.0 and abs(a.M - b.M).max() == 0.0


# --------------------------------------------------------------------------------------
# 2. convergence: clamped aluminium plate, tet10 from a gmsh file vs our hex27
# --------------------------------------------------------------------------------------
#: Modes compared: bending 1 and 2 out of the plate plane (about 4.1 and 26 Hz), bending 1 in
#: the plate plane (41 Hz).
N_MODES = 3
#: Tetrahedral meshes (box cells along x, y, z, each split in 6 tets): h = 2.0 m / nx.
TET_DIVISIONS = ((10, 1, 1), (20, 2, 2), (40, 4, 4))
#: The hex27 target: sadacs.fe box mesh, graded towards the clamped root (see below).
TARGET_DIVISIONS, TARGET_GRADING = (60, 4, 4), 1.5


def graded_plate_hex27(divisions, grading):
    """sadacs.fe hex27 box mesh of the plate with its grid lines moved (elements stay
    rectangular boxes, mid-side nodes at mid-sides): along x as x = L s^grading (small
    elements at the clamped root), along y and z clustered at both faces (cosine spacing).

    Why graded: a fully clamped face makes the stresses singular along the root's edges and
    corners, and under uniform refinement both hex27 and tet10 frequencies then converge only
    like h^1.4 .. h^1.7 (uniform hex27 40 x 4 x 4 is still 0.17 % off in the first frequency,
    80 x 8 x 8 with 140k DOFs 0.06 %).  This graded 60 x 4 x 4 mesh (29k DOFs) is within
    0.02 / 0.03 / 0.015 % of the best estimates of the three frequencies (4.1430, 25.943,
    40.873 Hz, from graded meshes up to 70k DOFs), i.e. well below the errors measured here.
    """
    nodes, elements = fe.box_mesh(PLATE_SIZE, PLATE_CORNER, divisions, "hex27")
    nodes = nodes.copy()
    for axis, (d, lo, size) in enumerate(zip(divisions, PLATE_CORNER, PLATE_SIZE)):
        s = np.linspace(0.0, 1.0, d + 1)
        t = s ** grading if axis == 0 else 0.5 * (1.0 - np.cos(np.pi * s))
        lines = np.empty(2 * d + 1)
        lines[0::2] = lo + size * t
        lines[1::2] = 0.5 * (lines[0:-1:2] + lines[2::2])
        index = np.rint((nodes[:, axis] - lo) / size * 2 * d).astype(int)
        nodes[:, axis] = lines[index]
    return nodes, elements


def test_clamped_plate_tet10_converges_to_hex27(tmp_path):
    """A 2.0 x 0.2 x 0.02 m aluminium plate clamped at x = 0: tet10 from gmsh files, refined
    uniformly, against our own hex27.

    The errors fall monotonically.  The observed rate is above 1.5 for the two out-of-plane
    bending modes, but for the in-plane bending mode only about 1.4: the stress singularity at
    the corners of the clamped root (stress ~ r^(lambda - 1) with lambda near 0.7 in the plate
    plane) caps the eigenvalue convergence near h^(2 lambda) for any element under uniform
    refinement - the quadratic elements' h^4 would need graded meshes.
    """
    nodes, elements = graded_plate_hex27(TARGET_DIVISIONS, TARGET_GRADING)
    M, K = fe.assemble(nodes, elements, "hex27", E_AL, NU_AL, RHO_AL)
    target = clamped_frequencies(nodes, M, K, fe.face_nodes(nodes, "x-"), N_MODES)

    h, freqs = [], []
    for div in TET_DIVISIONS:
        points, cells = tet_box(PLATE_SIZE, PLATE_CORNER, div)
        path = tmp_path / f"plate_{div[0]}.msh"
        write_msh22(path, points, [("tetra", cells)], [1], {"plate": [1, 3]})
        model = read_mesh(path, E_AL, NU_AL, RHO_AL, element="tet10")
        assert len(model.groups["plate"]) == len(model.nodes)
        root = fe.face_nodes(model.nodes, "x-")
        freqs.append(clamped_frequencies(model.nodes, model.M, model.K, root, N_MODES))
        h.append(PLATE_SIZE[0] / div[0])
    freqs, h = np.array(freqs), np.array(h)
    err = np.abs(freqs - target) / target
    rate = np.log(err[:-1] / err[1:]) / np.log(h[:-1] / h[1:])[:, None]

    print(f"\nclamped plate, f (Hz): hex27 target {TARGET_DIVISIONS} graded: "
          f"{np.array2string(target, precision=4)}")
    for i, div in enumerate(TET_DIVISIONS):
        print(f"  tet10 {div}, h = {h[i]:.4f} m: f = {np.array2string(freqs[i], precision=4)}"
              f", rel. error = {np.array2string(err[i], precision=5)}"
              + (f", rate = {np.array2string(rate[i - 1], precision=2)}" if i else ""))
    assert np.all(np.diff(err, axis=0) < 0.0), err
    assert np.all(rate[:, :2] > 1.5), rate   # out-of-plane bending
    assert np.all(rate[:, 2] > 1.3), rate    # in-plane bending: root corner singularity
    assert np.all(err[-1] < 0.01), err


# --------------------------------------------------------------------------------------
# 3. physical groups through gmsh files
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("file_format", ["gmsh22", "gmsh"])  # msh 2.2 and 4.1
def test_physical_surface_group_round_trip(tmp_path, file_format):
    points, cells = tet_box((0.4, 0.1, 0.05), (0.0, -0.05, 0.0), (4, 2, 1))
    mesh = skfem.MeshTet1(points.T, cells.T)
    bf = mesh.facets[:, mesh.boundary_facets()]
    root_faces = bf[:, np.all(points[bf, 0] == 0.0, axis=0)].T  # (m, 3) on x = 0
    dim_tags = np.tile([3, 1], (len(points), 1))  # node entity (dim, tag), needed by msh 4.1
    dim_tags[points[:, 0] == 0.0] = [2, 1]
    mio = meshio.Mesh(
        points, [("triangle", root_faces), ("tetra", cells)],
        cell_data={"gmsh:physical": [np.full(len(root_faces), 1), np.full(len(cells), 2)],
                   "gmsh:geometrical": [np.full(len(root_faces), 1), np.full(len(cells), 1)]},
        field_data={"root": np.array([1, 2]), "body": np.array([2, 3])},  # name: [tag, dim]
        point_data={"gmsh:dim_tags": dim_tags})
    path = tmp_path / "part.msh"
    meshio.write(path, mio, file_format=file_format, binary=False)
    model = read_mesh(path, E_AL, NU_AL, RHO_AL)  # auto: tet10
    assert set(model.groups) == {"root", "body"}
    root = model.groups["root"]
    np.testing.assert_array_equal(root, fe.face_nodes(model.nodes, "x-"))
    # the x = 0 face of a 4 x 2 x 1 grid in tet10: (2*2+1) x (2*1+1) nodes, mid-edges included
    assert len(root) == 15 and len(root) > np.count_nonzero(points[:, 0] == 0.0)
    np.testing.assert_array_equal(model.groups["body"], np.arange(len(model.nodes)))


def test_groups_of_lines_points_and_point_sets():
    points, cells = tet_box((0.2, 0.1, 0.1), (0, 0, 0), (2, 1, 1))
    tip = np.flatnonzero(np.all(points == [0.2, 0.1, 0.1], axis=1))
    edge = np.flatnonzero((points[:, 0] == 0.0) & (points[:, 1] == 0.0))  # the x = y = 0 edge
    model = mesh_fe(points, cells, "tetra", E_AL, NU_AL, RHO_AL, groups={
        "tip": ("vertex", tip[:, None]), "edge": ("line", edge[None, :]),
        "set": np.array([0, 1])})
    np.testing.assert_array_equal(model.nodes[model.groups["tip"]], [[0.2, 0.1, 0.1]])
    on_edge = np.flatnonzero((model.nodes[:, 0] == 0.0) & (model.nodes[:, 1] == 0.0))
    np.testing.assert_array_equal(model.groups["edge"], on_edge)  # the mid-edge node too
    assert len(on_edge) == 3
    np.testing.assert_array_equal(model.groups["set"], [0, 1])
    with pytest.raises(ValueError, match="not faces of the volume mesh"):
        mesh_fe(points, cells, "tetra", E_AL, NU_AL, RHO_AL,
                groups={"bad": ("triangle", np.array([[0, 1, len(points) - 1]]))})


def test_scale_and_source(tmp_path):
    points, cells = tet_box((200.0, 100.0, 100.0), (0, 0, 0), (2, 1, 1))  # mm
    path = tmp_path / "part_mm.msh"
    write_msh22(path, points, [("tetra", cells)])
    model = read_mesh(path, E_AL, NU_AL, RHO_AL, element="tet4", scale=1e-3)
    np.testing.assert_allclose(model.nodes[:len(points)], points * 1e-3)
    G = rigid_modes(model.nodes)
    assert (G.T @ model.M @ G)[0, 0] == pytest.approx(RHO_AL * 0.2 * 0.1 * 0.1, rel=1e-12)
    assert model.source == {"format": "mesh", "file": "part_mm.msh", "sha256": file_digest(path),
                            "element": "tet4", "E": E_AL, "nu": NU_AL, "rho": RHO_AL,
                            "scale": 1e-3}


# --------------------------------------------------------------------------------------
# 4. refusals
# --------------------------------------------------------------------------------------
def test_inverted_element_is_refused():
    points, cells = tet_box((0.2, 0.1, 0.1), (0, 0, 0), (2, 1, 1))
    bad = cells.copy()
    bad[3] = bad[3][[1, 0, 2, 3]]  # left-handed
    with pytest.raises(ValueError, match=r"1 of 12 elements .* non-positive Jacobian.*1 inverted"):
        mesh_fe(points, bad, "tetra", E_AL, NU_AL, RHO_AL)
    hp, hc = hex_box((0.2, 0.1, 0.1), (0, 0, 0), (2, 1, 1))
    hbad = hc.copy()
    hbad[1] = hbad[1][[4, 5, 6, 7, 0, 1, 2, 3]]  # top and bottom swapped: mirrored
    with pytest.raises(ValueError, match="non-positive Jacobian"):
        mesh_fe(hp, hbad, "hexahedron", E_AL, NU_AL, RHO_AL)


def test_curved_tetra10_checked_at_quadrature_points():
    """A mid-edge node slid along its edge: valid up to the quarter point (det J = 0 at the
    corner there), refused beyond."""
    points, cells = tetra10_of(*tet_box((0.2, 0.1, 0.1), (0, 0, 0), (2, 1, 1)))
    a, b, mid = cells[0, 0], cells[0, 1], cells[0, 4]  # node 4 on edge 0-1
    for t, ok in ((0.3, True), (0.2, False)):
        moved = points.copy()
        moved[mid] = points[a] + t * (points[b] - points[a])
        if ok:
            model = mesh_fe(moved, cells, "tetra10", E_AL, NU_AL, RHO_AL)
            G = rigid_modes(model.nodes)
            assert np.abs(model.K @ G).max() <= 1e-9 * abs(model.K).max() * np.abs(G).max()
        else:
            with pytest.raises(ValueError, match="non-positive Jacobian"):
                mesh_fe(moved, cells, "tetra10", E_AL, NU_AL, RHO_AL)


def test_degenerate_element_is_refused():
    points = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0]], float)
    cells = np.array([[0, 1, 2, 3], [0, 1, 4, 2]])  # the second is flat (all in z = 0)
    with pytest.raises(ValueError, match=r"non-positive Jacobian.*0 inverted"):
        mesh_fe(points, cells, "tetra", E_AL, NU_AL, RHO_AL)


def test_file_without_volume_cells_is_refused(tmp_path):
    points = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    path = tmp_path / "surface.msh"
    write_msh22(path, points, [("triangle", np.array([[0, 1, 2]]))])
    with pytest.raises(ValueError, match="no volume cells.*triangle"):
        read_mesh(path, E_AL, NU_AL, RHO_AL)


def test_mixed_volume_cells_are_refused(tmp_path):
    tp, tc = tet_box((0.1, 0.1, 0.1), (0, 0, 0), (1, 1, 1))
    hp, hc = hex_box((0.1, 0.1, 0.1), (0.1, 0, 0), (1, 1, 1))
    mio = meshio.Mesh(np.vstack([tp, hp]), [("tetra", tc), ("hexahedron", hc + len(tp))])
    path = tmp_path / "mixed.vtu"
    meshio.write(path, mio)
    with pytest.raises(ValueError, match="mixes volume cell types hexahedron, tetra"):
        read_mesh(path, E_AL, NU_AL, RHO_AL)


def test_bad_arguments_are_refused():
    points, cells = tet_box((0.2, 0.1, 0.1), (0, 0, 0), (1, 1, 1))
    with pytest.raises(ValueError, match="unknown element 'tet20'"):
        mesh_fe(points, cells, "tetra", E_AL, NU_AL, RHO_AL, element="tet20")
    with pytest.raises(ValueError, match="'hex27' does not fit tetra cells"):
        mesh_fe(points, cells, "tetra", E_AL, NU_AL, RHO_AL, element="hex27")
    with pytest.raises(ValueError, match="unsupported cell type 'wedge'"):
        mesh_fe(points, cells[:, :3], "wedge", E_AL, NU_AL, RHO_AL)
    with pytest.raises(ValueError, match="repeats elements"):
        mesh_fe(points, np.vstack([cells, cells[:1]]), "tetra", E_AL, NU_AL, RHO_AL)
    with pytest.raises(ValueError, match="Poisson"):
        mesh_fe(points, cells, "tetra", E_AL, 0.5, RHO_AL)


def test_optional_packages_are_imported_lazily(monkeypatch):
    code = ("import sys, sadacs, sadacs.mesh_import, sadacs.components; "
            "assert 'meshio' not in sys.modules and 'skfem' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).parents[1])
    monkeypatch.setitem(sys.modules, "skfem", None)  # as if not installed
    with pytest.raises(ImportError, match="pip install meshio scikit-fem"):
        mesh_fe(np.eye(4, 3), np.array([[0, 1, 2, 3]]), "tetra", E_AL, NU_AL, RHO_AL)
