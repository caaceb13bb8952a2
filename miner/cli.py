"""``ufcmt miner ...``: registered through the entry point group ``ufcmt.commands``.

Thin layer over miner.modal, miner.simulate and miner.studies; ``--json`` prints one
JSON document on stdout, logs go to stderr.
"""

from __future__ import annotations

import logging
import time

log = logging.getLogger("ufcmt.miner")


def register(subparsers):
    """Add ``miner`` and its subcommands to the ``ufcmt`` parser."""
    p = subparsers.add_parser("miner", help="mobile-miner load model (second machine)")
    sub = p.add_subparsers(dest="miner_command", required=True)
    m = sub.add_parser("modes", help="eigenfrequencies and mode names at the equilibrium")
    m.add_argument("--model", help="miner parameter TOML (default: bundled Mobile Miner 22H)")
    m.add_argument("--crosscheck", action="store_true",
                   help="also solve with python-control and the MSTMM model")
    m.add_argument("--json", action="store_true", help="print one JSON document")
    m.set_defaults(func=_cmd_modes)
    s = sub.add_parser("simulate", help="reference case: 20 s of cutting, loads and DELs")
    s.add_argument("--model", help="miner parameter TOML (default: bundled Mobile Miner 22H)")
    s.add_argument("--out", help="directory for loads.csv and loads.png")
    s.add_argument("--t-end", type=float, help="simulated time [s] (default: model file, 20)")
    s.add_argument("--json", action="store_true", help="print one JSON document")
    s.set_defaults(func=_cmd_simulate)
    st = sub.add_parser("study", help="parametric study 1-4 of the thesis")
    st.add_argument("N", type=int, choices=(1, 2, 3, 4))
    st.add_argument("--cases", type=int, help="only the first K combinations (default 729)")
    st.add_argument("--scheduler", help="Dask scheduler ADDRESS (default: local processes)")
    st.add_argument("--workers", type=int, help="local processes (default 2)")
    st.add_argument("--batch", type=int, help="cases integrated together per task (default 24)")
    st.add_argument("--t-end", type=float,
                    help="simulated time [s] (default: t-drop + 18 s, i.e. 20 s; study 2: 32 s)")
    st.add_argument("--t-drop", type=float,
                    help="transient dropped [s] (default 2 s; study 2: 14 s, its dampings fall "
                         "to 15 %%)")
    st.add_argument("--out", default="miner_study", help="output directory (default miner_study)")
    st.add_argument("--model", help="miner parameter TOML (default: bundled Mobile Miner 22H)")
    st.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    st.add_argument("--json", action="store_true", help="print one JSON document")
    st.set_defaults(func=_cmd_study)
    c = sub.add_parser("calibrate", help="fit the six stiffnesses to thesis Table 1")
    c.add_argument("--model", help="miner parameter TOML (default: bundled Mobile Miner 22H)")
    c.add_argument("--json", action="store_true", help="print one JSON document")
    c.set_defaults(func=_cmd_calibrate)


def _doc(obj):
    from mstmm.cli import json_document
    return json_document(obj)


def _load(args):
    from miner.params import ParameterError, load_params
    try:
        return load_params(args.model)
    except ParameterError as err:
        raise SystemExit(f"ufcmt miner: error: {err}")


def _cmd_modes(args):
    from miner import modal
    t0 = time.perf_counter()
    par = _load(args)
    res = modal.modes(par)
    doc = {"model": par.source, "modes": [], "units": {"frequency_hz": "Hz"}}
    extra = {}
    if args.crosscheck:
        cm = modal.control_modes(par)
        extra["control_hz"] = cm.undamped_hz
        extra["control_damped_hz"] = cm.damped_hz
        extra["control_damping_ratio"] = cm.zeta
        extra["mstmm_hz"] = modal.mstmm_frequencies(par)
    for i, m in enumerate(res.modes):
        ref = res.reference_hz[i]
        d = {"n": i + 1, "frequency_hz": m.frequency_hz, "description": m.description,
             "damped_frequency_hz": m.damped_hz, "damping_ratio": m.damping_ratio,
             "reference_hz": ref, "rel_error_pct": 100 * (m.frequency_hz / ref - 1)}
        for k, v in extra.items():
            d[k] = float(v[i])
        doc["modes"].append(d)
    if extra:
        ms = doc["modes"]
        doc["max_rel_diff_control"] = float(max(abs(d["control_hz"] / d["frequency_hz"] - 1) for d in ms))
        doc["max_rel_diff_control_damped"] = float(max(
            abs(d["control_damped_hz"] / d["damped_frequency_hz"] - 1) for d in ms))
        doc["max_abs_diff_control_damping_ratio"] = float(max(
            abs(d["control_damping_ratio"] - d["damping_ratio"]) for d in ms))
        doc["max_rel_diff_mstmm"] = float(max(abs(d["mstmm_hz"] / d["frequency_hz"] - 1) for d in ms))
    doc["reference"] = "thesis Table 1 (case 64)"
    doc["elapsed_s"] = time.perf_counter() - t0
    if args.json:
        print(_doc(doc))
    else:
        for d in doc["modes"]:
            print(f"{d['n']}  {d['frequency_hz']:8.3f} Hz  (Table 1: {d['reference_hz']:5.1f} Hz, "
                  f"{d['rel_error_pct']:+.2f} %)  damped {d['damped_frequency_hz']:8.3f} Hz  "
                  f"zeta {d['damping_ratio']:.3f}  {d['description']}")
        if extra:
            print(f"python-control max rel. diff {doc['max_rel_diff_control']:.1e} (damped "
                  f"{doc['max_rel_diff_control_damped']:.1e}, zeta "
                  f"{doc['max_abs_diff_control_damping_ratio']:.1e}), "
                  f"MSTMM {doc['max_rel_diff_mstmm']:.1e}")
    return 0


