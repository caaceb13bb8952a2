"""Read multibody models from TOML files.

The file format is documented in ``docs/model_format.md``.  In short, a model file has
one ``[model]`` table and arrays of tables ``[[rigid_body]]``, ``[[beam]]``,
``[[hinge]]``, ``[[point]]``, ``[[input]]``, ``[[output]]`` and ``[[reference_mode]]``.

Every problem in a file -- TOML syntax, unknown or missing keys, wrong types, and
everything the element, :class:`~mstmm.system.System` and topology constructors
reject -- is raised as :class:`~mstmm.elements.ModelError`, whose message names the
file, the element id (or point / input / output name) and the field.
"""

from __future__ import annotations

import difflib
import tomllib
from importlib import resources
from pathlib import Path

from mstmm.elements import GROUND, RIGID_KINDS, Beam, Hinge, ModelError, RigidBody
from mstmm.system import INPUT_KINDS, QUANTITIES, Input, NamedPoint, Output, System

__all__ = ["load_model", "loads_model", "default_model_path", "examples_dir",
           "list_examples"]

# ----------------------------------------------------------------------------- schema
# key -> (type, required).  Types are checked by ``_convert``; value ranges, shapes
# and physics are left to the element / System constructors.
_MODEL_KEYS = {
    "name": ("str", False), "description": ("str", False),
    "modal_damping": ("number", False), "stiffness_proportional": ("number", False),
    "root": ("int", False), "cuts": ("str_list", False), "references": ("str_table", False),
}
_RIGID_KEYS = {
    "id": ("int", True), "name": ("str", False), "kind": ("str", False),
    "mass": ("number", False), "cm": ("vec3", True), "inertia": ("inertia", False),
    "note": ("str", False),
}
_BEAM_KEYS = {
    "id": ("int", True), "name": ("str", False), "start": ("vec3", True),
    "end": ("vec3", True), "E": ("number", True), "G": ("number", True),
    "rho": ("number", True), "A": ("number", True), "Iy": ("number", True),
    "Iz": ("number", True), "J": ("number", True), "Ip": ("number", False),
    "y_axis": ("vec3", False), "frame": ("matrix3", False), "note": ("str", False),
}
_HINGE_KEYS = {
    "id": ("int", True), "name": ("str", False), "between": ("between", True),
    "at": ("vec3", True), "k": ("vec3", True), "kr": ("vec3", True),
    "c": ("vec3", False), "cr": ("vec3", False), "frame": ("matrix3", False),
    "note": ("str", False),
}
_POINT_KEYS = {
    "name": ("str", True), "body": ("int", True), "at": ("vec3", True),
    "note": ("str", False),
}
_INPUT_KEYS = {
    "name": ("str", True), "kind": ("str", True), "point": ("str", False),
    "direction": ("vec3", True), "note": ("str", False),
}
_OUTPUT_KEYS = {
    "name": ("str", True), "point": ("str", True), "relative_to": ("str", False),
    "quantity": ("str", False), "direction": ("vec3", True), "note": ("str", False),
}
_REFMODE_KEYS = {
    "n": ("int", True), "frequency_hz": ("number", True),
    "paper_mstmm_hz": ("number", False), "description": ("str", False),
    "source": ("str", False), "note": ("str", False),
}
#: top-level key -> key schema; all but ``model`` are arrays of tables.
_TABLES = {
    "model": _MODEL_KEYS, "rigid_body": _RIGID_KEYS, "beam": _BEAM_KEYS,
    "hinge": _HINGE_KEYS, "point": _POINT_KEYS, "input": _INPUT_KEYS,
    "output": _OUTPUT_KEYS, "reference_mode": _REFMODE_KEYS,
}

_TYPE_TEXT = {
    "int": "an integer",
    "str": "a string",
    "number": "a number",
    "vec3": "a list of 3 numbers",
    "inertia": ("3 principal values, 6 values [Ixx, Iyy, Izz, Ixy, Ixz, Iyz] "
                "or 3 rows of 3 numbers"),
    "matrix3": "3 rows of 3 numbers, e.g. [[1,0,0],[0,1,0],[0,0,1]]",
    "between": "a list of two element ids (or \"ground\"), e.g. [43, \"ground\"]",
    "str_list": "a list of strings",
    "str_table": "a table of strings",
}


