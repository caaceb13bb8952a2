"""The bundled UFCMT model against the published modal test.

Source of every reference value: the waviness paper ("Research on the dynamic
characteristics of the ultra-precision fly cutting machine tool and its influence on the
mid-frequency waviness of the surface"), Table 3 (hammer modal test, 364 points,
0-2048 Hz, 0.5 Hz resolution) and section 3.3 (mode shapes of modes 12, 14, 17); the
topology of section 2.1 (eq. 5-15).  The values are copied into the model file's
[[reference_mode]] tables; they are repeated here so the test does not trust the file.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from mstmm.classify import classify
from mstmm.eigen import natural_frequencies
from mstmm.modelfile import default_model_path, load_model
from mstmm.modes import mode_shapes

# waviness paper, Table 3, "Modal test (Hz)"
TABLE3_TEST_HZ = [7.45, 9.99, 42.17, 53.52, 75.57, 100.09, 181.57, 182.10, 221.95, 242.15,
                  253.31, 261.92, 442.49, 582.37, 690.61, 815.00, 961.16, 1135.32]
# waviness paper, Table 3, "MSTMM (Hz)": the paper's own model, whose errors we must beat
TABLE3_PAPER_MSTMM_HZ = [7.4, 10.00, 42.83, 51.59, 74.34, 98.13, 173.82, 190.39, 224.08,
                         245.80, 252.30, 254.49, 449.24, 582.65, 687.79, 808.09, 946.69,
                         1148.85]
GOLDEN = Path(__file__).parent / "golden" / "ufcmt_frequencies.json"


@pytest.fixture(scope="module")
def ufcmt():
    system = load_model(default_model_path())
    res = natural_frequencies(system, fmax_hz=1200.0)
    return system, res, mode_shapes(res)


def test_topology_is_the_papers(ufcmt):
    system, _, _ = ufcmt
    topo = system.topology
    bodies = [b for b in system.bodies]
    assert len(system.hinges) == 26                       # section 2: 26 hinges
    assert sum(1 for b in bodies if getattr(b, "is_beam", False)) == 2    # beams 15, 20
    assert len(bodies) == 18                              # 16 rigid (incl. flake 18) + 2 beams
    assert sorted(c.label for c in topo.cuts) == sorted(
        ["11/1", "11/3", "13/2", "13/6", "15/28", "20/17", "35/22", "39/27"])
    # eq. 5 and 15: U_all is 114 x 132, the reduced matrix 114 x 114
    assert topo.n_full == 132
    assert topo.n_rows == 114 and topo.n_unknowns == 114
    assert topo.root == 44


def test_table3_within_3_percent(ufcmt):
    _, res, _ = ufcmt
    f = res.frequencies_hz[:18]
    assert f.size == 18
    err = 100 * (f - np.array(TABLE3_TEST_HZ)) / np.array(TABLE3_TEST_HZ)
    # issue target: every mode within 3 % (the paper's own model reaches 4.56 %)
    assert np.all(np.abs(err) < 3.0), err
    # and an RMS error below the paper's (computed from its Table 3: 2.10 %)
    paper = 100 * np.abs(np.array(TABLE3_PAPER_MSTMM_HZ) - TABLE3_TEST_HZ) / TABLE3_TEST_HZ
    assert np.sqrt(np.mean(err ** 2)) < np.sqrt(np.mean(paper ** 2))
    assert np.sqrt(np.mean(paper ** 2)) == pytest.approx(2.10, abs=0.01)


def test_no_mode_missed_below_1200_hz(ufcmt):
    _, res, _ = ufcmt
    # count against the independent global formulation (rigid bodies exact, beams FE)
    assert res.verified, res.notes
    assert len(res) == res.expected_count


def _head_z(c):
    return c.body_fraction(33, ("z",))


def test_mode_12_head_moves_along_z(ufcmt):
    # waviness paper 3.3: "In the 12th mode, the fly cutting head is moving along the z-axis"
    _, _, shapes = ufcmt
    c = classify(shapes[11])
    assert c.kinetic[0][:2] == (33, "z"), c.description


SPINDLE = (33, 15, 20, 25, 23, 29, 31)     # head, shaft, runner, rotor, tool holders


def test_mode_14_head_deforms(ufcmt):
    # waviness paper 3.3: "The 14th mode shape is the deformation of the fly cutting head";
    # with a rigid head that is the head rocking on its supports (rotation about x or y):
    # the head's rocking is the largest single kinetic-energy component, and the head
    # with its spindle carries most of the energy (the machine frame stays still)
    _, _, shapes = ufcmt
    c = classify(shapes[13])
    assert c.kinetic[0][0] == 33 and c.kinetic[0][1] in ("rx", "ry"), c.description
    assert sum(c.body_fraction(b) for b in SPINDLE) > 0.9, c.description
    # the tool holder rides on the rocking head: the tool tip moves along z, which is
    # why this mode prints into the surface (waviness paper 3.3-4)
    assert c.body_fraction(29, ("z",)) > 0.05, c.description


def test_low_modes_as_the_ambient_paper_describes(ufcmt):
    # ambient-vibration paper, Table 1 (same machine, 17-body model), where its modes
    # correspond to Table 3 by frequency (1-6 and 9): 1 "rotation of the UFCMT and
    # foundation around z", 2 "movement ... along z", 3/4 "wiggle ... around x / y in the
    # opposite direction" (the bed rocks on the foundation), 6 "rotation of the cutterhead",
    # 9 (222.48 Hz) "torsion of the cross-member to lathe bed around z"
    _, _, shapes = ufcmt
    c = [classify(shapes[i]) for i in range(9)]
    assert c[0].kinetic[0][:2] == (43, "rz"), c[0].description
    assert c[1].kinetic[0][:2] == (43, "z"), c[1].description
    assert c[2].body_fraction(41, ("rx",)) > 0.2, c[2].description
    assert c[3].body_fraction(41, ("ry",)) > 0.2, c[3].description
    assert c[5].kinetic[0][:2] == (33, "rz"), c[5].description
    assert c[8].kinetic[0][:2] == (41, "rz"), c[8].description


# ambient paper 3.4: "the mass of the bearings and cutterhead is 220 kg"
BEARINGS_PLUS_CUTTERHEAD_KG = 220.0
# the stationary journal/thrust sleeve lumped into bridge 35 (its note in the prior:
# steel 7850 kg/m3, r 75..160 mm, z 2.11..2.314 m)
SLEEVE_KG = 7850 * np.pi * (0.160 ** 2 - 0.075 ** 2) * (2.314 - 2.11)


def _rotating_parts(system):
    bodies = {b.id: b for b in system.bodies}
    m = sum(bodies[i].mass for i in (33, 29, 31, 25))
    m += sum(bodies[i].rho * bodies[i].A * float(np.linalg.norm(bodies[i].end - bodies[i].start))
             for i in (15, 20))
    return m


def test_bearings_plus_cutterhead_mass_budget(ufcmt):
    # the journal/thrust bearings (stationary sleeve + rotating runner shaft 15, 20, 25)
    # plus the cutterhead with its holders; 5 %: the paper's figure is rounded to 10 kg
    # and the calibration moves the runner and holder masses (docs/ufcmt_model.md 9)
    system, _, _ = ufcmt
    total = SLEEVE_KG + _rotating_parts(system)
    assert total == pytest.approx(BEARINGS_PLUS_CUTTERHEAD_KG, rel=0.05)


def test_all_rotating_220_kg_rigid_head_cannot_reach_table3(ufcmt):
    """Why the 220 kg is not all rotating (docs/ufcmt_model.md 9).

    For a rigid rotor on a radial spring k_r and angular springs k_theta (one plane),
    det K / det M = k_r k_theta / (m J), so the lateral and rocking frequencies obey
    f_lat * f_rock = sqrt(k_r k_theta / (m J)) / (4 pi^2), whatever the geometry; a
    compliant support only lowers it.  Table 3 needs f7 * f14 = 181.57 * 582.37 Hz^2.
    With the paper's bearing maxima and m = 220 kg rotating, that needs J <= 2.2 kg m2,
    below the least diametral inertia any 220 kg steel body can have (a sphere, 3.1).
    The model itself confirms it: scaling the rotating parts to 220 kg drops the product.
    """
    k_r = 748.36e6                   # N/m, journal radial maximum (ambient paper 3.4)
    k_t = 1.312e6 + 9.865e6          # N m/rad, journal + thrust angular maxima
    m = BEARINGS_PLUS_CUTTERHEAD_KG
    j_needed = k_r * k_t / (m * (4 * np.pi ** 2 * 181.57 * 582.37) ** 2)
    r_sphere = (3 * m / (4 * np.pi * 7850)) ** (1 / 3)
    j_sphere = 0.4 * m * r_sphere ** 2
    assert j_needed < 2.3 and j_sphere > 3.0 and j_needed < j_sphere
    # and in the model: the head at the rotating mass that makes 220 kg
    from mstmm.calibrate import Parameter, apply
    from mstmm.global_form import GlobalModel
    system, res, _ = ufcmt
    head = system.by_id[33].mass
    scale = (head + BEARINGS_PLUS_CUTTERHEAD_KG - _rotating_parts(system)) / head
    heavy = apply(system, [Parameter("head to 220 kg rotating", ((33, "mass", None),),
                                     0.5, 5.0)], [scale])
    f = GlobalModel(heavy, beam_elements=6).frequencies_hz()
    f = f[f > 0]
    assert f[6] * f[13] < 0.8 * 181.57 * 582.37, f[:18]


def test_mode_17_tool_holder_moves_along_z(ufcmt):
    # waviness paper 3.3: "In the 17th mode, the tool holder is moving along the z-axis"
    _, _, shapes = ufcmt
    c = classify(shapes[16])
    assert c.kinetic[0][0] in (29, 31) and c.kinetic[0][1] == "z", c.description


def test_regression_golden_frequencies(ufcmt):
    """Calibrated frequencies pinned to 1e-6 relative.

    Regenerate only after a reviewed model change:
    ``python tests/validation/golden/regenerate.py`` and review the diff.
    """
    _, res, _ = ufcmt
    golden = json.loads(GOLDEN.read_text())
    f = res.frequencies_hz
    g = np.array(golden["frequencies_hz"])
    assert f.size == g.size
    # 1e-6: the roots are refined to ~1e-10; the margin absorbs BLAS differences
    np.testing.assert_allclose(f, g, rtol=1e-6)


def test_bundled_model_is_the_calibration_output(tmp_path, ufcmt):
    """The issue's "reproducible from the prior by one command": rerun what
    ``ufcmt calibrate --spec mstmm/models/ufcmt_calibration.toml -o ...`` runs and compare
    it with the bundled file.  rtol 1e-4 on the fitted factors' effect: the fit stops on
    the optimiser's step tolerance (1e-8 in log factors), and a different BLAS could move
    that stop slightly; a stale bundled model (prior or spec edited, not regenerated)
    differs by percent."""
    from mstmm.calibrate import calibrate_spec, write_calibrated
    from mstmm.global_form import GlobalModel
    from mstmm.modelfile import package_file
    res, prior = calibrate_spec(package_file("ufcmt_calibration.toml"))
    out = write_calibrated(res, tmp_path / "ufcmt.toml", prior_path=prior)
    system, _, _ = ufcmt
    f_new = GlobalModel(load_model(out), beam_elements=6).frequencies_hz()
    f_old = GlobalModel(system, beam_elements=6).frequencies_hz()
    n = min(f_new.size, f_old.size, 24)
    np.testing.assert_allclose(f_new[:n], f_old[:n], rtol=1e-4)
    assert res.in_order and res.max_error_pct < 3.0
