"""A study killed after its first batch resumes where it stopped (issue 12: "a small
study through the sweep runner, including a resume after an interruption").

The study runs as ``ufcmt miner study`` in a subprocess that is killed (SIGKILL, no
clean-up) right after its first batch's records are in the table: the sweep runner's
fault injection ``MSTMM_SWEEP_KILL_AFTER=1`` kills it there, deterministically (an
earlier version polled the table from the test and could miss the moment on a loaded
machine).  The rerun must compute only the missing cases, and the final table must equal
an uninterrupted run's.
"""

import json
import os
import signal
import subprocess
import sys

from miner.studies import run_study
from mstmm.sweep import read_table

N_CASES, BATCH, T_END = 6, 2, 2.6


def _cmd(out):
    return [sys.executable, "-m", "mstmm.cli", "miner", "study", "1", "--cases", str(N_CASES),
            "--batch", str(BATCH), "--workers", "1", "--t-end", str(T_END), "--out", str(out),
            "--no-progress", "--json"]


def _comparable(rec):
    """A record without its timing (``batch_s``, wall time of its batch)."""
    return {k: v for k, v in rec.items() if k != "batch_s"}


def test_killed_study_resumes_and_equals_an_uninterrupted_run(tmp_path):
    out = tmp_path / "killed"
    table = out / "study1.csv"
    killed = subprocess.run(_cmd(out), capture_output=True,
                            env={**os.environ, "MSTMM_SWEEP_KILL_AFTER": "1"})
    assert killed.returncode == -signal.SIGKILL, killed.stderr.decode()[-2000:]
    first = read_table(table)
    assert len(first) == BATCH, "the study was not interrupted after its first batch"
    done = [r["case"] for r in first]

    rerun = subprocess.run(_cmd(out), capture_output=True, text=True, check=True)
    doc = json.loads(rerun.stdout)
    assert doc["skipped"] == len(first)
    assert doc["computed"] == N_CASES - len(first)
    final = read_table(table)
    assert sorted(r["case"] for r in final) == list(range(1, N_CASES + 1))
    assert [r["case"] for r in final[:len(first)]] == done       # appended, not rewritten
    assert [_comparable(r) for r in final[:len(first)]] == [_comparable(r) for r in first]

    ref = run_study(1, n_cases=N_CASES, out_dir=tmp_path / "whole", workers=1, batch=BATCH,
                    progress=False, t_end=T_END, report=False)
    assert ref.computed == N_CASES
    by_case = {r["case"]: _comparable(r) for r in final}
    # exact: the arithmetic of a case does not depend on its process or its batch
    # companions (the compiled code loops per case; measured bit-identical)
    assert [by_case[r["case"]] for r in ref.records] == [_comparable(r) for r in ref.records]
