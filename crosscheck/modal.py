"""Natural frequencies and mode shapes of the same model from MSTMM and from exudyn.

Both engines read the same parsed model file.  Mode shapes are compared by the modal
assurance criterion on a common set of *sample coordinates*: the translation of every
rigid body's centre of mass and its rotation scaled by the model's length scale (so
every entry is in metres), and the translation of points along every beam axis.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from mstmm._blas import single_threaded
from mstmm.elements import Beam, RigidBody

from crosscheck.exudyn_model import ExudynSettings, build_exudyn_model

__all__ = ["ModeSet", "sample_points", "mstmm_modes", "exudyn_modes", "mac_matrix",
           "paired_mac", "ConvergenceStudy", "convergence_study", "step_error", "MESH_SEQUENCE",
           "MESH_CONVERGED", "MIN_MESHES"]

#: beam sample points per beam for the MAC (including both ends)
BEAM_SAMPLES = 9

#: beam meshes (elements per beam) tried, in order, by the default (adaptive) mesh study
MESH_SEQUENCE = (4, 8, 16, 32, 64, 128)
#: a mesh N counts as converged when the Richardson estimate of exudyn's remaining
#: discretisation error, |f_N - f_(N/2)| / ((N / (N/2))^2 - 1) / f_N for the linear beam
#: element's h^2 convergence, is at most this on every mode in the band: half the
#: 0.5 % frequency tolerance, so that the mesh uses at most half of the budget
MESH_CONVERGED = 0.0025
#: the adaptive study runs at least this many meshes (the table then shows the rate)
MIN_MESHES = 3


@dataclass(frozen=True)
class ModeSet:
    """Modes of one engine in ``(0, fmax_hz]`` with shapes at the sample coordinates.

    Attributes
    ----------
    engine : str
        ``"mstmm"`` or ``"exudyn"``.
    frequencies_hz : ndarray, shape (n,)  [Hz]
    shapes : ndarray, shape (n_coords, n)  [m]
        Sample coordinates (see :func:`sample_points`) of every mode (arbitrary scale).
    elapsed_s : float  [s]
        Wall time of the analysis (model generation, eigen solve, shapes).
    settings : dict
        Engine settings (mesh, solver).
    higher_hz : ndarray, shape (k,)  [Hz]
        Frequencies above the band up to ``fmax_higher_hz`` of :func:`exudyn_modes`
        (no shapes; the time responses use them to predict the effect of exudyn's
        discretisation on the modes the FMU keeps up to 2 kHz).
    """

    engine: str
    frequencies_hz: np.ndarray
    shapes: np.ndarray
    elapsed_s: float
    settings: dict = field(default_factory=dict)
    higher_hz: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self):
        object.__setattr__(self, "higher_hz", np.asarray(self.higher_hz, dtype=float))
        f = np.asarray(self.frequencies_hz, dtype=float)
        S = np.asarray(self.shapes, dtype=float)
        if S.ndim != 2 or S.shape[1] != f.size:
            raise ValueError(f"{self.engine}: shapes must have one column per mode, got "
                             f"{S.shape} for {f.size} modes")
        object.__setattr__(self, "frequencies_hz", f)
        object.__setattr__(self, "shapes", S)

    def __len__(self):
        return int(self.frequencies_hz.size)


def sample_points(system) -> list:
    """The sample coordinates: list of ``(body id, point [m], kind)``.

    ``kind`` is ``"translation"`` (3 coordinates) or ``"rotation"`` (3 coordinates,
    rotation times ``system.length_scale``).  Rigid bodies contribute their centre of
    mass (translation and rotation; massless flakes are skipped), beams
    :data:`BEAM_SAMPLES` equidistant points on their axis, both ends included
    (translation and rotation of the section).
    """
    out = []
    for b in system.bodies:
        if isinstance(b, RigidBody):
            if b.kind == "flake":
                continue
            out.append((b.id, np.array(b.cm, float), "translation"))
            out.append((b.id, np.array(b.cm, float), "rotation"))
        elif isinstance(b, Beam):
            for s in np.linspace(0.0, 1.0, BEAM_SAMPLES):
                p = b.start + s * (b.end - b.start)
                out.append((b.id, p, "translation"))
                out.append((b.id, p, "rotation"))
    return out


def mstmm_modes(system, fmax_hz: float, modal=None) -> ModeSet:
    """MSTMM natural frequencies (``natural_frequencies``) and shapes (``mode_shapes``)."""
    from mstmm.eigen import natural_frequencies
    from mstmm.modes import mode_shapes
    t0 = time.perf_counter()
    res = modal if modal is not None else natural_frequencies(system, fmax_hz=fmax_hz)
    shapes = mode_shapes(res)
    L = system.length_scale
    cols = []
    for sh in shapes:
        col = []
        for body, at, kind in sample_points(system):
            m = sh.motion(body, at)
            col.append(m[:3] if kind == "translation" else L * m[3:6])
        cols.append(np.concatenate(col) if col else np.zeros(0))
    S = np.array(cols).T if cols else np.zeros((3 * len(sample_points(system)), 0))
    return ModeSet("mstmm", res.frequencies_hz, S, time.perf_counter() - t0,
                   {"solver": "mstmm.eigen.natural_frequencies (transfer matrix method, "
                              "seeded search, verified count)",
                    "verified": bool(res.verified), "rigid_body_modes": res.rigid_body_modes,
                    "fmax_hz": float(fmax_hz),
                    "search_s": float(res.elapsed_s)})


@single_threaded
def exudyn_modes(system, fmax_hz: float, settings: Optional[ExudynSettings] = None,
                 rigid_body_modes: Optional[int] = None,
                 fmax_higher_hz: Optional[float] = None) -> ModeSet:
    """exudyn natural frequencies and shapes (``ExudynModel.eigen``: exudyn's mass and
    stiffness matrices and constraint Jacobian, by the linear algebra of its
    ``ComputeODE2Eigenvalues``).

    The system is undamped (``damping="none"``); constraints (the rigid directions of
    hinges) are projected out by exudyn's SVD null-space projection.  exudyn builds the
    stiffness matrix by numerical differentiation of the connectors' forces (its beams'
    are analytic); the step is :attr:`ExudynSettings.relative_epsilon`, and with
    ``central_differences`` the stiffness is the mean of the forward and the backward
    difference, solved once (frequencies and shapes of the same matrices).  The lowest
    ``rigid_body_modes``
    eigenvalues (6 per free-floating part of the model's topology, numerically near zero
    but not exactly zero) are left out, as MSTMM leaves them out; the settings record
    the largest one left out and whether it lies below 1 % of the lowest one kept.

    exudyn's own estimate of the error the differentiation leaves is
    :func:`step_error` (the convergence study runs it at the finest mesh).

    Runs on one BLAS thread (``mstmm._blas.single_threaded``): on this shared 2-core
    machine OpenBLAS's spinning threads made the dense solution of the cantilever at 128
    elements per beam take 5.3 s instead of 0.93 s under load (measured).
    """
    import dataclasses
    from crosscheck.exudyn_model import exudyn_view
    settings = dataclasses.replace(settings or ExudynSettings(), damping="none")
    if rigid_body_modes is None:
        rigid_body_modes = 6 * sum(1 for b in system.topology.boundaries
                                   if b.kind == "root_free")
    t0 = time.perf_counter()
    view, Q = exudyn_view(system)           # turned only if a beam is Rxyz-singular
    model = build_exudyn_model(view, settings)

    ev, vec = model.eigen()
    dropped = np.sqrt(np.abs(ev[:rigid_body_modes])) / (2 * np.pi)
    ev, vec = ev[rigid_body_modes:], vec[:, rigid_body_modes:]
    f = np.sqrt(np.abs(ev)) / (2 * np.pi)
    keep = f <= fmax_hz
    higher = f[(f > fmax_hz) & (f <= fmax_higher_hz)] if fmax_higher_hz else np.zeros(0)
    f, vec = f[keep], vec[:, keep]
    L = system.length_scale
    rows = []
    for body, at, kind in sample_points(system):
        T = Q.T @ model.point_rows(body, Q @ at, kind)     # back to the model's frame
        rows.append(L * T if kind == "rotation" else T)
    P = np.vstack(rows) if rows else np.zeros((0, model.n_ode2))
    largest_dropped = float(dropped.max()) if dropped.size else 0.0
    out = {"solver": "exudyn ComputeODE2Eigenvalues (dense scipy eigh, SVD "
                     "null-space projection of the constraints)",
           "beam_elements": settings.beam_elements,
           "shear_factor": settings.shear_factor,
           "rotary_factor": settings.rotary_factor,
           "relative_epsilon": settings.relative_epsilon,
           "differences": "central" if settings.central_differences else "forward",
           "rigid_body_modes": int(rigid_body_modes),
           "largest_rigid_hz": largest_dropped,
           "rigid_separated": bool(not dropped.size or
                                   (f.size == 0 or largest_dropped < 0.01 * f[0])),
           "n_ode2": model.n_ode2, "n_constraints": model.n_ae,
           "turned_for_rxyz": bool(not np.allclose(Q, np.eye(3))),
           "build_s": model.build_s, "fmax_hz": float(fmax_hz),
           "fmax_higher_hz": float(fmax_higher_hz or fmax_hz)}
    return ModeSet("exudyn", f, P @ vec, time.perf_counter() - t0, out, higher)


def mac_matrix(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Modal assurance criterion ``|a_i^T b_j|^2 / (|a_i|^2 |b_j|^2)``, shape (n_a, n_b)."""
    num = np.abs(A.T @ B) ** 2
    den = np.outer(np.sum(A * A, 0), np.sum(B * B, 0))
    return num / np.where(den > 0, den, np.inf)


