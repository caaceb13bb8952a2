"""Realizable rigid bodies: the ``bounds`` box and the checks the loader makes with it.

A body of mass m whose material lies in [min_i, max_i] along axis i has its centre of
mass inside the box and a variance along i of at most (max_i - c_i)(c_i - min_i)
(Bhatia & Davis, Amer. Math. Monthly 107 (2000) 353); the variance is the second
moment about the centre of mass S_ii = tr(I)/2 - I_ii divided by m.
"""

from __future__ import annotations

import numpy as np
import pytest

from mstmm.elements import ModelError, RigidBody, realizability_margins
from mstmm.modelfile import (default_model_path, dumps_model, list_examples, load_model,
                             loads_model, package_file)

BOX = [[-0.1, -0.2, 0.0], [0.1, 0.2, 1.0]]

MODEL = """
[[rigid_body]]
id = 1
mass = {m}
cm = {cm}
inertia = {inertia}
bounds = {bounds}

[[hinge]]
id = 2
between = [1, "ground"]
at = [0, 0, 0]
k = [1e6, 1e6, 1e6]
kr = [1e4, 1e4, 1e4]
"""


def _text(m=10.0, cm=(0.0, 0.0, 0.5), inertia=(0.5, 0.5, 0.1), bounds=BOX):
    return MODEL.format(m=m, cm=list(cm), inertia=list(inertia), bounds=bounds)


def test_uniform_box_has_margin_two_thirds():
    # a uniform box has variance a^2/12 against the bound a^2/4: margin exactly 2/3
    m, a, b, c = 7.0, 0.2, 0.4, 1.0
    J = np.diag([m * (b * b + c * c), m * (a * a + c * c), m * (a * a + b * b)]) / 12
    mg = realizability_margins(m, [0, 0, 0.5], J, BOX)
    np.testing.assert_allclose(mg[3:], 2 / 3, rtol=1e-12)
    np.testing.assert_allclose(mg[:3], 0.5, rtol=1e-12)   # centre in the middle


def test_two_point_masses_at_the_faces_are_the_limit():
    # half the mass at each x face: S_xx = m (a/2)^2 = m (max - c)(c - min), margin 0;
    # the loader accepts it, and 0.1 % more second moment is refused
    m, half = 10.0, 0.1
    Sxx = m * half ** 2
    S = np.array([Sxx, 0.01, 0.02])          # small spreads in y, z
    J = np.diag(S.sum() - S)                  # I_ii = tr(S) - S_ii
    RigidBody(1, mass=m, cm=[0, 0, 0.5], inertia=J, bounds=BOX)
    assert realizability_margins(m, [0, 0, 0.5], J, BOX)[3] == pytest.approx(0, abs=1e-12)
    S2 = S * [1.001, 1, 1]
    with pytest.raises(ModelError) as err:
        RigidBody(1, mass=m, cm=[0, 0, 0.5], inertia=np.diag(S2.sum() - S2), bounds=BOX)
    assert err.value.field == "inertia" and "along x" in str(err.value)


def test_loader_names_file_element_and_field():
    with pytest.raises(ModelError) as err:
        loads_model(_text(cm=(0.0, 0.0, 1.2)), source="m.toml")
    msg = str(err.value)
    assert "m.toml" in msg and "element 1" in msg and "'cm'" in msg and "outside" in msg
    with pytest.raises(ModelError) as err:
        loads_model(_text(inertia=(5.0, 5.0, 1.0)), source="m.toml")
    assert "'inertia'" in str(err.value) and "no mass distribution" in str(err.value)


@pytest.mark.parametrize("bounds, words", [
    ("[[0, 0, 0], [1, 1]]", "two rows of 3 numbers"),
    ("[[0, 0, 0], [1, 1, 0]]", "max must exceed min along z"),
    ("[[0, 0, 0], [1, 1, \"a\"]]", "two rows of 3 numbers"),
])
def test_malformed_bounds(bounds, words):
    with pytest.raises(ModelError) as err:
        loads_model(_text(bounds=bounds), source="m.toml")
    assert err.value.field == "bounds" and words in str(err.value)


def test_issue_head_is_refused():
    # the earlier calibrated head 33 (issue 9): centre of mass at z = 2.0016 m, below the
    # head's own bottom (z 2.03); with the head's box the loader refuses it
    with pytest.raises(ModelError) as err:
        RigidBody(33, mass=81.5, cm=[-0.325, 0, 2.0016], inertia=[0.737, 1.073, 1.766],
                  bounds=[[-0.65, -0.325, 2.03], [0.0, 0.325, 2.11]])
    assert err.value.field == "cm"


def test_bounds_round_trip():
    s = loads_model(_text(), source="m.toml")
    s2 = loads_model(dumps_model(s), source="dumped")
    np.testing.assert_array_equal(s2.by_id[1].bounds, s.by_id[1].bounds)


def _bundled():
    paths = [default_model_path(), package_file("ufcmt_prior.toml")] + list(list_examples())
    return [p for p in paths if p.exists()]


@pytest.mark.parametrize("path", _bundled(), ids=lambda p: p.stem)
def test_every_bundled_body_declares_its_geometry(path):
    s = load_model(path)          # loading checks realizability
    bodies = [e for e in s.elements if isinstance(e, RigidBody)]
    missing = [e.id for e in bodies if e.bounds is None]
    assert not missing, f"{path.name}: bodies without bounds {missing}"
    for e in bodies:
        assert np.all(e.realizability_margins() >= 0), (path.name, e.id)
