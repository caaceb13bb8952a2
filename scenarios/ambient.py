"""Ambient ground vibration and the isolation foundation (ambient paper sec. 5).

1. A ground-acceleration record (the shipped synthetic one,
   ``scenarios/data/ground_acceleration.csv`` from :mod:`scenarios.make_ground_record`,
   or a user's CSV) is reduced to its power spectral density by Welch's method
   (``scipy.signal.welch``: Hann window, 50 % overlap as the paper's ``D = M/2``, eq.
   31-33).
2. An equivalent random excitation is synthesised by the trigonometric series (eq. 34-36):
   ``x(t) = sum_k a_k cos(w_k t + phi_k)``, ``w_k = w_l + (k - 1/2) dw``,
   ``dw = (w_u - w_l) / N``, ``a_k = sqrt(2 S_x(w_k) dw)`` with ``S_x`` the one-sided PSD
   per Hz (so that ``sum a_k^2 / 2`` is the variance in the band) and independent phases
   uniform in [0, 2 pi); ``[w_l, w_u]`` is the sensitive band 1-150 Hz (sec. 5).
3. It is applied as the vertical ground acceleration ``ag_z`` through the FMU (FMPy as
   master) in two configurations, and the tool-tip acceleration ``tip_acc_z`` (absolute)
   and displacement relative to the workpiece ``tip_rel_z`` are compared.

How each configuration is modelled:

* **with isolation**: the bundled model as it is: the ground motion enters at the pit
  floor through hinge 44, the Regufoam pads under the concrete inertia block (vertical
  stiffness fitted to the test's 9.99 Hz mode, inside the 6-15 Hz the paper names for the
  pads); the pads filter what reaches the block, bed and machine.
* **without isolation**: the same record with the pads made 1000 times stiffer in z
  (FMU parameter ``hinge44.k_z``): the block's vertical isolation mode moves
  ``sqrt(1000) = 31.6`` times higher (to about 300 Hz, above the 150 Hz band), so the
  block follows the ground in the sensitive band; the record reaches the machine bed
  unfiltered, as if the machine stood on the ground. The concrete block's mass stays.
* Only the vertical component is applied: the model's hinge 44 is rigid in x, y and the
  rockings (docs/ufcmt_model.md sec. 11, "the horizontal isolation"), so the model has no
  horizontal isolation to compare.

The paper's Table 4 (0.0112 -> 0.0066 m/s^2 RMS, 0.0515 -> 0.0350 m/s^2 max) was computed
from two *measured* records (outside and on the foundation, its P1 and P2); ours takes one
record and two models, so the reductions are the model's isolation effect, not a replay of
the paper's measurement.

References
----------
.. [1] ambient paper sec. 5, eq. 31-36, Table 4, sec. 5.3 (140.47 -> 123.52 nm).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scenarios import engine as eng
from scenarios import reference as ref

__all__ = ["DEFAULT_RECORD", "STIFF_FACTOR", "load_record", "welch_psd", "synthesize",
           "AmbientResult", "run_ambient", "write_outputs"]

DEFAULT_RECORD = Path(__file__).resolve().parent / "data" / "ground_acceleration.csv"
STIFF_FACTOR = 1000.0          # "without isolation": pads 1000 x stiffer (module docstring)


def load_record(path):
    """Read a ground-acceleration CSV: time [s] and acceleration [m/s^2] columns.

    Lines starting with ``#`` and one header line (no field of it a number) are skipped;
    a UTF-8 byte-order mark is ignored; the time
    must increase with a uniform step (to 1e-6 of it).

    Returns
    -------
    t, a : ndarray, shape (n,)

    Raises
    ------
    ValueError
        Naming the file and line: a row without two numeric columns, a non-finite value,
        fewer than 16 samples, or a time column that is not uniformly increasing.
    """
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path}: is a directory, not a ground-acceleration record (give the "
                         "CSV file)")
    if not path.is_file():
        raise ValueError(f"{path}: no such ground-acceleration record")
    raw = path.read_bytes()
    if b"\0" in raw:
        raise ValueError(f"{path}: binary file (NUL bytes), not a ground-acceleration CSV")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise ValueError(f"{path}: not a text file (byte {err.start} is not UTF-8); expected "
                         "a CSV of time [s] and acceleration [m/s^2]") from None
    rows, header_seen = [], False
    for no, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = [p.strip() for p in s.replace(";", ",").split(",")]
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            # a header is a row of names: a first row with a number in it is a data row
            # with a bad field, not a header
            if not rows and not header_seen and not any(_is_number(p) for p in parts):
                header_seen = True
                continue
            raise ValueError(f"{path}:{no}: not a number in {s!r}; expected two columns "
                             "'time_s,acc_m_s2'") from None
        if len(vals) != 2:
            raise ValueError(f"{path}:{no}: {len(vals)} columns; expected two "
                             "(time [s], acceleration [m/s^2])")
        if not all(np.isfinite(vals)):
            raise ValueError(f"{path}:{no}: value is not finite: {s!r}")
        rows.append(vals)
    if len(rows) < 16:
        raise ValueError(f"{path}: {len(rows)} samples; a PSD needs at least 16")
    t, a = np.array(rows).T
    dt = np.diff(t)
    if np.any(dt <= 0):
        i = int(np.argmax(dt <= 0))
        raise ValueError(f"{path}: time does not increase after t = {t[i]!r} s (sample {i + 1})")
    if np.max(np.abs(dt - dt.mean())) > 1e-6 * dt.mean():
        raise ValueError(f"{path}: time step is not uniform ({dt.min():.6g} to {dt.max():.6g} s)")
    return t, a


def _is_number(field: str) -> bool:
    try:
        float(field)
    except ValueError:
        return False
    return True


def check_record(t, a, name="record", band_hz=ref.AMBIENT_BAND_HZ, segment_s=4.0):
    """Refuse a record that cannot give the PSD over the synthesis band ``band_hz``.

    * its Nyquist frequency ``fs / 2`` must reach the band's top (150 Hz: ``fs >= 300 Hz``);
      above it Welch has no estimate and :func:`synthesize` would hold the last value;
    * its Welch segment (``segment_s`` or the whole record, :func:`welch_psd`) must hold
      two periods of the band's bottom (1 Hz: at least 2 s), so that the bin spacing is
      at most half of it and the band's bottom is not read from the mean's (DC) bin.

    Raises ``ValueError`` naming ``name`` and the figures.
    """
    fl, fu = band_hz
    dt = float(t[1] - t[0])
    fs = 1.0 / dt
    if fs / 2 < fu * (1 - 1e-9):
        raise ValueError(f"{name}: sample rate {fs:.6g} Hz; its Nyquist frequency "
                         f"{fs / 2:.6g} Hz is below the top of the synthesis band "
                         f"({fu:g} Hz): a record sampled at {2 * fu:g} Hz or more is needed")
    seg = min(len(a), int(round(segment_s * fs))) * dt
    if seg < 2.0 / fl * (1 - 1e-9):
        raise ValueError(f"{name}: {len(a) * dt:.6g} s long; the PSD's bottom ({fl:g} Hz) "
                         f"needs a Welch segment of at least {2.0 / fl:g} s (bin spacing "
                         f"<= {fl / 2:g} Hz)")


def welch_psd(t, a, segment_s=4.0):
    """One-sided PSD [(m/s^2)^2/Hz] by ``scipy.signal.welch`` (Hann, 50 % overlap).

    Returns ``(f [Hz], S)``; the segment is ``segment_s`` long or the whole record."""
    from scipy.signal import welch
    fs = 1.0 / (t[1] - t[0])
    nper = int(min(len(a), round(segment_s * fs)))
    return welch(a, fs=fs, window="hann", nperseg=nper, noverlap=nper // 2, detrend="constant",
                 scaling="density")


def synthesize(f_psd, S, t, band_hz=ref.AMBIENT_BAND_HZ, n_terms=1500, seed=0):
    """Trigonometric-series sample (eq. 34-36) at the times ``t`` [s].

    Returns ``(x, f_k, a_k)``: the signal [m/s^2], the component frequencies [Hz] and
    amplitudes [m/s^2]."""
    fl, fu = band_hz
    df = (fu - fl) / n_terms
    fk = fl + (np.arange(1, n_terms + 1) - 0.5) * df                      # eq. 35
    ak = np.sqrt(2.0 * np.interp(fk, f_psd, S) * df)                      # eq. 36
    phi = np.random.default_rng(seed).uniform(0.0, 2 * np.pi, n_terms)
    x = np.zeros(len(t))
    for lo in range(0, n_terms, 250):                                     # eq. 34, in blocks
        sl = slice(lo, lo + 250)
        x += np.cos(np.outer(t, 2 * np.pi * fk[sl]) + phi[sl]) @ ak[sl]
    return x, fk, ak


@dataclass
class AmbientResult:
    """Result of :func:`run_ambient` (SI units)."""

    record: tuple                   # (t, a) of the input record
    psd: tuple                      # (f, S) Welch
    excitation: tuple               # (t, x) synthesised
    with_iso: eng.TimeResponse
    without_iso: eng.TimeResponse
    settle_s: float
    info: dict = field(default_factory=dict)

    def _stats(self, r):
        m = r.time >= self.settle_s
        a = r.y["tip_acc_z"][m]
        z = r.y["tip_rel_z"][m]
        return (float(np.sqrt(np.mean(a * a))), float(np.max(np.abs(a))),
                float(np.max(np.abs(z - z.mean()))))

    def to_json(self) -> dict:
        rw, mw, zw = self._stats(self.with_iso)
        ro, mo, zo = self._stats(self.without_iso)
        pct = lambda a, b: 100.0 * (b - a) / b             # noqa: E731  reduction of a vs b
        x = self.excitation[1]
        return {
            "scenario": "ambient", "engine": self.with_iso.engine,
            "rms_with_isolation": rw, "rms_without_isolation": ro,
            "max_with_isolation": mw, "max_without_isolation": mo,
            "rms_reduction_pct": pct(rw, ro), "max_reduction_pct": pct(mw, mo),
            "tip_rel_z_max_with_isolation_m": zw, "tip_rel_z_max_without_isolation_m": zo,
            "tip_rel_z_max_reduction_pct": pct(zw, zo),
            "paper": {"rms_with_isolation": ref.AMBIENT_RMS_WITH_ISOLATION,
                      "rms_without_isolation": ref.AMBIENT_RMS_WITHOUT_ISOLATION,
                      "max_with_isolation": ref.AMBIENT_MAX_WITH_ISOLATION,
                      "max_without_isolation": ref.AMBIENT_MAX_WITHOUT_ISOLATION,
                      "rms_reduction_pct": 41.1, "max_reduction_pct": 32.0,
                      "tip_rel_z_max_nm_without_with": [140.47, 123.52],
                      "note": "Table 4 from two measured records (P1 outside, P2 on the "
                              "foundation); the 140.47/123.52 nm include cutting (sec. 5.3)"},
            "excitation_rms_m_s2": float(np.sqrt(np.mean(x * x))),
            "excitation_max_m_s2": float(np.max(np.abs(x))),
            "record_rms_m_s2": float(np.sqrt(np.mean(self.record[1] ** 2))),
            "settle_s": self.settle_s, **self.info}

    def plot(self, path=None, show_plot=False):
        plt = eng.pyplot(show_plot)
        from scipy.signal import welch
        d = self.to_json()
        fig, ax = plt.subplots(2, 2, figsize=(12, 7.5))
        f, S = self.psd
        ax[0, 0].semilogy(f, S, label="record (Welch)")
        te, xe = self.excitation
        fs_e = 1 / (te[1] - te[0])
        f2, S2 = welch(xe, fs=fs_e, nperseg=min(len(xe), int(4 * fs_e)))
        ax[0, 0].semilogy(f2, S2, lw=0.8, label="trigonometric series (Welch)")
        ax[0, 0].set_ylim(bottom=np.max(S) * 1e-6)
        ax[0, 0].set(xlim=(0, 200), xlabel="frequency [Hz]", ylabel="PSD [(m/s$^2$)$^2$/Hz]",
                     title="ground acceleration")
        ax[0, 0].legend(fontsize=8)
        ax[0, 0].grid(alpha=0.3)
        ax[0, 1].plot(te, xe, lw=0.5)
        ax[0, 1].set(xlabel="time [s]", ylabel="ag_z [m/s$^2$]",
                     title="synthesised excitation (eq. 34-36)")
        for r, lab in ((self.without_iso, "without isolation"), (self.with_iso, "with isolation")):
            m = r.time >= self.settle_s
            ax[1, 0].plot(r.time[m], r.y["tip_acc_z"][m], lw=0.5, label=lab)
            fr, Sr = welch(r.y["tip_acc_z"][m], fs=1 / (r.time[1] - r.time[0]),
                           nperseg=min(m.sum(), 4096))
            ax[1, 1].semilogy(fr, Sr, lw=0.8, label=lab)
        ax[1, 0].set(xlabel="time [s]", ylabel="tip_acc_z [m/s$^2$]",
                     title=f"tool tip: RMS {d['rms_without_isolation']:.4f} -> "
                           f"{d['rms_with_isolation']:.4f} m/s$^2$ (paper 0.0112 -> 0.0066)")
        ax[1, 0].legend(fontsize=8)
        ax[1, 1].set_ylim(bottom=ax[1, 1].get_ylim()[1] * 1e-9)
        ax[1, 1].set(xlim=(0, 400), xlabel="frequency [Hz]", ylabel="PSD [(m/s$^2$)$^2$/Hz]",
                     title="tool-tip acceleration PSD")
        ax[1, 1].legend(fontsize=8)
        ax[1, 1].grid(alpha=0.3)
        return eng.finish_figure(fig, path, show_plot)


def run_ambient(record=None, *, duration=12.0, settle_s=2.0, dt=5e-4, n_terms=1500, seed=0,
                engine="fmu", fmu=None, progress=False) -> AmbientResult:
    """Welch PSD of ``record`` (CSV path, default the shipped one, or ``(t, a)``),
    trigonometric-series excitation of ``duration`` [s] at step ``dt`` [s], tool-tip
    response with and without the isolation (module docstring); statistics after
    ``settle_s`` [s] (the 10 Hz isolation mode's transient from rest decays to e^-1 in
    1/(zeta w) = 0.8 s)."""
    t_rec, a_rec = load_record(record or DEFAULT_RECORD) if not isinstance(record, tuple) \
        else record
    check_record(t_rec, a_rec, str(record or DEFAULT_RECORD) if not isinstance(record, tuple)
                 else "record")
    f, S = welch_psd(t_rec, a_rec)
    n = int(round(duration / dt)) + 1
    t = np.arange(n) * dt
    x, fk, ak = synthesize(f, S, t, n_terms=n_terms, seed=seed)
    k44 = float(eng.ufcmt_system_param("44.k_z"))
    outs = ["tip_acc_z", "tip_rel_z"]
    with_iso = eng.run(dt, {"ag_z": x}, outs, engine=engine, fmu=fmu, progress=progress,
                       desc="ambient, with isolation")
    without = eng.run(dt, {"ag_z": x}, outs, engine=engine, fmu=fmu,
                      params={"44.k_z": STIFF_FACTOR * k44}, progress=progress,
                      desc="ambient, without isolation")
    return AmbientResult((t_rec, a_rec), (f, S), (t, x), with_iso, without, settle_s,
                         {"record": str(record or DEFAULT_RECORD) if not isinstance(record, tuple)
                          else "array", "duration_s": duration, "dt_s": dt,
                          "n_terms": n_terms, "seed": seed,
                          "hinge44_k_z_with_n_m": k44,
                          "hinge44_k_z_without_n_m": STIFF_FACTOR * k44,
                          "isolation_mode_hz": float(eng.mode_frequencies()[1]),
                          "isolation_mode_without_hz":
                              float(_vertical_isolation_mode(STIFF_FACTOR * k44))})


def _vertical_isolation_mode(k):
    """Frequency [Hz] the stiff pads put the block's vertical mode at: sqrt(k / M_tot) /
    2 pi with the total mass on the pads (the rigid-machine estimate)."""
    s = eng.ufcmt_system()
    m = sum(float(getattr(e, "mass", 0.0) or 0.0) for e in s.elements
            if getattr(e, "kind", None) == "rigid")
    m += sum(float(e.rho * e.A * np.linalg.norm(np.asarray(e.end) - np.asarray(e.start)))
             for e in s.elements if hasattr(e, "rho") and hasattr(e, "A"))
    return np.sqrt(k / m) / (2 * np.pi)


def write_outputs(res: AmbientResult, out_dir) -> dict:
    """Write ``ambient.csv`` (time, excitation, tool-tip acceleration and displacement with
    and without isolation), ``ambient_psd.csv``, ``ambient.png`` and ``ambient.json``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t, x = res.excitation
    np.savetxt(out / "ambient.csv",
               np.column_stack([t, x, res.with_iso.y["tip_acc_z"], res.without_iso.y["tip_acc_z"],
                                res.with_iso.y["tip_rel_z"], res.without_iso.y["tip_rel_z"]]),
               delimiter=",", comments="",
               header="time_s,ag_z_m_s2,tip_acc_z_with_m_s2,tip_acc_z_without_m_s2,"
                      "tip_rel_z_with_m,tip_rel_z_without_m")
    np.savetxt(out / "ambient_psd.csv", np.column_stack(res.psd), delimiter=",", comments="",
               header="frequency_hz,psd_m2_s4_per_hz")
    res.plot(out / "ambient.png")
    doc = res.to_json()
    doc["files"] = ["ambient.csv", "ambient_psd.csv", "ambient.png"]
    (out / "ambient.json").write_text(json.dumps(doc, indent=1))
    return doc
