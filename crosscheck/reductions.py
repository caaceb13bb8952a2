"""python-control reductions of the tool-tip state-space model, FRF error against order.

The full model is MSTMM's modal state space (``mstmm.response.modal_state_space``, the
modes up to the FMU's cut-off with the static residual of the rest in ``D``) of the
model's inputs (``Fx Fy Fz ag_x ag_y ag_z`` for the UFCMT) and its relative
displacement and acceleration outputs (``tip_rel_*``, ``tip_acc_*``).  It is reduced
by python-control:

* Hankel singular values, ``control.hsvd``, of the model with every input and output
  scaled to a unit peak FRF (the channels' units differ by ten orders of magnitude:
  m/N and (m/s^2)/(m/s^2); balanced truncation is not invariant to them);
* balanced truncation, ``control.balred`` (slycot; ``method="truncate"``).  The model
  must be damped first: an undamped model has its poles on the imaginary axis, and
  slycot then returns it unreduced without an error;
* modal truncation, ``control.modred`` with ``method="matchdc"`` on the modal
  coordinates of the highest modes (the static correction of the dropped modes, as
  the FMU's residual does).

Damping is the stiffness-proportional ``beta`` of :mod:`crosscheck.timeresp` (the
model's modal damping ratio at the median mode of the band), which MSTMM's direct FRF
(``mstmm.response.frf_direct``, physical damping only) represents exactly, so the
reduced models can be measured against the direct FRF as well as against the full one.

Error measure: for every channel, the largest |H_r(f) - H(f)| over 0-1.5 kHz divided by
the channel's own peak |H(f)|, but by no less than ``CHANNEL_FLOOR`` (1 %) of the
largest peak of the outputs of the same quantity over the inputs of the same kind (a
cross channel that is zero by symmetry is so measured against a real response level,
not its own round-off); the worst channel of the displacement outputs.  Until
2026-12-17 the scale was the group's largest peak itself, which measured the UFCMT's
``tip_rel_z / Fz`` (peak 3.1e-7 m/N) against ``tip_rel_y / Fy`` (3.5e-6 m/N): an
18-mode truncation that misses the 978 Hz holder mode by 20 % of that channel's peak
came out at 1.7 % and was recommended.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from mstmm._blas import single_threaded

__all__ = ["ReductionOptions", "ReductionStudy", "reduction_study", "reduction_verdicts"]


@dataclass(frozen=True)
class ReductionOptions:
    """Settings of the reduction study.

    Parameters
    ----------
    fmax_modes_hz : float  [Hz]
        Modes of the full model (the FMU's build cut-off).
    f_lo, f_hi : float  [Hz]
        Band of the FRF error (issue 10: 0-1.5 kHz; ``f_lo`` > 0 for free models).
    n_freq : int
        Frequency points (linear spacing).
    tolerance : float
        FRF error that the recommended order must meet on the displacement channels.
    zeta : float, optional
        Modal damping ratio at the reference frequency (default: the model's or 0.02).
    """

    fmax_modes_hz: float = 2000.0
    f_lo: float = 0.0
    f_hi: float = 1500.0
    n_freq: int = 751
    tolerance: float = 0.02
    zeta: Optional[float] = None

    def __post_init__(self):
        if not (0 <= self.f_lo < self.f_hi):
            raise ValueError(f"need 0 <= f_lo < f_hi, got {self.f_lo}, {self.f_hi}")
        if self.n_freq < 10:
            raise ValueError(f"n_freq must be >= 10, got {self.n_freq}")
        if not 0 < self.tolerance < 1:
            raise ValueError(f"tolerance must be in (0, 1), got {self.tolerance}")


@dataclass
class ReductionStudy:
    """Hankel singular values, errors against order and the recommended orders."""

    model: str
    inputs: list = field(default_factory=list)
    outputs: list = field(default_factory=list)
    disp_outputs: list = field(default_factory=list)
    frequency_hz: np.ndarray = None
    hsv: np.ndarray = None
    n_states: int = 0
    mode_hz: np.ndarray = None
    balanced: dict = field(default_factory=dict)   # order -> (err vs full, err vs direct)
    modal: dict = field(default_factory=dict)      # modes -> (err vs full, err vs direct)
    full_vs_direct: float = float("nan")
    full_vs_direct_all: float = float("nan")
    recommended_balanced: Optional[int] = None
    recommended_modes: Optional[int] = None
    H_direct: np.ndarray = None
    H_full: np.ndarray = None
    H_balanced: np.ndarray = None
    H_modal: np.ndarray = None
    settings: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    skipped: str = ""

    @property
    def recommended_fmax_hz(self) -> Optional[float]:
        """An ``f_max`` between the last kept and the first dropped mode."""
        k = self.recommended_modes
        if k is None or self.mode_hz is None:
            return None
        if k >= self.mode_hz.size:
            return float(self.mode_hz[-1] * 1.05)
        return float(0.5 * (self.mode_hz[k - 1] + self.mode_hz[k])) if k > 0 else \
            float(0.5 * self.mode_hz[0])


#: a channel is measured against its own peak, but against no less than this share of
#: the largest peak of its group (same output quantity, same input kind): channels
#: weaker than 1 % of the strongest of their kind are zero by symmetry (round-off,
#: 1e-9 of it and less on the UFCMT) or too weak to matter at 2 % of their own level
CHANNEL_FLOOR = 1e-2


def channel_error(H, Href, rows=None, groups=None, out_groups=None,
                  floor: float = CHANNEL_FLOOR) -> float:
    """Worst channel of max_f |H - Href| divided by the channel's scale.

    ``H`` has shape (n_f, n_out, n_in).  The scale of channel (i, j) is its own peak
    |Href|, but at least ``floor`` times the largest |Href| over the outputs of the same
    group as ``i`` (``out_groups``, e.g. the quantity) and the inputs of the same group
    as ``j`` (``groups``, e.g. the kind).  A channel that is zero by symmetry (its own
    |Href| is round-off) is so measured against the real response level, not against
    itself; every real channel against itself.  Without groups every channel is its
    own group.
    """
    rows = list(range(H.shape[1])) if rows is None else list(rows)
    groups = list(range(H.shape[2])) if groups is None else list(groups)
    og = list(range(H.shape[1])) if out_groups is None else list(out_groups)
    og = [og[i] for i in rows]
    d = np.abs(H[:, rows] - Href[:, rows]).max(0)           # (n_rows, n_in)
    peak = np.abs(Href[:, rows]).max(0)
    scale = np.zeros_like(peak)
    for i, gi in enumerate(og):
        same_o = [k for k, h in enumerate(og) if h == gi]
        for j, g in enumerate(groups):
            same = [k for k, h in enumerate(groups) if h == g]
            scale[i, j] = max(peak[i, j], floor * peak[np.ix_(same_o, same)].max())
    ok = scale > 0
    return float((d[ok] / scale[ok]).max()) if ok.any() else 0.0


def _scaled(sys_, H):
    """The model with every input column and output row scaled to a unit peak FRF
    (balanced truncation is not invariant to the units of the channels), and the
    scalings ``(s_in, s_out)``."""
    import control as ct
    s_in = 1.0 / np.maximum(np.abs(H).max(axis=(0, 1)), 1e-300)
    Hs = H * s_in[None, None, :]
    s_out = 1.0 / np.maximum(np.abs(Hs).max(axis=(0, 2)), 1e-300)
    A, B, C, D = (np.asarray(x) for x in (sys_.A, sys_.B, sys_.C, sys_.D))
    return ct.ss(A, B * s_in, s_out[:, None] * C, s_out[:, None] * D * s_in), s_in, s_out


def _unscaled(red, s_in, s_out):
    import control as ct
    A, B, C, D = (np.asarray(x) for x in (red.A, red.B, red.C, red.D))
    return ct.ss(A, B / s_in, C / s_out[:, None], D / s_in / s_out[:, None])


def _frf(sys_, f):
    """python-control's own evaluation of the transfer matrix: (n_f, n_out, n_in)."""
    H = sys_(2j * np.pi * np.asarray(f))
    H = np.asarray(H).reshape(sys_.noutputs, sys_.ninputs, -1)
    return np.moveaxis(H, -1, 0)


@single_threaded
def reduction_study(system, options: Optional[ReductionOptions] = None,
                    name: Optional[str] = None) -> ReductionStudy:
    """Hankel singular values, balanced and modal truncation, FRF error against order."""
    import control as ct

    from mstmm.eigen import natural_frequencies
    from mstmm.response import frf_direct, modal_state_space

    from crosscheck.timeresp import rayleigh_system

    options = options or ReductionOptions()
    st = ReductionStudy(name or system.name)
    base = any(i.kind == "base_acceleration" for i in system.inputs)
    outs = [o for o in system.outputs
            if o.quantity == "acceleration" or o.relative_to or
            (not base and o.quantity == "displacement")]
    if not system.inputs or not outs:
        st.skipped = "the model has no inputs or no relative/acceleration outputs"
        return st
    if system.topology.boundaries[0].kind != "root_fixed":
        st.skipped = "free-floating model: rigid-body poles at 0 (no balanced truncation)"
        return st
    st.inputs = [i.name for i in system.inputs]
    st.outputs = [o.name for o in outs]
    st.disp_outputs = [o.name for o in outs if o.quantity == "displacement"]
    t0 = time.perf_counter()
    modal = natural_frequencies(system, fmax_hz=options.fmax_modes_hz)
    f = modal.frequencies_hz
    zeta = options.zeta if options.zeta is not None else (system.modal_damping or 0.02)
    f_ref = float(np.median(f[f <= 1200.0])) if np.any(f <= 1200.0) else float(f[0])
    beta = 2 * zeta / (2 * np.pi * f_ref)
    damped = rayleigh_system(system, beta)
    mss = modal_state_space(damped, st.inputs, st.outputs, fmax_hz=options.fmax_modes_hz)
    st.timings["state_space_s"] = time.perf_counter() - t0
    m = mss.omega.size
    st.mode_hz = mss.omega / (2 * np.pi)
    full = ct.ss(mss.A, mss.B, mss.C, mss.D)
    st.n_states = full.nstates
    fr = np.linspace(options.f_lo, options.f_hi, options.n_freq)
    fr_direct = fr[fr > 0] if not fr[0] > 0 else fr
    t0 = time.perf_counter()
    st.H_direct = frf_direct(damped, fr_direct, st.inputs, st.outputs).values
    st.timings["mstmm_direct_frf_s"] = time.perf_counter() - t0
    sel = fr > 0 if not fr[0] > 0 else np.ones(fr.size, bool)
    st.frequency_hz = fr_direct
    st.H_full = _frf(full, fr_direct)
    disp = [st.outputs.index(o) for o in st.disp_outputs] or None
    kinds = [i.kind for i in system.inputs]
    qty = [o.quantity for o in outs]
    st.full_vs_direct = channel_error(st.H_full, st.H_direct, disp, kinds, qty)
    st.full_vs_direct_all = channel_error(st.H_full, st.H_direct, None, kinds, qty)
    t0 = time.perf_counter()
    scaled, s_in, s_out = _scaled(full, st.H_full)
    st.hsv = np.abs(np.asarray(ct.hsvd(scaled)))
    st.timings["hsvd_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    # beyond the minimal realisation (Hankel singular values at round-off: modes the
    # channels neither excite nor see) slycot returns the minimal order
    # (slycot's Gramian product can come out slightly indefinite for the smallest or
    # largest values of ill-conditioned models: numpy's sqrt gives nan there)
    finite = st.hsv[np.isfinite(st.hsv)]
    minimal = int(np.sum(finite > 1e-10 * finite.max())) if finite.size else 0
    top = min(minimal, st.n_states - 1)
    Hb = {}
    import warnings
    # every even order until the tolerance is met (the smallest such order is the
    # recommendation; the error is not monotone in the order, so none is skipped
    # below it) and two more, then orders growing by a quarter up to the minimal
    # realisation: the curve of error against order without a balred call per order
    # where it has flattened out (slycot recomputes the Gramians on every call)
    r, met, extra = 2, False, 0
    while r <= top:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            red = ct.balred(scaled, r, method="truncate")
        if red.nstates == st.n_states:
            raise RuntimeError(f"balred returned the full order {red.nstates} for {r}: "
                               "is the model damped?")
        if red.nstates < r:
            break
        H = _frf(_unscaled(red, s_in, s_out), fr_direct)
        Hb[r] = H
        st.balanced[r] = (channel_error(H, st.H_full, disp, kinds, qty),
                          channel_error(H, st.H_direct, disp, kinds, qty))
        met = met or st.balanced[r][1] <= options.tolerance
        if met:
            extra += 1
        if not met or extra <= 2:
            r += 2
        elif r < top:
            r = min(top, max(r + 2, int(np.ceil(1.25 * r / 2)) * 2))
        else:
            break
    st.timings["balred_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    Hm = {}
    for k in range(1, m + 1):
        # modal pairs are states (q_s, q_s') at s and m + s; keep modes < k.  k = m
        # (no truncation) is a valid answer: a model whose every mode in the band
        # participates (the machine on four isolators) cannot be truncated
        elim = [s for s in range(k, m)] + [m + s for s in range(k, m)]
        red = ct.modred(full, elim, method="matchdc") if elim else full
        H = _frf(red, fr_direct)
        Hm[k] = H
        st.modal[k] = (channel_error(H, st.H_full, disp, kinds, qty),
                       channel_error(H, st.H_direct, disp, kinds, qty))
    st.timings["modal_truncation_s"] = time.perf_counter() - t0
    tol = options.tolerance
    ok_b = [r for r in st.balanced if st.balanced[r][1] <= tol]
    ok_m = [k for k in st.modal if st.modal[k][1] <= tol]
    st.recommended_balanced = min(ok_b) if ok_b else None
    st.recommended_modes = min(ok_m) if ok_m else None
    st.H_balanced = Hb.get(st.recommended_balanced)
    st.H_modal = Hm.get(st.recommended_modes)
    st.settings = {"beta_s": beta, "zeta_at_f_ref": zeta, "f_ref_hz": f_ref,
                   "full_modes": int(m), "full_states": int(st.n_states),
                   "fmax_modes_hz": options.fmax_modes_hz, "band_hz": [options.f_lo,
                                                                      options.f_hi],
                   "n_freq": options.n_freq, "tolerance": tol, "minimal_order": minimal,
                   "balred": "control.balred(method='truncate'), slycot",
                   "modal": "control.modred(method='matchdc') on the modal states",
                   "control": ct.__version__}
    del sel
    return st


def reduction_verdicts(model: str, st: ReductionStudy) -> list:
    from crosscheck.compare import CASES, skipped_verdict, verdict
    if st.skipped:
        return [skipped_verdict(CASES[k], model, st.skipped)
                for k in ("frf_full", "balred_order", "modal_order")]
    out = [verdict(CASES["frf_full"], model, st.full_vs_direct,
                   max_abs_error=float(np.abs(st.H_full - st.H_direct).max()),
                   max_rel_error=st.full_vs_direct,
                   details={"all_channels": st.full_vs_direct_all,
                            "outputs": st.disp_outputs, **st.settings})]
    rows = [st.outputs.index(o) for o in st.disp_outputs] or list(range(len(st.outputs)))
    for key, rec, table, H in (("balred_order", st.recommended_balanced, st.balanced,
                                st.H_balanced),
                               ("modal_order", st.recommended_modes, st.modal, st.H_modal)):
        if key == "modal_order" and rec is not None and rec == st.settings["full_modes"]:
            # only the full modal model meets the tolerance: there is no truncation to
            # judge (every mode participates, e.g. a rigid body on six springs driven in
            # every direction); said, not passed
            out.append(skipped_verdict(
                CASES[key], model,
                f"no modal truncation below the full {rec} modes up to "
                f"{st.settings['fmax_modes_hz']:g} Hz meets the tolerance (each "
                f"truncation was tried; the full modal model's error is frf_full)",
                {"recommended": rec, "full_states": st.n_states,
                 "errors_vs_direct": {int(k): v[1] for k, v in table.items()}}))
            continue
        val = table[rec][1] if rec is not None else float("inf")
        # largest |H_r - H_direct| of the displacement channels [m/N or m/(m/s^2)]
        ab = float(np.abs(H[:, rows] - st.H_direct[:, rows]).max()) if H is not None \
            else float("inf")
        out.append(verdict(CASES[key], model, val if np.isfinite(val) else 1e300,
                           max_abs_error=ab, max_rel_error=val,
                           details={"recommended": rec,
                                    "recommended_fmax_hz": st.recommended_fmax_hz
                                    if key == "modal_order" else None,
                                    "errors_vs_full": {int(k): v[0] for k, v in table.items()},
                                    "errors_vs_direct": {int(k): v[1] for k, v in table.items()},
                                    "full_states": st.n_states}))
    return out
