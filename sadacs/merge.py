"""Structural merge of the component models at a gimbal configuration (paper eqs 14-20).

Merged coordinates ``x`` (nx,), laid out in tree order:

    x = [ z_root ;  for each non-root body b (parents first): dtheta_h (free axes of its
          inboard hinge h) ; z_b without its inboard-interface block ]

* ``z_b`` are body b's reduced (Craig-Bampton) coordinates in its own component frame (the
  paper's body structural frame: off-nominal bodies keep their modal data, fig. 2).
* ``dtheta_h`` are the small flexible rotations about the free gimbal axes of hinge h: the
  paper's separate p and q freedoms ``r_cpf``, ``r_cqf`` of eq 17 enter only through their
  difference, the flexible gimbal angle.
* The inboard-interface block of a flexible q body (or all 6 coordinates of a rigid one) is
  not an unknown: compatibility (eq 17) gives it from the p body's port motion and dtheta_h.

Compatibility at hinge h, p port motion ``m_p = [u_p, theta_p]`` (p component frame):
``m_q = blockdiag(C, C) m_p + [0; q_triad Qi[:, free]] dtheta_h`` with
``C = R_{q<-p} = q_triad T321 p_triad^T`` (eqs 4, 9, 12-15: translations and locked rotations
shared, free rotations differ by the gimbal freedom expressed in the gimbal basis). This is the
paper's transformation to gimbal bases followed by the selector [II] of eq 20, written as a
map ``z_b = L_b x`` per body (:class:`BodyMap`: a slice plus one small dense block), so that
``M = sum_b L_b^T M_b L_b`` (likewise K and loads ``f_x = sum_b L_b^T f_b``) is index
bookkeeping plus scatter-adds of blocks, never a product with a dense selector.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numba as nb
import numpy as np

from .components import transport
from .gimbal import check_regular, euler_and_Pi, euler_matrix
from .system import System


@dataclass(frozen=True)
class Merged:
    """The merged (component-mode) model at one configuration.

    angles : (n_hinges, 3) rad, the configuration of the merge.
    M, K : (nx, nx) dense, symmetric. K includes gimbal springs only if asked for.
    L : per body, a :class:`BodyMap` (n_b, nx): z_b = L[b] @ x.
    theta_index : (n_free,) int, position in x of each free axis' flexible angle (global order).
    rigid_basis : (nx, 6 + n_free): linearised rigid motions (root translations, rotations
        about root-frame axes at the root origin, then a unit rotation of each free axis).
    C_qp : per hinge (3, 3), R_{q <- p} between the component frames.
    """
    angles: np.ndarray
    M: np.ndarray
    K: np.ndarray
    L: tuple
    theta_index: np.ndarray
    rigid_basis: np.ndarray
    C_qp: tuple
    springs: bool
    csr_plan: tuple | None = field(default=None, compare=False, repr=False)

    @property
    def nx(self) -> int:
        return self.M.shape[0]

    @cached_property
    def L_stack(self) -> np.ndarray:
        """(sum_b n_b, nx): the body maps stacked densely, ``L_stack @ x`` = every body's z_b in
        body order (for the state carried across a mode update; the same as stacking
        ``Lb.toarray()``, in one scatter of the unit entries and one compiled add per coupled
        body: the stacking was a third of the carry on paper-tree-slew)."""
        rows, cols, r0 = [], [], 0
        for Lb in self.L:
            rows.append(r0 + Lb.indep)
            cols.append(Lb.start + np.arange(len(Lb.indep)))
            r0 += Lb.n
        A = np.zeros((r0, self.nx))
        A[np.concatenate(rows), np.concatenate(cols)] = 1.0
        r0 = 0
        for Lb in self.L:
            if len(Lb.dep):
                _add_block(A, r0, Lb.dep, Lb.J, Lb.V)
            r0 += Lb.n
        return A


    @cached_property
    def L_csr(self) -> tuple:
        """``L_stack`` in CSR, (indptr, indices, data): its layout is the system's (the unit
        entries of the independent coordinates, each body's dense block ``V`` over its columns
        ``J``), so a merge fills the data only (10 us; the dense stack and its nonzeros took 50 us
        of a paper-tree-slew update's carry)."""
        if self.csr_plan is None:                    # (a merge built without the system's plan)
            return dense_to_csr(self.L_stack)
        indptr, indices, vpos, vsrc, nnz = self.csr_plan
        data = np.ones(nnz)
        blocks = [Lb.V.ravel() for Lb in self.L if len(Lb.dep)]
        if blocks:
            data[vpos] = np.concatenate(blocks)[vsrc]
        return indptr, indices, data


@nb.njit(cache=True)
def dense_to_csr(A):
    """(indptr, indices, data) of a dense matrix's nonzero entries, row by row (compiled: numpy's
    nonzero and gathers took 70 us for a mode update's stacked body maps)."""
    n, m = A.shape
    indptr = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        c = 0
        for j in range(m):
            if A[i, j] != 0.0:
                c += 1
        indptr[i + 1] = indptr[i] + c
    indices = np.empty(indptr[n], dtype=np.int64)
    data = np.empty(indptr[n])
    k = 0
    for i in range(n):
        for j in range(m):
            if A[i, j] != 0.0:
                indices[k] = j
                data[k] = A[i, j]
                k += 1
    return indptr, indices, data


def _csr_plan(L) -> tuple:
    """The CSR layout of the stacked body maps ``L`` (:attr:`Merged.L_csr`): (indptr, indices,
    vpos, vsrc, nnz), the entries at ``vpos`` taking the concatenated ``V.ravel()`` at ``vsrc``
    and the others 1."""
    rows, cols, src, r0, voff = [], [], [], 0, 0
    for Lb in L:
        rows.append(r0 + np.asarray(Lb.indep, np.int64))
        cols.append(Lb.start + np.arange(len(Lb.indep), dtype=np.int64))
        src.append(np.full(len(Lb.indep), -1, np.int64))
        if len(Lb.dep):
            nd, nj = Lb.V.shape
            rows.append(np.repeat(r0 + np.asarray(Lb.dep, np.int64), nj))
            cols.append(np.tile(np.asarray(Lb.J, np.int64), nd))
            src.append(voff + np.arange(nd * nj, dtype=np.int64))
            voff += nd * nj
        r0 += Lb.n
    rows, cols, src = np.concatenate(rows), np.concatenate(cols), np.concatenate(src)
    order = np.argsort(rows, kind="stable")
    indptr = np.zeros(r0 + 1, np.int64)
    np.cumsum(np.bincount(rows, minlength=r0), out=indptr[1:])
    src = src[order]
    vpos = np.flatnonzero(src >= 0)
    return indptr, cols[order], vpos, src[vpos], len(rows)


def hinge_rotation(system: System, h: int, angles: np.ndarray, E: np.ndarray | None = None) -> np.ndarray:
    """R_{q <- p} (3, 3) between the component frames of hinge h's bodies at ``angles`` (3,).
    ``E``: the hinge's Euler matrix ``euler_matrix(axes, angles)`` if the caller has it."""
    hd = system.hinges[h]
    if E is None:
        E = euler_matrix(hd.axes, angles)
    R_pq = hd.p_triad @ E @ hd.q_triad.T   # R_{p <- q}
    return R_pq.T


def layout(system: System):
    """Configuration-independent index bookkeeping: offsets of each body's independent block."""
    offsets = {}
    theta_index = np.zeros(system.n_free, dtype=int)
    nx = 0
    for b in system.order:
        comp = system.comps[b]
        h = system.hinge_of[b]
        if h < 0:
            offsets[b] = (nx, np.arange(comp.n), np.zeros(0, int))
            nx += comp.n
            continue
        hd = system.hinges[h]
        for a in range(3):
            if hd.free[a]:
                theta_index[hd.free_index[a]] = nx
                nx += 1
        if comp.rigid:
            dep = np.arange(6)
        else:
            j = hd.inboard
            dep = comp.n_fixed + 6 * j + np.arange(6)
        indep = np.setdiff1d(np.arange(comp.n), dep)
        offsets[b] = (nx, indep, dep)
        nx += len(indep)
    return offsets, theta_index, nx


class BodyMap:
    """The map ``z_b = L_b x`` of one body, as index bookkeeping plus one small dense block.

    The independent coordinates ``z_b[indep]`` are the slice ``x[start:start + len(indep)]``;
    the dependent ones (the inboard-interface block of a flexible body, all 6 of a rigid one)
    are ``z_b[dep] = V @ x[J]`` with ``V`` (len(dep), len(J)) and ``J`` the few merged
    coordinates they depend on (the parent's port motion, the hinge's flexible angles).
    ``L @ x``, ``L.T @ f`` and ``L.toarray()`` behave as for the (n_b, nx) matrix.
    """
    __slots__ = ("n", "nx", "indep", "start", "dep", "J", "V")

    def __init__(self, n, nx, indep, start, dep, J, V):
        self.n, self.nx, self.indep, self.start = n, nx, indep, start
        self.dep, self.J, self.V = dep, J, V

    @property
    def shape(self):
        return (self.n, self.nx)

    def __matmul__(self, x):
        x = np.asarray(x)
        z = np.zeros((self.n,) + x.shape[1:])
        z[self.indep] = x[self.start:self.start + len(self.indep)]
        if len(self.dep):
            z[self.dep] = self.V @ x[self.J]
        return z

    def rmatvec(self, f):
        """``L^T f`` for f (n,) or (n, k)."""
        f = np.asarray(f)
        out = np.zeros((self.nx,) + f.shape[1:])
        out[self.start:self.start + len(self.indep)] = f[self.indep]
        if len(self.dep):
            out[self.J] += self.V.T @ f[self.dep]
        return out

    @property
    def T(self):
        return _Transposed(self)

    def toarray(self) -> np.ndarray:
        A = np.zeros((self.n, self.nx))
        A[self.indep, self.start + np.arange(len(self.indep))] = 1.0
        if len(self.dep):
            np.add.at(A, (self.dep[:, None], self.J[None, :]), self.V)
        return A

    def congruence(self, A: np.ndarray, out: np.ndarray) -> None:
        """``out += L^T A L`` for a symmetric (n, n) body matrix A (scatter-add of blocks)."""
        I, D, J = self.indep, self.dep, self.J
        s = slice(self.start, self.start + len(I))
        out[s, s] += A[np.ix_(I, I)]
        if len(D):
            B = A[np.ix_(I, D)] @ self.V
            out[s, J] += B
            out[J, s] += B.T
            out[np.ix_(J, J)] += self.V.T @ A[np.ix_(D, D)] @ self.V


class _Transposed:
    __slots__ = ("m",)

    def __init__(self, m):
        self.m = m

    def __matmul__(self, f):
        return self.m.rmatvec(f)


def _port_plan(pmap: BodyMap, imap: np.ndarray) -> tuple:
    """The angle-independent part of :func:`_port_motion` for the p body's port map ``imap``:
    ``(J, W, None, None)`` if the port uses independent coordinates only (a flexible p body;
    W constant), else ``(J, None, imap_dep, imap_ind)`` with ``W = [imap_dep @ V_p, imap_ind]``."""
    rows = np.flatnonzero(np.any(imap != 0, axis=0))        # body coordinates the port uses
    pos = np.full(pmap.n, -1)
    pos[pmap.indep] = np.arange(len(pmap.indep))
    if np.all(pos[rows] >= 0):                              # flexible p: the port block is independent
        return pmap.start + pos[rows], imap[:, rows], None, None
    # rigid p (or a port on dependent coordinates): through the parent's dependence
    ind = rows[pos[rows] >= 0]
    return (np.concatenate([pmap.J, pmap.start + pos[ind]]), None, imap[:, pmap.dep].copy(),
            imap[:, ind].copy())


def _port_motion(plan: tuple, pmap: BodyMap) -> tuple[np.ndarray, np.ndarray]:
    """(J, W): the p body's port-interface motion ``imap @ z_p = W @ x[J]`` (``plan`` from
    :func:`_port_plan`)."""
    J, W, imap_dep, imap_ind = plan
    if W is not None:
        return J, W
    W = imap_dep @ pmap.V
    return J, (np.hstack([W, imap_ind]) if imap_ind.shape[1] else W)


class _Static:
    """What a merge does not owe to the angles, computed once per system (:func:`_static`):
    the layout, and each body's matrices split by the layout. The independent-independent blocks
    of every body's M and K scatter into constant parts ``M0``, ``K0`` (with the springs in
    ``K0s``); a mode update adds only the coupling blocks through the dependent coordinates."""
    __slots__ = ("offsets", "theta_index", "nx", "M0", "K0", "K0s", "blocks", "T_port", "T_in", "T_coord",
                 "free", "theta_J", "T_rigid_in", "port_plan",
                 "csr_plan", "J_full", "rb_order", "rb_hinge_of", "rb_p_body", "rb_T_port", "rb_T_in",
                 "rb_n_free", "rb_free_col", "rb_TC", "rb_body_of_row")

    def __init__(self, system: System):
        self.offsets, self.theta_index, self.nx = layout(system)
        nx = self.nx
        self.M0 = np.zeros((nx, nx))
        self.K0 = np.zeros((nx, nx))
        self.blocks = [None] * system.n_bodies
        for b in system.order:
            comp = system.comps[b]
            start, I, D = self.offsets[b]
            sl = slice(start, start + len(I))
            mats = [comp.M] + ([] if comp.rigid else [comp.K])
            self.M0[sl, sl] += comp.M[np.ix_(I, I)]
            if not comp.rigid:
                self.K0[sl, sl] += comp.K[np.ix_(I, I)]
            self.blocks[b] = [(A[np.ix_(I, D)], A[np.ix_(D, D)]) for A in mats] if len(D) else []
        self.K0s = self.K0.copy()
        for hd in system.hinges:
            for a in np.flatnonzero(hd.free):
                i = self.theta_index[hd.free_index[a]]
                self.K0s[i, i] += hd.stiffness[a]
        # rigid motions (_rigid_basis_into): the transports of the hinges' port and
        # inboard points, and each body's independent coordinates of a unit rigid motion
        self.T_port = [transport(system.comps[hd.p_body].interface_points[hd.port]) for hd in system.hinges]
        self.T_in = [transport(-system.comps[hd.q_body].interface_points[hd.inboard]) for hd in system.hinges]
        self.T_coord = [body_coordinates_of_rigid_motion(c, np.eye(6))[self.offsets[b][1]]
                        for b, c in enumerate(system.comps)]
        # per hinge: its free axes, their flexible angles' positions in x, and (rigid q body)
        # the transport of the inboard interface motion to the component origin
        self.free = [np.flatnonzero(hd.free) for hd in system.hinges]
        self.theta_J = [self.theta_index[hd.free_index[f]] for hd, f in zip(system.hinges, self.free)]
        self.T_rigid_in = [transport(-system.comps[hd.q_body].interface_points[hd.inboard])
                           if system.comps[hd.q_body].rigid else None for hd in system.hinges]
        self.port_plan = [None] * len(system.hinges)       # per hinge, at the first merge (_port_plan)
        self.J_full = [None] * len(system.hinges)          # per hinge, V's columns (the same at every merge)
        self.csr_plan = None                                # the body maps' CSR layout (_csr_plan)
        # the same as arrays for the compiled rigid basis (_rigid_basis_into): the tree, the
        # transports stacked per hinge, each free axis' column, and per merged coordinate the body
        # whose unit rigid motions give its row (-1: a flexible gimbal angle)
        nh = len(system.hinges)
        self.rb_order = np.asarray(system.order, np.int64)
        self.rb_hinge_of = np.asarray(system.hinge_of, np.int64)
        self.rb_p_body = np.asarray([hd.p_body for hd in system.hinges], np.int64).reshape(nh)
        self.rb_T_port = np.array(self.T_port, float).reshape(nh, 6, 6)
        self.rb_T_in = np.array(self.T_in, float).reshape(nh, 6, 6)
        self.rb_n_free = np.asarray([len(f) for f in self.free], np.int64).reshape(nh)
        self.rb_free_col = np.zeros((nh, 3), np.int64)
        for h, (hd, f) in enumerate(zip(system.hinges, self.free)):
            self.rb_free_col[h, :len(f)] = 6 + hd.free_index[f]
        self.rb_TC = np.zeros((nx, 6))
        self.rb_body_of_row = np.full(nx, -1, np.int64)
        for b in system.order:
            start, I, _ = self.offsets[b]
            self.rb_TC[start:start + len(I)] = self.T_coord[b]
            self.rb_body_of_row[start:start + len(I)] = b


def _static(system: System) -> _Static:
    st = getattr(system, "_merge_static", None)
    if st is None:
        st = _Static(system)
        object.__setattr__(system, "_merge_static", st)     # a cache on the frozen system
    return st


@nb.njit(cache=True)
def _add_block(A, r0, dep, J, V) -> None:
    """``A[r0 + dep[d], J[c]] += V[d, c]`` (repeated indices add, as ``np.add.at``)."""
    for d in range(V.shape[0]):
        for c in range(V.shape[1]):
            A[r0 + dep[d], J[c]] += V[d, c]


@nb.njit(cache=True, error_model="numpy")
def _add_coupling(out, start, n_indep, J, V, A_ID, A_DD) -> None:
    """``out += L^T A L - (its independent block)``: the blocks through the dependent coordinates,
    ``B = A_ID V`` into rows ``start .. start + n_indep`` at columns J (and transposed) and
    ``V^T A_DD V`` at (J, J). Compiled: as numpy fancy-indexed adds these small blocks were a
    third of a merge (paper-tree-slew)."""
    nd = V.shape[0]
    nj = V.shape[1]
    for i in range(n_indep):
        for c in range(nj):
            b = 0.0
            for d in range(nd):
                b += A_ID[i, d] * V[d, c]
            out[start + i, J[c]] += b
            out[J[c], start + i] += b
    AV = np.empty((nd, nj))
    for d in range(nd):
        for c in range(nj):
            t = 0.0
            for e in range(nd):
                t += A_DD[d, e] * V[e, c]
            AV[d, c] = t
    for a in range(nj):
        for c in range(nj):
            t = 0.0
            for d in range(nd):
                t += V[d, a] * AV[d, c]
            out[J[a], J[c]] += t


def merge(system: System, angles: np.ndarray | None = None, springs: bool = False,
          check: bool = True) -> Merged:
    """Merge all bodies at gimbal ``angles`` (n_hinges, 3) rad (default: initial angles).

    The layout and the independent blocks are the system's (:class:`_Static`, computed at the
    first merge); each merge adds the angle-dependent coupling blocks of the bodies' inboard
    interfaces: the same sums as ``sum_b L_b^T M_b L_b`` (:meth:`BodyMap.congruence`)."""
    angles = system.initial_angles() if angles is None else np.asarray(angles, float).reshape(-1, 3)
    st = _static(system)
    offsets, theta_index, nx = st.offsets, st.theta_index, st.nx
    L = [None] * system.n_bodies
    nh = len(system.hinges)
    Cs = np.zeros((nh, 3, 3))                 # the hinges' R_{q <- p}, stacked
    Gs = np.zeros((nh, 3, 3))                 # the free axes' rotations in the q frame, q_triad Qi[:, free]
    none = np.zeros(0, dtype=int)
    for b in system.order:
        comp = system.comps[b]
        start, indep, dep = offsets[b]
        h = system.hinge_of[b]
        if h < 0:
            L[b] = BodyMap(comp.n, nx, indep, start, none, none, np.zeros((0, 0)))
            continue
        hd = system.hinges[h]
        E, Pi = euler_and_Pi(hd.axes, angles[h])            # R_pq (eq 4 transposed) and Pi (eq 5)
        free = st.free[h]
        if check and len(free) > 1:                           # (one free axis cannot lock)
            check_regular(hd.name, hd.sequence, angles[h], hd.free, Pi=Pi)
        C = Cs[h]
        C[:] = hinge_rotation(system, h, angles[h], E)        # R_{q <- p}
        if st.port_plan[h] is None:
            st.port_plan[h] = _port_plan(L[hd.p_body], system.comps[hd.p_body].interface_maps[hd.port])
        J, W = _port_motion(st.port_plan[h], L[hd.p_body])
        if st.J_full[h] is None:
            st.J_full[h] = np.concatenate([J, st.theta_J[h]]) if len(free) else J
        # V = [blockdiag(C, C) W, G]: the p port motion in the q frame, then the free axes'
        # rotations G = [0; q_triad Qi[:, free]]
        nw = W.shape[1]
        V = np.zeros((6, nw + len(free)))
        np.matmul(C, W[:3], out=V[:3, :nw])
        np.matmul(C, W[3:], out=V[3:, :nw])
        if len(free):
            g = Gs[h, :, :len(free)]
            g[:] = hd.q_triad @ (E.T @ Pi)[:, free]          # eq 9: Qi = E^T Pi
            V[3:, nw:] = g
        J = st.J_full[h]
        if comp.rigid:
            # z_b (motion at the component origin) = transport(point)^-1 @ interface motion
            V = st.T_rigid_in[h] @ V
        L[b] = BodyMap(comp.n, nx, indep, start, dep, J, V)

    M = st.M0.copy()
    K = (st.K0s if springs else st.K0).copy()
    for b in range(system.n_bodies):
        blocks = st.blocks[b]
        if not blocks:
            continue
        Lb = L[b]
        _add_coupling(M, Lb.start, len(Lb.indep), Lb.J, Lb.V, *blocks[0])
        if len(blocks) > 1:
            _add_coupling(K, Lb.start, len(Lb.indep), Lb.J, Lb.V, *blocks[1])
    M = 0.5 * (M + M.T)
    K = 0.5 * (K + K.T)
    R = np.zeros((nx, 6 + system.n_free))
    _rigid_basis_into(st.rb_order, st.rb_hinge_of, st.rb_p_body, st.rb_T_port, st.rb_T_in, Cs, Gs, st.rb_n_free,
                      st.rb_free_col, st.rb_TC, st.rb_body_of_row, theta_index,
                      np.empty((system.n_bodies, 6, 6 + system.n_free)), R)
    if st.csr_plan is None:
        st.csr_plan = _csr_plan(L)
    return Merged(angles, M, K, tuple(L), theta_index, R, tuple(Cs), springs, st.csr_plan)


@nb.njit(cache=True)
def _mul6(A, B, out):
    """out = A @ B for A (6, 6), B (6, n)."""
    for i in range(6):
        for c in range(B.shape[1]):
            t = 0.0
            for k in range(6):
                t += A[i, k] * B[k, c]
            out[i, c] = t


@nb.njit(cache=True)
def _rigid_basis_into(order, hinge_of, p_body, T_port, T_in, C, G, n_free, free_col, TC, body_of_row,
                      theta_index, mot, R):
    """R (nx, 6 + n_free): the linearised rigid motions in merged coordinates, for unit root
    motions (6, at the root origin in the root frame) and unit rotations of each free gimbal
    axis. Each body's rigid motion ``mot[b]`` (6, 6 + n_free), [u, theta] at its component
    origin in its component frame, follows from its parent's down the tree: the parent's port
    motion (``T_port``), in the q frame (``C`` = R_{q <- p}, on u and theta alike), plus the
    hinge's free axes' unit rotations (``G`` = q_triad Qi[:, free], at columns ``free_col``), moved
    to the origin (``T_in``); a body's independent coordinates are ``TC @ mot[b]`` (the rows of
    ``body_of_row``) and each flexible gimbal angle is its own free axis. (Compiled: as numpy
    products over the bodies this was a third of a merge.)"""
    nr = R.shape[1]
    root = order[0]
    for i in range(6):
        for c in range(nr):
            mot[root, i, c] = 1.0 if c == i else 0.0
    m_p = np.empty((6, nr))
    m_q = np.empty((6, nr))
    for k in range(1, len(order)):
        b = order[k]
        h = hinge_of[b]
        _mul6(T_port[h], mot[p_body[h]], m_p)              # the p body's port motion
        for blk in range(2):                                # in the q frame
            for i in range(3):
                for c in range(nr):
                    m_q[3 * blk + i, c] = (C[h, i, 0] * m_p[3 * blk, c] + C[h, i, 1] * m_p[3 * blk + 1, c]
                                           + C[h, i, 2] * m_p[3 * blk + 2, c])
        for j in range(n_free[h]):
            for i in range(3):
                m_q[3 + i, free_col[h, j]] += G[h, i, j]
        _mul6(T_in[h], m_q, mot[b])
    for row in range(R.shape[0]):
        b = body_of_row[row]
        if b >= 0:
            for c in range(nr):
                t = 0.0
                for k in range(6):
                    t += TC[row, k] * mot[b, k, c]
                R[row, c] = t
    for i in range(len(theta_index)):
        R[theta_index[i], 6 + i] = 1.0


def body_coordinates_of_rigid_motion(comp, motion: np.ndarray) -> np.ndarray:
    """Reduced coordinates z (n, k) of a body moving rigidly by ``motion`` (6, k) [u, theta] at
    its component origin."""
    if comp.rigid:
        return motion.copy()
    z = np.zeros((comp.n,) + motion.shape[1:])
    for i, p in enumerate(comp.interface_points):
        z[comp.n_fixed + 6 * i: comp.n_fixed + 6 * i + 6] = transport(p) @ motion
    return z


