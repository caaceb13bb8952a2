"""Benchmarks of the mobile-miner load model (not tests; prints its figures and the machine).

    .venv/bin/python benchmarks/bench_miner.py              # cost breakdown + Dask 1 vs 2
    .venv/bin/python benchmarks/bench_miner.py --full       # + the whole 729-case study 1
    .venv/bin/python benchmarks/bench_miner.py --transient  # + the transient's decay
    .venv/bin/python benchmarks/bench_miner.py --derive     # + the sympy derivation (cold)

Figures:
* per-case cost of the batched RK4 integration and where it goes (generated model code,
  cutter contact, the 6x6 solves, the integrator's own bookkeeping), for batches of
  1, 24 (the studies' default), 64 and 365 cases, measured over ``--t-sim`` seconds and
  scaled to the 20 s record, with the compiled model code and with the numpy code;
  then the rest of a study's per-case cost (preload, modal analysis, rainflow) from
  ``miner.studies.run_cases`` on one default batch;
* the speed-up of 2 local Dask workers against 1 on the same sweep (``--dask-cases``
  cases, batch = cases / 4, so both runs have the same four work items);
* with ``--full``: the wall time of ``ufcmt miner study 1`` (729 cases, 2 local
  processes, default batch, report included) and the load average around it;
* with ``--transient``: the reference, all-35 % and all-15 % damping cases over 62 s:
  DELs of the kept 18 s after a 2 s and a 14 s drop against the latest same-phase 18 s
  (a whole number of the 2.5 s excitation periods later), and the transient's size
  ``max |q(t + 2.5 s) - q(t)|`` over one period, relative to the steady peak-to-peak.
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
    from miner.model import generated_model
    from miner.params import load_params
    from miner.simulate import prepare, simulate
    import miner.simulate as ms
    par = load_params()
    pr = prepare(par)
    for backend in ("c", "numpy"):
        g = generated_model(backend if backend == "numpy" else None)
        if g.backend != backend:
            print(f"\n# backend {backend}: not available")
            continue
        ms.generated_model = lambda g=g: g          # simulate() looks it up at call time
        print(f"\n# cost of the integration, {backend} model code (RK4, dt = "
              f"{par.dt * 1e3:g} ms, {t_sim:g} s simulated, scaled to {par.t_end:g} s)")
        print(f"{'batch':>6} {'per case [s]':>13} {'per call [ms]':>14} {'model':>7} {'contact':>8} "
              f"{'solve':>6} {'integr.':>8}")
        for B in (1, 24, 64, 365):
            r = simulate([pr] * B, t_end=t_sim, t_drop=0.0, record_q=False)
            tm = r.timing
            scale = par.t_end / t_sim
            print(f"{B:6d} {tm.total * scale / B:13.3f} {1e3 * tm.total / tm.rhs_calls:14.3f} "
                  f"{tm.model / tm.total:7.0%} {tm.contact / tm.total:8.0%} {tm.solve / tm.total:6.0%} "
                  f"{tm.integrator / tm.total:8.0%}")
    ms.generated_model = generated_model
    print("(model = generated mass matrix/forcing/kinematics; contact = penetrations and CSM "
          "forces of the 32 cutters; integrator = RK4 stages, recording)")


def study_overhead():
    """Per-case cost of a study's default batch beyond the integration."""
    from miner.studies import DEFAULT_BATCH, run_cases, study_cases
    cases = study_cases(1, DEFAULT_BATCH)
    t0 = time.perf_counter()
    recs = run_cases(cases)
    total = time.perf_counter() - t0
    sim = recs[0]["batch_s"]
    n = len(cases)
    print(f"\n# miner.studies.run_cases, one default batch ({n} cases, 20 s each): "
          f"{total / n:.3f} s per case, of which integration {sim / n:.3f} s, the rest "
          f"(preload, per-case modal analysis, rainflow DELs) {(total - sim) / n:.3f} s")


