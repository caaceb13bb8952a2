"""Identities of the element transfer matrices, reciprocity, cuts and topology.

Every check is an exact mathematical identity of the transfer matrix method (no
discretisation), so the tolerances only cover floating-point round-off; each one is
stated next to the assertion together with its reason.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mstmm.assembly import Assembler
from mstmm.eigen import natural_frequencies
from mstmm.elements import Beam, Hinge, ModelError, RigidBody, skew
from mstmm.modelfile import examples_dir, list_examples, load_model
from mstmm.response import frf_direct
from mstmm.system import Input, NamedPoint, Output, System
from mstmm.transfer import (beam_field_matrix, beam_matrix, hinge_matrix,
                            rigid_matrices)

INF = np.inf
TWO_PI = 2.0 * np.pi
I3 = np.eye(3)


def _rot(seed):
    return Rotation.random(random_state=seed).as_matrix()


def _rel(a, b):
    """Max entrywise difference relative to the largest entry."""
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / np.abs(b).max())


# ---------------------------------------------------------------------------- fixtures
def _beam(frame=None, L=0.8, start=(0.1, -0.2, 0.3), rho=7850.0, seed=None, Iy=2e-8,
          Iz=7e-8):
    R = _rot(seed) if seed is not None else np.eye(3)
    start = np.asarray(start, float)
    return Beam(id=7, start=start, end=start + L * R[:, 0], E=2.1e11, G=8.1e10, rho=rho,
                A=6e-4, Iy=Iy, Iz=Iz, J=5e-8, Ip=Iy + Iz, frame=R)


def _hinge(seed=3, k=(2e5, 3e6, 4e7), kr=(5e3, 6e4, 7e5)):
    return Hinge(id=9, between=(1, 2), at=(0.2, 0.1, -0.3), k=k, kr=kr, frame=_rot(seed))


def _body():
    Q = _rot(5)
    return RigidBody(id=1, mass=3.7, cm=(0.1, 0.2, 0.3), inertia=Q @ np.diag([1.0, 1.4, 1.9]) @ Q.T)


FLAKE = RigidBody(id=2, kind="flake", mass=0.0, cm=(0.0, 0.0, 0.0), inertia=(0, 0, 0))
OMEGA = np.array([0.0, 3.0, 250.0, 4.0e3])


# ------------------------------------------------------------------------ 1. chaining
@pytest.mark.parametrize("seed", [None, 4])
@pytest.mark.parametrize("damped", [False, True])
def test_beam_chains_as_two_segments(seed, damped):
    # Source: U(L) = expm(A L) and expm(A L2) expm(A L1) = expm(A (L1 + L2)) because A
    # commutes with itself (field matrix of a uniform beam, Rui et al. 2018 ch. 4).
    # Tolerance 1e-12 relative (of the largest entry): round-off of three 12x12 expm's.
    beam = _beam(seed=seed)
    L = beam.length
    L1, L2 = 0.37 * L, 0.63 * L
    for rev in (False, True):
        kw = dict(reversed_=rev, damped=damped, beta=3e-4)
        U = beam_matrix(beam, OMEGA, **kw)
        U1 = beam_matrix(beam, OMEGA, s=L1, **kw)
        U2 = beam_matrix(beam, OMEGA, s=L2, **kw)
        for k in range(OMEGA.size):
            assert _rel(U2[k] @ U1[k], U[k]) < 1e-12


@pytest.mark.parametrize("damped", [False, True])
def test_hinges_in_series_add_compliances(damped):
    # Source: two massless zero-length springs in series: compliances add,
    # F = F_a + F_b (hinge matrix [[I, -F], [0, I]] blocks are nilpotent and commute).
    # Tolerance 1e-12 relative: one 12x12 product.
    ka, kb = np.array([2e5, 3e6, 4e7]), np.array([7e5, 1e6, 9e7])
    kra, krb = np.array([5e3, 6e4, 7e5]), np.array([2e3, 8e4, 1e6])
    c, cr = np.array([10.0, 20.0, 30.0]), np.array([1.0, 2.0, 3.0])
    R = _rot(8)
    ha = Hinge(id=9, between=(1, 2), k=ka, kr=kra, c=c, cr=cr, frame=R)
    hb = Hinge(id=9, between=(1, 2), k=kb, kr=krb, c=2 * c, cr=2 * cr, frame=R)
    hs = Hinge(id=9, between=(1, 2), k=1 / (1 / ka + 1 / kb), kr=1 / (1 / kra + 1 / krb),
               frame=R)
    w = OMEGA[1:]
    Ua = hinge_matrix(ha, w, damped=damped, beta=1e-4)
    Ub = hinge_matrix(hb, w, damped=damped, beta=1e-4)
    prod = Ub @ Ua
    if damped:
        # series of k_a + i w c_a and k_b + i w c_b: compliance 1/(..) + 1/(..)
        Fa = ha.compliance_global(w, 1e-4)
        Fb = hb.compliance_global(w, 1e-4)
        expect = np.zeros_like(prod)
        expect[:, range(12), range(12)] = 1.0
        expect[:, 0:3, 9:12] = -(Fa[0] + Fb[0])
        expect[:, 3:6, 6:9] = -(Fa[1] + Fb[1])
    else:
        expect = hinge_matrix(hs, w)
    for k in range(w.size):
        assert _rel(prod[k], expect[k]) < 1e-12
    # an infinite (rigid) direction contributes zero compliance
    hr = Hinge(id=9, between=(1, 2), k=(INF, 1e6, INF), kr=(INF, INF, 2e3))
    U = hinge_matrix(hr, np.array([1.0]))[0]
    assert np.all(np.isfinite(U))
    np.testing.assert_array_equal(np.diag(U[0:3, 9:12]), [0.0, -1e-6, 0.0])
    np.testing.assert_array_equal(np.diag(U[3:6, 6:9]), [0.0, 0.0, -1.0 / 2e3])


def test_rigid_body_chains_with_massless_flake():
    # Source: rigid-body kinematics and equilibrium (Rui eq. 14): transferring a body from
    # a to c equals transferring it from a to b and moving the output from b to c with a
    # massless rigid flake (and, symmetrically, a flake a -> b in front of the body).
    # Tolerance 1e-12 relative: two 12x12 products with entries up to m w^2 l ~ 1e8.
    body = _body()
    a, b, c = np.array([0.5, -0.3, 0.2]), np.array([-0.2, 0.4, 0.9]), np.array([1.0, 0.7, -0.4])
    U_ac = rigid_matrices(body, [a], c, OMEGA)[0][0]
    U_ab = rigid_matrices(body, [a], b, OMEGA)[0][0]
    U_bc = rigid_matrices(body, [b], c, OMEGA)[0][0]
    F_bc = rigid_matrices(FLAKE, [b], c, OMEGA)[0][0]
    F_ab = rigid_matrices(FLAKE, [a], b, OMEGA)[0][0]
    for k in range(OMEGA.size):
        assert _rel(F_bc[k] @ U_ab[k], U_ac[k]) < 1e-12
        assert _rel(U_bc[k] @ F_ab[k], U_ac[k]) < 1e-12


# ----------------------------------------------------------------------- 2. unit dets
def test_determinants_are_one():
    # Source: hinge matrix is unit upper triangular (det 1); rigid body U_I1 is block
    # lower triangular with unit-triangular kinematic blocks (det 1, any omega);
    # beam: det expm(A L) = exp(tr(A) L) = 1 since tr A = 0 (Liouville).
    # Tolerance 1e-10: LU round-off; the beam matrix is scaled to O(1) entries first
    # (det is invariant under D U D^-1) so that round-off is relative to O(1).
    w = np.array([0.0, 2.0, 40.0, 700.0])
    for d in np.linalg.det(hinge_matrix(_hinge(), w)):
        assert abs(d - 1.0) < 1e-10
    body = _body()
    Us, _ = rigid_matrices(body, [np.array([0.3, 0.1, -0.2]), np.array([0.0, 0.5, 0.1])],
                           np.array([-0.4, 0.2, 0.6]), w)
    for d in np.linalg.det(Us[0]):
        assert abs(d - 1.0) < 1e-10
    beam = _beam(seed=2)
    A = beam_field_matrix(beam, w)
    np.testing.assert_array_equal(np.trace(A, axis1=1, axis2=2), 0.0)
    U = beam_matrix(beam, w)
    EI = beam.E * beam.Iy
    L = beam.length
    D = np.diag([1 / L] * 3 + [1.0] * 3 + [L / EI] * 3 + [L * L / EI] * 3)
    for k, d in enumerate(np.linalg.det(D @ U @ np.linalg.inv(D))):
        assert abs(d - 1.0) < 1e-10, (w[k], d)


# ------------------------------------------------------------------ 3. omega -> 0 limits
def test_rigid_body_at_zero_frequency_is_pure_kinematics():
    # Source: package docstring (kinematics r_P = r - l~ theta; statics: moment about the
    # output M_O = M_I - l_O~ Q_I, Q_O = Q_I).  Exact: tolerance 0 (no arithmetic on
    # the inertia at omega = 0 other than multiplication by 0).
    body = _body()
    p1, p2, o = np.array([0.3, 0.1, -0.2]), np.array([0.0, 0.5, 0.1]), np.array([-0.4, 0.2, 0.6])
    Us, Hs = rigid_matrices(body, [p1, p2], o, np.array([0.0]))
    lO = skew(o - p1)
    Z3 = np.zeros((3, 3))
    expect = np.block([[I3, -lO, Z3, Z3], [Z3, I3, Z3, Z3], [Z3, Z3, I3, -lO],
                       [Z3, Z3, Z3, I3]])
    np.testing.assert_allclose(Us[0][0], expect, rtol=0, atol=1e-15)
    # a second input end passes its force and moment about O to the output
    l2 = skew(p2 - p1)
    np.testing.assert_allclose(Us[1][0][6:9, 9:12], l2 - lO, atol=1e-15)
    np.testing.assert_allclose(Hs[1][:3, 3:6], l2, atol=0)


def _static_local_polynomial(beam, L):
    """Exact static field transfer matrix (omega = 0) of the local ODE of transfer.py."""
    EA, GJ = beam.E * beam.A, beam.G * beam.J
    EIy, EIz = beam.E * beam.Iy, beam.E * beam.Iz
    U = np.eye(12)
    U[0, 9] = -L / EA                                   # u = u0 - Qx L / EA
    U[3, 6] = -L / GJ                                   # theta_x = t0 - Mx L / GJ
    # x-y: v' = tz, tz' = -Mz/EIz, Mz' = -Qy, Qy' = 0
    U[1, 5] = L
    U[1, 8] = -L ** 2 / (2 * EIz)
    U[1, 10] = L ** 3 / (6 * EIz)
    U[5, 8] = -L / EIz
    U[5, 10] = L ** 2 / (2 * EIz)
    U[8, 10] = -L
    # x-z: w' = -ty, ty' = -My/EIy, My' = Qz, Qz' = 0
    U[2, 4] = -L
    U[2, 7] = L ** 2 / (2 * EIy)
    U[2, 11] = L ** 3 / (6 * EIy)
    U[4, 7] = -L / EIy
    U[4, 11] = -L ** 2 / (2 * EIy)
    U[7, 11] = L
    return U


def test_beam_at_zero_frequency_is_the_static_polynomial():
    # Source: Euler-Bernoulli statics, integration of the field ODE with omega = 0
    # (polynomials in s); cantilever under a tip load: deflection P L^3 / (3 E I),
    # rotation P L^2 / (2 E I), axial P L / (E A), torsion T L / (G J) (any strength of
    # materials text, e.g. Gere & Timoshenko, Mechanics of Materials, table G-1).
    # Tolerance 1e-12 relative: expm of a nilpotent matrix is its finite Taylor series.
    beam = _beam()                             # local frame == global frame
    L = beam.length
    U0 = beam_matrix(beam, np.array([0.0]))[0]
    P = _static_local_polynomial(beam, L)
    # entrywise: every non-zero entry to 1e-12 relative, the zeros to 1e-12 of the
    # largest entry
    np.testing.assert_allclose(U0, P, rtol=1e-12, atol=1e-12 * np.abs(P).max())
    # rotated beam: B U_loc B^T with B = blockdiag(R x 4)
    Rb = _beam(seed=6)
    B = np.kron(np.eye(4), Rb.frame)
    np.testing.assert_allclose(beam_matrix(Rb, np.array([0.0]))[0],
                               B @ _static_local_polynomial(Rb, Rb.length) @ B.T,
                               rtol=1e-12, atol=1e-12 * np.abs(P).max())
    # cantilever: free input end loaded by (M0, Q0), clamped output end (r = theta = 0)
    for b in (beam, Rb):
        R = b.frame
        U0 = beam_matrix(b, np.array([0.0]))[0]
        Ld = b.length
        EIy, EIz = b.E * b.Iy, b.E * b.Iz
        for load, expect_local in (
                # Q along local z -> w0 = P L^3/3EIy, theta_y0 = P L^2/2EIy
                ((0, 0, 0, 0, 0, 1.0), dict(r=(0, 0, Ld ** 3 / (3 * EIy)),
                                            th=(0, Ld ** 2 / (2 * EIy), 0))),
                # Q along local y -> v0 = P L^3/3EIz, theta_z0 = -P L^2/2EIz
                ((0, 0, 0, 0, 1.0, 0), dict(r=(0, Ld ** 3 / (3 * EIz), 0),
                                            th=(0, 0, -Ld ** 2 / (2 * EIz)))),
                # axial Q_x -> u0 = P L / EA
                ((0, 0, 0, 1.0, 0, 0), dict(r=(Ld / (b.E * b.A), 0, 0), th=(0, 0, 0))),
                # torque M_x -> theta_x0 = T L / GJ
                ((1.0, 0, 0, 0, 0, 0), dict(r=(0, 0, 0), th=(Ld / (b.G * b.J), 0, 0)))):
            mq_loc = np.array(load, float)
            mq = np.concatenate([R @ mq_loc[:3], R @ mq_loc[3:]])
            d = -np.linalg.solve(U0[0:6, 0:6], U0[0:6, 6:12] @ mq)
            r_loc, th_loc = R.T @ d[:3], R.T @ d[3:]
            er = np.array(expect_local["r"], float)
            et = np.array(expect_local["th"], float)
            scale = max(np.abs(er).max(), np.abs(et).max() * Ld)
            assert np.abs(r_loc - er).max() < 1e-12 * scale
            assert np.abs(th_loc - et).max() * Ld < 1e-12 * scale


def test_beam_near_zero_frequency_is_close_to_static():
    # Source: continuity of expm(A(omega) L) in omega.  In non-dimensional form
    # (D U D^-1, D = diag(1/L, 1, L/EI, L^2/EI), all entries O(1)) the omega^2 terms at
    # omega = 1e-6 rad/s are ~ omega^2 rho A L^4 / EI ~ 1e-15.
    # Tolerance 1e-10 absolute on the non-dimensional entries (round-off of expm ~ 1e-15).
    beam = _beam(seed=1)
    L, EI = beam.length, beam.E * beam.Iy
    D = np.diag([1 / L] * 3 + [1.0] * 3 + [L / EI] * 3 + [L * L / EI] * 3)
    Di = np.linalg.inv(D)
    U0 = D @ beam_matrix(beam, np.array([0.0]))[0] @ Di
    U1 = D @ beam_matrix(beam, np.array([1e-6]))[0] @ Di
    assert np.abs(U0).max() < 1e3          # the scaling really makes it O(1)
    np.testing.assert_allclose(U1, U0, rtol=0, atol=1e-10)
    # and the departure from statics is really of order omega^2 (halving omega divides
    # it by 4, to 1e-3: the omega^4 terms are ~1e-6 of the omega^2 ones here)
    d1 = np.abs(D @ beam_matrix(beam, np.array([0.2]))[0] @ Di - U0).max()
    d2 = np.abs(D @ beam_matrix(beam, np.array([0.1]))[0] @ Di - U0).max()
    assert d1 > 0 and d1 / d2 == pytest.approx(4.0, rel=1e-3)


def test_beam_matrix_finite_at_very_high_frequency():
    # Source: transfer.beam_matrix docstring (entries finite up to beta L ~ 700);
    # here beta L = 300 for the softer bending plane (cosh 300 ~ 1e130, inside float range).
    beam = _beam()
    EI = beam.E * min(beam.Iy, beam.Iz)
    bl = 300.0
    omega = (bl / beam.length) ** 2 * np.sqrt(EI / (beam.rho * beam.A))
    for rev in (False, True):
        for damped in (False, True):
            U = beam_matrix(beam, np.array([omega, 0.5 * omega]), reversed_=rev,
                            damped=damped, beta=1e-7)
            assert np.all(np.isfinite(U))
            assert np.abs(U).max() > 1e100        # the hyperbolic growth is really there


# ----------------------------------------------------------------- 4. reciprocity
def _rigid_chain_system(damped=False):
    """Three rigid bodies on anisotropic, rotated hinges (tree with a branch),
    two force inputs and the matching displacement outputs."""
    def J(seed, e):
        Q = _rot(seed)
        return Q @ np.diag(e) @ Q.T
    c = (30.0, 40.0, 50.0) if damped else (0.0, 0.0, 0.0)
    cr = (1.0, 2.0, 3.0) if damped else (0.0, 0.0, 0.0)
    els = [
        RigidBody(id=1, mass=5.0, cm=(0.0, 0.0, 0.3), inertia=J(1, (1.0, 1.3, 1.8))),
        RigidBody(id=2, mass=3.0, cm=(0.4, 0.1, 0.6), inertia=J(2, (0.5, 0.6, 0.9))),
        RigidBody(id=3, mass=2.0, cm=(-0.3, -0.2, 0.7), inertia=J(3, (0.2, 0.3, 0.4))),
        Hinge(id=11, between=("ground", 1), at=(0.05, -0.02, 0.0), k=(2e5, 3e5, 5e5),
              kr=(4e4, 5e4, 6e4), c=c, cr=cr, frame=_rot(11)),
        Hinge(id=12, between=(1, 2), at=(0.3, 0.05, 0.5), k=(1e5, 2e5, 3e5),
              kr=(1e4, 2e4, 3e4), c=c, cr=cr, frame=_rot(12)),
        Hinge(id=13, between=(1, 3), at=(-0.2, -0.1, 0.55), k=(3e5, 1e5, 2e5),
              kr=(3e4, 1e4, 2e4), c=c, cr=cr, frame=_rot(13)),
    ]
    d1 = np.array([1.0, 2.0, -0.5])
    d2 = np.array([-0.3, 0.4, 1.0])
    pts = [NamedPoint("p", 2, (0.5, 0.2, 0.65)), NamedPoint("q", 3, (-0.35, -0.3, 0.8))]
    ins = [Input("Fp", "force", d1, "p"), Input("Fq", "force", d2, "q")]
    outs = [Output("xp", "p", d1), Output("xq", "q", d2)]
    return System(elements=els, points=pts, inputs=ins, outputs=outs)


@pytest.mark.parametrize("damped", [False, True])
def test_maxwell_reciprocity_of_direct_frf(damped):
    # Source: Maxwell-Betti reciprocity: H = (K - w^2 M + i w C)^-1 is symmetric for
    # symmetric K, M, C, so x_p/F_q == x_q/F_p for collocated directions.
    # Tolerance 1e-9 relative (of |H_pq|): the two entries come from different load
    # columns of the same LU solve; away from resonance cond(U_bar) is moderate.
    sysm = _rigid_chain_system(damped)
    f = np.array([0.5, 3.0, 7.7, 19.0, 41.0, 90.0])
    H = frf_direct(sysm, f).values
    for k in range(f.size):
        h12, h21 = H[k, 0, 1], H[k, 1, 0]
        assert abs(h12 - h21) <= 1e-9 * abs(h12), (f[k], h12, h21)
    if not damped:
        # an undamped FRF is real
        assert np.abs(H.imag).max() <= 1e-12 * np.abs(H).max()


# --------------------------------------------------------------------------- 5. cuts
def test_user_cut_and_automatic_cut_give_same_frequencies():
    # Source: waviness paper eq. 11 -- the cut matrix C = diag(I6, -I6) only
    # re-parameterises the same physics, so any cut of the loop gives the same roots.
    # Tolerance 1e-10 relative: roots are refined to rtol 1e-12 (eigen.natural_frequencies).
    base = load_model(examples_dir() / "closed_loop.toml")
    ref = natural_frequencies(base, 200.0).frequencies_hz
    assert ref.size >= 6
    variants = [(), ("34/4",), ("2/24",), ("24/2",), ("1/13",), ("3/13",), ("12/2",)]
    for cuts in variants:
        s = base.replace(cuts=cuts)
        topo = s.topology
        assert len(topo.cuts) == 1
        if cuts:
            assert topo.auto_cuts == []
        else:
            assert len(topo.auto_cuts) == 1
        f = natural_frequencies(s, 200.0).frequencies_hz
        np.testing.assert_allclose(f, ref, rtol=1e-10, err_msg=f"cuts={cuts}")


# ------------------------------------------------------------------------ 6. topology
@pytest.mark.parametrize("path", list_examples(), ids=lambda p: p.stem)
def test_reduced_matrix_is_square(path):
    # Source: waviness paper eq. 15 -- the reduced overall transfer matrix is square.
    s = load_model(path)
    asm = Assembler(s)
    U = asm.matrix(np.array([0.0, 10.0]))
    n = s.topology.n_unknowns
    assert U.shape == (2, n, n)
    assert s.topology.n_rows == n
    assert s.topology.boundaries[0].offset == 0
    assert sum(b.size for b in s.topology.boundaries) == n


def test_tree_has_no_cuts():
    for name in ("branched_tree", "spring_mass_chain", "cantilever_beam"):
        topo = load_model(examples_dir() / f"{name}.toml").topology
        assert topo.cuts == [] and topo.auto_cuts == [], name
    # body 2 of the branched tree has three input ends (hinges 13, 14, 15)
    topo = load_model(examples_dir() / "branched_tree.toml").topology
    assert topo.multi_input_bodies() == [2]
    assert len(topo.elements[2].inputs) == 3


def test_loop_has_exactly_one_cut_per_independent_loop():
    topo = load_model(examples_dir() / "closed_loop.toml").topology
    assert [j.label for j in topo.cuts] == ["4/34"]
    assert topo.auto_cuts == []


@pytest.mark.parametrize("cuts", [("nonsense",), ("4-34",), ("4/99",), ("1/24",),
                                  ("4/34", "4/34"), ("1/10",)])
def test_bad_cuts_raise_model_error(cuts):
    # "1/24": not joined; "4/34" twice: cut twice; "1/10": the ground hinge 10 is on no
    # loop (cutting it disconnects the system).
    base = load_model(examples_dir() / "closed_loop.toml")
    with pytest.raises(ModelError):
        base.replace(cuts=cuts)


def test_cut_on_a_tree_raises_model_error():
    base = load_model(examples_dir() / "branched_tree.toml")
    with pytest.raises(ModelError, match="loop"):
        base.replace(cuts=("3/13",))
