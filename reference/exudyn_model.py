"""The high-fidelity stand-in: the scene of a scenario built in Exudyn.

Stage 1 -- component modes
    :func:`exudyn_component_modes` hands an FE component (our nodes, sparse M and K, interface
    node sets) to ``exudyn.FEM.FEMinterface`` and lets Exudyn compute its Hurty-Craig-Bampton
    modes (RBE2 static modes, sparse solver). The *reference interface* is the first boundary,
    so with ``excludeRigidBodyMotion=True`` every mode is zero on its nodes and the floating
    frame of the FFRF body is rigidly attached to that interface (our body reference frame).
    :func:`mass_subspace_comparison` compares two mode sets (principal angles and MAC after
    mass-orthogonal projection).

Stage 2 -- the scene and its linearisation
    :func:`build_exudyn` builds every body (flexible: ``ObjectFFRFreducedOrder`` carrying the
    Exudyn HCB modes; rigid: ``CreateRigidBody``), placed at its pose for the given gimbal
    angles, and every hinge as joints (see "Hinges" below). :func:`linearized_frequencies`
    returns ``mbs.ComputeODE2Eigenvalues`` at rest (null-space projection of the constraints).

Stage 3 -- the time run
    :func:`reference.exudyn_run.run_reference` (which builds on this module): loads, controllers
    (``reference.exudyn_scene``), generalised-alpha integration (``reference.exudyn_integrate``),
    output channels (``reference.exudyn_probe``), result cache.

Frames (same conventions as ``sadacs``)
    * A body's *component frame* is the frame of its FE model / rigid description. The root's
      component frame is placed at the scenario's ``position`` / ``orientation``; a child's
      follows from its hinge: ``R_{N<-q} = R_{N<-p} p_triad E(angles) q_triad^T`` and the p port
      reference point coincides with the q inboard reference point.
    * Exudyn mesh of a flexible body = our nodes minus ``origin`` = the reference interface's
      reference point, so the FFRF rigid node sits *at* the reference interface, with the
      component axes: its pose is the body reference frame, and ``MarkerNodeRigid`` on it is the
      reference interface. Every other interface is a ``MarkerSuperElementRigid`` on 4
      extreme ("corner") nodes of its spider (the spider moves rigidly in every mode, so any 3+
      non-collinear spider nodes give the same frame; DESIGN.md section 4).
    * A rigid body's Exudyn node is its component origin; interfaces are ``MarkerBodyRigid`` at
      the interface points.

Hinges (the Euler angles are ``E = Rot(a1, th1) Rot(a2, th2) Rot(a3, th3)``, ``sadacs.gimbal``)
    Locked rotations are folded into the marker frames (``localHT`` rotations), free ones are
    revolute joints (``ObjectJointRevoluteZ``) whose z axis is mapped onto the Euler axis:

    * 0 free axes: one ``ObjectJointGeneric`` with all 6 axes constrained; marker frames
      ``p_triad E`` (p side) and ``q_triad`` (q side).
    * 1 free axis k: one revolute joint; marker frames ``p_triad L P_a`` and ``q_triad U^T P_a``
      with ``L`` / ``U`` the products of the locked rotations before / after axis k and ``P_a``
      the rotation taking z to the Euler axis ``a_k``. The joint's angle *is* ``th_k``.
    * 2-3 free axes: a chain of single-axis revolute joints through ``n_free - 1`` light ring
      bodies (``ring_mass`` kg, ``ring_inertia`` kg m^2 isotropic, at the hinge point), one joint
      per free Euler axis in sequence order, the locked rotations between them folded into the
      marker frames. This realises every one of the 12 sequences (Tait-Bryan and proper Euler)
      and every free pattern exactly, including a locked middle angle between two free axes,
      which ``ObjectJointGeneric`` (fixed x-y-z order, dot-product constraints) cannot express.
      The rings add a little inertia at the hinge point. Measured on hub-plate with 3 free axes
      and springs (``tests/test_exudyn_linear.py::test_ring_mass_effect``): the default
      1e-4 kg / 1e-8 kg m^2 rings change the first 10 frequencies by 3e-7 (123, or 313 at a
      middle angle of 1.2 rad) to 1.1e-6 (313 at 0.2 rad, where ring rotations are amplified by
      1/sin(0.2)) relative to 1e-8 kg / 1e-12 kg m^2 rings; the change is proportional to the
      ring inertia (1 g / 1e-6 kg m^2 rings: 2e-5 to 1.1e-4).

    Gimbal springs/dampers (``stiffness`` / ``damping`` > 0 on a free axis) are
    ``ObjectConnectorTorsionalSpringDamper`` on the *same* two markers as that axis' revolute
    joint: marker 0 on the inboard side, so the measured angle is ``+th_k`` and the torque
    ``-k (th_k - offset)`` acts on the outboard side (+) and the inboard side (-). ``offset`` is
    0 for ``spring_reference="zero"`` (the contract's ``-k theta``) or the configuration angle
    for ``"initial"`` (unloaded at the configuration: the rest state of a linearisation).
"""
from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from sadacs.components import FEComponent, rigid_modes
from sadacs.craig_bampton import reduction_key
from sadacs.gimbal import Pi_matrix, euler_matrix, rot_axis
from sadacs.rotations import quat_to_matrix
from sadacs.scenario import Scenario
from sadacs.system import System, build_system


