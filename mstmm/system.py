"""A multibody system: elements, named points, inputs and outputs, topology choices."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Optional

import numpy as np

from mstmm.elements import GROUND, Beam, Hinge, ModelError, RigidBody, _vec

QUANTITIES = ("displacement", "velocity", "acceleration")
INPUT_KINDS = ("force", "moment", "base_acceleration")


@dataclass(frozen=True)
class NamedPoint:
    """A named material point on a body (e.g. ``tool_tip`` on tool holder 29).

    ``at`` [m] is the global position.  On a beam it must lie on the beam axis.
    """

    name: str
    body: int
    at: np.ndarray
    note: str = ""

    def __post_init__(self):
        object.__setattr__(self, "at", _vec(self.at, 3, f"point '{self.name}'", "at"))


def _unit(v, where, name):
    d = _vec(v, 3, where, name)
    n = np.linalg.norm(d)
    if n == 0:
        raise ModelError("must be a non-zero vector", element=where, field=name)
    out = d / n
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class Input:
    """An excitation channel.

    kind ``"force"`` [N] / ``"moment"`` [N m] act at ``point`` along ``direction``;
    ``"base_acceleration"`` [m/s^2] moves every ground connection along ``direction``.
    """

    name: str
    kind: str
    direction: np.ndarray
    point: Optional[str] = None

    def __post_init__(self):
        where = f"input '{self.name}'"
        if self.kind not in INPUT_KINDS:
            raise ModelError(f"must be one of {INPUT_KINDS}, got {self.kind!r}",
                             element=where, field="kind")
        object.__setattr__(self, "direction", _unit(self.direction, where, "direction"))
        if self.kind != "base_acceleration" and not self.point:
            raise ModelError("a force or moment input needs a point", element=where, field="point")


@dataclass(frozen=True)
class Output:
    """A response channel: motion of ``point`` along ``direction``.

    ``quantity`` is displacement [m], velocity [m/s] or acceleration [m/s^2].
    With ``relative_to`` the motion is taken relative to that point; otherwise it is
    absolute (it includes the ground motion of a base-acceleration input).
    """

    name: str
    point: str
    direction: np.ndarray
    quantity: str = "displacement"
    relative_to: Optional[str] = None

    def __post_init__(self):
        where = f"output '{self.name}'"
        if self.quantity not in QUANTITIES:
            raise ModelError(f"must be one of {QUANTITIES}, got {self.quantity!r}",
                             element=where, field="quantity")
        object.__setattr__(self, "direction", _unit(self.direction, where, "direction"))


@dataclass(frozen=True)
class System:
    """A linear multibody system for the transfer matrix method.

    Parameters
    ----------
    elements : sequence of RigidBody, Beam, Hinge
        Element ids are unique over all elements.
    points : sequence of NamedPoint
    inputs, outputs : sequence of Input, Output
    cuts : sequence of str
        Junctions ``"body/hinge"`` at which closed loops are cut (waviness paper Fig. 3).
        Loops that are not cut by these are cut automatically.
    root : int, optional
        Id of the grounded hinge whose output is the root boundary (default: the first
        grounded hinge).
    modal_damping : float
        Modal damping ratio ``zeta`` used by modal superposition (eq. 27).
    stiffness_proportional : float  [s]
        Rayleigh ``beta``: every hinge damping gets ``beta k`` and every beam
        ``E(1 + i omega beta)``; modal ratio ``beta omega / 2`` is added in eq. 27.
    name, description : str
    """

    elements: tuple
    points: tuple = ()
    inputs: tuple = ()
    outputs: tuple = ()
    cuts: tuple = ()
    root: Optional[int] = None
    modal_damping: float = 0.0
    stiffness_proportional: float = 0.0
    name: str = "model"
    description: str = ""
    source: Optional[str] = None
    references: dict = field(default_factory=dict)

    def __post_init__(self):
        for attr in ("elements", "points", "inputs", "outputs", "cuts"):
            object.__setattr__(self, attr, tuple(getattr(self, attr)))
        try:
            self._validate()
            _ = self.topology  # deduce and validate the tree now, not at first use
        except ModelError as err:
            if self.source and err.source is None:
                raise err.with_source(self.source) from None
            raise

    # ------------------------------------------------------------------ validation
    def _validate(self):
        ids = {}
        for el in self.elements:
            if not isinstance(el, (RigidBody, Beam, Hinge)):
                raise ModelError(f"not an element: {el!r}")
            if el.id in ids:
                raise ModelError("duplicate element id", element=el.id, field="id")
            ids[el.id] = el
        if not any(isinstance(e, (RigidBody, Beam)) for e in self.elements):
            raise ModelError("a system needs at least one body")
        if self.modal_damping < 0 or self.modal_damping >= 1:
            raise ModelError(f"must be in [0, 1), got {self.modal_damping}",
                             field="modal_damping")
        if self.stiffness_proportional < 0:
            raise ModelError(f"must be >= 0, got {self.stiffness_proportional}",
                             field="stiffness_proportional")
        ends_used = {}
        for h in self.hinges:
            for end in h.between:
                if end == GROUND:
                    continue
                if end not in ids:
                    raise ModelError(f"references unknown element {end}",
                                     element=h.id, field="between")
                body = ids[end]
                if isinstance(body, Hinge):
                    raise ModelError(f"joins hinge {end}; hinges join bodies",
                                     element=h.id, field="between")
                if isinstance(body, Beam):
                    which = self._beam_end(body, h.at)
                    if which is None:
                        raise ModelError(
                            f"hinge location {h.at.tolist()} is not an end of beam {end} "
                            f"(start {body.start.tolist()}, end {body.end.tolist()})",
                            element=h.id, field="at")
                    key = (end, which)
                    if key in ends_used:
                        raise ModelError(
                            f"beam {end} already has hinge {ends_used[key]} at its {which}; "
                            "join several hinges through a rigid flake",
                            element=h.id, field="between")
                    ends_used[key] = h.id
        names = set()
        for p in self.points:
            if p.name in names:
                raise ModelError("duplicate point name", element=f"point '{p.name}'", field="name")
            names.add(p.name)
            if p.body not in ids or isinstance(ids[p.body], Hinge):
                raise ModelError(f"references unknown body {p.body}",
                                 element=f"point '{p.name}'", field="body")
            b = ids[p.body]
            if isinstance(b, Beam) and self.beam_coordinate(b, p.at) is None:
                raise ModelError(f"{p.at.tolist()} is not on the axis of beam {b.id}",
                                 element=f"point '{p.name}'", field="at")
        chan = set()
        for i in self.inputs:
            if i.name in chan:
                raise ModelError("duplicate channel name", element=f"input '{i.name}'", field="name")
            chan.add(i.name)
            if i.point is not None and i.point not in names:
                raise ModelError(f"unknown point {i.point!r}", element=f"input '{i.name}'",
                                 field="point")
            if i.kind in ("force", "moment") and not isinstance(ids[self.point(i.point).body],
                                                                RigidBody):
                raise ModelError("forces and moments act on rigid bodies",
                                 element=f"input '{i.name}'", field="point")
        for o in self.outputs:
            if o.name in chan:
                raise ModelError("duplicate channel name", element=f"output '{o.name}'",
                                 field="name")
            chan.add(o.name)
            for fld in ("point", "relative_to"):
                v = getattr(o, fld)
                if v is not None and v not in names:
                    raise ModelError(f"unknown point {v!r}", element=f"output '{o.name}'",
                                     field=fld)
        if self.root is not None:
            h = ids.get(self.root)
            if not isinstance(h, Hinge) or not h.grounded:
                raise ModelError(f"root {self.root} must be a grounded hinge", field="root")

    @staticmethod
    def _beam_end(beam: Beam, at, tol=1e-9):
        scale = max(1.0, beam.length)
        if np.linalg.norm(np.asarray(at) - beam.start) <= tol * scale:
            return "start"
        if np.linalg.norm(np.asarray(at) - beam.end) <= tol * scale:
            return "end"
        return None

    @staticmethod
    def beam_coordinate(beam: Beam, at, tol=1e-9):
        """Distance [m] of ``at`` from the beam start along its axis, or None if off-axis."""
        d = np.asarray(at, dtype=float) - beam.start
        x = beam.frame[:, 0]
        s = float(d @ x)
        if np.linalg.norm(d - s * x) > tol * max(1.0, beam.length):
            return None
        if s < -tol * beam.length or s > beam.length * (1 + tol):
            return None
        return min(max(s, 0.0), beam.length)

    # ------------------------------------------------------------------ access
    @cached_property
    def by_id(self) -> dict:
        return {e.id: e for e in self.elements}

    @property
    def bodies(self) -> tuple:
        return tuple(e for e in self.elements if isinstance(e, (RigidBody, Beam)))

    @property
    def hinges(self) -> tuple:
        return tuple(e for e in self.elements if isinstance(e, Hinge))

    def element(self, eid: int):
        try:
            return self.by_id[eid]
        except KeyError:
            raise KeyError(f"no element {eid} in model {self.name!r}") from None

    def point(self, name: str) -> NamedPoint:
        for p in self.points:
            if p.name == name:
                return p
        raise KeyError(f"no point {name!r} in model {self.name!r}; "
                       f"known: {[p.name for p in self.points]}")

    def input(self, name: str) -> Input:
        for i in self.inputs:
            if i.name == name:
                return i
        raise KeyError(f"no input {name!r} in model {self.name!r}; "
                       f"known: {[i.name for i in self.inputs]}")

    def output(self, name: str) -> Output:
        for o in self.outputs:
            if o.name == name:
                return o
        raise KeyError(f"no output {name!r} in model {self.name!r}; "
                       f"known: {[o.name for o in self.outputs]}")

    @cached_property
    def topology(self):
        from mstmm.topology import build_topology
        return build_topology(self)

    @cached_property
    def length_scale(self) -> float:
        """Characteristic length [m] (extent of the model), for scaling."""
        pts = [h.at for h in self.hinges]
        for b in self.bodies:
            pts += [b.start, b.end] if isinstance(b, Beam) else [b.cm]
        pts = np.array(pts)
        ext = float(np.max(pts.max(0) - pts.min(0))) if len(pts) > 1 else 0.0
        return ext if ext > 0 else 1.0

    def replace(self, **changes) -> "System":
        """A copy with some fields changed (validated again)."""
        import dataclasses
        return dataclasses.replace(self, **changes)

    def with_element(self, element) -> "System":
        """A copy in which the element with ``element.id`` is replaced."""
        els = tuple(element if e.id == element.id else e for e in self.elements)
        return self.replace(elements=els)
