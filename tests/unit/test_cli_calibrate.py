"""``ufcmt calibrate`` (JSON document, constraint exit status, refusal, held-out study)
on the five-mass chain example, whose answer is known in closed form."""

import contextlib
import io
import json

import pytest

from mstmm.cli import EXIT_CONSTRAINTS, EXIT_ERROR, main
from mstmm.modelfile import package_file

CHAIN = package_file("examples/spring_mass_chain.toml")


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture
def case(tmp_path):
    """A prior whose five springs are 1.2 x too stiff (the reference modes are the
    closed form of the true chain): one factor, true value 1 / 1.2."""
    text = CHAIN.read_text()
    assert text.count("k = [1.0e8, 1.0e8, 1.0e5]") == 5
    (tmp_path / "prior.toml").write_text(
        text.replace("k = [1.0e8, 1.0e8, 1.0e5]", "k = [1.0e8, 1.0e8, 1.2e5]"))

    def spec(extra=""):
        p = tmp_path / "spec.toml"
        p.write_text('[calibration]\nprior = "prior.toml"\nregularisation = 1e-10\n'
                     'beam_elements = 2\n' + extra + '\n[[parameter]]\n'
                     'name = "springs k_z"\n'
                     'targets = [[11, "k", 2], [12, "k", 2], [13, "k", 2], [14, "k", 2], '
                     '[15, "k", 2]]\nlower = 0.5\nupper = 2.0\n')
        return p
    return tmp_path, spec


def test_json_document(case):
    tmp, spec = case
    out = tmp / "cal.toml"
    rc, stdout, _ = _run(["calibrate", "--spec", str(spec()), "-o", str(out), "--json"])
    assert rc == 0 and out.exists()
    doc = json.loads(stdout)
    (p,) = doc["parameters"]
    # 1e-4: the closed-form references are rounded to 5 significant digits
    assert p["name"] == "springs k_z" and p["factor"] == pytest.approx(1 / 1.2, rel=1e-4)
    assert p["at_bound"] is False and p["lower"] == 0.5 and p["upper"] == 2.0
    assert len(doc["errors_pct"]) == 5 and doc["max_error_pct"] < 1e-2
    sv = doc["identifiability"]["prior"]["singular_values"]
    assert len(sv) == 1 and sv[0] > 0.1
    assert doc["identifiability"]["solution"]["poorly_determined"] == []
    assert doc["unmeasured_modes"] == [] and doc["constraints_failed"] == []
    assert {c["kind"] for c in doc["constraints"]} == {"mac"}
    assert doc["elapsed_s"] > 0 and doc["output"] == str(out)


def test_unmeasured_modes_in_the_json(case):
    tmp, spec = case
    # the test reported modes 1, 2, 4, 5 (drop mode 3's reference by pairing only 4)
    prior = tmp / "prior.toml"
    text = prior.read_text()
    i = text.index("[[reference_mode]]\nn = 3")
    j = text.index("[[reference_mode]]\nn = 4")
    prior.write_text(text[:i] + text[j:])
    rc, stdout, _ = _run(["calibrate", "--spec",
                          str(spec("pairing = [1, 2, 4, 5]\nunmeasured = [3]")),
                          "-o", str(tmp / "cal.toml"), "--json"])
    assert rc == 0
    doc = json.loads(stdout)
    (u,) = doc["unmeasured_modes"]
    # mode 3 of the calibrated chain is the closed form's 20.8449 Hz (1e-4: rounding)
    assert u["mode"] == 3 and u["frequency_hz"] == pytest.approx(20.8449, rel=1e-4)
    assert doc["pairing"] == [1, 2, 4, 5]


