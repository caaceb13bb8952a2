"""Element definitions: rigid bodies (incl. lumped masses and massless flakes), beams, hinges.

Elements are immutable and validated once, on construction.  Invalid input raises
:class:`ModelError` (a ``ValueError``) that names the element id and the field.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

STATE_LABELS = ("X", "Y", "Z", "Theta_x", "Theta_y", "Theta_z",
                "M_x", "M_y", "M_z", "Q_x", "Q_y", "Q_z")

#: Name used for the ground (infinite rigid body 0) in hinge connections.
GROUND = "ground"

RIGID_KINDS = ("rigid", "lumped_mass", "flake")


def plain(value):
    """``value`` for a message: numpy scalars and arrays as Python numbers and lists.

    numpy 2 writes a scalar's repr as ``np.float64(1.5)``, and lists show their items'
    reprs, so ``f"{list(arr)}"`` reads ``[np.float64(1.5), ...]``; ``plain`` gives
    ``[1.5, ...]``.
    """
    if isinstance(value, (np.ndarray, np.generic)):
        return value.tolist()
    if type(value) in (list, tuple):
        return type(value)(plain(v) for v in value)
    return value


class ModelError(ValueError):
    """Invalid model input.  ``str()`` names the source file, element id and field."""

    def __init__(self, message: str, *, element=None, field: Optional[str] = None,
                 source: Optional[str] = None):
        self.element = element
        self.field = field
        self.source = source
        self.detail = message
        super().__init__(self._compose())

    def _compose(self) -> str:
        where = []
        if self.source:
            where.append(str(self.source))
        if self.element is not None:
            where.append(f"element {self.element}")
        if self.field:
            where.append(f"field '{self.field}'")
        return (": ".join([", ".join(where), self.detail]) if where else self.detail)

    def with_source(self, source: str) -> "ModelError":
        """Return a copy of this error that also names ``source`` (a file path)."""
        return ModelError(self.detail, element=self.element, field=self.field,
                          source=source)


def _vec(value, n, eid, name, *, allow_inf=False) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ModelError(f"must be a list of {n} numbers, got {plain(value)!r}",
                         element=eid, field=name) from None
    if arr.shape != (n,):
        raise ModelError(f"must have {n} entries, got {arr.size}", element=eid, field=name)
    bad = np.isnan(arr) if allow_inf else ~np.isfinite(arr)
    if bad.any():
        raise ModelError(f"must be finite numbers, got {arr.tolist()}", element=eid,
                         field=name)
    arr.setflags(write=False)
    return arr


def _scalar(value, eid, name, *, positive=True, allow_zero=False) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ModelError(f"must be a number, got {plain(value)!r}", element=eid,
                         field=name) from None
    if not np.isfinite(x):
        raise ModelError(f"must be finite, got {x}", element=eid, field=name)
    if positive:
        if allow_zero and x < 0:
            raise ModelError(f"must be >= 0, got {x}", element=eid, field=name)
        if not allow_zero and x <= 0:
            raise ModelError(f"must be > 0, got {x}", element=eid, field=name)
    return x


def check_rotation(value, eid, name) -> np.ndarray:
    """Validate a 3x3 proper rotation (orthonormal, det +1); columns = local axes."""
    try:
        R = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ModelError("must be a 3x3 matrix of numbers", element=eid, field=name) from None
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise ModelError(f"must be a finite 3x3 matrix, got shape {R.shape}",
                         element=eid, field=name)
    err = np.abs(R.T @ R - np.eye(3)).max()
    if err > 1e-9:
        raise ModelError(f"is not orthonormal (max |R^T R - I| = {err:.3g})",
                         element=eid, field=name)
    if np.linalg.det(R) < 0:
        raise ModelError("is a reflection (det = -1), not a proper rotation",
                         element=eid, field=name)
    R.setflags(write=False)
    return R


def skew(v) -> np.ndarray:
    """Skew-symmetric matrix ``v~`` with ``v~ @ w = v x w``; works on (..., 3) arrays."""
    v = np.asarray(v, dtype=float)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1] = -v[..., 2]
    S[..., 0, 2] = v[..., 1]
    S[..., 1, 0] = v[..., 2]
    S[..., 1, 2] = -v[..., 0]
    S[..., 2, 0] = -v[..., 1]
    S[..., 2, 1] = v[..., 0]
    return S


def _inertia(value, eid, name) -> np.ndarray:
    """Inertia as 3 principal values [Ixx, Iyy, Izz], 6 values [Ixx, Iyy, Izz, Ixy, Ixz, Iyz]
    (tensor components, i.e. I_xy = -int(x y dm)) or a full 3x3 matrix."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ModelError("must be numbers", element=eid, field=name) from None
    if arr.shape == (3,):
        J = np.diag(arr)
    elif arr.shape == (6,):
        xx, yy, zz, xy, xz, yz = arr
        J = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    elif arr.shape == (3, 3):
        J = arr
    else:
        raise ModelError(f"must have 3, 6 or 3x3 entries, got shape {arr.shape}",
                         element=eid, field=name)
    if not np.all(np.isfinite(J)):
        raise ModelError("must be finite", element=eid, field=name)
    if np.abs(J - J.T).max() > 1e-9 * max(1.0, np.abs(J).max()):
        raise ModelError("must be symmetric", element=eid, field=name)
    J.setflags(write=False)
    return J


