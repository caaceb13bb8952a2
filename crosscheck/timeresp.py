"""Time responses four ways: exudyn generalised-alpha, the FMU in FMPy, MSTMM modal
superposition (``mstmm.simulate``) and python-control ``forced_response``.

Two load cases, each run on its own so that an error in one cannot hide behind the
other: a cutting-force pulse train at 280 rpm on the tool tip (half-sine pulses, one per
revolution of the fly cutter) and a band-limited ground-acceleration record at the
foundation.  The output is the tool tip's displacement relative to the workpiece.

Damping must be the same in all four engines.  exudyn has no modal damping, so the
model's damping is replaced by stiffness-proportional (Rayleigh ``beta``) damping,
which every engine represents exactly: hinges get ``beta k`` (their own dampers are
removed), beams ``beta`` times their stiffness, and MSTMM's modal ratio is
``beta omega / 2`` (``mstmm.System.stiffness_proportional``).  ``beta`` gives the
model's modal damping ratio at a reference frequency (the median MSTMM mode of the band).

The true input is the piecewise-linear interpolation of samples on the step grid:
exudyn's load user functions evaluate it at any time, python-control's
``forced_response`` integrates it exactly (first-order hold), and the two engines that
hold an input over a step (MSTMM's exact zero-order-hold recursion and the FMU under
FMPy, which sets no input derivatives) are given the input's mean over the step,
``(u_k + u_{k+1}) / 2``, so that all four see the same signal to second order.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from mstmm.elements import Hinge

__all__ = ["TimeOptions", "LoadCase", "FourWay", "four_way", "time_verdicts",
           "choose_channels", "rayleigh_system", "ENGINES"]

ENGINES = ("exudyn", "fmu", "mstmm", "control")


@dataclass(frozen=True)
class TimeOptions:
    """Settings of the time responses (recorded with the results).

    Parameters
    ----------
    duration : float  [s]
    dt : float  [s]
        Step of every engine (exudyn's generalised-alpha step, the FMU's communication
        step, the sample interval of MSTMM and python-control).
    rpm : float  [1/min]
        Spindle speed: one cutting pulse per revolution (fly cutting, one tool).
    pulse_width : float  [s]
        Duration of the half-sine cutting pulse.
    force_amplitude : float  [N]
    ground_rms : float  [m/s^2]
        RMS of the ground-acceleration record.
    ground_band : tuple of float  [Hz]
        Pass band of the record (4th-order Butterworth of white noise, fixed seed).
    seed : int
    fmax_modes_hz : float  [Hz]
        Modes kept by the FMU, MSTMM and python-control (the FMU's build cut-off).
    beam_elements : int, optional
        Beam mesh of the exudyn model.  Default: the coarsest of ``meshes`` whose
        frequency errors against MSTMM (exudyn's eigen solution) keep the phase that
        each lightly damped mode accumulates while it rings, ``2 pi f delta`` times
        ``min(duration, 1 / (zeta omega))``, below ``phase_tolerance`` [rad]: a beam
        mesh that is good to 0.5 % in frequency is not good enough for a 0.5 s record
        of a mode with 0.1 % damping (the 1 m cantilever's 100 Hz mode at 32 elements
        per beam is 0.23 % off and drifts by 0.7 rad).
    spectral_radius : float
        Generalised-alpha spectral radius at infinity (numerical damping of the
        discretisation's highest modes).
    transient : float  [s]
        Start of the comparison window (one revolution: the first pulse and the start
        of the record are left out).
    zeta : float, optional
        Modal damping ratio at the reference frequency (default: the model's, or 0.02).
    newton_tolerance : float  [m, rad]
        exudyn Newton tolerance on the coordinate increment (residualMode 1).
    """

    duration: float = 0.5
    dt: float = 2e-5
    rpm: float = 280.0
    pulse_width: float = 3e-3
    force_amplitude: float = 100.0
    ground_rms: float = 0.01
    ground_band: tuple = (10.0, 500.0)
    seed: int = 10
    fmax_modes_hz: float = 2000.0
    beam_elements: Optional[int] = None
    meshes: tuple = (4, 8, 16, 32, 64, 128)
    phase_tolerance: float = 0.1
    spectral_radius: float = 0.9
    transient: Optional[float] = None
    zeta: Optional[float] = None
    newton_tolerance: float = 1e-13

    def __post_init__(self):
        for name in ("duration", "dt", "rpm", "pulse_width", "fmax_modes_hz"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.dt * 100 > self.duration:
            raise ValueError(f"dt {self.dt} s is too long for duration {self.duration} s")
        if not 0 <= self.spectral_radius <= 1:
            raise ValueError(f"spectral_radius must be in [0, 1], got {self.spectral_radius}")
        lo, hi = self.ground_band
        if not 0 < lo < hi < 0.5 / self.dt:
            raise ValueError(f"ground_band must satisfy 0 < lo < hi < Nyquist, got "
                             f"{self.ground_band}")

    @property
    def window_start(self) -> float:
        return self.transient if self.transient is not None else min(60.0 / self.rpm,
                                                                   0.4 * self.duration)


@dataclass(frozen=True)
class LoadCase:
    """One input channel with its sampled signal on the step grid."""

    name: str             # "cutting force" / "ground acceleration"
    input: str            # channel name
    time: np.ndarray      # [s]
    u: np.ndarray         # [N] or [m/s^2]


@dataclass
class FourWay:
    """Responses of the four engines for each load case.

    ``y[case][engine]`` is the output on ``time`` [m]; ``elapsed[case][engine]`` [s].
    """

    model: str
    output: str = ""
    cases: list = field(default_factory=list)
    y: dict = field(default_factory=dict)
    elapsed: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)
    options: Optional[TimeOptions] = None
    skipped: str = ""

    def nrms(self, case: str, a: str, b: str) -> float:
        """RMS of ``y_a - y_b`` over the window, over the larger RMS of the two."""
        t = next(c.time for c in self.cases if c.name == case)
        w = t >= self.options.window_start
        ya, yb = self.y[case][a][w], self.y[case][b][w]
        den = max(np.sqrt(np.mean(ya ** 2)), np.sqrt(np.mean(yb ** 2)))
        return float(np.sqrt(np.mean((ya - yb) ** 2)) / den) if den > 0 else 0.0

    def pairs(self):
        return [(a, b) for i, a in enumerate(ENGINES) for b in ENGINES[i + 1:]]


# ---------------------------------------------------------------------- channels, model
def choose_channels(system):
    """(force input, base input, output) names: ``Fz``, ``ag_z``, ``tip_rel_z`` where the
    model has them, else its first force, first base acceleration and first relative
    (else absolute) displacement output.  None where the model has no such channel."""
    def pick(items, pref, ok):
        names = [i.name for i in items if ok(i)]
        return pref if pref in names else (names[0] if names else None)
    f = pick(system.inputs, "Fz", lambda i: i.kind == "force")
    g = pick(system.inputs, "ag_z", lambda i: i.kind == "base_acceleration")
    outs = [o for o in system.outputs if o.quantity == "displacement"]
    rel = [o for o in outs if o.relative_to]
    o = pick(rel or outs, "tip_rel_z", lambda o: True)
    return f, g, o


def rayleigh_system(system, beta: float):
    """The model with its damping replaced by stiffness-proportional ``beta`` [s]:
    hinge dampers removed, ``modal_damping`` 0, ``stiffness_proportional`` ``beta``."""
    els = tuple(dataclasses.replace(e, c=np.zeros(3), cr=np.zeros(3))
                if isinstance(e, Hinge) else e for e in system.elements)
    return system.replace(elements=els, modal_damping=0.0, stiffness_proportional=beta)


def signals(options: TimeOptions, force_input, base_input) -> list:
    from scipy.signal import butter, sosfilt
    t = np.arange(int(round(options.duration / options.dt)) + 1) * options.dt
    cases = []
    if force_input:
        T = 60.0 / options.rpm
        start = 0.01
        phase = np.mod(t - start, T)
        on = (t >= start) & (phase < options.pulse_width)
        u = np.where(on, options.force_amplitude * np.sin(np.pi * phase / options.pulse_width),
                     0.0)
        cases.append(LoadCase("cutting force", force_input, t, u))
    if base_input:
        rng = np.random.default_rng(options.seed)
        sos = butter(4, options.ground_band, btype="bandpass", fs=1.0 / options.dt,
                     output="sos")
        u = sosfilt(sos, rng.standard_normal(t.size))
        u *= options.ground_rms / np.sqrt(np.mean(u ** 2))
        cases.append(LoadCase("ground acceleration", base_input, t, u))
    return cases


# ---------------------------------------------------------------------- the engines
def run_exudyn(system, case: LoadCase, output, options: TimeOptions, beta: float):
    """exudyn generalised-alpha from rest; returns the output on ``case.time`` [m]."""
    import exudyn as exu
    import exudyn.itemInterface as eii

    from crosscheck.exudyn_model import ExudynSettings, build_exudyn_model
    from mstmm.elements import RigidBody

    model = build_exudyn_model(system, ExudynSettings(
        beam_elements=options.beam_elements, damping="rayleigh", beta=beta),
        assemble=False)
    mbs = model.mbs
    inp = system.input(case.input)
    t_grid, u_grid = case.time, case.u

    def value(t):
        return float(np.interp(t, t_grid, u_grid))

    if inp.kind == "force":
        p = system.point(inp.point)
        body = system.element(p.body)
        m = mbs.AddMarker(eii.MarkerBodyPosition(bodyNumber=model.body_items[p.body],
                                                 localPosition=list(p.at - body.cm)))
        d = np.array(inp.direction, float)
        mbs.AddLoad(eii.LoadForceVector(
            markerNumber=m, loadVector=list(d),
            loadVectorUserFunction=lambda mbs_, t, load: list(value(t) * d)))
    else:
        # relative coordinates: every mass carries -m a_g d (the ground held still)
        d = np.array(inp.direction, float)
        for eid, obj in model.body_items.items():
            if system.element(eid).mass == 0:
                continue
            m = mbs.AddMarker(eii.MarkerBodyMass(bodyNumber=obj))
            mbs.AddLoad(eii.LoadMassProportional(
                markerNumber=m, loadVector=list(-d),
                loadVectorUserFunction=lambda mbs_, t, load: list(-value(t) * d)))
        for bid, nodes in model.beam_nodes.items():
            b = system.element(bid)
            # consistent load of a uniform body force on linear elements: the
            # element mass split half to each node
            for k, (s, node) in enumerate(nodes):
                share = (0.5 if k in (0, len(nodes) - 1) else 1.0) * b.mass / (len(nodes) - 1)
                if share == 0:
                    continue
                mk = mbs.AddMarker(eii.MarkerNodePosition(nodeNumber=node))
                mbs.AddLoad(eii.LoadForceVector(
                    markerNumber=mk, loadVector=list(-share * d),
                    loadVectorUserFunction=lambda mbs_, t, load, share=share:
                        list(-share * value(t) * d)))

    out = system.output(output)
    sensors = []
    for pname, sign in ((out.point, 1.0), (out.relative_to, -1.0)):
        if pname is None:
            continue
        p = system.point(pname)
        el = system.element(p.body)
        if isinstance(el, RigidBody):
            s = mbs.AddSensor(eii.SensorBody(
                bodyNumber=model.body_items[p.body], localPosition=list(p.at - el.cm),
                outputVariableType=exu.OutputVariableType.Displacement, storeInternal=True))
            sensors.append((s, sign))
        else:
            nodes = model.beam_nodes[p.body]
            ss = np.array([n[0] for n in nodes])
            sp = float((p.at - el.start) @ el.frame[:, 0])
            k = int(np.clip(np.searchsorted(ss, sp) - 1, 0, len(ss) - 2))
            w = (sp - ss[k]) / (ss[k + 1] - ss[k])
            for node, wk in ((nodes[k][1], 1 - w), (nodes[k + 1][1], w)):
                s = mbs.AddSensor(eii.SensorNode(
                    nodeNumber=node, outputVariableType=exu.OutputVariableType.Displacement,
                    storeInternal=True))
                sensors.append((s, sign * wk))
    mbs.Assemble()
    model.n_ode2 = mbs.systemData.ODE2Size()
    model.add_rayleigh_damping(beta)
    sim = exu.SimulationSettings()
    ti = sim.timeIntegration
    ti.numberOfSteps = len(t_grid) - 1
    ti.endTime = float(t_grid[-1])
    ti.generalizedAlpha.spectralRadius = options.spectral_radius
    # from rest the initial accelerations are 0; solving M a = f would need a regular
    # mass matrix, which a massless flake does not have
    ti.generalizedAlpha.computeInitialAccelerations = False
    ti.verboseMode = int(__import__("os").environ.get("CC_VERBOSE", "0"))
    ti.newton.useModifiedNewton = True
    # the motion is tiny (um) and the stiffnesses large (up to 3e11 N/m): the residual's
    # round-off exceeds any absolute force tolerance, so Newton converges on the
    # coordinate increment instead (exudyn residualMode 1, both tolerances equal)
    ti.newton.residualMode = 1
    ti.newton.relativeTolerance = options.newton_tolerance
    ti.newton.absoluteTolerance = options.newton_tolerance
    sim.solutionSettings.writeSolutionToFile = False
    sim.solutionSettings.sensorsWritePeriod = options.dt
    sim.displayComputationTime = False
    sim.displayStatistics = False
    t0 = time.perf_counter()
    mbs.SolveDynamic(sim, solverType=exu.DynamicSolverType.GeneralizedAlpha)
    elapsed = time.perf_counter() - t0
    y = np.zeros(len(t_grid))
    dvec = np.array(out.direction, float)
    for s, wk in sensors:
        data = mbs.GetSensorStoredData(s)
        y += wk * np.interp(t_grid, data[:, 0], data[:, 1:4] @ dvec)
    return y, elapsed, {"n_ode2": mbs.systemData.ODE2Size(),
                        "n_constraints": mbs.systemData.AEsize()}


def _held(u):
    """Mean of the piecewise-linear input over each step: what a hold must be given."""
    return np.concatenate([(u[:-1] + u[1:]) / 2, u[-1:]])


def run_mstmm(ss, case: LoadCase, output, options):
    from mstmm.simulate import simulate
    j = ss.inputs.index(case.input)
    u = np.zeros((case.time.size, len(ss.inputs)))
    u[:, j] = _held(case.u)
    t0 = time.perf_counter()
    res = simulate(ss, options.dt, u, outputs=[output])
    return res.y[:, 0], time.perf_counter() - t0


def run_control(ss, case: LoadCase, output, options):
    import control as ct
    i, j = ss.outputs.index(output), ss.inputs.index(case.input)
    sys_ = ct.ss(ss.A, ss.B[:, [j]], ss.C[[i], :], ss.D[[i]][:, [j]])
    t0 = time.perf_counter()
    r = ct.forced_response(sys_, T=case.time, U=case.u)
    return np.asarray(r.outputs).reshape(-1), time.perf_counter() - t0


def run_fmu(fmu_path, case: LoadCase, output, options, inputs):
    from fmpy import simulate_fmu
    dtype = [("time", np.float64)] + [(n, np.float64) for n in inputs]
    sig = np.zeros(case.time.size, dtype=dtype)
    sig["time"] = case.time
    sig[case.input] = _held(case.u)
    t0 = time.perf_counter()
    res = simulate_fmu(str(fmu_path), start_time=0.0, stop_time=float(case.time[-1]),
                       step_size=options.dt, output_interval=options.dt, input=sig,
                       output=[output])
    elapsed = time.perf_counter() - t0
    return np.interp(case.time, res["time"], res[output]), elapsed


def four_way(system, path=None, options: Optional[TimeOptions] = None,
             fmu_dir=None) -> FourWay:
    """The four engines on the cutting-force and ground-acceleration cases.

    Parameters
    ----------
    system : mstmm.System
    path : path, optional
        The model file (for the result's label only).
    options : TimeOptions, optional
    fmu_dir : path, optional
        Where to write the damped model file and its FMU (default: a temporary folder).
    """
    from fmu_src.build import build_fmu
    from mstmm.eigen import natural_frequencies
    from mstmm.modelfile import dump_model
    from mstmm.response import modal_state_space

    options = options or TimeOptions()
    name = Path(path).stem if path else system.name
    res = FourWay(name, options=options)
    f_in, g_in, out = choose_channels(system)
    if out is None or not (f_in or g_in):
        res.skipped = "the model has no displacement output or no force/base input"
        return res
    if g_in and not system.output(out).relative_to:
        g_in = None      # an absolute output under ground motion needs the ground's own
    if system.topology.boundaries[0].kind != "root_fixed":
        res.skipped = "free-floating model: no static residual, rigid-body drift"
        return res
    res.output = out
    modal = natural_frequencies(system, fmax_hz=options.fmax_modes_hz)
    f = modal.frequencies_hz
    zeta = options.zeta if options.zeta is not None else (system.modal_damping or 0.02)
    f_ref = float(np.median(f[f <= 1200.0])) if np.any(f <= 1200.0) else float(f[0])
    beta = 2 * zeta / (2 * np.pi * f_ref)
    damped = rayleigh_system(system, beta)
    mesh, phase = _choose_mesh(system, modal, beta, options)
    options = dataclasses.replace(options, beam_elements=mesh)
    res.options = options
    ins = [i for i in (f_in, g_in) if i]
    t0 = time.perf_counter()
    ss = modal_state_space(damped, ins, [out], fmax_hz=options.fmax_modes_hz)
    t_ss = time.perf_counter() - t0
    tmp = Path(fmu_dir) if fmu_dir else Path(tempfile.mkdtemp(prefix="crosscheck_fmu_"))
    tmp.mkdir(parents=True, exist_ok=True)
    model_file = dump_model(damped, tmp / f"{name}_rayleigh.toml",
                            header=f"crosscheck: {name} with Rayleigh beta = {beta:.6g} s")
    t0 = time.perf_counter()
    built = build_fmu(model_file, tmp / f"{name}_rayleigh.fmu", fmax_hz=options.fmax_modes_hz,
                      crosscheck=False)
    t_build = time.perf_counter() - t0
    all_inputs = [i.name for i in damped.inputs]
    res.settings = {"beta_s": beta, "zeta_at_f_ref": zeta, "f_ref_hz": f_ref,
                    "dt_s": options.dt, "duration_s": options.duration,
                    "window_start_s": options.window_start,
                    "n_modes": int(ss.omega.size), "fmax_modes_hz": options.fmax_modes_hz,
                    "fmu_n_modes": built.n_modes, "exudyn_beam_elements":
                    options.beam_elements, "exudyn_solver": "generalized-alpha "
                    f"(spectral radius {options.spectral_radius}, modified Newton)",
                    "mstmm_solver": "mstmm.simulate (exact ZOH recursion, step-mean input)",
                    "control_solver": "control.forced_response (exact, linear input)",
                    "fmu_solver": "FMPy simulate_fmu (exact ZOH step, step-mean input)",
                    "state_space_s": t_ss, "fmu_build_s": t_build,
                    "exudyn_mesh_phase_rad": phase}
    for case in signals(options, f_in, g_in):
        res.cases.append(case)
        y, el = {}, {}
        y["exudyn"], el["exudyn"], info = run_exudyn(damped, case, out, options, beta)
        res.settings["exudyn_n_ode2"] = info["n_ode2"]
        y["fmu"], el["fmu"] = run_fmu(built.fmu, case, out, options, all_inputs)
        y["mstmm"], el["mstmm"] = run_mstmm(ss, case, out, options)
        y["control"], el["control"] = run_control(ss, case, out, options)
        res.y[case.name], res.elapsed[case.name] = y, el
    return res


def _choose_mesh(system, modal, beta, options: TimeOptions):
    """(beam elements, worst accumulated phase [rad]) for the exudyn time run."""
    from mstmm.elements import Beam

    from crosscheck.exudyn_model import ExudynSettings
    from crosscheck.modal import exudyn_modes
    if options.beam_elements is not None:
        return int(options.beam_elements), float("nan")
    if not any(isinstance(b, Beam) for b in system.bodies):
        return 1, 0.0
    f = modal.frequencies_hz
    f = f[f <= 1200.0]
    w = 2 * np.pi * f
    ring = np.minimum(options.duration, 1.0 / np.maximum(beta * w / 2 * w, 1e-300))
    phase = np.inf
    for n in options.meshes:
        ex = exudyn_modes(system, 1200.0 * 1.1, ExudynSettings(beam_elements=n),
                          modal.rigid_body_modes)
        k = min(len(ex), f.size)
        delta = np.abs(ex.frequencies_hz[:k] / f[:k] - 1)
        phase = float(np.max(w[:k] * delta * ring[:k])) if k else 0.0
        if phase <= options.phase_tolerance:
            return n, phase
    return options.meshes[-1], phase


# ---------------------------------------------------------------------- verdicts
def time_verdicts(model: str, fw: FourWay) -> list:
    from crosscheck.compare import CASES, verdict
    out = []
    if fw.skipped:
        return out
    for case in fw.cases:
        key = "time_force" if case.name == "cutting force" else "time_ground"
        for a, b in fw.pairs():
            c = dataclasses.replace(CASES[key], engine=f"{a}-{b}")
            ya, yb = fw.y[case.name][a], fw.y[case.name][b]
            w = case.time >= fw.options.window_start
            ab = float(np.max(np.abs(ya[w] - yb[w])))
            v = fw.nrms(case.name, a, b)
            out.append(verdict(c, model, v, max_abs_error=ab,
                               max_rel_error=ab / max(np.max(np.abs(yb[w])), 1e-300),
                               details={"output": fw.output, "input": case.input,
                                        **fw.settings,
                                        "elapsed_s": fw.elapsed[case.name]}))
    return out
