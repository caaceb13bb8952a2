"""Forced response: direct FRF vs modal superposition vs modal state space vs closed forms.

Sources: the two routes of ``mstmm.response`` (direct inhomogeneous transfer equation;
modal superposition, waviness paper eq. 24-27) must agree where superposition is exact
(stiffness-proportional damping, C = beta K, is diagonalised by the undamped modes);
single-DOF and static closed forms of elementary vibration theory.
"""

import dataclasses
from functools import lru_cache

import numpy as np
import pytest

from mstmm.elements import Hinge, RigidBody
from mstmm.global_form import GlobalModel
from mstmm.modelfile import examples_dir, load_model
from mstmm.response import frf_direct, frf_modal, modal_basis, modal_state_space
from mstmm.system import Input, NamedPoint, Output, System

INF = np.inf
TWO_PI = 2.0 * np.pi
BETA = 2e-4


def _undamped_hinges(system):
    """Same system without hinge dampers (so that C = beta K exactly)."""
    els = [dataclasses.replace(e, c=(0.0, 0.0, 0.0), cr=(0.0, 0.0, 0.0))
           if isinstance(e, Hinge) else e for e in system.elements]
    return system.replace(elements=els)


def _channel_errors(a, b, kinds):
    """max_f |a - b| / max_f |b| per channel, shape (n_out, n_in).

    A channel that is (nearly) zero by symmetry (e.g. a y force seen along z) is measured
    against 1 % of the largest peak of the same output for inputs of the same kind
    (same units), instead of against its own round-off-sized peak.
    """
    a, b = np.asarray(a), np.asarray(b)
    num = np.abs(a - b).max(axis=0)
    peak = np.abs(b).max(axis=0)
    den = peak.copy()
    for j, kj in enumerate(kinds):
        same = [i for i, ki in enumerate(kinds) if ki == kj]
        den[:, j] = np.maximum(peak[:, j], 1e-2 * peak[:, same].max(axis=1))
    return num / den


def _assert_close(a, b, system, res, tol):
    """Every channel of ``a`` equals ``b`` to ``tol`` of its peak (see _channel_errors)."""
    kinds = [system.input(i).kind for i in res.inputs]
    err = _channel_errors(a, b, kinds)
    o, i = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() < tol, f"worst channel {res.outputs[o]} / {res.inputs[i]}: {err.max():.3g}"
    return float(err.max())


# ---------------------------------------------------------------- rigid-body model
@lru_cache(maxsize=None)
def _rigid_model():
    s = load_model(examples_dir() / "rigid_body_on_springs.toml")
    s = _undamped_hinges(s).replace(stiffness_proportional=BETA, modal_damping=0.0)
    outs = list(s.outputs) + [
        Output("spindle_vel_y", "spindle", (0, 1, 0), quantity="velocity"),
        Output("corner_rel_spindle_x", "corner_top", (1, 0, 0), relative_to="spindle"),
        Output("corner_rel_spindle_acc_z", "corner_top", (0.3, 0.2, 1.0),
               quantity="acceleration", relative_to="spindle"),
        Output("corner_vel_oblique", "corner_top", (1.0, -1.0, 0.5), quantity="velocity"),
    ]
    ins = list(s.inputs) + [Input("F_corner_x", "force", (1, 0.2, 0), "corner_top"),
                            Input("ag_oblique", "base_acceleration", (1, 1, 1))]
    return s.replace(outputs=outs, inputs=ins)


@lru_cache(maxsize=None)
def _rigid_basis():
    s = _rigid_model()
    # all six modes (the highest is 29.07 Hz): superposition is then complete
    return modal_basis(s, fmax_hz=60.0)


F_RIGID = np.linspace(0.2, 45.0, 300)


def test_direct_vs_modal_rigid_body_model():
    # Tolerance 1e-8 of the peak (specified): with all modes and C = beta K the two routes
    # are the same linear algebra; differences are round-off of the root refinement
    # (rtol 1e-12) and of the mode-shape null vectors.
    s = _rigid_model()
    basis = _rigid_basis()
    assert basis.omega.size == 6
    d = frf_direct(s, F_RIGID)
    m = frf_modal(s, F_RIGID, basis=basis)
    assert d.outputs == m.outputs and d.inputs == m.inputs
    _assert_close(m.values, d.values, s, d, 1e-8)
    # every input kind and output quantity is really exercised
    kinds = {i.kind for i in s.inputs}
    quants = {o.quantity for o in s.outputs}
    assert kinds == {"force", "base_acceleration"}
    assert quants == {"displacement", "velocity", "acceleration"}
    assert any(o.relative_to for o in s.outputs)


