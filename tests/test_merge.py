"""Structural merge and system modes (paper eqs 14-23) against independent models."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import HealthCheck, given, settings, strategies as st

from sadacs import fe
from sadacs.gimbal import Pi_matrix, SEQUENCES, euler_matrix, sequence_axes, singularity_measure
from sadacs.merge import merge
from sadacs.modes import elastic_flexibility, residual_flexibility, system_modes
from sadacs.rotations import quat_to_matrix, rotvec_to_quat
from sadacs.scenario import parse_scenario
from sadacs.system import build_system

AL = {"E": 70e9, "nu": 0.33, "rho": 2700.0}


def plate_spec(length=1.0, n_modes=10_000, ifs=("x-", "x+"), div=(4, 1, 1), sensors=None):
    names = {"x-": "root", "x+": "tip"}
    return {"shape": "box", "size": [length, 0.1, 0.02], "corner": [0.0, -0.05, -0.01],
            "divisions": list(div), "element": "hex27", "material": "al",
            "fixed_interface_modes": n_modes,
            "interfaces": {names[f]: {"face": f} for f in ifs},
            "sensors": sensors or {"end": {"point": [length, 0.0, 0.0]}}}


def two_plate_scene(angles, free, sequence="123", n_modes=10_000, p_triad=None, q_triad=None):
    return parse_scenario({
        "name": "two-plates", "materials": {"al": AL},
        "components": {"a": plate_spec(1.0, n_modes), "b": plate_spec(0.8, n_modes, ifs=("x-",))},
        "bodies": [{"name": "A", "component": "a"}, {"name": "B", "component": "b"}],
        "hinges": [{"name": "h", "inboard": "A.tip", "outboard": "B.root", "sequence": sequence,
                    "free": free, "angles": angles,
                    "p_triad": p_triad or [1.0, 0, 0, 0], "q_triad": q_triad or [1.0, 0, 0, 0]}],
    })


# --- an independent monolithic model: full FE meshes placed in N, spiders and hinge tied ---------

def _spider_T(nodes, ids, point):
    T = np.zeros((3 * len(ids), 6))
    for k, n in enumerate(ids):
        x = nodes[n] - point
        T[3 * k:3 * k + 3, :3] = np.eye(3)
        T[3 * k:3 * k + 3, 3:] = -np.array([[0, -x[2], x[1]], [x[2], 0, -x[0]], [-x[1], x[0], 0]])
    return T


def monolithic_frequencies(angles, free, sequence="123", p_triad=None, q_triad=None, n=12):
    """Both plates meshed in N (B rotated by the hinge), each face a rigid spider with a 6-DOF
    reference node, the two reference nodes tied: translations equal, relative rotation only
    about the free gimbal axes (directions from Pi, expressed in N)."""
    Pt = quat_to_matrix(p_triad or [1.0, 0, 0, 0])
    Qt = quat_to_matrix(q_triad or [1.0, 0, 0, 0])
    ax = sequence_axes(sequence)
    R_B = Pt @ euler_matrix(ax, angles) @ Qt.T            # B frame in N (A is at the identity)
    joint = np.array([1.0, 0.0, 0.0])                      # A's x+ face centre = B's x- face centre
    meshes = []
    for length, place in ((1.0, None), (0.8, R_B)):
        nodes, els = fe.box_mesh([length, 0.1, 0.02], [0.0, -0.05, -0.01], [4, 1, 1], "hex27")
        if place is not None:
            nodes = joint + nodes @ place.T
        M, K = fe.assemble(nodes, els, "hex27", **AL)
        meshes.append((nodes, M.toarray(), K.toarray()))
    # A: spiders at x- (free end) and x+ (joint); B: spider at its root (joint)
    blocks = []
    for idx, (nodes, M, K) in enumerate(meshes):
        if idx == 0:
            faces = [(fe.face_nodes(nodes, "x-"), np.array([0.0, 0, 0])), (fe.face_nodes(nodes, "x+"), joint)]
        else:
            d = np.abs((nodes - joint) @ R_B[:, 0])
            faces = [(np.flatnonzero(d < 1e-9), joint)]
        ndof = 3 * nodes.shape[0]
        slave = np.zeros(ndof, bool)
        cols = []
        for ids, pt in faces:
            c = np.zeros((ndof, 6))
            dofs = (3 * ids[:, None] + np.arange(3)).ravel()
            c[dofs] = _spider_T(nodes, ids, pt)
            slave[dofs] = True
            cols.append(c)
        interior = np.flatnonzero(~slave)
        E = np.zeros((ndof, len(interior)))
        E[interior, np.arange(len(interior))] = 1.0
        T = np.hstack(cols + [E])
        blocks.append((T.T @ M @ T, T.T @ K @ T, len(faces)))
    (Ma, Ka, _), (Mb, Kb, _) = blocks
    na, nb = Ma.shape[0], Mb.shape[0]
    Mg = sla.block_diag(Ma, Mb)
    Kg = sla.block_diag(Ka, Kb)
    # constraints: ref node of A's joint spider (cols 6:12) and of B's (cols na:na+6)
    P = Pt @ Pi_matrix(ax, angles)                         # gimbal axes in N
    locked = P[:, ~np.asarray(free, bool)]
    fr = P[:, np.asarray(free, bool)]
    # directions orthogonal to the free axes: the null space of fr^T
    perp = sla.null_space(fr.T) if fr.shape[1] else np.eye(3)
    del locked
    rows = []
    for k in range(3):
        r = np.zeros(na + nb)
        r[6 + k], r[na + k] = -1.0, 1.0
        rows.append(r)
    for v in perp.T:
        r = np.zeros(na + nb)
        r[9:12], r[na + 3:na + 6] = -v, v
        rows.append(r)
    Z = sla.null_space(np.array(rows))
    lam = sla.eigh(Z.T @ Kg @ Z, Z.T @ Mg @ Z, eigvals_only=True)
    n_rigid = 6 + int(np.sum(free))
    return np.sqrt(np.abs(lam[n_rigid:n_rigid + n])) / (2 * np.pi)


def sadacs_frequencies(sc, angles=None, n=12, springs=False):
    system = build_system(sc, cache_dir=False)
    merged = merge(system, angles)
    m = system_modes(merged, system)
    return m.hz[:n], m, merged, system


CASES = [
    ([0.0, 0.0, 0.0], [False, False, False], "123", None, None),
    ([0.0, 0.0, 0.0], [False, True, False], "123", None, None),
    ([0.3, -0.25, 0.5], [False, False, False], "123", None, None),
    ([0.3, -0.25, 0.5], [True, False, False], "321", None, None),
    ([0.2, 0.6, -0.3], [False, True, True], "313", None, None),
    ([0.1, 0.4, 0.2], [True, True, True], "231",
     rotvec_to_quat([0.2, -0.1, 0.3]).tolist(), rotvec_to_quat([-0.3, 0.2, 0.1]).tolist()),
]


@pytest.mark.parametrize("angles,free,seq,pt,qt", CASES)
def test_merge_equals_monolithic_fe(angles, free, seq, pt, qt):
    """With all fixed-interface modes kept the Craig-Bampton merge is exact: the system
    frequencies equal those of one FE model of the joined geometry (B meshed at its
    off-nominal pose) with the reference points tied, to eigen-solver rounding."""
    sc = two_plate_scene(angles, free, seq, p_triad=pt, q_triad=qt)
    f_s, m, merged, _ = sadacs_frequencies(sc)
    f_m = monolithic_frequencies(angles, free, seq, pt, qt)
    assert m.n_rigid == 6 + sum(free)
    np.testing.assert_allclose(f_s, f_m, rtol=1e-6)


def test_truncated_component_modes_converge_to_monolithic():
    f_m = monolithic_frequencies([0.3, -0.25, 0.5], [False, True, False])
    errs = []
    for nm in (4, 8, 16):
        f_s, *_ = sadacs_frequencies(two_plate_scene([0.3, -0.25, 0.5], [False, True, False], n_modes=nm), n=5)
        errs.append(np.max(f_s / f_m[:5] - 1))
    assert all(e >= -1e-9 for e in errs)            # Rayleigh-Ritz: from above
    assert errs[0] > errs[1] > errs[2] and errs[2] < 1e-4


def test_rigid_basis_is_the_null_space_of_K():
    sc = two_plate_scene([0.3, -0.25, 0.5], [True, False, True], "312", n_modes=6)
    _, m, merged, system = sadacs_frequencies(sc)
    R = merged.rigid_basis
    assert R.shape[1] == 8
    assert np.abs(merged.K @ R).max() <= 1e-9 * np.abs(merged.K).max() * np.abs(R).max()
    # flexible modes are M-orthogonal to the rigid motions and mass-normalised
    S = m.shapes
    np.testing.assert_allclose(S.T @ merged.M @ S, np.eye(S.shape[1]), atol=1e-9)
    assert np.abs(R.T @ merged.M @ S).max() <= 1e-8 * np.abs(R).max()


# --- hub with a clamped beam on a free revolute axis: the classical frequency equation --------

HUB_BEAM = {0.1: 6.9639, 1 / 3: 4.8996, 1.0: 4.0401, 10.0: 3.5724}


def hub_beam_scene(J, divisions=(16, 1, 1), n_modes=12):
    L, rhoA = 2.0, 2700.0 * 0.2 * 0.02
    ground = {"shape": "rigid", "mass": 1e9, "inertia": np.diag([1e9] * 3).tolist(),
              "interfaces": {"pin": {"point": [0.0, 0.0, 0.0]}}}
    hub = {"shape": "rigid", "mass": 1.0, "inertia": np.diag([J * rhoA * L ** 3] * 3).tolist(),
           "interfaces": {"axle": {"point": [0.0, 0.0, 0.0]}, "clamp": {"point": [0.0, 0.0, 0.0]}}}
    plate = {"shape": "box", "size": [L, 0.2, 0.02], "corner": [0.0, -0.1, -0.01],
             "divisions": list(divisions), "element": "hex27", "material": "al",
             "fixed_interface_modes": n_modes, "interfaces": {"root": {"face": "x-"}}}
    return parse_scenario({
        "name": "hub-beam", "materials": {"al": AL},
        "components": {"ground": ground, "hub": hub, "plate": plate},
        "bodies": [{"name": "g", "component": "ground"}, {"name": "hub", "component": "hub"},
                   {"name": "beam", "component": "plate"}],
        "hinges": [{"name": "axle", "inboard": "g.pin", "outboard": "hub.axle", "free": [False, True, False]},
                   {"name": "clamp", "inboard": "hub.clamp", "outboard": "beam.root"}],
    })


def test_hub_beam_frequency_equation():
    """lambda_1 = omega sqrt(rho A L^4 / EI) of a clamped beam on a hub of rotary inertia J,
    hub otherwise fixed (REFERENCES.md). The FE plate is not an Euler-Bernoulli beam (Poisson
    and shear: its clamped frequency is ~1 % above 4.113 Hz), so the test compares the ratio to
    the FE model's own clamped frequency (hub J -> infinity): ratio error < 0.5 %."""
    clamped = build_system(hub_beam_scene(1.0), cache_dir=False).comps[2].fixed_interface_hz[0]
    for J, lam in HUB_BEAM.items():
        f, m, *_ = sadacs_frequencies(hub_beam_scene(J), n=1)
        assert m.n_rigid == 7
        ratio = f[0] / clamped
        assert ratio == pytest.approx(lam / 3.5160, rel=5e-3), (J, ratio, lam / 3.5160)


