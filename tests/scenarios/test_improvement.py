"""Scenario ``improvement``: the stiffer hinge 30 raises mode 17 and lowers the PV."""

import numpy as np
import pytest

from scenarios import reference as ref
from scenarios.cutting import run_cutting
from scenarios.engine import mode_frequencies, table3_to_model_mode
from scenarios.improvement import run_improvement, write_outputs


@pytest.fixture(scope="module")
def small_improvement():
    return run_improvement(280.0, n_positions=3, n_rev=2, grid=0.5e-3, engine="library")


def test_stiffer_hinge_raises_mode_17_and_lowers_the_pv(small_improvement, tmp_path):
    r = small_improvement
    f0, f1 = r.mode17()
    assert r.holder_mode == table3_to_model_mode(17)
    # the holder mode's frequency is ~ sqrt(k / m) of the clamp: 26 % more stiffness can
    # raise it by at most sqrt(1.2e8 / 9.5e7) = 12.4 %, and must raise it
    assert f0 < f1 <= f0 * np.sqrt(ref.HINGE30_KZ_IMPROVED_N_M / ref.HINGE30_KZ_N_M) * (1 + 1e-9)
    assert f0 == pytest.approx(ref.MODE17_MEASURED_HZ, rel=0.03)   # the model's fit (sec. 11)
    p0, p1 = (s.pv_psd1 for s in r.surface)
    assert np.isfinite(p0) and np.isfinite(p1) and 0 < p1 < p0
    d0, d1 = r.displacement_pv()
    assert d1 < d0
    doc = write_outputs(r, tmp_path)
    for key in ("mode17_before_hz", "mode17_after_hz", "pv_before_nm", "pv_after_nm"):
        assert np.isfinite(doc[key])
    assert (tmp_path / "improvement.png").stat().st_size > 0


def test_fmu_parameter_gives_the_library_model(scenario_fmu):
    params = {"30.k_z": ref.HINGE30_KZ_IMPROVED_N_M}
    a = run_cutting(360.0, n_rev=1, engine="fmu", fmu=scenario_fmu, params=params)
    b = run_cutting(360.0, n_rev=1, engine="library", params=params)
    holder = table3_to_model_mode(17)
    # the FMU re-solved its eigenproblem at initialisation: its calculated f_mode agrees
    # with the library's independent solve (both converge to 1e-9 relative; 1e-6 allows
    # for the different search paths)
    assert a.response.modes_hz[holder - 1] == pytest.approx(mode_frequencies(params)[holder - 1],
                                                            rel=1e-6)
    assert a.response.modes_hz[holder - 1] > mode_frequencies()[holder - 1]
    ya, yb = a.response.y["tip_rel_z"], b.response.y["tip_rel_z"]
    # two independent eigen solves of the changed model: modes agree to ~1e-9, so the
    # responses to ~1e-6 of the peak
    assert np.max(np.abs(ya - yb)) <= 1e-6 * np.max(np.abs(yb))
