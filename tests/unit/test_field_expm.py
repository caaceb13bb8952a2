"""The closed-form exponential of beam field matrices (mstmm.transfer.field_expm).

The reference is a 40-digit ``mpmath.expm`` of the same matrix (mpmath comes with sympy,
a dependency).  Tolerance 1e-13 per entry, relative to that entry: the closed form is a
few dozen double operations per entry with no cancellation (measured <= 8e-16 real,
<= 2e-14 at complex frequency); scipy's Pade expm, which it replaces in the determinant,
is measured against the same reference (up to 3e-13 on short segments).
"""

import mpmath
import numpy as np
import pytest
import scipy.linalg

from mstmm import Beam
from mstmm.transfer import beam_field_matrix, field_expm

BEAMS = [
    # slender steel rod (the benchmark's beam)
    Beam(1, "rod", start=[0, 0, 0], end=[0, 0, 0.6], E=2.1e11, G=8.1e10, rho=7850,
         A=1.2e-3, Iy=2.5e-7, Iz=1.6e-7, J=3e-7),
    # stubby 100 x 100 mm arm (the UFCMT head's section): axial/torsion waves matter
    Beam(2, "arm", start=[0, 0, 0], end=[0.175, 0, 0], E=2.06e11, G=7.9e10, rho=7850,
         A=0.01, Iy=8.33e-6, Iz=8.33e-6, J=1.4e-5),
]


def _reference(F):
    with mpmath.workdps(40):
        E = mpmath.expm(mpmath.matrix(F.tolist()))
        return np.array([[complex(E[i, j]) for j in range(F.shape[1])]
                         for i in range(F.shape[0])])


def _entrywise(E, R):
    m = np.abs(R) > 1e-300
    return float(np.max(np.abs(E - R)[m] / np.abs(R)[m]))


@pytest.mark.parametrize("beam", BEAMS, ids=lambda b: b.name)
@pytest.mark.parametrize("s", [0.004, 0.05, 0.3])
def test_matches_a_40_digit_exponential(beam, s):
    rho_a = beam.rho * beam.A
    ei = beam.E * min(beam.Iy, beam.Iz)
    for beta_s in [0.0, 1e-4, 0.3, 0.99, 1.01, 2.5, 4.0, 6.0]:     # both sides of |x| = 1
        w = (beta_s / s) ** 2 * np.sqrt(ei / rho_a)
        F = beam_field_matrix(beam, np.array([w]))[0] * s
        R = _reference(F).real
        ours = _entrywise(field_expm(F[None])[0], R)
        assert ours < 1e-13, (w, s)
        # and no worse than scipy's Pade exponential (measured 1e-16 to 3e-13 here)
        assert ours <= 2 * _entrywise(scipy.linalg.expm(F), R) + 1e-15


@pytest.mark.parametrize("beam", BEAMS, ids=lambda b: b.name)
def test_complex_frequency_and_damping(beam):
    """Complex omega (the argument-principle count) and Kelvin-Voigt damping."""
    s = 0.1
    for w in [30.0 + 5j, 2000.0 * (1 + 0.4j), 9000.0 * np.exp(0.7j)]:
        F = beam_field_matrix(beam, np.array([w]))[0] * s
        assert _entrywise(field_expm(F[None])[0], _reference(F)) < 1e-13
    F = beam_field_matrix(beam, np.array([3000.0]), damped=True, beta=2e-5)[0] * s
    assert np.iscomplexobj(F)
    assert _entrywise(field_expm(F[None])[0], _reference(F)) < 1e-13


def test_batched_equals_one_by_one_and_zero_frequency():
    beam = BEAMS[0]
    w = np.linspace(0.0, 2 * np.pi * 5000, 97)
    F = beam_field_matrix(beam, w) * 0.15
    E = field_expm(F)
    for k in (0, 13, 96):
        assert np.array_equal(E[k], field_expm(F[k:k + 1])[0])
    # omega = 0: the static field matrix is nilpotent, expm = I + F + F^2/2 + F^3/6
    F0 = F[0]
    exact = np.eye(12) + F0 + F0 @ F0 / 2 + F0 @ F0 @ F0 / 6
    assert np.max(np.abs(E[0] - exact)) <= 1e-15 * np.max(np.abs(exact))


def test_large_beta_s_stays_accurate():
    """Far beyond the segments the search uses (beta s <= 4), where a single formula
    would subtract cosh from cos in the axial and torsion blocks."""
    beam = BEAMS[0]
    F = beam_field_matrix(beam, np.array([1.2e6]))[0] * 0.2         # beta s ~ 28
    assert _entrywise(field_expm(F[None])[0], _reference(F).real) < 1e-12


def test_refuses_a_matrix_that_is_not_made_of_cycles():
    """A coupling between the blocks (e.g. rotary inertia or preload in another beam
    theory) must not silently get the wrong exponential."""
    F = beam_field_matrix(BEAMS[0], np.array([500.0])) * 0.1
    F[0, 1, 0] = 1e-3
    with pytest.raises(ValueError, match="not diagonal"):
        field_expm(F)
