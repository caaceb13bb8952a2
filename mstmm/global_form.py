"""Global (finite-element style) formulation of the linear multibody model: an oracle.

The same physics as the transfer matrix method, written as assembled mass ``M``,
stiffness ``K`` and damping ``C`` matrices.  The module is deliberately independent of
``mstmm.transfer``, ``mstmm.assembly`` and ``mstmm.topology``: it serves as a cross-check
of the transfer matrix solver.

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
    Infinite stiffnesses are exact linear constraints ``A x = 0``.
Massless DOFs
    After the constraints, the massless coordinates are condensed statically (exactly for
    ``K``; quasi-statically for ``C``).  A singular massless part (a mechanism) raises
    :class:`ValueError` naming the element.

Numerics
--------
Matrices are assembled sparse (:mod:`scipy.sparse`).  The constraints are eliminated
by a sparse master-slave transformation ``x = T y`` built per connected group of
constrained DOFs (a pivoted QR of that group's rows, massless DOFs preferred as
slaves), so stiff beam elements are not smeared over the model by a dense null-space
basis; the static condensation is done per connected massless cluster.  Eigenvalues come
from :mod:`mstmm.pencil`: the inverse form for the low part of the spectrum, compensated
Rayleigh quotients for every low eigenvalue, and for large models a shift-invert
Lanczos solve on the requested band with Sturm counts.  Measured against 77-digit
references (``benchmarks/bench_oracle.py``, ``tests/validation/test_oracle_accuracy.py``),
the UFCMT's first 24 eigenvalues are accurate to 1e-12 (4 elements per beam) ... 6e-9
(64 elements) relative, the same for any BLAS thread count; what is left is the double
rounding of the element matrices.  The whole spectrum (no band) takes its upper part,
above ``sqrt(lambda_1 lambda_max)``, from the standard form (absolute error
``~eps lambda_max`` there).

Reduced coordinates ``q`` relate to the full DOFs by ``x = reduced_to_full @ q``.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from mstmm import pencil, reduction
from mstmm.elements import GROUND, Beam, Hinge, RigidBody
from mstmm.pencil import _peak_rss_mb
from mstmm.reduction import Triplets, csr

logger = logging.getLogger(__name__)

#: Inertia eigenvalues below this fraction of the largest are massless directions.
_MASSLESS_RTOL = 1e-12
#: Models with at least this many full DOFs log their progress at INFO level.
LARGE_MODEL = 6000

_COMP = ("r_x", "r_y", "r_z", "theta_x", "theta_y", "theta_z")
TWO_PI = 2.0 * np.pi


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


# ---------------------------------------------------------------------- results
@dataclass(frozen=True)
class GlobalModes:
    """Eigenpairs of a :class:`GlobalModel` on a band.

    Attributes
    ----------
    frequencies_hz : ndarray, shape (k,)  [Hz]
        Ascending; rigid-body modes of an ungrounded model are exactly 0.
    modes : ndarray, shape (n_full, k)
        Mode shapes on the full DOFs.
    modes_reduced : ndarray, shape (n, k)
        Mass-normalised in reduced coordinates: ``phi^T M phi = I``.
    index : ndarray of int, shape (k,)
        0-based position of each mode in the whole spectrum.
    """

    frequencies_hz: np.ndarray
    modes: np.ndarray
    modes_reduced: np.ndarray
    index: np.ndarray

    @property
    def eigenvalues(self) -> np.ndarray:
        """``omega^2`` [rad^2/s^2]."""
        return (TWO_PI * self.frequencies_hz) ** 2

    def __len__(self):
        return int(self.frequencies_hz.size)


def _rigid_massless(b):
    """Massless flags of a rigid body's 6 DOFs and, when only some rotations are
    massless, the principal axes that make them coordinates (else None)."""
    flags = np.zeros(6, bool)
    if b.mass == 0.0:
        flags[:3] = True
    ev, V = np.linalg.eigh(b.inertia)
    if np.abs(ev).max() == 0.0:
        flags[3:] = True
        return flags, None
    zero = ev <= _MASSLESS_RTOL * ev.max()
    if zero.any():
        flags[3:] = zero
        return flags, V
    return flags, None


@dataclass
class _Parts:
    """Contributions of one element: K, M, C triplets and constraint rows."""

    K: Triplets
    M: Triplets
    C: Triplets
    rows: list           # [(cols, coefficients), ...] in internal coordinates


# ---------------------------------------------------------------------- the model
class GlobalModel:
    """Assembled global model of a :class:`~mstmm.system.System`.

    Parameters
    ----------
    system : mstmm.system.System
    beam_elements : int
        Number of finite elements per beam.
    verbose : bool
        Log the progress (assembly, reduction, factorisations, memory) at INFO level;
        models with at least :data:`LARGE_MODEL` full DOFs always do.

    Attributes
    ----------
    M, K, C : ndarray, shape (n, n)
        Reduced mass, stiffness and damping (after constraints and condensation), as
        dense arrays (``M_sparse``, ``K_sparse``, ``C_sparse``: the same, sparse).
        ``C`` includes the hinge dampings and ``system.stiffness_proportional * K``.
    M_full, K_full, C_full : ndarray, shape (n_full, n_full)
        Assembled matrices before constraints and condensation (rigid hinge
        directions carry no stiffness there); ``*_full_sparse``: the same, sparse.
    dof_labels : list of str
        One per full DOF, e.g. ``"body 9 r_x"``, ``"beam 15 node 3 theta_y"``.
    dof_owner : list of int
        Element id of every full DOF.
    reduced_to_full : ndarray, shape (n_full, n)
        ``x = reduced_to_full @ q`` (constraints satisfied, massless DOFs recovered);
        ``basis``: the same, sparse.
    full_to_reduced : ndarray, shape (n, n_full)
        A left inverse of ``reduced_to_full``: exact ``q`` for admissible ``x``.
    constraints : ndarray, shape (n_c, n_full)
        Rigid hinge directions, ``constraints @ x = 0``.

    Notes
    -----
    Internally the rotation DOFs of a lumped mass with a singular inertia tensor (or of
    a beam without torsional inertia) are expressed in the principal (beam) axes, so
    that every massless direction is a coordinate: ``x = B x'`` with ``B`` orthogonal
    and block diagonal (the identity for most models).
    """

    def __init__(self, system, beam_elements: int = 20, *, verbose: bool = False):
        n_el = int(beam_elements)
        if n_el < 1 or n_el != beam_elements:
            raise ValueError(f"beam_elements must be a positive integer, got {beam_elements!r}")
        self._system = system
        self._els = {e.id: e for e in system.elements}
        self._grounded = any(h.grounded for h in system.hinges)
        self._beta = float(system.stiffness_proportional)
        self._name = system.name
        self.beam_elements = n_el
        self.verbose = bool(verbose)
        t0 = time.perf_counter()
        self._layout()
        self._say(f"{system.name}: {self.n_full} full DOFs, "
                  f"{len(system.bodies)} bodies, {len(system.hinges)} hinges")
        self._assemble()
        self._say(f"assembled in {time.perf_counter() - t0:.2f} s "
                  f"(nnz K {self._Kp.nnz}, M {self._Mp.nnz}, {self._A.shape[0]} "
                  f"constraint rows)")
        t1 = time.perf_counter()
        self._eliminate()
        self._condense()
        self._say(f"reduced to {self.n} DOFs in {time.perf_counter() - t1:.2f} s; "
                  f"peak memory {_peak_rss_mb():.0f} MB")
        self._cache = {}

    # ------------------------------------------------------------------ logging
    def _say(self, msg):
        level = logging.INFO if (self.verbose or self.n_full >= LARGE_MODEL) else logging.DEBUG
        logger.log(level, msg)

    @property
    def system(self):
        """The model's :class:`~mstmm.system.System` (built on demand for variants)."""
        if self._system is None:
            if self.__dict__.get("_extra"):
                raise ValueError("this model variant carries added matrices "
                                 "(with_elements(extra=...)): no System describes it")
            base = self._variant_of
            self._system = base.replace(elements=tuple(self._els.values()))
        return self._system

    # ------------------------------------------------------------------ layout
    def _layout(self):
        self._offset = {}
        self.dof_labels = []
        self.dof_owner = []
        self._bodies = {}
        massless = []
        self._rot_basis = {}       # offset of a rotation 3-block -> 3x3 basis (columns)
        for b in self.system.bodies:
            o = len(self.dof_labels)
            self._offset[b.id] = o
            self._bodies[b.id] = b
            if isinstance(b, Beam):
                nodes = self.beam_elements + 1
                for j in range(nodes):
                    self.dof_labels += [f"beam {b.id} node {j} {c}" for c in _COMP]
                flags = np.zeros((nodes, 6), bool)
                if b.rho == 0.0:
                    flags[:] = True
                elif b.Ip == 0.0:
                    flags[:, 3] = True         # torsion about the local x axis
                    for j in range(nodes):
                        self._rot_basis[o + 6 * j + 3] = np.asarray(b.frame)
                massless.append(flags.ravel())
            else:
                self.dof_labels += [f"body {b.id} {c}" for c in _COMP]
                flags, V = _rigid_massless(b)
                if V is not None:
                    self._rot_basis[o + 3] = V
                massless.append(flags)
            self.dof_owner += [b.id] * (len(self.dof_labels) - o)
        self._massless = np.concatenate(massless) if massless else np.zeros(0, bool)
        n = self.n_full
        if self._rot_basis:
            r, c, v = [np.arange(n)], [np.arange(n)], [np.ones(n)]
            keep = np.ones(n, bool)
            for o, R in self._rot_basis.items():
                keep[o:o + 3] = False
                ii, jj = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")
                r.append(o + ii.ravel())
                c.append(o + jj.ravel())
                v.append(np.asarray(R, float).ravel())
            r[0], c[0], v[0] = r[0][keep], c[0][keep], v[0][keep]
            self._B = csr(r, c, v, (n, n))
        else:
            self._B = None

    @property
    def n_full(self) -> int:
        """Number of full DOFs (before constraints and condensation)."""
        return len(self.dof_labels)

    @property
    def n(self) -> int:
        """Number of reduced DOFs."""
        return self._K_r.shape[0]

    def _body(self, body_id):
        el = self._bodies.get(body_id) if not isinstance(body_id, str) else None
        if el is None:
            raise ValueError(f"element {body_id!r} is not a body of model "
                             f"{self._name!r}")
        return el

    # ------------------------------------------------------------------ assembly
    def _to_internal(self, cols, P):
        """Columns of a map on global full DOFs -> on internal coordinates ``x'``."""
        if self._B is None:
            return P
        P = P.copy()
        for k in range(0, len(cols), 3):
            R = self._rot_basis.get(cols[k])
            if R is not None:
                P[:, k:k + 3] = P[:, k:k + 3] @ R
        return P

    def _body_point(self, b, at):
        """``(cols, P)``: the global motion of point ``at`` of body ``b`` from its DOFs."""
        o = self._offset[b.id]
        if isinstance(b, RigidBody):
            lx, ly, lz = at - b.cm            # P = [[I, -skew(at - cm)], [0, I]]
            P = np.eye(6)
            P[0, 4], P[0, 5], P[1, 3] = lz, -ly, -lz
            P[1, 5], P[2, 3], P[2, 4] = lx, ly, -lx
            return np.arange(o, o + 6), P
        L, x = b.length, b.frame[:, 0]
        tol = 1e-9 * max(1.0, L)
        s = float((at - b.start) @ x)
        if np.linalg.norm(at - b.start - s * x) > tol or not -tol <= s <= L + tol:
            raise ValueError(f"point {list(at)} is not on the axis of beam {b.id}")
        Le = L / self.beam_elements
        j = int(round(s / Le))
        if abs(s - j * Le) <= tol:
            return np.arange(o + 6 * j, o + 6 * j + 6), np.eye(6)
        e = min(max(int(s // Le), 0), self.beam_elements - 1)
        H = beam_interpolation((s - e * Le) / Le, Le)
        R6 = np.kron(np.eye(2), b.frame)
        return np.arange(o + 6 * e, o + 6 * e + 12), R6 @ H @ _rot12(b.frame)

    def _hinge_map(self, h: Hinge, bodies=None):
        """``(cols, D)``: deformation ``delta = D @ x'[cols]`` of hinge ``h``."""
        pieces = []
        for sign, end in zip((1.0, -1.0), h.between):
            if end == GROUND:
                continue
            body = (bodies or {}).get(end) or self._bodies.get(end)
            if isinstance(body, Beam):
                tol = 1e-9 * max(1.0, body.length)
                if min(np.linalg.norm(h.at - body.start),
                       np.linalg.norm(h.at - body.end)) > tol:
                    raise ValueError(f"hinge {h.id}: location {list(h.at)} is not an end "
                                     f"of beam {end}")
            elif not isinstance(body, RigidBody):
                raise ValueError(f"hinge {h.id}: {end!r} is not a body")
            cols, P = self._body_point(body, h.at)
            pieces.append((cols, sign * self._to_internal(cols, P)))
        if len(pieces) == 2 and np.intersect1d(pieces[0][0], pieces[1][0]).size:
            raise ValueError(f"hinge {h.id} joins a body to itself")
        if not pieces:
            return np.zeros(0, int), np.zeros((6, 0))
        cols = np.concatenate([c for c, _ in pieces])
        D = np.hstack([P for _, P in pieces])
        return cols, D

    def _element_parts(self, el, bodies=None) -> _Parts:
        """Sparse contributions of one element in internal coordinates."""
        K, M, C = Triplets(), Triplets(), Triplets()
        rows = []
        if isinstance(el, RigidBody):
            o = self._offset[el.id]
            Mb = np.zeros((6, 6))
            Mb[:3, :3] = el.mass * np.eye(3)
            R = self._rot_basis.get(o + 3)
            if R is None:
                Mb[3:, 3:] = el.inertia
            else:
                ev = np.linalg.eigvalsh(el.inertia)
                ev = np.where(ev <= _MASSLESS_RTOL * ev.max(), 0.0, ev)
                Mb[3:, 3:] = np.diag(ev)       # principal axes; massless ones exactly 0
            M.block(np.arange(o, o + 6), Mb)
        elif isinstance(el, Beam):
            o = self._offset[el.id]
            ne = self.beam_elements
            Le = el.length / ne
            kl, ml = beam_element_matrices(el.E, el.G, el.rho, el.A, el.Iy, el.Iz, el.J,
                                           el.Ip, Le)
            T = _rot12(el.frame)
            if (o + 3) in self._rot_basis:     # rotations in the beam axes
                for blk in (3, 9):
                    T[blk:blk + 3, blk:blk + 3] = np.eye(3)
            kg, mg = T.T @ kl @ T, T.T @ ml @ T
            if el.rho == 0.0:
                mg[:] = 0.0
            elif el.Ip == 0.0:
                mg[[3, 9], :] = 0.0
                mg[:, [3, 9]] = 0.0
            idx = o + 6 * np.arange(ne)[:, None] + np.arange(12)[None, :]
            for Mat, blk in ((K, kg), (M, mg)):
                nz = np.nonzero(blk)
                if nz[0].size:
                    Mat.rows.append(idx[:, nz[0]].ravel())
                    Mat.cols.append(idx[:, nz[1]].ravel())
                    Mat.vals.append(np.tile(blk[nz], ne))
        elif isinstance(el, Hinge):
            cols, D = self._hinge_map(el, bodies)
            for blk, (k, c) in enumerate(((el.k, el.c), (el.kr, el.cr))):
                Dk = el.frame.T @ D[3 * blk:3 * blk + 3]      # local components
                rigid = np.isinf(k)
                kf = np.where(rigid, 0.0, k)
                K.block(cols, Dk.T @ (kf[:, None] * Dk))
                C.block(cols, Dk.T @ (np.asarray(c, float)[:, None] * Dk))
                rows += [(cols, Dk[i]) for i in np.flatnonzero(rigid)]
        return _Parts(K, M, C, rows)

    def _assemble(self):
        K, M, C = Triplets(), Triplets(), Triplets()
        self._parts_rows = {}
        rows = []
        for el in self._els.values():
            p = self._element_parts(el)
            K.extend(p.K)
            M.extend(p.M)
            C.extend(p.C)
            if p.rows:
                self._parts_rows[el.id] = p.rows
            rows += p.rows
        n = self.n_full
        self._Kp, self._Mp = K.csr(n), M.csr(n)
        self._C_store = C.csr(n)
        r = [np.full(len(c), i) for i, (c, _) in enumerate(rows)]
        self._A = csr(r, [c for c, _ in rows], [v for _, v in rows], (len(rows), n))

    def element_matrices(self, el, bodies=None):
        """Stiffness and mass contributions of one element on the full DOFs.

        ``el`` may differ from the model's element of the same id (e.g. a scaled
        stiffness): this is how model updating differentiates the matrices.  ``bodies``
        (id -> body) overrides the bodies a hinge's points are taken on.

        Returns
        -------
        K_e, M_e : scipy.sparse.csr_array, shape (n_full, n_full)
            In the internal coordinates ``x'`` (see the class notes), like
            :meth:`with_elements` and :attr:`basis_internal`.
        """
        return self.element_combination([(1.0, el, bodies)])

    def spring_matrices(self, h: Hinge, k=None, kr=None, bodies=None) -> Triplets:
        """Stiffness of hinge ``h``'s springs with the stiffness vectors ``k``, ``kr``
        (local axes; 0 or None: no spring; rigid directions excluded) on the full
        internal coordinates, unassembled (see :meth:`element_combination`).  E.g. the
        exact derivative of ``K`` with respect to the logarithm of a factor on some of
        the hinge's stiffnesses: those stiffnesses' own springs."""
        cols, D = self._hinge_map(h, bodies)
        K = Triplets()
        for blk, (kv, k0) in enumerate(((k, h.k), (kr, h.kr))):
            if kv is None:
                continue
            kv = np.where(np.isinf(k0), 0.0, np.asarray(kv, dtype=float))
            Dk = h.frame.T @ D[3 * blk:3 * blk + 3]
            K.block(cols, Dk.T @ (kv[:, None] * Dk))
        return K

    def element_combination(self, terms, damping=False):
        """``sum_k w_k (K_e, M_e)`` over ``terms = [(w_k, element_k, bodies_k), ...]``
        (see :meth:`element_matrices`): e.g. a central difference of element matrices.
        With ``damping`` also the hinge dampings ``C_e`` (without the stiffness-
        proportional part); ``damping="triplets"``: ``K, M`` as unassembled triplet
        collections with a ``matmul`` method (cheaper for one product)."""
        K, M, C = Triplets(), Triplets(), Triplets()
        for wk, el, bodies in terms:
            p = self._element_parts(el, bodies)
            for dst, src in ((K, p.K), (M, p.M), (C, p.C)):
                dst.rows += src.rows
                dst.cols += src.cols
                dst.vals += [wk * v for v in src.vals]
        if damping == "triplets":
            return K, M
        out = (K.csr(self.n_full), M.csr(self.n_full))
        return out + (C.csr(self.n_full),) if damping else out

    # ------------------------------------------------------------------ reduction
    def _eliminate(self):
        """Master-slave elimination of the rigid directions (:mod:`mstmm.reduction`)."""
        self._elim = reduction.eliminate(self._A, self._massless)

    def _condense(self):
        """Static condensation of the massless coordinates; the reduced matrices."""
        red = reduction.condense(self._Kp, self._Mp, None, self._elim, self._mechanism)
        self._red = red                                          # C on demand
        self._K_r, self._M_r = red.K, red.M
        self._basis_p, self._left_p = red.basis, red.left       # x' = basis_p @ q
        self._pencil = pencil.Pencil(self._K_r, self._M_r, grounded=self._grounded,
                                     name=self._name, say=self._say,
                                     like=self.__dict__.get("_pencil"))

    @property
    def _Cp(self):
        """Full damping, internal coordinates: hinge dampings + beta K."""
        if isinstance(self._C_store, Triplets):
            self._C_store = self._C_store.csr(self.n_full)
        if "_Cp_val" not in self.__dict__:
            self._Cp_val = (self._C_store + self._beta * self._Kp).tocsr() if self._beta \
                else self._C_store
        return self._Cp_val

    @property
    def _C_r(self):
        if self._red.C is None:
            self._red.C = self._red.damping(self._Cp, self._elim)
        return self._red.C

    def _mechanism(self, w):
        """Raise ValueError naming the element of a massless mechanism ``w``."""
        x = self._elim.w_to_full(w)
        if self._B is not None:
            x = self._B @ x
        i = int(np.argmax(np.abs(x)))
        eid = self.dof_owner[i]
        el = self._bodies[eid]
        kind = getattr(el, "kind", "beam")
        raise ValueError(f"element {eid} ({kind}): its massless degrees of freedom form a "
                         f"mechanism (no stiffness, e.g. along '{self.dof_labels[i]}'); "
                         "static condensation is impossible")

    # ------------------------------------------------------------------ variants
    def with_elements(self, elements=(), *, extra=None) -> "GlobalModel":
        """The same model with some elements replaced (same ids, e.g. scaled fields).

        Only the replaced elements and the hinges on replaced bodies are reassembled;
        the constraint elimination is reused when their constraint rows and massless
        directions are unchanged (otherwise the model is rebuilt).  Model updating calls
        this once per evaluation.

        Parameters
        ----------
        elements : sequence of elements
        extra : (dK, dM, dC) of sparse matrices, optional
            Added to the internal full matrices (e.g. ``(theta - 1) U`` of a stiffness
            factor that enters linearly; ``dC`` without the stiffness-proportional part).
            The constraint rows must not change (only stiffness/mass/damping values).
        """
        repl = {el.id: el for el in elements}
        unknown = set(repl) - set(self._els)
        if unknown:
            raise ValueError(f"no element(s) {sorted(unknown)} in model {self._name!r}")
        touched = set(repl)
        for el in self._els.values():
            if isinstance(el, Hinge) and any(e in repl for e in el.between):
                touched.add(el.id)
        key = ("fixed", frozenset(touched))
        fixed = self._cache.get(key)
        if fixed is None:
            K, M, C = Triplets(), Triplets(), Triplets()
            for el in self._els.values():
                if el.id not in touched:
                    p = self._element_parts(el)
                    K.extend(p.K)
                    M.extend(p.M)
                    C.extend(p.C)
            fixed = tuple(T.coo() for T in (K, M, C))
            self._cache[key] = fixed
        new = object.__new__(GlobalModel)
        new.__dict__.update(self.__dict__)
        new._variant_of = self.system if self._system is not None else self._variant_of
        new._system = None
        new._els = dict(self._els)
        new._els.update(repl)
        new._bodies = dict(self._bodies)
        new._bodies.update({i: e for i, e in repl.items() if i in self._bodies})
        new._cache = {}
        new._dense = {}
        new.__dict__.pop("_Cp_val", None)
        same = True
        for i, el in repl.items():
            if isinstance(el, RigidBody):
                flags, V = _rigid_massless(el)
                o = self._offset[i]
                R0 = self._rot_basis.get(o + 3)
                if not np.array_equal(flags, self._massless[o:o + 6]) or (
                        (V is None) != (R0 is None)) or (
                        V is not None and not np.array_equal(V, R0)):
                    same = False                  # massless directions moved
            elif isinstance(el, Beam) and (
                    (el.rho == 0.0) != (self._els[i].rho == 0.0)
                    or (el.Ip == 0.0) != (self._els[i].Ip == 0.0)
                    or (el.Ip == 0.0 and not np.array_equal(el.frame, self._els[i].frame))):
                same = False                      # massless directions moved
        K, M, C = Triplets(), Triplets(), Triplets()
        parts_rows = dict(self._parts_rows)
        for eid in touched if same else ():
            p = new._element_parts(new._els[eid])
            K.extend(p.K)
            M.extend(p.M)
            C.extend(p.C)
            old = self._parts_rows.get(eid, [])
            if len(old) != len(p.rows) or any(
                    not (np.array_equal(c0, c1) and np.array_equal(v0, v1))
                    for (c0, v0), (c1, v1) in zip(old, p.rows)):
                same = False
                break
        if not same:
            if extra is not None:
                raise ValueError("with_elements: extra matrices need an unchanged "
                                 "constraint elimination")
            return GlobalModel(new.system, self.beam_elements, verbose=self.verbose)
        new._parts_rows = parts_rows
        n = self.n_full
        for k, T in enumerate((K, M, C)):
            T.add_coo(fixed[k])
            if extra is not None:
                T.add_coo(extra[k])
        new._Kp, new._Mp = K.csr(n), M.csr(n)
        new._C_store = C                          # damping assembled on demand
        new._extra = extra is not None
        new._condense()
        return new

    # ------------------------------------------------------------------ matrices
    def _dense_of(self, name):
        d = self.__dict__.setdefault("_dense", {})
        if name not in d:
            d[name] = getattr(self, name).toarray()
        return d[name]

    K_sparse = property(lambda self: self._K_r, doc="Reduced stiffness, sparse (n, n).")
    M_sparse = property(lambda self: self._M_r, doc="Reduced mass, sparse (n, n).")
    C_sparse = property(lambda self: self._C_r, doc="Reduced damping, sparse (n, n).")
    K = property(lambda self: self._dense_of("K_sparse"), doc="Reduced stiffness (n, n).")
    M = property(lambda self: self._dense_of("M_sparse"), doc="Reduced mass (n, n).")
    C = property(lambda self: self._dense_of("C_sparse"), doc="Reduced damping (n, n).")

    def _global(self, X):
        return X if self._B is None else sp.csr_array(self._B @ X @ self._B.T)

    K_full_sparse = property(lambda self: self._global(self._Kp))
    M_full_sparse = property(lambda self: self._global(self._Mp))
    C_full_sparse = property(lambda self: self._global(self._Cp))
    K_full = property(lambda self: self._dense_of("K_full_sparse"))
    M_full = property(lambda self: self._dense_of("M_full_sparse"))
    C_full = property(lambda self: self._dense_of("C_full_sparse"))

    @property
    def basis(self):
        """``reduced_to_full`` as a sparse matrix, shape (n_full, n)."""
        return self._basis_p if self._B is None else sp.csr_array(self._B @ self._basis_p)

    @property
    def basis_internal(self):
        """Internal coordinates from reduced ones: ``x' = basis_internal @ q``."""
        return self._basis_p

    reduced_to_full = property(lambda self: self._dense_of("basis"))

    @property
    def full_to_reduced(self) -> np.ndarray:
        left = self._left_p if self._B is None else self._left_p @ self._B.T
        return sp.csr_array(left).toarray()

    @property
    def constraints(self) -> np.ndarray:
        A = self._A if self._B is None else self._A @ self._B.T
        return sp.csr_array(A).toarray()

    def internal_to_full(self, Xp):
        """Internal coordinates ``x'`` (shape (n_full, ...)) -> full DOFs ``x``."""
        return Xp if self._B is None else self._B @ Xp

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
        cols, Pb = self._body_point(self._body(body_id), at)
        P[:, cols] = Pb
        return P

    # ------------------------------------------------------------------ eigen
    @property
    def grounded(self) -> bool:
        """True if a hinge joins the model to the ground (no rigid-body modes)."""
        return self._grounded

    def _lam_band(self, fmin_hz, fmax_hz):
        return (TWO_PI * max(fmin_hz, 0.0)) ** 2, (TWO_PI * fmax_hz) ** 2

    def modes(self, fmax_hz, fmin_hz=0.0) -> GlobalModes:
        """Eigenpairs with ``fmin_hz <= f <= fmax_hz`` (values refined, see module doc).

        Dense for up to :data:`mstmm.pencil.DENSE_MAX` reduced DOFs, else shift-invert
        Lanczos with Sturm counts.
        """
        lam, X, first = self._pencil.band(*self._lam_band(fmin_hz, fmax_hz), vectors=True)
        f = np.sqrt(np.clip(lam, 0.0, None)) / TWO_PI
        keep = np.flatnonzero((f >= fmin_hz) & (f <= fmax_hz))
        Xq = X[:, keep]
        return GlobalModes(f[keep], self.internal_to_full(self._basis_p @ Xq), Xq,
                           first + keep)

    def lowest(self, k) -> GlobalModes:
        """The ``k`` lowest eigenpairs (rigid-body modes, exactly 0, included)."""
        lam, X = self._pencil.lowest(k)
        f = np.sqrt(np.clip(lam, 0.0, None)) / TWO_PI
        return GlobalModes(f, self.internal_to_full(self._basis_p @ X), X,
                           np.arange(lam.size))

    def eig(self):
        """Undamped natural frequencies and mass-normalised modes (dense, all of them).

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
        lam, X = self._pencil.spectrum(True)
        f = np.sqrt(np.clip(lam, 0.0, None)) / TWO_PI
        return f, self.internal_to_full(self._basis_p @ X)

    @property
    def modes_reduced(self) -> np.ndarray:
        """Mass-normalised modes in reduced coordinates, shape (n, n)."""
        return self._pencil.spectrum(True)[1].copy()

    def frequencies_hz(self, fmax_hz=None, fmin_hz=0.0) -> np.ndarray:
        """Natural frequencies [Hz] in ``[fmin_hz, fmax_hz]`` (zeros excluded if fmin > 0).

        Values only: with ``fmax_hz`` a band solve (dense up to
        :data:`mstmm.pencil.DENSE_MAX` reduced DOFs, shift-invert Lanczos beyond),
        without it the whole spectrum (dense).
        """
        if fmax_hz is None:
            lam = self._pencil.spectrum(False)[0]
        else:
            lam = self._pencil.band(*self._lam_band(fmin_hz, fmax_hz), vectors=False)[0]
        f = np.sqrt(np.clip(lam, 0.0, None)) / TWO_PI
        keep = f >= fmin_hz
        if fmax_hz is not None:
            keep &= f <= fmax_hz
        return f[keep]

    def frequencies_estimate_hz(self, fmax_hz, fmin_hz=0.0) -> np.ndarray:
        """:meth:`frequencies_hz` without its refinement: values only, one Jacobi-scaled
        dense ``eigh`` of the inverse form ``M x = mu (K + s M) x`` (relative round-off
        about ``eps lam / lam_min``: 2e-11 on the 20-body benchmark's band, 8e-10 on the
        UFCMT's, far below a beam mesh's discretisation error).  Models above
        :data:`mstmm.pencil.DENSE_MAX` reduced DOFs get :meth:`frequencies_hz`."""
        if self.n > pencil.DENSE_MAX or self.n == 0:
            return self.frequencies_hz(fmax_hz, fmin_hz)
        pen = self._pencil
        s = pen.shift()
        lam = pen.dense_inverse(mu_range=(1.0 / ((TWO_PI * fmax_hz) ** 2 + s), np.inf),
                                vectors=False)[0]
        f = np.sqrt(np.clip(np.sort(lam), 0.0, None)) / TWO_PI
        return f[(f >= fmin_hz) & (f <= fmax_hz)]

    def count(self, fmin_hz, fmax_hz) -> int:
        """Number of natural frequencies with ``fmin_hz < f <= fmax_hz``.

        For large models a Sturm count (inertia of ``K - lambda M``), no eigen solve.
        """
        if self.n > pencil.DENSE_MAX:
            lo, hi = self._lam_band(fmin_hz, fmax_hz)
            scale = self._pencil.scale()
            below_hi = pencil.shifted_factor(self._K_r, self._M_r, hi, scale).negative
            if fmin_hz <= 0.0:
                # rigid-body modes sit at 0 = fmin: not counted
                return below_hi - (0 if self.grounded else 6)
            return below_hi - pencil.shifted_factor(self._K_r, self._M_r, lo, scale).negative
        f = self.frequencies_hz(fmax_hz, fmin_hz)
        return int(np.count_nonzero((f > fmin_hz) & (f <= fmax_hz)))


def global_frequencies(system, fmax_hz=None, fmin_hz=0.0, beam_elements=20) -> np.ndarray:
    """Natural frequencies [Hz] of ``system`` from the global formulation.

    See :meth:`GlobalModel.frequencies_hz`.
    """
    return GlobalModel(system, beam_elements).frequencies_hz(fmax_hz, fmin_hz)
