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


# ================================================================ the command line
def _run(capsys, argv):
    from mstmm.cli import main
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def _strict_json(text):
    """json.loads that refuses NaN/Infinity (not JSON, RFC 8259)."""
    def refuse(name):
        raise ValueError(f"not JSON: {name}")
    return json.loads(text, parse_constant=refuse)


# ---------------------------------------------- 1: absolute mode numbers in a band
def test_modes_in_a_band_keep_their_absolute_numbers(capsys):
    # was: --fmin 10 --fmax 20 numbered the 17.13 Hz mode 1 and compared it with the
    # 8.314 Hz reference mode 1 (+106 %); the band holds modes 3 and 4 of the model
    rc, out, err = _run(capsys, ["modes", "--model", RBS, "--fmin", "10", "--fmax", "20",
                                 "--json"])
    assert rc == 0, err
    doc = _strict_json(out)
    assert [m["n"] for m in doc["modes"]] == [3, 4]
    assert [m["reference_hz"] for m in doc["modes"]] == [17.133, 18.199]
    assert all(abs(m["rel_error_pct"]) < 0.1 for m in doc["modes"])
    assert doc["band_hz"] == [10.0, 20.0] and doc["modes_below_fmax"] == 4


def test_modes_in_a_band_table(capsys):
    rc, out, err = _run(capsys, ["modes", "--model", RBS, "--fmin", "10", "--fmax", "20"])
    assert rc == 0, err
    rows = [ln.split() for ln in out.splitlines() if ln[:3].strip().isdigit()]
    assert [r[0] for r in rows] == ["3", "4"]
    assert rows[0][2] == "17.13" and abs(float(rows[0][3])) < 0.1


def test_modes_band_of_the_bundled_machine(capsys):
    # the reported case: (150, 300] Hz compared 177.8 Hz with the 7.45 Hz mode 1
    rc, out, err = _run(capsys, ["modes", "--fmin", "150", "--fmax", "300", "--json"])
    assert rc == 0, err
    doc = _strict_json(out)
    assert doc["modes"] and doc["modes"][0]["n"] > 1
    assert doc["verified_count"] is True
    for m in doc["modes"]:
        assert m["frequency_hz"] > 150
        if m["rel_error_pct"] is not None:
            assert abs(m["rel_error_pct"]) < 5, m      # the model is within 3 % of test


def test_modes_report_numbers_from_the_model_s_first_mode():
    from mstmm.cli import modes_report, solve_modes
    system = load_model(RBS)
    doc = modes_report(system, 20.0, 10.0)
    assert [m["n"] for m in doc["modes"]] == [3, 4]
    run = solve_modes(system, 20.0, 10.0)
    assert run.numbers == [3, 4] and len(run.shapes) == 2
    np.testing.assert_allclose([s.frequency_hz for s in run.shapes],
                               run.modal.frequencies_hz[2:4], rtol=0, atol=0)


# ------------------------------------------------------ 12: evaluations, elapsed
def test_modes_json_has_evaluations_and_elapsed(capsys):
    rc, out, err = _run(capsys, ["modes", "--model", CHAIN, "--fmax", "50", "--json"])
    doc = _strict_json(out)
    assert isinstance(doc["evaluations"], int) and doc["evaluations"] > 0
    assert isinstance(doc["elapsed_s"], float) and doc["elapsed_s"] > 0


# -------------------------------------------------- 2: --plot reuses the solution
def _count_solves(monkeypatch):
    import mstmm.eigen
    calls = []
    real = mstmm.eigen.natural_frequencies

    def counting(*a, **k):
        calls.append((a[1:], k))
        return real(*a, **k)
    monkeypatch.setattr(mstmm.eigen, "natural_frequencies", counting)
    return calls


def test_plot_reuses_the_one_solution(capsys, monkeypatch, tmp_path):
    calls = _count_solves(monkeypatch)
    rc, out, err = _run(capsys, ["modes", "--model", RBS, "--fmin", "10", "--fmax", "20",
                                 "--plot", "4", "--out", str(tmp_path), "--json"])
    assert rc == 0, err
    assert len(calls) == 1, calls                  # was 2: plot_modes solved again
    doc = _strict_json(out)
    assert doc["plots"] == [str(tmp_path / "mode_04.png")]
    assert (tmp_path / "mode_04.png").stat().st_size > 0


