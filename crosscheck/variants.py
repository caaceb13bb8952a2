"""Turned variants of the models: the same machine, turned away from the global axes.

The bundled models are built along the global axes: their bodies have no products of
inertia, their hinge frames are the identity or quarter turns, their beams lie along an
axis.  An engine (or a generator) that is right only there would pass every case on
them.  A variant turned by :data:`TURN_ANGLE` about :data:`TURN_AXIS` has full inertia
tensors, turned hinge frames and oblique beams, and the same physics, so every case
must pass on it as well (``mstmm.transform.rotated``; found necessary: exudyn's default
differentiation step moved the turned UFCMT by 0.23 % while the unturned one did not
move).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

__all__ = ["TURN_AXIS", "TURN_ANGLE", "turned_system", "turned_model_file"]

#: the turn of every variant: 0.7 rad (40 degrees) about an axis of no symmetry
TURN_AXIS = (1.0, 2.0, 3.0)
TURN_ANGLE = 0.7


def _centre(system) -> np.ndarray:
    """Middle of the model's reference points (the turn is about it)."""
    pts = [h.at for h in system.hinges]
    for b in system.bodies:
        pts += [b.start, b.end] if b.is_beam else [b.cm]
    pts = np.array(pts, float)
    return 0.5 * (pts.min(0) + pts.max(0))


def turned_system(system, angle: float = TURN_ANGLE, axis=TURN_AXIS):
    """``system`` turned by ``angle`` [rad] about ``axis`` through its centre."""
    from mstmm.transform import rotated, rotation_matrix
    return rotated(system, rotation_matrix(axis, angle), about=_centre(system),
                   name=f"{system.name} (turned {angle:g} rad about {list(axis)})")


def turned_model_file(path, out_dir=None, angle: float = TURN_ANGLE, axis=TURN_AXIS) -> Path:
    """Write the turned variant of the model file ``path`` as ``<stem>_turned.toml`` in
    ``out_dir`` (default: a new temporary folder) and return its path.  It is a model
    file like any other, so every engine (the FMU build included) reads it."""
    from mstmm.modelfile import dump_model, load_model
    path = Path(path)
    out = Path(out_dir) if out_dir else Path(tempfile.mkdtemp(prefix="crosscheck_turned_"))
    out.mkdir(parents=True, exist_ok=True)
    system = turned_system(load_model(path), angle, axis)
    return dump_model(system, out / f"{path.stem}_turned.toml",
                      header=f"crosscheck variant: {path.name} turned by {angle:g} rad "
                             f"about {list(axis)} through its centre "
                             "(crosscheck.variants); not a bundled model")
