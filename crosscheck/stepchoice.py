"""The step and the exudyn beam mesh of the time responses, from a predicted error.

exudyn differs from MSTMM in the time domain by (i) its frequencies (the beam mesh and
the model-level differences, known per mode from its eigen solution) and (ii) the
generalised-alpha integrator's period error and numerical damping (known per mode in
closed form, :func:`generalized_alpha_mode`).  Running MSTMM's modal model once with
the modes exudyn's discretisation gives and comparing it with the unperturbed run
predicts the exudyn-MSTMM difference of each part; a third part is the hold (the
step-mean hold of the FMU and MSTMM against the exact linear input of python-control
and exudyn).  Their sum bounds the difference to first order; the (mesh, step) pair
run is the cheapest (exudyn coordinates times steps) whose sum is at most
``TimeOptions.prediction_budget`` (:func:`choose_settings`).  The prediction leaves
out the change of the mode shapes with the mesh; the report puts the measured
difference beside it.

References
----------
.. [1] M. Arnold, O. Bruls, "Convergence of the generalized-alpha scheme for
       constrained mechanical systems", Multibody Syst. Dyn. 18 (2007) 185-202,
       eq. (8)-(10) (the scheme exudyn implements; equilibrium at t_(n+1)).
.. [2] J. Chung, G. M. Hulbert, "A time integration algorithm for structural dynamics
       with improved numerical dissipation: the generalized-alpha method", J. Appl.
       Mech. 60 (1993) 371-375, eq. (25), (17), (20) (alpha_m, alpha_f from the spectral
       radius at infinity, gamma, beta).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from crosscheck.timeresp import run_control, run_mstmm, signals

__all__ = ["generalized_alpha_mode", "Prediction", "choose_settings", "exudyn_runs"]


def generalized_alpha_mode(omega, zeta, dt: float, spectral_radius: float):
    """The mode that exudyn's generalised-alpha integrator actually integrates.

    Applied to one mode ``q'' + 2 zeta omega q' + omega^2 q = f`` with step ``dt``, the
    scheme of ref. [1] (``alpha_m = (2 rho - 1) / (rho + 1)``, ``alpha_f = rho / (rho +
    1)``, ``gamma = 1/2 + alpha_f - alpha_m``, ``beta = (gamma + 1/2)^2 / 4``, ref. [2])
    is a linear recursion of ``(q, q', a)``; its principal root ``lambda`` (complex,
    nearest to 1) is the step's exact propagator of the continuous mode
    ``s = ln(lambda) / dt``.

    Parameters
    ----------
    omega : ndarray, shape (n,)  [rad/s]
    zeta : ndarray, shape (n,)  [-]
    dt : float  [s]
    spectral_radius : float
        ``rho_inf`` in [0, 1].

    Returns
    -------
    omega_eff : ndarray, shape (n,)  [rad/s]
        ``|s|``: lower than ``omega`` (period elongation, about ``(omega dt)^2 / 12``).
    zeta_eff : ndarray, shape (n,)  [-]
        ``-Re(s) / |s|``: the physical damping plus the numerical dissipation.
    """
    rho = float(spectral_radius)
    am = (2 * rho - 1) / (rho + 1)
    af = rho / (rho + 1)
    g = 0.5 + af - am
    b = 0.25 * (g + 0.5) ** 2
    h = float(dt)
    w_out, z_out = [], []
    for w, z in zip(np.atleast_1d(omega), np.atleast_1d(zeta)):
        w2, c = w * w, 2 * z * w
        # q1 and v1 as rows over (q, v, a, a1)
        Q = np.array([1.0, h, h * h * (0.5 - b), h * h * b])
        V = np.array([0.0, 1.0, h * (1 - g), h * g])
        qdd1 = -w2 * Q - c * V                      # equilibrium at t_(n+1)
        qdd0 = np.array([-w2, -c, 0.0, 0.0])
        # (1 - am) a1 + am a = (1 - af) qdd1 + af qdd0, solved for a1
        E = np.array([0.0, 0.0, am, 1 - am]) - (1 - af) * qdd1 - af * qdd0
        a1 = -E[:3] / E[3]
        T = np.vstack([Q[:3] + Q[3] * a1, V[:3] + V[3] * a1, a1])
        lam = np.linalg.eigvals(T)
        osc = lam[lam.imag > 0]
        if osc.size == 0:                          # overdamped in the discretisation
            w_out.append(0.0)
            z_out.append(1.0)
            continue
        sh = np.log(osc[np.argmin(np.abs(osc - 1))]) / h
        w_out.append(abs(sh))
        z_out.append(-sh.real / abs(sh))
    return np.array(w_out), np.array(z_out)


def _with_modes(ss, omega, zeta):
    """The modal state space with other modal frequencies and damping ratios (the
    participation factors, the static residual and the outputs kept)."""
    m = ss.omega.size
    A = ss.A.copy()
    A[m:2 * m, :m] = -np.diag(omega ** 2)
    A[m:2 * m, m:2 * m] = -np.diag(2 * zeta * omega)
    return dataclasses.replace(ss, A=A, omega=np.asarray(omega), zeta=np.asarray(zeta))


def _nrms(ya, yb, t, start):
    w = t >= start
    den = max(np.sqrt(np.mean(ya[w] ** 2)), np.sqrt(np.mean(yb[w] ** 2)))
    return float(np.sqrt(np.mean((ya[w] - yb[w]) ** 2)) / den) if den > 0 else 0.0


@dataclass
class Prediction:
    """The predicted differences behind the chosen step and mesh.

    ``step[dt][case] = (integrator part, hold part)``; ``mesh[(n, dt)][case]`` the
    frequency part of mesh ``n`` at step ``dt`` (normalised RMS differences, [-]);
    ``cost[(n, dt)]`` exudyn coordinates times steps."""

    step: dict = field(default_factory=dict)
    mesh: dict = field(default_factory=dict)
    cost: dict = field(default_factory=dict)
    dt: float = float("nan")
    beam_elements: int = 0
    note: str = ""

    def parts(self, case: str, n=None, dt=None) -> tuple:
        """(frequency, integrator, hold) parts at ``(n, dt)`` (default: the chosen)."""
        n = self.beam_elements if n is None else n
        dt = self.dt if dt is None else dt
        ga, hold = self.step[dt][case]
        return self.mesh[(n, dt)][case], ga, hold

    def total(self, case: str, n=None, dt=None) -> float:
        """Predicted difference of exudyn against the others: the sum of the parts."""
        return float(sum(self.parts(case, n, dt)))


def _mesh_hz(ex) -> np.ndarray:
    return np.concatenate([ex.frequencies_hz, ex.higher_hz])


def choose_settings(system, ss, f_in, g_in, output, options, runs: dict) -> Prediction:
    """Step and exudyn beam mesh from the predicted differences (module docstring).

    Parameters
    ----------
    ss : ModalStateSpace
        The damped modal model of the inputs and the output (modes up to
        ``options.fmax_modes_hz``).
    runs : dict
        Beam elements -> exudyn ``ModeSet`` (frequencies in the band and above it up to
        ``fmax_modes_hz``, ``n_ode2`` in its settings), e.g. those of the modal study;
        ``{1: ...}`` without beams.

    Returns
    -------
    Prediction
        The pair run is the cheapest whose predicted total meets
        ``options.prediction_budget`` for every load case; if none does, the finest
        mesh at the smallest step (and a note).
    """
    pred = Prediction()
    steps = (options.dt,) if options.dt is not None else options.dt_candidates
    meshes = sorted(runs) if options.beam_elements is None else [int(options.beam_elements)]
    omega, zeta = ss.omega, ss.zeta
    f0 = omega / (2 * np.pi)
    w_ga = {}
    cases_at, base_at = {}, {}

    def at_step(dt):
        if dt not in pred.step:
            opts = dataclasses.replace(options, dt=dt)
            cases_at[dt] = signals(opts, f_in, g_in)
            base_at[dt] = {}
            pred.step[dt] = {}
            w_ga[dt] = generalized_alpha_mode(omega, zeta, dt, options.spectral_radius)
            for case in cases_at[dt]:
                y0, _ = run_mstmm(ss, case, output, opts)
                base_at[dt][case.name] = y0
                y_ga, _ = run_mstmm(_with_modes(ss, *w_ga[dt]), case, output, opts)
                y_foh, _ = run_control(ss, case, output, opts)
                pred.step[dt][case.name] = (
                    _nrms(y_ga, y0, case.time, opts.window_start),
                    _nrms(y0, y_foh, case.time, opts.window_start))
        return cases_at[dt]

    def mesh_part(n, dt):
        if (n, dt) not in pred.mesh:
            opts = dataclasses.replace(options, dt=dt)
            fx = _mesh_hz(runs[n])
            k = min(fx.size, f0.size)
            delta = np.zeros(f0.size)
            delta[:k] = fx[:k] / f0[:k] - 1.0
            if k < f0.size:            # modes exudyn does not have below the cut-off
                delta[k:] = np.max(np.abs(delta[:k])) if k else 0.0
            sm = _with_modes(ss, omega * (1.0 + delta), zeta)
            pred.mesh[(n, dt)] = {
                c.name: _nrms(run_mstmm(sm, c, output, opts)[0], base_at[dt][c.name],
                              c.time, opts.window_start) for c in at_step(dt)}
        return pred.mesh[(n, dt)]

    for n in meshes:
        for dt in steps:
            pred.cost[(n, dt)] = int(round(options.duration / dt)) * \
                int(runs[n].settings.get("n_ode2", 1))
    hopeless = set()
    pick = None
    for n, dt in sorted(pred.cost, key=lambda k: (pred.cost[k], -k[1])):
        if n in hopeless:
            continue
        at_step(dt)
        mp = mesh_part(n, dt)
        if all(v > options.prediction_budget for v in mp.values()):
            hopeless.add(n)            # the mesh alone is over the budget at any step
            continue
        if all(pred.total(c, n, dt) <= options.prediction_budget for c in mp):
            pick = (n, dt)
            break
    if pick is None:
        pick = (meshes[-1], steps[-1])
        at_step(pick[1])
        mesh_part(*pick)
        pred.note = (f"no (mesh, step) of {meshes} x {list(steps)} s meets the prediction "
                     f"budget {options.prediction_budget:g}; the finest and smallest is run")
    pred.beam_elements, pred.dt = int(pick[0]), float(pick[1])
    return pred


def exudyn_runs(system, modal, options, study=None) -> dict:
    """Beam elements -> exudyn ModeSet with frequencies up to ``fmax_modes_hz``: the
    modal study's runs whose mode count in the band equals MSTMM's, else new ones."""
    from mstmm.elements import Beam

    from crosscheck.exudyn_model import ExudynSettings
    from crosscheck.modal import exudyn_modes
    has_beams = any(isinstance(b, Beam) for b in system.bodies)
    n_band = len(study.mstmm) if study is not None else \
        int(np.sum(modal.frequencies_hz <= 1200.0))
    fmax_band = float(study.mstmm.settings.get("fmax_hz", 1200.0)) if study is not None \
        else 1200.0
    if options.beam_elements is not None:
        wanted = (int(options.beam_elements),)
    elif not has_beams:
        wanted = (1,)
    elif study is not None:
        wanted = tuple(m for m, ex in zip(study.meshes, study.exudyn) if len(ex) == n_band)
        wanted = wanted or (study.meshes[-1],)
    else:
        wanted = tuple(options.meshes)
    runs = {}
    for n in wanted:
        ex = study.at_mesh(n if has_beams else 0) if study is not None else None
        if ex is None or ex.settings.get("fmax_higher_hz", 0.0) < options.fmax_modes_hz:
            ex = exudyn_modes(system, fmax_band, ExudynSettings(beam_elements=n),
                              modal.rigid_body_modes, options.fmax_modes_hz)
        runs[n] = ex
    return runs
