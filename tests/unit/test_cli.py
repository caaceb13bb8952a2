"""The ``ufcmt`` command line (mstmm.cli.main): JSON documents, tables, errors.

Always pass ``--model``: the bundled default model may not exist.
"""

import json
import warnings
from functools import lru_cache

import numpy as np
import pytest

from mstmm.cli import main
from mstmm.modelfile import examples_dir, list_examples, load_model

EXAMPLES = list_examples()
IDS = [p.stem for p in EXAMPLES]


def _run(capsys, argv):
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


@lru_cache(maxsize=None)
def _modes_doc(path_str):
    """``ufcmt modes --model PATH --json`` with the default band (cached: it is the
    slowest call of this file)."""
    import contextlib
    import io
    buf, ebuf = io.StringIO(), io.StringIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(ebuf):
            rc = main(["modes", "--model", path_str, "--json"])
    return rc, buf.getvalue()


def test_examples_exist():
    assert {"branched_tree", "cantilever_beam", "closed_loop", "free_free_beam",
            "rigid_body_on_springs", "spring_mass_chain"} <= set(IDS)


# ------------------------------------------------------------------------- modes
@pytest.mark.parametrize("path", EXAMPLES, ids=IDS)
def test_modes_json_document(path):
    rc, out = _modes_doc(str(path))
    assert rc == 0
    doc = json.loads(out)                       # exactly one JSON document
    assert out.strip().count("\n") == 0          # ... on one line, nothing else
    for key in ("model", "modes", "elapsed_s"):
        assert key in doc
    assert doc["model"] == load_model(path).name
    assert isinstance(doc["elapsed_s"], float) and doc["elapsed_s"] >= 0
    assert doc["modes"], "no modes"
    for k, m in enumerate(doc["modes"], start=1):
        for key in ("n", "frequency_hz", "description", "reference_hz", "rel_error_pct"):
            assert key in m, key
        assert m["n"] == k
        assert m["frequency_hz"] > 0
        assert isinstance(m["description"], str) and m["description"]
        if m["reference_hz"] is None:
            assert m["rel_error_pct"] is None
        else:
            expect = 100 * (m["frequency_hz"] - m["reference_hz"]) / m["reference_hz"]
            assert m["rel_error_pct"] == pytest.approx(expect, rel=1e-12)
    f = [m["frequency_hz"] for m in doc["modes"]]
    assert f == sorted(f)
    assert max(f) <= 1200.0                     # default --fmax


@pytest.mark.parametrize("path", EXAMPLES, ids=IDS)
def test_modes_default_band_is_verified_and_matches_references(path):
    # Each example lists reference modes (closed forms or independent hand-assembled
    # models, given to 4-5 significant digits).  In the default band (0, 1200] Hz:
    # the independent count must be met, every reference mode in the band must be
    # reported under its number n, and agree to 0.1 % (the references' own precision
    # is ~0.01 %).
    rc, out = _modes_doc(str(path))
    doc = json.loads(out)
    assert doc["verified_count"] is True, doc["notes"]
    assert len(doc["modes"]) == doc["independent_count"]
    refs = load_model(path).references["modes"]
    by_n = {m["n"]: m for m in doc["modes"]}
    for ref in refs:
        if ref["frequency_hz"] > 1200.0:
            continue
        m = by_n.get(ref["n"])
        assert m is not None and m["reference_hz"] == ref["frequency_hz"], \
            (ref, m and m["frequency_hz"])
        assert abs(m["rel_error_pct"]) < 0.1, (ref["n"], m["frequency_hz"], ref)


def test_modes_band_options(capsys):
    path = str(examples_dir() / "rigid_body_on_springs.toml")
    rc, out, err = _run(capsys, ["modes", "--model", path, "--fmin", "10", "--fmax", "20",
                                 "--json"])
    assert rc == 0
    f = [m["frequency_hz"] for m in json.loads(out)["modes"]]
    np.testing.assert_allclose(f, [17.133, 18.199], rtol=1e-4)


