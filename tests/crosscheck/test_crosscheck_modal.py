"""exudyn against MSTMM on every example model and the UFCMT: frequencies, mesh
convergence, mode count, MAC.

These run the same cases as ``ufcmt crosscheck`` (``crosscheck.compare.CASES``, with
their tolerances and reasons there) at the CLI's default settings: not reduced.  The
default mesh study is adaptive (4, 8, 16, ... elements per beam until exudyn's own
Richardson estimate says the mesh has converged): the example beams run to 128
(< 1 s each), the UFCMT's short beams stop at 16 (708 coordinates, about a second; the
128-element mesh the old fixed list ended with took 50-400 s).
Nothing here hard-codes a UFCMT frequency: the model is being reworked.
"""

import dataclasses

import numpy as np
import pytest

from mstmm.elements import Hinge
from mstmm.modelfile import default_model_path, examples_dir, list_examples, load_model

from crosscheck.compare import CASES, modal_verdicts
from crosscheck.exudyn_model import ExudynSettings, build_exudyn_model, signed_epsilons, \
    simulation_settings
from mstmm.eigen import natural_frequencies
from crosscheck.modal import MESH_CONVERGED, MIN_MESHES, convergence_study, exudyn_modes, \
    mstmm_modes, paired_mac
from crosscheck.variants import turned_system

FMAX_HZ = 1200.0
MODELS = [*list_examples(), default_model_path()]


@pytest.mark.parametrize("turned", [False, True], ids=["as-built", "turned"])
@pytest.mark.parametrize("path", MODELS, ids=lambda p: p.stem)
def test_cases_pass_on_every_model(path, turned):
    """Every model, as built along the global axes and turned by 0.7 rad about (1, 2, 3)
    (full inertia tensors, turned hinge frames, oblique beams: crosscheck.variants)."""
    system = load_model(path)
    if turned:
        system = turned_system(system)
    study = convergence_study(system, FMAX_HZ)
    verdicts = modal_verdicts(path.stem, study)
    beams = any(b.is_beam for b in system.bodies)
    expected = {"numerics", "mesh_convergence", "mode_count", "mac"}
    expected |= {"frequencies", "frequencies_extrapolated"} if beams else \
        {"frequencies_rigid"}
    assert {v.case for v in verdicts} == expected
    for v in verdicts:
        assert v.engine == "exudyn" and "exudyn" in v.name
        assert v.passed, (v.name, v.value, v.tolerance, v.details)
    assert len(study.mstmm) > 0
    if turned:
        inertia = [b.inertia for b in system.bodies if not b.is_beam and b.mass > 0]
        assert not inertia or max(abs(J[0, 1]) + abs(J[0, 2]) + abs(J[1, 2])
                                  for J in inertia) > 0


def test_exudyns_default_step_fails_the_numerics_case_on_the_turned_ufcmt():
    """Found by review: with exudyn's default forward difference (relativeEpsilon 1e-7)
    the turned UFCMT's frequencies moved by up to 0.49 % (0.23 % at 4 elements) while
    the unturned model's did not move, so the case passed by luck.  The numerics case
    must see it: exudyn's own step-error estimate then exceeds the fifth of the
    tolerance it may use (measured at 4 elements: estimate 7.9e-3, value 1.59 against
    the limit 0.2, the frequencies 0.30 % off against 0.070 % with the central step,
    whose estimate 1.2e-5 gives the value 0.002)."""
    system = turned_system(load_model(default_model_path()))
    forward = ExudynSettings(relative_epsilon=1e-7, central_differences=False)
    study = convergence_study(system, FMAX_HZ, meshes=(4,), settings=forward)
    v = {x.case: x for x in modal_verdicts("forward", study)}
    assert not v["numerics"].passed, v["numerics"].value
    good = convergence_study(system, FMAX_HZ, meshes=(4,))
    w = {x.case: x for x in modal_verdicts("central", good)}
    assert w["numerics"].passed and w["numerics"].value < 0.1, w["numerics"].value


def _one_percent_errors(system):
    """Every single 1 % error of a mass, an inertia (alone) or a hinge's translational or
    rotational stiffnesses: (label, perturbed system)."""
    out = []
    for el in system.elements:
        if isinstance(el, Hinge):
            for f in ("k", "kr"):
                v = np.asarray(getattr(el, f))
                if (np.isfinite(v) & (v > 0)).any():
                    out.append((f"{el.id}.{f}", dataclasses.replace(el, **{f: 1.01 * v})))
        elif not el.is_beam and el.mass > 0:
            out.append((f"{el.id}.mass", dataclasses.replace(el, mass=1.01 * el.mass)))
            out.append((f"{el.id}.inertia", dataclasses.replace(el,
                                                                inertia=1.01 * el.inertia)))
    return [(lab, system.with_element(e)) for lab, e in out]


