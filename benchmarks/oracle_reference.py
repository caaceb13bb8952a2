"""High-precision reference eigenvalues of the global (FE) model, for the oracle's accuracy.

The *discrete model* is what :mod:`mstmm.global_form` describes: rigid bodies at their
centres of mass, Euler-Bernoulli frame elements with consistent mass, hinges as springs
and rigid hinge directions as exact constraints.  Its eigenvalues are defined by the
element formulas evaluated on the model's numbers (every float taken as exact).  This
module computes them independently of ``mstmm.global_form``'s numerics, in ball
arithmetic (python-flint ``arb``, 256-bit working precision, ~77 digits):

1. every element matrix is formed in ``arb`` from the model's floats (no double
   rounding of the element stiffnesses, which is what limits a double computation);
2. rigid hinge directions are eliminated exactly: ``x_S = -A_S^-1 A_F x_F`` with the
   slave columns ``S`` chosen by a pivoted QR of the constraint rows (in double: the
   choice only affects conditioning, not the result);
3. the reduced pencil is solved in its inverse form ``M y = mu (K + s M) y``
   (``mu = 1 / (lambda + s)``; massless directions are eigenvectors with ``mu = 0``, so
   no condensation is needed; ``s > 0`` only for an ungrounded model) by subspace
   iteration with ``(K + s M)^-1`` and Rayleigh-Ritz, started from double-precision
   eigenvectors;
4. each Ritz value gets the residual bound ``|mu - mu*| <= ||r||_{(K+sM)^-1}`` of the
   symmetric definite pencil (``r = M v - mu (K+sM) v``, ``v^T (K+sM) v = 1``;
   Parlett, *The Symmetric Eigenvalue Problem*, thm 15.9.1 in the ``(K+sM)``-inner
   product), evaluated in ``arb``.  The bound is what says how well the reference is
   known; it is printed by ``benchmarks/bench_oracle.py`` (typically < 1e-40 relative).

Needs ``python-flint`` and ``mpmath`` (``pip install python-flint mpmath``); they are not
dependencies of the library.

References
----------
B. N. Parlett, *The Symmetric Eigenvalue Problem*, SIAM 1998, ch. 15 (pencils), 11
(Rayleigh-Ritz), 14 (subspace iteration).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from mstmm.elements import GROUND, Beam, RigidBody

PREC_BITS = 256


def _flint():
    import flint
    flint.ctx.prec = PREC_BITS
    return flint


class _Sparse:
    """Symmetric matrix under assembly: dict (i, j) -> arb."""

    def __init__(self, n, flint):
        self.n, self.d, self.zero = n, {}, flint.arb(0)

    def add_block(self, idx, B):
        for a, i in enumerate(idx):
            for b, j in enumerate(idx):
                v = B[a][b]
                if v != 0:
                    self.d[(i, j)] = self.d.get((i, j), self.zero) + v

    def to_arb(self, flint):
        rows = [[0] * self.n for _ in range(self.n)]
        for (i, j), v in self.d.items():
            rows[i][j] = v
        return flint.arb_mat(rows)


def _mat(flint, A):
    return [[flint.arb(float(x)) if not hasattr(x, "mid") else x for x in row] for row in A]


def _mul(A, B):
    return [[sum((A[i][k] * B[k][j] for k in range(len(B))), 0 * A[0][0])
             for j in range(len(B[0]))] for i in range(len(A))]


def _T(A):
    return [list(r) for r in zip(*A)]


def _beam_local(flint, b, Le):
    """Local stiffness and consistent mass of one element (same formulas as the model)."""
    a = flint.arb
    E, G, rho, A, Iy, Iz, J, Ip = (a(float(v)) for v in (b.E, b.G, b.rho, b.A, b.Iy, b.Iz,
                                                          b.J, b.Ip))
    L = Le
    k = [[a(0)] * 12 for _ in range(12)]
    m = [[a(0)] * 12 for _ in range(12)]
    for (i, j), s in (((0, 0), 1), ((0, 6), -1), ((6, 0), -1), ((6, 6), 1)):
        k[i][j] = s * E * A / L
        k[i + 3][j + 3] = s * G * J / L
        m[i][j] = rho * A * L * (a(2) if i == j else a(1)) / 6
        m[i + 3][j + 3] = rho * Ip * L * (a(2) if i == j else a(1)) / 6
    kb = [[12, 6 * L, -12, 6 * L], [6 * L, 4 * L * L, -6 * L, 2 * L * L],
          [-12, -6 * L, 12, -6 * L], [6 * L, 2 * L * L, -6 * L, 4 * L * L]]
    mb = [[156, 22 * L, 54, -13 * L], [22 * L, 4 * L * L, 13 * L, -3 * L * L],
          [54, 13 * L, 156, -22 * L], [-13 * L, -3 * L * L, -22 * L, 4 * L * L]]
    flip = [1, -1, 1, -1]
    for idx, I, fl in (([1, 5, 7, 11], Iz, [1] * 4), ([2, 4, 8, 10], Iy, flip)):
        for p, i in enumerate(idx):
            for q, j in enumerate(idx):
                k[i][j] = E * I * kb[p][q] * fl[p] * fl[q] / (L * L * L)
                m[i][j] = rho * A * L * mb[p][q] * fl[p] * fl[q] / 420
    return k, m


def assemble(system, beam_elements):
    """Full ``K, M`` (arb_mat) and constraint rows ``A`` (list of arb rows), DOF layout
    identical to :class:`mstmm.global_form.GlobalModel`'s full DOFs."""
    flint = _flint()
    a = flint.arb
    n_el = int(beam_elements)
    off, n = {}, 0
    for b in system.bodies:
        off[b.id] = n
        n += 6 * (n_el + 1) if isinstance(b, Beam) else 6
    K, M = _Sparse(n, flint), _Sparse(n, flint)
    for b in system.bodies:
        o = off[b.id]
        if isinstance(b, RigidBody):
            blk = [[a(0)] * 6 for _ in range(6)]
            for i in range(3):
                blk[i][i] = a(float(b.mass))
                for j in range(3):
                    blk[3 + i][3 + j] = a(float(b.inertia[i][j]))
            M.add_block(range(o, o + 6), blk)
            continue
        Le = a(float(b.length)) / n_el       # the model's (double) length, as exact
        kl, ml = _beam_local(flint, b, Le)
        R = _mat(flint, b.frame)
        T = [[a(0)] * 12 for _ in range(12)]          # blockdiag(R^T x 4)
        for blk in range(4):
            for i in range(3):
                for j in range(3):
                    T[3 * blk + i][3 * blk + j] = R[j][i]
        kg = _mul(_T(T), _mul(kl, T))
        mg = _mul(_T(T), _mul(ml, T))
        for e in range(n_el):
            idx = range(o + 6 * e, o + 6 * e + 12)
            K.add_block(idx, kg)
            M.add_block(idx, mg)
    rows = []
    for h in system.hinges:
        cols, Dm = _hinge_map(flint, system, h, off, n_el)
        R = _mat(flint, h.frame)
        for blk, kv in enumerate((h.k, h.kr)):
            Dk = Dm[3 * blk:3 * blk + 3]
            for i in range(3):
                d = [sum((R[c][i] * Dk[c][j] for c in range(3)), a(0)) for j in range(len(cols))]
                if np.isinf(kv[i]):
                    row = {}
                    for j, c in enumerate(cols):
                        if d[j] != 0:
                            row[c] = row.get(c, a(0)) + d[j]
                    rows.append(row)
                else:
                    kk = a(float(kv[i]))
                    K.add_block(cols, [[kk * d[p] * d[q] for q in range(len(cols))]
                                       for p in range(len(cols))])
    return K.to_arb(flint), M.to_arb(flint), rows, n


