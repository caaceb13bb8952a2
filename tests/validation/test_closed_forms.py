"""Natural frequencies and modal quantities of mstmm against closed-form solutions.

The transfer matrix method is exact for rigid bodies, springs and Euler-Bernoulli beams
(no discretisation), so the tolerances below are set by the root refinement
(``natural_frequencies`` refines roots to rtol 1e-12) and by the quadrature of the
inner products, with a safety margin stated next to each assertion.
"""

import warnings
from functools import lru_cache

import numpy as np
import pytest
from scipy.optimize import brentq

from mstmm.eigen import natural_frequencies
from mstmm.elements import Beam, Hinge, RigidBody
from mstmm.global_form import GlobalModel
from mstmm.modelfile import examples_dir, load_model
from mstmm.modes import inner_mass, inner_stiffness, mode_shapes
from mstmm.system import System

INF = np.inf
TWO_PI = 2.0 * np.pi
RIGID = (INF, INF, INF)

# Source: roots of 1 + cos x cosh x = 0 (clamped-free) and 1 - cos x cosh x = 0
# (free-free), Blevins, "Formulas for Natural Frequency and Mode Shape", table 8-1.
BL_CLAMPED = np.array([1.8751040687, 4.6940911330, 7.8547574382, 10.9955407349])
BL_FREE = np.array([4.7300407449, 7.8532046241, 10.9956078380])


def _beam_roots(sign, n):
    """First n roots of 1 + sign cos x cosh x = 0 (x > 0, excluding x = 0), refined with
    brentq in the scaled form cos x + sign / cosh x (no overflow)."""
    out = []
    for j in range(1, n + 1):
        c = (2 * j - 1) * np.pi / 2 if sign > 0 else (2 * j + 1) * np.pi / 2
        out.append(brentq(lambda x: np.cos(x) + sign / np.cosh(x), c - 1.0, c + 1.0,
                          xtol=1e-15))
    return np.array(out)


def test_tabulated_beam_constants_are_the_roots():
    # sanity of the constants used below (10 significant digits in the table)
    np.testing.assert_allclose(_beam_roots(+1, 4), BL_CLAMPED, rtol=1e-10)
    np.testing.assert_allclose(_beam_roots(-1, 3), BL_FREE, rtol=1e-10)


# ------------------------------------------------------------- 1. spring-mass chains
def _chain(n, m, k):
    """Fixed-free chain of n lumped masses along x; springs k along x, rigid otherwise."""
    els = []
    for i in range(n):
        els.append(RigidBody(id=10 + i, mass=m, cm=(float(i + 1), 0, 0), inertia=(0, 0, 0),
                             kind="lumped_mass"))
        left = 10 + i - 1 if i else "ground"
        els.append(Hinge(id=100 + i, between=(left, 10 + i), at=(i + 0.5, 0.0, 0.0),
                         k=(k, INF, INF), kr=RIGID))
    return System(elements=els, name=f"{n}-mass chain")


def _chain_closed_form(n, m, k):
    # Source: fixed-free chain of n equal masses and springs (eigenvalues of the
    # tridiagonal stiffness matrix), omega_j = 2 sqrt(k/m) sin((2j - 1) pi / (2 (2n + 1)));
    # quoted in the spring_mass_chain.toml header
    j = np.arange(1, n + 1)
    return 2 * np.sqrt(k / m) * np.sin((2 * j - 1) * np.pi / (2 * (2 * n + 1))) / TWO_PI


@pytest.mark.parametrize("n, m, k", [(1, 2.0, 5e4), (3, 0.7, 2e5), (8, 2.0, 5e4)])
def test_spring_mass_chain_fixed_free(n, m, k):
    exact = _chain_closed_form(n, m, k)
    res = natural_frequencies(_chain(n, m, k), exact[-1] * 1.2)
    assert res.verified
    assert len(res) == n
    # Tolerance 1e-6 relative (as specified); the method is exact, roots refined to 1e-12
    np.testing.assert_allclose(res.frequencies_hz, exact, rtol=1e-6)


