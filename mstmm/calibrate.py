"""Model updating: fit uncertain parameters to measured natural frequencies.

Parameters are dimensionless factors ``theta`` on groups of element fields (e.g. "the
z stiffness of hinges 38 and 40"), prior 1, bounded to keep them physical.  The cost is

    sum_i w_i ((f_i(theta) - f_i^test) / f_i^test)^2 + lambda sum_j (ln theta_j)^2

(Tikhonov regularisation toward the prior), minimised in ``ln theta`` with
``scipy.optimize.least_squares`` (dogbox trust region with bounds, Jacobian-scaled).

Each evaluation reuses the prior's assembly and constraint elimination: factors that
enter the matrices linearly (hinge stiffnesses, body masses and inertias, beam moduli)
add ``(theta - 1) U`` with ``U`` built once, the others (centre-of-mass position, mass
moved along an arm, and what shares an element with them) have just their elements
rebuilt.  The Jacobian is analytic: eigenvalue sensitivities
``d lambda = phi^T (dK - lambda dM) phi`` of the mass-normalised modes and, for the
shape targets, eigenvector sensitivities (Nelson's bordered system).  About 150
evaluations instead of ~1600 eigen solves of a finite-difference Jacobian
(``benchmarks/bench_calibrate.py``).

Mode pairing cannot swap modes: the first ``n`` model modes are paired in order with the
``n`` measured ones (a one-sided penalty keeps every other mode above the band); after
each round of least squares the shapes are tracked by mass-weighted MAC against the
previous round's (Hungarian assignment on MAC and frequency proximity) and a round
whose modes changed places is rejected.  The MAC of every final mode with its prior
shape is reported.  The
inner eigen solver is the global formulation (:mod:`mstmm.global_form`, beams as finite
elements), which gives shapes for the MAC; the transfer-matrix frequencies of the result
are computed afterwards and reported next to them.

References
----------
M. I. Friswell, J. E. Mottershead, *Finite Element Model Updating in Structural Dynamics*,
Kluwer 1995, ch. 7 (penalty methods, regularisation).
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np
import scipy.sparse as sp

from mstmm._blas import single_threaded
from scipy.linalg import lu_factor, lu_solve
from scipy.optimize import least_squares, linear_sum_assignment

from mstmm.elements import Beam, Hinge, ModelError, RigidBody
from mstmm.global_form import GlobalModel
from mstmm.reduction import Triplets

VECTOR_FIELDS = ("k", "kr", "c", "cr")


@dataclass(frozen=True)
class Parameter:
    """A dimensionless factor on one or several element fields.

    targets : tuple of (element id, field, index or None)
        ``field`` in ``k kr c cr`` (hinge, ``index`` 0-2 in the hinge frame), ``mass``
        (rigid body: scales mass and inertia together, i.e. density), ``inertia``
        (rigid body: scales the inertia tensor only, i.e. mass moved toward or away
        from the centre at constant mass), ``arm_inertia``
        (rigid body: mass moved out along axis ``index``; the first perpendicular moment
        is scaled and the same increment added to the other), ``E`` (beam:
        scales E and G, the material stiffness), ``cm`` (rigid body: the offset of
        centre-of-mass coordinate ``index`` from ``anchor`` is scaled, e.g. how deep
        below its top face a head's mass sits; the inertia about the centre of mass and
        every hinge point stay).
    lower, upper : float
        Bounds of the factor.
    anchor : (3,) array_like, optional  [m]
        Reference point of ``cm`` targets, in global coordinates.
    """

    name: str
    targets: tuple
    lower: float = 0.2
    upper: float = 5.0
    note: str = ""
    anchor: Optional[tuple] = None

    def __post_init__(self):
        if not (0 < self.lower <= 1.0 <= self.upper):
            raise ModelError(f"bounds must satisfy 0 < lower <= 1 <= upper, got "
                             f"[{self.lower}, {self.upper}]", element=f"parameter '{self.name}'",
                             field="lower")
        for eid, fld, idx in self.targets:
            if fld == "cm" and (idx is None or self.anchor is None
                                or len(self.anchor) != 3):
                raise ModelError("a cm target needs an index and a 3-vector anchor",
                                 element=f"parameter '{self.name}'", field="anchor")


def _scaled(el, fld, idx, factor, anchor=None):
    if isinstance(el, Hinge) and fld in VECTOR_FIELDS:
        v = np.array(getattr(el, fld), dtype=float)
        if idx is None:
            v = v * factor
        else:
            v[idx] *= factor
        return dataclasses.replace(el, **{fld: v})
    if isinstance(el, RigidBody) and fld == "mass":
        return dataclasses.replace(el, mass=el.mass * factor,
                                   inertia=np.asarray(el.inertia) * factor)
    if isinstance(el, RigidBody) and fld == "inertia":
        return dataclasses.replace(el, inertia=np.asarray(el.inertia) * factor)
    if isinstance(el, RigidBody) and fld == "arm_inertia" and idx is not None:
        # mass moved out along axis `idx` (e.g. holder arms along x): point masses on
        # that axis add the same increment to the two perpendicular moments
        J = np.array(el.inertia, dtype=float)
        a, b = [i for i in range(3) if i != idx]
        dJ = (factor - 1.0) * J[a, a]
        J[a, a] += dJ
        J[b, b] += dJ
        return dataclasses.replace(el, inertia=J)
    if isinstance(el, RigidBody) and fld == "cm" and idx is not None:
        cm = np.array(el.cm, dtype=float)
        cm[idx] = anchor[idx] + (cm[idx] - anchor[idx]) * factor
        return dataclasses.replace(el, cm=cm)
    if isinstance(el, Beam) and fld == "E":
        return dataclasses.replace(el, E=el.E * factor, G=el.G * factor)
    raise ModelError(f"cannot scale field {fld!r} of a {type(el).__name__}", element=el.id,
                     field=fld)


def apply(system, params, theta):
    """A copy of ``system`` with every parameter's factor applied."""
    by_id = dict(system.by_id)
    for p, t in zip(params, theta):
        for eid, fld, idx in p.targets:
            by_id[eid] = _scaled(by_id[eid], fld, idx, float(t), p.anchor)
    return system.replace(elements=tuple(by_id[e.id] for e in system.elements))


