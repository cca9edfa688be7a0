"""The compiled sample loop: the per-sample work of :meth:`sadacs.simulate.Simulator.run` in one
numba call between segment boundaries.

One call advances the sampled-data frame of ``simulate`` (paper fig. 4) sample after sample:

1. total motion at the sample (FB outputs ``y = Cm eta + D u_prev``, ``y_dot = Cm eta_dot +
   D u_rate``, u_prev and u_rate the input and its slope just before the sample),
   recorded for every requested channel (rigid forward kinematics plus the flexible part);
2. the run-time monitor (gimbal lock, elastic deflection), the momentum/energy bounds of a
   scene without external loads and the envelope indicators;
3. the sampled controllers (``gimbal_pd``, ``attitude_pd``) on the total motion, held (ZOH);
4. ``rigid_substeps`` RKMK4 steps of the rigid tree with the tabulated open-loop inputs at
   the stage times, the held torques and the flexible part of the spring/damper torques;
5. the exact FOH step of the retained modes;
6. the finiteness check and the mode-update test.

It returns to Python at the first of: the end of the segment it was given (the end of the
input table, the next step with a load breakpoint inside, the end of the run), a mode update
being due, or a failure; Python then does what only it does (tabulating loads, splitting
steps at breakpoints, re-merging, wording the failure). The arithmetic is the Python loop's
(``Simulator.run(loop="python")``), in the same order, so both give the same history to
rounding (``tests/test_loop.py``).

Record kinds (``rec_kind``): 0 hinge angle, 1 rigid hinge angle, 2 hinge rate, 3 body
attitude, 4 body rate, 5 sensor elastic displacement, 6 sensor position, 7 sensor rotation.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from .jitcache import stamp_dependencies as _stamp_dependencies

from .inertial import _fields_into
from .rigid.kernels import _energy_momentum_from_kin, _fk_from_kin, _kin, _step_core
from .rigid.so3 import _quat_to_R, quat_of, rotvec_of_composition

#: return codes of :func:`run_samples`
DONE, UPDATE, MONITOR, MOMENTUM, NONFINITE = 0, 1, 2, 3, 4

_JIT = dict(cache=True, error_model="numpy")


@nb.njit(inline="always", **_JIT)
def _outputs(has_fb, Cm, D, eta, etad, u_prev, u_rate, y, yd, ydm):
    """y = Cm eta + D u_prev, yd = Cm etad + D u_rate (eq 23 and its rate), ydm = Cm etad
    (zero without a FB)."""
    n_out = y.shape[0]
    if not has_fb:
        for i in range(n_out):
            y[i] = 0.0
            yd[i] = 0.0
            ydm[i] = 0.0
        return
    r = eta.shape[0]
    n_in = u_prev.shape[0]
    for i in range(n_out):
        s = 0.0
        sd = 0.0
        for j in range(r):
            s += Cm[i, j] * eta[j]
            sd += Cm[i, j] * etad[j]
        s2 = 0.0
        sd2 = 0.0
        for j in range(n_in):
            s2 += D[i, j] * u_prev[j]
            sd2 += D[i, j] * u_rate[j]
        y[i] = s + s2
        yd[i] = sd + sd2
        ydm[i] = sd


@nb.njit(inline="always", **_JIT)
def _drift(now, ref, o, m, ke_max, floor):
    """|now - ref[o:o+3]| over the momentum scale max(|ref|, sqrt(2 KE_max m), floor)."""
    nref = 0.0
    dn = 0.0
    for i in range(3):
        nref += ref[o + i] ** 2
        dn += (now[i] - ref[o + i]) ** 2
    return math.sqrt(dn) / max(math.sqrt(nref), math.sqrt(2.0 * ke_max * m), floor, 1e-300)


@nb.njit(inline="always", **_JIT)
def _record(I, F, W, q, v, y, yd, needs_kin, Rk, pk, tw, rec_kind, rec_col, rec_idx, rec_r0, rec_pt,
            rec_extra, row, tmp):
    """One output row from the rigid state and the FB outputs (Simulator._record); W holds the
    kinematics of (q, v) if ``needs_kin``."""
    if needs_kin:
        _fk_from_kin(I, F, q, True, W, I.shape[0] - Rk.shape[0], Rk, pk, tw)
    for c in range(rec_kind.shape[0]):
        kind = rec_kind[c]
        col = rec_col[c]
        idx = rec_idx[c]
        if kind == 0:
            row[col] = q[7 + idx] + y[idx] if idx >= 0 else rec_extra[c]
        elif kind == 1:
            row[col] = q[7 + idx] if idx >= 0 else rec_extra[c]
        elif kind == 2:
            row[col] = v[6 + idx] + yd[idx] if idx >= 0 else 0.0
        elif kind == 3:
            quat_of(Rk[idx], row[col:col + 4])
        elif kind == 4:
            for i in range(3):
                row[col + i] = tw[idx, 3 + i]
        elif kind == 5:
            r0 = rec_r0[c]
            for i in range(3):
                row[col + i] = 0.0 if r0 < 0 else y[r0 + i]
        elif kind == 6:
            r0 = rec_r0[c]
            for i in range(3):
                tmp[i] = rec_pt[c, i] + y[r0 + i]
            for i in range(3):
                row[col + i] = pk[idx, i] + (Rk[idx, i, 0] * tmp[0] + Rk[idx, i, 1] * tmp[1] + Rk[idx, i, 2] * tmp[2])
        else:
            r0 = rec_r0[c]
            rotvec_of_composition(Rk[idx], y[r0 + 3:r0 + 6], row[col:col + 3])


@nb.njit(**_JIT)
def _vibration_share(has_fb, Bm, u, eta, etad, w2) -> float:
    """The share of the retained modes' motion that is free vibration: with the quasi-static
    response ``eta_s = Bm u / omega^2`` to the input ``u``, sqrt(E_d / (E_d + E_s)) for the
    energies E_d = sum(omega^2 (eta - eta_s)^2 + etad^2) and E_s = sum(omega^2 eta_s^2); 0 for
    no motion or no FB."""
    if not has_fb:
        return 0.0
    ed = 0.0
    es = 0.0
    for m in range(eta.shape[0]):
        if w2[m] <= 0.0:
            continue
        f = 0.0
        for i in range(u.shape[0]):
            f += Bm[m, i] * u[i]
        qs = f / w2[m]
        d = eta[m] - qs
        ed += w2[m] * d * d + etad[m] * etad[m]
        es += w2[m] * qs * qs
    if ed + es <= 0.0:
        return 0.0
    return math.sqrt(ed / (ed + es))


@nb.njit(**_JIT)
def run_samples(k_first, k_stop, N, h, nsub, times,
                I, F, W, Z, q, v,
                U3, k0, nf, ir, wr_kb, wr_p, wr_c0,
                has_fb, a11, a12, a21, a22, g0x, g1x, g0v, g1v, Bm, Cm, D, eta, etad, u_prev, u_rate,
                passive, k_axis, c_axis,
                gp_i, gp_kp, gp_kd, gp_ref0, gp_ang, gp_rate,
                at_kp, at_kd, at_RcT, root_rows, has_ctrl,
                needs_kin, rec_kind, rec_col, rec_idx, rec_r0, rec_pt, rec_extra, out,
                lock_mid, lock_fixed, lock_proper, lock_measure, disp_r0, disp_lim,
                has_mom, mom_every, mom_ref, mom_state, mom_tol, energy_growth,
                updates_enabled, merge_free, thr,
                env_on, P_env, env, inl_rows, inl_c0, env_w2):
    """Samples k_first .. k_stop - 1 (sample N only records). Mutates q, v, eta, etad, u_prev,
    u_rate, out, mom_state ([ke_max, gimbal-torque impulse]), env ([rate_max, flexrot_max, the
    integral of rate^2 x vibration share dt]). Returns (code, k, steps done): the code says why it
    returned (module constants) and k at which sample. ``inl_rows``: the rigid
    rows of the bodies whose velocity-product fields are FB inputs from column ``inl_c0``
    (:mod:`sadacs.inertial`; empty: none)."""
    nv = v.shape[0]
    nw = wr_p.shape[0]
    n_in = u_prev.shape[0]
    n_out = Cm.shape[0]
    r = eta.shape[0]
    nbod = I.shape[0] - (nf + 1)          # I: link rows (1 + nf), then body rows
    y = np.empty(n_out)
    yd = np.empty(n_out)
    ydm = np.empty(n_out)
    Rk = np.empty((nbod, 3, 3))
    pk = np.empty((nbod, 3))
    tw = np.empty((nbod, 6))
    qn = np.empty(q.shape[0])
    vn = np.empty(nv)
    taus = np.zeros((3, nv))
    fext = np.zeros((3, nbod, 6))
    has_fext = nw > 0
    U = np.empty((3, n_in))
    u_ctrl = np.zeros(n_in)
    u_a = np.empty(n_in)
    u_b = np.empty(n_in)
    sp_a = np.zeros(n_in)
    sp_b = np.zeros(n_in)
    f0 = np.empty(r)
    f1 = np.empty(r)
    eta_n = np.empty(r)
    etad_n = np.empty(r)
    y_f = np.empty(nf)
    yd_f = np.empty(nf)
    Rq = np.empty((3, 3))
    A = np.empty((3, 3))
    err = np.empty(3)
    emo = np.empty(8)
    tau3 = np.empty(3)
    tmp = np.empty(3)
    p = np.empty(3)
    L = np.empty(3)
    hs = h / nsub
    steps = 0
    inl_on = has_fb and inl_rows.shape[0] > 0
    n_inl = 12 * inl_rows.shape[0]
    w_a = np.zeros(n_inl)
    w_b = np.zeros(n_inl)
    avp = np.empty((nf + 1, 6))
    Rb = np.empty((3, 3))
    pb = np.empty(3)
    wb = np.empty(3)
    kin_fresh = False          # W holds the kinematics (and w_a the fields) of the current state
    for k in range(k_first, k_stop):
        # 1. total motion, recorded
        _outputs(has_fb, Cm, D, eta, etad, u_prev, u_rate, y, yd, ydm)
        # the link kinematics of (q, v), computed once for the record, the momentum check and
        # the first stage of the rigid step (W holds them until that stage's ABA)
        kin_ready = needs_kin or has_mom or inl_on
        if kin_ready and not kin_fresh:
            _kin(I, F, q[7:], v, W, nf + 1, True)
            if inl_on:
                _fields_into(I, F, W, nf + 1, inl_rows, avp, Rb, pb, wb, w_a, 0)
        kin_fresh = False
        _record(I, F, W, q, v, y, yd, needs_kin, Rk, pk, tw, rec_kind, rec_col, rec_idx, rec_r0, rec_pt,
                rec_extra, out[k], tmp)
        # 2. monitor
        for i in range(lock_mid.shape[0]):
            th2 = q[7 + lock_mid[i]] if lock_mid[i] >= 0 else lock_fixed[i]
            m = abs(math.sin(th2)) if lock_proper[i] else abs(math.cos(th2))
            if m < lock_measure:
                return MONITOR, k, steps
        for i in range(disp_r0.shape[0]):
            r0 = disp_r0[i]
            d = math.sqrt(y[r0] ** 2 + y[r0 + 1] ** 2 + y[r0 + 2] ** 2)
            if not d <= disp_lim[i]:
                return MONITOR, k, steps
        if has_mom:
            # the kinetic energy's maximum (the momentum scale) is followed at every sample
            _energy_momentum_from_kin(F, q[7:], W, nf + 1, emo)
            ke = emo[0]
            if ke > mom_state[0]:
                mom_state[0] = ke
        if has_mom and (k % mom_every == 0 or k == N):
            if not math.isnan(mom_ref[0]):          # passive: the energy may not grow
                if ke + emo[1] > mom_ref[0] * (1.0 + energy_growth) + 1e-300:
                    return MOMENTUM, k, steps
            _quat_to_R(q, Rq)
            # linear momentum p = R h_lin, angular L = R h_ang + r x p (N components)
            # linear momentum p = R h_lin, angular L = R h_ang + r x p (N components);
            # mom_ref = [E0 (nan unless passive), p0 (3), H0 (3), mass, inertia]
            for i in range(3):
                p[i] = Rq[i, 0] * emo[5] + Rq[i, 1] * emo[6] + Rq[i, 2] * emo[7]
                L[i] = Rq[i, 0] * emo[2] + Rq[i, 1] * emo[3] + Rq[i, 2] * emo[4]
            L[0] += q[1] * p[2] - q[2] * p[1]
            L[1] += q[2] * p[0] - q[0] * p[2]
            L[2] += q[0] * p[1] - q[1] * p[0]
            if _drift(L, mom_ref, 4, mom_ref[8], mom_state[0], mom_state[1]) > mom_tol or \
                    _drift(p, mom_ref, 1, mom_ref[7], mom_state[0],
                           mom_state[1] * math.sqrt(mom_ref[7] / max(mom_ref[8], 1e-300))) > mom_tol:
                return MOMENTUM, k, steps
        if env_on:
            spd = math.sqrt(v[3] * v[3] + v[4] * v[4] + v[5] * v[5])
            if nf:
                best = -1e300
                for i in range(P_env.shape[0]):
                    s = 0.0
                    for j in range(nf):
                        s += P_env[i, j] * abs(v[6 + j])
                    if s > best:
                        best = s
                spd += best
                fm = 0.0
                for j in range(nf):
                    if abs(y[j]) > fm:
                        fm = abs(y[j])
                if fm > env[1]:
                    env[1] = fm
            if spd > env[0]:
                env[0] = spd
            if k < N:
                # the rate held over the sample to come, weighted by the share of the retained
                # modes' motion that is free vibration (about the quasi-static response to the
                # current input, which the missing softening does not make drift in phase)
                env[2] += spd * spd * h * _vibration_share(has_fb, Bm, u_prev, eta, etad, env_w2)
        if k == N:
            return DONE, k, steps
        # 3. sampled controllers on the total motion
        j = k - k0
        for i in range(n_in):
            u_ctrl[i] = 0.0
        if has_ctrl:
            for c in range(gp_i.shape[0]):
                i = gp_i[c]
                ref = gp_ref0[c] + gp_ang[c, j]
                u_ctrl[i] += gp_kp[c] * (ref - (q[7 + i] + y[i])) + gp_kd[c] * (gp_rate[c, j] - (v[6 + i] + yd[i]))
            for c in range(at_kp.shape[0]):
                # R_root = R(q) exp(y_rot); err = log(R_c^T R_root)
                _quat_to_R(q, Rq)
                for a in range(3):
                    for b in range(3):
                        A[a, b] = at_RcT[c, a, 0] * Rq[0, b] + at_RcT[c, a, 1] * Rq[1, b] + at_RcT[c, a, 2] * Rq[2, b]
                rotvec_of_composition(A, y[root_rows + 3:root_rows + 6], err)
                for a in range(3):
                    u_ctrl[ir + 3 + a] += -at_kp[c] * err[a] - at_kd[c] * (v[3 + a] + yd[root_rows + 3 + a])
        if passive:
            for i in range(nf):
                y_f[i] = y[i]
                yd_f[i] = ydm[i]          # (not the residual's rate: see Simulator.run)
                sp_a[i] = -k_axis[i] * q[7 + i] - c_axis[i] * v[6 + i]
        # 4. rigid tree
        for s in range(nsub):
            for st in range(3):
                for i in range(n_in):
                    U[st, i] = U3[j, s, st, i] + u_ctrl[i]
            if passive:
                tau3[0] = s * hs
                tau3[1] = s * hs + 0.5 * hs
                tau3[2] = s * hs + hs
                for st in range(3):
                    for i in range(nf):
                        U[st, i] = U3[j, s, st, i] + (u_ctrl[i] + (-k_axis[i] * (y_f[i] + tau3[st] * yd_f[i])
                                                                   - c_axis[i] * yd_f[i]))
            for st in range(3):
                for i in range(nf):
                    taus[st, 6 + i] = U[st, i]
                for i in range(6):
                    taus[st, i] = U[st, ir + i]
            if has_mom and nf:
                # internal momentum exchanged by the gimbal torques (Simpson over the stage loads):
                # a floor of the angular-momentum scale for motions between samples
                imp = 0.0
                for i in range(nf):
                    imp += abs(U[0, i]) + 4.0 * abs(U[1, i]) + abs(U[2, i])
                mom_state[1] += hs * imp / 6.0
            if has_fext:
                for st in range(3):
                    for b in range(nbod):
                        for i in range(6):
                            fext[st, b, i] = 0.0
                    for jj in range(nw):
                        kb = wr_kb[jj]
                        c0 = wr_c0[jj]
                        Fx = U[st, c0]
                        Fy = U[st, c0 + 1]
                        Fz = U[st, c0 + 2]
                        px = wr_p[jj, 0]
                        py = wr_p[jj, 1]
                        pz = wr_p[jj, 2]
                        fext[st, kb, 0] += Fx
                        fext[st, kb, 1] += Fy
                        fext[st, kb, 2] += Fz
                        fext[st, kb, 3] += U[st, c0 + 3] + (py * Fz - pz * Fy)
                        fext[st, kb, 4] += U[st, c0 + 4] + (pz * Fx - px * Fz)
                        fext[st, kb, 5] += U[st, c0 + 5] + (px * Fy - py * Fx)
            # the flags passed as constants: numba then compiles the step for each case and drops
            # the dead branches (~20 % of a hub-plate step)
            if has_fext:
                _step_core(I, F, q, v, hs, taus, fext, True, W, Z, qn, vn, kin_ready and s == 0)
            elif kin_ready and s == 0:
                _step_core(I, F, q, v, hs, taus, fext, False, W, Z, qn, vn, True)
            else:
                _step_core(I, F, q, v, hs, taus, fext, False, W, Z, qn, vn, False)
            for i in range(q.shape[0]):
                q[i] = qn[i]
            for i in range(nv):
                v[i] = vn[i]
        if inl_on:
            # the fields at the step's end (the next sample's: kept for it)
            _kin(I, F, q[7:], v, W, nf + 1, True)
            _fields_into(I, F, W, nf + 1, inl_rows, avp, Rb, pb, wb, w_b, 0)
            kin_fresh = True
        # 5. retained modes, exact FOH
        if has_fb:
            for i in range(n_in):
                u_a[i] = U3[j, 0, 0, i] + u_ctrl[i]
                u_b[i] = U3[j, nsub - 1, 2, i] + u_ctrl[i]
            for i in range(n_inl):
                u_a[inl_c0 + i] += w_a[i]
                u_b[inl_c0 + i] += w_b[i]
                w_a[i] = w_b[i]
            if passive:
                for i in range(nf):
                    sp_b[i] = -k_axis[i] * q[7 + i] - c_axis[i] * v[6 + i]
                for i in range(n_in):
                    u_a[i] = u_a[i] + sp_a[i]
                    u_b[i] = u_b[i] + sp_b[i]
            for m in range(r):
                s0 = 0.0
                s1 = 0.0
                for i in range(n_in):
                    s0 += Bm[m, i] * u_a[i]
                    s1 += Bm[m, i] * u_b[i]
                f0[m] = s0
                f1[m] = s1
            for m in range(r):
                eta_n[m] = a11[m] * eta[m] + a12[m] * etad[m] + g0x[m] * f0[m] + g1x[m] * f1[m]
                etad_n[m] = a21[m] * eta[m] + a22[m] * etad[m] + g0v[m] * f0[m] + g1v[m] * f1[m]
            for m in range(r):
                eta[m] = eta_n[m]
                etad[m] = etad_n[m]
            for i in range(n_in):
                u_prev[i] = u_b[i]
                u_rate[i] = (u_b[i] - u_a[i]) / h
        steps += 1
        # 6. finite? mode update due?
        tot = q[3]
        for i in range(nf):
            tot += q[7 + i]
        for i in range(nv):
            tot += v[i]
        if has_fb:
            for m in range(r):
                tot += eta[m]
        if not math.isfinite(tot):
            return NONFINITE, k, steps
        if has_fb and updates_enabled:
            dmax = 0.0
            for i in range(nf):
                d = abs(q[7 + i] - merge_free[i])
                if d > dmax:
                    dmax = d
            if dmax > thr:
                return UPDATE, k, steps
    return DONE, k_stop, steps


# the compiled loop compiles in the rigid kernels, the SO(3) helpers and the inertial fields: an
# edit of those alone must recompile it (numba's cache checks this file only)
_stamp_dependencies(__name__, globals(), ("sadacs.rigid.kernels", "sadacs.rigid.so3", "sadacs.rigid.model",
                                          "sadacs.inertial"))
