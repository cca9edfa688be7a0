"""Numba kernels of the rigid tree on its packed form: kinematics, ABA, RNEA, CRBA, energy and
momentum, forward kinematics, and the RKMK4 step (see :mod:`sadacs.rigid`)."""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..jitcache import stamp_dependencies as _stamp_dependencies
from .model import _F_R0, _F_P0, _F_M, _F_H, _F_IO, _F_K, _F_D, _R, _P, _S, _V, _C, _IA, _PA, _U, _DI, _UU, _A, _IN, _H, _UD
from .so3 import _dexpinv_into, _exp_so3_into, _quat_mul, _quat_to_R

# fastmath "contract" lets LLVM fuse a * b + c into one FMA instruction (one rounding instead of
# two: never less accurate) and nothing else of fastmath (no reassociation, no finite-math
# assumptions). On this x86-64 machine it makes the RKMK4 step ~25 % faster. The Python loop
# calls the same kernels, so both loops still share the rigid arithmetic bit for bit.
_JIT = dict(cache=True, error_model="numpy", fastmath={"contract"})
# The kinematics, the bias force and the ABA are inlined into their callers (inline="always",
# numba IR level): a call between compiled functions passes its array views with reference
# counting, and at the 2-7 links of our trees that overhead was a third of an RKMK4 step
# (hub-plate: 4.1 -> 2.4 us a step, same arithmetic).


@nb.njit(inline="always", **_JIT)
def _kin(I, F, th, v, W, nl, with_vel):
    """Link poses in the root frame, motion axes, rigid inertias about the root origin and
    (if with_vel) spatial velocities and velocity-product accelerations."""
    for i in range(nl):
        if i == 0:
            for k in range(9):
                W[0, _R + k] = 0.0
            W[0, _R] = 1.0
            W[0, _R + 4] = 1.0
            W[0, _R + 8] = 1.0
            for k in range(3):
                W[0, _P + k] = 0.0
            for k in range(6):
                W[0, _S + k] = 0.0
                W[0, _C + k] = 0.0
            if with_vel:
                for k in range(3):
                    W[0, _V + k] = v[3 + k]
                    W[0, _V + 3 + k] = v[k]
        else:
            lam = I[i, 0]
            ax = I[i, 1]
            # M = R_lam @ R0 ; p = p_lam + R_lam @ p0
            for r in range(3):
                acc = W[lam, _P + r]
                for k in range(3):
                    acc += W[lam, _R + 3 * r + k] * F[i, _F_P0 + k]
                W[i, _P + r] = acc
                for c in range(3):
                    s = 0.0
                    for k in range(3):
                        s += W[lam, _R + 3 * r + k] * F[i, _F_R0 + 3 * k + c]
                    W[i, _R + 3 * r + c] = s
            # axis (invariant under the joint rotation) and the rotation of the two other columns
            sx = W[i, _R + ax]
            sy = W[i, _R + 3 + ax]
            sz = W[i, _R + 6 + ax]
            cj = (ax + 1) % 3
            ck = (ax + 2) % 3
            ct = math.cos(th[i - 1])
            st = math.sin(th[i - 1])
            for r in range(3):
                mj = W[i, _R + 3 * r + cj]
                mk = W[i, _R + 3 * r + ck]
                W[i, _R + 3 * r + cj] = mj * ct + mk * st
                W[i, _R + 3 * r + ck] = mk * ct - mj * st
            px = W[i, _P]
            py = W[i, _P + 1]
            pz = W[i, _P + 2]
            W[i, _S] = sx
            W[i, _S + 1] = sy
            W[i, _S + 2] = sz
            W[i, _S + 3] = py * sz - pz * sy
            W[i, _S + 4] = pz * sx - px * sz
            W[i, _S + 5] = px * sy - py * sx
            if with_vel:
                qd = v[5 + i]
                wx = W[lam, _V]
                wy = W[lam, _V + 1]
                wz = W[lam, _V + 2]
                ux = W[lam, _V + 3]
                uy = W[lam, _V + 4]
                uz = W[lam, _V + 5]
                ax_ = W[i, _S] * qd
                ay_ = W[i, _S + 1] * qd
                az_ = W[i, _S + 2] * qd
                bx_ = W[i, _S + 3] * qd
                by_ = W[i, _S + 4] * qd
                bz_ = W[i, _S + 5] * qd
                W[i, _V] = wx + ax_
                W[i, _V + 1] = wy + ay_
                W[i, _V + 2] = wz + az_
                W[i, _V + 3] = ux + bx_
                W[i, _V + 4] = uy + by_
                W[i, _V + 5] = uz + bz_
                # C = V_lam x_m (S qd) = [w x a ; w x b + u x a]
                W[i, _C] = wy * az_ - wz * ay_
                W[i, _C + 1] = wz * ax_ - wx * az_
                W[i, _C + 2] = wx * ay_ - wy * ax_
                W[i, _C + 3] = wy * bz_ - wz * by_ + uy * az_ - uz * ay_
                W[i, _C + 4] = wz * bx_ - wx * bz_ + uz * ax_ - ux * az_
                W[i, _C + 5] = wx * by_ - wy * bx_ + ux * ay_ - uy * ax_
        # rigid inertia of the link about the root origin, root axes
        m = F[i, _F_M]
        if m > 0.0:
            # Io_r = R Io R^T, h_r = R h
            for r in range(3):
                s = 0.0
                for k in range(3):
                    s += W[i, _R + 3 * r + k] * F[i, _F_H + k]
                W[i, _H + r] = s
            for r in range(3):
                for c in range(r, 3):
                    s = 0.0
                    for k in range(3):
                        t = 0.0
                        for l in range(3):
                            t += F[i, _F_IO + 3 * k + l] * W[i, _R + 3 * c + l]
                        s += W[i, _R + 3 * r + k] * t
                    W[i, _IN + 3 * r + c] = s
            px = W[i, _P]
            py = W[i, _P + 1]
            pz = W[i, _P + 2]
            hx = W[i, _H]
            hy = W[i, _H + 1]
            hz = W[i, _H + 2]
            pp = px * px + py * py + pz * pz
            ph = px * hx + py * hy + pz * hz
            dg = m * pp + 2.0 * ph
            pv = (px, py, pz)
            hv = (hx, hy, hz)
            for r in range(3):
                for c in range(r, 3):
                    val = W[i, _IN + 3 * r + c] - m * pv[r] * pv[c] - pv[r] * hv[c] - hv[r] * pv[c]
                    if r == c:
                        val += dg
                    W[i, _IN + 3 * r + c] = val
                    W[i, _IN + 3 * c + r] = val
            W[i, _H] = hx + m * px
            W[i, _H + 1] = hy + m * py
            W[i, _H + 2] = hz + m * pz
        else:
            for k in range(9):
                W[i, _IN + k] = 0.0
            for k in range(3):
                W[i, _H + k] = 0.0


