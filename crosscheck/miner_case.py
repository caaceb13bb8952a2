"""The mobile miner's three-way modal check as crosscheck cases (issue 12, item 3).

The miner (package ``miner``, docs/miner.md) is linearised at its equilibrium three
independent ways: sympy's symbolic Jacobians of the Lagrangian, a hand numpy assembly
whose state space python-control solves, and an MSTMM model file written from the
parameters and solved by transfer matrices.  The cases below judge their agreement with
the comparison API of :mod:`crosscheck.compare`, plus the calibrated reference against
thesis Table 1.

``ufcmt crosscheck --miner`` adds these verdicts to the JSON document and the text
output (the HTML report stays the UFCMT's: its sections need an exudyn mesh study);
``python -m crosscheck.miner_case [--model PATH] [--json]`` runs them alone.
"""

from __future__ import annotations

import time

import numpy as np

from crosscheck.compare import Case, verdict

__all__ = ["MINER_CASES", "miner_verdicts", "miner_check"]

#: The miner's cases, each with its tolerance and the reason for it.
MINER_CASES = {
    "miner_control": Case(
        "miner_control", "control",
        "max |f_control / f_sympy - 1| over the six undamped modes; python-control's poles "
        "of the hand-assembled state space (miner.assembly) against sympy's eigh [-]",
        1e-6, "issue 12: the three methods agree to 1e-6; the hand assembly's finite-"
        "difference gravity Hessian (step 1e-4) is good to ~1e-10, so 1e-6 leaves room "
        "and still fails for any modelling difference (a 1 % spring is 1e-3)"),
    "miner_control_damped": Case(
        "miner_control_damped", "control",
        "max over the six modes of |f_d,control / f_d,sympy - 1| and |zeta_control - "
        "zeta_sympy|, damped state space of eq. (10) [-]",
        1e-6, "as miner_control, for the damped poles (the thesis's eq. 8-10)"),
    "miner_mstmm": Case(
        "miner_mstmm", "sympy",
        "max |f_mstmm / f_sympy - 1| over the six undamped modes; MSTMM model file "
        "written from the parameters (miner.modal.mstmm_model_text) [-]",
        1e-6, "issue 12: the three methods agree to 1e-6; rigid bodies and hinges are "
        "exact in MSTMM, the difference is mstmm's root refinement (rtol 1e-12)"),
    "miner_table1": Case(
        "miner_table1", "sympy",
        "max |f / f_Table1 - 1| of the calibrated reference machine over the six modes [-]",
        0.10, "issue 12: the reference machine's eigenfrequencies within 10 % of thesis "
        "Table 1 (the calibration fits them exactly; the file rounds to 7 digits)"),
}


def miner_verdicts(model_path=None, model: str = "miner_22h") -> list:
    """Verdicts of :data:`MINER_CASES` for the miner parameter file ``model_path``
    (default: the bundled Mobile Miner 22H)."""
    from miner import modal
    from miner.params import load_params
    par = load_params(model_path)
    res = modal.modes(par)
    f = res.frequencies_hz
    fd = np.array([m.damped_hz for m in res.modes])
    zeta = np.array([m.damping_ratio for m in res.modes])
    ctl = modal.control_modes(par)
    fm = modal.mstmm_frequencies(par)
    out = []
    rel = np.abs(ctl.undamped_hz / f - 1)
    out.append(verdict(MINER_CASES["miner_control"], model, rel.max(),
                       max_abs_error=np.abs(ctl.undamped_hz - f).max(), max_rel_error=rel.max(),
                       details={"sympy_hz": f.tolist(), "control_hz": ctl.undamped_hz.tolist(),
                                "assembly": "miner.assembly (numpy, no sympy)"}))
    rel_d = np.abs(ctl.damped_hz / fd - 1)
    dz = np.abs(ctl.zeta - zeta)
    out.append(verdict(MINER_CASES["miner_control_damped"], model, max(rel_d.max(), dz.max()),
                       max_abs_error=np.abs(ctl.damped_hz - fd).max(), max_rel_error=rel_d.max(),
                       details={"sympy_damped_hz": fd.tolist(),
                                "control_damped_hz": ctl.damped_hz.tolist(),
                                "sympy_zeta": zeta.tolist(), "control_zeta": ctl.zeta.tolist()}))
    if len(fm) == len(f):
        rel_m = np.abs(fm / f - 1)
        value, ab = rel_m.max(), np.abs(fm - f).max()
    else:                                     # a missed or extra mode fails the case
        rel_m, value, ab = np.full(len(f), np.inf), float("inf"), float("inf")
    out.append(verdict(MINER_CASES["miner_mstmm"], model, value, max_abs_error=ab,
                       max_rel_error=value,
                       details={"sympy_hz": f.tolist(), "mstmm_hz": np.asarray(fm).tolist(),
                                "model_file": "miner.modal.mstmm_model_text"}))
    ref = np.array(modal.TABLE1_HZ)
    rel_t = np.abs(f / ref - 1)
    out.append(verdict(MINER_CASES["miner_table1"], model, rel_t.max(),
                       max_abs_error=np.abs(f - ref).max(), max_rel_error=rel_t.max(),
                       details={"frequency_hz": f.tolist(), "table1_hz": ref.tolist(),
                                "modes": [m.description for m in res.modes]}))
    return out


def miner_check(model_path=None):
    """A :class:`crosscheck.run.ModelCheck` holding the miner's verdicts (no MSTMM
    system or mesh study: the JSON document and the text output use only its verdicts,
    name, path, timings and notes)."""
    from crosscheck.run import ModelCheck
    from miner.params import DEFAULT_MODEL
    t0 = time.perf_counter()
    v = miner_verdicts(model_path)
    check = ModelCheck("miner_22h", str(model_path or DEFAULT_MODEL), None, v)
    check.timings["modal_s"] = time.perf_counter() - t0
    check.notes.append("mobile miner: sympy vs python-control (hand assembly) vs MSTMM "
                       "(model file from the parameters)")
    return check


def main(argv=None) -> int:
    import argparse
    ap = argparse.ArgumentParser(prog="python -m crosscheck.miner_case",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--model", help="miner parameter TOML (default: the bundled 22H)")
    ap.add_argument("--json", action="store_true", help="print one JSON document")
    a = ap.parse_args(argv)
    from crosscheck.cli import json_cases
    doc = json_cases([miner_check(a.model)])
    if a.json:
        from mstmm.cli import json_document
        print(json_document(doc))
    else:
        for c in doc["cases"]:
            print(f"{'PASS' if c['passed'] else 'FAIL'}  {c['name']:44s} {c['value']:.3g} "
                  f"(<= {c['tolerance']:g})")
    return 0 if doc["passed"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
