"""ufcmt miner CLI: one JSON document on stdout, clear errors for bad parameter files."""

import json

import pytest

from mstmm.cli import main


def test_modes_json(capsys):
    assert main(["miner", "modes", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert len(doc["modes"]) == 6
    for m in doc["modes"]:
        assert m["frequency_hz"] > 0 and m["description"]


def test_negative_mass_names_file_entry_and_field(tmp_path, capsys):
    from miner.params import DEFAULT_MODEL
    bad = tmp_path / "bad.toml"
    bad.write_text(DEFAULT_MODEL.read_text().replace("[parameters.m2]\nvalue = 15000.0",
                                                     "[parameters.m2]\nvalue = -15000.0"))
    with pytest.raises(SystemExit) as exc:
        main(["miner", "modes", "--model", str(bad), "--json"])
    msg = str(exc.value)
    assert "bad.toml" in msg and "'m2'" in msg and "'value'" in msg and "> 0" in msg


def test_missing_source_is_refused(tmp_path):
    from miner.params import DEFAULT_MODEL, ParameterError, load_params
    text = DEFAULT_MODEL.read_text()
    i = text.index("[parameters.L2]")
    j = text.index("source", i)
    k = text.index("\n", j)
    bad = tmp_path / "nosrc.toml"
    bad.write_text(text[:j] + 'source = ""' + text[k:])
    with pytest.raises(ParameterError, match="'L2', field 'source'"):
        load_params(bad)


def test_simulate_json_and_files(tmp_path, capsys):
    """2.3 s simulated (0.3 s kept after the 2 s transient): one JSON document, the CSV and
    the PNG written, every DEL positive."""
    assert main(["miner", "simulate", "--t-end", "2.3", "--out", str(tmp_path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["wohler_exponent"] == 3.0
    assert set(doc["del"]) == {"Fx", "Fy", "Fz", "Mx", "My", "Mz", "Mswing", "Mtilt"}
    assert all(v > 0 for v in doc["del"].values())
    assert (tmp_path / "loads.csv").exists() and (tmp_path / "loads.png").exists()
