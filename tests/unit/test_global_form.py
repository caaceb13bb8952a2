"""Unit tests of the global (finite-element style) oracle mstmm.global_form."""

import numpy as np
import pytest
from scipy.linalg import eigh
from scipy.spatial.transform import Rotation

from mstmm.elements import Beam, Hinge, RigidBody
from mstmm.global_form import GlobalModel, global_frequencies
from mstmm.system import System

INF = np.inf
TWO_PI = 2.0 * np.pi
# eigh on well-scaled small problems is backward stable: ~1e-14 relative on omega^2
TIGHT = 1e-10


def _rot(seed):
    return Rotation.random(random_state=seed).as_matrix()


def _mass(i, m, at, kind="lumped_mass", inertia=(0, 0, 0)):
    return RigidBody(id=i, mass=m, cm=at, inertia=inertia, kind=kind)


# --------------------------------------------------------------- 1. mass on a spring
@pytest.mark.parametrize("kind, inertia, kr", [
    ("lumped_mass", (0, 0, 0), (INF, INF, INF)),   # massless rotations, constrained
    ("lumped_mass", (0, 0, 0), (5.0, 7.0, 9.0)),   # massless rotations, condensed
    ("rigid", (1.0, 2.0, 2.5), (INF, INF, INF)),
])
@pytest.mark.parametrize("seed", [None, 3])
def test_single_mass_on_spring(kind, inertia, kr, seed):
    # closed form: omega = sqrt(k / m) (single DOF oscillator); hinge at the CM, so
    # translation and rotation are uncoupled
    m, k = 2.5, 4.0e4
    R = np.eye(3) if seed is None else _rot(seed)
    at = np.array([0.3, -0.2, 0.1])
    sysm = System(elements=[
        _mass(1, m, at, kind, inertia),
        Hinge(id=2, between=(1, "ground"), at=at, k=(k, INF, INF), kr=kr, frame=R)])
    f = global_frequencies(sysm)
    assert f.size == 1
    assert f[0] == pytest.approx(np.sqrt(k / m) / TWO_PI, rel=TIGHT)


# --------------------------------------------------------------- 2. spring-mass chain
def _chain(n, m, k, fixed=True):
    els = []
    for i in range(n):
        els.append(_mass(10 + i, m, (float(i + 1), 0, 0)))
        left = (10 + i - 1) if i else "ground"
        if i or fixed:
            els.append(Hinge(id=100 + i, between=(10 + i, left), at=(float(i + 1), 0, 0),
                             k=(k, INF, INF), kr=(INF, INF, INF)))
    return System(elements=els)


def test_spring_mass_chain_fixed_free():
    # closed form (equal masses m, springs k, fixed-free):
    # omega_j = 2 sqrt(k/m) sin((2j - 1) pi / (2 (2n + 1))), j = 1..n
    n, m, k = 6, 1.7, 3.0e5
    model = GlobalModel(_chain(n, m, k))
    j = np.arange(1, n + 1)
    exact = 2 * np.sqrt(k / m) * np.sin((2 * j - 1) * np.pi / (2 * (2 * n + 1))) / TWO_PI
    f = model.eig()[0]
    np.testing.assert_allclose(f, exact, rtol=TIGHT)
    # API: ranges and counts
    assert model.count(0.0, exact[2] * (1 + 1e-9)) == 3
    np.testing.assert_allclose(model.frequencies_hz(exact[3], exact[1]), exact[1:4],
                               rtol=TIGHT)
    # modes are mass-normalised in reduced coordinates, and expand to full DOFs
    f, modes = model.eig()
    phi = model.full_to_reduced @ modes
    np.testing.assert_allclose(phi.T @ model.M @ phi, np.eye(n), atol=1e-10)
    assert modes.shape == (model.n_full, n)
    assert len(model.dof_labels) == model.n_full == 6 * n
    assert model.dof_labels[0] == "body 10 r_x"


# --------------------------------------------------------------- 3. cantilever beam
L, E, G, RHO, A = 1.2, 2.1e11, 8.1e10, 7850.0, 1.0e-4
IY, IZ, JT, IP = 1.0e-8, 4.0e-8, 3.0e-8, 5.0e-8
BL_CLAMPED = np.array([1.875104068711961, 4.694091132974175, 7.854757438237613,
                       10.99554073487547])
BL_FREE = np.array([4.730040744862704, 7.853204624095838])


def _beam(frame=None, rho=RHO, start=(0, 0, 0), axis=(1, 0, 0), y_axis=(0, 1, 0)):
    start = np.asarray(start, float)
    end = start + L * np.asarray(axis, float)
    kw = dict(frame=frame) if frame is not None else dict(y_axis=y_axis)
    return Beam(id=5, start=start, end=end, E=E, G=G, rho=rho, A=A, Iy=IY, Iz=IZ, J=JT,
                Ip=IP, **kw)


