"""Bad input to the FMU is answered with fmi2Error and a message, never a crash.

FMI 2.0 sec. 2.1.3 (status codes: fmi2Error -- the instance must be reset or restored
with fmi2SetFMUstate) and sec. 4.2.4 (co-simulation state machine).  Each case checks
the status, that the message reaches the logger although logging is off, and that the
instance is usable again after fmi2Reset (or untouched, where nothing was applied).
"""

import math

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from conftest import Slave, holder_mode, library_state_space

FMI2_ERROR = 3
H = 1e-4


def _raises_error(call, *args, **kwargs):
    with pytest.raises(FMICallException) as info:
        call(*args, **kwargs)
    assert info.value.status == FMI2_ERROR, info.value
    return info.value


def _logged(slave, *needles):
    text = " | ".join(m for st, m in slave.messages if st >= FMI2_ERROR)
    for needle in needles:
        assert needle in text, (needle, text)


def _runs_after_reset(slave, **start):
    slave.fmu.reset()
    slave.start_values = start
    slave.init()
    y = slave.run([[0.0, 0.0, 1.0, 0.0, 0.0, 0.0]] * 3, H)
    assert np.all(np.isfinite(y)) and np.abs(y).max() > 0


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e300])   # 1e300: overflow
def test_non_finite_input_is_refused_and_nothing_is_set(ufcmt_dir, bad):
    s = Slave(ufcmt_dir, "nan").init()
    s.run([[0.0, 0.0, 2.0, 0.0, 0.0, 0.0]], H)
    _raises_error(s.fmu.setReal, [s.vr["Fz"]], [bad])
    _logged(s, "Fz")
    assert s.real("Fz") == [2.0]              # the previous value is kept
    _runs_after_reset(s)
    s.free()


@pytest.mark.parametrize("h", [0.0, -1e-4, math.nan, math.inf])
def test_bad_step_size(ufcmt_dir, h):
    s = Slave(ufcmt_dir, "step").init()
    _raises_error(s.fmu.doStep, currentCommunicationPoint=0.0, communicationStepSize=h)
    _logged(s, "step")
    _runs_after_reset(s)
    s.free()


def test_step_that_does_not_start_at_the_fmu_time(ufcmt_dir):
    s = Slave(ufcmt_dir, "gap").init()
    s.run([[0.0] * 6] * 2, H)                 # the FMU is at t = 2e-4
    _raises_error(s.fmu.doStep, currentCommunicationPoint=5e-4, communicationStepSize=H)
    _logged(s, "t = 0.0005", "t = 0.0002")
    _runs_after_reset(s)
    s.free()


def test_calls_in_the_wrong_state(ufcmt_dir):
    s = Slave(ufcmt_dir, "order")
    _raises_error(s.fmu.doStep, currentCommunicationPoint=0.0, communicationStepSize=H)
    s.fmu.setupExperiment(startTime=0.0)
    _raises_error(s.fmu.exitInitializationMode)            # not in initialisation mode
    s.fmu.enterInitializationMode()
    _raises_error(s.fmu.enterInitializationMode)
    s.fmu.exitInitializationMode()
    _raises_error(s.fmu.setReal, [s.vr["hinge30.k_z"]], [1e8])     # fixed after init
    _raises_error(s.fmu.setReal, [s.vr["tip_rel_z"]], [1.0])       # an output
    _raises_error(s.fmu.setReal, [s.vr["f_mode_1"]], [1.0])        # calculated
    _raises_error(s.fmu.setupExperiment, startTime=0.0)
    _logged(s, "fmi2DoStep", "hinge30.k_z", "tip_rel_z")
    s.run([[0.0, 0.0, 1.0, 0.0, 0.0, 0.0]], H)           # still fine: nothing applied
    s.fmu.terminate()
    _raises_error(s.fmu.doStep, currentCommunicationPoint=s.t, communicationStepSize=H)
    s.fmu.freeInstance()