def test_static_residual_vanishes_with_all_modes():
    # with the complete set of modes the static flexibility H0 is the sum of the modal
    # contributions: residual / |H0| < 1e-8 (round-off of the modes)
    basis = _rigid_basis()
    s = _rigid_model()
    static_outs = [o for o in s.outputs if o.quantity == "displacement"]
    names = [o.name for o in static_outs]
    rows = [basis.outputs.index(n) for n in names]
    H0 = frf_direct(s, [1e-7], None, names).values[0].real
    R = basis.residual[rows]
    # absolute displacement of a base-acceleration input has no static limit (ground
    # term -1/omega^2); compare the force inputs only
    cols = [basis.inputs.index(i.name) for i in s.inputs if i.kind == "force"]
    assert np.abs(R[:, cols]).max() < 1e-8 * np.abs(H0[:, cols]).max()


def test_modal_damping_ratio_is_stiffness_proportional():
    # Source: C = beta K gives zeta_s = beta omega_s / 2 (waviness paper eq. 27)
    basis = _rigid_basis()
    np.testing.assert_allclose(basis.zeta, BETA * basis.omega / 2, rtol=1e-12)


def test_modal_frequencies_match_oracle():
    oracle = GlobalModel(_rigid_model()).frequencies_hz()
    np.testing.assert_allclose(_rigid_basis().omega / TWO_PI, oracle, rtol=1e-8)


# ---------------------------------------------------------------- model with a beam
CANT_MODES_HZ = 2500.0     # 15 modes: bending to the 7th (x-z) / 5th (x-y), torsion, axial


@lru_cache(maxsize=None)
def _beam_model():
    s = load_model(examples_dir() / "cantilever_beam.toml")
    pts = list(s.points) + [NamedPoint("root", 2, (0.0, 0.0, 0.0)),
                            NamedPoint("quarter", 2, (0.25, 0.0, 0.0))]
    outs = list(s.outputs) + [
        Output("tip_vel_z", "tip", (0, 0, 1), quantity="velocity"),
        Output("block_acc_z", "tip_block", (0, 0, 1), quantity="acceleration"),
        Output("tip_rel_mid_z", "tip", (0, 0, 1), relative_to="mid"),
        Output("tip_rel_mid_acc_z", "tip", (0, 0.3, 1), relative_to="mid",
               quantity="acceleration"),
        Output("mid_rel_root_z", "mid", (0, 0, 1), relative_to="root"),
        Output("quarter_rel_root_y", "quarter", (0, 1, 0), relative_to="root"),
        Output("tip_rel_root_z", "tip", (0, 0, 1), relative_to="root"),
    ]
    ins = list(s.inputs) + [Input("ag_z", "base_acceleration", (0, 0, 1)),
                            Input("ag_yz", "base_acceleration", (0, 1, 1))]
    return s.replace(points=pts, outputs=outs, inputs=ins, stiffness_proportional=BETA,
                     modal_damping=0.0)


@lru_cache(maxsize=None)
def _beam_basis():
    return modal_basis(_beam_model(), fmax_hz=CANT_MODES_HZ)


F_BEAM = np.linspace(1.0, 40.0, 80)      # around the first two bending modes


def _quantity(o, w):
    return {"displacement": 1.0, "velocity": 1j * w, "acceleration": -w ** 2}[o.quantity]