def _families(model, beam):
    """Split the modes into axial / bending x-y / bending x-z / torsion by their
    dominant local motion (the families are exactly uncoupled)."""
    f, modes = model.eig()
    R = beam.frame
    out = {"axial": [], "xy": [], "xz": [], "torsion": []}
    for fi, x in zip(f, modes.T):
        if fi == 0.0:
            continue
        u = x.reshape(-1, 6)
        r = u[:, :3] @ R          # local components per node
        t = u[:, 3:] @ R
        score = [np.linalg.norm(r[:, 0]), np.linalg.norm(r[:, 1]), np.linalg.norm(r[:, 2]),
                 L * np.linalg.norm(t[:, 0])]
        out[("axial", "xy", "xz", "torsion")[int(np.argmax(score))]].append(fi)
    return {k: np.array(v) for k, v in out.items()}


@pytest.mark.parametrize("oblique", [False, True])
def test_cantilever_beam(oblique):
    n_el = 40
    if oblique:  # same beam in an arbitrary orientation: frequencies are invariant
        R = _rot(11)
        beam = _beam(frame=R, start=(0.2, -0.4, 1.0), axis=R[:, 0])
    else:
        beam = _beam()
    sysm = System(elements=[beam, Hinge(id=1, between=("ground", 5), at=beam.start,
                                        k=(INF,) * 3, kr=(INF,) * 3)])
    model = GlobalModel(sysm, beam_elements=n_el)
    fam = _families(model, beam)
    # Euler-Bernoulli clamped-free: omega_n = (beta_n L)^2 / L^2 sqrt(E I / (rho A)).
    # Hermite elements converge as h^4: with 40 elements the error of modes 1-3 is
    # < 1e-6 (checked to 1e-5 as asked), mode 4 ~ 2e-6 (checked to 1e-4).
    for plane, I in (("xy", IZ), ("xz", IY)):
        exact = BL_CLAMPED ** 2 / L ** 2 * np.sqrt(E * I / (RHO * A)) / TWO_PI
        np.testing.assert_allclose(fam[plane][:3], exact[:3], rtol=1e-5)
        np.testing.assert_allclose(fam[plane][3], exact[3], rtol=1e-4)
        # consistent mass gives upper bounds; slack: round-off of eigh ~ eps lam_max / lam_1
        assert np.all(fam[plane][:4] >= exact * (1 - 1e-9))
    # axial rod fixed-free: omega_n = (2n - 1) pi / (2L) sqrt(E / rho); torsion the same
    # with sqrt(G J / (rho Ip)).  Linear consistent-mass elements are exactly
    # omega^2 = 6 c^2 / h^2 (1 - cos phi) / (2 + cos phi), phi = (2n-1) pi / (2 n_el)
    # (TIGHT), and approach the continuum as (phi)^2 / 24 (tolerance 1e-3 for n <= 2).
    h = L / n_el
    nn = np.arange(1, 4)
    phi = (2 * nn - 1) * np.pi / (2 * n_el)
    for fam_name, c2 in (("axial", E / RHO), ("torsion", G * JT / (RHO * IP))):
        fe = np.sqrt(6 * c2 / h ** 2 * (1 - np.cos(phi)) / (2 + np.cos(phi))) / TWO_PI
        cont = (2 * nn - 1) * np.pi / (2 * L) * np.sqrt(c2) / TWO_PI
        np.testing.assert_allclose(fam[fam_name][:3], fe, rtol=TIGHT)
        np.testing.assert_allclose(fam[fam_name][:2], cont[:2], rtol=1e-3)


def test_massless_cantilever_with_tip_mass():
    # static condensation of a massless (rho = 0) beam: cubic Hermite elements are exact
    # for a tip load, so omega^2 = 3 E I / (L^3 m) (bending), E A / (L m) (axial).
    m = 3.0
    beam = _beam(rho=0.0)
    tip = beam.end
    sysm = System(elements=[
        beam, _mass(7, m, tip),
        Hinge(id=1, between=("ground", 5), at=beam.start, k=(INF,) * 3, kr=(INF,) * 3),
        Hinge(id=2, between=(7, 5), at=tip, k=(INF,) * 3, kr=(INF,) * 3)])
    f = GlobalModel(sysm, beam_elements=7).eig()[0]
    exact = np.sort(np.sqrt([3 * E * IY / L ** 3 / m, 3 * E * IZ / L ** 3 / m,
                             E * A / L / m])) / TWO_PI
    np.testing.assert_allclose(f, exact, rtol=TIGHT)


