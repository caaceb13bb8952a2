"""The batched simulation: step-halving accuracy, batch independence, a small study
through the sweep runner with a resume."""

import numpy as np
import pytest

from miner.fatigue import dels
from miner.simulate import CHANNELS, prepare, simulate
from miner.studies import run_study, study_cases


def test_step_halving_changes_dels_by_less_than_two_percent(par):
    """RK4 at the model file's 2 ms against 1 ms over 1.2 s (0.2 s dropped): the DELs
    agree to 2 %, the accuracy docs/miner.md claims for the studies (measured over 3 s:
    every channel <= 0.2 %, at 4 ms <= 0.8 %; the bound leaves room for the shorter
    record and fails for a step that resolves the gage cutters' entries badly)."""
    pr = prepare(par)
    a = simulate([pr], t_end=1.2, t_drop=0.2, dt=0.002, record_q=False)
    b = simulate([pr], t_end=1.2, t_drop=0.2, dt=0.001, record_q=False)
    da, db = dels(a.loads[0], a.t, CHANNELS), dels(b.loads[0], b.t, CHANNELS)
    for k in da:
        assert da[k] == pytest.approx(db[k], rel=0.02), k


def test_cases_in_a_batch_are_independent(par):
    """A case integrated alone or beside another gives the same histories (1e-9 of the
    largest load: float32 recording gives 6e-8 of a value, so compare loosely enough for
    that and tightly enough to catch any mixing of cases)."""
    pr = prepare(par)
    other = prepare(par.with_values(ke=par.values["ke"] * 1.1))
    alone = simulate([pr], t_end=0.3, t_drop=0.0, record_q=False)
    both = simulate([other, pr], t_end=0.3, t_drop=0.0, record_q=False)
    scale = np.abs(alone.loads).max()
    np.testing.assert_allclose(both.loads[1], alone.loads[0], atol=2e-7 * scale)
    assert np.abs(both.loads[0] - alone.loads[0]).max() > 1e-4 * scale


def test_mean_penetration_load_is_balanced(par):
    """With the rest positions balancing gravity and the mean cutting load, the machine
    stays near the operating point: the swing stays within 1 mrad of 22 deg."""
    pr = prepare(par)
    r = simulate([pr], t_end=1.0, t_drop=0.0)
    assert np.abs(r.q[0, :, 2] - par.swing).max() < 1e-3


def test_small_study_through_the_sweep_runner_with_resume(tmp_path):
    """Study 1, first 4 cases, 2.2 s simulated: table, figures, report; a rerun with 6
    cases computes only the 2 new ones."""
    res = run_study(1, n_cases=4, out_dir=tmp_path, workers=1, progress=False, t_end=2.2)
    assert res.computed == 4 and (tmp_path / "study1.csv").exists() and res.report.exists()
    assert all(p.exists() and p.stat().st_size > 10_000 for p in res.figures)
    assert all(r["DEL_Fy"] > 0 and r["mode6_hz"] > r["mode1_hz"] for r in res.records)
    # case 2 differs from case 1 only in k4p (-10 % -> 0): its first mode group moves
    assert res.records[0]["mode2_hz"] != res.records[1]["mode2_hz"]
    res2 = run_study(1, n_cases=6, out_dir=tmp_path, workers=1, progress=False, t_end=2.2,
                     report=False)
    assert res2.computed == 2 and res2.skipped == 4
    assert [r["case"] for r in res2.records] == [1, 2, 3, 4, 5, 6]
    assert all(r["t_end_s"] == 2.2 and r["t_drop_s"] == 2.0 for r in res2.records)
    # a table computed with other settings is refused, not mixed
    with pytest.raises(ValueError, match="t_end 2.2 s"):
        run_study(1, n_cases=6, out_dir=tmp_path, workers=1, progress=False, t_end=2.5)


def test_study2_drops_a_longer_transient_by_default(tmp_path):
    """Study 2 drops 14 s (its dampings fall to 15 %): a shorter run is refused with the
    reason; the default is 14 s dropped plus the file's 18 s kept."""
    from miner.studies import STUDY_T_DROP
    assert STUDY_T_DROP[2] == 14.0
    with pytest.raises(ValueError, match="t_drop 14.0 s"):
        run_study(2, n_cases=1, out_dir=tmp_path, workers=1, progress=False, t_end=5.0)


def test_study2_records_the_damped_modes():
    """Study 2 changes only dampings: the undamped frequencies of its cases are equal,
    the damped frequencies and damping ratios (state space, eq. 8-10) are not.  With
    every damping at 15 % instead of 35 % of the reference, each ratio falls to about
    15/35 of its value (to first order in the damping zeta_j = v_j^T C v_j / (2 omega_j)
    scales with C; measured deviation <= 0.7 %, modes 5 and 6, 3 % apart, coupled by the
    non-proportional damping: bound 2 %) and each damped frequency rises towards the
    undamped one."""
    from miner.studies import run_cases
    cases = study_cases(2)
    lo, hi = run_cases([cases[0], cases[-1]], t_end=0.3, t_drop=0.1)   # 35 %, 15 %
    assert lo["f_c1"] == 0.35 and hi["f_c1"] == 0.15
    for k in range(1, 7):
        assert lo[f"mode{k}_hz"] == pytest.approx(hi[f"mode{k}_hz"], rel=1e-12)
        assert lo[f"mode{k}_damped_hz"] < hi[f"mode{k}_damped_hz"] < hi[f"mode{k}_hz"]
        assert hi[f"mode{k}_zeta"] / lo[f"mode{k}_zeta"] == pytest.approx(15 / 35, rel=0.02)


def test_study_cases_numbering():
    c = study_cases(1)
    assert len(c) == 729 and c[0]["case"] == 1
    assert c[364] == {"case": 365, "study": 1, **{f"f_{n}": 1.0 for n in
                                                   ("k1", "k2", "ke", "kt", "k4", "k4p")}}
    assert study_cases(2, 3)[2]["f_cthp"] == 0.15


def test_studies_3_and_4_change_the_cutters():
    """Study 3 removes the 8 gage cutters, study 4 moves the cutters: the same stiffness
    case then carries different mean loads (the gage cutters carry the axial force Fy, so
    without them |mean Fy| drops by more than 10 %)."""
    from miner.studies import run_cases
    base = {"case": 365, **{f"f_{n}": 1.0 for n in ("k1", "k2", "ke", "kt", "k4", "k4p")}}
    r1, r3, r4 = run_cases([{**base, "study": 1}, {**base, "study": 3}, {**base, "study": 4}],
                           t_end=2.1)
    assert abs(r3["mean_Fy"]) < 0.9 * abs(r1["mean_Fy"])
    assert r4["mean_Fx"] != pytest.approx(r1["mean_Fx"], rel=1e-3)
    assert r1["mode1_hz"] == r3["mode1_hz"] == r4["mode1_hz"]    # same structure