@lru_cache(maxsize=None)
def _beam_frfs():
    s, basis = _beam_model(), _beam_basis()
    d = frf_direct(s, F_BEAM)
    m = frf_modal(s, F_BEAM, basis=basis)
    # Modal superposition of the modes below 2500 Hz plus the static residual R of the
    # infinitely many truncated beam modes.  With C = beta K a truncated mode s responds
    # as phi phi^T / (omega_s^2 (1 + i beta omega) - omega^2); the static residual
    # replaces that by phi phi^T / omega_s^2.  Correcting R by 1/(1 + i beta omega)
    # (theory above) leaves an error ~ (omega / omega_trunc)^2 |R| ~ 1e-10 of the peak.
    w = TWO_PI * F_BEAM
    corr = np.empty_like(m.values)
    for oi, name in enumerate(m.outputs):
        q = _quantity(s.output(name), w)
        corr[:, oi, :] = (q * (1.0 / (1.0 + 1j * BETA * w) - 1.0))[:, None] * \
            basis.residual[oi][None, :]
    return d, m, corr


def _columns(res, kind, system):
    return [j for j, i in enumerate(res.inputs) if system.input(i).kind == kind]


def test_direct_vs_modal_beam_model_force_inputs():
    # Tolerance 1e-8 of the peak (specified), after the residual correction above.
    s, basis = _beam_model(), _beam_basis()
    assert basis.residual is not None and basis.omega.size >= 12
    d, m, corr = _beam_frfs()
    cols = _columns(d, "force", s)
    sub = lambda H: H[:, :, cols]  # noqa: E731
    _assert_close(sub(m.values + corr), sub(d.values), s,
                  type(d)(d.frequency_hz, sub(d.values), d.outputs,
                          [d.inputs[j] for j in cols], "direct"), 1e-8)
    # without the correction the difference is the documented static-residual
    # approximation, ~ beta omega |R| (here < 1e-5 of the peak)
    _assert_close(sub(m.values), sub(d.values), s,
                  type(d)(d.frequency_hz, sub(d.values), d.outputs,
                          [d.inputs[j] for j in cols], "direct"), 1e-5)


def test_direct_vs_modal_beam_model_base_acceleration():
    # Same comparison for base-acceleration inputs (inertia load -rho A a_g along the
    # beam, -m a_g on the tip block).  Tolerance 1e-8 of the peak (specified).
    s = _beam_model()
    d, m, corr = _beam_frfs()
    cols = _columns(d, "base_acceleration", s)
    sub = lambda H: H[:, :, cols]  # noqa: E731
    _assert_close(sub(m.values + corr), sub(d.values), s,
                  type(d)(d.frequency_hz, sub(d.values), d.outputs,
                          [d.inputs[j] for j in cols], "direct"), 1e-8)


def test_modal_residual_of_beam_converges():
    # The static residual R = H0 - sum_s phi phi^T / omega_s^2 of a cantilever must
    # shrink as modes are added (the modal series of the static flexibility converges:
    # the x-z bending terms decay like 1/n^4).  With every mode below 2500 Hz,
    # |R| < 1e-3 |H0| for each channel (estimate for the slowest, tip load: 3e-4).
    s, basis = _beam_model(), _beam_basis()
    names = [o.name for o in s.outputs if o.quantity == "displacement" and o.relative_to]
    rows = [basis.outputs.index(n) for n in names]
    H0 = frf_direct(s, [1e-6], None, names).values[0].real
    R = basis.residual[rows]
    for j, inp in enumerate(basis.inputs):
        big = np.abs(H0[:, j]) > 1e-3 * np.abs(H0[:, j]).max()
        rel = np.abs(R[big, j]) / np.abs(H0[big, j])
        assert rel.max() < 1e-3, (inp, dict(zip(np.array(names)[big], rel)))


