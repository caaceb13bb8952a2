"""Round trips through the TOML writer :func:`mstmm.modelfile.dumps_model`."""

import dataclasses
import tomllib

import numpy as np
import pytest

from mstmm.elements import GROUND, Beam, Hinge, RigidBody
from mstmm.modelfile import (default_model_path, dump_model, dumps_model, list_examples,
                             load_model, loads_model)
from mstmm.system import Input, NamedPoint, Output, System


# ----------------------------------------------------------------------------- helpers
def _same_value(a, b, where):
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        assert a is not None and b is not None, where
        a, b = np.asarray(a), np.asarray(b)
        assert a.shape == b.shape, where
        assert np.array_equal(a, b), f"{where}: {a!r} != {b!r}"
        # bit-exact (array_equal treats 0.0 == -0.0)
        assert np.array_equal(np.signbit(a), np.signbit(b)), where
    else:
        numbers = (int, float)
        assert type(a) is type(b) or (isinstance(a, numbers) and isinstance(b, numbers)), where
        assert a == b, f"{where}: {a!r} != {b!r}"


def _same_record(a, b, where):
    assert type(a) is type(b), where
    for f in dataclasses.fields(a):
        _same_value(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")


def assert_same_system(a: System, b: System):
    assert len(a.elements) == len(b.elements)
    for ea, eb in zip(a.elements, b.elements):
        _same_record(ea, eb, f"element {ea.id}")
    for attr in ("points", "inputs", "outputs"):
        xs, ys = getattr(a, attr), getattr(b, attr)
        assert len(xs) == len(ys), attr
        for x, y in zip(xs, ys):
            _same_record(x, y, f"{attr} {x.name}")
    for attr in ("cuts", "root", "modal_damping", "stiffness_proportional", "name",
                 "description"):
        _same_value(getattr(a, attr), getattr(b, attr), attr)
    assert a.references == b.references


def round_trip(system, **kw):
    text = dumps_model(system, **kw)
    tomllib.loads(text)  # valid TOML on its own
    again = loads_model(text)
    assert_same_system(system, again)
    assert dumps_model(again, **kw) == text  # and the writer is stable
    return text, again


# ----------------------------------------------------------------------------- bundled models
@pytest.mark.parametrize("path", list_examples(), ids=lambda p: p.stem)
def test_round_trip_examples(path):
    system = load_model(path)
    round_trip(system, header=f"round trip of {path.name}")


def test_examples_exist():
    assert len(list_examples()) >= 6


def test_round_trip_ufcmt():
    path = default_model_path()
    if not path.is_file():
        pytest.skip("mstmm/models/ufcmt.toml not present")
    round_trip(load_model(path))


# ----------------------------------------------------------------------------- a demanding model
def _rot(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


NASTY = 'say "hi"\\ and C:\\path\nsecond line\ttab \u00e9 \x01 end'


def _demanding_system():
    R = _rot([1.0, 2.0, 3.0], 0.7)
    # beam along a skew axis with an explicit frame whose first column is the axis
    start = np.array([0.1, 0.2, 0.3])
    Rb = _rot([0.3, -1.0, 0.5], 1.1)
    end = start + 0.9 * Rb[:, 0]
    elements = [
        RigidBody(id=1, name='base "A"', mass=12.345678901234567, cm=[0.1, -0.2, 1 / 3],
                  inertia=[[2.0, 0.1, -0.05], [0.1, 3.0, 0.02], [-0.05, 0.02, 2.5]],
                  note=NASTY),
        RigidBody(id=2, name="point mass", kind="lumped_mass", mass=0.1, cm=[0.0, 0.0, 2.0]),
        RigidBody(id=3, name="flake", kind="flake", cm=[0.0, 0.0, 1.0]),
        RigidBody(id=4, name="lumped with inertia", kind="lumped_mass", mass=0.7,
                  cm=[1.0, 0.0, 0.0], inertia=[1e-3, 2e-3, 0.0]),
        Beam(id=5, name="framed beam", start=start, end=end, E=2.1e11, G=8.1e10,
             rho=7850.0, A=8e-4, Iy=1.0666666666666667e-7, Iz=2.6666666666666667e-8,
             J=7.2e-8, frame=Rb, note="explicit\nframe"),
        Beam(id=6, name="y-axis beam", start=[0.0, 0.0, 2.0], end=[0.5, 0.5, 2.0],
             E=7e10, G=2.6e10, rho=0.0, A=1e-4, Iy=1e-9, Iz=2e-9, J=3e-9, Ip=5e-9,
             y_axis=[0.0, 0.3, 1.0]),
        Hinge(id=10, name="ground mount", between=(GROUND, 1), at=[0.0, 0.0, 0.0],
              k=[np.inf, 1e8, 1.2345e7], kr=[np.inf, np.inf, 3e5], c=[0.0, 10.0, 0.1],
              frame=R, note="rotated 'frame' \\ inf"),
        Hinge(id=11, between=(1, 3), at=[0.0, 0.0, 1.0], k=[1e9, 1e9, 1e9],
              kr=[1e6, 1e6, 1e6], cr=[0.5, 0.0, 0.0]),
        Hinge(id=12, between=(3, 2), at=[0.0, 0.0, 2.0], k=[np.inf] * 3, kr=[np.inf] * 3),
        Hinge(id=13, between=(2, 6), at=[0.0, 0.0, 2.0], k=[1e7] * 3, kr=[1e5] * 3),
        Hinge(id=14, between=(1, 4), at=[1.0, 0.0, 0.0], k=[2e6] * 3, kr=[2e4] * 3),
        Hinge(id=15, between=(4, 5), at=start, k=[3e6] * 3, kr=[3e4] * 3),
    ]
    points = [NamedPoint("tip", 2, [0.0, 0.0, 2.0], note='the "tip"\nof it'),
              NamedPoint("base_pt", 1, [0.1, -0.2, 0.3]),
              NamedPoint("mid", 6, [0.25, 0.25, 2.0])]
    inputs = [Input("F", "force", [1.0, 1.0, 0.3], point="base_pt"),
              Input("ag", "base_acceleration", [0.2, -0.7, 0.1])]
    outputs = [Output("tip_rel", "tip", [1 / 3, 2 / 3, 0.9], quantity="acceleration",
                      relative_to="base_pt"),
               Output("mid_x", "mid", [0.0, 0.0, -1.0])]
    modes = [{"n": 1, "frequency_hz": 12.5, "paper_mstmm_hz": 12.7,
              "description": 'first "bending"', "source": "made up", "note": "a\nb"},
             {"n": 3, "frequency_hz": 99.99999999999999, "paper_mstmm_hz": None,
              "description": "", "source": "", "note": ""}]
    references = {"waviness": 'paper "W", Table 3\\4', "odd key.with dot": "x\ny",
                  "modes": modes}
    return System(elements=elements, points=points, inputs=inputs, outputs=outputs,
                  root=10, modal_damping=0.025, stiffness_proportional=1.5e-5,
                  name='demo "model"', description="line 1\nline 2 \\ end",
                  references=references)


def test_round_trip_demanding_model():
    system = _demanding_system()
    text, again = round_trip(system, header="first line\nsecond line")
    assert text.startswith("# first line\n# second line\n")
    assert "inf" in text
    assert again.element(1).note == NASTY
    assert again.point("tip").note == 'the "tip"\nof it'
    assert again.references["modes"][1]["paper_mstmm_hz"] is None


def test_written_fields():
    doc = tomllib.loads(dumps_model(_demanding_system()))
    rb = {t["id"]: t for t in doc["rigid_body"]}
    assert np.array(rb[1]["inertia"]).shape == (3, 3)       # off-diagonal terms
    assert rb[4]["inertia"] == [1e-3, 2e-3, 0.0]            # principal values
    assert "inertia" not in rb[2] and "mass" not in rb[3]
    hinges = {t["id"]: t for t in doc["hinge"]}
    assert hinges[10]["k"][0] == float("inf")
    assert "frame" in hinges[10] and "frame" not in hinges[11]
    assert "c" in hinges[10] and "cr" not in hinges[10]
    assert "c" not in hinges[11] and "cr" in hinges[11]
    assert hinges[10]["between"] == ["ground", 1]
    beams = {t["id"]: t for t in doc["beam"]}
    assert "frame" in beams[5] and "y_axis" not in beams[5]
    assert "frame" not in beams[6] and beams[6]["y_axis"] == [0.0, 0.3, 1.0]
    assert beams[6]["Ip"] == 5e-9 and "Ip" not in beams[5]
    R = _demanding_system().element(5).frame
    assert np.array_equal(np.array(beams[5]["frame"]), R)   # rows of R
    assert doc["model"]["references"]["odd key.with dot"] == "x\ny"
    assert [m["n"] for m in doc["reference_mode"]] == [1, 3]


def test_cuts_and_hinge_only_frames():
    # a closed loop with an explicit cut and a hinge with a 90-degree frame
    frame = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    els = [RigidBody(id=1, mass=1.0, cm=[0, 0, 0], inertia=[1, 1, 1]),
           RigidBody(id=2, mass=1.0, cm=[1, 0, 0], inertia=[1, 1, 1]),
           Hinge(id=3, between=(GROUND, 1), at=[0, 0, 0], k=[1e6] * 3, kr=[1e6] * 3),
           Hinge(id=4, between=(1, 2), at=[0.5, 0, 0], k=[1e6] * 3, kr=[1e6] * 3,
                 frame=frame),
           Hinge(id=5, between=(2, 1), at=[0.5, 0.5, 0], k=[1e6] * 3, kr=[1e6] * 3)]
    system = System(elements=els, cuts=("2/5",), root=3, name="loop",
                    references={"modes": []})
    _, again = round_trip(system)
    assert again.cuts == ("2/5",)


def test_directions_bit_exact():
    # normalising a normalised vector again may change its last bits; the writer
    # must still reproduce the stored direction exactly
    rng = np.random.default_rng(7)
    els = [RigidBody(id=1, mass=1.0, cm=[0, 0, 0], inertia=[1, 1, 1]),
           Hinge(id=2, between=(GROUND, 1), at=[0, 0, 0], k=[1e6] * 3, kr=[1e6] * 3)]
    points = [NamedPoint("p", 1, [0, 0, 0])]
    outputs = [Output(f"o{i}", "p", rng.normal(size=3)) for i in range(200)]
    system = System(elements=els, points=points, outputs=outputs,
                    references={"modes": []})
    round_trip(system)


def test_dump_model_file(tmp_path):
    system = _demanding_system()
    path = dump_model(system, tmp_path / "m.toml", header="written by a test")
    assert path.read_text(encoding="utf-8").startswith("# written by a test\n")
    assert_same_system(system, load_model(path))
