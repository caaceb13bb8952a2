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


def test_turned_variant_and_counts(capsys):
    """``--turned`` adds the model turned by 0.7 rad (crosscheck.variants) with the same
    cases; the document counts passed, failed and skipped cases."""
    from mstmm.cli import main
    rc = main(["crosscheck", "--model", MODEL, "--turned", "--no-time", "--no-reductions",
               "--json", "--quiet"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0, doc
    models = [m["model"] for m in doc["models"]]
    assert models == ["closed_loop", "closed_loop_turned"]
    cases = {c["name"].split(": ", 1)[1] for c in doc["cases"]}
    for m in models:
        assert {c["name"].split(": ", 1)[1] for c in doc["cases"]
                if c["model"] == m} == cases
    assert doc["counts"] == {"passed": len(doc["cases"]), "failed": 0, "skipped": 0}
    assert all(c["status"] == "passed" and c["skipped"] == "" for c in doc["cases"])


def test_skipped_cases_are_listed_and_do_not_fail(capsys):
    """A model without inputs (the free-free beam): its time and reduction cases are in
    the document as skipped, with the reason; exit status 0."""
    from mstmm.cli import main
    rc = main(["crosscheck", "--model", str(examples_dir() / "free_free_beam.toml"),
               "--meshes", "4", "8", "--json", "--quiet", "--no-time"])
    doc = json.loads(capsys.readouterr().out)
    skipped = [c for c in doc["cases"] if c["status"] == "skipped"]
    # the extrapolation too: 4 and 8 elements do not have the same modes
    assert {c["case"] for c in skipped} == {"frf_full", "balred_order", "modal_order",
                                            "frequencies_extrapolated"}
    for c in skipped:
        assert c["passed"] is False and c["value"] is None
        assert "no inputs" in c["skipped"] or "same modes" in c["skipped"]
    assert doc["counts"]["skipped"] == 4
    # the coarse meshes fail the frequency case (exit 1): the skips are not failures
    failed = {c["case"] for c in doc["cases"] if c["status"] == "failed"}
    assert "frequencies" in failed and "modal_order" not in failed and rc == 1


def test_a_run_with_skips_and_no_failure_exits_zero(capsys):
    """The machine on four isolators: its modal truncation is skipped (all 6 modes are
    needed), every other case passes, and the run passes (exit status 0)."""
    from mstmm.cli import main
    rc = main(["crosscheck", "--model", str(examples_dir() / "rigid_body_on_springs.toml"),
               "--json", "--quiet", "--no-time"])
    doc = json.loads(capsys.readouterr().out)
    assert doc["counts"]["skipped"] == 1 and doc["counts"]["failed"] == 0
    assert [c["case"] for c in doc["cases"] if c["status"] == "skipped"] == ["modal_order"]
    assert rc == 0 and doc["passed"] is True


def test_an_unusable_report_folder_is_refused_before_the_analyses(tmp_path):
    f = tmp_path / "a_file"
    f.write_text("x")
    r = subprocess.run([sys.executable, "-m", "mstmm.cli", "crosscheck", "--model", MODEL,
                        "--report", str(f), "--json"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "--report" in r.stderr and "not a folder" in r.stderr
    assert r.stdout == "" and "exudyn eigen" not in r.stderr


def test_turned_variant_files_are_removed_at_exit(tmp_path):
    """The turned model files live in a temporary folder for the run only (review:
    every --turned run left one behind)."""
    import os
    env = dict(os.environ, TMPDIR=str(tmp_path))
    r = subprocess.run([sys.executable, "-m", "mstmm.cli", "crosscheck", "--model", MODEL,
                        "--turned", "--no-time", "--no-reductions", "--json", "--quiet"],
                       capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 0, r.stderr
    assert len(json.loads(r.stdout)["models"]) == 2
    assert not list(tmp_path.glob("crosscheck_turned_*"))