def _exudyn():
    import exudyn
    import exudyn.FEM  # noqa: F401  (registers the FEM module)
    return exudyn


# =============================================================================================
# Stage 1: component modes
# =============================================================================================

@dataclass
class ExudynComponentModes:
    """Exudyn's Hurty-Craig-Bampton modes of one FE component.

    fem : the ``exudyn.FEM.FEMinterface`` (nodes = component nodes - origin, M, K, modeBasis).
    reference : component interface index of the first boundary (the floating frame's).
    boundary_interfaces : component interface index of each boundary list, reference first.
    boundary_nodes : node ids of each boundary list.
    origin : (3,) m, component frame: the Exudyn mesh origin (0 unless shifted).
    n_static : 6 * (number of interfaces - 1) static (constraint) modes, first in the basis.
    n_eigen : fixed-interface modes, after the static ones, ascending frequency.
    fixed_interface_hz : (n_eigen,) Hz ascending.
    seconds : wall time of ``ComputeHurtyCraigBamptonModes``.
    """
    name: str
    fem: object
    reference: int
    boundary_interfaces: tuple[int, ...]
    boundary_nodes: tuple[np.ndarray, ...]
    origin: np.ndarray
    n_static: int
    n_eigen: int
    fixed_interface_hz: np.ndarray
    seconds: float

    @property
    def mode_basis(self) -> np.ndarray:
        """(3N, n_static + n_eigen) nodal displacements of the modes (component axes)."""
        return self.fem.modeBasis["matrix"]


def make_fem_interface(nodes: np.ndarray, M, K):
    """An ``FEMinterface`` holding our nodes (n, 3) and sparse M, K (3n, 3n) (csr)."""
    exu = _exudyn()
    fem = exu.FEM.FEMinterface()
    fem.nodes = {"Position": np.ascontiguousarray(nodes, dtype=float)}
    fem.massMatrix = M.tocsr()
    fem.stiffnessMatrix = K.tocsr()
    return fem


@contextlib.contextmanager
def _seeded_eigsh(seed: int = 0):
    """Exudyn's HCB modes call scipy's ``eigsh`` without a start vector, and scipy then draws
    one from fresh OS entropy: the modes' signs, and their rotation within near-repeated pairs,
    changed from process to process (paper-tree-slew's ci wing: a mode of opposite sign; the
    reference's outputs then differed at its Newton tolerance, ~1e-6 of a channel's range). The
    same space either way; with a fixed generator the reference is reproducible bit for bit."""
    import scipy.sparse.linalg as spla
    original = spla.eigsh

    def eigsh(*args, **kw):
        if kw.get("v0") is None and kw.get("rng") is None:
            kw["rng"] = np.random.default_rng(seed)
        return original(*args, **kw)
    spla.eigsh = eigsh
    try:
        yield
    finally:
        spla.eigsh = original


