"""Cutter loads by the CSM model (thesis eq. 1-3), vectorised over cutters and cases.

Geometry.  The wheel frame C (miner.model) spins about C.y; cutter ``i`` sits at angle
``psi_i`` on the rim, ``r_i = R cos(psi_i) C.x + y_i C.y + R sin(psi_i) C.z`` from the wheel
centre O3.  Its angle in the non-spinning carrier frame T is ``psi_T = psi_i - phi``.  A face
cutter's normal (into the rock) is radial; a gage cutter's is inclined by ``gamma`` towards
the wheel's side (+-C.y).  The rolling direction is the tip's velocity due to the spin.

Rock.  The leading half of the rim (``|psi_T| < arc/2`` about T.x, the swing direction) is
in the rock.  There the nominal penetration is ``p0 cos(psi_T)`` (the chip-thickness law
of a side-milling cutter fed along T.x; our assumption, the thesis shows only that the
penetration of a cutter is periodic, Fig. 12a).  The rock surface is the nominal cut
surface: the dynamic penetration of a cutter is its nominal value plus the displacement
of its tip, from where it would be in the operating configuration at the same wheel angle,
projected on its nominal normal (thesis 6.3: "penetration computed from the body motion").

CSM (Rostami 1997, thesis eq. 1-3)::

    alpha(p) = arccos((Dc/2 - p) / (Dc/2))                                     (1)
    F(p) = Cc Wt (Dc/2) alpha cbrt(UCS^2 BTS S / (alpha sqrt(Wt Dc/2)))          (2)
    f_i = -F(p_i) e_n,i - tan(alpha_i/2) F(p_i) e_t,i                           (3)

``F`` is the normal force and ``tan(alpha/2) F`` the rolling force (the CSM resultant acts
at half the contact angle, our reading of eq. 3's ``tan``); both act on the wheel against
the penetration and against the tip's rolling motion.

References
----------
Thesis (TRITA SCI-GRU 2020:272), section 6.3, eq. (1)-(3); J. Rostami, "Development of a
force estimation model for rock fragmentation with disc cutters", PhD thesis, Colorado
School of Mines, 1997.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import MinerParams


@dataclass(frozen=True)
class CutterLayout:
    """Positions and orientations of the cutters on the wheel (wheel frame C).

    Attributes
    ----------
    name : str
    psi : ndarray, shape (n,)  [rad]  angular position on the rim
    y : ndarray, shape (n,)  [m]  axial position (along C.y) from the wheel's mid-plane
    gamma : ndarray, shape (n,)  [rad]  signed inclination of the normal towards +C.y
    gage : ndarray of bool, shape (n,)
    radius : float  [m]
    """

    name: str
    psi: np.ndarray
    y: np.ndarray
    gamma: np.ndarray
    gage: np.ndarray
    radius: float

    def __post_init__(self):
        n = len(self.psi)
        for f in ("y", "gamma", "gage"):
            if len(getattr(self, f)) != n:
                raise ValueError(f"cutter layout '{self.name}', field '{f}': needs {n} entries")
        if not self.radius > 0:
            raise ValueError(f"cutter layout '{self.name}', field 'radius': must be > 0")

    @property
    def n(self) -> int:
        return len(self.psi)

    def without_gage(self) -> "CutterLayout":
        """The layout with its gage cutters removed (thesis parametric study 3)."""
        k = ~self.gage
        return CutterLayout(self.name + ", no gage", self.psi[k], self.y[k], self.gamma[k],
                            self.gage[k], self.radius)

    def tips_C(self) -> np.ndarray:
        """Tip positions in C, shape (n, 3) [m]."""
        R = self.radius
        return np.stack([R * np.cos(self.psi), self.y, R * np.sin(self.psi)], axis=1)

    def normals_C(self) -> np.ndarray:
        """Unit normals into the rock in C, shape (n, 3)."""
        c, s = np.cos(self.gamma), np.sin(self.gamma)
        return np.stack([c * np.cos(self.psi), s, c * np.sin(self.psi)], axis=1)

    def rolling_C(self) -> np.ndarray:
        """Unit vectors of the tip's motion due to the spin (phi increasing), in C."""
        return np.stack([np.sin(self.psi), 0 * self.psi, -np.cos(self.psi)], axis=1)