# --------------------------------------------------------------- 4. free-free beam
def test_free_free_beam():
    beam = _beam()
    fam_model = GlobalModel(System(elements=[beam]), beam_elements=40)
    f = fam_model.eig()[0]
    assert np.all(f[:6] == 0.0) and f[6] > 0.0          # 6 rigid-body modes
    fam = _families(fam_model, beam)
    # free-free Euler-Bernoulli: beta L = 4.7300, 7.8532 (h^4 convergence, see above)
    for plane, I in (("xy", IZ), ("xz", IY)):
        exact = BL_FREE ** 2 / L ** 2 * np.sqrt(E * I / (RHO * A)) / TWO_PI
        np.testing.assert_allclose(fam[plane][:2], exact, rtol=1e-5)
    assert fam_model.count(0.0, 1e9) == f.size - 6
    assert fam_model.frequencies_hz(fmin_hz=1e-3).size == f.size - 6


# --------------------------------------------------------------- 5. body on 4 springs
def _four_spring_body():
    cm = np.array([0.12, -0.05, 0.31])
    J = np.array([[2.0, 0.1, -0.2], [0.1, 3.0, 0.15], [-0.2, 0.15, 3.5]])
    body = RigidBody(id=1, mass=40.0, cm=cm, inertia=J, kind="rigid")
    hinges = []
    for i, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
        hinges.append(Hinge(id=10 + i, between=(1, "ground"), at=(0.4 * sx, 0.3 * sy, 0.0),
                            k=(1e5 * (i + 1), 2e5, 3.3e5), kr=(50.0, 80.0 * (i + 1), 120.0),
                            c=(10.0, 20.0, 30.0 + i), cr=(0.1, 0.2, 0.3), frame=_rot(i)))
    return System(elements=[body, *hinges]), body, hinges


def test_rigid_body_on_four_springs():
    sysm, body, hinges = _four_spring_body()
    model = GlobalModel(sysm)
    # hand assembly: a point at l = P - cm moves r + theta x l (cross-product columns)
    K = np.zeros((6, 6))
    C = np.zeros((6, 6))
    for h in hinges:
        l = h.at - body.cm
        T = np.eye(6)
        for c in range(3):
            T[:3, 3 + c] = np.cross(np.eye(3)[c], l)
        R = h.frame
        for blk, (k, c) in enumerate(((h.k, h.c), (h.kr, h.cr))):
            Tb = T[3 * blk:3 * blk + 3]
            K += Tb.T @ (R * k) @ R.T @ Tb
            C += Tb.T @ (R * c) @ R.T @ Tb
    M = np.zeros((6, 6))
    M[:3, :3] = body.mass * np.eye(3)
    M[3:, 3:] = body.inertia
    np.testing.assert_allclose(model.K, model.K.T, rtol=0, atol=0)
    assert np.linalg.eigvalsh(model.M).min() > 0
    np.testing.assert_allclose(model.K, K, rtol=1e-12, atol=1e-12 * np.abs(K).max())
    np.testing.assert_allclose(model.M, M, rtol=1e-14)
    np.testing.assert_allclose(model.C, C, rtol=1e-12, atol=1e-12 * np.abs(C).max())
    exact = np.sqrt(eigh(K, M, eigvals_only=True)) / TWO_PI
    np.testing.assert_allclose(model.eig()[0], exact, rtol=TIGHT)


# --------------------------------------------------------------- condensation, errors
def test_flake_series_springs():
    # ground -k1- flake -k2- mass (all directions finite, same frame): a massless flake
    # makes the springs act in series, omega_i^2 = k1 k2 / ((k1 + k2) m) per direction
    m, R = 2.0, _rot(5)
    k1, k2 = np.array([1e4, 2e4, 3e4]), np.array([5e4, 1e4, 7e4])
    p = (0.1, 0.2, 0.3)
    sysm = System(elements=[
        RigidBody(id=1, kind="flake", cm=p), _mass(2, m, p),
        Hinge(id=3, between=(1, "ground"), at=p, k=k1, kr=(1.0, 2.0, 3.0), frame=R),
        Hinge(id=4, between=(2, 1), at=p, k=k2, kr=(4.0, 5.0, 6.0), frame=R)])
    f = global_frequencies(sysm)
    exact = np.sort(np.sqrt(k1 * k2 / (k1 + k2) / m)) / TWO_PI
    np.testing.assert_allclose(f, exact, rtol=TIGHT)


