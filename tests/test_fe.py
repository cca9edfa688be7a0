"""Tests of the solid finite elements in :mod:`sadacs.fe`.

Notation: nodes X (n, 3) m, DOF 3*i + j = displacement of node i along axis j,
M / K the assembled consistent mass / stiffness (3n, 3n).  G (3n, 6) holds the
rigid motions about the frame origin: columns 0..2 the translations e_j,
columns 3..5 the infinitesimal rotations u(X) = e_k x X.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from sadacs import fe

E_AL, NU_AL, RHO_AL = 70e9, 0.33, 2700.0  # aluminium: Pa, -, kg/m^3


# --------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------
def rigid_modes(nodes: np.ndarray) -> np.ndarray:
    """G (3n, 6): translations e_0, e_1, e_2 and rotations e_k x X about the origin."""
    n = nodes.shape[0]
    G = np.zeros((n, 3, 6))
    G[:, [0, 1, 2], [0, 1, 2]] = 1.0
    for k in range(3):
        G[:, :, 3 + k] = np.cross(np.eye(3)[k], nodes)
    return G.reshape(3 * n, 6)


def dofs_of(ids: np.ndarray) -> np.ndarray:
    return (3 * np.asarray(ids)[:, None] + np.arange(3)).ravel()


def boundary_mask(nodes: np.ndarray) -> np.ndarray:
    lo, hi = nodes.min(axis=0), nodes.max(axis=0)
    on_lo = np.isclose(nodes, lo, rtol=0, atol=1e-12)
    on_hi = np.isclose(nodes, hi, rtol=0, atol=1e-12)
    return np.any(on_lo | on_hi, axis=1)


def distorted_mesh(element: str, seed: int, divisions=(2, 2, 2)):
    """Box mesh whose interior nodes are moved randomly by up to 20 % of the grid spacing.

    Moving an interior node makes every element touching it a non-parallelepiped
    (trilinear / triquadratic, for hex27 also curved) hexahedron; the boundary is kept.
    """
    size = np.array([1.0, 0.8, 0.6])
    nodes, elements = fe.box_mesh(size, [0.3, -0.2, 0.5], divisions, element)
    inner = np.flatnonzero(~boundary_mask(nodes))
    spacing = size / (np.asarray(divisions) * (2 if element == "hex27" else 1))
    rng = np.random.default_rng(seed)
    nodes = nodes.copy()
    nodes[inner] += rng.uniform(-0.2, 0.2, (inner.size, 3)) * spacing
    return nodes, elements, inner


def mass_properties(M: sp.spmatrix, nodes: np.ndarray):
    """Mass m, centre of mass c and inertia about c from P = G^T M G.

    P = [[m I, C], [C^T, I_O]] with C_ij = int rho e_i . (e_j x X) dV = m eps_ijk c_k and
    I_O = int rho (|X|^2 I - X X^T) dV; parallel axes: I_c = I_O - m (|c|^2 I - c c^T).
    """
    G = rigid_modes(nodes)
    P = G.T @ (M @ G)
    m = P[0, 0]
    C = P[:3, 3:]
    c = np.array([C[1, 2], C[2, 0], C[0, 1]]) / m
    I_c = P[3:, 3:] - m * (c @ c * np.eye(3) - np.outer(c, c))
    return P, m, c, I_c


# cantilever plate: L x b x t = 2 x 0.2 x 0.02 m, clamped on x = 0
L_PLATE, B_PLATE, T_PLATE = 2.0, 0.2, 0.02
LAMBDA1_SQ = 1.8751040687119611**2  # (beta_1 L)^2 = 3.5160 for the clamped-free beam


def euler_bernoulli_f1(E: float = E_AL, rho: float = RHO_AL) -> float:
    """f_1 = (beta_1 L)^2 / (2 pi L^2) sqrt(E I / (rho A)), I / A = t^2 / 12 (bending about y)."""
    return LAMBDA1_SQ / (2 * np.pi * L_PLATE**2) * np.sqrt(E * T_PLATE**2 / (12 * rho))


F_EB = euler_bernoulli_f1()  # 4.1126 Hz


@lru_cache(maxsize=None)
def cantilever_f1(element: str, divisions: tuple[int, int, int], nu: float = NU_AL) -> float:
    """First eigenfrequency (Hz) of the plate clamped on the x- face (those DOFs removed)."""
    nodes, elements = fe.box_mesh([L_PLATE, B_PLATE, T_PLATE], [0.0, 0.0, 0.0], divisions, element)
    M, K = fe.assemble(nodes, elements, element, E_AL, nu, RHO_AL)
    free = np.setdiff1d(np.arange(3 * nodes.shape[0]), dofs_of(fe.face_nodes(nodes, "x-")))
    Kf, Mf = K[free][:, free].tocsc(), M[free][:, free].tocsc()
    w2 = spla.eigsh(Kf, k=1, M=Mf, sigma=0.0, which="LM", return_eigenvectors=False)
    return float(np.sqrt(w2[0]) / (2 * np.pi))


def richardson_order(f1: float, f2: float, f3: float) -> float:
    """Observed order p for meshes h, h/2, h/4: f_h - f = C h^p  =>  p = log2((f1-f2)/(f2-f3))."""
    return float(np.log2((f1 - f2) / (f2 - f3)))


# --------------------------------------------------------------------------------------
# mesh utilities
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("element", fe.ELEMENTS)
def test_box_mesh_grid_and_local_ordering(element):
    """Grid counts, and node a of every element sits at centre + xi_a * (half element size).

    xi_a is the documented local ordering: hex8 corners (-,-,-),(+,-,-),(+,+,-),(-,+,-), then
    z = +1; hex27 lexicographic a = i + 3 j + 9 k at xi = (i-1, j-1, k-1).
    """
    size, corner, div = np.array([2.0, 1.0, 0.5]), np.array([-1.0, 3.0, 0.25]), np.array([4, 3, 2])
    nodes, elements = fe.box_mesh(size, corner, div, element)
    p = (2 * div + 1) if element == "hex27" else (div + 1)
    k = 27 if element == "hex27" else 8
    assert nodes.shape == (np.prod(p), 3)
    assert elements.shape == (np.prod(div), k)
    assert np.issubdtype(elements.dtype, np.integer)
    np.testing.assert_allclose(nodes.min(axis=0), corner, rtol=0, atol=1e-15)
    np.testing.assert_allclose(nodes.max(axis=0), corner + size, rtol=0, atol=1e-14)
    # every node used, shared correctly: grid point count equals number of unique ids
    assert np.unique(elements).size == nodes.shape[0]
    if element == "hex27":
        xi = np.array(
            [[i - 1, j - 1, kk - 1] for kk in range(3) for j in range(3) for i in range(3)], float
        )
    else:
        xi = np.array([[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1],
                       [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], float)
    X = nodes[elements]  # (ne, k, 3)
    centre = X.mean(axis=1, keepdims=True)
    half = size / div / 2
    np.testing.assert_allclose(X, centre + xi[None] * half, rtol=0, atol=1e-13)


def test_face_nodes_and_element_nodes_around():
    # 5 x 3 x 3 grid
    nodes, elements = fe.box_mesh([1.0, 2.0, 3.0], [0.5, 0.5, 0.5], [2, 1, 1], "hex27")
    assert fe.face_nodes(nodes, "x-").size == 9
    assert fe.face_nodes(nodes, "x+").size == 9
    assert fe.face_nodes(nodes, "y-").size == 15
    assert fe.face_nodes(nodes, "z+").size == 15
    np.testing.assert_allclose(nodes[fe.face_nodes(nodes, "z+"), 2], 3.5)
    np.testing.assert_allclose(nodes[fe.face_nodes(nodes, "y-"), 1], 0.5)
    # a node on the shared face belongs to both elements: all 45 nodes; a corner: one element
    shared = int(np.intersect1d(elements[0], elements[1])[0])
    np.testing.assert_array_equal(fe.element_nodes_around(elements, shared), np.arange(45))
    np.testing.assert_array_equal(fe.element_nodes_around(elements, 0), np.sort(elements[0]))
    # hex8 2x2x2: the centre node touches all 8 elements = all 27 nodes
    n8, e8 = fe.box_mesh([1, 1, 1], [0, 0, 0], [2, 2, 2], "hex8")
    np.testing.assert_array_equal(fe.element_nodes_around(e8, 13), np.arange(27))
    with pytest.raises(ValueError, match="face"):
        fe.face_nodes(nodes, "w+")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(element="tet4"), "unknown element"),
        (dict(size=[1.0, 0.0, 1.0]), "size"),
        (dict(size=[1.0, -1.0, 1.0]), "size"),
        (dict(divisions=[1, 0, 1]), "divisions"),
        (dict(divisions=[1, 1.5, 1]), "divisions"),
        (dict(size=[1.0, 1.0]), "3 components"),
    ],
)
def test_box_mesh_validation(kwargs, match):
    args = dict(size=[1.0, 1.0, 1.0], corner=[0.0, 0.0, 0.0], divisions=[1, 1, 1], element="hex8")
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        fe.box_mesh(**args)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(element="hex20"), "unknown element"),
        (dict(E=0.0), "Young"),
        (dict(E=-1.0), "Young"),
        (dict(nu=0.5), "Poisson"),
        (dict(nu=-1.0), "Poisson"),
        (dict(nu=0.7), "Poisson"),
        (dict(rho=0.0), "density"),
        (dict(element="hex27"), r"shape \(ne, 27\)"),
    ],
)
def test_assemble_validation(kwargs, match):
    nodes, elements = fe.box_mesh([1, 1, 1], [0, 0, 0], [1, 1, 1], "hex8")
    args = dict(nodes=nodes, elements=elements, element="hex8", E=1.0, nu=0.3, rho=1.0)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        fe.assemble(**args)


def test_assemble_rejects_inverted_element():
    nodes, elements = fe.box_mesh([1, 1, 1], [0, 0, 0], [1, 1, 1], "hex8")
    with pytest.raises(ValueError, match="Jacobian"):
        fe.assemble(nodes, elements[:, [1, 0, 3, 2, 5, 4, 7, 6]], "hex8", 1.0, 0.3, 1.0)


# --------------------------------------------------------------------------------------
# 1. mass: rigid-body projection
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("element", fe.ELEMENTS)
def test_rigid_body_mass_properties(element):
    """G^T M G = rigid-body mass matrix of the box: m = rho V, c = box centre, I_c analytic.

    Both interpolations reproduce linear fields exactly, so N G is the exact rigid field
    and G^T M G = int rho (N G)^T (N G) dV has a quadratic integrand, which the 3- and
    2-point Gauss rules integrate exactly: the identities hold to round-off.
    I_c = m/12 diag(b^2 + c^2, a^2 + c^2, a^2 + b^2) for edges (a, b, c).
    """
    size = np.array([0.9, 0.4, 0.25])
    corner = np.array([1.3, -0.7, 2.1])
    rho = 2700.0
    nodes, elements = fe.box_mesh(size, corner, [3, 2, 2], element)
    M, _ = fe.assemble(nodes, elements, element, E_AL, NU_AL, rho)
    P, m, c, I_c = mass_properties(M, nodes)

    m_exact = rho * np.prod(size)
    assert abs(m - m_exact) <= 1e-12 * m_exact
    np.testing.assert_allclose(P[:3, :3], m_exact * np.eye(3), rtol=0, atol=1e-12 * m_exact)
    c_exact = corner + size / 2
    np.testing.assert_allclose(c, c_exact, rtol=0, atol=1e-12 * np.linalg.norm(c_exact))
    a, b, cc = size
    I_exact = m_exact / 12 * np.diag([b**2 + cc**2, a**2 + cc**2, a**2 + b**2])
    assert np.abs(I_c - I_exact).max() <= 1e-10 * np.abs(I_exact).max()
    assert np.allclose(P, P.T, rtol=0, atol=1e-13 * np.abs(P).max())


@settings(max_examples=15, deadline=None)
@given(
    A=st.lists(st.floats(-0.4, 0.4), min_size=9, max_size=9),
    shift=st.lists(st.floats(-5.0, 5.0), min_size=3, max_size=3),
    element=st.sampled_from(fe.ELEMENTS),
)
def test_affine_mesh_mass_and_null_space(A, shift, element):
    """Under X -> F X + s (det F > 0) mass becomes rho det(F) V and rigid motions stay in ker K."""
    F = np.eye(3) + np.array(A).reshape(3, 3)
    assume(np.linalg.det(F) > 0.2)
    nodes, elements = fe.box_mesh([1.0, 0.5, 0.3], [0.0, 0.0, 0.0], [2, 1, 1], element)
    nodes = nodes @ F.T + np.array(shift)
    M, K = fe.assemble(nodes, elements, element, 1.0e9, 0.25, 1000.0)
    Gt = rigid_modes(nodes)[:, 0]
    m = Gt @ (M @ Gt)
    m_exact = 1000.0 * np.linalg.det(F) * 0.15
    assert abs(m - m_exact) <= 1e-12 * m_exact
    G = rigid_modes(nodes)
    assert np.linalg.norm(K @ G) <= 1e-10 * spla.norm(K) * np.linalg.norm(G)


# --------------------------------------------------------------------------------------
# 2. stiffness null space, symmetry, definiteness
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("distorted", [False, True])
@pytest.mark.parametrize("element", fe.ELEMENTS)
def test_rigid_null_space_symmetry_definiteness(element, distorted):
    """K G = 0 (rigid motions produce no strain), K = K^T, M = M^T > 0, and
    dim ker K = 6 exactly: the generalised spectrum K v = w^2 M v has exactly six
    zero eigenvalues (no spurious zero-energy modes with full integration)."""
    if distorted:
        nodes, elements, _ = distorted_mesh(element, seed=7)
    else:
        nodes, elements = fe.box_mesh([0.9, 0.4, 0.25], [1.3, -0.7, 2.1], [3, 2, 1], element)
    M, K = fe.assemble(nodes, elements, element, E_AL, NU_AL, RHO_AL)
    ndof = 3 * nodes.shape[0]
    assert isinstance(M, sp.csr_matrix) and isinstance(K, sp.csr_matrix)
    assert M.shape == K.shape == (ndof, ndof)

    G = rigid_modes(nodes)
    assert np.linalg.norm(K @ G) / (spla.norm(K) * np.linalg.norm(G)) < 1e-10
    assert spla.norm(K - K.T) <= 1e-14 * spla.norm(K)
    assert spla.norm(M - M.T) <= 1e-14 * spla.norm(M)

    Md, Kd = M.toarray(), K.toarray()
    np.linalg.cholesky(Md)  # raises LinAlgError unless M is positive definite
    w2 = sla.eigh(Kd, Md, eigvals_only=True)
    scale = w2[-1]
    assert np.all(np.abs(w2[:6]) < 1e-9 * scale)
    assert w2[6] > 1e-6 * scale


@pytest.mark.parametrize("element", fe.ELEMENTS)
def test_constant_strain_energy_pins_lame_constants(element):
    """u = eps X + W X (eps symmetric, W skew) on a distorted mesh:
    1/2 u^T K u = 1/2 V (lam (tr eps)^2 + 2 mu eps : eps), lam = E nu / ((1+nu)(1-2nu)),
    mu = E / (2 (1+nu)); exact because the strain is reproduced exactly at every Gauss
    point and the volume sum_g w det J = V is integrated exactly."""
    nodes, elements, _ = distorted_mesh(element, seed=3)
    E, nu = E_AL, NU_AL
    _, K = fe.assemble(nodes, elements, element, E, nu, RHO_AL)
    rng = np.random.default_rng(11)
    R = rng.normal(size=(3, 3)) * 1e-3
    eps, W = 0.5 * (R + R.T), 0.5 * (R - R.T)
    u = (nodes @ (eps + W).T).ravel()
    lam = E * nu / ((1 + nu) * (1 - 2 * nu))
    mu = E / (2 * (1 + nu))
    V = 1.0 * 0.8 * 0.6
    energy_exact = 0.5 * V * (lam * np.trace(eps) ** 2 + 2 * mu * np.sum(eps * eps))
    assert abs(0.5 * u @ (K @ u) - energy_exact) <= 1e-11 * energy_exact


# --------------------------------------------------------------------------------------
# 3. patch test
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("element", fe.ELEMENTS)
def test_patch_test_distorted_mesh(element, seed):
    """Linear field u = A X + b imposed on the boundary of a distorted 2x2x2 patch:
    the interior solution of K_ii u_i = -K_ib u_b is the same linear field (to 1e-10).

    A linear field is in the (isoparametric) trial space, its strain is constant and
    the stress does no net work on interior shape functions (int grad N_k . sigma dV = 0):
    exact for hex8 and the curved hex27 because cof(J) grad_xi N_k is a polynomial of
    degree <= 2 resp. <= 5 per direction, integrated exactly by the 2- / 3-point rule;
    for hex8i it needs Taylor's centre-Jacobian correction (sum_g w det J B_inc = 0),
    without which this test fails by ~4e-3 on these meshes.
    """
    nodes, elements, inner = distorted_mesh(element, seed)
    regular, _ = fe.box_mesh([1.0, 0.8, 0.6], [0.3, -0.2, 0.5], [2, 2, 2], element)
    assert np.abs(nodes[inner] - regular[inner]).max() > 1e-3  # the patch really is distorted
    _, K = fe.assemble(nodes, elements, element, E_AL, NU_AL, RHO_AL)
    rng = np.random.default_rng(100 + seed)
    A, b = rng.normal(size=(3, 3)), rng.normal(size=3)
    u = (nodes @ A.T + b).ravel()  # node-major
    bnd = np.flatnonzero(boundary_mask(nodes))
    ii, bb = dofs_of(inner), dofs_of(bnd)
    Kii = K[ii][:, ii].tocsc()
    u_i = spla.spsolve(Kii, -(K[ii][:, bb] @ u[bb]))
    assert np.abs(u_i - u[ii]).max() <= 1e-10 * np.abs(u).max()


# --------------------------------------------------------------------------------------
# 4. cantilever plate eigenfrequency
# --------------------------------------------------------------------------------------
def test_euler_bernoulli_reference():
    """f_1 = 3.5160 / (2 pi L^2) sqrt(E t^2 / (12 rho)) = 4.113 Hz for the aluminium plate."""
    assert abs(F_EB - 4.113) < 1e-3


def test_cantilever_hex27_aluminium():
    """hex27 meshes [5,1,1], [10,1,1], [20,1,1] of the clamped aluminium plate.

    Nested conforming spaces (each mesh bisects the previous in x) and Rayleigh-Ritz
    min-max => f_1 decreases monotonically with refinement.  The finest mesh is within
    1.5 % of Euler-Bernoulli 4.113 Hz.  The converged 3-D value is ~4.15 Hz, above the
    beam value because the clamp prevents the Poisson (anticlastic) contraction and the
    plate is partly in plate bending (E / (1 - nu^2) would give +6 %).

    Note: with nu = 0.33 these meshes give a Richardson order of only ~1.1 (measured up to
    [320,1,1]: 1.3-1.5): the clamped face restrains the Poisson contraction, producing a
    stress concentration / boundary layer at x = 0 that a uniform mesh does not resolve,
    plus parasitic shear at element aspect ratios L_e / t = 20..5.  The element's order
    is therefore checked on the Poisson-free problem in the next test.
    """
    f = [cantilever_f1("hex27", (n, 1, 1)) for n in (5, 10, 20)]
    assert f[0] > f[1] > f[2]
    assert abs(f[2] - F_EB) / F_EB < 0.015
    assert 4.10 < f[2] < 4.20


def test_cantilever_hex27_convergence_order():
    """Theoretical eigenvalue error of a degree-k conforming element for a smooth
    eigenfunction: lambda_h - lambda = O(h^{2k}); hex27 has k = 2, so p = 4 (frequency,
    sqrt(lambda), has the same order).  With nu = 0 the clamp is compatible with beam
    kinematics (no Poisson boundary layer) and the mode is smooth; meshes [80,1,1],
    [160,1,1], [320,1,1] are in the asymptotic range (measured p = 4.09; on [40..160]
    3.48, on [5..20] 2.0 because of parasitic shear at large aspect ratio).  The limit is
    Timoshenko-like and within 1e-3 of Euler-Bernoulli (t / L = 0.01)."""
    f = [cantilever_f1("hex27", (n, 1, 1), nu=0.0) for n in (80, 160, 320)]
    p = richardson_order(*f)
    assert 3.0 < p < 5.0
    assert abs(f[2] - F_EB) / F_EB < 1e-3


def test_cantilever_hex8i_convergence_order():
    """hex8i interpolates with trilinear (k = 1) functions: eigenvalue order 2k = 2
    (measured 1.996 on [20,40,80] x [1,1] with nu = 0)."""
    f = [cantilever_f1("hex8i", (n, 1, 1), nu=0.0) for n in (20, 40, 80)]
    p = richardson_order(*f)
    assert 1.7 < p < 2.3


def test_cantilever_hex8i_accuracy_and_hex8_locking():
    """hex8i [40,2,2]: within 1.5 % of Euler-Bernoulli and 1 % of hex27 [20,1,1].

    Plain hex8 on the same mesh locks: its bilinear element cannot bend without
    parasitic shear strain, whose energy scales with (L_e / t)^2, so f_1 comes out far
    too high (7.7 Hz, > 1.3 x).  The incompatible modes (1 - xi^2) ... supply exactly the
    missing quadratic bending displacement - that is why hex8i exists.
    """
    f_i = cantilever_f1("hex8i", (40, 2, 2))
    f_27 = cantilever_f1("hex27", (20, 1, 1))
    f_8 = cantilever_f1("hex8", (40, 2, 2))
    assert abs(f_i - F_EB) / F_EB < 0.015
    assert abs(f_i - f_27) / f_27 < 0.01
    assert f_8 > 1.3 * f_i
    assert f_8 > 1.3 * F_EB
