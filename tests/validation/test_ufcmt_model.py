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


@pytest.mark.xfail(strict=True, reason="issue 3 open: the calibration within the physical bounds of mstmm/models/ufcmt_calibration.toml reaches max 19.9 % / RMS 5.4 %; modes 14-15 (head rocking) stay 8-20 %% low: a rigid head at the paper's maximum bearing stiffnesses cannot reach 582/691 Hz")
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


@pytest.mark.xfail(strict=True, reason="issue 3 open: the calibration within the physical bounds of mstmm/models/ufcmt_calibration.toml reaches max 19.9 % / RMS 5.4 %; mode 14 is the spindle moving laterally in the journal, not the head rocking")
def test_mode_14_head_deforms(ufcmt):
    # waviness paper 3.3: "The 14th mode shape is the deformation of the fly cutting head";
    # with a rigid head that is the head rocking on its supports (rotation about x or y)
    _, _, shapes = ufcmt
    c = classify(shapes[13])
    assert c.body_fraction(33, ("rx", "ry")) > 0.3, c.description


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
