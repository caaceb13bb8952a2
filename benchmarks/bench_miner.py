"""Benchmarks of the mobile-miner load model (not tests; prints its figures and the machine).

    .venv/bin/python benchmarks/bench_miner.py              # cost breakdown + Dask 1 vs 2
    .venv/bin/python benchmarks/bench_miner.py --full       # + the whole 729-case study 1
    .venv/bin/python benchmarks/bench_miner.py --derive     # + the sympy derivation (cold)

Figures:
* per-case cost of the batched RK4 integration and where it goes (generated model code,
  cutter contact, the 6x6 solves, the integrator's own bookkeeping), for batches of
  1, 64 and 365 cases, measured over ``--t-sim`` seconds and scaled to the 20 s record;
* the speed-up of 2 local Dask workers against 1 on the same sweep (``--dask-cases``
  cases, batch = cases / 4, so both runs have the same work items);
* with ``--full``: the wall time of ``ufcmt miner study 1`` (729 cases, local processes,
  report included).
"""

from __future__ import annotations

import argparse
import functools
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def machine():
    load = os.getloadavg()
    return (f"{platform.platform()}, Python {platform.python_version()}, "
            f"{os.cpu_count()} CPUs, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")


def breakdown(t_sim: float):
    from miner.params import load_params
    from miner.simulate import prepare, simulate
    par = load_params()
    pr = prepare(par)
    print(f"\n# cost of the integration (RK4, dt = {par.dt * 1e3:g} ms, {t_sim:g} s simulated, "
          f"scaled to {par.t_end:g} s)")
    print(f"{'batch':>6} {'per case [s]':>13} {'per call [ms]':>14} {'model':>7} {'contact':>8} "
          f"{'solve':>6} {'integr.':>8}")
    for B in (1, 64, 365):
        r = simulate([pr] * B, t_end=t_sim, t_drop=0.0, record_q=False)
        tm = r.timing
        scale = par.t_end / t_sim
        print(f"{B:6d} {tm.total * scale / B:13.3f} {1e3 * tm.total / tm.rhs_calls:14.3f} "
              f"{tm.model / tm.total:7.0%} {tm.contact / tm.total:8.0%} {tm.solve / tm.total:6.0%} "
              f"{tm.integrator / tm.total:8.0%}")
    print("(model = generated mass matrix/forcing/kinematics; contact = penetrations and CSM "
          "forces of the 32 cutters; integrator = RK4 stages, recording)")


def dask_speedup(n_cases: int, t_end: float):
    from dask.distributed import Client, LocalCluster
    from miner.studies import run_cases, study_cases
    from mstmm.sweep import run_sweep
    cases = study_cases(1, n_cases)
    func = functools.partial(run_cases, t_end=t_end)
    times = {}
    for nw in (1, 2):
        with tempfile.TemporaryDirectory() as d, \
                LocalCluster(n_workers=nw, threads_per_worker=1, processes=True,
                             dashboard_address=None) as cl, Client(cl) as client:
            client.run(lambda: __import__("miner.model").model.generated_model() and None)
            t0 = time.perf_counter()
            run_sweep(func, cases, Path(d) / "t.csv", scheduler=client, batch=max(1, n_cases // 4),
                      progress=False)
            times[nw] = time.perf_counter() - t0
    print(f"\n# Dask LocalCluster, {n_cases} cases of study 1, {t_end:g} s simulated each, "
          f"batch {max(1, n_cases // 4)}")
    print(f"1 worker {times[1]:.1f} s, 2 workers {times[2]:.1f} s, speed-up {times[1] / times[2]:.2f}")


def full_study():
    import subprocess
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "mstmm.cli", "miner", "study", "1", "--out", d,
                        "--no-progress", "--json"], check=True, stdout=subprocess.DEVNULL)
        print(f"\n# ufcmt miner study 1 (729 cases, 2 local processes, report): "
              f"{time.perf_counter() - t0:.1f} s")


def derive():
    from miner.model import generate_source
    t0 = time.perf_counter()
    src = generate_source()
    print(f"\n# sympy derivation + cse + code generation: {time.perf_counter() - t0:.1f} s "
          f"({len(src)} characters of code)")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--t-sim", type=float, default=1.0, help="simulated time per measurement [s]")
    ap.add_argument("--dask-cases", type=int, default=16)
    ap.add_argument("--dask-t-end", type=float, default=4.0)
    ap.add_argument("--full", action="store_true")
    ap.add_argument("--derive", action="store_true")
    a = ap.parse_args()
    print("machine:", machine())
    from miner.model import generated_model
    generated_model()
    breakdown(a.t_sim)
    dask_speedup(a.dask_cases, a.dask_t_end)
    if a.full:
        full_study()
    if a.derive:
        derive()
    print("\nmachine at the end:", machine())


if __name__ == "__main__":
    main()
