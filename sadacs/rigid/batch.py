"""A second ABA laid out as structure-of-arrays over blocks of 32 states, vectorised by LLVM
across states (with a polynomial sincos: libm calls do not vectorise), spread over a few threads
with the GIL released: :func:`forward_dynamics_batch`. Matches :func:`sadacs.rigid.forward_dynamics`
to round-off (tests/test_rigid.py). Not on the solver's path (the time loop advances one state;
``comparisons.bench_rigid`` measures this kernel)."""
from __future__ import annotations

import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numba as nb
import numpy as np

from ..jitcache import stamp_dependencies as _stamp_dependencies
from .model import _F_R0, _F_P0, _F_M, _F_H, _F_IO, _R, _P, _S, _V, _C, _IA, _PA, _U, _DI, _UU, _A, _IN, _H, _G, _UD, _NW
from .api import _f64, compile_tree

_JIT = dict(cache=True, error_model="numpy")


# ---- batched ABA: structure-of-arrays over blocks of states, SIMD across states -------------
def _split_pio2():
    """pi/2 = PIO2_HI + PIO2_LO with PIO2_HI carrying 33 significant bits (k * PIO2_HI exact)."""
    import struct
    from decimal import Decimal, getcontext
    getcontext().prec = 60
    pio2 = Decimal("3.14159265358979323846264338327950288419716939937510") / 2
    bits = struct.unpack("<Q", struct.pack("<d", float(pio2)))[0] & ~((1 << 20) - 1)
    hi = struct.unpack("<d", struct.pack("<Q", bits))[0]
    return hi, float(pio2 - Decimal(hi)), float(1 / pio2)


_PIO2_HI, _PIO2_LO, _TWO_OVER_PI = _split_pio2()
# Taylor coefficients (-1)^k/(2k+1)! and (-1)^k/(2k)!; truncation < 1e-18 on |r| <= pi/4
_S1, _S2, _S3, _S4, _S5, _S6, _S7, _S8 = (
    (-1) ** k / math.factorial(2 * k + 1) for k in range(1, 9))
_C1, _C2, _C3, _C4, _C5, _C6, _C7, _C8, _C9 = (
    (-1) ** k / math.factorial(2 * k) for k in range(1, 10))
_BL = 32  # states per SIMD block
_MIN_BLOCKS_PER_THREAD = 4


@nb.njit(**_JIT)
def _sincos_block(x, c, s):
    """c, s = cos(x), sin(x) elementwise, vectorisable (libm calls are not; no SVML here).

    Cody-Waite reduction by pi/2 and Taylor polynomials on |r| <= pi/4: absolute error
    ~1e-16 for |x| < 1e5; larger arguments fall back to math.cos/sin."""
    big = False
    for j in range(x.shape[0]):
        xx = x[j]
        k = np.floor(xx * _TWO_OVER_PI + 0.5)
        r = (xx - k * _PIO2_HI) - k * _PIO2_LO
        z = r * r
        sp = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * (_S6 + z * (_S7 + z * _S8)))))))
        cp = 1.0 + z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * (_C6 + z * (_C7 + z * (_C8 + z * _C9))))))))
        m = k - 4.0 * np.floor(0.25 * k)
        odd = m == 1.0 or m == 3.0
        sv = cp if odd else sp
        cv = sp if odd else cp
        if m >= 2.0:
            sv = -sv
        if m == 1.0 or m == 2.0:
            cv = -cv
        s[j] = sv
        c[j] = cv
        big = big or abs(xx) > 1e5
    if big:
        for j in range(x.shape[0]):
            if abs(x[j]) > 1e5:
                c[j] = math.cos(x[j])
                s[j] = math.sin(x[j])