@nb.njit(**_JIT)
def _inertia_apply(W, i, m, x, y, out):
    """out[0:6] = I_i @ [x (ang), y (lin)] for the rigid link inertia (A, h, m) in W row i."""
    hx = W[i, _H]
    hy = W[i, _H + 1]
    hz = W[i, _H + 2]
    for r in range(3):
        out[r] = W[i, _IN + 3 * r] * x[0] + W[i, _IN + 3 * r + 1] * x[1] + W[i, _IN + 3 * r + 2] * x[2]
    # + h x y
    out[0] += hy * y[2] - hz * y[1]
    out[1] += hz * y[0] - hx * y[2]
    out[2] += hx * y[1] - hy * y[0]
    # m y - h x x
    out[3] = m * y[0] - (hy * x[2] - hz * x[1])
    out[4] = m * y[1] - (hz * x[0] - hx * x[2])
    out[5] = m * y[2] - (hx * x[1] - hy * x[0])


@nb.njit(inline="always", **_JIT)
def _momentum_s(W, i, m):
    """The rigid link's spatial momentum I_i V_i = [IN w + h x u ; m u - h x w] (6 scalars)."""
    w0 = W[i, _V]
    w1 = W[i, _V + 1]
    w2 = W[i, _V + 2]
    u0 = W[i, _V + 3]
    u1 = W[i, _V + 4]
    u2 = W[i, _V + 5]
    hx = W[i, _H]
    hy = W[i, _H + 1]
    hz = W[i, _H + 2]
    n0 = W[i, _IN] * w0 + W[i, _IN + 1] * w1 + W[i, _IN + 2] * w2 + hy * u2 - hz * u1
    n1 = W[i, _IN + 3] * w0 + W[i, _IN + 4] * w1 + W[i, _IN + 5] * w2 + hz * u0 - hx * u2
    n2 = W[i, _IN + 6] * w0 + W[i, _IN + 7] * w1 + W[i, _IN + 8] * w2 + hx * u1 - hy * u0
    f0 = m * u0 - (hy * w2 - hz * w1)
    f1 = m * u1 - (hz * w0 - hx * w2)
    f2 = m * u2 - (hx * w1 - hy * w0)
    return n0, n1, n2, f0, f1, f2


