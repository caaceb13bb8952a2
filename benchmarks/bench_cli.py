"""Benchmark: the two commands issue 8 times, as a user runs them (a fresh process each).

* ``ufcmt modes`` (imports, eigen search, shapes, classification, table): target 1.5 s;
* ``ufcmt frf --input Fz --output tip_rel_z --fmin 1 --fmax 1200 --points 1000 --json``
  (the modal basis to 2 x fmax with its shapes, 1000 frequencies): target 1 s.

Each is run ``--repeat`` times (default 5) after one warm-up run; printed: the minimum and
median wall time, the minimum CPU time of the child (user + system), and the load
average, so that a figure from a loaded machine is recognisable.  Bytecode caching is
allowed in the children (``PYTHONDONTWRITEBYTECODE`` removed), as on a user's machine:
without it every run recompiles the project's modules (about 0.1 s).

Run: ``python benchmarks/bench_cli.py [--repeat N]``.  Not a test.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

COMMANDS = {
    "ufcmt modes": ["modes"],
    "ufcmt frf (1000 points)": ["frf", "--input", "Fz", "--output", "tip_rel_z", "--fmin",
                                "1", "--fmax", "1200", "--points", "1000", "--json"],
}
TARGETS = {"ufcmt modes": 1.5, "ufcmt frf (1000 points)": 1.0}


def _ufcmt() -> list[str]:
    exe = Path(sys.executable).with_name("ufcmt")
    if exe.exists():
        return [str(exe)]
    found = shutil.which("ufcmt")
    return [found] if found else [sys.executable, "-m", "mstmm.cli"]


def _run(cmd, env):
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, env=env)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    base = _ufcmt()
    print(f"cpus={os.cpu_count()} python={sys.version.split()[0]} load average at start "
          f"{os.getloadavg()[0]:.2f}")
    for name, extra in COMMANDS.items():
        cmd = base + extra
        _run(cmd, env)                                     # warm-up (bytecode, caches)
        runs = [_run(cmd, env) for _ in range(args.repeat)]
        walls = [w for w, _ in runs]
        print(f"{name:26s} wall min {min(walls):.2f} s, median {statistics.median(walls):.2f}"
              f" s; CPU min {min(c for _, c in runs):.2f} s  (target <= {TARGETS[name]} s;"
              f" load {os.getloadavg()[0]:.2f})")


if __name__ == "__main__":
    main()
