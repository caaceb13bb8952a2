"""Modal analysis of the miner at its equilibrium (thesis 6.6, eq. 8-10), three ways.

1. **sympy linearisation**: ``K = -dF/dq`` and ``C = -dF/du`` differentiated symbolically
   (miner.model) and evaluated at the operating point, the undamped generalised
   eigenproblem ``K v = omega^2 M v`` (scipy.linalg.eigh), and the damped poles of the
   state space ``z = (q, u)``, ``A = [[0, I], [-M^-1 K, -M^-1 C]]`` (eq. 10);
2. **python-control** on a state space of its own: ``M``, ``K``, ``C`` from the hand
   assembly of :mod:`miner.assembly` (numpy rigid-body Jacobians and a finite-difference
   gravity Hessian, from the parameters alone: no sympy), its poles
   (:func:`control_modes`);
3. **MSTMM**: the same rigid bodies and springs written as an mstmm model file from the
   parameters (:func:`mstmm_model_text`: masses, inertias, hinge points and frames,
   spring stiffnesses, and gravity's geometric stiffness of the boom by a closed form
   written here) and solved by ``mstmm.natural_frequencies``.

What is shared: the parameter file and its operating point (and the dampings, computed
once from the file, :mod:`miner.params`).  What is not: (1) is sympy's Lagrange method
and symbolic Jacobians; (2) is a numpy assembly that never calls :mod:`miner.model`;
(3) neither, and mstmm finds its frequencies by transfer matrices, not by an
eigensolver on ``M`` and ``K``.

The wheel's rotation ``phi`` has no spring: it is the zero-frequency mode, left out (so
six modes remain, as in thesis Tables 1-4).  With the spin free, the wheel's inertia
about its axis does not enter the other modes; the MSTMM model therefore carries the
wheel with that inertia removed (exact for the linearised, non-spinning system).

Equilibrium: the spring rest positions balance gravity at the operating point (swing 22
deg, tilt 10.5 deg, thesis 7.1); no cutting load (thesis appendix: ``Fx = ... = 0``).

References
----------
Thesis (TRITA SCI-GRU 2020:272), section 6.6, eq. (8)-(10); Tables 1-4.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .model import Q_LABELS, Q_NAMES, generated_model
from .params import STIFFNESSES, MinerParams
from .simulate import prepare

#: thesis Table 1 (case 64) [Hz]; Tables 2-4 in miner/data/thesis_reference.toml
TABLE1_HZ = (1.7, 2.5, 5.8, 8.6, 16.6, 17.1)


@dataclass(frozen=True)
class Linearised:
    """Mass, stiffness and damping matrices at the equilibrium, shape (7, 7) each.

    Units: rows/columns in :data:`miner.model.Q_NAMES` order [kg, kg m, kg m^2; N/m, ...].
    """

    M: np.ndarray
    K: np.ndarray
    C: np.ndarray
    q_op: np.ndarray
    p: np.ndarray

    def state_space(self, damped: bool = True) -> np.ndarray:
        """``A`` of eq. (8)-(10), ``z' = A z`` with ``z = (q, u)``, shape (14, 14)."""
        n = self.M.shape[0]
        Mi = np.linalg.inv(self.M)
        C = self.C if damped else np.zeros_like(self.C)
        return np.block([[np.zeros((n, n)), np.eye(n)], [-Mi @ self.K, -Mi @ C]])


def linearise(par: MinerParams) -> Linearised:
    """The sympy-derived linearisation at the gravity equilibrium."""
    g = generated_model()
    pr = prepare(par, preload=False)
    q = pr.q_op[None]
    z = np.zeros((1, 7))
    P = pr.p[None]
    return Linearised(g.mass_matrix(q, z, P, z)[0], g.stiffness(q, z, P, z)[0],
                      g.damping(q, z, P, z)[0], pr.q_op, pr.p)