def test_plot_refuses_a_mode_outside_the_band(capsys, tmp_path):
    # was: --plot ignored --fmin and drew the 8.3 Hz mode 1
    rc, out, err = _run(capsys, ["modes", "--model", RBS, "--fmin", "10", "--fmax", "20",
                                 "--plot", "1", "--out", str(tmp_path), "--json"])
    assert rc == 2 and out == ""
    assert "mode 1 (8.31 Hz) is outside the band (10, 20] Hz" in err, err
    assert "modes 3..4" in err
    assert not list(tmp_path.iterdir())
    rc, out, err = _run(capsys, ["modes", "--model", RBS, "--fmax", "20", "--plot", "9",
                                 "--out", str(tmp_path)])
    assert rc == 2 and "no mode 9" in err


# ----------------------------------------------- 4: f = 0 and strict JSON output
def test_frf_json_at_zero_frequency_is_strict_json(capsys):
    rc, out, err = _run(capsys, ["frf", "--model", RBS, "--input", "ag_z", "--output",
                                 "corner_top_acc_z", "--fmin", "0", "--fmax", "10",
                                 "--points", "3", "--json"])
    assert rc == 0, err
    doc = _strict_json(out)                        # was: NaN in the document
    assert doc["real"][0] == pytest.approx(1.0) and doc["imag"][0] == pytest.approx(0.0)
    rc, out, err = _run(capsys, ["frf", "--model", RBS, "--input", "ag_z", "--output",
                                 "spindle_z", "--fmin", "0", "--fmax", "10", "--points", "3",
                                 "--method", "modal", "--json"])
    assert rc == 0, err
    doc = _strict_json(out)                        # was: -Infinity and NaN
    assert doc["real"][0] is None and doc["real"][1] is not None
    assert "non-finite" in err and "real[0]" in err and "unbounded" in err


def test_json_document_never_writes_nan():
    from mstmm.cli import json_document
    text = json_document({"a": float("nan"), "b": [np.float64(np.inf), np.int64(3)],
                          "c": np.array([1.5, -np.inf]), "d": "x"})
    assert _strict_json(text) == {"a": None, "b": [None, 3], "c": [1.5, None], "d": "x"}


# ----------------------------------------------------------- 5: impossible ranges
@pytest.mark.parametrize("argv, flag", [
    (["modes", "--fmin", "300", "--fmax", "150"], "--fmin"),
    (["modes", "--fmin", "-1"], "--fmin"),
    (["modes", "--fmin", "20", "--fmax", "20"], "--fmin"),
    (["modes", "--fmax", "nan"], "--fmax"),
    (["modes", "--fmax", "inf"], "--fmax"),
    (["modes", "--plot", "0"], "--plot"),
    (["frf", "--input", "F_z", "--output", "spindle_z", "--points", "0"], "--points"),
    (["frf", "--input", "F_z", "--output", "spindle_z", "--points", "-3"], "--points"),
    (["frf", "--input", "F_z", "--output", "spindle_z", "--points", "1"], "--points"),
    (["frf", "--input", "F_z", "--output", "spindle_z", "--fmin", "300", "--fmax", "150"],
     "--fmin"),
    (["frf", "--input", "F_z", "--output", "spindle_z", "--fmin", "-1"], "--fmin"),
    (["frf", "--input", "F_z", "--output", "spindle_z", "--method", "modal",
      "--modes-fmax", "-5"], "--modes-fmax"),
], ids=lambda v: " ".join(v) if isinstance(v, list) else None)
def test_impossible_ranges_are_one_line_errors(argv, flag, capsys):
    # was: a reversed FRF band ran silently, --points 0 printed numpy's "zero-size array
    # to reduction operation maximum", --fmin -1 named the library's fmin_hz
    rc, out, err = _run(capsys, argv[:1] + ["--model", RBS] + argv[1:])
    assert rc == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"ufcmt {argv[0]}: error: ") and flag in lines[0], err


