"""Model updating (mstmm.calibrate) on a model with a known answer."""

import numpy as np
import pytest

from mstmm import Hinge, RigidBody, System
from mstmm.calibrate import Parameter, apply, calibrate, load_spec
from mstmm.elements import ModelError
from mstmm.global_form import GlobalModel

INF = np.inf


def _chain(k1=1e6, k2=4e5):
    # two masses in series along z (other directions rigid): a 2-DOF chain
    els = [RigidBody(1, "m1", mass=10.0, cm=[0, 0, 0.1], inertia=[1, 1, 1]),
           RigidBody(2, "m2", mass=5.0, cm=[0, 0, 0.3], inertia=[1, 1, 1]),
           Hinge(10, (1, "ground"), at=[0, 0, 0.1], k=[INF, INF, k1], kr=[INF] * 3),
           Hinge(11, (2, 1), at=[0, 0, 0.3], k=[INF, INF, k2], kr=[INF] * 3)]
    return System(tuple(els), name="chain")


def _freqs(system):
    return GlobalModel(system).frequencies_hz(fmin_hz=1e-9)


def test_recovers_known_stiffnesses():
    # the "test" frequencies come from the same model with k1 x 1.1 and k2 x 0.95, so the
    # answer is known (near the prior: the 2-DOF inverse eigenvalue problem has a second,
    # distant solution -- seen at k1 x 0.96, k2 x 1.08 for a target of 1.3 / 0.8);
    # 1e-4 tolerance: the regularisation (1e-8) biases by ~1e-8
    truth = _freqs(_chain(1.1e6, 3.8e5))
    params = [Parameter("k1", ((10, "k", 2),), 0.2, 5.0),
              Parameter("k2", ((11, "k", 2),), 0.2, 5.0)]
    res = calibrate(_chain(), params, truth, regularisation=1e-8, extra_modes=0)
    np.testing.assert_allclose(res.theta, [1.1, 0.95], rtol=1e-4)
    assert res.max_error_pct < 1e-3
    assert res.in_order
    assert np.all(res.mac_to_prior > 0.9)
    text = res.report()
    assert "k1" in text and "fitted" in text


def test_bounds_are_respected():
    # asking for frequencies the bounds cannot reach stops at the bound, not beyond
    truth = 3.0 * _freqs(_chain())          # needs x9 stiffness
    params = [Parameter("k1", ((10, "k", 2),), 0.5, 2.0),
              Parameter("k2", ((11, "k", 2),), 0.5, 2.0)]
    res = calibrate(_chain(), params, truth, regularisation=1e-8, extra_modes=0)
    assert np.all(res.theta <= 2.0 + 1e-9) and np.all(res.theta >= 0.5 - 1e-9)
    assert "AT BOUND" in res.report()


def test_apply_scales_the_named_fields_only():
    s = apply(_chain(), [Parameter("m", ((1, "mass", None),), 0.5, 2.0)], [1.5])
    assert s.element(1).mass == pytest.approx(15.0)
    np.testing.assert_allclose(np.diag(s.element(1).inertia), [1.5] * 3)
    assert s.element(2).mass == 5.0


def test_cm_and_inertia_parameters():
    # cm: the offset from the anchor is scaled (0.1 m above z = 0 -> 0.12 m) and the mass
    # is redistributed, not moved: the second moments about the anchor stay, so the
    # inertia about the new centre of mass drops by the parallel-axis terms,
    # I_xx' = 1 + 10 (0.1^2 - 0.12^2) = 0.956 (I_zz: r on the z axis, no change);
    # inertia: the tensor only, at constant mass
    cm = Parameter("depth", ((1, "cm", 2),), 0.5, 3.0, anchor=(0.0, 0.0, 0.0))
    gy = Parameter("gyration", ((2, "inertia", None),), 0.5, 2.0)
    s = apply(_chain(), [cm, gy], [1.2, 0.5])
    np.testing.assert_allclose(s.element(1).cm, [0, 0, 0.12])
    np.testing.assert_allclose(np.diag(s.element(1).inertia), [0.956, 0.956, 1.0],
                               rtol=1e-12)
    assert s.element(2).mass == 5.0
    np.testing.assert_allclose(np.diag(s.element(2).inertia), [0.5] * 3)
    with pytest.raises(ModelError, match="anchor"):
        Parameter("depth", ((1, "cm", 2),), 0.5, 3.0)