def clusters(f: np.ndarray, rel: float = 1e-3) -> list:
    """Index groups of modes closer than ``rel`` (relative) to their neighbour."""
    groups = []
    for i in range(len(f)):
        if groups and f[i] - f[groups[-1][-1]] <= rel * f[i]:
            groups[-1].append(i)
        else:
            groups.append([i])
    return groups


def paired_mac(ref: ModeSet, other: ModeSet, rel: float = 1e-3) -> np.ndarray:
    """Diagonal MAC of mode ``i`` of ``ref`` with mode ``i`` of ``other``.

    For a group of (near-)repeated modes of ``ref`` (closer than ``rel``) any basis of
    their eigenspace is a valid set of shapes, so the MAC of each with the *subspace*
    spanned by the same-numbered modes of ``other`` is used instead: the share of
    ``|a_i|^2`` in the orthogonal projection onto that subspace (equal to the MAC for a
    simple mode).
    """
    n = min(len(ref), len(other))
    out = np.zeros(n)
    for g in clusters(ref.frequencies_hz[:n], rel):
        Q, _ = np.linalg.qr(other.shapes[:, g])
        for i in g:
            a = ref.shapes[:, i]
            out[i] = float(np.sum((Q.T @ a) ** 2) / (a @ a)) if a @ a > 0 else 0.0
    return out


