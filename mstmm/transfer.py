"""Element transfer matrices, batched over frequency: arrays of shape (n_freq, 12, 12).

State order and signs: see the package docstring (:mod:`mstmm`).

References
----------
Rui, Wang, Zhang, *Transfer Matrix Method for Multibody Systems*, Wiley 2018, ch. 3-4
(rigid body, elastic hinge and beam transfer matrices); waviness paper eq. 1-4, 11, 17-19.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from mstmm.elements import Beam, Hinge, RigidBody, skew

I3 = np.eye(3)

#: Matrix C of a cut (waviness paper eq. 11): same motion, opposite internal force.
C_CUT = np.diag([1.0] * 6 + [-1.0] * 6)


def hinge_matrix(h: Hinge, omega, *, damped=False, beta=0.0) -> np.ndarray:
    """Transfer matrix of a massless, zero-length elastic hinge.

    ``r_O = r_I - F_t q_I``, ``theta_O = theta_I - F_r m_I``, ``m_O = m_I``, ``q_O = q_I``
    with the compliances ``F = R diag(1/k) R^T`` (``1/(k + i omega c)`` when damped).

    Parameters
    ----------
    omega : ndarray, shape (n,)  [rad/s]

    Returns
    -------
    U : ndarray, shape (n, 12, 12)  (complex when ``damped``)
    """
    omega = np.asarray(omega, dtype=float)
    n = omega.size
    if damped:
        Ft, Fr = h.compliance_global(omega, beta)
        U = np.zeros((n, 12, 12), dtype=complex)
    else:
        Ft, Fr = h.compliance_global()
        U = np.zeros((n, 12, 12))
    U[:, range(12), range(12)] = 1.0
    U[:, 0:3, 9:12] = -Ft
    U[:, 3:6, 6:9] = -Fr
    return U


def rigid_matrices(body: RigidBody, inputs_at, out_at, omega):
    """Transfer matrices ``U_{I_r}`` and geometric matrices ``H_{I_r}`` of a rigid body.

    Parameters
    ----------
    inputs_at : sequence of ndarray, shape (3,)  [m]
        Positions of the input ends I_1 .. I_N.
    out_at : ndarray, shape (3,)  [m]
        Position of the output end.
    omega : ndarray, shape (n,)  [rad/s]

    Returns
    -------
    U : list of ndarray, shape (n, 12, 12)
        ``Z_O = sum_r U[r] @ Z_Ir`` (eq. 1).
    H : list of ndarray, shape (6, 12)
        Geometric matrices of eq. 4, ``H[0] Z_I1 = H[r] Z_Ir``.
    """
    omega = np.asarray(omega, dtype=float)
    n = omega.size
    p1 = np.asarray(inputs_at[0], dtype=float)
    lO = skew(np.asarray(out_at) - p1)
    lC = skew(body.cm - p1)
    m = body.mass
    w2 = (omega ** 2)[:, None, None]
    U1 = np.zeros((n, 12, 12))
    U1[:, range(12), range(12)] = 1.0
    U1[:, 0:3, 3:6] = -lO
    U1[:, 6:9, 0:3] = -m * w2 * (lO - lC)
    U1[:, 6:9, 3:6] = w2 * (m * (lO - lC) @ lC + body.inertia)
    U1[:, 6:9, 9:12] = -lO
    U1[:, 9:12, 0:3] = m * w2 * I3
    U1[:, 9:12, 3:6] = -m * w2 * lC
    Us = [U1]
    Hs = [np.block([[I3, np.zeros((3, 9))], [np.zeros((3, 3)), I3, np.zeros((3, 6))]])]
    for p in inputs_at[1:]:
        lr = skew(np.asarray(p) - p1)
        Ur = np.zeros((12, 12))
        Ur[6:9, 6:9] = I3
        Ur[6:9, 9:12] = lr - lO
        Ur[9:12, 9:12] = I3
        Us.append(np.broadcast_to(Ur, (n, 12, 12)))
        Hs.append(np.block([[I3, lr, np.zeros((3, 6))],
                            [np.zeros((3, 3)), I3, np.zeros((3, 6))]]))
    return Us, Hs


def rigid_load(body: RigidBody, in1_at, out_at, force=None, moment=None, at=None):
    """Output-state increment of a rigid body loaded by ``force`` at ``at`` and ``moment``.

    ``q_O += F``, ``m_O += (P - O) x F + M`` (Rui eq. 14-15 with the output moment about O).

    Returns
    -------
    ndarray, shape (12,)
    """
    u = np.zeros(12)
    if force is not None:
        F = np.asarray(force, dtype=float)
        P = body.cm if at is None else np.asarray(at, dtype=float)
        u[9:12] += F
        u[6:9] += np.cross(P - np.asarray(out_at), F)
    if moment is not None:
        u[6:9] += np.asarray(moment, dtype=float)
    return u


def beam_frame(beam: Beam, reversed_: bool) -> np.ndarray:
    """Local frame for traversal from input to output (x flips with z when reversed)."""
    R = np.array(beam.frame)
    if reversed_:
        R = R @ np.diag([-1.0, 1.0, -1.0])
    return R


def beam_field_matrix(beam: Beam, omega, *, damped=False, beta=0.0) -> np.ndarray:
    """Local field matrix ``A(omega)`` with ``dZ_local/ds = A Z_local``.

    Axial: ``u' = -Q_x/EA``, ``Q_x' = omega^2 rho A u``; torsion:
    ``theta_x' = -M_x/GJ``, ``M_x' = omega^2 rho I_p theta_x``; bending x-y:
    ``v' = theta_z``, ``theta_z' = -M_z/EI_z``, ``M_z' = -Q_y``, ``Q_y' = omega^2 rho A v``;
    bending x-z: ``w' = -theta_y``, ``theta_y' = -M_y/EI_y``, ``M_y' = Q_z``,
    ``Q_z' = omega^2 rho A w`` (waviness paper eq. 19; signs of the package docstring).

    Returns
    -------
    ndarray, shape (n, 12, 12)
    """
    omega = np.asarray(omega)
    cplx = damped or np.iscomplexobj(omega)     # complex omega: the argument-principle count
    omega = omega.astype(complex if np.iscomplexobj(omega) else float)
    n = omega.size
    dtype = complex if cplx else float
    fac = (1.0 + 1j * omega * beta) if damped else np.ones(n)
    EA = beam.E * beam.A * fac
    GJ = beam.G * beam.J * fac
    EIy = beam.E * beam.Iy * fac
    EIz = beam.E * beam.Iz * fac
    w2 = omega ** 2
    mA = beam.rho * beam.A
    A = np.zeros((n, 12, 12), dtype=dtype)
    A[:, 0, 9] = -1.0 / EA
    A[:, 9, 0] = w2 * mA
    A[:, 3, 6] = -1.0 / GJ
    A[:, 6, 3] = w2 * beam.rho * beam.Ip
    A[:, 1, 5] = 1.0
    A[:, 5, 8] = -1.0 / EIz
    A[:, 8, 10] = -1.0
    A[:, 10, 1] = w2 * mA
    A[:, 2, 4] = -1.0
    A[:, 4, 7] = -1.0 / EIy
    A[:, 7, 11] = 1.0
    A[:, 11, 2] = w2 * mA
    return A


def field_expm(F) -> np.ndarray:
    """``expm(F)`` of beam field matrices ``F = A(omega) s`` (shape ``(n, 12, 12)``), in
    closed form.

    The field matrix decouples into cycles of couplings.  Axially and in torsion a
    2-cycle: ``F^2 = y^2 I`` on the block (``y^2 = -(k s)^2``), so
    ``expm(F) = cosh(y) I + sinh(y)/y F`` (``= cos(ks) I + sin(ks)/(ks) F``).  In each
    bending plane a 4-cycle: ``F^4 = x^4 I`` on the block (``x = beta s``), and the
    series folds into four terms,

        expm(F) = f0 I + f1 F + f2 F^2 + f3 F^3,
        f0 = (cosh x + cos x)/2,       f1 = (sinh x + sin x)/(2 x),
        f2 = (cosh x - cos x)/(2 x^2), f3 = (sinh x - sin x)/(2 x^3),

    none of which cancels for real ``x`` (the 2-cycles are kept apart because there the
    same formulas would subtract ``cosh`` from ``cos``).  Below ``|x| = 1`` (``|y| = 1``)
    the series ``f_j = sum_m x^(4m) / (4m + j)!`` is summed directly.  Agrees with a
    40-digit ``mpmath.expm`` entry by entry to better than 1e-13 (measured <= 1e-14 on
    every bundled beam, real, complex and damped, up to ``beta s = 36``;
    tests/unit/test_field_expm.py), and is one batched evaluation where scipy's batched
    ``expm`` loops over the matrices (0.02 s against 6 s for 1200 matrices).  Real or
    complex ``F`` (complex frequency, beam damping).

    Raises ``ValueError`` when ``F^4`` is not diagonal, i.e. the field matrix is not made
    of such cycles (a beam theory with rotary inertia, shear or preload would couple
    them): use ``scipy.linalg.expm`` for those.
    """
    F = np.asarray(F)
    m = F.shape[-1]
    idx = np.arange(m)
    F2 = F @ F
    F3 = F2 @ F
    d2 = F2[:, idx, idx]
    off = F2.copy()
    off[:, idx, idx] = 0
    two = ~np.any(off != 0, axis=2)                  # rows of 2-cycles (and zero rows)
    cplx = np.iscomplexobj(F)
    F4 = F3 @ F
    z = F4[:, idx, idx].copy()
    F4[:, idx, idx] = 0
    if np.any(F4 != 0):
        raise ValueError("field_expm: F^4 is not diagonal; the field matrix is not made "
                         "of 2- and 4-cycles (use scipy.linalg.expm)")
    q2 = d2.astype(complex)
    q4 = z.astype(complex)
    with np.errstate(all="ignore"):
        # 2-cycles: cosh(y) on the diagonal, sinh(y)/y F off it
        y = np.sqrt(q2)
        c0 = np.cosh(y)
        c1 = np.sinh(y) / y
        # 4-cycles
        x = q4 ** 0.25
        ch, c, sh, sn = np.cosh(x), np.cos(x), np.sinh(x), np.sin(x)
        f = [0.5 * (ch + c), 0.5 * (sh + sn) / x, 0.5 * (ch - c) / x ** 2,
             0.5 * (sh - sn) / x ** 3]
    sm = np.abs(y) < 1.0            # below 1 the series (Horner), where the forms cancel
    if np.any(sm):
        c0[sm] = _series(q2[sm], _COEF2[0])
        c1[sm] = _series(q2[sm], _COEF2[1])
    sm = np.abs(x) < 1.0
    if np.any(sm):
        for j in range(4):
            f[j][sm] = _series(q4[sm], _COEF4[j])
    if not cplx:
        c0, c1, f = c0.real, c1.real, [v.real for v in f]
    four = ~two
    w4 = [np.where(four, v, 0.0) for v in f]
    E = F * (np.where(two, c1, 0.0) + w4[1])[:, :, None] \
        + F2 * w4[2][:, :, None] + F3 * w4[3][:, :, None]
    E[:, idx, idx] += np.where(two, c0, 0.0) + w4[0]
    return E


# series coefficients: 2-cycles cosh(y) = sum q^k/(2k)!, sinh(y)/y = sum q^k/(2k+1)!
# (q = y^2); 4-cycles f_j = sum z^k/(4k+j)! (z = x^4); 12 and 7 terms reach 1e-17 at 1
_COEF2 = [np.array([1.0 / math.factorial(2 * k + j) for k in range(12)]) for j in (0, 1)]
_COEF4 = [np.array([1.0 / math.factorial(4 * k + j) for k in range(7)]) for j in range(4)]


def _series(q, coef):
    acc = np.full(q.shape, coef[-1], dtype=complex)
    for a in coef[-2::-1]:
        acc = acc * q + a
    return acc


def frame_blocks(R):
    """``blockdiag(R, R, R, R)``: rotates a 12-state vector (r, theta, M, Q) by ``R``."""
    B = np.zeros((12, 12))
    for k in range(4):
        B[3 * k:3 * k + 3, 3 * k:3 * k + 3] = R
    return B


def beam_matrix(beam: Beam, omega, *, reversed_=False, s=None, damped=False, beta=0.0,
                loads=None):
    """Global transfer matrix of a beam segment of length ``s`` from its input end.

    Computed as ``B expm(A s) B^T`` with ``B = blockdiag(R, R, R, R)`` (the closed form
    :func:`field_expm`: exact polynomial limit at omega -> 0, entries finite up to
    ``beta L ~ 700``).  Uniform distributed loads enter through the augmented exponential
    ``expm([[A s, b s], [0, 0]])`` (scipy's).

    Parameters
    ----------
    s : float, optional  [m]
        Segment length (default: the whole beam).
    loads : ndarray, shape (n_loads, 3), optional  [N/m]
        Uniform distributed forces (global frame), one per load column.

    Returns
    -------
    U : ndarray, shape (n, 12, 12)
    u : ndarray, shape (n, 12, n_loads)  (only when ``loads`` is given)
    """
    omega = np.asarray(omega, dtype=float)
    L = beam.length if s is None else float(s)
    R = beam_frame(beam, reversed_)
    B = frame_blocks(R)
    A = beam_field_matrix(beam, omega, damped=damped, beta=beta)
    n = omega.size
    if loads is None or len(loads) == 0:
        U_loc = field_expm(A * L)
        U = B @ U_loc @ B.T
        return (U, np.zeros((n, 12, 0), dtype=U.dtype)) if loads is not None else U
    loads = np.asarray(loads, dtype=float)
    nl = loads.shape[0]
    Aug = np.zeros((n, 12 + nl, 12 + nl), dtype=A.dtype)
    Aug[:, :12, :12] = A * L
    Aug[:, 9:12, 12:] = (loads @ R).T[None] * L   # local components of each load
    E = scipy.linalg.expm(Aug)
    U = B @ E[:, :12, :12] @ B.T
    u = B @ E[:, :12, 12:]
    return U, u


def beam_states_along(beam: Beam, omega: float, reversed_: bool, s, Z_in, *, damped=False,
                      beta=0.0, loads=None) -> np.ndarray:
    """Global state vectors at distances ``s`` from the input end of a beam.

    Parameters
    ----------
    omega : float  [rad/s]
    s : ndarray, shape (m,)  [m]
    Z_in : ndarray, shape (12, k)
        Input-end state(s).
    loads : ndarray, shape (k, 3), optional  [N/m]
        Uniform distributed force (global frame) acting with each column of ``Z_in``:
        its particular solution (augmented exponential, as in :func:`beam_matrix`) is
        added column by column.

    Returns
    -------
    ndarray, shape (m, 12, k)
    """
    s = np.atleast_1d(np.asarray(s, dtype=float))
    R = beam_frame(beam, reversed_)
    B = frame_blocks(R)
    A = beam_field_matrix(beam, np.array([omega]), damped=damped, beta=beta)[0]
    if loads is None or not np.any(loads):
        E = field_expm(A[None] * s[:, None, None])
        return B @ E @ (B.T @ Z_in)
    loads = np.asarray(loads, dtype=float)
    k = loads.shape[0]
    Aug = np.zeros((s.size, 12 + k, 12 + k), dtype=A.dtype)
    Aug[:, :12, :12] = A[None] * s[:, None, None]
    Aug[:, 9:12, 12:] = (loads @ R).T[None] * s[:, None, None]
    E = scipy.linalg.expm(Aug)
    hom = B @ E[:, :12, :12] @ (B.T @ Z_in)
    part = B @ E[:, :12, 12:]                 # (m, 12, k): column j for load j
    return hom + part
