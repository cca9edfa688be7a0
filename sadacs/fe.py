"""Linear-elastic solid finite elements on structured box meshes.

Frames and units
----------------
All coordinates and displacements are expressed in one Cartesian frame, the
frame in which the box is described (for a flexible body: the body / FE
frame).  Lengths are in m, displacements in m, Young's modulus in Pa, density
in kg/m^3.  Mass matrices are therefore in kg and stiffness matrices in N/m.

Degrees of freedom
------------------
Every node carries three translational DOFs.  Global DOF ordering is
node-major: DOF ``3*i + j`` is the displacement of node ``i`` along frame axis
``j`` (0 = x, 1 = y, 2 = z).

Elements
--------
``"hex27"``
    27-node triquadratic Lagrange hexahedron, full 3x3x3 Gauss quadrature for
    both stiffness and mass.
``"hex8i"``
    8-node trilinear hexahedron enriched with the Wilson incompatible modes
    ``1-xi^2, 1-eta^2, 1-zeta^2`` (9 internal DOFs), using Taylor's
    modification (mode gradients built with the Jacobian at the element
    centre and weighted by ``det J0 / det J``) so that the patch test is
    passed on distorted meshes.  The internal DOFs are condensed statically at
    element level.  2x2x2 Gauss.  Consistent mass from the 8 trilinear shape
    functions only.
``"hex8"``
    Plain 8-node trilinear hexahedron, 2x2x2 Gauss.  Suffers from shear
    locking in bending; it is kept only to demonstrate why ``hex8i`` exists.

Local node ordering (reference coordinates ``(xi, eta, zeta)`` in [-1, 1]^3,
aligned with the frame axes x, y, z for the meshes built by :func:`box_mesh`)
------------------------------------------------------------------------------
hex8 / hex8i (the usual "counter-clockwise bottom face, then top face")::

    0 (-1,-1,-1)   1 (+1,-1,-1)   2 (+1,+1,-1)   3 (-1,+1,-1)
    4 (-1,-1,+1)   5 (+1,-1,+1)   6 (+1,+1,+1)   7 (-1,+1,+1)

hex27 (tensor-product / lexicographic ordering, xi fastest)::

    local index a = i + 3*j + 9*k,   i, j, k in {0, 1, 2}
    node a sits at (xi, eta, zeta) = (i - 1, j - 1, k - 1)

so e.g. 0 = corner (-1,-1,-1), 1 = mid-edge (0,-1,-1), 4 = mid-face
(0,0,-1), 13 = centre (0,0,0), 26 = corner (+1,+1,+1).

All element computations (Jacobians, strain operators, element matrices,
condensation) are vectorised over elements and Gauss points with numpy
(einsum / batched matmul); to bound temporary memory the elements are
processed in blocks of a few hundred to a few thousand (no per-element Python
loop).  Assembly goes through ``scipy.sparse`` COO -> CSR, which sums the
duplicate entries of shared nodes.  Element stiffness matrices are
symmetrised (0.5 (Ke + Ke^T)) before assembly.  Element validity (det J > 0)
is checked at the quadrature points.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import scipy.sparse as sp

__all__ = [
    "ELEMENTS",
    "box_mesh",
    "assemble",
    "element_nodes_around",
    "face_nodes",
]

#: Supported element types.  ``hex8`` is plain trilinear, kept only to show locking.
ELEMENTS = ("hex27", "hex8i", "hex8")

_NODES_PER_ELEMENT = {"hex27": 27, "hex8i": 8, "hex8": 8}
_GAUSS_POINTS_PER_DIR = {"hex27": 3, "hex8i": 2, "hex8": 2}

#: Reference coordinates of the hex8 nodes, shape (8, 3), dimensionless.
_HEX8_REF = np.array(
    [
        [-1, -1, -1],
        [+1, -1, -1],
        [+1, +1, -1],
        [-1, +1, -1],
        [-1, -1, +1],
        [+1, -1, +1],
        [+1, +1, +1],
        [-1, +1, +1],
    ],
    dtype=float,
)

#: Grid offsets (i, j, k) in {0, 1, 2}^3 of the hex27 nodes, shape (27, 3), a = i + 3j + 9k.
_HEX27_OFFSETS = np.array(
    [[i, j, k] for k in range(3) for j in range(3) for i in range(3)], dtype=np.int64
)

#: Number of element-matrix entries processed per vectorised block in :func:`assemble`
#: (bounds the size of the temporaries to a few tens of MB).
_BLOCK_ENTRIES = 2**21

_FACES = {"x-": (0, 0), "x+": (0, 1), "y-": (1, 0), "y+": (1, 1), "z-": (2, 0), "z+": (2, 1)}


# --------------------------------------------------------------------------------------
# input validation
# --------------------------------------------------------------------------------------
def _check_element(element: str) -> str:
    if element not in ELEMENTS:
        raise ValueError(f"unknown element {element!r}; expected one of {ELEMENTS}")
    return element


def _check_material(E: float, nu: float, rho: float) -> tuple[float, float, float]:
    E, nu, rho = float(E), float(nu), float(rho)
    if not np.isfinite(E) or E <= 0.0:
        raise ValueError(f"Young's modulus E must be > 0 Pa, got {E}")
    if not np.isfinite(nu) or not (-1.0 < nu < 0.5):
        raise ValueError(f"Poisson's ratio nu must lie in the open interval (-1, 0.5), got {nu}")
    if not np.isfinite(rho) or rho <= 0.0:
        raise ValueError(f"density rho must be > 0 kg/m^3, got {rho}")
    return E, nu, rho


def _check_mesh(nodes, elements, element: str) -> tuple[np.ndarray, np.ndarray]:
    nodes = np.asarray(nodes, dtype=float)
    if nodes.ndim != 2 or nodes.shape[1] != 3:
        raise ValueError(f"nodes must have shape (n, 3), got {nodes.shape}")
    if not np.all(np.isfinite(nodes)):
        raise ValueError("nodes contain non-finite coordinates")
    elements = np.asarray(elements)
    k = _NODES_PER_ELEMENT[element]
    if elements.ndim != 2 or elements.shape[1] != k:
        raise ValueError(
            f"elements for {element!r} must have shape (ne, {k}), got {elements.shape}"
        )
    if elements.shape[0] == 0:
        raise ValueError("elements is empty")
    if not np.issubdtype(elements.dtype, np.integer):
        raise ValueError(f"elements must be an integer array, got dtype {elements.dtype}")
    if elements.min() < 0 or elements.max() >= nodes.shape[0]:
        raise ValueError(
            f"element node indices must lie in [0, {nodes.shape[0] - 1}], "
            f"got range [{elements.min()}, {elements.max()}]"
        )
    return nodes, elements.astype(np.int64, copy=False)


# --------------------------------------------------------------------------------------
# shape functions
# --------------------------------------------------------------------------------------
def _lagrange2(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """1-D quadratic Lagrange basis on nodes (-1, 0, +1).

    x: (q,) reference coordinates.  Returns values and derivatives, each (q, 3).
    """
    x = np.asarray(x, dtype=float)
    val = np.stack([0.5 * x * (x - 1.0), 1.0 - x * x, 0.5 * x * (x + 1.0)], axis=-1)
    der = np.stack([x - 0.5, -2.0 * x, x + 0.5], axis=-1)
    return val, der


def _shape(element: str, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shape functions of the compatible (nodal) interpolation.

    xi: (q, 3) reference points.  Returns N (q, k) and dN/dxi (q, k, 3), where
    dN[g, a, b] = d N_a / d xi_b at point g.
    """
    xi = np.atleast_2d(np.asarray(xi, dtype=float))
    if element == "hex27":
        v = []
        d = []
        for b in range(3):
            vb, db = _lagrange2(xi[:, b])
            v.append(vb[:, _HEX27_OFFSETS[:, b]])  # (q, 27)
            d.append(db[:, _HEX27_OFFSETS[:, b]])
        N = v[0] * v[1] * v[2]
        dN = np.stack([d[0] * v[1] * v[2], v[0] * d[1] * v[2], v[0] * v[1] * d[2]], axis=-1)
        return N, dN
    # trilinear
    f = 1.0 + xi[:, None, :] * _HEX8_REF[None, :, :]  # (q, 8, 3) factors (1 + xi_a xi)
    N = 0.125 * f[..., 0] * f[..., 1] * f[..., 2]
    dN = 0.125 * np.stack(
        [
            _HEX8_REF[None, :, 0] * f[..., 1] * f[..., 2],
            f[..., 0] * _HEX8_REF[None, :, 1] * f[..., 2],
            f[..., 0] * f[..., 1] * _HEX8_REF[None, :, 2],
        ],
        axis=-1,
    )
    return N, dN


