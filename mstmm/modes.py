"""Mode shapes, augmented eigenvectors and their inner products (waviness paper eq. 22-23).

At a natural frequency the null vector of ``U_bar`` (singular value decomposition, as in
the paper) gives the boundary states; one more pass over the tree gives the state vector
at every connection point.  The augmented eigenvector ``V^k`` collects the motion of
every rigid body and the mode shape of every beam.  Inner products are evaluated in
"energy coordinates":

* mass coordinates ``y`` with ``<M V, W> = y_V . y_W``: ``sqrt(m) v_C`` and
  ``J_C^(1/2) theta`` per rigid body; ``sqrt(w_g rho A) u(s_g)`` and
  ``sqrt(w_g rho I_p) theta_x(s_g)`` at the Gauss points of every beam;
* strain coordinates with ``<K V, W> = e_V . e_W``: ``q / sqrt(k)`` and ``m / sqrt(k_r)``
  per hinge direction; ``sqrt(w_g / EA) Q_x`` etc. along every beam.

``K_s`` computed from the internal forces is independent of ``M_s`` computed from the
motion, so ``K_s = omega_s^2 M_s`` (eq. 23) is a genuine check.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from mstmm._blas import single_threaded
import scipy.linalg

from mstmm.assembly import beam_segments_for
from mstmm.elements import Beam, Hinge, RigidBody, skew
from mstmm.transfer import beam_field_matrix, beam_frame, field_expm, frame_blocks

DIRS = ("x", "y", "z", "rx", "ry", "rz")


_SQRTM = {}


def _sqrtm_psd(J):
    """Symmetric square root of an inertia tensor (cached: the same few bodies' tensors
    are needed for every mode)."""
    key = np.asarray(J, dtype=float).tobytes()
    if key not in _SQRTM:
        w, V = np.linalg.eigh(J)
        _SQRTM[key] = (V * np.sqrt(np.clip(w, 0, None))) @ V.T
    return _SQRTM[key]


@functools.lru_cache(maxsize=64)
def _leggauss(ng: int):
    return np.polynomial.legendre.leggauss(ng)


def _gauss(beam: Beam, omega: float):
    EI = beam.E * min(beam.Iy, beam.Iz)
    bl = (omega ** 2 * beam.rho * beam.A / EI) ** 0.25 * beam.length if beam.rho > 0 else 0.0
    ng = int(16 + 4 * np.ceil(bl))
    x, w = _leggauss(ng)
    L = beam.length
    return 0.5 * L * (x + 1.0), 0.5 * L * w


def _beam_along(shape, beam, s_in):
    """States at distances ``s_in`` from a beam's input end, each propagated from the
    nearest preceding segment start (see :class:`~mstmm.assembly.Assembler`), so the
    ``cosh(beta L)`` growth of one long transfer never amplifies the null vector's error."""
    return _beams_along(shape, [(beam, s_in)])[0]