def _cmd_simulate(args):
    from pathlib import Path
    import numpy as np
    from miner.fatigue import WOHLER_EXPONENT, dels
    from miner.simulate import CHANNEL_UNITS, CHANNELS, prepare, simulate
    par = _load(args)
    t0 = time.perf_counter()
    res = simulate([prepare(par)], t_end=args.t_end)
    d = dels(res.loads[0], res.t, CHANNELS)
    doc = {"model": par.source, "t_end_s": args.t_end or par.t_end, "t_drop_s": par.t_drop,
           "dt_s": par.dt, "wohler_exponent": WOHLER_EXPONENT,
           "reference_cycles": float(res.t[-1] - res.t[0]) * 1.0,
           "del": {c: d[f"DEL_{c}"] for c in CHANNELS},
           "mean": {c: float(res.loads[0, :, i].mean()) for i, c in enumerate(CHANNELS)},
           "std": {c: float(res.loads[0, :, i].std()) for i, c in enumerate(CHANNELS)},
           "units": CHANNEL_UNITS, "elapsed_s": time.perf_counter() - t0}
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        header = "t_s," + ",".join(f"{c}_{CHANNEL_UNITS[c].replace(' ', '')}" for c in CHANNELS)
        np.savetxt(out / "loads.csv", np.column_stack([res.t, res.loads[0]]), delimiter=",",
                   header=header, comments="")
        from miner.report import simulation_figure
        fig = simulation_figure(res)
        fig.savefig(out / "loads.png", dpi=110)
        doc["files"] = [str(out / "loads.csv"), str(out / "loads.png")]
    if args.json:
        print(_doc(doc))
    else:
        for c in CHANNELS:
            print(f"{c:7s} mean {doc['mean'][c]:12.4g}  DEL {doc['del'][c]:12.4g} {CHANNEL_UNITS[c]}")
    return 0


def _cmd_study(args):
    from miner.studies import run_study
    from miner.report import dominant
    try:
        res = run_study(args.N, n_cases=args.cases, out_dir=args.out, scheduler=args.scheduler,
                        workers=args.workers, batch=args.batch, progress=not args.no_progress,
                        model_path=args.model, t_end=args.t_end, t_drop=args.t_drop)
    except ValueError as err:
        raise SystemExit(f"ufcmt miner study: error: {err}")
    doc = {"study": res.study, "cases": len(res.records), "computed": res.computed,
           "skipped": res.skipped, "table": str(res.table),
           "report": str(res.report) if res.report else None,
           "figures": [str(f) for f in res.figures], "elapsed_s": res.elapsed_s,
           "cpu_s": res.cpu_s, "load_average": res.load_average,
           "t_end_s": res.records[0]["t_end_s"], "t_drop_s": res.records[0]["t_drop_s"],
           "extremes": res.extremes,
           "dominant": {ch: {"parameter": n, "effect": e} for ch, (n, e) in dominant(res.effects).items()}}
    if args.json:
        print(_doc(doc))
    else:
        print(f"study {res.study}: {len(res.records)} cases ({res.computed} computed) in "
              f"{res.elapsed_s:.1f} s -> {res.table}, {res.report}")
        for ch, d in doc["dominant"].items():
            print(f"  {ch:7s} driven by {d['parameter']} ({100 * d['effect']:+.1f} % high vs low)")
    return 0


def _cmd_calibrate(args):
    from miner import modal
    par = _load(args)
    c = modal.calibrate(par)
    doc = {"values": c.values, "prior": c.prior, "frequencies_hz": list(map(float, c.frequencies_hz)),
           "target_hz": list(modal.TABLE1_HZ), "errors_pct": list(map(float, c.errors_pct)),
           "nfev": c.nfev}
    if args.json:
        print(_doc(doc))
    else:
        for k, v in c.values.items():
            print(f"{k:4s} {v:.6e}  (prior {c.prior[k]:.3e})")
        print("errors [%]:", " ".join(f"{e:+.2e}" for e in c.errors_pct))
    return 0
