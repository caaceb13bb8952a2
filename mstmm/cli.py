"""The ``ufcmt`` command line: a thin layer over importable functions.

The parser is built by :func:`build_parser`, called from :func:`main` (never at
import); each command's logic is an importable function (:func:`solve_modes`,
:func:`modes_document`, :func:`frf_report`, :func:`model_info`, ...).

Every analysis takes ``--json`` and then prints exactly one JSON document on stdout;
logs go to stderr.  Models default to the bundled UFCMT model; ``--model PATH`` takes
a TOML file.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import time
from dataclasses import dataclass

log = logging.getLogger("ufcmt")

DISTRIBUTION = "ufcmt-twin"      # pyproject.toml [project] name
EXIT_ERROR = 2                   # bad input: one line "ufcmt CMD: error: ..." on stderr
EXIT_BROKEN_PIPE = 141           # 128 + SIGPIPE: the reader of stdout went away

MODES_UNITS = {"frequency_hz": "Hz", "reference_hz": "Hz", "paper_mstmm_hz": "Hz",
               "rel_error_pct": "%", "band_hz": "Hz", "elapsed_s": "s"}
INFO_UNITS = {"mass": "kg", "at": "m", "k": "N/m", "kr": "N m/rad", "c": "N s/m",
              "cr": "N m s/rad", "modal_damping": "1", "stiffness_proportional": "s"}


class UsageError(ValueError):
    """A command-line value that cannot be right (reversed band, no points, ...)."""


def _load(path):
    from mstmm.modelfile import default_model_path, load_model
    return load_model(path or default_model_path())


# ------------------------------------------------------------------------- JSON
def _json_safe(obj, where, bad):
    if isinstance(obj, dict):
        return {k: _json_safe(v, f"{where}.{k}" if where else str(k), bad)
                for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v, f"{where}[{i}]", bad) for i, v in enumerate(obj)]
    if hasattr(obj, "tolist") and not isinstance(obj, (str, bytes)):   # numpy
        return _json_safe(obj.tolist(), where, bad)
    if isinstance(obj, float) and not math.isfinite(obj):
        bad.append(f"{where} = {obj}")
        return None
    return obj


def json_document(doc) -> str:
    """``doc`` as one line of strict JSON (RFC 8259; ``NaN``/``Infinity`` are not JSON).

    numpy scalars and arrays become numbers and lists; a non-finite number becomes
    ``null`` and a warning on stderr names it.
    """
    bad = []
    clean = _json_safe(doc, "", bad)
    if bad:
        more = f" and {len(bad) - 5} more" if len(bad) > 5 else ""
        log.warning("%d non-finite value(s) written as null: %s%s", len(bad),
                    ", ".join(bad[:5]), more)
    return json.dumps(clean, allow_nan=False)


# ------------------------------------------------------------------- arguments
def check_band(fmin_hz: float, fmax_hz: float, *, empty_ok: bool = False):
    """Refuse a frequency band that cannot be meant: non-finite, negative or reversed.

    ``empty_ok``: ``fmin_hz == fmax_hz`` is allowed (one frequency of an FRF).
    """
    for flag, v in (("--fmin", fmin_hz), ("--fmax", fmax_hz)):
        if not math.isfinite(v):
            raise UsageError(f"{flag} must be a finite frequency [Hz], got {v:g}")
    if fmin_hz < 0:
        raise UsageError(f"--fmin must be >= 0 Hz, got {fmin_hz:g}")
    if fmax_hz < fmin_hz or (fmax_hz == fmin_hz and not empty_ok):
        raise UsageError(f"--fmin {fmin_hz:g} Hz must be below --fmax {fmax_hz:g} Hz")


def check_points(points: int, fmin_hz: float, fmax_hz: float):
    """``--points``: at least 2 over a band, exactly 1 for a single frequency."""
    if points < 1:
        raise UsageError(f"--points must be >= 1, got {points}")
    if points == 1 and fmin_hz != fmax_hz:
        raise UsageError(f"--points 1 gives one frequency: set --fmin = --fmax "
                         f"(got {fmin_hz:g} and {fmax_hz:g} Hz)")
    if points > 1 and fmin_hz == fmax_hz:
        raise UsageError(f"--fmin = --fmax = {fmin_hz:g} Hz is one frequency: "
                         f"use --points 1 (got {points})")


# ------------------------------------------------------------------------ modes
@dataclass
class ModesRun:
    """One eigen solution over ``(0, fmax_hz]`` and its modes in ``(fmin_hz, fmax_hz]``.

    Attributes
    ----------
    modal : ModalResult
        The search from 0 Hz: every mode is numbered by its absolute index (1 = the
        model's lowest mode), also when only a band above ``fmin_hz`` is shown.
    numbers : list of int
        Absolute numbers of the modes in the band, ascending.
    shapes, classes : list of ModeShape, list of ModeClass
        Parallel to ``numbers``.
    elapsed_s : float  [s]
        Search, shapes and classification.
    """

    system: object
    modal: object
    fmin_hz: float
    fmax_hz: float
    numbers: list
    shapes: list
    classes: list
    elapsed_s: float

    def mode(self, n: int):
        """``(ModeShape, ModeClass)`` of absolute mode ``n``; it must lie in the band."""
        if n in self.numbers:
            k = self.numbers.index(n)
            return self.shapes[k], self.classes[k]
        total = len(self.modal)
        held = (f"modes {self.numbers[0]}..{self.numbers[-1]}" if self.numbers
                else "no mode")
        band = f"({self.fmin_hz:g}, {self.fmax_hz:g}] Hz"
        if 1 <= n <= total:
            f = float(self.modal.frequencies_hz[n - 1])
            raise UsageError(f"mode {n} ({f:.2f} Hz) is outside the band {band}, "
                             f"which holds {held}")
        raise UsageError(f"no mode {n}: the model has {total} modes in "
                         f"(0, {self.fmax_hz:g}] Hz; the band {band} holds {held}")


def solve_modes(system, fmax_hz: float, fmin_hz: float = 0.0, *, verify: bool = True,
                count: str = "auto") -> ModesRun:
    """Solve ``(0, fmax_hz]`` once, number all modes, keep those above ``fmin_hz``."""
    from mstmm.classify import classify
    from mstmm.eigen import natural_frequencies
    from mstmm.modes import mode_shapes
    check_band(fmin_hz, fmax_hz)
    t0 = time.perf_counter()
    n_el = len(system.elements)
    if n_el > 300:
        log.warning("%s: %d elements; solving (0, %g] Hz%s", system.name, n_el, fmax_hz,
                    "" if verify else " without the oracle (full search)")
    res = natural_frequencies(system, fmax_hz, verify=verify, count=count)
    log.info("%d modes, %d determinant evaluations, %.2f s (%s)", len(res),
             res.evaluations, res.elapsed_s, res.path)
    numbers = [n for n, f in enumerate(res.frequencies_hz, start=1) if f > fmin_hz]
    shapes = mode_shapes(res, fmin_hz=fmin_hz)
    if len(shapes) != len(numbers):                  # pragma: no cover (an invariant)
        raise RuntimeError(f"{len(shapes)} shapes for {len(numbers)} modes in the band")
    classes = [classify(sh) for sh in shapes]
    return ModesRun(system, res, float(fmin_hz), float(fmax_hz), numbers, shapes, classes,
                    time.perf_counter() - t0)


def modes_document(run: ModesRun) -> dict:
    """The ``ufcmt modes`` document (DESIGN.md): ``n`` is the absolute mode number and
    pairs the mode with the reference mode of that number."""
    refs = {int(r["n"]): r for r in run.system.references.get("modes", [])}
    modes = []
    for n, sh, cl in zip(run.numbers, run.shapes, run.classes):
        ref = refs.get(n, {})
        f_ref = ref.get("frequency_hz")
        modes.append({
            "n": n,
            "frequency_hz": float(sh.frequency_hz),
            "description": cl.description,
            "reference_hz": f_ref,
            "paper_mstmm_hz": ref.get("paper_mstmm_hz"),
            "rel_error_pct": (100.0 * (sh.frequency_hz - f_ref) / f_ref) if f_ref else None,
        })
    res = run.modal
    doc = {
        "model": run.system.name,
        "band_hz": [run.fmin_hz, run.fmax_hz],
        "modes": modes,
        "modes_below_fmax": len(res),
        "verified_count": res.verified,
        "independent_count": res.expected_count,
        "notes": list(res.notes),
        "evaluations": int(res.evaluations),
        "count_evaluations": int(res.count_evaluations),
        "search": res.path,
        "rigid_body_modes": int(res.rigid_body_modes),
        "elapsed_s": run.elapsed_s,
        "units": MODES_UNITS,
    }
    return doc


def modes_report(system, fmax_hz: float, fmin_hz: float = 0.0) -> dict:
    """The ``ufcmt modes`` document (see DESIGN.md) for ``system``."""
    return modes_document(solve_modes(system, fmax_hz, fmin_hz))


def plot_modes(run: ModesRun, numbers, out_dir) -> list:
    """Draw absolute modes ``numbers`` of ``run`` (each in its band) as deformed
    wireframes; returns the PNG paths.  Reuses the run's solution."""
    from mstmm.plotting import plot_mode
    picked = [(n, *run.mode(n)) for n in numbers]          # refuse before drawing
    paths = []
    for n, sh, cl in picked:
        title = f"{run.system.name} mode {n}: {sh.frequency_hz:.2f} Hz\n{cl.description}"
        paths.append(str(plot_mode(sh, f"{out_dir}/mode_{n:02d}.png", title=title)))
        log.info("wrote %s", paths[-1])
    return paths


def _print_modes(doc):
    fmin, fmax = doc["band_hz"]
    where = (f"{len(doc['modes'])} modes in ({fmin:g}, {fmax:g}] Hz, numbered among the "
             f"{doc['modes_below_fmax']} in (0, {fmax:g}] Hz" if fmin > 0 else
             f"{len(doc['modes'])} modes in (0, {fmax:g}] Hz")
    print(f"model: {doc['model']}   ({where}; independent count "
          f"{doc['independent_count']}, verified: {doc['verified_count']})")
    print(f"{'n':>3} {'f [Hz]':>11} {'test [Hz]':>10} {'paper [Hz]':>10} {'err [%]':>8}  shape")
    for m in doc["modes"]:
        ref = f"{m['reference_hz']:10.2f}" if m["reference_hz"] else " " * 10
        pap = f"{m['paper_mstmm_hz']:10.2f}" if m.get("paper_mstmm_hz") else " " * 10
        err = f"{m['rel_error_pct']:+8.2f}" if m["rel_error_pct"] is not None else " " * 8
        print(f"{m['n']:>3} {m['frequency_hz']:11.4f} {ref} {pap} {err}  {m['description']}")
    refs = [m for m in doc["modes"] if m["rel_error_pct"] is not None]
    if refs:
        errs = [abs(m["rel_error_pct"]) for m in refs]
        rms = math.sqrt(sum(e * e for e in errs) / len(errs))
        print(f"vs reference: max |error| {max(errs):.2f} %, RMS {rms:.2f} % over {len(errs)} modes")
    for note in doc["notes"]:
        print(f"note: {note}")
    print(f"elapsed {doc['elapsed_s']:.2f} s ({doc['evaluations']} determinant evaluations)")


def _cmd_modes(args):
    if args.plot and min(args.plot) < 1:
        raise UsageError(f"--plot takes mode numbers >= 1, got {min(args.plot)}")
    system = _load(args.model)
    run = solve_modes(system, args.fmax, args.fmin, verify=not args.no_verify,
                      count=args.count)
    doc = modes_document(run)
    if args.plot:
        doc["plots"] = plot_modes(run, args.plot, args.out)
    if args.topology:
        from mstmm.plotting import plot_topology
        doc["topology_png"] = str(plot_topology(system, f"{args.out}/topology.png"))
    if args.json:
        print(json_document(doc))
    else:
        _print_modes(doc)
    return 0


# -------------------------------------------------------------------- calibrate
EXIT_CONSTRAINTS = 3             # calibrate: the fit misses a constraint (nothing written)


def _cmd_calibrate(args):
    from mstmm.modelfile import package_file
    spec_path = args.spec or package_file("ufcmt_calibration.toml")
    if args.cross_validate:
        from mstmm.crossval import cross_validate
        if args.workers < 1:
            raise UsageError(f"--workers must be >= 1, got {args.workers}")
        cv = cross_validate(spec_path, args.prior, workers=args.workers)
        if args.json:
            print(json_document({"spec": str(spec_path), **cv.to_dict()}))
        else:
            print(cv.report())
        if cv.in_sample_constraints_failed:
            for m in cv.in_sample_constraints_failed:
                print(f"ufcmt calibrate: constraint not met (full fit): {m}",
                      file=sys.stderr)
            return EXIT_CONSTRAINTS
        return 0
    from mstmm.calibrate import calibrate_spec, write_calibrated
    res, prior_path = calibrate_spec(spec_path, args.prior)
    failed = res.constraints_failed
    out = None
    if not failed:
        out = write_calibrated(res, args.output, prior_path=prior_path, spec_path=spec_path)
    if args.json:
        print(json_document({"output": None if out is None else str(out),
                             "spec": str(spec_path), **res.to_dict()}))
    else:
        print(res.report())
        if out is not None:
            print(f"wrote {out}")
    if failed:
        for m in failed:
            print(f"ufcmt calibrate: constraint not met: {m}", file=sys.stderr)
        print(f"ufcmt calibrate: {len(failed)} constraint(s) not met; nothing written to "
              f"{args.output}", file=sys.stderr)
        return EXIT_CONSTRAINTS
    return 0


# -------------------------------------------------------------------------- frf
def frf_method(system) -> str:
    """``--method auto``: modal superposition when the model declares modal damping and
    has no physical dampers (the direct FRF would be undamped), else direct."""
    import numpy as np
    physical = system.stiffness_proportional > 0 or any(
        np.any(h.c) or np.any(h.cr) for h in system.hinges)
    return "modal" if system.modal_damping > 0 and not physical else "direct"


def frf_report(system, input: str, output: str, fmin_hz: float = 1.0,
               fmax_hz: float = 1500.0, points: int = 600, method: str = "auto",
               modes_fmax_hz=None) -> dict:
    """The ``ufcmt frf`` document (DESIGN.md) of one channel, with its unit."""
    import numpy as np
    from mstmm.response import frf_direct, frf_modal, frf_unit
    check_band(fmin_hz, fmax_hz, empty_ok=True)
    check_points(points, fmin_hz, fmax_hz)
    if modes_fmax_hz is not None and not (math.isfinite(modes_fmax_hz) and modes_fmax_hz > 0):
        raise UsageError(f"--modes-fmax must be a frequency > 0 Hz, got {modes_fmax_hz:g}")
    if method not in ("auto", "direct", "modal"):
        raise UsageError(f"--method must be auto, direct or modal, got {method!r}")
    inp, out = system.input(input), system.output(output)
    unit = frf_unit(inp, out)
    f = np.linspace(fmin_hz, fmax_hz, points)
    if method == "auto":
        method = frf_method(system)
        log.info("frf method: %s", method)
    if method == "direct":
        if system.modal_damping > 0:
            log.warning("model %r declares modal_damping = %g, which the direct FRF does "
                        "not use: it has the physical damping only (hinge dampers c, cr "
                        "and stiffness_proportional); use --method modal to include it",
                        system.name, system.modal_damping)
        res = frf_direct(system, f, [input], [output])
    else:
        res = frf_modal(system, f, [input], [output],
                        fmax_hz=modes_fmax_hz or (2.0 * fmax_hz if fmax_hz > 0 else 1.0))
    H = res.channel(output, input)
    if (f[0] == 0 and inp.kind == "base_acceleration" and out.relative_to is None
            and out.quantity != "acceleration" and not np.isfinite(H[0])):
        log.warning("%s / %s at 0 Hz: the absolute %s under a constant ground acceleration "
                    "is unbounded", output, input, out.quantity)
    return {"model": system.name, "frequency_hz": f.tolist(), "real": H.real.tolist(),
            "imag": H.imag.tolist(), "input": input, "output": output, "method": method,
            "unit": unit, "units": {"frequency_hz": "Hz", "real": unit, "imag": unit}}


def _print_frf(doc):
    import numpy as np
    unit = doc["unit"]
    print(f"# {doc['output']} / {doc['input']} ({doc['method']}), model {doc['model']}; "
          f"H in {unit}")
    mag = f"|H| [{unit}]"
    width = max(14, len(mag))
    print(f"{'f [Hz]':>12} {mag:>{width}} {'phase [deg]':>12}")
    for fk, re, im in zip(doc["frequency_hz"], doc["real"], doc["imag"]):
        h = complex(re, im)
        print(f"{fk:12.4f} {abs(h):{width}.6e} {np.degrees(np.angle(h)):12.3f}")


def _cmd_frf(args):
    system = _load(args.model)
    doc = frf_report(system, args.input, args.output, args.fmin, args.fmax, args.points,
                     args.method, args.modes_fmax)
    if args.json:
        print(json_document(doc))
    else:
        _print_frf(doc)
    return 0


# ------------------------------------------------------------------------- info
def _stiffness(v):
    return [None if math.isinf(x) else float(x) for x in v]


def model_info(system) -> dict:
    """The ``ufcmt info`` document: channels, bodies and hinges of a model.

    A ``null`` stiffness is a rigid direction (``inf`` in the model file).
    """
    from mstmm.elements import Beam
    from mstmm.response import channel_unit
    inputs = [{"name": i.name, "kind": i.kind, "point": i.point,
               "direction": i.direction.tolist(), "unit": channel_unit(i)}
              for i in system.inputs]
    outputs = [{"name": o.name, "point": o.point, "quantity": o.quantity,
                "direction": o.direction.tolist(), "relative_to": o.relative_to,
                "unit": channel_unit(o)} for o in system.outputs]
    bodies = [{"id": b.id, "name": b.name, "kind": "beam" if isinstance(b, Beam) else b.kind,
               "mass": float(b.mass)} for b in system.bodies]
    hinges = [{"id": h.id, "name": h.name, "between": list(h.between), "at": h.at.tolist(),
               "k": _stiffness(h.k), "kr": _stiffness(h.kr), "c": h.c.tolist(),
               "cr": h.cr.tolist()} for h in system.hinges]
    return {"model": system.name, "description": system.description,
            "source": str(system.source) if system.source else None,
            "modal_damping": system.modal_damping,
            "stiffness_proportional": system.stiffness_proportional,
            "inputs": inputs, "outputs": outputs, "bodies": bodies, "hinges": hinges,
            "units": INFO_UNITS, "rigid": "a null stiffness is a rigid direction"}


def _print_info(doc):
    def vec(v):
        return "[" + ", ".join("rigid" if x is None else f"{x:g}" for x in v) + "]"
    print(f"model: {doc['model']}" + (f" ({doc['source']})" if doc["source"] else ""))
    if doc["description"]:
        print(f"  {doc['description']}")
    print(f"  modal_damping {doc['modal_damping']:g}, "
          f"stiffness_proportional {doc['stiffness_proportional']:g} s")
    print(f"inputs ({len(doc['inputs'])}):")
    for i in doc["inputs"]:
        at = f" at {i['point']}" if i["point"] else ""
        unit = f"[{i['unit']}]"
        print(f"  {i['name']:<16} {unit:<9} {i['kind']}{at} along {vec(i['direction'])}")
    print(f"outputs ({len(doc['outputs'])}):")
    for o in doc["outputs"]:
        rel = f" relative to {o['relative_to']}" if o["relative_to"] else ""
        unit = f"[{o['unit']}]"
        print(f"  {o['name']:<16} {unit:<9} {o['quantity']} of {o['point']}{rel} "
              f"along {vec(o['direction'])}")
    print(f"bodies ({len(doc['bodies'])}):")
    print(f"  {'id':>4} {'kind':<12} {'mass [kg]':>11}  name")
    for b in doc["bodies"]:
        print(f"  {b['id']:>4} {b['kind']:<12} {b['mass']:11.4g}  {b['name']}")
    print(f"hinges ({len(doc['hinges'])}):")
    print(f"  {'id':>4} {'between':<14} {'k [N/m]':<30} {'kr [N m/rad]':<30} name")
    for h in doc["hinges"]:
        between = "-".join(str(e) for e in h["between"])
        print(f"  {h['id']:>4} {between:<14} {vec(h['k']):<30} {vec(h['kr']):<30} "
              f"{h['name']}")


def _cmd_info(args):
    doc = model_info(_load(args.model))
    if args.json:
        print(json_document(doc))
    else:
        _print_info(doc)
    return 0


# ----------------------------------------------------------------------- parser
def version() -> str:
    """Version of the installed distribution (pyproject.toml)."""
    from importlib.metadata import PackageNotFoundError, version as _version
    try:
        return _version(DISTRIBUTION)
    except PackageNotFoundError:
        return "unknown (not installed)"


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Appends ``(default: X)`` to an option's help unless it already names its default
    or has none worth saying (None, off)."""

    def _get_help_string(self, action):
        text = action.help or ""
        if ("default" in text or not action.option_strings
                or any(action.default is v for v in (None, False, argparse.SUPPRESS))):
            return text
        return super()._get_help_string(action)


class _Parser(argparse.ArgumentParser):
    """Parser of a sub-command (also of the plugins'): defaults in ``--help``, and
    ``-v`` accepted after the sub-command too (``ufcmt modes -v``)."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _HelpFormatter)
        kwargs.setdefault("conflict_handler", "resolve")     # a plugin may define -v
        super().__init__(*args, **kwargs)
        # SUPPRESS: absent here, the value given before the sub-command stays
        self.add_argument("-v", "--verbose", action="store_true", default=argparse.SUPPRESS,
                          help="debug logs on stderr")


def _register_plugins(sub):
    """Subcommands of the other packages (``fmu``, ...), declared as entry points in the
    group ``ufcmt.commands`` so that mstmm imports none of them."""
    from importlib.metadata import entry_points
    for ep in sorted(entry_points(group="ufcmt.commands"), key=lambda e: e.name):
        try:
            ep.load()(sub)
        except ImportError as err:          # a plugin whose dependencies are missing
            log.warning("ufcmt %s unavailable: %s", ep.name, err)


def build_parser() -> argparse.ArgumentParser:
    """The ``ufcmt`` parser (built on every call of :func:`main`, never at import)."""
    parser = argparse.ArgumentParser(
        prog="ufcmt", formatter_class=_HelpFormatter,
        description="Structural dynamics of the UFCMT digital twin by the transfer matrix "
                    "method for multibody systems: modes, FRFs, calibration, FMU.  Every "
                    "analysis takes --json and prints one JSON document; logs go to stderr.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {version()}",
                        help="print the version of the installed ufcmt-twin and exit")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logs on stderr")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser,
                                metavar="COMMAND")
    bands = ("the modes in (FMIN, FMAX] are listed, numbered by their absolute index "
             "among all modes in (0, FMAX]")

    p = sub.add_parser("modes", help="natural frequencies and mode shapes",
                       description="Natural frequencies and mode shapes; " + bands + ".")
    p.add_argument("--model", help="model TOML file (default: the bundled UFCMT)")
    p.add_argument("--fmax", type=float, default=1200.0, help="upper band edge [Hz]")
    p.add_argument("--fmin", type=float, default=0.0, help="lower band edge [Hz], >= 0")
    p.add_argument("--plot", type=int, nargs="+", metavar="N",
                   help="draw these modes (absolute numbers, in the band) as deformed 3D "
                        "wireframes, OUT/mode_NN.png")
    p.add_argument("--topology", action="store_true",
                   help="draw the topology figure, OUT/topology.png")
    p.add_argument("--out", default="out", help="directory for pictures")
    p.add_argument("--count", choices=("auto", "argument", "oracle"), default="auto",
                   help="independent count of the roots: auto = the global M/K oracle, "
                        "plus the argument principle where a beam's FE estimate is not a "
                        "tight bound; argument = the argument principle everywhere; "
                        "oracle = the oracle alone (docs/eigen.md)")
    p.add_argument("--no-verify", action="store_true",
                   help="no global M/K oracle (for very large models): the full search, "
                        "checked by the argument-principle count")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=_cmd_modes)

    p = sub.add_parser(
        "calibrate", help="fit uncertain parameters to the modal test",
        description="Fit the spec's parameters to the prior's reference modes.  The shape "
                    "targets, MAC >= 0.9 with the prior (unless the spec's mac_exempt "
                    "names the mode) and the bodies' realizability are constraints: when "
                    f"one is missed the report says which, nothing is written to -o and "
                    f"the exit status is {EXIT_CONSTRAINTS}.  A spec whose parameters the "
                    "frequencies cannot determine is refused (status 2) unless it sets "
                    "allow_unidentified = true.")
    p.add_argument("--prior", help="prior model (default: the spec's)")
    p.add_argument("--spec", help="calibration spec TOML (default: the bundled one)")
    p.add_argument("-o", "--output", default="out/ufcmt_calibrated.toml",
                   help="calibrated model file to write (only when every constraint is met)")
    p.add_argument("--cross-validate", action="store_true",
                   help="leave-one-mode-out study instead: for each test mode, calibrate "
                        "without it and predict it; held-out and in-sample errors (writes "
                        f"no model; status {EXIT_CONSTRAINTS} when the full fit misses a "
                        "constraint)")
    p.add_argument("--workers", type=int, default=2,
                   help="local processes for --cross-validate")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=_cmd_calibrate)

    p = sub.add_parser(
        "frf", help="frequency response between an input and an output",
        description="Frequency response H = output / input of one channel pair, in the "
                    "channels' SI units (e.g. m/N).  The direct solution uses the physical "
                    "damping only (hinge dampers, stiffness_proportional); a model's "
                    "modal_damping enters only with --method modal.")
    p.add_argument("--model", help="model TOML file (default: the bundled UFCMT)")
    p.add_argument("--input", required=True, help="input channel, e.g. Fz or ag_z "
                                                  "(ufcmt info lists them)")
    p.add_argument("--output", required=True, help="output channel, e.g. tip_rel_z "
                                                   "(ufcmt info lists them)")
    p.add_argument("--fmin", type=float, default=1.0, help="first frequency [Hz], >= 0")
    p.add_argument("--fmax", type=float, default=1500.0, help="last frequency [Hz]")
    p.add_argument("--points", type=int, default=600,
                   help="frequencies, evenly spaced from FMIN to FMAX")
    p.add_argument("--method", choices=("auto", "direct", "modal"), default="auto",
                   help="auto (default): modal superposition when the model declares modal "
                        "damping and has no physical dampers, else direct.  direct: the "
                        "transfer equation with the physical damping only (ignores the "
                        "model's modal_damping).  modal: modal superposition with "
                        "modal_damping plus the hinge dampers' modal share")
    p.add_argument("--modes-fmax", type=float, default=None,
                   help="modal method: keep modes up to this frequency [Hz] "
                        "(default: 2 x FMAX)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=_cmd_frf)

    p = sub.add_parser("info", help="a model's channels, bodies and hinges",
                       description="Inputs and outputs (FRF and FMU channels) with their "
                                   "units, bodies (id, name, kind, mass) and hinges (id, "
                                   "between, stiffnesses) of a model.")
    p.add_argument("--model", help="model TOML file (default: the bundled UFCMT)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=_cmd_info)

    _register_plugins(sub)
    return parser


class _StderrHandler(logging.StreamHandler):
    """Writes to ``sys.stderr`` as it is when a record comes (tests replace it)."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value):
        pass


def _configure_logging(verbose: bool):
    logger = logging.getLogger("ufcmt")
    if not any(isinstance(h, _StderrHandler) for h in logger.handlers):
        handler = _StderrHandler()
        handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
        logger.addHandler(handler)
    logger.setLevel(logging.DEBUG if verbose else logging.WARNING)


def _stdout_gone() -> int:
    """The reader of stdout went away (``ufcmt modes | head -2``).  Point stdout at
    /dev/null so that the interpreter's last flush does not fail again (the recipe of
    the Python documentation, signal module, "Note on SIGPIPE")."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        fd = None
    if fd is None:
        sys.stdout = open(os.devnull, "w")
    else:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, fd)
        os.close(devnull)
    return EXIT_BROKEN_PIPE


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit:                  # --help / --version / a usage error
        try:
            sys.stdout.flush()
        except BrokenPipeError:
            _stdout_gone()
        raise
    _configure_logging(args.verbose)
    from mstmm.elements import ModelError
    try:
        rc = args.func(args)
        sys.stdout.flush()
        return rc
    except BrokenPipeError:
        return _stdout_gone()
    except (ModelError, KeyError, ValueError, FileNotFoundError, RuntimeError) as err:
        msg = err.args[0] if isinstance(err, KeyError) and err.args else err
        print(f"ufcmt {args.command}: error: {msg}", file=sys.stderr)
        return EXIT_ERROR


if __name__ == "__main__":
    sys.exit(main())