def _hinge_map(flint, system, h, off, n_el):
    """Columns and the (6, len(cols)) deformation map of hinge ``h`` (exact)."""
    a = flint.arb
    entries = {}
    for sign, end in zip((1, -1), h.between):
        if end == GROUND:
            continue
        b = system.by_id[end]
        if isinstance(b, RigidBody):
            o = off[b.id]
            l = [a(float(h.at[i])) - a(float(b.cm[i])) for i in range(3)]
            P = [[a(0)] * 6 for _ in range(6)]
            for i in range(6):
                P[i][i] = a(1)
            # r_P = r_C - skew(l) theta
            S = [[0, -l[2], l[1]], [l[2], 0, -l[0]], [-l[1], l[0], 0]]
            for i in range(3):
                for j in range(3):
                    P[i][3 + j] = -S[i][j] if not isinstance(S[i][j], int) else a(0)
            base = o
        else:
            ds = float(np.linalg.norm(h.at - b.start))
            node = 0 if ds <= 1e-9 * max(1.0, b.length) else n_el
            base = off[b.id] + 6 * node
            P = [[a(1) if i == j else a(0) for j in range(6)] for i in range(6)]
        for j in range(6):
            for i in range(6):
                if P[i][j] != 0:
                    entries.setdefault(base + j, [a(0)] * 6)
                    entries[base + j][i] += sign * P[i][j]
    cols = sorted(entries)
    Dm = [[entries[c][i] for c in cols] for i in range(6)]
    return cols, Dm


