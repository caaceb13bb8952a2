"""Rough edges of the ``ufcmt`` command line and the library calls behind it.

Each test names the defect it pins (it failed before the fix).  Always pass ``--model``
or use small example models where the bundled machine is not the point.
"""

import json
import re
import shlex
from pathlib import Path

import numpy as np
import pytest

from mstmm.modelfile import examples_dir, load_model


def _example(name):
    return examples_dir() / f"{name}.toml"


RBS = str(_example("rigid_body_on_springs"))
CHAIN = str(_example("spring_mass_chain"))


# ------------------------------------------------------------------ classify: BLAS
def test_classify_runs_on_one_blas_thread():
    # classify computes the strain energies (many tiny matrix products) outside the
    # solvers; with multi-threaded OpenBLAS it took 0.3-7.5 s instead of 0.1-0.25 s for
    # the bundled model on a loaded machine.  It must run under single_threaded.
    threadpoolctl = pytest.importorskip("threadpoolctl")
    if not threadpoolctl.threadpool_info():
        pytest.skip("no BLAS library visible to threadpoolctl")
    from mstmm.classify import classify
    from mstmm.eigen import natural_frequencies
    from mstmm.modes import mode_shapes
    shape = mode_shapes(natural_frequencies(load_model(_example("spring_mass_chain")),
                                            50.0))[0]
    seen = []

    def spy(method):
        def inner(*a, **k):
            seen.append(max(i["num_threads"] for i in threadpoolctl.threadpool_info()
                            if i["user_api"] == "blas"))
            return method(*a, **k)
        return inner
    shape.kinetic_energy_by_body = spy(shape.kinetic_energy_by_body)
    shape.strain_energy_by_element = spy(shape.strain_energy_by_element)
    with threadpoolctl.threadpool_limits(limits=2, user_api="blas"):
        classify(shape)
    assert seen and all(n == 1 for n in seen), seen


# ------------------------------------------------ messages: plain numbers, not reprs
def _beam():
    from mstmm.elements import Beam
    return Beam(id=2, start=[0.0, 0.0, 0.0], end=[1.0, 0.0, 0.0])


def _hinge(**kw):
    from mstmm.elements import Hinge
    return Hinge(**{"id": 5, "between": ("ground", 1), **kw})


def _rigid(**kw):
    from mstmm.elements import RigidBody
    return RigidBody(**{"id": 1, "mass": 1.0, "inertia": [1.0, 1.0, 1.0], **kw})


def _system(*elements, points=()):
    from mstmm.system import NamedPoint, System
    return System(elements=elements, points=[NamedPoint(*p) for p in points])


def _zoh(dt):
    from mstmm.simulate import discretize_zoh
    return discretize_zoh(np.zeros((1, 1)), np.zeros((1, 1)), dt)


def _set(value):
    from mstmm.parameters import set_parameter
    chain = load_model(_example("spring_mass_chain"))
    return set_parameter(chain, f"{chain.hinges[0].id}.k_z", value)


# inputs whose error messages were built from numpy values
BAD_INPUT = {
    "negative stiffness": lambda: _hinge(k=np.array([-1.0, 1.0, 1.0])),
    "negative damping": lambda: _hinge(c=np.array([-1.0, 0.0, 0.0])),
    "non-finite vector": lambda: _rigid(cm=np.array([np.nan, 0.0, 0.0])),
    "array as a number": lambda: _rigid(mass=np.array([1.0, 2.0])),
    "float as an element id": lambda: _hinge(between=("ground", np.float64(1.5))),
    "hinge off the beam end": lambda: _system(
        _beam(), _hinge(between=("ground", 2), at=[0.5, 0.0, 0.0])),
    "point off the beam axis": lambda: _system(
        _beam(), _hinge(between=("ground", 2), at=[0.0, 0.0, 0.0]),
        points=[("p", 2, [0.5, 0.25, 0.0])]),
    "bad step size": lambda: _zoh(np.float64(-0.5)),
    "bad parameter value": lambda: _set(np.array([1.0, 2.0])),
}


