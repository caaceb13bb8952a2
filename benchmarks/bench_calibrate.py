"""Benchmark: the UFCMT calibration (``ufcmt calibrate --spec
mstmm/models/ufcmt_calibration.toml``), old implementation vs new, in one run.

Rows (each the whole calibration from the prior, BLAS on one thread as in the library):

* ``old``: ``mstmm.calibrate`` and ``mstmm.global_form`` as of the baseline commit
  (``--baseline``, default ``fee6c72``), loaded from git: a full ``GlobalModel`` rebuild
  (dense null-space reduction, ``eigh``) per residual, a forward-difference Jacobian,
  the reflective trust region (``trf``);
* ``new, jacobian="fd"``: the current code with a forward-difference Jacobian (the
  evaluator reuses the prior's assembly and reduction; dogbox);
* ``new``: the current code, analytic Jacobian (eigenvalue and eigenvector
  sensitivities).

Printed per row: wall time, eigen solves (residual evaluations, incl. those of a
finite-difference Jacobian), optimiser iterations, the cost, the fit (max and RMS error
vs Table 3) and the largest frequency difference of the 18 paired modes from the new
fit; then the speed-up and the difference of the new fit from the bundled model.

With ``--cross-validate`` it then times the leave-one-mode-out study
(:func:`mstmm.crossval.cross_validate`: the full fit and one fit per test mode) on
``--workers`` local processes (default 2) and prints its held-out and in-sample errors.

``--spec`` takes another spec (default: the bundled one); ``--allow-unidentified``
fits a spec whose parameters the frequencies do not all determine (the calibration
refuses it otherwise).  The old implementation ignores the spec keys it does not know.

Run: ``python benchmarks/bench_calibrate.py [--baseline REV] [--skip-old] [--skip-fd]
[--spec S] [--allow-unidentified] [--cross-validate [--workers N]]``.  Not a test.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy

from mstmm import calib_spec
from mstmm import calibrate as cal
from mstmm.global_form import GlobalModel
from mstmm.modelfile import load_model, package_file

ROOT = Path(__file__).resolve().parents[1]
SPEC = package_file("ufcmt_calibration.toml")


def load_old(rev):
    """The baseline's calibrate module (with its own global_form), or None."""
    tmp = Path(tempfile.mkdtemp(prefix="old_mstmm_"))
    try:
        for name in ("global_form", "calibrate"):
            src = subprocess.run(["git", "show", f"{rev}:mstmm/{name}.py"], cwd=ROOT,
                                 check=True, capture_output=True, text=True).stdout
            src = src.replace("from mstmm.global_form import", "from old_global_form import")
            (tmp / f"old_{name}.py").write_text(src)
    except (OSError, subprocess.CalledProcessError) as err:
        print(f"old implementation not available ({err}); skipped")
        return None
    sys.path.insert(0, str(tmp))
    spec = importlib.util.spec_from_file_location("old_calibrate", tmp / "old_calibrate.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["old_calibrate"] = mod
    spec.loader.exec_module(mod)
    return mod


def run(label, module, allow=False, **kw):
    # the new code's spec layer (mstmm.calib_spec) calls calibrate: wrap it there
    owner = calib_spec if module is cal else module
    orig = owner.calibrate
    count = {"n": 0}
    if module is cal:
        def wrapped(*a, **k):
            k.update(kw)
            return orig(*a, **k)
        owner.calibrate = wrapped
    else:
        # the old code has no evaluation counter: count its model builds
        gm_cls = module.GlobalModel

        class Counting(gm_cls):
            def __init__(self, *a, **k):
                count["n"] += 1
                super().__init__(*a, **k)
        module.GlobalModel = Counting
    try:
        t = time.perf_counter()
        if module is cal:
            res, _ = calib_spec.calibrate_spec(SPEC, allow_unidentified=allow or None)
        else:
            res, _ = module.calibrate_spec(SPEC)
        dt = time.perf_counter() - t
    finally:
        owner.calibrate = orig
        if module is not cal:
            module.GlobalModel = gm_cls
    evals = getattr(res, "evaluations", 0) or count["n"]
    print(f"{label:22s} {dt:8.2f} s  {evals:6d} eigen solves  {res.nfev:5d} iterations  "
          f"cost {res.cost:.7f}  max {res.max_error_pct:.3f} %  RMS {res.rms_error_pct:.3f} %",
          flush=True)
    return res, dt


def run_cross_validation(spec, workers, allow):
    """Time the leave-one-mode-out study; a spec with allow_unidentified added when
    asked (a temporary copy next to nothing: the prior path is made absolute)."""
    from mstmm.crossval import cross_validate
    path = Path(spec)
    if allow:
        text = path.read_text()
        spec_doc = calib_spec.load_spec(path)
        text = text.replace("[calibration]", "[calibration]\nallow_unidentified = true", 1)
        if spec_doc["prior"] is not None:
            rel = next(line for line in text.splitlines()
                       if line.strip().startswith("prior"))
            text = text.replace(rel, f'prior = "{spec_doc["prior"].resolve()}"', 1)
        tmp = Path(tempfile.mkdtemp(prefix="bench_cv_")) / "spec.toml"
        tmp.write_text(text)
        path = tmp
    cv = cross_validate(path, workers=workers)
    d = cv.to_dict()
    print(f"cross-validation: {len(cv.folds) + 1} calibrations on {cv.workers} processes "
          f"in {cv.wall_s:.1f} s wall (fits {min(f['elapsed_s'] for f in cv.folds):.1f}-"
          f"{max(f['elapsed_s'] for f in cv.folds):.1f} s each)")
    print(f"  in-sample: max {d['in_sample']['max_pct']:.2f} %, RMS "
          f"{d['in_sample']['rms_pct']:.2f} %; held-out: max {d['held_out']['max_pct']:.2f} %,"
          f" RMS {d['held_out']['rms_pct']:.2f} %")
    print("  held-out per mode [%]: " + " ".join(f"{e:+.2f}" for e in cv.held_out_pct))


def main(argv=None):
    global SPEC
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default="fee6c72", help="git revision of the old code")
    ap.add_argument("--skip-old", action="store_true")
    ap.add_argument("--skip-fd", action="store_true")
    ap.add_argument("--spec", default=str(SPEC), help="calibration spec")
    ap.add_argument("--allow-unidentified", action="store_true")
    ap.add_argument("--cross-validate", action="store_true")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    SPEC = Path(args.spec)
    print(f"machine: {platform.node()} {platform.machine()} cpus={os.cpu_count()} "
          f"python={platform.python_version()} numpy={np.__version__} "
          f"scipy={scipy.__version__}")
    rows = {}
    if not args.skip_old:
        old = load_old(args.baseline)
        if old is not None:
            rows["old"] = run(f"old ({args.baseline})", old)
    if not args.skip_fd:
        rows["fd"] = run('new, jacobian="fd"', cal, args.allow_unidentified, jacobian="fd")
    rows["new"] = run("new (analytic)", cal, args.allow_unidentified)
    new, t_new = rows["new"]
    print()
    for key, (res, dt) in rows.items():
        df = np.max(np.abs(res.frequencies_hz / new.frequencies_hz - 1))
        dth = np.max(np.abs(res.theta / new.theta - 1))
        print(f"{key:4s}: speed-up of the new code {dt / t_new:6.1f}x; paired frequencies "
              f"differ from the new fit by up to {df:.2e} (factors {dth:.2e})")
    bundled = load_model(package_file("ufcmt.toml"))
    f_b = GlobalModel(bundled, beam_elements=6).frequencies_hz()
    f_n = GlobalModel(new.system, beam_elements=6).frequencies_hz()
    k = min(f_b.size, f_n.size, new.test_hz.size)
    print(f"new fit vs the bundled mstmm/models/ufcmt.toml: first {k} frequencies differ "
          f"by up to {np.max(np.abs(f_n[:k] / f_b[:k] - 1)):.2e} (relative)")
    print(f"new fit: in order {new.in_order}; notes: {new.notes}")
    print(f"constraints not met: {new.constraints_failed}")
    if args.cross_validate:
        run_cross_validation(SPEC, args.workers, args.allow_unidentified)


if __name__ == "__main__":
    main()
