"""FMU state: get/set and serialize/deserialize round trips, reset, several instances.

The FMU's state is the time, the modal state vector and every variable value; restoring
it must make the continuation bit-identical to the uninterrupted run (np.array_equal,
no tolerance: the same floating-point operations on the same numbers).
"""

import numpy as np

from conftest import Slave, holder_mode, ufcmt_system
from fmu_src.crosscheck_files import standard_excitation

H = 1e-4


def _u(n, k0=0, scale=1.0):
    t = (k0 + np.arange(n)) * H
    return scale * standard_excitation(ufcmt_system(), t)


def test_get_set_state_continues_bit_exactly(ufcmt_dir):
    s = Slave(ufcmt_dir, "state").init()
    s.run(_u(400), H)
    snap = s.fmu.getFMUstate()
    t_snap = s.t
    a = s.run(_u(300, 400), H)
    s.fmu.setFMUstate(snap)
    s.t = t_snap
    b = s.run(_u(300, 400), H)
    s.fmu.freeFMUstate(snap)
    s.free()
    assert np.abs(a).max() > 0
    np.testing.assert_array_equal(a, b)


def test_serialized_state_restores_in_another_instance(ufcmt_dir):
    s = Slave(ufcmt_dir, "ser_a").init()
    s.run(_u(250), H)
    snap = s.fmu.getFMUstate()
    blob = bytes(s.fmu.serializeFMUstate(snap))
    s.fmu.freeFMUstate(snap)
    t_snap = s.t
    a = s.run(_u(200, 250), H)
    s.free()

    r = Slave(ufcmt_dir, "ser_b").init()
    r.run(_u(37, 0, scale=3.0), H)                 # a different history, then restore
    st = r.fmu.deSerializeFMUstate(blob)
    r.fmu.setFMUstate(st)
    r.fmu.freeFMUstate(st)
    r.t = t_snap
    b = r.run(_u(200, 250), H)
    r.free()
    np.testing.assert_array_equal(a, b)


def test_state_carries_the_parameters_it_was_taken_with(ufcmt_dir):
    # a snapshot of an instance with a stiffer hinge 30, restored into a default one,
    # continues with the stiffer model (the restoring instance re-solves or reuses it)
    s = Slave(ufcmt_dir, "par_a", start_values={"hinge30.k_z": 1.2e8}).init()
    s.run(_u(100), H)
    blob = bytes(s.fmu.serializeFMUstate(snap := s.fmu.getFMUstate()))
    s.fmu.freeFMUstate(snap)
    t_snap = s.t
    a = s.run(_u(100, 100), H)
    f_holder = f"f_mode_{holder_mode()}"
    f17 = s.real(f_holder)
    s.free()
    r = Slave(ufcmt_dir, "par_b").init()
    assert r.real(f_holder) != f17
    st = r.fmu.deSerializeFMUstate(blob)
    r.fmu.setFMUstate(st)
    r.fmu.freeFMUstate(st)
    r.t = t_snap
    assert r.real("hinge30.k_z", f_holder) == [1.2e8] + f17
    b = r.run(_u(100, 100), H)
    r.free()
    np.testing.assert_array_equal(a, b)


def test_reset_starts_again_from_rest(ufcmt_dir):
    s = Slave(ufcmt_dir, "reset").init()
    first = s.run(_u(200), H)
    s.fmu.reset()
    s.init()
    again = s.run(_u(200), H)
    s.free()
    np.testing.assert_array_equal(first, again)


def test_instances_in_one_process_are_independent(ufcmt_dir):
    solo = Slave(ufcmt_dir, "solo").init()
    want = solo.run(_u(150), H)
    solo.free()
    a = Slave(ufcmt_dir, "a").init()
    b = Slave(ufcmt_dir, "b").init()
    ya, yb = [], []
    for k in range(150):                        # interleaved, different inputs
        ya.append(a.run(_u(1, k), H)[0])
        yb.append(b.run(_u(1, k, scale=-2.0), H)[0])
    a.free()
    b.free()
    np.testing.assert_array_equal(np.array(ya), want)
    np.testing.assert_allclose(np.array(yb), -2.0 * want, rtol=1e-12,
                               atol=1e-12 * np.abs(want).max())   # linearity, round-off