def test_missed_constraint_exits_3_and_writes_nothing(case):
    tmp, spec = case
    out = tmp / "cal.toml"
    # mode 1 of the chain moves every mass; m5 cannot carry 99 % of its energy
    s = spec().read_text() + ('\n[[shape]]\nmode = 1\nbody = 5\ndirections = ["z"]\n'
                              'min_fraction = 0.99\nweight = 1e-3\n')
    (tmp / "spec.toml").write_text(s)
    rc, stdout, stderr = _run(["calibrate", "--spec", str(tmp / "spec.toml"), "-o",
                               str(out), "--json"])
    assert rc == EXIT_CONSTRAINTS
    assert not out.exists()
    doc = json.loads(stdout)
    assert doc["output"] is None
    assert any("shape target mode 1" in m for m in doc["constraints_failed"])
    assert "shape target mode 1" in stderr and "nothing written" in stderr
    rc, stdout, stderr = _run(["calibrate", "--spec", str(tmp / "spec.toml"), "-o",
                               str(out)])
    assert rc == EXIT_CONSTRAINTS and "FAILED: shape target mode 1" in stdout


def test_unidentified_spec_is_refused(case):
    tmp, spec = case
    # springs and masses together: only k / m is seen by the frequencies
    s = spec().read_text() + ('\n[[parameter]]\nname = "masses"\n'
                              'targets = [[1, "mass"], [2, "mass"], [3, "mass"], '
                              '[4, "mass"], [5, "mass"]]\nlower = 0.9\nupper = 1.1\n')
    (tmp / "spec.toml").write_text(s)
    rc, _, stderr = _run(["calibrate", "--spec", str(tmp / "spec.toml"), "-o",
                          str(tmp / "cal.toml")])
    assert rc == EXIT_ERROR
    assert "allow_unidentified" in stderr and "masses" in stderr and "springs" in stderr
    (tmp / "spec.toml").write_text(s.replace("[calibration]\n",
                                             "[calibration]\nallow_unidentified = true\n"))
    rc, stdout, _ = _run(["calibrate", "--spec", str(tmp / "spec.toml"), "-o",
                          str(tmp / "cal.toml"), "--json"])
    assert rc == 0
    (d,) = json.loads(stdout)["identifiability"]["prior"]["poorly_determined"]
    assert {c["name"] for c in d["components"]} == {"springs k_z", "masses"}


def test_cross_validate_json(case):
    # a consistent model: any four modes determine the one factor, so every held-out
    # mode is predicted as well as it is fitted (1e-2 %: the references' rounding)
    tmp, spec = case
    rc, stdout, _ = _run(["calibrate", "--spec", str(spec()), "--cross-validate",
                          "--json"])
    assert rc == 0
    doc = json.loads(stdout)
    for part in ("in_sample", "held_out"):
        assert len(doc[part]["errors_pct"]) == 5
        assert doc[part]["max_pct"] < 1e-2 and doc[part]["rms_pct"] <= doc[part]["max_pct"]
    assert doc["workers"] == 2 and doc["wall_s"] > 0
    assert doc["in_sample"]["constraints_failed"] == []
    assert [f["mode"] for f in doc["folds"]] == [1, 2, 3, 4, 5]
    assert all(f["theta"][0] == pytest.approx(1 / 1.2, rel=1e-4) for f in doc["folds"])
    assert not (tmp / "out").exists()


def test_cross_validation_predicts_worse_than_it_fits(tmp_path):
    # an inconsistent model: the prior's spring 1 is 2 x too stiff but the parameter
    # scales all five: the fit compromises, and each left-out mode is predicted worse
    # than the full fit matches it (RMS), which is what the study is for
    from mstmm.crossval import cross_validate
    text = CHAIN.read_text()
    first = text.index("k = [1.0e8, 1.0e8, 1.0e5]")
    text = text[:first] + "k = [1.0e8, 1.0e8, 2.0e5]" + text[first + 25:]
    (tmp_path / "prior.toml").write_text(text)
    spec = tmp_path / "spec.toml"
    spec.write_text('[calibration]\nprior = "prior.toml"\nregularisation = 1e-10\n'
                    'beam_elements = 2\n[[parameter]]\nname = "springs k_z"\n'
                    'targets = [[11, "k", 2], [12, "k", 2], [13, "k", 2], [14, "k", 2], '
                    '[15, "k", 2]]\nlower = 0.5\nupper = 2.0\n')
    cv = cross_validate(spec, workers=1)
    d = cv.to_dict()
    assert d["in_sample"]["rms_pct"] > 1.0
    assert d["held_out"]["rms_pct"] > d["in_sample"]["rms_pct"]
    assert "held-out" in cv.report()


