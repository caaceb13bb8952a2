"""Scenario ``ambient``: record reader, Welch + eq. 34-36, isolation lowering the RMS."""

import subprocess
import sys

import numpy as np
import pytest

from scenarios import reference as ref
from scenarios.ambient import (DEFAULT_RECORD, load_record, run_ambient, synthesize, welch_psd,
                               write_outputs)


def test_shipped_record_has_the_papers_levels():
    t, a = load_record(DEFAULT_RECORD)
    # ambient paper sec. 5: below 2e-2 m/s^2, sensitive band 1-150 Hz
    assert np.max(np.abs(a)) < ref.AMBIENT_LEVEL_MAX
    f, S = welch_psd(t, a)
    band = (f >= 1.0) & (f <= 150.0)
    # nearly all the power in the band (tapers outside it: 0.5-1 and 150-180 Hz)
    assert np.trapezoid(S[band], f[band]) / np.trapezoid(S, f) > 0.9
    # Welch's density integrates to the variance (Parseval; Hann leakage < 1 %)
    assert np.trapezoid(S, f) == pytest.approx(np.var(a), rel=0.02)


def test_trigonometric_series_has_the_psd_variance():
    t, a = load_record(DEFAULT_RECORD)
    f, S = welch_psd(t, a)
    fs = 2000.0
    n_terms = 600
    df = 149.0 / n_terms
    tt = np.arange(int(round(fs / df))) / fs          # one common period 1/dw of eq. 35
    x, fk, ak = synthesize(f, S, tt, n_terms=n_terms, seed=3)
    # eq. 36: sum a_k^2 / 2 = sum S(w_k) dw, the band's variance (midpoint rule)
    band = (f >= 1.0) & (f <= 150.0)
    assert np.sum(ak ** 2) / 2 == pytest.approx(np.trapezoid(S[band], f[band]), rel=0.02)
    # over a common period the cosines are orthogonal (their difference frequencies are
    # multiples of dw); the mean of cos^2 leaves a 1/(4 pi f_k T) term, < 1e-3 here
    assert np.mean(x * x) == pytest.approx(np.sum(ak ** 2) / 2, rel=1e-3)
    assert np.all(np.diff(fk) == pytest.approx(df)) and fk[0] == pytest.approx(1.0 + df / 2)