def test_massless_mechanism_raises():
    # two free-floating flakes: their massless motion has no stiffness
    sysm = System(elements=[
        RigidBody(id=1, kind="flake", cm=(0, 0, 0)), RigidBody(id=2, kind="flake", cm=(1, 0, 0)),
        Hinge(id=3, between=(1, 2), at=(0.5, 0, 0), k=(1e3,) * 3, kr=(1e2,) * 3)])
    with pytest.raises(ValueError, match=r"element [12] .*mechanism"):
        GlobalModel(sysm)


def test_point_map_beam_interpolation():
    # Hermite/linear shape functions reproduce a rigid motion exactly between the nodes
    beam = _beam(frame=_rot(2), axis=_rot(2)[:, 0])
    model = GlobalModel(System(elements=[beam]), beam_elements=5)
    r0, th = np.array([1e-3, -2e-3, 5e-4]), np.array([2e-3, 1e-3, -3e-3])
    nodes = beam.start + np.linspace(0, 1, 6)[:, None] * (beam.end - beam.start)
    x = np.concatenate([np.r_[r0 + np.cross(th, p), th] for p in nodes])
    for s in (0.0, 0.37, 0.6, 1.0):
        p = beam.start + s * (beam.end - beam.start)
        np.testing.assert_allclose(model.point_map(5, p) @ x, np.r_[r0 + np.cross(th, p), th],
                                   rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError, match="not on the axis"):
        model.point_map(5, beam.start + 0.5 * (beam.end - beam.start) + beam.frame[:, 1])


# --------------------------------------------------------------- massless directions
def test_partially_massless_lumped_mass_in_principal_axes():
    # a thin rod (no inertia about its axis) at the centre of a 6-DOF spring whose axes
    # are the rod's principal axes: translations sqrt(k_i / m), the two rocking modes
    # sqrt(kr_i / J_i); the spin about the rod axis is massless and condensed
    R = _rot(7)
    m, Jp = 3.0, np.array([0.0, 0.4, 0.7])
    k, kr = np.array([1e5, 2e5, 3e5]), np.array([50.0, 400.0, 900.0])
    sysm = System(elements=[
        RigidBody(id=1, mass=m, cm=(0.1, 0.2, 0.3), inertia=R @ np.diag(Jp) @ R.T,
                  kind="lumped_mass"),
        Hinge(id=2, between=(1, "ground"), at=(0.1, 0.2, 0.3), k=k, kr=kr, frame=R)])
    model = GlobalModel(sysm)
    exact = np.sort(np.r_[np.sqrt(k / m), np.sqrt(kr[1:] / Jp[1:])]) / TWO_PI
    np.testing.assert_allclose(model.eig()[0], exact, rtol=TIGHT)
    np.testing.assert_allclose(model.frequencies_hz(exact[-1] * 1.01), exact, rtol=TIGHT)
    assert model.n == 5 and model.n_full == 6


def test_beam_without_torsional_inertia():
    # Ip = 0 on an oblique beam: the torsion DOFs are massless (condensed in the beam
    # axes); axial and bending frequencies are those of the same beam with Ip > 0
    R = _rot(11)
    beam = _beam(frame=R, start=(0.2, -0.4, 1.0), axis=R[:, 0])
    no_ip = Beam(id=5, start=beam.start, end=beam.end, E=E, G=G, rho=RHO, A=A, Iy=IY,
                 Iz=IZ, J=JT, Ip=0.0, frame=R)

    def clamped(b):
        return System(elements=[b, Hinge(id=1, between=("ground", 5), at=b.start,
                                         k=(INF,) * 3, kr=(INF,) * 3)])
    fam = _families(GlobalModel(clamped(beam), beam_elements=8), beam)
    f0 = GlobalModel(clamped(no_ip), beam_elements=8).frequencies_hz(5000.0)
    keep = np.sort(np.r_[fam["axial"], fam["xy"], fam["xz"]])
    np.testing.assert_allclose(f0, keep[keep <= 5000.0], rtol=1e-9)


@pytest.mark.parametrize("name", ["cantilever_beam.toml", "branched_tree.toml"])
def test_unrefined_estimate_agrees_with_the_refined_values(name):
    """``frequencies_estimate_hz`` (the seeds of beam models' eigen search) skips the
    refinement: its values differ from the refined ones by round-off only.  1e-9: the
    inverse form's round-off eps lam / lam_min over these bands is below 1e-10; the
    search's probes sit 1e-6 off the seeds."""
    from mstmm.modelfile import examples_dir, load_model
    gm = GlobalModel(load_model(examples_dir() / name), beam_elements=24)
    a = gm.frequencies_estimate_hz(1200.0)
    b = gm.frequencies_hz(fmax_hz=1200.0)
    assert a.size == b.size > 0
    np.testing.assert_allclose(a, b, rtol=1e-9)
