"""Gimbal kinematics (paper eqs 4-11) for all 12 Euler sequences, against finite differences."""
from __future__ import annotations

import numpy as np
import pytest

from sadacs.gimbal import (SEQUENCES, Pi_dot_thdot, Pi_matrix, Qi_matrix, T321, check_regular,
                           euler_and_Pi, euler_matrix, rot_axis, sequence_axes, singularity_measure)


def vee(W):
    return np.array([W[2, 1], W[0, 2], W[1, 0]])


@pytest.mark.parametrize("seq", SEQUENCES)
def test_pi_qi_against_finite_differences(seq):
    rng = np.random.default_rng(int(seq))
    ax = sequence_axes(seq)
    for _ in range(20):
        th = rng.uniform(-np.pi, np.pi, 3)
        thd = rng.normal(size=3)
        h = 1e-6
        R = euler_matrix(ax, th)
        dR = (euler_matrix(ax, th + h * thd) - euler_matrix(ax, th - h * thd)) / (2 * h)
        w_p = vee(dR @ R.T)        # relative rate in the p triad (spatial)
        w_q = vee(R.T @ dR)        # in the q triad (body)
        np.testing.assert_allclose(Pi_matrix(ax, th) @ thd, w_p, atol=1e-8)
        np.testing.assert_allclose(Qi_matrix(ax, th) @ thd, w_q, atol=1e-8)
        T = T321(ax, th)
        np.testing.assert_allclose(T @ T.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(T) == pytest.approx(1.0, abs=1e-14)
        # eq 9: Qi = T321 Pi
        np.testing.assert_allclose(Qi_matrix(ax, th), T @ Pi_matrix(ax, th), atol=1e-14)
        # d(Pi)/dt THdot by central differences along the motion
        dP = (Pi_matrix(ax, th + h * thd) - Pi_matrix(ax, th - h * thd)) / (2 * h)
        np.testing.assert_allclose(Pi_dot_thdot(ax, th, thd), dP @ thd, atol=1e-7)


@pytest.mark.parametrize("seq", SEQUENCES)
def test_gimbal_lock_detected_at_the_singular_middle_angle(seq):
    ax = sequence_axes(seq)
    bad = 0.0 if ax[0] == ax[2] else np.pi / 2
    with pytest.raises(ValueError, match="gimbal lock"):
        check_regular("h1", seq, [0.1, bad, 0.2], [True, True, True])
    # with one free axis the configuration is regular
    check_regular("h1", seq, [0.1, bad, 0.2], [False, True, False])
    # away from it: regular, and |det Pi| equals |sin| or |cos| of the middle angle
    check_regular("h1", seq, [0.1, bad + 0.3, 0.2], [True, True, True])
    d = abs(np.linalg.det(Pi_matrix(ax, [0.1, bad + 0.3, 0.2])))
    assert d == pytest.approx(abs(np.sin(0.3)) if ax[0] == ax[2] else abs(np.sin(0.3)), rel=1e-12)
    # given Pi (a merge's path: a determinant bound decides before the SVD), the same decision
    # at every distance from the lock, on both sides of the tolerance
    for off in (0.0, 1e-4, 5e-4, 9.9e-4, 1.01e-3, 1.4e-3, 1.49e-3, 1.51e-3, 1.6e-3, 2e-3, 3.1e-3, 0.05, 0.5):
        th = [0.1, bad + off, 0.2]
        locked = singularity_measure(ax, th, [True, True, True]) < 1e-3
        for P in (None, Pi_matrix(ax, th)):
            if locked:
                with pytest.raises(ValueError, match="gimbal lock"):
                    check_regular("h1", seq, th, [True, True, True], Pi=P)
            else:
                check_regular("h1", seq, th, [True, True, True], Pi=P)


@pytest.mark.parametrize("seq", SEQUENCES)
def test_singularity_measure_is_the_smallest_singular_value(seq):
    """The closed forms (one free axis: 1; two: sqrt(1 - |g_i . g_j|)) equal the SVD of the free
    columns of Pi, also within 1e-6 rad of the lock; euler_and_Pi equals the separate functions;
    rot_axis is the exponential of the axis' cross-product matrix."""
    ax = sequence_axes(seq)
    rng = np.random.default_rng(100 + int(seq))
    bad = 0.0 if ax[0] == ax[2] else np.pi / 2
    free_sets = [f for f in np.ndindex(2, 2, 2) if sum(f)]
    for k in range(60):
        th = rng.uniform(-np.pi, np.pi, 3)
        if k % 3 == 0:
            th[1] = bad + rng.choice([-1, 1]) * 10.0 ** rng.uniform(-6, -1)
        E, P = euler_and_Pi(ax, th)
        np.testing.assert_array_equal(P, Pi_matrix(ax, th))
        np.testing.assert_allclose(E, euler_matrix(ax, th), rtol=0, atol=1e-15)
        for f in free_sets:
            free = np.array(f, dtype=bool)
            svd = np.linalg.svd(P[:, free], compute_uv=False)[-1]
            # sigma_min^2 (two unit columns: 1 - |cos|) agrees to a few roundings absolute
            assert abs(singularity_measure(ax, th, free) ** 2 - svd ** 2) <= 1e-15, (f, th)
            assert singularity_measure(ax, th, free, Pi=P) == singularity_measure(ax, th, free)
    for a in range(3):
        t = rng.uniform(-3, 3)
        W = np.zeros((3, 3))
        W[(a + 2) % 3, (a + 1) % 3], W[(a + 1) % 3, (a + 2) % 3] = t, -t
        from scipy.linalg import expm
        np.testing.assert_allclose(rot_axis(a, t), expm(W), atol=1e-14)


def test_compiled_rotation_kernels_match_numpy():
    from sadacs.rigid.so3 import quat_of, rotvec_of_composition
    from sadacs.rotations import exp_so3, log_so3, matrix_to_quat
    rng = np.random.default_rng(3)
    for _ in range(200):
        R = exp_so3(rng.normal(size=3) * rng.uniform(0, 3))
        phi = rng.normal(size=3) * 10.0 ** rng.uniform(-14, -1)
        q = np.empty(4)
        quat_of(R, q)
        np.testing.assert_allclose(q, matrix_to_quat(R), atol=1e-14)
        out = np.empty(3)
        rotvec_of_composition(R, phi, out)
        np.testing.assert_allclose(out, log_so3(R @ exp_so3(phi)), atol=1e-12)