@pytest.mark.parametrize("name", ["branched_tree", "closed_loop", "spring_mass_chain",
                                  "rigid_body_on_springs"])
def test_a_one_percent_error_fails_a_rigid_model(name):
    """Found by review: the 0.5 % tolerance for beams let a 1 % mass error in the
    generator pass on the models without beams, and then 1e-4 let some inertia-only and
    rotational-stiffness errors pass.  Judged at 1e-5 (exudyn against MSTMM <= 1e-6),
    every single 1 % error given to exudyn alone that moves a frequency by more than
    1.1e-5 (MSTMM's own shift; exudyn's error could hide at most 1e-6 of it) must fail;
    the rest move no frequency measurably, and are counted."""
    system = load_model(examples_dir() / f"{name}.toml")
    study = convergence_study(system, FMAX_HZ)
    f0 = study.mstmm.frequencies_hz
    invisible, seen = [], 0
    for lab, wrong_system in _one_percent_errors(system):
        shift = natural_frequencies(wrong_system, fmax_hz=FMAX_HZ).frequencies_hz
        shift = np.abs(shift[:f0.size] / f0 - 1).max() if shift.size >= f0.size else 1.0
        wrong = dataclasses.replace(study, exudyn=(exudyn_modes(wrong_system, FMAX_HZ),))
        v = {x.case: x for x in modal_verdicts("wrong", wrong)}["frequencies_rigid"]
        if shift > 1.1e-5:
            assert not v.passed, (name, lab, shift, v.value)
            seen += 1
        else:
            # e.g. the isolators' rotational stiffnesses of the machine on four
            # isolators (1.4e-6): their translational springs at a distance carry the
            # rocking; no frequency comparison can see such an error
            invisible.append(lab)
    assert seen >= len(invisible), (seen, invisible)


@pytest.mark.parametrize("name,body", [("cantilever_beam", None), ("ufcmt", 33)])
def test_a_one_percent_mass_error_fails_a_beam_model(name, body):
    """Found by review: on models with beams every single 1 % error passed the 0.5 %
    target.  The extrapolated case (1e-3) must fail a 1 % mass error of what carries the
    modes (the cantilever's beam, by its density; the UFCMT's fly-cutting head 33)."""
    path = default_model_path() if name == "ufcmt" else examples_dir() / f"{name}.toml"
    system = load_model(path)
    if body is None:
        el = next(b for b in system.bodies if b.is_beam)
        heavier = system.with_element(dataclasses.replace(el, rho=1.01 * el.rho))
    else:
        el = system.element(body)
        heavier = system.with_element(dataclasses.replace(el, mass=1.01 * el.mass,
                                                          inertia=1.01 * el.inertia))
    meshes = (4, 8) if name == "ufcmt" else (64, 128)
    good = {x.case: x for x in modal_verdicts("good", convergence_study(system, FMAX_HZ,
                                                                         meshes=meshes))}
    assert good["frequencies_extrapolated"].passed, good["frequencies_extrapolated"].value
    study = convergence_study(system, FMAX_HZ, meshes=meshes)
    runs = tuple(exudyn_modes(heavier, FMAX_HZ, ExudynSettings(beam_elements=n))
                 for n in meshes)
    wrong = dataclasses.replace(study, exudyn=runs)
    v = {x.case: x for x in modal_verdicts("wrong", wrong)}
    assert v["frequencies"].passed            # the 0.5 % target alone cannot see it
    assert not v["frequencies_extrapolated"].passed, v["frequencies_extrapolated"].value


def test_central_stiffness_is_the_mean_of_a_forward_and_a_backward_difference():
    """The backward difference is real (exudyn accepts the negative step once its range
    check is off, and divides by the same signed step): K(+e) and K(-e) differ, by an
    amount that falls with the step (first order: the forward-backward difference is
    2 e K'), and the central stiffness is their mean."""
    system = turned_system(load_model(examples_dir() / "closed_loop.toml"))
    K = {}
    for e in (1e-3, 1e-4):
        for sign in (1, -1):
            m = build_exudyn_model(system, ExudynSettings(relative_epsilon=e,
                                                          central_differences=False))
            K[sign * e] = _forward(m, sign * e)
    d3, d4 = np.abs(K[1e-3] - K[-1e-3]).max(), np.abs(K[1e-4] - K[-1e-4]).max()
    assert d3 > 0 and d4 > 0
    assert 5 < d3 / d4 < 20, (d3, d4)               # about 10: first order in the step
    m = build_exudyn_model(system, ExudynSettings(relative_epsilon=1e-4))
    np.testing.assert_array_equal(m.stiffness_matrix(), (K[1e-4] + K[-1e-4]) / 2)


