"""Rainflow DELs against a hand-counted signal."""

import numpy as np
import pytest

from miner.fatigue import damage_equivalent_load


def test_del_of_the_astm_e1049_example():
    """ASTM E1049-85 Fig. 6 (rainflow example): -2, 1, -3, 5, -1, 3, -4, 4, -2 counts ranges
    3 (1/2), 4 (1 1/2), 6 (1/2), 8 (1), 9 (1/2); with m = 3 and N_ref = 1:
    DEL^3 = 0.5*27 + 1.5*64 + 0.5*216 + 512 + 0.5*729 = 1094.  Exact arithmetic: 1e-12."""
    s = [-2, 1, -3, 5, -1, 3, -4, 4, -2]
    assert damage_equivalent_load(s, m=3, n_ref=1) == pytest.approx(1094 ** (1 / 3), rel=1e-12)


def test_del_of_a_sine_is_its_range():
    """A sine of amplitude A with one cycle per second, N_ref = duration x 1 Hz: every full
    cycle has range 2A, so DEL = 2A up to the partial cycles at the ends (2 half cycles
    in 50: 2 % of the count, i.e. < 1 % after the cube root)."""
    t = np.linspace(0, 50, 50 * 200 + 1)
    s = 3.0 * np.sin(2 * np.pi * t)
    assert damage_equivalent_load(s, m=3, duration_s=50) == pytest.approx(6.0, rel=0.01)


def test_bad_exponent_is_refused():
    with pytest.raises(ValueError, match="Wöhler"):
        damage_equivalent_load([0, 1, 0], m=0, n_ref=1)