@nb.njit(inline="always", **_JIT)
def _bias_force(W, i, m, out):
    """out = V_i x_f (I_i V_i) (velocity-product force of the rigid link)."""
    w0 = W[i, _V]
    w1 = W[i, _V + 1]
    w2 = W[i, _V + 2]
    u0 = W[i, _V + 3]
    u1 = W[i, _V + 4]
    u2 = W[i, _V + 5]
    n0, n1, n2, f0, f1, f2 = _momentum_s(W, i, m)
    out[0] = w1 * n2 - w2 * n1 + u1 * f2 - u2 * f1
    out[1] = w2 * n0 - w0 * n2 + u2 * f0 - u0 * f2
    out[2] = w0 * n1 - w1 * n0 + u0 * f1 - u1 * f0
    out[3] = w1 * f2 - w2 * f1
    out[4] = w2 * f0 - w0 * f2
    out[5] = w0 * f1 - w1 * f0


@nb.njit(inline="always", **_JIT)
def _rigid_inertia_into(W, i, m):
    """W[i, IA] = the link's rigid spatial inertia [[IN, skew(h)], [skew(h)^T, m 1]] (6x6, row
    major, [ang, lin]) from its IN, h and mass m."""
    for r in range(3):
        for c in range(3):
            W[i, _IA + 6 * r + c] = W[i, _IN + 3 * r + c]
            W[i, _IA + 6 * (r + 3) + c + 3] = m if r == c else 0.0
    hx = W[i, _H]
    hy = W[i, _H + 1]
    hz = W[i, _H + 2]
    # upper right = skew(h), lower left = skew(h)^T
    W[i, _IA + 3] = 0.0
    W[i, _IA + 4] = -hz
    W[i, _IA + 5] = hy
    W[i, _IA + 9] = hz
    W[i, _IA + 10] = 0.0
    W[i, _IA + 11] = -hx
    W[i, _IA + 15] = -hy
    W[i, _IA + 16] = hx
    W[i, _IA + 17] = 0.0
    for r in range(3):
        for c in range(3):
            W[i, _IA + 6 * (r + 3) + c] = W[i, _IA + 6 * c + r + 3]


@nb.njit(**_JIT)
def _add_fext(I, F, fext, W, nl, nb_, col, sign):
    """W[link, col:col+6] += sign * (body wrenches of fext mapped to the root frame, about the
    root origin, [torque, force])."""
    for b in range(nb_):
        nz = False
        for k in range(6):
            if fext[b, k] != 0.0:
                nz = True
        if not nz:
            continue
        L = I[nl + b, 0]
        # p_rb = p_L + R_L @ pb ; the wrench turned to root axes by R_rb = R_L @ Rb, taken
        # column by column (no temporaries)
        fr0 = fr1 = fr2 = 0.0
        nr0 = nr1 = nr2 = 0.0
        for r in range(3):
            acc = W[L, _P + r]
            for k in range(3):
                acc += W[L, _R + 3 * r + k] * F[nl + b, _F_P0 + k]
            fs = 0.0
            ns = 0.0
            for c in range(3):
                s = 0.0
                for k in range(3):
                    s += W[L, _R + 3 * r + k] * F[nl + b, _F_R0 + 3 * k + c]
                fs += s * fext[b, c]
                ns += s * fext[b, 3 + c]
            if r == 0:
                p0, fr0, nr0 = acc, fs, ns
            elif r == 1:
                p1, fr1, nr1 = acc, fs, ns
            else:
                p2, fr2, nr2 = acc, fs, ns
        nr0 += p1 * fr2 - p2 * fr1
        nr1 += p2 * fr0 - p0 * fr2
        nr2 += p0 * fr1 - p1 * fr0
        W[L, col] += sign * nr0
        W[L, col + 1] += sign * nr1
        W[L, col + 2] += sign * nr2
        W[L, col + 3] += sign * fr0
        W[L, col + 4] += sign * fr1
        W[L, col + 5] += sign * fr2