@lru_cache(maxsize=None)
def _gauss(npd: int) -> tuple[np.ndarray, np.ndarray]:
    """Tensor Gauss-Legendre rule on [-1,1]^3: points (npd^3, 3) and weights (npd^3,)."""
    x, w = np.polynomial.legendre.leggauss(npd)
    X = np.stack(np.meshgrid(x, x, x, indexing="ij"), axis=-1).reshape(-1, 3)
    W = np.einsum("i,j,k->ijk", w, w, w).reshape(-1)
    return X, W


# --------------------------------------------------------------------------------------
# mesh
# --------------------------------------------------------------------------------------
def box_mesh(size, corner, divisions, element) -> tuple[np.ndarray, np.ndarray]:
    """Structured mesh of the box ``[corner, corner + size]`` (m) with ``divisions`` elements.

    Parameters
    ----------
    size : (3,) float, m
        Edge lengths of the box along the frame axes x, y, z; all > 0.
    corner : (3,) float, m
        Position of the minimum corner in the mesh frame.
    divisions : (3,) int
        Number of elements (nx, ny, nz) along x, y, z; all >= 1.
    element : str
        One of :data:`ELEMENTS`.

    Returns
    -------
    nodes : (n, 3) float, m
        Node positions in the mesh frame.  The nodes form a regular grid of
        ``(px, py, pz)`` points with ``p = d + 1`` (hex8, hex8i) or
        ``p = 2 d + 1`` (hex27: mid-edge, mid-face and centre nodes included);
        node id of grid point ``(ix, iy, iz)`` is ``ix + px * (iy + py * iz)``
        (x fastest).
    elements : (ne, k) int
        Node ids per element in the local ordering documented in the module
        docstring, ``ne = nx * ny * nz``, ``k = 27`` (hex27) or ``8``.
        Element id of cell ``(ex, ey, ez)`` is ``ex + nx * (ey + ny * ez)``.
    """
    _check_element(element)
    size = np.asarray(size, dtype=float).reshape(-1)
    corner = np.asarray(corner, dtype=float).reshape(-1)
    div_in = np.asarray(divisions).reshape(-1)
    if size.shape != (3,) or corner.shape != (3,) or div_in.shape != (3,):
        raise ValueError("size, corner and divisions must each have 3 components")
    if not np.all(np.isfinite(size)) or np.any(size <= 0.0):
        raise ValueError(f"box size must be positive in every direction, got {size.tolist()}")
    if not np.all(np.isfinite(corner)):
        raise ValueError(f"corner must be finite, got {corner.tolist()}")
    if not np.all(np.equal(np.mod(div_in, 1), 0)):
        raise ValueError(f"divisions must be integers, got {div_in.tolist()}")
    div = div_in.astype(np.int64)
    if np.any(div < 1):
        raise ValueError(f"divisions must be >= 1 in every direction, got {div.tolist()}")

    order = 2 if element == "hex27" else 1
    p = order * div + 1  # grid points per direction
    axes = [corner[a] + size[a] * np.linspace(0.0, 1.0, p[a]) for a in range(3)]
    gx, gy, gz = np.meshgrid(*axes, indexing="ij")  # (px, py, pz)
    # node id ix + px*(iy + py*iz): x fastest -> Fortran-order ravel of (px, py, pz) arrays
    nodes = np.stack([gx.ravel(order="F"), gy.ravel(order="F"), gz.ravel(order="F")], axis=1)

    ex, ey, ez = np.meshgrid(*(np.arange(d) for d in div), indexing="ij")
    cell = np.stack([ex.ravel(order="F"), ey.ravel(order="F"), ez.ravel(order="F")], axis=1)
    if element == "hex27":
        offs = _HEX27_OFFSETS  # (27, 3) in {0,1,2}
    else:
        offs = ((_HEX8_REF + 1.0) / 2.0).astype(np.int64)  # (8, 3) in {0,1}
    g = order * cell[:, None, :] + offs[None, :, :]  # (ne, k, 3) grid indices
    elements = g[..., 0] + p[0] * (g[..., 1] + p[1] * g[..., 2])
    return nodes, elements.astype(np.int64)


