"""The characteristic matrix with the state at every connection kept as an unknown.

The condensed matrix ``U_bar`` of eq. 15 multiplies the transfer matrices of every
element from the leaves to the root.  Along a deep tree the products grow like
``(omega^2 m / k)^depth`` and cancel in ``det``: the classic weakness of transfer matrix
methods (seen: a 9-body tree whose ``det`` changes sign ten times within 6e-6 of a root).
Here the output state of every element (and the state at every interior point of a split
beam) is an unknown of its own, with the 12 equations "output = transfer matrix @ input":

    element e with inputs I_1..I_N:   Z_O(e) - sum_r U_r Z_Ir = 0      (12 rows)
    rigid body, r >= 2:               H_1 Z_I1 - H_r Z_Ir = 0          (6 rows, eq. 4)
    root of each tree:                Z_O(root) = its boundary state   (eq. 12-14)

No product of transfer matrices is ever formed.  The matrix ``A(omega)`` is sparse
(each block row touches the blocks of one element), each entry is a single element's
coefficient, and its determinant is computed by a sparse LU with partial pivoting.
Eliminating the connection states (identity pivots) gives back ``U_bar`` exactly, so
``det A = +-det U_bar``: the same roots and the same sign changes, with a constant sign.

For rigid bodies and hinges ``A = A_0 + omega^2 A_2`` exactly; beams add their
(transcendental) segment matrices.  Frequency-independent parts are assembled once; an
evaluation only scales two data vectors, inserts the beam blocks and factorises.
``omega`` may be complex (for the argument-principle count of :mod:`mstmm.eigen`).

References
----------
Rui, Wang, Zhang, *Transfer Matrix Method for Multibody Systems*, Wiley 2018, ch. 4
(overall transfer equation); waviness paper eq. 5-16.
"""

from __future__ import annotations

from typing import Optional

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from mstmm.elements import Beam, Hinge
from mstmm.transfer import (C_CUT, beam_field_matrix, beam_frame, field_expm, hinge_matrix,
                            rigid_matrices)

__all__ = ["ExpandedMatrix"]


def _parity(p: np.ndarray) -> int:
    """+1 or -1: the sign of permutation ``p``, from its number of cycles (pointer
    doubling: every index learns the smallest index of its cycle)."""
    n = p.size
    lab = np.arange(n)
    q = np.asarray(p)
    for _ in range(max(1, int(np.ceil(np.log2(max(n, 2)))) + 1)):
        lab = np.minimum(lab, lab[q])
        q = q[q]
    ncyc = int(np.count_nonzero(lab == np.arange(n)))
    return -1 if (n - ncyc) % 2 else 1


_LU_OPTIONS = dict(DiagPivotThresh=1.0, ColPerm="NATURAL", SymmetricMode=True,
                   PanelSize=1)


def _lu(A):
    """SuperLU of ``A`` in its natural column order with partial pivoting.

    ``panel_size=1``: no panels of columns.  These matrices are short per column
    (12-wide blocks) and SuperLU's default panels (10) cost more than they save (see
    docs/eigen.md for the figures).  The panel changes the rounding, and at near-ties
    the pivot rows: log|det| moves by ~1e-11 and the roots by < 1e-12 (relative).
    ``relax`` keeps its default: ``relax=1`` made SuperLU crash (SIGSEGV, not an
    exception) on exactly singular matrices in a review's reproducer.
    """
    return splu(A, permc_spec="NATURAL", diag_pivot_thresh=1.0, panel_size=1)


try:     # SuperLU's factorisation without splu's checks and without building L and U
    from scipy.sparse.linalg._dsolve._superlu import gstrf as _gstrf
except ImportError:                                               # pragma: no cover
    _gstrf = None


def _raw_csc(arrays, shape):
    """``csc_construct_func`` for SuperLU: keep the raw (data, indices, indptr) arrays."""
    return arrays


def _u_diagonal(lu, n: int) -> np.ndarray:
    """Diagonal of SuperLU's U factor (raw arrays when available: scipy still fills L's
    and U's arrays, but no sparse matrices are built around them)."""
    if _gstrf is None:                                            # pragma: no cover
        return lu.U.diagonal()
    data, indices, indptr = lu.U
    last = indptr[1:n + 1] - 1
    if np.all(last >= indptr[:n]) and np.array_equal(indices[last], _arange(n)):
        return data[last]                 # U's columns end on their diagonal (the rule)
    nz = int(indptr[n])                   # SuperLU's arrays may carry spare room
    data, indices = data[:nz], indices[:nz]
    cols = np.repeat(np.arange(n), np.diff(indptr[:n + 1]))
    on = indices == cols
    d = np.zeros(n, dtype=data.dtype)
    d[cols[on]] = data[on]
    return d


