"""Time simulation of the miner under its cutter loads, batched over parameter cases.

The wheel angle is prescribed, ``phi = Omega t`` (the hydraulic motor as a speed source,
thesis 5.2: "rotates mainly around 12 rpm"): the six other coordinates obey the first six
rows of ``M u' = F`` (eq. 7) with ``phi'' = 0``, and the seventh row gives the motor torque.
The integrator is the classical fixed-step Runge-Kutta method (RK4) applied to the whole
batch at once, so that one numpy evaluation serves every case of a study; the step is a
model-file setting (2 ms: ``omega dt <= 0.6`` for the stiffest mode with the cutting
contact, the step-halving check is in tests/miner/test_simulate_study.py).

References
----------
Thesis (TRITA SCI-GRU 2020:272), section 6.4 eq. (6)-(7), 7.1 (initial conditions).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .loads import CutterLayout, CutterModel, reference_layout
from .model import P_NAMES, generated_model
from .params import MinerParams, base_vector, q_operating

#: recorded load channels (thesis 6.3, 7.2)
CHANNELS = ("Fx", "Fy", "Fz", "Mx", "My", "Mz", "Mswing", "Mtilt")
CHANNEL_UNITS = {"Fx": "N", "Fy": "N", "Fz": "N", "Mx": "N m", "My": "N m", "Mz": "N m",
                 "Mswing": "N m", "Mtilt": "N m"}
_IDX = {n: i for i, n in enumerate(P_NAMES)}
_REST = ("z0", "e0", "theta0", "zp0", "thetap0", "tw0")
_SPRING = ("k1", "ke", "k2", "k4", "k4p", "kt")        # in Q_NAMES order


@dataclass(frozen=True)
class Prepared:
    """A case ready to integrate: its parameter vector and cutter model.

    Attributes
    ----------
    p : ndarray, shape (n_p,)  parameters in :data:`miner.model.P_NAMES` order, with the
        dampings and the spring rest positions that make the operating point the static
        equilibrium under gravity and the mean cutting load
    q_op : ndarray, shape (7,)  [m, rad]
    layout : CutterLayout
    """

    p: np.ndarray
    q_op: np.ndarray
    layout: CutterLayout
    par: MinerParams


def operating_frames(par: MinerParams):
    """Wheel centre (3,) [m] and carrier DCM (3, 3) at the operating point."""
    g = generated_model()
    q = q_operating(par)[None]
    p = base_vector(par)[None]
    z = np.zeros((1, 7))
    return g.wheel_centre(q, z, p, z)[0], g.wheel_dcm(q, z, p, z)[0]


def damping_values(par: MinerParams, p: np.ndarray | None = None) -> dict:
    """The case's dampings [N s/m, N m s/rad]: the reference machine's (10 % of critical
    per uncoupled coordinate with the model file's stiffnesses, fixed when the
    parameters are loaded) times the study-2 scale; a stiffness change does not move
    them (:attr:`miner.params.MinerParams.dampings`)."""
    return par.damping()


def prepare(par: MinerParams, layout: CutterLayout | None = None, *, preload: bool = True) -> Prepared:
    """Parameter vector of a case: dampings and rest positions.

    With ``preload`` the spring rest positions balance gravity and the cutting load
    averaged over one wheel revolution at the operating point, so that the machine cuts
    about the thesis's initial conditions; without it only gravity is balanced (the
    equilibrium of the modal analysis, thesis 6.6).
    """
    g = generated_model()
    layout = layout if layout is not None else reference_layout(par)
    q_op = q_operating(par)
    p = base_vector(par)
    for c, v in damping_values(par, p).items():
        p[_IDX[c]] = v
    for r, qi in zip(_REST, q_op[:6]):
        p[_IDX[r]] = qi
    loads = np.zeros((1, 7))
    if preload:
        centre, dcm_T = operating_frames(par)
        cm = CutterModel(par, layout, centre, dcm_T)
        phis = np.linspace(0, 2 * np.pi, 720, endpoint=False)
        qq = np.repeat(q_op[None], len(phis), 0)
        qq[:, 6] = phis
        z = np.zeros((len(phis), 7))
        pp = np.repeat(p[None], len(phis), 0)
        wl = cm(phis, g.wheel_centre(qq, z, pp, z), g.wheel_dcm(qq, z, pp, z))
        loads[0, :3] = wl.force.mean(0)
        loads[0, 3:6] = wl.moment.mean(0)
    u = np.zeros((1, 7))
    u[0, 6] = par.omega
    f = g.forcing(q_op[None], u, p[None], loads)[0]
    for j, (r, k) in enumerate(zip(_REST, _SPRING)):
        p[_IDX[r]] = q_op[j] - f[j] / par.values[k]
    return Prepared(p, q_op, layout, par)


@dataclass
class Timing:
    """Where the integration time goes [s]."""

    model: float = 0.0       # mass matrix, forcing and kinematics (generated code)
    contact: float = 0.0     # cutter penetrations and CSM forces
    solve: float = 0.0       # the batched 6x6 solves
    integrator: float = 0.0  # RK4 bookkeeping and recording (total minus the above)
    total: float = 0.0
    steps: int = 0
    rhs_calls: int = 0


@dataclass(frozen=True)
class SimulationResult:
    """Load histories of a batch of cases.

    Attributes
    ----------
    t : ndarray, shape (nt,)  [s]  (transient dropped)
    loads : ndarray, shape (B, nt, 8)  channels :data:`CHANNELS` [N, N m]
    q : ndarray, shape (B, nt, 7)  [m, rad]
    penetration_cutter0 : ndarray, shape (B, nt)  [m]  of the first cutter (thesis Fig. 12a)
    timing : Timing
    """

    t: np.ndarray
    loads: np.ndarray
    q: np.ndarray
    penetration_cutter0: np.ndarray
    timing: Timing = field(default_factory=Timing)

    def channel(self, name: str) -> np.ndarray:
        """History of one channel, shape (B, nt)."""
        return self.loads[..., CHANNELS.index(name)]


def simulate(cases: list[Prepared], *, t_end: float | None = None, t_drop: float | None = None,
             dt: float | None = None, record_q: bool = True, progress=None) -> SimulationResult:
    """Integrate a batch of prepared cases (same cutter layout) with RK4.

    Parameters
    ----------
    cases : list of Prepared
    t_end, t_drop, dt : float  [s]  default: the first case's model-file settings
    progress : callable(fraction), optional

    Returns
    -------
    SimulationResult
    """
    g = generated_model()
    par = cases[0].par
    layout = cases[0].layout
    if any(c.layout is not layout and c.layout.name != layout.name for c in cases):
        raise ValueError("simulate: every case of a batch needs the same cutter layout")
    t_end = par.t_end if t_end is None else t_end
    t_drop = par.t_drop if t_drop is None else t_drop
    dt = par.dt if dt is None else dt
    B = len(cases)
    P = np.stack([c.p for c in cases])
    q_op = np.stack([c.q_op for c in cases])
    omega = np.array([c.par.omega for c in cases])
    z7 = np.zeros((B, 7))
    centre_op = g.wheel_centre(q_op, z7, P, z7)
    dcm_T = g.wheel_dcm(q_op * np.r_[np.ones(6), 0.0], z7, P, z7)
    cm = CutterModel(par, layout, centre_op, dcm_T)
    tm = Timing()
    # numpy code: column-major inputs (it reads q[..., i], p[..., i] column by column,
    # ~12 % faster per call at B = 365); compiled code: one case per row
    order = "C" if g.backend == "c" else "F"
    P = np.asarray(P, order=order)
    loads7 = np.zeros((B, 7), order=order)
    ik = [_IDX[n] for n in ("k2", "c2", "theta0", "ke", "ce", "e0")]

    # one state buffer (q, u), filled in place by every call; the compiled functions are
    # bound to these buffers once
    q = np.empty((B, 7), order=order); u = np.empty((B, 7), order=order)
    if g.backend == "c":
        kin_f = g.kinematics.bound(q, u, P, loads7)
        dyn_f = g.dynamics6.bound(q, u, P, loads7)
    else:
        def kin_f():
            return g.kinematics(q, u, P, loads7)

        def dyn_f():
            return g.dynamics6(q, u, P, loads7)

    def rhs(t, y):
        c0 = time.perf_counter()
        q[:, :6] = y[:, :6]; q[:, 6] = omega * t
        u[:, :6] = y[:, 6:]; u[:, 6] = omega
        kin = kin_f()
        centre, dcm = kin[:, :3], kin[:, 3:].reshape(B, 3, 3)
        c1 = time.perf_counter()
        wl = cm(q[:, 6], centre, dcm)
        c2 = time.perf_counter()
        loads7[:, :3] = wl.force; loads7[:, 3:6] = wl.moment
        dyn = dyn_f()
        c3 = time.perf_counter()
        acc = np.linalg.solve(dyn[:, :36].reshape(B, 6, 6), dyn[:, 36:, None])[..., 0]
        c4 = time.perf_counter()
        tm.model += (c1 - c0) + (c3 - c2); tm.contact += c2 - c1; tm.solve += c4 - c3
        tm.rhs_calls += 1
        return np.concatenate([y[:, 6:], acc], axis=1), wl, q, u

    n = int(round(t_end / dt))
    k0 = int(round(t_drop / dt))
    nt = n - k0 + 1
    rec = np.empty((B, nt, len(CHANNELS)), dtype=np.float32)   # 7 digits: ample for DELs
    rq = np.empty((B, nt, 7)) if record_q else np.empty((B, 0, 7))
    pen0 = np.empty((B, nt))
    y = np.zeros((B, 12))
    y[:, :6] = q_op[:, :6]
    # BLAS on one thread: the products here are tiny (24 x 12 @ 12 x 32), and OpenBLAS's
    # spinning helper threads cost ~30 % when two workers share two cores
    # (benchmarks/bench_miner.py, Dask: 32 s vs 23 s on one worker beside other jobs)
    from threadpoolctl import threadpool_limits
    with threadpool_limits(limits=1, user_api="blas"):
        start = time.perf_counter()
        for k in range(n + 1):
            t = k * dt
            d1, wl, q, u = rhs(t, y)
            if k >= k0:
                j = k - k0
                rec[:, j, :3] = wl.force; rec[:, j, 3:6] = wl.moment
                rec[:, j, 6] = P[:, ik[0]] * (q[:, 2] - P[:, ik[2]]) + P[:, ik[1]] * u[:, 2]
                rec[:, j, 7] = P[:, ik[3]] * (q[:, 1] - P[:, ik[5]]) + P[:, ik[4]] * u[:, 1]
                pen0[:, j] = wl.penetration[:, 0]
                if record_q:
                    rq[:, j] = q
            if k == n:
                break
            d2 = rhs(t + dt / 2, y + dt / 2 * d1)[0]
            d3 = rhs(t + dt / 2, y + dt / 2 * d2)[0]
            d4 = rhs(t + dt, y + dt * d3)[0]
            y = y + dt / 6 * (d1 + 2 * d2 + 2 * d3 + d4)
            if not np.all(np.isfinite(y)):
                raise FloatingPointError(f"simulate: the integration diverged at t = {t:.4f} s")
            tm.steps += 1
            if progress is not None and k % 500 == 0:
                progress(k / n)
    tm.total = time.perf_counter() - start
    tm.integrator = tm.total - tm.model - tm.contact - tm.solve
    t = np.arange(k0, n + 1) * dt
    return SimulationResult(t, rec, rq, pen0, tm)