def test_cm_keeps_the_second_moments_about_the_anchor():
    # off-axis anchor and a full tensor: J_A = I_cm + m (|r|^2 1 - r r^T) is invariant
    from mstmm.calibrate import _point_inertia
    b = RigidBody(1, mass=7.0, cm=[0.03, -0.02, 0.25],
                  inertia=[[0.9, 0.05, -0.02], [0.05, 1.1, 0.03], [-0.02, 0.03, 0.7]])
    s0 = System((b, Hinge(10, (1, "ground"), at=[0, 0, 0], k=[1e6] * 3, kr=[1e5] * 3)))
    anchor = np.array([0.01, 0.02, 0.3])
    for idx, t in ((2, 1.6), (0, 0.4), (1, 2.5)):
        s = apply(s0, [Parameter("c", ((1, "cm", idx),), 0.2, 3.0, anchor=tuple(anchor))],
                  [t])
        b1 = s.element(1)
        r0, r1 = b.cm - anchor, b1.cm - anchor
        assert r1[idx] == pytest.approx(t * r0[idx])
        np.testing.assert_allclose(
            b1.inertia + b1.mass * _point_inertia(r1), b.inertia + b.mass * _point_inertia(r0),
            rtol=0, atol=1e-14)
        assert b1.mass == b.mass


def test_cm_moving_mass_about_the_pivot_changes_no_frequency():
    # a body on a torsion spring about z at the anchor: its inertia about the pivot is
    # what the frequency sees, and a cm factor keeps it -- so the frequency does not
    # move (the old "teleported" cm raised J_zz by m (r'^2 - r^2), 22 % here)
    box = None
    body = RigidBody(1, mass=10.0, cm=[0.1, 0, 0], inertia=[0.03, 0.05, 0.05], bounds=box)
    s0 = System((body, Hinge(10, (1, "ground"), at=[0, 0, 0], k=[INF] * 3,
                             kr=[INF, INF, 100.0])))
    s1 = apply(s0, [Parameter("arm", ((1, "cm", 0),), 0.5, 2.0, anchor=(0, 0, 0))], [1.1])
    f0, f1 = _freqs(s0)[0], _freqs(s1)[0]
    assert f1 == pytest.approx(f0, rel=1e-10)


def test_mode_weights_shift_the_compromise():
    # one parameter, two modes it cannot both match: weighting mode 2 moves the fit
    # toward mode 2's own solution (the unweighted fit sits between the two)
    truth = _freqs(_chain()) * np.array([1.2, 1.0])
    params = [Parameter("k1", ((10, "k", 2),), 0.2, 5.0)]
    plain = calibrate(_chain(), params, truth, regularisation=1e-8, extra_modes=0)
    heavy = calibrate(_chain(), params, truth, weights=[1.0, 10.0], regularisation=1e-8,
                      extra_modes=0)
    assert abs(heavy.errors_pct[1]) < abs(plain.errors_pct[1])
    assert abs(heavy.errors_pct[0]) > abs(plain.errors_pct[0])


