"""sadacs.nastran.read_nastran: NASTRAN models (BDF + OP4 or DMIG punch) into ImportedFE.

Every test writes its own small model into tmp_path with pyNastran (the BDF, ascii OP4 and DMIG
punch writers), then reads it back. pyNastran 1.4.1's *binary* OP4 writer is broken (it packs one
value too many per column and writes the column header after the values), so the binary OP4 files
here are written by ``_write_op4_binary``: the OUTPUT4 binary layout (Fortran sequential records)
through scipy's FortranFile. The reader under test uses pyNastran's ``read_op4`` for both.
"""
from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.io import FortranFile

pytest.importorskip("pyNastran")

from sadacs.fe_import import file_digest  # noqa: E402
from sadacs.nastran import PYNASTRAN_INSTALL, _pynastran, read_nastran  # noqa: E402

_pynastran()  # numpy compatibility alias, then pyNastran can be imported by the writers below
from pyNastran.bdf.bdf import BDF  # noqa: E402
from pyNastran.op4.op4 import write_op4  # noqa: E402

BETA_L_1 = 4.730040745  # first free-free Euler-Bernoulli root of cos(bL) cosh(bL) = 1

# A slender steel-like beam along x, length 1 m (SI). Iz < Iy so the first flexible mode is
# bending in the x-y plane; J = Ip keeps torsion and axial modes far above the first bendings.
E, G, RHO = 210e9, 80e9, 7850.0
AREA, IY, IZ = 1e-4, 2e-9, 1e-9
J = IP = IY + IZ
LENGTH = 1.0


# ----------------------------------------------------------------------------- model builders

def beam_matrices(n_elements: int):
    """Free-free 3D Euler-Bernoulli frame along x: (M, K), 6 DOF per node (ux uy uz rx ry rz).

    Consistent mass; axial and torsion linear, bending cubic (Hermite) in both planes. In the
    x-z plane the slope is -ry, hence the sign flips S on the rotation terms.
    """
    h = LENGTH / n_elements
    bend_k = np.array([[12, 6 * h, -12, 6 * h], [6 * h, 4 * h * h, -6 * h, 2 * h * h],
                       [-12, -6 * h, 12, -6 * h], [6 * h, 2 * h * h, -6 * h, 4 * h * h]]) / h**3
    bend_m = np.array([[156, 22 * h, 54, -13 * h], [22 * h, 4 * h * h, 13 * h, -3 * h * h],
                       [54, 13 * h, 156, -22 * h], [-13 * h, -3 * h * h, -22 * h, 4 * h * h]]
                      ) * RHO * AREA * h / 420
    bar_k = np.array([[1.0, -1.0], [-1.0, 1.0]]) / h
    bar_m = np.array([[2.0, 1.0], [1.0, 2.0]]) * h / 6
    flip = np.diag([1.0, -1.0, 1.0, -1.0])
    ke, me = np.zeros((12, 12)), np.zeros((12, 12))
    for dofs, k, m in [([0, 6], E * AREA * bar_k, RHO * AREA * bar_m),        # axial
                       ([3, 9], G * J * bar_k, RHO * IP * bar_m),             # torsion
                       ([1, 5, 7, 11], E * IZ * bend_k, bend_m),              # uy, rz
                       ([2, 4, 8, 10], E * IY * flip @ bend_k @ flip, flip @ bend_m @ flip)]:
        ke[np.ix_(dofs, dofs)] += k
        me[np.ix_(dofs, dofs)] += m
    size = 6 * (n_elements + 1)
    K, M = np.zeros((size, size)), np.zeros((size, size))
    for e in range(n_elements):
        sl = slice(6 * e, 6 * e + 12)
        K[sl, sl] += ke
        M[sl, sl] += me
    nodes = np.zeros((n_elements + 1, 3))
    nodes[:, 0] = np.arange(n_elements + 1) * h  # h = 1/2^k: positions exact in any format
    return M, K, nodes


