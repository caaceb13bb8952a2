"""Centrifugal bending of the fly-cutting head and the static tool-tip offset along z.

Ambient paper sec. 2.3: the tool holder's centroid lies below the head's mid-plane, so its
centrifugal force bends the head upwards, the more the faster it turns. The head is a
stepped beam of ``n`` equal sections of length ``d`` along the radius; the deflections
satisfy the finite-difference equation (eq. 11)

    z_{i+1} - 2 z_i + z_{i-1} = d^2 M_i / EI_i

with zero slope at the head's centre (eq. 12, ``(z_1 - z_{-1}) / (2 d) = 0``, the head
being symmetric), marched outwards from the centre ("by iterative computation").

Geometry and loads from the bundled model file (nothing hard-coded):

* the hub (body 33, r <= r_h) is rigid (``M / EI = 0``); the arm carrying the tool holder
  is beam 45 (from r_h to R = 325 mm; its mirror, beam 47, carries the balance holder, so
  the head is symmetric and eq. 12 holds), with bending stiffness ``E Iy`` out of plane;
* the tool holder (body 29, mass ``m``, centroid at radius ``r_c``, height ``z_c``) is
  clamped at the arm's end (hinge 30, at the arm's mid-plane height ``z_a``): its
  centrifugal force ``F = m r_c Omega^2`` acts radially at ``e = z_a - z_c`` below the
  arm's axis, so it loads the arm with an axial force (no bending) and a constant moment
  ``M = F e`` all along the arm; the arm's own centrifugal load is axial (on its axis);
* the diamond tip is on the holder at the arm's end radius, so its z offset is the
  arm end's deflection (the holder's rotation moves it along x only).

The closed-form solution of the same beam equation, ``EI z'' = M`` with ``z = z' = 0`` at
the rigid hub, is ``z(r) = M (r - r_h)^2 / (2 EI)`` on the arm; :func:`closed_form` gives
it and the tests compare the FDM with it as the mesh is refined.

References
----------
.. [1] ambient paper sec. 2.3, eq. 11-12 and Fig. 5 (partition of the cutterhead).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scenarios import engine as eng
from scenarios import reference as ref

__all__ = ["HeadGeometry", "head_geometry", "fdm_deflection", "closed_form", "BendingResult",
           "run_bending", "write_outputs"]


@dataclass(frozen=True)
class HeadGeometry:
    """The head arm and its holder, from the model file (SI units).

    Attributes
    ----------
    r_hub, r_tip : float  [m]   arm from the rigid hub's edge to the head's rim
    EI : float  [N m^2]         arm bending stiffness out of the head's plane (E Iy)
    holder_mass : float  [kg]
    r_holder : float  [m]       radius of the holder's centroid
    eccentricity : float  [m]   arm axis height minus holder centroid height
    source : str
    """

    r_hub: float
    r_tip: float
    EI: float
    holder_mass: float
    r_holder: float
    eccentricity: float
    source: str = ""

    def moment(self, rpm) -> np.ndarray:
        """Bending moment on the arm [N m]: ``m r_c Omega^2 e``."""
        om = np.asarray(rpm, float) * 2 * np.pi / 60
        return self.holder_mass * self.r_holder * om ** 2 * self.eccentricity


def head_geometry(system=None) -> HeadGeometry:
    """:class:`HeadGeometry` of the bundled model (hub 33, arm 45, holder 29, hinge 30)."""
    s = system or eng.ufcmt_system()
    el = {getattr(e, "id", None): e for e in s.elements}
    hub, arm, holder, clamp = el[33], el[45], el[29], el[30]
    axis = np.asarray(hub.cm, float)[:2]
    r = lambda p: float(np.hypot(*(np.asarray(p, float)[:2] - axis)))   # noqa: E731
    r0, r1 = sorted((r(arm.start), r(arm.end)))
    z_arm = 0.5 * (float(arm.start[2]) + float(arm.end[2]))
    if abs(float(clamp.at[2]) - z_arm) > 1e-9 or abs(r(clamp.at) - r1) > 1e-9:
        raise ValueError("hinge 30 is not at the end of arm 45 on its axis; the bending "
                         "scenario's load model does not apply")
    return HeadGeometry(r_hub=r0, r_tip=r1, EI=float(arm.E * arm.Iy),
                        holder_mass=float(holder.mass), r_holder=r(holder.cm),
                        eccentricity=z_arm - float(holder.cm[2]),
                        source="model file: hub 33 (axis), beam 45 (E, Iy, radii), body 29 "
                               "(mass, centroid), hinge 30 (clamp at the arm end)")


def fdm_deflection(geom: HeadGeometry, rpm: float, n: int = 130):
    """Deflection of the head along the radius by the FDM of eq. 11-12.

    Parameters
    ----------
    geom : HeadGeometry
    rpm : float  [1/min]
    n : int
        Sections from the centre to the rim (``d = R / n``).

    Returns
    -------
    r : ndarray, shape (n + 1,)  [m]   node radii, ``r_i = i d``
    z : ndarray, shape (n + 1,)  [m]   deflections (up), ``z_0 = 0`` at the centre

    Notes
    -----
    ``M_i / EI_i`` is 0 on the rigid hub and ``M / EI`` on the arm; a node on the junction
    takes the mean of the two sides (the jump's midpoint value, which keeps the scheme
    first-order there; it is exact for a constant curvature).
    """
    if n < 2:
        raise ValueError(f"need at least 2 sections, got {n}")
    d = geom.r_tip / n
    r = np.arange(n + 1) * d
    kappa = np.where(r > geom.r_hub, geom.moment(rpm) / geom.EI, 0.0)
    on_junction = np.isclose(r, geom.r_hub, rtol=0, atol=1e-12)
    kappa[on_junction] = 0.5 * geom.moment(rpm) / geom.EI
    z = np.zeros(n + 1)
    z[1] = 0.5 * d * d * kappa[0]                  # eq. 12: z_{-1} = z_1 in eq. 11 at i = 0
    for i in range(1, n):
        z[i + 1] = 2 * z[i] - z[i - 1] + d * d * kappa[i]        # eq. 11
    return r, z


def closed_form(geom: HeadGeometry, rpm, r=None):
    """``z(r) = M (r - r_h)^2 / (2 EI)`` on the arm, 0 on the hub [m]; at the rim if
    ``r`` is None."""
    r = geom.r_tip if r is None else np.asarray(r, float)
    return geom.moment(rpm) * np.clip(r - geom.r_hub, 0, None) ** 2 / (2 * geom.EI)


@dataclass
class BendingResult:
    """Tool-tip offset along z against spindle speed, FDM and closed form."""

    geom: HeadGeometry
    rpm: np.ndarray
    tip_fdm: np.ndarray            # [m]
    tip_exact: np.ndarray          # [m]
    n: int
    info: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        i280 = int(np.argmin(np.abs(self.rpm - 280.0)))
        rel = np.abs(self.tip_fdm - self.tip_exact) / np.where(self.tip_exact > 0,
                                                               self.tip_exact, 1.0)
        g = self.geom
        return {"scenario": "bending", "sections": self.n,
                "rpm": self.rpm.tolist(), "tip_offset_z_fdm_m": self.tip_fdm.tolist(),
                "tip_offset_z_closed_form_m": self.tip_exact.tolist(),
                "max_rel_difference": float(np.max(rel)),
                "tip_offset_z_at_paper_speeds_um": {
                    f"{s:g}": float(fdm_deflection(g, s, self.n)[1][-1] * 1e6)
                    for s in ref.SPINDLE_SPEEDS_RPM},
                "tip_offset_z_280rpm_m": float(self.tip_fdm[i280]),
                "geometry": {"r_hub_m": g.r_hub, "r_tip_m": g.r_tip, "EI_n_m2": g.EI,
                             "holder_mass_kg": g.holder_mass, "r_holder_m": g.r_holder,
                             "eccentricity_m": g.eccentricity, "source": g.source},
                **self.info}

    def plot(self, path=None, show_plot=False):
        plt = eng.pyplot(show_plot)
        fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
        ax[0].plot(self.rpm, self.tip_fdm * 1e6, "o", ms=3, label=f"FDM, eq. 11-12 ({self.n} sections)")
        ax[0].plot(self.rpm, self.tip_exact * 1e6, "-", lw=1, label="closed form M (R - r_h)^2 / 2EI")
        for s in ref.SPINDLE_SPEEDS_RPM:
            ax[0].axvline(s, color="0.8", lw=0.8)
        ax[0].set(xlabel="spindle speed [rpm]", ylabel="tool-tip offset along z [um]",
                  title="centrifugal bending of the head (ambient paper 2.3)")
        ax[0].legend(fontsize=8)
        ax[0].grid(alpha=0.3)
        for s in ref.SPINDLE_SPEEDS_RPM:
            r, z = fdm_deflection(self.geom, s, self.n)
            ax[1].plot(r * 1e3, z * 1e6, label=f"{s:g} rpm (FDM)")
            ax[1].plot(r * 1e3, closed_form(self.geom, s, r) * 1e6, "k:", lw=0.8)
        ax[1].axvline(self.geom.r_hub * 1e3, color="0.6", ls="--", lw=0.8, label="hub edge")
        ax[1].set(xlabel="radius [mm]", ylabel="deflection [um]",
                  title="deflection along the arm (dotted: closed form)")
        ax[1].legend(fontsize=8)
        ax[1].grid(alpha=0.3)
        return eng.finish_figure(fig, path, show_plot)


def run_bending(rpm=None, *, n: int = 130, system=None) -> BendingResult:
    """Tool-tip offset [m] by the FDM and the closed form at speeds ``rpm`` (default 0 to
    400 rpm in steps of 20); ``n`` sections from the centre to the rim."""
    rpm = np.arange(0.0, 401.0, 20.0) if rpm is None else np.asarray(rpm, float)
    g = head_geometry(system)
    fdm = np.array([fdm_deflection(g, s, n)[1][-1] for s in rpm])
    return BendingResult(g, rpm, fdm, closed_form(g, rpm), n)


def write_outputs(res: BendingResult, out_dir) -> dict:
    """Write ``bending.csv``, ``bending.png`` and ``bending.json``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    np.savetxt(out / "bending.csv", np.column_stack([res.rpm, res.tip_fdm, res.tip_exact]),
               delimiter=",", header="rpm,tip_offset_z_fdm_m,tip_offset_z_closed_form_m",
               comments="")
    res.plot(out / "bending.png")
    doc = res.to_json()
    doc["files"] = ["bending.csv", "bending.png"]
    (out / "bending.json").write_text(json.dumps(doc, indent=1))
    return doc