@dataclass(frozen=True)
class ConvergenceStudy:
    """exudyn frequencies at several beam meshes against MSTMM.

    Attributes
    ----------
    meshes : tuple of int
        Beam elements per beam (one entry ``(0,)`` for a model without beams).
    mstmm : ModeSet
    exudyn : tuple of ModeSet, one per mesh
    adaptive : bool
        The meshes were chosen by the convergence rule (:data:`MESH_SEQUENCE`, stop at
        the first converged mesh after :data:`MIN_MESHES`), not given.
    step_error : float
        exudyn's numerical-differentiation error estimate at the finest mesh
        (:func:`step_error`; nan: not measured, or the number of modes changed).
    step_checks : tuple of ModeSet
        The finest mesh solved with half and with twice the step.
    """

    mstmm: ModeSet
    meshes: tuple
    exudyn: tuple
    adaptive: bool = False
    step_error: float = float("nan")
    step_checks: tuple = ()

    def rel_errors(self) -> np.ndarray:
        """Relative frequency errors, shape (n_meshes, n_mstmm_modes); nan where exudyn
        has fewer modes in the band."""
        n = len(self.mstmm)
        out = np.full((len(self.meshes), n), np.nan)
        for k, ex in enumerate(self.exudyn):
            m = min(n, len(ex))
            out[k, :m] = ex.frequencies_hz[:m] / self.mstmm.frequencies_hz[:m] - 1.0
        return out

    def richardson(self) -> np.ndarray:
        """exudyn's own estimate of its remaining discretisation error at each mesh,
        shape (n_meshes,): max over the band of ``|f_N - f_M| / (((N/M)^2 - 1) f_N)``
        with ``M`` the previous mesh (the h^2 convergence of the linear beam element;
        independent of MSTMM).  nan for the first mesh and where the two meshes have
        a different number of modes in the band (not converged); 0 without beams."""
        out = np.full(len(self.meshes), np.nan)
        if self.meshes == (0,):
            return np.zeros(1)
        for k in range(1, len(self.meshes)):
            a, b = self.exudyn[k - 1], self.exudyn[k]
            if len(a) != len(b) or len(b) == 0:
                continue
            r = (self.meshes[k] / self.meshes[k - 1]) ** 2 - 1.0
            out[k] = float(np.max(np.abs(b.frequencies_hz - a.frequencies_hz)
                                  / b.frequencies_hz) / r)
        return out

    def extrapolated(self) -> Optional[np.ndarray]:
        """exudyn's frequencies extrapolated to the infinitely fine mesh from its two
        finest meshes M < N, ``f_N + (f_N - f_M) / ((N/M)^2 - 1)`` (Richardson, the
        linear element's h^2 convergence; independent of MSTMM), one per mode of the
        finest mesh.  The modes of the two meshes are paired one to one by largest
        total MAC, not by index (a coarse mesh may order close modes differently).  None
        with fewer than two meshes, or when a mode of the finest mesh has no partner at
        the other (a different number of modes)."""
        if len(self.meshes) < 2 or self.meshes == (0,):
            return None
        a, b = self.exudyn[-2], self.exudyn[-1]
        if len(a) != len(b):
            return None
        if not len(b):
            return np.zeros(0)
        from scipy.optimize import linear_sum_assignment
        Ib, Ja = linear_sum_assignment(-mac_matrix(b.shapes, a.shapes))
        fa = np.empty(len(b))
        fa[Ib] = a.frequencies_hz[Ja]
        r = (self.meshes[-1] / self.meshes[-2]) ** 2 - 1.0
        return b.frequencies_hz + (b.frequencies_hz - fa) / r

    @property
    def converged(self) -> bool:
        """The finest mesh meets :data:`MESH_CONVERGED` (always, without beams)."""
        e = self.richardson()[-1]
        return bool(np.isfinite(e) and e <= MESH_CONVERGED)

    @property
    def finest(self) -> ModeSet:
        return self.exudyn[-1]

    def at_mesh(self, n: int) -> Optional[ModeSet]:
        """The exudyn run at ``n`` elements per beam (None if not run)."""
        return self.exudyn[self.meshes.index(n)] if n in self.meshes else None


