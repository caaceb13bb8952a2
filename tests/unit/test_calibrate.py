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
    # cm: the offset from the anchor is scaled (0.1 m above z = 0 -> 0.25 m), the inertia
    # about the centre of mass is kept; inertia: the tensor only, at constant mass
    cm = Parameter("depth", ((1, "cm", 2),), 0.5, 3.0, anchor=(0.0, 0.0, 0.0))
    gy = Parameter("gyration", ((2, "inertia", None),), 0.5, 2.0)
    s = apply(_chain(), [cm, gy], [2.5, 0.5])
    np.testing.assert_allclose(s.element(1).cm, [0, 0, 0.25])
    np.testing.assert_allclose(np.diag(s.element(1).inertia), [1, 1, 1])
    assert s.element(2).mass == 5.0
    np.testing.assert_allclose(np.diag(s.element(2).inertia), [0.5] * 3)
    with pytest.raises(ModelError, match="anchor"):
        Parameter("depth", ((1, "cm", 2),), 0.5, 3.0)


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
    spec = load_spec(__import__("mstmm.modelfile", fromlist=["package_file"])
                     .package_file("ufcmt_calibration.toml"))
    assert spec["prior"].name == "ufcmt_prior.toml" and spec["prior"].exists()
    assert len(spec["params"]) >= 10
    # the paper's bearing maxima are upper bounds (ambient paper 3.4)
    journal = next(p for p in spec["params"] if p.name.startswith("journal"))
    assert journal.upper == 1.0
    # the shapes the waviness paper names (3.3): modes 12, 14, 17
    assert sorted(t.mode for t in spec["shapes"]) == [12, 14, 17]
    assert spec["mode_weights"] == {10: 2.0}
    depth = next(p for p in spec["params"] if "depth" in p.name)
    assert depth.anchor is not None and len(depth.anchor) == 3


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
