"""Four-way time responses and python-control reductions: the cases of ``ufcmt
crosscheck`` (tolerances and reasons in ``crosscheck.compare.CASES``).

Reduced where the full run is slow: on the UFCMT the record is 0.25 s instead of 0.5 s
and the exudyn beams have 4 elements instead of 32 (the UFCMT's short shafts are
converged at 4, see the mesh table); exudyn's generalised-alpha run is ~110 s per load
case at the full settings on this machine.  The examples run at the full settings.
"""

import numpy as np
import pytest

from mstmm.modelfile import default_model_path, examples_dir, load_model

from crosscheck.reductions import ReductionOptions, channel_error, reduction_study, \
    reduction_verdicts
from crosscheck.timeresp import ENGINES, TimeOptions, four_way, time_verdicts


def _check_time(path, options):
    system = load_model(path)
    fw = four_way(system, path, options)
    assert not fw.skipped
    verdicts = time_verdicts(path.stem, fw)
    assert len(verdicts) == 6 * len(fw.cases)
    for v in verdicts:
        a, b = v.engine.split("-")
        assert a in ENGINES and b in ENGINES
        assert v.passed, (v.name, v.value, v.details["input"])
    for c in fw.cases:
        # the response is not trivially zero: it is the pulse train's or record's
        y = fw.y[c.name]["mstmm"]
        assert np.sqrt(np.mean(y ** 2)) > 0
    return fw


def test_four_way_chain():
    fw = _check_time(examples_dir() / "spring_mass_chain.toml", TimeOptions())
    assert {c.name for c in fw.cases} == {"cutting force", "ground acceleration"}


def test_four_way_ufcmt_reduced():
    _check_time(default_model_path(), TimeOptions(duration=0.25, beam_elements=4))


def test_time_comparison_detects_a_shift():
    """A response delayed by 1 ms must fail the 2 % case (the metric can fail)."""
    path = examples_dir() / "rigid_body_on_springs.toml"
    fw = four_way(load_model(path), path, TimeOptions(duration=0.5))
    case = fw.cases[0].name
    y = fw.y[case]["mstmm"]
    fw.y[case]["exudyn"] = np.concatenate([np.zeros(50), y[:-50]])
    bad = [v for v in time_verdicts("shifted", fw) if v.engine == "exudyn-fmu"
           and v.details["input"] == fw.cases[0].input]
    assert bad and not bad[0].passed


@pytest.mark.parametrize("name", ["branched_tree", "spring_mass_chain", "ufcmt"])
def test_reductions(name):
    path = default_model_path() if name == "ufcmt" else examples_dir() / f"{name}.toml"
    st = reduction_study(load_model(path), ReductionOptions(), name)
    assert not st.skipped
    for v in reduction_verdicts(name, st):
        assert v.engine == "control"
        assert v.passed, (v.name, v.value, v.details.get("recommended"))
    # Hankel singular values sorted, and the recommendation is a real reduction
    h = st.hsv[np.isfinite(st.hsv)]
    assert h.size >= st.recommended_balanced
    assert np.all(np.diff(h) <= 1e-12 * h[0])
    assert st.recommended_balanced < st.n_states
    assert st.recommended_modes <= st.mode_hz.size


def test_channel_error_scales_cross_channels_by_the_output():
    H = np.zeros((3, 1, 2), complex)
    H[:, 0, 0] = 1.0
    H[:, 0, 1] = 1e-16                     # zero by symmetry, round-off
    G = H.copy()
    G[:, 0, 1] = 2e-16
    assert channel_error(G, H, groups=["force", "force"]) < 1e-15
    assert channel_error(G, H) == pytest.approx(1.0)
    # one input, two outputs of one quantity: the symmetric zero row against the other
    H2 = np.zeros((3, 2, 1), complex)
    H2[:, 0, 0], H2[:, 1, 0] = 1.0, 1e-21
    G2 = H2.copy()
    G2[:, 1, 0] = 4e-21
    assert channel_error(G2, H2, out_groups=["displacement"] * 2) < 1e-15
