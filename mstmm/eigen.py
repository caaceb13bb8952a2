"""Natural frequencies from the characteristic equation ``det A(omega) = 0`` (eq. 16).

``A`` is the sparse characteristic matrix with every connection state kept as an
unknown (:mod:`mstmm.expanded`): ``det A = +-det U_bar`` of eq. 15, but without the
products of transfer matrices that make ``det U_bar`` noisy on deep trees.

The search never silently misses a mode.

*Seeded path* (the default; a handful of evaluations per mode)

1. The independent global formulation (:mod:`mstmm.global_form`) gives every eigenvalue
   in the band; near-equal ones (closer than 1e-6) form clusters.
2. The band is cut into one bracket per cluster at the geometric means between
   neighbours.  ``det`` is evaluated at the band edges, the cut points and just below and
   above every seed, all in one pass.
3. Checks: in every bracket the sign changes exactly once for a cluster of odd size
   (never for an even one), so also the same sign on both sides of every gap and at the
   band edges; the count then equals the global count.  An even cluster must show that
   many vanishing singular values at the minimum of the smallest singular value.
4. All brackets are refined together (Anderson-Bjorck false position, batched).
5. Where the oracle is not exact (beams: a finite-element estimate) or on request, an
   *argument-principle count* of the roots of ``det A`` inside a contour around every
   bracket (complex frequency) must equal the cluster size: this also sees an even number
   of extra roots that sign tests cannot.

*Full search* (whenever any check fails, or without an oracle): a sign scan on a grid
with re-scans of every local dip of ``log|det|`` (continuous: the scaling is constant),
minimisation of the smallest singular value where a dip shows no sign change (even
roots), multiplicities from vanishing singular values, and the count compared with the
oracle; a shortfall triggers a denser scan and then searches around every oracle
frequency.  What remains is reported in :attr:`ModalResult.verified` and
:attr:`ModalResult.notes`, never hidden.

Accuracy: the sign of ``det A`` changes exactly once within +-3e-13 (relative) of every
simple root of the bundled models, clean to the 5e-15 sampling step
(``benchmarks/bench_conditioning.py``; the condensed ``det U_bar`` was noisy to ~1e-10
on the UFCMT).  The default ``rtol = 1e-12`` leaves a margin of 100 over that.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from mstmm._blas import single_threaded
from mstmm.assembly import beam_segments_for
from mstmm.expanded import ExpandedMatrix

TWO_PI = 2.0 * np.pi

#: Oracle eigenvalues closer than this (relative) form one cluster (a repeated root):
#: the oracle is exact to ~1e-10 for rigid bodies and hinges, an FE estimate for beams.
CLUSTER_RTOL = 1e-6
CLUSTER_RTOL_RIGID = 1e-9
#: Default relative tolerance of the refined roots (see the module docstring).
DEFAULT_RTOL = 1e-12


@dataclass(frozen=True)
class Root:
    """A root of the characteristic equation."""

    omega: float          # [rad/s]
    multiplicity: int
    sigma_min: float      # smallest singular value (scaled) at the root; nan if not computed
    how: str              # "seeded", "sign change", "dip re-scan", "minimum", "oracle seed"

    @property
    def frequency_hz(self) -> float:
        return self.omega / TWO_PI


@dataclass
class ModalResult:
    """Natural frequencies of a system in a band, with verification metadata.

    Attributes
    ----------
    roots : list of Root
        Distinct roots, ascending.
    frequencies_hz : ndarray, shape (n_modes,)
        Natural frequencies [Hz], each repeated root listed ``multiplicity`` times.
    expected_count : int or None
        Modes in the band by the independent global formulation.
    verified : bool
        The count matches the independent estimate (and, where it ran, the
        argument-principle count).
    evaluations : int
        Real determinant evaluations of the search (one frequency each).
    count_evaluations : int
        Complex determinant evaluations of the argument-principle count.
    rigid_body_modes : int
        Zero-frequency modes left out of the band (6 per free-floating part).
    path : str
        ``"seeded"`` or ``"full search"``.
    """

    system: object
    roots: list
    fmin_hz: float
    fmax_hz: float
    expected_count: Optional[int]
    verified: bool
    grid_points: int
    elapsed_s: float
    notes: list = field(default_factory=list)
    oracle_hz: Optional[np.ndarray] = None
    evaluations: int = 0
    count_evaluations: int = 0
    argument_count: Optional[int] = None
    rigid_body_modes: int = 0
    path: str = "seeded"

    @property
    def frequencies_hz(self) -> np.ndarray:
        out = []
        for r in self.roots:
            out += [r.frequency_hz] * r.multiplicity
        return np.array(out)

    @property
    def omegas(self) -> np.ndarray:
        return TWO_PI * self.frequencies_hz

    @property
    def repeated(self) -> list:
        return [r for r in self.roots if r.multiplicity > 1]

    def close_pairs(self, rel=0.01) -> list:
        """Pairs of distinct roots closer than ``rel`` (relative): near-coincident modes."""
        r = self.roots
        return [(a, b) for a, b in zip(r[:-1], r[1:])
                if b.omega - a.omega < rel * b.omega]

    def __len__(self):
        return int(sum(r.multiplicity for r in self.roots))


class SeedFailure(Exception):
    """A no-miss check of the seeded path failed (the message says which)."""


class RootFinder:
    """Root search on the sparse characteristic matrix of one system."""

    def __init__(self, system, wmax: float, rtol: float = DEFAULT_RTOL,
                 wmin: Optional[float] = None):
        self.system = system
        self.ex = ExpandedMatrix(system, segments=beam_segments_for(system, wmax))
        # one constant balancing for the band (continuous log|det|, comparable singular
        # values for the multiplicity tests)
        self.ex.equilibrate(np.geomspace(wmin or 1e-3 * wmax, wmax, 7))
        self.rtol = rtol
        self.count_evaluations = 0

    @property
    def evaluations(self) -> int:
        return self.ex.evaluations

    # scalar criteria -------------------------------------------------------------
    def det_many(self, w):
        return self.ex.slogdet_many(np.asarray(w, dtype=float))

    def _svals(self, w):
        return self.ex.svals(float(w))

    def sigma_min(self, w) -> float:
        return float(self._svals(w)[-1])

    def multiplicity(self, w, deltas=(1e-8, 1e-6)) -> tuple:
        """Number of singular values that vanish at ``w``, and the smallest (relative).

        A singular value *vanishes* when it is at least 100 times smaller at ``w`` than the
        smallest singular value at ``w (1 +- delta)``: a scale-free test.  The smallest
        ``delta`` that shows a null space is used (1e-8 resolves roots 1e-7 apart; 1e-6
        where the root is less precise or the singular values grow slowly).
        """
        s0 = self._svals(w)
        for delta in deltas:
            s_lo = self._svals(w * (1 - delta))
            s_hi = self._svals(w * (1 + delta))
            away = min(s_lo[-1], s_hi[-1])
            if away >= 1e4 * np.finfo(float).eps * s0[0]:
                m = int(np.sum(s0 < 1e-2 * away))
                if m:
                    return m, float(s0[-1] / s0[0])
        return 0, float(s0[-1] / s0[0])                  # no clear null space

    def _vfit(self, x: float) -> float:
        """Sharpen the kink of ``sigma_min`` (a V at an even root) by intersecting the
        secant lines through two points on each side; a few passes reach ~1e-13."""
        h = 1e-6 * x
        for _ in range(6):
            xs = x + h * np.array([-2.0, -1.0, 1.0, 2.0])
            f = [self.sigma_min(v) for v in xs]
            kl = (f[1] - f[0]) / h
            kr = (f[3] - f[2]) / h
            if not (kl < 0 < kr):
                break
            t = (f[2] - f[1] + kl * xs[1] - kr * xs[2]) / (kl - kr)
            step = abs(t - x)
            x = float(t)
            if step < 1e-13 * x:
                break
            h = max(min(h, 100 * step), 1e-11 * x)
        return x

    def minimum(self, a, b, how="minimum"):
        """A root of even multiplicity in ``[a, b]`` as the minimum of ``sigma_min``
        (sign tests cannot see it); ``None`` if the minimum is not a root."""
        from scipy.optimize import minimize_scalar      # rare path; a slow import
        res = minimize_scalar(self.sigma_min, bounds=(a, b), method="bounded",
                              options={"xatol": 1e-13 * b, "maxiter": 500})
        m, smin = self.multiplicity(res.x)
        if m < 1:
            return None
        x = self._vfit(float(res.x))
        m2, smin2 = self.multiplicity(x)
        if m2 < 1 or smin2 > smin:      # the V-fit must not walk off the root
            x, m2, smin2 = float(res.x), m, smin
        return Root(x, m2, smin2, how)

    # refinement ------------------------------------------------------------------
    def refine(self, a, b, sa, la, sb, lb, maxiter: int = 100) -> np.ndarray:
        """Refine sign-change brackets ``[a, b]`` together to ``rtol``.

        Anderson-Bjorck false position on ``g = sign det exp(log|det| - log|det(a)|)``
        (analytic in a bracket: the scaling is constant), batched over brackets; a step
        outside its bracket is replaced by bisection, and once an iterate has converged
        from one side the next one steps just across it (0.4 rtol) to close the bracket.

        Returns
        -------
        ndarray : the roots [rad/s]
        """
        a = np.asarray(a, float).copy()
        b = np.asarray(b, float).copy()
        if a.size == 0:
            return a
        ref = np.asarray(la, float).copy()
        fa = np.asarray(sa, float) * 1.0
        fb = np.asarray(sb, float) * np.exp(np.clip(np.asarray(lb) - ref, -700, 700))
        done = np.zeros(a.size, bool)
        for _ in range(maxiter):
            live = ~done
            if not live.any():
                break
            with np.errstate(divide="ignore", invalid="ignore"):
                c = b - fb * (b - a) / (fb - fa)
                # a wide bracket whose |det| differs by more than e^8 between its ends:
                # the secant would crawl from one end (det ~ omega^12 near rigid-body
                # roots), bisect
                steep = (np.abs(np.log(np.abs(fa)) - np.log(np.abs(fb))) > 8.0) \
                    & (np.abs(b - a) > 1e-3 * np.abs(b))
            c[steep] = 0.5 * (a[steep] + b[steep])
            lo, hi = np.minimum(a, b), np.maximum(a, b)
            # converged from one side: step just across to close the bracket (one
            # evaluation instead of false position's slow approach from the far end)
            step = 0.4 * self.rtol * np.abs(b)
            tiny = np.isfinite(c) & (np.abs(c - b) < step) & (np.abs(a - b) > 2 * step)
            c[tiny] = b[tiny] + np.copysign(step[tiny], a[tiny] - b[tiny])
            bad = ~np.isfinite(c) | (c <= lo) | (c >= hi)
            c[bad] = 0.5 * (a[bad] + b[bad])
            sc, lc = self.det_many(c[live])
            fc = np.zeros(a.size)
            fc[live] = sc * np.exp(np.clip(lc - ref[live], -700, 700))
            flip = live & (fc * fb < 0)
            keep = live & ~flip
            a[flip], fa[flip] = b[flip], fb[flip]
            with np.errstate(divide="ignore", invalid="ignore"):
                m = 1.0 - fc / fb                            # Anderson-Bjorck factor
            m = np.where(np.isfinite(m) & (m > 0), m, 0.5)
            fa[keep] *= m[keep]
            b[live], fb[live] = c[live], fc[live]
            done |= live & ((np.abs(b - a) <= self.rtol * np.abs(b)) | (fc == 0))
        return b

    # the full search ---------------------------------------------------------------
    def search_interval(self, a, b, n, how="sign change", depth=0):
        """All roots in [a, b] using ``n`` grid points, with dip re-scans."""
        w = np.linspace(a, b, n)
        sign, logd = self.det_many(w)
        roots = []
        for i in np.nonzero(sign == 0)[0]:
            m, smin = self.multiplicity(w[i])
            roots.append(Root(w[i], max(m, 1), smin, how))
        idx = np.nonzero(sign[:-1] * sign[1:] < 0)[0]
        x = self.refine(w[idx], w[idx + 1], sign[idx], logd[idx], sign[idx + 1],
                        logd[idx + 1])
        for xi in x:
            m, smin = self.multiplicity(xi)
            roots.append(Root(float(xi), max(m, 1), smin, how))
        # dips of log|det| with no sign change beside them: hidden pairs or even roots
        for i in range(1, n - 1):
            if not (logd[i] < logd[i - 1] and logd[i] < logd[i + 1]):
                continue
            if sign[i - 1] * sign[i] < 0 or sign[i] * sign[i + 1] < 0:
                continue
            if depth < 2:
                sub = self.search_interval(w[i - 1], w[i + 1], 33, how="dip re-scan",
                                           depth=depth + 1)
                if sub:
                    roots += sub
                    continue
            r = self.minimum(w[i - 1], w[i + 1])
            if r is not None:
                roots.append(r)
        return roots

    # the argument-principle count --------------------------------------------------
    def argument_counts(self, cuts, heights, max_depth: int = 40) -> np.ndarray:
        """Number of roots of ``det A`` inside the contour over each bracket.

        The contour of bracket ``i`` runs from ``cuts[i+1]`` (real) up to
        ``cuts[i+1] + 1j heights[i+1]``, straight to ``cuts[i] + 1j heights[i]`` and down
        to ``cuts[i]``; with ``det A(conj w) = conj det A(w)`` the closed contour through
        the mirror image winds ``Delta arg / pi`` times (the argument principle: ``det A``
        is entire in ``omega``).  Each segment is subdivided until the phase moves by less
        than pi/4 between samples.

        Returns
        -------
        ndarray of float, shape (len(cuts) - 1,) : ``Delta arg / pi`` (integers when
        resolved).
        """
        cache = {}

        def value(z):
            key = (z.real, z.imag)
            if key not in cache:
                arg = float(z.real) if z.imag == 0.0 else complex(z)
                sgn, logd = self.ex.slogdet(arg)
                self.ex.evaluations -= 1          # counted as a count evaluation instead
                self.count_evaluations += 1
                cache[key] = (complex(sgn), logd)
            return cache[key]

        def step(z0, z1):
            (p0, l0), (p1, l1) = value(z0), value(z1)
            if p0 == 0 or p1 == 0:
                raise SeedFailure(f"det A vanishes on the counting contour near "
                                  f"{abs(z0) / TWO_PI:.6g} Hz")
            return float(np.angle(p1 / p0)), abs(l1 - l0)

        def darg(z0, z1, depth=0, floor=0.0):
            # A segment counts as resolved only when the phase moves by less than pi/4
            # and |det| by less than e over it, it is no longer than its distance from
            # the real axis (where the roots are), and its two halves agree with it:
            # the end points alone cannot see a winding by 2 pi.
            d, dl = step(z0, z1)
            zm = 0.5 * (z0 + z1)
            short = abs(z1 - z0) <= max(min(z0.imag, z1.imag), floor)
            if abs(d) < np.pi / 4 and dl < 1.0 and short:
                d1, _ = step(z0, zm)
                d2, _ = step(zm, z1)
                if abs(d1 + d2 - d) < 1e-3 and abs(d1) < np.pi / 4 and abs(d2) < np.pi / 4:
                    return d1 + d2
            if depth >= max_depth:
                raise SeedFailure("argument-principle count did not resolve the phase "
                                  f"near {abs(z0) / TWO_PI:.6g} Hz")
            return darg(z0, zm, depth + 1, floor) + darg(zm, z1, depth + 1, floor)

        cuts = np.asarray(cuts, float)
        heights = np.asarray(heights, float)
        # a vertical side stands on a cut point, half a gap or more from the roots
        vert = [darg(complex(x, 0.0), complex(x, h), floor=h) for x, h in zip(cuts, heights)]
        out = np.empty(cuts.size - 1)
        for i in range(cuts.size - 1):
            top = darg(complex(cuts[i + 1], heights[i + 1]), complex(cuts[i], heights[i]))
            out[i] = (vert[i + 1] + top - vert[i]) / np.pi
        return out


def _merge(roots, rel=1e-9):
    """Merge roots found more than once (closer than ``rel``: below what the
    multiplicity test resolves), keeping the largest multiplicity seen."""
    roots = sorted(roots, key=lambda r: r.omega)
    groups = []
    for r in roots:
        if groups and r.omega - groups[-1][-1].omega <= rel * r.omega:
            groups[-1].append(r)
        else:
            groups.append([r])
    out = []
    for g in groups:
        if len(g) == 1:
            out.append(g[0])
            continue
        best = max(g, key=lambda r: (r.multiplicity, -r.sigma_min))
        out.append(Root(float(np.mean([r.omega for r in g])), best.multiplicity,
                        min(r.sigma_min for r in g), best.how))
    return out


def clusters(omegas, rel: float = CLUSTER_RTOL):
    """Group sorted eigenvalues closer than ``rel`` (relative): ``[(centre, size), ...]``."""
    out = []
    for w in np.sort(np.asarray(omegas, float)):
        if out and w - out[-1][-1] <= rel * w:
            out[-1].append(w)
        else:
            out.append([w])
    return [(float(np.mean(g)), len(g)) for g in out]


def seeded_search(finder: RootFinder, oracle_w, wmin: float, wmax: float, *,
                  probe: float = 1e-6, count: bool = False,
                  cluster_rtol: float = CLUSTER_RTOL) -> list:
    """All roots in ``(wmin, wmax]`` from the oracle's eigenvalues ``oracle_w`` [rad/s].

    Raises :class:`SeedFailure` naming the check that failed (the caller then runs the
    full search).  ``count``: also require the argument-principle count of every bracket
    to equal its cluster size.
    """
    cl = clusters([w for w in oracle_w if wmin < w <= wmax], cluster_rtol)
    for w in oracle_w:                    # a mode at an edge may lie on either side
        if min(abs(w - wmin), abs(w - wmax)) <= 10 * probe * w:
            raise SeedFailure(f"an oracle mode ({w / TWO_PI:.6g} Hz) lies on a band edge")
    if not cl:
        s, _ = finder.det_many([wmin, wmax])
        if s[0] * s[1] <= 0:
            raise SeedFailure("no oracle mode in the band, but det changes sign")
        if count:
            c = finder.argument_counts([wmin, wmax], [0.5 * wmin, 0.25 * (wmax - wmin)])
            if abs(c[0]) > 0.25:
                raise SeedFailure(f"no oracle mode, argument count {c[0]:.3g}")
        return []
    centres = np.array([c for c, _ in cl])
    cuts = np.concatenate([[wmin], np.sqrt(centres[:-1] * centres[1:]), [wmax]])
    # probes just below and above every seed (inside its bracket)
    room = np.minimum(centres - cuts[:-1], cuts[1:] - centres) / centres
    d = np.minimum(probe, 0.25 * room)
    lo, hi = centres * (1 - d), centres * (1 + d)
    # the probes and the band edges, then the interior cuts (see _cut_values)
    nc, ncl = cuts.size, centres.size
    s, l = finder.det_many(np.concatenate([cuts[[0, -1]], lo, hi]))
    if np.any(s == 0):
        raise SeedFailure("det vanishes exactly at a probe point")
    slo, llo = s[2:2 + ncl], l[2:2 + ncl]
    shi, lhi = s[2 + ncl:], l[2 + ncl:]
    sc, lc = _cut_values(finder, cuts, [m for _, m in cl], s[:2], l[:2], slo, llo, shi,
                         lhi, lazy=count)
    brackets = []
    odd = []
    roots = []
    for i, (w0, m) in enumerate(cl):
        seq = [sc[i], slo[i], shi[i], sc[i + 1]]
        changes = [k for k in range(3) if seq[k] * seq[k + 1] < 0]
        if m % 2 == 1:
            if len(changes) != 1:
                raise SeedFailure(f"bracket {i + 1} ({w0 / TWO_PI:.6g} Hz, {m} oracle "
                                  f"mode(s)): {len(changes)} sign changes, expected 1")
            k = changes[0]
            xs = [cuts[i], lo[i], hi[i], cuts[i + 1]]
            ss = [sc[i], slo[i], shi[i], sc[i + 1]]
            ls = [lc[i], llo[i], lhi[i], lc[i + 1]]
            brackets.append([xs[k], xs[k + 1], ss[k], ss[k + 1], ls[k], ls[k + 1]])
            odd.append((i, m))
        else:
            if changes:
                raise SeedFailure(f"bracket {i + 1} ({w0 / TWO_PI:.6g} Hz, {m} oracle "
                                  f"modes): {len(changes)} sign changes, expected none")
            # start at the seed: the V-fit of sigma_min converges in a pass or two
            x = finder._vfit(float(w0))
            mult, smin = finder.multiplicity(x)
            r = Root(x, mult, smin, "seeded minimum") if mult == m \
                else finder.minimum(max(cuts[i], w0 * (1 - 1e-3)),
                                    min(cuts[i + 1], w0 * (1 + 1e-3)), how="seeded minimum")
            if r is None or r.multiplicity != m:
                got = 0 if r is None else r.multiplicity
                raise SeedFailure(f"bracket {i + 1} ({w0 / TWO_PI:.6g} Hz): {got} "
                                  f"vanishing singular values, the oracle has {m} modes")
            roots.append((i, r))
    _narrow(finder, brackets, centres[[i for i, _ in odd]])
    a, b, sa, sb, la, lb = (np.array(v) for v in zip(*brackets)) if brackets \
        else ([],) * 6
    x = finder.refine(a, b, sa, la, sb, lb)
    for (i, m), xi in zip(odd, x):
        if m > 1:              # a sign change says "odd", not "m": look at the null space
            got, smin = finder.multiplicity(float(xi))
            if got != m:
                raise SeedFailure(f"bracket {i + 1} ({xi / TWO_PI:.6g} Hz): {got} "
                                  f"vanishing singular values, the oracle has {m} modes")
        roots.append((i, Root(float(xi), m, np.nan, "seeded")))
    if count:
        _check_counts(finder, cl, cuts)
    roots.sort(key=lambda t: t[0])
    return [r for _, r in roots]


def _cut_values(finder, cuts, sizes, s_edge, l_edge, slo, llo, shi, lhi, lazy=False):
    """Signs and log|det| at the cut points between the brackets.

    Every interior cut is evaluated (one batch), unless ``lazy``: then a cut between two
    brackets whose probes already show what their clusters need (one sign change across
    the probes of an odd cluster, none for an even one, the same sign on the two probes
    facing each other across the gap) takes that common sign unevaluated.  The cut's
    own sign is a check: differing from both neighbouring probes, it reveals an odd
    number of roots on each side of it that the oracle does not have (a review found
    two missing modes straddling a cut accepted without it).  ``lazy`` is therefore used
    only where the argument-principle count checks every bracket afterwards, which sees
    such roots.
    """
    n = cuts.size
    sc = np.empty(n)
    lc = np.empty(n)
    sc[[0, -1]], lc[[0, -1]] = s_edge, l_edge
    sizes = np.asarray(sizes)
    ok = np.where(sizes % 2 == 1, slo * shi < 0, slo * shi > 0)
    need = []
    for j in range(1, n - 1):             # cut j lies between bracket j-1 and bracket j
        if lazy and ok[j - 1] and ok[j] and shi[j - 1] * slo[j] > 0:
            sc[j], lc[j] = shi[j - 1], 0.5 * (lhi[j - 1] + llo[j])
        else:
            need.append(j)
    if need:
        s, l = finder.det_many(cuts[need])
        if np.any(s == 0):
            raise SeedFailure("det vanishes exactly at a cut point")
        sc[need], lc[need] = s, l
    return sc, lc


def _check_counts(finder, cl, cuts, only=None):
    """The argument-principle count of every bracket (or of those in ``only``) must
    equal its cluster size.  Contiguous runs of brackets share their contour sides."""
    heights = 0.5 * np.minimum(np.diff(cuts)[:-1], np.diff(cuts)[1:]) \
        if cuts.size > 2 else np.array([])
    h = np.concatenate([[0.5 * min(cuts[1] - cuts[0], cuts[0])], heights,
                        [0.5 * (cuts[-1] - cuts[-2])]])
    idx = np.arange(len(cl)) if only is None else np.asarray(sorted(only), int)
    if idx.size == 0:
        return
    runs = np.split(idx, np.nonzero(np.diff(idx) > 1)[0] + 1)
    for run in runs:
        a, b = int(run[0]), int(run[-1])
        got = finder.argument_counts(cuts[a:b + 2], h[a:b + 2])
        for i, g in zip(range(a, b + 1), got):
            w0, m = cl[i]
            if abs(g - m) > 0.25:
                raise SeedFailure(f"bracket {i + 1} ({w0 / TWO_PI:.6g} Hz): the argument "
                                  f"principle counts {g:.3g} roots, the oracle {m}")


def _cuts(oracle_w, wmin, wmax, rel=CLUSTER_RTOL):
    centres = np.array([c for c, _ in clusters([w for w in oracle_w if wmin < w <= wmax],
                                               rel)])
    return np.concatenate([[wmin], np.sqrt(centres[:-1] * centres[1:]), [wmax]])


def fe_inconsistent(oracle_w, roots, wmin, wmax, share: float = 0.1,
                    round_off: float = 1e-6, rel: float = CLUSTER_RTOL):
    """Brackets in which a finite-element oracle cannot be trusted to count.

    The FE estimate (consistent mass, the same Euler-Bernoulli beams) is a Rayleigh-Ritz
    upper bound of every eigenvalue (up to the oracle's round-off).  When an oracle value
    lies above its root by less than ``share`` of the distance from the root to its
    bracket's cut points, an unseen pair of roots in that bracket would need FE partners
    within that distance of a cut point, which the brackets exclude.  Returns the indices
    of the brackets where this does not hold (they need the argument count), or ``None``
    when the roots do not pair with the clusters at all.
    """
    cl = clusters([w for w in oracle_w if wmin < w <= wmax], rel)
    if len(roots) != len(cl) or any(r.multiplicity != m for r, (_, m) in zip(roots, cl)):
        return None
    if not cl:
        return []
    centres = np.array([c for c, _ in cl])
    cuts = np.concatenate([[wmin], np.sqrt(centres[:-1] * centres[1:]), [wmax]])
    w = np.array([r.omega for r in roots])
    dev = (centres - w) / w
    room = np.minimum(w - cuts[:-1], cuts[1:] - w) / w
    return np.nonzero((dev < -round_off) | (dev > share * room))[0].tolist()


def _narrow(finder, brackets, seeds, steps=(1e-4, 1e-2)):
    """Where a root lies outside the probes (an oracle off by more than the probe,
    e.g. a beam's FE estimate), narrow its bracket with probes at ``seed (1 -+ step)``
    (one batch for all such brackets) before refinement."""
    pts, owner = [], []
    for j, (br, c) in enumerate(zip(brackets, seeds)):
        if br[1] - br[0] <= 2.1e-6 * c:
            continue
        for st in steps:
            for x in (c * (1 - st), c * (1 + st)):
                if br[0] < x < br[1]:
                    pts.append(x)
                    owner.append(j)
    if not pts:
        return
    s, l = finder.det_many(pts)
    for j in sorted(set(owner)):
        xs = [brackets[j][0]] + [p for p, o in zip(pts, owner) if o == j] + [brackets[j][1]]
        ss = [brackets[j][2]] + [v for v, o in zip(s, owner) if o == j] + [brackets[j][3]]
        ls = [brackets[j][4]] + [v for v, o in zip(l, owner) if o == j] + [brackets[j][5]]
        order = np.argsort(xs)
        xs, ss, ls = (np.asarray(v)[order] for v in (xs, ss, ls))
        ch = np.nonzero(ss[:-1] * ss[1:] < 0)[0]
        if ch.size != 1:
            raise SeedFailure(f"the bracket near {seeds[j] / TWO_PI:.6g} Hz has {ch.size} "
                              "sign changes between its probes, expected 1")
        k = int(ch[0])
        brackets[j] = [xs[k], xs[k + 1], ss[k], ss[k + 1], ls[k], ls[k + 1]]


@single_threaded
def natural_frequencies(system, fmax_hz: float, fmin_hz: float = 0.0, *,
                        grid_points: Optional[int] = None, verify: bool = True,
                        rtol: float = DEFAULT_RTOL, beam_elements: int = 24,
                        count: str = "auto", seeded: bool = True) -> ModalResult:
    """Natural frequencies of ``system`` in ``(fmin_hz, fmax_hz]``.

    Parameters
    ----------
    fmax_hz, fmin_hz : float  [Hz]
        Band.  Zero-frequency (rigid-body) modes of free-floating parts are not roots
        searched here; they are reported in :attr:`ModalResult.rigid_body_modes`.
    grid_points : int, optional
        Grid of the full search (default: 16 points per expected mode, at least 1000).
    verify : bool
        Use the independent global formulation (seeds and count).  Without it the full
        search runs with the argument-principle count as its check.
    rtol : float
        Relative tolerance of the refined roots (default 1e-12, see module docstring).
    beam_elements : int
        Elements per beam in the independent FE estimate.
    count : {"auto", "argument", "oracle"}
        Independent count of the transfer-matrix roots: ``"argument"`` always runs the
        argument-principle count, ``"oracle"`` relies on the global count alone, and
        ``"auto"`` runs the argument count where the oracle is not exact (beams).
    seeded : bool
        Try the seeded path first (``False``: the full search only).

    Returns
    -------
    ModalResult
    """
    t0 = time.perf_counter()
    if not fmax_hz > 0 or not np.isfinite(fmax_hz):
        raise ValueError(f"fmax_hz must be a positive number, got {float(fmax_hz)}")
    if not (0 <= fmin_hz < fmax_hz):
        raise ValueError(f"need 0 <= fmin_hz < fmax_hz, got {float(fmin_hz)}, "
                         f"{float(fmax_hz)}")
    if count not in ("auto", "argument", "oracle"):
        raise ValueError(f"count must be 'auto', 'argument' or 'oracle', got {count!r}")
    wmax = TWO_PI * fmax_hz
    has_beams = any(getattr(b, "is_beam", False) for b in system.bodies)
    use_count = count == "argument" or (count == "auto" and (has_beams or not verify))
    n_free = sum(1 for b in system.topology.boundaries if b.kind == "root_free")
    rigid_modes = 6 * n_free
    notes = []
    if rigid_modes:
        notes.append(f"{rigid_modes} rigid-body modes at 0 Hz ({n_free} free-floating "
                     "part(s)) are not listed")
    oracle = None
    expected = None
    # omega = 0 itself is never searched (a free part's rigid-body roots sit there): the
    # band starts at fmin, or below the oracle's lowest elastic mode, or at 1e-5 fmax
    wmin = TWO_PI * fmin_hz
    if verify:
        from mstmm.global_form import GlobalModel
        gm = GlobalModel(system, beam_elements=beam_elements)
        # beams: the FE mesh's error (up to ~1e-4) dwarfs the round-off of an unrefined
        # solve (~1e-11), and the probes are 1e-6 off the seeds; rigid models: the
        # refined values, exact to ~1e-12, for probes 1e-9 off
        oracle = (gm.frequencies_estimate_hz if has_beams else gm.frequencies_hz)(
            fmax_hz=fmax_hz * 1.05, fmin_hz=fmin_hz)
        if wmin == 0.0:
            # the 6 per free part lowest are its rigid-body modes (~0 up to round-off)
            elastic = np.sort(oracle)[rigid_modes:]
            elastic = elastic[elastic > 0]
            low = TWO_PI * float(elastic.min()) if elastic.size else wmax
            wmin = min(1e-5 * wmax, 0.5 * low)
            oracle = np.sort(oracle)[rigid_modes:]
        expected = int(np.count_nonzero((oracle > wmin / TWO_PI) & (oracle <= fmax_hz)))
    elif wmin == 0.0:
        wmin = 1e-5 * wmax
        notes.append(f"without the oracle the search starts at {wmin / TWO_PI:.4g} Hz "
                     "(1e-5 fmax)")
    finder = RootFinder(system, wmax, rtol=rtol, wmin=wmin)
    roots = None
    path = "seeded"
    arg_count = None
    if verify and seeded:
        try:
            # the oracle is exact up to round-off for rigid bodies and hinges (probes
            # 1e-9 off the seeds bracket the root), a converged FE estimate for beams
            crt = CLUSTER_RTOL if has_beams else CLUSTER_RTOL_RIGID
            roots = seeded_search(finder, TWO_PI * oracle, wmin, wmax,
                                  count=count == "argument",
                                  probe=1e-6 if has_beams else 1e-9, cluster_rtol=crt)
            if use_count and count == "auto":
                bad = fe_inconsistent(TWO_PI * oracle, roots, wmin, wmax, rel=crt)
                cl = clusters([w for w in TWO_PI * oracle if wmin < w <= wmax], crt)
                if bad is None:
                    bad = list(range(len(cl)))
                _check_counts(finder, cl, _cuts(TWO_PI * oracle, wmin, wmax, crt), only=bad)
                notes.append(f"FE estimate a tight upper bound in {len(cl) - len(bad)} of "
                             f"{len(cl)} brackets; the argument principle counted the "
                             f"other {len(bad)}")
                if len(bad) == len(cl):
                    arg_count = int(sum(r.multiplicity for r in roots))
            elif use_count:
                arg_count = int(sum(r.multiplicity for r in roots))
        except SeedFailure as exc:
            notes.append(f"seeded path failed ({exc}): full search")
            roots = None
    n = grid_points or max(1000, 16 * (expected or 0) + 200)
    ok = roots is not None
    if roots is None:
        path = "full search"
        roots, ok, arg_count = _full_search(finder, system, oracle, wmin, wmax, fmax_hz,
                                            n, has_beams, use_count, verify, notes)
    if not ok:
        msg = (f"{system.name}: found {sum(r.multiplicity for r in roots)} modes in "
               f"({fmin_hz}, {fmax_hz}] Hz, the independent count is "
               f"{expected if expected is not None else arg_count}")
        notes.append(msg)
        warnings.warn(msg, RuntimeWarning, stacklevel=2)
    for a, b in zip(roots[:-1], roots[1:]):
        if b.omega - a.omega < 0.01 * b.omega:
            notes.append(f"near-coincident pair {a.frequency_hz:.6g} / {b.frequency_hz:.6g} Hz")
    for r in roots:
        if r.multiplicity > 1:
            notes.append(f"repeated root x{r.multiplicity} at {r.frequency_hz:.6g} Hz")
    return ModalResult(system, roots, wmin / TWO_PI, fmax_hz, expected, ok, n,
                       time.perf_counter() - t0, notes, oracle, finder.evaluations,
                       finder.count_evaluations, arg_count, rigid_modes, path)


def _full_search(finder, system, oracle, wmin, wmax, fmax_hz, n, has_beams, use_count,
                 verify, notes):
    """The grid search with its re-searches; returns (roots, verified, argument count)."""
    roots = _merge(finder.search_interval(wmin, wmax, n))
    edge = 2e-3 if has_beams else 1e-8

    def count(rs, lo=wmin, hi=wmax):
        return sum(r.multiplicity for r in rs if lo < r.omega <= hi)

    def agrees(rs):
        if oracle is None:
            return True
        # modes within the FE error of the band edges may legitimately differ
        band = oracle[(oracle > wmin / TWO_PI * (1 + edge)) & (oracle <= fmax_hz * (1 - edge))]
        return count(rs, wmin * (1 + edge), wmax * (1 - edge)) == band.size

    tries = 0
    while verify and not agrees(roots) and tries < 2:
        tries += 1
        n *= 4
        notes.append(f"count {count(roots)} != independent estimate: re-searched with "
                     f"{n} grid points")
        roots = _merge(roots + finder.search_interval(wmin, wmax, n))
    if verify and not agrees(roots):
        for f in oracle:
            w = TWO_PI * f
            if not (wmin < w <= wmax):
                continue
            lo, hi = max(wmin, 0.98 * w), min(wmax, 1.02 * w)
            roots = _merge(roots + finder.search_interval(lo, hi, 201, how="oracle seed"))
        notes.append("searched around every frequency of the independent estimate")
    ok = agrees(roots)
    arg = None
    if use_count:
        try:
            arg = int(round(_band_count(finder, roots, wmin, wmax)))
            if arg != count(roots):
                notes.append(f"argument-principle count {arg} != {count(roots)} found")
                ok = False
        except SeedFailure as exc:
            notes.append(f"argument-principle count failed: {exc}")
            ok = False
    return roots, ok, arg


def _band_count(finder, roots, wmin, wmax) -> float:
    """Argument-principle count over the band, with contours placed between the found
    roots (each bracket's height half its distance to the neighbours)."""
    w = [r.omega for r in roots if wmin < r.omega < wmax]
    if not w:
        cuts = np.array([wmin, wmax])
    else:
        w = np.array(w)
        cuts = np.concatenate([[wmin], np.sqrt(w[:-1] * w[1:]), [wmax]])
    gaps = np.diff(cuts)
    h = np.concatenate([[min(gaps[0], cuts[0])], np.minimum(gaps[:-1], gaps[1:]),
                        [gaps[-1]]]) * 0.5
    return float(finder.argument_counts(cuts, h).sum())
