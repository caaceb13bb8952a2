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