_DOF_DIRS = {"r_x": "x", "r_y": "y", "r_z": "z",
             "theta_x": "rx", "theta_y": "ry", "theta_z": "rz"}


def _modes(system, n, beam_elements):
    """The first ``n`` elastic modes of ``system``: ``f, V, M_full V, M_full``."""
    gm = GlobalModel(system, beam_elements=beam_elements)
    sol = _solution(gm, n)
    _modes.labels = gm.dof_labels
    return sol.f, sol.V, sol.W, sol.M_full


@dataclass
class _Solution:
    """Eigen solution of one parameter state (what the residual and Jacobian need)."""

    gm: GlobalModel
    f: np.ndarray            # (m,) elastic frequencies [Hz], ascending
    lam: np.ndarray          # (m,) omega^2
    phi_r: np.ndarray        # (n_red, m) mass-normalised reduced modes
    phi_i: np.ndarray        # (n_full, m) internal full coordinates
    V: np.ndarray            # (n_full, m) full DOFs
    W: np.ndarray            # M_full @ V
    M_full: object           # sparse (n_full, n_full)


def _solution(gm, n) -> _Solution:
    rigid = 0 if gm.grounded else 6
    res = gm.lowest(n + rigid)
    keep = slice(rigid, None)                # rigid-body modes are exactly 0: not paired
    phi_r = res.modes_reduced[:, keep]
    phi_i = gm.basis_internal @ phi_r
    V = gm.internal_to_full(phi_i)
    Mf = gm.M_full_sparse
    return _Solution(gm, res.frequencies_hz[keep], res.eigenvalues[keep], phi_r, phi_i, V,
                     Mf @ V, Mf)


_LINEAR_FIELDS = {Hinge: ("k", "kr", "c", "cr"), RigidBody: ("mass", "inertia"),
                  Beam: ("E",)}


class _Stack:
    """Sparse matrices on one union pattern: ``combine(c) = sum_j c_j U_j`` at the cost
    of one dense product and one sparse construction."""

    def __init__(self, mats):
        coo = [sp.coo_array(U) for U in mats]
        n = mats[0].shape
        r = np.concatenate([c.row for c in coo])
        c_ = np.concatenate([c.col for c in coo])
        key = r.astype(np.int64) * n[1] + c_
        self.keys, inv = np.unique(key, return_inverse=True)
        self.rows, self.cols = self.keys // n[1], self.keys % n[1]
        owner = np.concatenate([np.full(c.nnz, j) for j, c in enumerate(coo)])
        self.table = np.zeros((self.keys.size, len(mats)))
        np.add.at(self.table, (inv, owner), np.concatenate([c.data for c in coo]))
        self.shape = n

    def combine(self, coef):
        return sp.csr_array((self.table @ coef, (self.rows, self.cols)), shape=self.shape)


