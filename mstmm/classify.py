"""Mode-shape classifier: which bodies and directions carry the modal energy.

The kinetic energy of a mass-normalised mode is split over bodies and directions
(translation along x y z, rotation about x y z); the strain energy over hinges and beams.
The description names the dominant motions in words, e.g. ``"fly-cutting head (33)
moving along z 71%; strain: hinge 30 52%"``.
"""

from __future__ import annotations

from dataclasses import dataclass

from mstmm._blas import single_threaded

AXES = {"x": "x", "y": "y", "z": "z", "rx": "x", "ry": "y", "rz": "z"}


@dataclass(frozen=True)
class ModeClass:
    """Energy breakdown of one mode.

    kinetic : list of (body id, direction, fraction), largest first
    strain : list of (element id, fraction), largest first
    description : str
    """

    kinetic: list
    strain: list
    description: str

    def dominant_body(self):
        return self.kinetic[0][0] if self.kinetic else None

    def body_fraction(self, eid, dirs=None) -> float:
        return sum(f for b, d, f in self.kinetic if b == eid and (dirs is None or d in dirs))


def _name(system, eid):
    el = system.element(eid)
    return f"{el.name} ({eid})" if el.name else f"element {eid}"


@single_threaded
def classify(shape, *, share: float = 0.6, most: int = 3) -> ModeClass:
    """Classify a :class:`~mstmm.modes.ModeShape` by its energy distribution.

    Runs on one BLAS thread (:func:`mstmm._blas.single_threaded`): the strain energies of
    beams are many tiny matrix products, which multi-threaded OpenBLAS slowed from
    0.1-0.3 s to up to 5 s for the bundled model's 18 modes on a loaded machine.

    Parameters
    ----------
    share : float
        Name the largest contributions until they carry this share of kinetic energy.
    most : int
        Name at most this many.
    """
    system = shape.system
    ke = []
    for eid, parts in shape.kinetic_energy_by_body().items():
        for d, f in parts.items():
            ke.append((eid, d, float(f)))
    ke.sort(key=lambda t: -t[2])
    se = sorted(shape.strain_energy_by_element().items(), key=lambda t: -t[1])
    words, acc = [], 0.0
    for eid, d, f in ke[:most]:
        verb = "moving along" if d in ("x", "y", "z") else "rotating about"
        words.append(f"{_name(system, eid)} {verb} {AXES[d]} {f:.0%}")
        acc += f
        if acc >= share:
            break
    text = "; ".join(words)
    if se:
        eid, f = se[0]
        el = system.element(eid)
        kind = "beam" if getattr(el, "is_beam", False) else "hinge"
        text += f"; strain: {kind} {eid}{' ' + el.name if el.name else ''} {f:.0%}"
    return ModeClass(ke, se, text)