#: relative slack of the realizability checks (round-off of written files)
REALIZABLE_RTOL = 1e-9


def _box(value, eid) -> np.ndarray:
    try:
        b = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ModelError(f"must be [[xmin, ymin, zmin], [xmax, ymax, zmax]], got "
                         f"{plain(value)!r}", element=eid, field="bounds") from None
    if b.shape != (2, 3):
        raise ModelError(f"must be [[xmin, ymin, zmin], [xmax, ymax, zmax]] (shape 2 x 3), "
                         f"got shape {b.shape}", element=eid, field="bounds")
    if not np.all(np.isfinite(b)):
        raise ModelError(f"must be finite numbers, got {b.tolist()}", element=eid,
                         field="bounds")
    if np.any(b[1] <= b[0]):
        axes = [a for a, lo, hi in zip("xyz", b[0], b[1]) if hi <= lo]
        raise ModelError(f"max must exceed min along {', '.join(axes)} (got "
                         f"{b.tolist()})", element=eid, field="bounds")
    b.setflags(write=False)
    return b


def realizability_margins(mass, cm, inertia, bounds) -> np.ndarray:
    """How far a rigid body is inside the set of bodies that fit in a box.

    Parameters
    ----------
    mass : float  [kg]
    cm : array_like, shape (3,)  [m]
    inertia : array_like, shape (3, 3)  [kg m^2]
        About the centre of mass, global axes.
    bounds : array_like, shape (2, 3)  [m]
        Axis-aligned box ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]``.

    Returns
    -------
    margins : ndarray, shape (6,)
        ``[p_x, p_y, p_z, v_x, v_y, v_z]``: ``p_i = min(c_i - min_i, max_i - c_i) /
        (max_i - min_i)`` (the centre of mass inside the box: ``p_i >= 0``) and
        ``v_i = 1 - S_ii / (m (max_i - c_i)(c_i - min_i))`` with the second moment about
        the centre of mass ``S_ii = tr(I)/2 - I_ii = int (x_i - c_i)^2 dm``; ``v_i >= 0``
        is necessary for a mass distribution inside the box (its variance along ``i`` is
        at most ``(max_i - c_i)(c_i - min_i)``, the Bhatia-Davis bound).  A massless body
        has ``v = 1``.  The body is realizable (in this test) when every margin is >= 0.

    References
    ----------
    R. Bhatia, C. Davis, "A better bound on the variance", Amer. Math. Monthly 107 (2000)
    353-357.
    """
    b = np.asarray(bounds, dtype=float)
    c = np.asarray(cm, dtype=float)
    J = np.asarray(inertia, dtype=float)
    span = b[1] - b[0]
    p = np.minimum(c - b[0], b[1] - c) / span
    S = 0.5 * np.trace(J) - np.diag(J)
    cap = float(mass) * np.maximum(b[1] - c, 0.0) * np.maximum(c - b[0], 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.where(cap > 0, 1.0 - S / np.where(cap > 0, cap, 1.0),
                     np.where(S <= 0, 1.0, -np.inf))
    if float(mass) == 0.0:
        v = np.ones(3)
    return np.concatenate([p, v])


def _check_realizable(body, eid):
    b, c = body.bounds, body.cm
    for i, a in enumerate("xyz"):
        tol = REALIZABLE_RTOL * (b[1, i] - b[0, i])
        if not (b[0, i] - tol <= c[i] <= b[1, i] + tol):
            raise ModelError(
                f"centre of mass {a} = {c[i]:.6g} m lies outside the body's bounds "
                f"{a} {b[0, i]:.6g}..{b[1, i]:.6g} m", element=eid, field="cm")
    if body.mass == 0.0:
        return
    J = body.inertia
    S = 0.5 * np.trace(J) - np.diag(J)
    for i, a in enumerate("xyz"):
        cap = body.mass * (b[1, i] - c[i]) * (c[i] - b[0, i])
        if S[i] > cap * (1 + REALIZABLE_RTOL) + 1e-15:
            rms, rmax = np.sqrt(max(S[i], 0) / body.mass), np.sqrt(max(cap, 0) / body.mass)
            raise ModelError(
                f"no mass distribution inside the bounds has this inertia: along {a} the "
                f"second moment about the centre of mass S_{a}{a} = tr(I)/2 - I_{a}{a} = "
                f"{S[i]:.6g} kg m^2 (rms spread {1e3 * rms:.4g} mm) exceeds "
                f"m (max - c)(c - min) = {cap:.6g} kg m^2 (at most {1e3 * rmax:.4g} mm "
                f"for the centre at {c[i]:.6g} m in {b[0, i]:.6g}..{b[1, i]:.6g} m)",
                element=eid, field="inertia")


@dataclass(frozen=True)
class RigidBody:
    """Spatial rigid body (also a lumped mass or a massless rigid flake).

    Parameters
    ----------
    id : int
        Element number (unique among all elements of a system).
    name : str
        Readable name.
    mass : float  [kg]
        Must be > 0, except for ``kind="flake"`` (massless rigid connector, mass 0).
    cm : array_like, shape (3,)  [m]
        Centre of mass (for a flake: its reference point).
    inertia : array_like  [kg m^2]
        Inertia tensor about the centre of mass in the global frame: 3 principal values,
        6 values ``[Ixx, Iyy, Izz, Ixy, Ixz, Iyz]`` or a 3x3 matrix.  Positive definite for
        ``kind="rigid"``, zero for ``"flake"``, positive semi-definite for ``"lumped_mass"``.
    kind : {"rigid", "lumped_mass", "flake"}
    note : str
        Where the numbers come from.
    bounds : array_like, shape (2, 3), optional  [m]
        Bounding geometry, an axis-aligned box in global coordinates
        ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]`` that contains all of the body's
        material.  When given, the body must be *realizable* in it (see
        :func:`realizability_margins`): the centre of mass lies inside the box and, in
        every global direction ``i``, the second moment about the centre of mass
        ``S_ii = tr(I)/2 - I_ii`` does not exceed ``m (max_i - c_i)(c_i - min_i)``, the
        largest variance any mass distribution inside the box can have.
    """

    id: int
    name: str = ""
    mass: float = 0.0
    cm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    inertia: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    kind: str = "rigid"
    note: str = ""
    bounds: Optional[np.ndarray] = None

    def __post_init__(self):
        eid = self.id
        if self.kind not in RIGID_KINDS:
            raise ModelError(f"must be one of {RIGID_KINDS}, got {self.kind!r}",
                             element=eid, field="kind")
        object.__setattr__(self, "cm", _vec(self.cm, 3, eid, "cm"))
        J = _inertia(self.inertia, eid, "inertia")
        object.__setattr__(self, "inertia", J)
        ev = np.linalg.eigvalsh(J)
        scale = max(1.0, np.abs(ev).max())
        if self.kind == "flake":
            m = _scalar(self.mass, eid, "mass", allow_zero=True)
            if m != 0.0:
                raise ModelError(f"a flake is massless; got {m}", element=eid, field="mass")
            if np.abs(J).max() != 0.0:
                raise ModelError("a flake has no inertia", element=eid, field="inertia")
        else:
            m = _scalar(self.mass, eid, "mass")
            if self.kind == "rigid" and ev.min() <= 1e-12 * scale:
                raise ModelError(f"is not positive definite (eigenvalues {ev.tolist()})",
                                 element=eid, field="inertia")
            if self.kind == "lumped_mass" and ev.min() < -1e-12 * scale:
                raise ModelError(f"has a negative eigenvalue ({ev.tolist()})",
                                 element=eid, field="inertia")
            if self.kind == "rigid":
                # triangle inequality of principal moments (a physical body)
                e = np.sort(ev)
                if e[0] + e[1] < e[2] * (1 - 1e-9):
                    raise ModelError(
                        f"principal moments {e.tolist()} violate the triangle inequality "
                        "I1 + I2 >= I3 of a real body", element=eid, field="inertia")
        object.__setattr__(self, "mass", m)
        if self.bounds is not None:
            object.__setattr__(self, "bounds", _box(self.bounds, eid))
            _check_realizable(self, eid)

    def realizability_margins(self) -> Optional[np.ndarray]:
        """Margins of :func:`realizability_margins`, or None without ``bounds``."""
        if self.bounds is None:
            return None
        return realizability_margins(self.mass, self.cm, self.inertia, self.bounds)

    @property
    def is_beam(self) -> bool:
        return False


@dataclass(frozen=True)
class Beam:
    """Spatial Euler-Bernoulli beam: axial, torsion and bending in two planes.

    Parameters
    ----------
    id, name, note : see :class:`RigidBody`.
    start, end : array_like, shape (3,)  [m]
        End points; the local x axis runs from ``start`` to ``end``.
    E, G : float  [Pa]
        Young's and shear modulus.
    rho : float  [kg/m^3]
        Density (0 allowed: a massless spring beam).
    A : float  [m^2]
        Cross-section area.
    Iy, Iz : float  [m^4]
        Second moments of area about the local y and z axes (bending in x-z and x-y).
    J : float  [m^4]
        Torsion constant (``GJ`` is the torsional stiffness).
    Ip : float or None  [m^4]
        Polar second moment used for torsional inertia ``rho*Ip``; default ``Iy + Iz``.
    y_axis : array_like, shape (3,), optional
        Direction of the local y axis (orthogonalised against x).  Default: the global
        axis least aligned with the beam.
    frame : array_like, shape (3, 3), optional
        Full local frame (columns x, y, z); must be a proper rotation whose first column
        is the beam axis.  Overrides ``y_axis``.
    """

    id: int
    name: str = ""
    start: np.ndarray = field(default_factory=lambda: np.zeros(3))
    end: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    E: float = 2.1e11
    G: float = 8.1e10
    rho: float = 7850.0
    A: float = 1e-4
    Iy: float = 1e-8
    Iz: float = 1e-8
    J: float = 2e-8
    Ip: Optional[float] = None
    y_axis: Optional[np.ndarray] = None
    frame: Optional[np.ndarray] = None
    note: str = ""

    def __post_init__(self):
        eid = self.id
        s = _vec(self.start, 3, eid, "start")
        e = _vec(self.end, 3, eid, "end")
        object.__setattr__(self, "start", s)
        object.__setattr__(self, "end", e)
        L = float(np.linalg.norm(e - s))
        if L <= 0:
            raise ModelError("start and end coincide (zero length)", element=eid, field="end")
        for name in ("E", "G", "A", "Iy", "Iz", "J"):
            object.__setattr__(self, name, _scalar(getattr(self, name), eid, name))
        object.__setattr__(self, "rho", _scalar(self.rho, eid, "rho", allow_zero=True))
        if self.Ip is None:
            object.__setattr__(self, "Ip", self.Iy + self.Iz)
        else:
            object.__setattr__(self, "Ip", _scalar(self.Ip, eid, "Ip", allow_zero=True))
        x = (e - s) / L
        if self.frame is not None:
            R = check_rotation(self.frame, eid, "frame")
            if abs(R[:, 0] @ x - 1.0) > 1e-9:
                raise ModelError("first column must be the beam axis (end - start)/|end - start|",
                                 element=eid, field="frame")
        else:
            if self.y_axis is not None:
                yh = _vec(self.y_axis, 3, eid, "y_axis")
            else:
                yh = np.eye(3)[int(np.argmin(np.abs(x)))]
            y = yh - (yh @ x) * x
            ny = np.linalg.norm(y)
            if ny < 1e-9 * max(1.0, np.linalg.norm(yh)):
                raise ModelError("is parallel to the beam axis", element=eid, field="y_axis")
            y = y / ny
            R = np.column_stack([x, y, np.cross(x, y)])
            R.setflags(write=False)
        object.__setattr__(self, "frame", R)

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.end - self.start))

    @property
    def mass(self) -> float:
        return self.rho * self.A * self.length

    @property
    def is_beam(self) -> bool:
        return True


