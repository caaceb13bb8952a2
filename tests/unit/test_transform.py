"""mstmm.transform.rotated: a model turned rigidly has the same physics.

Tolerances: frequencies to 1e-9 relative (MSTMM's root tolerance is far below; measured
8e-11 on the UFCMT, 1e-12 on the examples after a TOML round trip); FRFs to 1e-8
relative of their peak (the same linear solve in turned coordinates)."""

import numpy as np
import pytest

from mstmm.elements import ModelError
from mstmm.eigen import natural_frequencies
from mstmm.modelfile import default_model_path, dumps_model, examples_dir, list_examples, \
    load_model, loads_model
from mstmm.response import frf_direct
from mstmm.transform import rotated, rotation_matrix

R = rotation_matrix([1.0, 2.0, 3.0], 0.7)


def test_rotation_matrix_is_a_proper_rotation():
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-15)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
    # Rodrigues: the axis is fixed, a quarter turn about z takes x to y
    a = np.array([1.0, 2.0, 3.0]) / np.sqrt(14.0)
    assert np.allclose(R @ a, a, atol=1e-15)
    assert np.allclose(rotation_matrix([0, 0, 2], np.pi / 2) @ [1, 0, 0], [0, 1, 0],
                       atol=1e-15)
    with pytest.raises(ValueError):
        rotation_matrix([0, 0, 0], 1.0)


@pytest.mark.parametrize("path", [*list_examples(), default_model_path()],
                         ids=lambda p: p.stem)
def test_turned_model_has_the_same_frequencies(path):
    s0 = load_model(path)
    s1 = loads_model(dumps_model(rotated(s0, R, about=[0.3, -0.2, 1.0])))   # via TOML
    f0 = natural_frequencies(s0, fmax_hz=1200.0).frequencies_hz
    f1 = natural_frequencies(s1, fmax_hz=1200.0).frequencies_hz
    assert f1.size == f0.size
    np.testing.assert_allclose(f1, f0, rtol=1e-9)


def test_bodies_get_products_of_inertia_and_keep_their_mass_distribution():
    s0 = load_model(examples_dir() / "branched_tree.toml")
    s1 = rotated(s0, R)
    for b0, b1 in zip(s0.bodies, s1.bodies):
        np.testing.assert_allclose(b1.cm, R @ b0.cm, atol=1e-15)
        np.testing.assert_allclose(np.linalg.eigvalsh(b1.inertia),
                                   np.linalg.eigvalsh(b0.inertia), rtol=1e-12)
        off = b1.inertia - np.diag(np.diag(b1.inertia))
        ev = np.linalg.eigvalsh(b0.inertia)
        if np.ptp(ev) > 1e-6 * ev.max():          # an isotropic body (a cube) stays so
            assert np.abs(off).max() > 1e-3 * np.abs(b1.inertia).max()
        # the box of the turned box holds the body, so it is still realizable in it
        assert b1.bounds is not None and np.all(b1.realizability_margins() >= 0)
        lo, hi = b1.bounds
        assert np.all(lo <= b1.cm) and np.all(b1.cm <= hi)


def test_frf_is_the_same_along_turned_directions():
    s0 = load_model(examples_dir() / "cantilever_beam.toml")
    s1 = rotated(s0, R)
    f = np.linspace(5.0, 400.0, 60)
    i, o = s0.inputs[0].name, s0.outputs[0].name
    H0 = frf_direct(s0, f, [i], [o]).values
    H1 = frf_direct(s1, f, [i], [o]).values
    np.testing.assert_allclose(H1, H0, atol=1e-8 * np.abs(H0).max())


def test_a_matrix_that_is_not_a_rotation_is_refused():
    s0 = load_model(examples_dir() / "closed_loop.toml")
    with pytest.raises(ModelError, match="R"):
        rotated(s0, np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ModelError, match="orthonormal"):
        rotated(s0, 1.01 * np.eye(3))