# ----------------------------------------------------------------------------- helpers
def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _is_nums(x, n=None) -> bool:
    return (isinstance(x, list) and (n is None or len(x) == n)
            and all(_is_num(v) for v in x))


def _show(value) -> str:
    """Short description of a bad value for an error message."""
    kinds = {str: "a string", bool: "a boolean", dict: "a table", list: "a list",
             int: "an integer", float: "a number"}
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{text} ({kinds.get(type(value), type(value).__name__)})"


def _convert(kind: str, value, where, fld):
    """Check the TOML type of ``value``; return it (numbers as float)."""
    ok = {
        "int": _is_int(value),
        "str": isinstance(value, str),
        "number": _is_num(value),
        "vec3": _is_nums(value, 3),
        "inertia": (_is_nums(value) and len(value) in (3, 6)) or (
            isinstance(value, list) and len(value) == 3
            and all(_is_nums(row, 3) for row in value)),
        "matrix3": isinstance(value, list) and len(value) == 3
        and all(_is_nums(row, 3) for row in value),
        "between": isinstance(value, list) and len(value) == 2
        and all(_is_int(v) or isinstance(v, str) for v in value),
        "str_list": isinstance(value, list) and all(isinstance(v, str) for v in value),
        "str_table": isinstance(value, dict),
    }[kind]
    if not ok:
        raise ModelError(f"must be {_TYPE_TEXT[kind]}, got {_show(value)}",
                         element=where, field=fld)
    if kind == "number":
        return float(value)
    if kind == "str_table":
        for key, v in value.items():
            if not isinstance(v, str):
                raise ModelError(f"must be a string, got {_show(v)}",
                                 element=where, field=f"{fld}.{key}")
        return dict(value)
    if kind == "between":
        return tuple(GROUND if isinstance(v, str) and v.lower() == GROUND else v
                     for v in value)
    return value


def _read_table(table, schema, where, title):
    """Check the keys of one TOML table against ``schema``; return converted values."""
    if not isinstance(table, dict):
        raise ModelError(f"{title} must be a table, got {_show(table)}", element=where)
    for key in table:
        if key not in schema:
            hint = difflib.get_close_matches(key, list(schema), n=1)
            hint = f"; did you mean '{hint[0]}'?" if hint else ""
            raise ModelError(f"unknown key in {title}{hint} (allowed keys: "
                             f"{', '.join(schema)})", element=where, field=key)
    for key, (_, required) in schema.items():
        if required and key not in table:
            raise ModelError(f"required key missing in {title}", element=where, field=key)
    return {key: _convert(schema[key][0], value, where, key)
            for key, value in table.items()}


def _label(table, index, id_key, prefix):
    """Name for error messages before a table's id/name is known to be valid."""
    value = table.get(id_key) if isinstance(table, dict) else None
    if id_key == "id" and _is_int(value):
        return value
    if id_key == "n" and _is_int(value):
        return f"{prefix} {value}"
    if id_key == "name" and isinstance(value, str) and value:
        return f"{prefix} '{value}'"
    return f"[[{prefix}]] table no. {index + 1}"


def _array(doc, key):
    """The list of tables under ``key`` (checked to be an array of tables)."""
    value = doc.get(key, [])
    if isinstance(value, dict):
        raise ModelError(f"write [[{key}]] (an array of tables), not [{key}]", field=key)
    if not isinstance(value, list) or not all(isinstance(t, dict) for t in value):
        raise ModelError(f"must be an array of tables [[{key}]], got {_show(value)}",
                         field=key)
    return value


def _make(cls, where, **kwargs):
    """Call a constructor; turn any stray exception into a ModelError."""
    try:
        return cls(**kwargs)
    except ModelError:
        raise
    except Exception as err:  # noqa: BLE001 - bad input must never escape raw
        raise ModelError(f"rejected by {cls.__name__}: {type(err).__name__}: {err}",
                         element=where) from err


