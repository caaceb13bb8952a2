"""A hand assembly of the miner's linearised equations, independent of sympy.

The sympy derivation (:mod:`miner.model`) is checked against this module, which writes
the same four rigid bodies with plain numpy from the physical parameters alone:

* **kinematics** by rotation matrices, in the appendix's order (``P = A rot(thetap, y)``,
  ``D = P rot(e, x)``, ``B = D rot(theta, y)``, ``T = B rot(tw, z)``, ``C = T rot(phi,
  y)``; ``O4 = z N.z + zp P.z``, ``O2 = O4 - L2 B.z``, ``O3 = O2 - L3 B.z``);
* **mass matrix** ``M = sum_b m_b Jv_b^T Jv_b + Jw_b^T (R_b I_b R_b^T) Jw_b`` from the
  velocity Jacobians of the centres of mass and the angular-velocity Jacobians of the
  body frames, written out by hand (each generalised speed turns a body about a known
  axis or moves it along one);
* **stiffness matrix** ``K``: the springs' diagonal plus the Hessian of the gravity
  potential ``g sum_b m_b y_b(q)``, by central differences of the hand-written
  potential (step 1e-4 rad/m: truncation ~1e-9 and round-off ~1e-10 relative to K);
* **damping matrix** ``C``: the dampers act on their own coordinates (the appendix's
  force list applies each damper torque and its reaction to the two frames it joins),
  so ``C`` is diagonal.

Nothing here calls :mod:`miner.model`: python-control's modal check
(:func:`miner.modal.control_modes`) and the reference dampings (:func:`reference_dampings`)
rest on this assembly.

References
----------
Thesis (TRITA SCI-GRU 2020:272), appendix 10.1 (frames, points, bodies, potential);
section 6.6, eq. (8)-(10).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: coordinates, as miner.model.Q_NAMES (repeated here: this module imports no sympy code)
Q_ORDER = ("z", "e", "theta", "zp", "thetap", "tw", "phi")
#: spring and damper of each coordinate (thesis appendix, force list)
SPRING_OF = {"z": "k1", "e": "ke", "theta": "k2", "zp": "k4", "thetap": "k4p", "tw": "kt"}
DAMPER_OF = {"z": "c1", "e": "ce", "theta": "c2", "zp": "c4p", "thetap": "cthp", "tw": "ctw"}
_EX, _EY, _EZ = np.eye(3)


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


@dataclass(frozen=True)
class Configuration:
    """Frames (columns: axes in N) and points [m] of the four bodies at ``q``."""

    P: np.ndarray
    D: np.ndarray
    B: np.ndarray
    T: np.ndarray
    C: np.ndarray
    O1: np.ndarray
    O4: np.ndarray
    O2: np.ndarray
    O3: np.ndarray


def configuration(values, q) -> Configuration:
    """Forward kinematics at ``q = [z, e, theta, zp, thetap, tw, phi]`` [m, rad]."""
    z, e, th, zp, thp, tw, phi = (float(x) for x in q)
    P = _ry(thp)
    D = P @ _rx(e)
    B = D @ _ry(th)
    T = B @ _rz(tw)
    C = T @ _ry(phi)
    O1 = z * _EZ
    O4 = O1 + zp * P[:, 2]
    O2 = O4 - values["L2"] * B[:, 2]
    O3 = O2 - values["L3"] * B[:, 2]
    return Configuration(P, D, B, T, C, O1, O4, O2, O3)


def mass_matrix(values, q) -> np.ndarray:
    """Mass matrix, shape (7, 7), in :data:`Q_ORDER` [kg, kg m, kg m^2]."""
    v = values
    c = configuration(v, q)
    n = 7
    iz, ie, ith, izp, ithp, itw, iphi = range(n)
    # angular-velocity Jacobians (columns: the axis each generalised speed turns about)
    wP = np.zeros((3, n)); wP[:, ithp] = _EY
    wB = wP.copy(); wB[:, ie] = c.P[:, 0]; wB[:, ith] = c.D[:, 1]
    wT = wB.copy(); wT[:, itw] = c.B[:, 2]
    wC = wT.copy(); wC[:, iphi] = c.T[:, 1]
    # velocity Jacobians of the centres of mass
    v1 = np.zeros((3, n)); v1[:, iz] = _EZ
    v4 = v1.copy(); v4[:, izp] = c.P[:, 2]; v4[:, ithp] = np.cross(_EY, c.O4 - c.O1)
    v2 = v4 + np.cross(wB.T, c.O2 - c.O4).T
    v3 = v4 + np.cross(wB.T, c.O3 - c.O4).T
    M = v["m1"] * v1.T @ v1
    for m, Jv, Jw, R, I in (
            (v["m4"], v4, wP, c.P, (v["I40"], v["I44"], v["I41"])),
            (v["m2"], v2, wT, c.T, (v["I11"], v["I2"], v["I12"])),
            (v["m3"], v3, wC, c.C, (v["I30"], v["I3"], v["I30"]))):
        M = M + m * Jv.T @ Jv + Jw.T @ (R @ np.diag(I) @ R.T) @ Jw
    return (M + M.T) / 2


def gravity_potential(values, q) -> float:
    """``g (m2 y_O2 + m3 y_O3 + m4 y_O4)`` [J] (the rear part moves along N.z only)."""
    c = configuration(values, q)
    v = values
    return v["g"] * (v["m2"] * c.O2[1] + v["m3"] * c.O3[1] + v["m4"] * c.O4[1])


def stiffness_matrix(values, q, h: float = 1e-4) -> np.ndarray:
    """``K`` at ``q`` (an equilibrium), shape (7, 7) [N/m, N, N m/rad].

    Springs on the diagonal plus the gravity Hessian by central differences of
    :func:`gravity_potential` (second-order stencil, step ``h``).
    """
    n = 7
    q = np.asarray(q, float)
    H = np.zeros((n, n))
    V0 = gravity_potential(values, q)
    for i in range(n):
        for j in range(i, n):
            if i == j:
                d = np.zeros(n); d[i] = h
                H[i, i] = (gravity_potential(values, q + d) - 2 * V0
                           + gravity_potential(values, q - d)) / h ** 2
            else:
                di = np.zeros(n); di[i] = h
                dj = np.zeros(n); dj[j] = h
                H[i, j] = H[j, i] = (gravity_potential(values, q + di + dj)
                                     - gravity_potential(values, q + di - dj)
                                     - gravity_potential(values, q - di + dj)
                                     + gravity_potential(values, q - di - dj)) / (4 * h * h)
    K = np.diag([values[SPRING_OF[n_]] if n_ in SPRING_OF else 0.0 for n_ in Q_ORDER])
    return K + H


def damping_matrix(dampings) -> np.ndarray:
    """``C``, shape (7, 7) [N s/m, N m s/rad]: each damper on its own coordinate."""
    return np.diag([dampings[DAMPER_OF[n]] if n in DAMPER_OF else 0.0 for n in Q_ORDER])


def reference_dampings(values, q_op, ratio: float) -> dict:
    """Dampings ``c_i = 2 ratio sqrt(k_i M_ii)`` of the machine whose stiffnesses are
    ``values`` (``M_ii``: the mass matrix's diagonal at the operating point ``q_op``)
    [N s/m, N m s/rad]."""
    M = mass_matrix(values, q_op)
    return {DAMPER_OF[n]: 2 * ratio * math.sqrt(values[SPRING_OF[n]] * M[i, i])
            for i, n in enumerate(Q_ORDER) if n in DAMPER_OF}


@dataclass(frozen=True)
class Assembled:
    """``M``, ``K``, ``C`` of the hand assembly at the operating point, shape (7, 7)."""

    M: np.ndarray
    K: np.ndarray
    C: np.ndarray
    q_op: np.ndarray


def assemble(par) -> Assembled:
    """The hand assembly of a :class:`miner.params.MinerParams` at its operating point
    (gravity equilibrium; the dampings are the case's, see
    :meth:`miner.params.MinerParams.damping`)."""
    q = np.array([0.0, par.tilt, par.swing, 0.0, 0.0, 0.0, 0.0])
    return Assembled(mass_matrix(par.values, q), stiffness_matrix(par.values, q),
                     damping_matrix(par.damping()), q)