@nb.njit(inline="always", **_JIT)
def _aba_core(I, F, th, v, tau, fext, has_fext, W, out, kin_ready):
    """Forward dynamics (articulated-body algorithm) into out; ``kin_ready``: W already holds
    the kinematics of (th, v) with velocities (``_kin``), which is then not recomputed."""
    nl = v.shape[0] - 5
    if not kin_ready:
        _kin(I, F, th, v, W, nl, True)
    tmp = W[0, _UD:_UD + 6]         # scratch (columns the serial kernels do not use otherwise)
    for i in range(nl):
        m = F[i, _F_M]
        if m > 0.0:
            _rigid_inertia_into(W, i, m)
            _bias_force(W, i, m, tmp)
            for k in range(6):
                W[i, _PA + k] = tmp[k]
        else:
            for k in range(36):
                W[i, _IA + k] = 0.0
            for k in range(6):
                W[i, _PA + k] = 0.0
    if has_fext:
        _add_fext(I, F, fext, W, nl, fext.shape[0], _PA, -1.0)
    # backward pass
    for i in range(nl - 1, 0, -1):
        lam = I[i, 0]
        D = 0.0
        sp = 0.0
        for r in range(6):
            s = 0.0
            for c in range(6):
                s += W[i, _IA + 6 * r + c] * W[i, _S + c]
            W[i, _U + r] = s
            D += W[i, _S + r] * s
            sp += W[i, _S + r] * W[i, _PA + r]
        Dinv = 1.0 / D
        u = tau[5 + i] - sp
        W[i, _DI] = Dinv
        W[i, _UU] = u
        # Ia = IA - U U^T / D ; pa = pA + Ia c + U u / D
        uc = 0.0
        for r in range(6):
            uc += W[i, _U + r] * W[i, _C + r]
        g = (u - uc) * Dinv
        for r in range(6):
            s = 0.0
            for c in range(6):
                s += W[i, _IA + 6 * r + c] * W[i, _C + c]
            W[lam, _PA + r] += W[i, _PA + r] + s + W[i, _U + r] * g
        for r in range(6):
            ur = W[i, _U + r] * Dinv
            for c in range(6):
                W[lam, _IA + 6 * r + c] += W[i, _IA + 6 * r + c] - ur * W[i, _U + c]
    # root: IA0 a0 = [torque; force] - pA0, solved by Cholesky in place
    b = tmp
    for k in range(3):
        b[k] = tau[3 + k] - W[0, _PA + k]
        b[3 + k] = tau[k] - W[0, _PA + 3 + k]
    for j in range(6):
        s = W[0, _IA + 7 * j]
        for k in range(j):
            s -= W[0, _IA + 6 * j + k] ** 2
        d = math.sqrt(s)
        W[0, _IA + 7 * j] = d
        for r in range(j + 1, 6):
            s = W[0, _IA + 6 * r + j]
            for k in range(j):
                s -= W[0, _IA + 6 * r + k] * W[0, _IA + 6 * j + k]
            W[0, _IA + 6 * r + j] = s / d
    for r in range(6):
        s = b[r]
        for k in range(r):
            s -= W[0, _IA + 6 * r + k] * b[k]
        b[r] = s / W[0, _IA + 7 * r]
    for r in range(5, -1, -1):
        s = b[r]
        for k in range(r + 1, 6):
            s -= W[0, _IA + 6 * k + r] * b[k]
        b[r] = s / W[0, _IA + 7 * r]
    for k in range(6):
        W[0, _A + k] = b[k]
    for k in range(3):
        out[k] = b[3 + k]
        out[3 + k] = b[k]
    # forward pass
    for i in range(1, nl):
        lam = I[i, 0]
        ua = 0.0
        for k in range(6):
            ap = W[lam, _A + k] + W[i, _C + k]
            W[i, _A + k] = ap
            ua += W[i, _U + k] * ap
        qdd = (W[i, _UU] - ua) * W[i, _DI]
        out[5 + i] = qdd
        for k in range(6):
            W[i, _A + k] += W[i, _S + k] * qdd