def element_nodes_around(elements, node) -> np.ndarray:
    """Sorted unique node ids of all elements that contain ``node``.

    elements : (ne, k) int node ids; node : int.  Returns (m,) int (includes
    ``node`` itself; empty if no element contains it).
    """
    elements = np.asarray(elements)
    if elements.ndim != 2:
        raise ValueError(f"elements must have shape (ne, k), got {elements.shape}")
    mask = np.any(elements == int(node), axis=1)
    return np.unique(elements[mask])


def face_nodes(nodes, face, tol=1e-9) -> np.ndarray:
    """Ids of the nodes lying on one face of the bounding box of ``nodes``.

    nodes : (n, 3) float, m, mesh frame.  face : one of ``"x-", "x+", "y-",
    "y+", "z-", "z+"`` (``-`` = minimum, ``+`` = maximum coordinate).
    tol : float, m, absolute distance tolerance to the face plane.
    Returns (m,) int, sorted ascending.
    """
    if face not in _FACES:
        raise ValueError(f"unknown face {face!r}; expected one of {tuple(_FACES)}")
    if not tol >= 0.0:
        raise ValueError(f"tol must be >= 0, got {tol}")
    nodes = np.asarray(nodes, dtype=float)
    if nodes.ndim != 2 or nodes.shape[1] != 3 or nodes.shape[0] == 0:
        raise ValueError(f"nodes must have shape (n, 3) with n >= 1, got {nodes.shape}")
    axis, side = _FACES[face]
    c = nodes[:, axis]
    plane = c.max() if side else c.min()
    return np.flatnonzero(np.abs(c - plane) <= tol)


