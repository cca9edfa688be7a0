"""Linear models for control design: ``sadacs linearize``.

The SADACS decomposition at the initial configuration, as one state-space model. With the
rigid motions ``R`` (6 free-floating + one per free gimbal axis, coordinates ``y``: root
translation and small rotation at the root origin, root frame, then the free Euler angles) and
the retained flexible modes ``S`` (coordinates ``eta``), the merged structural model
``M x'' + C x' + K x = B u`` becomes, with ``x = R y + S eta``,

    [R^T M R   0] [y''  ]   [R^T C R  R^T C S        ] [y'  ]   [R^T K R  R^T K S] [y  ]   [R^T B]
    [0         I] [eta''] + [S^T C R  2 zeta Omega   ] [eta'] + [S^T K R  Omega^2] [eta] = [S^T B] u

(``R^T M R`` is the rigid solver's mass matrix at rest; C and K are the gimbal dampers and
springs, the flexible part of the dampers by its diagonal as in the time loop). Outputs are the
scenario's channels, linearised: ``C_out (R y + S eta) + D u`` with the residual feedthrough
``D = C_out G_res B`` of the truncated modes (eq 23) on displacement-like outputs; without it,
as the paper warns, the transfer-function zeros move. Sensor ``rot`` and ``pos`` outputs are
deviations from the initial values, in N. ``body.<b>.attitude`` is not linearised.

Inputs: the free gimbal torques (``hinge.<h>.torque<k>``), the root torques
(``body.<root>.torque.x|y|z``, root frame) and each open-loop load by name (``load.<name>``,
unit profile). The linearisation is about the initial configuration *at rest*: initial rates
are ignored (velocity-product terms vanish at rest).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import rigid as rb
from .simulate import Simulator


@dataclass
class LinearModel:
    """x' = A x + B u, y = C x + D u. State [y (n_r), eta (r), y' , eta']."""
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    inputs: list[str]
    outputs: list[str]

    M2: np.ndarray | None = None   # second-order form (mass, damping, stiffness) for exact poles
    C2: np.ndarray | None = None
    K2: np.ndarray | None = None

    def poles(self) -> np.ndarray:
        """Eigenvalues of A (rad/s). Coordinates without stiffness or damping (free-floating
        motions, free unsprung axes) give exact double poles at 0; they are deflated (Schur
        complement of the mass) before the eigensolution, which a defective A would otherwise
        scatter by ~sqrt(eps)."""
        if self.M2 is None:
            return np.linalg.eigvals(self.A)
        M, C, K = self.M2, self.C2, self.K2
        free = np.flatnonzero(~(np.any(K != 0, axis=1) | np.any(C != 0, axis=1)))
        rest = np.setdiff1d(np.arange(M.shape[0]), free)
        if len(free):
            Mr = M[np.ix_(rest, rest)] - M[np.ix_(rest, free)] @ np.linalg.solve(M[np.ix_(free, free)], M[np.ix_(free, rest)])
        else:
            Mr = M
        Kr, Cr = K[np.ix_(rest, rest)], C[np.ix_(rest, rest)]
        n = len(rest)
        Mi = np.linalg.inv(Mr)
        Ar = np.block([[np.zeros((n, n)), np.eye(n)], [-Mi @ Kr, -Mi @ Cr]])
        return np.concatenate([np.zeros(2 * len(free), complex), np.linalg.eigvals(Ar)])

    def zeros(self, i: int, j: int, tol: float | None = None) -> np.ndarray:
        """Transmission zeros of input j -> output i (rad/s), of the minimal realisation (the
        rigid motions this input does not excite or this output does not see are removed first,
        so they do not appear as spurious zeros at the origin)."""
        import control
        sys = control.ss(self.A, self.B[:, [j]], self.C[[i]], self.D[[i]][:, [j]])
        try:
            sys = control.minreal(sys, tol=tol, verbose=False)
        except Exception:
            pass
        return np.asarray(control.zeros(sys))

    def to_control(self):
        import control
        return control.ss(self.A, self.B, self.C, self.D, inputs=self.inputs, outputs=self.outputs)