def _beams_along(shape, requests):
    """:func:`_beam_along` for several ``(beam, s_in)`` at once: one batched exponential
    for every point of every beam, each applied to its segment's start state."""
    topo = shape.system.topology
    A_all, Z_all, B_all, sizes = [], [], [], []
    for beam, s_in in requests:
        oe = topo.elements[beam.id]
        starts = shape.inputs[beam.id]
        k = len(starts)
        h = beam.length / k
        s_in = np.atleast_1d(np.asarray(s_in, dtype=float))
        seg = np.clip((s_in // h).astype(int), 0, k - 1)
        A = beam_field_matrix(beam, np.array([shape.omega]))[0]
        A_all.append(A[None] * (s_in - seg * h)[:, None, None])
        B = frame_blocks(beam_frame(beam, oe.beam_reversed))
        Z_all.append(np.stack([starts[j] for j in seg]) @ B)          # B^T z per point
        B_all.append(B)
        sizes.append(s_in.size)
    if not requests:
        return []
    E = field_expm(np.concatenate(A_all))
    out, i = [], 0
    for B, Z0, m in zip(B_all, Z_all, sizes):
        out.append(np.einsum("mjk,mk->mj", E[i:i + m], Z0) @ B.T)
        i += m
    return out


@dataclass
class ModeShape:
    """One mode: frequency, boundary vector and the state at every input end.

    Attributes
    ----------
    omega : float  [rad/s]
    z : ndarray, shape (n,)
        Reduced boundary vector (``Z_bar_all`` of eq. 15), scaled to unit modal mass.
    inputs : dict element id -> list of ndarray, shape (12,)
        State vectors at the element's input ends.
    """

    system: object
    omega: float
    z: np.ndarray
    inputs: dict

    @property
    def frequency_hz(self) -> float:
        return self.omega / (2 * np.pi)

    def scaled(self, c: float) -> "ModeShape":
        out = ModeShape(self.system, self.omega, self.z * c,
                        {k: [v * c for v in vs] for k, vs in self.inputs.items()})
        for name in ("mass_coordinates", "strain_coordinates"):   # linear in the shape
            if name in self.__dict__:
                out.__dict__[name] = {k: v * c for k, v in self.__dict__[name].items()}
        return out

    # ------------------------------------------------------------------ motion
    def body_motion(self, eid: int):
        """``(p1, r1, theta)``: first input end of a rigid body, its motion and rotation."""
        oe = self.system.topology.elements[eid]
        Z = self.inputs[eid][0]
        return np.asarray(oe.inputs[0].at), Z[0:3], Z[3:6]

    def motion(self, body: int, at) -> np.ndarray:
        """Motion ``[r (3), theta (3)]`` of the material point ``at`` of ``body``."""
        el = self.system.element(body)
        at = np.asarray(at, dtype=float)
        if isinstance(el, RigidBody):
            p1, r, th = self.body_motion(body)
            return np.concatenate([r - skew(at - p1) @ th, th])
        if isinstance(el, Beam):
            oe = self.system.topology.elements[body]
            s = self.system.beam_coordinate(el, at)
            s_in = el.length - s if oe.beam_reversed else s
            return _beam_along(self, el, [s_in])[0, :6]
        raise ValueError(f"element {body} is a hinge; points lie on bodies")

    def point_motion(self, name: str) -> np.ndarray:
        p = self.system.point(name)
        return self.motion(p.body, p.at)

    def hinge_forces(self, eid: int) -> np.ndarray:
        """``[M (3), Q (3)]`` transmitted by a hinge (global frame)."""
        return self.inputs[eid][0][6:12]

    # ------------------------------------------------------------------ energies
    @cached_property
    def mass_coordinates(self) -> dict:
        """Element id -> mass coordinates (see module docstring)."""
        return self.mass_coords(self.omega)

    @cached_property
    def strain_coordinates(self) -> dict:
        """Element id -> strain coordinates (see module docstring)."""
        return self.strain_coords(self.omega)

    def mass_coords(self, quad_omega: float) -> dict:
        """Mass coordinates with beam quadrature chosen for ``quad_omega``."""
        out = {}
        beams = [b for b in self.system.bodies if isinstance(b, Beam) and b.rho > 0]
        quad = {b.id: _gauss(b, quad_omega) for b in beams}
        along = dict(zip([b.id for b in beams],
                         _beams_along(self, [(b, quad[b.id][0]) for b in beams])))
        for b in self.system.bodies:
            if isinstance(b, RigidBody):
                if b.mass == 0:
                    continue
                p1, r, th = self.body_motion(b.id)
                vC = r - skew(b.cm - p1) @ th
                out[b.id] = np.concatenate([np.sqrt(b.mass) * vC, _sqrtm_psd(b.inertia) @ th])
            elif b.id in along:
                oe = self.system.topology.elements[b.id]
                s, w = quad[b.id]
                Z = along[b.id]
                R = beam_frame(b, oe.beam_reversed)
                th_x = Z[:, 3:6] @ R[:, 0]
                out[b.id] = np.concatenate([
                    (np.sqrt(w * b.rho * b.A)[:, None] * Z[:, 0:3]).ravel(),
                    np.sqrt(w * b.rho * b.Ip) * th_x])
        return out

    def strain_coords(self, quad_omega: float) -> dict:
        """Strain coordinates with beam quadrature chosen for ``quad_omega``."""
        out = {}
        beams = [el for el in self.system.elements if isinstance(el, Beam)]
        quad = {b.id: _gauss(b, quad_omega) for b in beams}
        along = dict(zip([b.id for b in beams],
                         _beams_along(self, [(b, quad[b.id][0]) for b in beams])))
        for el in self.system.elements:
            if isinstance(el, Hinge):
                MQ = self.hinge_forces(el.id)
                R = el.frame
                m_loc, q_loc = R.T @ MQ[0:3], R.T @ MQ[3:6]
                with np.errstate(divide="ignore"):
                    ft = np.where(np.isinf(el.k), 0.0, 1.0 / np.sqrt(el.k))
                    fr = np.where(np.isinf(el.kr), 0.0, 1.0 / np.sqrt(el.kr))
                out[el.id] = np.concatenate([q_loc * ft, m_loc * fr])
            elif isinstance(el, Beam):
                oe = self.system.topology.elements[el.id]
                s, w = quad[el.id]
                Z = along[el.id]
                R = beam_frame(el, oe.beam_reversed)
                m_loc = Z[:, 6:9] @ R
                q_loc = Z[:, 9:12] @ R
                out[el.id] = np.concatenate([
                    np.sqrt(w / (el.E * el.A)) * q_loc[:, 0],
                    np.sqrt(w / (el.G * el.J)) * m_loc[:, 0],
                    np.sqrt(w / (el.E * el.Iy)) * m_loc[:, 1],
                    np.sqrt(w / (el.E * el.Iz)) * m_loc[:, 2]])
        return out

    @property
    def modal_mass(self) -> float:
        """``M_s = <M V^s, V^s>`` [kg (generalised)]."""
        return float(sum(v @ v for v in self.mass_coordinates.values()))

    @property
    def modal_stiffness(self) -> float:
        """``K_s = <K V^s, V^s>`` from the internal forces [N/m (generalised)]."""
        return float(sum(v @ v for v in self.strain_coordinates.values()))

    @property
    def modal_damping_coefficient(self) -> float:
        """``C_s = <C V^s, V^s>`` from the hinge dampers (eq. 26), without Rayleigh beta."""
        total = 0.0
        for el in self.system.hinges:
            if not (np.any(el.c) or np.any(el.cr)):
                continue
            MQ = self.hinge_forces(el.id)
            R = el.frame
            for k, c, f in ((el.k, el.c, R.T @ MQ[3:6]), (el.kr, el.cr, R.T @ MQ[0:3])):
                with np.errstate(divide="ignore"):
                    d = np.where(np.isinf(k), 0.0, f / np.where(np.isinf(k), 1.0, k))
                total += float(np.sum(c * d ** 2))
        return total

    def kinetic_energy_by_body(self) -> dict:
        """Body id -> fraction of the modal kinetic energy, split in x y z rx ry rz."""
        mc = self.mass_coordinates
        tot = sum(v @ v for v in mc.values())
        out = {}
        for eid, v in mc.items():
            el = self.system.element(eid)
            if isinstance(el, RigidBody):
                parts = v ** 2
            else:
                n3 = (v.size * 3) // 4
                tr = v[: n3].reshape(-1, 3)
                parts = np.concatenate([(tr ** 2).sum(0), [0.0, 0.0, float(v[n3:] @ v[n3:])]])
                R = el.frame
                rot = parts[5]
                parts[3:6] = rot * R[:, 0] ** 2
            out[eid] = dict(zip(DIRS, parts / tot))
        return out

    def strain_energy_by_element(self) -> dict:
        """Element id -> fraction of the modal strain energy."""
        sc = self.strain_coordinates
        tot = sum(v @ v for v in sc.values()) or 1.0
        return {eid: float(v @ v) / tot for eid, v in sc.items()}


def inner_mass(a: ModeShape, b: ModeShape) -> float:
    """``<M V^a, V^b>`` (eq. 23)."""
    if a.omega == b.omega:
        ma, mb = a.mass_coordinates, b.mass_coordinates
    else:   # same beam quadrature for both
        om = max(a.omega, b.omega)
        ma, mb = a.mass_coords(om), b.mass_coords(om)
    return float(sum(ma[k] @ mb[k] for k in ma))


def inner_stiffness(a: ModeShape, b: ModeShape) -> float:
    """``<K V^a, V^b>`` (eq. 23)."""
    if a.omega == b.omega:
        sa, sb = a.strain_coordinates, b.strain_coordinates
    else:
        om = max(a.omega, b.omega)
        sa, sb = a.strain_coords(om), b.strain_coords(om)
    return float(sum(sa[k] @ sb[k] for k in sa))


@single_threaded
def shapes_at(system, omega: float, multiplicity: int = 1, asm=None) -> list:
    """Mode shape(s) at a natural frequency ``omega`` [rad/s], unit modal mass.

    The null vector of the sparse characteristic matrix (:mod:`mstmm.expanded`, inverse
    iteration with its LU) holds the state at every connection; ``asm`` may be that
    :class:`~mstmm.expanded.ExpandedMatrix` (reused across roots) or, for the condensed
    ``U_bar`` of eq. 15, an :class:`~mstmm.assembly.Assembler` (its SVD null vector, as in
    the paper).  For a repeated root the ``multiplicity`` null vectors are orthonormalised
    with Gram-Schmidt in the augmented inner product ``<M V, W>``.
    """
    from mstmm.expanded import ExpandedMatrix
    asm = asm if asm is not None else ExpandedMatrix(
        system, segments=beam_segments_for(system, omega))
    raw = []
    if isinstance(asm, ExpandedMatrix):
        X = asm.null_vectors(omega, multiplicity)
        nb = asm.n_boundary
        for j in range(multiplicity):
            raw.append(ModeShape(system, float(omega), X[:nb, j], asm.states(X[:, j])))
    else:
        S = asm.scaled_matrix(np.array([omega]))[0]
        _, _, Vh = scipy.linalg.svd(S, check_finite=False)
        cs = asm.column_scales()
        Zs = (Vh[-multiplicity:].T * cs[:, None])          # (n, m)
        ev = asm.evaluate(np.array([omega]), keep=True)
        for j in range(multiplicity):
            z = Zs[:, j]
            inputs = {eid: [T[0] @ z for T in Ts] for eid, Ts in ev.inputs.items()}
            raw.append(ModeShape(system, float(omega), z, inputs))
    shapes = []
    for sh in raw:                    # Gram-Schmidt in <M ., .>
        for q in shapes:
            c = inner_mass(sh, q)
            sh = ModeShape(system, sh.omega, sh.z - c * q.z,
                           {k: [v - c * w for v, w in zip(vs, q.inputs[k])]
                            for k, vs in sh.inputs.items()})
        mm = sh.modal_mass
        if mm <= 0:
            raise ValueError(f"mode at {omega / 2 / np.pi:.6g} Hz has no kinetic energy "
                             "(a massless mechanism)")
        sh = sh.scaled(1.0 / np.sqrt(mm))
        y = np.concatenate(list(sh.mass_coordinates.values()))
        if y[np.argmax(np.abs(y))] < 0:
            sh = sh.scaled(-1.0)
        shapes.append(sh)
    return shapes


@single_threaded
def mode_shapes(result, fmin_hz: float = 0.0) -> list:
    """Mode shapes of a :class:`~mstmm.eigen.ModalResult`, in order of frequency.

    Parameters
    ----------
    fmin_hz : float  [Hz]
        Only the modes above this frequency (default: all).  The k-th shape returned is
        then mode ``k + (number of modes at or below fmin_hz)`` of the result.
    """
    from mstmm.expanded import ExpandedMatrix
    ex = ExpandedMatrix(result.system,
                        segments=beam_segments_for(result.system, 2 * np.pi * result.fmax_hz))
    wmax = 2 * np.pi * result.fmax_hz
    ex.equilibrate(np.geomspace(max(2 * np.pi * result.fmin_hz, 1e-3 * wmax), wmax, 7))
    out = []
    for r in result.roots:
        if not r.frequency_hz > fmin_hz:
            continue
        out += shapes_at(result.system, r.omega, r.multiplicity, ex)
    return out