class _Evaluator:
    """The model at parameter factors ``theta = exp(x)``, reusing the prior's assembly
    and constraint elimination.

    A parameter is *linear* when it scales element fields that enter the matrices
    linearly (hinge ``k kr c cr`` components, a body's ``mass`` or ``inertia``, a beam's
    ``E``) and nothing else touches those fields or moves those elements (no other
    parameter on the same hinge component or body, no ``cm`` parameter on a body the
    hinge is attached to): its matrices are ``K = K_1 + (theta - 1) U`` with ``U`` (and
    the same for ``M``, ``C``) built once, and ``dK / d ln theta = theta U`` exactly.
    The other parameters (``cm``, ``arm_inertia`` and whatever shares an element with
    them) have their elements rebuilt at every evaluation
    (:meth:`GlobalModel.with_elements`), and their element-matrix derivatives are
    central differences of those elements' own matrices (step ``H`` in ``ln theta``; no
    eigen solve), accurate to ~1e-9.
    """

    H = 1e-4

    def __init__(self, system, params, beam_elements, n_modes):
        self.system = system
        self.params = list(params)
        self.n_modes = n_modes
        self.gm0 = GlobalModel(system, beam_elements=beam_elements)
        self.labels = self.gm0.dof_labels
        by_id = system.by_id
        cm_bodies = {eid for p in self.params for eid, fld, _ in p.targets if fld == "cm"}
        uses = {}                            # (element, field, component) -> params
        for j, p in enumerate(self.params):
            for eid, fld, idx in p.targets:
                el = by_id[eid]
                comps = [idx] if idx is not None else [None]
                if isinstance(el, RigidBody) or fld == "E":
                    comps = [None]           # a body's (beam's) fields interact
                for c in comps:
                    uses.setdefault((eid, None if not isinstance(el, Hinge) else fld, c),
                                    set()).add(j)
        for (eid, fld, c), js in list(uses.items()):
            if isinstance(by_id[eid], Hinge) and c is None:     # all components
                for c2 in range(3):
                    uses.setdefault((eid, fld, c2), set()).update(js)
        self.linear = []
        # homogeneous: not linear, but the matrices are homogeneous of degree 1 in the
        # factor (hinge stiffnesses on a moving body, a body's mass or inertia that other
        # parameters also change): exact derivatives without differences
        self.homogeneous = [all(
            (isinstance(by_id[eid], Hinge) and fld in ("k", "kr", "c", "cr"))
            or (isinstance(by_id[eid], RigidBody) and fld in ("mass", "inertia"))
            for eid, fld, _ in p.targets) for p in self.params]
        for j, p in enumerate(self.params):
            ok = True
            for eid, fld, idx in p.targets:
                el = by_id[eid]
                if fld not in _LINEAR_FIELDS.get(type(el), ()):
                    ok = False
                elif isinstance(el, Hinge) and (set(el.between) & cm_bodies):
                    ok = False
                else:
                    keys = [(eid, None if not isinstance(el, Hinge) else fld, c)
                            for c in ([idx] if isinstance(el, Hinge) and idx is not None
                                      else ([None, 0, 1, 2] if isinstance(el, Hinge)
                                            else [None]))]
                    if any(uses.get(k, {j}) != {j} for k in keys):
                        ok = False
            self.linear.append(ok)
        # linear parameters: U_j = d(K, M, C) / d theta_j, exact for a linear map
        self.U = {}
        for j, p in enumerate(self.params):
            if not self.linear[j]:
                continue
            terms = []
            for eid in sorted({eid for eid, _, _ in p.targets}):
                el = by_id[eid]
                hi, lo = el, el
                for e2, fld, idx in p.targets:
                    if e2 == eid:
                        hi = _scaled(hi, fld, idx, 1.5, p.anchor)
                        lo = _scaled(lo, fld, idx, 0.5, p.anchor)
                terms += [(1.0, hi, None), (-1.0, lo, None)]
            self.U[j] = self.gm0.element_combination(terms, damping=True)
        self._stack = [_Stack([self.U[j][k] for j in self.U]) for k in range(3)] \
            if self.U else None
        self._lin = np.array(sorted(self.U), dtype=int)
        # the other parameters: elements rebuilt at every evaluation
        ids = {eid for j, p in enumerate(self.params) if not self.linear[j]
               for eid, _, _ in p.targets}
        self.touched = [el.id for el in system.elements if el.id in ids]
        # per parameter: the elements whose matrices it changes (a cm target moves the
        # points of every hinge on that body)
        self.affects = []
        for p in self.params:
            els = {eid for eid, _, _ in p.targets}
            for eid, fld, _ in p.targets:
                if fld == "cm":
                    els |= {h.id for h in system.hinges if eid in h.between}
            self.affects.append(sorted(els))
        self.evaluations = 0
        self._last = (None, None)
        self._els_cache = (None, None)

    def elements(self, theta, only=None):
        """The rebuilt elements with every non-linear factor applied (as :func:`apply`
        does); ``only``: just these element ids."""
        key = (np.asarray(theta).tobytes(), None if only is None else frozenset(only))
        if key[1] is None and self._els_cache[0] == key[0]:
            return self._els_cache[1]
        ids = self.touched if only is None else [e for e in self.touched if e in only]
        by_id = {eid: self.system.by_id[eid] for eid in ids}
        for j, (p, t) in enumerate(zip(self.params, theta)):
            if self.linear[j]:
                continue
            for eid, fld, idx in p.targets:
                if eid in by_id:
                    by_id[eid] = _scaled(by_id[eid], fld, idx, float(t), p.anchor)
        if only is None:
            self._els_cache = (key[0], by_id)
        return by_id

    def solve(self, x) -> _Solution:
        key = np.asarray(x, dtype=float).tobytes()
        if self._last[0] == key:
            return self._last[1]
        theta = np.exp(x)
        els = self.elements(theta)
        extra = None
        if self._stack:
            extra = [st.combine(theta[self._lin] - 1.0) for st in self._stack]
        gm = self.gm0.with_elements(list(els.values()), extra=extra)
        sol = _solution(gm, self.n_modes)
        self.evaluations += 1
        self._last = (key, sol)
        return sol

    def dmatrices(self, x, j, gm, kind=False):
        """``d K_full / d x_j``, ``d M_full / d x_j`` (internal coordinates, sparse;
        ``kind="triplets"``: unassembled, see :meth:`GlobalModel.element_combination`)."""
        if self.linear[j]:
            t = float(np.exp(x[j]))
            return t * self.U[j][0], t * self.U[j][1]
        terms = []
        current = self.elements(np.exp(x))
        own = {eid for eid, _, _ in self.params[j].targets}
        for sign in (1.0, -1.0):
            xs = np.array(x, dtype=float)
            xs[j] += sign * self.H
            els = dict(current)
            els.update(self.elements(np.exp(xs), only=own))
            bodies = {eid: e for eid, e in els.items() if not isinstance(e, Hinge)}
            for eid in self.affects[j]:
                terms.append((sign / (2 * self.H), els.get(eid) or self.system.by_id[eid],
                              bodies))
        return gm.element_combination(terms, damping=kind)

    def dproducts(self, x, j, gm, phi):
        """``(dK_j @ phi, dM_j @ phi)`` for internal-coordinate modes ``phi``."""
        if self.linear[j]:
            t = float(np.exp(x[j]))
            return t * (self.U[j][0] @ phi), t * (self.U[j][1] @ phi)
        if self.homogeneous[j]:
            dK, dM = self._homogeneous(x, j, gm)
        else:
            dK, dM = self.dmatrices(x, j, gm, kind="triplets")
        return dK.matmul(phi), dM.matmul(phi)

    def _homogeneous(self, x, j, gm):
        """Exact ``d / d ln theta_j`` of a factor the element matrices are homogeneous of
        degree 1 in (given the other factors): the current contribution of what it
        scales.  Hinge ``k kr``: those springs at the current geometry; body ``mass``:
        the body's mass block; body ``inertia``: its rotational part (the arm increments
        and the other scalings of the tensor are linear in it; ``cm`` leaves the block
        at the centre of mass unchanged)."""
        cur = self.elements(np.exp(x))
        bodies = {eid: e for eid, e in cur.items() if not isinstance(e, Hinge)}
        dK, dM = Triplets(), Triplets()
        for eid, fld, idx in self.params[j].targets:
            el = cur.get(eid) or self.system.by_id[eid]
            if isinstance(el, Hinge):
                if fld in ("c", "cr"):
                    continue
                v = np.array(getattr(el, fld), dtype=float)
                if idx is not None:
                    keep = np.zeros(3)
                    keep[idx] = 1.0
                    v = v * keep
                dK.extend(gm.spring_matrices(el, **{fld: v}, bodies=bodies))
            else:
                _, M = gm.element_combination([(1.0, el, bodies)], damping="triplets")
                if fld == "inertia":
                    o = gm._offset[eid]
                    r, c, val = M.coo()
                    rot = (r >= o + 3) & (c >= o + 3)
                    M = Triplets()
                    M.add_coo((r[rot], c[rot], val[rot]))
                dM.extend(M)
        return dK, dM