@nb.njit(**_JIT)
def forward_dynamics_kernel(I, F, q, v, tau, fext, has_fext, W, out):
    """The compiled forward dynamics of one state (the ABA behind
    :func:`sadacs.rigid.forward_dynamics`, without its Python checks of the tree): the packed tree
    (I, F), q (7 + nf), v and tau (6 + nf), body wrenches ``fext`` (used if ``has_fext``), scratch W;
    the accelerations into ``out``. For callers that loop over many states in numba (a benchmark's
    batch without Python in between)."""
    nl = I.shape[0] - fext.shape[0]
    if q.ndim != 1 or v.ndim != 1 or tau.ndim != 1:
        raise ValueError("q, v, tau must be 1-D")
    if q.shape[0] != nl + 6 or v.shape[0] != nl + 5 or tau.shape[0] != nl + 5:
        raise ValueError("q, v, tau have the wrong lengths for this tree (nq = 7 + nf, nv = 6 + nf)")
    _aba_core(I, F, q[7:], v, tau, fext, has_fext, W, out, False)


@nb.njit(**_JIT)
def _rnea_core(I, F, th, v, a, fext, has_fext, W, out):
    nl = v.shape[0] - 5
    _kin(I, F, th, v, W, nl, True)
    for k in range(3):
        W[0, _A + k] = a[3 + k]
        W[0, _A + 3 + k] = a[k]
    for i in range(1, nl):
        lam = I[i, 0]
        qdd = a[5 + i]
        for k in range(6):
            W[i, _A + k] = W[lam, _A + k] + W[i, _S + k] * qdd + W[i, _C + k]
    tmp = np.empty(6)
    tmp2 = np.empty(6)
    for i in range(nl):
        m = F[i, _F_M]
        if m > 0.0:
            x = (W[i, _A], W[i, _A + 1], W[i, _A + 2])
            y = (W[i, _A + 3], W[i, _A + 4], W[i, _A + 5])
            _inertia_apply(W, i, m, x, y, tmp)
            _bias_force(W, i, m, tmp2)
            for k in range(6):
                W[i, _PA + k] = tmp[k] + tmp2[k]
        else:
            for k in range(6):
                W[i, _PA + k] = 0.0
    if has_fext:
        _add_fext(I, F, fext, W, nl, fext.shape[0], _PA, -1.0)
    for i in range(nl - 1, 0, -1):
        lam = I[i, 0]
        s = 0.0
        for k in range(6):
            s += W[i, _S + k] * W[i, _PA + k]
            W[lam, _PA + k] += W[i, _PA + k]
        out[5 + i] = s
    for k in range(3):
        out[k] = W[0, _PA + 3 + k]
        out[3 + k] = W[0, _PA + k]


@nb.njit(**_JIT)
def _crba_core(I, F, th, W, M):
    nl = th.shape[0] + 1
    _kin(I, F, th, th, W, nl, False)
    for i in range(nl):
        _rigid_inertia_into(W, i, F[i, _F_M])
    for i in range(nl - 1, 0, -1):
        lam = I[i, 0]
        for k in range(36):
            W[lam, _IA + k] += W[i, _IA + k]
    # root block, reordered to [lin, ang]
    for r in range(3):
        for c in range(3):
            M[r, c] = W[0, _IA + 6 * (r + 3) + c + 3]
            M[r, 3 + c] = W[0, _IA + 6 * (r + 3) + c]
            M[3 + r, c] = W[0, _IA + 6 * r + c + 3]
            M[3 + r, 3 + c] = W[0, _IA + 6 * r + c]
    Fv = np.empty(6)
    for i in range(1, nl):
        for r in range(6):
            s = 0.0
            for c in range(6):
                s += W[i, _IA + 6 * r + c] * W[i, _S + c]
            Fv[r] = s
        d = 5 + i
        s = 0.0
        for k in range(6):
            s += W[i, _S + k] * Fv[k]
        M[d, d] = s
        j = I[i, 0]
        while j > 0:
            s = 0.0
            for k in range(6):
                s += W[j, _S + k] * Fv[k]
            M[d, 5 + j] = s
            M[5 + j, d] = s
            j = I[j, 0]
        for k in range(3):
            M[k, d] = Fv[3 + k]
            M[d, k] = Fv[3 + k]
            M[3 + k, d] = Fv[k]
            M[d, 3 + k] = Fv[k]


