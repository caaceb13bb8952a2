"""Run an input record through the machine: the FMU in FMPy (master) or ``mstmm``.

Both engines hold each input over its step (zero-order hold) and start from rest, and
both return the outputs at ``t_k = k dt`` with the feedthrough of the input held on the
step that ended at ``t_k`` (what a co-simulation master records after ``doStep``; the
library's ``feedthrough="previous"``), so they agree to round-off (docs/fmu.md: 1e-11 of
each channel's peak) and ``tests/scenarios`` checks it on the cutting scenario.

* ``engine="fmu"``: the UFCMT FMU (built by ``fmu_src.build.build_fmu`` with
  ``--tunable 30.k_z``, cached in the output folder when no path is given), stepped by
  FMPy's ``FMU2Slave`` with a fixed communication step; parameters (``hinge30.k_z``,
  ``zeta``) are set in initialisation mode, so the FMU re-solves the eigenproblem for them.
* ``engine="library"``: :func:`mstmm.simulate.simulate` on
  :func:`mstmm.response.modal_state_space` of the bundled model (same modes <= 2000 Hz,
  same static residual) with :func:`mstmm.parameters.set_parameter` for parameters.
"""

from __future__ import annotations

import logging
import sys
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

log = logging.getLogger("scenarios")

__all__ = ["INPUTS", "FMAX_HZ", "TimeResponse", "run", "ensure_fmu", "mode_frequencies",
           "model_file_sha256", "fmu_model_sha256", "file_sha256", "check_fmu_tunables",
           "ufcmt_system", "table3_to_model_mode", "model_to_table3_mode"]

INPUTS = ("Fx", "Fy", "Fz", "ag_x", "ag_y", "ag_z")
FMAX_HZ = 2000.0           # retained modes, as `ufcmt fmu build` (docs/fmu.md)
TUNABLES = ("30.k_z", "44.k_z")   # the holder clamp (improvement), the pads (ambient)
PARAM_FMI = {"30.k_z": "hinge30.k_z", "44.k_z": "hinge44.k_z", "zeta": "zeta"}


@dataclass
class TimeResponse:
    """Sampled outputs of one run.

    Attributes
    ----------
    time : ndarray, shape (n,)  [s]
    y : dict of str -> ndarray, shape (n,)   outputs in SI units (m, m/s, m/s^2)
    engine : str
    params : dict   structural parameters set for the run (SI)
    modes_hz : ndarray   natural frequencies of the run's model [Hz], mode n at [n - 1]
    info : dict
    """

    time: np.ndarray
    y: dict
    engine: str
    params: dict = field(default_factory=dict)
    modes_hz: np.ndarray = None
    info: dict = field(default_factory=dict)


@lru_cache(maxsize=None)
def ufcmt_system():
    from mstmm.modelfile import default_model_path, load_model
    return load_model(default_model_path())


def file_sha256(path) -> str:
    """sha256 (hex) of a file's bytes."""
    import hashlib
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def model_file_sha256() -> str:
    """sha256 of the bundled model file (``mstmm/models/ufcmt.toml``) as it is now."""
    from mstmm.modelfile import default_model_path
    return file_sha256(default_model_path())


def fmu_model_sha256(fmu) -> str:
    """sha256 of the model file an FMU was built from (its ``resources/*.toml``)."""
    import hashlib
    import zipfile
    with zipfile.ZipFile(fmu) as z:
        tomls = [n for n in z.namelist() if n.startswith("resources/") and n.endswith(".toml")
                 and n.count("/") == 1]
        if len(tomls) != 1:
            raise ValueError(f"the FMU {fmu} holds {len(tomls)} model files in resources/, "
                             "expected one (is it a UFCMT FMU built by `ufcmt fmu build`?)")
        return hashlib.sha256(z.read(tomls[0])).hexdigest()


def ufcmt_system_param(path: str) -> float:
    """Value of a structural parameter (``"44.k_z"``) of the bundled model [SI]."""
    from mstmm.parameters import get_parameter
    return get_parameter(ufcmt_system(), path)


def table3_to_model_mode(k: int) -> int:
    """Model mode number of the waviness paper's Table 3 mode ``k`` (1-based): the ``n``
    of the k-th ``[[reference_mode]]`` of the model file (docs/ufcmt_model.md sec. 6)."""
    refs = sorted(ufcmt_system().references["modes"], key=lambda r: r["n"])
    if not 1 <= k <= len(refs):
        raise ValueError(f"Table 3 has modes 1..{len(refs)}, not {k}")
    return int(refs[k - 1]["n"])


def model_to_table3_mode(n: int):
    """Table 3 mode paired with model mode ``n``, or None (an unmeasured model mode)."""
    refs = sorted(ufcmt_system().references["modes"], key=lambda r: r["n"])
    for k, r in enumerate(refs, start=1):
        if int(r["n"]) == n:
            return k
    return None