def _forward(model, eps):
    import exudyn as exu
    sim = simulation_settings(eps)
    solver = exu.MainSolverStatic()
    with signed_epsilons():
        solver.InitializeSolver(model.mbs, sim)
        n = solver.GetODE2size()
        solver.ComputeJacobianODE2RHS(model.mbs, scalarFactor_ODE2=-1, scalarFactor_ODE2_t=0,
                                      scalarFactor_ODE1=0)
        K = np.array(solver.GetSystemJacobian())[:n, :n]
        solver.FinalizeSolver(model.mbs, sim)
    return K


def test_the_eigen_solution_is_exudyns_with_forward_differences():
    """ExudynModel.eigen replays ComputeODE2Eigenvalues' linear algebra: with exudyn's
    forward step it gives exudyn's eigenvalues and eigenvectors.  The cantilever has
    constraints (12 algebraic equations) but an analytic stiffness; the turned UFCMT
    has both (60 equations, numerically differentiated connectors)."""
    models = [load_model(examples_dir() / "cantilever_beam.toml"),
              turned_system(load_model(default_model_path()))]
    for system in models:
        m = build_exudyn_model(system, ExudynSettings(beam_elements=4, damping="none",
                                                      relative_epsilon=1e-7,
                                                      central_differences=False))
        assert m.n_ae > 0
        ev, vec = m.mbs.ComputeODE2Eigenvalues(simulationSettings=simulation_settings(1e-7),
                                               useAbsoluteValues=True)
        ours, our_vec = m.eigen()
        np.testing.assert_allclose(ours, np.asarray(ev), rtol=1e-12,
                                   atol=1e-9 * np.max(ours))
        np.testing.assert_allclose(our_vec, np.asarray(vec), rtol=0, atol=1e-12)


def test_exudyn_modes_solve_the_mean_stiffness_once():
    """Found by review: exudyn_modes averaged the eigenvalues of the +eps and -eps
    solutions (first order only; the shapes were the forward solution's, MAC 0.9964 on
    the turned UFCMT).  Its frequencies and shapes must be those of the one solution of
    the mean stiffness (the averaged eigenvalues differ from them by 8e-3 at this
    step).  rtol 1e-5: two identical exudyn solutions of the turned UFCMT differ by up
    to 2.8e-6 on its soft modes 1-2 (measured; exudyn's Jacobian is not bit-for-bit
    repeatable, and the 100 N m/rad springs beside 3e11 N/m ones make those modes
    ill-conditioned)."""
    system = turned_system(load_model(default_model_path()))
    st = ExudynSettings(beam_elements=4)
    ex = exudyn_modes(system, FMAX_HZ, st)
    m = build_exudyn_model(system, dataclasses.replace(st, damping="none"))
    ev, _ = m.eigen()                         # grounded machine: no rigid-body modes
    n = len(ex)
    np.testing.assert_allclose(ex.frequencies_hz, np.sqrt(ev[:n]) / (2 * np.pi),
                               rtol=1e-5)
    ref = mstmm_modes(system, FMAX_HZ)
    assert paired_mac(ref, ex).min() > 0.999     # 0.99988 at 4 elements; 0.9964 before


def test_mac_pairing_is_one_to_one_when_the_counts_differ():
    """With a mode missing, the modes are paired by largest total MAC, each exudyn mode
    at most once (review: argmax per row could pair two MSTMM modes with one)."""
    from crosscheck.compare import _pairing
    system = load_model(examples_dir() / "closed_loop.toml")
    ref = mstmm_modes(system, 200.0)
    ex = exudyn_modes(system, 200.0)
    keep = [j for j in range(len(ex)) if j != 1]                  # drop exudyn's mode 2
    short = dataclasses.replace(ex, frequencies_hz=ex.frequencies_hz[keep],
                                shapes=ex.shapes[:, keep])
    I, J, how = _pairing(ref, short)
    assert how.startswith("largest MAC") and len(set(J)) == len(J) == len(short)
    assert 1 not in I                                            # mode 2 has no partner
    v = {x.case: x for x in modal_verdicts("short", dataclasses.replace(
        convergence_study(system, 200.0), exudyn=(short,)))}
    assert not v["mode_count"].passed and v["mac"].value > 0.999


