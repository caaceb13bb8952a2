"""Calibration spec files (TOML): read one, run it, write the calibrated model.

What ``ufcmt calibrate`` does; the fit itself is :func:`mstmm.calibrate.calibrate`.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np

from mstmm.calibrate import Parameter, ShapeTarget, _mode_numbers, calibrate
from mstmm.calib_report import CalibrationResult
from mstmm.elements import ModelError


def load_spec(path):
    """Read a calibration spec (TOML): ``[calibration]``, ``[[parameter]]`` and
    ``[[shape]]`` tables.

    ::

        [calibration]
        prior = "ufcmt_prior.toml"     # relative to the spec file
        regularisation = 1e-3
        beam_elements = 10
        mode_weights = { 10 = 2.0 }    # test mode number -> weight
        pairing = [1, 2, 4, 5]         # per test mode: the prior's mode number
                                       # (1-based among elastic modes; default 1..n)
        unmeasured = [3]               # prior modes the test did not report: allowed
                                       # in the band, frequencies reported
        identifiability_rtol = 1e-2    # sigma / sigma_max below this: undetermined
        allow_unidentified = false     # true: fit even with undetermined directions
        mac_exempt = { 8 = "why" }     # test modes exempt from MAC >= 0.9 with prior
        [[parameter]]
        name = "foundation isolation, vertical"
        targets = [[44, "k", 2]]       # [element, field, index] (index omitted: all)
        lower = 0.3
        upper = 3.0
        note = "why uncertain; why these bounds"
        regularise = true              # false: the prior value is only a start value
        start_from = [3]               # (a start value) the test modes it was set from
        [[shape]]
        mode = 12                      # test mode number
        body = 33                      # an element id, or a list (beams: all nodes)
        directions = ["z"]             # x y z rx ry rz
        min_fraction = 0.4             # of the mode's kinetic energy (default 0)
        max_fraction = 1.0             # (default 1)
        weight = 0.3                   # of the penalty in the fit
    """
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise ModelError(f"TOML syntax error: {err}", source=str(path)) from None
    cal = doc.get("calibration", {})
    params = []
    for i, t in enumerate(doc.get("parameter", [])):
        where = f"parameter '{t.get('name', i)}'"
        try:
            targets = tuple((int(tt[0]), str(tt[1]), int(tt[2]) if len(tt) > 2 else None)
                            for tt in t["targets"])
            anchor = tuple(float(a) for a in t["anchor"]) if "anchor" in t else None
            reg = t.get("regularise", True)
            if not isinstance(reg, bool):
                raise ModelError(f"must be true or false, got {reg!r}", element=where,
                                 field="regularise", source=str(path))
            start_from = t.get("start_from", [])
            if not (isinstance(start_from, list)
                    and all(isinstance(m, int) and not isinstance(m, bool) and m >= 1
                            for m in start_from)):
                raise ModelError(f"must be a list of test mode numbers, got {start_from!r}",
                                 element=where, field="start_from", source=str(path))
            params.append(Parameter(str(t["name"]), targets, float(t.get("lower", 0.2)),
                                    float(t.get("upper", 5.0)), str(t.get("note", "")),
                                    anchor, regularise=reg, start_from=tuple(start_from)))
        except ModelError as err:
            raise err.with_source(str(path)) from None
        except (KeyError, TypeError, ValueError, IndexError) as err:
            raise ModelError(f"bad parameter entry ({err})", element=where,
                             source=str(path)) from None
    shapes = []
    for i, t in enumerate(doc.get("shape", [])):
        try:
            body = t["body"]
            body = int(body) if isinstance(body, int) else tuple(int(b) for b in body)
            shapes.append(ShapeTarget(int(t["mode"]), body,
                                      tuple(str(d) for d in t["directions"]),
                                      float(t.get("min_fraction", 0.0)),
                                      float(t.get("weight", 1.0)),
                                      float(t.get("max_fraction", 1.0))))
        except ModelError as err:
            raise err.with_source(str(path)) from None
        except (KeyError, TypeError, ValueError) as err:
            raise ModelError(f"bad shape entry ({err})", element=f"shape {i + 1}",
                             source=str(path)) from None

    def table(key, conv):
        try:
            return {int(k): conv(v) for k, v in cal.get(key, {}).items()}
        except (TypeError, ValueError, AttributeError) as err:
            raise ModelError(f"{key} must map mode numbers to values ({err})",
                             element="[calibration]", field=key, source=str(path)) from None

    def numbers(key):
        if key not in cal:
            return None
        try:
            return _mode_numbers(cal[key], key)
        except ModelError as err:
            raise err.with_source(str(path)) from None

    mode_weights = table("mode_weights", float)
    mac_exempt = table("mac_exempt", str)
    allow = cal.get("allow_unidentified", False)
    if not isinstance(allow, bool):
        raise ModelError(f"must be true or false, got {allow!r}", element="[calibration]",
                         field="allow_unidentified", source=str(path))
    try:
        rtol = float(cal.get("identifiability_rtol", 1e-2))
    except (TypeError, ValueError):
        rtol = -1.0
    if not 0.0 < rtol < 1.0:
        raise ModelError(f"must be a number in (0, 1), got "
                         f"{cal.get('identifiability_rtol')!r}", element="[calibration]",
                         field="identifiability_rtol", source=str(path))
    prior = cal.get("prior")
    return {"prior": (path.parent / prior) if prior else None, "shapes": shapes,
            "regularisation": float(cal.get("regularisation", 1e-3)),
            "beam_elements": int(cal.get("beam_elements", 10)),
            "mode_weights": mode_weights,
            "pairing": numbers("pairing"),
            "unmeasured": numbers("unmeasured") or [],
            "identifiability_rtol": rtol,
            "allow_unidentified": allow,
            "mac_exempt": mac_exempt,
            "params": params}


def calibrate_spec(spec_path, prior_path=None, *, leave_out=None,
                   allow_unidentified=None, regularise_all=False):
    """Run the calibration a spec file describes (what ``ufcmt calibrate`` does).

    The measured frequencies are the prior's ``[[reference_mode]]`` entries; the spec's
    ``mode_weights`` table (mode number -> weight) weights them.  The prior model is
    read by :func:`mstmm.modelfile.load_model`, which rejects a body that is not
    realizable in its ``bounds``.

    Parameters
    ----------
    leave_out : int, optional
        A test mode number whose frequency the fit does not see (weight 0); it stays
        paired and tracked, so the result predicts it (held-out validation).
    allow_unidentified : bool, optional
        Overrides the spec's ``allow_unidentified``.
    regularise_all : bool
        Pull every factor toward 1, start values included (``regularise = false`` is
        ignored): what a held-out fold does, so that a factor only the left-out mode
        determined stays at its prior value instead of drifting to a bound.

    Returns ``(CalibrationResult, prior_path)``.
    """
    from mstmm.modelfile import load_model
    spec = load_spec(spec_path)
    prior_path = prior_path or spec["prior"]
    if prior_path is None:
        raise ModelError("no prior model: give one in [calibration] prior or --prior",
                         source=str(spec_path), field="prior")
    prior = load_model(prior_path)
    refs = sorted(prior.references.get("modes", []), key=lambda r: r["n"])
    test = [r["frequency_hz"] for r in refs]
    if not test:
        raise ModelError("no [[reference_mode]] entries to calibrate against",
                         source=str(prior_path), field="reference_mode")
    # a reference mode's `n` is the number of the prior's mode it is measured as; the
    # spec's pairing, when given, must say the same
    ref_pairing = [int(r["n"]) for r in refs]
    if spec["pairing"] is None:
        spec["pairing"] = ref_pairing
    elif list(spec["pairing"]) != ref_pairing:
        raise ModelError(f"pairing {list(spec['pairing'])} differs from the prior's "
                         f"[[reference_mode]] numbers {ref_pairing}", element="[calibration]",
                         field="pairing", source=str(spec_path))
    weights = np.ones(len(test))
    for n, w in spec["mode_weights"].items():
        if not 1 <= n <= len(test):
            raise ModelError(f"mode_weights names mode {n}, but the prior has {len(test)} "
                             "reference modes", source=str(spec_path), field="mode_weights")
        weights[n - 1] = w
    if leave_out is not None:
        if not 1 <= leave_out <= len(test):
            raise ValueError(f"leave_out = {leave_out}: the prior has {len(test)} "
                             "reference modes")
        weights[leave_out - 1] = 0.0
    allow = spec["allow_unidentified"] if allow_unidentified is None else allow_unidentified
    if regularise_all:
        spec["params"] = [dataclasses.replace(p, regularise=True) for p in spec["params"]]
    try:
        res = calibrate(prior, spec["params"], test, weights=weights,
                        regularisation=spec["regularisation"],
                        beam_elements=spec["beam_elements"], shapes=spec["shapes"],
                        pairing=spec["pairing"], unmeasured=spec["unmeasured"],
                        identifiability_rtol=spec["identifiability_rtol"],
                        allow_unidentified=allow, mac_exempt=spec["mac_exempt"])
    except ModelError as err:
        raise err.with_source(str(spec_path)) from None
    return res, prior_path


def write_calibrated(result: CalibrationResult, path, *, prior_path=None, spec_path=None):
    """Write the calibrated model with every changed parameter's provenance in its note."""
    from mstmm.modelfile import dump_model
    by_id = dict(result.system.by_id)
    for p, t in zip(result.params, result.theta):
        for eid, fld, idx in p.targets:
            el = by_id[eid]
            comp = f"{fld}[{idx}]" if idx is not None else fld
            tag = (f" | calibrated ({p.name}): {comp} x {t:.4f} against the modal test "
                   f"(waviness paper Table 3)")
            by_id[eid] = dataclasses.replace(el, note=(el.note + tag).strip(" |"))
    prior_desc = result.system.description
    desc = (f"Calibrated to the modal test (waviness paper Table 3; max |error| "
            f"{result.max_error_pct:.2f} %, RMS {result.rms_error_pct:.2f} %) by ufcmt "
            f"calibrate from the prior" + (f": {prior_desc}" if prior_desc else ""))
    # the reference modes follow the fitted pairing (MAC tracking may have moved a
    # measured mode past an unmeasured one): n = the calibrated model's mode number
    refs = sorted(result.system.references.get("modes", []), key=lambda r: r["n"])
    references = dict(result.system.references)
    if len(refs) == len(result.pairing):
        references["modes"] = [dict(r, n=int(j) + 1) for r, j in zip(refs, result.pairing)]
    system = result.system.replace(elements=tuple(by_id[e.id] for e in result.system.elements),
                                   description=desc, references=references)
    header = "\n".join([
        "UFCMT model calibrated to the modal test of the waviness paper (Table 3).",
        f"Generated by: ufcmt calibrate --prior {prior_path} --spec {spec_path} -o {path}",
        "Do not edit by hand: edit the prior or the spec and regenerate.",
        f"Fit (global formulation inside the fit): max |error| {result.max_error_pct:.2f} %, "
        f"RMS {result.rms_error_pct:.2f} %, paired in order: {result.in_order}",
    ] + [f"  {p.name}: x {t:.4f}" for p, t in zip(result.params, result.theta)])
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    dump_model(system, path, header=header)
    return path
