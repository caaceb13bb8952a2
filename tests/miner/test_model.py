"""The sympy-derived equations against hand derivations and energy conservation."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from miner.model import P_NAMES, Q_NAMES, generated_model
from miner.simulate import prepare

IDX = {n: i for i, n in enumerate(P_NAMES)}


def test_reduced_three_dof_case_matches_hand_derivation(par):
    """Thesis Fig. 7: with tilt, twist, front-part swing and translation zp frozen at 0,
    the (z, theta, phi) block is the 3-DOF reference model, derived by hand:
    M = [[m, mL sin th, 0], [mL sin th, m2 L2^2 + m3 L23^2 + I2 + I3, I3], [0, I3, I3]],
    F_z = -k1 (z - z0) - c1 z' - mL cos th th'^2, F_th = -k2 (th - th0) - c2 th'."""
    g = generated_model()
    p = prepare(par, preload=False).p.copy()
    v = par.values
    q = np.zeros(7); u = np.zeros(7)
    q[Q_NAMES.index("z")] = 0.013; q[Q_NAMES.index("theta")] = 0.41; q[Q_NAMES.index("phi")] = 1.3
    u[Q_NAMES.index("z")] = 0.07; u[Q_NAMES.index("theta")] = -0.3; u[Q_NAMES.index("phi")] = 1.25
    z = np.zeros((1, 7))
    M = g.mass_matrix(q[None], u[None], p[None], z)[0]
    F = g.forcing(q[None], u[None], p[None], z)[0]
    sel = [Q_NAMES.index(n) for n in ("z", "theta", "phi")]
    th = q[sel[1]]
    L23 = v["L2"] + v["L3"]
    mL = v["m2"] * v["L2"] + v["m3"] * L23
    Mh = np.array([[v["m1"] + v["m2"] + v["m3"] + v["m4"], mL * math.sin(th), 0],
                   [mL * math.sin(th), v["m2"] * v["L2"] ** 2 + v["m3"] * L23 ** 2 + v["I2"] + v["I3"], v["I3"]],
                   [0, v["I3"], v["I3"]]])
    Fh = np.array([-v["k1"] * (q[sel[0]] - p[IDX["z0"]]) - p[IDX["c1"]] * u[sel[0]] - mL * math.cos(th) * u[sel[1]] ** 2,
                   -v["k2"] * (th - p[IDX["theta0"]]) - p[IDX["c2"]] * u[sel[1]],
                   0.0])
    # rounding only: entries are sums of a few products of O(1e5) numbers
    np.testing.assert_allclose(M[np.ix_(sel, sel)], Mh, rtol=1e-12, atol=1e-9 * np.abs(Mh).max())
    np.testing.assert_allclose(F[sel], Fh, rtol=1e-10, atol=1e-9 * np.abs(Fh).max())


def test_energy_is_conserved_without_damping_and_loads(par):
    """All seven coordinates free, dampings and loads zero: T + V is a constant of the
    motion.  DOP853 at rtol 1e-11 keeps it to ~1e-9; 1e-7 of the energy exchanged leaves
    room for the integrator and still fails for any non-conservative term (a damping of
    1e-4 of the model's shows up at 1e-5)."""
    g = generated_model()
    p = prepare(par.with_damping_scale(**{c: 0.0 for c in ("c1", "c2", "ce", "ctw", "c4p", "cthp")}),
                preload=False).p
    z7 = np.zeros((1, 7))
    q0 = prepare(par, preload=False).q_op + np.array([0.002, 0.004, -0.006, 0.001, 0.003, 0.005, 0.0])
    u0 = np.array([0.01, 0.0, 0.02, 0.0, -0.01, 0.0, 1.2566])

    def rhs(t, y):
        q, u = y[:7][None], y[7:][None]
        return np.r_[y[7:], np.linalg.solve(g.mass_matrix(q, u, p[None], z7)[0], g.forcing(q, u, p[None], z7)[0])]

    def energy(y):
        q, u = y[:7][None], y[7:][None]
        return g.kinetic(q, u, p[None], z7)[0] + g.potential(q, u, p[None], z7)[0]

    sol = solve_ivp(rhs, (0, 1.0), np.r_[q0, u0], method="DOP853", rtol=1e-11, atol=1e-12, dense_output=True)
    E = np.array([energy(sol.sol(t)) for t in np.linspace(0, 1.0, 21)])
    E0 = energy(np.r_[prepare(par, preload=False).q_op, np.zeros(6), 1.2566])
    exchanged = E.max() - E0
    assert exchanged > 0
    assert np.ptp(E) < 1e-7 * exchanged


