"""Automatic deduction of the overall transfer equation ``U_all Z_all = 0``.

State vectors are transferred from every leaf (free end, fixed end, cut) along the
oriented tree to the root (waviness paper eq. 8, the path matrices ``T``); each
multi-input rigid body adds its geometric equations (eq. 3, 9-10); the root adds its
boundary relation.  The known boundary components (eq. 12-14) are removed, leaving the
square reduced matrix ``U_bar`` of eq. 15.  Loads (external forces, base-acceleration
inertia loads) ride along as extra columns, so the same pass gives the right-hand sides
of the inhomogeneous (forced) transfer equation.

Everything is batched over frequency: one pass handles arrays of shape (n_freq, ...).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from mstmm.elements import Beam, Hinge, RigidBody
from mstmm.transfer import (C_CUT, beam_matrix, hinge_matrix, rigid_load,
                            rigid_matrices)


@dataclass(frozen=True)
class Load:
    """One load column: point forces/moments on rigid bodies, uniform loads on beams.

    rigid : dict body id -> list of (force (3,), moment (3,), at (3,))  [N], [N m], [m]
    beam : dict beam id -> force per length (3,)  [N/m]
    """

    name: str
    rigid: dict
    beam: dict


def input_load(system, inp) -> Load:
    """The load column of an :class:`~mstmm.system.Input` (unit amplitude).

    A base acceleration ``a d`` is represented in coordinates relative to the moving
    ground: every body carries the inertia load ``-m a d`` at its centre of mass and every
    beam ``-rho A a d`` per length, with the ground held fixed.
    """
    d = np.asarray(inp.direction, dtype=float)
    if inp.kind == "base_acceleration":
        rigid = {b.id: [(-b.mass * d, None, b.cm)] for b in system.bodies
                 if isinstance(b, RigidBody) and b.mass > 0}
        beam = {b.id: -b.rho * b.A * d for b in system.bodies
                if isinstance(b, Beam) and b.rho > 0}
        return Load(inp.name, rigid, beam)
    p = system.point(inp.point)
    if inp.kind == "force":
        return Load(inp.name, {p.body: [(d, None, p.at)]}, {})
    return Load(inp.name, {p.body: [(None, d, p.at)]}, {})


@dataclass
class Evaluation:
    """Result of one pass over the tree.

    rows : ndarray, shape (n_freq, n, n + n_loads)
        ``[U_bar | u]`` so that ``U_bar z + u = 0`` (no loads: ``u`` has no columns).
    inputs : dict element id -> list of ndarray, shape (n_freq, 12, n + n_loads)
        State vectors at the input ends of kept elements, as maps of ``[z; 1]``; for a
        beam split into segments, followed by the state at the start of every further
        segment.
    """

    rows: np.ndarray
    inputs: dict
    n: int

    @property
    def U(self) -> np.ndarray:
        return self.rows[:, :, :self.n]

    @property
    def u(self) -> np.ndarray:
        return self.rows[:, :, self.n:]


class Assembler:
    """Builds the reduced overall transfer matrix of a :class:`~mstmm.system.System`."""

    def __init__(self, system, segments: Optional[dict] = None):
        """``segments``: beam id -> number of segments (see :func:`beam_segments_for`).

        A beam split into ``k`` segments gets ``k - 1`` interior state vectors as extra
        unknowns, each with the 12 equations "segment output = interior state"; the
        transfer matrices of the pieces are never multiplied together, so their
        ``cosh(beta L)`` growth (which limits the precision of ``det`` at high
        frequency) stays that of one segment.
        """
        self.system = system
        self.topo = system.topology
        self.segments = {eid: int(k) for eid, k in (segments or {}).items() if int(k) > 1}
        self._split_offset = {}
        extra = 0
        for el in system.elements:
            if el.id in self.segments:
                self._split_offset[el.id] = self.topo.n_unknowns + extra
                extra += 12 * (self.segments[el.id] - 1)
        self.n_extra = extra
        self.n = self.topo.n_unknowns + extra
        self._leaf = {}
        for b_index, b in enumerate(self.topo.boundaries):
            E = np.zeros((12, self.n))
            E[list(b.unknown), range(b.offset, b.offset + b.size)] = 1.0
            self._leaf[b_index] = E
        self._eq_cols = np.ones(self.n)
        self._eq_rows = np.ones(self.n)

    # ----------------------------------------------------------------- leaves
    def _leaf_state(self, ie, ncol) -> np.ndarray:
        E = np.zeros((12, ncol))
        E[:, :self.n] = self._leaf[ie.boundary]
        if ie.kind == "cut" and ie.sign < 0:
            E = C_CUT @ E
        return E

    def _scales(self):
        L0 = self.system.length_scale
        ks = []
        for h in self.system.hinges:
            ks += [k for k in h.k if np.isfinite(k)]
        for b in self.system.bodies:
            if isinstance(b, Beam):
                ks.append(b.E * b.A / b.length)
        k0 = float(np.exp(np.mean(np.log(ks)))) if ks else 1.0
        F0 = k0 * L0
        return np.array([L0] * 3 + [1.0] * 3 + [F0 * L0] * 3 + [F0] * 3)

    def column_scales(self) -> np.ndarray:
        """Physical scale of every unknown of ``z`` (m, rad, N m, N) for conditioning."""
        comp = self._scales()
        s = np.empty(self.n)
        for b in self.topo.boundaries:
            s[b.offset:b.offset + b.size] = comp[list(b.unknown)]
        s[self.topo.n_unknowns:] = np.tile(comp, self.n_extra // 12)
        return s * self._eq_cols

    def row_scales(self) -> np.ndarray:
        """Physical scale of every equation: 12 rows per root, then 6 per geometric
        equation (position, rotation)."""
        comp = self._scales()
        n_roots = len(self.topo.roots)
        n_geo = (self.topo.n_rows - 12 * n_roots) // 6
        return np.concatenate([comp] * n_roots + [comp[:6]] * n_geo + [comp] * (self.n_extra // 12)) \
            / self._eq_rows

    def equilibrate(self, omega_samples, iterations: int = 12) -> None:
        """Fix constant diagonal scalings that balance ``U_bar`` over a band.

        Ruiz equilibration of the entrywise maximum of ``|U_bar|`` over
        ``omega_samples`` [rad/s].  Constant positive scalings keep the roots and the
        sign changes of ``det`` (eq. 16) and bring the largest singular value near 1.
        """
        self._eq_cols = np.ones(self.n)
        self._eq_rows = np.ones(self.n)
        Mx = np.abs(self.scaled_matrix(np.asarray(omega_samples, dtype=float))).max(axis=0)
        r = np.ones(self.n)
        c = np.ones(self.n)
        for _ in range(iterations):
            A = Mx * r[:, None] * c[None, :]
            rm = A.max(axis=1)
            rm[rm == 0] = 1.0
            r /= np.sqrt(rm)
            A = Mx * r[:, None] * c[None, :]
            cm = A.max(axis=0)
            cm[cm == 0] = 1.0
            c /= np.sqrt(cm)
        self._eq_rows = r
        self._eq_cols = c

    # ----------------------------------------------------------------- the pass
    def evaluate(self, omega, loads: Sequence[Load] = (), keep=None, damped=False,
                 beta: Optional[float] = None) -> Evaluation:
        """One pass from the leaves to the root.

        Parameters
        ----------
        omega : ndarray, shape (n_freq,)  [rad/s]
        loads : sequence of Load
            Extra right-hand-side columns.
        keep : None, True or set of element ids
            Whose input-end states to return (True: all).
        damped : bool
            Complex transfer matrices with hinge dampings and Rayleigh beta.
        beta : float, optional
            Rayleigh stiffness-proportional damping [s] (default: the system's).
        """
        omega = np.atleast_1d(np.asarray(omega, dtype=float))
        nf = omega.size
        sysm = self.system
        topo = self.topo
        beta = sysm.stiffness_proportional if beta is None else beta
        nl = len(loads)
        ncol = self.n + nl
        dtype = complex if damped else float
        outputs = {}
        kept = {}
        geo_rows = []
        split_rows = []
        for eid in topo.order:
            oe = topo.elements[eid]
            el = sysm.by_id[eid]
            T_in = []
            for ie in oe.inputs:
                if ie.kind == "child":
                    T_in.append(outputs.pop(ie.child))
                else:
                    T_in.append(np.broadcast_to(self._leaf_state(ie, ncol), (nf, 12, ncol)))
            if keep is True or (keep and eid in keep):
                kept[eid] = T_in
            if isinstance(el, Hinge):
                U = hinge_matrix(el, omega, damped=damped, beta=beta)
                T_out = U @ T_in[0]
            elif isinstance(el, Beam):
                k_seg = self.segments.get(eid, 1)
                dist = [ld.beam.get(eid, np.zeros(3)) for ld in loads]
                U, u = beam_matrix(el, omega, reversed_=oe.beam_reversed, damped=damped,
                                   beta=beta, s=el.length / k_seg, loads=np.array(dist)
                                   if any(np.any(f) for f in dist) else np.zeros((0, 3)))
                T = T_in[0]
                for j in range(k_seg):
                    T_next = U @ T
                    if u.shape[2]:
                        T_next[:, :, self.n:] += u
                    if j == k_seg - 1:
                        T_out = T_next
                        break
                    E = np.zeros((12, ncol))
                    c0 = self._split_offset[eid] + 12 * j
                    E[:, c0:c0 + 12] = np.eye(12)
                    split_rows.append(T_next - E)        # segment output = interior state
                    T = np.broadcast_to(E, (nf, 12, ncol))
                    if eid in kept:                      # interior states, for shapes
                        kept[eid] = kept[eid] + [T]
            else:
                at = [ie.at for ie in oe.inputs]
                Us, Hs = rigid_matrices(el, at, oe.out_at, omega)
                T_out = Us[0] @ T_in[0]
                if T_out.dtype != dtype:
                    T_out = T_out.astype(dtype)
                for U, T in zip(Us[1:], T_in[1:]):
                    # only the M, Q rows/columns of U_r (r >= 2) are non-zero
                    T_out[:, 6:12] += U[:, 6:12, 6:12] @ T[:, 6:12]
                for k, ld in enumerate(loads):
                    for F, M, P in ld.rigid.get(eid, ()):
                        T_out[:, :, self.n + k] += rigid_load(el, at[0], oe.out_at, F, M, P)
                for H, T in zip(Hs[1:], T_in[1:]):
                    geo_rows.append(Hs[0] @ T_in[0] - H @ T)
            outputs[eid] = T_out
        blocks = []
        for b_index, r in enumerate(topo.roots):      # the root boundaries lead Z_all
            E_root = np.zeros((12, ncol))
            E_root[:, :self.n] = self._leaf[b_index]
            blocks.append(outputs.pop(r) - E_root)
        blocks += geo_rows + split_rows
        rows = np.concatenate(blocks, axis=1) if len(blocks) > 1 else blocks[0]
        if rows.dtype != dtype:
            rows = rows.astype(dtype)
        return Evaluation(rows, kept, self.n)



    def matrix(self, omega, damped=False) -> np.ndarray:
        """Reduced overall transfer matrix ``U_bar(omega)``, shape (n_freq, n, n)."""
        return self.evaluate(omega, damped=damped).U

    def scaled_matrix(self, omega, chunk: int = 256) -> np.ndarray:
        """Non-dimensional ``U_bar`` (same zeros and determinant sign), undamped.

        Columns are multiplied by the physical size of each unknown
        (:meth:`column_scales`) and rows divided by that of each equation
        (:meth:`row_scales`).  Both scalings are constant and positive, so the roots and
        sign changes of ``det`` are those of eq. 16, while the entries become comparable.
        """
        omega = np.atleast_1d(np.asarray(omega, dtype=float))
        cs = self.column_scales()
        rs = self.row_scales()[:, None]
        out = np.empty((omega.size, self.n, self.n))
        for i in range(0, omega.size, chunk):
            out[i:i + chunk] = self.matrix(omega[i:i + chunk]) * cs / rs
        return out


def beam_segments_for(system, omega_max: float, max_beta_l: float = 4.0) -> dict:
    """Segments per beam so that every segment's bending ``beta L <= max_beta_l`` at
    ``omega_max`` [rad/s] (``beta^4 = omega^2 rho A / (E I_min)``)."""
    out = {}
    for b in system.bodies:
        if isinstance(b, Beam) and b.rho > 0:
            beta = (omega_max ** 2 * b.rho * b.A / (b.E * min(b.Iy, b.Iz))) ** 0.25
            out[b.id] = max(1, int(np.ceil(beta * b.length / max_beta_l)))
    return out