@nb.njit(**_JIT)
def _energy_momentum_core(I, F, th, v, W, out):
    """out = [kinetic energy, spring energy, h_ang (3, about root origin), h_lin (3)], root axes."""
    nl = v.shape[0] - 5
    _kin(I, F, th, v, W, nl, True)
    _energy_momentum_from_kin(F, th, W, nl, out)


@nb.njit(**_JIT)
def _energy_momentum_from_kin(F, th, W, nl, out):
    """:func:`_energy_momentum_core` from the kinematics (with velocities) already in W."""
    ke = 0.0
    for k in range(6):
        out[2 + k] = 0.0
    for i in range(nl):
        m = F[i, _F_M]
        if m > 0.0:
            n0, n1, n2, f0, f1, f2 = _momentum_s(W, i, m)
            ke += (W[i, _V] * n0 + W[i, _V + 1] * n1 + W[i, _V + 2] * n2
                   + W[i, _V + 3] * f0 + W[i, _V + 4] * f1 + W[i, _V + 5] * f2)
            out[2] += n0
            out[3] += n1
            out[4] += n2
            out[5] += f0
            out[6] += f1
            out[7] += f2
    pe = 0.0
    for i in range(1, nl):
        pe += 0.5 * F[i, _F_K] * th[i - 1] * th[i - 1]
    out[0] = 0.5 * ke
    out[1] = pe


@nb.njit(inline="always", **_JIT)
def body_pose_in_root(I, F, W, nl, b, R, p):
    """Body ``b``'s pose in the root frame from its link's kinematics in W (:func:`_kin`):
    ``p = p_L + R_L p0``, ``R = R_L R0`` (its fixed placement on link L), into R (3, 3), p (3)."""
    L = I[nl + b, 0]
    for r in range(3):
        acc = W[L, _P + r]
        for k in range(3):
            acc += W[L, _R + 3 * r + k] * F[nl + b, _F_P0 + k]
        p[r] = acc
        for c in range(3):
            s = 0.0
            for k in range(3):
                s += W[L, _R + 3 * r + k] * F[nl + b, _F_R0 + 3 * k + c]
            R[r, c] = s


@nb.njit(**_JIT)
def _fk_core(I, F, q, v, with_vel, W, Rout, pout, twist):
    nl = q.shape[0] - 6
    _kin(I, F, q[7:], v, W, nl, with_vel)
    _fk_from_kin(I, F, q, with_vel, W, nl, Rout, pout, twist)


@nb.njit(**_JIT)
def _fk_from_kin(I, F, q, with_vel, W, nl, Rout, pout, twist):
    """Body poses (Rout, pout: inertial) and twists (body axes [v, w]) from the link kinematics
    already in W (:func:`_kin` at q's angles, with velocities if ``with_vel``). Each body's
    pose in the root frame is built in its output rows, its twist taken from it, and then it is
    carried to the inertial frame by the root attitude (no temporaries)."""
    nb_ = Rout.shape[0]
    w0 = q[3]
    x = q[4]
    y = q[5]
    z = q[6]
    n = math.sqrt(w0 * w0 + x * x + y * y + z * z)
    w0 /= n
    x /= n
    y /= n
    z /= n
    a00 = 1 - 2 * (y * y + z * z)
    a01 = 2 * (x * y - w0 * z)
    a02 = 2 * (x * z + w0 * y)
    a10 = 2 * (x * y + w0 * z)
    a11 = 1 - 2 * (x * x + z * z)
    a12 = 2 * (y * z - w0 * x)
    a20 = 2 * (x * z - w0 * y)
    a21 = 2 * (y * z + w0 * x)
    a22 = 1 - 2 * (x * x + y * y)
    for b in range(nb_):
        L = I[nl + b, 0]
        R = Rout[b]
        p = pout[b]
        body_pose_in_root(I, F, W, nl, b, R, p)        # p = p_L + R_L pb, R = R_L Rb
        if with_vel:
            wx = W[L, _V]
            wy = W[L, _V + 1]
            wz = W[L, _V + 2]
            # velocity of the body origin = v_O + w x p, both to body axes (R^T)
            ux = W[L, _V + 3] + wy * p[2] - wz * p[1]
            uy = W[L, _V + 4] + wz * p[0] - wx * p[2]
            uz = W[L, _V + 5] + wx * p[1] - wy * p[0]
            for c in range(3):
                twist[b, c] = R[0, c] * ux + R[1, c] * uy + R[2, c] * uz
                twist[b, 3 + c] = R[0, c] * wx + R[1, c] * wy + R[2, c] * wz
        # to the inertial frame: p = r_root + A p, R = A R
        p0 = p[0]
        p1 = p[1]
        p2 = p[2]
        p[0] = q[0] + a00 * p0 + a01 * p1 + a02 * p2
        p[1] = q[1] + a10 * p0 + a11 * p1 + a12 * p2
        p[2] = q[2] + a20 * p0 + a21 * p1 + a22 * p2
        for c in range(3):
            r0 = R[0, c]
            r1 = R[1, c]
            r2 = R[2, c]
            R[0, c] = a00 * r0 + a01 * r1 + a02 * r2
            R[1, c] = a10 * r0 + a11 * r1 + a12 * r2
            R[2, c] = a20 * r0 + a21 * r1 + a22 * r2