# --------------------------------------------------------------------------------------
# element matrices
# --------------------------------------------------------------------------------------
def _jacobians(
    X: np.ndarray, dN: np.ndarray, first: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Jacobians of the isoparametric map.

    X : (ne, k, 3) element node coordinates, m.  dN : (q, k, 3) reference gradients.
    Returns J (ne, q, 3, 3) with J[e, g, a, b] = d x_a / d xi_b (m), its
    inverse Jinv (ne, q, 3, 3) (1/m) and det J (ne, q) (m^3).  Raises
    ValueError if det J <= 0 at any of the points (``first`` = global id of
    element 0 of this block, used in the message).
    """
    J = np.einsum("eka,gkb->egab", X, dN, optimize=True)
    det = np.linalg.det(J)
    if not np.all(det > 0.0):
        bad = np.unique(np.nonzero(~(det > 0.0))[0])
        raise ValueError(
            f"{bad.size} element(s) have a non-positive Jacobian determinant "
            f"at a quadrature point (inverted, degenerate or wrongly ordered), "
            f"e.g. element {first + bad[0]}"
        )
    return J, np.linalg.inv(J), det


def _stiffness_from_gradients(
    Ga: np.ndarray, wdet: np.ndarray, lam: float, mu: float, Gb: np.ndarray | None = None
) -> np.ndarray:
    """Element stiffness (block) from physical gradients of interpolation functions.

    Ga : (ne, q, ma, 3) with Ga[e, g, a, i] = d phi_a / d x_i (1/m) at Gauss
    point g, for ma interpolation functions phi_a; Gb : (ne, q, mb, 3) likewise
    for the column functions psi_b (default: Gb = Ga); wdet : (ne, q)
    quadrature weight times det J (m^3).

    Returns Ke (ne, 3 ma, 3 mb) in N/m in *component-major* local order: row
    ``i*ma + a`` is component i (frame axis) of phi_a, column ``j*mb + b``
    component j of psi_b.  Entries (isotropic C = lam I(x)I + 2 mu I_sym):

        Ke[i a, j b] = sum_g wdet (lam Ga_ai Gb_bj + mu Ga_aj Gb_bi + mu delta_ij Ga_a . Gb_b)
                     = integral eps(phi_a e_i) : C : eps(psi_b e_j) dV.
    """
    ne, q, ma, _ = Ga.shape
    Ac = np.ascontiguousarray(Ga.transpose(0, 3, 2, 1)).reshape(ne, 3 * ma, q)  # row i*ma + a
    if Gb is None:
        Bc, mb = Ac, ma
    else:
        mb = Gb.shape[2]
        Bc = np.ascontiguousarray(Gb.transpose(0, 3, 2, 1)).reshape(ne, 3 * mb, q)
    Aw = Ac * wdet[:, None, :]
    # T[e, i a, j b] = sum_g wdet Ga_ai Gb_bj
    T = np.matmul(Aw, Bc.transpose(0, 2, 1)).reshape(ne, 3, ma, 3, mb)
    H = T[:, 0, :, 0, :] + T[:, 1, :, 1, :] + T[:, 2, :, 2, :]  # sum_g wdet Ga_a . Gb_b
    H *= mu
    Ke = np.empty((ne, 3, ma, 3, mb))
    np.multiply(T.transpose(0, 3, 2, 1, 4), mu, out=Ke)  # T[e, j a, i b] = sum wdet Ga_aj Gb_bi
    T *= lam
    Ke += T
    for i in range(3):
        Ke[:, i, :, i, :] += H
    return Ke.reshape(ne, 3 * ma, 3 * mb)


def _symmetrise(A: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """0.5 (A + A^T) over the last two axes of a (ne, d, d) stack (optionally into ``out``)."""
    S = np.add(A, A.transpose(0, 2, 1), out=out)
    S *= 0.5
    return S


def _element_matrices(
    X: np.ndarray,
    element: str,
    lam: float,
    mu: float,
    rho: float,
    out: np.ndarray | None = None,
    first: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Element matrices for all elements at once.

    X : (ne, k, 3) element node coordinates, m, mesh frame; lam, mu : Lame
    constants, Pa; rho : density, kg/m^3; first : global id of element 0.
    Returns Ke (ne, 3k, 3k) N/m in component-major local DOF order ``i*k + a``
    (see :func:`_stiffness_from_gradients`; written into ``out`` if given) and
    the scalar consistent mass Ms (ne, k, k) kg, Ms[a, b] = int rho N_a N_b dV
    (the element mass in component-major order is kron(I_3, Ms)).
    """
    xg, wg = _gauss(_GAUSS_POINTS_PER_DIR[element])
    N, dN = _shape(element, xg)
    _, Jinv, det = _jacobians(X, dN, first)
    wdet = det * wg[None, :]  # (ne, q)
    # physical gradients: d N_a/d x_i = sum_b dN/dxi_b (J^-1)_{b i}
    G = np.einsum("gab,egbi->egai", dN, Jinv, optimize=True)  # (ne, q, k, 3)
    Ms = rho * np.einsum("eg,ga,gb->eab", wdet, N, N, optimize=True)

    if element != "hex8i":
        return _symmetrise(_stiffness_from_gradients(G, wdet, lam, mu), out), Ms

    # Wilson incompatible modes P_m = 1 - xi_m^2, dP_m/dxi_b = -2 xi_m delta_mb, (q, 3, 3)
    dP = np.zeros((xg.shape[0], 3, 3))
    dP[:, [0, 1, 2], [0, 1, 2]] = -2.0 * xg
    # Taylor's modification: gradients with the centre Jacobian J0, weighted by det J0 / det J,
    # so that sum_g wdet * Gi = det J0 J0^-T sum_g w dP/dxi = 0 exactly: a constant strain
    # field does no work on the modes, hence they stay zero and the patch test is passed.
    _, dN0 = _shape(element, np.zeros((1, 3)))
    _, J0inv, det0 = _jacobians(X, dN0, first)  # (ne, 1, 3, 3), (ne, 1)
    Gi = np.einsum("gmb,ebi->egmi", dP, J0inv[:, 0], optimize=True)
    Gi *= (det0 / det)[:, :, None, None]
    Kcc = _stiffness_from_gradients(G, wdet, lam, mu)  # (ne, 24, 24), DOF i*8 + a
    Kci = _stiffness_from_gradients(G, wdet, lam, mu, Gi)  # (ne, 24, 9), internal DOF i*3 + m
    Kii = _stiffness_from_gradients(Gi, wdet, lam, mu)  # (ne, 9, 9)
    # static condensation of the 9 internal DOFs: Kcc - Kci Kii^-1 Kic
    Kcc -= np.matmul(Kci, np.linalg.solve(Kii, Kci.transpose(0, 2, 1)))
    return _symmetrise(Kcc, out), Ms


# --------------------------------------------------------------------------------------
# assembly
# --------------------------------------------------------------------------------------
def assemble(nodes, elements, element, E, nu, rho) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """Assemble the consistent mass and stiffness matrices of a solid mesh.

    Parameters
    ----------
    nodes : (n, 3) float, m
        Node positions in the mesh frame.
    elements : (ne, k) int
        Node ids per element, local ordering of the module docstring
        (k = 27 for hex27, 8 for hex8 / hex8i).  Elements may be general
        (non-rectangular, for hex27 also curved) hexahedra with positive
        Jacobian determinant everywhere.
    element : str
        One of :data:`ELEMENTS`.
    E : float, Pa
        Young's modulus, > 0.
    nu : float
        Poisson's ratio, in (-1, 0.5).
    rho : float, kg/m^3
        Density, > 0.

    Returns
    -------
    M : (3n, 3n) scipy.sparse.csr_matrix, kg
        Consistent mass matrix, symmetric positive definite.
    K : (3n, 3n) scipy.sparse.csr_matrix, N/m
        Stiffness matrix, symmetric positive semi-definite with the six rigid
        motions as null space.

    Both matrices use the node-major DOF order: DOF ``3*i + j`` is the
    displacement (m) of node ``i`` along frame axis ``j``.
    """
    _check_element(element)
    E, nu, rho = _check_material(E, nu, rho)
    nodes, elements = _check_mesh(nodes, elements, element)
    lam = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    mu = E / (2.0 * (1.0 + nu))

    n = nodes.shape[0]
    ndof = 3 * n
    ne, k = elements.shape
    d = 3 * k
    # element matrices, computed in vectorised blocks of elements to bound temporary memory,
    # written straight into the COO value arrays
    Ke = np.empty((ne, d, d))  # N/m, component-major local DOFs
    Ms = np.empty((ne, k, k))  # kg, scalar consistent mass
    block = max(1, _BLOCK_ENTRIES // (d * d))
    for s in range(0, ne, block):
        sl = slice(s, min(s + block, ne))
        _, Ms[sl] = _element_matrices(
            nodes[elements[sl]], element, lam, mu, rho, out=Ke[sl], first=s
        )

    idx_t = np.int32 if ndof < np.iinfo(np.int32).max else np.int64
    # element-local DOF i*k + a (component-major) -> global DOF 3*node + i (node-major)
    dofs = (3 * elements[:, None, :] + np.arange(3)[None, :, None]).reshape(ne, d).astype(idx_t)
    rows = np.broadcast_to(dofs[:, :, None], Ke.shape).ravel()
    cols = np.broadcast_to(dofs[:, None, :], Ke.shape).ravel()
    K = sp.coo_matrix((Ke.reshape(-1), (rows, cols)), shape=(ndof, ndof)).tocsr()
    del Ke, rows, cols

    # mass is block diagonal in the components: M[3a+i, 3b+j] = delta_ij Ms[a, b]
    d3 = dofs.reshape(ne, 3, k)
    mrows = np.broadcast_to(d3[:, :, :, None], (ne, 3, k, k)).ravel()
    mcols = np.broadcast_to(d3[:, :, None, :], (ne, 3, k, k)).ravel()
    mdata = np.broadcast_to(Ms[:, None, :, :], (ne, 3, k, k)).ravel()
    M = sp.coo_matrix((mdata, (mrows, mcols)), shape=(ndof, ndof)).tocsr()
    return M, K