def test_extrapolation_pairs_the_meshes_by_mac():
    """At 16 elements the cantilever's modes 6-8 come in another order than at 32
    (review: pairing by index extrapolated them to 2.4e-3 / -2.75e-3); paired by MAC
    the extrapolation from (16, 32) is 1.8e-3 and from (32, 64) 3.6e-4 (measured)."""
    system = load_model(examples_dir() / "cantilever_beam.toml")
    v16 = {x.case: x for x in modal_verdicts("c", convergence_study(system, FMAX_HZ,
                                                                     meshes=(16, 32)))}
    v32 = {x.case: x for x in modal_verdicts("c", convergence_study(system, FMAX_HZ,
                                                                     meshes=(32, 64)))}
    assert v16["frequencies_extrapolated"].value < 2.0e-3
    assert v32["frequencies_extrapolated"].value < 5e-4
    # different numbers of modes at the two meshes: skipped (mesh_convergence fails)
    v = {x.case: x for x in modal_verdicts("c", convergence_study(system, FMAX_HZ,
                                                                   meshes=(8, 128)))}
    assert v["frequencies_extrapolated"].skipped and not v["mesh_convergence"].passed


@pytest.mark.parametrize("meshes", [(128, 16), (4, 4), (0, 8)])
def test_meshes_must_be_strictly_increasing(meshes):
    system = load_model(examples_dir() / "cantilever_beam.toml")
    with pytest.raises(ValueError, match="strictly increasing"):
        convergence_study(system, FMAX_HZ, meshes=meshes)


def test_no_mode_in_the_band_is_skipped_not_passed():
    """Found by review: --fmax 1 passed 5 of 5 cases with nothing compared."""
    system = load_model(examples_dir() / "closed_loop.toml")
    v = {x.case: x for x in modal_verdicts("empty", convergence_study(system, 1.0))}
    assert v["mode_count"].passed
    for case in ("frequencies_rigid", "numerics", "mac"):
        assert v[case].skipped and "nothing to compare" in v[case].skipped


def test_adaptive_mesh_study_stops_at_the_first_converged_mesh():
    """The cantilever's 64-element mesh is not converged by the rule (its estimate is
    above half the tolerance), 128 is; the estimate is a fair one: the true error at
    128 elements against MSTMM's exact beam is within a factor 2 of it."""
    system = load_model(examples_dir() / "cantilever_beam.toml")
    st = convergence_study(system, FMAX_HZ)
    rich = st.richardson()
    assert st.adaptive and len(st.meshes) >= MIN_MESHES
    assert rich[-1] <= MESH_CONVERGED < rich[-2]
    true = np.nanmax(np.abs(st.rel_errors()[-1]))
    assert 0.5 * rich[-1] < true < 2 * rich[-1]


def test_an_unconverged_mesh_fails():
    """Coarse meshes: the convergence case must fail, and so does the frequency case
    (the beam at 32 elements is 2.3 % off); a change in the number of modes in the band
    (4 -> 8 elements) or a single mesh cannot show convergence either."""
    system = load_model(examples_dir() / "cantilever_beam.toml")
    v = {x.case: x for x in modal_verdicts("coarse", convergence_study(system, FMAX_HZ,
                                                                        meshes=(16, 32)))}
    assert not v["mesh_convergence"].passed and v["mesh_convergence"].value > 0.01
    assert not v["frequencies"].passed
    for meshes in ((4, 8), (128,)):
        w = {x.case: x for x in modal_verdicts("x", convergence_study(system, FMAX_HZ,
                                                                     meshes=meshes))}
        assert not w["mesh_convergence"].passed, meshes


def test_closed_form_chain_in_exudyn_alone():
    """The generator alone against the closed form in the model file (not via MSTMM):
    the fixed-free chain's axial modes, f_j = 4.5300 .. 30.5416 Hz (5 digits given)."""
    system = load_model(examples_dir() / "spring_mass_chain.toml")
    ex = exudyn_modes(system, 40.0)
    ref = [m["frequency_hz"] for m in system.references["modes"]]
    assert len(ex) == 5
    np.testing.assert_allclose(ex.frequencies_hz, ref, rtol=2e-5)  # 5-6 digits in the file