@pytest.mark.parametrize("name, value, needle", [
    ("hinge30.k_z", -1e8, "element 30"),          # a negative stiffness
    ("hinge30.k_z", 0.0, "element 30"),
    ("zeta", 1.0, "zeta"),                        # damping ratio outside [0, 1)
    ("zeta", -0.01, "zeta"),
    ("f_max", 5.0, "no mode at or below"),        # lowest mode: 7.45 Hz (Table 3)
    ("f_max", -1.0, "f_max"),
])
def test_invalid_parameters_are_refused_at_initialisation(ufcmt_dir, name, value, needle):
    s = Slave(ufcmt_dir, f"par_{name}", start_values={name: value})
    s.fmu.setupExperiment(startTime=0.0)
    s.fmu.enterInitializationMode()
    s.fmu.setReal([s.vr[name]], [value])
    _raises_error(s.fmu.exitInitializationMode)
    _logged(s, needle)
    _raises_error(s.fmu.doStep, currentCommunicationPoint=0.0, communicationStepSize=H)
    _runs_after_reset(s)                            # defaults again after a reset
    s.free()


def test_corrupted_serialized_state_is_refused(ufcmt_dir):
    s = Slave(ufcmt_dir, "blob").init()
    s.run([[0.0, 0.0, 1.0, 0.0, 0.0, 0.0]] * 5, H)
    snap = s.fmu.getFMUstate()
    blob = bytearray(s.fmu.serializeFMUstate(snap))
    s.fmu.freeFMUstate(snap)
    before = s.real("tip_rel_z")
    for bad in (bytes(blob[:-9]), b"\x00" * len(blob), bytes(blob[:12])):
        try:
            st = s.fmu.deSerializeFMUstate(bad)
        except FMICallException as err:
            assert err.status == FMI2_ERROR
            continue
        _raises_error(s.fmu.setFMUstate, st)
        s.fmu.freeFMUstate(st)
    assert s.real("tip_rel_z") == before
    s.free()


def test_step_past_the_stop_time(ufcmt_dir):
    # FMI 2.0 sec. 2.1.6: with stopTimeDefined, a step beyond stopTime is an error
    s = Slave(ufcmt_dir, "stop")
    s.fmu.setupExperiment(startTime=0.0, stopTime=2e-4)
    s.fmu.enterInitializationMode()
    s.fmu.exitInitializationMode()
    s.run([[0.0] * 6] * 2, H)                  # ends exactly at the stop time: fine
    _raises_error(s.fmu.doStep, currentCommunicationPoint=s.t, communicationStepSize=H)
    _logged(s, "stop time")
    s.free()


def test_a_step_too_long_to_discretise_is_refused(ufcmt_dir):
    # exp(A h) overflows for h = 1e300 s: refused instead of NaN outputs with fmi2OK
    s = Slave(ufcmt_dir, "huge").init()
    _raises_error(s.fmu.doStep, currentCommunicationPoint=0.0, communicationStepSize=1e300)
    _logged(s, "too long")
    _runs_after_reset(s)
    s.free()


def test_f_max_far_above_the_build_cut_off_is_refused(ufcmt_dir):
    # a re-solve up to 16 kHz takes minutes and its count is unverified: refuse early
    s = Slave(ufcmt_dir, "fmax_big")
    s.fmu.setupExperiment(startTime=0.0)
    s.fmu.enterInitializationMode()
    s.fmu.setReal([s.vr["f_max"]], [16000.0])
    _raises_error(s.fmu.exitInitializationMode)
    _logged(s, "at most 5000 Hz")
    s.free()


def test_outputs_read_in_initialisation_mode_see_the_parameters_and_inputs(ufcmt_dir):
    # a master resolving initial values reads outputs and calculated parameters in
    # initialisation mode: they must reflect what was set (D u, re-solved modes)
    ss = library_state_space()
    f_holder = f"f_mode_{holder_mode()}"
    s = Slave(ufcmt_dir, "initread")
    s.fmu.setupExperiment(startTime=0.0)
    s.fmu.enterInitializationMode()
    s.fmu.setReal([s.vr["Fz"]], [1.0])
    y = s.real("tip_rel_z", "tip_acc_z")
    d = ss.D[[ss.outputs.index("tip_rel_z"), ss.outputs.index("tip_acc_z")],
             ss.inputs.index("Fz")]
    np.testing.assert_allclose(y, d, rtol=1e-12)
    s.fmu.setReal([s.vr["hinge30.k_z"]], [1.2e8])
    f17 = s.real(f_holder)[0]
    s.fmu.exitInitializationMode()
    # re-solved: the holder mode (Table 3 mode 17) 978 -> above 1 kHz
    assert f17 == s.real(f_holder)[0] and f17 > 1000.0
    s.free()
