"""Tests of the TOML model reader :mod:`mstmm.modelfile`."""

import re
from pathlib import Path

import numpy as np
import pytest

from mstmm.elements import GROUND, ModelError
from mstmm.modelfile import (default_model_path, examples_dir, list_examples, load_model,
                             loads_model)
from mstmm.system import System

EXPECTED_EXAMPLES = {"cantilever_beam", "spring_mass_chain", "branched_tree",
                     "closed_loop", "rigid_body_on_springs", "free_free_beam"}

# A small valid model; the bad-input cases below edit it.
GOOD = """
[model]
name = "two bodies"
{model}

[[rigid_body]]
id = 43
name = "foundation"
mass = {mass}
cm = [0.0, 0.0, -0.75]
inertia = {inertia}

[[rigid_body]]
id = 29
name = "tool holder"
mass = 2.0
cm = [0.3, 0.0, 0.1]
inertia = [0.01, 0.01, 0.01]

[[hinge]]
id = 44
name = "foundation on ground"
between = [43, "ground"]
at = [0.0, 0.0, -1.5]
k = [1e9, 1e9, inf]
kr = [1e9, 1e9, 1e9]
{hinge44}

[[hinge]]
id = 30
name = "tool holder on foundation"
between = [{between30}, 29]
at = [0.3, 0.0, 0.0]
k = [1e8, 1e8, 1e8]
kr = [1e6, 1e6, 1e6]

[[point]]
name = "tool_tip"
body = 29
at = [0.325, 0.0, 0.1]

[[input]]
name = "Fz"
kind = "force"
point = "tool_tip"
direction = [0.0, 0.0, 1.0]

[[output]]
name = "tip_z"
point = "tool_tip"
direction = [0.0, 0.0, 1.0]
{extra}
"""
DEFAULTS = dict(model="", mass="5.0e4", inertia="[1.0e4, 2.0e4, 2.5e4]", hinge44="",
                between30="43", extra="")


def model_text(**changes):
    return GOOD.format(**{**DEFAULTS, **changes})


def write(tmp_path, name="bad_model.toml", **changes) -> Path:
    path = tmp_path / name
    path.write_text(model_text(**changes), encoding="utf-8")
    return path


def load_error(tmp_path, **changes) -> str:
    path = write(tmp_path, **changes)
    with pytest.raises(ModelError) as info:
        load_model(path)
    assert info.value.source == str(path)
    return str(info.value)


def assert_names(message, *parts):
    for part in parts:
        assert str(part) in message, f"{part!r} not in {message!r}"


# ------------------------------------------------------------------------ examples
def test_examples_are_listed():
    names = {p.stem for p in list_examples()}
    assert EXPECTED_EXAMPLES <= names
    assert all(p.parent == examples_dir() for p in list_examples())


@pytest.mark.parametrize("path", list_examples(), ids=lambda p: p.stem)
def test_every_example_loads(path):
    system = load_model(path)
    assert isinstance(system, System)
    assert system.source == str(path)
    assert system.name and system.description
    assert system.topology.n_rows == system.topology.n_unknowns
    assert system.outputs, "every example defines outputs"
    for mode in system.references["modes"]:
        assert mode["frequency_hz"] > 0


def test_example_details():
    cant = load_model(examples_dir() / "cantilever_beam.toml")
    beam = cant.element(2)
    assert beam.Iy != beam.Iz
    assert np.isinf(cant.element(1).k).all() and np.isinf(cant.element(1).kr).all()
    assert cant.input("F_tip_z").kind == "force" and cant.output("tip_z")
    tree = load_model(examples_dir() / "branched_tree.toml")
    assert max(len(oe.inputs) for oe in tree.topology.elements.values()) == 3
    loop = load_model(examples_dir() / "closed_loop.toml")
    assert [j.label for j in loop.topology.cuts] == ["4/34"]
    assert not loop.topology.auto_cuts
    iso = load_model(examples_dir() / "rigid_body_on_springs.toml")
    assert {i.name for i in iso.inputs} >= {"ag_x", "ag_y", "ag_z"}
    assert sum(h.grounded for h in iso.hinges) == 4
    chain = load_model(examples_dir() / "spring_mass_chain.toml")
    # closed form of the fixed-free chain, stored as reference modes
    k, m, n = 1e5, 10.0, 5
    f = [2 * np.sqrt(k / m) * np.sin((2 * j - 1) * np.pi / (2 * (2 * n + 1))) / (2 * np.pi)
         for j in range(1, n + 1)]
    got = [r["frequency_hz"] for r in chain.references["modes"]]
    np.testing.assert_allclose(got, f, rtol=1e-4)