@dataclass(frozen=True)
class ShapeTarget:
    """Mode ``mode`` (1-based) must carry at least ``min_fraction`` of its kinetic energy
    in ``body`` along/about ``directions`` (``x y z rx ry rz``), e.g. waviness paper 3.3:
    mode 12 = the fly-cutting head moving along z."""

    mode: int
    body: int
    directions: tuple
    min_fraction: float
    weight: float = 1.0


def _shape_mask(labels, body, directions):
    mask = np.zeros(len(labels), bool)
    for i, lab in enumerate(labels):
        parts = lab.split()
        if len(parts) == 3 and parts[0] == "body" and int(parts[1]) == body \
                and _DOF_DIRS.get(parts[2]) in directions:
            mask[i] = True
    return mask


def _fraction(V, W, i, mask):
    ke = V[:, i] * W[:, i]
    return float(ke[mask].sum() / ke.sum())


def mac(Va, Wa, Vb, Wb) -> np.ndarray:
    """Mass-weighted MAC ``(a^T M b)^2 / ((a^T M a)(b^T M b))``, shape (n_a, n_b)."""
    num = (Va.T @ Wb) ** 2
    da = np.einsum("ij,ij->j", Va, Wa)
    db = np.einsum("ij,ij->j", Vb, Wb)
    return num / np.outer(da, db)