def test_direct_vs_modal_massless_beam_is_exact():
    # a massless beam (rho = 0: a spring) carrying rigid bodies has finitely many modes;
    # with all of them superposition is exact: tolerance 1e-8 of the peak (specified).
    from mstmm.elements import Beam
    J = (0.02, 0.03, 0.04)
    els = [Beam(id=1, start=(0, 0, 0), end=(0.5, 0, 0), rho=0.0, A=2e-4, Iy=1e-9, Iz=3e-9,
                J=2e-9, y_axis=(0, 1, 0)),
           RigidBody(id=2, mass=2.0, cm=(0.55, 0.02, 0.01), inertia=J),
           RigidBody(id=3, mass=1.0, cm=(0.7, -0.05, 0.03), inertia=(0.01, 0.012, 0.015)),
           Hinge(id=10, between=("ground", 1), at=(0, 0, 0)),
           Hinge(id=11, between=(1, 2), at=(0.5, 0, 0)),
           Hinge(id=12, between=(2, 3), at=(0.65, 0, 0.02), k=(2e5, 3e5, 4e5),
                 kr=(2e3, 3e3, 4e3))]
    pts = [NamedPoint("a", 2, (0.6, 0.0, 0.0)), NamedPoint("b", 3, (0.75, -0.05, 0.05)),
           NamedPoint("beam_mid", 1, (0.25, 0, 0))]
    ins = [Input("Fa", "force", (0.2, 0.5, 1.0), "a"), Input("Mb", "moment", (1, 0, 0), "b"),
           Input("ag", "base_acceleration", (0.3, 1.0, 0.2))]
    outs = [Output("xa", "a", (0, 0, 1)), Output("vb", "b", (0, 1, 0), "velocity"),
            Output("ab", "b", (1, 1, 0), "acceleration"),
            Output("b_rel_a", "b", (0, 0, 1), relative_to="a"),
            Output("mid", "beam_mid", (0, 1, 1))]
    s = System(elements=els, points=pts, inputs=ins, outputs=outs,
               stiffness_proportional=BETA)
    oracle = GlobalModel(s).frequencies_hz()
    assert oracle.size == 12
    basis = modal_basis(s, fmax_hz=1.05 * oracle.max())
    assert basis.omega.size == 12
    # complete modes: the static residual is round-off (~1e-14 |H0|) ...
    H0 = frf_direct(s, [1e-7], ["Fa", "Mb"], ["xa", "b_rel_a", "mid"]).values[0].real
    rows = [basis.outputs.index(n) for n in ("xa", "b_rel_a", "mid")]
    assert np.abs(basis.residual[rows][:, :2]).max() < 1e-8 * np.abs(H0).max()
    # ... and it is left out here, because acceleration outputs multiply it by omega^2
    # (1e-14 |H0| x omega^2 ~ 1e-6 of the acceleration peak at 1.2 kHz)
    bare = dataclasses.replace(basis, residual=None)
    f = np.linspace(0.5, 1.2 * oracle.max(), 200)
    d = frf_direct(s, f)
    m = frf_modal(s, f, basis=bare)
    _assert_close(m.values, d.values, s, d, 1e-8)


# ------------------------------------------------------------------------ statics
def test_static_flexibility_of_spring_mass_chain():
    # Source: fixed-free chain of springs k in series, force F on the last mass:
    # z_i = i F / k (spring_mass_chain.toml header).  Base acceleration a_g: spring j
    # carries (N - j + 1) m a_g, so z_5 - z_1 = -(m a_g / k)(4 + 3 + 2 + 1).
    # Tolerance 1e-9 relative: at f = 1e-6 Hz the dynamic terms are (omega^2 m / k) ~ 1e-14
    s = load_model(examples_dir() / "spring_mass_chain.toml")
    outs = [Output(f"z{i}", f"m{i}", (0, 0, 1)) for i in range(1, 6)] + \
        [Output("z5_rel_m1", "m5", (0, 0, 1), relative_to="m1")]
    s = s.replace(outputs=outs)
    k, m = 1e5, 10.0
    H = frf_direct(s, [1e-6], ["F5_z"]).values[0, :, 0]
    np.testing.assert_allclose(H.real, [1 / k, 2 / k, 3 / k, 4 / k, 5 / k, 4 / k], rtol=1e-9)
    assert np.abs(H.imag).max() < 1e-9 * np.abs(H).max()
    Hb = frf_direct(s, [1e-6], ["ag_z"], ["z5_rel_m1"]).values[0, 0, 0]
    assert Hb.real == pytest.approx(-10 * m / k, rel=1e-9)


