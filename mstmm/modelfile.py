"""Read multibody models from TOML files (and write them back: :func:`dump_model`).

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
import itertools
import re
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np

from mstmm.elements import GROUND, RIGID_KINDS, Beam, Hinge, ModelError, RigidBody
from mstmm.system import INPUT_KINDS, QUANTITIES, Input, NamedPoint, Output, System, _unit

__all__ = ["load_model", "loads_model", "dump_model", "dumps_model",
           "default_model_path", "examples_dir", "list_examples"]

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
    "bounds": ("box", False), "note": ("str", False),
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
    "box": "[[xmin, ymin, zmin], [xmax, ymax, zmax]] (two rows of 3 numbers)",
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
        "box": isinstance(value, list) and len(value) == 2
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
    kw = {k: v[k] for k in ("name", "mass", "cm", "inertia", "note", "bounds") if k in v}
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


# ----------------------------------------------------------------------------- writer
_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")
_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n",
            "\f": "\\f", "\r": "\\r"}


def _toml_str(text) -> str:
    """``text`` as a TOML basic string (quotes, backslashes, control characters escaped)."""
    out = []
    for ch in str(text):
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_key(key) -> str:
    key = str(key)
    return key if _BARE_KEY.match(key) else _toml_str(key)


def _toml_float(x) -> str:
    """Shortest text that reads back as the same float (``inf``, ``-inf``, ``nan`` too)."""
    return repr(float(x))  # Python's repr of inf/-inf/nan is also valid TOML


def _toml_vec(v) -> str:
    return "[" + ", ".join(_toml_float(x) for x in v) + "]"


def _toml_matrix(M) -> str:
    """A 3x3 matrix as the list of its rows."""
    return "[" + ", ".join(_toml_vec(row) for row in M) + "]"


def _direction_preimage(d) -> list:
    """A vector that the loader normalises to exactly ``d`` (bit for bit).

    ``Input`` / ``Output`` store ``v / |v|``; normalising an already normalised vector
    again may change its last bits, so search for a (scaled, nudged) vector whose
    normalisation is ``d`` itself.  Falls back to ``d`` (exact to ~1 ulp).
    """
    d = np.asarray(d, dtype=float)

    def exact(c):
        return np.array_equal(_unit(c, None, "direction"), d)

    if exact(d):
        return d.tolist()
    nudges = [(0, 0, 0)] + [n for n in itertools.product((0, 1, -1), repeat=3)
                            if any(n)]
    for k in range(1, 1025):
        c = d * (1.0 + k / 4096.0)
        for nudge in nudges:
            cand = np.array([np.nextafter(x, np.inf * s) if s else x
                             for x, s in zip(c, nudge)])
            if exact(cand):
                return cand.tolist()
    return d.tolist()


def _lines_rigid(el: RigidBody) -> list:
    lines = [f"id = {int(el.id)}"]
    if el.name:
        lines.append(f"name = {_toml_str(el.name)}")
    if el.kind != "rigid":
        lines.append(f"kind = {_toml_str(el.kind)}")
    if el.kind != "flake":
        lines.append(f"mass = {_toml_float(el.mass)}")
    lines.append(f"cm = {_toml_vec(el.cm)}")
    J = np.asarray(el.inertia, dtype=float)
    off_diagonal = J[~np.eye(3, dtype=bool)]
    if el.kind == "rigid" or np.any(J != 0):
        if np.any(off_diagonal != 0):
            lines.append(f"inertia = {_toml_matrix(J)}")
        else:
            lines.append(f"inertia = {_toml_vec(np.diag(J))}")
    if el.bounds is not None:
        lines.append(f"bounds = {_toml_matrix(np.asarray(el.bounds))}")
    if el.note:
        lines.append(f"note = {_toml_str(el.note)}")
    return lines


def _lines_beam(el: Beam) -> list:
    lines = [f"id = {int(el.id)}"]
    if el.name:
        lines.append(f"name = {_toml_str(el.name)}")
    lines += [f"start = {_toml_vec(el.start)}", f"end = {_toml_vec(el.end)}"]
    for key in ("E", "G", "rho", "A", "Iy", "Iz", "J"):
        lines.append(f"{key} = {_toml_float(getattr(el, key))}")
    if not float(el.Ip) == float(el.Iy + el.Iz):
        lines.append(f"Ip = {_toml_float(el.Ip)}")
    if el.y_axis is not None:
        lines.append(f"y_axis = {_toml_vec(el.y_axis)}")
    # the frame is derived from the axis (and y_axis) unless it was given: write it
    # only where the derived one would differ (in any bit)
    try:
        derived = Beam(id=el.id, start=el.start, end=el.end, E=el.E, G=el.G, rho=el.rho,
                       A=el.A, Iy=el.Iy, Iz=el.Iz, J=el.J, Ip=el.Ip,
                       y_axis=el.y_axis).frame
    except ModelError:  # e.g. a y_axis along the beam, overridden by the given frame
        derived = None
    if derived is None or not np.array_equal(derived, el.frame):
        lines.append(f"frame = {_toml_matrix(el.frame)}")
    if el.note:
        lines.append(f"note = {_toml_str(el.note)}")
    return lines


def _lines_hinge(el: Hinge) -> list:
    ends = ", ".join(_toml_str(GROUND) if e == GROUND else str(int(e)) for e in el.between)
    lines = [f"id = {int(el.id)}"]
    if el.name:
        lines.append(f"name = {_toml_str(el.name)}")
    lines += [f"between = [{ends}]", f"at = {_toml_vec(el.at)}",
              f"k = {_toml_vec(el.k)}", f"kr = {_toml_vec(el.kr)}"]
    for key in ("c", "cr"):
        if np.any(np.asarray(getattr(el, key)) != 0):
            lines.append(f"{key} = {_toml_vec(getattr(el, key))}")
    if not np.array_equal(el.frame, np.eye(3)):
        lines.append(f"frame = {_toml_matrix(el.frame)}")
    if el.note:
        lines.append(f"note = {_toml_str(el.note)}")
    return lines


def _lines_point(p: NamedPoint) -> list:
    lines = [f"name = {_toml_str(p.name)}", f"body = {int(p.body)}",
             f"at = {_toml_vec(p.at)}"]
    if p.note:
        lines.append(f"note = {_toml_str(p.note)}")
    return lines


def _lines_input(i: Input) -> list:
    lines = [f"name = {_toml_str(i.name)}", f"kind = {_toml_str(i.kind)}"]
    if i.point is not None:
        lines.append(f"point = {_toml_str(i.point)}")
    lines.append(f"direction = {_toml_vec(_direction_preimage(i.direction))}")
    return lines


def _lines_output(o: Output) -> list:
    lines = [f"name = {_toml_str(o.name)}", f"point = {_toml_str(o.point)}"]
    if o.relative_to is not None:
        lines.append(f"relative_to = {_toml_str(o.relative_to)}")
    lines += [f"quantity = {_toml_str(o.quantity)}",
              f"direction = {_toml_vec(_direction_preimage(o.direction))}"]
    return lines


def _lines_mode(m: dict) -> list:
    lines = [f"n = {int(m['n'])}", f"frequency_hz = {_toml_float(m['frequency_hz'])}"]
    if m.get("paper_mstmm_hz") is not None:
        lines.append(f"paper_mstmm_hz = {_toml_float(m['paper_mstmm_hz'])}")
    for key in ("description", "source", "note"):
        if m.get(key):
            lines.append(f"{key} = {_toml_str(m[key])}")
    return lines


def _comment(text: str) -> list:
    out = []
    for line in str(text).splitlines():
        line = "".join(ch if ch == "\t" or (ord(ch) >= 0x20 and ord(ch) != 0x7F)
                       else f"\\u{ord(ch):04X}" for ch in line)
        out.append(f"# {line}".rstrip())
    return out


def dumps_model(system: System, header: str = "") -> str:
    """Write a :class:`~mstmm.system.System` as TOML text in the format of
    ``docs/model_format.md``.

    ``loads_model(dumps_model(s))`` reproduces ``s`` exactly: every element with all
    its fields (floats bit for bit, ``inf`` as TOML ``inf``), the points (with notes),
    inputs, outputs, the model fields, the ``[model.references]`` strings and the
    ``[[reference_mode]]`` list.  Not kept: ``System.source``, and notes of inputs and
    outputs (the loader does not store them).

    The loader reads all rigid bodies, then all beams, then all hinges, so the elements
    are written in that order (keeping their relative order); a system whose element
    list interleaves the kinds comes back in that kind order.  Fields equal to what the
    loader would derive anyway are left out (``Ip = Iy + Iz``, a beam frame that follows
    from the axis and ``y_axis``, an identity hinge frame, zero hinge dampings, zero
    inertia of lumped masses).

    Parameters
    ----------
    system : System
    header : str
        Text written first, each line as a ``# `` comment.

    Returns
    -------
    str

    Raises
    ------
    ModelError
        If ``system.references`` holds a non-string entry other than ``"modes"``.
    """
    blocks = []
    head = _comment(header) if header else []

    model = [f"name = {_toml_str(system.name)}"]
    if system.description:
        model.append(f"description = {_toml_str(system.description)}")
    model.append(f"modal_damping = {_toml_float(system.modal_damping)}")
    model.append(f"stiffness_proportional = {_toml_float(system.stiffness_proportional)}")
    if system.root is not None:
        model.append(f"root = {int(system.root)}")
    if system.cuts:
        model.append("cuts = [" + ", ".join(_toml_str(c) for c in system.cuts) + "]")
    blocks.append(["[model]"] + model)

    references = dict(system.references or {})
    modes = references.pop("modes", []) or []
    for key, value in references.items():
        if not isinstance(value, str):
            raise ModelError(f"must be a string to be written, got {_show(value)}",
                             field=f"references.{key}")
    if references:
        blocks.append(["[model.references]"]
                      + [f"{_toml_key(k)} = {_toml_str(v)}" for k, v in references.items()])

    for cls, title, lines in ((RigidBody, "rigid_body", _lines_rigid),
                              (Beam, "beam", _lines_beam), (Hinge, "hinge", _lines_hinge)):
        for el in system.elements:
            if isinstance(el, cls):
                blocks.append([f"[[{title}]]"] + lines(el))
    for title, items, lines in (("point", system.points, _lines_point),
                                ("input", system.inputs, _lines_input),
                                ("output", system.outputs, _lines_output),
                                ("reference_mode", modes, _lines_mode)):
        for item in items:
            blocks.append([f"[[{title}]]"] + lines(item))

    text = "\n\n".join("\n".join(b) for b in blocks) + "\n"
    return ("\n".join(head) + "\n\n" + text) if head else text


def dump_model(system: System, path, header: str = "") -> Path:
    """Write ``system`` to the model file ``path`` (UTF-8); see :func:`dumps_model`.

    Returns
    -------
    pathlib.Path
        The path written.
    """
    path = Path(path)
    path.write_text(dumps_model(system, header=header), encoding="utf-8")
    return path


def _package_path(*parts) -> Path:
    return Path(str(resources.files("mstmm").joinpath(*parts)))


def package_file(name: str) -> Path:
    """Path of a file bundled in ``mstmm/models/``."""
    return _package_path("models", name)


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