def _cpu_s():
    import resource
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def dask_speedup(n_cases: int, t_end: float):
    from dask.distributed import Client, LocalCluster
    from miner.studies import run_cases, study_cases
    from mstmm.sweep import run_sweep
    cases = study_cases(1, n_cases)
    func = functools.partial(run_cases, t_end=t_end)
    times, cpu = {}, {}
    for nw in (1, 2):
        with tempfile.TemporaryDirectory() as d, \
                LocalCluster(n_workers=nw, threads_per_worker=1, processes=True,
                             dashboard_address=None) as cl, Client(cl) as client:
            client.run(lambda: __import__("miner.model").model.generated_model() and None)
            c0 = client.run(_cpu_s)
            t0 = time.perf_counter()
            run_sweep(func, cases, Path(d) / "t.csv", scheduler=client, batch=max(1, n_cases // 4),
                      progress=False)
            times[nw] = time.perf_counter() - t0
            c1 = client.run(_cpu_s)
            cpu[nw] = sorted(c1[w] - c0[w] for w in c1)
    print(f"\n# Dask LocalCluster, {n_cases} cases of study 1, {t_end:g} s simulated each, "
          f"batch {max(1, n_cases // 4)} (4 tasks)")
    print(f"1 worker {times[1]:.1f} s, 2 workers {times[2]:.1f} s, speed-up {times[1] / times[2]:.2f}; "
          f"CPU per worker {', '.join(f'{x:.1f}' for x in cpu[1])} s vs "
          f"{', '.join(f'{x:.1f}' for x in cpu[2])} s (load average now "
          f"{os.getloadavg()[0]:.2f})")


def full_study():
    import json
    import subprocess
    with tempfile.TemporaryDirectory() as d:
        before = os.getloadavg()
        t0 = time.perf_counter()
        out = subprocess.run([sys.executable, "-m", "mstmm.cli", "miner", "study", "1", "--out", d,
                              "--no-progress", "--json"], check=True, capture_output=True,
                             text=True).stdout
        wall = time.perf_counter() - t0
        doc = json.loads(out)
        print(f"\n# ufcmt miner study 1 (729 cases, 2 local processes, batch 24, report): "
              f"{wall:.1f} s wall, {doc['cpu_s']:.1f} s CPU; load average before "
              f"{before[0]:.2f} {before[1]:.2f} {before[2]:.2f}, after "
              f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")


def transient():
    import numpy as np
    from miner.fatigue import dels
    from miner.params import DAMPINGS, load_params
    from miner.simulate import CHANNELS, prepare, simulate
    par = load_params()
    cases = {"reference": par,
             "all dampings 35 %": par.with_damping_scale(**{c: 0.35 for c in DAMPINGS}),
             "all dampings 15 %": par.with_damping_scale(**{c: 0.15 for c in DAMPINGS})}
    res = simulate([prepare(p) for p in cases.values()], t_end=62.0, t_drop=0.0)
    t = res.t
    dt = t[1] - t[0]
    n = int(round(2.5 / dt))               # excitation period (segments identical in pairs)
    keep = int(round(18.0 / dt))

    def window(j, start):
        k = int(round(start / dt))
        return dels(res.loads[j, k:k + keep + 1], t[k:k + keep + 1], CHANNELS)

    print("\n# transient (62 s simulated; DEL of the 18 s kept after the drop vs the "
          "latest same-phase 18 s: [42, 60] s for the 2 s drop, [44, 62] s for 14 s)")
    for j, name in enumerate(cases):
        q = res.q[j, :, :6]
        pp = np.ptp(q[-2 * n:], axis=0)
        r = (np.abs(q[n:] - q[:-n]) / pp).max(axis=1)
        size = {tt: r[int(round(tt / dt)):int(round(tt / dt)) + n].max() for tt in (2, 14, 40)}
        print(f"{name}: transient size at 2 s {size[2]:.3f}, at 14 s {size[14]:.3f}, "
              f"at 40 s {size[40]:.3f} (steady floor)")
        for drop in (2.0, 14.0):
            # the latest same-phase window that fits in the record
            lag = 2.5 * ((62.0 - 18.0 - drop) // 2.5)
            a, b = window(j, drop), window(j, drop + lag)
            worst = max(a, key=lambda k: abs(a[k] / b[k] - 1))
            print(f"   drop {drop:4.1f} s: DELs vs steady state, largest {worst[4:]} "
                  f"{a[worst] / b[worst] - 1:+.2%}; " + " ".join(
                      f"{k[4:]} {a[k] / b[k] - 1:+.2%}" for k in a))


def derive():
    from miner.model import generate_source
    t0 = time.perf_counter()
    src = generate_source()
    print(f"\n# sympy derivation + cse + code generation: {time.perf_counter() - t0:.1f} s "
          f"({len(src)} characters of code)")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--t-sim", type=float, default=1.0, help="simulated time per measurement [s]")
    ap.add_argument("--dask-cases", type=int, default=96)
    ap.add_argument("--dask-t-end", type=float, default=5.0)
    ap.add_argument("--full", action="store_true")
    ap.add_argument("--transient", action="store_true")
    ap.add_argument("--derive", action="store_true")
    a = ap.parse_args()
    print("machine:", machine())
    from miner.model import generated_model
    generated_model()
    breakdown(a.t_sim)
    study_overhead()
    dask_speedup(a.dask_cases, a.dask_t_end)
    if a.full:
        full_study()
    if a.transient:
        transient()
    if a.derive:
        derive()
    print("\nmachine at the end:", machine())


if __name__ == "__main__":
    main()