@dataclass(frozen=True)
class Mode:
    """One undamped mode.

    Attributes
    ----------
    frequency_hz : float  [Hz]  undamped (``K v = omega^2 M v``)
    damping_ratio : float  ``-Re(lambda) / |lambda|`` of the damped state space's pole
        paired with this mode (eq. 10)
    damped_hz : float  [Hz]  ``Im(lambda) / 2 pi`` of that pole
    shape : ndarray, shape (7,)  mass-normalised
    energy : ndarray, shape (7,)  kinetic-energy fraction per coordinate
    description : str  named after the coordinates carrying most of the energy
    """

    frequency_hz: float
    damping_ratio: float
    shape: np.ndarray
    energy: np.ndarray
    description: str
    damped_hz: float = float("nan")


@dataclass(frozen=True)
class ModalResult:
    """Six modes at the equilibrium, with the reference (Table 1) beside them."""

    modes: list
    reference_hz: tuple
    linearised: Linearised

    @property
    def frequencies_hz(self) -> np.ndarray:
        return np.array([m.frequency_hz for m in self.modes])


def describe(energy: np.ndarray) -> str:
    """Mode name from its energy fractions: the main coordinate, and a second one above
    25 %."""
    order = np.argsort(energy)[::-1]
    name = Q_LABELS[Q_NAMES[order[0]]]
    if energy[order[1]] > 0.25:
        name += " with " + Q_LABELS[Q_NAMES[order[1]]]
    return name


def undamped(lin: Linearised):
    """Undamped eigenpairs without the zero (phi) mode: (omega^2 (6,), V (7, 6))."""
    w2, V = scipy.linalg.eigh(lin.K, lin.M)
    keep = np.argsort(w2)[1:]          # drop the rigid-body (phi) mode
    if abs(w2[np.argsort(w2)[0]]) > 1e-6 * w2[keep[0]]:
        raise RuntimeError("modal: no zero-frequency wheel-rotation mode found")
    return w2[keep], V[:, keep]


@dataclass(frozen=True)
class StateSpaceModes:
    """Poles of the damped state space (eq. 8-10), one pair per mode, in the order of
    the undamped modes they pair with.

    Attributes
    ----------
    undamped_hz : ndarray, shape (6,)  [Hz]  ``sqrt(eig(K, M)) / 2 pi``
    damped_hz : ndarray, shape (6,)  [Hz]  ``Im(lambda) / 2 pi``
    natural_hz : ndarray, shape (6,)  [Hz]  ``|lambda| / 2 pi``
    zeta : ndarray, shape (6,)  ``-Re(lambda) / |lambda|``
    """

    undamped_hz: np.ndarray
    damped_hz: np.ndarray
    natural_hz: np.ndarray
    zeta: np.ndarray


def pole_pairs(poles, undamped_hz) -> StateSpaceModes:
    """Pair the oscillatory poles (``Im > 0``, the zero wheel-rotation poles left out)
    one to one with the undamped modes, by least total ``|log(|lambda| / omega)|``."""
    from scipy.optimize import linear_sum_assignment
    lam = np.asarray(poles)
    w = 2 * math.pi * np.asarray(undamped_hz, float)
    osc = lam[(lam.imag > 1e-9 * w.max()) & (np.abs(lam) > 1e-6 * w.min())]
    if len(osc) != len(w):
        raise RuntimeError(f"modal: {len(osc)} oscillatory pole pairs for {len(w)} modes "
                           "(an overdamped mode?)")
    cost = np.abs(np.log(np.abs(osc)[:, None] / w[None, :]))
    r, c = linear_sum_assignment(cost)
    lam_sorted = np.empty(len(w), complex)
    lam_sorted[c] = osc[r]
    return StateSpaceModes(np.asarray(undamped_hz, float), lam_sorted.imag / (2 * math.pi),
                           np.abs(lam_sorted) / (2 * math.pi),
                           -lam_sorted.real / np.abs(lam_sorted))


def state_space_modes(lin: Linearised) -> StateSpaceModes:
    """Undamped frequencies and the damped poles of eq. (10) of one linearisation."""
    w2, _ = undamped(lin)
    f = np.sqrt(w2) / (2 * math.pi)
    return pole_pairs(np.linalg.eigvals(lin.state_space(damped=True)), f)


