"""Parameter studies over the cutting scenario, through the shared resumable sweep runner.

``run_scenario_sweep("30.k_z", [9.5e7, 1.1e8, 1.2e8])`` evaluates, for each value, the
cutting scenario (:func:`scenarios.cutting.run_cutting`) and, optionally, the surface's
PSD1 PV (:func:`scenarios.surface.run_surface`, small settings), and writes one record per
case to a table (CSV or JSON lines) with :func:`mstmm.sweep.run_sweep`: local processes by
default, a Dask cluster with ``scheduler="ADDRESS"`` (dask.distributed), and an
interrupted sweep resumes from its table (cases already in it are skipped).

A case's key is the swept value *and every setting that changes its record*: the spindle
speed, ``n_rev``, ``dt``, the engine, ``surface``, and the model the records come from
(the sha256 of the FMU file with ``engine="fmu"``, of the model file with
``engine="library"``). Running the same table again with other settings computes the
cases anew (and appends them) instead of handing back the records of the old settings;
each record carries its settings as columns.

Parameters that can be swept: ``rpm`` (spindle speed), ``zeta`` (modal damping ratio,
the FMU's ``zeta``), and the structural parameters the FMU exposes (``30.k_z``,
``44.k_z``); with ``engine="library"`` any structural parameter of the model file
(``ELEMENT.FIELD``, e.g. ``15.E``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from scenarios import engine as eng

__all__ = ["sweep_case", "run_scenario_sweep"]

SWEEP_CHORDS = 3      # --surface: a cheap PV per case, not converged (the default is 33
                      # chords, scenarios.surface.DEFAULT_CHORDS): compare cases, not papers


def sweep_case(case: dict) -> dict:
    """One case: ``{"case", "param", "value", "engine", "fmu", "surface", "n_rev", "dt"}``
    -> a flat record of scalars (module-level, so it pickles to workers)."""
    from scenarios.cutting import run_cutting
    param, value = case["param"], float(case["value"])
    rpm = value if param == "rpm" else float(case.get("rpm", 280.0))
    params = {} if param == "rpm" else {param: value}
    res = run_cutting(rpm, n_rev=int(case.get("n_rev", 3)), dt=float(case.get("dt", 1e-4)),
                      engine=case["engine"], fmu=case.get("fmu"), params=params)
    holder = eng.table3_to_model_mode(17)
    m = res.in_window()
    z = res.response.y["tip_rel_z"][m]
    a = res.response.y["tip_acc_z"][m]
    rec = {"case": case["case"], "param": param, "value": value, "rpm": rpm,
           "engine": res.response.engine, "n_rev": int(case.get("n_rev", 3)),
           "dt_s": float(case.get("dt", 1e-4)), "surface": bool(case.get("surface")),
           "model_sha256": case.get("model_sha256", ""),
           "mode17_hz": float(res.response.modes_hz[holder - 1]),
           "peak1_hz": res.peaks_hz[0], "peak1_model_mode": res.modes[0]["model_mode"],
           "tip_rel_z_pv_in_cut_nm": float(np.ptp(z) * 1e9),
           "tip_acc_z_rms_in_cut_m_s2": float(np.sqrt(np.mean(a * a))),
           "pv_psd1_nm": None, "pv_chords": SWEEP_CHORDS if case.get("surface") else 0}
    if case.get("surface"):
        from scenarios.surface import run_surface
        s = run_surface(rpm, table_rpms=(rpm,), n_positions=SWEEP_CHORDS, n_rev=int(case.get("n_rev", 3)),
                        dt=float(case.get("dt", 1e-4)), grid=0.5e-3, engine=case["engine"],
                        fmu=case.get("fmu"), params=params)
        rec["pv_psd1_nm"] = s.pv_psd1 * 1e9
    return rec


def run_scenario_sweep(param: str, values, table, *, engine="fmu", fmu=None, surface=False,
                       n_rev=3, dt=1e-4, rpm=280.0, workers=None, scheduler=None,
                       progress=True):
    """Sweep ``param`` over ``values`` into ``table`` (``.csv`` or ``.jsonl``).

    Parameters
    ----------
    param : str   ``rpm``, ``zeta`` or ``ELEMENT.FIELD``
    values : sequence of float   [SI; rpm in 1/min]
    table : path
    engine : {"fmu", "library"}
    fmu : path   the FMU (engine "fmu"; every worker opens it)
    surface : bool   also the PSD1 PV (3 chords, not converged: ``SWEEP_CHORDS``; 0.5 mm grid)
    workers : int, optional   local processes (default: CPUs)
    scheduler : str, optional   Dask scheduler address (``tcp://host:8786``)

    Returns
    -------
    mstmm.sweep.SweepResult
        ``.records`` in the order of ``values``.
    """
    from mstmm.sweep import run_sweep
    values = [float(v) for v in values]
    if not values:
        raise ValueError("no values to sweep")
    if param not in ("rpm", "zeta") and "." not in param:
        raise ValueError(f"parameter {param!r}: expected rpm, zeta or ELEMENT.FIELD")
    if engine == "library" and param not in ("rpm", "zeta"):
        eng._system({param: values[0]})             # refuse a bad path before workers start
    if engine == "fmu" and param not in ("rpm",) and param not in eng.PARAM_FMI:
        raise ValueError(f"the FMU exposes {sorted(eng.PARAM_FMI)} (and rpm); "
                         f"use --engine library for {param!r}")
    if int(n_rev) != n_rev or n_rev < 1:
        raise ValueError(f"n_rev must be a whole number >= 1, got {n_rev!r}")
    if engine == "fmu":
        if fmu is None:
            raise ValueError("engine 'fmu' needs the FMU path")
        model_sha = eng.file_sha256(fmu)[:16]          # the FMU file: its model and build
    else:
        model_sha = eng.model_file_sha256()[:16]
    surface = bool(surface)
    settings = (f"rpm={float(rpm)!r} n_rev={int(n_rev)} dt={float(dt)!r} engine={engine} "
                f"surface={surface} model={model_sha}")
    cases = [{"case": f"{param}={v!r} " + (settings if param != "rpm" else
                                           settings.replace(f"rpm={float(rpm)!r} ", "")),
              "param": param, "value": v, "engine": engine,
              "fmu": None if fmu is None else str(Path(fmu).resolve()), "surface": surface,
              "n_rev": int(n_rev), "dt": float(dt), "rpm": float(rpm),
              "model_sha256": model_sha} for v in values]
    return run_sweep(sweep_case, cases, table, key="case", workers=workers,
                     scheduler=scheduler, progress=progress, desc=f"sweep {param}")
