"""Modal analysis: three independent methods agree; the calibrated model matches Table 1.

The three: (1) sympy's symbolic linearisation of the Lagrangian (miner.model); (2)
python-control's poles of a state space assembled by hand in numpy from the parameters
(miner.assembly, no sympy); (3) the MSTMM model file written from the parameters
(miner.modal.mstmm_model_text, no sympy) and solved by transfer matrices.
"""

import numpy as np
import pytest

from miner import modal
from miner.params import load_params


def test_three_way_modal_agreement(par):
    """Undamped frequencies of the three methods agree to 1e-6 relative (the issue's
    requirement); python-control's damped frequencies and damping ratios agree with
    sympy's state space to 1e-6 too.  Measured: control 2e-11 (the finite-difference
    gravity Hessian of the hand assembly, step 1e-4), MSTMM 4e-13 (mstmm's root
    refinement at rtol 1e-12)."""
    res = modal.modes(par)
    f_sym = res.frequencies_hz
    ctl = modal.control_modes(par)
    f_mst = modal.mstmm_frequencies(par, fmax_hz=40.0)
    assert len(f_sym) == len(ctl.undamped_hz) == len(f_mst) == 6
    np.testing.assert_allclose(ctl.undamped_hz, f_sym, rtol=1e-6)
    np.testing.assert_allclose(f_mst, f_sym, rtol=1e-6)
    np.testing.assert_allclose(ctl.damped_hz, [m.damped_hz for m in res.modes], rtol=1e-6)
    np.testing.assert_allclose(ctl.zeta, [m.damping_ratio for m in res.modes], rtol=1e-6)


def _no_sympy_model(monkeypatch):
    """Make every route to the sympy-generated code fail."""
    import miner.model
    import miner.simulate

    def refuse(*a, **k):
        raise AssertionError("the independent path used the sympy-generated model")

    monkeypatch.setattr(miner.model, "generated_model", refuse)
    monkeypatch.setattr(miner.simulate, "generated_model", refuse)
    monkeypatch.setattr(modal, "generated_model", refuse)
    monkeypatch.setattr(modal, "linearise", refuse)


def test_mstmm_file_and_control_state_space_do_not_use_sympy(par, monkeypatch):
    """With the sympy-generated code made unavailable, the MSTMM model file and the
    python-control modes are still produced: neither is derived from sympy's K or M (a
    file copying the sympy stiffness block, as an earlier version did, fails here)."""
    f_sym = modal.modes(par).frequencies_hz
    _no_sympy_model(monkeypatch)
    text = modal.mstmm_model_text(par)
    assert "[[hinge]]" in text
    f_mst = modal.mstmm_frequencies(par, fmax_hz=40.0)
    f_ctl = modal.control_modes(par).undamped_hz
    np.testing.assert_allclose(f_mst, f_sym, rtol=1e-6)
    np.testing.assert_allclose(f_ctl, f_sym, rtol=1e-6)


@pytest.mark.parametrize("edit", [("g", 9.81, 3.0), ("L3", 1.5, 1.9), ("I12", 2500.0, 4000.0)])
def test_a_changed_parameter_file_moves_all_three_alike(tmp_path, edit):
    """A physical parameter changed in the parameter file (gravity: the geometric
    stiffness only; a length: geometry, inertia and gravity; an inertia) moves the
    frequencies by far more than 1e-6, and the three methods still agree to 1e-6: each
    builds its model from the file, none from another's result."""
    from miner.params import DEFAULT_MODEL
    name, old, new = edit
    text = DEFAULT_MODEL.read_text()
    key = f"[parameters.{name}]\nvalue = {old}"
    assert key in text
    path = tmp_path / "edited.toml"
    path.write_text(text.replace(key, f"[parameters.{name}]\nvalue = {new}"))
    p0, p1 = load_params(), load_params(path)
    f0 = modal.modes(p0).frequencies_hz
    f1 = modal.modes(p1).frequencies_hz
    assert np.abs(f1 / f0 - 1).max() > 1e-4
    np.testing.assert_allclose(modal.control_modes(p1).undamped_hz, f1, rtol=1e-6)
    np.testing.assert_allclose(modal.mstmm_frequencies(p1, fmax_hz=40.0), f1, rtol=1e-6)


def test_mstmm_model_detects_a_wrong_stiffness(par):
    """The cross-check can fail: a 1 % change of the twist stiffness in the MSTMM model
    alone moves its frequencies by far more than 1e-6."""
    f_sym = modal.modes(par).frequencies_hz
    f_bad = modal.mstmm_frequencies(par.with_values(kt=par.values["kt"] * 1.01), fmax_hz=40.0)
    assert np.abs(f_bad / f_sym - 1).max() > 1e-4


def test_gravity_stiffness_closed_form_against_the_hand_assembly(par):
    """The MSTMM file's closed-form gravity stiffness (e, theta block) equals the
    finite-difference Hessian of the hand assembly's potential (1e-6 of the block: the
    stencil's truncation and round-off are ~1e-9)."""
    from miner.assembly import assemble
    a = assemble(par)
    idx = [1, 2, 5]                                  # e, theta, tw in Q_ORDER
    springs = np.diag([par.values[k] for k in ("ke", "k2", "kt")])
    G_fd = a.K[np.ix_(idx, idx)] - springs
    G = modal.boom_gravity_stiffness(par)
    np.testing.assert_allclose(G_fd, G, atol=1e-6 * np.abs(G).max())


def test_calibrated_model_within_10_percent_of_table1(par):
    """Issue requirement: the six eigenfrequencies within 10 % of thesis Table 1.  The fit
    itself is exact; the file stores the stiffnesses to 7 digits, so 1e-4 relative also
    holds (a stale file after a model change fails here)."""
    f = modal.modes(par).frequencies_hz
    ref = np.array(modal.TABLE1_HZ)
    assert np.all(np.abs(f / ref - 1) < 0.10)
    np.testing.assert_allclose(f, ref, rtol=1e-4)


def test_modes_are_named_after_their_dominant_coordinate(par):
    ms = modal.modes(par).modes
    assert all(m.description for m in ms)
    for m in ms:
        assert abs(m.energy.sum() - 1) < 1e-12          # fractions: rounding only
        assert m.energy.max() > 0.5                     # every mode has a main coordinate
        # a damped pole of a mode with 0 < zeta < 1 lies below its undamped frequency
        assert 0 < m.damping_ratio < 1 and m.damped_hz < m.frequency_hz