def linearize(sim: Simulator) -> LinearModel:
    s, sc = sim.system, sim.sc
    nf = s.n_free
    fb = sim.fb
    q0 = sim.q0
    Mrb = rb.mass_matrix(sim.packed, q0)
    n_r = 6 + nf
    # input columns of the simulator's input vector u
    in_cols, in_names = [], []
    for i, (h, a) in enumerate(s.free_axes):
        e = np.zeros(sim.n_in)
        e[i] = 1.0
        in_cols.append(e)
        in_names.append(f"hinge.{s.hinges[h].name}.torque{a + 1}")
    root = sc.bodies[s.order[0]].name
    for k, ax in enumerate("xyz"):
        e = np.zeros(sim.n_in)
        e[sim.i_root + 3 + k] = 1.0
        in_cols.append(e)
        in_names.append(f"body.{root}.torque.{ax}")
    for n, (f, col) in enumerate(sim.open_terms[:len(sc.loads)]):
        in_cols.append(col.copy())
        in_names.append(f"load.{sc.loads[n].name or n}")
    U = np.array(in_cols).T                                   # (n_in, m)
    m = U.shape[1]

    if fb is not None:
        merged = fb.merged
        R = merged.rigid_basis
        S = fb.S
        r = fb.r
        Bx = sim._input_map(merged) @ U                       # (nx, m)
        Cx = sim._output_map(merged)                          # (n_out, nx)
        K = merged.K
        Cd = np.zeros_like(K)
        Cd[merged.theta_index, merged.theta_index] = sim.c_axis
        Kyy, Kye = R.T @ K @ R, R.T @ K @ S
        Cyy, Cye = R.T @ Cd @ R, R.T @ Cd @ S
        Kee = np.diag(fb.omega ** 2)
        Cee = np.diag(2.0 * fb.zeta * fb.omega)
        By, Be = R.T @ Bx, S.T @ Bx
        CR, CS = Cx @ R, Cx @ S
        Dx = fb.D @ U
    else:
        r = 0
        Kyy = np.zeros((n_r, n_r))
        Cyy = np.zeros((n_r, n_r))
        for i in range(nf):
            Kyy[6 + i, 6 + i] = sim.k_axis[i]
            Cyy[6 + i, 6 + i] = sim.c_axis[i]
        Kye = np.zeros((n_r, 0))
        Cye = np.zeros((n_r, 0))
        Kee = Cee = np.zeros((0, 0))
        # generalised forces of the inputs on the rigid coordinates (as the RB applies them)
        By = np.zeros((n_r, m))
        By[6:] = U[:nf]
        By[:6] = U[sim.i_root:sim.i_root + 6]
        if sim.wrench_pairs:
            fext = np.zeros((sim.packed.nb, 6))
            for j in range(m):
                sim.body_wrenches(U[:, j], fext)
                By[:, j] += -rb.rnea(sim.packed, q0, np.zeros(n_r), np.zeros(n_r), fext)
        Be = np.zeros((0, m))
        CR = CS = Dx = None
    # coordinates without springs/dampers carry no stiffness/damping at all: K R and C R vanish
    # there analytically; make it exact (rounding would scatter their double poles at 0)
    k_free = np.concatenate([np.zeros(6), sim.k_axis]) == 0
    c_free = np.concatenate([np.zeros(6), sim.c_axis]) == 0
    Kyy[k_free, :] = 0.0
    Kyy[:, k_free] = 0.0
    Kye[k_free, :] = 0.0
    Cyy[c_free, :] = 0.0
    Cyy[:, c_free] = 0.0
    Cye[c_free, :] = 0.0
    n = n_r + r
    Mt = np.zeros((n, n))
    Mt[:n_r, :n_r] = Mrb
    Mt[n_r:, n_r:] = np.eye(r)
    Kt = np.block([[Kyy, Kye], [Kye.T, Kee]])
    Ct = np.block([[Cyy, Cye], [Cye.T, Cee]])
    Bt = np.vstack([By, Be])
    Minv = np.linalg.inv(Mt)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ Kt, -Minv @ Ct]])
    B = np.vstack([np.zeros((n, m)), Minv @ Bt])

    # outputs
    out_rows, out_names, D_rows = [], [], []
    kin = rb.forward_kinematics(sim.packed, q0)

    def add(name, disp_row, rate=False, d_row=None):
        row = np.zeros(2 * n)
        if rate:
            row[n:] = disp_row
        else:
            row[:n] = disp_row
        out_rows.append(row)
        out_names.append(name)
        D_rows.append(np.zeros(m) if d_row is None or rate else d_row)

    for ch in sc.outputs.channels:
        p = ch.split(".")
        if p[0] == "hinge":
            h = s.hinge_index(p[1])
            kind, a = p[2][:-1], int(p[2][-1]) - 1
            i = s.hinges[h].free_index[a]
            if i < 0:
                add(ch, np.zeros(n), kind == "rate")
                continue
            row = np.zeros(n)
            row[6 + i] = 1.0
            if kind == "rigid":
                add(ch, row)
                continue
            if CS is not None:
                row[n_r:] = CS[i]
            add(ch, row, kind == "rate", None if Dx is None else Dx[i])
        elif p[0] == "sensor":
            if CR is None:       # rigid scene: sensors move rigidly with their body; disp is zero
                b = s.body_index(p[1])
                c = s.comps[b]
                kb = sim.pos[b]
                if p[3] == "disp":
                    for ax in "xyz":
                        add(f"{ch}.{ax}", np.zeros(n))
                    continue
                Tw = _body_twist_jacobian(sim, kb)          # (6, n_r): [v_origin, omega], body frame
                Rb = kin.R[kb]
                ps = c.sensor_points[c.sensor_index(p[2])]
                if p[3] == "pos":
                    blk = Rb @ (Tw[:3] + np.cross(Tw[3:].T, ps).T)
                else:
                    blk = Rb @ Tw[3:]
                for k, ax in enumerate("xyz"):
                    row = np.zeros(n)
                    row[:n_r] = blk[k]
                    add(f"{ch}.{ax}", row)
                continue
            b = s.body_index(p[1])
            Rb = kin.R[sim.pos[b]]
            key = (p[1], p[2])
            if p[3] == "disp":
                r0 = sim.disp_rows[key]
                for k, ax in enumerate("xyz"):
                    row = np.concatenate([CR[r0 + k], CS[r0 + k]])
                    add(f"{ch}.{ax}", row, d_row=Dx[r0 + k])
            else:
                r0 = sim.sensor_rows[key] + (0 if p[3] == "pos" else 3)
                blk = np.hstack([CR[r0:r0 + 3], CS[r0:r0 + 3]])
                dblk = Dx[r0:r0 + 3]
                for k, ax in enumerate("xyz"):
                    add(f"{ch}.{ax}", Rb[k] @ blk, d_row=Rb[k] @ dblk)
        elif p[0] == "body" and p[2] == "rate":
            kb = sim.pos[s.body_index(p[1])]
            for k, ax in enumerate("xyz"):
                # body angular velocity = rigid part (finite-difference-free: from the rigid
                # Jacobian) plus the flexible rotation rate of the body's reference frame
                row = np.zeros(n)
                row[:n_r] = _body_twist_jacobian(sim, kb)[3 + k]
                add(f"{ch}.{ax}", row, rate=True)
    C = np.array(out_rows).reshape(-1, 2 * n)
    D = np.array(D_rows).reshape(-1, m)
    return LinearModel(A, B, C, D, in_names, out_names, Mt, Ct, Kt)