def exudyn_component_modes(comp: FEComponent, reference: int | str = 0, n_modes: int | None = None,
                           origin=None, use_sparse_solver: bool = True) -> ExudynComponentModes:
    """Exudyn HCB modes (RBE2, ``excludeRigidBodyMotion=True``) of ``comp``.

    reference : interface (index or name) made the first boundary: every mode vanishes on its
        nodes, so the FFRF floating frame is rigidly attached to it.
    n_modes : fixed-interface modes (default ``comp.fixed_interface_modes``).
    origin : (3,) m, shift of the Exudyn mesh (nodes - origin); ``"reference"`` = the reference
        interface's reference point; default no shift.
    The eigen columns are sorted by ascending frequency (Exudyn keeps ARPACK's order).
    """
    exu = _exudyn()
    names = [i.name for i in comp.interfaces]
    ref = names.index(reference) if isinstance(reference, str) else int(reference)
    order = [ref] + [i for i in range(len(comp.interfaces)) if i != ref]
    if origin is None:
        origin = np.zeros(3)
    elif isinstance(origin, str):
        if origin != "reference":
            raise ValueError(f"origin: expected (3,) or 'reference', got {origin!r}")
        origin = np.asarray(comp.interfaces[ref].point, float)
    origin = np.asarray(origin, float).reshape(3)
    n_eig = int(comp.fixed_interface_modes if n_modes is None else n_modes)
    fem = make_fem_interface(comp.nodes - origin, comp.M, comp.K)
    bnodes = tuple(np.asarray(comp.interfaces[i].nodes, dtype=np.int64) for i in order)
    t0 = time.perf_counter()
    with _seeded_eigsh():
        fem.ComputeHurtyCraigBamptonModes(
            boundaryNodesList=[list(map(int, b)) for b in bnodes], nEigenModes=n_eig,
            useSparseSolver=use_sparse_solver, computationMode=exu.FEM.HCBstaticModeSelection.RBE2,
            excludeRigidBodyMotion=True, timerTreshold=10**12)   # (Exudyn's spelling) no timer prints
    seconds = time.perf_counter() - t0
    n_static = 6 * (len(order) - 1)
    B = fem.modeBasis["matrix"]
    lam = np.asarray(fem.eigenValues, float)
    if n_eig:
        srt = np.argsort(lam)
        lam = lam[srt]
        B[:, n_static:] = B[:, n_static + srt]
        fem.eigenValues = lam
    hz = np.sqrt(np.abs(lam)) / (2 * np.pi)
    return ExudynComponentModes(comp.name, fem, ref, tuple(order), bnodes, origin, n_static, n_eig,
                                hz, seconds)


def mass_subspace_comparison(A: np.ndarray, B: np.ndarray, M) -> dict:
    """Compare span(A) and span(B) (columns are nodal fields, (3N, na), (3N, nb)) in the mass
    inner product ``<u, v> = u^T M v``.

    Returns a dict with
      ``cosines`` : cosines of the principal angles between the two subspaces, descending
          (singular values of ``Qa^T M Qb`` with ``Qa``, ``Qb`` M-orthonormal bases); all 1 means
          identical subspaces (when na = nb);
      ``mac_b_in_a`` : (nb,) for every column b of B, ``|P_A b|_M^2 / |b|_M^2`` where ``P_A`` is
          the M-orthogonal projection onto span(A) (the MAC of b with its best approximation in A);
      ``mac_a_in_b`` : likewise for the columns of A in span(B);
      ``max_angle_rad`` : largest principal angle, from its sine (accurate for tiny angles):
          the largest M-norm singular value of ``Qb - Qa (Qa^T M Qb)``.
    """
    def _orth(X):
        G = X.T @ (M @ X)
        G = 0.5 * (G + G.T)
        L = np.linalg.cholesky(G)
        return sla.solve_triangular(L, X.T, lower=True).T      # X L^-T

    Qa, Qb = _orth(A), _orth(B)
    C = Qa.T @ (M @ Qb)
    cos = np.clip(np.linalg.svd(C, compute_uv=False), 0.0, 1.0)

    def _mac(X, Q):
        MX = M @ X
        proj = Q.T @ MX                                        # coordinates in the M-orthonormal Q
        return np.einsum("ij,ij->j", proj, proj) / np.einsum("ij,ij->j", X, MX)

    Rb = Qb - Qa @ C
    s2 = np.linalg.eigvalsh(Rb.T @ (M @ Rb)) if Rb.shape[1] else np.zeros(1)
    sin_max = float(np.sqrt(np.clip(s2.max(), 0.0, 1.0)))
    return {"cosines": cos, "mac_b_in_a": _mac(B, Qa), "mac_a_in_b": _mac(A, Qb),
            "max_angle_rad": float(np.arcsin(sin_max))}


def exudyn_basis_with_rigid(modes: ExudynComponentModes) -> np.ndarray:
    """(3N, 6 + n) Exudyn's modes plus the 6 rigid motions of the floating frame."""
    G = rigid_modes(modes.fem.nodes["Position"])
    return np.hstack([G, modes.mode_basis])


# =============================================================================================
# Stage 2: the scene
# =============================================================================================

class UnsupportedComponent(ValueError):
    """A component the Exudyn reference cannot model as an FFRF body (the message says why)."""