@dataclass
class CalibrationResult:
    """Outcome of :func:`calibrate`.

    Attributes
    ----------
    theta : ndarray  fitted factors
    frequencies_prior_hz, frequencies_hz : ndarray  paired model frequencies (n_test,)
    test_hz : ndarray
    pairing : ndarray  model mode index (0-based) paired with each test mode
    mac_to_prior : ndarray  MAC of each paired mode with its prior shape
    in_order : bool  the paired modes are the first n model modes in order
    """

    system: object
    params: list
    theta: np.ndarray
    test_hz: np.ndarray
    frequencies_prior_hz: np.ndarray
    frequencies_hz: np.ndarray
    pairing: np.ndarray
    mac_to_prior: np.ndarray
    in_order: bool
    cost: float
    nfev: int
    regularisation: float
    notes: list = field(default_factory=list)
    evaluations: int = 0
    jacobian_evaluations: int = 0
    jacobian: str = "analytic"

    @property
    def errors_pct(self) -> np.ndarray:
        return 100 * (self.frequencies_hz - self.test_hz) / self.test_hz

    @property
    def max_error_pct(self) -> float:
        return float(np.max(np.abs(self.errors_pct)))

    @property
    def rms_error_pct(self) -> float:
        return float(np.sqrt(np.mean(self.errors_pct ** 2)))

    def report(self) -> str:
        """Plain-text report: parameters moved, frequencies before/after, pairing."""
        lines = ["parameter                                  prior   fitted   change  bounds"]
        for p, t in zip(self.params, self.theta):
            flag = "  AT BOUND" if (t <= p.lower * 1.001 or t >= p.upper * 0.999) else ""
            lines.append(f"{p.name[:40]:40s} {1.0:7.3f} {t:8.3f} {100 * (t - 1):+7.1f}%  "
                         f"[{p.lower:g}, {p.upper:g}]{flag}")
        e0 = 100 * (self.frequencies_prior_hz - self.test_hz) / self.test_hz
        lines.append("")
        lines.append(" n   test [Hz]  prior [Hz]  err %  fitted [Hz]  err %  MAC(prior)")
        for i, (ft, f0, f1, m) in enumerate(zip(self.test_hz, self.frequencies_prior_hz,
                                                self.frequencies_hz, self.mac_to_prior)):
            lines.append(f"{i + 1:2d} {ft:11.2f} {f0:11.2f} {e0[i]:+6.2f} {f1:12.2f} "
                         f"{self.errors_pct[i]:+6.2f}  {m:6.3f}")
        lines.append(f"prior: max {np.max(np.abs(e0)):.2f} %, RMS {np.sqrt(np.mean(e0 ** 2)):.2f} %;"
                     f" fitted: max {self.max_error_pct:.2f} %, RMS {self.rms_error_pct:.2f} %")
        lines.append(f"paired in order: {self.in_order}; evaluations {self.nfev} "
                     f"(eigen solves {self.evaluations}, {self.jacobian} Jacobian "
                     f"x {self.jacobian_evaluations}); regularisation "
                     f"{self.regularisation:g}")
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)