def test_cross_validate_exits_3_when_the_full_fit_misses_a_constraint(case):
    tmp, spec = case
    s = spec().read_text() + ('\n[[shape]]\nmode = 1\nbody = 5\ndirections = ["z"]\n'
                              'min_fraction = 0.99\nweight = 1e-3\n')
    (tmp / "spec.toml").write_text(s)
    rc, stdout, stderr = _run(["calibrate", "--spec", str(tmp / "spec.toml"),
                               "--cross-validate", "--json", "--workers", "1"])
    assert rc == EXIT_CONSTRAINTS
    doc = json.loads(stdout)
    (m,) = doc["in_sample"]["constraints_failed"]
    assert "shape target mode 1" in m and "shape target mode 1" in stderr
    assert doc["workers"] == 1 and len(doc["held_out"]["errors_pct"]) == 5


def test_parallel_folds_equal_serial_ones(tmp_path):
    # the pool must not mix up the folds: 2 processes give bit-identical results to 1
    # (every fit is deterministic, single-threaded BLAS); the prior is off by a
    # different factor per spring so each fold's fit differs
    from mstmm.crossval import cross_validate
    text = CHAIN.read_text()
    for f in ("1.3e5", "0.9e5", "1.1e5", "1.0e5", "0.8e5"):
        text = text.replace("k = [1.0e8, 1.0e8, 1.0e5]", f"k = [1.0e8, 1.0e8, {f}X]", 1)
    (tmp_path / "prior.toml").write_text(text.replace("X]", "]"))
    spec = tmp_path / "spec.toml"
    spec.write_text('[calibration]\nprior = "prior.toml"\nregularisation = 1e-6\n'
                    'beam_elements = 2\n[[parameter]]\nname = "k1"\ntargets = [[11, "k", 2]]\n'
                    'lower = 0.5\nupper = 2.0\n[[parameter]]\nname = "k5"\n'
                    'targets = [[15, "k", 2]]\nlower = 0.5\nupper = 2.0\n')
    a = cross_validate(spec, workers=1)
    b = cross_validate(spec, workers=2)
    assert a.workers == 1 and b.workers == 2
    assert a.held_out_pct.tolist() == b.held_out_pct.tolist()
    assert [f["theta"] for f in a.folds] == [f["theta"] for f in b.folds]
    assert len({tuple(f["theta"]) for f in a.folds}) == 5      # five different fits


def test_held_out_prediction_carried_by_a_start_value_is_not_genuine(case):
    # one factor per spring: five factors for five modes, so every fold leaves one
    # direction undetermined.  The folds hold it at the prior.  When that direction is
    # carried by a start value (regularise = false: a value set near the test), the
    # "prediction" returns what the test put in: it is flagged and left out of the
    # genuine RMS; with physical priors only, every fold is a genuine prediction
    from mstmm.crossval import cross_validate
    tmp_path, _ = case
    def parameters(start):
        return "".join(
            f'\n[[parameter]]\nname = "spring {h}"\ntargets = [[{h}, "k", 2]]\n'
            f'lower = 0.5\nupper = 2.0\n' + ("regularise = false\n" if start and h == 11
                                               else "")
            for h in (11, 12, 13, 14, 15))
    for start in (True, False):
        body = parameters(start)
        spec = tmp_path / f"spec_{start}.toml"
        spec.write_text('[calibration]\nprior = "prior.toml"\nregularisation = 1e-6\n'
                        'beam_elements = 2\nallow_unidentified = true\n' + body)
        cv = cross_validate(spec, workers=1)
        d = cv.to_dict()
        if start:
            assert not all(d["held_out"]["genuine"]), d["folds"]
            assert set(d["held_out_genuine"]["modes"]) < set(range(1, 6))
            assert "not a genuine prediction" in cv.report()
        else:
            assert all(d["held_out"]["genuine"])
