"""``ufcmt crosscheck``: registered into the ``ufcmt`` command through the entry point
group ``ufcmt.commands`` (``crosscheck = "crosscheck.cli:register"``)."""

from __future__ import annotations

import logging
import sys

log = logging.getLogger("ufcmt.crosscheck")


def _paths(args):
    """The model files to check: the model (or the UFCMT), with ``--examples`` every
    bundled example, and the turned variant of each (``--examples`` or ``--turned``,
    crosscheck.variants) written to a temporary folder."""
    import tempfile

    from mstmm.modelfile import default_model_path, list_examples

    from crosscheck.variants import turned_model_file
    paths = [args.model or default_model_path()]
    if args.examples:
        paths += list(list_examples())
    if args.examples or args.turned:
        import atexit
        import shutil
        tmp = tempfile.mkdtemp(prefix="crosscheck_turned_")
        atexit.register(shutil.rmtree, tmp, True)         # not left behind
        paths += [turned_model_file(p, tmp) for p in list(paths)]
    return paths


def _check_report_dir(path):
    """Refuse an unusable ``--report`` folder before minutes of analyses, not after."""
    import os
    from pathlib import Path
    d = Path(path)
    if d.exists() and not d.is_dir():
        raise ValueError(f"--report {path}: exists and is not a folder")
    probe = d
    while not probe.exists():
        probe = probe.parent
    if not os.access(probe, os.W_OK):
        raise ValueError(f"--report {path}: {probe} is not writable")


def json_cases(checks) -> dict:
    """The DESIGN.md document: ``{"cases": [{"name", "passed", "metric", "value",
    "tolerance", ...}]}`` plus the models, timings and units."""
    cases = [v.as_json() for c in checks for v in c.verdicts]
    return {"cases": cases,
            # no case failed; a skipped case (passed false, status "skipped", with its
            # reason in "skipped") is listed but does not fail the run
            "passed": all(c["passed"] or c["skipped"] for c in cases),
            "counts": {k: sum(c["status"] == k for c in cases)
                       for k in ("passed", "failed", "skipped")},
            "models": [{"model": c.model, "path": c.path, "passed": c.passed,
                        "timings_s": c.timings, "notes": c.notes} for c in checks],
            "units": {"timings_s": "s", "frequency": "Hz", "value": "see metric"}}


def _cmd(args):
    from tqdm import tqdm

    from mstmm.cli import json_document

    from crosscheck.run import Options, check_model, steps_for

    opts = Options(fmax_hz=args.fmax, meshes=tuple(args.meshes) if args.meshes else None,
                   time_responses=not args.no_time, reductions=not args.no_reductions)
    if args.report:
        _check_report_dir(args.report)
    paths = _paths(args)
    checks = []
    import contextlib
    import exudyn
    exudyn.config.printToConsole = False     # exudyn's own messages would reach stdout
    quiet_stdout = contextlib.redirect_stdout(sys.stderr) if args.json else \
        contextlib.nullcontext()
    with quiet_stdout, tqdm(total=len(paths) * steps_for(opts), desc="crosscheck",
                            file=sys.stderr, unit="step", disable=args.quiet) as bar:
        def progress(label, advance=True):
            bar.set_postfix_str(label)
            if advance:
                bar.update(1)
        for p in paths:
            checks.append(check_model(p, opts, progress))
    if args.report:
        from crosscheck.html import write_report
        out = write_report(checks, args.report, opts)
        log.warning("report: %s", out)
        print(f"report: {out}", file=sys.stderr)
    if args.miner:
        from crosscheck.miner_case import miner_check     # after the UFCMT's HTML report
        checks.append(miner_check())
    doc = json_cases(checks)
    if args.json:
        print(json_document(doc))
    else:
        for c in checks:
            for v in c.verdicts:
                from crosscheck.compare import CASES
                if v.skipped:
                    print(f"SKIP  {v.name:58s} {v.skipped}")
                    continue
                mark = "PASS" if v.passed else "FAIL"
                sense = CASES[v.case].sense if v.case in CASES else "max"
                print(f"{mark}  {v.name:58s} {v.value:.4g} "
                      f"({'<=' if sense == 'max' else '>='} {v.tolerance:g})")
            for n in c.notes:
                print(f"      note: {n}")
        n = doc["counts"]
        print(f"{n['passed']} of {sum(len(c.verdicts) for c in checks)} cases passed, "
              f"{n['failed']} failed, {n['skipped']} skipped")
    return 0 if doc["passed"] else 1


def register(subparsers):
    """Add ``crosscheck`` to the ``ufcmt`` parser."""
    p = subparsers.add_parser(
        "crosscheck", help="validate MSTMM and its FMU against exudyn, FMPy and "
                           "python-control")
    p.add_argument("--model", metavar="PATH",
                   help="model TOML file (default: the bundled UFCMT)")
    p.add_argument("--examples", action="store_true",
                   help="also check every bundled example model (after --model or the "
                        "UFCMT), and the turned variant of each (as --turned)")
    p.add_argument("--turned", action="store_true",
                   help="also check the model turned by 0.7 rad about (1, 2, 3): full "
                        "inertia tensors, turned hinge frames, oblique beams "
                        "(crosscheck.variants)")
    p.add_argument("--report", metavar="DIR", help="write DIR/crosscheck.html")
    p.add_argument("--fmax", type=float, default=1200.0,
                   help="band of the modal comparison [Hz] (default 1200)")
    p.add_argument("--meshes", type=int, nargs="+", default=None,
                   help="beam elements per beam of the exudyn mesh study, all run, "
                        "verdicts at the last (default: 4 8 16 ... 128 until exudyn's "
                        "own Richardson estimate says the mesh has converged, at least "
                        "3 meshes)")
    p.add_argument("--no-time", action="store_true", help="skip the time responses")
    p.add_argument("--no-reductions", action="store_true", help="skip the reductions")
    p.add_argument("--miner", action="store_true",
                   help="also the mobile miner's three-way modal check (crosscheck/miner_case.py)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=_cmd)
