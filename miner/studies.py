"""The thesis's four parametric studies (section 7.2-7.7) through mstmm.sweep.

* study 1: each of the six stiffnesses k1, k2, ke, kt, k4, k4p at -10 %, 0, +10 %
  (3^6 = 729 combinations);
* study 2: each of the six dampings c1, c2, ce, ctw, c4p, cthp at 35, 25, 15 % of the
  reference (729 combinations);
* study 3: study 1 with the gage cutters removed;
* study 4: study 1 with the new cutter pattern (miner.loads.new_layout).

Case numbering (ours; the thesis does not give its order): case ``n = 1 + sum_j d_j
3^(5-j)`` with digit ``d_j`` in {0, 1, 2} for the levels (low, reference, high) of the
parameters in the order listed above; study 2's levels are (35, 25, 15 %).  Each record
holds the case's levels, the DELs of the eight load channels (miner.fatigue), the mean
loads, and the case's six modes from the state-space eigenproblem (eq. 8-10): undamped
frequency ``mode{k}_hz``, damped frequency ``mode{k}_damped_hz`` (``Im lambda / 2 pi``)
and damping ratio ``mode{k}_zeta``.
"""

from __future__ import annotations

import functools
import itertools
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .fatigue import dels
from .loads import new_layout, reference_layout
from .params import DAMPINGS, STIFFNESSES, load_params
from .simulate import CHANNELS, prepare, simulate

STUDY_PARAMS = {1: STIFFNESSES, 2: DAMPINGS, 3: STIFFNESSES, 4: STIFFNESSES}
STUDY_LEVELS = {1: (0.9, 1.0, 1.1), 2: (0.35, 0.25, 0.15), 3: (0.9, 1.0, 1.1), 4: (0.9, 1.0, 1.1)}
STUDY_TITLES = {1: "stiffness +-10 %", 2: "damping 35/25/15 % of the reference",
                3: "stiffness +-10 %, gage cutters removed", 4: "stiffness +-10 %, new cutter pattern"}
#: thesis tables of the extreme cases of each study (miner/data/thesis_reference.toml)
STUDY_TABLES = {1: (1, 2), 2: (3, 4), 3: (), 4: ()}
#: transient dropped [s] where it differs from the model file's 2 s (thesis 7.1).  Study
#: 2 lowers every damping to 15 % of the reference: the slowest mode's decay rate
#: zeta*omega falls with it, so the same decay as the reference's in 2 s takes
#: 2 s / 0.15 = 13.3 s; 14 s are dropped and the same 18 s kept (t_end 32 s).  Measured
#: in docs/miner.md ("Transient"): with 2 s the 15 % case's DELs were up to 23 % high.
STUDY_T_DROP = {2: 14.0}
#: default cases per sweep task: small, so that an interrupted study loses little and
#: two workers share ~30 tasks; with the compiled model code (miner.compiled) a batch
#: of 24 costs ~0.45 s per case and 20 s record on one core (benchmarks/bench_miner.py)
DEFAULT_BATCH = 24


def study_cases(study: int, n_cases: int | None = None) -> list[dict]:
    """The cases of a study (the first ``n_cases`` in case order)."""
    if study not in STUDY_PARAMS:
        raise ValueError(f"study must be 1, 2, 3 or 4, got {study}")
    names, levels = STUDY_PARAMS[study], STUDY_LEVELS[study]
    out = []
    for n, digits in enumerate(itertools.product(range(3), repeat=len(names)), 1):
        c = {"case": n, "study": study}
        c.update({f"f_{nm}": levels[d] for nm, d in zip(names, digits)})
        out.append(c)
    if n_cases is not None:
        if not 1 <= n_cases <= len(out):
            raise ValueError(f"--cases must be in 1..{len(out)}, got {n_cases}")
        out = out[:n_cases]
    return out


@functools.lru_cache(maxsize=4)
def _base(model_path: str | None):
    return load_params(model_path)


def case_params(case: dict, model_path: str | None = None):
    """MinerParams and cutter layout of one case."""
    par = _base(model_path)
    study = int(case["study"])
    if study == 2:
        par = par.with_damping_scale(**{n: case[f"f_{n}"] for n in DAMPINGS})
    else:
        par = par.with_values(**{n: par.values[n] * case[f"f_{n}"] for n in STIFFNESSES})
    layout = reference_layout(par)
    if study == 3:
        layout = layout.without_gage()
    elif study == 4:
        layout = new_layout(par)
    return par, layout


def run_cases(cases: list[dict], model_path: str | None = None, t_end: float | None = None,
              t_drop: float | None = None) -> list[dict]:
    """Sweep function (batched): simulate the cases together, one record each.

    ``t_end`` and ``t_drop`` [s] default to the model file's (20 s and 2 s); every
    record carries the values used (``t_end_s``, ``t_drop_s``)."""
    from .modal import linearise, state_space_modes
    prepared = []
    for c in cases:
        par, layout = case_params(c, model_path)
        prepared.append(prepare(par, layout))
    groups: dict = {}
    for i, pr in enumerate(prepared):
        groups.setdefault(pr.layout.name, []).append(i)
    records = [None] * len(cases)
    for idx in groups.values():
        res = simulate([prepared[i] for i in idx], t_end=t_end, t_drop=t_drop, record_q=False)
        tm = res.timing
        for j, i in enumerate(idx):
            c = cases[i]
            rec = dict(c)
            par = prepared[i].par
            rec["t_end_s"] = float(par.t_end if t_end is None else t_end)
            rec["t_drop_s"] = float(par.t_drop if t_drop is None else t_drop)
            rec.update(dels(res.loads[j], res.t, CHANNELS))
            for k, ch in enumerate(CHANNELS):
                rec[f"mean_{ch}"] = float(res.loads[j, :, k].mean())
            ss = state_space_modes(linearise(prepared[i].par))
            for k in range(len(ss.undamped_hz)):
                rec[f"mode{k + 1}_hz"] = float(ss.undamped_hz[k])
                rec[f"mode{k + 1}_damped_hz"] = float(ss.damped_hz[k])
                rec[f"mode{k + 1}_zeta"] = float(ss.zeta[k])
            rec["batch_size"] = len(idx)
            rec["batch_s"] = tm.total
            records[i] = rec
    return records