def modes(par: MinerParams) -> ModalResult:
    """The six modes of the reference machine (sympy linearisation)."""
    lin = linearise(par)
    w2, V = undamped(lin)
    ss = state_space_modes(lin)
    out = []
    for j in range(len(w2)):
        v = V[:, j]
        e = v * (lin.M @ v)
        e = np.abs(e) / np.abs(e).sum()
        f = math.sqrt(w2[j]) / (2 * math.pi)
        out.append(Mode(f, float(ss.zeta[j]), v, e, describe(e), float(ss.damped_hz[j])))
    return ModalResult(out, TABLE1_HZ, lin)


def hand_linearised(par: MinerParams) -> Linearised:
    """``M``, ``K``, ``C`` of the hand assembly (:mod:`miner.assembly`), no sympy."""
    from .assembly import assemble
    a = assemble(par)
    return Linearised(a.M, a.K, a.C, a.q_op, None)


def control_modes(par: MinerParams) -> StateSpaceModes:
    """python-control's modes of the hand-assembled state space (eq. 10).

    ``control.ss`` of ``A`` without damping gives the undamped frequencies (its poles
    ``+-i omega``), with damping the damped poles; ``M``, ``K``, ``C`` come from
    :func:`hand_linearised`, not from the sympy derivation.
    """
    import control
    lin = hand_linearised(par)

    def poles(A):
        n = A.shape[0]
        sys = control.ss(A, np.zeros((n, 1)), np.zeros((1, n)), np.zeros((1, 1)))
        return np.asarray(control.poles(sys))

    p0 = poles(lin.state_space(damped=False))
    w = np.abs(p0[p0.imag > 0].imag)
    w = np.sort(w[w > 1e-6 * w.max()])
    return pole_pairs(poles(lin.state_space(damped=True)), w / (2 * math.pi))


def control_frequencies(par: MinerParams) -> np.ndarray:
    """Undamped frequencies [Hz] from python-control (see :func:`control_modes`)."""
    return control_modes(par).undamped_hz


def boom_gravity_stiffness(par: MinerParams) -> np.ndarray:
    """Gravity's stiffness on the boom coordinates (e, theta, tw), shape (3, 3) [N m/rad].

    The boom's and the wheel's centres lie on B.z below the pivot O4, whose height is
    zero (O4 moves along N.z and P.z, both horizontal), and ``B.z . N.y = -sin e cos
    theta`` (``B.z = sin theta P.x - sin e cos theta P.y + cos e cos theta P.z``, and
    P.y = N.y), so ``V_g = g (m2 L2 + m3 (L2 + L3)) sin e cos theta``, independent of
    the twist and of the other coordinates; its Hessian at (e, theta) is returned.
    """
    v = par.values
    mL = v["m2"] * v["L2"] + v["m3"] * (v["L2"] + v["L3"])
    e, th = par.tilt, par.swing
    se, ce, st, ct = math.sin(e), math.cos(e), math.sin(th), math.cos(th)
    G = np.zeros((3, 3))
    G[0, 0] = G[1, 1] = -v["g"] * mL * se * ct
    G[0, 1] = G[1, 0] = -v["g"] * mL * ce * st
    return G


def _axes(par: MinerParams):
    """P.x, D.y, B.z at the operating point (the rotation axes of e, theta, tw) in N."""
    e, th = par.tilt, par.swing
    Px = np.array([1.0, 0, 0])
    Dy = np.array([0.0, math.cos(e), math.sin(e)])
    Dz = np.array([0.0, -math.sin(e), math.cos(e)])
    Bz = math.cos(th) * Dz + math.sin(th) * Px
    return Px, Dy, Bz


def _toml(x):
    if isinstance(x, float) and math.isinf(x):
        return "inf"
    return repr(float(x))


def _vec(v):
    return "[" + ", ".join(_toml(float(a)) for a in v) + "]"