def fe_components(sc: Scenario) -> dict[str, FEComponent]:
    """The FE components of a scenario used by its bodies (name -> FEComponent): boxes built,
    users' models (matrices, NASTRAN, meshes) read exactly as the fast solver reads them.

    Refused (:class:`UnsupportedComponent`): a delivered Craig-Bampton model (no nodal model to
    float: ``ObjectFFRFreducedOrder`` needs the nodes and the full M and K) and an FE model with
    6 DOF per node (Exudyn's FEM interface and ``ObjectFFRFreducedOrder`` carry 3 translational
    DOF per node, so nodal rotations and rotary inertia would be dropped)."""
    from sadacs.system import fe_component
    out = {}
    for b in sc.bodies:
        if b.component in out:
            continue
        _refuse_delivered(b.component, sc.components[b.component])
        fc = fe_component(b.component, sc)
        if fc is None:
            continue
        _refuse_dofs(b.component, fc.dofs_per_node)
        out[b.component] = fc
    return out


def check_supported(sc: Scenario) -> None:
    """Refuse (:class:`UnsupportedComponent`) what :func:`fe_components` would, before any run
    and reading only what the scenario does not say: a box or a solid mesh has 3 DOF per node and
    a matrices component states its count; only a NASTRAN model is read to count them (``compare``
    refused a 6-DOF model after the rigid baseline and the fast solver had run)."""
    from sadacs.system import fe_component
    for cname in dict.fromkeys(b.component for b in sc.bodies):
        spec = sc.components[cname]
        _refuse_delivered(cname, spec)
        if spec.shape == "matrices":
            _refuse_dofs(cname, spec.dofs_per_node)
        elif spec.shape == "nastran":
            _refuse_dofs(cname, fe_component(cname, sc).dofs_per_node)


def _refuse_delivered(cname: str, spec) -> None:
    if spec.shape == "craig_bampton":
        raise UnsupportedComponent(
            f"components.{cname}: a delivered Craig-Bampton model has no nodal FE model, "
            f"which the Exudyn reference (ObjectFFRFreducedOrder) needs; compare it through the "
            f"component's FE model (shape = \"matrices\", \"nastran\" or \"mesh\")")


def _refuse_dofs(cname: str, dofs_per_node: int) -> None:
    if dofs_per_node != 3:
        raise UnsupportedComponent(
            f"components.{cname}: the model has {dofs_per_node} DOF per node; the Exudyn "
            f"reference's FFRF bodies carry 3 translational DOF per node (nodal rotations and "
            f"rotary inertia cannot enter), so it runs on solid models (3 DOF per node) only")


