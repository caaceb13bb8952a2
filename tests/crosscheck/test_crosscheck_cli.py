"""``ufcmt crosscheck``: one JSON document on stdout, names with the engine, exit status."""

import dataclasses
import json
import subprocess
import sys

from mstmm.modelfile import examples_dir

MODEL = str(examples_dir() / "closed_loop.toml")


def test_json_document_and_exit_status_zero():
    r = subprocess.run([sys.executable, "-m", "mstmm.cli", "crosscheck", "--model", MODEL,
                        "--no-time", "--no-reductions", "--json"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)                      # exactly one document
    assert doc["passed"] is True
    for c in doc["cases"]:
        assert {"name", "passed", "metric", "value", "tolerance"} <= set(c)
        assert c["engine"] in c["name"]
    assert "crosscheck" in r.stderr                 # the progress bar


def test_a_failing_case_gives_exit_status_one(monkeypatch, capsys):
    from mstmm.cli import main

    import crosscheck.compare as cmp
    strict = dataclasses.replace(cmp.CASES["mac"], tolerance=1.5)   # MAC can never be 1.5
    monkeypatch.setitem(cmp.CASES, "mac", strict)
    rc = main(["crosscheck", "--model", MODEL, "--no-time", "--no-reductions", "--json",
               "--quiet"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 1 and doc["passed"] is False
    assert [c["name"] for c in doc["cases"] if not c["passed"]] == \
        ["closed_loop: mac [exudyn]"]