def test_static_compliance_of_cantilever_tip():
    # Source: cantilever tip compliance L^3 / (3 E I) (cantilever_beam.toml header:
    # 5.9524e-5 m/N along z, 1.4881e-5 m/N along y) and mid-span 5 L^3 / (48 E I).
    # Tolerance 1e-9 relative: the exact beam matrix at f = 1e-6 Hz.
    s = load_model(examples_dir() / "cantilever_beam.toml")
    E, L = 2.1e11, 1.0
    Iy, Iz = 2.6666667e-8, 1.0666667e-7
    H = frf_direct(s, [1e-6], ["F_tip_z", "F_tip_y"], ["tip_z", "tip_y", "mid_z"]).values[0]
    np.testing.assert_allclose(H.real, [[L ** 3 / (3 * E * Iy), 0.0],
                                        [0.0, L ** 3 / (3 * E * Iz)],
                                        [5 * L ** 3 / (48 * E * Iy), 0.0]],
                               rtol=1e-9, atol=1e-9 * L ** 3 / (3 * E * Iy))


def test_static_base_acceleration_of_cantilever():
    # Source: cantilever under its own uniform inertia load q = rho A a_g plus the tip
    # block's m_tip a_g at the tip (Euler-Bernoulli statics, e.g. Gere & Timoshenko
    # table G-1): w(x) = q x^2 (6 L^2 - 4 L x + x^2) / (24 E I) + P x^2 (3 L - x) / (6 E I),
    # directed against a_g.  The clamped end does not move at all.
    # Tolerance 1e-9 relative: exact beam matrices at f = 1e-6 Hz.
    s = _beam_model()
    E, L, Iy = 2.1e11, 1.0, 2.6666667e-8
    q, P = 7850.0 * 8.0e-4, 0.1
    EI = E * Iy

    def w(x):
        return -(q * x ** 2 * (6 * L ** 2 - 4 * L * x + x ** 2) / (24 * EI)
                 + P * x ** 2 * (3 * L - x) / (6 * EI))
    names = ["tip_rel_root_z", "mid_rel_root_z", "tip_rel_mid_z"]
    H = frf_direct(s, [1e-6], ["ag_z"], names).values[0, :, 0].real
    np.testing.assert_allclose(H, [w(L), w(0.5), w(L) - w(0.5)], rtol=1e-9)


# --------------------------------------------------------------- state-space model
@lru_cache(maxsize=None)
def _loop_model():
    # portal frame (closed loop); outputs along x only (y is uncoupled from F_x / ag_x
    # by symmetry, so y channels are pure round-off)
    s = load_model(examples_dir() / "closed_loop.toml")
    outs = [o for o in s.outputs if o.name != "beam_mid_acc_y"] + [
        Output("beam_mid_acc_x", "beam_mid", (1, 0, 0), quantity="acceleration"),
        Output("beam_mid_vel_x", "beam_mid", (1, 0, 0), quantity="velocity"),
        Output("sway_acc_x", "beam_mid", (1, 0, 0), quantity="acceleration",
               relative_to="base_centre")]
    return s.replace(outputs=outs)


def _ss_case(which):
    if which == "rigid":
        return _rigid_model(), _rigid_basis(), F_RIGID[::5]
    if which == "beam":
        return _beam_model(), _beam_basis(), F_BEAM[::4]
    s = _loop_model()
    # 6 of the 24 modes: a large static residual
    return s, modal_basis(s, fmax_hz=200.0), np.linspace(1.0, 200.0, 60)


CASES = ["rigid", "beam", "closed_loop"]


@pytest.mark.parametrize("which", CASES)
def test_state_space_frf_equals_modal_frf_without_residual(which):
    # Source: C (i w - A)^-1 B + D is an exact rewriting of the modal sum (same basis).
    # Tolerance 1e-9 of the peak (specified): one 2m x 2m solve per frequency.
    s, basis, f = _ss_case(which)
    bare = dataclasses.replace(basis, residual=None)
    ss = modal_state_space(s, basis=bare)
    m = frf_modal(s, f, basis=bare)
    H = ss.frf(f)
    assert H.shape == m.values.shape
    _assert_close(H, m.values, s, m, 1e-9)
    # base-acceleration inputs with absolute displacement/velocity outputs need the
    # ground's velocity and displacement as extra states
    n_base = sum(i.kind == "base_acceleration" for i in s.inputs)
    need = any(o.relative_to is None and o.quantity != "acceleration" for o in s.outputs)
    assert ss.A.shape[0] == 2 * basis.omega.size + (2 * n_base if need else 0)
    assert ss.C.shape == (len(s.outputs), ss.A.shape[0])
    assert ss.D.shape == (len(s.outputs), len(s.inputs))