@single_threaded
def calibrate(system, params, test_hz, *, weights=None, regularisation: float = 1e-3,
              beam_elements: int = 10, extra_modes: int = 8, rounds: int = 4,
              max_nfev: int = 200, clear_above_hz: Optional[float] = None,
              clear_weight: float = 1.0, shapes=(), jacobian: str = "analytic"
              ) -> CalibrationResult:
    """Fit parameter factors so the model's first modes match ``test_hz``.

    Parameters
    ----------
    params : sequence of Parameter
    test_hz : array_like, shape (n,)  [Hz]
        Measured natural frequencies, ascending, paired in order at the prior.
    weights : array_like, shape (n,), optional
    regularisation : float
        ``lambda`` of the Tikhonov term on ``ln theta``.
    extra_modes : int
        Model modes beyond ``n`` considered when tracking (so a mode can leave the band).
    rounds : int
        Outer rounds; the MAC reference shapes are refreshed after each.
    shapes : sequence of ShapeTarget
        Mode-shape targets, one-sided penalties ``weight * max(0, min - fraction)``.
    clear_above_hz : float, optional
        Every model mode that is not paired must lie above this frequency (default:
        3 % above the highest measured one): a one-sided penalty keeps unmeasured modes
        out of the band, so the paired modes stay the first ``n`` in order.
    jacobian : {"analytic", "fd"}
        ``"analytic"``: eigenvalue sensitivities ``d lambda = phi^T (dK - lambda dM) phi``
        (mass-normalised ``phi``) and, for the shape targets, eigenvector sensitivities
        from the bordered system of Nelson's method; ``dK``, ``dM`` are differences of
        the touched elements' own matrices.  ``"fd"``: forward differences of the
        residual (one eigen solve per parameter per Jacobian; kept for comparison).

    References
    ----------
    R. L. Fox, M. P. Kapoor, "Rates of change of eigenvalues and eigenvectors", AIAA J.
    6 (1968) 2426-2429 (eigenvalue sensitivity).  R. B. Nelson, "Simplified calculation
    of eigenvector derivatives", AIAA J. 14 (1976) 1201-1205.
    """
    if jacobian not in ("analytic", "fd"):
        raise ValueError(f"jacobian must be 'analytic' or 'fd', got {jacobian!r}")
    params = list(params)
    test = np.asarray(test_hz, dtype=float)
    n = test.size
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=float)
    f_clear = clear_above_hz if clear_above_hz is not None else 1.03 * test.max()
    lo = np.log([p.lower for p in params])
    hi = np.log([p.upper for p in params])
    nm = n + extra_modes
    ev = _Evaluator(system, params, beam_elements, nm)
    s0 = _solution(ev.gm0, nm)
    f0, V0, W0, M0 = s0.f, s0.V, s0.W, s0.M_full
    masks = [_shape_mask(ev.labels, t.body, t.directions) for t in shapes]
    if f0.size < n:
        raise ValueError(f"the prior model has only {f0.size} modes; {n} measured")
    ref = {"V": V0[:, :n], "W": W0[:, :n], "f": f0[:n]}
    notes = []

    def track(f, V, W, Mc):
        """Hungarian assignment of the reference shapes to the current modes by MAC
        (with frequency proximity as a tie-break)."""
        M = mac(ref["V"], Mc @ ref["V"], V, W)   # one metric: the current mass (n, nm)
        df = np.abs(f[None, :] - ref["f"][:, None]) / ref["f"][:, None]
        rows, cols = linear_sum_assignment(-(M - 0.5 * np.minimum(df, 1.0)))
        order = np.argsort(rows)
        return cols[order], M[rows, cols][order]

    fit = _Fit(ev, test, w, nm, f_clear, clear_weight, shapes, masks, regularisation)
    residual, jac = fit.residual, fit.jac

    if jacobian == "analytic":
        ls_kw = dict(jac=jac)
    else:
        ls_kw = dict(diff_step=1e-3)           # forward differences of the residual
    # start strictly inside the bounds: at a bound a finite-difference step is cut to
    # ~1e-10 and the Jacobian becomes round-off (seen: entries ~1e8)
    x = np.clip(np.zeros(len(params)), lo + 0.02, hi - 0.02)
    nfev = njev = 0
    for k in range(rounds):
        # dogbox, Jacobian-scaled: several factors end on their bounds, along which the
        # reflective trf crawled (2000+ evaluations to converge from the same start; it
        # used to stop early on a noisy finite-difference Jacobian, 1 % off the minimum)
        sol = least_squares(residual, x, bounds=(lo, hi), method="dogbox", x_scale="jac",
                            max_nfev=max_nfev, **ls_kw)
        nfev += sol.nfev
        njev += sol.njev or 0
        moved = np.max(np.abs(sol.x - x)) if x.size else 0.0
        st = ev.solve(sol.x)
        f, V, W, Mc = st.f, st.V, st.W, st.M_full
        idx, macs = track(f, V, W, Mc)
        swaps = [(i, int(j)) for i, j in enumerate(idx) if i != j]
        # modes of a near-degenerate cluster (within 5 %) mix freely: MAC cannot order
        # them, so exchanges inside such a cluster are not swaps
        real = [(i, j) for i, j in swaps
                if j >= n or abs(ref["f"][i] - ref["f"][j]) > 0.05 * ref["f"][i]]
        if real:
            notes.append(f"round {k + 1}: MAC tracking found modes out of order "
                         f"({[(i + 1, j + 1) for i, j in real]}); step rejected")
            break
        if swaps:
            notes.append(f"round {k + 1}: near-degenerate modes exchanged shapes "
                         f"({[(i + 1, j + 1) for i, j in swaps]}), accepted")
        x = sol.x
        ref = {"V": V[:, :n], "W": W[:, :n], "f": f[:n]}
        if moved < 1e-6:
            break
    st = ev.solve(x)
    s = apply(system, params, np.exp(x))
    f, V, W = st.f, st.V, st.W
    idx = np.arange(n)
    mac0 = np.array([mac(V0[:, [i]], W0[:, [i]], V[:, [i]], M0 @ V[:, [i]])[0, 0]
                     for i in range(n)])             # in the prior's mass metric
    in_order = bool((f.size == n or f[n] > f[n - 1]) and np.all(np.diff(f[:n]) >= 0))
    for t, mk in zip(shapes, masks):
        fr = _fraction(V, W, t.mode - 1, mk)
        ok = "met" if fr >= t.min_fraction else "NOT met"
        notes.append(f"shape target mode {t.mode}: body {t.body} {'/'.join(t.directions)} "
                     f"carries {fr:.0%} of the kinetic energy (target >= "
                     f"{t.min_fraction:.0%}): {ok}")
    for i, m in enumerate(mac0):
        if m < 0.5:
            notes.append(f"mode {i + 1} changed shape during the fit (MAC {m:.2f} with "
                         "its prior shape)")
    cost = float(np.sum(residual(x) ** 2))
    return CalibrationResult(s, params, np.exp(x), test, f0[:n], f[idx], idx, mac0,
                             in_order, cost, nfev, regularisation, notes,
                             evaluations=ev.evaluations, jacobian_evaluations=njev,
                             jacobian=jacobian)


