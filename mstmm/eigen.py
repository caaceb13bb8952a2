"""Natural frequencies from the characteristic equation ``det(U_bar(omega)) = 0`` (eq. 16).

The search never silently misses a mode:

1. *Bracket* on a frequency grid with a well-conditioned criterion: the sign of the
   determinant of the row- and column-scaled ``U_bar`` (:meth:`Assembler.scaled_matrix`).
2. *Refine* every sign change, all brackets at once, by Illinois false position on the
   scaled determinant (analytic inside a bracket) to ``rtol`` (default 1e-12).
3. *Look twice* where no sign change shows: every local dip of ``log|det|`` is
   re-scanned finely, which resolves near-coincident pairs; if no sign change appears
   there the smallest singular value is minimised, and a minimum at zero is a root of
   even multiplicity (repeated roots of symmetric systems do not change the sign).
4. *Count* every root's multiplicity as the number of vanishing singular values.
5. *Verify* the count against the independent global formulation
   (:mod:`mstmm.global_form`: exact for rigid bodies and hinges, a converged FE estimate
   for beams).  A shortfall triggers a denser search and then a search seeded at the
   oracle's frequencies; whatever remains is reported in :attr:`ModalResult.verified`
   and :attr:`ModalResult.notes`, never hidden.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from mstmm._blas import single_threaded
import scipy.linalg
from scipy.optimize import minimize_scalar

from mstmm.assembly import Assembler, beam_segments_for

TWO_PI = 2.0 * np.pi


@dataclass(frozen=True)
class Root:
    """A root of the characteristic equation."""

    omega: float          # [rad/s]
    multiplicity: int
    sigma_min: float      # smallest singular value of the scaled U_bar at the root
    how: str              # "sign change", "dip re-scan", "minimum", "oracle seed"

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
        The count matches the independent estimate.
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
    evaluations: int = 0          # determinant evaluations of the search (one frequency each)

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


class RootFinder:
    """Root search on the scaled reduced transfer matrix of one system."""

    def __init__(self, system, rtol: float = 1e-12):
        self.system = system
        self.asm = Assembler(system)
        self.rtol = rtol
        self.evaluations = 0
        self._edges = None
        self._eq = {}
        self._seg = None

    # band-wise scaling -------------------------------------------------------------
    def set_band(self, wmin, wmax, ratio: float = 2.0):
        """Split [wmin, wmax] into segments of frequency ratio ``ratio``; each gets its
        own constant Ruiz equilibration (one scaling for a wide band leaves the low end
        badly conditioned: seen cond 5e17 at 4 Hz with a 1.2 kHz band).  Positive
        diagonal scalings never change the sign of ``det``, so brackets that straddle
        segments stay valid; each refinement uses one segment's scaling throughout."""
        self.asm = Assembler(self.system, segments=beam_segments_for(self.system, wmax))
        n = max(1, int(np.ceil(np.log(wmax / wmin) / np.log(ratio))))
        self._edges = np.geomspace(wmin, wmax, n + 1)
        self._eq = {}
        self._seg = None

    def _segment(self, w) -> int:
        if self._edges is None:
            return -1
        return int(np.clip(np.searchsorted(self._edges, w) - 1, 0, self._edges.size - 2))

    def _use(self, seg: int):
        if seg == self._seg or seg < 0:
            return
        if seg not in self._eq:
            lo, hi = self._edges[seg], self._edges[seg + 1]
            self.asm.equilibrate(np.linspace(lo, hi, 5))
            self._eq[seg] = (self.asm._eq_rows.copy(), self.asm._eq_cols.copy())
        self.asm._eq_rows, self.asm._eq_cols = self._eq[seg]
        self._seg = seg

    def _scaled(self, w: np.ndarray) -> np.ndarray:
        """Scaled matrices on a grid, each frequency with its segment's scaling."""
        out = np.empty((w.size, self.asm.n, self.asm.n))
        segs = np.array([self._segment(x) for x in w])
        for seg in np.unique(segs):
            idx = np.nonzero(segs == seg)[0]
            self._use(seg)
            out[idx] = self.asm.scaled_matrix(w[idx])
        return out

    # scalar criteria -------------------------------------------------------------
    def _svals(self, w):
        if self._seg is None:
            self._use(self._segment(w))
        S = self.asm.scaled_matrix(np.array([w]))[0]
        self.evaluations += 1
        sign, _ = np.linalg.slogdet(S)
        return sign, scipy.linalg.svd(S, compute_uv=False, check_finite=False)

    def sigma_min(self, w) -> float:
        return float(self._svals(w)[1][-1])

    def multiplicity(self, w, delta: float = 1e-6) -> tuple:
        """Number of singular values that vanish at ``w``, and the smallest one.

        A singular value *vanishes* when it is at least 100 times smaller at ``w`` than the
        smallest singular value at ``w (1 +- delta)`` -- a scale-free test: at a root
        refined to 1e-12 the null directions shrink by ~1e6, the others do not.
        """
        _, s0 = self._svals(w)
        _, s_lo = self._svals(w * (1 - delta))
        _, s_hi = self._svals(w * (1 + delta))
        away = min(s_lo[-1], s_hi[-1])
        if away < 100 * np.finfo(float).eps * s0[0]:      # numerically singular around
            return 0, float(s0[-1] / s0[0])
        return int(np.sum(s0 < 1e-2 * away)), float(s0[-1] / s0[0])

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
            # left line f1 + kl (t - x1), right line f2 + kr (t - x2)
            t = (f[2] - f[1] + kl * xs[1] - kr * xs[2]) / (kl - kr)
            step = abs(t - x)
            x = float(t)
            if step < 1e-13 * x:
                break
            h = max(min(h, 100 * step), 1e-11 * x)
        return x

    # searches --------------------------------------------------------------------
    def _det_batch(self, w, segs):
        """sign(det) and log|det| of the scaled matrix at ``w``, each with the scaling
        of the segment ``segs[k]`` (one segment per bracket keeps a bracket's function
        continuous)."""
        sign = np.empty(w.size)
        logd = np.empty(w.size)
        for seg in np.unique(segs):
            k = np.nonzero(segs == seg)[0]
            self._use(int(seg))
            sign[k], logd[k] = np.linalg.slogdet(self.asm.scaled_matrix(w[k]))
        self.evaluations += w.size
        return sign, logd

    def _svals_batch(self, w, segs):
        out = np.empty((w.size, self.asm.n))
        for seg in np.unique(segs):
            k = np.nonzero(segs == seg)[0]
            self._use(int(seg))
            out[k] = np.linalg.svd(self.asm.scaled_matrix(w[k]), compute_uv=False)
        self.evaluations += w.size
        return out

    def _refine_many(self, a, b, how, maxiter: int = 100) -> list:
        """Refine all sign-change brackets at once (Illinois false position on the scaled
        determinant, batched over brackets), then test every multiplicity in one batch.

        ``g(w) = sign(det) exp(log|det| - log|det(a)|)`` is analytic inside a bracket, so
        the iteration converges superlinearly to ``rtol``; brackets that stall are
        bisected.
        """
        if a.size == 0:
            return []
        a, b = a.astype(float).copy(), b.astype(float).copy()
        segs = np.array([self._segment(0.5 * (x + y)) for x, y in zip(a, b)])
        sa, la = self._det_batch(a, segs)
        sb, lb = self._det_batch(b, segs)
        ref = la.copy()
        fa = sa * np.exp(la - ref)
        fb = sb * np.exp(np.clip(lb - ref, -700, 700))
        done = np.zeros(a.size, bool)
        for _ in range(maxiter):
            live = ~done
            if not live.any():
                break
            with np.errstate(divide="ignore", invalid="ignore"):
                c = b - fb * (b - a) / (fb - fa)
            lo, hi = np.minimum(a, b), np.maximum(a, b)
            bad = ~np.isfinite(c) | (c <= lo) | (c >= hi)
            c[bad] = 0.5 * (a[bad] + b[bad])
            sc, lc = self._det_batch(c[live], segs[live])
            fc = np.zeros(a.size)
            fc[live] = sc * np.exp(np.clip(lc - ref[live], -700, 700))
            flip = live & (fc * fb < 0)
            keep = live & ~flip
            a[flip], fa[flip] = b[flip], fb[flip]
            fa[keep] *= 0.5                                   # Illinois step
            b[live], fb[live] = c[live], fc[live]
            done |= live & ((np.abs(b - a) <= self.rtol * np.abs(b)) | (fc == 0))
        w = b
        d = 1e-6
        s0 = self._svals_batch(w, segs)
        s_lo = self._svals_batch(w * (1 - d), segs)
        s_hi = self._svals_batch(w * (1 + d), segs)
        roots = []
        for k in range(w.size):
            away = min(s_lo[k, -1], s_hi[k, -1])
            m = int(np.sum(s0[k] < 1e-2 * away)) \
                if away >= 100 * np.finfo(float).eps * s0[k, 0] else 0
            roots.append(Root(float(w[k]), max(m, 1), float(s0[k, -1] / s0[k, 0]), how))
        return roots

    def scan(self, w):
        """Scaled determinant sign and log-magnitude on a grid (batched)."""
        sign = np.empty(w.size)
        logd = np.empty(w.size)
        for i in range(0, w.size, 256):
            s, l = np.linalg.slogdet(self._scaled(w[i:i + 256]))
            sign[i:i + 256], logd[i:i + 256] = s, l
        self.evaluations += w.size
        return sign, logd

    def search_interval(self, a, b, n, how="sign change", depth=0):
        """All roots in [a, b] using ``n`` grid points, with dip re-scans."""
        w = np.linspace(a, b, n)
        sign, logd = self.scan(w)
        roots = []
        changes = set()
        for i in np.nonzero(sign == 0)[0]:
            m, smin = self.multiplicity(w[i])
            roots.append(Root(w[i], max(m, 1), smin, how))
        idx = np.nonzero(sign[:-1] * sign[1:] < 0)[0]
        roots += self._refine_many(w[idx], w[idx + 1], how)
        changes.update(idx.tolist())
        changes.update((idx + 1).tolist())
        # dips of log|det| with no sign change beside them: hidden pairs or even roots
        for i in range(1, n - 1):
            if not (logd[i] < logd[i - 1] and logd[i] < logd[i + 1]):
                continue
            if sign[i - 1] * sign[i] < 0 or sign[i] * sign[i + 1] < 0:
                continue
            roots += self._dip(w[i - 1], w[i + 1], depth)
        return roots

    def _dip(self, a, b, depth):
        seg = self._segment(0.5 * (a + b))
        if depth < 2:
            sub = self.search_interval(a, b, 33, how="dip re-scan", depth=depth + 1)
            if sub:
                return sub
        self._use(seg)
        res = minimize_scalar(self.sigma_min, bounds=(a, b), method="bounded",
                              options={"xatol": 1e-13 * b, "maxiter": 500})
        m, smin = self.multiplicity(res.x)
        if m < 1:
            return []
        x = self._vfit(float(res.x))
        m2, smin2 = self.multiplicity(x)
        if m2 < 1 or smin2 > smin:      # the V-fit must not walk off the root
            x, m2, smin2 = float(res.x), m, smin
        return [Root(x, m2, smin2, "minimum")]