def step_error(at_h: ModeSet, at_half: ModeSet, at_double: ModeSet,
               central: bool = True) -> float:
    """exudyn's own estimate of the error its numerical differentiation leaves in the
    frequencies solved at step ``h``, from solutions at ``h/2`` and ``2h``: the largest
    over the band of the truncation estimate ``|f(2h) - f(h)| / (2^p - 1)`` (Richardson,
    ``p = 2`` for central, 1 for forward differences) and the change ``|f(h/2) - f(h)|``
    (round-off grows as the step shrinks, so this change is at least the round-off at
    ``h``), relative to ``f(h)``.  nan when the number of modes in the band differs.
    With the forward step at exudyn's default 1e-7 it is 7.9e-3 on the UFCMT turned by
    0.7 rad (frequencies 0.30 % off), with the central step at 1e-4 1.2e-5 (4 elements
    per beam; docs/crosscheck.md)."""
    n = len(at_h)
    if len(at_half) != n or len(at_double) != n:
        return float("nan")
    if n == 0:
        return 0.0
    f = at_h.frequencies_hz
    p = 2 if central else 1
    trunc = np.abs(at_double.frequencies_hz - f) / (2.0 ** p - 1.0)
    rnd = np.abs(at_half.frequencies_hz - f)
    return float(np.max(np.maximum(trunc, rnd) / f))