class _Fit:
    """Residual and Jacobian of the least-squares problem (see :func:`calibrate`)."""

    def __init__(self, ev, test, w, nm, f_clear, clear_weight, shapes, masks, reg):
        self.ev, self.test, self.w, self.nm = ev, test, w, nm
        self.n = test.size
        self.f_clear, self.clear_weight = f_clear, clear_weight
        self.shapes, self.masks, self.reg = list(shapes), masks, reg

    def parts(self, sol):
        n, nm, f = self.n, self.nm, sol.f
        r = self.w * (f[:n] - self.test) / self.test
        clear = self.clear_weight * np.maximum(0.0, (self.f_clear - f[n:]) / self.f_clear)
        clear = np.concatenate([clear, np.zeros(max(0, nm - n - clear.size))])
        fr = np.array([_fraction(sol.V, sol.W, t.mode - 1, mk)
                       for t, mk in zip(self.shapes, self.masks)])
        sh = np.array([t.weight * max(0.0, t.min_fraction - q)
                       for t, q in zip(self.shapes, fr)])
        return r, clear, fr, sh

    def residual(self, x):
        # inside a round the pairing is by order (the sorted frequencies are continuous
        # functions of the parameters, so the Jacobian is well defined even where modes
        # are nearly degenerate); MAC tracking between rounds checks that no mode swapped
        r, clear, _, sh = self.parts(self.ev.solve(x))
        return np.concatenate([r, clear, sh, np.sqrt(self.reg) * np.asarray(x)])

    def jac(self, x):
        sol = self.ev.solve(x)
        n, nm, f = self.n, self.nm, sol.f
        m = min(nm, f.size)
        _, _, fr, _ = self.parts(sol)
        npar = len(self.ev.params)
        dlam = np.zeros((m, npar))
        active = [i for i, t in enumerate(self.shapes) if fr[i] < t.min_fraction]
        bord = {i: _Bordered(sol, self.shapes[i].mode - 1) for i in active}
        dsh = np.zeros((len(self.shapes), npar))
        phi = sol.phi_i[:, :m]
        dKp = np.zeros((npar,) + phi.shape)
        dMp = np.zeros_like(dKp)
        for j in range(npar):
            dKp[j], dMp[j] = self.ev.dproducts(x, j, sol.gm, phi)
        dlam = (np.einsum("im,jim->mj", phi, dKp)
                - sol.lam[:m, None] * np.einsum("im,jim->mj", phi, dMp))
        for i in active:
            dsh[i] = -self.shapes[i].weight * bord[i].dfraction(
                dKp[:, :, self.shapes[i].mode - 1], dMp[:, :, self.shapes[i].mode - 1],
                dlam[self.shapes[i].mode - 1], self.masks[i])
        # f = sqrt(lambda) / (2 pi): df = dlambda / (8 pi^2 f)
        df = dlam / (8.0 * np.pi ** 2 * np.maximum(f[:m], 1e-300))[:, None]
        dclear = np.zeros((nm - n, npar))
        on = np.flatnonzero(f[n:m] < self.f_clear)
        dclear[on] = -self.clear_weight / self.f_clear * df[n:m][on]
        return np.vstack([self.w[:, None] / self.test[:, None] * df[:n], dclear, dsh,
                          np.sqrt(self.reg) * np.eye(npar)])


class _Bordered:
    """Derivative of mode ``i``'s kinetic-energy fraction in a body (a shape target).

    Nelson's bordered system in reduced coordinates,
    ``[[K - lam M, M phi], [phi^T M, 0]] [dphi; c] = [-(dK - lam dM - dlam M) phi;
    -phi^T dM phi / 2]``, gives the eigenvector derivative of the mass-normalised mode.
    """

    def __init__(self, sol, i):
        gm = sol.gm
        self.sol, self.i = sol, i
        K, M = gm.K, gm.M
        phi = sol.phi_r[:, i]
        self.Mphi = M @ phi
        A = np.block([[K - sol.lam[i] * M, self.Mphi[:, None]],
                      [self.Mphi[None, :], np.zeros((1, 1))]])
        self.lu = lu_factor(A)
        self.B = gm.basis_internal

    def dfraction(self, dKp, dMp, dlam, mask):
        """``d fraction / d x_j`` for all parameters: ``dKp[j] = dK_j phi_i`` (internal
        full coordinates), ``dMp`` the same, ``dlam[j]`` the eigenvalue derivatives."""
        sol, i = self.sol, self.i
        gm = sol.gm
        # reduced right-hand sides: -(basis^T (dK - lam dM) phi_internal - dlam M phi)
        rhs = -(self.B.T @ (dKp - sol.lam[i] * dMp).T - self.Mphi[:, None] * dlam[None, :])
        norm = -0.5 * (dMp @ sol.phi_i[:, i])
        sol_b = lu_solve(self.lu, np.vstack([rhs, norm[None, :]]))
        dphi = gm.internal_to_full(self.B @ sol_b[:-1])            # (n_full, npar)
        v, Wv = sol.V[:, i], sol.W[:, i]
        dW = gm.internal_to_full(dMp.T) + sol.M_full @ dphi
        ke = v * Wv
        dke = dphi * Wv[:, None] + v[:, None] * dW
        a, b = ke[mask].sum(), ke.sum()
        return (dke[mask].sum(0) * b - a * dke.sum(0)) / b ** 2


