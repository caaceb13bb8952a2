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

Run: ``python benchmarks/bench_calibrate.py [--baseline REV] [--skip-old]``.  Not a test.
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


def run(label, module, **kw):
    orig = module.calibrate
    count = {"n": 0}
    if module is cal:
        def wrapped(*a, **k):
            k.update(kw)
            return orig(*a, **k)
        module.calibrate = wrapped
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
        res, _ = module.calibrate_spec(SPEC)
        dt = time.perf_counter() - t
    finally:
        module.calibrate = orig
        if module is not cal:
            module.GlobalModel = gm_cls
    evals = getattr(res, "evaluations", 0) or count["n"]
    print(f"{label:22s} {dt:8.2f} s  {evals:6d} eigen solves  {res.nfev:5d} iterations  "
          f"cost {res.cost:.7f}  max {res.max_error_pct:.3f} %  RMS {res.rms_error_pct:.3f} %",
          flush=True)
    return res, dt


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default="fee6c72", help="git revision of the old code")
    ap.add_argument("--skip-old", action="store_true")
    ap.add_argument("--skip-fd", action="store_true")
    args = ap.parse_args(argv)
    print(f"machine: {platform.node()} {platform.machine()} cpus={os.cpu_count()} "
          f"python={platform.python_version()} numpy={np.__version__} "
          f"scipy={scipy.__version__}")
    rows = {}
    if not args.skip_old:
        old = load_old(args.baseline)
        if old is not None:
            rows["old"] = run(f"old ({args.baseline})", old)
    if not args.skip_fd:
        rows["fd"] = run('new, jacobian="fd"', cal, jacobian="fd")
    rows["new"] = run("new (analytic)", cal)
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


if __name__ == "__main__":
    main()