# ----------------------------------------------------------------------------- builders
def _rigid_body(table, index):
    eid = _label(table, index, "id", "rigid_body")
    v = _read_table(table, _RIGID_KEYS, eid, "[[rigid_body]]")
    kind = v.get("kind", "rigid")
    if kind not in RIGID_KINDS:
        raise ModelError(f"must be one of {', '.join(RIGID_KINDS)}, got {kind!r}",
                         element=eid, field="kind")
    if kind != "flake" and "mass" not in v:
        raise ModelError(f"required key missing in [[rigid_body]] of kind {kind!r}",
                         element=eid, field="mass")
    if kind == "rigid" and "inertia" not in v:
        raise ModelError("required key missing in [[rigid_body]] of kind 'rigid' "
                         "(use kind = \"lumped_mass\" for a point mass)",
                         element=eid, field="inertia")
    kw = {k: v[k] for k in ("name", "mass", "cm", "inertia", "note") if k in v}
    return _make(RigidBody, eid, id=v["id"], kind=kind, **kw)


def _beam(table, index):
    eid = _label(table, index, "id", "beam")
    v = _read_table(table, _BEAM_KEYS, eid, "[[beam]]")
    return _make(Beam, eid, **v)


def _hinge(table, index):
    eid = _label(table, index, "id", "hinge")
    v = _read_table(table, _HINGE_KEYS, eid, "[[hinge]]")
    return _make(Hinge, eid, **v)


def _point(table, index):
    where = _label(table, index, "name", "point")
    v = _read_table(table, _POINT_KEYS, where, "[[point]]")
    return _make(NamedPoint, where, **v)


def _input(table, index):
    where = _label(table, index, "name", "input")
    v = _read_table(table, _INPUT_KEYS, where, "[[input]]")
    v.pop("note", None)
    if v["kind"] not in INPUT_KINDS:
        raise ModelError(f"must be one of {', '.join(INPUT_KINDS)}, got {v['kind']!r}",
                         element=where, field="kind")
    if v["kind"] == "base_acceleration" and "point" in v:
        raise ModelError("a base_acceleration input moves every ground connection; "
                         "it takes no point", element=where, field="point")
    if v["kind"] != "base_acceleration" and "point" not in v:
        raise ModelError(f"required key missing for an input of kind {v['kind']!r}",
                         element=where, field="point")
    return _make(Input, where, **v)


def _output(table, index):
    where = _label(table, index, "name", "output")
    v = _read_table(table, _OUTPUT_KEYS, where, "[[output]]")
    v.pop("note", None)
    if v.get("quantity", "displacement") not in QUANTITIES:
        raise ModelError(f"must be one of {', '.join(QUANTITIES)}, got {v['quantity']!r}",
                         element=where, field="quantity")
    return _make(Output, where, **v)


def _reference_mode(table, index):
    where = _label(table, index, "n", "reference_mode")
    v = _read_table(table, _REFMODE_KEYS, where, "[[reference_mode]]")
    where = f"reference_mode {v['n']}"
    if v["n"] < 1:
        raise ModelError(f"mode numbers start at 1, got {v['n']}", element=where, field="n")
    for key in ("frequency_hz", "paper_mstmm_hz"):
        if key in v and not v[key] > 0:
            raise ModelError(f"must be > 0, got {v[key]}", element=where, field=key)
    return {"n": v["n"], "frequency_hz": v["frequency_hz"],
            "paper_mstmm_hz": v.get("paper_mstmm_hz"),
            "description": v.get("description", ""), "source": v.get("source", ""),
            "note": v.get("note", "")}