def _body_twist_jacobian(sim: Simulator, kb: int) -> np.ndarray:
    """(6, 6 + n_free): body kb's twist [origin velocity, angular velocity] (body frame) per unit
    generalised velocity, at the initial configuration."""
    n_r = sim.packed.nv
    J = np.zeros((6, n_r))
    for j in range(n_r):
        v = np.zeros(n_r)
        v[j] = 1.0
        J[:, j] = rb.forward_kinematics(sim.packed, sim.q0, v).twist[kb]
    return J


def linearize_json(sim: Simulator, lm: LinearModel) -> dict:
    poles = lm.poles()
    zeros = {}
    for j, iname in enumerate(lm.inputs):
        for i, oname in enumerate(lm.outputs):
            if not np.any(lm.C[i]) and not np.any(lm.D[i, j]):
                continue
            z = lm.zeros(i, j)
            zeros[f"{iname} -> {oname}"] = [[float(x.real), float(x.imag)] for x in sorted(z, key=lambda c: (abs(c), c.imag))]
    return {"poles": [[float(p.real), float(p.imag)] for p in sorted(poles, key=lambda c: (abs(c), c.imag))],
            "inputs": lm.inputs, "outputs": lm.outputs, "D": lm.D.tolist(), "zeros": zeros,
            "states": int(lm.A.shape[0])}
