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
as the paper warns, the transfer-function zeros move. Every requested channel is an output:

- ``hinge.<h>.angle<k>`` (rigid + flexible), ``hinge.<h>.rigid<k>`` (the rigid part ``y``
  alone), ``hinge.<h>.rate<k>``; a locked axis gives an identically zero row.
- ``sensor.<b>.<s>.disp.x|y|z``: elastic displacement relative to body b's reference frame.
  Rigid motions give none, analytically (the row's rigid part ``C_out R`` is set to exactly 0,
  as ``K R`` is; numerically it is ~1e-7 of the flexible part and would put spurious zero pairs
  next to the rigid poles at the origin).
- ``sensor.<b>.<s>.pos|rot.x|y|z``: deviations from the initial values, in N.
- ``body.<b>.attitude.x|y|z``: the attitude quaternion linearised. Its three outputs are the
  small rotation vector ``dtheta`` (rad, N frame) of body b's rigid attitude from its initial
  value, ``R(t) = exp([dtheta x]) R(0)``: not quaternion components (at ``R(0) = I`` the
  quaternion's x, y, z are ``dtheta / 2``).
- ``body.<b>.rate.x|y|z``: rigid angular velocity, body frame.

Inputs: the free gimbal torques (``hinge.<h>.torque<k>``), the root torques
(``body.<root>.torque.x|y|z``, root frame) and each open-loop load by name (``load.<name>``,
unit profile). The linearisation is about the initial configuration *at rest*: initial rates
are ignored (velocity-product terms vanish at rest).

Transfer functions, honestly measured (:meth:`LinearModel.pair`). Each input j -> output i
transfer function is written exactly as partial fractions of the model,

    G_ij(s) = D_ij + g2/s^2 + g1/s + sum_k r_k / (s - p_k)      (+ complex conjugates)

(``g2, g1``: the free rigid motions, deflated exactly as in :meth:`LinearModel.poles`; ``p_k``:
the poles of the rest, repeated poles merged). Sizes are measured without units by
Cauchy-Schwarz in the mass metric: with ``|c|`` and ``|b|`` the ``M^-1`` norms of the output
row and the input column in the merged coordinates (so truncated modes count too; rows that
have no merged form, such as ``rigid<k>``, ``attitude`` and ``rate``, in the model's own),
``|G(s)| |s|^2 <= |c| |b|`` for a displacement-like output (``|s|`` for a rate). A term's
size is ``|term(s)| |s|^p / (|c| |b|)`` at ``s = w e^{i pi/4}`` (45 deg off the imaginary
axis, so undamped poles give finite values), ``w`` = its pole's frequency (``w1``, the lowest
flexible frequency, for the origin; the top of the band for D); a pair's *gain* is the largest
such value of the whole ``G_ij`` over a log band ``w1/10 .. 2 w_max`` (it is <= ~1).

- **No signal** (:data:`NOISE_FLOOR` = 2e-7): a pair whose gain is below the floor, or whose
  output row (input column) is below the floor times the largest of its output kind (of all
  inputs), carries only rounding: it is listed under ``no_signal`` and gets no zeros. The floor
  is set from the library (every scenario, ci and full meshes): physically zero pairs (by
  symmetry) measure 1e-21 .. 6.5e-8 (mode shapes of a stiff FE model are good to ~eps cond(K);
  near-repeated modes mix at ~1e-8), physical ones 3.5e-7 and up (the smallest: torques on
  ``spin-up-beam``'s 1e9 kg m^2 base, and a roll torque seen in-plane at the far end of
  ``paper-chain4``). A floor relative to "the largest pair of the same output kind" would not
  separate them: that base's physical pairs are 4e-7 of the hub torque's.
- **Minimal realisation**: terms of a signal pair below the same floor are uncontrollable or
  unobservable at rounding level and are dropped; the rest is realised block-diagonally
  (Gilbert's realisation: minimal by construction, distinct poles with non-zero residues) and
  passed through python-control's ``minreal`` (SLICOT TB01PD, balanced, rank tolerance
  :data:`MINREAL_TOL`), which on the library never finds more to remove.
- **Cancellation** (:data:`CANCELLATION_TOL` = 1000 sqrt(eps) = 1.49e-5, python-control's own
  default for cancelling transfer-function pole-zero pairs, here relative to the pole): the
  zeros are those of that realisation (``control.zeros``, SLICOT AB08ND); a zero z within
  ``tol * max(|p|, w1)`` of a pole p of the pair cancels it (the pole's block is removed and
  the zeros recomputed, until no such pair is left), so no reported zero lies within the
  tolerance of a pole of its pair. The poles removed from a pair by the floor or by
  cancellation are listed under ``cancelled``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.linalg as sla

from . import rigid as rb
from .plant import parse_channel
from .simulate import Simulator

NOISE_FLOOR = 2e-7
"""Normalised gain (see the module docstring) below which a pair or a term is rounding."""
CANCELLATION_TOL = 1000.0 * np.sqrt(np.finfo(float).eps)
"""A zero within ``CANCELLATION_TOL * max(|p|, w1)`` of a pole p of its pair cancels it
(1.49e-5: python-control's ``TransferFunction.minreal`` default, made relative to the pole)."""
MINREAL_TOL = 1e-10
"""Rank tolerance (reciprocal condition number) of the final ``control.minreal`` (TB01PD)."""
_CLUSTER = 1e-9          # poles closer than this (relative) are one pole
_BAND = 200              # frequencies of the gain band


def output_kind(name: str) -> str:
    """The kind of a linear output: ``hinge.angle``, ``sensor.disp``, ``body.attitude``, ..."""
    parts = name.split(".")
    n = {"hinge": 3, "body": 3, "sensor": 4}.get(parts[0], len(parts))
    ch = parse_channel(".".join(parts[:n]))          # (the channel of a column name)
    return f"{ch.kind}.{ch.quantity}"


def _is_rate(name: str) -> bool:
    return output_kind(name) in ("hinge.rate", "body.rate")


@dataclass
class PairModel:
    """One input -> output transfer function, reduced (see the module docstring).

    signal: False for a "no signal" pair (then nothing else is computed). gain: its normalised
    gain. poles, zeros: of the minimal realisation (rad/s). cancelled: the poles removed by
    the noise floor or by pole-zero cancellation; pole_zero: the (pole, zero) pairs of the
    latter. ss: the minimal realisation (python-control)."""
    input: str
    output: str
    signal: bool
    gain: float
    poles: np.ndarray = field(default_factory=lambda: np.zeros(0, complex))
    zeros: np.ndarray = field(default_factory=lambda: np.zeros(0, complex))
    cancelled: np.ndarray = field(default_factory=lambda: np.zeros(0, complex))
    pole_zero: list = field(default_factory=list)
    ss: object = None

    @property
    def name(self) -> str:
        return f"{self.input} -> {self.output}"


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
    in_scale: np.ndarray | None = None    # |b_j| in the mass metric (see the module docstring)
    out_scale: np.ndarray | None = None   # |c_i|

    def _second_order(self):
        n = self.A.shape[0] // 2
        if self.M2 is not None:
            return self.M2, self.C2, self.K2
        return np.eye(n), -self.A[n:, n:], -self.A[n:, :n]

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

    # -- partial fractions of every pair -----------------------------------------------------------
    @cached_property
    def modal(self) -> dict:
        """Exact partial fractions of all pairs: ``G(s) = D + G2/s^2 + G1/s + sum_k
        Res[k]/(s - lam[k]) + conj``. ``lam``: one pole per conjugate pair (Im > 0) or real
        pole; ``cplx[k]``: whether lam[k] stands for a conjugate pair; ``Res`` (q, p, m)."""
        n = self.A.shape[0] // 2
        M, Cd, K = self._second_order()
        Bt = M @ self.B[n:]
        Cp, Cv = self.C[:, :n], self.C[:, n:]
        p, m = self.C.shape[0], self.B.shape[1]
        free = np.flatnonzero(~(np.any(K != 0, axis=1) | np.any(Cd != 0, axis=1)))
        rest = np.setdiff1d(np.arange(n), free)
        if len(free):
            X = np.linalg.solve(M[np.ix_(free, free)], np.hstack([Bt[free], M[np.ix_(free, rest)]]))
            XB, XM = X[:, :m], X[:, m:]
        else:
            XB, XM = np.zeros((0, m)), np.zeros((0, len(rest)))
        G2 = Cp[:, free] @ XB
        G1 = Cv[:, free] @ XB
        Mfr = M[np.ix_(free, rest)]
        Mr = M[np.ix_(rest, rest)] - Mfr.T @ XM
        Br = Bt[rest] - Mfr.T @ XB
        Cpr = Cp[:, rest] - Cp[:, free] @ XM
        Cvr = Cv[:, rest] - Cv[:, free] @ XM
        Kr, Cr = K[np.ix_(rest, rest)], Cd[np.ix_(rest, rest)]
        lam, res, cplx = [], [], []
        w2 = None
        if len(rest) and not np.any(Cr) and np.allclose(Mr, Mr.T) and np.allclose(Kr, Kr.T):
            w2, Psi = sla.eigh(Kr, Mr)
            if np.min(w2) <= 0:
                w2 = None
        if w2 is not None:                 # undamped: real normal modes, poles +-i w
            w = np.sqrt(w2)
            for k in range(len(rest)):
                f = Psi[:, k] @ Br
                a = Cpr @ Psi[:, k] / (2j * w[k]) + Cvr @ Psi[:, k] / 2.0
                lam.append(1j * w[k])
                res.append(np.outer(a, f))
                cplx.append(True)
        elif len(rest):
            nr = len(rest)
            Ar = np.block([[np.zeros((nr, nr)), np.eye(nr)],
                           [-np.linalg.solve(Mr, Kr), -np.linalg.solve(Mr, Cr)]])
            br = np.vstack([np.zeros((nr, m)), np.linalg.solve(Mr, Br)])
            cr = np.hstack([Cpr, Cvr])
            ev, V = sla.eig(Ar)
            W = np.linalg.solve(V, br)
            CV = cr @ V
            for k in range(2 * nr):
                if ev[k].imag < 0:
                    continue
                lam.append(ev[k])
                r = np.outer(CV[:, k], W[k])
                cplx.append(ev[k].imag > 0)
                res.append(r if ev[k].imag > 0 else r.real.astype(complex))
        lam = np.array(lam, complex)
        res = np.array(res, complex).reshape(len(lam), p, m)
        cplx = np.array(cplx, bool)
        # merge repeated poles: one pole per distinct value in a SISO transfer function
        if len(lam):
            scale = max(float(np.max(np.abs(lam))), 1e-300)
            order = np.argsort(np.abs(lam), kind="stable")
            keep = []
            for k in order:
                for g in keep:
                    if cplx[g] == cplx[k] and abs(lam[g] - lam[k]) <= _CLUSTER * max(abs(lam[k]), scale * 1e-6):
                        res[g] += res[k]
                        break
                else:
                    keep.append(k)
            keep = np.array(keep, int)
            lam, res, cplx = lam[keep], res[keep], cplx[keep]
        mags = np.abs(lam)
        nz = mags > 1e-6 * (mags.max() if len(mags) else 1.0)
        w1 = float(mags[nz].min()) if np.any(nz) else 1.0
        wmax = float(mags.max()) if len(mags) else 1.0
        return {"G2": G2, "G1": G1, "lam": lam, "res": res, "cplx": cplx, "w1": w1,
                "band": (w1 / 10.0, 2.0 * max(wmax, w1))}

    def transfer(self, s) -> np.ndarray:
        """G(s) (p, m) from the partial fractions (equal to C (sI - A)^-1 B + D)."""
        md = self.modal
        s = complex(s)
        G = self.D.astype(complex) + md["G2"] / s ** 2 + md["G1"] / s
        for lam, r, c in zip(md["lam"], md["res"], md["cplx"]):
            G = G + r / (s - lam)
            if c:
                G = G + np.conj(r) / (s - np.conj(lam))
        return G

    def _powers(self) -> np.ndarray:
        return np.array([1.0 if _is_rate(o) else 2.0 for o in self.outputs])

    def _scales(self):
        """(|c| (p,), |b| (m,)): mass-metric sizes of the output rows and input columns;
        ``|c_i| |b_j|`` bounds ``|G_ij(s)| |s|^p``."""
        if self.out_scale is None or self.in_scale is None:   # no metric given: the model's own
            M, _, _ = self._second_order()
            n = M.shape[0]
            Mi = np.linalg.inv(M)
            Bt = M @ self.B[n:]
            c = np.sqrt(np.einsum("ij,jk,ik->i", self.C[:, :n], Mi, self.C[:, :n])
                        + np.einsum("ij,jk,ik->i", self.C[:, n:], Mi, self.C[:, n:]))
            b = np.sqrt(np.einsum("ji,jk,ki->i", Bt, Mi, Bt))
            return c, b
        return self.out_scale, self.in_scale

    @cached_property
    def gains(self) -> np.ndarray:
        """Normalised gain (p, m) of every pair: max over the band of |G(s)| |s|^p / (|c| |b|),
        s = w e^{i pi/4}."""
        md = self.modal
        lo, hi = md["band"]
        ws = np.unique(np.concatenate([np.geomspace(lo, hi, _BAND), np.abs(md["lam"][np.abs(md["lam"]) > 0])]))
        pw = self._powers()[:, None]
        c, b = self._scales()
        den = np.outer(c, b)
        g = np.zeros_like(den)
        for w in ws:
            s = w * np.exp(0.25j * np.pi)
            g = np.maximum(g, np.abs(self.transfer(s)) * w ** pw)
        with np.errstate(divide="ignore", invalid="ignore"):
            out = np.where(den > 0, g / den, 0.0)
        return out

    @cached_property
    def signal(self) -> np.ndarray:
        """(p, m) bool: the pair carries more than rounding (see :data:`NOISE_FLOOR`)."""
        c, b = self._scales()
        kinds = [output_kind(o) for o in self.outputs]
        big = {k: max(c[i] for i in range(len(c)) if kinds[i] == k) for k in set(kinds)}
        row = np.array([c[i] > NOISE_FLOOR * big[kinds[i]] for i in range(len(c))], bool)
        col = b > NOISE_FLOOR * (b.max() if len(b) else 0.0)
        return row[:, None] & col[None, :] & (self.gains >= NOISE_FLOOR)

    def pair(self, i: int, j: int, tol: float | None = None) -> PairModel:
        """Input j -> output i, reduced: "no signal", or its minimal realisation with the
        pole-zero pairs within ``tol`` (default :data:`CANCELLATION_TOL`) cancelled."""
        import control

        tol = CANCELLATION_TOL if tol is None else tol
        md = self.modal
        gain = float(self.gains[i, j])
        pm = PairModel(self.inputs[j], self.outputs[i], bool(self.signal[i, j]), gain)
        if not pm.signal:
            return pm
        c, b = self._scales()
        den = c[i] * b[j]
        pw = 1.0 if _is_rate(self.outputs[i]) else 2.0
        w1 = md["w1"]
        cancelled = []
        # terms: ("rigid", g2, g1) | ("pole", lam, r, cplx); each with its normalised size
        blocks = []
        g2, g1 = md["G2"][i, j], md["G1"][i, j]
        if g2 != 0 or g1 != 0:
            s1 = w1 * np.exp(0.25j * np.pi)
            size = abs(g2 / s1 ** 2 + g1 / s1) * w1 ** pw / den
            if size >= NOISE_FLOOR:
                blocks.append(["rigid", g2, g1])
            else:
                cancelled += [0j, 0j] if g2 != 0 else [0j]
        for lam, r, cp in zip(md["lam"], md["res"][:, i, j], md["cplx"]):
            if r == 0:
                continue
            wk = max(abs(lam), w1)
            s = wk * np.exp(0.25j * np.pi)
            t = r / (s - lam) + (np.conj(r) / (s - np.conj(lam)) if cp else 0.0)
            if abs(t) * wk ** pw / den >= NOISE_FLOOR:
                blocks.append(["pole", lam, r, cp])
            else:
                cancelled += [lam, np.conj(lam)] if cp else [lam]
        d = float(self.D[i, j])
        if abs(d) * md["band"][1] ** pw / den < NOISE_FLOOR:
            d = 0.0

        def realise(blks):
            As, Bs, Cs, ps = [], [], [], []
            for blk in blks:
                if blk[0] == "rigid":
                    _, a2, a1 = blk
                    if a2 != 0:
                        sc = np.sqrt(max(abs(a2), abs(a1) * w1, 1e-300))
                        As.append(np.array([[0.0, 1.0], [0.0, 0.0]]))
                        Bs.append(np.array([[0.0], [sc]]))
                        Cs.append(np.array([[a2 / sc, a1 / sc]]))
                        ps += [0j, 0j]
                    else:
                        sc = np.sqrt(abs(a1))
                        As.append(np.zeros((1, 1)))
                        Bs.append(np.array([[sc]]))
                        Cs.append(np.array([[a1 / sc]]))
                        ps += [0j]
                else:
                    _, lam, r, cp = blk
                    if cp:
                        sc = np.sqrt(2.0 * abs(r))
                        As.append(np.array([[lam.real, -lam.imag], [lam.imag, lam.real]]))
                        Bs.append(np.array([[sc], [0.0]]))
                        Cs.append(np.array([[2.0 * r.real / sc, -2.0 * r.imag / sc]]))
                        ps += [lam, np.conj(lam)]
                    else:
                        sc = np.sqrt(abs(r.real))
                        As.append(np.array([[lam.real]]))
                        Bs.append(np.array([[sc]]))
                        Cs.append(np.array([[r.real / sc]]))
                        ps += [complex(lam.real)]
            if not As:
                return control.ss([], [], [], [[d]]), np.zeros(0, complex)
            return (control.ss(sla.block_diag(*As), np.vstack(Bs), np.hstack(Cs), [[d]]),
                    np.array(ps, complex))

        while True:
            sys, ps = realise(blocks)
            zs = np.asarray(control.zeros(sys), complex) if sys.nstates else np.zeros(0, complex)
            best = None
            for bi, blk in enumerate(blocks):
                p0 = 0j if blk[0] == "rigid" else blk[1]
                ref = max(abs(p0), w1)
                dist = np.abs(zs - p0) / ref if len(zs) else np.zeros(0)
                near = int(np.sum(dist <= tol))
                if near == 0:
                    continue
                if blk[0] == "rigid" and blk[1] != 0 and near == 1:
                    if blk[2] == 0:
                        continue            # g2/s^2 with one nearby zero: nothing cancels
                    action = ("reduce", bi)
                else:
                    action = ("remove", bi)
                if best is None or dist.min() < best[0]:
                    best = (dist.min(), action, complex(p0), complex(zs[np.argmin(dist)]))
            if best is None:
                break
            kind, bi = best[1]
            pm.pole_zero.append(best[2:])
            blk = blocks[bi]
            if kind == "reduce":
                cancelled.append(0j)
                blocks[bi] = ["rigid", 0.0, blk[2]]
            else:
                if blk[0] == "rigid":
                    cancelled += [0j, 0j] if blk[1] != 0 else [0j]
                else:
                    cancelled += [blk[1], np.conj(blk[1])] if blk[3] else [blk[1]]
                del blocks[bi]
        if sys.nstates:
            red = control.minreal(sys, tol=MINREAL_TOL, verbose=False)
            if red.nstates < sys.nstates:       # only repeated poles left to merge
                sys = red
                ps = np.linalg.eigvals(red.A) if red.nstates else np.zeros(0, complex)
                zs = np.asarray(control.zeros(red), complex) if red.nstates else np.zeros(0, complex)
        pm.poles = _sorted(ps)
        pm.zeros = _sorted(zs)
        pm.cancelled = _sorted(np.array(cancelled, complex))
        pm.ss = sys
        return pm

    def zeros(self, i: int, j: int, tol: float | None = None) -> np.ndarray:
        """Transmission zeros of input j -> output i (rad/s), of its minimal realisation with
        pole-zero pairs within ``tol`` cancelled (:meth:`pair`); empty for a no-signal pair."""
        return self.pair(i, j, tol).zeros

    def to_control(self):
        """The model as a python-control ``StateSpace``. Its signal names are the inputs' and
        outputs' names with ``.`` written ``_`` (python-control refuses dots in signal names:
        ``hinge.shoulder.torque2`` is ``hinge_shoulder_torque2``); :attr:`inputs` and
        :attr:`outputs` keep the originals, in the same order."""
        import control
        name = lambda n: n.replace(".", "_")  # noqa: E731
        return control.ss(self.A, self.B, self.C, self.D, inputs=[name(n) for n in self.inputs],
                          outputs=[name(n) for n in self.outputs])


def _sorted(z) -> np.ndarray:
    z = np.asarray(z, complex)
    return np.array(sorted(z, key=lambda c: (abs(c), c.imag)), complex)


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
    for term in sim.plant.loads:
        in_cols.append(term.column.copy())
        in_names.append(f"load.{term.load.name or term.index}")
    U = np.array(in_cols).T                                   # (n_in, m)
    m = U.shape[1]

    if fb is not None:
        merged = fb.merged
        R = merged.rigid_basis
        S = fb.S
        r = fb.r
        Bx = sim.plant.inputs.input_map(s, merged) @ U                       # (nx, m)
        Cx = sim.plant.outputs.output_map(s, merged)                          # (n_out, nx)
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
        # eq 23 in the springs' loop, as the loop closes it: the flexible gimbal angle the RB's
        # springs see includes the residual D u of every input, the springs' own rigid-angle torque
        # -k theta - c theta_dot among them (the FB's input). So the RB gets -k D (u + sp): a
        # softer spring, -k D_tt k (the series flexibility of the truncated modes, to first
        # order), a damping term -k D_tt c and the inputs' -k D u. Without it a sprung axis's mode
        # was the retained modes' alone (hub-plate, 3000 N m/rad: 2.272 Hz against 2.192 Hz of
        # the system modes and of the simulated response)
        Dsp = fb.D[:, :nf]                       # residual of the free-axis torque inputs
        Dtt = Dsp[:nf]                           # on the flexible angles of the free axes
        Mx_inv_B = np.linalg.solve(merged.M, Bx)
        in_scale = np.sqrt(np.maximum(np.einsum("ij,ij->j", Bx, Mx_inv_B), 0.0))
    else:
        r = 0
        merged = None
        Dsp = Dtt = None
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
        in_scale = np.sqrt(np.maximum(np.einsum("ij,ij->j", By, np.linalg.solve(Mrb, By)), 0.0))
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
    if Dtt is not None and np.any(sim.k_axis):
        kk, cc = sim.k_axis, sim.c_axis
        Kyy[6:, 6:] -= kk[:, None] * Dtt * kk[None, :]
        Cyy[6:, 6:] -= kk[:, None] * Dtt * cc[None, :]
        By[6:] -= kk[:, None] * Dx[:nf]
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
    out_rows, out_names, D_rows, x_rows = [], [], [], []
    kin = rb.forward_kinematics(sim.packed, q0)

    def add(name, disp_row, rate=False, d_row=None, x_row=None, d_spring=None):
        """One output: its row on (y, eta) (on their rates if ``rate``), its D row and, for
        the mass-metric size, its row on the merged coordinates if it has one. ``d_spring``:
        the output's residual of the free-axis torques (a displacement output's D u includes the
        springs' and dampers' -k theta - c theta_dot on the rigid angles, as the loop feeds them
        to the FB; a rate output has no D term here, as for the loads)."""
        row = np.zeros(2 * n)
        if rate:
            row[n:] = disp_row
        else:
            row[:n] = disp_row
            if d_spring is not None:
                row[6:n_r] -= d_spring * sim.k_axis
                row[n + 6:n + n_r] -= d_spring * sim.c_axis
        out_rows.append(row)
        out_names.append(name)
        D_rows.append(np.zeros(m) if d_row is None or rate else d_row)
        x_rows.append(x_row)

    def rigid_rows(ch, blk, rate=False):
        for k, ax in enumerate("xyz"):
            row = np.zeros(n)
            row[:n_r] = blk[k]
            add(f"{ch}.{ax}", row, rate)

    for chan in sim.plant.outputs.channels:
        ch = chan.name
        if chan.kind == "hinge":
            h = s.hinge_index(chan.owner)
            kind, a = chan.quantity, chan.axis - 1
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
            add(ch, row, kind == "rate", None if Dx is None else Dx[i], None if CS is None else Cx[i],
                None if Dsp is None else Dsp[i])
        elif chan.kind == "sensor":
            if CR is None:       # rigid scene: sensors move rigidly with their body; disp is zero
                b = s.body_index(chan.owner)
                c = s.comps[b]
                kb = sim.pos[b]
                if chan.quantity == "disp":
                    for ax in "xyz":
                        add(f"{ch}.{ax}", np.zeros(n))
                    continue
                Tw = _body_twist_jacobian(sim, kb)          # (6, n_r): [v_origin, omega], body frame
                Rb = kin.R[kb]
                ps = c.sensor_points[c.sensor_index(chan.sensor)]
                if chan.quantity == "pos":
                    blk = Rb @ (Tw[:3] + np.cross(Tw[3:].T, ps).T)
                else:
                    blk = Rb @ Tw[3:]
                rigid_rows(ch, blk)
                continue
            b = s.body_index(chan.owner)
            Rb = kin.R[sim.pos[b]]
            key = (chan.owner, chan.sensor)
            if chan.quantity == "disp":
                r0 = sim.disp_rows[key]
                for k, ax in enumerate("xyz"):
                    # rigid motions give no elastic displacement: C_out R = 0 analytically
                    row = np.concatenate([np.zeros(n_r), CS[r0 + k]])
                    add(f"{ch}.{ax}", row, d_row=Dx[r0 + k], x_row=Cx[r0 + k], d_spring=Dsp[r0 + k])
            else:
                r0 = sim.sensor_rows[key] + (0 if chan.quantity == "pos" else 3)
                blk = np.hstack([CR[r0:r0 + 3], CS[r0:r0 + 3]])
                dblk = Dx[r0:r0 + 3]
                for k, ax in enumerate("xyz"):
                    add(f"{ch}.{ax}", Rb[k] @ blk, d_row=Rb[k] @ dblk, x_row=Rb[k] @ Cx[r0:r0 + 3],
                        d_spring=Rb[k] @ Dsp[r0:r0 + 3])
        elif chan.kind == "body":
            kb = sim.pos[s.body_index(chan.owner)]
            Tw = _body_twist_jacobian(sim, kb)
            if chan.quantity == "rate":
                # the rigid angular velocity (the channel's definition), body frame
                rigid_rows(ch, Tw[3:], rate=True)
            else:
                # attitude: small rotation vector of the rigid attitude from R(0), N frame
                rigid_rows(ch, kin.R[kb] @ Tw[3:])
    C = np.array(out_rows).reshape(-1, 2 * n)
    D = np.array(D_rows).reshape(-1, m)
    # sizes in the mass metric: merged coordinates where the row has them (truncated modes
    # count), else the linear model's own coordinates
    out_scale = np.zeros(len(out_rows))
    for k, (row, xr) in enumerate(zip(out_rows, x_rows)):
        if xr is not None and merged is not None:
            out_scale[k] = np.sqrt(max(float(xr @ np.linalg.solve(merged.M, xr)), 0.0))
        else:
            v = row[:n] + row[n:]
            out_scale[k] = np.sqrt(max(float(v @ Minv @ v), 0.0))
    return LinearModel(A, B, C, D, in_names, out_names, Mt, Ct, Kt, in_scale, out_scale)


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


def _pairs_json(z) -> list:
    return [[float(x.real), float(x.imag)] for x in z]


def linearize_json(sim: Simulator, lm: LinearModel) -> dict:
    """The ``sadacs linearize --json`` object: poles, inputs, outputs, D, zeros (signal pairs
    only), no_signal, cancelled (pair -> poles removed from it), and the tolerances."""
    poles = lm.poles()
    zeros, no_signal, cancelled = {}, [], {}
    for j in range(len(lm.inputs)):
        for i in range(len(lm.outputs)):
            pm = lm.pair(i, j)
            if not pm.signal:
                no_signal.append(pm.name)
                continue
            zeros[pm.name] = _pairs_json(pm.zeros)
            if len(pm.cancelled):
                cancelled[pm.name] = _pairs_json(pm.cancelled)
    return {"poles": _pairs_json(_sorted(poles)),
            "inputs": lm.inputs, "outputs": lm.outputs, "D": lm.D.tolist(), "zeros": zeros,
            "no_signal": no_signal, "cancelled": cancelled,
            "cancellation_tol": CANCELLATION_TOL, "noise_floor": NOISE_FLOOR,
            "states": int(lm.A.shape[0])}
