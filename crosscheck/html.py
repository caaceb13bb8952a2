"""The cross-check report: one self-contained HTML file (``mstmm.report.Report``).

Per model: the verdicts, the frequency table (MSTMM, exudyn at each mesh, the modal
test and the paper's model where the file gives them), the convergence figure, the MAC
matrix, the four-way time responses, the reductions (Hankel singular values, FRF error
against order, FRF overlays) and the wall time of every analysis; at the end the
versions and settings of every engine.
"""

from __future__ import annotations

import platform
from pathlib import Path

import numpy as np

__all__ = ["write_report", "build_report", "mac_figure"]


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _verdicts(sec, check):
    rows = [[v.case, v.engine, v.metric, v.value, v.tolerance, v.status,
             v.reason if not v.skipped else f"skipped: {v.skipped}"]
            for v in check.verdicts]
    sec.table(["case", "engine", "metric", "value", "tolerance", "status",
               "reason (or why skipped)"], rows,
              caption=f"{check.model}: verdicts",
              passed=[None if v.skipped else v.passed for v in check.verdicts])


def _frequencies(sec, check):
    from crosscheck.modal import MESH_CONVERGED
    st = check.study
    refs = {m["n"]: m for m in check.system.references.get("modes", [])}
    n = len(st.mstmm)
    cols = ["mode", "MSTMM [Hz]"]
    cols += [f"exudyn N={m} [Hz]" if m else "exudyn [Hz]" for m in st.meshes]
    cols += ["reference [Hz]", "paper's model [Hz]", "err finest [%]"]
    rel = st.rel_errors()
    rows = []
    for i in range(n):
        r = [i + 1, float(st.mstmm.frequencies_hz[i])]
        for ex in st.exudyn:
            r.append(float(ex.frequencies_hz[i]) if i < len(ex) else None)
        ref = refs.get(i + 1, {})
        r += [ref.get("frequency_hz"), ref.get("paper_mstmm_hz"),
              None if np.isnan(rel[-1, i]) else float(100 * rel[-1, i])]
        rows.append(r)
    sec.table(cols, rows, caption=f"{check.model}: natural frequencies up to the band edge "
              "(reference: the model file's [[reference_mode]], e.g. the modal test or a "
              "closed form)", digits=6)
    if len(st.meshes) > 1:
        rich = st.richardson()
        crow = [[m, float(np.nanmax(np.abs(rel[k]))) * 100,
                 float(np.nanmedian(np.abs(rel[k]))) * 100,
                 None if not np.isfinite(rich[k]) else float(rich[k]) * 100,
                 len(st.exudyn[k]), st.exudyn[k].settings["n_ode2"],
                 st.exudyn[k].elapsed_s] for k, m in enumerate(st.meshes)]
        how = ("adaptive: refined until exudyn's own estimate is <= "
               f"{100 * MESH_CONVERGED:g} %" if st.adaptive else "meshes as given")
        sec.table(["beam elements", "max |err| [%]", "median |err| [%]",
                   "exudyn's own error estimate [%]", "modes in band",
                   "ODE2 coordinates", "exudyn time [s]"], crow,
                  caption=f"{check.model}: convergence of exudyn against MSTMM "
                          f"(MSTMM {st.mstmm.elapsed_s:.2f} s; {how}; estimate "
                          "|f_N - f_M| / (((N/M)^2 - 1) f_N), M the previous mesh)")
        plt = _plt()
        fig, ax = plt.subplots(figsize=(6.5, 3.6))
        for i in range(min(n, 12)):
            e = np.abs(rel[:, i]) * 100
            ax.loglog(st.meshes, np.where(e > 0, e, np.nan), "o-", lw=1, ms=3,
                  color=plt.cm.tab20(i % 20),
                      label=f"mode {i + 1}")
        ax.set_xlabel("beam elements per beam")
        ax.set_ylabel("|f_exudyn / f_MSTMM - 1| [%]")
        ax.axhline(0.5, color="k", ls="--", lw=0.8)
        ax.set_title(f"{check.model}: mesh convergence")
        ax.legend(fontsize=6, ncol=3)
        fig.tight_layout()
        sec.figure(fig, f"{check.model}: frequency error against the beam mesh "
                        "(dashed: the 0.5 % target)")


