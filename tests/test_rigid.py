"""Tests of the nonlinear rigid-body tree solver (sadacs.rigid) against Pinocchio and against the
mathematics it must satisfy (identities, conservation laws, order of accuracy)."""
from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from sadacs import gimbal, rigid, rotations

pin = pytest.importorskip("pinocchio")
from reference import pinocchio_model as pm  # noqa: E402

REL = 1e-9
# 40 examples per property keeps the file fast; RIGID_EXAMPLES=1000 was run clean too.
HSET = settings(max_examples=int(os.environ.get("RIGID_EXAMPLES", 40)), deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow])


def rel_err(a, b, floor=1e-3):
    """Norm-wise relative error; the floor (quantities here are O(1e-2..1e3)) keeps an exactly
    zero reference (e.g. nle of a lone spinning sphere) from turning round-off into failure."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.linalg.norm(a - b) / max(np.linalg.norm(b), floor)


# ------------------------------------------------------------------------------------------
# random trees and states
# ------------------------------------------------------------------------------------------
def unit(draw, n, lo=-1.0, hi=1.0):
    return np.array([draw(st.floats(lo, hi, allow_nan=False)) for _ in range(n)])


def rotation(draw):
    qv = unit(draw, 4)
    assume(np.linalg.norm(qv) > 0.1)
    return rotations.quat_to_matrix(qv)


def rigid_body(draw, name):
    m = draw(st.floats(0.2, 50.0))
    a, b, c = unit(draw, 3, 0.05, 2.0)  # second moments -> physically valid principal inertias
    R = rotation(draw)
    J = m * R @ np.diag([b + c, a + c, a + b]) @ R.T
    return rigid.RigidBody(name, m, unit(draw, 3, -0.5, 0.5), 0.5 * (J + J.T))


@st.composite
def trees(draw, n_min=2, n_max=5):
    nb = draw(st.integers(n_min, n_max))
    bodies = tuple(rigid_body(draw, f"b{i}") for i in range(nb))
    joints = []
    for c in range(1, nb):
        free = np.array([draw(st.booleans()) for _ in range(3)])
        joints.append(rigid.GimbalJoint(
            f"j{c}", draw(st.integers(0, c - 1)), c, unit(draw, 3), rotation(draw), unit(draw, 3),
            rotation(draw), draw(st.sampled_from(gimbal.SEQUENCES)), free, unit(draw, 3, -np.pi, np.pi),
            unit(draw, 3, 0.0, 5.0), unit(draw, 3, 0.0, 1.0)))
    return rigid.RigidTree(bodies, tuple(joints))


def joint_angles(tree, q):
    """Full Euler angles of every joint (free values where free, locked elsewhere)."""
    out, k = [], 7
    for jt in tree.joints:
        ang = np.array(jt.locked_angles, float)
        for ax in range(3):
            if jt.free[ax]:
                ang[ax] = q[k]
                k += 1
        out.append(ang)
    return out


def regular(tree, q, tol=0.05):
    return all(gimbal.singularity_measure(gimbal.sequence_axes(jt.sequence), ang, jt.free) >= tol
               for jt, ang in zip(tree.joints, joint_angles(tree, q)))


def random_state(tree, rng, vscale=1.0):
    pt = rigid.compile_tree(tree)
    for _ in range(1000):
        q = np.concatenate([rng.normal(size=3), rotations.matrix_to_quat(rotations.exp_so3(rng.normal(size=3))),
                            rng.uniform(-np.pi, np.pi, pt.nf)])
        if regular(tree, q):
            break
    else:  # pragma: no cover
        raise RuntimeError("no regular state found")
    return (q, vscale * rng.normal(size=pt.nv), rng.normal(size=pt.nv), rng.normal(size=(pt.nb, 6)),
            rng.normal(size=pt.nv))


@st.composite
def problems(draw):
    tree = draw(trees())
    pt = rigid.compile_tree(tree)
    q = np.concatenate([unit(draw, 3, -2, 2), rotations.matrix_to_quat(rotation(draw)),
                        unit(draw, pt.nf, -np.pi, np.pi)])
    assume(regular(tree, q))
    return (tree, q, unit(draw, pt.nv, -2, 2), unit(draw, pt.nv, -5, 5), unit(draw, pt.nb * 6, -5, 5).reshape(pt.nb, 6),
            unit(draw, pt.nv, -3, 3))


def sequence_tree(seq):
    """Hub + a 3-free gimbal of sequence `seq` + a 2-free gimbal (same sequence) on that body + a
    1-free gimbal on the hub; random mass properties and triads (fixed seed)."""
    rng = np.random.default_rng(int(seq))

    def body(name):
        A = rng.normal(size=(3, 3))
        return rigid.RigidBody(name, rng.uniform(0.5, 20), 0.3 * rng.normal(size=3), A @ A.T + 0.3 * np.eye(3))

    def R():
        return rotations.exp_so3(rng.normal(size=3))

    bodies = (body("hub"), body("b1"), body("b2"), body("b3"))
    spec = [(0, 1, (1, 1, 1)), (1, 2, (1, 0, 1)), (0, 3, (0, 1, 0))]
    joints = tuple(rigid.GimbalJoint(f"j{c}", p, c, rng.normal(size=3), R(), rng.normal(size=3), R(), seq,
                                     np.array(f, bool), rng.uniform(-1, 1, 3), rng.uniform(0, 3, 3),
                                     rng.uniform(0, 0.5, 3)) for p, c, f in spec)
    return rigid.RigidTree(bodies, joints)


# ------------------------------------------------------------------------------------------
# 1. agreement with Pinocchio
# ------------------------------------------------------------------------------------------
def compare_with_pinocchio(tree, q, v, tau, fext, a):
    model, data, maps = pm.build_pinocchio_model(tree)
    qp = pm.q_to_pin(maps, q)
    assert np.array_equal(pm.q_from_pin(maps, qp), q)
    vp, taup, ap = pm.v_to_pin(maps, v), pm.tau_to_pin(maps, tau), pm.v_to_pin(maps, a)
    back = lambda x: pm.v_from_pin(maps, x)
    fp = pm.fext_to_pin(model, maps, fext)
    assert rel_err(rigid.mass_matrix(tree, q), pm.matrix_from_pin(maps, pm.crba_full(model, data, qp))) < REL
    assert rel_err(rigid.nonlinear_effects(tree, q, v), back(pm.nle(model, data, qp, vp))) < REL
    assert rel_err(rigid.nonlinear_effects(tree, q, v, fext), back(pm.nle(model, data, qp, vp, fp))) < REL
    assert rel_err(rigid.rnea(tree, q, v, a, fext), back(pin.rnea(model, data, qp, vp, ap, fp))) < REL
    assert rel_err(rigid.forward_dynamics(tree, q, v, tau), back(pm.aba(model, data, qp, vp, taup))) < REL
    assert rel_err(rigid.forward_dynamics(tree, q, v, tau, fext), back(pm.aba(model, data, qp, vp, taup, fp))) < REL
    # kinematics and kinetic energy
    K = rigid.forward_kinematics(tree, q, v)
    R, r = pm.body_poses(model, data, maps, qp)
    assert np.allclose(K.R, R, atol=1e-12) and np.allclose(K.r, r, atol=1e-12)
    ke = pin.computeKineticEnergy(model, data, qp, vp)
    pe = sum(0.5 * jt.stiffness[ax] * ang[ax] ** 2 for jt, ang in zip(tree.joints, joint_angles(tree, q))
             for ax in range(3) if jt.free[ax])
    assert abs(rigid.energy(tree, q, v) - (ke + pe)) <= 1e-10 * (ke + pe)


@HSET
@given(problems())
def test_matches_pinocchio_random_trees(prob):
    tree, q, v, tau, fext, a = prob
    compare_with_pinocchio(tree, q, v, tau, fext, a)


@pytest.mark.parametrize("seq", gimbal.SEQUENCES)
def test_matches_pinocchio_every_sequence(seq):
    tree = sequence_tree(seq)
    rng = np.random.default_rng(7)
    for _ in range(5):
        q, v, tau, fext, a = random_state(tree, rng, vscale=2.0)
        compare_with_pinocchio(tree, q, v, tau, fext, a)


def test_external_load_enters():
    tree = sequence_tree("123")
    q, v, tau, fext, _ = random_state(tree, np.random.default_rng(3))
    assert rel_err(rigid.forward_dynamics(tree, q, v, tau, fext), rigid.forward_dynamics(tree, q, v, tau)) > 1e-3


# ------------------------------------------------------------------------------------------
# kinematics against the definition (independent of Pinocchio)
# ------------------------------------------------------------------------------------------
@HSET
@given(problems())
def test_forward_kinematics_definition(prob):
    tree, q, v, *_ = prob
    K = rigid.forward_kinematics(tree, q, v)
    assert np.allclose(K.R[0], rotations.quat_to_matrix(q[3:7]), atol=1e-13)
    assert np.allclose(K.r[0], q[:3], atol=1e-13)
    for jt, ang in zip(tree.joints, joint_angles(tree, q)):
        p, c = jt.parent, jt.child
        Rq = K.R[p] @ jt.p_triad @ gimbal.euler_matrix(gimbal.sequence_axes(jt.sequence), ang) @ jt.q_triad.T
        assert np.allclose(K.R[c], Rq, atol=1e-12)
        assert np.allclose(K.r[c] + K.R[c] @ jt.q_point, K.r[p] + K.R[p] @ jt.p_point, atol=1e-12)
    # twists: finite difference of the pose along qdot
    pt = rigid.compile_tree(tree)
    eps = 1e-6
    R0 = rotations.quat_to_matrix(q[3:7])

    def moved(s):
        qq = q.copy()
        qq[:3] += s * R0 @ v[:3]
        qq[3:7] = rotations.matrix_to_quat(R0 @ rotations.exp_so3(s * v[3:6]))
        qq[7:] += s * v[6:]
        return rigid.forward_kinematics(pt, qq)

    Kp, Km = moved(eps), moved(-eps)
    for b in range(pt.nb):
        rdot = (Kp.r[b] - Km.r[b]) / (2 * eps)
        W = K.R[b].T @ (Kp.R[b] - Km.R[b]) / (2 * eps)
        assert np.allclose(K.twist[b, :3], K.R[b].T @ rdot, atol=1e-6)
        assert np.allclose(K.twist[b, 3:], [W[2, 1], W[0, 2], W[1, 0]], atol=1e-6)


@HSET
@given(problems())
def test_momentum_from_body_twists(prob):
    tree, q, v, *_ = prob
    K = rigid.forward_kinematics(tree, q, v)
    P, L = np.zeros(3), np.zeros(3)
    for b, body in enumerate(tree.bodies):
        w = K.R[b] @ K.twist[b, 3:]
        rc = K.r[b] + K.R[b] @ body.com
        vc = K.R[b] @ K.twist[b, :3] + np.cross(w, K.R[b] @ body.com)
        P += body.mass * vc
        L += body.mass * np.cross(rc, vc) + K.R[b] @ body.inertia @ K.R[b].T @ w
    p, l = rigid.momentum(tree, q, v)
    assert rel_err(p, P) < 1e-11 and rel_err(l, L) < 1e-11


# ------------------------------------------------------------------------------------------
# 2. identities of our own code
# ------------------------------------------------------------------------------------------
@HSET
@given(problems())
def test_identities(prob):
    tree, q, v, tau, fext, _ = prob
    pt = rigid.compile_tree(tree)
    a = rigid.forward_dynamics(tree, q, v, tau, fext)
    M = rigid.mass_matrix(tree, q)
    h = rigid.nonlinear_effects(tree, q, v, fext)
    # backward-error scale of  M a + h = tau  (a can be large near the allowed gimbal margin)
    scale = np.linalg.norm(M, 2) * np.linalg.norm(a) + np.linalg.norm(h) + np.linalg.norm(tau)
    assert np.linalg.norm(rigid.rnea(tree, q, v, a, fext) - tau) < 1e-12 * scale
    z = np.zeros(pt.nv)
    h0 = rigid.rnea(tree, q, z, z)
    cols = np.array([rigid.rnea(tree, q, z, e) - h0 for e in np.eye(pt.nv)]).T
    assert rel_err(M, cols) < 1e-12
    assert np.array_equal(M, M.T)
    assert np.linalg.eigvalsh(M)[0] > 0
    # CRBA and ABA consistent
    assert np.linalg.norm(M @ a + h - tau) < 1e-12 * scale
    # batch (SIMD kernel) == single call, to round-off
    Q, V, T = np.tile(q, (5, 1)), np.tile(v, (5, 1)), np.tile(tau, (5, 1))
    T[1:] += np.arange(1, 5)[:, None]
    F = np.tile(fext, (5, 1, 1))
    for A, fx in ((rigid.forward_dynamics_batch(tree, Q, V, T), None), (rigid.forward_dynamics_batch(tree, Q, V, T, F), fext)):
        for s in range(5):
            a_s = rigid.forward_dynamics(tree, Q[s], V[s], T[s], fx)
            assert np.linalg.norm(A[s] - a_s) <= 1e-12 * (np.linalg.norm(a_s) + 1.0) * np.linalg.cond(M)
            assert rel_err(A[s], a_s) < REL
    # kinetic energy = 0.5 v' M v
    ke = rigid.energy(tree, q, v) - rigid.energy(tree, q, np.zeros(pt.nv))
    assert abs(ke - 0.5 * v @ M @ v) <= 1e-11 * ke


def test_passive_torques():
    tree = sequence_tree("321")
    pt = rigid.compile_tree(tree)
    q, v, *_ = random_state(tree, np.random.default_rng(0))
    k = np.concatenate([jt.stiffness[jt.free] for jt in tree.joints])
    c = np.concatenate([jt.damping[jt.free] for jt in tree.joints])
    expect = np.concatenate([np.zeros(6), -k * q[7:] - c * v[6:]])
    assert np.allclose(rigid.passive_torques(pt, q, v), expect, rtol=0, atol=1e-15)


def test_so3_helpers_match_rotations():
    rng = np.random.default_rng(5)
    E = np.empty((3, 3))
    out = np.empty(3)
    for scale in (1e-9, 1e-5, 1e-3, 0.3, 2.0, 3.0):
        for _ in range(5):
            phi, w = scale * rng.normal(size=3), rng.normal(size=3)
            rigid._exp_so3_into(*phi, E)
            assert np.allclose(E, rotations.exp_so3(phi), rtol=0, atol=1e-15)
            rigid._dexpinv_into(*phi, *w, out, 0)
            assert np.allclose(out, rotations.dexpinv_so3(phi, w), rtol=0, atol=1e-14)


def test_vectorised_sincos():
    x = np.concatenate([np.random.default_rng(2).uniform(-200, 200, 5000), [0.0, 1e-300, np.pi / 4, np.pi / 2, np.pi,
                        -np.pi / 2, 1e4 + 0.3, 3e5, -2e7]])
    c, s = np.empty_like(x), np.empty_like(x)
    rigid._sincos_block(x, c, s)
    assert np.abs(c - np.cos(x)).max() < 4e-16 and np.abs(s - np.sin(x)).max() < 4e-16


@pytest.mark.parametrize("n_threads", [1, 2])
def test_batch_many_states(n_threads):
    tree = sequence_tree("213")
    rng = np.random.default_rng(11)
    states = [random_state(tree, rng) for _ in range(77)]  # not a multiple of the SIMD block
    Q, V, T = (np.array([st_[k] for st_ in states]) for k in (0, 1, 2))
    FX = np.array([st_[3] for st_ in states])
    A = rigid.forward_dynamics_batch(tree, Q, V, T, n_threads=n_threads)
    AX = rigid.forward_dynamics_batch(tree, Q, V, T, FX, n_threads=n_threads)
    for s in range(len(states)):
        assert rel_err(A[s], rigid.forward_dynamics(tree, Q[s], V[s], T[s])) < REL
        assert rel_err(AX[s], rigid.forward_dynamics(tree, Q[s], V[s], T[s], FX[s])) < REL
    assert rigid.forward_dynamics_batch(tree, Q[:0], V[:0], T[:0]).shape == (0, V.shape[1])


def test_bad_trees_are_refused():
    b = rigid.RigidBody("b", 1.0, np.zeros(3), np.eye(3))
    with pytest.raises(ValueError, match="topological"):
        rigid.compile_tree(rigid.RigidTree((b, b, b), (rigid.make_gimbal("a", 1, 2), rigid.make_gimbal("b", 0, 1))))
    with pytest.raises(ValueError, match="exactly"):
        rigid.compile_tree(rigid.RigidTree((b, b), ()))
    with pytest.raises(ValueError, match="positive definite"):
        rigid.compile_tree(rigid.RigidTree((rigid.RigidBody("x", 1.0, np.zeros(3), -np.eye(3)),), ()))
    tree = rigid.RigidTree((b, b), (rigid.make_gimbal("g", 0, 1, "123"),))
    with pytest.raises(ValueError, match="gimbal lock"):
        rigid.check_regular(tree, np.array([0, 0, 0, 1, 0, 0, 0, 0.1, np.pi / 2, 0.2]))
    with pytest.raises(ValueError, match="wrong"):
        rigid.forward_dynamics(tree, np.zeros(9), np.zeros(9), np.zeros(9))
    with pytest.raises(ValueError, match="wrong"):
        rigid.step_rk4(tree, np.zeros(10), np.zeros(8), 0.1)


def test_the_packing_checks_agree_with_numpy():
    """The tree's cheap validity checks (rotation: orthonormal and det > 0 by a triple product;
    inertia: positive definite by Sylvester's minors) decide as numpy's allclose, det and
    eigvalsh do, on random and borderline matrices."""
    from scipy.spatial.transform import Rotation
    from sadacs.rigid.model import _check_rotation, _det3, _positive_definite3
    rng = np.random.default_rng(7)
    for R in Rotation.random(20, random_state=3).as_matrix():
        shear = lambda e: R @ (np.eye(3) + e * np.eye(3)[[1, 2, 0]])    # noqa: E731 (off-diagonal e)
        for M, ok in ((R, True), (-R, False), (shear(2e-9), False), (shear(2e-10), True),
                      (R * (1 + 2e-6), True), (R * (1 + 2e-5), False), (R[[1, 0, 2]], False)):
            assert _det3(M) == pytest.approx(np.linalg.det(M), abs=1e-12)
            numpy_ok = np.allclose(M.T @ M, np.eye(3), atol=1e-9) and np.linalg.det(M) >= 0
            assert numpy_ok == ok
            if ok:
                _check_rotation(M, "R")
            else:
                with pytest.raises(ValueError, match="proper rotation"):
                    _check_rotation(M, "R")
    for _ in range(200):
        A = rng.normal(size=(3, 3))
        S = A @ A.T + rng.uniform(-3, 1) * np.eye(3)     # indefinite, semidefinite-ish or definite
        assert _positive_definite3(S) == (np.linalg.eigvalsh(S)[0] > 0)


# ------------------------------------------------------------------------------------------
# 3. integrator: conservation and order
# ------------------------------------------------------------------------------------------
def spacecraft(stiff=1.0, damp=0.0):
    """Hub + 3-axis gimbal (321) payload + 2-axis (313) gimbal on the payload + 1-axis panel."""
    B = rigid.RigidBody
    bodies = (B("hub", 200.0, np.array([0.02, -0.01, 0.03]), np.array([[80, 2, -1], [2, 90, 3], [-1, 3, 70.0]])),
              B("payload", 20.0, np.array([0.1, 0.0, 0.05]), np.diag([2.0, 3.0, 2.5])),
              B("sensor", 5.0, np.array([0.0, 0.05, 0.1]), np.diag([0.3, 0.2, 0.25])),
              B("panel", 10.0, np.array([1.0, 0.0, 0.0]), np.diag([0.5, 4.0, 4.4])))
    k, c = np.full(3, stiff), np.full(3, damp)
    joints = (rigid.make_gimbal("gim", 0, 1, "321", (1, 1, 1), p_point=(0, 0, 1.2), q_point=(0, 0, -0.3),
                                p_triad=rotations.exp_so3([0.1, 0.2, 0.0]), stiffness=k, damping=c),
              rigid.make_gimbal("az_el", 1, 2, "313", (1, 1, 0), p_point=(0.3, 0, 0.2), q_point=(0, 0, -0.1),
                                locked_angles=(0, 0, 0.3), stiffness=k, damping=c),
              rigid.make_gimbal("hinge", 0, 3, "123", (0, 1, 0), p_point=(1.0, 0, 0), q_point=(-0.2, 0, 0),
                                stiffness=k, damping=c))
    return rigid.RigidTree(bodies, joints)


def initial_state(tree):
    pt = rigid.compile_tree(tree)
    q0 = np.concatenate([[1.0, -2.0, 0.5], rotations.matrix_to_quat(rotations.exp_so3([0.3, -0.2, 0.1])),
                         [0.2, -0.1, 0.3, 0.4, 0.7, 0.1][:pt.nf]])
    v0 = np.concatenate([[0.05, -0.02, 0.01, 0.1, -0.15, 0.2], [0.3, -0.2, 0.1, 0.4, -0.3, 0.2][:pt.nf]])
    return q0, v0


def gimbal_torques(pt):
    """Internal sinusoidal gimbal torques on every free axis (no root wrench)."""
    amp = np.linspace(0.5, 1.5, pt.nf)
    om = np.linspace(0.3, 1.1, pt.nf)

    def fn(t):
        tau = np.zeros(pt.nv)
        tau[6:] = amp * np.sin(om * t + 0.2)
        return tau
    return fn


def test_momentum_conserved_with_internal_torques():
    # momentum: relative to |p0|, |L0| (nonzero initial velocities); 100 s at h = 2.5e-3 (4e4 steps), dampers and springs on, sinusoidal internal gimbal torques.
    # Measured max relative drift: |dp|/|p| = 1.5e-11, |dL|/|L| = 9e-12 (2.4e-10 / 1.4e-10 at
    # h = 5e-3, 3.6e-13 / 1.7e-13 at h = 1e-3: the h^4 law of the integrator).
    tree = spacecraft(stiff=2.0, damp=0.5)
    pt = rigid.compile_tree(tree)
    q0, v0 = initial_state(tree)
    t, Q, V = rigid.integrate(pt, q0, v0, 2.5e-3, 40000, tau_fn=gimbal_torques(pt))
    p0, L0 = rigid.momentum(pt, q0, v0)
    dp = max(np.linalg.norm(rigid.momentum(pt, Q[i], V[i])[0] - p0) for i in range(0, len(t), 200))
    dL = max(np.linalg.norm(rigid.momentum(pt, Q[i], V[i])[1] - L0) for i in range(0, len(t), 200))
    assert dp / np.linalg.norm(p0) < 1e-10
    assert dL / np.linalg.norm(L0) < 1e-10
    # the torques did move the gimbals substantially
    assert np.ptp(Q[:, 7:], axis=0).min() > 0.05


def test_energy_conserved_springs_only():
    # no torques, no dampers, springs on, 100 s at h = 1e-3 (1e5 steps): measured max |dE|/E =
    # 1.2e-11 (2.1e-10 at h = 2e-3, 1.0e-8 at h = 5e-3); asserted < 1e-10.
    tree = spacecraft(stiff=5.0, damp=0.0)
    pt = rigid.compile_tree(tree)
    q0, v0 = initial_state(tree)
    t, Q, V = rigid.integrate(pt, q0, v0, 1e-3, 100000)
    E0 = rigid.energy(pt, q0, v0)
    dE = max(abs(rigid.energy(pt, Q[i], V[i]) - E0) for i in range(0, len(t), 500))
    assert dE / E0 < 1e-10
    # and with dampers energy decreases
    tree_d = spacecraft(stiff=5.0, damp=0.5)
    _, Qd, Vd = rigid.integrate(tree_d, q0, v0, 1e-2, 1000)
    assert rigid.energy(tree_d, Qd[-1], Vd[-1]) < 0.9 * rigid.energy(tree_d, q0, v0)


def run_to(tree, q0, v0, h, T, tau_fn):
    return rigid.integrate(tree, q0, v0, h, int(round(T / h)), tau_fn=tau_fn)


def fitted_orders(tree, q0, v0, T, hs, href, tau_fn):
    _, Qr, _ = run_to(tree, q0, v0, href, T, tau_fn)
    Rr = rotations.quat_to_matrix(Qr[-1, 3:7])
    e_att, e_ang = [], []
    for h in hs:
        _, Q, _ = run_to(tree, q0, v0, h, T, tau_fn)
        e_att.append(np.linalg.norm(rotations.log_so3(Rr.T @ rotations.quat_to_matrix(Q[-1, 3:7]))))
        e_ang.append(np.abs(Q[-1, 7:] - Qr[-1, 7:]).max() if Q.shape[1] > 7 else np.nan)
    slope = lambda e: np.polyfit(np.log(hs), np.log(e), 1)[0]
    return slope(e_att), (slope(e_ang) if Q.shape[1] > 7 else None), e_att, e_ang


def test_tableau_satisfies_the_order_four_conditions():
    """The rigid step's tableau (data in sadacs.rigid.kernels): explicit, consistent (rows of A
    sum to c), the eight conditions of order 4, and stage times among the three load samples a
    step is given (0, h/2, h) with the matching load index."""
    from sadacs.rigid.kernels import RK_A as A, RK_B as b, RK_C as c, RK_LOAD, RK_STAGES
    assert A.shape == (RK_STAGES, RK_STAGES) and np.all(np.triu(A) == 0.0)
    np.testing.assert_allclose(A.sum(axis=1), c, atol=1e-15)
    conditions = [(b.sum(), 1.0), (b @ c, 1 / 2), (b @ c**2, 1 / 3), (b @ (A @ c), 1 / 6),
                  (b @ c**3, 1 / 4), (b @ (c * (A @ c)), 1 / 8), (b @ (A @ c**2), 1 / 12),
                  (b @ (A @ (A @ c)), 1 / 24)]
    for got, want in conditions:
        assert got == pytest.approx(want, abs=1e-15)
    np.testing.assert_array_equal(np.array([0.0, 0.5, 1.0])[RK_LOAD], c)


def test_integrator_order_four():
    tree = spacecraft(stiff=3.0, damp=0.2)
    pt = rigid.compile_tree(tree)
    q0, v0 = initial_state(tree)
    v0 = 4.0 * v0  # brisk motion so that the error is well above round-off
    hs = np.array([0.04, 0.02, 0.01, 0.005])
    s_att, s_ang, *_ = fitted_orders(pt, q0, v0, 2.0, hs, 0.04 / 64, gimbal_torques(pt))
    assert 3.7 <= s_att <= 4.5, s_att
    assert 3.7 <= s_ang <= 4.5, s_ang


def test_root_attitude_order_four_single_body():
    # torque-free asymmetric top (no joints): only the Lie-group update acts on the attitude
    tree = rigid.RigidTree((rigid.RigidBody("top", 3.0, np.zeros(3), np.diag([1.0, 2.0, 3.5])),), ())
    q0 = np.array([0, 0, 0, 1.0, 0, 0, 0])
    v0 = np.array([0.1, 0.0, 0.0, 1.0, 2.0, 0.5])
    hs = np.array([0.04, 0.02, 0.01, 0.005])
    s_att, _, e_att, _ = fitted_orders(tree, q0, v0, 2.0, hs, 0.04 / 64, None)
    assert 3.7 <= s_att <= 4.5, (s_att, e_att)
    # the quaternion stays unit
    _, Q, V = rigid.integrate(tree, q0, v0, 0.01, 1000)
    assert np.allclose(np.linalg.norm(Q[:, 3:7], axis=1), 1.0, atol=1e-15)


def test_step_rk4_matches_integrate():
    tree = spacecraft()
    pt = rigid.compile_tree(tree)
    q0, v0 = initial_state(tree)
    fn = gimbal_torques(pt)
    h = 0.01
    _, Q, V = rigid.integrate(pt, q0, v0, h, 3, tau_fn=fn)
    q, v = q0, v0
    for s in range(3):
        t = s * h
        q, v = rigid.step_rk4(tree, q, v, h, np.array([fn(t), fn(t + h / 2), fn(t + h)]))
    assert np.array_equal(q, Q[-1]) and np.array_equal(v, V[-1])


def test_external_force_through_integrator():
    # a body at rest pushed through its centre of mass by a constant body-frame force: no rotation,
    # linear momentum grows as R F t (RK4 is exact here)
    com = np.array([0.1, -0.2, 0.05])
    tree = rigid.RigidTree((rigid.RigidBody("b", 4.0, com, np.diag([1.0, 2.0, 3.0])),), ())
    R0 = rotations.exp_so3([0.3, 0.1, -0.2])
    q0 = np.concatenate([[1.0, 2.0, 3.0], rotations.matrix_to_quat(R0)])
    F = np.array([0.5, -1.0, 2.0])
    fext = np.concatenate([F, np.cross(com, F)])[None]  # force at the com, torque about the origin
    t, Q, V = rigid.integrate(tree, q0, np.zeros(6), 0.01, 100, tau_fn=lambda t: (np.zeros(6), fext))
    p, _ = rigid.momentum(tree, Q[-1], V[-1])
    assert np.allclose(p, R0 @ F * t[-1], rtol=0, atol=1e-12)
    assert np.allclose(V[-1, 3:], 0.0, atol=1e-14)
