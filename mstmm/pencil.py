"""Accurate eigenvalues of the symmetric definite pencil ``K x = lambda M x``.

The global model (:mod:`mstmm.global_form`) has a very wide spectrum: short stiff beam
elements whose rotations carry almost no mass push ``lambda_max / lambda_1`` past 1e14
(1e18 with 64 elements per beam).  A backward-stable solver of ``K x = lambda M x``
errs by ``~eps lambda_max`` absolutely, i.e. the lowest modes are wrong in the third
digit.  Three devices keep every low eigenvalue accurate to ~1e-11 relative (measured
against 77-digit references, ``benchmarks/bench_oracle.py``):

1. **Inverse form.**  ``M x = mu (K + s M) x`` with ``mu = 1 / (lambda + s)`` (``s = 0``
   for a grounded model) errs by ``~eps mu_max`` absolutely: the low modes are the large
   ``mu`` and come out with a relative error ``~eps lambda / lambda_1`` instead of
   ``eps lambda_max / lambda``.  The top of the spectrum is taken from the standard form.
2. **Compensated Rayleigh quotients.**  The double-precision vectors are good, but their
   eigenvalues are still off by up to ~1e-6 (Cholesky of ``K`` with its 1e16 entries).
   The Rayleigh quotient ``x^T K x / x^T M x`` is stationary at an eigenvector, so it is
   second-order accurate, provided ``K x`` is formed without the cancellation of those
   large entries: products and sums are done in double-double arithmetic
   (error-free ``TwoProduct``/``TwoSum``).
3. **Sparse band solves.**  For large models, shift-invert Lanczos
   (:func:`scipy.sparse.linalg.eigsh`) on the band, with the number of eigenvalues below
   each band edge counted independently by Sylvester's law of inertia from an
   ``LDL^T`` factorisation of ``K - sigma M`` (a Sturm count).

References
----------
T. J. Dekker, "A floating-point technique for extending the available precision",
Numer. Math. 18 (1971) 224-242 (TwoProduct by splitting).
T. Ogita, S. M. Rump, S. Oishi, "Accurate sum and dot product", SIAM J. Sci. Comput. 26
(2005) 1955-1988 (algorithms Sum2/Dot2).
B. N. Parlett, *The Symmetric Eigenvalue Problem*, SIAM 1998, ch. 3.1 (Sylvester's
inertia), 4.6 (Rayleigh quotient accuracy), 15 (pencils).
T. Ericsson, A. Ruhe, "The spectral transformation Lanczos method", Math. Comp. 35
(1980) 1251-1268.
"""

from __future__ import annotations

import logging
import resource
import time

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

logger = logging.getLogger(__name__)

_SPLIT = 134217729.0          # 2^27 + 1: Veltkamp splitting of a double
EPS = np.finfo(float).eps
#: Columns per block in the compensated products (bounds the temporary memory).
_BLOCK = 16