#: The rigid step's Butcher tableau, as data: the classical RK4 (Runge-Kutta-Munthe-Kaas on the
#: root attitude). ``RK_C`` stage times (fractions of h), ``RK_A`` stage coefficients (explicit:
#: strictly lower-triangular, rows summing to RK_C), ``RK_B`` weights. ``RK_LOAD``: which of the
#: three load samples a step is given (at 0, h/2, h: the open-loop inputs are tabulated there)
#: each stage uses, so a tableau's stage times must lie in {0, 1/2, 1}. The kernels read these
#: module globals, which numba compiles in as constants (zero coefficients are skipped); at most
#: 4 stages (the scratch rows). ``tests/test_rigid.py`` checks the order conditions and the
#: step's convergence order.
RK_C = np.array([0.0, 0.5, 0.5, 1.0])
RK_A = np.array([[0.0, 0.0, 0.0, 0.0],
                 [0.5, 0.0, 0.0, 0.0],
                 [0.0, 0.5, 0.0, 0.0],
                 [0.0, 0.0, 1.0, 0.0]])
RK_B = np.array([1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0])
RK_LOAD = np.array([0, 1, 1, 2])
RK_STAGES = 4


@nb.njit(**_JIT)
def _step_core(I, F, q, v, h, taus, fexts, has_fext, W, Z, qout, vout, kin_ready):
    """One RKMK step with the tableau ``RK_A, RK_B, RK_C`` (classical RK4; the root attitude on
    SO(3) through dexpinv). ``kin_ready``: W holds the kinematics of (q, v) already (the first
    stage does not recompute them).

    Scratch rows of Z (16, max(nv, 12)): 0-3 stage accelerations, 4-7 stage velocities, 8 stage
    velocity, 9 stage angles, 10 stage tau, 11 stage phi, 12-13 K_phi / K_r (4 x 3 each)."""
    nv = v.shape[0]
    nf = nv - 6
    S3 = np.empty((3, 3, 3))        # one allocation per step: R0, exp(phi), R0 exp(phi)
    R0 = S3[0]
    E = S3[1]
    Rs = S3[2]
    _quat_to_R(q, R0)
    for st in range(RK_STAGES):
        li = RK_LOAD[st]
        # stage state: x_st = x + h sum_j A[st, j] k_j (velocities, joint angles, attitude phi)
        for k in range(nv):
            Z[8, k] = v[k]
        for k in range(nf):
            Z[9, k] = q[7 + k]
        for k in range(3):
            Z[11, k] = 0.0
        for j in range(st):
            a = RK_A[st, j]
            if a != 0.0:
                c = a * h
                for k in range(nv):
                    Z[8, k] += c * Z[j, k]
                for k in range(nf):
                    Z[9, k] += c * Z[4 + j, 6 + k]
                for k in range(3):
                    Z[11, k] += c * Z[12, 3 * j + k]
        # stage loads incl. springs and dampers
        for k in range(6):
            Z[10, k] = taus[li, k]
        for k in range(nf):
            Z[10, 6 + k] = taus[li, 6 + k] - F[1 + k, _F_K] * Z[9, k] - F[1 + k, _F_D] * Z[8, 6 + k]
        _aba_core(I, F, Z[9, :nf], Z[8, :nv], Z[10, :nv], fexts[li], has_fext, W, Z[st, :nv],
                  kin_ready and st == 0)
        for k in range(nv):
            Z[4 + st, k] = Z[8, k]
        # K_phi = dexpinv(phi, omega) ; K_r = R0 exp(phi) v_lin
        px = Z[11, 0]
        py = Z[11, 1]
        pz = Z[11, 2]
        _dexpinv_into(px, py, pz, Z[8, 3], Z[8, 4], Z[8, 5], Z[12], 3 * st)
        _exp_so3_into(px, py, pz, E)
        for r in range(3):
            for cc in range(3):
                Rs[r, cc] = R0[r, 0] * E[0, cc] + R0[r, 1] * E[1, cc] + R0[r, 2] * E[2, cc]
        for r in range(3):
            Z[13, 3 * st + r] = Rs[r, 0] * Z[8, 0] + Rs[r, 1] * Z[8, 1] + Rs[r, 2] * Z[8, 2]
    # x_new = x + h sum_j B[j] k_j
    for k in range(nv):
        vout[k] = v[k]
    for k in range(nf):
        qout[7 + k] = q[7 + k]
    for k in range(3):
        qout[k] = q[k]
    px = 0.0
    py = 0.0
    pz = 0.0
    for j in range(RK_STAGES):
        c = RK_B[j] * h
        for k in range(nv):
            vout[k] += c * Z[j, k]
        for k in range(nf):
            qout[7 + k] += c * Z[4 + j, 6 + k]
        for k in range(3):
            qout[k] += c * Z[13, 3 * j + k]
        px += c * Z[12, 3 * j]
        py += c * Z[12, 3 * j + 1]
        pz += c * Z[12, 3 * j + 2]
    # quat_new = quat0 * rotvec_to_quat(phi)  (rotations.rotvec_to_quat formula)
    th = math.sqrt(px * px + py * py + pz * pz)
    if th < 1e-12:
        dw = 1.0
        s = 0.5
    else:
        dw = math.cos(0.5 * th)
        s = math.sin(0.5 * th) / th
    nw, nx, ny, nz = _quat_mul(q[3], q[4], q[5], q[6], dw, s * px, s * py, s * pz)
    n = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    qout[3] = nw / n
    qout[4] = nx / n
    qout[5] = ny / n
    qout[6] = nz / n