@pytest.mark.parametrize("label", BAD_INPUT)
def test_messages_print_plain_numbers(label):
    # numpy 2 reprs (np.float64(1.5)) leaked into ModelError/ValueError messages through
    # f"{list(arr)}" and f"{x!r}"; a message must show plain numbers
    with pytest.raises(ValueError) as info:
        BAD_INPUT[label]()
    msg = str(info.value)
    assert "np." not in msg and "array(" not in msg, msg
    assert any(ch.isdigit() for ch in msg), msg


# ----------------------------------------- response: f = 0 limit, channel units
def test_ground_term_at_zero_frequency():
    from mstmm.response import _ground_term
    from mstmm.system import Input, Output
    ag = Input("ag_z", "base_acceleration", [0.0, 0.0, 1.0])
    w = np.array([0.0, 1.0, 2.0])
    acc = _ground_term(ag, Output("a", "p", [0.0, 0.0, 1.0], "acceleration"), w)
    vel = _ground_term(ag, Output("v", "p", [0.0, 0.0, 1.0], "velocity"), w)
    dis = _ground_term(ag, Output("x", "p", [0.0, 0.0, 1.0], "displacement"), w)
    np.testing.assert_array_equal(acc, [1.0, 1.0, 1.0])        # limit at 0: was NaN
    np.testing.assert_array_equal(vel, [complex(0, -np.inf), -1j, -0.5j])
    np.testing.assert_array_equal(dis, [-np.inf, -1.0, -0.25])
    assert not np.isnan(np.concatenate([acc, vel, dis])).any()
    across = _ground_term(ag, Output("x", "p", [1.0, 0.0, 0.0], "displacement"), w)
    assert np.all(across == 0)                                 # was 0/0 = NaN at 0 Hz


@pytest.mark.parametrize("route", ["direct", "modal"])
def test_frf_at_zero_frequency_is_the_limit(route):
    # absolute acceleration of any point under ground acceleration -> a_g as f -> 0
    from mstmm.response import frf_direct, frf_modal
    system = load_model(RBS)
    f = [0.0, 1e-3, 1.0]
    if route == "direct":
        res = frf_direct(system, f, ["ag_z", "F_z"], ["corner_top_acc_z", "spindle_z"])
    else:
        res = frf_modal(system, f, ["ag_z", "F_z"], ["corner_top_acc_z", "spindle_z"],
                        fmax_hz=100.0)
    acc = res.channel("corner_top_acc_z", "ag_z")
    assert acc[0] == pytest.approx(1.0, abs=1e-12)
    assert acc[1] == pytest.approx(acc[0], abs=1e-5)
    dis = res.channel("spindle_z", "ag_z")               # ground displacement unbounded
    assert dis.real[0] == -np.inf and not np.isnan(dis[0])
    assert np.isfinite(res.channel("spindle_z", "F_z")).all()


def test_frf_units():
    from mstmm.response import frf_unit
    from mstmm.system import Input, Output
    F = Input("F", "force", [1.0, 0.0, 0.0], point="p")
    Mo = Input("M", "moment", [1.0, 0.0, 0.0], point="p")
    ag = Input("ag", "base_acceleration", [1.0, 0.0, 0.0])
    x, v, a = (Output(q, "p", [1.0, 0.0, 0.0], q)
               for q in ("displacement", "velocity", "acceleration"))
    assert frf_unit(F, x) == "m/N" and frf_unit(F, v) == "(m/s)/N"
    assert frf_unit(F, a) == "(m/s^2)/N" and frf_unit(Mo, x) == "m/(N m)"
    assert frf_unit(ag, a) == "(m/s^2)/(m/s^2)" and frf_unit(ag, x) == "m/(m/s^2)"


# ------------------------------------------------------ modes: shapes above fmin
def test_mode_shapes_above_fmin_are_the_tail_of_all():
    from mstmm.eigen import natural_frequencies
    from mstmm.modes import mode_shapes
    res = natural_frequencies(load_model(RBS), 20.0)
    every, tail = mode_shapes(res), mode_shapes(res, fmin_hz=10.0)
    assert [s.frequency_hz for s in tail] == [s.frequency_hz for s in every[2:]]
    for a, b in zip(tail, every[2:]):
        np.testing.assert_allclose(a.z, b.z, rtol=1e-12, atol=1e-12 * np.abs(b.z).max())
