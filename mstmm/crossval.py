"""Held-out validation of a calibration: leave one mode out, fit, predict it.

For each test mode ``i`` the spec's calibration runs without mode ``i``'s frequency
residual (weight 0; its pairing stays, so its model counterpart is tracked and the
band penalty does not act on it) and the fitted model predicts it.  The held-out
error of mode ``i`` is that prediction's error; the in-sample errors are those of the
full fit.  A model whose parameters only absorb the data predicts held-out modes
badly even when its in-sample fit is good.

Without mode ``i`` some factor may be undetermined.  The fold then pulls every factor
toward its prior value (start values too), so that factor stays where the prior put it
rather than drifting to a bound along a direction no datum sees.  Such a prediction is
*genuine* unless the undetermined direction is carried by a start value set from the
left-out mode itself (``regularise = false`` and ``start_from`` naming that mode in the
spec): then the "prediction" just returns what that mode's measurement put in, so the
mode is reported as not genuinely predicted and left out of the genuine RMS.

The folds run in parallel over local processes (:mod:`concurrent.futures`); every
fold is an independent calibration with single-threaded BLAS (the library's
default), so ``workers`` processes use ``workers`` cores.

References
----------
T. Hastie, R. Tibshirani, J. Friedman, *The Elements of Statistical Learning*, 2nd ed.,
Springer 2009, section 7.10 (cross-validation; leave-one-out).
"""

from __future__ import annotations

import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


def _stats(errors) -> dict:
    e = np.asarray(errors, dtype=float)
    return {"errors_pct": e.tolist(), "max_pct": float(np.max(np.abs(e))),
            "rms_pct": float(np.sqrt(np.mean(e ** 2)))}


@dataclass
class CrossValidation:
    """Outcome of :func:`cross_validate`.

    Attributes
    ----------
    test_hz : ndarray, shape (n,)  [Hz]
    in_sample_pct : ndarray, shape (n,)  errors of the full fit [%]
    held_out_pct : ndarray, shape (n,)
        Error of mode ``i`` predicted by the fit without it [%].
    held_out_hz : ndarray, shape (n,)  those predictions [Hz]
    folds : list of dict
        Per left-out mode: ``mode``, ``theta`` (fitted factors), ``unidentified``
        (poorly determined directions at the prior without that mode),
        ``constraints_failed``, ``elapsed_s``.
    in_sample_constraints_failed : list of str  constraints the full fit misses
    wall_s : float  wall time of all fits [s]
    workers : int
    """

    test_hz: np.ndarray
    in_sample_pct: np.ndarray
    held_out_pct: np.ndarray
    held_out_hz: np.ndarray
    folds: list = field(default_factory=list)
    parameters: list = field(default_factory=list)
    in_sample_theta: np.ndarray = None
    in_sample_constraints_failed: list = field(default_factory=list)
    wall_s: float = 0.0
    workers: int = 1

    @property
    def genuine(self) -> np.ndarray:
        """Per test mode: its held-out prediction did not just return a start value."""
        g = np.ones(self.test_hz.size, bool)
        for f in self.folds:
            g[f["mode"] - 1] = f.get("genuine", True)
        return g

    def to_dict(self) -> dict:
        """The JSON document of ``ufcmt calibrate --cross-validate --json``."""
        return {"in_sample": {**_stats(self.in_sample_pct),
                              "constraints_failed": list(self.in_sample_constraints_failed)},
                "held_out": {**_stats(self.held_out_pct),
                             "predicted_hz": self.held_out_hz.tolist(),
                             "genuine": self.genuine.tolist()},
                "held_out_genuine": {**_stats(self.held_out_pct[self.genuine]),
                                     "modes": (np.flatnonzero(self.genuine) + 1).tolist()},
                "test_hz": self.test_hz.tolist(),
                "parameters": list(self.parameters),
                "in_sample_theta": self.in_sample_theta.tolist(),
                "folds": [dict(f) for f in self.folds],
                "wall_s": self.wall_s, "workers": self.workers,
                "units": {"errors_pct": "%", "max_pct": "%", "rms_pct": "%",
                          "predicted_hz": "Hz", "test_hz": "Hz", "wall_s": "s",
                          "elapsed_s": "s"}}

    def report(self) -> str:
        lines = [" n   test [Hz]  in-sample %  held-out [Hz]  held-out %  genuine"]
        for i, (ft, a, fh, b, g) in enumerate(zip(self.test_hz, self.in_sample_pct,
                                                  self.held_out_hz, self.held_out_pct,
                                                  self.genuine)):
            lines.append(f"{i + 1:2d} {ft:11.2f} {a:+11.2f} {fh:14.2f} {b:+11.2f}  "
                         f"{'yes' if g else 'no (start value)'}")
        ins, out = _stats(self.in_sample_pct), _stats(self.held_out_pct)
        lines.append(f"in-sample: max {ins['max_pct']:.2f} %, RMS {ins['rms_pct']:.2f} %; "
                     f"held-out: max {out['max_pct']:.2f} %, RMS {out['rms_pct']:.2f} %")
        if self.genuine.any():
            gen = _stats(self.held_out_pct[self.genuine])
            lines.append(f"held-out, genuine predictions only ({int(self.genuine.sum())} "
                         f"modes): max {gen['max_pct']:.2f} %, RMS {gen['rms_pct']:.2f} %")
        lines.append(f"{len(self.folds) + 1} calibrations on {self.workers} process(es) in "
                     f"{self.wall_s:.1f} s")
        lines += [f"in-sample constraint not met: {m}"
                  for m in self.in_sample_constraints_failed]
        for f in self.folds:
            if f["unidentified"]:
                held = f.get("held_by_start_value") or []
                lines.append(f"note: without mode {f['mode']}, {f['unidentified']} "
                             "parameter direction(s) are poorly determined (held at the "
                             "prior by the regularisation"
                             + (f"; carried by the start value(s) {held}: not a genuine "
                                "prediction)" if held else ")"))
        return "\n".join(lines)