def test_spring_mass_chain_example_file():
    # the bundled example (5 x 10 kg rigid cylinders, k = 1e5 N/m, lateral springs 1e3 k)
    # Source: its header -- axial modes decouple exactly, same closed form, N = 5.
    s = load_model(examples_dir() / "spring_mass_chain.toml")
    exact = _chain_closed_form(5, 10.0, 1e5)
    res = natural_frequencies(s, 60.0)
    assert res.verified
    # Tolerance 1e-6 relative (specified)
    np.testing.assert_allclose(res.frequencies_hz, exact, rtol=1e-6)


def test_spring_mass_chain_example_wide_band():
    # Same five axial modes, but searched in a band that also holds the lateral modes
    # (129.7, 388.1, 649.8, 841.8, 964.8 Hz, all double: the chain is axisymmetric).
    # The low roots must not depend on the band; tolerance 1e-6 relative as above.
    s = load_model(examples_dir() / "spring_mass_chain.toml")
    exact = _chain_closed_form(5, 10.0, 1e5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = natural_frequencies(s, 700.0)
    oracle = GlobalModel(s).frequencies_hz(700.0, 1e-3)
    assert res.verified, res.notes
    np.testing.assert_allclose(res.frequencies_hz[:5], exact, rtol=1e-6)
    assert len(res) == oracle.size


def test_two_mass_free_free():
    # Source: two masses joined by a spring, no ground: one elastic mode
    # omega = sqrt(k (1/m1 + 1/m2)); the 6 rigid-body modes (omega = 0) are outside the
    # searched band.  Rigid bodies (not lumped masses) so that the free rotations carry
    # inertia; everything but the axial spring is rigid.
    m1, m2, k = 2.0, 3.0, 1e4
    els = [RigidBody(id=1, mass=m1, cm=(0, 0, 0), inertia=(0.1, 0.2, 0.25)),
           RigidBody(id=2, mass=m2, cm=(1, 0, 0), inertia=(0.3, 0.2, 0.4)),
           Hinge(id=3, between=(1, 2), at=(0.5, 0, 0), k=(k, INF, INF), kr=RIGID)]
    res = natural_frequencies(System(elements=els), 40.0)
    assert res.verified
    # Tolerance 1e-6 relative (as specified for the chain)
    np.testing.assert_allclose(res.frequencies_hz,
                               [np.sqrt(k * (1 / m1 + 1 / m2)) / TWO_PI], rtol=1e-6)


# ----------------------------------------------------------------------- 2. beams
E, G, RHO = 2.1e11, 8.1e10, 7850.0
A_SEC = 4.0e-4
IY, IZ = 2.0e-9, 5.4e-9          # Iy != Iz: the two bending planes differ
J_T = 4.0e-9
L_B = 1.0


def _free_beam(Iy=IY, Iz=IZ, J=J_T, Ip=None, L=L_B):
    return Beam(id=1, start=(0, 0, 0), end=(L, 0, 0), E=E, G=G, rho=RHO, A=A_SEC, Iy=Iy,
                Iz=Iz, J=J, Ip=Ip, y_axis=(0, 1, 0))


def _cantilever(**kw):
    b = _free_beam(**kw)
    return System(elements=[b, Hinge(id=2, between=("ground", 1), at=(0, 0, 0))],
                  name="cantilever")


def _bending_hz(bl, I, L=L_B):
    # Source: Euler-Bernoulli, omega = (beta L)^2 / L^2 sqrt(E I / (rho A))
    return np.asarray(bl) ** 2 / L ** 2 * np.sqrt(E * I / (RHO * A_SEC)) / TWO_PI


def _rod_hz(n, c2, L=L_B, fixed_free=True):
    # Source: wave equation, fixed-free omega = (2n - 1) pi / (2L) c, free-free n pi / L c
    n = np.arange(1, n + 1)
    k = (2 * n - 1) / 2 if fixed_free else n
    return k * np.pi / L * np.sqrt(c2) / TWO_PI


CANT_FMAX = 1400.0      # holds axial mode 1 (1293 Hz) and torsion mode 1 (590 Hz)


@lru_cache(maxsize=None)
def _cantilever_result():
    return natural_frequencies(_cantilever(), CANT_FMAX)


@lru_cache(maxsize=None)
def _free_free_result():
    return natural_frequencies(System(elements=[_free_beam()], name="free-free"), FF_FMAX)


def _cantilever_expected():
    bl = _beam_roots(+1, 12)
    fam = {"z": _bending_hz(bl, IY), "y": _bending_hz(bl, IZ),
           "axial": _rod_hz(3, E / RHO), "torsion": _rod_hz(3, G * J_T / (RHO * (IY + IZ)))}
    return {k: v[v <= CANT_FMAX] for k, v in fam.items()}


def _match(found, expected, rtol):
    """Every expected frequency has a found one within rtol."""
    for f in expected:
        err = np.min(np.abs(found - f)) / f
        assert err < rtol, (f, err)


def test_cantilever_bending_both_planes():
    res = _cantilever_result()
    assert res.verified
    f = res.frequencies_hz
    # bending in x-z (Iy) and in x-y (Iz): the four tabulated roots of each plane
    # Tolerance 1e-6 relative (specified); exact method, roots refined to 1e-12
    _match(f, _bending_hz(BL_CLAMPED, IY), 1e-6)
    _match(f, _bending_hz(BL_CLAMPED, IZ), 1e-6)


def test_cantilever_complete_spectrum():
    # every mode in the band is one of the closed-form families (nothing missed, nothing
    # spurious); tolerance 1e-6 relative as above
    res = _cantilever_result()
    exp = np.sort(np.concatenate(list(_cantilever_expected().values())))
    assert len(res) == exp.size
    np.testing.assert_allclose(res.frequencies_hz, exp, rtol=1e-6)


def test_axial_and_torsion_fixed_free():
    # axial omega = (2n-1) pi/(2L) sqrt(E/rho); torsion (2n-1) pi/(2L) sqrt(GJ/(rho Ip))
    # Tolerance 1e-6 relative (specified)
    res = _cantilever_result()
    exp = _cantilever_expected()
    assert exp["axial"].size == 1 and exp["torsion"].size == 1
    _match(res.frequencies_hz, exp["axial"], 1e-6)
    _match(res.frequencies_hz, exp["torsion"], 1e-6)


FF_FMAX = 400.0


def test_free_free_beam():
    # Source: free-free Euler-Bernoulli beam, 1 - cos x cosh x = 0 (Blevins table 8-1);
    # the six rigid-body modes (omega = 0) lie below the searched band.  The system has
    # only the beam: no hinges, ungrounded.  Tolerance 1e-6 relative (specified).
    res = _free_free_result()
    assert res.verified
    bl = _beam_roots(-1, 8)
    np.testing.assert_allclose(bl[:3], BL_FREE, rtol=1e-10)
    exp = np.sort(np.concatenate([_bending_hz(bl, IY), _bending_hz(bl, IZ)]))
    exp = exp[exp <= FF_FMAX]
    # the three tabulated roots of both planes lie in the band
    assert np.all(_bending_hz(BL_FREE, IZ) <= FF_FMAX)
    assert exp.size == 7         # plus the 4th root of the softer (Iy) plane
    np.testing.assert_allclose(res.frequencies_hz, exp, rtol=1e-6)


def test_free_free_axial_and_torsion():
    # Source: free-free rod, omega_n = n pi / L sqrt(E / rho) (torsion: sqrt(GJ/(rho Ip)));
    # a short stubby beam puts them below the first bending mode.  Tolerance 1e-6.
    Iy = Iz = 2e-5           # radius of gyration 0.22 m: bending far above
    b = Beam(id=1, start=(0, 0, 0), end=(1, 0, 0), E=E, G=G, rho=RHO, A=A_SEC, Iy=Iy,
             Iz=Iz, J=1e-5, y_axis=(0, 1, 0))
    ax = _rod_hz(1, E / RHO, fixed_free=False)
    tor = _rod_hz(3, G * 1e-5 / (RHO * 4e-5), fixed_free=False)
    fmax = 1.05 * max(ax[-1], tor[-1])
    bend = _bending_hz(BL_FREE[:1], Iy)
    assert bend[0] > fmax
    res = natural_frequencies(System(elements=[b], name="stub"), fmax)
    assert res.verified
    np.testing.assert_allclose(res.frequencies_hz, np.sort(np.concatenate([ax, tor])),
                               rtol=1e-6)


# ---------------------------------------------------------------- 3. repeated roots
def test_circular_cantilever_repeated_roots():
    # Source: a circular section (Iy == Iz) has identical bending in both planes, so each
    # bending frequency is a double root of det U_bar (the characteristic determinant is
    # a square of the single-plane one and does not change sign there).
    I = 3.0e-9
    s = _cantilever(Iy=I, Iz=I, J=2 * I)
    bend = _bending_hz(BL_CLAMPED, I)
    tors = _rod_hz(2, G * 2 * I / (RHO * 2 * I))
    fmax = 1.02 * bend[3]
    res = natural_frequencies(s, fmax)
    assert res.verified
    doubles = [r for r in res.roots if r.multiplicity == 2]
    singles = [r for r in res.roots if r.multiplicity == 1]
    assert len(doubles) == 4
    # Tolerance 1e-9 relative (specified): the even-root minimiser is sharpened to ~1e-13
    np.testing.assert_allclose([r.frequency_hz for r in doubles], bend, rtol=1e-9)
    # the only simple roots in the band are torsion modes
    np.testing.assert_allclose([r.frequency_hz for r in singles], tors[tors <= fmax],
                               rtol=1e-9)
    assert all(r.multiplicity <= 2 for r in res.roots)
    shapes = mode_shapes(res)
    assert len(shapes) == len(res)
    for r in doubles:
        pair = [sh for sh in shapes if sh.omega == r.omega]
        assert len(pair) == 2
        a, b = pair
        # Gram-Schmidt in <M> makes them M-orthogonal and unit modal mass (tol 1e-9)
        assert abs(inner_mass(a, b)) < 1e-9
        assert abs(a.modal_mass - 1) < 1e-9 and abs(b.modal_mass - 1) < 1e-9
        # the stiffness cross product follows from K = omega^2 M on the null space
        # (independent: computed from the internal forces); tolerance 1e-8 of omega^2
        assert abs(inner_stiffness(a, b)) < 1e-8 * r.omega ** 2
        # the two shapes are the two bending planes: tip motions along y and z,
        # linearly independent (their 2x2 determinant is far from 0)
        ta = a.motion(1, (L_B, 0, 0))[1:3]
        tb = b.motion(1, (L_B, 0, 0))[1:3]
        assert abs(np.linalg.det(np.array([ta, tb]))) > 0.1 * np.linalg.norm(ta) * \
            np.linalg.norm(tb)


# ------------------------------------------------------------ 4. near-coincident pair
def _near_pair_system(detune=0.003, kc=50.0, distinct_others=False):
    """Two 10 kg rigid bodies, each on its own ground spring (k and k (1 + detune) along
    x), weakly coupled by a spring kc along x; all other directions 50 x stiffer.
    With ``distinct_others`` the second body's inertia and lateral/rotational springs
    differ (except those about y, which couple with x through the 0.1 m offset of the
    centre of mass above the spring), so that only the x pair is near-coincident."""
    k = 1e5
    J1 = (0.05, 0.06, 0.07)
    J2 = (0.08, 0.06, 0.11) if distinct_others else J1
    k2 = (k * (1 + detune), 7e6, 8e6) if distinct_others else (k * (1 + detune), 5e6, 5e6)
    kr2 = (9e4, 5e4, 7e4) if distinct_others else (5e4, 5e4, 5e4)
    els = [RigidBody(id=1, mass=10.0, cm=(0, 0, 0.1), inertia=J1),
           RigidBody(id=2, mass=10.0, cm=(1, 0, 0.1), inertia=J2),
           Hinge(id=11, between=("ground", 1), at=(0, 0, 0), k=(k, 5e6, 5e6),
                 kr=(5e4, 5e4, 5e4)),
           Hinge(id=12, between=("ground", 2), at=(1, 0, 0), k=k2, kr=kr2),
           Hinge(id=13, between=(1, 2), at=(0.5, 0, 0.1), k=(kc, kc, kc),
                 kr=(1.0, 1.0, 1.0))]
    return System(elements=els, name="near pair")


def test_near_coincident_pair_found():
    # Source: independent oracle (mstmm.global_form.GlobalModel, exact for rigid bodies
    # and springs, scipy eigh).  Tolerance 1e-8 relative (specified): eigh ~1e-14,
    # TMM roots refined to 1e-12.
    s = _near_pair_system()
    oracle = GlobalModel(s).frequencies_hz()
    fmax = 1.1 * oracle.max()
    res = natural_frequencies(s, fmax)
    assert res.verified
    assert len(res) == oracle.size == 12
    np.testing.assert_allclose(res.frequencies_hz, oracle, rtol=1e-8)
    # the x pair: two distinct roots closer than 0.3 % to each other
    f1, f2 = res.frequencies_hz[:2]
    assert 0 < (f2 - f1) / f1 < 3e-3
    assert len(res.close_pairs(rel=3e-3)) >= 1


def test_nearly_coincident_pairs_very_close():
    # a 1e-5 detuning: the x pair (15.76 Hz) splits by ~5e-6 relative and the rocking
    # pair about y (146.75 Hz, coupled with x by the CM offset) by ~2e-5; every other
    # mode is well separated.  Both members of both pairs must be found, nothing more,
    # and agree with the oracle to 1e-8 (as above).
    s = _near_pair_system(detune=1e-5, kc=0.01, distinct_others=True)
    oracle = GlobalModel(s).frequencies_hz()
    assert oracle.size == 12
    split = np.diff(oracle) / oracle[1:]
    assert np.count_nonzero(split < 1e-4) == 2 and split[0] < 1e-5
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # the count is asserted below
        res = natural_frequencies(s, 1.1 * oracle.max())
    assert len(res) == oracle.size, (res.frequencies_hz, oracle)
    assert res.verified, res.notes
    # 1e-7, not 1e-8: with a 0.01 N/m coupling beside 1e12 N/m stiffnesses, round-off
    # makes det(U_bar) cross zero several times within ~1.2e-7 of the root (measured), and
    # eigh on the global M, K carries an error of the same order (its eigenvalue error
    # grows with the stiffness spread); the pairs themselves (splits 5e-6 and 2e-5) are
    # resolved, which is what this case is for.
    np.testing.assert_allclose(res.frequencies_hz, oracle, rtol=1e-7)


# ---------------------------------------------- 5. modal mass / stiffness (eq. 23)
def _orthogonality(shapes, tol):
    for i, a in enumerate(shapes):
        w2 = a.omega ** 2
        # K_s = omega_s^2 M_s (waviness paper eq. 23); M_s = 1 (mass-normalised)
        assert a.modal_mass == pytest.approx(1.0, rel=tol)
        assert abs(a.modal_stiffness - w2 * a.modal_mass) <= tol * w2 * a.modal_mass, \
            (a.frequency_hz, a.modal_stiffness / (w2 * a.modal_mass) - 1)
        for b in shapes[i + 1:]:
            # eq. 23: <M V^a, V^b> = 0 and <K V^a, V^b> = 0 for a != b, relative to
            # sqrt(M_a M_b) = 1 and omega_a omega_b
            assert abs(inner_mass(a, b)) < tol, (a.frequency_hz, b.frequency_hz)
            assert abs(inner_stiffness(a, b)) < tol * a.omega * b.omega, \
                (a.frequency_hz, b.frequency_hz)


def test_modal_mass_stiffness_cantilever():
    # the bundled cantilever with tip block (beam + rigid body), 8 modes below 700 Hz.
    # Tolerance 1e-8 (specified): Gauss quadrature with 16 + 4 ceil(beta L) points of
    # smooth trigonometric/hyperbolic shapes is accurate to ~1e-13.
    s = load_model(examples_dir() / "cantilever_beam.toml")
    res = natural_frequencies(s, 700.0)
    assert res.verified
    shapes = mode_shapes(res)
    assert len(shapes) == len(res) == 8
    _orthogonality(shapes, 1e-8)


def test_modal_mass_stiffness_bare_cantilever_with_torsion_and_axial():
    # bare cantilever, band 0-1400 Hz (bending 6.5 Hz ... axial 1293 Hz); same 1e-8
    shapes = mode_shapes(_cantilever_result())
    _orthogonality(shapes, 1e-8)


def test_modal_mass_stiffness_rigid_tree():
    # the bundled branched tree: six rigid bodies, 36 modes; exact quadrature-free
    # energies, so 1e-8 is loose.
    s = load_model(examples_dir() / "branched_tree.toml")
    oracle = GlobalModel(s).frequencies_hz()
    res = natural_frequencies(s, 1.05 * oracle.max())
    assert res.verified
    shapes = mode_shapes(res)
    assert len(shapes) == 36
    _orthogonality(shapes, 1e-8)
