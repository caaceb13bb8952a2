"""Four-way time responses and python-control reductions: the cases of ``ufcmt
crosscheck`` (tolerances and reasons in ``crosscheck.compare.CASES``).

Reduced where the full run is slow: on the UFCMT the record is 0.15 s instead of 0.5 s
(the comparison window then starts at 0.06 s instead of after one revolution) and the
exudyn beams have 4 elements, fixed, instead of the cheapest mesh of the modal study
that meets the prediction budget (4 there too, see the report); exudyn's run at the
full settings takes 25-40 s per load case idle, 2-3 times that under load.  The
cantilever's exudyn time run (128 elements at 5e-5 s, 10000 steps of a 780-coordinate
beam: 1.5 min idle) is left to the CLI; its choice of step and mesh is tested here.
The five-mass chain runs at the full settings, and so do all the reductions.
"""

import numpy as np
import pytest

from mstmm.modelfile import default_model_path, examples_dir, load_model

from crosscheck.reductions import ReductionOptions, channel_error, reduction_study, \
    reduction_verdicts
from crosscheck.timeresp import ENGINES, TimeOptions, four_way, time_verdicts


def _check_time(path, options, study=None):
    system = load_model(path)
    fw = four_way(system, path, options, study=study)
    assert not fw.skipped
    every = time_verdicts(path.stem, fw)
    # both load cases are always listed: a case the model cannot run is skipped, with
    # its reason, not left out
    assert len(every) == 12
    verdicts = [v for v in every if not v.skipped]
    assert len(verdicts) == 6 * len(fw.cases)
    assert all(v.skipped and not v.passed for v in every if v not in verdicts)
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
    """Full settings.  The chain has no beams: exudyn differs from the others only by its
    integrator (and the hold), which the prediction knows exactly, so the measured
    difference must be the predicted one (measured within 3 %; 25 % allowed)."""
    fw = _check_time(examples_dir() / "spring_mass_chain.toml", TimeOptions())
    assert {c.name for c in fw.cases} == {"cutting force", "ground acceleration"}
    for c in fw.cases:
        measured = max(fw.nrms(c.name, "exudyn", b) for b in ENGINES[1:])
        assert measured == pytest.approx(fw.prediction.total(c.name), rel=0.25)
        assert fw.prediction.total(c.name) <= fw.options.prediction_budget


def test_step_and_mesh_choice_on_the_cantilever():
    """The cantilever beam, the case that needs the argument: the pair run meets the
    budget, every cheaper pair evaluated does not, and the frequency part falls with
    the mesh as the frequency errors do (h^2: about 4 per halving)."""
    from crosscheck.modal import convergence_study
    from crosscheck.stepchoice import choose_settings, exudyn_runs
    from crosscheck.timeresp import choose_channels, rayleigh_system
    from mstmm.eigen import natural_frequencies
    from mstmm.response import modal_state_space

    system = load_model(examples_dir() / "cantilever_beam.toml")
    study = convergence_study(system, 1200.0)
    opts = TimeOptions()
    f_in, g_in, out = choose_channels(system)
    modal = natural_frequencies(system, fmax_hz=opts.fmax_modes_hz)
    f = modal.frequencies_hz
    beta = 2 * system.modal_damping / (2 * np.pi * np.median(f[f <= 1200.0]))
    ss = modal_state_space(rayleigh_system(system, beta), [f_in], [out],
                           fmax_hz=opts.fmax_modes_hz)
    pred = choose_settings(system, ss, f_in, g_in, out, opts,
                           exudyn_runs(system, modal, opts, study))
    chosen = (pred.beam_elements, pred.dt)
    assert not pred.note
    assert pred.total("cutting force") <= opts.prediction_budget
    for key in pred.mesh:
        if pred.cost[key] < pred.cost[chosen]:
            assert pred.total("cutting force", *key) > opts.prediction_budget, key
    parts = {n: pred.mesh[(n, dt)]["cutting force"] for n, dt in pred.mesh
             if dt == max(opts.dt_candidates)}
    ns = sorted(parts)
    assert len(ns) >= 3 and ns[-1] == pred.beam_elements
    for a, b in zip(ns, ns[1:]):
        assert 3.0 < parts[a] / parts[b] < 5.0, parts


def test_four_way_cantilever_reduced():
    from crosscheck.modal import convergence_study
    path = examples_dir() / "cantilever_beam.toml"
    study = convergence_study(load_model(path), 1200.0)
    fw = _check_time(path, TimeOptions(duration=0.15), study)
    assert fw.options.beam_elements in study.meshes
    assert fw.prediction.total("cutting force") <= fw.options.prediction_budget


def test_four_way_ufcmt_reduced():
    _check_time(default_model_path(), TimeOptions(duration=0.15, beam_elements=4))


