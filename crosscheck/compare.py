"""Cases as data and the comparison API: structured verdicts, not booleans.

Every case names the engine it compares with MSTMM (``exudyn``, ``fmu``, ``control``),
its metric, its tolerance and the reason for that tolerance.  A :class:`Verdict` records
the measured value with the maximum absolute and relative errors behind it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

__all__ = ["Case", "Verdict", "CASES", "verdict", "skipped_verdict", "modal_verdicts"]


@dataclass(frozen=True)
class Case:
    """A comparison with its tolerance.

    Parameters
    ----------
    name : str
        Case name (``"frequencies"``, ``"mac"``, ...).
    engine : str
        The engine compared with MSTMM: ``"exudyn"``, ``"fmu"``, ``"control"`` (a pair
        ``"exudyn-fmu"`` for time responses).
    metric : str
        What ``value`` measures, with its unit.
    tolerance : float
        Limit of ``value``.
    reason : str
        Why this tolerance.
    sense : {"max", "min"}
        ``"max"``: passes when ``value <= tolerance``; ``"min"``: when ``value >= tolerance``.
    """

    name: str
    engine: str
    metric: str
    tolerance: float
    reason: str
    sense: str = "max"

    def __post_init__(self):
        if self.sense not in ("max", "min"):
            raise ValueError(f"case {self.name}: sense must be 'max' or 'min', got "
                             f"{self.sense!r}")
        if not math.isfinite(self.tolerance):
            raise ValueError(f"case {self.name}: tolerance must be finite, got "
                             f"{self.tolerance}")
        if not self.reason:
            raise ValueError(f"case {self.name}: a tolerance needs its reason")

    def passes(self, value: float) -> bool:
        if not math.isfinite(value):
            return False
        return value <= self.tolerance if self.sense == "max" else value >= self.tolerance


@dataclass(frozen=True)
class Verdict:
    """Outcome of one case on one model.

    Attributes
    ----------
    model : str
    case, engine, metric : str
    value, tolerance : float
    passed : bool
    max_abs_error, max_rel_error : float
        Largest absolute error (in the metric's quantity, e.g. Hz or m) and relative error
        behind ``value`` (nan where not meaningful).
    reason : str
        The case's reason for its tolerance.
    details : dict
        Per-mode or per-order numbers, settings, notes (JSON-able).
    skipped : str
        Why the case could not be run on this model ("" when it ran).  A skipped case
        has ``passed`` False and ``value`` nan: it did not pass, it is not a failure
        either; it is listed, never left out.
    """

    model: str
    case: str
    engine: str
    metric: str
    value: float
    tolerance: float
    passed: bool
    max_abs_error: float
    max_rel_error: float
    reason: str
    details: dict = field(default_factory=dict)
    skipped: str = ""

    @property
    def failed(self) -> bool:
        """Ran and missed its tolerance (a skipped case has not failed)."""
        return not self.passed and not self.skipped

    @property
    def status(self) -> str:
        return "skipped" if self.skipped else ("passed" if self.passed else "failed")

    @property
    def name(self) -> str:
        return f"{self.model}: {self.case} [{self.engine}]"

    def as_json(self) -> dict:
        d = asdict(self)
        d["name"] = self.name
        d["status"] = self.status
        return d


def verdict(case: Case, model: str, value: float, *, max_abs_error=float("nan"),
            max_rel_error=float("nan"), details=None) -> Verdict:
    """Judge ``value`` against ``case``."""
    value = float(value)
    return Verdict(model, case.name, case.engine, case.metric, value, case.tolerance,
                   case.passes(value), float(max_abs_error), float(max_rel_error),
                   case.reason, dict(details or {}))


def skipped_verdict(case: Case, model: str, why: str, details=None) -> Verdict:
    """The verdict of a case that cannot run on this model, with the reason."""
    if not why:
        raise ValueError(f"case {case.name}: a skipped case needs its reason")
    nan = float("nan")
    return Verdict(model, case.name, case.engine, case.metric, nan, case.tolerance,
                   False, nan, nan, case.reason, dict(details or {}), why)


#: The cases, each with its tolerance and the reason for it.
CASES = {
    "frequencies": Case(
        "frequencies", "exudyn",
        "max |f_exudyn / f_mstmm - 1| over the modes <= f_max at the finest beam mesh [-]",
        0.005,
        "issue 10 target (0.5 %) once the mesh has converged: the linear geometrically "
        "exact beam converges as h^2 (the table shows it); rigid bodies and hinges are "
        "exact in both engines, where the difference is round-off (< 1e-6)"),
    "frequencies_extrapolated": Case(
        "frequencies_extrapolated", "exudyn",
        "max |f_R / f_mstmm - 1| over the modes <= f_max, f_R exudyn's frequencies "
        "extrapolated from its two finest meshes, f_N + (f_N - f_M) / ((N/M)^2 - 1), "
        "models with beams [-]",
        1e-3,
        "the 0.5 % target cannot see a 1 % mass or stiffness error (frequency goes as "
        "the square root of either: at most 0.5 %), found by review; exudyn's own "
        "Richardson extrapolation removes its mesh error (the linear element's h^2), and "
        "what is left is the difference of the two beam formulations (exudyn's rotary "
        "inertia of bending 0.01 rho I, shear factor 100) and the h^4 remainder, "
        "measured <= 3.3e-4 on the beam models, turned or not.  1e-3 fails every 1 % "
        "error that moves a frequency by more than 0.13 %: 26 of the UFCMT's 74 single "
        "1 % errors of a mass, an inertia or a hinge's stiffnesses (31 with meshes 4 and "
        "16: every one that moves a frequency by more than 0.1 %, and one more); 44 of the others move no frequency by more than 0.1 %, below what two beam "
        "formulations tell apart"),
    "frequencies_rigid": Case(
        "frequencies_rigid", "exudyn",
        "max |f_exudyn / f_mstmm - 1| over the modes <= f_max, model without beams [-]",
        1e-5,
        "a model of rigid bodies and elastic hinges has no discretisation in either "
        "engine: both solve the same M, K, and the difference is exudyn's numerical "
        "differentiation of the spring forces (central differences, measured <= 1e-6 on "
        "the examples, turned by 0.7 rad or not) and MSTMM's root tolerance.  1e-5 fails "
        "a 1 % error of any body's mass, of its inertia alone, or of any hinge "
        "stiffness that moves a frequency by more than 1e-5 (tested); until review the "
        "tolerance was 1e-4, which let some inertia-only and rotational-stiffness errors "
        "of 1 % pass"),
    "numerics": Case(
        "numerics", "exudyn",
        "exudyn's own estimate of the error its numerical differentiation leaves in the "
        "frequencies (crosscheck.modal.step_error: solutions at half and twice the step), "
        "as a share of the model's frequency tolerance [-]",
        0.2,
        "a reference must be far more accurate than the tolerance it judges by: with "
        "exudyn's default forward step (relativeEpsilon 1e-7) the UFCMT turned by 0.7 rad "
        "moved by 0.23 %, half of the 0.5 % budget, and the unturned model did not show "
        "it; at most a fifth of the budget leaves the comparison meaningful"),
    "mesh_convergence": Case(
        "mesh_convergence", "exudyn",
        "exudyn's own Richardson estimate of its remaining frequency error at the finest "
        "mesh, max over the modes <= f_max of |f_N - f_M| / (((N/M)^2 - 1) f_N), M the "
        "previous mesh [-] (0 without beams)",
        0.0025, "the 0.5 % frequency target applies once the mesh has converged (issue "
        "10); the estimate is independent of MSTMM and may use at most half of that "
        "budget; a single mesh or a change in the number of modes cannot show "
        "convergence (nan: fails)"),
    "mode_count": Case(
        "mode_count", "exudyn",
        "|number of modes <= f_max (exudyn, finest mesh) - number (MSTMM)|",
        0.0, "the same model must have the same number of modes in the band"),
    "mac": Case(
        "mac", "exudyn",
        "min diagonal MAC at the sample points (subspace MAC for repeated modes) [-]",
        0.95, "issue 10 target: the same mode shapes (MAC 1 is identical shapes)",
        sense="min"),
    "time_force": Case(
        "time_force", "exudyn-fmu",
        "normalised RMS difference of the output after the first revolution, "
        "cutting-force pulse train [-]",
        0.02, "issue 10 target (2 %) between every pair of engines; the engines differ by "
        "the modes kept (FMU/MSTMM/control: up to 2 kHz with the static residual; exudyn "
        "all), the beam mesh and the generalised-alpha step"),
    "time_ground": Case(
        "time_ground", "exudyn-fmu",
        "normalised RMS difference of the output after the first revolution, "
        "ground-acceleration record [-]",
        0.02, "issue 10 target (2 %) between every pair of engines, as for the force"),
    "frf_full": Case(
        "frf_full", "control",
        "max channel error of the full modal state space (python-control) against the "
        "MSTMM direct FRF, displacement outputs, 0-1.5 kHz [-]",
        0.01, "a consistency check, not an independent one (both sides come from MSTMM): "
        "the modal state space that the FMU runs and python-control reduces (modes up to "
        "its cut-off and the static residual) must reproduce MSTMM's direct "
        "transfer-matrix solution; acceleration outputs are reported, not judged: their "
        "missing residual -omega^2 R u is the known limit of docs/fmu.md"),
    "balred_order": Case(
        "balred_order", "control",
        "FRF error of balanced truncation (control.balred) at the smallest order that "
        "meets the tolerance, against the MSTMM direct FRF, displacement outputs [-]",
        0.02, "the reduction tolerance of issue 10's study (2 %, the time-response "
        "target); fails when no order below the full one meets it"),
    "modal_order": Case(
        "modal_order", "control",
        "FRF error of modal truncation with static correction (control.modred matchdc) "
        "at the smallest number of modes that meets the tolerance, against the MSTMM "
        "direct FRF, displacement outputs [-]",
        0.02, "as balred_order; this order sets the recommended FMU f_max.  A model on "
        "which only the full modal model meets it has no truncation to judge: the case "
        "is then skipped with that reason (its error is frf_full's)"),
}


def _pairing(ref, ex):
    """Pairs (i_ref, j_ex) of modes compared: by index when both engines have the same
    number of modes in the band, otherwise the one-to-one assignment of largest total
    MAC (``scipy.optimize.linear_sum_assignment``; a missing or extra mode then does not
    shift every pair after it, and no exudyn mode serves two MSTMM modes)."""
    from scipy.optimize import linear_sum_assignment

    from crosscheck.modal import mac_matrix
    if len(ref) == len(ex):
        return list(range(len(ref))), list(range(len(ex))), "by index"
    if not len(ref) or not len(ex):
        return [], [], "none"
    I, J = linear_sum_assignment(-mac_matrix(ref.shapes, ex.shapes))
    return [int(i) for i in I], [int(j) for j in J], "largest MAC, one to one"


def modal_verdicts(model: str, study) -> list:
    """Verdicts of the frequency, numerics, mode-count and MAC cases for a convergence
    study.  A model without beams is judged by ``frequencies_rigid`` (nothing is
    discretised), one with beams by ``frequencies`` at the finest mesh."""
    from crosscheck.modal import paired_mac
    ref, ex = study.mstmm, study.finest
    I, J, how = _pairing(ref, ex)
    n = len(I)
    fr, fe = ref.frequencies_hz[I], ex.frequencies_hz[J]
    rel = np.abs(fe / fr - 1.0) if n else np.zeros(0)
    ab = np.abs(fe - fr) if n else np.zeros(0)
    mesh = study.meshes[-1]
    settings = {"beam_elements": mesh, "meshes": list(study.meshes), "pairing": how,
                **{k: v for k, v in ex.settings.items() if k != "solver"}}
    beams = study.meshes != (0,)
    case = CASES["frequencies"] if beams else CASES["frequencies_rigid"]
    if not len(ref) and not len(ex):
        # nothing to compare: said, not passed (found by review: 5 of 5 passed)
        why = (f"no mode <= {ref.settings.get('fmax_hz', float('nan')):g} Hz in either "
               "engine: nothing to compare")
        names = [case.name, "numerics", "mac"] + (["frequencies_extrapolated"] if beams
                                                   else [])
        out = [skipped_verdict(CASES[k], model, why) for k in names]
        out.append(verdict(CASES["mode_count"], model, 0.0, max_abs_error=0.0,
                           max_rel_error=0.0, details={"mstmm": 0, "exudyn": 0}))
        return out
    out = [verdict(case, model, rel.max() if n else 0.0,
                   max_abs_error=ab.max() if n else 0.0, max_rel_error=rel.max() if n else 0.0,
                   details={"mstmm_hz": ref.frequencies_hz.tolist(),
                            "exudyn_hz": ex.frequencies_hz.tolist(),
                            "paired_exudyn_modes": [j + 1 for j in J], **settings})]
    if beams:
        fR = study.extrapolated()
        if fR is None:
            # two meshes with different modes cannot be extrapolated; mesh_convergence
            # fails on the same meshes, so the skip hides no pass
            out.append(skipped_verdict(
                CASES["frequencies_extrapolated"], model,
                f"needs two meshes with the same modes; meshes run {list(study.meshes)} "
                "(see mesh_convergence)"))
        else:
            fr_R = fR[J]                         # paired with MSTMM as the frequencies
            e = np.abs(fr_R / fr - 1.0) if n else np.zeros(0)
            val = float(e.max()) if n else 0.0
            out.append(verdict(CASES["frequencies_extrapolated"], model, val,
                               max_abs_error=float(np.abs(fr_R - fr).max()) if n else 0.0,
                               max_rel_error=val,
                               details={"extrapolated_hz": fR.tolist(),
                                        "from_meshes": list(study.meshes[-2:]),
                                        "pairing_between_meshes": "largest MAC, one to "
                                                                  "one"}))
    err = float(study.step_error)
    out.append(verdict(CASES["numerics"], model, err / case.tolerance,
                       max_abs_error=float("nan"), max_rel_error=err,
                       details={"step_error": err,
                                "frequency_tolerance": case.tolerance,
                                "relative_epsilon": ex.settings.get("relative_epsilon"),
                                "checked_epsilons": [c.settings.get("relative_epsilon")
                                                     for c in study.step_checks],
                                "differences": ex.settings.get("differences")}))
    rich = study.richardson()
    last_change = 0.0                        # |f_N - f_M| of the last two meshes [Hz]
    if len(study.exudyn) > 1 and len(study.exudyn[-1]) == len(study.exudyn[-2]):
        d = study.exudyn[-1].frequencies_hz - study.exudyn[-2].frequencies_hz
        last_change = float(np.abs(d).max()) if d.size else 0.0
    elif len(study.exudyn) > 1:
        last_change = float("inf")
    out.append(verdict(CASES["mesh_convergence"], model, rich[-1],
                       max_abs_error=last_change, max_rel_error=rich[-1],
                       details={"meshes": list(study.meshes),
                                "richardson": [None if not np.isfinite(x) else float(x)
                                               for x in rich],
                                "adaptive": study.adaptive}))
    dn = abs(len(ex) - len(ref))
    separated = bool(ex.settings.get("rigid_separated", True))
    # rigid-body modes that do not stand apart from the lowest elastic one cannot be
    # counted: the count then fails whatever the difference
    out.append(verdict(CASES["mode_count"], model, dn if separated else float("nan"),
                       max_abs_error=dn, max_rel_error=dn / max(len(ref), 1),
                       details={"mstmm": len(ref), "exudyn": len(ex),
                                "rigid_body_modes": ex.settings.get("rigid_body_modes"),
                                "largest_rigid_hz": ex.settings.get("largest_rigid_hz"),
                                "rigid_separated": separated}))
    if how == "by index":
        mac = paired_mac(ref, ex)
    elif not n:
        mac = np.zeros(0)
    else:
        from crosscheck.modal import mac_matrix
        mac = mac_matrix(ref.shapes, ex.shapes)[I, J]
    out.append(verdict(CASES["mac"], model, mac.min() if mac.size else 1.0,
                       max_abs_error=(1 - mac).max() if mac.size else 0.0,
                       max_rel_error=(1 - mac).max() if mac.size else 0.0,
                       details={"diagonal_mac": mac.tolist(), "pairing": how}))
    return out