def _merge(roots, rel=1e-6):
    """Merge roots found more than once.

    Roots closer than ``rel`` are below what the multiplicity test (``delta = 1e-6``)
    resolves; where round-off makes ``det`` cross zero several times inside that band
    (weakly coupled systems, seen 1.2e-7 apart) the crossings are one root, placed at
    their mean, with the largest multiplicity seen.
    """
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


@single_threaded
def natural_frequencies(system, fmax_hz: float, fmin_hz: float = 0.0, *,
                        grid_points: Optional[int] = None, verify: bool = True,
                        rtol: float = 1e-12, beam_elements: int = 24) -> ModalResult:
    """Natural frequencies of ``system`` in ``(fmin_hz, fmax_hz]``.

    Parameters
    ----------
    fmax_hz, fmin_hz : float  [Hz]
        Band.  Zero-frequency (rigid-body) modes of ungrounded systems are not roots of
        eq. 16 searched here; ``fmin_hz`` is raised to a small positive value.
    grid_points : int, optional
        Bracketing grid size (default: 16 points per expected mode, at least 1000).
    verify : bool
        Check the count against :class:`mstmm.global_form.GlobalModel`.
    rtol : float
        Relative tolerance of the refined roots.
    beam_elements : int
        Elements per beam in the independent FE estimate.

    Returns
    -------
    ModalResult
    """
    t0 = time.perf_counter()
    if not fmax_hz > 0:
        raise ValueError(f"fmax_hz must be > 0, got {fmax_hz}")
    if fmin_hz < 0 or fmin_hz >= fmax_hz:
        raise ValueError(f"need 0 <= fmin_hz < fmax_hz, got {fmin_hz}, {fmax_hz}")
    finder = RootFinder(system, rtol=rtol)
    wmax = TWO_PI * fmax_hz
    wmin = max(TWO_PI * fmin_hz, 1e-5 * wmax)
    finder.set_band(wmin, wmax)
    oracle = None
    expected = None
    notes = []
    if verify:
        from mstmm.global_form import GlobalModel
        gm = GlobalModel(system, beam_elements=beam_elements)
        oracle = gm.frequencies_hz(fmax_hz=fmax_hz * 1.05, fmin_hz=wmin / TWO_PI)
        in_band = oracle[(oracle > wmin / TWO_PI) & (oracle <= fmax_hz)]
        expected = int(in_band.size)
    n = grid_points or max(1000, 16 * (expected or 0) + 200)
    roots = _merge(finder.search_interval(wmin, wmax, n))
    has_beams = any(getattr(b, "is_beam", False) for b in system.bodies)
    edge = 2e-3 if has_beams else 1e-8

    def count(rs, lo=wmin, hi=wmax):
        return sum(r.multiplicity for r in rs if lo < r.omega <= hi)

    def verified(rs):
        if expected is None:
            return True
        # modes within the FE error of the band edges may legitimately differ
        band = oracle[(oracle > wmin / TWO_PI * (1 + edge)) & (oracle <= fmax_hz * (1 - edge))]
        got = count(rs, wmin * (1 + edge), wmax * (1 - edge))
        return got == band.size

    tries = 0
    while verify and not verified(roots) and tries < 2:
        tries += 1
        n *= 4
        notes.append(f"count {count(roots)} != independent estimate {expected}: "
                     f"re-searched with {n} grid points")
        roots = _merge(roots + finder.search_interval(wmin, wmax, n))
    if verify and not verified(roots):
        for f in oracle:
            w = TWO_PI * f
            if not (wmin < w <= wmax):
                continue
            if any(abs(r.omega - w) < 0.02 * w for r in roots if r.how == "oracle seed"):
                continue
            lo, hi = max(wmin, 0.98 * w), min(wmax, 1.02 * w)
            new = finder.search_interval(lo, hi, 201, how="oracle seed")
            roots = _merge(roots + new)
        notes.append("searched around every frequency of the independent estimate")
    ok = verified(roots)
    if not ok:
        msg = (f"{system.name}: found {count(roots)} modes in ({fmin_hz}, {fmax_hz}] Hz, "
               f"the independent global formulation has {expected}")
        notes.append(msg)
        warnings.warn(msg, RuntimeWarning, stacklevel=2)
    for a, b in zip(roots[:-1], roots[1:]):
        if b.omega - a.omega < 0.01 * b.omega:
            notes.append(f"near-coincident pair {a.frequency_hz:.6g} / {b.frequency_hz:.6g} Hz")
    for r in roots:
        if r.multiplicity > 1:
            notes.append(f"repeated root x{r.multiplicity} at {r.frequency_hz:.6g} Hz")
    return ModalResult(system, roots, wmin / TWO_PI, fmax_hz, expected, ok, n,
                       time.perf_counter() - t0, notes, oracle, finder.evaluations)
