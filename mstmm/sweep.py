"""A resumable parameter-sweep runner (shared by ``miner`` and ``scenarios``).

``run_sweep(func, cases, table)`` evaluates a picklable function over a list of cases
(dicts of parameters, each with a unique key), and appends one flat record (a dict of
scalars) per case to a table file as soon as it is computed:

* ``*.csv`` (header written with the first record; every later record must have the
  same columns) or ``*.jsonl`` / ``*.json`` (JSON lines, one object per line);
* cases whose key is already in the table are skipped, so an interrupted sweep resumes
  where it stopped and a finished one costs nothing to rerun (the resume tests kill a
  run after its first batch with the environment variable ``MSTMM_SWEEP_KILL_AFTER=N``:
  SIGKILL right after the N-th batch is on disk);
* local processes by default (``concurrent.futures.ProcessPoolExecutor`` with
  ``workers`` processes; ``workers=1`` runs in this process), or a Dask cluster with
  ``scheduler="ADDRESS"`` (or a ``dask.distributed.Client``); dask is imported only then,
  so importing ``mstmm`` stays numpy/scipy-only;
* ``batch=n`` hands ``func`` lists of up to ``n`` cases (it then returns a list of
  records in the same order), for functions that vectorise over cases;
* a tqdm progress bar on stderr (``progress=False`` disables it).

A record that a case function returns is written as is, plus the key field if missing.
Values must be JSON scalars (str, int, float, bool, None); floats are written with
``repr`` precision, so a CSV round trip is exact.

Example
-------
>>> def square(case):
...     return {"x": case["x"], "y": case["x"] ** 2}
>>> cases = [{"case": i, "x": float(i)} for i in range(4)]
>>> res = run_sweep(square, cases, "squares.csv", workers=2)      # doctest: +SKIP
>>> [r["y"] for r in res.records]                                  # doctest: +SKIP
[0.0, 1.0, 4.0, 9.0]
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

__all__ = ["run_sweep", "read_table", "SweepResult", "SweepError"]


class SweepError(RuntimeError):
    """A case function failed; the records computed before are in the table.

    Attributes: ``key`` (the failing case's key, or the first of its batch), ``done``
    (records written in this run).
    """

    def __init__(self, key, done, cause):
        self.key, self.done = key, done
        super().__init__(f"sweep case {key!r} failed after {done} records were written "
                         f"in this run: {type(cause).__name__}: {cause}")


@dataclass(frozen=True)
class SweepResult:
    """Outcome of :func:`run_sweep`.

    Attributes
    ----------
    records : list of dict
        One per case, in the order of ``cases`` (previous runs' records included).
    computed : list
        Keys computed in this run.
    skipped : list
        Keys found in the table and not recomputed.
    elapsed_s : float  [s]
    table : Path
    """

    records: list
    computed: list
    skipped: list
    elapsed_s: float
    table: Path


def _is_jsonl(path: Path) -> bool:
    suf = path.suffix.lower()
    if suf in (".jsonl", ".json", ".ndjson"):
        return True
    if suf == ".csv":
        return False
    raise ValueError(f"{path}: table must be .csv or .jsonl")


def _parse_csv_value(s: str):
    if s == "":
        return None
    for conv in (int, float):
        try:
            return conv(s)
        except ValueError:
            pass
    if s in ("True", "False"):
        return s == "True"
    return s


def read_table(path: str | Path) -> list[dict]:
    """Records of a sweep table (CSV values are converted back to int/float/bool).

    A truncated last line (an interrupted write) is ignored.
    """
    path = Path(path)
    if not path.exists():
        return []
    text = path.read_text()
    if not text.strip():
        return []
    complete = text if text.endswith("\n") else text[: text.rfind("\n") + 1]
    if _is_jsonl(path):
        out = []
        for n, line in enumerate(complete.splitlines(), 1):
            if line.strip():
                try:
                    out.append(json.loads(line))
                except json.JSONDecodeError as err:
                    raise ValueError(f"{path}, line {n}: not a JSON record: {err}") from None
        return out
    rows = list(csv.DictReader(complete.splitlines()))
    return [{k: _parse_csv_value(v) for k, v in r.items()} for r in rows]


def _check_record(rec, key_field, key):
    if not isinstance(rec, dict):
        raise TypeError(f"case {key!r}: the case function must return a dict, got {type(rec).__name__}")
    for k, v in rec.items():
        if not (v is None or isinstance(v, (str, int, float, bool))):
            raise TypeError(f"case {key!r}, field {k!r}: records are flat; {type(v).__name__} is not a scalar")
    rec = dict(rec)
    rec.setdefault(key_field, key)
    return rec


class _Writer:
    def __init__(self, path: Path, existing: list[dict]):
        self.path, self.jsonl = path, _is_jsonl(path)
        self.columns = list(existing[0].keys()) if existing else None
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.exists():
            text = path.read_text()
            if text and not text.endswith("\n"):          # drop a truncated last line
                path.write_text(text[: text.rfind("\n") + 1])

    def write(self, rec: dict):
        if self.jsonl:
            line = json.dumps(rec, allow_nan=True) + "\n"
            with open(self.path, "a") as f:
                f.write(line); f.flush()
            return
        new = self.columns is None
        if new:
            self.columns = list(rec.keys())
        elif set(rec) != set(self.columns):
            raise ValueError(f"{self.path}: record columns {sorted(rec)} differ from the "
                             f"table's {sorted(self.columns)}")
        with open(self.path, "a", newline="") as f:
            w = csv.writer(f)
            if new:
                w.writerow(self.columns)
            w.writerow([_fmt(rec[c]) for c in self.columns])
            f.flush()


def _fmt(v):
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else str(v)
    return "" if v is None else v


def _call_batch(func, chunk):
    return func(chunk)


def _call_one(func, chunk):
    return [func(case) for case in chunk]


def run_sweep(func: Callable, cases: Sequence[dict], table: str | Path, *, key: str = "case",
              workers: int | None = None, scheduler: Any = None, batch: int | None = None,
              progress: bool = True, desc: str | None = None) -> SweepResult:
    """Run ``func`` over ``cases``, appending one record per case to ``table``.

    Parameters
    ----------
    func : callable
        Picklable (module-level) function ``case -> record`` or, with ``batch``,
        ``list of cases -> list of records``.
    cases : sequence of dict
        Each with a unique ``cases[i][key]`` (int or str).
    table : path
        ``.csv`` or ``.jsonl``; created if missing, appended to otherwise.
    key : str
        Name of the key field.
    workers : int, optional
        Local processes (default: ``os.cpu_count()``); 1 runs in this process.
    scheduler : str or dask.distributed.Client, optional
        Run on a Dask cluster instead of local processes.
    batch : int, optional
        Cases per call of ``func`` (``func`` then takes and returns lists).
    progress : bool
        tqdm progress bar on stderr.

    Returns
    -------
    SweepResult

    Raises
    ------
    SweepError
        A case function raised; the records finished before are kept in the table.
    """
    t0 = time.perf_counter()
    table = Path(table)
    keys = [c[key] if key in c else None for c in cases]
    if None in keys:
        raise ValueError(f"case no. {keys.index(None)} has no key field {key!r}")
    if len(set(keys)) != len(keys):
        dup = next(k for k in keys if keys.count(k) > 1)
        raise ValueError(f"duplicate case key {dup!r}")
    existing = read_table(table)
    by_key = {str(r.get(key)): r for r in existing}
    pending = [c for c in cases if str(c[key]) not in by_key]
    skipped = [c[key] for c in cases if str(c[key]) in by_key]
    writer = _Writer(table, existing)
    n = max(1, int(batch or 1))
    chunks = [pending[i:i + n] for i in range(0, len(pending), n)]
    call = _call_batch if batch else _call_one
    computed: list = []

    from tqdm import tqdm
    bar = tqdm(total=len(cases), initial=len(skipped), desc=desc or table.stem, file=sys.stderr,
               disable=not progress, unit="case", dynamic_ncols=True)

    kill_after = int(os.environ.get("MSTMM_SWEEP_KILL_AFTER", "0") or 0)
    accepted = [0]

    def accept(chunk, recs):
        if len(recs) != len(chunk):
            raise ValueError(f"case function returned {len(recs)} records for {len(chunk)} cases")
        for c, r in zip(chunk, recs):
            r = _check_record(r, key, c[key])
            writer.write(r)
            by_key[str(c[key])] = r
            computed.append(c[key])
        bar.update(len(chunk))
        accepted[0] += 1
        if kill_after and accepted[0] >= kill_after:
            # fault injection for the resume tests: die as a killed run dies (SIGKILL,
            # no clean-up) right after this batch's records are on disk
            os.kill(os.getpid(), signal.SIGKILL)

    def fail(chunk, err):
        bar.close()
        raise SweepError(chunk[0][key], len(computed), err) from err

    try:
        if not chunks:
            pass
        elif scheduler is not None:
            _run_dask(func, call, chunks, scheduler, accept, fail)
        elif workers == 1 or (workers is None and len(chunks) == 1):
            for chunk in chunks:
                try:
                    recs = call(func, chunk)
                except Exception as err:       # noqa: BLE001 - reported with its key
                    fail(chunk, err)
                accept(chunk, recs)
        else:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                futs = {pool.submit(call, func, ch): ch for ch in chunks}
                todo = set(futs)
                while todo:
                    done, todo = wait(todo, return_when=FIRST_COMPLETED)
                    for f in done:
                        if f.exception() is not None:
                            for g in todo:
                                g.cancel()
                            fail(futs[f], f.exception())
                        accept(futs[f], f.result())
    finally:
        bar.close()
    records = [by_key[str(k)] for k in keys]
    return SweepResult(records, computed, skipped, time.perf_counter() - t0, table)


def _run_dask(func, call, chunks, scheduler, accept, fail):
    from dask.distributed import Client, as_completed       # lazy: optional dependency
    own = not isinstance(scheduler, Client)
    client = Client(scheduler) if own else scheduler
    try:
        futs = [client.submit(call, func, ch, pure=False) for ch in chunks]
        index = {f.key: ch for f, ch in zip(futs, chunks)}
        for f in as_completed(futs):
            ch = index[f.key]
            if f.status == "error":
                err = f.exception()
                for g in futs:
                    g.cancel()
                fail(ch, err)
            accept(ch, f.result())
    finally:
        if own:
            client.close()
