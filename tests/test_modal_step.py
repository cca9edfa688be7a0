"""The exact first-order-hold step of the retained modes (flexible.discretize) against the
matrix exponential of the augmented oscillator, for under-, critically and over-damped modes and
for omega h from near-rigid to many radians a step; and the step it defines against the analytic
response of an undamped oscillator to a ramp."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from sadacs.flexible import discretize, step_modal


def _expm_reference(w, z, h):
    A = np.zeros((4, 4))
    A[0, 1] = 1.0
    A[1, 0] = -w * w
    A[1, 1] = -2.0 * z * w
    A[1, 2] = 1.0
    A[2, 3] = 1.0
    E = sla.expm(A * h)
    g1x, g1v = E[0, 3] / h, E[1, 3] / h
    return np.array([E[0, 0], E[0, 1], E[1, 0], E[1, 1], E[0, 2] - g1x, g1x, E[1, 2] - g1v, g1v])


@pytest.mark.parametrize("zeta", [0.0, 0.005, 0.3, 0.999, 1.0, 1.5, 4.0])
def test_discretize_equals_the_matrix_exponential(zeta):
    h = 0.004
    wh = np.array([1e-7, 1e-3, 0.049, 0.051, 0.3, 1.0, 2.5, 8.0, 40.0])
    w = wh / h
    d = discretize(w, np.full(w.shape, zeta), h)
    got = np.array([d.a11, d.a12, d.a21, d.a22, d.g0x, d.g1x, d.g0v, d.g1v])
    assert np.all(np.isfinite(got))
    for i in range(len(w)):
        ref = _expm_reference(w[i], zeta, h)
        # each map's natural scale: [1, h, w^2 h, 1] for the transition, [h^2, h^2, h, h] for
        # the load maps (x responds as h^2 f for a near-rigid mode, 1/w^2 for a stiff one)
        sx = min(h * h, 1.0 / w[i] ** 2)
        scale = np.array([1.0, min(h, 1 / w[i]), max(w[i] ** 2 * min(h, 1 / w[i]), 1e-300), 1.0,
                          sx, sx, min(h, 1 / w[i]), min(h, 1 / w[i])])
        err = np.abs(got[:, i] - ref) / scale
        assert np.max(err) < 5e-11, (wh[i], zeta, err)


def test_undamped_ramp_response():
    """x'' + w^2 x = f0 + (f1 - f0) t / h from rest: x = f0 (1 - cos wt) / w^2 + (f1 - f0)/h
    (t - sin(wt)/w) / w^2, the step gives it at t = h for any w h (no integration error)."""
    h, f0, f1 = 0.01, 0.7, -1.3
    for w in (0.5, 3.0, 40.0, 700.0):
        d = discretize(np.array([w]), np.array([0.0]), h)
        x, v = np.empty(1), np.empty(1)
        step_modal(d, np.zeros(1), np.zeros(1), np.array([f0]), np.array([f1]), x, v)
        s = (f1 - f0) / h
        x_ref = f0 * (1 - np.cos(w * h)) / w**2 + s * (h - np.sin(w * h) / w) / w**2
        v_ref = f0 * np.sin(w * h) / w + s * (1 - np.cos(w * h)) / w**2
        assert x[0] == pytest.approx(x_ref, rel=1e-9, abs=1e-18)
        assert v[0] == pytest.approx(v_ref, rel=1e-9, abs=1e-18)


def test_discretize_refuses_bad_input():
    with pytest.raises(ValueError):
        discretize(np.array([0.0]), np.array([0.01]), 0.01)
    with pytest.raises(ValueError):
        discretize(np.array([1.0]), np.array([-0.1]), 0.01)
