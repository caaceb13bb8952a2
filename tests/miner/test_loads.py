"""CSM cutter loads (thesis eq. 1-3) and the cutter layouts."""

import math

import numpy as np
import pytest

from miner.loads import CutterModel, csm_force, new_layout, reference_layout
from miner.simulate import operating_frames


def test_csm_force_by_hand(par):
    """Eq. (1)-(2) evaluated by hand for p = 10 mm with the bundled cutter and rock:
    alpha = arccos((0.216 - 0.01)/0.216) = 0.30627 rad,
    F = 2.12 * 0.02 * 0.216 * alpha * cbrt(UCS^2 BTS S / (alpha sqrt(0.02 * 0.216))).
    Same arithmetic in another order: 1e-12."""
    Rc, W, S = 0.216, 0.02, 0.08
    a = math.acos((Rc - 0.01) / Rc)
    F_hand = 2.12 * W * Rc * a * (par.ucs ** 2 * par.bts * S / (a * math.sqrt(W * Rc))) ** (1 / 3)
    F, alpha = csm_force(np.array([0.01]), par)
    assert alpha[0] == pytest.approx(a, rel=1e-12)
    assert F[0] == pytest.approx(F_hand, rel=1e-12)
    assert 1.5e5 < F_hand < 3.5e5      # a 17-inch cutter's rated range: a plausibility check
    assert csm_force(np.array([-0.001]), par)[0][0] == 0.0


def test_layout_has_32_cutters_in_four_segments(par):
    lay = reference_layout(par)
    assert lay.n == 32 and lay.gage.sum() == 8
    assert lay.without_gage().n == 24
    new = new_layout(par)
    assert new.n == 32 and not np.allclose(np.sort(new.psi), np.sort(lay.psi))


def test_loads_at_the_operating_point(par):
    """At the operating configuration every cutter's penetration is its nominal
    p0 cos(psi_T) on the leading half and 0 elsewhere (the rock surface is the nominal
    cut surface): exact up to rounding of the rotations (1e-12 m)."""
    lay = reference_layout(par)
    centre, dcm_T = operating_frames(par)
    cm = CutterModel(par, lay, centre, dcm_T)
    phi = np.array([0.3])
    c, s = math.cos(0.3), math.sin(0.3)
    Ry = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    wl = cm(phi, centre[None], (dcm_T @ Ry)[None])
    pnom, inside = cm.nominal_penetration(phi)
    np.testing.assert_allclose(wl.penetration, pnom, atol=1e-12)
    assert 10 <= inside.sum() <= 22               # about half of the 32 cutters in the rock
    # the total force equals the sum of the per-cutter forces computed directly
    F, alpha = csm_force(pnom[0], par)
    C = dcm_T @ Ry
    n = (C @ lay.normals_C().T).T
    t = (C @ lay.rolling_C().T).T
    f = -F[:, None] * n - (F * np.tan(alpha / 2))[:, None] * t
    np.testing.assert_allclose(wl.force[0], f.sum(0), rtol=1e-10)
    r = (C @ lay.tips_C().T).T
    np.testing.assert_allclose(wl.moment[0], np.cross(r, f).sum(0), rtol=1e-10,
                               atol=1e-9 * np.abs(wl.moment).max())


def test_a_wheel_pushed_into_the_rock_cuts_deeper(par):
    """Moving the wheel centre 1 mm along a cutter's normal raises its penetration by
    1 mm (first-order geometry of the rock surface)."""
    lay = reference_layout(par)
    centre, dcm_T = operating_frames(par)
    cm = CutterModel(par, lay, centre, dcm_T)
    phi = np.array([0.0])
    k = int(np.argmax(cm.nominal_penetration(phi)[0][0]))
    n = dcm_T @ lay.normals_C()[k]
    w0 = cm(phi, centre[None], dcm_T[None])
    w1 = cm(phi, (centre + 1e-3 * n)[None], dcm_T[None])
    assert w1.penetration[0, k] - w0.penetration[0, k] == pytest.approx(1e-3, rel=1e-9)


def test_batch_of_different_angles_equals_single_evaluations(par):
    """The shared-angle fast path (one wheel angle for the batch) and the general path
    agree: rounding only (1e-9 of the largest force)."""
    lay = reference_layout(par)
    centre, dcm_T = operating_frames(par)
    rng = np.random.default_rng(1)
    cen = centre + 1e-3 * rng.standard_normal((2, 3))
    c, s = math.cos(0.02), math.sin(0.02)
    tilt = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    dcm = np.stack([dcm_T @ tilt, tilt.T @ dcm_T])
    phis = np.array([0.1, 1.7])
    both = CutterModel(par, lay, np.stack([centre] * 2), np.stack([dcm_T, dcm_T @ tilt @ tilt.T]))(phis, cen, dcm)
    for i in range(2):
        one = CutterModel(par, lay, centre, dcm_T)(phis[i:i + 1], cen[i:i + 1], dcm[i:i + 1])
        np.testing.assert_allclose(both.force[i], one.force[0], rtol=1e-9, atol=1e-9 * np.abs(one.force).max())
        np.testing.assert_allclose(both.penetration[i], one.penetration[0], atol=1e-12)