_ARANGE = {}


def _arange(n: int) -> np.ndarray:
    a = _ARANGE.get(n)
    if a is None:
        a = _ARANGE[n] = np.arange(n)
    return a


def _factor(A):
    """The factorisation used for determinants: SuperLU (natural order, partial
    pivoting, no panels, see :func:`_lu`) called directly."""
    if _gstrf is None:                                            # pragma: no cover
        return _lu(A)
    return _gstrf(A.shape[0], A.nnz, A.data, A.indices, A.indptr,
                  csc_construct_func=_raw_csc, ilu=False, options=_LU_OPTIONS)


class _Parity:
    """Sign of SuperLU's row permutation, remembered per permutation on small matrices
    (partial pivoting picks the same rows over stretches of frequency: 72 distinct
    permutations in 111 evaluations on the UFCMT).  Large matrices are not cached: there
    every permutation differs (a review: 2500 of 2500 on a 1000-body chain) and the
    parity is cheap beside the factorisation."""

    MAX_N = 2048
    MAX_ENTRIES = 1024                    # at most 8 MiB of keys

    def __init__(self):
        self.memo = {}

    def __call__(self, p):
        if p.size > self.MAX_N:
            return _parity(p)
        key = p.tobytes()
        v = self.memo.get(key)
        if v is None:
            if len(self.memo) >= self.MAX_ENTRIES:
                self.memo.clear()
            v = self.memo[key] = _parity(p)
        return v


