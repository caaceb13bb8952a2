"""Scenario ``sweep``: one table, resumable, local processes or a Dask LocalCluster."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from mstmm.sweep import read_table
from scenarios.sweep import run_scenario_sweep


def test_sweep_resumes_from_its_table_and_orders_the_records(tmp_path):
    table = tmp_path / "k.csv"
    kw = dict(engine="library", n_rev=1, rpm=360.0, workers=1, progress=False)
    first = run_scenario_sweep("30.k_z", [9.5e7, 1.2e8], table, **kw)
    assert len(first.computed) == 2
    again = run_scenario_sweep("30.k_z", [9.5e7, 1.05e8, 1.2e8], table, **kw)
    assert len(again.computed) == 1 and len(again.skipped) == 2
    recs = again.records
    assert [r["value"] for r in recs] == [9.5e7, 1.05e8, 1.2e8]
    f = [r["mode17_hz"] for r in recs]
    assert f[0] < f[1] < f[2]                     # a stiffer clamp raises the holder mode
    assert len(read_table(table)) == 3


def test_sweep_rerun_with_other_settings_does_not_return_the_old_records(tmp_path):
    # the resume key holds every setting that changes a record (rpm, n_rev, dt, engine,
    # surface, model), not only param=value
    table = tmp_path / "k.csv"
    kw = dict(engine="library", workers=1, progress=False)
    first = run_scenario_sweep("30.k_z", [9.5e7], table, n_rev=1, rpm=360.0, **kw)
    assert len(first.computed) == 1
    for change in (dict(n_rev=1, rpm=280.0), dict(n_rev=2, rpm=360.0),
                   dict(n_rev=1, rpm=360.0, dt=2e-4)):
        again = run_scenario_sweep("30.k_z", [9.5e7], table, **change, **kw)
        assert len(again.computed) == 1 and again.skipped == [], change
        rec = again.records[0]
        assert rec["rpm"] == change["rpm"] and rec["n_rev"] == change["n_rev"]
        assert rec["dt_s"] == change.get("dt", 1e-4)
        assert rec["tip_rel_z_pv_in_cut_nm"] != first.records[0]["tip_rel_z_pv_in_cut_nm"]
    same = run_scenario_sweep("30.k_z", [9.5e7], table, n_rev=1, rpm=360.0, **kw)
    assert same.computed == [] and same.records == first.records
    assert len(read_table(table)) == 4


def _project_path_only(path):
    """``sys.path`` without the folders that carry another ``mstmm`` than this project's:
    an FMU loaded in this process earlier in the session (tests/fmu) leaves its
    ``resources`` folder, with the FMU's partial copy of ``mstmm``, on ``sys.path``
    (pythonfmu puts it there), and worker processes started later inherit it."""
    import mstmm
    own = Path(mstmm.__file__).resolve().parent
    return [p for p in path
            if not (Path(p or ".") / "mstmm").is_dir()
            or (Path(p or ".") / "mstmm").resolve() == own]


def test_sweep_on_a_dask_cluster_equals_the_local_run(tmp_path, monkeypatch):
    distributed = pytest.importorskip("dask.distributed")
    monkeypatch.setattr(sys, "path", _project_path_only(sys.path))
    kw = dict(engine="library", n_rev=1, rpm=360.0, progress=False)
    local = run_scenario_sweep("zeta", [0.01, 0.03], tmp_path / "local.jsonl", workers=1, **kw)
    # processes=True: the records cross a process boundary (pickled), as on a real cluster
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        remote = run_scenario_sweep("zeta", [0.01, 0.03], tmp_path / "dask.jsonl",
                                    scheduler=cluster.scheduler_address, **kw)
    # a worker process solves the eigenproblem itself (this process may hold a cached
    # solution from another path): the solver converges to 1e-9 relative
    # (test_improvement.py), so the records agree to that, not bit for bit
    assert len(remote.records) == len(local.records)
    for r, q in zip(remote.records, local.records):
        assert r.keys() == q.keys()
        for k in r:
            if isinstance(r[k], float):
                assert r[k] == pytest.approx(q[k], rel=1e-9), k
            else:
                assert r[k] == q[k], k
    # more damping, less motion in the cut
    assert remote.records[1]["tip_rel_z_pv_in_cut_nm"] < remote.records[0]["tip_rel_z_pv_in_cut_nm"]


def test_sweep_cli_refuses_a_bad_parameter(tmp_path):
    p = subprocess.run([sys.executable, "-m", "mstmm.cli", "scenario", "sweep", "--engine",
                        "library", "--param", "999.k_z", "--values", "1", "--out", str(tmp_path),
                        "--json"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "999" in p.stderr and p.stdout == ""


def test_sweep_cli_json(tmp_path, scenario_fmu):
    p = subprocess.run([sys.executable, "-m", "mstmm.cli", "scenario", "sweep", "--param", "rpm",
                        "--values", "280", "360", "--n-rev", "2", "--workers", "1",
                        "--fmu", str(scenario_fmu), "--out", str(tmp_path), "--json"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert [r["rpm"] for r in doc["records"]] == [280.0, 360.0]
    assert (tmp_path / "sweep_rpm.csv").is_file()