@dataclass(frozen=True)
class StudyResult:
    """Records and artefacts of one study (``load_average``: the machine's 1, 5 and 15
    minute load averages at the start, then at the end)."""

    study: int
    records: list
    table: Path
    report: Path | None
    figures: list
    elapsed_s: float
    cpu_s: float
    computed: int
    skipped: int
    extremes: dict
    effects: dict
    load_average: tuple = ()


def main_effects(records: list, study: int) -> dict:
    """Main effect of each varied parameter on each DEL: (mean DEL at the third level -
    mean at the first level) / overall mean [-], averaged over all other parameters.

    Study 1, 3, 4: +10 % minus -10 % stiffness; study 2: 15 % minus 35 % of the
    reference damping (a positive effect: the load rises as the damping falls)."""
    names = STUDY_PARAMS[study]
    lo, _, hi = STUDY_LEVELS[study]
    out = {}
    for ch in CHANNELS:
        y = np.array([r[f"DEL_{ch}"] for r in records])
        eff = {}
        for n in names:
            x = np.array([r[f"f_{n}"] for r in records])
            if not (np.any(x == lo) and np.any(x == hi)):
                continue
            eff[n] = float((y[x == hi].mean() - y[x == lo].mean()) / y.mean())
        out[ch] = eff
    return out


def run_histories(cases, model_path=None, t_end=None, t_drop=None):
    """Re-simulate a few cases (same study) together, keeping their load histories:
    (list of MinerParams, SimulationResult)."""
    pp = [case_params(c, model_path) for c in cases]
    res = simulate([prepare(par, layout) for par, layout in pp], t_end=t_end, t_drop=t_drop,
                   record_q=False)
    return [par for par, _ in pp], res


def run_study(study: int, *, n_cases: int | None = None, out_dir: str | Path = "miner_study",
              scheduler=None, workers: int | None = None, batch: int | None = None,
              progress: bool = True, model_path: str | None = None, report: bool = True,
              t_end: float | None = None, t_drop: float | None = None) -> StudyResult:
    """Run study ``study`` through :func:`mstmm.sweep.run_sweep` and write its table
    (``study{N}.csv``), plots (PNG) and HTML report into ``out_dir``.

    ``t_drop`` [s] defaults to the study's (:data:`STUDY_T_DROP`, else the model
    file's 2 s), ``t_end`` to ``t_drop`` plus the model file's kept record (18 s).
    ``batch`` defaults to :data:`DEFAULT_BATCH`.  A table written with other ``t_end``
    or ``t_drop`` is refused rather than mixed (use another ``out_dir``).
    """
    import os
    import resource
    from mstmm.sweep import read_table, run_sweep
    t0 = time.perf_counter()
    def cpu():
        own = resource.getrusage(resource.RUSAGE_SELF)
        kids = resource.getrusage(resource.RUSAGE_CHILDREN)
        return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime
    c0 = cpu()
    load0 = os.getloadavg()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cases = study_cases(study, n_cases)
    base = _base(model_path)
    if t_drop is None:
        t_drop = STUDY_T_DROP.get(study, base.t_drop)
    if t_end is None:
        t_end = t_drop + (base.t_end - base.t_drop)
    if not 0 <= t_drop < t_end:
        raise ValueError(f"study {study}: need 0 <= t_drop < t_end, got t_drop {t_drop} s, "
                         f"t_end {t_end} s (study 2 drops {STUDY_T_DROP[2]} s by default)")
    table = out / f"study{study}.csv"
    for r in read_table(table):
        if (r.get("t_end_s"), r.get("t_drop_s")) != (float(t_end), float(t_drop)):
            raise ValueError(f"{table}: case {r.get('case')} was computed with t_end "
                             f"{r.get('t_end_s')} s, t_drop {r.get('t_drop_s')} s, not "
                             f"{t_end} s, {t_drop} s; use another output directory")
    nw = min(workers or 2, os.cpu_count() or 1)   # default: the 2 cores of the target machine
    if batch is None:
        batch = DEFAULT_BATCH
    func = functools.partial(run_cases, model_path=model_path, t_end=t_end, t_drop=t_drop)
    res = run_sweep(func, cases, table, workers=nw, scheduler=scheduler,
                    batch=batch, progress=progress, desc=f"miner study {study}")
    recs = res.records
    eff = main_effects(recs, study)
    yy = np.array([r["DEL_Fy"] for r in recs])
    extremes = {"max_Fy": int(recs[int(np.argmax(yy))]["case"]),
                "min_Fy": int(recs[int(np.argmin(yy))]["case"])}
    figs, rep_path = [], None
    if report:
        from .report import study_report
        figs, rep_path = study_report(study, recs, eff, extremes, out, model_path=model_path,
                                      elapsed_s=time.perf_counter() - t0, sweep=res, t_end=t_end,
                                      t_drop=t_drop)
    return StudyResult(study, recs, res.table, rep_path, figs, time.perf_counter() - t0,
                       cpu() - c0, len(res.computed), len(res.skipped), extremes, eff,
                       tuple(round(x, 2) for x in (load0 + os.getloadavg())))