def truss_matrices():
    """A braced unit cube of 3D bars (translations only), lumped masses: (M3, K3, nodes)."""
    nodes = np.array([[x, y, z] for x in (0.0, 1.0) for y in (0.0, 1.0) for z in (0.0, 1.0)])
    n = len(nodes)
    K = np.zeros((3 * n, 3 * n))
    for a in range(n):
        for b in range(a + 1, n):      # every pair: edges, face and body diagonals
            d = nodes[b] - nodes[a]
            e = d / np.linalg.norm(d)
            k = 1e6 / np.linalg.norm(d) * np.outer(e, e)
            for i, j, s in [(a, a, 1), (b, b, 1), (a, b, -1), (b, a, -1)]:
                K[3 * i:3 * i + 3, 3 * j:3 * j + 3] += s * k
    M = np.diag(np.repeat(np.linspace(1.0, 2.0, n), 3))
    return M, K, nodes


def embed6(A3):
    """A 3-per-node matrix in a 6-per-node g-set, rotational rows and columns empty."""
    n = A3.shape[0] // 3
    idx = (6 * np.arange(n)[:, None] + np.arange(3)).ravel()
    A6 = np.zeros((6 * n, 6 * n))
    A6[np.ix_(idx, idx)] = A3
    return A6


def write_bdf(path, nodes, ids=None, cp=None, cd=None, coords=(), spoints=(), set1=None):
    """GRIDs (positions given in their CP systems) and coordinate systems, via pyNastran."""
    model = BDF(debug=None)
    ids = np.arange(1, len(nodes) + 1) if ids is None else ids
    for k, (nid, xyz) in enumerate(zip(ids, nodes)):
        model.add_grid(int(nid), [float(v) for v in xyz],
                       cp=0 if cp is None else int(cp[k]), cd=0 if cd is None else int(cd[k]))
    for kind, cid, origin, zaxis, xzplane in coords:
        add = {"R": model.add_cord2r, "C": model.add_cord2c, "S": model.add_cord2s}[kind]
        # floats: ints write a card pyNastran then refuses to read
        add(cid, [float(v) for v in origin], [float(v) for v in zaxis],
            [float(v) for v in xzplane])
    if spoints:
        model.add_spoint(list(spoints))
    if set1:
        for sid, members in set1.items():
            model.add_set1(sid, members)
    model.write_bdf(str(path), size=16, is_double=False)  # large field: 16 digits
    return path


def write_op4_ascii(path, matrices, sparse=False):
    """OUTPUT4 ascii via pyNastran (dense, or sparse columns), 1P,3E23.16 (exact doubles)."""
    data = {name: (6 if A.shape[0] == A.shape[1] else 2, sp.coo_matrix(A) if sparse else A)
            for name, A in matrices.items()}
    write_op4(str(path), data, is_binary=False)
    return path


def _write_op4_binary(path, matrices):
    """OUTPUT4 binary, real double, dense columns (the layout pyNastran's read_op4 reads).

    Records: header (ncols, nrows, form, type=2, name 8 chars); per non-null column
    (icol, first row, words, values[first..last nonzero]); end (ncols+1, 1, 2, 1.0).
    """
    with FortranFile(str(path), "w", header_dtype=np.uint32) as f:
        for name, A in matrices.items():
            nrows, ncols = A.shape
            form = 6 if nrows == ncols else 2
            f.write_record(np.array([ncols, nrows, form, 2], np.int32), np.bytes_(name.ljust(8)))
            for j in range(ncols):
                nz = np.flatnonzero(A[:, j])
                if nz.size:
                    a, b = nz[0], nz[-1] + 1
                    f.write_record(np.array([j + 1, a + 1, 2 * (b - a)], np.int32),
                                   np.ascontiguousarray(A[a:b, j], dtype=np.float64))
            f.write_record(np.array([ncols + 1, 1, 2], np.int32), np.array([1.0]))
    return path


