"""Speed of the engines of the cross-check on the same work (not a test).

Prints, for each model: MSTMM's modal analysis (frequencies and shapes) against exudyn's
eigen solution at every beam mesh, with the accuracy each reaches, and, with
``--time``, the four time-response engines on the cutting-force case.  Ends with the
machine it ran on (the figures depend on it and on its load).

    python benchmarks/bench_crosscheck.py                 # examples and the UFCMT, modes
    python benchmarks/bench_crosscheck.py --time ufcmt    # plus time responses
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np


def main(argv=None):
    from mstmm.modelfile import default_model_path, list_examples

    from crosscheck.modal import convergence_study

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("models", nargs="*", help="model stems (default: all examples + ufcmt)")
    ap.add_argument("--meshes", type=int, nargs="+", default=[4, 8, 16, 32, 64, 128],
                    help="all run (the CLI's default study stops at the converged mesh)")
    ap.add_argument("--time", action="store_true", help="also time the four engines")
    ap.add_argument("--repeat", type=int, default=3, help="best of N (modal part)")
    args = ap.parse_args(argv)
    paths = [*list_examples(), default_model_path()]
    if args.models:
        paths = [p for p in paths if p.stem in args.models]
    from mstmm.modelfile import load_model
    print(f"{'model':24s} {'engine':18s} {'time [s]':>9s} {'max err [%]':>12s} "
          f"{'coords':>7s}")
    for p in paths:
        system = load_model(p)
        best = None
        for _ in range(args.repeat):
            st = convergence_study(system, 1200.0, args.meshes)
            if best is None or st.mstmm.elapsed_s < best.mstmm.elapsed_s:
                best = st
        st = best
        rel = st.rel_errors()
        print(f"{p.stem:24s} {'mstmm':18s} {st.mstmm.elapsed_s:9.3f} {'(reference)':>12s}")
        for k, m in enumerate(st.meshes):
            print(f"{'':24s} {'exudyn N=' + str(m):18s} {st.exudyn[k].elapsed_s:9.3f} "
                  f"{100 * np.nanmax(np.abs(rel[k])):12.4f} "
                  f"{st.exudyn[k].settings['n_ode2']:7d}")
        if args.time:
            from crosscheck.timeresp import TimeOptions, four_way
            t0 = time.perf_counter()
            fw = four_way(system, p, TimeOptions(), study=st)
            if fw.skipped:
                print(f"{'':24s} time responses skipped: {fw.skipped}")
                continue
            for case in fw.cases:
                for eng, el in fw.elapsed[case.name].items():
                    print(f"{'':24s} {eng + ' (' + case.name[:6] + ')':18s} {el:9.3f} "
                          f"{100 * fw.nrms(case.name, eng, 'control'):12.4f}   "
                          "nRMS vs control")
            print(f"{'':24s} FMU build {fw.settings['fmu_build_s']:.1f} s, dt "
                  f"{fw.options.dt:g} s, exudyn {fw.options.beam_elements} elements per "
                  f"beam (chosen in {fw.settings['settings_choice_s']:.1f} s), "
                  f"{fw.settings['n_modes']} modes, total "
                  f"{time.perf_counter() - t0:.1f} s")
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    print(f"\nmachine: {platform.node()} {platform.machine()} {os.cpu_count()} CPUs, "
          f"{platform.python_implementation()} {platform.python_version()}, "
          f"load average {load}")


if __name__ == "__main__":
    main()
