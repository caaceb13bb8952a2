"""An exudyn 1.13 rigid-flexible multibody model generated from a parsed mstmm model file.

The generator reads the *elements* of a :class:`mstmm.System` (the model file), never the
project's own global M/K formulation (:mod:`mstmm.global_form`), so that exudyn is an
independent oracle of the same physics:

* every rigid body and lumped mass becomes an exudyn rigid body (node at its centre of
  mass, ``NodeRigidBodyRxyz``, identity reference rotation, its mass and full inertia
  tensor); a massless flake becomes a massless rigid body held by its rigid hinges;
* every elastic hinge becomes a 6-DOF rigid-body spring-damper made by
  ``mbs.CreateRigidBodySpringDamper`` (intrinsic formulation) in the hinge frame
  (``rotationMatrixJoint``), with both ends at the hinge point (the spring is unloaded
  in the reference configuration; a beam end is its end node) and the hinge's dampers;
  the directions a hinge holds rigidly (``inf``) become an ``ObjectJointGeneric`` with
  those axes constrained, on rigid markers in the same frame;
* every beam becomes ``N`` ``ObjectBeamGeometricallyExact`` elements on Rxyz nodes in the
  beam frame, with a ``BeamSection`` of EA, GA, GJ, EI_y, EI_z, mass and rotary inertia
  per length (see :class:`ExudynSettings` for the shear and rotary-inertia factors that
  make exudyn's shear-deformable beam the Euler-Bernoulli beam of the model file);
* grounded hinges join a fixed ``ObjectGround``.

Rotation parameters: exudyn 1.13 linearises Lie-group (rotation-vector) nodes wrongly, so
only Rxyz (Tait-Bryan) nodes are used.  At the zero reference angles of the rigid bodies
the angle increments are the small rotations of the mstmm state vector.  A beam whose
frame is near the Rxyz singularity (local z along global x) cannot be built on Rxyz
nodes; :func:`exudyn_view` then gives the model turned rigidly so that no beam is, and
the callers (``crosscheck.modal.exudyn_modes``, the time runs) map the results back.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from mstmm.elements import GROUND, Beam, Hinge, RigidBody

__all__ = ["ExudynSettings", "ExudynModel", "build_exudyn_model", "exudyn_version",
           "simulation_settings", "signed_epsilons", "exudyn_view"]

#: a beam frame counts as singular for Rxyz nodes when |sin(beta)| = |R[0, 2]| exceeds it
RXYZ_LIMIT = 0.99


def _rxyz_singular(R) -> bool:
    return abs(float(np.asarray(R)[0, 2])) > RXYZ_LIMIT


def exudyn_view(system):
    """``(view, Q)``: the system as exudyn is given it and the rotation from the model's
    global frame to exudyn's.  ``Q`` is the identity unless a beam's frame is at the
    Rxyz singularity (its local z along global x); then ``view`` is the model turned by
    the first of a few fixed rotations ``Q`` (about the origin, ``mstmm.transform``)
    that leaves every beam regular.  The physics is the same (a rigid turn; checked by
    the turned variants of every model): frequencies are unchanged, a point ``p`` of
    the model is ``Q p`` in the view, a displacement ``u`` there is ``Q^T u`` here, and
    a scalar output along a turned direction is the same number."""
    from mstmm.transform import rotated, rotation_matrix
    if not any(_rxyz_singular(b.frame) for b in system.bodies if isinstance(b, Beam)):
        return system, np.eye(3)
    for axis, angle in (((0.0, 0.0, 1.0), np.pi / 4), ((1.0, 0.0, 0.0), np.pi / 4),
                        ((1.0, 2.0, 3.0), 0.7), ((3.0, -1.0, 2.0), 1.1)):
        Q = rotation_matrix(axis, angle)
        if not any(_rxyz_singular(Q @ b.frame) for b in system.bodies
                   if isinstance(b, Beam)):
            return rotated(system, Q, name=system.name), Q
    raise ValueError("no rigid turn leaves every beam off the Rxyz singularity")


def exudyn_version() -> str:
    import exudyn
    return str(exudyn.__version__)


@dataclass(frozen=True)
class ExudynSettings:
    """Settings of the generated exudyn model (recorded next to every comparison).

    Parameters
    ----------
    beam_elements : int
        Number of ``ObjectBeamGeometricallyExact`` elements per beam.
    shear_factor : float
        Shear stiffness ``GA`` of the beam section is ``shear_factor * G A``.  exudyn's
        element is shear deformable (Timoshenko); the model file's beam is
        Euler-Bernoulli (no shear strain), which is the limit ``shear_factor -> inf``.
        100 leaves a shear flexibility of 1.3 % of the bending flexibility of the
        UFCMT's short spindle shafts (L/d = 0.6; < 0.01 % for the 1 m example beams).
        Larger factors are not better: exudyn differentiates the element forces
        numerically, and with 1e3 the round-off of the stiff shear terms already moves
        the UFCMT's softest modes (7.5 Hz) by 0.14 % at 32 elements per beam and by 5 %
        at 128 (measured; docs/crosscheck.md).
    rotary_factor : float
        Rotary inertia of bending per length is ``rotary_factor * rho I``.  The model
        file's beam has no rotary inertia of bending (Euler-Bernoulli, as
        ``mstmm.global_form.beam_element_matrices``); exudyn needs a positive one for a
        regular mass matrix, so a small factor is used (it only creates
        section-rotation modes far above the band).
    flake_mass : float  [kg]
        Mass given to a massless flake (0: massless; it is then held by its rigid
        hinges through the constraint projection).
    damping : {"model", "none", "rayleigh"}
        ``"model"``: the hinges' own dampers; ``"none"``; ``"rayleigh"``: no element
        damping; call :meth:`ExudynModel.add_rayleigh_damping` after assembly for
        ``D = beta K`` of the whole structure.
    beta : float  [s]
        Stiffness-proportional damping coefficient for ``damping="rayleigh"``.
    relative_epsilon : float
        exudyn builds the stiffness matrix by numerical differentiation of the forces of
        the spring-dampers (the beams' stiffness is analytic), with the step ``relative_epsilon *
        max(minimumCoordinateSize = 0.01, |q|)``.  exudyn's default 1e-7 is too small for
        a model whose frames are turned away from the global axes: on the UFCMT turned by
        0.7 rad the round-off of the stiff hinges moved the soft modes by 0.23 % (3.2 % at
        1e-8), while 1e-4 moves them by 1.3 % by truncation (forward differences;
        measured, docs/crosscheck.md).  1e-4 with central differences (the mean of the
        two stiffness matrices) keeps the turned model within 8e-6 of the unturned one at
        4 elements per beam and 3.5e-5 at 16 (at 64, 3e-4: round-off of the many short
        elements, at every step from 1e-5 to 1e-3).
    central_differences : bool
        The stiffness matrix is the mean of the Jacobians with ``+relative_epsilon`` and
        with ``-relative_epsilon`` (a backward difference): a central difference, whose
        error is second-order in the step (:meth:`ExudynModel.matrices`, used by the
        eigen solution and the Rayleigh damping).  Averaging the two solutions'
        eigenvalues instead (done until review) is not: it cancels only the
        first-order eigenvalue change, and for repeated modes not even that.
    """

    beam_elements: int = 8
    shear_factor: float = 1e2
    rotary_factor: float = 1e-2
    flake_mass: float = 0.0
    damping: str = "model"
    beta: float = 0.0
    relative_epsilon: float = 1e-4
    central_differences: bool = True

    def __post_init__(self):
        if int(self.beam_elements) != self.beam_elements or self.beam_elements < 1:
            raise ValueError(f"beam_elements must be an integer >= 1, got {self.beam_elements}")
        for name in ("shear_factor", "rotary_factor"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.flake_mass < 0:
            raise ValueError(f"flake_mass must be >= 0, got {self.flake_mass}")
        if self.damping not in ("model", "none", "rayleigh"):
            raise ValueError(f"damping must be 'model', 'none' or 'rayleigh', got "
                             f"{self.damping!r}")
        if self.beta < 0:
            raise ValueError(f"beta must be >= 0, got {self.beta}")
        if not (np.isfinite(self.relative_epsilon) and 0 < self.relative_epsilon < 1e-2):
            raise ValueError(f"relative_epsilon must be in (0, 1e-2), got "
                             f"{self.relative_epsilon}")

    @property
    def epsilons(self) -> tuple:
        """The signed relative steps of the differentiations to run (and average)."""
        e = float(self.relative_epsilon)
        return (e, -e) if self.central_differences else (e,)


def simulation_settings(relative_epsilon: float):
    """exudyn SimulationSettings for a Jacobian or an eigen solve: quiet, no solution
    file, and the numerical differentiation step ``relative_epsilon`` (may be negative:
    a backward difference, see :func:`signed_epsilons`)."""
    import exudyn as exu
    sim = exu.SimulationSettings()
    sim.staticSolver.verboseMode = 0
    # no solution/coordinatesSolution.txt in the user's working directory
    sim.solution.file.write = False
    sim.linearSolver.ignoreSingularJacobian = True
    with signed_epsilons():
        sim.staticSolver.newton.numericalDifferentiation.relativeEpsilon = \
            float(relative_epsilon)
    return sim


class signed_epsilons:
    """Context in which exudyn accepts a negative ``relativeEpsilon`` (a backward
    difference): exudyn's parameter range check refuses it, its differentiation does
    not need it positive (``q + eps max(c, |q|)``, divided by the same signed step)."""

    def __enter__(self):
        import exudyn as exu
        self._old = exu.special.exceptions.parameterRangeChecks
        exu.special.exceptions.parameterRangeChecks = False
        return self

    def __exit__(self, *exc):
        import exudyn as exu
        exu.special.exceptions.parameterRangeChecks = self._old
        return False


@dataclass
class ExudynModel:
    """The assembled exudyn system and the maps from model elements to its coordinates.

    Attributes
    ----------
    SC, mbs : exudyn SystemContainer and MainSystem (assembled).
    system : mstmm.System the model was generated from.
    settings : ExudynSettings
    body_items : dict element id -> exudyn ObjectIndex (rigid bodies, flakes)
    body_nodes : dict element id -> exudyn NodeIndex (rigid bodies, flakes)
    beam_nodes : dict beam id -> list of (s [m], NodeIndex) along the beam axis
    n_ode2, n_ae : int
        ODE2 coordinates and algebraic equations.
    build_s : float  [s]
        Wall time of generation and assembly.
    """

    SC: object
    mbs: object
    system: object
    settings: ExudynSettings
    body_items: dict = field(default_factory=dict)
    body_nodes: dict = field(default_factory=dict)
    beam_nodes: dict = field(default_factory=dict)
    ground: object = None
    n_ode2: int = 0
    n_ae: int = 0
    build_s: float = 0.0

    # ---------------------------------------------------------------- coordinates
    def node_dofs(self, node) -> np.ndarray:
        """ODE2 indices of a rigid node: ``[x, y, z, ax, ay, az]`` (Rxyz angles)."""
        i0 = self.mbs.GetNodeODE2Index(node)
        return np.arange(i0, i0 + 6)

    def point_rows(self, body: int, at, kind: str = "translation") -> np.ndarray:
        """Linear map, shape (3, n_ode2), from ODE2 coordinates to the displacement
        (``kind="translation"``, [m]) or the small rotation (``"rotation"``, [rad]) of the
        material point ``at`` [m] of ``body`` (small motion about the reference)."""
        from exudyn.rigidBodyUtilities import RotXYZ2G
        el = self.system.element(body)
        at = np.asarray(at, dtype=float)
        T = np.zeros((3, self.n_ode2))
        if isinstance(el, RigidBody):
            d = self.node_dofs(self.body_nodes[body])
            if kind == "rotation":
                # small rotations = Rxyz angle increments at zero reference angles
                T[:, d[3:]] = np.eye(3)
                return T
            T[:, d[:3]] = np.eye(3)
            T[:, d[3:]] = -_skew(at - el.cm)          # r_P = r - l~ theta
            return T
        if isinstance(el, Beam):
            s = float((at - el.start) @ el.frame[:, 0])
            nodes = self.beam_nodes[body]
            ss = np.array([n[0] for n in nodes])
            k = int(np.clip(np.searchsorted(ss, s) - 1, 0, len(ss) - 2))
            w = (s - ss[k]) / (ss[k + 1] - ss[k])
            for node, wk in ((nodes[k][1], 1 - w), (nodes[k + 1][1], w)):
                d = self.node_dofs(node)
                if kind == "rotation":
                    ref = self.mbs.GetNodeParameter(node, "referenceCoordinates")[3:6]
                    T[:, d[3:]] += wk * RotXYZ2G(ref)     # omega = G(angles) d(angles)
                else:
                    T[:, d[:3]] += wk * np.eye(3)
            return T
        raise ValueError(f"element {body} is a hinge; points lie on bodies")

    def matrices(self):
        """exudyn's mass matrix ``M``, tangent stiffness ``K = -d(f)/dq`` of the ODE2
        coordinates at the reference and constraint Jacobian ``C`` (shape (n_ode2,
        n_ae), None without constraints), from exudyn's static solver as
        ``ComputeODE2Eigenvalues`` gets them.  ``K`` is the mean of the Jacobians at the
        steps of :attr:`ExudynSettings.epsilons` (central: forward and backward
        difference; their mean is a central difference, second-order in the step)."""
        import exudyn as exu
        Ks, M, C = [], None, None
        for eps in self.settings.epsilons:
            sim = simulation_settings(eps)
            solver = exu.MainSolverStatic()
            with signed_epsilons():
                solver.InitializeSolver(self.mbs, sim)
                n = solver.GetODE2size()
                nae = solver.GetAEsize()
                if M is None:
                    solver.ComputeMassMatrix(self.mbs)
                    M = np.array(solver.GetSystemMassMatrix())
                solver.ComputeJacobianODE2RHS(self.mbs, scalarFactor_ODE2=-1,
                                              scalarFactor_ODE2_t=0, scalarFactor_ODE1=0)
                if nae and C is None:
                    solver.ComputeJacobianAE(self.mbs, scalarFactor_ODE2=1.0,
                                             scalarFactor_ODE2_t=0.0, scalarFactor_ODE1=0.0,
                                             velocityLevel=False)
                J = np.array(solver.GetSystemJacobian())
                if nae and C is None:
                    C = J[:n, n:]
                Ks.append(J[:n, :n])
                solver.FinalizeSolver(self.mbs, sim)
        return M, sum(Ks) / len(Ks), C

    def stiffness_matrix(self) -> np.ndarray:
        """exudyn's own tangent stiffness of the ODE2 coordinates at the reference
        (:meth:`matrices`)."""
        return self.matrices()[1]

    def eigen(self, singular_values_tolerance: float = 1e-12):
        """Undamped eigenvalues ``omega^2`` (absolute values, ascending) and eigenvectors
        (columns, ODE2 coordinates) of :meth:`matrices`, by the linear algebra of exudyn
        1.13's ``ComputeODE2Eigenvalues``: the constraints projected out on the null
        space of ``C^T`` from an SVD (singular values above the tolerance count), then
        ``scipy.linalg.eigh(K, M)``.  With forward differences this is exudyn's own
        solution (tested); with central ones it is that solution of the central-difference
        stiffness: one solve, so frequencies and shapes belong together."""
        from scipy.linalg import eigh, svd
        M, K, C = self.matrices()
        if C is None or C.size == 0:
            ev, vec = eigh(K, M)
        else:
            U, D, _ = svd(C)
            nnz = int((np.abs(D) > singular_values_tolerance).sum())
            N = U[:, nnz:].T
            ev, red = eigh(N @ K @ N.T, N @ M @ N.T)
            vec = N.T @ red
        order = np.argsort(np.abs(ev))
        return np.abs(ev)[order], vec[:, order]

    def add_rayleigh_damping(self, beta: float, base_acceleration=None) -> None:
        """Stiffness-proportional damping ``D = beta K`` of the whole structure, with
        ``K`` exudyn's own stiffness matrix, as one ``ObjectGenericODE2`` over every
        node (the model must be assembled; it is assembled again).

        Not through the elements: ``ObjectBeamGeometricallyExact`` in exudyn 1.13
        ignores ``BeamSection.dampingMatrix`` (the complex eigenvalues of a damped
        cantilever have zero real parts; measured, docs/crosscheck.md), so a beam's
        damping has to be added at system level.

        Parameters
        ----------
        beta : float  [s]
        base_acceleration : (direction, signal), optional
            Ground acceleration ``a_g(t) d`` in relative coordinates (the ground held
            still): every mass carries ``-m a_g(t) d``, a rigid body at its centre of
            mass (its node), a beam its consistent nodal shares of a uniform body force
            on linear elements (half an element's mass at each of its nodes).  Applied
            as the object's force vector, one Python call per residual evaluation
            instead of one load user function per body and beam node.
            ``direction`` shape (3,) [-]; ``signal(t)`` [m/s^2].
        """
        import exudyn.itemInterface as eii
        K = self.stiffness_matrix()
        K = 0.5 * (K + K.T)
        nodes = sorted(list(self.body_nodes.values()) +
                       [nd for ns in self.beam_nodes.values() for _, nd in ns],
                       key=lambda nd: self.mbs.GetNodeODE2Index(nd))
        idx = np.concatenate([self.node_dofs(nd) for nd in nodes])
        D = beta * K[np.ix_(idx, idx)]
        Z = np.zeros_like(D)
        kw = {}
        if base_acceleration is not None:
            d, signal = base_acceleration
            d = np.asarray(d, float)
            mass = {}
            for eid, nd in self.body_nodes.items():
                mass[nd] = mass.get(nd, 0.0) + float(self.system.element(eid).mass)
            for bid, ns in self.beam_nodes.items():
                b = self.system.element(bid)
                for k, (_, nd) in enumerate(ns):
                    share = (0.5 if k in (0, len(ns) - 1) else 1.0) * b.mass / (len(ns) - 1)
                    mass[nd] = mass.get(nd, 0.0) + share
            P = np.zeros(idx.size)
            for j, nd in enumerate(nodes):
                P[6 * j:6 * j + 3] = -mass.get(nd, 0.0) * d     # node = centre of mass

            def force(mbs, t, itemNumber, q, q_t):
                return signal(t) * P
            kw["forceUserFunction"] = force
        self.mbs.AddObject(eii.ObjectGenericODE2(nodeNumbers=nodes, massMatrix=Z,
                                                 stiffnessMatrix=Z, dampingMatrix=D, **kw))
        self.mbs.Assemble()

    def named_point_rows(self, name: str) -> np.ndarray:
        p = self.system.point(name)
        return self.point_rows(p.body, p.at)


def _skew(v):
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _hinge_damping(h: Hinge, settings: ExudynSettings):
    if settings.damping == "none":
        return np.zeros(3), np.zeros(3)
    if settings.damping == "rayleigh":
        return np.zeros(3), np.zeros(3)        # see ExudynModel.add_rayleigh_damping
    return np.asarray(h.c, float), np.asarray(h.cr, float)


def build_exudyn_model(system, settings: Optional[ExudynSettings] = None, *,
                       assemble: bool = True) -> ExudynModel:
    """Generate and assemble the exudyn model of ``system`` (see the module docstring).

    Parameters
    ----------
    system : mstmm.System
        A parsed model file (``mstmm.modelfile.load_model``).
    settings : ExudynSettings, optional
    assemble : bool
        ``False`` leaves the system unassembled (to add loads and sensors first; call
        ``model.mbs.Assemble()`` then).

    Returns
    -------
    ExudynModel
    """
    import exudyn as exu
    import exudyn.itemInterface as eii
    from exudyn.rigidBodyUtilities import RotationMatrix2RotXYZ

    settings = settings or ExudynSettings()
    t0 = time.perf_counter()
    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    model = ExudynModel(SC, mbs, system, settings)
    model.ground = mbs.AddObject(eii.ObjectGround(referencePosition=[0.0, 0.0, 0.0]))

    for el in system.bodies:
        if isinstance(el, RigidBody):
            m = el.mass
            J = np.array(el.inertia, dtype=float)
            if el.kind == "flake":
                m = settings.flake_mass
                J = np.eye(3) * settings.flake_mass * 1e-4
            elif el.kind == "lumped_mass":
                # a point mass has no rotational inertia; exudyn needs a regular one
                floor = 1e-9 * m * system.length_scale ** 2
                J = J + floor * np.eye(3)
            node = mbs.AddNode(eii.NodeRigidBodyRxyz(
                referenceCoordinates=list(el.cm) + [0.0, 0.0, 0.0]))
            obj = mbs.AddObject(eii.ObjectRigidBody(
                mass=float(m), inertia=[J[0, 0], J[1, 1], J[2, 2], J[1, 2], J[0, 2], J[0, 1]],
                centerOfMass=[0.0, 0.0, 0.0], nodeNumber=node))
            model.body_items[el.id] = obj
            model.body_nodes[el.id] = node
        elif isinstance(el, Beam):
            _add_beam(model, el, exu, eii, RotationMatrix2RotXYZ)

    for h in system.hinges:
        _add_hinge(model, h, eii)

    if assemble:
        mbs.Assemble()
        model.n_ode2 = mbs.systemData.ODE2Size()
        model.n_ae = mbs.systemData.AEsize()
    model.build_s = time.perf_counter() - t0
    return model


def _add_beam(model: ExudynModel, b: Beam, exu, eii, rot2xyz):
    s = model.settings
    R = np.array(b.frame, dtype=float)
    if _rxyz_singular(R):
        raise ValueError(f"beam {b.id}: its local z axis lies along global x, the "
                         "singular orientation of Rxyz nodes; build the model of "
                         "exudyn_view(system) instead")
    angles = list(rot2xyz(R))
    L = b.length
    n = int(s.beam_elements)
    sec = exu.BeamSection()
    K = np.diag([b.E * b.A, s.shear_factor * b.G * b.A, s.shear_factor * b.G * b.A,
                 b.G * b.J, b.E * b.Iy, b.E * b.Iz])
    sec.stiffnessMatrix = K
    sec.massPerLength = b.rho * b.A
    rho = b.rho if b.rho > 0 else 1e-9
    sec.inertia = np.diag([rho * b.Ip, s.rotary_factor * rho * b.Iy,
                           s.rotary_factor * rho * b.Iz])
    nodes = []
    for k in range(n + 1):
        sk = L * k / n
        p = b.start + sk * R[:, 0]
        node = model.mbs.AddNode(eii.NodeRigidBodyRxyz(
            referenceCoordinates=list(p) + angles))
        nodes.append((sk, node))
    for k in range(n):
        model.mbs.AddObject(eii.ObjectBeamGeometricallyExact(
            nodeNumbers=[nodes[k][1], nodes[k + 1][1]], length=L / n, sectionData=sec))
    model.beam_nodes[b.id] = nodes


def _item_at(model: ExudynModel, end, at):
    """(item, local position) of one end of a hinge for the exudyn Create* helpers."""
    if end == GROUND:
        return model.ground, list(np.asarray(at, float))
    el = model.system.element(end)
    if isinstance(el, RigidBody):
        return model.body_items[end], list(np.asarray(at, float) - el.cm)
    nodes = model.beam_nodes[end]
    which = model.system._beam_end(el, at)
    node = nodes[0][1] if which == "start" else nodes[-1][1]
    return node, [0.0, 0.0, 0.0]


def _rigid_marker(model, end, at, R, eii):
    """A rigid marker at the hinge point ``at`` of one end (body, beam-end node, ground),
    turned into the hinge frame ``R``: ``(marker, rotation left for the connector)``.

    A body or ground marker carries the joint rotation in its ``localHT``; a node
    marker (beam end) cannot, so its connector gets ``rotationMarker`` = beam frame^T R.
    """
    import exudyn as exu
    item, local = _item_at(model, end, at)
    mbs = model.mbs
    if end != GROUND and isinstance(model.system.element(end), Beam):
        rot = np.array(model.system.element(end).frame).T @ R
        return mbs.AddMarker(eii.MarkerNodeRigid(nodeNumber=item)), rot
    # bodies and ground have the identity reference rotation
    return mbs.AddMarker(eii.MarkerBodyRigid(bodyNumber=item,
                                             localHT=exu.HT(R, local))), None


def _add_hinge(model: ExudynModel, h: Hinge, eii):
    """The elastic directions through ``mbs.CreateRigidBodySpringDamper`` in the hinge
    frame (``rotationMatrixJoint`` = the hinge frame, ``useGlobalFrame``: the bodies and
    the ground have the identity reference rotation, a beam-end node its beam frame,
    which the helper accounts for), both ends at the hinge point; the rigid directions
    through an ``ObjectJointGeneric`` on markers in the same frame."""
    mbs = model.mbs
    R = np.array(h.frame, dtype=float)
    a, b = h.between
    rigid = np.concatenate([np.isinf(h.k), np.isinf(h.kr)])
    k6 = np.where(rigid, 0.0, np.concatenate([h.k, h.kr]))
    c, cr = _hinge_damping(h, model.settings)
    c6 = np.where(rigid, 0.0, np.concatenate([c, cr]))
    if (~rigid).any():
        (i0, p0), (i1, p1) = _item_at(model, a, h.at), _item_at(model, b, h.at)
        mbs.CreateRigidBodySpringDamper(
            itemNumbers=[i0, i1], localPosition0=p0, localPosition1=p1,
            stiffness=np.diag(k6), damping=np.diag(c6), rotationMatrixJoint=R,
            useGlobalFrame=True, useIntrinsicFormulation=True, show=False)
    if rigid.any():
        m0, rot0 = _rigid_marker(model, a, h.at, R, eii)
        m1, rot1 = _rigid_marker(model, b, h.at, R, eii)
        rot = {}
        if rot0 is not None:
            rot["rotationMarker0"] = rot0
        if rot1 is not None:
            rot["rotationMarker1"] = rot1
        mbs.AddObject(eii.ObjectJointGeneric(
            markerNumbers=[m0, m1], constrainedAxes=[int(x) for x in rigid], **rot))
