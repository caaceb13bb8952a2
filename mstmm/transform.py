"""Rigid motions of a whole model: the same machine placed and turned differently.

A model's physics does not depend on where it stands or how it is turned in the global
frame; its natural frequencies, the count of its modes and its responses in turned
directions must not change.  :func:`rotated` builds the turned model so that engines
(MSTMM, exudyn) can be checked for that invariance, and so that a model whose bodies
have products of inertia and whose hinges have turned frames is easy to make from one
that has neither.
"""

from __future__ import annotations

import dataclasses
from typing import Optional

import numpy as np

from mstmm.elements import Beam, Hinge, ModelError, RigidBody, check_rotation

__all__ = ["rotation_matrix", "rotated"]


def rotation_matrix(axis, angle_rad: float) -> np.ndarray:
    """Rotation matrix (Rodrigues) of ``angle_rad`` [rad] about ``axis`` (any length > 0)."""
    a = np.asarray(axis, dtype=float)
    n = np.linalg.norm(a)
    if a.shape != (3,) or not np.isfinite(n) or n == 0:
        raise ValueError(f"axis must be a non-zero 3-vector, got {axis!r}")
    a = a / n
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle_rad) * K + (1.0 - np.cos(angle_rad)) * (K @ K)


def _box_after(bounds: np.ndarray, R: np.ndarray, o: np.ndarray) -> np.ndarray:
    """Axis-aligned box of the turned corners of ``bounds``: it contains the body's
    material after the motion, so a body realizable in its own box stays realizable."""
    lo, hi = np.asarray(bounds, float)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    c = (corners - o) @ R.T + o
    return np.array([c.min(0), c.max(0)])


def rotated(system, R, about=(0.0, 0.0, 0.0), name: Optional[str] = None):
    """The model turned rigidly by ``R`` about the point ``about`` [m].

    Every position (centres of mass, beam ends, hinge points, named points) becomes
    ``about + R (p - about)``; every frame ``R F``; every inertia tensor ``R I R^T`` (so a
    body with principal axes along the global axes gets products of inertia); every
    input and output direction ``R d``.  Stiffnesses and dampers are given in the hinge
    frames and are unchanged.  A body's ``bounds`` becomes the axis-aligned box of its
    turned box (it contains the same material; a box check that the looser box no longer
    passes, which a body that passed in its own box cannot do, drops the bounds).

    Parameters
    ----------
    system : mstmm.System
    R : array_like, shape (3, 3)
        A proper rotation (checked).
    about : array_like, shape (3,)  [m]
    name : str, optional
        Name of the turned model (default: the original name with ``" (rotated)"``).

    Returns
    -------
    mstmm.System
    """
    R = check_rotation(np.asarray(R, dtype=float), "rotation", "R")
    o = np.asarray(about, dtype=float)

    def p(v):
        return o + R @ (np.asarray(v, float) - o)

    els = []
    for el in system.elements:
        if isinstance(el, RigidBody):
            ch = dict(cm=p(el.cm), inertia=R @ el.inertia @ R.T)
            if el.bounds is not None:
                ch["bounds"] = _box_after(el.bounds, R, o)
            try:
                els.append(dataclasses.replace(el, **ch))
            except ModelError:
                ch["bounds"] = None
                els.append(dataclasses.replace(el, **ch))
        elif isinstance(el, Beam):
            els.append(dataclasses.replace(el, start=p(el.start), end=p(el.end),
                                           frame=R @ el.frame, y_axis=None))
        elif isinstance(el, Hinge):
            els.append(dataclasses.replace(el, at=p(el.at), frame=R @ el.frame))
        else:                                   # pragma: no cover - no other element kinds
            raise TypeError(f"element {el.id}: cannot rotate a {type(el).__name__}")
    points = [dataclasses.replace(q, at=p(q.at)) for q in system.points]
    inputs = [dataclasses.replace(i, direction=R @ i.direction) for i in system.inputs]
    outputs = [dataclasses.replace(q, direction=R @ q.direction) for q in system.outputs]
    return system.replace(elements=tuple(els), points=tuple(points), inputs=tuple(inputs),
                          outputs=tuple(outputs),
                          name=name or f"{system.name} (rotated)")
