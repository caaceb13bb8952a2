"""mstmm natural frequencies against the independent global formulation.

Source of every reference value: :class:`mstmm.global_form.GlobalModel` -- assembled
mass and stiffness matrices solved with ``scipy.linalg.eigh``, written independently of
``mstmm.transfer``/``assembly``/``topology``.  For rigid bodies and elastic hinges it is
exact (no discretisation), so both methods must agree to round-off: the TMM roots are
refined to rtol 1e-12 and eigh is backward stable (~1e-14 on omega^2 for these
well-scaled problems).  Tolerance everywhere: 1e-8 relative (specified), a margin of
~1e3 over the expected error.
"""

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from mstmm.eigen import natural_frequencies
from mstmm.elements import Hinge, RigidBody
from mstmm.global_form import GlobalModel
from mstmm.modelfile import examples_dir, load_model
from mstmm.system import System

RTOL = 1e-8


def _compare(system, fmax_hz, *, fmin_hz=0.0):
    res = natural_frequencies(system, fmax_hz, fmin_hz)
    oracle = GlobalModel(system).frequencies_hz(fmax_hz, max(fmin_hz, res.fmin_hz))
    oracle = oracle[oracle > res.fmin_hz]
    assert len(res) == oracle.size, (res.frequencies_hz, oracle, res.notes)
    np.testing.assert_allclose(res.frequencies_hz, oracle, rtol=RTOL)
    assert res.verified, res.notes
    assert res.expected_count == oracle.size
    return res


# ----------------------------------------------------------------- bundled examples
def test_rigid_body_on_springs():
    # 500 kg machine on four isolators, offset and raised CM: all six modes
    s = load_model(examples_dir() / "rigid_body_on_springs.toml")
    res = _compare(s, 40.0)
    assert len(res) == 6
    # and the hand-assembled values in the file header (4 significant digits)
    np.testing.assert_allclose(res.frequencies_hz,
                               [8.314, 8.684, 17.133, 18.199, 28.420, 29.073], rtol=1e-4)


@pytest.mark.parametrize("name, fmax", [("closed_loop", 400.0), ("branched_tree", 400.0)])
def test_example_vs_global(name, fmax):
    s = load_model(examples_dir() / f"{name}.toml")
    res = _compare(s, fmax)
    assert len(res) >= 6
    # reference modes of the file (independent hand-assembled models, 4 digits)
    for ref in s.references["modes"]:
        assert res.frequencies_hz[ref["n"] - 1] == pytest.approx(ref["frequency_hz"],
                                                                  rel=2e-4)


def test_examples_all_modes_vs_global():
    # every mode of the purely rigid examples (the whole spectrum)
    for name in ("closed_loop", "branched_tree", "rigid_body_on_springs"):
        s = load_model(examples_dir() / f"{name}.toml")
        fmax = 1.05 * GlobalModel(s).frequencies_hz().max()
        res = _compare(s, fmax)
        assert len(res) == 6 * len(s.bodies), name


# ---------------------------------------------------------- random trees and loops
def _inertia(angles, e):
    Q = Rotation.from_euler("zyx", angles).as_matrix()
    return Q @ np.diag(e) @ Q.T


@st.composite
def rigid_systems(draw):
    """A random tree of 2-8 rigid bodies on elastic hinges, plus 0-2 extra loop hinges
    (between two bodies, or a body and the ground: a loop through the ground).
    Returns ``(system, number of extra body-body hinges)``.

    Masses 1..10 kg; inertia Q diag(e) Q^T with e in [1, 2] (so the triangle inequality
    e1 + e2 >= e3 holds); bodies in a 1 m cube; hinges at random points between the two
    bodies they join, random frames, stiffnesses 1e4..1e6 (N/m and N m/rad).
    """
    n = draw(st.integers(2, 8))
    unit = st.floats(0.0, 1.0, allow_nan=False)
    logk = st.floats(4.0, 6.0, allow_nan=False)
    angles = st.lists(st.floats(-np.pi, np.pi, allow_nan=False), min_size=3, max_size=3)
    els = []
    cms = []
    for i in range(n):
        m = draw(st.floats(1.0, 10.0, allow_nan=False))
        e = draw(st.lists(st.floats(1.0, 2.0, allow_nan=False), min_size=3, max_size=3))
        cm = np.array([draw(unit) for _ in range(3)])
        cms.append(cm)
        els.append(RigidBody(id=i + 1, mass=m, cm=cm, inertia=_inertia(draw(angles), e)))

    hid = [100]

    def hinge(a, b):
        pa = cms[a - 1] if a != "ground" else cms[b - 1] - np.array([0, 0, 0.5])
        pb = cms[b - 1]
        t = draw(st.floats(0.1, 0.9, allow_nan=False))
        jitter = np.array([draw(st.floats(-0.1, 0.1, allow_nan=False)) for _ in range(3)])
        at = pa + t * (pb - pa) + jitter
        k = [10 ** draw(logk) for _ in range(3)]
        kr = [10 ** draw(logk) for _ in range(3)]
        R = Rotation.from_euler("zyx", draw(angles)).as_matrix()
        hid[0] += 1
        return Hinge(id=hid[0], between=(a, b), at=at, k=k, kr=kr, frame=R)

    els.append(hinge("ground", 1))
    for i in range(2, n + 1):
        els.append(hinge(draw(st.integers(1, i - 1)), i))
    body_loops = 0
    for _ in range(draw(st.sampled_from([0, 1, 2, 2]))):
        a = draw(st.sampled_from(["ground"] + list(range(1, n + 1))))
        b = draw(st.sampled_from([x for x in range(1, n + 1) if x != a]))
        els.append(hinge(a, b))
        body_loops += a != "ground"
    return System(elements=els, name="random"), body_loops


@settings(max_examples=150, deadline=None, derandomize=False,
          suppress_health_check=[HealthCheck.too_slow])
@given(rigid_systems(), st.floats(0.3, 1.05))
def test_random_trees_and_loops_vs_global(drawn, frac):
    # all modes below fmax (a random fraction of the highest natural frequency, up to
    # the whole spectrum): same count, same values to 1e-8 relative.  fmax is moved
    # off any natural frequency so the band edge is unambiguous.
    system, body_loops = drawn
    event(f"{len(system.bodies)} bodies, {len(system.hinges) - len(system.bodies)} extra "
          f"hinges, {body_loops} cuts")
    # topology: each extra body-body hinge closes one loop -> exactly one automatic cut;
    # an extra ground hinge is a fixed end, not a cut
    assert len(system.topology.auto_cuts) == len(system.topology.cuts) == body_loops
    n = system.topology.n_unknowns
    assert system.topology.n_rows == n
    oracle = GlobalModel(system).frequencies_hz()
    assert oracle.size == 6 * len(system.bodies)
    fmax = frac * oracle.max()
    near = np.abs(oracle - fmax) < 1e-6 * fmax
    if near.any():
        fmax *= 1 + 1e-5
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # the count is asserted
        _compare(system, fmax)