def mac_figure(check):
    """The MAC matrix of MSTMM's modes against exudyn's at the finest mesh, both axes
    numbered from 1 (the modes' numbers in the frequency table and in ``ufcmt modes``);
    None without modes."""
    from crosscheck.modal import mac_matrix
    from matplotlib.ticker import MaxNLocator
    st = check.study
    M = mac_matrix(st.mstmm.shapes, st.finest.shapes)
    if M.size == 0:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(4.6, 4))
    na, nb = M.shape
    im = ax.imshow(M, vmin=0, vmax=1, cmap="viridis", origin="lower",
                   extent=(0.5, nb + 0.5, 0.5, na + 0.5))
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("exudyn mode")
    ax.set_ylabel("MSTMM mode")
    ax.set_title(f"{check.model}: MAC")
    fig.colorbar(im, ax=ax)
    fig.tight_layout()
    return fig


def _mac(sec, check):
    fig = mac_figure(check)
    if fig is None:
        return
    sec.figure(fig, f"{check.model}: MAC matrix, MSTMM against exudyn at the finest mesh "
                    "(modes numbered from 1)")


def _time(sec, check):
    from crosscheck.timeresp import ENGINES
    fw = check.time
    if fw is None:
        return
    if fw.skipped:
        sec.text(f"Time responses not run: {fw.skipped}.")
        return
    plt = _plt()
    styles = {"exudyn": ("-", 2.4), "fmu": ("--", 1.6), "mstmm": (":", 1.6),
              "control": ("-.", 1.0)}
    rows = []
    for case in fw.cases:
        fig, ax = plt.subplots(figsize=(7.5, 3.4))
        for eng, y in fw.y[case.name].items():
            ls, lw = styles[eng]
            ax.plot(case.time, y * 1e6, ls, lw=lw, label=eng)
        ax.axvline(fw.options.window_start, color="grey", lw=0.8)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"{fw.output} [um]")
        ax.set_title(f"{check.model}: {case.name} ({case.input})")
        ax.legend(fontsize=7, loc="upper right")
        fig.tight_layout()
        sec.figure(fig, f"{check.model}: {fw.output} under the {case.name}, four engines "
                        "(grey line: start of the comparison window)")
        for a, b in fw.pairs():
            rows.append([case.name, f"{a} - {b}", 100 * fw.nrms(case.name, a, b)])
        el = fw.elapsed[case.name]
        sec.table(["engine", "wall time [s]"], [[k, v] for k, v in el.items()],
                  caption=f"{check.model}: {case.name}, wall time of each engine")
    pred = getattr(fw, "prediction", None)
    if pred is not None:
        prow = []
        for (n, dt) in sorted(pred.mesh, key=lambda k: pred.cost[k]):
            for c in pred.mesh[(n, dt)]:
                fr, ga, hold = pred.parts(c, n, dt)
                prow.append([n, dt, pred.cost[(n, dt)], c, 100 * fr, 100 * ga, 100 * hold,
                             100 * (fr + ga + hold),
                             "run" if (n, dt) == (pred.beam_elements, pred.dt) else ""])
        sec.table(["exudyn beam elements", "step [s]", "coordinate-steps", "load case",
                   "frequency part [%]", "integrator part [%]", "hold part [%]",
                   "predicted total [%]", ""], prow,
                  caption=f"{check.model}: the step and mesh from predicted differences, "
                          "cheapest first (MSTMM's modal model run with the modes of "
                          "exudyn's mesh and of its integrator; budget "
                          f"{100 * fw.options.prediction_budget:g} %, half the tolerance)" +
                          (f"; {pred.note}" if pred.note else ""))
        rows_pm = [[c.name, 100 * pred.total(c.name),
                    100 * max(fw.nrms(c.name, "exudyn", b) for b in ENGINES[1:])]
                   for c in fw.cases]
        sec.table(["load case", "predicted exudyn vs the others [%]",
                   "measured exudyn vs the others, worst [%]"], rows_pm,
                  caption=f"{check.model}: prediction against measurement (the "
                          "prediction leaves out the mode shapes' change with the mesh)")
    sec.table(["load case", "pair", "normalised RMS difference [%]"], rows,
              caption=f"{check.model}: four-way differences after the first revolution "
                      f"(dt = {fw.options.dt:g} s, {fw.settings['n_modes']} modes up to "
                      f"{fw.options.fmax_modes_hz:g} Hz, exudyn {fw.options.beam_elements} "
                      f"elements per beam)",
              passed=[r[2] <= 2.0 for r in rows])
    sec.pre("\n".join(f"{k}: {v}" for k, v in fw.settings.items()))


