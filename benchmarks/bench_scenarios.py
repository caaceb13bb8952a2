"""Scenario benchmark: wall time of each scenario through the FMU (FMPy) and the library,
and the FMU's cost per communication step in the cutting scenario. Not a test: it prints
figures and the machine it ran on.

    python benchmarks/bench_scenarios.py            # builds the FMU in a temporary folder
    python benchmarks/bench_scenarios.py --quick    # the small settings of the tests

Every timing is the minimum of ``--repeat`` runs (default 2), so it is robust to a loaded
machine; the first run of each engine includes the library's eigen solve (cached after).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def best(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args(argv)
    from scenarios import ambient, bending, cutting, improvement, surface
    from scenarios.engine import ensure_fmu
    print(f"machine: {platform.node()} {platform.machine()} {os.cpu_count()} CPUs, "
          f"load {os.getloadavg()[0]:.2f}, Python {platform.python_version()}")
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        fmu = ensure_fmu(None, d)
        print(f"FMU build (--tunable 30.k_z --tunable 44.k_z): {time.perf_counter() - t0:.1f} s")
        n_rev = 2 if args.quick else 4
        npos = surface.QUICK_CHORDS if args.quick else surface.DEFAULT_CHORDS
        grid = 0.5e-3 if args.quick else 0.25e-3
        for engine in ("library", "fmu"):
            kw = {"engine": engine, "fmu": fmu if engine == "fmu" else None}
            tc = best(lambda: cutting.run_cutting(280.0, n_rev=n_rev, **kw), args.repeat)
            steps = n_rev * cutting.revolution_step(cutting.CuttingConditions(rpm=280.0),
                                                    1e-4)[0]
            print(f"[{engine}] cutting 280 rpm, {n_rev} rev ({steps} steps): {tc:.2f} s"
                  + (f" = {tc / steps * 1e6:.0f} us/step" if engine == "fmu" else ""))
            ts = best(lambda: surface.run_surface(280.0, n_positions=npos, n_rev=n_rev,
                                                  grid=grid, **kw), args.repeat)
            print(f"[{engine}] surface ({npos} chords, 3 speeds): {ts:.2f} s")
            ti = best(lambda: improvement.run_improvement(280.0, n_positions=npos, n_rev=n_rev,
                                                          grid=grid, **kw), 1)
            print(f"[{engine}] improvement (incl. the changed model's eigen solve): {ti:.2f} s")
            ta = best(lambda: ambient.run_ambient(duration=3.0 if args.quick else 12.0, **kw), 1)
            print(f"[{engine}] ambient: {ta:.2f} s")
        tb = best(lambda: bending.run_bending(), args.repeat)
        print(f"bending (21 speeds, 130 sections): {tb * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