def _to_float(Am):
    return np.array([[float(Am[i, j].mid()) for j in range(Am.ncols())]
                     for i in range(Am.nrows())])


def _reduce(flint, K, M, rows, n):
    """Exact elimination of the constraints: ``x = N y``; returns ``K1, M1`` (arb)."""
    a = flint.arb
    if not rows:
        return K, M, None
    Ad = np.zeros((len(rows), n))
    for r, row in enumerate(rows):
        for c, v in row.items():
            Ad[r, c] = float(v.mid())
    # independent rows, then slave columns, by pivoted QR (conditioning only)
    _, Rr, prow = sla.qr(Ad.T, pivoting=True, mode="economic")
    rank = int(np.sum(np.abs(np.diag(Rr)) > 1e-12 * np.abs(Rr[0, 0])))
    keep = sorted(prow[:rank])
    _, Rc, pcol = sla.qr(Ad[keep], pivoting=True, mode="economic")
    S = sorted(pcol[:rank])
    F = [c for c in range(n) if c not in set(S)]
    AS = flint.arb_mat([[rows[r].get(c, a(0)) for c in S] for r in keep])
    AF = flint.arb_mat([[rows[r].get(c, a(0)) for c in F] for r in keep])
    X = AS.solve(AF)                         # x_S = -X x_F
    Nrows = [[a(0)] * len(F) for _ in range(n)]
    for j, c in enumerate(F):
        Nrows[c][j] = a(1)
    for i, c in enumerate(S):
        for j in range(len(F)):
            Nrows[c][j] = -X[i, j]
    N = flint.arb_mat(Nrows)
    Nt = N.transpose()
    return Nt * K * N, Nt * M * N, N


def _mp(x, mp):
    return mp.mpf(x.mid().str(radius=False, more=True, n=int(PREC_BITS * 0.3)))


def _ritz(flint, V, K1s, M1, mp):
    """Rayleigh-Ritz on span(V): K1s-orthonormal Ritz vectors and values mu (desc)."""
    G = V.transpose() * K1s * V
    H = V.transpose() * M1 * V
    p = G.nrows()
    Gm = mp.matrix([[_mp(G[i, j], mp) for j in range(p)] for i in range(p)])
    Hm = mp.matrix([[_mp(H[i, j], mp) for j in range(p)] for i in range(p)])
    Gm = (Gm + Gm.T) / 2
    Hm = (Hm + Hm.T) / 2
    L = mp.cholesky(Gm)
    Li = mp.inverse(L)
    C = Li * Hm * Li.T
    C = (C + C.T) / 2
    ev, Q = mp.eigsy(C)
    order = sorted(range(p), key=lambda i: -ev[i])
    Y = Li.T * Q
    Yd = [[Y[i, j] for j in order] for i in range(p)]
    Ya = flint.arb_mat([[flint.arb(mp.nstr(v, int(PREC_BITS * 0.3))) for v in r] for r in Yd])
    return V * Ya, [ev[i] for i in order]