# ------------------------------------------ 6: direct FRF and modal damping
def test_direct_frf_warns_that_it_ignores_modal_damping(capsys):
    # rigid_body_on_springs declares modal_damping = 0.05 and has hinge dampers: auto
    # picks direct, which silently dropped the 5 % (1.5596 direct vs 1.538 modal, 10 Hz)
    for method in ("auto", "direct"):
        rc, out, err = _run(capsys, ["frf", "--model", RBS, "--input", "ag_z", "--output",
                                     "corner_top_acc_z", "--fmin", "10", "--fmax", "10",
                                     "--points", "1", "--method", method, "--json"])
        assert rc == 0 and _strict_json(out)["method"] == "direct"
        assert "WARNING" in err and "'machine on four isolators'" in err, err
        assert "modal_damping = 0.05" in err and "physical damping only" in err
        assert "--method modal" in err
    rc, out, err = _run(capsys, ["frf", "--model", RBS, "--input", "ag_z", "--output",
                                 "corner_top_acc_z", "--fmin", "10", "--fmax", "10",
                                 "--points", "1", "--method", "modal", "--json"])
    assert rc == 0 and "modal_damping" not in err


def test_frf_help_says_direct_ignores_modal_damping(capsys):
    from mstmm.cli import main
    with pytest.raises(SystemExit) as info:
        main(["frf", "--help"])
    assert info.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "physical damping only" in text and "modal_damping" in text


# --------------------------------------------------------- 8: a closed stdout pipe
@pytest.mark.parametrize("argv", [["info"], ["modes", "--fmax", "40"]], ids=" ".join)
def test_closed_stdout_pipe_is_no_traceback(argv):
    # `ufcmt modes | head -2`: the reader is gone before the output is written
    import os
    import subprocess
    import sys
    from pathlib import Path
    r, w = os.pipe()
    os.close(r)
    try:
        proc = subprocess.Popen([sys.executable, "-m", "mstmm.cli", *argv, "--model", RBS],
                                stdout=w, stderr=subprocess.PIPE,
                                cwd=Path(__file__).resolve().parents[2])
    finally:
        os.close(w)
    _, err = proc.communicate(timeout=300)
    err = err.decode()
    assert "Traceback" not in err and "BrokenPipe" not in err, err
    assert proc.returncode == 141, err


# ------------------------------------------------------------------- 9: units
@pytest.mark.parametrize("inp, outp, unit", [("F5_z", "z5", "m/N"),
                                             ("ag_z", "a5_z", "(m/s^2)/(m/s^2)")])
def test_frf_output_carries_its_unit(inp, outp, unit, capsys):
    argv = ["frf", "--model", CHAIN, "--input", inp, "--output", outp, "--fmin", "1",
            "--fmax", "5", "--points", "3"]
    rc, out, err = _run(capsys, argv + ["--json"])
    doc = _strict_json(out)
    assert doc["unit"] == unit
    assert doc["units"] == {"frequency_hz": "Hz", "real": unit, "imag": unit}
    rc, out, err = _run(capsys, argv)
    assert f"|H| [{unit}]" in out and "f [Hz]" in out and "phase [deg]" in out


def test_modes_units(capsys):
    rc, out, err = _run(capsys, ["modes", "--model", CHAIN, "--fmax", "50", "--json"])
    units = _strict_json(out)["units"]
    assert units["frequency_hz"] == units["reference_hz"] == "Hz"
    assert units["rel_error_pct"] == "%" and units["elapsed_s"] == "s"
    rc, out, err = _run(capsys, ["modes", "--model", CHAIN, "--fmax", "50"])
    assert "f [Hz]" in out and "test [Hz]" in out and "err [%]" in out


# ------------------------------------------------------ 10: version, info, help, -v
def test_version(capsys):
    from importlib.metadata import version
    from mstmm.cli import main
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"ufcmt {version('ufcmt-twin')}"


def test_info_json(capsys):
    rc, out, err = _run(capsys, ["info", "--model", RBS, "--json"])
    assert rc == 0, err
    doc = _strict_json(out)
    assert doc["model"] == "machine on four isolators"
    assert [i["name"] for i in doc["inputs"]] == ["ag_x", "ag_y", "ag_z", "F_z"]
    assert doc["inputs"][3] == {"name": "F_z", "kind": "force", "point": "spindle",
                                "direction": [0.0, 0.0, 1.0], "unit": "N"}
    assert [o["name"] for o in doc["outputs"]] == ["spindle_x", "spindle_y", "spindle_z",
                                                   "corner_top_acc_z"]
    assert doc["outputs"][3]["unit"] == "m/s^2"
    assert doc["bodies"] == [{"id": 1, "name": "machine", "kind": "rigid", "mass": 500.0}]
    assert [h["id"] for h in doc["hinges"]] == [11, 12, 13, 14]
    h = doc["hinges"][0]
    assert h["between"] == ["ground", 1] and h["k"] == [4e5, 6e5, 1.5e6]
    assert h["kr"] == [500.0, 500.0, 300.0] and h["name"] == "isolator +x +y"
    assert doc["units"]["mass"] == "kg" and doc["units"]["k"] == "N/m"


