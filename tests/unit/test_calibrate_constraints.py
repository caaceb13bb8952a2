"""Calibration (issue 9): realizable bodies, explicit pairing and unmeasured modes,
identifiability, shape and MAC constraints -- on small models whose answer is known."""

import dataclasses

import numpy as np
import pytest

from mstmm import Hinge, RigidBody, System
from mstmm.calibrate import (Parameter, ShapeTarget, _Evaluator, _Fit, _modes,
                             _fraction, _shape_mask, apply, calibrate, physical_margin)
from mstmm.elements import ModelError
from mstmm.global_form import GlobalModel

INF = np.inf
BOX = [[-0.1, -0.1, -0.05], [0.1, 0.1, 0.05]]


def _freqs(system):
    return GlobalModel(system).frequencies_hz(fmin_hz=1e-9)


def _torsion(k=100.0, bounds=None):
    # a disc on a torsion spring about z through its centre of mass: one mode,
    # omega^2 = k / I_zz.  In BOX (10 kg): S = tr(I)/2 - I_ii = (0.025, 0.025, 0.005)
    # against the largest variances m (max - c)(c - min) = (0.1, 0.1, 0.025): the
    # margins 1 - S/cap = (0.75, 0.75, 0.8), so scaling the inertia by t stays
    # realizable up to t = 4 (x and y reach the box first)
    els = [RigidBody(1, "disc", mass=10.0, cm=[0, 0, 0], inertia=[0.03, 0.03, 0.05],
                     bounds=bounds),
           Hinge(10, (1, "ground"), at=[0, 0, 0], k=[INF] * 3, kr=[INF, INF, k])]
    return System(tuple(els), name="torsion")


def _chain(k=(1e6, 4e5, 6e5), m=(10.0, 5.0, 8.0)):
    # masses in series along z (other directions rigid)
    n = len(m)
    els = [RigidBody(i + 1, f"m{i + 1}", mass=m[i], cm=[0, 0, 0.1 + 0.2 * i],
                     inertia=[1, 1, 1]) for i in range(n)]
    els += [Hinge(10 + i, (i + 1, "ground" if i == 0 else i), at=[0, 0, 0.2 * i],
                  k=[INF, INF, k[i]], kr=[INF] * 3) for i in range(n)]
    return System(tuple(els), name="chain")


# ------------------------------------------------------------------ realizability
def test_fit_stops_at_the_realizable_limit():
    # the test frequency asks for 6 x the disc's inertia; unconstrained, the fit finds
    # it (1e-4: regularisation 1e-8), but in its box the disc can have at most 4 x
    # (margin 0 at t = 4, the fit's floor 0.01 at t = 3.96): the fit stops there
    truth = _freqs(_torsion()) / np.sqrt(6.0)
    p = [Parameter("disc inertia", ((1, "inertia", None),), 0.2, 10.0)]
    free = calibrate(_torsion(), p, truth, regularisation=1e-8, extra_modes=0)
    assert free.theta[0] == pytest.approx(6.0, rel=1e-4)
    res = calibrate(_torsion(bounds=BOX), p, truth, regularisation=1e-8, extra_modes=0)
    m = res.margins[1]
    # the fit keeps every margin >= half the floor (0.005) and pushes against it (the
    # soft penalty leaves < 1e-4 of the 0.01 floor)
    assert m.min() >= 0.005 and m.min() < 0.0101
    assert 3.95 < res.theta[0] < 3.965
    assert res.system.element(1).realizability_margins().min() >= 0
    assert any(c["kind"] == "realizable" and c["met"] for c in res.constraints)
    assert res.max_error_pct > 10          # the price: the test cannot be met
    # the unconstrained answer is not a body that fits in the box: built by the
    # constructor, it is refused with the element and field named
    with pytest.raises(ModelError, match=r"element 1.*inertia"):
        apply(_torsion(bounds=BOX), p, [6.0])


def test_physical_margin_is_the_triangle_inequality():
    assert physical_margin(np.diag([1.0, 1.0, 2.0])) == pytest.approx(0.0, abs=1e-15)
    # a sphere: S_ii = I / 2 of tr(I) / 2 = 3 I / 2
    assert physical_margin(np.diag([1.0, 1.0, 1.0])) == pytest.approx(1 / 3)
    assert physical_margin(np.diag([1.0, 1.0, 2.2])) < 0          # I1 + I2 < I3


