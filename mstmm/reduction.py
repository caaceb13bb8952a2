"""Sparse constraint elimination and static condensation (for :mod:`mstmm.global_form`).

``A x = 0`` (rigid hinge directions) is eliminated by a master-slave transformation
``x = T y`` built per connected group of constrained DOFs: a pivoted QR of that group's
rows picks the slaves (massless DOFs preferred), ``x_S = -A_S^-1 A_F x_F``.  Unlike a
dense null-space basis of ``A``, ``T`` couples only DOFs that a constraint couples, so
the stiff elements of one part are not smeared over the whole model.  Then the massless
coordinates ``z`` are condensed statically, ``z = G q`` with
``G = -K_zz^-1 K_zq``, one connected massless cluster at a time.

References
----------
R. D. Cook, D. S. Malkus, M. E. Plesha, R. J. Witt, *Concepts and Applications of Finite
Element Analysis*, 4th ed., Wiley 2002, sec. 9.3 (constraints by transformation), 11.10
(static condensation of massless DOFs, Guyan reduction).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

#: Relative size of a QR pivot of the constraint rows below which a row is redundant.
RANK_RTOL = 1e-10
#: Jacobi-scaled eigenvalue of the massless stiffness below this means a mechanism.
MECHANISM_TOL = 1e-12


def csr(rows, cols, vals, shape):
    """CSR matrix from lists of COO pieces (duplicates summed)."""
    if rows:
        r, c, v = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    else:
        r = c = np.zeros(0, int)
        v = np.zeros(0)
    A = sp.csr_array((v, (r, c)), shape=shape)
    A.sum_duplicates()
    A.eliminate_zeros()
    return A


def sym(A):
    return ((A + A.T) * 0.5).tocsr()


class Triplets:
    """COO pieces of one sparse matrix under assembly."""

    def __init__(self):
        self.rows, self.cols, self.vals = [], [], []

    def block(self, idx, B):
        idx = np.asarray(idx)
        B = np.asarray(B, dtype=float)
        nz = B != 0.0
        if nz.any():
            r, c = np.nonzero(nz)
            self.rows.append(idx[r])
            self.cols.append(idx[c])
            self.vals.append(B[r, c])

    def extend(self, other):
        self.rows += other.rows
        self.cols += other.cols
        self.vals += other.vals

    def coo(self):
        """``(rows, cols, vals)`` concatenated."""
        if not self.rows:
            return np.zeros(0, int), np.zeros(0, int), np.zeros(0)
        return (np.concatenate(self.rows), np.concatenate(self.cols),
                np.concatenate(self.vals))

    def add_coo(self, A):
        """Add a ``(rows, cols, vals)`` triple or a sparse matrix."""
        if not isinstance(A, tuple):
            A = sp.coo_array(A)
            A = (A.row, A.col, A.data)
        if len(A[0]):
            self.rows.append(A[0])
            self.cols.append(A[1])
            self.vals.append(A[2])

    def matmul(self, X):
        """``A @ X`` without forming ``A`` (dense ``X`` with the full number of rows)."""
        out = np.zeros((X.shape[0],) + X.shape[1:])
        if self.rows:
            r, c, v = self.coo()
            key = r.astype(np.int64) * X.shape[0] + c
            u, inv = np.unique(key, return_inverse=True)
            v = np.bincount(inv, weights=v)      # duplicates summed first (exact zeros)
            r, c = u // X.shape[0], u % X.shape[0]
            np.add.at(out, r, v[:, None] * X[c] if X.ndim == 2 else v * X[c])
        return out

    def csr(self, n):
        return csr(self.rows, self.cols, self.vals, (n, n))


@dataclass
class Elimination:
    """``x = T y`` with ``y = x[free]``; then ``y = U w`` (``U`` None: the identity)
    mixes massless masters a massive slave depends on; ``massless_w`` flags ``w``."""

    T: sp.csr_array
    free: np.ndarray
    identity: bool
    U: Optional[sp.csr_array]
    massless_w: np.ndarray

    def to_w(self, X):
        """Full matrix -> ``w`` coordinates: ``U^T T^T X T U``."""
        Y = X if self.identity else self.T.T @ X @ self.T
        if self.U is not None:
            Y = self.U.T @ Y @ self.U
        return sp.csr_array(Y)

    def w_to_full(self, w):
        y = w if self.U is None else self.U @ w
        return y if self.identity else self.T @ y


def eliminate(A, massless) -> Elimination:
    """Master-slave elimination of ``A x = 0`` (``A`` sparse, ``massless`` flags x)."""
    n = A.shape[1]
    slave_r, slave_c, slave_v, slaves = [], [], [], []
    if A.shape[0]:
        Ac_all = A.tocsc()
        used = np.flatnonzero(np.diff(Ac_all.indptr))
        P = abs(Ac_all[:, used])
        ncomp, lab = connected_components((P.T @ P).tocsr(), directed=False)
        Ar = A.tocsr()
        # each row belongs to the group of its first column
        first = Ar.indices[Ar.indptr[:-1][np.diff(Ar.indptr) > 0]]
        row_ids = np.flatnonzero(np.diff(Ar.indptr) > 0)
        group_of_col = np.full(n, -1)
        group_of_col[used] = lab
        row_group = group_of_col[first]
        for c in range(ncomp):
            cols = used[lab == c]
            Ac = Ar[row_ids[row_group == c]][:, cols].toarray()
            w = np.where(massless[cols], 16.0, 1.0)      # prefer massless slaves
            _, R, piv = sla.qr(Ac * w, pivoting=True, mode="economic")
            d = np.abs(np.diag(R))
            rank = int(np.sum(d > RANK_RTOL * d[0])) if d.size else 0
            if rank == 0:
                continue
            X = sla.solve_triangular(R[:rank, :rank], R[:rank, rank:])
            X = X * w[piv[:rank]][:, None] / w[piv[rank:]][None, :]
            X[np.abs(X) <= 1e-15 * np.abs(X).max(initial=0.0)] = 0.0
            S, F = cols[piv[:rank]], cols[piv[rank:]]
            slaves.append(S)
            ii, jj = np.nonzero(X)
            slave_r.append(S[ii])
            slave_c.append(F[jj])
            slave_v.append(-X[ii, jj])
    slaves = np.concatenate(slaves) if slaves else np.zeros(0, int)
    free_mask = np.ones(n, bool)
    free_mask[slaves] = False
    free = np.flatnonzero(free_mask)
    col_of = np.full(n, -1)
    col_of[free] = np.arange(free.size)
    rows, cols, vals = [free], [np.arange(free.size)], [np.ones(free.size)]
    if slave_r:
        rows.append(np.concatenate(slave_r))
        cols.append(col_of[np.concatenate(slave_c)])
        vals.append(np.concatenate(slave_v))
    T = csr(rows, cols, vals, (n, free.size))
    # massless masters on which a massive slave depends: mix them (a local SVD)
    mless = massless[free].copy()
    massive_slaves = slaves[~massless[slaves]] if slaves.size else slaves
    U = None
    if massive_slaves.size and mless.any():
        Xs = T[massive_slaves][:, np.flatnonzero(mless)]
        J = np.flatnonzero(mless)[np.flatnonzero(np.diff(Xs.tocsc().indptr))]
        if J.size:
            Xd = T[massive_slaves][:, J].toarray()
            Xd = Xd[np.abs(Xd).sum(1) > 0]
            _, sv, Vt = sla.svd(Xd)
            rank = int(np.sum(sv > RANK_RTOL * sv[0]))
            V = Vt.T                            # [massive combinations, massless ones]
            nf = free.size
            rest = np.setdiff1d(np.arange(nf), J)
            ii, jj = np.meshgrid(np.arange(J.size), np.arange(J.size), indexing="ij")
            U = csr([rest, J[ii.ravel()]], [rest, J[jj.ravel()]],
                    [np.ones(rest.size), V.ravel()], (nf, nf))
            mless[J[:rank]] = False
            mless[J[rank:]] = True
    return Elimination(T, free, slaves.size == 0, U, mless)


@dataclass
class Condensed:
    """Reduced matrices and the maps ``x = basis @ q``, ``q = left @ x`` (admissible)."""

    K: sp.csr_array
    M: sp.csr_array
    C: Optional[sp.csr_array]
    basis: sp.csr_array
    left: sp.csr_array
    Sw: sp.csr_array          # w = Sw @ q

    def damping(self, Cp, el: "Elimination"):
        """The reduced damping (quasi-static condensation), ``Sw^T C_w Sw``."""
        return sym(self.Sw.T @ el.to_w(Cp) @ self.Sw)


def singular_direction(Kzz: np.ndarray):
    """A null direction of the massless stiffness ``Kzz`` (a mechanism), or None."""
    d = np.diag(Kzz).copy()
    dmax = max(d.max(), 0.0)
    zero = d <= 1e-14 * dmax if dmax > 0 else np.ones(d.size, bool)
    if zero.any():
        return np.eye(d.size)[np.flatnonzero(zero)[0]]
    sc = 1.0 / np.sqrt(d)
    ev, V = np.linalg.eigh(Kzz * sc[:, None] * sc[None, :])
    return None if ev[0] > MECHANISM_TOL else sc * V[:, 0]


def condense(Kp, Mp, Cp, el: Elimination, mechanism: Callable) -> Condensed:
    """Static condensation of the massless ``w`` coordinates (``Cp`` None: the damping
    later, :meth:`Condensed.damping`).

    ``mechanism(w)`` is called with a null direction (in ``w`` coordinates) of a
    singular massless cluster; it is expected to raise.
    """
    Kw, Mw = el.to_w(Kp), el.to_w(Mp)
    z = np.flatnonzero(el.massless_w)
    q = np.flatnonzero(~el.massless_w)
    nw = Kw.shape[0]
    if z.size == 0:
        K, M = sym(Kw), sym(Mw)
        Sw = sp.identity(nw, format="csr")
    else:
        Kzz = Kw[z][:, z].tocsr()
        Kzq = Kw[z][:, q].tocsr()
        ncomp, lab = connected_components(abs(Kzz), directed=False)
        gr, gc, gv = [], [], []
        for c in range(ncomp):
            loc = np.flatnonzero(lab == c)
            Kc = Kzz[loc][:, loc].toarray()
            v = singular_direction(Kc)
            if v is not None:
                w = np.zeros(nw)
                w[z[loc]] = v
                mechanism(w)
            B = Kzq[loc]
            bc = np.flatnonzero(np.diff(B.tocsc().indptr))
            if bc.size == 0:
                continue
            G = -sla.solve(Kc, B[:, bc].toarray(), assume_a="sym")
            ii, jj = np.nonzero(G)
            gr.append(loc[ii])
            gc.append(bc[jj])
            gv.append(G[ii, jj])
        G = csr(gr, gc, gv, (z.size, q.size))
        K = sym(Kw[q][:, q] + Kw[q][:, z] @ G)      # Schur complement
        M = sym(Mw[q][:, q])                        # the massless part carries no mass
        Sw = sp.vstack([sp.identity(q.size, format="csr"), G]).tocsr()
        Sw = Sw[np.argsort(np.concatenate([q, z]))]  # rows back in w order
    basis = Sw if el.U is None else el.U @ Sw
    if not el.identity:
        basis = el.T @ basis
    n = Kp.shape[0]
    nf = el.free.size
    sel = csr([np.arange(nf)], [el.free], [np.ones(nf)], (nf, n))
    left = sel if el.U is None else el.U.T @ sel
    out = Condensed(K, M, None, sp.csr_array(basis), sp.csr_array(left)[q], Sw)
    if Cp is not None:
        out.C = out.damping(Cp, el)
    return out
