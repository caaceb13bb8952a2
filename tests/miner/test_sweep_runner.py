"""mstmm.sweep: records, resume after an interruption, local processes and Dask."""

import functools
import json

import pytest

from mstmm.sweep import SweepError, read_table, run_sweep

CALLS = []


def square(case, fail_at=None):
    if fail_at is not None and case["case"] == fail_at:
        raise RuntimeError("interrupted")
    CALLS.append(case["case"])
    return {"x": case["x"], "y": case["x"] ** 2}


def square_batch(cases):
    return [{"x": c["x"], "y": c["x"] ** 2, "n": len(cases)} for c in cases]


CASES = [{"case": i, "x": i * 0.1} for i in range(8)]


@pytest.mark.parametrize("suffix", [".csv", ".jsonl"])
def test_resume_after_interruption(tmp_path, suffix):
    table = tmp_path / f"t{suffix}"
    CALLS.clear()
    with pytest.raises(SweepError, match="case 5"):
        run_sweep(functools.partial(square, fail_at=5), CASES, table, workers=1, progress=False)
    assert [r["case"] for r in read_table(table)] == [0, 1, 2, 3, 4]
    CALLS.clear()
    res = run_sweep(square, CASES, table, workers=1, progress=False)
    assert CALLS == [5, 6, 7]                       # nothing recomputed
    assert res.skipped == [0, 1, 2, 3, 4] and res.computed == [5, 6, 7]
    rows = read_table(table)
    assert sorted(r["case"] for r in rows) == list(range(8))
    assert [r["y"] for r in res.records] == [c["x"] ** 2 for c in CASES]   # exact round trip


def test_truncated_last_line_is_dropped_and_recomputed(tmp_path):
    table = tmp_path / "t.jsonl"
    run_sweep(square, CASES[:3], table, workers=1, progress=False)
    with open(table, "a") as f:
        f.write(json.dumps({"case": 3, "x": 0.3})[:10])     # killed mid-write
    CALLS.clear()
    run_sweep(square, CASES[:5], table, workers=1, progress=False)
    assert CALLS == [3, 4]
    assert [r["case"] for r in read_table(table)] == [0, 1, 2, 3, 4]


def test_process_pool_in_batches(tmp_path):
    res = run_sweep(square_batch, CASES, tmp_path / "t.csv", workers=2, batch=3, progress=False)
    assert [r["n"] for r in res.records] == [3, 3, 3, 3, 3, 3, 2, 2]
    assert [r["case"] for r in res.records] == list(range(8))


def test_dask_local_cluster(tmp_path):
    from dask.distributed import Client, LocalCluster
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as cl, \
            Client(cl) as client:
        res = run_sweep(square, CASES, tmp_path / "t.csv", scheduler=client, progress=False)
        assert [r["y"] for r in res.records] == [c["x"] ** 2 for c in CASES]
        res2 = run_sweep(square, CASES, tmp_path / "t.csv", scheduler=client.scheduler.address,
                         progress=False)
        assert res2.computed == [] and len(res2.skipped) == 8


def test_bad_records_and_keys(tmp_path):
    with pytest.raises(ValueError, match="duplicate"):
        run_sweep(square, CASES + CASES[:1], tmp_path / "t.csv", workers=1, progress=False)
    with pytest.raises(ValueError, match=".csv or .jsonl"):
        run_sweep(square, CASES, tmp_path / "t.txt", workers=1, progress=False)
