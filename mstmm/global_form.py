"""Global (finite-element style) formulation of the linear multibody model: an oracle.

The same physics as the transfer matrix method, written as assembled mass ``M``,
stiffness ``K`` and damping ``C`` matrices and solved with :func:`scipy.linalg.eigh`.
The module is deliberately independent of ``mstmm.transfer``, ``mstmm.assembly`` and
``mstmm.topology``: it serves as a cross-check of the transfer matrix solver.

Model
-----
Rigid body (``rigid``, ``lumped_mass``, ``flake``)
    6 DOF ``[r_C (3), theta (3)]`` at the centre of mass ``cm`` (a flake: its reference
    point), mass matrix ``diag(m I_3, J_C)``.  A point ``P`` moves by
    ``r_P = r_C - skew(P - cm) @ theta``.
Beam
    ``n_el`` Euler-Bernoulli 3D frame elements (no shear, no rotary inertia of bending,
    torsional inertia ``rho Ip``), consistent mass, node DOFs ``[u (3), theta (3)]``
    in the global frame.
Hinge
    Massless, zero length; ``delta = [r_P^a - r_P^b, theta^a - theta^b]`` and energy
    ``delta^T Kh delta / 2`` with ``Kh = blockdiag(R diag(k) R^T, R diag(kr) R^T)``.
    Infinite stiffnesses are exact linear constraints, eliminated with a null-space
    basis ``x = N y`` (no penalty).
Massless DOFs
    After the constraints, the massless subspace is condensed statically (exactly for
    ``K``; quasi-statically for ``C``).  A singular massless part (a mechanism) raises
    :class:`ValueError` naming the element.

Reduced coordinates ``q`` relate to the full DOFs by ``x = reduced_to_full @ q``.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from mstmm.elements import GROUND, Beam, Hinge, RigidBody, skew

#: Frequencies below this fraction of the largest one are reported as exactly 0.
#: Inertia eigenvalues below this fraction of the largest are massless directions.
_MASSLESS_RTOL = 1e-12
#: Singular values of the massive projection below this are massless directions.
_SUBSPACE_TOL = 1e-9
#: Jacobi-scaled eigenvalue of the massless stiffness below this means a mechanism.
_MECHANISM_TOL = 1e-12

_COMP = ("r_x", "r_y", "r_z", "theta_x", "theta_y", "theta_z")


# ---------------------------------------------------------------------- beam element
def beam_element_matrices(E, G, rho, A, Iy, Iz, J, Ip, L):
    """Local stiffness and consistent mass of one 3D Euler-Bernoulli frame element.

    Parameters
    ----------
    E, G : float  [Pa]
    rho : float  [kg/m^3]
    A : float  [m^2]
    Iy, Iz, J, Ip : float  [m^4]
        Bending about local y (x-z plane), about local z (x-y plane), torsion constant,
        polar moment for the torsional inertia ``rho Ip``.
    L : float  [m]
        Element length.

    Returns
    -------
    k, m : ndarray, shape (12, 12)  [N/m, ...], [kg, ...]
        Local DOF order ``[u1, v1, w1, tx1, ty1, tz1, u2, ..., tz2]``.  Bending in the
        x-z plane uses ``theta_y = -dw/dx``; there is no rotary inertia of bending.
    """
    k = np.zeros((12, 12))
    m = np.zeros((12, 12))
    bar = np.array([[1.0, -1.0], [-1.0, 1.0]])
    cons = np.array([[2.0, 1.0], [1.0, 2.0]]) / 6.0
    ax, tor = [0, 6], [3, 9]
    k[np.ix_(ax, ax)] = E * A / L * bar
    k[np.ix_(tor, tor)] = G * J / L * bar
    m[np.ix_(ax, ax)] = rho * A * L * cons
    m[np.ix_(tor, tor)] = rho * Ip * L * cons
    kb = np.array([[12, 6 * L, -12, 6 * L], [6 * L, 4 * L * L, -6 * L, 2 * L * L],
                   [-12, -6 * L, 12, -6 * L], [6 * L, 2 * L * L, -6 * L, 4 * L * L]]) / L ** 3
    mb = rho * A * L / 420.0 * np.array(
        [[156, 22 * L, 54, -13 * L], [22 * L, 4 * L * L, 13 * L, -3 * L * L],
         [54, 13 * L, 156, -22 * L], [-13 * L, -3 * L * L, -22 * L, 4 * L * L]])
    xy = [1, 5, 7, 11]             # v, theta_z = dv/dx
    xz = [2, 4, 8, 10]             # w, theta_y = -dw/dx
    flip = np.diag([1.0, -1.0, 1.0, -1.0])
    k[np.ix_(xy, xy)] = E * Iz * kb
    k[np.ix_(xz, xz)] = E * Iy * flip @ kb @ flip
    m[np.ix_(xy, xy)] = mb
    m[np.ix_(xz, xz)] = flip @ mb @ flip
    return k, m


def beam_interpolation(xi: float, Le: float) -> np.ndarray:
    """Local ``[u, v, w, tx, ty, tz]`` at ``xi = s / Le`` from the 12 element DOFs.

    Returns
    -------
    H : ndarray, shape (6, 12)
        Linear axial/torsion, cubic Hermite bending shape functions (local frame).
    """
    n = np.array([1 - 3 * xi ** 2 + 2 * xi ** 3, Le * (xi - 2 * xi ** 2 + xi ** 3),
                  3 * xi ** 2 - 2 * xi ** 3, Le * (xi ** 3 - xi ** 2)])
    dn = np.array([(6 * xi ** 2 - 6 * xi) / Le, 1 - 4 * xi + 3 * xi ** 2,
                   (6 * xi - 6 * xi ** 2) / Le, 3 * xi ** 2 - 2 * xi])
    flip = np.array([1.0, -1.0, 1.0, -1.0])
    H = np.zeros((6, 12))
    H[0, [0, 6]] = [1 - xi, xi]
    H[3, [3, 9]] = [1 - xi, xi]
    H[1, [1, 5, 7, 11]] = n
    H[5, [1, 5, 7, 11]] = dn
    H[2, [2, 4, 8, 10]] = n * flip
    H[4, [2, 4, 8, 10]] = -dn * flip
    return H


def _rot12(R: np.ndarray) -> np.ndarray:
    """``blockdiag(R^T x 4)``: global element DOFs -> local element DOFs, (12, 12)."""
    return np.kron(np.eye(4), R.T)


# ---------------------------------------------------------------------- the model
class GlobalModel:
    """Assembled global model of a :class:`~mstmm.system.System`.

    Parameters
    ----------
    system : mstmm.system.System
    beam_elements : int
        Number of finite elements per beam.

    Attributes
    ----------
    M, K, C : ndarray, shape (n, n)
        Reduced mass, stiffness and damping (after constraints and condensation).
        ``C`` includes the hinge dampings and ``system.stiffness_proportional * K``.
    M_full, K_full, C_full : ndarray, shape (n_full, n_full)
        Assembled matrices before constraints and condensation (rigid hinge
        directions carry no stiffness there).
    dof_labels : list of str
        One per full DOF, e.g. ``"body 9 r_x"``, ``"beam 15 node 3 theta_y"``.
    dof_owner : list of int
        Element id of every full DOF.
    reduced_to_full : ndarray, shape (n_full, n)
        ``x = reduced_to_full @ q`` (constraints satisfied, massless DOFs recovered).
    full_to_reduced : ndarray, shape (n, n_full)
        Pseudo-inverse of ``reduced_to_full``: exact ``q`` for admissible ``x``.
    constraints : ndarray, shape (n_c, n_full)
        Rigid hinge directions, ``constraints @ x = 0``.
    """

    def __init__(self, system, beam_elements: int = 20):
        n_el = int(beam_elements)
        if n_el < 1 or n_el != beam_elements:
            raise ValueError(f"beam_elements must be a positive integer, got {beam_elements!r}")
        self.system = system
        self.beam_elements = n_el
        self._layout()
        self._assemble()
        self._reduce()
        self._eig = None

    # ------------------------------------------------------------------ layout
    def _layout(self):
        self._offset = {}
        self.dof_labels = []
        self.dof_owner = []
        for b in self.system.bodies:
            self._offset[b.id] = len(self.dof_labels)
            if isinstance(b, Beam):
                for j in range(self.beam_elements + 1):
                    self.dof_labels += [f"beam {b.id} node {j} {c}" for c in _COMP]
            else:
                self.dof_labels += [f"body {b.id} {c}" for c in _COMP]
            self.dof_owner += [b.id] * (len(self.dof_labels) - self._offset[b.id])

    @property
    def n_full(self) -> int:
        """Number of full DOFs (before constraints and condensation)."""
        return len(self.dof_labels)

    @property
    def n(self) -> int:
        """Number of reduced DOFs."""
        return self.M.shape[0]

    def _body(self, body_id):
        el = self.system.by_id.get(body_id)
        if not isinstance(el, (RigidBody, Beam)):
            raise ValueError(f"element {body_id!r} is not a body of model "
                             f"{self.system.name!r}")
        return el

    # ------------------------------------------------------------------ assembly
    def _assemble(self):
        n = self.n_full
        M, K, C = np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n))
        for b in self.system.bodies:
            o = self._offset[b.id]
            if isinstance(b, RigidBody):
                M[o:o + 3, o:o + 3] = b.mass * np.eye(3)
                M[o + 3:o + 6, o + 3:o + 6] = b.inertia
                continue
            Le = b.length / self.beam_elements
            kl, ml = beam_element_matrices(b.E, b.G, b.rho, b.A, b.Iy, b.Iz, b.J, b.Ip, Le)
            T = _rot12(b.frame)
            kg, mg = T.T @ kl @ T, T.T @ ml @ T
            for e in range(self.beam_elements):
                s = slice(o + 6 * e, o + 6 * e + 12)
                K[s, s] += kg
                M[s, s] += mg
        rows = []
        for h in self.system.hinges:
            D = self._hinge_map(h)
            for blk, (k, c) in enumerate(((h.k, h.c), (h.kr, h.cr))):
                Dk = D[3 * blk:3 * blk + 3]
                rigid = np.isinf(k)
                kf = np.where(rigid, 0.0, k)
                Kh = h.frame @ np.diag(kf) @ h.frame.T
                Ch = h.frame @ np.diag(c) @ h.frame.T
                K += Dk.T @ Kh @ Dk
                C += Dk.T @ Ch @ Dk
                rows += [h.frame[:, i] @ Dk for i in np.flatnonzero(rigid)]
        C += self.system.stiffness_proportional * K
        self.M_full, self.K_full, self.C_full = M, K, C
        self.constraints = np.array(rows).reshape(len(rows), n)

    def _hinge_map(self, h: Hinge) -> np.ndarray:
        """Deformation map ``delta = D @ x`` of hinge ``h``, shape (6, n_full)."""
        D = np.zeros((6, self.n_full))
        for sign, end in zip((1.0, -1.0), h.between):
            if end == GROUND:
                continue
            body = self.system.by_id.get(end)
            if isinstance(body, Beam):
                tol = 1e-9 * max(1.0, body.length)
                if min(np.linalg.norm(h.at - body.start),
                       np.linalg.norm(h.at - body.end)) > tol:
                    raise ValueError(f"hinge {h.id}: location {list(h.at)} is not an end "
                                     f"of beam {end}")
            elif not isinstance(body, RigidBody):
                raise ValueError(f"hinge {h.id}: {end!r} is not a body")
            D += sign * self.point_map(end, h.at)
        return D

    def _massless_basis(self) -> np.ndarray:
        """Orthonormal basis of the massless full-DOF subspace, shape (n_full, n0)."""
        cols = []

        def put(o, vecs):
            for v in np.atleast_2d(vecs):
                c = np.zeros(self.n_full)
                c[o:o + len(v)] = v
                cols.append(c)

        for b in self.system.bodies:
            o = self._offset[b.id]
            if isinstance(b, RigidBody):
                if b.mass == 0.0:
                    put(o, np.eye(3))
                ev, V = np.linalg.eigh(b.inertia)
                if np.abs(ev).max() == 0.0:
                    put(o + 3, np.eye(3))
                else:
                    for i in np.flatnonzero(ev <= _MASSLESS_RTOL * ev.max()):
                        put(o + 3, V[:, i])
            elif b.rho == 0.0:
                put(o, np.eye(6 * (self.beam_elements + 1)))
            elif b.Ip == 0.0:
                for j in range(self.beam_elements + 1):
                    put(o + 6 * j + 3, b.frame[:, 0])
        return np.array(cols).T.reshape(self.n_full, len(cols))

    # ------------------------------------------------------------------ reduction
    def _reduce(self):
        n = self.n_full
        A = self.constraints
        N = sla.null_space(A) if A.shape[0] else np.eye(n)
        W0 = self._massless_basis()
        B = sla.null_space(W0.T).T @ N if W0.shape[1] else N
        n1 = N.shape[1]
        if not W0.shape[1]:
            Q, Z = np.eye(n1), np.zeros((n1, 0))    # keep the coordinates of N
        elif B.shape[0] == 0 or n1 == 0:
            Q, Z = np.zeros((n1, 0)), np.eye(n1)
        else:
            _, s, Vt = sla.svd(B)
            rank = int(np.sum(s > _SUBSPACE_TOL))
            Q, Z = Vt[:rank].T, Vt[rank:].T
        K1 = N.T @ self.K_full @ N
        M1 = N.T @ self.M_full @ N
        C1 = N.T @ self.C_full @ N
        Kqq = Q.T @ K1 @ Q
        if Z.shape[1]:
            Kzz = Z.T @ K1 @ Z
            self._check_mechanism(Kzz, N @ Z)
            G = -sla.solve(Kzz, Z.T @ K1 @ Q, assume_a="sym")
            S = Q + Z @ G
            Kred = Kqq + Q.T @ K1 @ Z @ G      # Schur complement Kqq - Kqz Kzz^-1 Kzq
        else:
            S, Kred = Q, Kqq
        sym = lambda X: 0.5 * (X + X.T)  # noqa: E731
        self.M = sym(Q.T @ M1 @ Q)           # massless part contributes nothing
        self.K = sym(Kred)
        self.C = sym(S.T @ C1 @ S)
        self.reduced_to_full = N @ S
        self.full_to_reduced = np.linalg.pinv(self.reduced_to_full) if S.size else \
            np.zeros((S.shape[1], n))

    def _check_mechanism(self, Kzz: np.ndarray, basis: np.ndarray):
        """Raise ValueError if the massless stiffness ``Kzz`` is singular."""
        d = np.diag(Kzz).copy()
        dmax = max(d.max(), 0.0)
        zero = d <= 1e-14 * dmax if dmax > 0 else np.ones(d.size, bool)
        if zero.any():
            v = np.eye(d.size)[np.flatnonzero(zero)[0]]
        else:
            sc = 1.0 / np.sqrt(d)
            ev, V = np.linalg.eigh(Kzz * sc[:, None] * sc[None, :])
            if ev[0] > _MECHANISM_TOL:
                return
            v = sc * V[:, 0]
        x = basis @ v
        i = int(np.argmax(np.abs(x)))
        eid = self.dof_owner[i]
        el = self.system.by_id[eid]
        kind = getattr(el, "kind", "beam")
        raise ValueError(f"element {eid} ({kind}): its massless degrees of freedom form a "
                         f"mechanism (no stiffness, e.g. along '{self.dof_labels[i]}'); "
                         "static condensation is impossible")

    # ------------------------------------------------------------------ kinematics
    def point_map(self, body_id, at) -> np.ndarray:
        """Map full DOFs to the motion ``[r_P (3), theta (3)]`` of point ``at``.

        Parameters
        ----------
        body_id : int or "ground"
        at : array_like, shape (3,)  [m]
            Global position; on a beam it must lie on the axis (Hermite interpolation
            between nodes, exact at a node).

        Returns
        -------
        P : ndarray, shape (6, n_full)  [m or rad per full DOF]
        """
        at = np.asarray(at, dtype=float).reshape(3)
        P = np.zeros((6, self.n_full))
        if isinstance(body_id, str) and body_id.lower() == GROUND:
            return P
        b = self._body(body_id)
        o = self._offset[b.id]
        if isinstance(b, RigidBody):
            P[:, o:o + 6] = np.block([[np.eye(3), -skew(at - b.cm)],
                                      [np.zeros((3, 3)), np.eye(3)]])
            return P
        L, x = b.length, b.frame[:, 0]
        tol = 1e-9 * max(1.0, L)
        s = float((at - b.start) @ x)
        if np.linalg.norm(at - b.start - s * x) > tol or not -tol <= s <= L + tol:
            raise ValueError(f"point {list(at)} is not on the axis of beam {b.id}")
        Le = L / self.beam_elements
        j = int(round(s / Le))
        if abs(s - j * Le) <= tol:
            P[:, o + 6 * j:o + 6 * j + 6] = np.eye(6)
            return P
        e = min(max(int(s // Le), 0), self.beam_elements - 1)
        H = beam_interpolation((s - e * Le) / Le, Le)
        R6 = np.kron(np.eye(2), b.frame)
        P[:, o + 6 * e:o + 6 * e + 12] = R6 @ H @ _rot12(b.frame)
        return P

    # ------------------------------------------------------------------ eigen
    def eig(self):
        """Undamped natural frequencies and mass-normalised modes.

        Returns
        -------
        freq_hz : ndarray, shape (n,)  [Hz]
            Ascending; the 6 rigid-body modes of an ungrounded system are exactly 0
            (a grounded system has none: no relative threshold, which would wrongly
            zero low modes when stiff beam elements make the spectrum very wide).
        modes : ndarray, shape (n_full, n)
            Mode shapes on the full DOFs, ``phi_q^T M phi_q = I`` for the reduced
            modes ``phi_q = full_to_reduced @ modes``.
        """
        if self._eig is None:
            n = self.n
            if n == 0:
                self._eig = (np.zeros(0), np.zeros((0, 0)))
            else:
                d = 1.0 / np.sqrt(np.diag(self.M))      # Jacobi scaling (mixed units)
                lam, V = sla.eigh(self.K * d[:, None] * d[None, :],
                                  self.M * d[:, None] * d[None, :])
                f = np.sqrt(np.clip(lam, 0.0, None)) / (2.0 * np.pi)
                grounded = any(h.grounded for h in self.system.hinges)
                if not grounded:
                    # an ungrounded system has exactly 6 rigid-body modes (mechanisms are
                    # rejected at assembly); their computed values are round-off
                    f[:min(6, f.size)] = 0.0
                self._eig = (f, d[:, None] * V)
        f, phi = self._eig
        return f.copy(), self.reduced_to_full @ phi

    @property
    def modes_reduced(self) -> np.ndarray:
        """Mass-normalised modes in reduced coordinates, shape (n, n)."""
        self.eig()
        return self._eig[1].copy()

    def frequencies_hz(self, fmax_hz=None, fmin_hz=0.0) -> np.ndarray:
        """Natural frequencies [Hz] in ``[fmin_hz, fmax_hz]`` (zeros excluded if fmin > 0)."""
        f = self.eig()[0]
        keep = f >= fmin_hz
        if fmax_hz is not None:
            keep &= f <= fmax_hz
        return f[keep]

    def count(self, fmin_hz, fmax_hz) -> int:
        """Number of natural frequencies with ``fmin_hz < f <= fmax_hz``."""
        f = self.eig()[0]
        return int(np.count_nonzero((f > fmin_hz) & (f <= fmax_hz)))


def global_frequencies(system, fmax_hz=None, fmin_hz=0.0, beam_elements=20) -> np.ndarray:
    """Natural frequencies [Hz] of ``system`` from the global formulation.

    See :meth:`GlobalModel.frequencies_hz`.
    """
    return GlobalModel(system, beam_elements).frequencies_hz(fmax_hz, fmin_hz)