@nb.njit(**_JIT)
def _step_entry(I, F, q, v, h, taus, fexts, has_fext, W, Z, qout, vout):
    nbod = fexts.shape[1]
    nl = I.shape[0] - nbod
    if q.ndim != 1 or v.ndim != 1 or q.shape[0] != nl + 6 or v.shape[0] != nl + 5:
        raise ValueError("q, v have the wrong shapes for this tree (nq = 7 + nf, nv = 6 + nf)")
    if taus.ndim != 2 or taus.shape[0] != 3 or taus.shape[1] != nl + 5:
        raise ValueError("tau_stages must have shape (3, nv)")
    if fexts.ndim != 3 or fexts.shape[0] != 3 or fexts.shape[2] != 6:
        raise ValueError("f_ext_stages must have shape (3, nbodies, 6)")
    _step_core(I, F, q, v, h, taus, fexts, has_fext, W, Z, qout, vout, False)


@nb.njit(**_JIT)
def _integrate_free(I, F, q0, v0, h, n, W, Z, Q, V):
    """n RKMK4 steps with no applied loads (springs and dampers only)."""
    nv = v0.shape[0]
    nb_ = I.shape[0] - (nv - 5)
    taus = np.zeros((3, nv))
    fexts = np.zeros((3, nb_, 6))
    Q[0] = q0
    V[0] = v0
    for s in range(n):
        _step_core(I, F, Q[s], V[s], h, taus, fexts, False, W, Z, Q[s + 1], V[s + 1], False)


# compiled in: the packed model's column constants and the SO(3) helpers (numba's cache checks
# this file only)
_stamp_dependencies(__name__, globals(), ("sadacs.rigid.so3", "sadacs.rigid.model"))