class ExpandedMatrix:
    """Sparse characteristic matrix of a :class:`~mstmm.system.System`.

    Parameters
    ----------
    system : System
    segments : dict, optional
        Beam id -> number of segments (:func:`mstmm.assembly.beam_segments_for`).

    Attributes
    ----------
    n : int
        Number of unknowns (boundary unknowns, then 12 per connection state).
    n_boundary : int
        Unknowns of the condensed ``Z_all`` (eq. 15); they lead the unknown vector.
    """

    def __init__(self, system, segments: Optional[dict] = None,
                 eliminate_hinges: bool = True):
        self.system = system
        topo = self.topo = system.topology
        segments = {eid: int(k) for eid, k in (segments or {}).items() if int(k) > 1}
        self.segments = segments
        comp = self._component_scales()
        nb = topo.n_unknowns
        self.n_boundary = nb
        col = {}                     # element id -> first column of its output state
        interior = {}                # beam id -> first column of its interior states
        c = nb
        roots = set(topo.roots)
        # A hinge's output is its input times its (constant, well-conditioned) transfer
        # matrix: substituted into the element it feeds, which halves the unknowns and
        # multiplies at most one hinge and one body matrix (no chain of products).
        subst = {}
        elim = {eid for eid in topo.order if eliminate_hinges and eid not in roots
                and isinstance(system.by_id[eid], Hinge)}
        for eid in topo.order:
            if eid not in roots and eid not in elim:
                col[eid] = c
                c += 12
            k = segments.get(eid, 1)
            if k > 1:
                interior[eid] = c
                c += 12 * (k - 1)
        self.n = c
        self._col = col
        cs = np.empty(c)
        for b in topo.boundaries:
            cs[b.offset:b.offset + b.size] = comp[list(b.unknown)]
        cs[nb:] = np.tile(comp, (c - nb) // 12)
        self.col_scale = cs

        rows, cols, d0, d2 = [], [], [], []
        beam_terms = []              # (beam, reversed, seg length, row0, source)
        row_scale = []
        r = 0

        def put(r0, c0, blk, blk2=None):
            """Dense block at (r0, c0) (blk2: its omega^2 coefficient)."""
            m, k = blk.shape
            ii, jj = np.meshgrid(np.arange(m), np.arange(k), indexing="ij")
            rows.append((r0 + ii).ravel())
            cols.append((c0 + jj).ravel())
            d0.append(blk.ravel())
            d2.append(np.zeros(m * k) if blk2 is None else blk2.ravel())

        def source(ie):
            """(first column, 12 x size map) of the state at an input end."""
            if ie.kind == "child":
                if ie.child in subst:
                    return subst[ie.child]
                return col[ie.child], np.eye(12)
            b = topo.boundaries[ie.boundary]
            P = np.zeros((12, b.size))
            P[list(b.unknown), np.arange(b.size)] = 1.0
            if ie.kind == "cut" and ie.sign < 0:
                P = C_CUT @ P
            return b.offset, P

        def output(eid):
            if eid in roots:
                b = topo.boundaries[topo.roots.index(eid)]
                P = np.zeros((12, b.size))
                P[list(b.unknown), np.arange(b.size)] = 1.0
                return b.offset, P
            return col[eid], np.eye(12)

        self._input_maps = {}
        for eid in topo.order:
            oe = topo.elements[eid]
            el = system.by_id[eid]
            # where the state at every input end comes from (for mode shapes)
            self._input_maps[eid] = [source(ie) for ie in oe.inputs]
            if eid in elim:
                U = hinge_matrix(el, np.zeros(1))[0]
                sc, SP = source(oe.inputs[0])
                subst[eid] = (sc, U @ SP)
                continue
            oc, OP = output(eid)
            if isinstance(el, Hinge):
                U = hinge_matrix(el, np.zeros(1))[0]
                sc, SP = source(oe.inputs[0])
                put(r, oc, OP)
                put(r, sc, -U @ SP)
                row_scale.append(comp)
                r += 12
            elif isinstance(el, Beam):
                k = segments.get(eid, 1)
                s_len = el.length / k
                sc, SP = source(oe.inputs[0])
                self._input_maps[eid] += [(interior[eid] + 12 * j, np.eye(12))
                                          for j in range(k - 1)]
                for j in range(k):
                    if j < k - 1:
                        tc, TP = interior[eid] + 12 * j, np.eye(12)
                    else:
                        tc, TP = oc, OP
                    put(r, tc, TP)
                    beam_terms.append((el, oe.beam_reversed, s_len, r, sc, SP))
                    row_scale.append(comp)
                    r += 12
                    sc, SP = tc, np.eye(12)
            else:
                at = [ie.at for ie in oe.inputs]
                Us, Hs = rigid_matrices(el, at, oe.out_at, np.array([0.0, 1.0]))
                put(r, oc, OP)
                srcs = [source(ie) for ie in oe.inputs]
                for q, (U, (sc, SP)) in enumerate(zip(Us, srcs)):
                    U0, U1 = U[0], U[1]
                    put(r, sc, -U0 @ SP, -(U1 - U0) @ SP)
                row_scale.append(comp)
                r += 12
                for H, (sc, SP) in zip(Hs[1:], srcs[1:]):
                    sc0, SP0 = srcs[0]
                    put(r, sc0, Hs[0] @ SP0)
                    put(r, sc, -H @ SP)
                    row_scale.append(comp[:6])
                    r += 6
        if r != self.n:
            raise RuntimeError(f"expanded matrix is {r} x {self.n}")   # pragma: no cover
        rs = np.concatenate(row_scale)
        self.row_scale = rs

        # beam blocks: their entries are appended after the constant ones
        b_rows, b_cols = [], []
        for el, rev, s_len, r0, sc, SP in beam_terms:
            m = SP.shape[1]
            ii, jj = np.meshgrid(np.arange(12), np.arange(m), indexing="ij")
            b_rows.append((r0 + ii).ravel())
            b_cols.append((sc + jj).ravel())
        self._beam_terms = beam_terms
        # structural zeros of the constant blocks stay out of the pattern
        nzmask = [(a != 0) | (b != 0) for a, b in zip(d0, d2)]
        rows = [x[m] for x, m in zip(rows, nzmask)]
        cols = [x[m] for x, m in zip(cols, nzmask)]
        d0 = [x[m] for x, m in zip(d0, nzmask)]
        d2 = [x[m] for x, m in zip(d2, nzmask)]
        allr = np.concatenate(rows + b_rows)
        allc = np.concatenate(cols + b_cols)
        nconst = sum(x.size for x in rows)
        lin = allc.astype(np.int64) * self.n + allr
        uniq, inv = np.unique(lin, return_inverse=True)
        self._inv_const = inv[:nconst]
        self._inv_beam = inv[nconst:]
        self.nnz = uniq.size
        self._indices = (uniq % self.n).astype(np.int32)
        ccount = np.bincount((uniq // self.n).astype(np.int64), minlength=self.n)
        self._indptr = np.concatenate([[0], np.cumsum(ccount)]).astype(np.int32)
        scale_entry = cs[allc] / rs[allr]
        self._scale_const = scale_entry[:nconst]
        self._scale_beam = scale_entry[nconst:]
        d0 = np.concatenate(d0) * self._scale_const
        d2 = np.concatenate(d2) * self._scale_const
        self._d0 = np.bincount(self._inv_const, weights=d0, minlength=self.nnz)
        self._d2 = np.bincount(self._inv_const, weights=d2, minlength=self.nnz)
        # beam geometry per term (frame blocks), reused at every frequency
        self._beam_B = []
        for el, rev, s_len, r0, sc, SP in beam_terms:
            R = beam_frame(el, rev)
            B = np.zeros((12, 12))
            for q in range(4):
                B[3 * q:3 * q + 3, 3 * q:3 * q + 3] = R
            self._beam_B.append(B)
        self._rows_u = (self._indices).astype(np.int64)
        self._cols_u = np.repeat(np.arange(self.n), np.diff(self._indptr))
        self._beam_scale0 = self._scale_beam.copy()
        self._d00, self._d20 = self._d0.copy(), self._d2.copy()
        self.eq_rows = np.ones(self.n)
        self.eq_cols = np.ones(self.n)
        self._identity = np.arange(self.n)
        self._templates = {}
        self._scatter = None
        self._parity = _Parity()
        self.evaluations = 0

    def equilibrate(self, omega_samples, iterations: int = 10) -> None:
        """Balance the matrix over a band: Ruiz scaling of the entrywise maximum of
        ``|A|`` over ``omega_samples`` [rad/s].  One constant positive diagonal scaling
        for the whole band, so ``log|det|`` stays continuous in ``omega`` and the roots
        and signs are unchanged; it brings the singular values (used for multiplicities)
        to a common scale."""
        self.eq_rows = np.ones(self.n)
        self.eq_cols = np.ones(self.n)
        self._apply_eq()
        mx = np.zeros(self.nnz)
        for w in np.atleast_1d(omega_samples):
            mx = np.maximum(mx, np.abs(self.data(float(w))))
        r = np.ones(self.n)
        c = np.ones(self.n)
        ri, ci = self._rows_u, self._cols_u
        for _ in range(iterations):
            a = mx * r[ri] * c[ci]
            rm = np.zeros(self.n)
            np.maximum.at(rm, ri, a)
            rm[rm == 0] = 1.0
            r /= np.sqrt(rm)
            a = mx * r[ri] * c[ci]
            cm = np.zeros(self.n)
            np.maximum.at(cm, ci, a)
            cm[cm == 0] = 1.0
            c /= np.sqrt(cm)
        self.eq_rows, self.eq_cols = r, c
        self._apply_eq()

    def _apply_eq(self):
        f = self.eq_rows[self._rows_u] * self.eq_cols[self._cols_u]
        self._d0 = self._d00 * f
        self._d2 = self._d20 * f
        self._scale_beam = self._beam_scale0 * f[self._inv_beam]

    # ------------------------------------------------------------------ helpers
    def _component_scales(self) -> np.ndarray:
        sysm = self.system
        L0 = sysm.length_scale
        ks = []
        for h in sysm.hinges:
            ks += [k for k in h.k if np.isfinite(k)]
        for b in sysm.bodies:
            if isinstance(b, Beam):
                ks.append(b.E * b.A / b.length)
        k0 = float(np.exp(np.mean(np.log(ks)))) if ks else 1.0
        F0 = k0 * L0
        return np.array([L0] * 3 + [1.0] * 3 + [F0 * L0] * 3 + [F0] * 3)

    def data(self, omega) -> np.ndarray:
        """Scaled nonzero entries at one (real or complex) ``omega`` [rad/s]."""
        return self.data_many([omega])[0]

    def data_many(self, omegas) -> np.ndarray:
        """Scaled nonzero entries at many (real or complex) ``omegas`` at once, shape
        ``(len(omegas), nnz)``: one field matrix and one batched matrix exponential per
        beam segment for the whole batch."""
        w = np.atleast_1d(np.asarray(omegas))
        w = w.astype(complex if np.iscomplexobj(w) else float)
        d = self._d0[None, :] + (w * w)[:, None] * self._d2[None, :]
        if not self._beam_terms or w.size == 0:
            return d
        nw, nt = w.size, len(self._beam_terms)
        F = np.stack([beam_field_matrix(el, w) * s_len
                      for el, rev, s_len, *_ in self._beam_terms], axis=1)
        E = field_expm(F.reshape(nw * nt, 12, 12)).reshape(nw, nt, 12, 12)
        vals = [(-(B @ E[:, t] @ B.T) @ SP).reshape(nw, -1)
                for t, ((el, rev, s_len, r0, sc, SP), B)
                in enumerate(zip(self._beam_terms, self._beam_B))]
        v = np.concatenate(vals, axis=1) * self._scale_beam[None, :]
        if self._scatter is None:     # beam entry -> its place among the nonzeros
            k = self._inv_beam.size
            self._scatter = sp.csr_matrix((np.ones(k), (np.arange(k), self._inv_beam)),
                                          shape=(k, self.nnz))
        return d + (self._scatter.T @ v.T).T

    def matrix(self, omega) -> sp.csc_matrix:
        """Scaled sparse ``A(omega)`` (CSC): columns times the unknowns' physical scales,
        rows divided by the equations' (positive constants: the same roots and signs)."""
        return self._filled(self.data(omega))

    def _filled(self, d) -> sp.csc_matrix:
        """The CSC template of ``d``'s dtype holding the entries ``d`` (built and checked
        once per dtype, then refilled)."""
        key = d.dtype.char
        tpl = self._templates.get(key)
        if tpl is None:
            tpl = sp.csc_matrix((d, self._indices, self._indptr), shape=(self.n, self.n))
            self._templates[key] = tpl
        else:
            tpl.data = d
        return tpl

    def dense(self, omega) -> np.ndarray:
        return self.matrix(omega).toarray()

    def slogdet(self, omega, data=None):
        """``(sign, log|det|)`` of the scaled matrix at one ``omega`` (sign complex for
        complex ``omega``).  A singular factorisation gives ``(0, -inf)``.  ``data``: the
        matrix's entries at ``omega`` when already computed (:meth:`data_many`)."""
        self.evaluations += 1
        A = self.matrix(omega) if data is None else self._filled(data)
        try:
            lu = _factor(A)
        except RuntimeError:                 # exactly singular
            return 0.0, -np.inf
        u = _u_diagonal(lu, self.n)
        if np.any(u == 0):
            return 0.0, -np.inf
        pc = lu.perm_c
        sgn = self._parity(lu.perm_r) * (1 if np.array_equal(pc, self._identity)
                                         else _parity(pc))
        if np.iscomplexobj(u):
            ph = np.exp(1j * np.angle(u).sum())
            return sgn * ph, float(np.log(np.abs(u)).sum())
        return float(sgn * np.prod(np.sign(u))), float(np.log(np.abs(u)).sum())

    def slogdet_many(self, omegas):
        """Vector version of :meth:`slogdet` over real ``omegas``."""
        omegas = np.atleast_1d(np.asarray(omegas, dtype=float))
        sign = np.empty(omegas.size)
        logd = np.empty(omegas.size)
        # entries in chunks (bounded memory on large models), factorisations one by one
        chunk = max(1, min(omegas.size, int(4e6 // max(self.nnz, 1))))
        for i0 in range(0, omegas.size, chunk):
            D = self.data_many(omegas[i0:i0 + chunk])
            for j, dj in enumerate(D):
                sign[i0 + j], logd[i0 + j] = self.slogdet(float(omegas[i0 + j]), data=dj)
        return sign, logd

    def svals(self, omega) -> np.ndarray:
        """Singular values of the dense scaled matrix (for multiplicities; costly)."""
        self.evaluations += 1
        return scipy.linalg.svd(self.dense(omega), compute_uv=False, check_finite=False)

    # ------------------------------------------------------------------ shapes
    def states(self, x: np.ndarray) -> dict:
        """Element id -> state vectors at its input ends (then, for a split beam, at the
        start of every further segment), from a solution ``x`` of the unknowns."""
        return {eid: [P @ x[c:c + P.shape[1]] for c, P in maps]
                for eid, maps in self._input_maps.items()}

    def null_vectors(self, omega: float, multiplicity: int = 1,
                     iterations: int = 3) -> np.ndarray:
        """Null space of ``A(omega)`` at a root: ``multiplicity`` unknown vectors
        (physical units), by inverse iteration on ``A^T A`` with the sparse LU at the
        root (the right singular vectors of the smallest singular values).

        Returns
        -------
        ndarray, shape (n, multiplicity)
        """
        try:
            lu = _lu(self.matrix(float(omega)))
        except RuntimeError:        # exactly singular: a shift well below the root error
            lu = _lu(self.matrix(float(omega) * (1 + 1e-11)))
        rng = np.random.default_rng(0)
        Y = rng.standard_normal((self.n, multiplicity))
        for _ in range(iterations):
            # inverse iteration on A^T A (singular vectors; A itself is not normal, and
            # plain inverse iteration converges only at the ratio of its eigenvalues)
            Y = lu.solve(lu.solve(Y, trans="T"))
            Y, _ = np.linalg.qr(Y)
        return Y * (self.col_scale * self.eq_cols)[:, None]