@dataclass(frozen=True)
class Hinge:
    """Spatial elastic hinge (massless, zero length) joining two bodies or a body and ground.

    Parameters
    ----------
    id, name, note : see :class:`RigidBody`.
    between : tuple of (int or "ground", int or "ground")
        The two elements joined.  The order carries no meaning: the transfer direction is
        deduced from the topology.
    at : array_like, shape (3,)  [m]
        Location of the hinge.  On a beam it must be one of the beam's end points.
    k : array_like, shape (3,)  [N/m]
        Translational stiffnesses along the local axes; ``inf`` for a rigid direction.
    kr : array_like, shape (3,)  [N m/rad]
        Rotational stiffnesses about the local axes; ``inf`` for a rigid direction.
    c, cr : array_like, shape (3,)  [N s/m], [N m s/rad]
        Viscous dampings along / about the local axes (default 0).
    frame : array_like, shape (3, 3)
        Local frame (columns = local axes in global coordinates); a proper rotation.
    """

    id: int
    between: tuple = (GROUND, GROUND)
    name: str = ""
    at: np.ndarray = field(default_factory=lambda: np.zeros(3))
    k: np.ndarray = field(default_factory=lambda: np.full(3, np.inf))
    kr: np.ndarray = field(default_factory=lambda: np.full(3, np.inf))
    c: np.ndarray = field(default_factory=lambda: np.zeros(3))
    cr: np.ndarray = field(default_factory=lambda: np.zeros(3))
    frame: np.ndarray = field(default_factory=lambda: np.eye(3))
    note: str = ""

    def __post_init__(self):
        eid = self.id
        try:
            a, b = self.between
        except (TypeError, ValueError):
            raise ModelError("must name exactly two elements (or 'ground')",
                             element=eid, field="between") from None
        ends = []
        for v in (a, b):
            if isinstance(v, str) and v.lower() == GROUND:
                ends.append(GROUND)
            elif isinstance(v, (int, np.integer)) and not isinstance(v, bool):
                ends.append(int(v))
            else:
                raise ModelError("entries must be element ids or 'ground', "
                                 f"got {plain(v)!r}", element=eid, field="between")
        if ends[0] == ends[1]:
            raise ModelError(f"joins {ends[0]!r} to itself", element=eid, field="between")
        object.__setattr__(self, "between", tuple(ends))
        object.__setattr__(self, "at", _vec(self.at, 3, eid, "at"))
        for name in ("k", "kr"):
            v = _vec(getattr(self, name), 3, eid, name, allow_inf=True)
            if (v <= 0).any():
                raise ModelError(f"stiffnesses must be > 0 (inf for rigid), got {v.tolist()}",
                                 element=eid, field=name)
            object.__setattr__(self, name, v)
        for name in ("c", "cr"):
            v = _vec(getattr(self, name), 3, eid, name)
            if (v < 0).any():
                raise ModelError(f"dampings must be >= 0, got {v.tolist()}", element=eid,
                                 field=name)
            object.__setattr__(self, name, v)
        object.__setattr__(self, "frame", check_rotation(self.frame, eid, "frame"))

    def compliance_global(self, omega=None, stiffness_proportional=0.0):
        """Translational and rotational compliances in the global frame.

        Parameters
        ----------
        omega : ndarray, shape (n,), optional  [rad/s]
            With ``omega`` the dynamic stiffness ``k + i omega (c + beta k)`` is used.
        stiffness_proportional : float  [s]
            Rayleigh ``beta`` added to the hinge's own dampings.

        Returns
        -------
        F_t, F_r : ndarray, shape (3, 3) or (n, 3, 3)  [m/N], [rad/(N m)]
            ``R diag(1/k) R^T`` (0 along rigid directions).
        """
        R = self.frame
        out = []
        for k, c in ((self.k, self.c), (self.kr, self.cr)):
            if omega is None:
                f = np.where(np.isinf(k), 0.0, 1.0 / np.where(np.isinf(k), 1.0, k))
                out.append(R @ np.diag(f) @ R.T)
            else:
                w = np.asarray(omega, dtype=float)[:, None]
                kk = np.where(np.isinf(k), 1.0, k)
                dyn = kk + 1j * w * (c + stiffness_proportional * kk)
                f = np.where(np.isinf(k), 0.0, 1.0 / dyn)
                out.append(np.einsum("ij,nj,kj->nik", R, f, R))
        return out[0], out[1]

    @property
    def grounded(self) -> bool:
        return GROUND in self.between

    @property
    def is_beam(self) -> bool:
        return False