def reference_layout(par: MinerParams) -> CutterLayout:
    """The reference pattern: 32 cutters in four segments of 90 deg, identical in pairs.

    Each segment carries ``face_per_segment`` face cutters one kerf spacing apart across
    the wheel width and ``gage_per_segment`` gage cutters at the edges, all evenly spaced
    in angle.  Segments 2 and 4 are segments 1 and 3 with the kerfs shifted by half a
    spacing and the gage inclinations swapped (thesis 5.2, Fig. 4: "identical in pairs").
    """
    w = par.wheel
    nseg, nf, ng = w["segments"], w["face_per_segment"], w["gage_per_segment"]
    S, width = par.cutter["spacing"], w["width"]
    per = nf + ng
    psi, y, gam, gage = [], [], [], []
    incl = np.radians(w["gage_inclination_deg"])
    for s in range(nseg):
        base = 2 * np.pi * s / nseg
        shift = 0.5 * S if s % 2 else 0.0
        ys = [-width / 2 + S / 2 + j * S + shift - (S / 4 if shift else 0) for j in range(nf)]
        gs = list(incl if s % 2 == 0 else incl[::-1])
        slots = list(range(per))
        for j, slot in enumerate(slots):
            psi.append(base + 2 * np.pi / nseg * slot / per)
            if j < nf:
                y.append(ys[j]); gam.append(0.0); gage.append(False)
            else:
                k = j - nf
                side = 1.0 if k % 2 == 0 else -1.0
                y.append(side * width / 2); gam.append(side * gs[k]); gage.append(True)
    return CutterLayout("reference", np.array(psi), np.array(y), np.array(gam),
                        np.array(gage), w["radius"])


def new_layout(par: MinerParams) -> CutterLayout:
    """The "new cutter pattern" of parametric study 4 (thesis 7.7 gives no drawing).

    Ours: the same cutters, with the four segments at uneven angles (0, 80, 185, 265 deg)
    and the face cutters of each segment ordered as a helix alternating from the edges
    to the middle, so that no two cutters pass the rock at the same phase.
    """
    ref = reference_layout(par)
    per = par.wheel["face_per_segment"] + par.wheel["gage_per_segment"]
    starts = np.radians([0.0, 80.0, 185.0, 265.0])
    nseg = par.wheel["segments"]
    if nseg != 4:
        raise ValueError("new cutter pattern: defined for 4 segments")
    psi = ref.psi.copy()
    span = np.diff(np.r_[starts, 2 * np.pi])
    order = [0, 5, 1, 4, 2, 3, 6, 7][:per] if per == 8 else list(range(per))
    for s in range(nseg):
        for j in range(per):
            psi[s * per + order[j]] = starts[s] + span[s] * j / per
    return CutterLayout("new pattern", psi, ref.y, ref.gamma, ref.gage, ref.radius)


def csm_force(p, par: MinerParams):
    """Normal force and contact angle of one disc cutter (CSM, thesis eq. 1-2).

    Parameters
    ----------
    p : ndarray  [m]  penetration (values <= 0 give zero force)

    Returns
    -------
    F : ndarray  [N]  normal force, ``alpha`` : ndarray  [rad]
    """
    c = par.cutter
    Rc = c["diameter"] / 2
    pc = np.clip(p, 0.0, Rc)
    alpha = np.arccos((Rc - pc) / Rc)                                  # eq. (1)
    k = c["Cc"] * c["tip_width"] * Rc
    inner = par.ucs ** 2 * par.bts * c["spacing"] / np.sqrt(c["tip_width"] * Rc)
    # eq. (2): Cc Wt R alpha cbrt(inner / alpha) = Cc Wt R alpha^(2/3) cbrt(inner)
    F = k * np.cbrt(inner) * np.cbrt(alpha) ** 2
    return F, alpha


@dataclass(frozen=True)
class WheelLoads:
    """Total cutter loads on the wheel (N frame), batched.

    Attributes
    ----------
    force : ndarray, shape (B, 3)  [N]  sum of the cutter forces (Fx, Fy, Fz)
    moment : ndarray, shape (B, 3)  [N m]  their moment about the wheel centre O3
    penetration : ndarray, shape (B, n)  [m]  per cutter (0 out of contact)
    """

    force: np.ndarray
    moment: np.ndarray
    penetration: np.ndarray