@nb.njit(**_JIT)
def _aba_block(I, F, TH, VB, TAUB, FXB, has_fext, WB, CS, SN, OUTB):
    """ABA for a block of _BL states, every array indexed [..., state] (state innermost, so the
    inner loops vectorise). TH (nf, BL), VB/TAUB/OUTB (nv, BL), FXB (nb, 6, BL), WB (nl, NW, BL).
    Articulated inertias keep only their upper triangle (IA[r, c], c >= r)."""
    nv = VB.shape[0]
    nl = nv - 5
    BL = _BL
    W0 = WB[0]
    for k in range(9):
        val = 1.0 if (k == 0 or k == 4 or k == 8) else 0.0
        for s in range(BL):
            W0[_R + k, s] = val
    for k in range(3):
        for s in range(BL):
            W0[_P + k, s] = 0.0
            W0[_V + k, s] = VB[3 + k, s]
            W0[_V + 3 + k, s] = VB[k, s]
    for j in range(nl - 1):
        _sincos_block(TH[j], CS[j], SN[j])
    for i in range(nl):
        Wi = WB[i]
        if i > 0:
            lam = I[i, 0]
            ax = I[i, 1]
            Wl = WB[lam]
            r00 = F[i, _F_R0]
            r01 = F[i, _F_R0 + 1]
            r02 = F[i, _F_R0 + 2]
            r10 = F[i, _F_R0 + 3]
            r11 = F[i, _F_R0 + 4]
            r12 = F[i, _F_R0 + 5]
            r20 = F[i, _F_R0 + 6]
            r21 = F[i, _F_R0 + 7]
            r22 = F[i, _F_R0 + 8]
            b0 = F[i, _F_P0]
            b1 = F[i, _F_P0 + 1]
            b2 = F[i, _F_P0 + 2]
            for r in range(3):
                for s in range(BL):
                    l0 = Wl[_R + 3 * r, s]
                    l1 = Wl[_R + 3 * r + 1, s]
                    l2 = Wl[_R + 3 * r + 2, s]
                    Wi[_R + 3 * r, s] = l0 * r00 + l1 * r10 + l2 * r20
                    Wi[_R + 3 * r + 1, s] = l0 * r01 + l1 * r11 + l2 * r21
                    Wi[_R + 3 * r + 2, s] = l0 * r02 + l1 * r12 + l2 * r22
                    Wi[_P + r, s] = Wl[_P + r, s] + l0 * b0 + l1 * b1 + l2 * b2
            cj = _R + (ax + 1) % 3
            ck = _R + (ax + 2) % 3
            cs = CS[i - 1]
            sn = SN[i - 1]
            for r in range(3):
                for s in range(BL):
                    mj = Wi[cj + 3 * r, s]
                    mk = Wi[ck + 3 * r, s]
                    Wi[cj + 3 * r, s] = mj * cs[s] + mk * sn[s]
                    Wi[ck + 3 * r, s] = mk * cs[s] - mj * sn[s]
            ca = _R + ax
            for s in range(BL):
                sx = Wi[ca, s]
                sy = Wi[ca + 3, s]
                sz = Wi[ca + 6, s]
                px = Wi[_P, s]
                py = Wi[_P + 1, s]
                pz = Wi[_P + 2, s]
                Wi[_S, s] = sx
                Wi[_S + 1, s] = sy
                Wi[_S + 2, s] = sz
                lx = py * sz - pz * sy
                ly = pz * sx - px * sz
                lz = px * sy - py * sx
                Wi[_S + 3, s] = lx
                Wi[_S + 4, s] = ly
                Wi[_S + 5, s] = lz
                qd = VB[5 + i, s]
                wx = Wl[_V, s]
                wy = Wl[_V + 1, s]
                wz = Wl[_V + 2, s]
                ux = Wl[_V + 3, s]
                uy = Wl[_V + 4, s]
                uz = Wl[_V + 5, s]
                ax_ = sx * qd
                ay_ = sy * qd
                az_ = sz * qd
                bx_ = lx * qd
                by_ = ly * qd
                bz_ = lz * qd
                Wi[_V, s] = wx + ax_
                Wi[_V + 1, s] = wy + ay_
                Wi[_V + 2, s] = wz + az_
                Wi[_V + 3, s] = ux + bx_
                Wi[_V + 4, s] = uy + by_
                Wi[_V + 5, s] = uz + bz_
                Wi[_C, s] = wy * az_ - wz * ay_
                Wi[_C + 1, s] = wz * ax_ - wx * az_
                Wi[_C + 2, s] = wx * ay_ - wy * ax_
                Wi[_C + 3, s] = wy * bz_ - wz * by_ + uy * az_ - uz * ay_
                Wi[_C + 4, s] = wz * bx_ - wx * bz_ + uz * ax_ - ux * az_
                Wi[_C + 5, s] = wx * by_ - wy * bx_ + ux * ay_ - uy * ax_
        else:
            for k in range(6):
                for s in range(BL):
                    Wi[_C + k, s] = 0.0
        m = F[i, _F_M]
        if m > 0.0:
            # h_r = R h ; T = R Io (in the IN slots) ; A = T R^T (upper triangle, IA slots)
            h0 = F[i, _F_H]
            h1 = F[i, _F_H + 1]
            h2 = F[i, _F_H + 2]
            o00 = F[i, _F_IO]
            o01 = F[i, _F_IO + 1]
            o02 = F[i, _F_IO + 2]
            o10 = F[i, _F_IO + 3]
            o11 = F[i, _F_IO + 4]
            o12 = F[i, _F_IO + 5]
            o20 = F[i, _F_IO + 6]
            o21 = F[i, _F_IO + 7]
            o22 = F[i, _F_IO + 8]
            for r in range(3):
                for s in range(BL):
                    l0 = Wi[_R + 3 * r, s]
                    l1 = Wi[_R + 3 * r + 1, s]
                    l2 = Wi[_R + 3 * r + 2, s]
                    Wi[_H + r, s] = l0 * h0 + l1 * h1 + l2 * h2
                    Wi[_IN + 3 * r, s] = l0 * o00 + l1 * o10 + l2 * o20
                    Wi[_IN + 3 * r + 1, s] = l0 * o01 + l1 * o11 + l2 * o21
                    Wi[_IN + 3 * r + 2, s] = l0 * o02 + l1 * o12 + l2 * o22
            for r in range(3):
                for s in range(BL):
                    t0 = Wi[_IN + 3 * r, s]
                    t1 = Wi[_IN + 3 * r + 1, s]
                    t2 = Wi[_IN + 3 * r + 2, s]
                    for c in range(r, 3):
                        Wi[_IA + 6 * r + c, s] = t0 * Wi[_R + 3 * c, s] + t1 * Wi[_R + 3 * c + 1, s] + t2 * Wi[_R + 3 * c + 2, s]
            for s in range(BL):
                px = Wi[_P, s]
                py = Wi[_P + 1, s]
                pz = Wi[_P + 2, s]
                hx = Wi[_H, s]
                hy = Wi[_H + 1, s]
                hz = Wi[_H + 2, s]
                dg = m * (px * px + py * py + pz * pz) + 2.0 * (px * hx + py * hy + pz * hz)
                a00 = Wi[_IA + 0, s] - m * px * px - 2.0 * px * hx + dg
                a01 = Wi[_IA + 1, s] - m * px * py - px * hy - hx * py
                a02 = Wi[_IA + 2, s] - m * px * pz - px * hz - hx * pz
                a11 = Wi[_IA + 7, s] - m * py * py - 2.0 * py * hy + dg
                a12 = Wi[_IA + 8, s] - m * py * pz - py * hz - hy * pz
                a22 = Wi[_IA + 14, s] - m * pz * pz - 2.0 * pz * hz + dg
                hx = hx + m * px
                hy = hy + m * py
                hz = hz + m * pz
                # rigid spatial inertia, upper triangle: [[A, skew(h)], [., m 1]]
                Wi[_IA + 0, s] = a00
                Wi[_IA + 1, s] = a01
                Wi[_IA + 2, s] = a02
                Wi[_IA + 7, s] = a11
                Wi[_IA + 8, s] = a12
                Wi[_IA + 14, s] = a22
                Wi[_IA + 3, s] = 0.0
                Wi[_IA + 4, s] = -hz
                Wi[_IA + 5, s] = hy
                Wi[_IA + 9, s] = hz
                Wi[_IA + 10, s] = 0.0
                Wi[_IA + 11, s] = -hx
                Wi[_IA + 15, s] = -hy
                Wi[_IA + 16, s] = hx
                Wi[_IA + 17, s] = 0.0
                Wi[_IA + 21, s] = m
                Wi[_IA + 22, s] = 0.0
                Wi[_IA + 23, s] = 0.0
                Wi[_IA + 28, s] = m
                Wi[_IA + 29, s] = 0.0
                Wi[_IA + 35, s] = m
                # bias force  V x_f (I V)
                w0 = Wi[_V, s]
                w1 = Wi[_V + 1, s]
                w2 = Wi[_V + 2, s]
                u0 = Wi[_V + 3, s]
                u1 = Wi[_V + 4, s]
                u2 = Wi[_V + 5, s]
                n0 = a00 * w0 + a01 * w1 + a02 * w2 + hy * u2 - hz * u1
                n1 = a01 * w0 + a11 * w1 + a12 * w2 + hz * u0 - hx * u2
                n2 = a02 * w0 + a12 * w1 + a22 * w2 + hx * u1 - hy * u0
                f0 = m * u0 - (hy * w2 - hz * w1)
                f1 = m * u1 - (hz * w0 - hx * w2)
                f2 = m * u2 - (hx * w1 - hy * w0)
                Wi[_PA, s] = w1 * n2 - w2 * n1 + u1 * f2 - u2 * f1
                Wi[_PA + 1, s] = w2 * n0 - w0 * n2 + u2 * f0 - u0 * f2
                Wi[_PA + 2, s] = w0 * n1 - w1 * n0 + u0 * f1 - u1 * f0
                Wi[_PA + 3, s] = w1 * f2 - w2 * f1
                Wi[_PA + 4, s] = w2 * f0 - w0 * f2
                Wi[_PA + 5, s] = w0 * f1 - w1 * f0
        else:
            for r in range(6):
                for c in range(r, 6):
                    for s in range(BL):
                        Wi[_IA + 6 * r + c, s] = 0.0
                for s in range(BL):
                    Wi[_PA + r, s] = 0.0
    if has_fext:
        for b in range(FXB.shape[0]):
            L = I[nl + b, 0]
            WL = WB[L]
            fb = FXB[b]
            # R_rb = R_L Rb (use the U slots), p_rb = p_L + R_L pb (the A slots)
            for r in range(3):
                for c in range(3):
                    a0 = F[nl + b, _F_R0 + c]
                    a1 = F[nl + b, _F_R0 + 3 + c]
                    a2 = F[nl + b, _F_R0 + 6 + c]
                    for s in range(BL):
                        WL[_IN + 3 * r + c, s] = WL[_R + 3 * r, s] * a0 + WL[_R + 3 * r + 1, s] * a1 + WL[_R + 3 * r + 2, s] * a2
                b0 = F[nl + b, _F_P0]
                b1 = F[nl + b, _F_P0 + 1]
                b2 = F[nl + b, _F_P0 + 2]
                for s in range(BL):
                    WL[_A + r, s] = WL[_P + r, s] + WL[_R + 3 * r, s] * b0 + WL[_R + 3 * r + 1, s] * b1 + WL[_R + 3 * r + 2, s] * b2
            for s in range(BL):
                fr0 = WL[_IN, s] * fb[0, s] + WL[_IN + 1, s] * fb[1, s] + WL[_IN + 2, s] * fb[2, s]
                fr1 = WL[_IN + 3, s] * fb[0, s] + WL[_IN + 4, s] * fb[1, s] + WL[_IN + 5, s] * fb[2, s]
                fr2 = WL[_IN + 6, s] * fb[0, s] + WL[_IN + 7, s] * fb[1, s] + WL[_IN + 8, s] * fb[2, s]
                nr0 = WL[_IN, s] * fb[3, s] + WL[_IN + 1, s] * fb[4, s] + WL[_IN + 2, s] * fb[5, s]
                nr1 = WL[_IN + 3, s] * fb[3, s] + WL[_IN + 4, s] * fb[4, s] + WL[_IN + 5, s] * fb[5, s]
                nr2 = WL[_IN + 6, s] * fb[3, s] + WL[_IN + 7, s] * fb[4, s] + WL[_IN + 8, s] * fb[5, s]
                px = WL[_A, s]
                py = WL[_A + 1, s]
                pz = WL[_A + 2, s]
                WL[_PA, s] -= nr0 + py * fr2 - pz * fr1
                WL[_PA + 1, s] -= nr1 + pz * fr0 - px * fr2
                WL[_PA + 2, s] -= nr2 + px * fr1 - py * fr0
                WL[_PA + 3, s] -= fr0
                WL[_PA + 4, s] -= fr1
                WL[_PA + 5, s] -= fr2
    # backward pass
    for i in range(nl - 1, 0, -1):
        Wi = WB[i]
        Wl = WB[I[i, 0]]
        for r in range(6):
            k0 = _IA + (6 * r if r <= 0 else r)
            k1 = _IA + (6 * r + 1 if r <= 1 else 6 + r)
            k2 = _IA + (6 * r + 2 if r <= 2 else 12 + r)
            k3 = _IA + (6 * r + 3 if r <= 3 else 18 + r)
            k4 = _IA + (6 * r + 4 if r <= 4 else 24 + r)
            k5 = _IA + 6 * r + 5
            for s in range(BL):
                Wi[_U + r, s] = (Wi[k0, s] * Wi[_S, s] + Wi[k1, s] * Wi[_S + 1, s] + Wi[k2, s] * Wi[_S + 2, s]
                                 + Wi[k3, s] * Wi[_S + 3, s] + Wi[k4, s] * Wi[_S + 4, s] + Wi[k5, s] * Wi[_S + 5, s])
        for s in range(BL):
            D = 0.0
            sp = 0.0
            uc = 0.0
            for k in range(6):
                D += Wi[_S + k, s] * Wi[_U + k, s]
                sp += Wi[_S + k, s] * Wi[_PA + k, s]
                uc += Wi[_U + k, s] * Wi[_C + k, s]
            Dinv = 1.0 / D
            u = TAUB[5 + i, s] - sp
            Wi[_DI, s] = Dinv
            Wi[_UU, s] = u
            Wi[_G, s] = (u - uc) * Dinv
        for r in range(6):
            k0 = _IA + (6 * r if r <= 0 else r)
            k1 = _IA + (6 * r + 1 if r <= 1 else 6 + r)
            k2 = _IA + (6 * r + 2 if r <= 2 else 12 + r)
            k3 = _IA + (6 * r + 3 if r <= 3 else 18 + r)
            k4 = _IA + (6 * r + 4 if r <= 4 else 24 + r)
            k5 = _IA + 6 * r + 5
            for s in range(BL):
                Wl[_PA + r, s] += (Wi[_PA + r, s] + Wi[_U + r, s] * Wi[_G, s]
                                   + Wi[k0, s] * Wi[_C, s] + Wi[k1, s] * Wi[_C + 1, s] + Wi[k2, s] * Wi[_C + 2, s]
                                   + Wi[k3, s] * Wi[_C + 3, s] + Wi[k4, s] * Wi[_C + 4, s] + Wi[k5, s] * Wi[_C + 5, s])
        for r in range(6):
            for s in range(BL):
                Wi[_UD + r, s] = Wi[_U + r, s] * Wi[_DI, s]
            for c in range(r, 6):
                kk = _IA + 6 * r + c
                for s in range(BL):
                    Wl[kk, s] += Wi[kk, s] - Wi[_UD + r, s] * Wi[_U + c, s]
    # root: Cholesky of the 6x6 articulated inertia (upper triangle = L^T), per state
    W0 = WB[0]
    for k in range(3):
        for s in range(BL):
            W0[_A + k, s] = TAUB[3 + k, s] - W0[_PA + k, s]
            W0[_A + 3 + k, s] = TAUB[k, s] - W0[_PA + 3 + k, s]
    for j in range(6):
        jj = _IA + 7 * j
        for k in range(j):
            kj = _IA + 6 * k + j
            for s in range(BL):
                W0[jj, s] -= W0[kj, s] * W0[kj, s]
        for s in range(BL):
            W0[jj, s] = math.sqrt(W0[jj, s])
        for r in range(j + 1, 6):
            jr = _IA + 6 * j + r
            for k in range(j):
                for s in range(BL):
                    W0[jr, s] -= W0[_IA + 6 * k + r, s] * W0[_IA + 6 * k + j, s]
            for s in range(BL):
                W0[jr, s] /= W0[jj, s]
    for r in range(6):
        for k in range(r):
            for s in range(BL):
                W0[_A + r, s] -= W0[_IA + 6 * k + r, s] * W0[_A + k, s]
        for s in range(BL):
            W0[_A + r, s] /= W0[_IA + 7 * r, s]
    for r in range(5, -1, -1):
        for k in range(r + 1, 6):
            for s in range(BL):
                W0[_A + r, s] -= W0[_IA + 6 * r + k, s] * W0[_A + k, s]
        for s in range(BL):
            W0[_A + r, s] /= W0[_IA + 7 * r, s]
    for k in range(3):
        for s in range(BL):
            OUTB[k, s] = W0[_A + 3 + k, s]
            OUTB[3 + k, s] = W0[_A + k, s]
    # forward pass
    for i in range(1, nl):
        Wi = WB[i]
        Wl = WB[I[i, 0]]
        for s in range(BL):
            ua = 0.0
            for k in range(6):
                ua += Wi[_U + k, s] * (Wl[_A + k, s] + Wi[_C + k, s])
            qdd = (Wi[_UU, s] - ua) * Wi[_DI, s]
            OUTB[5 + i, s] = qdd
            for k in range(6):
                Wi[_A + k, s] = Wl[_A + k, s] + Wi[_C + k, s] + Wi[_S + k, s] * qdd


