"""Modal analysis: three methods agree; the calibrated model matches thesis Table 1."""

import numpy as np

from miner import modal


def test_three_way_modal_agreement(par):
    """sympy linearisation (eigh), python-control poles and the MSTMM model file agree to
    1e-6 relative (the issue's requirement; the rigid-body/hinge model is exact, measured
    ~4e-13, limited by mstmm's root refinement at rtol 1e-12)."""
    res = modal.modes(par)
    f_sym = res.frequencies_hz
    f_ctl = modal.control_frequencies(res.linearised)
    f_mst = modal.mstmm_frequencies(par, fmax_hz=40.0)
    assert len(f_sym) == len(f_ctl) == len(f_mst) == 6
    np.testing.assert_allclose(f_ctl, f_sym, rtol=1e-6)
    np.testing.assert_allclose(f_mst, f_sym, rtol=1e-6)


def test_mstmm_model_detects_a_wrong_stiffness(par):
    """The cross-check can fail: a 1 % change of the twist stiffness in the MSTMM model
    alone moves its frequencies by far more than 1e-6."""
    f_sym = modal.modes(par).frequencies_hz
    f_bad = modal.mstmm_frequencies(par.with_values(kt=par.values["kt"] * 1.01), fmax_hz=40.0)
    assert np.abs(f_bad / f_sym - 1).max() > 1e-4


def test_calibrated_model_within_10_percent_of_table1(par):
    """Issue requirement: the six eigenfrequencies within 10 % of thesis Table 1.  The fit
    itself is exact; the file stores the stiffnesses to 7 digits, so 1e-4 relative also
    holds (a stale file after a model change fails here)."""
    f = modal.modes(par).frequencies_hz
    ref = np.array(modal.TABLE1_HZ)
    assert np.all(np.abs(f / ref - 1) < 0.10)
    np.testing.assert_allclose(f, ref, rtol=1e-4)


def test_modes_are_named_after_their_dominant_coordinate(par):
    names = [m.description for m in modal.modes(par).modes]
    assert all(names)
    for m in modal.modes(par).modes:
        assert abs(m.energy.sum() - 1) < 1e-12          # fractions: rounding only
        assert m.energy.max() > 0.5                     # every mode has a main coordinate
