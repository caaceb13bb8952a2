"""Mode-shape targets of a calibration and the measures they use.

A :class:`ShapeTarget` asks that a measured mode carry a share of its kinetic energy in
some bodies and directions (waviness paper 3.3: "mode 12: the fly cutting head moving
along z"); :func:`mac` compares shapes (mass-weighted MAC).  Used by
:mod:`mstmm.calibrate`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mstmm.elements import ModelError

_DOF_DIRS = {"r_x": "x", "r_y": "y", "r_z": "z",
             "theta_x": "rx", "theta_y": "ry", "theta_z": "rz"}


#: the fit's shape penalties aim this far (in kinetic-energy fraction) inside each target,
#: since a penalty only approaches its limit; the verdict uses the target itself
SHAPE_MARGIN = 0.01


@dataclass(frozen=True)
class ShapeTarget:
    """Test mode ``mode`` (1-based; its model mode is the one paired with it) must carry
    at least ``min_fraction`` and at most ``max_fraction`` of its kinetic energy in
    ``body`` along/about ``directions`` (``x y z rx ry rz``), e.g. waviness paper 3.3:
    mode 12 = the fly-cutting head moving along z.  ``body`` is an element id or a tuple
    of them (rigid bodies and beams: a beam counts with all its nodes), e.g. the whole
    head (hub and arms).  A penalty ``weight * (shortfall or excess)`` steers the fit;
    the final model must meet the target (a constraint)."""

    mode: int
    body: object
    directions: tuple
    min_fraction: float = 0.0
    weight: float = 1.0
    max_fraction: float = 1.0

    def __post_init__(self):
        ids = (self.body,) if isinstance(self.body, (int, np.integer)) else tuple(self.body)
        if not ids or not all(isinstance(b, (int, np.integer)) for b in ids):
            raise ModelError(f"must be an element id or a list of them, got {self.body!r}",
                             element=f"shape target of mode {self.mode}", field="body")
        object.__setattr__(self, "body", int(ids[0]) if len(ids) == 1 else
                           tuple(int(b) for b in ids))
        if (0.0 < self.min_fraction and self.max_fraction < 1.0
                and self.max_fraction - self.min_fraction < 2 * SHAPE_MARGIN):
            raise ModelError(f"max_fraction - min_fraction must be at least "
                             f"{2 * SHAPE_MARGIN:g} (the fit aims {SHAPE_MARGIN:g} inside "
                             f"each limit), got [{self.min_fraction}, {self.max_fraction}]",
                             element=f"shape target of mode {self.mode}",
                             field="max_fraction")
        if not (0.0 <= self.min_fraction <= self.max_fraction <= 1.0):
            raise ModelError(f"need 0 <= min_fraction <= max_fraction <= 1, got "
                             f"{self.min_fraction}, {self.max_fraction}",
                             element=f"shape target of mode {self.mode}",
                             field="min_fraction")
        if self.mode < 1:
            raise ModelError(f"mode numbers start at 1, got {self.mode}",
                             element=f"shape target of mode {self.mode}", field="mode")

    def violation(self, q, margin: float = 0.0) -> float:
        """``max(0, min - q) + max(0, q - max)`` (0 when met); the fit's penalty aims
        ``margin`` inside the limits, so that the target is met, not just approached."""
        lo = min(self.min_fraction + margin, 1.0) if self.min_fraction > 0 else 0.0
        hi = max(self.max_fraction - margin, 0.0) if self.max_fraction < 1 else 1.0
        return max(0.0, lo - q) + max(0.0, q - hi)

    def describe(self) -> str:
        lim = [f">= {self.min_fraction:.0%}"] if self.min_fraction > 0 else []
        lim += [f"<= {self.max_fraction:.0%}"] if self.max_fraction < 1 else []
        return " and ".join(lim) or "any"


def _shape_mask(labels, body, directions):
    """DOFs of ``body`` (an id or a tuple of ids; a beam with all its nodes) along
    ``directions``; labels are ``body <id> <dof>`` or ``beam <id> node <k> <dof>``."""
    ids = {body} if isinstance(body, (int, np.integer)) else set(body)
    mask = np.zeros(len(labels), bool)
    for i, lab in enumerate(labels):
        parts = lab.split()
        if (len(parts) == 3 and parts[0] == "body") or (len(parts) == 5 and parts[0] == "beam"):
            if int(parts[1]) in ids and _DOF_DIRS.get(parts[-1]) in directions:
                mask[i] = True
    return mask


def _fraction(V, W, i, mask):
    ke = V[:, i] * W[:, i]
    return float(ke[mask].sum() / ke.sum())


def mac(Va, Wa, Vb, Wb) -> np.ndarray:
    """Mass-weighted MAC ``(a^T M b)^2 / ((a^T M a)(b^T M b))``, shape (n_a, n_b)."""
    num = (Va.T @ Wb) ** 2
    da = np.einsum("ij,ij->j", Va, Wa)
    db = np.einsum("ij,ij->j", Vb, Wb)
    return num / np.outer(da, db)