@nb.njit(nogil=True, **_JIT)
def _aba_batch_blocks(I, F, Q, V, TAU, FEXT, has_fext, OUT, blk_lo, blk_hi):
    """Forward dynamics of the states in blocks [blk_lo, blk_hi) of _BL states each (SoA, SIMD).
    Releases the GIL, so that several threads can run disjoint block ranges."""
    B = Q.shape[0]
    nv = V.shape[1]
    nl = nv - 5
    nf = nl - 1
    nbod = FEXT.shape[1]
    BL = _BL
    WB = np.zeros((nl, _NW, BL))
    TH = np.zeros((max(nf, 1), BL))
    CS = np.zeros((max(nf, 1), BL))
    SN = np.zeros((max(nf, 1), BL))
    VB = np.zeros((nv, BL))
    TB = np.zeros((nv, BL))
    FB = np.zeros((nbod, 6, BL))
    OB = np.zeros((nv, BL))
    for blk in range(blk_lo, blk_hi):
        b0 = blk * BL
        n = min(BL, B - b0)
        for s in range(BL):
            src = b0 + (s if s < n else 0)  # pad a partial block with its first state
            for k in range(nf):
                TH[k, s] = Q[src, 7 + k]
            for k in range(nv):
                VB[k, s] = V[src, k]
                TB[k, s] = TAU[src, k]
            if has_fext:
                for b in range(nbod):
                    for k in range(6):
                        FB[b, k, s] = FEXT[src, b, k]
        _aba_block(I, F, TH, VB, TB, FB, has_fext, WB, CS, SN, OB)
        for s in range(n):
            for k in range(nv):
                OUT[b0 + s, k] = OB[k, s]