# ---------------------------------------------------------------------- double-double
def two_sum(a, b):
    """``s + e == a + b`` exactly, ``s = fl(a + b)`` (Knuth)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


def two_prod(a, b):
    """``p + e == a * b`` exactly, ``p = fl(a * b)`` (Dekker; no FMA needed)."""
    p = a * b
    c = _SPLIT * a
    ah = c - (c - a)
    al = a - ah
    c = _SPLIT * b
    bh = c - (c - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


class _RowPlan:
    """Positions of a CSR matrix's entries, grouped by their rank inside the row, so the
    row sums can be accumulated with one vectorised TwoSum per rank."""

    def __init__(self, A):
        A = sp.csr_array(A)
        A.sum_duplicates()
        A.sort_indices()
        self.A = A
        counts = np.diff(A.indptr)
        rows = np.repeat(np.arange(A.shape[0]), counts)
        rank = np.arange(A.nnz) - np.repeat(A.indptr[:-1], counts)
        order = np.argsort(rank, kind="stable")
        bounds = np.searchsorted(rank[order], np.arange(counts.max(initial=0) + 1))
        self.groups = [(rows[order[a:b]], order[a:b]) for a, b in zip(bounds[:-1], bounds[1:])]

    def reuse(self, A):
        """This plan for another matrix of the same sparsity pattern, else None."""
        A = sp.csr_array(A)
        A.sort_indices()
        if (A.shape == self.A.shape and np.array_equal(A.indptr, self.A.indptr)
                and np.array_equal(A.indices, self.A.indices)):
            new = object.__new__(_RowPlan)
            new.A, new.groups = A, self.groups
            return new
        return None


def dd_matmul(A, V, plan=None):
    """``A @ V`` in double-double: ``hi + lo`` with ~2x double precision.

    Parameters
    ----------
    A : sparse matrix, shape (n, m)
    V : ndarray, shape (m, p)

    Returns
    -------
    hi, lo : ndarray, shape (n, p)
    """
    plan = plan or _RowPlan(A)
    A = plan.A
    V = np.asarray(V, dtype=float)
    hi = np.zeros((A.shape[0], V.shape[1]))
    lo = np.zeros_like(hi)
    for c0 in range(0, V.shape[1], _BLOCK):
        Vb = V[:, c0:c0 + _BLOCK]
        P, E = two_prod(A.data[:, None], Vb[A.indices])
        s = np.zeros((A.shape[0], Vb.shape[1]))
        e = np.zeros_like(s)
        for rows, pos in plan.groups:
            s[rows], err = two_sum(s[rows], P[pos])
            e[rows] += err + E[pos]
        hi[:, c0:c0 + _BLOCK], lo[:, c0:c0 + _BLOCK] = two_sum(s, e)
    return hi, lo


def dd_column_dots(V, hi, lo):
    """``sum_i V[i, j] (hi[i, j] + lo[i, j])`` for every column, compensated (pairwise
    TwoSum reduction of the exact products)."""
    s, e = two_prod(V, hi)
    e = e + V * lo
    while s.shape[0] > 1:
        if s.shape[0] % 2:
            s = np.vstack([s, np.zeros((1, s.shape[1]))])
            e = np.vstack([e, np.zeros((1, e.shape[1]))])
        t, err = two_sum(s[0::2], s[1::2])
        e = e[0::2] + e[1::2] + err
        s = t
    return (s[0] + e[0]) if s.shape[0] else np.zeros(V.shape[1])


def rayleigh_quotients(K, M, X, plans=(None, None)):
    """Compensated ``x^T K x / x^T M x`` of every column of ``X`` (shape (n, p))."""
    kh, kl = dd_matmul(K, X, plans[0])
    mh, ml = dd_matmul(M, X, plans[1])
    return dd_column_dots(X, kh, kl) / dd_column_dots(X, mh, ml)


# ---------------------------------------------------------------------- Sturm counts
class ShiftedFactor:
    """Sparse ``LDL^T`` of ``K - sigma M`` (SuperLU with symmetric, diagonal pivoting).

    ``negative`` is the number of eigenvalues of the pencil below ``sigma`` (Sylvester's
    law of inertia: ``K - sigma M`` and ``D`` have the same inertia); ``solve`` applies
    ``(K - sigma M)^-1``.
    """

    def __init__(self, K, M, sigma):
        A = sp.csc_matrix(K - sigma * M)
        self.sigma = float(sigma)
        self.lu = spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                            options=dict(SymmetricMode=True))
        if not np.array_equal(self.lu.perm_r, self.lu.perm_c):
            raise np.linalg.LinAlgError("SuperLU pivoted off the diagonal: no LDL^T")
        d = self.lu.U.diagonal()
        if not np.all(np.isfinite(d)) or np.any(d == 0.0):
            raise np.linalg.LinAlgError(f"K - sigma M is singular at sigma = {sigma:g}")
        self.negative = int(np.count_nonzero(d < 0.0))

    def solve(self, b):
        return self.lu.solve(np.asarray(b, dtype=float))


def shifted_factor(K, M, sigma, spread):
    """:class:`ShiftedFactor` at ``sigma``, nudged by ``1e-9 spread`` if it is singular."""
    for k in range(4):
        try:
            return ShiftedFactor(K, M, sigma + k * 1e-9 * spread * (-1) ** k)
        except (RuntimeError, np.linalg.LinAlgError):
            continue
    raise np.linalg.LinAlgError(f"no usable LDL^T of K - sigma M near sigma = {sigma:g}")


def eigsh_above(K, M, factor, k, ncv=None):
    """The ``k`` eigenpairs just above ``factor.sigma`` by shift-invert Lanczos.

    Returns
    -------
    lam : ndarray, shape (k,)  ascending
    X : ndarray, shape (n, k)  ``X^T M X = I``
    """
    n = K.shape[0]
    op = spla.LinearOperator((n, n), matvec=factor.solve, dtype=float)
    ncv = ncv or min(n, max(2 * k + 1, k + 32))
    lam, X = spla.eigsh(K, k=k, M=M, sigma=factor.sigma, which="LA", OPinv=op, ncv=ncv)
    order = np.argsort(lam)
    return lam[order], X[:, order]


# ---------------------------------------------------------------------- the solver
#: Reduced models up to this size are solved densely (LAPACK); larger ones by
#: shift-invert Lanczos on the requested band.
DENSE_MAX = 1500
#: Relative margin of a band solve: modes this close outside the band are computed too
#: (then dropped after refinement), so no mode is lost at an edge.
_GUARD = 1e-3
#: Refinement that moves an eigenvalue by more than this (relative) is reported: the
#: double-precision vector it refined was poor.
_REFINE_WARN = 1e-3


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


class Pencil:
    """Eigenpairs of ``K x = lambda M x`` (``K`` positive semi-definite, ``M`` positive
    definite, both sparse) with every low eigenvalue refined (see the module doc).

    Parameters
    ----------
    K, M : sparse matrix, shape (n, n)
    grounded : bool
        False: exactly 6 rigid-body modes (``lambda = 0``), which are set to 0.
    name : str
        For messages.
    say : callable, optional
        Progress messages (large models).

    like : Pencil, optional
        A pencil of the same sparsity pattern whose row plans can be reused.

    Results are cached; ``lam`` arrays are ascending, ``X`` are ``M``-orthonormal.
    """

    def __init__(self, K, M, *, grounded=True, name="model", say=None, like=None):
        self.K, self.M = sp.csr_array(K), sp.csr_array(M)
        self.grounded = bool(grounded)
        self.name = name
        self.say = say or (lambda msg: logger.debug(msg))
        self._cache = {}
        self._plans = None
        self._dense = {}
        if like is not None and like._plans is not None:     # same pattern: reuse
            plans = (like._plans[0].reuse(self.K), like._plans[1].reuse(self.M))
            if all(p is not None for p in plans):
                self._plans = plans

    @property
    def n(self) -> int:
        return self.K.shape[0]

    @property
    def K_dense(self) -> np.ndarray:
        if "K" not in self._dense:
            self._dense["K"] = self.K.toarray()
        return self._dense["K"]

    @property
    def M_dense(self) -> np.ndarray:
        if "M" not in self._dense:
            self._dense["M"] = self.M.toarray()
        return self._dense["M"]

    def shift(self):
        """``s`` of the inverse form ``M x = mu (K + s M) x``: 0 for a grounded model,
        else far below the elastic spectrum yet clear of round-off (1e-8 of the
        largest diagonal ratio)."""
        if "shift" not in self._cache:
            s = 0.0
            if not self.grounded:
                s = 1e-8 * self.scale()
            self._cache["shift"] = s
        return self._cache["shift"]

    def scale(self):
        dk, dm = self.K.diagonal(), self.M.diagonal()
        ok = dm > 0
        return float(np.max(dk[ok] / dm[ok])) if ok.any() else 1.0

    def refine(self, lam, X):
        """Compensated Rayleigh quotients of the columns of ``X``; re-sorted."""
        if X.shape[1] == 0:
            return lam, X
        if self._plans is None:
            self._plans = (_RowPlan(self.K), _RowPlan(self.M))
        rq = rayleigh_quotients(self.K, self.M, X, self._plans)
        moved = np.abs(rq - lam) > _REFINE_WARN * np.abs(rq)
        if not self.grounded:
            moved &= rq > 1e-6 * np.sort(rq)[min(6, rq.size - 1)]   # not the rigid modes
        if moved.any():
            logger.warning("%s: refinement moved %d eigenvalue(s) by more than %g "
                           "(relative): their vectors were poor", self.name,
                           int(moved.sum()), _REFINE_WARN)
        order = np.argsort(rq, kind="stable")
        X = X[:, order]
        norms = np.sqrt(np.einsum("ij,ij->j", X, self.M @ X))
        return rq[order], X / norms

    def dense_inverse(self, mu_range=None, index_range=None, vectors=True):
        """``M x = mu (K + s M) x`` densely (Jacobi scaled); returns lam, X (M-normed)."""
        K, M = self.K_dense, self.M_dense
        s = self.shift()
        for attempt in range(2):
            Ks = K + s * M if s else K
            d = 1.0 / np.sqrt(np.abs(np.diag(Ks)))
            A = M * d[:, None] * d[None, :]
            B = Ks * d[:, None] * d[None, :]
            kw = {}
            if mu_range is not None:
                kw["subset_by_value"] = mu_range
            if index_range is not None:
                kw["subset_by_index"] = index_range
            try:
                out = sla.eigh(A, B, eigvals_only=not vectors, **kw)
                break
            except np.linalg.LinAlgError:
                if s:
                    raise
                s = 1e-8 * self.scale()          # K singular: a floating part
                self._cache["shift"] = s
        mu, V = (out, None) if not vectors else out
        mu = mu[::-1]
        good = mu > 0
        lam = np.full(mu.size, np.inf)
        lam[good] = 1.0 / mu[good] - s
        X = None
        if vectors:
            V = (d[:, None] * V)[:, ::-1]
            X = V / np.sqrt(np.where(good, mu, 1.0))      # x^T K_s x = 1 -> M-normed
        return lam, X, mu

    def dense_standard(self, vectors=False):
        K, M = self.K_dense, self.M_dense
        d = 1.0 / np.sqrt(np.diag(M))
        out = sla.eigh(K * d[:, None] * d[None, :], M * d[:, None] * d[None, :],
                       eigvals_only=not vectors)
        if vectors:
            lam, V = out
            return lam, d[:, None] * V
        return out, None

    def spectrum(self, vectors):
        """The whole spectrum densely: inverse form (refined) below the crossover,
        standard form above it."""
        key = ("spectrum", vectors)
        if key in self._cache:
            return self._cache[key]
        if ("spectrum", True) in self._cache:
            return self._cache[("spectrum", True)]
        n = self.n
        if n == 0:
            out = (np.zeros(0), np.zeros((0, 0)))
            self._cache[key] = out
            return out
        if n > DENSE_MAX:
            logger.warning("%s: dense solve of the whole spectrum of %d DOFs (give a band, "
                           "fmax_hz, to use the sparse solver)", self.name, n)
        s = self.shift()
        lam_i, X_i, mu = self.dense_inverse(vectors=True)
        lam_s, X_s = self.dense_standard(vectors=vectors)
        # error models: inverse ~eps (lam + s)^2 mu_max, standard ~eps lam_max
        mu_max = mu[0] if mu.size and mu[0] > 0 else np.inf
        low = np.isfinite(lam_i) & ((lam_i + s) ** 2 * mu_max <= max(lam_s[-1], 0.0))
        n_low = int(np.argmin(low)) if not low.all() else n
        lam_lo, X_lo = self.refine(lam_i[:n_low], X_i[:, :n_low])
        lam = np.concatenate([lam_lo, lam_s[n_low:]])
        X = None
        if vectors:
            X = np.hstack([X_lo, X_s[:, n_low:]])
        lam, X = self.zero_rigid(lam, X)
        out = (lam, X)
        self._cache[key] = out
        return out

    def zero_rigid(self, lam, X, first_index=0):
        """An ungrounded model has exactly 6 rigid-body modes (mechanisms are rejected
        at assembly); their computed values are round-off: set them to 0."""
        if not self.grounded and first_index < 6:
            lam = lam.copy()
            lam[:max(0, min(6 - first_index, lam.size))] = 0.0
        return lam, X

    def band(self, lam_lo, lam_hi, vectors):
        """Eigenpairs with ``lam_lo <= lam <= lam_hi`` (plus guard modes), refined.

        Returns lam, X (None without vectors), index of the first one."""
        key = ("band", lam_lo, lam_hi, vectors)
        if key in self._cache:
            return self._cache[key]
        if ("band", lam_lo, lam_hi, True) in self._cache:
            return self._cache[("band", lam_lo, lam_hi, True)]
        n = self.n
        from_below = not self.grounded or lam_lo <= 0.0
        lo = -np.inf if from_below else lam_lo * (1 - _GUARD)
        hi = lam_hi * (1 + _GUARD)
        if n <= DENSE_MAX:
            out = self._dense_band(lo, hi)
        else:
            out = self._sparse_band(lo, hi)
        self._cache[key] = out
        return out

    def _dense_band(self, lo, hi):
        s = self.shift()
        if self.n == 0:
            return np.zeros(0), np.zeros((0, 0)), 0
        mu_lo = 1.0 / (hi + s)
        mu_hi = np.inf if not np.isfinite(lo) or lo + s <= 0 else 1.0 / (lo + s)
        lam, X, mu = self.dense_inverse(mu_range=(mu_lo, mu_hi), vectors=True)
        # the inverse form is good to ~eps (lam + s)^2 mu_max / lam relative: far too
        # wide a band (modes near the top of the spectrum) needs the standard form
        mu_max = mu[0] if (mu.size and not np.isfinite(mu_hi)) else \
            (1.0 / (lo + s) if np.isfinite(lo) and lo + s > 0 else np.inf)
        if mu.size and self.n * EPS * (hi + s) * mu_max > 1e-4:
            lam_all, X_all = self.spectrum(True)
            keep = np.flatnonzero(lam_all <= hi) if not np.isfinite(lo) else \
                np.flatnonzero((lam_all >= lo) & (lam_all <= hi))
            first = int(keep[0]) if keep.size else 0
            return lam_all[keep], X_all[:, keep], first
        lam, X = self.refine(lam, X)
        first = 0
        if np.isfinite(lo) and lo + s > 0:
            first = self.count_below(lo)
        lam, X = self.zero_rigid(lam, X, first)
        return lam, X, first

    def count_below(self, lam):
        """Number of eigenvalues below ``lam`` (dense: inertia of ``K - lam M``)."""
        if self.n > DENSE_MAX:
            return shifted_factor(self.K, self.M, lam, self.scale()).negative
        K, M = self.K_dense, self.M_dense
        d = 1.0 / np.sqrt(np.diag(M))
        A = (K - lam * M) * d[:, None] * d[None, :]
        _, D, _ = sla.ldl(A)
        return int(np.sum(np.linalg.eigvalsh(D) < 0))

    def _sparse_band(self, lo, hi):
        """Shift-invert Lanczos above ``sigma`` (just below the band), Sturm-checked."""
        t0 = time.perf_counter()
        K, M = sp.csc_matrix(self.K), sp.csc_matrix(self.M)
        scale = self.scale()
        if np.isfinite(lo):
            sigma = lo
        else:
            # below the band (and the rigid-body modes), clear of the lowest modes
            sigma = -1e-3 * hi
        f_lo = shifted_factor(K, M, sigma, scale)
        f_hi = shifted_factor(K, M, hi, scale)
        k = f_hi.negative - f_lo.negative
        self.say(f"Sturm counts: {k} eigenvalues in ({f_lo.sigma:.6g}, {f_hi.sigma:.6g}] "
                 f"rad^2/s^2 ({time.perf_counter() - t0:.2f} s, peak memory "
                 f"{_peak_rss_mb():.0f} MB)")
        first = f_lo.negative
        if k == 0:
            return np.zeros(0), np.zeros((self.n, 0)), first
        if k >= self.n - 1:
            lam_all, X_all = self.spectrum(True)
            keep = np.flatnonzero((lam_all > f_lo.sigma) & (lam_all <= f_hi.sigma))
            return lam_all[keep], X_all[:, keep], first
        ncv = None
        for attempt in range(3):
            lam, X = eigsh_above(K, M, f_lo, k, ncv=ncv)
            lam, X = self.refine(lam, X)
            inside = int(np.count_nonzero((lam > f_lo.sigma) & (lam <= f_hi.sigma)))
            if inside == k:
                break
            ncv = min(self.n, 2 * (ncv or max(2 * k + 1, k + 32)))
            logger.warning("%s: Lanczos found %d of the %d eigenvalues the Sturm count "
                           "gives; retrying with ncv = %d", self.name, inside, k, ncv)
        else:
            raise RuntimeError(f"{self.name}: the Lanczos band solve keeps finding "
                               f"{inside} eigenvalues where the Sturm count gives {k}")
        self.say(f"Lanczos: {k} eigenpairs in {time.perf_counter() - t0:.2f} s, peak "
                 f"memory {_peak_rss_mb():.0f} MB")
        lam, X = self.zero_rigid(lam, X, first)
        return lam, X, first

    def _sparse_lowest(self, m):
        """The ``m`` lowest eigenpairs by shift-invert Lanczos, Sturm-checked."""
        K, M = sp.csc_matrix(self.K), sp.csc_matrix(self.M)
        scale = self.scale()
        if self.grounded:
            sigma = 0.0
        else:
            # below the rigid-body modes but not so far that the low elastic ones
            # cluster in 1 / (lambda - sigma): a first, coarse solve places it
            f0 = shifted_factor(K, M, -self.shift(), scale)
            lam0, _ = eigsh_above(K, M, f0, min(7, self.n - 2))
            sigma = -1e-2 * max(lam0[-1], 1e-12 * scale)
        f_lo = shifted_factor(K, M, sigma, scale)
        lam, X = eigsh_above(K, M, f_lo, m)
        lam, X = self.refine(lam, X)
        top = lam[-1] * (1 + _GUARD)
        below = shifted_factor(K, M, top, scale).negative - f_lo.negative
        if below != int(np.count_nonzero(lam <= top)):
            lam, X, _ = self._sparse_band(-np.inf, top)     # Sturm-checked band solve
        return self.zero_rigid(lam, X)

    def lowest(self, k):
        """The ``k`` lowest eigenpairs (rigid-body modes, exactly 0, included)."""
        k = min(int(k), self.n)
        key = ("lowest", k)
        if key not in self._cache:
            if k <= 0:
                lam, X = np.zeros(0), np.zeros((self.n, 0))
            elif self.n <= DENSE_MAX:
                m = min(self.n, k + 2)              # guards against a pair split at k
                lam, X, mu = self.dense_inverse(index_range=(self.n - m, self.n - 1))
                if self.n * EPS * (lam[-1] + self.shift()) * mu[0] > 1e-4:
                    lam, X = self.spectrum(True)
                    lam, X = lam[:m], X[:, :m]
                else:
                    lam, X = self.refine(lam, X)
                    lam, X = self.zero_rigid(lam, X)
            else:
                lam, X = self._sparse_lowest(min(k + 2, self.n - 2))
            self._cache[key] = (lam[:k], X[:, :k])
        return self._cache[key]
