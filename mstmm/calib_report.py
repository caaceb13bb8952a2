"""What a calibration found: the result object, identifiability and the verdicts.

:func:`mstmm.calibrate.calibrate` returns a :class:`CalibrationResult`; the
identifiability analysis (:func:`identifiability`) is the singular value decomposition
of the weighted frequency sensitivity matrix ``S = d r / d ln theta`` (rows
``r_i = w_i (f_i - f_i^test) / f_i^test``, one per test mode; one column per parameter).

References
----------
R. C. Aster, B. Borchers, C. H. Thurber, *Parameter Estimation and Inverse Problems*,
3rd ed., Elsevier 2019, ch. 3 (the SVD, model null space, resolution).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: a paired mode must keep at least this MAC with its prior shape (unless exempted)
MAC_MIN = 0.9


@dataclass(frozen=True)
class Direction:
    """A direction in ``ln theta`` space and how well the data determine it.

    ratio : float  ``sigma / sigma_max`` (0: the data do not see it at all)
    sigma : float  its singular value
    vector : ndarray, shape (n_params,)  unit right singular vector (largest entry > 0)
    names : tuple of str  parameter names, in the order of ``vector``
    """

    ratio: float
    sigma: float
    vector: np.ndarray
    names: tuple

    def components(self, min_abs: float = 0.1) -> list:
        """``[(name, component), ...]`` with ``|component| >= min_abs``, largest first."""
        order = np.argsort(-np.abs(self.vector))
        return [(self.names[k], float(self.vector[k])) for k in order
                if abs(self.vector[k]) >= min_abs]

    def describe(self) -> str:
        terms = " ".join(f"{'+' if c >= 0 else '-'}{abs(c):.2f} [{n}]"
                         for n, c in self.components())
        return f"sigma/sigma_max = {self.ratio:.1e}: {terms}"


@dataclass(frozen=True)
class Identifiability:
    """SVD of the weighted frequency sensitivity matrix at one parameter state.

    singular_values : ndarray, shape (n_params,)
        Descending; padded with zeros when there are more parameters than test modes
        (those directions lie in the null space).
    condition : float  ``sigma_max / sigma_min`` (``inf`` with a null space)
    rtol : float  directions with ``sigma / sigma_max < rtol`` are poorly determined
    poor : list of Direction
    """

    singular_values: np.ndarray
    condition: float
    rtol: float
    poor: list

    def to_dict(self) -> dict:
        return {"singular_values": self.singular_values.tolist(),
                "condition_number": (float(self.condition) if np.isfinite(self.condition)
                                     else None),
                "rtol": self.rtol,
                "poorly_determined": [
                    {"ratio": d.ratio, "sigma": d.sigma,
                     "components": [{"name": n, "component": c}
                                    for n, c in d.components(0.0)]}
                    for d in self.poor]}


def identifiability(S, names, rtol: float = 1e-2) -> Identifiability:
    """Singular values and poorly determined directions of ``S``, shape (n, p).

    A right singular vector whose ``sigma / sigma_max`` is below ``rtol`` is a
    combination of parameters (in ``ln theta``) that changes the weighted frequency
    residuals by less than ``rtol`` times the best-determined one: the data do not fix
    it, only the regularisation does.
    """
    S = np.asarray(S, dtype=float)
    n, p = S.shape
    if p == 0:
        return Identifiability(np.zeros(0), 1.0, rtol, [])
    _, s, Vt = np.linalg.svd(S, full_matrices=True)
    sig = np.zeros(p)
    sig[:s.size] = s
    smax = float(sig.max())
    ratio = sig / smax if smax > 0 else np.zeros(p)
    smin = float(sig.min())
    cond = smax / smin if smin > 0 else np.inf
    poor = []
    for k in range(p):
        if ratio[k] < rtol:
            v = Vt[k].copy()
            if v[np.argmax(np.abs(v))] < 0:
                v = -v
            poor.append(Direction(float(ratio[k]), float(sig[k]), v, tuple(names)))
    return Identifiability(sig, cond, rtol, poor)


@dataclass
class CalibrationResult:
    """Outcome of :func:`mstmm.calibrate.calibrate`.

    Attributes
    ----------
    system : System  the calibrated model (bodies built by their constructors)
    theta : ndarray, shape (p,)  fitted factors
    test_hz : ndarray, shape (n,)  [Hz]
    frequencies_prior_hz, frequencies_hz : ndarray, shape (n,)  [Hz]
        The paired model modes at the prior and at the fit.
    pairing : ndarray, shape (n,)
        Model mode index (0-based among the elastic modes) paired with each test mode.
    weights : ndarray, shape (n,)  weight of each test mode (0: left out of the fit)
    mac_to_prior : ndarray, shape (n,)  MAC of each paired mode with its prior shape
    in_order : bool  no round of the fit had to be rejected for swapped modes
    unmeasured : list of dict
        ``{"mode", "prior_hz", "frequency_hz"}`` of the declared unmeasured modes
        (``mode`` 1-based), at the prior and at the fit.
    identifiability_prior, identifiability : Identifiability
        Of the weighted sensitivity matrix at the prior and at the solution.
    constraints : list of dict
        Every verdict: ``{"kind": "shape"|"mac"|"realizable", "met": bool,
        "message": str, ...}``.
    margins : dict
        Body id -> its six realizability margins at the fit (bodies with ``bounds``
        that a parameter touches).
    elapsed_s : float  [s]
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
    weights: np.ndarray = None
    unmeasured: list = field(default_factory=list)
    identifiability_prior: Identifiability = None
    identifiability: Identifiability = None
    constraints: list = field(default_factory=list)
    margins: dict = field(default_factory=dict)
    elapsed_s: float = 0.0

    @property
    def errors_pct(self) -> np.ndarray:
        return 100 * (self.frequencies_hz - self.test_hz) / self.test_hz

    @property
    def max_error_pct(self) -> float:
        return float(np.max(np.abs(self.errors_pct)))

    @property
    def rms_error_pct(self) -> float:
        return float(np.sqrt(np.mean(self.errors_pct ** 2)))

    @property
    def at_bound(self) -> list:
        """Per parameter: the factor ended within 0.1 % of its lower or upper bound."""
        return [bool(t <= p.lower * 1.001 or t >= p.upper * 0.999)
                for p, t in zip(self.params, self.theta)]

    @property
    def constraints_failed(self) -> list:
        """Messages of the constraints the calibrated model misses (empty: all met)."""
        return [c["message"] for c in self.constraints if not c["met"]]

    def parameters_table(self) -> list:
        return [{"name": p.name, "factor": float(t), "lower": p.lower, "upper": p.upper,
                 "at_bound": b}
                for p, t, b in zip(self.params, self.theta, self.at_bound)]

    def report(self) -> str:
        """Plain-text report: parameters moved, frequencies before/after, pairing,
        identifiability and the constraint verdicts."""
        lines = ["parameter                                  prior   fitted   change  bounds"]
        for p, t, b in zip(self.params, self.theta, self.at_bound):
            flag = "  AT BOUND" if b else ""
            lines.append(f"{p.name[:40]:40s} {1.0:7.3f} {t:8.3f} {100 * (t - 1):+7.1f}%  "
                         f"[{p.lower:g}, {p.upper:g}]{flag}")
        e0 = 100 * (self.frequencies_prior_hz - self.test_hz) / self.test_hz
        lines.append("")
        lines.append(" n  model   test [Hz]  prior [Hz]  err %  fitted [Hz]  err %  MAC(prior)")
        w = self.weights if self.weights is not None else np.ones(self.test_hz.size)
        for i, (ft, f0, f1, m) in enumerate(zip(self.test_hz, self.frequencies_prior_hz,
                                                self.frequencies_hz, self.mac_to_prior)):
            out = "  (not fitted)" if w[i] == 0 else ""
            lines.append(f"{i + 1:2d} {int(self.pairing[i]) + 1:5d} {ft:11.2f} {f0:11.2f} "
                         f"{e0[i]:+6.2f} {f1:12.2f} {self.errors_pct[i]:+6.2f}  {m:6.3f}{out}")
        lines.append(f"prior: max {np.max(np.abs(e0)):.2f} %, RMS {np.sqrt(np.mean(e0 ** 2)):.2f} %;"
                     f" fitted: max {self.max_error_pct:.2f} %, RMS {self.rms_error_pct:.2f} %")
        for u in self.unmeasured:
            lines.append(f"unmeasured model mode {u['mode']}: prior {u['prior_hz']:.2f} Hz, "
                         f"fitted {u['frequency_hz']:.2f} Hz")
        for label, idf in (("prior", self.identifiability_prior),
                           ("solution", self.identifiability)):
            if idf is None:
                continue
            sv = " ".join(f"{s:.3g}" for s in idf.singular_values)
            lines.append(f"sensitivity singular values at the {label}: {sv} "
                         f"(condition {idf.condition:.3g}); {len(idf.poor)} direction(s) "
                         f"below {idf.rtol:g} sigma_max")
            lines += [f"  poorly determined: {d.describe()}" for d in idf.poor]
        lines.append(f"paired in order: {self.in_order}; evaluations {self.nfev} "
                     f"(eigen solves {self.evaluations}, {self.jacobian} Jacobian "
                     f"x {self.jacobian_evaluations}); regularisation "
                     f"{self.regularisation:g}; {self.elapsed_s:.1f} s")
        lines += [f"note: {n}" for n in self.notes]
        failed = self.constraints_failed
        lines.append(f"constraints: {len(self.constraints) - len(failed)} of "
                     f"{len(self.constraints)} met" + (":" if failed else ""))
        lines += [f"  FAILED: {m}" for m in failed]
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """The JSON document of ``ufcmt calibrate --json`` (without ``output``)."""
        return {
            "parameters": self.parameters_table(),
            "test_hz": self.test_hz.tolist(), "frequencies_hz": self.frequencies_hz.tolist(),
            "frequencies_prior_hz": self.frequencies_prior_hz.tolist(),
            "pairing": [int(j) + 1 for j in self.pairing],
            "errors_pct": self.errors_pct.tolist(), "max_error_pct": self.max_error_pct,
            "rms_error_pct": self.rms_error_pct,
            "mac_to_prior": self.mac_to_prior.tolist(), "in_order": self.in_order,
            "unmeasured_modes": list(self.unmeasured),
            "identifiability": {
                "prior": self.identifiability_prior.to_dict()
                if self.identifiability_prior else None,
                "solution": self.identifiability.to_dict() if self.identifiability else None},
            "constraints": [dict(c) for c in self.constraints],
            "constraints_failed": self.constraints_failed,
            "realizability_margins": {str(k): list(map(float, v))
                                      for k, v in self.margins.items()},
            "evaluations": self.evaluations, "nfev": self.nfev, "cost": self.cost,
            "notes": list(self.notes), "elapsed_s": self.elapsed_s,
            "units": {"test_hz": "Hz", "frequencies_hz": "Hz", "frequencies_prior_hz": "Hz",
                      "prior_hz": "Hz", "frequency_hz": "Hz", "errors_pct": "%",
                      "max_error_pct": "%", "rms_error_pct": "%", "factor": "1",
                      "lower": "1", "upper": "1", "elapsed_s": "s"}}