# --- residual correction (eq 23) -----------------------------------------------------------------

def test_residual_flexibility_equals_all_mode_static_solution():
    sc = two_plate_scene([0.3, -0.25, 0.5], [False, True, False], n_modes=12)
    _, m, merged, system = sadacs_frequencies(sc)
    nx = merged.nx
    B = np.zeros((nx, 2))
    B[merged.theta_index[0], 0] = 1.0                     # a unit gimbal torque
    B[-1, 1] = 1.0                                         # some generalised load on B
    S, w = m.shapes, m.omega
    G_all = S @ ((S.T @ B) / w[:, None] ** 2)             # static part of every flexible mode
    np.testing.assert_allclose(elastic_flexibility(merged, m, B), G_all, atol=1e-8 * np.abs(G_all).max())
    for r in (1, 3, 8):
        S_r = S[:, :r]
        G_ret = S_r @ ((S_r.T @ B) / w[:r, None] ** 2)
        total = G_ret + residual_flexibility(merged, m, B, retained=r)
        np.testing.assert_allclose(total, G_all, atol=1e-8 * np.abs(G_all).max())
    # without eq 23 the static flexible gimbal angle is wrong by a large factor with 1 mode
    S_1 = S[:, :1]
    th = merged.theta_index[0]
    ratio = (S_1 @ (S_1.T @ B[:, 0]) / w[0] ** 2)[th] / G_all[th, 0]
    assert abs(ratio - 1) > 0.05


