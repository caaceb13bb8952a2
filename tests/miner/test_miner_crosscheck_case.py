"""crosscheck/miner_case.py: the miner's three-way modal check as structured verdicts."""

import numpy as np

from crosscheck import miner_case


def test_every_miner_case_passes_with_its_evidence():
    vs = miner_case.miner_verdicts()
    assert [v.case for v in vs] == list(miner_case.MINER_CASES)
    assert all(v.passed for v in vs), [(v.case, v.value) for v in vs]
    mst = next(v for v in vs if v.case == "miner_mstmm")
    assert len(mst.details["mstmm_hz"]) == 6 and mst.value < 1e-6
    doc = miner_case.miner_check().verdicts[0].as_json()
    assert {"name", "passed", "metric", "value", "tolerance"} <= set(doc)


def test_a_wrong_mstmm_result_fails_its_case(monkeypatch):
    """The verdicts can fail: MSTMM frequencies off by 1e-5 fail miner_mstmm only."""
    from miner import modal
    good = modal.mstmm_frequencies
    monkeypatch.setattr(modal, "mstmm_frequencies", lambda par: np.asarray(good(par)) * (1 + 1e-5))
    vs = {v.case: v for v in miner_case.miner_verdicts()}
    assert not vs["miner_mstmm"].passed
    assert vs["miner_control"].passed and vs["miner_table1"].passed