#: a component of an undetermined direction this large makes that factor part of it
DIRECTION_COMPONENT = 0.3


def _fit(spec_path, prior_path, leave_out):
    """One calibration (a worker's job): the full fit (``leave_out`` None) or a fold."""
    from mstmm.calib_spec import calibrate_spec, load_spec
    t0 = time.perf_counter()
    # the folds fit with one datum fewer; a direction the full data determine may not be
    # determined without it -- the regularisation (of every factor) holds it, and the
    # fold reports it
    fold = leave_out is not None
    res, _ = calibrate_spec(spec_path, prior_path, leave_out=leave_out,
                            allow_unidentified=True if fold else None,
                            regularise_all=fold)
    # start values set from the left-out mode (no start_from: from every mode)
    starts = {p.name for p in load_spec(spec_path)["params"] if not p.regularise
              and (not p.start_from or leave_out in p.start_from)}
    held_by_start = sorted({name for d in res.identifiability_prior.poor
                            for name, c in d.components(DIRECTION_COMPONENT)
                            if name in starts}) if fold else []
    return {"mode": leave_out, "theta": res.theta.tolist(),
            "held_by_start_value": held_by_start,
            "genuine": not held_by_start,
            "frequencies_hz": res.frequencies_hz.tolist(),
            "errors_pct": res.errors_pct.tolist(), "test_hz": res.test_hz.tolist(),
            "names": [p.name for p in res.params],
            "unidentified": len(res.identifiability_prior.poor),
            "constraints_failed": res.constraints_failed,
            "elapsed_s": time.perf_counter() - t0}


def cross_validate(spec_path, prior_path=None, *, workers: int = 2,
                   modes=None) -> CrossValidation:
    """Leave-one-mode-out study of the calibration ``spec_path`` describes.

    Parameters
    ----------
    spec_path : path  calibration spec (see :func:`mstmm.calib_spec.load_spec`)
    prior_path : path, optional  overrides the spec's prior
    workers : int
        Local processes (1: in this process, no pool).
    modes : sequence of int, optional
        Test mode numbers to leave out (default: every one).

    The full fit obeys the spec (it refuses unidentified directions unless the spec
    allows them); the folds always fit, and report how many directions were poorly
    determined without their mode.
    """
    spec_path = str(Path(spec_path).resolve())
    prior_path = None if prior_path is None else str(Path(prior_path).resolve())
    t0 = time.perf_counter()
    from mstmm.calib_spec import load_spec
    from mstmm.modelfile import load_model
    spec = load_spec(spec_path)
    prior = load_model(prior_path or spec["prior"])
    n = len(prior.references.get("modes", []))
    todo = list(range(1, n + 1)) if modes is None else [int(m) for m in modes]
    workers = max(1, min(int(workers), len(todo) + 1))
    if workers == 1:
        full = _fit(spec_path, prior_path, None)
        folds = [_fit(spec_path, prior_path, i) for i in todo]
    else:
        # the full fit and the folds share the pool; a spec the full fit refuses stops
        # the study (the folds not yet started are cancelled)
        pool = ProcessPoolExecutor(max_workers=workers)
        try:
            jobs = [pool.submit(_fit, spec_path, prior_path, i) for i in [None] + todo]
            full = jobs[0].result()
            folds = [j.result() for j in jobs[1:]]
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
    wall = time.perf_counter() - t0
    test = np.asarray(full["test_hz"])
    held_hz = np.full(n, np.nan)
    held = np.full(n, np.nan)
    for f in folds:
        i = f["mode"] - 1
        held_hz[i] = f["frequencies_hz"][i]
        held[i] = f["errors_pct"][i]
    for f in folds:
        for k in ("frequencies_hz", "errors_pct", "test_hz", "names"):
            f.pop(k)
    return CrossValidation(test, np.asarray(full["errors_pct"]), held, held_hz, folds,
                           full["names"], np.asarray(full["theta"]),
                           full["constraints_failed"], wall, workers)
