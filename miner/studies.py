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
loads and the six undamped eigenfrequencies of the case.
"""

from __future__ import annotations

import functools
import itertools
import math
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


def run_cases(cases: list[dict], model_path: str | None = None, t_end: float | None = None) -> list[dict]:
    """Sweep function (batched): simulate the cases together, one record each."""
    from .modal import linearise, undamped
    prepared = []
    for c in cases:
        par, layout = case_params(c, model_path)
        prepared.append(prepare(par, layout))
    groups: dict = {}
    for i, pr in enumerate(prepared):
        groups.setdefault(pr.layout.name, []).append(i)
    records = [None] * len(cases)
    for idx in groups.values():
        res = simulate([prepared[i] for i in idx], t_end=t_end, record_q=False)
        tm = res.timing
        for j, i in enumerate(idx):
            c = cases[i]
            rec = dict(c)
            rec.update(dels(res.loads[j], res.t, CHANNELS))
            for k, ch in enumerate(CHANNELS):
                rec[f"mean_{ch}"] = float(res.loads[j, :, k].mean())
            w2, _ = undamped(linearise(prepared[i].par))
            for k, f in enumerate(np.sqrt(w2) / (2 * math.pi), 1):
                rec[f"mode{k}_hz"] = float(f)
            rec["batch_size"] = len(idx)
            rec["batch_s"] = tm.total
            records[i] = rec
    return records


@dataclass(frozen=True)
class StudyResult:
    """Records and artefacts of one study."""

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


def run_histories(cases, model_path=None, t_end=None):
    """Re-simulate a few cases (same study) together, keeping their load histories:
    (list of MinerParams, SimulationResult)."""
    pp = [case_params(c, model_path) for c in cases]
    res = simulate([prepare(par, layout) for par, layout in pp], t_end=t_end, record_q=False)
    return [par for par, _ in pp], res


def run_study(study: int, *, n_cases: int | None = None, out_dir: str | Path = "miner_study",
              scheduler=None, workers: int | None = None, batch: int | None = None,
              progress: bool = True, model_path: str | None = None, report: bool = True,
              t_end: float | None = None) -> StudyResult:
    """Run study ``study`` through :func:`mstmm.sweep.run_sweep` and write its table
    (``study{N}.csv``), plots (PNG) and HTML report into ``out_dir``."""
    import os
    import resource
    from mstmm.sweep import run_sweep
    t0 = time.perf_counter()
    def cpu():
        own = resource.getrusage(resource.RUSAGE_SELF)
        kids = resource.getrusage(resource.RUSAGE_CHILDREN)
        return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime
    c0 = cpu()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cases = study_cases(study, n_cases)
    nw = min(workers or 2, os.cpu_count() or 1)   # default: the 2 cores of the target machine
    if batch is None:
        # one batch per worker: the generated code's cost per call is mostly numpy's
        # per-operation overhead, so bigger batches are cheaper per case (see
        # benchmarks/bench_miner.py); capped for memory (~110 MB of histories each)
        batch = max(1, min(400, math.ceil(len(cases) / nw)))
    func = functools.partial(run_cases, model_path=model_path, t_end=t_end)
    res = run_sweep(func, cases, out / f"study{study}.csv", workers=nw, scheduler=scheduler,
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
                                      elapsed_s=time.perf_counter() - t0, sweep=res, t_end=t_end)
    return StudyResult(study, recs, res.table, rep_path, figs, time.perf_counter() - t0,
                       cpu() - c0, len(res.computed), len(res.skipped), extremes, eff)