@pytest.mark.parametrize("which", CASES)
def test_state_space_frf_equals_modal_frf_displacement_outputs(which):
    # with the static residual (in D of displacement rows, modal_state_space docstring);
    # tolerance 1e-9 of the peak as above
    s, basis, f = _ss_case(which)
    ss = modal_state_space(s, basis=basis)
    m = frf_modal(s, f, basis=basis)
    rows = [k for k, o in enumerate(m.outputs) if s.output(o).quantity == "displacement"]
    assert rows
    sub = type(m)(f, m.values[:, rows], [m.outputs[k] for k in rows], m.inputs, "modal")
    _assert_close(ss.frf(f)[:, rows], sub.values, s, sub, 1e-9)


@pytest.mark.parametrize("which", CASES)
def test_state_space_frf_equals_modal_frf(which):
    # modal_state_space(...).frf(f) == frf_modal(..., residual_on="displacement") to 1e-9
    # of the peak, every output quantity, default basis (with the static residual).  A
    # state space cannot carry the residual's i w R / -w^2 R in velocity/acceleration rows
    # (it would need input derivatives); frf_modal's default applies it there too, which
    # is the more accurate FRF (test_direct_vs_modal_*), so the identity is against the
    # displacement-only variant (response.frf_modal docstring).
    s, basis, f = _ss_case(which)
    ss = modal_state_space(s, basis=basis)
    m = frf_modal(s, f, basis=basis, residual_on="displacement")
    _assert_close(ss.frf(f), m.values, s, m, 1e-9)


# ----------------------------------------------------------------- single DOF
@pytest.mark.parametrize("kind", ["rigid", "lumped_mass"])
def test_single_dof_closed_form(kind):
    # Source: mass-spring-dashpot, H = 1 / (k - m w^2 + i c w),
    # |H| = 1 / sqrt((k - m w^2)^2 + (c w)^2).  The hinge sits at the centre of mass and is
    # rigid in every other direction, so the x motion is exactly one DOF.
    # Tolerance 1e-10 relative: one small complex solve per frequency.
    m, k, c = 4.0, 2.5e5, 120.0
    inertia = (0.1, 0.2, 0.25) if kind == "rigid" else (0.0, 0.0, 0.0)
    at = (0.1, 0.2, 0.3)
    s = System(elements=[RigidBody(id=1, kind=kind, mass=m, cm=at, inertia=inertia),
                         Hinge(id=2, between=("ground", 1), at=at, k=(k, INF, INF),
                               kr=(INF, INF, INF), c=(c, 0.0, 0.0))],
               points=[NamedPoint("p", 1, at)],
               inputs=[Input("F", "force", (1, 0, 0), "p")],
               outputs=[Output("x", "p", (1, 0, 0)),
                        Output("v", "p", (1, 0, 0), quantity="velocity"),
                        Output("a", "p", (1, 0, 0), quantity="acceleration")])
    f = np.concatenate([np.linspace(0.1, 80.0, 157), [np.sqrt(k / m) / TWO_PI]])
    w = TWO_PI * f
    exact = 1.0 / (k - m * w ** 2 + 1j * c * w)
    H = frf_direct(s, f).values
    np.testing.assert_allclose(np.abs(H[:, 0, 0]),
                               1 / np.sqrt((k - m * w ** 2) ** 2 + (c * w) ** 2), rtol=1e-10)
    np.testing.assert_allclose(H[:, 0, 0], exact, rtol=1e-10)
    np.testing.assert_allclose(H[:, 1, 0], 1j * w * exact, rtol=1e-10)
    np.testing.assert_allclose(H[:, 2, 0], -w ** 2 * exact, rtol=1e-10)
    # modal superposition of the single mode with C_s = c is exact as well (the other
    # five DOF are constrained: one mode)
    basis = modal_basis(s, fmax_hz=2 * np.sqrt(k / m) / TWO_PI)
    assert basis.omega.size == 1
    assert basis.zeta[0] == pytest.approx(c / (2 * np.sqrt(k * m)), rel=1e-10)
    Hm = frf_modal(s, f, basis=basis).values
    np.testing.assert_allclose(Hm[:, 0, 0], exact, rtol=1e-10)
