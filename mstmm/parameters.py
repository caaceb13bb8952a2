"""Named scalar parameters of a model: ``"<element id>.<field>"`` such as ``"30.k_z"``.

A parameter path names one number of one element of a :class:`mstmm.System`:

* hinge vector fields ``k kr c cr`` with a local axis suffix: ``30.k_z``, ``34.kr_x``,
  ``19.c_y`` (components along/about the hinge's local axes, as in the model file);
* scalar fields of any element: ``33.mass`` (rigid body), ``15.E`` / ``15.G`` /
  ``15.rho`` (beam).

:func:`set_parameter` returns a new, fully validated system (elements are frozen), so
an invalid value (a negative stiffness, say) raises the element's own located
:class:`mstmm.elements.ModelError`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from mstmm.elements import Hinge, ModelError, plain

__all__ = ["ParameterPath", "parse_parameter", "get_parameter", "set_parameter"]

_AXES = {"x": 0, "y": 1, "z": 2}
_VECTOR = ("k", "kr", "c", "cr")
_UNITS = {"k": "N/m", "kr": "N.m/rad", "c": "N.s/m", "cr": "N.m.s/rad", "mass": "kg",
          "E": "Pa", "G": "Pa", "rho": "kg/m3"}


@dataclass(frozen=True)
class ParameterPath:
    """One scalar of one element.

    Attributes
    ----------
    element : int
    field : str
        Dataclass field of the element (``k``, ``kr``, ``c``, ``cr``, ``mass``, ...).
    index : int or None
        Component of a vector field (0, 1, 2 = local x, y, z).
    """

    element: int
    field: str
    index: int | None = None

    @property
    def text(self) -> str:
        axis = "" if self.index is None else "_" + "xyz"[self.index]
        return f"{self.element}.{self.field}{axis}"

    @property
    def identifier(self) -> str:
        """A name usable as an FMI variable or Python identifier: ``hinge30_k_z``."""
        return f"e{self.element}_{self.field}" + ("" if self.index is None
                                                   else "_" + "xyz"[self.index])

    @property
    def unit(self) -> str:
        return _UNITS.get(self.field, "")


def parse_parameter(text: str) -> ParameterPath:
    """Parse ``"30.k_z"`` (element 30, field ``k``, local z)."""
    try:
        eid, rest = str(text).split(".", 1)
        eid = int(eid)
    except ValueError:
        raise ValueError(f"parameter {text!r}: expected '<element id>.<field>', "
                         f"e.g. '30.k_z'") from None
    fld, idx = rest, None
    head, _, axis = rest.rpartition("_")
    if head in _VECTOR and axis in _AXES:
        fld, idx = head, _AXES[axis]
    elif rest in _VECTOR:
        raise ValueError(f"parameter {text!r}: vector field {rest!r} needs an axis, "
                         f"e.g. '{eid}.{rest}_z'")
    return ParameterPath(eid, fld, idx)


def _element(system, path: ParameterPath):
    try:
        el = system.element(path.element)
    except (KeyError, ValueError):
        raise ValueError(f"parameter {path.text!r}: model {system.name!r} has no element "
                         f"{path.element}") from None
    names = {f.name for f in dataclasses.fields(el)}
    if path.field not in names or path.field in ("id", "name", "note", "between", "at",
                                                 "frame", "start", "end"):
        raise ValueError(f"parameter {path.text!r}: element {path.element} "
                         f"({type(el).__name__}) has no numeric field {path.field!r}")
    if path.index is not None and not isinstance(el, Hinge):
        raise ValueError(f"parameter {path.text!r}: axis components exist for hinges only")
    return el


def get_parameter(system, path) -> float:
    """Current value of ``path`` (a :class:`ParameterPath` or its text) in SI units."""
    path = parse_parameter(path) if isinstance(path, str) else path
    el = _element(system, path)
    v = getattr(el, path.field)
    return float(np.asarray(v)[path.index] if path.index is not None else v)


def set_parameter(system, path, value: float):
    """A copy of ``system`` with ``path`` set to ``value`` (validated by the element).

    Raises
    ------
    ModelError
        The element refuses the value (e.g. a stiffness <= 0), naming element and field.
    ValueError
        ``path`` names no numeric field of the model, or ``value`` is not a real number.
    """
    path = parse_parameter(path) if isinstance(path, str) else path
    el = _element(system, path)
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"parameter {path.text!r}: value {plain(value)!r} "
                         "is not a number") from None
    if np.isnan(value):
        raise ModelError("value is NaN", element=path.element, field=path.text)
    if path.index is not None:
        vec = np.array(getattr(el, path.field), float)
        vec[path.index] = value
        value = vec
    return system.with_element(dataclasses.replace(el, **{path.field: value}))
