"""mstmm -- the transfer matrix method for multibody systems (the "Rui method").

Linear spatial vibration of trees and closed loops of rigid bodies, elastic hinges and
Euler-Bernoulli beams, in the frequency domain.

Conventions (written once, used everywhere)
-------------------------------------------
Units
    SI throughout: m, kg, s, N, rad.  Frequencies inside the library are angular
    (``omega`` [rad/s]) unless a name ends in ``_hz``.
Frames
    One global right-handed frame (the machine frame).  Element frames (hinge axes,
    beam principal axes) are proper rotations ``R`` (orthonormal, det +1) whose
    *columns* are the local axes expressed in the global frame, so
    ``v_global = R @ v_local``.
State vector
    At a connection point the 12-entry state vector in modal coordinates is::

        Z = [X, Y, Z, Theta_x, Theta_y, Theta_z, M_x, M_y, M_z, Q_x, Q_y, Q_z]

    (displacement, small rotation, internal moment, internal force), all in the
    global frame (``mstmm.STATE_LABELS``).
Transfer direction
    Every element has input ends ``I_1 .. I_N`` and one output end ``O``; state vectors
    are transferred from the leaves (free ends, cuts) toward the root (the ground
    boundary).  At a junction between a leafward element ``a`` (its output) and a
    rootward element ``b`` (its input), ``Q`` and ``M`` are the force and moment that
    ``a`` exerts on ``b``.  Hence a rigid body receives ``+Q_I`` at each input and
    ``-Q_O`` at its output (Rui's eq. 14), and a free end has ``M = Q = 0``.
Cuts
    Cutting the junction between body ``i`` and hinge ``j`` leaves the hinge end with
    the boundary state ``Z_cut`` and gives body ``i`` a new input with state
    ``C @ Z_cut``, ``C = diag(I_6, -I_6)`` (waviness paper eq. 11): same motion,
    opposite internal force.
Kinematics
    A point ``P`` of a rigid body whose first input end ``I_1`` moves by ``(r, theta)``
    moves by ``r_P = r - l~ theta`` with ``l = P - I_1`` and ``l~`` the skew matrix of
    ``l`` (``l~ @ v = l x v``).  The geometric equations of a multi-input body are
    ``H_1 Z_I1 = H_r Z_Ir`` with ``H_r = [[I, l~_r, 0, 0], [0, I, 0, 0]]`` (eq. 3-4).
Harmonic time dependence
    ``x(t) = Re(X exp(i omega t))``; damping enters as complex stiffness
    ``k + i omega c``.

References
----------
.. [1] X. Rui, G. Wang, J. Zhang, *Transfer Matrix Method for Multibody Systems:
       Theory and Applications*, Wiley, 2018.
.. [2] "Research on the dynamic characteristics of the ultra-precision fly cutting
       machine tool and its influence on the mid-frequency waviness of the surface"
       (the "waviness paper"), section 2, eq. 1-27.
.. [3] J. Ding et al., "Dynamic modeling of ultra-precision fly cutting machine tool
       and the effect of ambient vibration on its tool tip response", Int. J. Extrem.
       Manuf. 2 (2020) 025301 (the "ambient-vibration paper"), section 2.
"""

from mstmm.elements import Beam, Hinge, RigidBody, STATE_LABELS, GROUND
from mstmm.system import System, NamedPoint, Input, Output

__all__ = [
    "Beam",
    "Hinge",
    "RigidBody",
    "STATE_LABELS",
    "GROUND",
    "System",
    "NamedPoint",
    "Input",
    "Output",
]

__version__ = "0.1.0"
