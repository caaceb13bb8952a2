"""The harness: run every case on a model and collect verdicts and their evidence."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

__all__ = ["Options", "ModelCheck", "check_model", "check_models"]


@dataclass(frozen=True)
class Options:
    """What the harness runs.

    Parameters
    ----------
    fmax_hz : float  [Hz]
        Band of the modal comparison (issue 10: every mode below 1.2 kHz).
    meshes : tuple of int, optional
        Beam elements per beam of the exudyn convergence study, all run; the verdicts
        use the last (finest).  Default (None): adaptive, refined along
        ``crosscheck.modal.MESH_SEQUENCE`` until exudyn's own convergence estimate
        says the mesh has converged (``crosscheck.modal.convergence_study``).
    time_responses, reductions : bool
        Run the four-way time responses and the python-control reductions.
    """

    fmax_hz: float = 1200.0
    meshes: Optional[tuple] = None
    time_responses: bool = True
    reductions: bool = True
    time_options: Optional[object] = None
    reduction_options: Optional[object] = None

    def __post_init__(self):
        if not self.fmax_hz > 0:
            raise ValueError(f"fmax_hz must be > 0, got {self.fmax_hz}")
        if self.meshes is None:
            return
        ms = tuple(int(m) for m in self.meshes)
        if not ms or min(ms) < 1 or list(ms) != sorted(set(ms)):
            raise ValueError(f"meshes must be increasing integers >= 1, got {self.meshes}")
        object.__setattr__(self, "meshes", ms)


@dataclass
class ModelCheck:
    """Verdicts and evidence of one model."""

    model: str
    path: str
    system: object
    verdicts: list = field(default_factory=list)
    study: object = None
    time: object = None
    reduction: object = None
    timings: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)

    @property
    def passed(self) -> bool:
        """No case failed (skipped cases, each with its reason, do not fail a model)."""
        return not any(v.failed for v in self.verdicts)


def steps_for(options: Options) -> int:
    return 1 + int(options.time_responses) + int(options.reductions)


def check_model(path, options: Optional[Options] = None, progress=None) -> ModelCheck:
    """Run the cases on one model file.

    Parameters
    ----------
    path : path
        Model TOML file.
    progress : callable, optional
        ``progress(label)`` after every analysis step (modes, time responses,
        reductions); ``progress(label, advance=False)`` on the way (each exudyn mesh,
        each engine run) for a live label.
    """
    from mstmm.modelfile import load_model

    from crosscheck.compare import modal_verdicts
    from crosscheck.modal import convergence_study

    options = options or Options()
    path = Path(path)
    system = load_model(path)
    check = ModelCheck(path.stem, str(path), system)

    def status(label):
        if progress:
            progress(f"{check.model}: {label}", advance=False)
    meshes_done = []

    def mesh_done():
        meshes_done.append(1)
        status(f"exudyn eigen solution {len(meshes_done)} done")
    status("MSTMM modes")
    t0 = time.perf_counter()
    check.study = convergence_study(system, options.fmax_hz, options.meshes,
                                    progress=mesh_done)
    check.timings["modal_s"] = time.perf_counter() - t0
    check.verdicts += modal_verdicts(check.model, check.study)
    if progress:
        progress(f"{check.model}: modes")
    if options.time_responses:
        from crosscheck.timeresp import time_verdicts, four_way
        t0 = time.perf_counter()
        check.time = four_way(system, path, options.time_options, study=check.study,
                              progress=status)
        check.timings["time_s"] = time.perf_counter() - t0
        if check.time.skipped:
            check.notes.append(f"time responses: {check.time.skipped}")
        check.notes += [f"time responses: {n}" for n in getattr(check.time, "notes", [])]
        check.verdicts += time_verdicts(check.model, check.time)
        if progress:
            progress(f"{check.model}: time responses")
    if options.reductions:
        from crosscheck.reductions import reduction_study, reduction_verdicts
        status("python-control reductions")
        t0 = time.perf_counter()
        check.reduction = reduction_study(system, options.reduction_options, check.model)
        check.timings["reduction_s"] = time.perf_counter() - t0
        if check.reduction.skipped:
            check.notes.append(f"reductions: {check.reduction.skipped}")
        check.verdicts += reduction_verdicts(check.model, check.reduction)
        if progress:
            progress(f"{check.model}: reductions")
    return check


def check_models(paths: Sequence, options: Optional[Options] = None,
                 progress=None) -> list:
    """:func:`check_model` on every path, in order."""
    return [check_model(p, options, progress) for p in paths]
