"""Rough edges of the ``ufcmt`` command line and the library calls behind it.

Each test names the defect it pins (it failed before the fix).  Always pass ``--model``
or use small example models where the bundled machine is not the point.
"""

import json

import numpy as np
import pytest

from mstmm.modelfile import examples_dir, load_model


def _example(name):
    return examples_dir() / f"{name}.toml"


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