@pytest.mark.parametrize("content, message", [
    ("time,acc\n0,1\n0.1,x\n", "not a number"),
    ("0,1,2\n" * 20, "3 columns"),
    ("".join(f"{i * 0.01},{0.0}\n" for i in range(5)), "at least 16"),
    ("".join(f"{t},0\n" for t in [0, 0.1, 0.2, 0.2] + [0.3 + 0.1 * i for i in range(20)]),
     "does not increase"),
    ("".join(f"{t},0\n" for t in np.r_[np.arange(10) * 0.1, 1.5 + np.arange(10) * 0.1]),
     "not uniform"),
    ("0,nan\n" * 20, "not finite"),
    # a first row with one bad field is a data row, not a header: refused with its line
    ("0,1x\n" + "".join(f"{i * 0.002},0\n" for i in range(1, 2000)), "bad.csv:1: not a number"),
    (b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR", "bad.csv: binary file"),
    (b"time,acc\n0,1\n0.1,\xe9\n", "bad.csv: not a text file"),
])
def test_malformed_record_is_refused_clearly(tmp_path, content, message):
    p = tmp_path / "bad.csv"
    p.write_bytes(content if isinstance(content, bytes) else content.encode())
    with pytest.raises(ValueError, match=message):
        load_record(p)


def test_a_directory_is_refused_clearly(tmp_path):
    d = tmp_path / "rec.csv"
    d.mkdir()
    with pytest.raises(ValueError, match="rec.csv: is a directory"):
        load_record(d)


def _write(path, fs, duration):
    t = np.arange(int(round(duration * fs))) / fs
    path.write_text("time_s,acc\n" + "".join(f"{float(x)!r},{1e-3 * np.sin(2 * np.pi * 7 * x):.6e}\n"
                                              for x in t))
    return path


@pytest.mark.parametrize("fs, duration, message", [
    (100.0, 30.0, "Nyquist frequency 50 Hz is below the top of the synthesis band"),
    (299.0, 30.0, "below the top of the synthesis band"),
    (500.0, 0.4, "0.4 s long; the PSD's bottom"),
    (500.0, 1.9, "1.9 s long"),
])
def test_record_that_cannot_give_the_band_is_refused(tmp_path, fs, duration, message):
    # fs < 300 Hz cannot give the PSD up to 150 Hz, a record under 2 s (Welch bins > 0.5 Hz)
    # not at 1 Hz: refused instead of inventing the band (the run stops before simulating)
    p = _write(tmp_path / "rec.csv", fs, duration)
    with pytest.raises(ValueError, match=message):
        run_ambient(p, duration=1.0, engine="library")
    run_ambient(_write(tmp_path / "ok.csv", 300.0, 2.0), duration=0.01, settle_s=0.0,
                engine="library")                 # the limits themselves are accepted


def test_cli_refuses_a_record_sampled_too_slowly(tmp_path):
    p = _write(tmp_path / "slow.csv", 100.0, 30.0)
    r = subprocess.run([sys.executable, "-m", "mstmm.cli", "scenario", "ambient", "--engine",
                        "library", "--record", str(p), "--out", str(tmp_path), "--json"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "slow.csv: sample rate 100 Hz" in r.stderr and r.stdout == ""


def test_isolation_lowers_the_tool_tip_rms(scenario_fmu, tmp_path):
    res = run_ambient(duration=3.0, settle_s=1.0, engine="fmu", fmu=scenario_fmu)
    d = write_outputs(res, tmp_path)
    assert d["rms_with_isolation"] < d["rms_without_isolation"]
    assert d["max_with_isolation"] < d["max_without_isolation"]
    assert 0 < d["rms_reduction_pct"] < 100
    zo, zw = d["tip_rel_z_max_without_isolation_m"], d["tip_rel_z_max_with_isolation_m"]
    assert d["tip_rel_z_max_reduction_pct"] == pytest.approx(100 * (zo - zw) / zo, rel=1e-12)
    # without isolation the block follows the ground: the tool tip sees at least the
    # ground's own acceleration (the machine amplifies, it cannot cancel a rigid motion)
    assert d["rms_without_isolation"] > 0.5 * d["excitation_rms_m_s2"]
    lib = run_ambient(duration=3.0, settle_s=1.0, engine="library").to_json()
    # same exact ZOH of the same model, except the stiff-pad model is solved twice
    # independently (FMU re-solve, library): 1e-6
    for k in ("rms_with_isolation", "rms_without_isolation", "max_with_isolation"):
        assert d[k] == pytest.approx(lib[k], rel=1e-6), k


def test_the_excitation_is_the_vertical_ground_input():
    # both configurations feed the synthesised series to ag_z (the model's isolation is
    # vertical only): the responses are those of a direct run with ag_z, to round-off
    from scenarios import engine as eng
    res = run_ambient(duration=0.5, settle_s=0.0, engine="library")
    t, x = res.excitation
    dt = t[1] - t[0]
    ref_with = eng.run(dt, {"ag_z": x}, ["tip_acc_z", "tip_rel_z"], engine="library")
    k44 = eng.ufcmt_system_param("44.k_z")
    ref_without = eng.run(dt, {"ag_z": x}, ["tip_acc_z", "tip_rel_z"], engine="library",
                          params={"44.k_z": 1000.0 * k44})
    for got, want in ((res.with_iso, ref_with), (res.without_iso, ref_without)):
        for name in ("tip_acc_z", "tip_rel_z"):
            np.testing.assert_array_equal(got.y[name], want.y[name])
    # and ag_x gives a different answer (the test would notice a swapped input)
    other = eng.run(dt, {"ag_x": x}, ["tip_acc_z"], engine="library")
    assert np.max(np.abs(other.y["tip_acc_z"] - ref_with.y["tip_acc_z"])) > \
        0.1 * np.max(np.abs(ref_with.y["tip_acc_z"]))


def test_cli_reports_a_malformed_record(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,a\n0,1\n1,oops\n")
    p = subprocess.run([sys.executable, "-m", "mstmm.cli", "scenario", "ambient", "--engine",
                        "library", "--record", str(bad), "--out", str(tmp_path), "--json"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 2
    assert "bad.csv:3: not a number" in p.stderr
    assert p.stdout == ""