def test_unrealizable_prior_is_refused_at_load(tmp_path):
    prior = tmp_path / "prior.toml"
    prior.write_text("""
[model]
name = "bad"
[[rigid_body]]
id = 1
mass = 10.0
cm = [0.0, 0.0, 0.2]
inertia = [1.0, 1.0, 1.0]
bounds = [[-0.1, -0.1, 0.0], [0.1, 0.1, 0.1]]
[[hinge]]
id = 10
between = ["ground", 1]
at = [0.0, 0.0, 0.0]
k = [1e6, 1e6, 1e6]
kr = [1e5, 1e5, 1e5]
[[reference_mode]]
n = 1
frequency_hz = 10.0
""")
    spec = tmp_path / "spec.toml"
    spec.write_text('[calibration]\nprior = "prior.toml"\n[[parameter]]\nname = "k"\n'
                    'targets = [[10, "k"]]\n')
    from mstmm.calib_spec import calibrate_spec
    with pytest.raises(ModelError, match=r"element 1.*'cm'.*outside"):
        calibrate_spec(spec)


def _mixed_bounded():
    from test_calibrate import _mixed
    system, params = _mixed()
    by = dict(system.by_id)
    # tight boxes: body 1 margins 1 - S/cap ~ 0.3 at the prior
    by[1] = dataclasses.replace(by[1], bounds=[[-0.23, -0.2013, 0.0363],
                                               [0.27, 0.2213, 0.3637]])
    by[2] = dataclasses.replace(by[2], bounds=[[-0.2, -0.25, 0.8], [0.3, 0.2, 1.2]])
    return system.replace(elements=tuple(by[e.id] for e in system.elements)), params


def test_jacobian_with_margins_and_a_max_fraction_target():
    # margin rows (central differences of the algebraic margins) and a max_fraction
    # shape row against central differences of the whole residual; 1e-6 as in
    # test_calibrate.test_analytic_jacobian_equals_finite_differences
    system, params = _mixed_bounded()
    ev = _Evaluator(system, params, 4, 8)
    f0 = ev.solve(np.zeros(len(params))).f
    shapes = [ShapeTarget(4, 1, ("x",), 0.0, max_fraction=0.5),     # carries ~67 %
              ShapeTarget(1, 2, ("x",), 0.99)]
    masks = [_shape_mask(ev.labels, t.body, t.directions) for t in shapes]
    fit = _Fit(ev, f0[:5] * 1.05, np.ones(5), 8, 1.2 * f0[5], 1.0, shapes, masks, 1e-3,
               bodies=[1, 2])
    fit.floor = np.full_like(fit.floor, 0.5)       # make margin penalties active
    x = np.linspace(-0.2, 0.25, len(params))
    J = fit.jac(x)
    h = 1e-6
    Jfd = np.column_stack([(fit.residual(x + h * e) - fit.residual(x - h * e)) / (2 * h)
                           for e in np.eye(len(params))])
    np.testing.assert_allclose(J, Jfd, rtol=0, atol=1e-6 * np.abs(Jfd).max())
    n_sh, n_mg = 2, 14                              # 6 + 1 margins per body
    sh = J[5 + 3:5 + 3 + n_sh]
    mg = J[5 + 3 + n_sh:5 + 3 + n_sh + n_mg]
    assert np.abs(sh[0]).max() > 0                  # the max_fraction target is active
    assert np.abs(mg).max() > 0                     # margin penalties are active
    # mass, inertia, arm and cm factors of body 1 move its margins; hinge factors not
    names = [p.name for p in params]
    for j, nm in enumerate(names):
        if nm in ("ground k_z", "ground kr", "joint kr_x", "beam E", "damping"):
            assert np.all(mg[:, j] == 0), nm


def test_cm_factor_jacobian_with_the_parallel_axis_inertia():
    # a cm factor on a body with a mass factor and an inertia factor on it too (the
    # inertia factor is then not homogeneous); 1e-6 as above
    from test_calibrate import _mixed
    system, params = _mixed()
    params = params + [Parameter("base mass", ((1, "mass", None),), 0.5, 2.0)]
    ev = _Evaluator(system, params, 4, 8)
    names = [p.name for p in params]
    assert not ev.homogeneous[names.index("base inertia")]
    assert ev.homogeneous[names.index("base mass")]
    f0 = ev.solve(np.zeros(len(params))).f
    fit = _Fit(ev, f0[:5] * 1.05, np.ones(5), 8, 1.2 * f0[5], 1.0, [], [], 1e-3)
    x = np.linspace(-0.2, 0.25, len(params))
    J = fit.jac(x)
    h = 1e-6
    Jfd = np.column_stack([(fit.residual(x + h * e) - fit.residual(x - h * e)) / (2 * h)
                           for e in np.eye(len(params))])
    np.testing.assert_allclose(J, Jfd, rtol=0, atol=1e-6 * np.abs(Jfd).max())
    assert np.abs(J[:5, names.index("base depth")]).max() > 1e-3