# --- rigid-mode count for random trees with locked / free / spring axes ---------------------------

@st.composite
def random_tree(draw):
    n = draw(st.integers(2, 5))
    comps = {"rig": {"shape": "rigid", "mass": 2.0, "inertia": np.diag([1.0, 1.5, 2.0]).tolist(),
                     "interfaces": {f"i{k}": {"point": [0.1 * k, 0.05 * k, 0.0]} for k in range(6)}}}
    bodies, hinges, used = [], [], {}
    for b in range(n):
        flex = draw(st.booleans())
        cname = f"c{b}"
        if flex:
            comps[cname] = {"shape": "box", "size": [0.5, 0.05, 0.02], "corner": [0.0, -0.025, -0.01],
                            "divisions": [2, 1, 1], "element": "hex27", "material": "al",
                            "fixed_interface_modes": 3,
                            "interfaces": {"i0": {"face": "x-"}, "i1": {"face": "x+"}}}
        else:
            cname = "rig"
        bodies.append({"name": f"b{b}", "component": cname})
        used[b] = 1 if b > 0 else 0
        if b > 0:
            parent = draw(st.integers(0, b - 1))
            seq = draw(st.sampled_from(SEQUENCES))
            free = draw(st.lists(st.booleans(), min_size=3, max_size=3))
            ang = draw(st.lists(st.floats(-1.2, 1.2), min_size=3, max_size=3))
            if singularity_measure(sequence_axes(seq), ang, free) < 0.1:
                free = [False, False, False]
            k = [draw(st.sampled_from([0.0, 0.0, 50.0])) for _ in range(3)]
            pi = used[parent]
            pc = comps[bodies[parent]["component"]]
            if pi >= len(pc["interfaces"]):
                continue_flag = True
            else:
                continue_flag = False
            if continue_flag:
                bodies.pop()
                break
            used[parent] += 1
            hinges.append({"name": f"h{b}", "inboard": f"b{parent}.i{pi}", "outboard": f"b{b}.i0",
                           "sequence": seq, "free": free, "angles": ang, "stiffness": k})
    return {"name": "random", "materials": {"al": AL}, "components": comps, "bodies": bodies,
            "hinges": hinges}


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_tree())
def test_rigid_mode_count(d):
    sc = parse_scenario(d)
    system = build_system(sc, cache_dir=False)
    n_free = system.n_free
    n_sprung = sum(int(np.sum(h.free & (h.stiffness > 0))) for h in system.hinges)
    m0 = system_modes(merge(system), system)
    assert m0.n_rigid == 6 + n_free
    m1 = system_modes(merge(system, springs=True), system)
    assert m1.n_rigid == 6 + n_free - n_sprung


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_tree(), st.floats(-0.8, 0.8))
def test_merge_equals_the_congruence_sum_of_its_body_maps(d, dtheta):
    """merge() scatters the angle-independent blocks once per system (merge._Static) and adds
    only the coupling blocks per configuration: the result is sum_b L_b^T M_b L_b (and K, with
    the springs on the flexible angles) computed from the body maps directly
    (BodyMap.congruence), at the first merge and at a second configuration of the same system."""
    sc = parse_scenario(d)
    system = build_system(sc, cache_dir=False)
    for angles in (system.initial_angles(), system.initial_angles() + dtheta):
        for springs in (False, True):
            try:
                m = merge(system, angles, springs=springs)
            except ValueError:              # a configuration in gimbal lock
                continue
            M = np.zeros_like(m.M)
            K = np.zeros_like(m.K)
            for b, c in enumerate(system.comps):
                m.L[b].congruence(c.M, M)
                if not c.rigid:
                    m.L[b].congruence(c.K, K)
            M, K = 0.5 * (M + M.T), 0.5 * (K + K.T)
            if springs:
                for hd in system.hinges:
                    for a in np.flatnonzero(hd.free):
                        i = m.theta_index[hd.free_index[a]]
                        K[i, i] += hd.stiffness[a]
            assert np.allclose(m.M, M, rtol=0, atol=1e-13 * np.abs(M).max())
            assert np.allclose(m.K, K, rtol=0, atol=1e-13 * max(np.abs(K).max(), 1e-300))
            # the dense stack of the body maps the mode updates carry the state through
            assert np.array_equal(m.L_stack, np.vstack([Lb.toarray() for Lb in m.L]))
            # and in CSR from the system's layout (what the carry's kernel reads)
            from scipy.sparse import csr_matrix
            indptr, indices, data = m.L_csr
            assert np.array_equal(csr_matrix((data, indices, indptr), shape=m.L_stack.shape).toarray(), m.L_stack)
