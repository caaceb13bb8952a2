"""Scenario ``bending``: the FDM of eq. 11-12 against the closed form of the same beam."""

import dataclasses

import numpy as np
import pytest

from scenarios.bending import closed_form, fdm_deflection, head_geometry, run_bending, write_outputs


def test_geometry_comes_from_the_model_file():
    g = head_geometry()
    # docs/ufcmt_model.md sec. 2: hub r 150 mm, arms to r 325 mm, 100 x 100 mm steel
    # section (E Iy = 210e9 * 0.1^4 / 12), holder 2.64 kg centred at r 300 mm, z 1.995 m,
    # under the arm's mid-plane z 2.08 m
    assert g.r_hub == pytest.approx(0.15, abs=1e-12)
    assert g.r_tip == pytest.approx(0.325, abs=1e-12)
    assert g.EI == pytest.approx(210e9 * 0.1 ** 4 / 12, rel=1e-12)
    assert g.r_holder == pytest.approx(0.300, abs=1e-12)
    assert g.eccentricity == pytest.approx(0.085, abs=1e-12)


@pytest.mark.parametrize("n", [13, 26, 130, 260])
def test_fdm_equals_the_closed_form_when_the_hub_edge_is_a_node(n):
    # constant curvature on the arm, zero on the hub: the central difference is exact for
    # a quadratic, and the midpoint value on the junction node makes the march exact there
    # too, so only round-off remains (the march adds n terms: n * 1e-16)
    g = head_geometry()
    r, z = fdm_deflection(g, 280.0, n)
    np.testing.assert_allclose(z, closed_form(g, 280.0, r), rtol=0,
                               atol=n * 4e-16 * closed_form(g, 280.0))


@pytest.mark.parametrize("n", [2, 7, 50])
def test_eq12_start_with_curvature_at_the_centre(n):
    # the hub's rigid part removed (its edge below the centre): a constant curvature
    # kappa = M / EI from r = 0, where eq. 12's zero slope makes z_1 = kappa d^2 / 2 in
    # eq. 11 at i = 0. The exact solution with z(0) = z'(0) = 0 is kappa r^2 / 2, a
    # quadratic, which the central difference reproduces exactly: round-off only. A
    # wrong start (z_1 = kappa d^2, or 0) is off by kappa d^2 / 2 at every node
    g = dataclasses.replace(head_geometry(), r_hub=-1.0)
    kappa = g.moment(360.0) / g.EI
    r, z = fdm_deflection(g, 360.0, n)
    exact = kappa * r ** 2 / 2
    np.testing.assert_allclose(z, exact, rtol=0, atol=n * 4e-16 * exact[-1])
    assert z[1] == pytest.approx(kappa * (r[1] ** 2) / 2, rel=1e-12)


def test_fdm_converges_to_the_closed_form_at_first_order_otherwise():
    # the hub's edge between two nodes: the curvature jump is misplaced by a fraction of d,
    # an error O(d) at the rim. n = 13 j + 1 keeps the edge at the same fraction (6/13) of
    # a section (r_h / d = 6 n / 13), so halving d halves the error
    g = head_geometry()
    exact = closed_form(g, 360.0)
    errs = [abs(fdm_deflection(g, 360.0, n)[1][-1] - exact) / exact for n in (131, 261, 521)]
    assert errs[0] < 5e-3                       # d = 2.5 mm: the misplacement d/2 / L ~ 1 %
    assert errs[1] == pytest.approx(errs[0] / 2, rel=0.05)
    assert errs[2] == pytest.approx(errs[1] / 2, rel=0.05)


def test_offset_grows_with_the_square_of_the_speed_and_points_up(tmp_path):
    res = run_bending([0.0, 200.0, 280.0, 360.0])
    assert res.tip_fdm[0] == 0.0
    assert np.all(res.tip_fdm[1:] > 0)          # the head bends upwards (ambient paper 2.3)
    np.testing.assert_allclose(res.tip_fdm[1:] / res.rpm[1:] ** 2,
                               res.tip_fdm[1] / 200.0 ** 2, rtol=1e-12)
    # hand calculation at 280 rpm: M = m r w^2 e, z = M L^2 / (2 EI)
    w = 280 * 2 * np.pi / 60
    M = 2.6376 * 0.3 * w ** 2 * 0.085
    assert res.tip_fdm[2] == pytest.approx(M * 0.175 ** 2 / (2 * 210e9 * 0.1 ** 4 / 12), rel=1e-9)
    doc = write_outputs(res, tmp_path)
    assert doc["max_rel_difference"] < 1e-12
    assert (tmp_path / "bending.png").stat().st_size > 0