def test_energy_test_detects_damping(par):
    """The same check fails with a small damping (the test can fail)."""
    g = generated_model()
    p = prepare(par.with_damping_scale(**{c: 1e-2 for c in ("c1", "c2", "ce", "ctw", "c4p", "cthp")}),
                preload=False).p
    z7 = np.zeros((1, 7))
    q0 = prepare(par, preload=False).q_op + np.array([0.002, 0.004, -0.006, 0.001, 0.003, 0.005, 0.0])
    y0 = np.r_[q0, np.zeros(7)]

    def rhs(t, y):
        q, u = y[:7][None], y[7:][None]
        return np.r_[y[7:], np.linalg.solve(g.mass_matrix(q, u, p[None], z7)[0], g.forcing(q, u, p[None], z7)[0])]

    sol = solve_ivp(rhs, (0, 0.5), y0, method="DOP853", rtol=1e-11, atol=1e-12)
    y1 = sol.y[:, -1]
    E = [g.kinetic(y[:7][None], y[7:][None], p[None], z7)[0] + g.potential(y[:7][None], y[7:][None], p[None], z7)[0]
         for y in (y0, y1)]
    E_min = g.potential(prepare(par, preload=False).q_op[None], z7, p[None], z7)[0]
    assert (E[0] - E[1]) > 1e-4 * (E[0] - E_min)


def test_mass_matrix_against_the_hand_assembly(par):
    """The sympy mass matrix at an arbitrary configuration (every coordinate away from
    zero) equals miner.assembly's, written by hand from rigid-body Jacobians: two
    independent derivations of the kinetic energy.  Rounding only: 1e-12 of the largest
    entry."""
    from miner.assembly import mass_matrix
    g = generated_model()
    p = prepare(par, preload=False).p
    q = np.array([0.013, 0.21, 0.47, -0.008, 0.09, 0.05, 1.3])
    z = np.zeros((1, 7))
    M = g.mass_matrix(q[None], z, p[None], z)[0]
    Mh = mass_matrix(par.values, q)
    np.testing.assert_allclose(M, Mh, rtol=0, atol=1e-12 * np.abs(Mh).max())


def test_compiled_code_equals_the_numpy_code(par):
    """The C functions (miner.compiled) and the numpy functions are printed from the
    same cse'd expressions: at random states, parameters and loads they agree to
    rounding (1e-13 of the largest output).  Skipped where no C compiler exists."""
    import pytest
    g = generated_model()
    if g.backend != "c":
        pytest.skip("no C compiler: the numpy code is in use")
    rng = np.random.default_rng(3)
    B = 5
    p = prepare(par).p
    q = prepare(par).q_op + 0.05 * rng.standard_normal((B, 7))
    u = rng.standard_normal((B, 7))
    P = p * (1 + 0.05 * rng.standard_normal((B, len(p))))
    L = 1e5 * rng.standard_normal((B, 7))
    for name in ("kinematics", "dynamics6"):
        a = getattr(g, name)(q, u, P, L)
        b = getattr(g, "numpy_" + name)(q, u, P, L)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-13 * np.abs(b).max(), err_msg=name)


def test_dampings_stay_those_of_the_reference_when_a_stiffness_changes(par):
    """Studies 1, 3, 4 vary a stiffness alone: the dampings stay at the reference
    machine's values (10 % of critical with the file's stiffnesses); study 2 scales those
    same values."""
    from miner.assembly import reference_dampings
    from miner.params import STIFFNESSES, q_operating
    ref = reference_dampings(par.values, q_operating(par), par.damping_ratio)
    stiff = par.with_values(**{k: 1.1 * par.values[k] for k in STIFFNESSES})
    assert stiff.damping() == par.damping() == pytest.approx(ref, rel=1e-15)
    p_ref, p_stiff = prepare(par).p, prepare(stiff).p
    for c in ("c1", "c2", "ce", "ctw", "c4p", "cthp"):
        assert p_stiff[IDX[c]] == p_ref[IDX[c]]
    half = par.with_damping_scale(c2=0.15)
    assert half.damping()["c2"] == pytest.approx(0.15 * ref["c2"], rel=1e-15)
    assert half.damping()["c1"] == ref["c1"]
