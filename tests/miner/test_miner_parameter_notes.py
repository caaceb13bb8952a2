"""The model file's notes: every stated basis computes to the stated number.

Each formula below is the one written in the entry's ``source`` (miner/data/miner_22h.toml);
a number edited without its note, or a note without its number, fails here.  Tolerances:
the file rounds to the digits it quotes (whole kg m^2, 3 digits for the priors).
"""

import math

import numpy as np
import pytest

from miner.assembly import mass_matrix
from miner.params import q_operating


def test_masses_and_inertias(par):
    v = par.values
    assert 7850 * 3 * 0.64 == pytest.approx(v["m2"], rel=0.01)          # 15.1 t
    assert 7000 + 32 * 150 == pytest.approx(v["m3"], rel=0.02)          # 7 t + 4.8 t
    assert v["m1"] / 130e3 == pytest.approx(0.46, abs=0.005)
    assert v["m4"] / 130e3 == pytest.approx(0.31, abs=0.005)
    assert v["m1"] + v["m2"] + v["m3"] + v["m4"] == 127e3
    m4, m2 = v["m4"], v["m2"]
    assert v["I40"] == pytest.approx(m4 * (4 ** 2 + 2 ** 2) / 12, abs=0.5)
    assert v["I44"] == pytest.approx(m4 * (4 ** 2 + 3 ** 2) / 12, abs=0.5)
    assert v["I41"] == pytest.approx(m4 * (3 ** 2 + 2 ** 2) / 12, abs=0.5)
    assert v["I11"] == pytest.approx(m2 * (3 ** 2 + 1 ** 2) / 12, abs=0.5)
    assert v["I2"] == pytest.approx(m2 * (3 ** 2 + 1 ** 2) / 12, abs=0.5)
    assert v["I12"] == pytest.approx(m2 * (1 ** 2 + 1 ** 2) / 12, abs=0.5)
    r = par.wheel["radius"] - par.cutter["diameter"] / 2        # 1.534 m, cutter centres
    h = par.wheel["width"]                                      # 0.48 m
    assert r == pytest.approx(1.534) and h == 0.48
    assert v["I30"] == pytest.approx(7000 * (3 * r * r + h * h) / 12 + 5000 * (r * r / 2 + h * h / 12), abs=0.5)
    assert v["I3"] == pytest.approx(7000 * r * r / 2 + 5000 * r * r, abs=0.5)


#: coordinate, its index in the mass matrix, the Table 1 frequency its prior assumed, and
#: the M_ii the note quotes
PRIORS = {"k1": ("z", 0, 1.7, 127000), "ke": ("e", 1, 16.6, 143186),
          "k2": ("theta", 2, 5.8, 174252), "k4": ("zp", 3, 8.6, 67000),
          "k4p": ("thetap", 4, 2.5, 252928), "kt": ("tw", 5, 17.1, 12731)}


@pytest.mark.parametrize("k", sorted(PRIORS))
def test_stiffness_priors(par, k):
    """prior = M_ii (2 pi f)^2, M_ii the mass matrix's diagonal at the operating point."""
    _, i, f, m_note = PRIORS[k]
    M = mass_matrix(par.values, q_operating(par))
    assert M[i, i] == pytest.approx(m_note, abs=0.5)
    assert par.priors[k] == pytest.approx(M[i, i] * (2 * math.pi * f) ** 2, rel=5e-3)
    assert f"{m_note}" in _source(k)


def test_dampings_follow_their_stated_rule(par):
    M = mass_matrix(par.values, q_operating(par))
    for c, (k, i) in {"c1": ("k1", 0), "ce": ("ke", 1), "c2": ("k2", 2), "c4p": ("k4", 3),
                      "cthp": ("k4p", 4), "ctw": ("kt", 5)}.items():
        assert par.dampings[c] == pytest.approx(2 * 0.10 * np.sqrt(par.values[k] * M[i, i]), rel=1e-12)


def _source(name):
    import tomllib
    from miner.params import DEFAULT_MODEL
    return tomllib.loads(DEFAULT_MODEL.read_text())["parameters"][name]["source"]