# -------------------------------------------------------- pairing, unmeasured modes
def _truth3():
    return _freqs(_chain(k=(1.1e6, 4e5, 0.9 * 6e5)))


P3 = [Parameter("k1", ((10, "k", 2),), 0.2, 5.0),
      Parameter("k3", ((12, "k", 2),), 0.2, 5.0)]


def test_unmeasured_mode_is_allowed_in_the_band_and_reported():
    # the test saw modes 1 and 3 of a 3-mass chain whose k1 is 1.1 x and k3 0.9 x the
    # prior's: paired explicitly, with mode 2 declared unmeasured, the fit recovers both
    # factors (1e-4: regularisation 1e-8) and predicts mode 2 of the truth
    truth = _truth3()
    res = calibrate(_chain(), P3, truth[[0, 2]], pairing=[1, 3], unmeasured=[2],
                    regularisation=1e-8, extra_modes=0)
    np.testing.assert_allclose(res.theta, [1.1, 0.9], rtol=1e-4)
    assert res.pairing.tolist() == [0, 2]
    assert res.max_error_pct < 1e-3
    (u,) = res.unmeasured
    assert u["mode"] == 2
    assert u["frequency_hz"] == pytest.approx(truth[1], rel=1e-5)
    assert u["prior_hz"] == pytest.approx(_freqs(_chain())[1], rel=1e-9)
    assert np.all(res.mac_to_prior > 0.9)          # of prior modes 1 and 3
    assert "unmeasured model mode 2" in res.report()
    # not declared, mode 2 (in the band) gets the keep-above-the-band penalty, and the
    # fit is a compromise
    pen = calibrate(_chain(), P3, truth[[0, 2]], pairing=[1, 3], regularisation=1e-8,
                    extra_modes=0)
    assert pen.max_error_pct > 0.5
    assert not pen.unmeasured


def test_default_pairing_is_in_order():
    truth = _truth3()
    a = calibrate(_chain(), P3, truth[:2], regularisation=1e-8, extra_modes=1)
    b = calibrate(_chain(), P3, truth[:2], pairing=[1, 2], regularisation=1e-8,
                  extra_modes=1)
    np.testing.assert_array_equal(a.theta, b.theta)
    assert a.pairing.tolist() == [0, 1]


@pytest.mark.parametrize("kw, field", [
    (dict(pairing=[1]), "pairing"),
    (dict(pairing=[1, 1]), "pairing"),
    (dict(pairing=[0, 2]), "pairing"),
    (dict(pairing=[1, 3], unmeasured=[3]), "unmeasured"),
    (dict(mac_exempt={5: "x"}), "mac_exempt"),
])
def test_bad_pairing_names_the_field(kw, field):
    with pytest.raises(ModelError, match=field):
        calibrate(_chain(), P3, _truth3()[:2], extra_modes=0, **kw)


def test_shape_target_follows_the_pairing():
    # test mode 2 is model mode 3: the target's fraction is that of model mode 3
    truth = _truth3()
    t = ShapeTarget(2, 3, ("z",), 0.0)
    res = calibrate(_chain(), P3, truth[[0, 2]], pairing=[1, 3], unmeasured=[2],
                    regularisation=1e-8, extra_modes=0, shapes=[t])
    f, V, W, _ = _modes(res.system, 3, 10)
    mask = _shape_mask(_modes.labels, 3, ("z",))
    (c,) = [c for c in res.constraints if c["kind"] == "shape"]
    assert c["fraction"] == pytest.approx(_fraction(V, W, 2, mask), abs=1e-9)
    assert c["fraction"] != pytest.approx(_fraction(V, W, 1, mask), abs=1e-3)