def test_info_of_the_bundled_machine(capsys):
    # rigid directions (inf) are null, without a warning; beams are listed with mass
    rc, out, err = _run(capsys, ["info", "--json"])
    assert rc == 0 and err == ""
    doc = _strict_json(out)
    assert {"Fx", "Fy", "Fz", "ag_x", "ag_y", "ag_z"} <= {i["name"] for i in doc["inputs"]}
    assert "tip_rel_z" in {o["name"] for o in doc["outputs"]}
    h44 = next(h for h in doc["hinges"] if h["id"] == 44)
    assert h44["k"][0] is None
    kinds = {b["kind"] for b in doc["bodies"]}
    assert "beam" in kinds and all(b["mass"] >= 0 for b in doc["bodies"])
    rc, out, err = _run(capsys, ["info"])
    assert rc == 0 and "tip_rel_z" in out and "rigid" in out and "mass [kg]" in out


def _subparsers(parser):
    import argparse
    return [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]


def _all_parsers(parser, path=()):
    yield path, parser
    for action in _subparsers(parser):
        for name, sub in action.choices.items():
            yield from _all_parsers(sub, path + (name,))


def test_every_flag_has_help_and_shows_its_default():
    import argparse
    from mstmm.cli import build_parser
    parser = build_parser()
    seen = set()
    for path, p in _all_parsers(parser):
        seen.add(path)
        text = p.format_help()
        for a in p._actions:
            if not a.option_strings or isinstance(a, argparse._HelpAction):
                continue
            assert a.help, (path, a.option_strings)
            if all(a.default is not v for v in (None, False, argparse.SUPPRESS)) and \
                    not isinstance(a, argparse._VersionAction):
                assert "default" in p._get_formatter()._expand_help(a) or \
                    "default" in (a.help or ""), (path, a.option_strings)
        assert "--help" in text
    assert {("modes",), ("frf",), ("info",), ("calibrate",), ("fmu", "build")} <= seen