def _reduction(sec, check):
    st = check.reduction
    if st is None:
        return
    if st.skipped:
        sec.text(f"Reductions not run: {st.skipped}.")
        return
    plt = _plt()
    fig, axs = plt.subplots(1, 2, figsize=(9, 3.4))
    axs[0].semilogy(np.arange(1, st.hsv.size + 1), st.hsv / np.nanmax(st.hsv), "o-", ms=3)
    axs[0].set_xlabel("index")
    axs[0].set_ylabel("Hankel singular value / largest")
    axs[0].set_title("Hankel singular values (scaled channels)")
    rb = sorted(st.balanced)
    rm = sorted(st.modal)
    axs[1].semilogy(rb, [max(st.balanced[r][1], 1e-12) for r in rb], "o-", ms=3,
                    label="balred vs direct")
    axs[1].semilogy(rb, [max(st.balanced[r][0], 1e-12) for r in rb], "x:", ms=3,
                    label="balred vs full")
    axs[1].semilogy([2 * k for k in rm], [max(st.modal[k][1], 1e-12) for k in rm], "s-",
                    ms=3, label="modal vs direct")
    axs[1].semilogy([2 * k for k in rm], [max(st.modal[k][0], 1e-12) for k in rm], "+:",
                    ms=4, label="modal vs full")
    axs[1].axhline(st.settings["tolerance"], color="k", ls="--", lw=0.8)
    axs[1].set_xlabel("order (states)")
    axs[1].set_ylabel("FRF error [-]")
    axs[1].set_title("FRF error against order, 0-1.5 kHz")
    axs[1].legend(fontsize=7)
    fig.tight_layout()
    sec.figure(fig, f"{check.model}: Hankel singular values and FRF error of the reduced "
                    "models (dashed: the tolerance)")
    # overlays of the direct channels (issue 10: Fz, ag_z -> tip_rel_z, tip_acc_z): the
    # displacement along the force to the force and to the ground input, and the
    # acceleration along it to the force; cross channels are zero by symmetry
    from crosscheck.timeresp import choose_channels
    f_in, g_in, o = choose_channels(check.system)
    if o not in st.outputs:
        o = st.disp_outputs[0] if st.disp_outputs else st.outputs[0]
    d = np.asarray(check.system.output(o).direction, float)
    acc = [x.name for x in check.system.outputs if x.name in st.outputs and
           x.quantity == "acceleration" and abs(abs(np.asarray(x.direction, float) @ d) - 1)
           < 1e-9]
    panels = [(o, i) for i in (f_in, g_in) if i in st.inputs]
    if acc and f_in in st.inputs:
        panels.append((acc[0], f_in))
    panels = panels or [(o, st.inputs[0])]
    fig, axs = plt.subplots(1, len(panels), figsize=(3.3 * len(panels) + 1.5, 3.4),
                            squeeze=False)
    for k, (out, inp) in enumerate(panels):
        i, j = st.outputs.index(out), st.inputs.index(inp)
        ax = axs[0, k]
        f = st.frequency_hz
        ax.semilogy(f, np.abs(st.H_direct[:, i, j]), lw=2.5, label="MSTMM direct")
        ax.semilogy(f, np.abs(st.H_full[:, i, j]), "--", lw=1.5,
                    label=f"full modal ({st.n_states} states)")
        if st.H_balanced is not None:
            ax.semilogy(f, np.abs(st.H_balanced[:, i, j]), ":", lw=1.5,
                        label=f"balred r={st.recommended_balanced}")
        if st.H_modal is not None:
            ax.semilogy(f, np.abs(st.H_modal[:, i, j]), "-.", lw=1,
                        label=f"modal {st.recommended_modes} modes")
        ax.set_xlabel("f [Hz]")
        ax.set_title(f"|{out} / {inp}|", fontsize=9)
        ax.legend(fontsize=6)
    fig.tight_layout()
    sec.figure(fig, f"{check.model}: FRF overlays of the reduced models")
    sec.table(["quantity", "value"], [
        ["full model: modes / states", f"{st.settings['full_modes']} / {st.n_states}"],
        ["full model vs MSTMM direct FRF, displacement outputs", st.full_vs_direct],
        ["full model vs MSTMM direct FRF, all outputs (accelerations)",
         st.full_vs_direct_all],
        ["recommended balanced-truncation order", st.recommended_balanced],
        ["recommended number of modes (modal truncation)", st.recommended_modes],
        ["recommended FMU f_max [Hz]", st.recommended_fmax_hz],
        ["minimal realisation order", st.settings.get("minimal_order")],
        *[[f"time: {k}", v] for k, v in st.timings.items()]],
        caption=f"{check.model}: reductions (tolerance {st.settings['tolerance']:g})")


