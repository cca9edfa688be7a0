"""Components: the finite-element or rigid models of the bodies (paper: "Definition of the
Structural Model").

One component type per source, one reduced type for all:

* :class:`FEComponent`: nodes, sparse M and K, interface spiders and sensor patches.
  Builders: :func:`box_component` (structured solid mesh, ``sadacs.fe``) and
  :func:`matrix_component` (user nodes + M, K, e.g. read from Matrix Market files): the door
  for other FE sources.
* :class:`RigidComponentModel`: mass, centre of mass, inertia, interface and sensor points.
* :class:`ReducedComponent` (``sadacs.craig_bampton``): what the rest of the code uses.

Frames: everything here is in the component frame (m).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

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

    nodes : (n, 3) m, component frame; DOF 3*i+j = displacement of node i along axis j.
    M, K : (3n, 3n) csr, consistent mass (kg) and stiffness (N/m).
    interfaces : rigid spiders (RBE2), 6 DOF each at their reference point, disjoint node sets.
    sensors : patches for output recovery.
    fixed_interface_modes : number of Craig-Bampton fixed-interface modes to keep.
    spec : a JSON-able description of what built it (hashed for the reduction cache).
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

    @property
    def n_nodes(self) -> int:
        return self.nodes.shape[0]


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
    if patch.face is not None:
        ids = fe.face_nodes(nodes, patch.face)
    elif patch.radius is not None:
        d = np.linalg.norm(nodes - np.asarray(patch.point), axis=1)
        ids = np.flatnonzero(d <= patch.radius)
    else:
        nearest = int(np.argmin(np.linalg.norm(nodes - np.asarray(patch.point), axis=1)))
        ids = fe.element_nodes_around(elements, nearest)
    if len(ids) < 3:
        raise ValueError(f"{what}: the patch has {len(ids)} node(s); a rigid fit needs at least 3 "
                         f"non-collinear nodes (give a larger radius)")
    r = nodes[ids] - nodes[ids].mean(axis=0)
    sv = np.linalg.svd(r, compute_uv=False)
    if sv[1] <= 1e-9 * max(sv[0], 1e-300):
        raise ValueError(f"{what}: the patch's {len(ids)} nodes are collinear, so a rotation about "
                         f"their line is undefined (give a larger radius or a face)")
    return np.asarray(ids, dtype=np.int64)


def box_component(name: str, spec, material) -> FEComponent:
    """Build a structured solid box component from a scenario ``BoxComponent`` and ``Material``."""
    nodes, elements = fe.box_mesh(spec.size, spec.corner, spec.divisions, spec.element)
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
    return FEComponent(name, nodes, M, K, tuple(interfaces), tuple(sensors),
                       spec.fixed_interface_modes, elements,
                       spec={"kind": "box", "component": spec.model_dump(),
                             "material": material.model_dump()})


def _face_centre(spec, face: str) -> np.ndarray:
    lo = np.asarray(spec.corner, dtype=float)
    c = lo + 0.5 * np.asarray(spec.size, dtype=float)
    ax = "xyz".index(face[0])
    c[ax] = lo[ax] if face[1] == "-" else lo[ax] + spec.size[ax]
    return c


def _check_disjoint(name, interfaces):
    seen: dict[int, str] = {}
    for s in interfaces:
        for n in s.nodes:
            if int(n) in seen:
                raise ValueError(f"components.{name}.interfaces.{s.name}: shares node {int(n)} with "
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


def rigid_component(name: str, spec) -> RigidComponentModel:
    """Build a rigid component from a scenario ``RigidComponent``."""
    return RigidComponentModel(
        name, float(spec.mass), np.asarray(spec.com, float), np.asarray(spec.inertia, float),
        tuple(NodeSet(k, np.asarray(p.point, float), np.zeros(0, np.int64)) for k, p in spec.interfaces.items()),
        tuple(NodeSet(k, np.asarray(p.point, float), np.zeros(0, np.int64)) for k, p in spec.sensors.items()),
    )


def rigid_modes(points: np.ndarray) -> np.ndarray:
    """Rigid-body displacement fields (3n, 6) of points (n, 3) about the origin:
    columns 0-2 unit translations, 3-5 small rotations (u = theta x X)."""
    n = points.shape[0]
    G = np.zeros((3 * n, 6))
    for j in range(3):
        G[j::3, j] = 1.0
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    # theta x X for theta = e_x, e_y, e_z
    G[1::3, 3], G[2::3, 3] = -z, y
    G[0::3, 4], G[2::3, 4] = z, -x
    G[0::3, 5], G[1::3, 5] = -y, x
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
