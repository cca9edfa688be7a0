"""Compiled small-rotation kernels for the per-sample channel recovery (numba).

``quat_of(R, out)``: rotation matrix -> quaternion [w, x, y, z], w >= 0 (Shepperd), as
``rotations.matrix_to_quat``. ``rotvec_of_composition(R, phi, out)``: the rotation vector of
``R @ exp_so3(phi)``, as ``rotations.log_so3(R @ rotations.exp_so3(phi))``. Both allocate
nothing; tests check them against the numpy versions.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

_JIT = dict(cache=True)


@nb.njit(**_JIT)
def quat_of(R, out):
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    k = 0
    best = tr
    for i in range(3):
        if R[i, i] > best:
            best = R[i, i]
            k = i + 1
    if k == 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        w, x, y, z = 0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    elif k == 1:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        w, x, y, z = (R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif k == 2:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        w, x, y, z = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        w, x, y, z = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(w * w + x * x + y * y + z * z)
    out[0] = w / n
    out[1] = x / n
    out[2] = y / n
    out[3] = z / n


@nb.njit(**_JIT)
def rotvec_of_composition(R, phi, out):
    q = np.empty(4)
    quat_of(R, q)
    # quaternion of exp(phi)
    th = math.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
    if th < 1e-12:
        bw, bx, by, bz = 1.0, 0.5 * phi[0], 0.5 * phi[1], 0.5 * phi[2]
        nb_ = math.sqrt(bw * bw + bx * bx + by * by + bz * bz)
        bw, bx, by, bz = bw / nb_, bx / nb_, by / nb_, bz / nb_
    else:
        s = math.sin(0.5 * th) / th
        bw, bx, by, bz = math.cos(0.5 * th), s * phi[0], s * phi[1], s * phi[2]
    aw, ax, ay, az = q[0], q[1], q[2], q[3]
    w = aw * bw - ax * bx - ay * by - az * bz
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    v = math.sqrt(x * x + y * y + z * z)
    if v < 1e-12:
        out[0] = 2.0 * x / w
        out[1] = 2.0 * y / w
        out[2] = 2.0 * z / w
        return
    ang = 2.0 * math.atan2(v, w)
    out[0] = x * ang / v
    out[1] = y * ang / v
    out[2] = z * ang / v