def mstmm_model_text(par: MinerParams) -> str:
    """The linearised miner as an mstmm model file (docs/model_format.md), built from
    the physical parameters alone (no sympy).

    Bodies: the rear part (lumped mass, rotations held by its ground hinge), the front
    part, and the boom with the wheel merged into one rigid body (the wheel's inertia
    about its spin axis removed: the spin is free).  Hinges: ground-rear part (k1 along
    z), rear-front part at O1 (k4 along P.z, k4p about y), front part-boom at the pivot
    O4 with the rotational stiffness ``diag(ke, k2, kt)`` of the tilt, swing and twist
    springs plus gravity's geometric stiffness (:func:`boom_gravity_stiffness`),
    transformed from the coordinates (e, theta, tw) to the relative rotation vector
    (``J^-T K J^-1``, ``J = [P.x, D.y, B.z]``: exact at the equilibrium, where the
    potential's gradient vanishes) and written in its principal axes.
    """
    v = par.values
    Px, Dy, Bz = _axes(par)
    J = np.stack([Px, Dy, Bz], axis=1)
    Kq = np.diag([v["ke"], v["k2"], v["kt"]]) + boom_gravity_stiffness(par)
    Ji = np.linalg.inv(J)
    Kr = Ji.T @ Kq @ Ji
    Kr = (Kr + Kr.T) / 2
    kr, R = np.linalg.eigh(Kr)
    if np.linalg.det(R) < 0:
        R[:, 0] *= -1
    if kr.min() <= 0:
        raise ValueError("mstmm model: the boom's rotational stiffness is not positive definite")
    # geometry at the operating point
    O1 = np.zeros(3)
    L2, L3 = v["L2"], v["L3"]
    O2 = O1 - L2 * Bz
    O3 = O2 - L3 * Bz
    m2, m3 = v["m2"], v["m3"]
    cm = (m2 * O2 + m3 * O3) / (m2 + m3)
    # T frame at the operating point: T = B (tw = 0); columns in N
    Tm = np.stack([np.cross(Dy, Bz), Dy, Bz], axis=1)
    I_boom = Tm @ np.diag([v["I11"], v["I2"], v["I12"]]) @ Tm.T
    I_wheel = Tm @ np.diag([v["I30"], 0.0, v["I30"]]) @ Tm.T
    I = I_boom + I_wheel
    for m, r in ((m2, O2 - cm), (m3, O3 - cm)):
        I = I + m * (np.dot(r, r) * np.eye(3) - np.outer(r, r))
    inf = float("inf")
    rows = lambda M: "[" + ", ".join(_vec(r) for r in M) + "]"      # noqa: E731
    lines = [
        "# generated by miner.modal.mstmm_model_text: the linearised Mobile Miner 22H",
        "# (miner/data/miner_22h.toml) at its gravity equilibrium, swing "
        f"{math.degrees(par.swing):g} deg, tilt {math.degrees(par.tilt):g} deg",
        "[model]",
        'name = "mobile miner 22H, linearised"',
        'description = "rear part, front part, boom with wheel (spin free): rigid bodies and elastic hinges"',
        "root = 11",
        "",
        "[[rigid_body]]", "id = 1", 'name = "rear part m1"', 'kind = "lumped_mass"',
        f"mass = {_toml(v['m1'])}", f"cm = {_vec(O1)}", "inertia = [0.0, 0.0, 0.0]",
        'note = "translation z only (thesis appendix: frame A does not rotate)"', "",
        "[[rigid_body]]", "id = 4", 'name = "front part m4"',
        f"mass = {_toml(v['m4'])}", f"cm = {_vec(O1)}",
        f"inertia = {_vec([v['I40'], v['I44'], v['I41']])}", "",
        "[[rigid_body]]", "id = 2", 'name = "boom m2 with wheel m3"',
        f"mass = {_toml(m2 + m3)}", f"cm = {_vec(cm)}", f"inertia = {rows(I)}",
        'note = "wheel inertia about its spin axis removed (free spin)"', "",
        "[[hinge]]", "id = 11", 'name = "rear part translation k1"', 'between = ["ground", 1]',
        f"at = {_vec(O1)}", f"k = {_vec([inf, inf, v['k1']])}", f"kr = {_vec([inf, inf, inf])}", "",
        "[[hinge]]", "id = 12", 'name = "front part translation k4 and swing k4p"',
        "between = [1, 4]", f"at = {_vec(O1)}", f"k = {_vec([inf, inf, v['k4']])}",
        f"kr = {_vec([inf, v['k4p'], inf])}", "",
        "[[hinge]]", "id = 13", 'name = "boom tilt ke, swing k2, twist kt (+ gravity), principal axes"',
        "between = [4, 2]", f"at = {_vec(O1)}", f"k = {_vec([inf, inf, inf])}",
        f"kr = {_vec(kr)}", f"frame = {rows(R)}", "",
    ]
    return "\n".join(lines) + "\n"


