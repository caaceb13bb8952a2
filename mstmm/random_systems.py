"""Random spatial multibody systems: the property-based tests and the robustness benchmark.

A system as a new user would write it: ``n`` rigid bodies with full inertia tensors
(masses 5-200 kg), elastic hinges with rotated frames (translational stiffnesses
1e5-1e7 N/m, rotational 1e4-1e6 N m/rad, log-uniform), a random tree plus loop-closing
hinges, and hinges to the ground.  A body whose tree hinge goes to the ground starts a
new part, so parts that meet only at the ground (two machines on one floor) occur.
"""

from __future__ import annotations

import numpy as np

from mstmm.elements import GROUND, Hinge, RigidBody
from mstmm.system import System

__all__ = ["random_system"]


def _rotation(rng) -> np.ndarray:
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(R))
    if np.linalg.det(Q) < 0:
        Q[:, 0] = -Q[:, 0]
    return Q


def random_system(seed, n_bodies: int = 6, *, n_loops: int = 1, p_ground: float = 0.15,
                  grounded: bool = True, chain: bool = False, mass=(5.0, 200.0),
                  k=(1e5, 1e7), kr=(1e4, 1e6)) -> System:
    """A random system of ``n_bodies`` rigid bodies.

    Parameters
    ----------
    seed : int or numpy Generator
    n_loops : int
        Extra hinges that close loops (between two bodies, or a body and the ground).
    p_ground : float
        Probability that a body's tree hinge goes to the ground (a new part).
    chain : bool
        Every body hangs from the previous one (the deepest tree; ``p_ground`` unused).
    grounded : bool
        ``False``: no hinge to the ground at all (a free-floating system with six
        rigid-body modes).
    mass, k, kr : (float, float)
        Ranges of the masses [kg] (uniform) and of the translational [N/m] and
        rotational [N m/rad] stiffnesses (log-uniform).
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    els = []
    cms = []
    for i in range(n_bodies):
        m = float(rng.uniform(*mass))
        size = (m / 7800.0) ** (1 / 3)                 # a steel block of that mass
        Q = _rotation(rng)
        a, b, c = size * rng.uniform(0.5, 2.0, 3)        # a box: a realizable inertia
        J = Q @ np.diag(m / 12 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])) @ Q.T
        J = 0.5 * (J + J.T)
        cm = rng.uniform(-1.0, 1.0, 3)
        cms.append(cm)
        els.append(RigidBody(i + 1, f"body {i + 1}", mass=m, cm=cm, inertia=J))

    def hinge(hid, a, b):
        pa = cms[a - 1]
        pb = cms[b - 1] if b != GROUND else pa + rng.normal(0, 0.3, 3)
        at = pa + rng.uniform(0.3, 0.7) * (pb - pa)
        ks = np.exp(rng.uniform(*np.log(k), 3))
        krs = np.exp(rng.uniform(*np.log(kr), 3))
        return Hinge(hid, between=(a, b), name=f"hinge {hid}", at=at, k=ks, kr=krs,
                     frame=_rotation(rng))

    hid = 100 if n_bodies < 100 else 10 ** len(str(n_bodies))   # above every body id
    for i in range(n_bodies):
        if i == 0:
            to = GROUND if grounded else None
        elif chain:
            to = i
        else:
            to = GROUND if (grounded and rng.random() < p_ground) else int(rng.integers(1, i + 1))
        if to is None:
            continue
        hid += 1
        els.append(hinge(hid, to, i + 1) if to != GROUND else hinge(hid, i + 1, GROUND))
    for _ in range(n_loops):
        a = int(rng.integers(1, n_bodies + 1))
        choices = [b for b in range(1, n_bodies + 1) if b != a]
        if grounded and rng.random() < 0.3 or not choices:
            b = GROUND if grounded else None
        else:
            b = int(rng.choice(choices))
        if b is None:
            continue
        hid += 1
        els.append(hinge(hid, a, b))
    name = f"random {n_bodies}-body system (seed {seed if not isinstance(seed, np.random.Generator) else 'rng'})"
    return System(elements=els, name=name)