def _build_system(doc: dict, source: str) -> System:
    for key in doc:
        if key not in _TABLES:
            hint = difflib.get_close_matches(key, list(_TABLES), n=1)
            hint = f"; did you mean '{hint[0]}'?" if hint else ""
            raise ModelError(f"unknown top-level table{hint} (allowed: "
                             f"{', '.join(_TABLES)})", field=key)
    if "model" in doc and not isinstance(doc["model"], dict):
        raise ModelError(f"write [model] (one table), got {_show(doc['model'])}",
                         field="model")
    model = _read_table(doc.get("model", {}), _MODEL_KEYS, None, "[model]")

    elements, seen = [], {}
    for key, build in (("rigid_body", _rigid_body), ("beam", _beam), ("hinge", _hinge)):
        for index, table in enumerate(_array(doc, key)):
            el = build(table, index)
            here = f"[[{key}]] table no. {index + 1}" + (f" ('{el.name}')" if el.name else "")
            if el.id in seen:
                raise ModelError(f"duplicate element id: {here} reuses the id of "
                                 f"{seen[el.id]} (ids are unique over all bodies, beams "
                                 "and hinges)", element=el.id, field="id")
            seen[el.id] = here
            elements.append(el)
    points = [_point(t, i) for i, t in enumerate(_array(doc, "point"))]
    inputs = [_input(t, i) for i, t in enumerate(_array(doc, "input"))]
    outputs = [_output(t, i) for i, t in enumerate(_array(doc, "output"))]
    modes = [_reference_mode(t, i) for i, t in enumerate(_array(doc, "reference_mode"))]
    numbers = [m["n"] for m in modes]
    for n in numbers:
        if numbers.count(n) > 1:
            raise ModelError("duplicate reference mode number", element=f"reference_mode {n}",
                             field="n")
    references = model.get("references", {})
    if "modes" in references:
        raise ModelError("'modes' is reserved for the [[reference_mode]] tables",
                         field="references.modes")
    references = {**references, "modes": sorted(modes, key=lambda m: m["n"])}

    kwargs = dict(elements=elements, points=points, inputs=inputs, outputs=outputs,
                  cuts=model.get("cuts", ()), root=model.get("root"),
                  modal_damping=model.get("modal_damping", 0.0),
                  stiffness_proportional=model.get("stiffness_proportional", 0.0),
                  name=model.get("name", Path(source).stem or "model"),
                  description=model.get("description", ""), source=source,
                  references=references)
    return _make(System, None, **kwargs)


# ----------------------------------------------------------------------------- public API
def loads_model(text: str, source: str = "<string>") -> System:
    """Build a :class:`~mstmm.system.System` from TOML text.

    Parameters
    ----------
    text : str
        The model in the TOML format of ``docs/model_format.md``.
    source : str
        Name used in error messages and stored as ``System.source``.

    Returns
    -------
    System
        The validated system (its topology is already built).

    Raises
    ------
    ModelError
        For any problem in the text; the message names ``source``, the element and
        the field.
    """
    try:
        try:
            doc = tomllib.loads(text)
        except tomllib.TOMLDecodeError as err:
            raise ModelError(f"TOML syntax error: {err}") from None
        return _build_system(doc, source)
    except ModelError as err:
        if err.source is None:
            raise err.with_source(source) from err.__cause__
        raise


def load_model(path) -> System:
    """Read a model file.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.toml`` model file.

    Returns
    -------
    System

    Raises
    ------
    ModelError
        If the file cannot be read or describes an invalid model; the message names
        the file, the element and the field.
    """
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ModelError(f"cannot read model file: {err}", source=source) from err
    return loads_model(text, source=source)


def _package_path(*parts) -> Path:
    return Path(str(resources.files("mstmm").joinpath(*parts)))


def default_model_path() -> Path:
    """Path of the bundled UFCMT model ``mstmm/models/ufcmt.toml`` (may not exist)."""
    return _package_path("models", "ufcmt.toml")


def examples_dir() -> Path:
    """Directory of the bundled example models ``mstmm/models/examples``."""
    return _package_path("models", "examples")


def list_examples() -> list:
    """Paths of the bundled example models, sorted by name.

    Returns
    -------
    list of pathlib.Path
        Load one with ``load_model(path)``; ``path.stem`` is its short name.
    """
    folder = examples_dir()
    return sorted(folder.glob("*.toml")) if folder.is_dir() else []