def _system(params):
    from mstmm.parameters import set_parameter
    s = ufcmt_system()
    for path, value in sorted(params.items()):
        if path == "zeta":                       # the modal damping ratio (FMU: ``zeta``)
            if not 0 <= float(value) < 1:
                raise ValueError(f"zeta must be in [0, 1), got {value!r}")
            s = s.replace(modal_damping=float(value))
        else:
            s = set_parameter(s, path, value)
    return s


@lru_cache(maxsize=8)
def _state_space(params_items):
    from mstmm.response import modal_state_space
    return modal_state_space(_system(dict(params_items)), fmax_hz=FMAX_HZ)


def state_space(params=None):
    """The library's modal state space of the bundled model with ``params`` set."""
    return _state_space(tuple(sorted((params or {}).items())))


def mode_frequencies(params=None) -> np.ndarray:
    """Natural frequencies [Hz] of the model's modes <= 2000 Hz (library), mode n at [n-1]."""
    return state_space(params).omega / (2 * np.pi)


def fmu_tunables(fmu) -> set:
    """Names of the FMU's tunable parameters (``hinge30.k_z``, ``zeta``, ...)."""
    from fmpy import read_model_description
    md = read_model_description(str(fmu))
    return {v.name for v in md.modelVariables if v.causality == "parameter"}


def check_fmu_tunables(fmu, needed=TUNABLES):
    """Refuse (``ValueError``) an FMU that lacks a tunable the scenarios set: ``needed``
    are model paths (``44.k_z``: the ambient scenario's pads, ``30.k_z``: the
    improvement's clamp)."""
    have = fmu_tunables(fmu)
    missing = [f"{PARAM_FMI[p]} ({p})" for p in needed if PARAM_FMI[p] not in have]
    if missing:
        raise ValueError(f"the FMU {fmu} lacks the tunable parameter(s) "
                         f"{', '.join(missing)}; build it with `ufcmt fmu build "
                         + " ".join(f"--tunable {p}" for p in TUNABLES) + "`")


def ensure_fmu(fmu=None, out_dir=None) -> Path:
    """Path of a UFCMT FMU: ``fmu`` if given, else ``out_dir/UFCMT.fmu``, built (about
    5 s, ``ufcmt fmu build --tunable 30.k_z --tunable 44.k_z``) when missing or when it
    was built from another model file than the current one (the sha256 of its
    ``resources/*.toml`` differs from ``mstmm/models/ufcmt.toml``'s): a cached FMU is
    never reused for a changed model. A given ``fmu`` built from another model file is
    refused with the two hashes (``ValueError``)."""
    if fmu is not None:
        p = Path(fmu)
        if not p.is_file():
            raise FileNotFoundError(f"FMU {p} does not exist (build it with "
                                    "`ufcmt fmu build --tunable 30.k_z --tunable 44.k_z`)")
        built, now = fmu_model_sha256(p), model_file_sha256()
        if built != now:
            raise ValueError(f"the FMU {p} was built from another model file (sha256 "
                             f"{built[:16]}) than the current mstmm/models/ufcmt.toml "
                             f"({now[:16]}); rebuild it with `ufcmt fmu build --tunable "
                             "30.k_z --tunable 44.k_z`")
        return p
    p = Path(out_dir or ".") / "UFCMT.fmu"
    if p.is_file() and fmu_model_sha256(p) != model_file_sha256():
        log.info("%s was built from another model file (sha256 %s, now %s): rebuilding", p,
                 fmu_model_sha256(p)[:16], model_file_sha256()[:16])
        p.unlink()
    if not p.is_file():
        from fmu_src.build import build_fmu
        log.info("building %s", p)
        build_fmu(output=p, tunables=list(TUNABLES), fmax_hz=FMAX_HZ, crosscheck=False)
    return p