_POOL = None
_POOL_LOCK = threading.Lock()


def _thread_pool(n):
    """A lazily created pool of worker threads (idle workers block; they do not spin)."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is None or _POOL._max_workers < n:
            old = _POOL
            _POOL = ThreadPoolExecutor(max_workers=n, thread_name_prefix="sadacs-rigid")
            if old is not None:
                old.shutdown(wait=False)
        return _POOL


def forward_dynamics_batch(tree, Q, V, TAU, F_EXT=None, n_threads=None) -> np.ndarray:
    """Forward dynamics of B independent states: Q (B, nq), V (B, nv), TAU (B, nv) [, F_EXT
    (B, nb, 6)] -> (B, nv).

    The states are processed in blocks of ``_BL`` (32) in structure-of-arrays layout so that the
    ABA vectorises across states (SIMD, including a polynomial sincos, since libm calls do not
    vectorise).  The compiled block loop releases the GIL; the blocks are split among
    ``n_threads`` threads (default ``os.cpu_count()``, at most one per 4 blocks): this thread
    plus a small pool of worker threads.  A thread pool is used rather than numba ``prange``
    because the OpenMP layer's spin-waiting workers slow down everything else in the process
    (e.g. the single-threaded integrator) on a loaded machine; idle pool threads just block.
    Same results as :func:`forward_dynamics` to round-off."""
    pt = compile_tree(tree)
    Q, V, TAU = _f64(Q), _f64(V), _f64(TAU)
    B = Q.shape[0]
    if Q.shape != (B, pt.nq) or V.shape != (B, pt.nv) or TAU.shape != (B, pt.nv):
        raise ValueError(f"Q, V, TAU must be (B, {pt.nq}), (B, {pt.nv}), (B, {pt.nv})")
    if F_EXT is None:
        FX, has = pt.zero_fext[None], False
    else:
        FX, has = _f64(F_EXT), True
        if FX.shape != (B, pt.nb, 6):
            raise ValueError(f"F_EXT must be (B, {pt.nb}, 6)")
    out = np.empty((B, pt.nv))
    nblk = (B + _BL - 1) // _BL
    nt = (os.cpu_count() or 1) if n_threads is None else int(n_threads)
    nt = max(1, min(nt, nblk // _MIN_BLOCKS_PER_THREAD))
    if nt == 1:
        _aba_batch_blocks(pt.I, pt.F, Q, V, TAU, FX, has, out, 0, nblk)
        return out
    bounds = [(c * nblk // nt, (c + 1) * nblk // nt) for c in range(nt)]
    pool = _thread_pool(nt - 1)
    futs = [pool.submit(_aba_batch_blocks, pt.I, pt.F, Q, V, TAU, FX, has, out, lo, hi) for lo, hi in bounds[1:]]
    _aba_batch_blocks(pt.I, pt.F, Q, V, TAU, FX, has, out, *bounds[0])  # this thread takes chunk 0
    for f in futs:
        f.result()
    return out


# compiled in: the packed model's column constants (numba's cache checks
# this file only)
_stamp_dependencies(__name__, globals(), ("sadacs.rigid.model",))
