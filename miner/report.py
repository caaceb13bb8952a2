"""Plots and the HTML report of the miner studies (mstmm.report)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np

from .params import DATA_DIR
from .simulate import CHANNELS


def thesis_reference() -> dict:
    """miner/data/thesis_reference.toml (Tables 1-4, the conclusions of each study)."""
    return tomllib.loads((DATA_DIR / "thesis_reference.toml").read_text())


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def del_figure(records, study, title):
    """Equivalent fatigue load per combination in x, y and z (thesis Figs. 16-32)."""
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
    case = np.array([r["case"] for r in records])
    for ax, ch in zip(axes, ("Fx", "Fy", "Fz")):
        y = np.array([r[f"DEL_{ch}"] for r in records]) / 1e3
        ax.plot(case, y, ".-", lw=0.5, ms=3)
        ax.set_ylabel(f"DEL {ch} [kN]")
        ax.grid(alpha=0.3)
    axes[0].set_title(f"Study {study}: {title} - equivalent fatigue load per combination")
    axes[-1].set_xlabel("combination (case number)")
    fig.tight_layout()
    return fig


def psd_figure(series: dict, fs: float, modes: dict):
    """Welch PSDs of the total forces of the extreme cases, eigenfrequencies marked."""
    from scipy.signal import welch
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for k, ch in enumerate(("Fx", "Fy", "Fz")):
        ax = axes[k]
        for label, y in series.items():
            f, P = welch(y[:, k] - y[:, k].mean(), fs=fs, nperseg=min(len(y), 2048))
            ax.semilogy(f, P, label=label)
        for label, fm in modes.items():
            for x in fm:
                ax.axvline(x, color="0.6", lw=0.6, ls=":")
        ax.set_ylabel(f"PSD {ch} [N^2/Hz]")
        ax.set_xlim(0, 40)
        ax.grid(alpha=0.3)
    axes[0].legend()
    axes[0].set_title("Welch PSD of the total cutter forces (dotted: eigenfrequencies)")
    axes[-1].set_xlabel("frequency [Hz]")
    fig.tight_layout()
    return fig


def effects_figure(effects: dict, study: int):
    plt = _plt()
    names = list(next(iter(effects.values())).keys())
    fig, ax = plt.subplots(figsize=(9, 4))
    w = 0.8 / len(names)
    x = np.arange(len(CHANNELS))
    for j, n in enumerate(names):
        ax.bar(x + j * w, [100 * effects[ch].get(n, 0) for ch in CHANNELS], w, label=n)
    ax.set_xticks(x + 0.4 - w / 2, CHANNELS)
    ax.set_ylabel(("DEL at 15 % minus at 35 % damping" if study == 2 else
                   "DEL at +10 % minus at -10 %") + "\n[% of mean DEL]")
    ax.axhline(0, color="k", lw=0.5)
    ax.legend(ncol=6, fontsize=8)
    ax.set_title(f"Study {study}: which parameter drives which load")
    fig.tight_layout()
    return fig


def dominant(effects: dict) -> dict:
    """Channel -> (parameter with the largest |main effect|, signed effect)."""
    out = {}
    for ch, eff in effects.items():
        if eff:
            n = max(eff, key=lambda k: abs(eff[k]))
            out[ch] = (n, eff[n])
    return out


def study_report(study, records, effects, extremes, out: Path, *, model_path=None,
                 elapsed_s=0.0, sweep=None, t_end=None, t_drop=None):
    """Write the PNGs and ``study{N}.html``; return (list of PNG paths, report path)."""
    from mstmm.report import Report
    from .modal import modes
    from .studies import STUDY_TABLES, STUDY_TITLES, run_histories
    title = STUDY_TITLES[study]
    ref = thesis_reference()
    figs = []
    rep = Report(f"Mobile miner 22H - parametric study {study}", subtitle=title)
    s = rep.section("Equivalent fatigue loads per combination")
    f = del_figure(records, study, title)
    p = out / f"study{study}_del.png"; f.savefig(p, dpi=110); figs.append(p)
    s.figure(f, f"DEL (m = 3, 1 Hz equivalent) of Fx, Fy, Fz for {len(records)} combinations")
    s.text(f"{len(records)} combinations, table {out / f'study{study}.csv'}; "
           f"{len(sweep.computed) if sweep else '?'} computed in this run, "
           f"{len(sweep.skipped) if sweep else '?'} taken from the table; {elapsed_s:.1f} s.")
    s = rep.section("Which parameters drive which loads")
    if all(effects.values()):
        f = effects_figure(effects, study)
        p = out / f"study{study}_effects.png"; f.savefig(p, dpi=110); figs.append(p)
        s.figure(f, "main effect of each parameter: mean DEL at its third level minus at its first "
                    "(study 2: 15 % minus 35 % of the reference damping), over the mean DEL")
        rows = [(ch, n, 100 * e) for ch, (n, e) in dominant(effects).items()]
        s.table(["load", "dominant parameter", "effect [% of mean DEL]"], rows,
                caption="ours: the parameter with the largest main effect on each DEL")
    else:
        s.text("Too few combinations to separate the parameters' effects (every parameter "
               "needs its low and high level).")
    s.text("Thesis: " + ref["conclusions"][f"study{study}"])
    s = rep.section("Extreme cases: PSDs and eigenfrequencies")
    series, fm, rows = {}, {}, []
    picks = (("max DEL Fy", extremes["max_Fy"]), ("min DEL Fy", extremes["min_Fy"]))
    cases = [{k: v for k, v in next(r for r in records if r["case"] == n).items()
              if k in ("case", "study") or k.startswith("f_")} for _, n in picks]
    pars, res = run_histories(cases, model_path, t_end, t_drop)
    fs = 1.0 / (res.t[1] - res.t[0])
    for j, ((label, case_no), par) in enumerate(zip(picks, pars)):
        series[f"case {case_no} ({label})"] = res.loads[j, :, :3]
        ms = modes(par).modes
        fm[label] = [m.frequency_hz for m in ms]
        rows.append([f"case {case_no} ({label}): undamped"] + [m.frequency_hz for m in ms])
        rows.append([f"case {case_no} ({label}): damped"] + [m.damped_hz for m in ms])
        rows.append([f"case {case_no} ({label}): damping ratio"] + [m.damping_ratio for m in ms])
    for n in STUDY_TABLES[study]:
        t = next(tb for tb in ref["table"] if tb["n"] == n)
        rows.append([f"thesis Table {n} (its case {t['case']})"] + list(map(float, t["frequencies_hz"])))
    f = psd_figure(series, fs, fm)
    p = out / f"study{study}_psd.png"; f.savefig(p, dpi=110); figs.append(p)
    s.figure(f, "Welch PSD (scipy.signal.welch, 2048-point Hann segments) of the total forces")
    s.table(["case", "mode 1 [Hz]", "mode 2", "mode 3", "mode 4", "mode 5", "mode 6"], rows,
            caption="modes of the extreme cases from the state-space eigenproblem (eq. 8-10): "
                    "undamped frequency, damped frequency Im(lambda)/2 pi and damping ratio, "
                    "beside the thesis's tables (the thesis's case numbers follow its own, "
                    "unpublished order; which of its frequencies it printed is not said)")
    if study == 2:
        s.table(*damped_spread(records),
                caption="damped frequencies over all combinations of the study (the undamped "
                        "ones do not change: only the dampings do)")
    rep.setting("Wöhler exponent", 3.0)
    rep.setting("reference cycles", "record duration x 1 Hz")
    rep.setting("integrator", "fixed-step RK4, dt from the model file (2 ms)")
    rep.setting("simulated / dropped [s]", f"{records[0].get('t_end_s')} / {records[0].get('t_drop_s')}")
    path = rep.write(out / f"study{study}.html")
    return figs, path


def damped_spread(records):
    """(header, rows): min, reference and max damped frequency of each mode over the
    records, and the same for the damping ratio."""
    head = ["", "mode 1", "mode 2", "mode 3", "mode 4", "mode 5", "mode 6"]
    rows = []
    for key, unit in (("damped_hz", "[Hz]"), ("zeta", "[-]")):
        a = np.array([[r[f"mode{k}_{key}"] for k in range(1, 7)] for r in records])
        rows.append([f"{key} min {unit}"] + list(a.min(0)))
        rows.append([f"{key} max {unit}"] + list(a.max(0)))
    return head, rows


def simulation_figure(res):
    plt = _plt()
    fig, axes = plt.subplots(4, 1, figsize=(9, 9), sharex=True)
    t = res.t
    axes[0].plot(t, 1e3 * res.penetration_cutter0[0])
    axes[0].set_ylabel("pen. cutter 1 [mm]")
    for ch in ("Fx", "Fy", "Fz"):
        axes[1].plot(t, res.channel(ch)[0] / 1e3, label=ch)
    axes[1].set_ylabel("force [kN]"); axes[1].legend(ncol=3)
    for ch in ("Mx", "My", "Mz"):
        axes[2].plot(t, res.channel(ch)[0] / 1e3, label=ch)
    axes[2].set_ylabel("moment [kN m]"); axes[2].legend(ncol=3)
    for ch in ("Mswing", "Mtilt"):
        axes[3].plot(t, res.channel(ch)[0] / 1e3, label=ch)
    axes[3].set_ylabel("boom moment [kN m]"); axes[3].legend(ncol=2)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title("Reference case: cutter-wheel loads (transient dropped)")
    for a in axes:
        a.grid(alpha=0.3)
    fig.tight_layout()
    return fig