def corner_nodes(nodes: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """Up to 4 spider nodes at the extremes of the patch's two main in-plane directions (the 4
    corners of a rectangular face); all nodes if fewer than 3 distinct extremes are found."""
    X = nodes[ids]
    c = X.mean(axis=0)
    _, _, Vt = np.linalg.svd(X - c, full_matrices=False)
    u1, u2 = Vt[0], Vt[1]
    pick = []
    for s1 in (-1, 1):
        for s2 in (-1, 1):
            k = int(np.argmax((X - c) @ (s1 * u1 + s2 * u2)))
            if k not in pick:
                pick.append(k)
    if len(pick) < 3:
        return np.asarray(ids)
    return np.asarray(ids)[np.sort(pick)]


def _z_to_axis(a: int) -> np.ndarray:
    """Proper rotation P with P e_z = e_a (a cyclic permutation of the axes)."""
    P = np.eye(3)
    if a == 0:
        P = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    elif a == 1:
        P = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    return P


def _prod_rot(axes, angles, ks) -> np.ndarray:
    R = np.eye(3)
    for k in ks:
        R = R @ rot_axis(axes[k], angles[k])
    return R


@dataclass
class BodyHandle:
    """One body in the Exudyn scene.

    kind : "ffrf" or "rigid". object, node : Exudyn object / rigid-body node index; modal_node :
    the FFRF modal coordinates' node (None for rigid). modes : ExudynComponentModes (ffrf).
    origin : (3,) m, component-frame position of the Exudyn node. R, r : (3, 3), (3,) initial
    pose of the component frame in N. v, w : (3,) initial velocity of the component origin and
    angular velocity, N frame. n_modes : modal coordinates.
    """
    name: str
    kind: str
    object: object
    node: object
    modal_node: object
    modes: ExudynComponentModes | None
    origin: np.ndarray
    R: np.ndarray
    r: np.ndarray
    v: np.ndarray
    w: np.ndarray
    n_modes: int = 0


@dataclass
class HingeHandle:
    """One hinge. joints : Exudyn object per joint (one generic joint when all axes are locked,
    else one revolute per free axis, in sequence order). axis_markers : free axis k (0-based) ->
    (marker 0 on the inboard side, marker 1 on the outboard side) of its revolute joint.
    springs : free axis -> torsional spring-damper object. rings : ring body objects."""
    name: str
    joints: list
    axis_markers: dict
    springs: dict
    rings: list
    ring_nodes: list


@dataclass
class ExudynScene:
    SC: object
    mbs: object
    system: System
    angles: np.ndarray
    bodies: list
    hinges: list
    ring_mass: float
    ring_inertia: float
    setup_seconds: float = 0.0
    info: dict = field(default_factory=dict)


def _ring_masses(system, ring_mass: float) -> dict:
    """Per rigid body, the ring bodies' point masses its hinges put at its ports: [(mass, point in
    the component frame), ...]. A ring's centre is the hinge point, which is fixed in the parent
    body, so its mass moves exactly as a point mass of the parent there would: taking it off the
    parent's mass properties (:func:`_without_point_masses`) leaves only the rings' own rotational
    inertia as the model's addition. (On a three-axis rigid tree of 3-50 kg bodies the rings had
    moved the hinge angles by 4e-5 rad from sadacs' and Pinocchio's, converged in the step; a
    flexible parent keeps them: its ports are nodes of the reduced model.)"""
    out: dict = {}
    for hd in system.hinges:
        n_rings = int(np.count_nonzero(hd.free)) - 1
        if n_rings > 0 and system.comps[hd.p_body].rigid:
            pt = np.asarray(system.comps[hd.p_body].interface_points[hd.port], float)
            out.setdefault(hd.p_body, []).append((n_rings * ring_mass, pt))
    return out


def _without_point_masses(mass: float, com: np.ndarray, inertia: np.ndarray, points) -> tuple:
    """(mass, com, inertia about the com) of a rigid body from which the point masses ``points``
    [(m, x), ...] are taken off, so that it and the point masses have the given properties. Left
    as given if that would leave it without a positive mass or a positive definite inertia."""
    if not points:
        return mass, com, inertia
    E = np.eye(3)
    I_o = inertia + mass * (com @ com * E - np.outer(com, com))           # about the component origin
    m, first = mass, mass * com
    for mp, x in points:
        m -= mp
        first = first - mp * x
        I_o = I_o - mp * (x @ x * E - np.outer(x, x))
    if not m > 0:
        return mass, com, inertia
    c = first / m
    I_c = I_o - m * (c @ c * E - np.outer(c, c))
    I_c = 0.5 * (I_c + I_c.T)
    if np.linalg.eigvalsh(I_c)[0] <= 0:
        return mass, com, inertia
    return m, c, I_c


def _poses(system: System, angles: np.ndarray, at_rest: bool = False):
    """Initial pose (R, r) and velocity (v, w), N frame, of every body's component frame, and of
    the hinge points, at ``angles``; velocities and rates from the scenario (free axes only)
    unless ``at_rest``."""
    sc = system.scenario
    n = system.n_bodies
    R = [None] * n
    r = [None] * n
    v = [None] * n
    w = [None] * n
    root = system.order[0]
    b0 = sc.bodies[root]
    R[root] = quat_to_matrix(b0.orientation) if b0.orientation is not None else np.eye(3)
    r[root] = np.asarray(b0.position if b0.position is not None else np.zeros(3), float)
    v[root] = np.asarray(b0.velocity if b0.velocity is not None else np.zeros(3), float)
    w[root] = R[root] @ np.asarray(b0.angular_velocity if b0.angular_velocity is not None else np.zeros(3), float)
    if at_rest:
        v[root], w[root] = np.zeros(3), np.zeros(3)
    hinge_point = {}
    for b in system.order[1:]:
        h = system.hinge_of[b]
        hd = system.hinges[h]
        p = hd.p_body
        pc, qc = system.comps[p], system.comps[b]
        R[b] = R[p] @ hd.p_triad @ euler_matrix(hd.axes, angles[h]) @ hd.q_triad.T
        x = r[p] + R[p] @ pc.interface_points[hd.port]
        hinge_point[h] = x
        r[b] = x - R[b] @ qc.interface_points[hd.inboard]
        rates = np.zeros(3) if at_rest else np.where(hd.free, hd.rates, 0.0)
        w_rel = R[p] @ hd.p_triad @ (Pi_matrix(hd.axes, angles[h]) @ rates)
        w[b] = w[p] + w_rel
        vx = v[p] + np.cross(w[p], x - r[p])
        v[b] = vx + np.cross(w[b], r[b] - x)
    return R, r, v, w, hinge_point


def build_exudyn(system_or_scenario, angles=None, n_modes: dict | int | None = None,
                 ring_mass: float = 1e-4, ring_inertia: float = 1e-8, springs: bool = True,
                 spring_reference: str = "zero", at_rest: bool = False, cache_dir=None,
                 modes_cache: dict | None = None, visual: bool = False) -> ExudynScene:
    """Build the scene in Exudyn (not assembled).

    system_or_scenario : a ``sadacs.system.System`` or a ``Scenario`` (then built with
        ``build_system(sc, cache_dir)``).
    angles : (n_hinges, 3) rad configuration (default: the scenario's initial angles); bodies are
        placed by their hinges at these angles and locked axes stay at them.
    n_modes : fixed-interface modes per component (int for all, or {component: int}); default
        each component's ``fixed_interface_modes`` (the same model as sadacs).
    ring_mass, ring_inertia : of the ring bodies between the revolute joints of a hinge with 2-3
        free axes.
    springs : add the gimbal springs/dampers of the scenario.
    spring_reference : "zero" (torque -k theta) or "initial" (-k (theta - angle at ``angles``)).
    at_rest : ignore the scenario's initial velocities and rates (all bodies at rest).
    modes_cache : dict reused across calls: (component hash, reference interface, n_modes) ->
        (ExudynComponentModes, ObjectFFRFreducedOrderInterface); saves the HCB and FFRF setup.
    """
    exu = _exudyn()
    import exudyn.itemInterface as eii
    from exudyn.rigidBodyUtilities import RigidBodyInertia

    t0 = time.perf_counter()
    if isinstance(system_or_scenario, Scenario):
        system = build_system(system_or_scenario, cache_dir)
    else:
        system = system_or_scenario
    sc = system.scenario
    angles = system.initial_angles() if angles is None else np.asarray(angles, float).reshape(-1, 3)
    if spring_reference not in ("zero", "initial"):
        raise ValueError(f"spring_reference: expected 'zero' or 'initial', got {spring_reference!r}")
    fe = fe_components(sc)
    modes_cache = {} if modes_cache is None else modes_cache

    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    R, r, v, w, hinge_point = _poses(system, angles, at_rest)

    rings_on = _ring_masses(system, ring_mass)
    bodies: list = [None] * system.n_bodies
    for b in system.order:
        body = sc.bodies[b]
        comp = system.comps[b]
        if comp.rigid:
            m_b, c_b, I_b = _without_point_masses(comp.mass, np.asarray(comp.com, float),
                                                  np.asarray(comp.inertia, float), rings_on.get(b, []))
            inertia = RigidBodyInertia(mass=m_b, inertiaTensor=I_b, com=c_b, inertiaTensorAtCOM=True)
            d = mbs.CreateRigidBody(name=body.name, referencePosition=list(r[b]),
                                    referenceRotationMatrix=R[b], initialVelocity=list(v[b]),
                                    initialAngularVelocity=list(w[b]), inertia=inertia,
                                    returnDict=True, show=visual)
            bodies[b] = BodyHandle(body.name, "rigid", d["bodyNumber"], d["nodeNumber"], None, None,
                                   np.zeros(3), R[b], r[b], v[b], w[b], 0)
            continue
        fc = fe[body.component]
        ref = system.reference_interface[b]
        nm = n_modes.get(body.component) if isinstance(n_modes, dict) else n_modes
        nm = fc.fixed_interface_modes if nm is None else int(nm)
        key = (reduction_key(fc), ref, nm)
        if key not in modes_cache:
            em = exudyn_component_modes(fc, ref, nm, origin="reference")
            modes_cache[key] = (em, exu.FEM.ObjectFFRFreducedOrderInterface(em.fem))
        em, cms = modes_cache[key]
        pos = r[b] + R[b] @ em.origin
        vel = v[b] + np.cross(w[b], R[b] @ em.origin)
        d = cms.AddObjectFFRFreducedOrder(mbs, positionRef=list(pos), initialVelocity=list(vel),
                                          rotationMatrixRef=R[b], initialAngularVelocity=list(w[b]),
                                          name=body.name)
        bodies[b] = BodyHandle(body.name, "ffrf", d["oFFRFreducedOrder"], d["nRigidBody"],
                               d["nGenericODE2"], em, em.origin, R[b], r[b], v[b], w[b],
                               em.mode_basis.shape[1])

    def marker(b: int, i: int, A: np.ndarray):
        """Rigid marker at interface i of body b whose frame has orientation A (component axes)."""
        bh = bodies[b]
        comp = system.comps[b]
        A = np.asarray(A, float)
        if bh.kind == "rigid":
            return mbs.AddMarker(eii.MarkerBodyRigid(
                bodyNumber=bh.object, localHT=exu.HT(rotation=A, translation=comp.interface_points[i])))
        if i == bh.modes.reference:
            return mbs.AddMarker(eii.MarkerNodeRigid(nodeNumber=bh.node, localHT=exu.HT(rotation=A)))
        fc = fe[sc.bodies[b].component]
        ids = corner_nodes(fc.nodes, fc.interfaces[i].nodes)
        xs = fc.nodes[ids] - bh.origin
        offset = (fc.interfaces[i].point - bh.origin) - xs.mean(axis=0)
        return mbs.AddMarker(eii.MarkerSuperElementRigid(
            bodyNumber=bh.object, meshNodeNumbers=[int(k) for k in ids],
            weightingFactors=[1.0 / len(ids)] * len(ids),
            localHT=exu.HT(rotation=A, translation=offset)))

    hinges: list = [None] * len(system.hinges)
    for b in system.order[1:]:
        h = system.hinge_of[b]
        hd = system.hinges[h]
        a = angles[h]
        ax = hd.axes
        free = [k for k in range(3) if hd.free[k]]
        hh = HingeHandle(hd.name, [], {}, {}, [], [])
        if not free:
            m0 = marker(hd.p_body, hd.port, hd.p_triad @ euler_matrix(ax, a))
            m1 = marker(b, hd.inboard, hd.q_triad)
            hh.joints.append(mbs.AddObject(eii.ObjectJointGeneric(
                markerNumbers=[m0, m1], constrainedAxes=[1] * 6)))
            hinges[h] = hh
            continue
        # locked rotations: before the first free axis, between free axes, after the last
        seg = [list(range(0, free[0]))]
        for j in range(len(free) - 1):
            seg.append(list(range(free[j] + 1, free[j + 1])))
        seg.append(list(range(free[-1] + 1, 3)))
        Lk = [_prod_rot(ax, a, s) for s in seg]
        # previous link: ("body", body index, base) or ("ring", ring object, base); base = rotation
        # of the frame before the next free axis, in that link's frame
        prev = ("body", hd.p_body, hd.p_triad @ Lk[0])
        R_prev = R[hd.p_body] @ hd.p_triad @ Lk[0]          # N orientation of the frame before axis
        x = hinge_point[h]
        w_prev = w[hd.p_body]
        rates = np.zeros(3) if at_rest else np.where(hd.free, hd.rates, 0.0)
        for j, k in enumerate(free):
            P = _z_to_axis(ax[k])
            if prev[0] == "body":
                m0 = marker(prev[1], hd.port, prev[2] @ P)
            else:
                m0 = mbs.AddMarker(eii.MarkerBodyRigid(bodyNumber=prev[1],
                                                        localHT=exu.HT(rotation=prev[2] @ P)))
            R_link = R_prev @ rot_axis(ax[k], a[k])            # frame after axis k
            w_link = w_prev + R_prev @ np.eye(3)[ax[k]] * rates[k]
            if j < len(free) - 1:
                d = mbs.CreateRigidBody(
                    name=f"{hd.name}.ring{j + 1}", referencePosition=list(x), referenceRotationMatrix=R_link,
                    initialVelocity=list(_point_velocity(bodies[hd.p_body], x)),
                    initialAngularVelocity=list(w_link),
                    inertia=RigidBodyInertia(mass=ring_mass, inertiaTensor=ring_inertia * np.eye(3)),
                    returnDict=True, show=visual)
                hh.rings.append(d["bodyNumber"])
                hh.ring_nodes.append(d["nodeNumber"])
                m1 = mbs.AddMarker(eii.MarkerBodyRigid(bodyNumber=d["bodyNumber"],
                                                        localHT=exu.HT(rotation=P)))
                prev = ("ring", d["bodyNumber"], Lk[j + 1])
                R_prev = R_link @ Lk[j + 1]
                w_prev = w_link
            else:
                m1 = marker(b, hd.inboard, hd.q_triad @ Lk[-1].T @ P)
            hh.joints.append(mbs.AddObject(eii.ObjectJointRevoluteZ(markerNumbers=[m0, m1])))
            hh.axis_markers[k] = (m0, m1)
            kk, dd = float(hd.stiffness[k]), float(hd.damping[k])
            if springs and (kk > 0 or dd > 0):
                off = float(a[k]) if spring_reference == "initial" else 0.0
                hh.springs[k] = mbs.AddObject(eii.ObjectConnectorTorsionalSpringDamper(
                    markerNumbers=[m0, m1], stiffness=kk, damping=dd, offset=off))
        hinges[h] = hh

    scene = ExudynScene(SC, mbs, system, angles, bodies, hinges, ring_mass, ring_inertia,
                        time.perf_counter() - t0)
    scene.info["exudyn_version"] = exu.__version__
    return scene


def _point_velocity(bh: BodyHandle, x: np.ndarray) -> np.ndarray:
    return bh.v + np.cross(bh.w, x - bh.r)


def expected_rigid_count(system: System, springs: bool = True) -> int:
    """Zero-frequency modes: 6 free-floating + free axes without a spring."""
    n = 6
    for hd in system.hinges:
        for k in np.flatnonzero(hd.free):
            if not (springs and hd.stiffness[k] > 0):
                n += 1
    return n


@dataclass
class LinearizedModes:
    """Exudyn's linearised undamped frequencies at rest.

    hz : all frequencies (Hz), ascending. n_rigid : zero-frequency modes expected (skipped).
    flexible_hz : hz[n_rigid:]. rigid_hz : hz[:n_rigid] (should be ~0). n_ode2 : ODE2 coordinates.
    seconds : {"build", "assemble", "eigen"} wall times.
    """
    hz: np.ndarray
    n_rigid: int
    n_ode2: int
    seconds: dict
    scene: ExudynScene | None = None

    @property
    def flexible_hz(self) -> np.ndarray:
        return self.hz[self.n_rigid:]

    @property
    def rigid_hz(self) -> np.ndarray:
        return self.hz[:self.n_rigid]


def linearized_frequencies(system_or_scenario, angles=None, springs: bool = True,
                           keep_scene: bool = False, relative_epsilon: float | None = None,
                           signed: bool = False, **build_kw) -> LinearizedModes:
    """``mbs.ComputeODE2Eigenvalues(convert2Frequencies=True, ignoreAlgebraicEquations=False)`` of
    the scene at rest at ``angles`` (default: initial angles), gimbal springs unloaded there.

    signed : instead, eigenvalues without absolute values (``useAbsoluteValues=False``), returned
        as ``sign(lambda) sqrt(|lambda|) / 2 pi``: a negative value is an unstable direction (e.g.
        a spring acting with the wrong sign).
    relative_epsilon : numerical-differentiation step of Exudyn's jacobian (default 1e-7).

    Comparable with ``sadacs.modes.system_modes(sadacs.merge.merge(system, angles, springs=True),
    system).hz`` (same component modes, same hinge kinematics, linearised about the same pose).
    """
    t0 = time.perf_counter()
    build_kw.setdefault("spring_reference", "initial")
    scene = build_exudyn(system_or_scenario, angles=angles, springs=springs, at_rest=True, **build_kw)
    t1 = time.perf_counter()
    scene.mbs.Assemble()
    t2 = time.perf_counter()
    settings = None
    if relative_epsilon is not None:
        settings = _exudyn().SimulationSettings()
        settings.staticSolver.newton.numericalDifferentiation.relativeEpsilon = relative_epsilon
    if signed:
        lam, _ = scene.mbs.ComputeODE2Eigenvalues(simulationSettings=settings, convert2Frequencies=False,
                                                  useAbsoluteValues=False, ignoreAlgebraicEquations=False)
        lam = np.asarray(lam, float)
        srt = np.argsort(np.abs(lam))
        hz = np.sign(lam[srt]) * np.sqrt(np.abs(lam[srt])) / (2 * np.pi)
    else:
        hz, _ = scene.mbs.ComputeODE2Eigenvalues(simulationSettings=settings, convert2Frequencies=True,
                                                 ignoreAlgebraicEquations=False)
    t3 = time.perf_counter()
    n_ode2 = scene.mbs.systemData.ODE2Size()
    return LinearizedModes(np.asarray(hz, float), expected_rigid_count(scene.system, springs), n_ode2,
                           {"build": t1 - t0, "assemble": t2 - t1, "eigen": t3 - t2},
                           scene if keep_scene else None)