def run(dt: float, u, outputs, *, engine: str = "fmu", fmu=None, params=None,
        progress: bool = False, desc: str = "simulate") -> TimeResponse:
    """Response of the machine to inputs held over each step, from rest.

    Parameters
    ----------
    dt : float  [s]
        Communication step (library: sample interval).
    u : dict of str -> ndarray, shape (n,)
        Inputs by name (``Fx Fy Fz`` [N], ``ag_x ag_y ag_z`` [m/s^2]); missing ones are 0.
    outputs : sequence of str
        FMU output names (``tip_rel_z``, ``tip_acc_z``, ...).
    engine : {"fmu", "library"}
    fmu : path, optional
        FMU file (required for ``engine="fmu"``; see :func:`ensure_fmu`).
    params : dict, optional
        Structural parameters, e.g. ``{"30.k_z": 1.2e8}`` [SI].
    progress : bool
        tqdm bar on stderr over the FMU steps.

    Returns
    -------
    TimeResponse
    """
    params = dict(params or {})
    n = len(next(iter(u.values())))
    U = np.zeros((n, len(INPUTS)))
    for name, v in u.items():
        if name not in INPUTS:
            raise ValueError(f"unknown input {name!r}; inputs are {', '.join(INPUTS)}")
        U[:, INPUTS.index(name)] = np.asarray(v, float)
    t = np.arange(n) * dt
    if engine == "library":
        from mstmm.simulate import simulate
        ss = state_space(params)
        res = simulate(ss, dt, U, outputs=list(outputs), feedthrough="previous")
        y = {o: res.y[:, i].copy() for i, o in enumerate(outputs)}
        return TimeResponse(t, y, "library", params, ss.omega / (2 * np.pi),
                            {"method": "mstmm.simulate (exact ZOH, modal pairs)", "dt": dt,
                             "fmax_hz": FMAX_HZ})
    if engine != "fmu":
        raise ValueError(f"engine must be 'fmu' or 'library', got {engine!r}")
    if fmu is None:
        raise ValueError("engine='fmu' needs the FMU path (scenarios.engine.ensure_fmu)")
    return _run_fmu(Path(fmu), dt, t, U, list(outputs), params, progress, desc)


@lru_cache(maxsize=4)
def _unzipped(fmu: str, mtime: float):
    from fmpy import extract, read_model_description
    d = extract(fmu)
    return d, read_model_description(d)


def _run_fmu(fmu, dt, t, U, outputs, params, progress, desc):
    # the FMU's Python slave imports ``mstmm`` and ``fmu_src`` by name: importing this
    # project's copies first keeps the FMU's temporary copies out of this process
    # (docs/fmu.md, "Host requirements")
    import fmu_src  # noqa: F401  (kept in sys.modules for the FMU's slave)
    import mstmm  # noqa: F401
    from fmpy.fmi2 import FMU2Slave
    from tqdm import tqdm
    unzip, md = _unzipped(str(fmu.resolve()), fmu.stat().st_mtime)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    missing = [p for p in params if PARAM_FMI.get(p, p) not in vr]
    if missing:
        raise ValueError(f"the FMU {fmu} has no parameter for {missing} (build it with "
                         "`ufcmt fmu build --tunable 30.k_z --tunable 44.k_z`)")
    in_vr = [vr[n] for n in INPUTS]
    out_vr = [vr[o] for o in outputs]
    n_modes_vr = vr.get("n_modes")
    # the FMU's Python slave puts its resources/ folder (its own copy of mstmm) on
    # sys.path; restored afterwards, so that processes started later from this one (Dask
    # workers, multiprocessing) import this project's mstmm, not that partial copy
    saved_path = list(sys.path)
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="scenario")
    slave.instantiate()
    try:
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        for p, v in params.items():
            slave.setReal([vr[PARAM_FMI.get(p, p)]], [float(v)])
        slave.exitInitializationMode()
        n_modes = int(slave.getInteger([n_modes_vr])[0]) if n_modes_vr is not None else 0
        modes = np.array(slave.getReal([vr[f"f_mode_{k}"] for k in range(1, n_modes + 1)]))
        Y = np.empty((len(t), len(outputs)))
        Y[0] = slave.getReal(out_vr)
        bar = tqdm(total=len(t) - 1, desc=desc, file=sys.stderr, disable=not progress,
                   unit="step", mininterval=0.5, dynamic_ncols=True)
        for k in range(len(t) - 1):
            slave.setReal(in_vr, U[k].tolist())
            slave.doStep(currentCommunicationPoint=t[k], communicationStepSize=dt)
            Y[k + 1] = slave.getReal(out_vr)
            bar.update(1)
        bar.close()
        slave.terminate()
    finally:
        slave.freeInstance()
        sys.path[:] = saved_path
    y = {o: Y[:, i].copy() for i, o in enumerate(outputs)}
    return TimeResponse(t, y, "fmu", params, modes,
                        {"method": "FMU2Slave (FMPy) fixed-step co-simulation",
                         "fmu": str(fmu), "dt": dt})


def pyplot(show_plot: bool):
    """matplotlib.pyplot, on the Agg backend unless a window is wanted."""
    import matplotlib
    if not show_plot:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def finish_figure(fig, path=None, show_plot: bool = False):
    """Lay out ``fig``, write it to ``path`` (PNG, 110 dpi) if given, then show or close
    it; returns the figure (the scenarios' ``plot`` methods end with this)."""
    plt = pyplot(show_plot)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
    if show_plot:
        plt.show()
    else:
        plt.close(fig)
    return fig

