"""Four-way time responses and python-control reductions: the cases of ``ufcmt
crosscheck`` (tolerances and reasons in ``crosscheck.compare.CASES``).

Reduced where the full run is slow: on the UFCMT the record is 0.15 s instead of 0.5 s
(the comparison window then starts at 0.06 s instead of after one revolution) and the
exudyn beams have 4 elements, fixed, instead of the mesh chosen by the phase criterion
(the UFCMT's short shafts are converged at 4, see the mesh table); exudyn's
generalised-alpha run is ~60-110 s per load case at the full settings on this machine.
The cantilever's time run (128 elements, several minutes) is left to the CLI.  The
five-mass chain runs at the full settings.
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
    _check_time(default_model_path(), TimeOptions(duration=0.15, beam_elements=4))


def test_time_comparison_detects_a_shift():
    """A response delayed by 1 ms must fail the 2 % case (the metric can fail)."""
    from crosscheck.timeresp import FourWay, LoadCase
    opts = TimeOptions(duration=0.5)
    t = np.arange(25001) * opts.dt
    y = np.sin(2 * np.pi * 40 * t) * np.exp(-t)
    fw = FourWay("synthetic", output="y", options=opts,
                 cases=[LoadCase("cutting force", "F", t, np.zeros_like(t))])
    fw.y["cutting force"] = {e: y for e in ENGINES}
    fw.elapsed["cutting force"] = {e: 0.0 for e in ENGINES}
    assert all(v.passed for v in time_verdicts("same", fw))
    fw.y["cutting force"]["exudyn"] = np.concatenate([np.zeros(50), y[:-50]])
    v = {x.engine: x for x in time_verdicts("shifted", fw)}
    assert not v["exudyn-fmu"].passed and v["fmu-mstmm"].passed
    assert v["exudyn-fmu"].value == pytest.approx(0.25, rel=0.05)   # 2 pi 40 Hz 1 ms


@pytest.mark.parametrize("name", ["branched_tree", "rigid_body_on_springs", "spring_mass_chain",
                                  "ufcmt"])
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