def test_good_model_and_fields(tmp_path):
    system = load_model(write(tmp_path, name="good.toml",
                              model='root = 44\nmodal_damping = 0.02\n'
                                    '[model.references]\nwaviness = "Table 2"'))
    assert system.root == 44 and system.modal_damping == 0.02
    assert system.references["waviness"] == "Table 2"
    assert system.references["modes"] == []
    assert system.element(44).between == (43, GROUND)
    assert system.element(44).k[2] == np.inf


def test_reference_modes_and_frames(tmp_path):
    extra = """
[[reference_mode]]
n = 2
frequency_hz = 20.0
source = "paper Table 3"
[[reference_mode]]
n = 1
frequency_hz = 7.45
paper_mstmm_hz = 7.4
"""
    hinge = "frame = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]"
    system = loads_model(model_text(extra=extra, hinge44=hinge))
    modes = system.references["modes"]
    assert [m["n"] for m in modes] == [1, 2]
    assert modes[0]["paper_mstmm_hz"] == 7.4 and modes[1]["source"] == "paper Table 3"
    # rows of the matrix as written: the local x axis (first column) is global y
    np.testing.assert_allclose(system.element(44).frame[:, 0], [0, 1, 0])


def test_inertia_forms(tmp_path):
    for inertia in ("[1e4, 2e4, 2.5e4, 0, 0, 100]",
                    "[[1e4, 0, 0], [0, 2e4, 100], [0, 100, 2.5e4]]"):
        system = loads_model(model_text(inertia=inertia))
        assert system.element(43).inertia[1, 2] == 100


def test_default_model_path():
    path = default_model_path()
    assert path.name == "ufcmt.toml" and path.parent.name == "models"


# ------------------------------------------------------------------------ bad input
@pytest.mark.parametrize("changes, element, field", [
    (dict(mass="-5.0"), 43, "mass"),
    (dict(mass='"5e4"'), 43, "mass"),
    (dict(inertia="[1.0, -2.0, 2.5]"), 43, "inertia"),
    (dict(inertia="[[1, 0, 0], [0, 1, 0], [0, 0, 0]]"), 43, "inertia"),
    (dict(inertia="[1.0, 1.0]"), 43, "inertia"),
    (dict(hinge44="frame = [[1, 0, 0], [0, 1, 0], [0, 0, -1]]"), 44, "frame"),
    (dict(hinge44="frame = [[1, 0, 0], [0, 0.9, 0], [0, 0, 1]]"), 44, "frame"),
    (dict(hinge44="c = [-1, 0, 0]"), 44, "c"),
    (dict(hinge44="stiffness = 3"), 44, "stiffness"),
    (dict(between30="99"), 30, "between"),
    (dict(between30='"foundation"'), 30, "between"),
    (dict(extra='[[rigid_body]]\nid = 7\nmass = 1.0\ncm = [5, 5, 5]\n'
                'inertia = [1, 1, 1]'), 7, "between"),
    (dict(extra='[[hinge]]\nid = 29\nbetween = [43, 29]\nat = [0, 0, 0]\n'
                'k = [1, 1, 1]\nkr = [1, 1, 1]'), 29, "id"),
    (dict(extra='[[point]]\nname = "p2"\nbody = 999\nat = [0, 0, 0]'), "point 'p2'", "body"),
    (dict(extra='[[input]]\nname = "F2"\nkind = "force"\npoint = "nowhere"\n'
                'direction = [1, 0, 0]'), "input 'F2'", "point"),
    (dict(extra='[[input]]\nname = "F3"\nkind = "forse"\npoint = "tool_tip"\n'
                'direction = [1, 0, 0]'), "input 'F3'", "kind"),
    (dict(extra='[[input]]\nname = "ag"\nkind = "base_acceleration"\npoint = "tool_tip"\n'
                'direction = [1, 0, 0]'), "input 'ag'", "point"),
    (dict(extra='[[output]]\nname = "o2"\npoint = "tool_tip"\nquantity = "jerk"\n'
                'direction = [1, 0, 0]'), "output 'o2'", "quantity"),
    (dict(extra='[[output]]\nname = "o3"\npoint = "tool_tip"\n'
                'direction = [0, 0, 0]'), "output 'o3'", "direction"),
    (dict(extra='[[output]]\nname = "o4"\npoint = "tool_tip"\n'
                'direction = [1, 0]'), "output 'o4'", "direction"),
    (dict(extra='[[reference_mode]]\nn = 1\nfrequency_hz = "seven"'),
     "reference_mode 1", "frequency_hz"),
])
def test_bad_element_names_file_element_field(tmp_path, changes, element, field):
    message = load_error(tmp_path, **changes)
    assert_names(message, "bad_model.toml", f"element {element}", f"field '{field}'")


