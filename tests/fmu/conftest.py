"""Shared fixtures of the FMU tests: one freshly built UFCMT FMU per test session.

The FMU is built the way the README builds it (``ufcmt fmu build --tunable 30.k_z``,
through the importable ``build_fmu``), into a temporary folder, so every FMU test
checks the current source, never a stale ``dist/``.
"""

from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from mstmm.modelfile import default_model_path, load_model

FMAX_HZ = 2000.0          # the build's (and README's) cut-off of the retained modes


@pytest.fixture(autouse=True)
def _restore_sys_path():
    """Loading the FMU in this process puts its ``resources`` folder (with the FMU's
    copy of ``mstmm``) on ``sys.path`` (pythonfmu does); a test leaves it as it found
    it, so that processes started by later tests import the project's packages."""
    import sys
    saved = list(sys.path)
    yield
    sys.path[:] = saved


@pytest.fixture(scope="session")
def ufcmt_fmu(tmp_path_factory):
    """The built FMU: a ``BuildResult`` (``.fmu``, ``.crosscheck``, ``.guid``, ...)."""
    from fmu_src.build import build_fmu
    out = tmp_path_factory.mktemp("fmu") / "UFCMT.fmu"
    return build_fmu(output=out, tunables=["30.k_z"], fmax_hz=FMAX_HZ)


@pytest.fixture(scope="session")
def ufcmt_dir(ufcmt_fmu, tmp_path_factory):
    """The FMU extracted once (for FMU2Slave-level tests)."""
    from fmpy import extract
    return Path(extract(str(ufcmt_fmu.fmu), str(tmp_path_factory.mktemp("unzipped"))))


@lru_cache(maxsize=None)
def ufcmt_system():
    return load_model(default_model_path())


def holder_mode() -> int:
    """The bundled model's mode number of the tool holder along z: the mode its
    ``[[reference_mode]]`` table pairs with Table 3 mode 17 (waviness paper 3.3, "the
    tool holder is moving along the z-axis"); unmeasured modes lie below it."""
    refs = sorted(ufcmt_system().references["modes"], key=lambda r: r["n"])
    return int(refs[16]["n"])


@lru_cache(maxsize=None)
def library_state_space(fmax_hz=FMAX_HZ):
    """The library's own modal state space of the bundled model (independent eigen solve)."""
    from mstmm.response import modal_state_space
    return modal_state_space(ufcmt_system(), fmax_hz=fmax_hz)


class Slave:
    """A thin FMU2Slave driver that records the FMU's log messages."""

    def __init__(self, unzipdir, name="inst", start_values=None, logging_on=False):
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave
        self.md = read_model_description(str(unzipdir))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.messages = []

        def logger(component, instanceName, status, category, message):
            self.messages.append((int(status), message.decode("utf-8", "replace")))

        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=str(unzipdir),
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.callbacks = _callbacks(logger)           # kept alive as long as the instance
        self.fmu.instantiate(loggingOn=logging_on, callbacks=self.callbacks)
        self.inputs = [v.name for v in self.md.modelVariables if v.causality == "input"]
        self.outputs = [v.name for v in self.md.modelVariables if v.causality == "output"]
        self.in_vr = [self.vr[n] for n in self.inputs]
        self.out_vr = [self.vr[n] for n in self.outputs]
        self.start_values = start_values or {}
        self.t = 0.0

    def init(self, t0=0.0):
        self.fmu.setupExperiment(startTime=t0)
        self.fmu.enterInitializationMode()
        for name, value in self.start_values.items():
            self.fmu.setReal([self.vr[name]], [value])
        self.fmu.exitInitializationMode()
        self.t = t0
        return self

    def run(self, u, h):
        """Step through the input rows; outputs right after each step, shape (n, n_out)."""
        y = np.empty((len(u), len(self.out_vr)))
        for k, row in enumerate(u):
            self.fmu.setReal(self.in_vr, list(row))
            self.fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=h)
            self.t += h
            y[k] = self.fmu.getReal(self.out_vr)
        return y

    def real(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def free(self):
        try:
            self.fmu.terminate()
        except Exception:
            pass
        self.fmu.freeInstance()


def _callbacks(logger):
    """fmi2CallbackFunctions with a Python logger (FMPy's proxy formats the varargs)."""
    from ctypes import byref
    from fmpy import calloc, free
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
    from fmpy.logging import addLoggerProxy
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(byref(cb))
    return cb