def mstmm_frequencies(par: MinerParams, fmax_hz: float = 40.0) -> np.ndarray:
    """Natural frequencies [Hz] of :func:`mstmm_model_text` by mstmm's eigen search."""
    from mstmm.eigen import natural_frequencies
    from mstmm.modelfile import loads_model
    system = loads_model(mstmm_model_text(par), source="<miner linearised>")
    res = natural_frequencies(system, fmax_hz)
    return np.asarray(res.frequencies_hz)


@dataclass(frozen=True)
class Calibration:
    """Stiffnesses fitted to thesis Table 1 (least squares on relative frequency errors).

    Attributes: ``values`` (name -> fitted value), ``prior`` (name -> starting value),
    ``frequencies_hz`` (6,), ``errors_pct`` (6,), ``nfev``.
    """

    values: dict
    prior: dict
    frequencies_hz: np.ndarray
    errors_pct: np.ndarray
    nfev: int


def calibrate(par: MinerParams, target_hz=TABLE1_HZ, names=STIFFNESSES, *, starts: int = 24,
              seed: int = 0) -> Calibration:
    """Fit ``names`` so that the six frequencies match ``target_hz``.

    ``scipy.optimize.least_squares`` on the relative frequency errors, in log-scaled
    stiffnesses bounded to a factor 10 of the prior.  Six stiffnesses for six
    frequencies have several exact fits (the order of the modes can change), so the fit
    runs from the prior and ``starts`` seeded random starts (within a factor e^1.5) and
    returns, among the fits within 0.1 % of every target, the one closest to the prior
    in log distance (else the fit with the smallest largest error).  The prior is the
    model file's ``prior`` of each parameter (its value where it has none).
    """
    from scipy.optimize import least_squares
    prior = {n: par.priors.get(n, par.values[n]) for n in names}
    x0 = np.log([prior[n] for n in names])
    tgt = np.asarray(target_hz, float)
    lo, hi = x0 - math.log(10), x0 + math.log(10)

    def freqs(x):
        p2 = par.with_values(**{n: math.exp(a) for n, a in zip(names, x)})
        w2, _ = undamped(linearise(p2))
        return np.sqrt(w2) / (2 * math.pi)

    rng = np.random.default_rng(seed)
    inits = [x0] + [np.clip(x0 + rng.uniform(-1.5, 1.5, len(x0)), lo, hi) for _ in range(starts)]
    fits, nfev = [], 0
    for xi in inits:
        sol = least_squares(lambda x: freqs(x) / tgt - 1, xi, bounds=(lo, hi), xtol=1e-12, ftol=1e-12)
        nfev += int(sol.nfev)
        err = np.abs(freqs(sol.x) / tgt - 1).max()
        fits.append((err, float(np.linalg.norm(sol.x - x0)), sol.x))
    exact = [f for f in fits if f[0] < 1e-3]
    best = min(exact, key=lambda f: f[1]) if exact else min(fits, key=lambda f: f[0])
    f = freqs(best[2])
    return Calibration({n: float(math.exp(a)) for n, a in zip(names, best[2])}, prior, f,
                       100 * (f / tgt - 1), nfev)