def test_unknown_key_lists_allowed_keys(tmp_path):
    message = load_error(tmp_path, inertia="[1e4, 2e4, 2.5e4]\ninerta = 3")
    assert_names(message, "bad_model.toml", "element 43", "field 'inerta'",
                 "did you mean 'inertia'", "allowed keys", "mass", "cm", "kind")


def test_missing_required_key(tmp_path):
    text = model_text().replace('kr = [1e9, 1e9, 1e9]\n', '', 1)
    path = tmp_path / "missing.toml"
    path.write_text(text)
    with pytest.raises(ModelError, match=r"missing\.toml, element 44, field 'kr'.*missing"):
        load_model(path)


def test_missing_id_names_table_position(tmp_path):
    message = load_error(tmp_path, extra='[[hinge]]\nbetween = [43, 29]\nat = [0, 0, 0]\n'
                                         'k = [1, 1, 1]\nkr = [1, 1, 1]')
    assert_names(message, "bad_model.toml", "[[hinge]] table no. 3", "field 'id'")


def test_rigid_body_needs_inertia(tmp_path):
    text = model_text().replace("inertia = [1.0e4, 2.0e4, 2.5e4]\n", "", 1)
    with pytest.raises(ModelError, match=r"f\.toml, element 43, field 'inertia'"):
        loads_model(text, source="f.toml")


def test_unknown_table_and_model_key(tmp_path):
    message = load_error(tmp_path, extra="[[hinges]]\nid = 1")
    assert_names(message, "bad_model.toml", "field 'hinges'", "did you mean 'hinge'")
    message = load_error(tmp_path, model="modal_dampng = 0.02")
    assert_names(message, "bad_model.toml", "field 'modal_dampng'", "modal_damping")


def test_single_table_instead_of_array(tmp_path):
    message = load_error(tmp_path, extra="[reference_mode]\nn = 1\nfrequency_hz = 3.0")
    assert_names(message, "bad_model.toml", "field 'reference_mode'", "[[reference_mode]]")


@pytest.mark.parametrize("model, text", [
    ("modal_damping = 1.5", "field 'modal_damping'"),
    ("modal_damping = 'high'", "field 'modal_damping'"),
    ("root = 30", "field 'root'"),
    ('cuts = "43/30"', "field 'cuts'"),
    ('cuts = ["43/30"]', "43/30"),
    ('cuts = ["43/7"]', "43/7"),
    ('[model.references]\nmodes = "x"', "field 'references.modes'"),
])
def test_bad_model_table(tmp_path, model, text):
    message = load_error(tmp_path, model=model)
    assert_names(message, "bad_model.toml", text)


def test_cut_not_on_loop(tmp_path):
    message = load_error(tmp_path, model='cuts = ["29/30"]')
    assert_names(message, "bad_model.toml", "field 'cuts'", "29/30", "closed loop")


def test_toml_syntax_error_names_file_and_line(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text('[model]\nname = "x"\n\n[[rigid_body]]\nid = = 3\n')
    with pytest.raises(ModelError) as info:
        load_model(path)
    message = str(info.value)
    assert_names(message, "broken.toml", "TOML syntax error")
    assert re.search(r"line 5\b", message)


def test_unreadable_file(tmp_path):
    with pytest.raises(ModelError, match="nothing.toml"):
        load_model(tmp_path / "nothing.toml")


def test_string_source_default():
    with pytest.raises(ModelError, match="<string>"):
        loads_model("x = 1")


def test_no_raw_exceptions_for_type_garbage():
    """Wrong types anywhere give ModelError, never TypeError/KeyError/numpy errors."""
    swaps = {
        "cm = [0.0, 0.0, -0.75]": ['cm = "origin"', "cm = [[0, 0], [1]]",
                                   "cm = [0, 0, true]", "cm = {x = 1}"],
        "between = [43, \"ground\"]": ["between = 43", "between = [43, 1.5]",
                                       "between = [[43], \"ground\"]"],
        "k = [1e9, 1e9, inf]": ["k = [1e9, nan, inf]", "k = [0, 1, 1]", "k = []"],
        "body = 29": ['body = "29"', "body = 29.0"],
        "direction = [0.0, 0.0, 1.0]": ['direction = "z"'],
        "[[point]]": ["point = 3\n[[pointx]]"],
        "id = 43": ["id = 43.0", "id = \"43\""],
    }
    for old, news in swaps.items():
        for new in news:
            text = model_text().replace(old, new, 1)
            with pytest.raises(ModelError) as info:
                loads_model(text, source="garbage.toml")
            assert "garbage.toml" in str(info.value), str(info.value)
            assert "rejected by" not in str(info.value), str(info.value)