def test_time_comparison_detects_a_shift():
    """A response delayed by 1 ms must fail the 2 % case (the metric can fail)."""
    from crosscheck.timeresp import FourWay, LoadCase
    opts = TimeOptions(duration=0.5, dt=2e-5)
    t = np.arange(25001) * opts.dt
    y = np.sin(2 * np.pi * 40 * t) * np.exp(-t)
    fw = FourWay("synthetic", output="y", options=opts,
                 cases=[LoadCase("cutting force", "F", t, np.zeros_like(t))])
    fw.y["cutting force"] = {e: y for e in ENGINES}
    fw.elapsed["cutting force"] = {e: 0.0 for e in ENGINES}
    ran = [v for v in time_verdicts("same", fw) if not v.skipped]
    assert len(ran) == 6 and all(v.passed for v in ran)
    fw.y["cutting force"]["exudyn"] = np.concatenate([np.zeros(50), y[:-50]])
    v = {x.engine: x for x in time_verdicts("shifted", fw) if x.case == "time_force"}
    assert not v["exudyn-fmu"].passed and v["fmu-mstmm"].passed
    assert v["exudyn-fmu"].value == pytest.approx(0.25, rel=0.05)   # 2 pi 40 Hz 1 ms


@pytest.mark.parametrize("name", ["branched_tree", "cantilever_beam", "closed_loop",
                                  "rigid_body_on_springs", "spring_mass_chain", "ufcmt"])
def test_reductions(name):
    path = default_model_path() if name == "ufcmt" else examples_dir() / f"{name}.toml"
    st = reduction_study(load_model(path), ReductionOptions(), name)
    assert not st.skipped
    verdicts = reduction_verdicts(name, st)
    assert [v.case for v in verdicts] == ["frf_full", "balred_order", "modal_order"]
    for v in verdicts:
        assert v.engine == "control"
        if name == "rigid_body_on_springs" and v.case == "modal_order":
            # a rigid body on springs driven in every direction: all 6 modes participate,
            # only the full modal model meets the tolerance; there is no truncation to
            # judge, and the case says so instead of passing (found by review)
            assert v.skipped and "below the full 6 modes" in v.skipped and not v.passed
            continue
        assert v.passed, (v.name, v.value, v.details.get("recommended"))
    # Hankel singular values sorted, and the recommendation is a real reduction.  Only
    # those a Gramian product can resolve: sigma = sqrt(eig(P Q)) has an absolute error
    # of about sqrt(eps) sigma_max (eig(P Q) is accurate to eps sigma_max^2); below that
    # slycot's values are noise and come out in any order (measured: 3.5e-9 sigma_max
    # after 1.7e-37 on the closed loop, 5.9e-8 after 1e-93 on the chain, whose channels
    # neither excite nor see the lateral modes)
    h = st.hsv[np.isfinite(st.hsv)]
    assert h.size >= st.recommended_balanced
    h = h[h > np.sqrt(np.finfo(float).eps) * h.max()]
    assert h.size >= st.recommended_balanced
    assert np.all(np.diff(h) <= 1e-12 * h[0])
    assert st.recommended_balanced < st.n_states
    assert st.recommended_modes <= st.mode_hz.size


def test_a_model_without_channels_lists_its_time_and_reduction_cases_as_skipped():
    """Found by review: a model without inputs or outputs exited 0 with its time and
    reduction cases missing from cases[].  They are listed, skipped, with the reason."""
    from crosscheck.run import Options, check_model
    path = examples_dir() / "free_free_beam.toml"
    check = check_model(path, Options(meshes=(64, 128)))
    skipped = {v.case for v in check.verdicts if v.skipped}
    assert skipped == {"time_force", "time_ground", "frf_full", "balred_order",
                       "modal_order"}
    for v in check.verdicts:
        if v.skipped:
            assert not v.passed and np.isnan(v.value) and v.status == "skipped"
            assert v.as_json()["skipped"] == v.skipped


def test_channel_error_scales_cross_channels_by_the_output():
    H = np.zeros((3, 1, 2), complex)
    H[:, 0, 0] = 1.0
    H[:, 0, 1] = 1e-16                     # zero by symmetry, round-off
    G = H.copy()
    G[:, 0, 1] = 2e-16
    # 1e-16 against 1 % of the real channel: 1e-14, not 100 %
    assert channel_error(G, H, groups=["force", "force"]) == pytest.approx(1e-14)
    assert channel_error(G, H) == pytest.approx(1.0)
    # one input, two outputs of one quantity: the symmetric zero row against the other
    H2 = np.zeros((3, 2, 1), complex)
    H2[:, 0, 0], H2[:, 1, 0] = 1.0, 1e-21
    G2 = H2.copy()
    G2[:, 1, 0] = 4e-21
    assert channel_error(G2, H2, out_groups=["displacement"] * 2) < 1e-15


def test_channel_error_measures_a_real_channel_against_itself():
    """A real channel ten times weaker than the strongest of its kind (the UFCMT's
    tip_rel_z / Fz against tip_rel_y / Fy) that is 20 % off must come out at 20 %, not at
    the 2 % its error is of the stronger channel (the old measure recommended an 18-mode
    truncation of the UFCMT that missed the holder mode this way)."""
    H = np.ones((3, 2, 2), complex)
    H[:, 1, 1] = 0.1                              # the weaker real channel
    G = H.copy()
    G[1, 1, 1] = 0.12
    err = channel_error(G, H, groups=["force", "force"],
                        out_groups=["displacement"] * 2)
    assert err == pytest.approx(0.2)