class CutterModel:
    """Evaluates the cutter loads for a batch of configurations.

    Parameters
    ----------
    par : MinerParams
    layout : CutterLayout
    centre_op : ndarray, shape (3,) or (B, 3)  [m]
        Wheel centre in the operating configuration.
    dcm_T_op : ndarray, shape (3, 3) or (B, 3, 3)
        Columns: the carrier frame T's axes in N at the operating configuration.
    """

    def __init__(self, par: MinerParams, layout: CutterLayout, centre_op, dcm_T_op):
        self.par, self.layout = par, layout
        rC, nC, tC = layout.tips_C(), layout.normals_C(), layout.rolling_C()
        self.rC, self.nC, self.tC = rC, nC, tC
        # precomputed per-cutter products (the loads are sums over cutters, done as
        # matrix products in the wheel frame and rotated once)
        self.W = (rC[:, :, None] * nC[:, None, :]).reshape(len(rC), 9).T     # (9, n)
        self.rn = np.einsum("ni,ni->n", rC, nC)
        self.rxn = np.cross(rC, nC)
        self.rxt = np.cross(rC, tC)
        # one product each: [dc, Q] @ G gives the tip displacements along the normals,
        # [F, Fr] @ H the force and moment in C (negative: they act on the wheel)
        self.G = np.vstack([nC.T, self.W])                                    # (12, n)
        self.H = -np.block([[nC, self.rxn], [tC, self.rxt]])                 # (2n, 6)
        self._phi_cache = (None, None)
        self.centre_op = np.asarray(centre_op, float)
        self.dcm_T_op = np.asarray(dcm_T_op, float)
        if self.dcm_T_op.ndim == 3 and np.ptp(self.dcm_T_op, axis=0).max() == 0:
            self.dcm_T_op = self.dcm_T_op[0]      # one operating frame for the whole batch
        self.half_arc = np.radians(par.wheel["contact_arc_deg"]) / 2
        self.p0 = par.penetration
        c = par.cutter
        self.Rc = c["diameter"] / 2
        inner = par.ucs ** 2 * par.bts * c["spacing"] / np.sqrt(c["tip_width"] * self.Rc)
        self.kF = c["Cc"] * c["tip_width"] * self.Rc * np.cbrt(inner)

    def nominal_penetration(self, phi):
        """Nominal penetration of every cutter at wheel angle ``phi`` (B,) -> (B, n) [m]."""
        psiT = np.mod(self.layout.psi[None, :] - np.asarray(phi, float).reshape(-1, 1) + np.pi,
                      2 * np.pi) - np.pi
        inside = np.abs(psiT) < self.half_arc
        return np.where(inside, self.p0 * np.cos(psiT), 0.0), inside

    def _at_angle(self, ph):
        """Nominal penetrations, contact mask and operating DCM of C at angles ``ph``
        (the last shared angle is cached: RK4's two mid-step stages share it)."""
        key = ph.tobytes() if ph.size == 1 else None
        if key is not None and self._phi_cache[0] == key:
            return self._phi_cache[1]
        pnom, inside = self.nominal_penetration(ph)
        c, s = np.cos(ph), np.sin(ph)
        # operating-configuration DCM of C: T_op @ Ry(phi) (appendix: C = T rot(phi, T.y))
        Ry = np.zeros(ph.shape + (3, 3))
        Ry[..., 0, 0] = c; Ry[..., 0, 2] = s; Ry[..., 1, 1] = 1
        Ry[..., 2, 0] = -s; Ry[..., 2, 2] = c
        out = (pnom - self.rn, inside, np.matmul(self.dcm_T_op, Ry))
        if key is not None:
            self._phi_cache = (key, out)
        return out

    def __call__(self, phi, centre, dcm_C) -> WheelLoads:
        """Loads for wheel angles ``phi`` (B,), centres (B, 3) and wheel DCMs (B, 3, 3)."""
        phi = np.asarray(phi, float)
        shared = phi.ndim == 1 and self.dcm_T_op.ndim == 2 and np.ptp(phi) == 0
        ph = phi[:1] if shared else phi           # one wheel angle for the whole batch
        p0, inside, C_op = self._at_angle(ph)
        # tip displacement projected on the nominal normal:
        #   (x - x_op).n_op + r^T (C^T C_op) n - r.n
        B = len(centre)
        X = np.empty((B, 12))
        if shared:
            C_op = C_op[0]
            X[:, 3:] = np.matmul(np.swapaxes(dcm_C, -1, -2), C_op).reshape(-1, 9)
            X[:, :3] = (centre - self.centre_op) @ C_op
        else:
            X[:, 3:] = np.matmul(np.swapaxes(dcm_C, -1, -2), C_op).reshape(-1, 9)
            X[:, :3] = np.einsum("bji,bj->bi", C_op, centre - self.centre_op)
        pen = X @ self.G
        pen += p0
        np.clip(pen, 0.0, self.Rc, out=pen)
        pen *= inside
        cos_a = (self.Rc - pen) / self.Rc
        alpha = np.arccos(cos_a)                                   # eq. (1)
        n = pen.shape[1]
        FF = np.empty((B, 2 * n))
        F = FF[:, :n]
        np.cbrt(alpha, out=F)
        F *= F
        F *= self.kF                                               # eq. (2), normal force
        # tan(alpha/2) F, eq. (3)
        np.multiply(F, np.sqrt((1 - cos_a) / (1 + cos_a)), out=FF[:, n:])
        fm = FF @ self.H                                           # (B, 6): f_C, m_C
        loads = np.matmul(dcm_C, fm.reshape(B, 2, 3).transpose(0, 2, 1))     # (B, 3, 2)
        return WheelLoads(loads[:, :, 0], loads[:, :, 1], pen)