def write_dmig(path, matrices, ids, per_node=6, triangle="lower", ifo=6):
    """DMIG cards via pyNastran: each nonzero term labelled (grid, component 1-6).

    ``triangle``: "lower" or "upper" (the one triangle of a symmetric IFO=6 DMIG), "both" or
    "full" (every nonzero term; IFO=1 takes this). Real double (TIN=2): pyNastran writes
    D-format large fields, 10-11 significant digits, as NASTRAN punches them.
    """
    model = BDF(debug=None)
    for name, A in matrices.items():
        rows, cols = np.nonzero(A)
        keep = {"lower": rows >= cols, "upper": rows <= cols}.get(triangle, rows == rows)
        rows, cols = rows[keep], cols[keep]
        gcj = [(int(ids[c // per_node]), int(c % per_node) + 1) for c in cols]
        gci = [(int(ids[r // per_node]), int(r % per_node) + 1) for r in rows]
        model.add_dmig(name, ifo, 2, 0, 0, None, gcj, gci, Real=[float(v) for v in A[rows, cols]])
    model.write_bdf(str(path), size=16, is_double=True)
    return path


def frequencies(M, K):
    """Natural frequencies (rad/s), ascending, from the generalised eigenproblem."""
    M = M.toarray() if sp.issparse(M) else M
    K = K.toarray() if sp.issparse(K) else K
    lam = sla.eigh(K, M, eigvals_only=True)
    return np.sqrt(np.clip(lam, 0.0, None))


def assert_same(A, B, rtol, what=""):
    A = A.toarray() if sp.issparse(A) else A
    B = B.toarray() if sp.issparse(B) else B
    assert A.shape == B.shape, what
    err = np.abs(A - B).max() / np.abs(B).max()
    assert err <= rtol, f"{what}: relative difference {err:.3g} > {rtol:g}"


def rotation(axis, angle):
    """Rodrigues: the matrix turning vectors by ``angle`` rad about ``axis``."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    cross = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * cross + (1 - math.cos(angle)) * cross @ cross


# ----------------------------------------------------------------------------- 1. OP4 beam

@pytest.mark.parametrize("binary", [False, True], ids=["ascii", "binary"])
def test_beam_op4_round_trip(tmp_path, binary):
    M, K, nodes = beam_matrices(8)
    bdf = write_bdf(tmp_path / "beam.bdf", nodes, ids=10 * np.arange(1, 10),
                    set1={3: [10, 20, 90]})
    writer = _write_op4_binary if binary else write_op4_ascii
    op4 = writer(tmp_path / "beam.op4", {"KGG": K, "MGG": M})

    fe = read_nastran(bdf, op4=op4)

    assert fe.dofs_per_node == 6
    assert fe.node_ids.tolist() == list(range(10, 100, 10))
    np.testing.assert_array_equal(fe.nodes, nodes)
    assert sp.isspmatrix_csr(fe.M) and sp.isspmatrix_csr(fe.K)
    assert_same(fe.M, M, 1e-14, "M")
    assert_same(fe.K, K, 1e-14, "K")
    f_read, f_written = frequencies(fe.M, fe.K), frequencies(M, K)
    np.testing.assert_allclose(f_read[6:], f_written[6:], rtol=1e-10)
    assert f_read[5] < 1e-3 * f_read[6]                      # six rigid-body modes
    assert fe.neighbours is None
    np.testing.assert_array_equal(fe.groups["set3"], [0, 1, 8])
    assert fe.source == {"format": "nastran", "bdf": "beam.bdf", "bdf_sha256": file_digest(bdf),
                         "op4": "beam.op4", "op4_sha256": file_digest(op4),
                         "mass": "MGG", "stiffness": "KGG"}


def test_beam_frequency_converges_to_euler_bernoulli(tmp_path):
    """Read-back first bending frequencies approach (beta L)^2 sqrt(EI / (rho A L^4))."""
    errors = []
    for n in (4, 8, 16):
        M, K, nodes = beam_matrices(n)
        bdf = write_bdf(tmp_path / f"b{n}.bdf", nodes)
        op4 = write_op4_ascii(tmp_path / f"b{n}.op4", {"KGG": K, "MGG": M}, sparse=True)
        f = frequencies(*(lambda fe: (fe.M, fe.K))(read_nastran(bdf, op4=op4)))
        exact = [BETA_L_1**2 * math.sqrt(E * I / (RHO * AREA * LENGTH**4)) for I in (IZ, IY)]
        errors.append(np.abs(f[6:8] / exact - 1))
    errors = np.array(errors)
    assert np.all(errors[1:] < errors[:-1] / 10), errors     # ~h^4 convergence, both planes
    assert errors[-1].max() < 1e-5, errors


# ----------------------------------------------------------------------------- 2. DMIG punch

@pytest.mark.parametrize("triangle", ["lower", "upper"])
def test_beam_dmig_punch(tmp_path, triangle):
    M, K, nodes = beam_matrices(8)
    ids = np.arange(101, 110)
    bdf = write_bdf(tmp_path / "beam.bdf", nodes, ids=ids)
    pch = write_dmig(tmp_path / "beam.pch", {"KAAX": K, "MAAX": M}, ids, triangle=triangle)

    fe = read_nastran(bdf, punch=pch, mass="maax", stiffness="KAAX")

    assert fe.dofs_per_node == 6
    assert fe.node_ids.tolist() == ids.tolist()
    # entry by entry to the D-format's 10-11 digits
    for A, B in [(fe.M, M), (fe.K, K)]:
        A = A.toarray()
        np.testing.assert_allclose(A, B, rtol=1e-9, atol=0)
        np.testing.assert_array_equal(A, A.T)
    np.testing.assert_allclose(frequencies(fe.M, fe.K)[6:], frequencies(M, K)[6:], rtol=1e-8)
    assert fe.source["punch"] == "beam.pch" and fe.source["punch_sha256"] == file_digest(pch)
    assert (fe.source["mass"], fe.source["stiffness"]) == ("MAAX", "KAAX")


def test_square_dmig_and_bare_bulk_data(tmp_path):
    """IFO=1 (all terms given) reads the same; a BDF of bulk data alone is read too."""
    M, K, nodes = beam_matrices(2)
    bdf = tmp_path / "bare.bdf"
    bdf.write_text("".join(f"GRID,{i + 1},,{float(x)!r},{float(y)!r},{float(z)!r}\n"
                           for i, (x, y, z) in enumerate(nodes)))
    pch = write_dmig(tmp_path / "sq.pch", {"KGG": K, "MGG": M}, [1, 2, 3], triangle="full", ifo=1)
    fe = read_nastran(bdf, punch=pch)
    np.testing.assert_array_equal(fe.nodes, nodes)
    np.testing.assert_allclose(fe.K.toarray(), K, rtol=1e-9, atol=0)
    np.testing.assert_allclose(fe.M.toarray(), M, rtol=1e-9, atol=0)
    # bulk data after a BEGIN BULK line, without the control sections before it: read the same
    # (pyNastran refused it: "Is there a second BEGIN BULK in your deck?")
    bulk = tmp_path / "bulk.bdf"
    bulk.write_text("BEGIN BULK\n" + bdf.read_text() + "ENDDATA\n")
    np.testing.assert_array_equal(read_nastran(bulk, punch=pch).nodes, nodes)
    # and one that INCLUDEs its grids is refused with what to write instead
    (tmp_path / "inc.bdf").write_text("BEGIN BULK\nINCLUDE 'bare.bdf'\nENDDATA\n")
    with pytest.raises(ValueError, match="CEND line before BEGIN BULK"):
        read_nastran(tmp_path / "inc.bdf", punch=pch)


def test_full_deck_with_include(tmp_path):
    """Executive and case control, elements pyNastran is not asked to read, an INCLUDE of the
    GRIDs: the grids are read and the included file is in ``source``."""
    M, K, nodes = beam_matrices(2)
    grids = write_bdf(tmp_path / "grids.bdf", nodes)
    deck = tmp_path / "deck.bdf"
    deck.write_text("SOL 103\nCEND\nTITLE = beam\nBEGIN BULK\nPARAM,POST,-1\n"
                    "INCLUDE 'grids.bdf'\nCBAR,1,1,1,2,0.,1.,0.\nCBAR,2,1,2,3,0.,1.,0.\n"
                    "PBAR,1,1,1.-4,1.-9,2.-9,3.-9\nMAT1,1,2.1+11,,0.3,7850.\nENDDATA\n")
    op4 = write_op4_ascii(tmp_path / "beam.op4", {"KGG": K, "MGG": M})
    # the cards that do not enter the model are named (a CONM2 in a deck was dropped silently)
    with pytest.warns(RuntimeWarning, match=r"2 CBAR, 1 MAT1, 1 PBAR card\(s\) are not read"):
        fe = read_nastran(deck, op4=op4)
    np.testing.assert_array_equal(fe.nodes, nodes)
    assert fe.source["bdf"] == "deck.bdf"
    assert fe.source["bdf_includes"] == [{"name": "grids.bdf", "sha256": file_digest(grids)}]


# ----------------------------------------------------------------------------- 3. CD/CP systems

def _frame_rectangular(R):
    """u_cd = L u_basic for a rectangular system whose axes are R's columns (in basic)."""
    return R.T


def _frame_cylindrical(R, origin, x):
    p = R.T @ (x - origin)
    t = math.atan2(p[1], p[0])
    return np.array([[math.cos(t), math.sin(t), 0], [-math.sin(t), math.cos(t), 0],
                     [0, 0, 1]]) @ R.T                       # rows: e_r, e_theta, e_z


def _frame_spherical(R, origin, x):
    p = R.T @ (x - origin)
    th, ph = math.acos(p[2] / np.linalg.norm(p)), math.atan2(p[1], p[0])
    e_r = [math.sin(th) * math.cos(ph), math.sin(th) * math.sin(ph), math.cos(th)]
    e_t = [math.cos(th) * math.cos(ph), math.cos(th) * math.sin(ph), -math.sin(th)]
    e_p = [-math.sin(ph), math.cos(ph), 0]
    return np.array([e_r, e_t, e_p]) @ R.T


def _cord(kind, cid, R, origin):
    """A CORD2x card's three points for axes R (columns in basic) at ``origin``."""
    return (kind, cid, origin, origin + R[:, 2], origin + R[:, 0])


def test_rotated_displacement_systems(tmp_path):
    """Grids with DOFs in rotated rectangular, cylindrical and spherical CD systems (and positions
    in CP systems) read back as the basic-frame model: same M, K and frequencies."""
    M, K, nodes = beam_matrices(8)
    n = len(nodes)
    R7, o7 = rotation([1, 2, 3], 0.7), np.array([0.3, -0.2, 0.5])
    R8, o8 = rotation([0, 1, 1], -1.1), np.array([0.4, 0.6, -0.3])
    R9, o9 = rotation([2, -1, 0.5], 2.0), np.array([-0.5, 0.2, 0.9])
    coords = [_cord("R", 7, R7, o7), _cord("C", 8, R8, o8), _cord("S", 9, R9, o9)]

    cp, cd = np.zeros(n, int), np.zeros(n, int)
    written_xyz = nodes.copy()
    T = np.eye(6 * n)                                         # u_cd = T u_basic
    for i, x in enumerate(nodes):
        kind = i % 4
        if kind == 0:
            continue
        if kind == 1:      # rectangular CP and CD
            cp[i] = cd[i] = 7
            written_xyz[i] = R7.T @ (x - o7)
            L = _frame_rectangular(R7)
        elif kind == 2:    # cylindrical CD, and CP (r, theta deg, z) on every other one
            cd[i] = 8
            L = _frame_cylindrical(R8, o8, x)
            if i % 8 == 2:
                p = R8.T @ (x - o8)
                cp[i] = 8
                written_xyz[i] = [math.hypot(p[0], p[1]), math.degrees(math.atan2(p[1], p[0])),
                                  p[2]]
        else:              # spherical CD
            cd[i] = 9
            L = _frame_spherical(R9, o9, x)
        T[6 * i:6 * i + 3, 6 * i:6 * i + 3] = L
        T[6 * i + 3:6 * i + 6, 6 * i + 3:6 * i + 6] = L
    # energy u_b^T K u_b = u_cd^T K_cd u_cd with u_cd = T u_b, T orthogonal: K_cd = T K T^T
    K_cd, M_cd = T @ K @ T.T, T @ M @ T.T
    assert np.abs(K_cd - K).max() > 0.1 * np.abs(K).max()    # the systems do change the matrices

    bdf = write_bdf(tmp_path / "rot.bdf", written_xyz, cp=cp, cd=cd, coords=coords)
    op4 = _write_op4_binary(tmp_path / "rot.op4", {"KGG": K_cd, "MGG": M_cd})
    fe = read_nastran(bdf, op4=op4)

    np.testing.assert_allclose(fe.nodes, nodes, atol=1e-12)
    assert fe.dofs_per_node == 6
    assert_same(fe.M, M, 1e-12, "M in basic")
    assert_same(fe.K, K, 1e-12, "K in basic")
    np.testing.assert_allclose(frequencies(fe.M, fe.K)[6:], frequencies(M, K)[6:], rtol=1e-9)

    # the same through DMIG (one triangle of the CD-frame matrices). The rotated frames mix
    # axial terms (EA/h ~ 2e8) into bending entries, so the D-format's ~1e-10 relative rounding
    # of each entry moves the bending frequencies by ~1e-7.
    pch = write_dmig(tmp_path / "rot.pch", {"KGG": K_cd, "MGG": M_cd}, np.arange(1, n + 1))
    fe = read_nastran(bdf, punch=pch)
    assert_same(fe.K, K, 1e-9, "K in basic from DMIG")
    assert_same(fe.M, M, 1e-9, "M in basic from DMIG")
    np.testing.assert_allclose(frequencies(fe.M, fe.K)[6:], frequencies(M, K)[6:], rtol=1e-6)


# ----------------------------------------------------------------------------- 4. 3-DOF models

def test_solid_like_model_keeps_translations(tmp_path):
    M3, K3, nodes = truss_matrices()
    R, o = rotation([1, 1, 0], 0.4), np.array([0.1, 0.2, 0.3])
    # grid 3 has its DOFs in a rotated system: its rotational rows stay empty
    T3 = np.eye(3 * len(nodes))
    T3[6:9, 6:9] = R.T
    cd = np.zeros(len(nodes), int)
    cd[2] = 7
    bdf = write_bdf(tmp_path / "cube.bdf", nodes, cd=cd, coords=[_cord("R", 7, R, o)])
    op4 = write_op4_ascii(tmp_path / "cube.op4",
                          {"KGG": embed6(T3 @ K3 @ T3.T), "MGG": embed6(T3 @ M3 @ T3.T)},
                          sparse=True)

    fe = read_nastran(bdf, op4=op4)

    assert fe.dofs_per_node == 3
    assert fe.M.shape == fe.K.shape == (24, 24)
    assert_same(fe.K, K3, 1e-14, "K")
    assert_same(fe.M, M3, 1e-14, "M")
    f = frequencies(fe.M, fe.K)
    assert f[5] < 1e-4 * f[6]                                 # 3 translations + 3 rotations


# ----------------------------------------------------------------------------- 5. refusals

@pytest.fixture
def beam_files(tmp_path):
    M, K, nodes = beam_matrices(2)
    bdf = write_bdf(tmp_path / "beam.bdf", nodes)
    op4 = write_op4_ascii(tmp_path / "beam.op4", {"KGG": K, "MGG": M})
    return tmp_path, bdf, op4, M, K, nodes


def test_refuses_missing_matrix_name(beam_files):
    _, bdf, op4, *_ = beam_files
    with pytest.raises(ValueError, match=r"no matrix MAA; it holds: KGG, MGG"):
        read_nastran(bdf, op4=op4, mass="MAA")


def test_refuses_missing_dmig_name(beam_files):
    tmp, bdf, _, M, K, _ = beam_files
    pch = write_dmig(tmp / "k.pch", {"KGG": K}, [1, 2, 3])
    with pytest.raises(ValueError, match=r"no DMIG MGG; it holds: KGG"):
        read_nastran(bdf, punch=pch)


def test_refuses_both_or_neither_matrix_file(beam_files):
    tmp, bdf, op4, *_ = beam_files
    with pytest.raises(ValueError, match="exactly one of op4.*both were given"):
        read_nastran(bdf, op4=op4, punch=op4)
    with pytest.raises(ValueError, match="exactly one of op4"):
        read_nastran(bdf)


def test_refuses_size_mismatch(beam_files):
    tmp, _, op4, _, _, nodes = beam_files
    bdf = write_bdf(tmp / "more.bdf", np.vstack([nodes, [[2.0, 0.0, 0.0]]]))
    with pytest.raises(ValueError, match=r"has 18 rows, but the BDF's 4 GRIDs .* 6 x 4 = 24"):
        read_nastran(bdf, op4=op4)


def test_refuses_non_square(beam_files):
    tmp, bdf, _, M, K, _ = beam_files
    op4 = write_op4_ascii(tmp / "rect.op4", {"KGG": K[:, :12], "MGG": M})
    with pytest.raises(ValueError, match=r"KGG in rect.op4 is 18 x 12: not square"):
        read_nastran(bdf, op4=op4)


def test_refuses_mixed_rotational_dofs(tmp_path):
    M3, K3, nodes = truss_matrices()
    K6, M6 = embed6(K3), embed6(M3)
    for g in (2, 5):                                          # grids 3 and 6 get rotations
        for r in range(6 * g + 3, 6 * g + 6):
            K6[r, r] = M6[r, r] = 1.0
    bdf = write_bdf(tmp_path / "mix.bdf", nodes)
    op4 = write_op4_ascii(tmp_path / "mix.op4", {"KGG": K6, "MGG": M6})
    with pytest.raises(ValueError, match=r"one DOF count per node.*with rotations: grids 3, 6; "
                                         r"without: grids 1, 2, 4, 5, 7, 8"):
        read_nastran(bdf, op4=op4)


def test_refuses_non_symmetric_dmig(beam_files):
    tmp, bdf, _, M, K, _ = beam_files
    K_bad = K.copy()
    K_bad[7, 1] *= 1.01
    pch = write_dmig(tmp / "ns.pch", {"KGG": K_bad, "MGG": M}, [1, 2, 3], triangle="full", ifo=1)
    with pytest.raises(ValueError, match=r"DMIG KGG in ns.pch is not symmetric"):
        read_nastran(bdf, punch=pch)


def test_refuses_symmetric_dmig_with_both_triangles(beam_files):
    tmp, bdf, _, M, K, _ = beam_files
    pch = write_dmig(tmp / "both.pch", {"KGG": K, "MGG": M}, [1, 2, 3], triangle="both")
    with pytest.raises(ValueError, match=r"DMIG MGG in both.pch gives 24 terms above and below "
                                         r"the diagonal, the first at \(grid 1 component 1, "
                                         r"grid 2 component 1\)"):
        read_nastran(bdf, punch=pch)


def test_refuses_non_symmetric_op4(beam_files):
    tmp, bdf, _, M, K, _ = beam_files
    K_bad = K.copy()
    K_bad[7, 1] *= 1.01
    op4 = write_op4_ascii(tmp / "ns.op4", {"KGG": K_bad, "MGG": M})
    with pytest.raises(ValueError, match=r"KGG in ns.op4 is not symmetric"):
        read_nastran(bdf, op4=op4)


def test_refuses_scalar_points(beam_files):
    tmp, _, op4, M, K, nodes = beam_files
    bdf = write_bdf(tmp / "sp.bdf", nodes, spoints=[1001, 1002])
    with pytest.raises(ValueError, match=r"SPOINT/EPOINT 1001, 1002"):
        read_nastran(bdf, op4=op4)
    # a DMIG term at a point that is not a GRID of the BDF
    K_extra = np.zeros((24, 24))
    K_extra[:18, :18] = K
    K_extra[18, 18] = 1.0
    pch = write_dmig(tmp / "x.pch", {"KGG": K_extra, "MGG": M}, [1, 2, 3, 77])
    bdf = write_bdf(tmp / "g.bdf", nodes)
    with pytest.raises(ValueError, match=r"points 77, which are not GRIDs of g.bdf"):
        read_nastran(bdf, punch=pch)


def test_refuses_grdset_defaults(beam_files):
    tmp, _, op4, _, _, nodes = beam_files
    bdf = write_bdf(tmp / "gs.bdf", nodes, coords=[_cord("R", 7, np.eye(3), np.zeros(3))])
    bdf.write_text(bdf.read_text() + "GRDSET,,7\n")
    with pytest.raises(ValueError, match=r"GRDSET with CP=7, CD=0; write CP and CD on the GRID"):
        read_nastran(bdf, op4=op4)


# ----------------------------------------------------------------------------- the import

def test_missing_pynastran_names_the_install_line(beam_files, monkeypatch):
    _, bdf, op4, *_ = beam_files
    monkeypatch.setitem(sys.modules, "pyNastran", None)      # as if not installed
    with pytest.raises(ImportError) as info:
        read_nastran(bdf, op4=op4)
    assert PYNASTRAN_INSTALL in str(info.value)
    assert PYNASTRAN_INSTALL == "pip install --no-deps pyNastran==1.4.1 cpylog docopt-ng"


def test_importing_sadacs_does_not_import_pynastran():
    code = ("import sys, sadacs, sadacs.nastran, sadacs.fe_import; "
            "print(sorted(m for m in sys.modules if m.startswith('pyNastran')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