def convergence_study(system, fmax_hz: float, meshes: Optional[Sequence[int]] = None,
                      settings: Optional[ExudynSettings] = None, modal=None,
                      progress=None, fmax_higher_hz: Optional[float] = 2000.0
                      ) -> ConvergenceStudy:
    """MSTMM modes and exudyn modes at each beam mesh (one run without beams).

    Parameters
    ----------
    meshes : sequence of int, optional
        Elements per beam, all of which are run.  Default (None): adaptive, the meshes of
        :data:`MESH_SEQUENCE` in turn until one is converged by exudyn's own Richardson
        estimate (:meth:`ConvergenceStudy.richardson` <= :data:`MESH_CONVERGED`), after
        at least :data:`MIN_MESHES`; the last of the sequence if none is.
    fmax_higher_hz : float, optional  [Hz]
        Also keep exudyn's frequencies above the band up to this (``ModeSet.higher_hz``).
    """
    import dataclasses
    settings = settings or ExudynSettings()
    ref = mstmm_modes(system, fmax_hz, modal)
    has_beams = any(isinstance(b, Beam) for b in system.bodies)
    adaptive = meshes is None and has_beams
    if not has_beams:
        meshes = (0,)
    elif meshes is None:
        meshes = MESH_SEQUENCE
    meshes = tuple(int(m) for m in meshes)
    if has_beams and (not meshes or min(meshes) < 1 or list(meshes) != sorted(set(meshes))):
        # the verdicts use the last mesh as the finest (found by review: (128, 16) judged
        # 16 and passed the convergence case with a negative estimate)
        raise ValueError(f"meshes must be strictly increasing integers >= 1, got {meshes}")
    runs, done = [], []
    for n in meshes:
        s = dataclasses.replace(settings, beam_elements=max(n, 1))
        # the rigid-body count comes from the model's topology, not from MSTMM
        runs.append(exudyn_modes(system, fmax_hz, s, None, fmax_higher_hz))
        done.append(n)
        if progress is not None:
            progress()
        if adaptive and len(done) >= MIN_MESHES and \
                ConvergenceStudy(ref, tuple(done), tuple(runs)).converged:
            break
    # exudyn's differentiation error at the finest mesh: the same solve at half and at
    # twice the step
    fine, checks = runs[-1], []
    for factor in (0.5, 2.0):
        s = dataclasses.replace(settings, beam_elements=max(done[-1], 1),
                                relative_epsilon=settings.relative_epsilon * factor)
        checks.append(exudyn_modes(system, fmax_hz, s, None, None))
    error = step_error(fine, *checks, central=settings.central_differences)
    return ConvergenceStudy(ref, tuple(done), tuple(runs), adaptive, error, tuple(checks))