def build_report(checks, options=None):
    import control
    import exudyn
    import fmpy
    import scipy

    from mstmm.report import Report
    rep = Report("Cross-check of the MSTMM machine model and its FMU",
                 subtitle="MSTMM against exudyn (independent multibody model generated "
                          "from the same model file), the FMU in FMPy and python-control")
    summary = rep.section("Summary")
    rows = [[c.model, sum(v.passed for v in c.verdicts),
             sum(bool(v.skipped) for v in c.verdicts), len(c.verdicts), c.passed,
             c.timings.get("modal_s"), c.timings.get("time_s"), c.timings.get("reduction_s")]
            for c in checks]
    n_pass = sum(r[1] for r in rows)
    n_skip = sum(r[2] for r in rows)
    n_all = sum(r[3] for r in rows)
    wall = sum(sum(v for v in c.timings.values() if v) for c in checks)
    rows.append(["all", n_pass, n_skip, n_all, all(c.passed for c in checks), None, None,
                 None])
    summary.table(["model", "passed", "skipped", "cases", "none failed", "modal [s]",
                   "time resp. [s]", "reductions [s]"], rows,
                  caption=f"verdicts by model (wall times; {wall:.0f} s of analyses in all)",
                  passed=[r[4] for r in rows])
    speed = []
    for c in checks:
        st = c.study
        rel = st.rel_errors()
        ok = [k for k, ex in enumerate(st.exudyn)        # every mode there and within
              if len(ex) == len(st.mstmm) and np.max(np.abs(rel[k]), initial=0.0) <= 0.005]
        if ok:
            k = ok[0]
            speed.append([c.model, st.mstmm.elapsed_s,
                          st.meshes[k] if st.meshes[k] else "no beams",
                          st.exudyn[k].elapsed_s, st.exudyn[k].settings["n_ode2"]])
    summary.table(["model", "MSTMM modes+shapes [s]", "exudyn mesh at 0.5 %",
                   "exudyn eigen [s]", "exudyn ODE2 coordinates"], speed,
                  caption="speed at equal accuracy: the coarsest exudyn mesh within 0.5 % "
                          "of MSTMM on every mode in the band")
    trows = []
    for c in checks:
        fw = c.time
        if fw is None or fw.skipped:
            continue
        el = {e: sum(fw.elapsed[k.name][e] for k in fw.cases) for e in
              ("exudyn", "fmu", "mstmm", "control")}
        worst = max(fw.nrms(k.name, a, b) for k in fw.cases for a, b in fw.pairs())
        trows.append([c.model, fw.options.dt, fw.options.beam_elements,
                      fw.settings.get("n_modes"), el["exudyn"], el["fmu"], el["mstmm"],
                      el["control"], 100 * worst])
    if trows:
        summary.table(["model", "step [s]", "exudyn elements per beam", "modes (FMU etc.)",
                       "exudyn [s]", "FMU [s]", "MSTMM [s]", "control [s]",
                       "worst pair [%]"], trows,
                      caption="time responses: wall time of each engine over the load "
                              "cases at the settings that meet the 2 % tolerance")
    import hashlib
    for c in checks:
        sec = rep.section(f"Model {c.model}")
        digest = hashlib.sha256(Path(c.path).read_bytes()).hexdigest()[:16]
        sec.text(f"File {c.path} (SHA-256 {digest}...). {len(c.study.mstmm)} modes up to "
                 f"{options.fmax_hz if options else 1200:g} Hz.")
        for n in c.notes:
            sec.text(f"Note: {n}")
        _verdicts(sec, c)
        _frequencies(sec, c)
        _mac(sec, c)
        _time(sec, c)
        _reduction(sec, c)
    from crosscheck.exudyn_model import ExudynSettings
    s = ExudynSettings()
    rep.setting("exudyn", exudyn.__version__)
    rep.setting("python-control", control.__version__)
    rep.setting("fmpy", fmpy.__version__)
    rep.setting("scipy", scipy.__version__)
    rep.setting("numpy", np.__version__)
    try:
        import slycot
        rep.setting("slycot (balred)", getattr(slycot, "__version__", "installed"))
    except ImportError:                           # pragma: no cover - balred needs it
        rep.setting("slycot (balred)", "not installed")
    rep.setting("python", platform.python_version())
    if hasattr(__import__("os"), "getloadavg"):
        rep.setting("load average when written (1, 5, 15 min)",
                    ", ".join(f"{x:.1f}" for x in __import__("os").getloadavg()))
    rep.setting("machine", f"{platform.machine()}, {platform.processor() or ''} "
                           f"{__import__('os').cpu_count()} CPUs")
    rep.setting("exudyn nodes", "NodeRigidBodyRxyz (Lie-group nodes avoided: wrong "
                                "linearisation in 1.13)")
    rep.setting("exudyn beam", f"ObjectBeamGeometricallyExact, shear factor "
                               f"{s.shear_factor:g}, bending rotary inertia factor "
                               f"{s.rotary_factor:g}")
    rep.setting("exudyn eigen solver",
                "ComputeODE2Eigenvalues, dense eigh, SVD null-space projection, numerical "
                f"Jacobian with relative step {s.relative_epsilon:g}, "
                + ("central differences (mean of the solutions at +/- the step)"
                   if s.central_differences else "forward differences")
                + "; its error estimated at half and twice the step (numerics case)")
    rep.setting("turned variants (--examples, --turned)",
                "the model turned by 0.7 rad about (1, 2, 3) through its centre "
                "(crosscheck.variants)")
    rep.setting("exudyn time integration", "generalized-alpha (Arnold-Bruls), step and "
                                           "mesh per model from the predicted differences "
                                           "(each model's time-response section)")
    if options is not None:
        rep.setting("modal band [Hz]", options.fmax_hz)
        if options.meshes is None:
            from crosscheck.modal import MESH_CONVERGED, MESH_SEQUENCE, MIN_MESHES
            rep.setting("beam meshes", f"adaptive: {', '.join(map(str, MESH_SEQUENCE))} "
                        f"until exudyn's Richardson estimate <= {100 * MESH_CONVERGED:g} % "
                        f"(at least {MIN_MESHES} meshes); the meshes run are in each "
                        "model's convergence table")
        else:
            rep.setting("beam meshes", ", ".join(map(str, options.meshes)))
    for c in checks:
        if c.time is not None and not c.time.skipped:
            for k, v in c.time.settings.items():
                if k.endswith("solver") or k in ("dt_s", "n_modes", "beta_s"):
                    rep.setting(f"{c.model}: time {k}", v)
    return rep


def write_report(checks, directory, options=None) -> Path:
    """Write ``directory/crosscheck.html`` and return its path."""
    out = Path(directory) / "crosscheck.html"
    return build_report(checks, options).write(out)