def load_spec(path):
    """Read a calibration spec (TOML): ``[calibration]`` and ``[[parameter]]`` tables.

    ::

        [calibration]
        prior = "ufcmt_prior.toml"     # relative to the spec file
        regularisation = 1e-3
        [[parameter]]
        name = "foundation isolation, vertical"
        targets = [[44, "k", 2]]       # [element, field, index] (index omitted: all)
        lower = 0.3
        upper = 3.0
        note = "why uncertain; why these bounds"
    """
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise ModelError(f"TOML syntax error: {err}", source=str(path)) from None
    cal = doc.get("calibration", {})
    params = []
    for i, t in enumerate(doc.get("parameter", [])):
        where = f"parameter '{t.get('name', i)}'"
        try:
            targets = tuple((int(tt[0]), str(tt[1]), int(tt[2]) if len(tt) > 2 else None)
                            for tt in t["targets"])
            anchor = tuple(float(a) for a in t["anchor"]) if "anchor" in t else None
            params.append(Parameter(str(t["name"]), targets, float(t.get("lower", 0.2)),
                                    float(t.get("upper", 5.0)), str(t.get("note", "")),
                                    anchor))
        except (KeyError, TypeError, ValueError, IndexError) as err:
            raise ModelError(f"bad parameter entry ({err})", element=where,
                             source=str(path)) from None
    shapes = []
    for i, t in enumerate(doc.get("shape", [])):
        try:
            shapes.append(ShapeTarget(int(t["mode"]), int(t["body"]),
                                      tuple(str(d) for d in t["directions"]),
                                      float(t["min_fraction"]), float(t.get("weight", 1.0))))
        except (KeyError, TypeError, ValueError) as err:
            raise ModelError(f"bad shape entry ({err})", element=f"shape {i + 1}",
                             source=str(path)) from None
    try:
        mode_weights = {int(k): float(v) for k, v in cal.get("mode_weights", {}).items()}
    except (TypeError, ValueError, AttributeError) as err:
        raise ModelError(f"mode_weights must map mode numbers to weights ({err})",
                         element="[calibration]", field="mode_weights",
                         source=str(path)) from None
    prior = cal.get("prior")
    return {"prior": (path.parent / prior) if prior else None, "shapes": shapes,
            "regularisation": float(cal.get("regularisation", 1e-3)),
            "beam_elements": int(cal.get("beam_elements", 10)),
            "mode_weights": mode_weights,
            "params": params}


def calibrate_spec(spec_path, prior_path=None):
    """Run the calibration a spec file describes (what ``ufcmt calibrate`` does).

    The measured frequencies are the prior's ``[[reference_mode]]`` entries; the spec's
    ``mode_weights`` table (mode number -> weight) weights them.  Returns
    ``(CalibrationResult, prior_path)``.
    """
    from mstmm.modelfile import load_model
    spec = load_spec(spec_path)
    prior_path = prior_path or spec["prior"]
    if prior_path is None:
        raise ModelError("no prior model: give one in [calibration] prior or --prior",
                         source=str(spec_path), field="prior")
    prior = load_model(prior_path)
    test = [r["frequency_hz"] for r in prior.references.get("modes", [])]
    if not test:
        raise ModelError("no [[reference_mode]] entries to calibrate against",
                         source=str(prior_path), field="reference_mode")
    weights = np.ones(len(test))
    for n, w in spec["mode_weights"].items():
        if not 1 <= n <= len(test):
            raise ModelError(f"mode_weights names mode {n}, but the prior has {len(test)} "
                             "reference modes", source=str(spec_path), field="mode_weights")
        weights[n - 1] = w
    res = calibrate(prior, spec["params"], test, weights=weights,
                    regularisation=spec["regularisation"],
                    beam_elements=spec["beam_elements"], shapes=spec["shapes"])
    return res, prior_path


def write_calibrated(result: CalibrationResult, path, *, prior_path=None, spec_path=None):
    """Write the calibrated model with every changed parameter's provenance in its note."""
    from mstmm.modelfile import dump_model
    by_id = dict(result.system.by_id)
    for p, t in zip(result.params, result.theta):
        for eid, fld, idx in p.targets:
            el = by_id[eid]
            comp = f"{fld}[{idx}]" if idx is not None else fld
            tag = (f" | calibrated ({p.name}): {comp} x {t:.4f} against the modal test "
                   f"(waviness paper Table 3)")
            by_id[eid] = dataclasses.replace(el, note=(el.note + tag).strip(" |"))
    prior_desc = result.system.description
    desc = (f"Calibrated to the modal test (waviness paper Table 3; max |error| "
            f"{result.max_error_pct:.2f} %, RMS {result.rms_error_pct:.2f} %) by ufcmt "
            f"calibrate from the prior" + (f": {prior_desc}" if prior_desc else ""))
    system = result.system.replace(elements=tuple(by_id[e.id] for e in result.system.elements),
                                   description=desc)
    header = "\n".join([
        "UFCMT model calibrated to the modal test of the waviness paper (Table 3).",
        f"Generated by: ufcmt calibrate --prior {prior_path} --spec {spec_path} -o {path}",
        "Do not edit by hand: edit the prior or the spec and regenerate.",
        f"Fit (global formulation inside the fit): max |error| {result.max_error_pct:.2f} %, "
        f"RMS {result.rms_error_pct:.2f} %, paired in order: {result.in_order}",
    ] + [f"  {p.name}: x {t:.4f}" for p, t in zip(result.params, result.theta)])
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    dump_model(system, path, header=header)
    return path