def test_beam_converges_as_h_squared():
    """The linear geometrically exact beam: halving the element length divides the
    frequency error by about 4 (measured 3.9-4.1 on the first modes)."""
    system = load_model(examples_dir() / "cantilever_beam.toml")
    ref = mstmm_modes(system, 300.0)
    e = [exudyn_modes(system, 300.0, ExudynSettings(beam_elements=n)).frequencies_hz[:4]
         / ref.frequencies_hz[:4] - 1 for n in (8, 16, 32)]
    ratios = np.array(e[0]) / np.array(e[1]), np.array(e[1]) / np.array(e[2])
    for r in ratios:
        assert np.all((r > 3.0) & (r < 5.0)), ratios


def test_a_wrong_model_fails():
    """A hinge 10 % stiffer in exudyn only: the frequency case must fail."""
    system = load_model(examples_dir() / "rigid_body_on_springs.toml")
    h = next(e for e in system.elements if isinstance(e, Hinge))
    stiffer = system.with_element(dataclasses.replace(h, k=h.k * 1.1))
    study = convergence_study(system, 100.0, meshes=(1,))
    wrong = dataclasses.replace(study, exudyn=(exudyn_modes(stiffer, 100.0),))
    v = {x.case: x for x in modal_verdicts("wrong", wrong)}
    assert not v["frequencies_rigid"].passed
    assert v["frequencies_rigid"].max_rel_error > 1e-3


def test_mac_detects_a_swapped_pair():
    system = load_model(examples_dir() / "closed_loop.toml")
    ref = mstmm_modes(system, 200.0)
    ex = exudyn_modes(system, 200.0)
    assert paired_mac(ref, ex).min() > 0.999
    S = ex.shapes.copy()
    S[:, [0, 1]] = S[:, [1, 0]]
    swapped = dataclasses.replace(ex, shapes=S)
    assert paired_mac(ref, swapped)[:2].max() < 0.5


def test_generator_structure():
    """One node per rigid body and per beam node, one joint per rigid hinge direction
    set; constraints only where the file says inf."""
    system = load_model(examples_dir() / "cantilever_beam.toml")
    m = build_exudyn_model(system, ExudynSettings(beam_elements=5))
    # beam: 6 nodes x 6, tip block: 6
    assert m.n_ode2 == 6 * 6 + 6
    # two fully rigid hinges (clamp, tip block): 2 x 6 constraint equations
    assert m.n_ae == 12
    assert len(m.beam_nodes[2]) == 6


@pytest.mark.parametrize("kw", [{"beam_elements": 0}, {"shear_factor": 0.0},
                                {"damping": "modal"}, {"beta": -1.0},
                                {"relative_epsilon": 0.0}, {"relative_epsilon": -1e-5}])
def test_settings_are_validated(kw):
    with pytest.raises(ValueError):
        ExudynSettings(**kw)


def test_case_table_has_reasons():
    for c in CASES.values():
        assert c.reason and c.engine in ("exudyn", "fmu", "control") or "-" in c.engine


def test_a_beam_at_the_rxyz_singularity_is_run_turned():
    """Found by review: a beam whose local z axis lies along global x (the singular
    orientation of Rxyz nodes) was refused.  exudyn now gets the model turned rigidly
    (crosscheck.exudyn_model.exudyn_view) and the shapes are turned back: every modal
    case passes, at the same values as the cantilever along x."""
    from mstmm.transform import rotated
    from crosscheck.exudyn_model import exudyn_view
    system = load_model(examples_dir() / "cantilever_beam.toml")
    beam = next(b for b in system.bodies if b.is_beam)
    target = np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    singular = rotated(system, target @ beam.frame.T)
    sbeam = next(b for b in singular.bodies if b.is_beam)
    np.testing.assert_allclose(sbeam.frame[:, 2], [1.0, 0.0, 0.0], atol=1e-15)
    with pytest.raises(ValueError, match="Rxyz"):
        build_exudyn_model(singular)
    view, Q = exudyn_view(singular)
    assert not np.allclose(Q, np.eye(3))
    a = {v.case: v for v in modal_verdicts("x", convergence_study(system, FMAX_HZ))}
    st = convergence_study(singular, FMAX_HZ)
    assert st.finest.settings["turned_for_rxyz"]
    b = {v.case: v for v in modal_verdicts("singular", st)}
    for case, v in b.items():
        assert v.passed, (case, v.value, v.details)
    assert b["frequencies"].value == pytest.approx(a["frequencies"].value, rel=1e-3)
    assert b["mac"].value > 0.999