# --------------------------------------------------------------- identifiability
def test_unidentified_direction_is_refused_and_named():
    # omega^2 = k / I: the frequency sees only k / I, so ln k + ln I is a direction the
    # data cannot determine (sigma = 0) and calibrate refuses it
    p = [Parameter("spring", ((10, "kr", 2),), 0.5, 2.0),
         Parameter("disc inertia", ((1, "inertia", None),), 0.5, 2.0)]
    truth = _freqs(_torsion())
    with pytest.raises(ModelError, match=r"allow_unidentified") as err:
        calibrate(_torsion(), p, truth, extra_modes=0)
    assert "spring" in str(err.value) and "disc inertia" in str(err.value)
    res = calibrate(_torsion(), p, truth * 1.1, extra_modes=0, allow_unidentified=True)
    idf = res.identifiability_prior
    # S = d r / d ln theta = (f / f_test) [1/2, -1/2] at the prior with f_test = 1.1 f:
    # sigma = sqrt(2) / 2 / 1.1 and 0 (exact: both factors are linear)
    np.testing.assert_allclose(idf.singular_values, [np.sqrt(0.5) / 1.1, 0.0], atol=1e-9)
    assert idf.condition == np.inf
    (d,) = idf.poor
    np.testing.assert_allclose(d.vector, [np.sqrt(0.5)] * 2, atol=1e-9)
    assert res.max_error_pct < 0.1        # the regularisation (1e-3) biases by ~0.02 %
    assert len(res.identifiability.poor) == 1
    doc = res.to_dict()["identifiability"]["prior"]
    assert doc["condition_number"] is None and len(doc["poorly_determined"]) == 1


def test_singular_values_match_finite_differences():
    # an identifiable problem: the singular values of the analytic sensitivity matrix
    # equal those of central differences of the frequencies of apply()'d models
    # (1e-6 relative: differences at h = 1e-5 in ln theta)
    truth = _truth3()
    res = calibrate(_chain(), P3, truth, regularisation=1e-8, extra_modes=0)
    assert not res.identifiability_prior.poor and np.isfinite(res.identifiability.condition)
    h = 1e-5
    S = np.column_stack([
        (_freqs(apply(_chain(), P3, np.exp(h * e))) - _freqs(apply(_chain(), P3,
                                                                  np.exp(-h * e))))
        / (2 * h) / truth for e in np.eye(2)])
    np.testing.assert_allclose(res.identifiability_prior.singular_values,
                               np.linalg.svd(S, compute_uv=False), rtol=1e-6)


def test_identifiability_rtol_decides():
    from mstmm.calib_report import identifiability
    S = np.array([[1.0, 0.0], [0.0, 0.005]])
    assert len(identifiability(S, ["a", "b"], 1e-2).poor) == 1
    assert identifiability(S, ["a", "b"], 1e-3).poor == []
    (d,) = identifiability(S, ["a", "b"], 1e-2).poor
    assert d.components() == [("b", 1.0)] and d.ratio == pytest.approx(0.005)


# ---------------------------------------------------------------- constraints
P2 = [Parameter("k1", ((10, "k", 2),), 0.2, 10.0), Parameter("k2", ((11, "k", 2),), 0.1, 10.0)]


def test_shape_constraints_min_and_max():
    # 2-mass chain; mode 2 of the fit carries ~30 % of its energy in m2 along z
    truth = _freqs(_chain(k=(1.1e6, 3.8e5), m=(10.0, 5.0)))
    kw = dict(regularisation=1e-8, extra_modes=0)
    ok = calibrate(_chain(k=(1e6, 4e5), m=(10.0, 5.0)), P2, truth,
                   shapes=[ShapeTarget(2, 2, ("z",), 0.2, max_fraction=0.5)], **kw)
    assert ok.constraints_failed == []
    hi = calibrate(_chain(k=(1e6, 4e5), m=(10.0, 5.0)), P2, truth,
                   shapes=[ShapeTarget(2, 2, ("z",), 0.0, weight=1e-4, max_fraction=0.1)],
                   **kw)
    (msg,) = hi.constraints_failed
    assert "shape target mode 2" in msg and "<= 10%" in msg and "NOT met" in msg
    with pytest.raises(ModelError, match="max_fraction"):
        ShapeTarget(2, 2, ("z",), 0.6, max_fraction=0.5)


def test_mac_constraint_and_exemption():
    # k2 x 6 turns both modes of the 2-mass chain (MAC 0.885 with the prior shapes)
    truth = _freqs(_chain(k=(1e6, 2.4e6), m=(10.0, 5.0)))
    kw = dict(regularisation=1e-8, extra_modes=0)
    res = calibrate(_chain(k=(1e6, 4e5), m=(10.0, 5.0)), P2, truth, **kw)
    np.testing.assert_allclose(res.theta, [1.0, 6.0], rtol=1e-4)
    np.testing.assert_allclose(res.mac_to_prior, 0.885, atol=1e-3)
    assert len(res.constraints_failed) == 2
    assert all("MAC" in m and "NOT met" in m for m in res.constraints_failed)
    ex = calibrate(_chain(k=(1e6, 4e5), m=(10.0, 5.0)), P2, truth,
                   mac_exempt={1: "the fit stiffens k2 6 x", 2: "same"}, **kw)
    assert ex.constraints_failed == []
    assert any("exempt (the fit stiffens k2 6 x)" in c["message"] for c in ex.constraints)