def test_bad_mode_weights_name_the_field(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text('[calibration]\nmode_weights = { ten = 2.0 }\n')
    with pytest.raises(ModelError, match="mode_weights") as err:
        load_spec(spec)
    assert "spec.toml" in str(err.value)


def test_bad_parameter_bounds():
    with pytest.raises(ModelError, match="lower"):
        Parameter("x", ((10, "k", 2),), 1.5, 2.0)


def test_bundled_spec_loads():
    from mstmm.modelfile import load_model, package_file
    spec = load_spec(package_file("ufcmt_calibration.toml"))
    assert spec["prior"].name == "ufcmt_prior.toml" and spec["prior"].exists()
    # fewer parameters than measured frequencies (issue 9: no more than the data determine)
    assert 10 <= len(spec["params"]) < 18
    # the shapes the waviness paper names (3.3): modes 12, 14, 17
    assert sorted(t.mode for t in spec["shapes"]) == [12, 14, 17]
    # the ambient paper's bearing maxima (3.4) bound every bearing parameter: prior value
    # x upper bound <= maximum (1e-9: round-off of the written factors)
    prior = load_model(spec["prior"])
    maxima = {(34, "k", 2): 2336.04e6, (34, "kr", 0): 9.865e6, (34, "kr", 1): 9.865e6,
              (19, "k", 0): 748.36e6 / 2, (19, "k", 1): 748.36e6 / 2,
              (26, "k", 0): 748.36e6 / 2, (26, "k", 1): 748.36e6 / 2}
    bearing_params = 0
    for p in spec["params"]:
        for eid, fld, idx in p.targets:
            if (eid, fld, idx) in maxima:
                bearing_params += 1
                value = getattr(prior.element(eid), fld)[idx]
                assert value * p.upper <= maxima[(eid, fld, idx)] * (1 + 1e-9), p.name
    assert bearing_params >= 3
    # a start value (set near a measured mode) is not a prior: no pull toward it
    starts = [p for p in spec["params"] if "START VALUE" in p.note]
    assert starts and all(not p.regularise for p in starts)
    assert all(p.regularise for p in spec["params"] if "START VALUE" not in p.note)

def test_shape_target_is_reported():
    from mstmm.calibrate import ShapeTarget
    truth = _freqs(_chain(1.1e6, 3.8e5))
    params = [Parameter("k1", ((10, "k", 2),), 0.2, 5.0),
              Parameter("k2", ((11, "k", 2),), 0.2, 5.0)]
    # in mode 2 of this chain (at the fitted stiffnesses) m2 carries ~30 % of the energy
    res = calibrate(_chain(), params, truth, regularisation=1e-8, extra_modes=0,
                    shapes=[ShapeTarget(2, 2, ("z",), 0.2)])
    assert any("shape target mode 2" in n and ": met" in n for n in res.notes), res.notes
    res = calibrate(_chain(), params, truth, regularisation=1e-8, extra_modes=0,
                    shapes=[ShapeTarget(2, 2, ("z",), 0.95, weight=1e-3)])
    assert any("shape target mode 2" in n and "NOT met" in n for n in res.notes), res.notes


# --------------------------------------------------------------- the analytic Jacobian
def _mixed():
    # a beam between two rigid bodies on elastic hinges, every parameter kind on it
    from mstmm import Beam
    beam = Beam(20, start=[0, 0, 0.4], end=[0, 0, 0.9], E=2.1e11, G=8.1e10, rho=7850,
                A=2e-3, Iy=4e-7, Iz=3e-7, J=6e-7)
    els = [RigidBody(1, mass=40.0, cm=[0.02, 0.01, 0.2], inertia=[2.0, 2.5, 3.0]),
           RigidBody(2, mass=8.0, cm=[0.05, -0.02, 1.0], inertia=[0.3, 0.4, 0.5]),
           beam,
           Hinge(10, (1, "ground"), at=[0, 0, 0], k=[2e7, 3e7, 5e7], kr=[4e6, 5e6, 6e6]),
           Hinge(11, (20, 1), at=[0, 0, 0.4], k=[8e8, 8e8, 9e8], kr=[1e7, 2e7, 3e7]),
           Hinge(12, (2, 20), at=[0, 0, 0.9], k=[INF, INF, 4e8], kr=[5e6, 6e6, INF])]
    params = [Parameter("ground k_z", ((10, "k", 2),), 0.5, 2.0),
              Parameter("ground kr", ((10, "kr", None),), 0.5, 2.0),
              Parameter("top mass", ((2, "mass", None),), 0.5, 2.0),
              Parameter("base inertia", ((1, "inertia", None),), 0.5, 2.0),
              Parameter("base arm", ((1, "arm_inertia", 0),), 0.5, 2.0),
              Parameter("base depth", ((1, "cm", 2),), 0.5, 2.0, anchor=(0.0, 0.0, 0.4)),
              Parameter("joint kr_x", ((11, "kr", 0),), 0.5, 2.0),
              Parameter("beam E", ((20, "E", None),), 0.5, 2.0),
              Parameter("top joint k_z", ((12, "k", 2),), 0.5, 2.0),
              Parameter("damping", ((10, "c", 0),), 0.5, 2.0)]
    return System(tuple(els), name="mixed"), params


def test_analytic_jacobian_equals_finite_differences():
    # the residual's derivative in ln(theta): frequencies (Hellmann-Feynman), the
    # one-sided band penalty and a shape-target fraction (Nelson's eigenvector
    # derivative); 1e-6: central differences of the residual at h = 1e-6 are good to
    # ~1e-8, the element-matrix differences inside the analytic one to ~1e-9
    from mstmm.calibrate import ShapeTarget, _Evaluator, _Fit, _shape_mask
    system, params = _mixed()
    ev = _Evaluator(system, params, 4, 8)
    f0 = ev.solve(np.zeros(len(params))).f
    shapes = [ShapeTarget(2, 1, ("rx", "ry"), 0.99), ShapeTarget(1, 2, ("x",), 0.99)]
    masks = [_shape_mask(ev.labels, t.body, t.directions) for t in shapes]
    fit = _Fit(ev, f0[:5] * 1.05, np.ones(5), 8, 1.2 * f0[5], 1.0, shapes, masks, 1e-3)
    x = np.linspace(-0.2, 0.25, len(params))
    J = fit.jac(x)
    h = 1e-6
    Jfd = np.column_stack([(fit.residual(x + h * e) - fit.residual(x - h * e)) / (2 * h)
                           for e in np.eye(len(params))])
    np.testing.assert_allclose(J, Jfd, rtol=0, atol=1e-6 * np.abs(Jfd).max())
    assert np.all(J[:, -1][:-len(params)] == 0.0)       # damping moves no frequency
    assert np.abs(J[5:8]).max() > 0                      # the band penalty is active
    assert np.abs(J[8:10]).max() > 0                     # both shape targets are active


def test_linear_parameters_are_recognised():
    from mstmm.calibrate import _Evaluator
    system, params = _mixed()
    ev = _Evaluator(system, params, 4, 8)
    lin = {p.name: ok for p, ok in zip(params, ev.linear)}
    # on body 1: inertia and arm interact, cm moves the points of hinges 10 and 11 (so
    # their stiffness and damping factors are rebuilt too)
    assert not lin["base inertia"] and not lin["base arm"] and not lin["base depth"]
    assert not lin["ground k_z"] and not lin["ground kr"] and not lin["joint kr_x"]
    assert not lin["damping"]
    assert lin["top mass"] and lin["beam E"] and lin["top joint k_z"]


def test_fd_and_analytic_jacobians_reach_the_same_fit():
    truth = _freqs(_chain(1.1e6, 3.8e5))
    params = [Parameter("k1", ((10, "k", 2),), 0.2, 5.0),
              Parameter("k2", ((11, "k", 2),), 0.2, 5.0)]
    a = calibrate(_chain(), params, truth, regularisation=1e-8, extra_modes=0)
    f = calibrate(_chain(), params, truth, regularisation=1e-8, extra_modes=0,
                  jacobian="fd")
    np.testing.assert_allclose(a.theta, f.theta, rtol=1e-5)
    assert a.jacobian == "analytic" and f.jacobian == "fd"
    assert f.evaluations > a.evaluations
    with pytest.raises(ValueError, match="jacobian"):
        calibrate(_chain(), params, truth, jacobian="exact")


def _two_oscillators(k_a=1e6, k_b=4e6):
    # two bodies on their own springs (z only), weakly coupled: the shapes stay distinct
    els = [RigidBody(1, "a", mass=10.0, cm=[0, 0, 0.1], inertia=[1, 1, 1]),
           RigidBody(2, "b", mass=10.0, cm=[1, 0, 0.1], inertia=[1, 1, 1]),
           Hinge(10, (1, "ground"), at=[0, 0, 0.1], k=[INF, INF, k_a], kr=[INF] * 3),
           Hinge(11, (2, "ground"), at=[1, 0, 0.1], k=[INF, INF, k_b], kr=[INF] * 3),
           Hinge(12, (2, 1), at=[0.5, 0, 0.1], k=[INF, INF, 1e4], kr=[INF] * 3)]
    return System(tuple(els), name="two oscillators")


def test_pairing_follows_the_shapes_through_a_crossing():
    # prior: a at ~50 Hz, b at ~100 Hz.  Measured: b at 80 Hz and a at 120 Hz, i.e. the
    # test's first mode is the prior's second (pairing [2, 1]); the fit must move a
    # past b.  After the crossing the pairing follows the shapes (MAC tracking) and the
    # fit reaches the truth; rtol 1e-3: the weak coupling spring (1e4 against 1e6) is
    # not fitted and shifts the modes by ~1e-4
    truth = _freqs(_two_oscillators(1e6 * (120 / 50.33) ** 2, 4e6 * (80 / 100.6) ** 2))
    f0 = _freqs(_two_oscillators())
    assert f0[0] < truth[0] < f0[1] < truth[1]
    params = [Parameter("k_a", ((10, "k", 2),), 0.2, 10.0),
              Parameter("k_b", ((11, "k", 2),), 0.2, 10.0)]
    res = calibrate(_two_oscillators(), params, truth, regularisation=1e-10,
                    extra_modes=0, pairing=[2, 1])
    assert res.max_error_pct < 0.1, res.report()
    # the test's first mode (b, 80 Hz) is now the model's first mode, a is the second
    assert list(res.pairing) == [0, 1]
    assert any("pairing follows the shapes" in n for n in res.notes)
    assert np.all(res.mac_to_prior > 0.99)      # each mode kept its prior shape


def test_start_values_are_not_pulled_toward():
    # a factor with regularise=False feels no Tikhonov term: with a strong regularisation
    # (lambda = 1) the regularised fit is held near the prior and misses the test by
    # percent; the unregularised one fits it exactly (to the optimiser's tolerance; the
    # 2-DOF inverse problem has two exact solutions, so the factors are not compared)
    truth = _freqs(_chain(1.3e6, 4e5))
    errors = {}
    for reg in (True, False):
        params = [Parameter("k1", ((10, "k", 2),), 0.2, 5.0, regularise=reg),
                  Parameter("k2", ((11, "k", 2),), 0.2, 5.0, regularise=reg)]
        res = calibrate(_chain(), params, truth, regularisation=1.0, extra_modes=0)
        errors[reg] = res.max_error_pct
    assert errors[True] > 1.0 and errors[False] < 1e-4, errors


def test_shape_target_over_several_bodies():
    # the fraction over a list of bodies is the sum of the single-body fractions
    from mstmm.calibrate import ShapeTarget, _fraction, _modes, _shape_mask
    s = _chain()
    f, V, W, _ = _modes(s, 2, 10)
    labels = _modes.labels
    one = [_fraction(V, W, 0, _shape_mask(labels, b, ("z",))) for b in (1, 2)]
    both = _fraction(V, W, 0, _shape_mask(labels, (1, 2), ("z",)))
    assert both == pytest.approx(sum(one), rel=1e-12) and both == pytest.approx(1, rel=1e-9)
    assert ShapeTarget(1, [1, 2], ("z",), 0.5).body == (1, 2)
    with pytest.raises(ModelError):
        ShapeTarget(1, ["a"], ("z",), 0.5)
