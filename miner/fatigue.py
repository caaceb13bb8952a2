"""Damage-equivalent loads by rainflow counting (ASTM E1049, the ``rainflow`` package).

``DEL = (sum_i n_i S_i^m / N_ref)^(1/m)`` with ``S_i`` the cycle ranges and ``n_i`` their
counts (half cycles count 0.5).  Settings used throughout (thesis 7.1 names a rainflow
method but no exponent):

* Wöhler exponent ``m = 3`` (welded steel structures, the slope of the S-N curves of
  EN 1993-1-9 / IIW below 5e6 cycles);
* reference cycle count ``N_ref`` = the record's duration times 1 Hz (the "1 Hz
  equivalent load": the range that, applied once per second over the record, does the
  same damage), so the DEL does not depend on the record length for a stationary load.

References
----------
ASTM E1049-85 (2017), "Standard practices for cycle counting in fatigue analysis", 5.4.4
(rainflow counting); thesis (TRITA SCI-GRU 2020:272) 7.1.
"""

from __future__ import annotations

import numpy as np
import rainflow

WOHLER_EXPONENT = 3.0
REFERENCE_FREQUENCY_HZ = 1.0


def damage_equivalent_load(signal, *, m: float = WOHLER_EXPONENT, n_ref: float | None = None,
                           duration_s: float | None = None) -> float:
    """DEL of one load history [same unit as ``signal``].

    Parameters
    ----------
    signal : array_like, shape (nt,)
    m : float
        Wöhler exponent (> 0).
    n_ref : float, optional
        Reference cycle count; default ``duration_s * 1 Hz``.
    duration_s : float, optional  [s]
        Needed when ``n_ref`` is not given.
    """
    if not m > 0:
        raise ValueError(f"damage_equivalent_load: Wöhler exponent must be > 0, got {m}")
    if n_ref is None:
        if duration_s is None or not duration_s > 0:
            raise ValueError("damage_equivalent_load: give n_ref or a positive duration_s")
        n_ref = duration_s * REFERENCE_FREQUENCY_HZ
    cyc = rainflow.count_cycles(np.asarray(signal, float))
    if not cyc:
        return 0.0
    S = np.array([c[0] for c in cyc])
    n = np.array([c[1] for c in cyc])
    return float((np.sum(n * S ** m) / n_ref) ** (1.0 / m))


def dels(loads: np.ndarray, t: np.ndarray, channels, *, m: float = WOHLER_EXPONENT) -> dict:
    """DELs of every channel of one case: ``loads`` shape (nt, n_channels) -> dict."""
    T = float(t[-1] - t[0])
    return {f"DEL_{c}": damage_equivalent_load(loads[:, i], m=m, duration_s=T)
            for i, c in enumerate(channels)}