def test_modes_table(capsys):
    path = str(examples_dir() / "rigid_body_on_springs.toml")
    rc, out, err = _run(capsys, ["modes", "--model", path, "--fmax", "40"])
    assert rc == 0
    assert out.strip()
    assert "machine on four isolators" in out
    with pytest.raises(json.JSONDecodeError):
        json.loads(out)
    # one row per mode, the six frequencies printed
    for f in ("8.314", "8.684", "17.13", "18.19", "28.42", "29.07"):
        assert f in out


# --------------------------------------------------------------------------- frf
@pytest.mark.parametrize("model, inp, outp", [
    ("spring_mass_chain", "F5_z", "z5"),
    ("spring_mass_chain", "ag_z", "a5_z"),
    ("closed_loop", "F_x", "sway_x"),
    ("cantilever_beam", "F_tip_z", "tip_z"),
])
@pytest.mark.parametrize("method", ["direct", "modal"])
def test_frf_json(model, inp, outp, method, capsys):
    path = str(examples_dir() / f"{model}.toml")
    rc, out, err = _run(capsys, ["frf", "--model", path, "--input", inp, "--output", outp,
                                 "--fmin", "1", "--fmax", "50", "--points", "37",
                                 "--method", method, "--json"])
    assert rc == 0, err
    doc = json.loads(out)
    for key in ("frequency_hz", "real", "imag"):
        assert isinstance(doc[key], list)
    assert len(doc["frequency_hz"]) == len(doc["real"]) == len(doc["imag"]) == 37
    np.testing.assert_allclose(doc["frequency_hz"], np.linspace(1, 50, 37))
    assert np.all(np.isfinite(doc["real"])) and np.all(np.isfinite(doc["imag"]))
    assert doc["input"] == inp and doc["output"] == outp and doc["method"] == method


def test_frf_json_static_value(capsys):
    # z5 / F5_z of the chain tends to 5/k = 5e-5 m/N (file header) at low frequency
    path = str(examples_dir() / "spring_mass_chain.toml")
    rc, out, err = _run(capsys, ["frf", "--model", path, "--input", "F5_z", "--output",
                                 "z5", "--fmin", "0.001", "--fmax", "0.002", "--points",
                                 "2", "--json"])
    doc = json.loads(out)
    assert doc["real"][0] == pytest.approx(5e-5, rel=1e-6)


def test_frf_table(capsys):
    path = str(examples_dir() / "rigid_body_on_springs.toml")
    rc, out, err = _run(capsys, ["frf", "--model", path, "--input", "F_z", "--output",
                                 "spindle_z", "--fmin", "1", "--fmax", "40", "--points", "9"])
    assert rc == 0
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert len(lines) >= 9
    assert "spindle_z" in out


# ------------------------------------------------------------------------ errors
def test_bad_model_file(tmp_path, capsys):
    bad = tmp_path / "broken_model.toml"
    bad.write_text("[model]\nname = 'x'\n[[rigid_body]]\nid = 1\nmass = 'heavy'\n")
    for argv in (["modes", "--model", str(bad), "--json"],
                 ["frf", "--model", str(bad), "--input", "a", "--output", "b", "--json"]):
        rc, out, err = _run(capsys, argv)
        assert rc == 2
        assert str(bad) in err
        assert out == ""


def test_toml_syntax_error(tmp_path, capsys):
    bad = tmp_path / "syntax.toml"
    bad.write_text("[model\nname = ")
    rc, out, err = _run(capsys, ["modes", "--model", str(bad), "--json"])
    assert rc == 2 and str(bad) in err and out == ""


def test_missing_model_file(tmp_path, capsys):
    missing = tmp_path / "does_not_exist.toml"
    rc, out, err = _run(capsys, ["modes", "--model", str(missing), "--json"])
    assert rc == 2
    assert str(missing) in err
    assert out == ""


def test_unknown_channel(capsys):
    path = str(examples_dir() / "spring_mass_chain.toml")
    rc, out, err = _run(capsys, ["frf", "--model", path, "--input", "nope", "--output",
                                 "z5", "--json"])
    assert rc == 2
    assert "nope" in err and out == ""