def _bounds(flint, mp, V, mus, K1s, M1, Kinv, s, n_modes):
    """lambda_j = 1/mu_j - s and the relative residual bound of each (see module doc)."""
    a = flint.arb
    lam, bound = [], []
    for j in range(n_modes):
        v = flint.arb_mat([[V[i, j]] for i in range(V.nrows())])
        mu_j = a(mp.nstr(mus[j], int(PREC_BITS * 0.3)))
        r = M1 * v - (K1s * v) * mu_j
        e = (r.transpose() * Kinv * r)[0, 0]       # ||r||^2 in the (K+sM)^-1 norm, a ball
        hi = abs(_mp(e, mp)) + (mp.mpf(e.rad().str(radius=False)) if e.rad() != 0 else 0)
        lam_j = 1 / mus[j] - s
        lam.append(lam_j)
        # d lambda = d mu / mu^2
        bound.append(float(mp.sqrt(hi) / mus[j] ** 2 / abs(lam_j)) if lam_j != 0
                     else float(mp.sqrt(hi)))
    return lam, np.array(bound)


def reference_eigenvalues(system, beam_elements, n_modes, *, iterations=20, extra=20,
                          power_steps=4, tol=1e-24, verbose=False):
    """The first ``n_modes`` eigenvalues ``lambda = omega^2`` of the discrete model.

    Returns
    -------
    lam : list of mpmath.mpf, length n_modes  [rad^2/s^2]
    rel_bound : ndarray, shape (n_modes,)
        Residual bound on each ``lambda`` divided by ``lambda``.
    """
    import mpmath as mp
    mp.mp.dps = int(PREC_BITS * 0.3)
    flint = _flint()
    K, M, rows, n = assemble(system, beam_elements)
    K1, M1, _ = _reduce(flint, K, M, rows, n)
    grounded = any(h.grounded for h in system.hinges)
    return pencil_eigenvalues(K1, M1, n_modes, grounded=grounded, iterations=iterations,
                              extra=extra, power_steps=power_steps, tol=tol, verbose=verbose)


def pencil_eigenvalues(K1, M1, n_modes, *, grounded=True, iterations=20, extra=20,
                       power_steps=4, tol=1e-24, verbose=False):
    """Steps 3-4 of the module doc on a given pencil (``arb_mat`` or float arrays, taken
    as exact)."""
    import mpmath as mp
    mp.mp.dps = int(PREC_BITS * 0.3)
    flint = _flint()
    if isinstance(K1, np.ndarray):
        K1, M1 = flint.arb_mat(K1.tolist()), flint.arb_mat(M1.tolist())
    Kd, Md = _to_float(K1), _to_float(M1)
    Kd, Md = (Kd + Kd.T) / 2, (Md + Md.T) / 2
    # double-precision start: the inverse pencil (M, K + s M), Jacobi scaled
    s = 0.0
    if not grounded:
        s = 1.0            # [rad^2/s^2]: K + s M is positive definite (no mechanisms)
    Ks = Kd + s * Md
    dsc = 1.0 / np.sqrt(np.diag(Ks))
    mu, Vd = sla.eigh(Md * dsc[:, None] * dsc[None, :], Ks * dsc[:, None] * dsc[None, :])
    p = min(n_modes + extra, Kd.shape[0])
    Vd = dsc[:, None] * Vd[:, ::-1][:, :p]
    a = flint.arb
    K1s = K1 + M1 * a(s) if s else K1
    Kinv = K1s.inv()
    Kinv_mid = flint.arb_mat([[Kinv[i, j].mid() for j in range(Kinv.ncols())]
                              for i in range(Kinv.nrows())])
    V = flint.arb_mat(Vd.tolist())
    V, mus = _ritz(flint, V, K1s, M1, mp)
    for it in range(iterations):
        lam, bound = _bounds(flint, mp, V, mus, K1s, M1, Kinv, s, n_modes)
        if verbose:
            print(f"  round {it}: max relative bound {bound.max():.3g}")
        if bound.max() < tol:
            break
        for _ in range(power_steps):    # power steps between Rayleigh-Ritz projections
            V = Kinv_mid * (M1 * V)
            V = flint.arb_mat([[V[i, j].mid() for j in range(V.ncols())]
                               for i in range(V.nrows())])
        V, mus = _ritz(flint, V, K1s, M1, mp)
    return lam, np.array(bound)