def test_modes_help_shows_defaults(capsys):
    from mstmm.cli import main
    with pytest.raises(SystemExit):
        main(["modes", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: 1200.0)" in text and "(default: 0.0)" in text
    assert "(default: out)" in text


@pytest.mark.parametrize("argv", [["-v", "info"], ["info", "-v"], ["info", "--verbose"]],
                         ids=" ".join)
def test_verbose_before_or_after_the_subcommand(argv, capsys):
    import logging
    rc, out, err = _run(capsys, argv + ["--model", RBS])
    assert rc == 0, err
    assert logging.getLogger("ufcmt").level == logging.DEBUG
    rc, out, err = _run(capsys, ["info", "--model", RBS])
    assert logging.getLogger("ufcmt").level == logging.WARNING


def test_verbose_reaches_the_plugins():
    from mstmm.cli import build_parser
    args = build_parser().parse_args(["fmu", "build", "-v", "--fmax", "100"])
    assert args.verbose is True and args.fmax == 100.0
    assert build_parser().parse_args(["-v", "fmu", "build"]).verbose is True
    assert build_parser().parse_args(["fmu", "build"]).verbose is False


# ------------------------------------------- 3: every ufcmt command in the docs works
REPO = Path(__file__).resolve().parents[2]
DOC_FILES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
RUN = {"modes", "frf", "info"}        # run these; calibrate (writes the bundled model,
#                                       ~20 s) and fmu (gcc, tests/fmu) are parsed only


def _ufcmt_argv(command):
    if "ufcmt" not in command:          # formulas in code spans need not be shell words
        return None
    tokens = shlex.split(command, comments=True)
    if tokens and Path(tokens[0]).name == "ufcmt":
        return tokens[1:]
    return None


def doc_commands():
    """``(file, argv)`` of every ``ufcmt`` command shown in README.md and docs/*.md:
    lines of fenced code blocks (``\\`` continuations and ``&&`` chains joined and
    split) and inline code spans with options (no ``[...]``/``<...>`` synopses)."""
    found = []
    for path in DOC_FILES:
        in_block, pending = False, ""
        for line in path.read_text().splitlines():
            if line.strip().startswith("```"):
                in_block, pending = not in_block, ""
                continue
            if in_block:
                if line.rstrip().endswith("\\"):
                    pending += line.rstrip()[:-1] + " "
                    continue
                line, pending = pending + line, ""
                parts = line.split("&&")
            else:
                parts = [s for s in re.findall(r"`([^`]+)`", line)
                         if " -" in s and not re.search(r"[\[\]<>]|\.\.\.", s)]
            for part in parts:
                argv = _ufcmt_argv(part)
                if argv is not None:
                    found.append((path.name, argv))
    return found


DOC_COMMANDS = doc_commands()


def test_the_docs_show_ufcmt_commands():
    shown = [" ".join(a) for _, a in DOC_COMMANDS]
    assert len(shown) >= 8, shown
    assert any(a[:1] == ["frf"] and "rigid_body_on_springs" in " ".join(a)
               for _, a in DOC_COMMANDS), shown


@pytest.mark.parametrize("where, argv", DOC_COMMANDS,
                         ids=[f"{w}: ufcmt {' '.join(a)}" for w, a in DOC_COMMANDS])
def test_doc_command_works(where, argv, capsys, monkeypatch, tmp_path):
    # the README's `ufcmt frf ... --output acc_z` failed: that model's channel is
    # corner_top_acc_z.  Every command shown must parse, name existing files and
    # channels, and (modes, frf, info) run.
    from mstmm.cli import build_parser, main
    from mstmm.modelfile import default_model_path
    monkeypatch.chdir(REPO)
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as err:                   # --version, --help: exit 0
        assert err.code == 0, f"{where}: ufcmt {' '.join(argv)} does not parse"
        assert capsys.readouterr().out.strip()
        return
    for attr in ("model", "spec", "prior"):
        if getattr(args, attr, None):
            assert (REPO / getattr(args, attr)).is_file(), (where, attr)
    if getattr(args, "input", None) and getattr(args, "output", None) and \
            args.command == "frf":
        system = load_model(args.model or default_model_path())
        system.input(args.input), system.output(args.output)      # KeyError: no channel
    if args.command not in RUN:
        return
    run = list(argv)
    if "--out" in run:                                 # pictures into a temporary dir
        run[run.index("--out") + 1] = str(tmp_path)
    elif args.command == "modes" and (args.plot or args.topology):
        run += ["--out", str(tmp_path)]
    rc = main(run)
    out, err = capsys.readouterr()
    assert rc == 0, (where, err)
    if args.json:
        _strict_json(out)
    else:
        assert out.strip()


def test_modes_json_reports_the_search(capsys):
    # issue 8: evaluations (and the complex ones of the argument count), which path ran,
    # and the rigid-body modes a free-floating model leaves out of the band
    rc, out, _ = _run(capsys, ["modes", "--model", str(_example("free_free_beam")), "--json"])
    doc = json.loads(out)
    assert rc == 0 and doc["search"] == "seeded" and doc["rigid_body_modes"] == 6
    # a beam's FE seeds miss their 1e-6 probes and need narrowing: 8.5 per mode here
    assert doc["evaluations"] <= 10 * len(doc["modes"])
    rc, out, _ = _run(capsys, ["modes", "--model", str(_example("free_free_beam")), "--json",
                               "--no-verify"])
    doc2 = json.loads(out)
    assert rc == 0 and doc2["search"] == "full search" and doc2["verified_count"]
    assert doc2["independent_count"] is None and doc2["count_evaluations"] > 0
    np.testing.assert_allclose([m["frequency_hz"] for m in doc2["modes"]],
                               [m["frequency_hz"] for m in doc["modes"]], rtol=1e-11)
    rc, out, _ = _run(capsys, ["modes", "--model", str(_example("free_free_beam")), "--json",
                               "--count", "argument"])
    assert json.loads(out)["count_evaluations"] > 0
