"""Benchmark: accuracy and cost of the global (FE) oracle, mstmm.global_form.

Printed:

* accuracy vs mesh for the UFCMT (bundled model and prior), 4..64 elements per beam:
  the largest relative error of the first 24 eigenvalues ``omega^2`` against a
  77-digit reference (``benchmarks/oracle_reference.py``: the same discrete model
  assembled and solved in ball arithmetic; its residual bounds are printed too), for
  the oracle (band solve and whole-spectrum solve) and, for comparison, for the plain
  solvers it replaces: ``eigh(K, M)`` (what the oracle did before) and ``eigh(M, K)``
  on the same reduced matrices; with 1 and 2 BLAS threads;
* build and solve times of ``GlobalModel`` for each mesh;
* chains of rigid bodies joined by 6-DOF elastic hinges (the first grounded): 300 and
  1000 bodies, the modes below a band edge, with the time of each stage and the peak
  memory (tracemalloc: Python and numpy allocations; ru_maxrss: the process), and the
  old oracle (``--old``, default the baseline commit ``fee6c72``, loaded from git) on
  the 300-body chain and the UFCMT for comparison.

References are cached in ``tests/validation/golden/oracle_reference.json`` (keyed by
the model file's SHA-256 and the mesh); a stale or missing entry is recomputed when
python-flint and mpmath are installed (~0.5-5 min per mesh).  ``--write-reference``
writes the recomputed (stale or missing) entries to that file: with ``--quick`` just the
prior's, which the accuracy test uses (review the diff).

Run: ``python benchmarks/bench_oracle.py [--quick] [--write-reference] [--old REV]``.
Timings on one BLAS thread.  Not a test: timings on shared machines are noisy; compare
the figures of one run.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import resource
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import scipy
import scipy.linalg as sla
from threadpoolctl import threadpool_limits

from mstmm import Hinge, RigidBody, System
from mstmm.global_form import GlobalModel
from mstmm.modelfile import load_model, package_file

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "validation" / "golden" / "oracle_reference.json"
MESHES = (4, 8, 16, 24, 40, 64)
N_MODES = 24
TWO_PI = 2 * np.pi


# ---------------------------------------------------------------------- references
def _sha(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def load_golden() -> dict:
    return json.loads(GOLDEN.read_text()) if GOLDEN.exists() else {"entries": {}}


def reference(path, n_el, golden, recompute=False):
    """``(lam, bound)`` of the model file at ``n_el`` elements per beam, or None."""
    key = f"{Path(path).name}:{n_el}"
    e = golden["entries"].get(key)
    if e and e["sha256"] == _sha(path) and not recompute:
        return np.array([float(x) for x in e["lambda"]]), np.array(e["rel_bound"]), e
    try:
        from benchmarks.oracle_reference import PREC_BITS, reference_eigenvalues
    except ImportError:
        sys.path.insert(0, str(ROOT))
        from benchmarks.oracle_reference import PREC_BITS, reference_eigenvalues
    try:
        import flint  # noqa: F401
        import mpmath  # noqa: F401
    except ImportError:
        return None
    t = time.perf_counter()
    lam, bound = reference_eigenvalues(load_model(path), n_el, N_MODES)
    e = {"sha256": _sha(path), "model": str(Path(path).relative_to(ROOT))
         if Path(path).is_relative_to(ROOT) else str(path), "beam_elements": n_el,
         "precision_bits": PREC_BITS, "lambda": [str(x) for x in lam],
         "rel_bound": [float(b) for b in bound],
         "seconds": round(time.perf_counter() - t, 1)}
    golden["entries"][key] = e
    return np.array([float(x) for x in lam]), np.array(bound), e


def _rel(lam, ref):
    k = min(lam.size, ref.size)
    return float(np.max(np.abs(lam[:k] / ref[:k] - 1.0)))


def accuracy_table(path, golden, recompute=False):
    print(f"\naccuracy vs mesh: {path.name} (first {N_MODES} eigenvalues omega^2, max "
          "relative error vs the 77-digit reference)")
    print(" n_el  n_red  ref bound |  oracle band  oracle all  1 thread  2 threads | "
          "eigh(K,M)  eigh(M,K) | build [s]  band solve [s]")
    system = load_model(path)
    for n_el in MESHES:
        r = reference(path, n_el, golden, recompute)
        if r is None:
            print(f" {n_el:4d}  (no reference: pip install python-flint mpmath)")
            continue
        ref, bound, _ = r
        res = {}
        for threads in (1, 2):
            with threadpool_limits(threads):
                t = time.perf_counter()
                gm = GlobalModel(system, beam_elements=n_el)
                t_build = time.perf_counter() - t
                t = time.perf_counter()
                f = gm.frequencies_hz(fmax_hz=1.01 * np.sqrt(ref[-1]) / TWO_PI)
                t_band = time.perf_counter() - t
                res[threads] = ((TWO_PI * f) ** 2, t_build, t_band)
        lam_all = (TWO_PI * gm.frequencies_hz()) ** 2
        K, M = gm.K, gm.M
        with threadpool_limits(1):
            d = 1.0 / np.sqrt(np.diag(M))
            plain = sla.eigh(K * d[:, None] * d[None, :], M * d[:, None] * d[None, :],
                             eigvals_only=True)
            d = 1.0 / np.sqrt(np.diag(K))
            inv = 1.0 / sla.eigh(M * d[:, None] * d[None, :], K * d[:, None] * d[None, :],
                                 eigvals_only=True)[::-1]
        e1, e2 = _rel(res[1][0], ref), _rel(res[2][0], ref)
        print(f" {n_el:4d}  {gm.n:5d}  {bound.max():9.1e} |  {max(e1, e2):11.1e}  "
              f"{_rel(lam_all, ref):10.1e}  {e1:8.1e}  {e2:9.1e} | {_rel(plain, ref):9.1e}  "
              f"{_rel(inv, ref):9.1e} | {res[1][1]:9.3f}  {res[1][2]:14.3f}")
    f1 = np.sqrt(ref[0]) / TWO_PI
    print(f" (mode 1 of the reference at {MESHES[-1]} elements: {f1:.9f} Hz)")


# ---------------------------------------------------------------------- chains
def chain(n, m=10.0, J=(0.1, 0.2, 0.3), k=(1e7, 2e7, 3e7), kr=(1e5, 2e5, 3e5)) -> System:
    """``n`` equal rigid bodies on the x axis, joined by equal 6-DOF elastic hinges at the
    midpoints; the first hangs from the ground."""
    els = []
    for i in range(n):
        els.append(RigidBody(i + 1, mass=m, cm=(float(i + 1), 0.0, 0.0), inertia=J))
        els.append(Hinge(100000 + i, (i + 1, "ground" if i == 0 else i),
                         at=(i + 0.5, 0.0, 0.0), k=k, kr=kr))
    return System(tuple(els), name=f"chain of {n}")


def chain_run(n, fmax):
    s = chain(n)
    tracemalloc.start()
    t0 = time.perf_counter()
    gm = GlobalModel(s)
    t1 = time.perf_counter()
    f = gm.frequencies_hz(fmax_hz=fmax)
    t2 = time.perf_counter()
    c = gm.count(0.0, fmax)
    t3 = time.perf_counter()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    # closed form of the axial family (a fixed-free spring-mass chain)
    j = np.arange(1, n + 1)
    ax = 2 * np.sqrt(1e7 / 10.0) * np.sin((2 * j - 1) * np.pi / (2 * (2 * n + 1))) / TWO_PI
    ax = ax[ax < 0.999 * fmax]
    err = float(np.max(np.min(np.abs(f[None, :] / ax[:, None] - 1), axis=1))) if ax.size \
        else float("nan")
    print(f" {n:5d} bodies ({gm.n_full} DOF): build {t1 - t0:6.2f} s, {f.size:4d} modes "
          f"below {fmax:g} Hz in {t2 - t1:6.2f} s, Sturm count {c} in {t3 - t2:5.2f} s; "
          f"peak memory {peak / 2**20:6.1f} MiB (tracemalloc), "
          f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:6.0f} MiB "
          f"(ru_maxrss); axial family vs closed form {err:.1e}", flush=True)


def load_old(rev):
    """``GlobalModel`` of the baseline commit (from git), or None."""
    import importlib.util
    import subprocess
    import tempfile
    try:
        src = subprocess.run(["git", "show", f"{rev}:mstmm/global_form.py"], cwd=ROOT,
                             check=True, capture_output=True, text=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    path = Path(tempfile.mkdtemp(prefix="old_oracle_")) / "old_global_form.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("old_global_form", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.GlobalModel


def old_rows(rev):
    """The baseline oracle on the 300-body chain and the UFCMT (24 elements per beam)."""
    Old = load_old(rev)
    if Old is None:
        print(f" old oracle ({rev}) not available")
        return
    s = chain(300)
    tracemalloc.start()
    t0 = time.perf_counter()
    gm = Old(s)
    t1 = time.perf_counter()
    f = gm.frequencies_hz(fmax_hz=20.0)
    t2 = time.perf_counter()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    print(f" {300:5d} bodies, old oracle ({rev}): build {t1 - t0:6.2f} s, {f.size:4d} modes "
          f"below 20 Hz in {t2 - t1:6.2f} s; peak memory {peak / 2**20:6.1f} MiB "
          f"(tracemalloc)")
    ufcmt = load_model(package_file("ufcmt.toml"))
    for Cls, name in ((Old, f"old ({rev})"), (GlobalModel, "new")):
        t = time.perf_counter()
        for _ in range(5):
            gm = Cls(ufcmt, beam_elements=24)
        tb = (time.perf_counter() - t) / 5
        t = time.perf_counter()
        gm.frequencies_hz(fmax_hz=1500.0)
        print(f" UFCMT, 24 elements per beam, {name:14s}: build {tb:.3f} s, modes below "
              f"1.5 kHz {time.perf_counter() - t:.3f} s")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the bundled model's table "
                    "and the 1000-body chain")
    ap.add_argument("--write-reference", action="store_true",
                    help="recompute stale references and write the golden file")
    ap.add_argument("--old", default="fee6c72", help="git revision of the old oracle "
                    "to time on the 300-body chain and the UFCMT ('' to skip)")
    args = ap.parse_args(argv)
    print(f"machine: {platform.node()} {platform.machine()} cpus={os.cpu_count()} "
          f"python={platform.python_version()} numpy={np.__version__} "
          f"scipy={scipy.__version__}")
    golden = load_golden()
    prior = package_file("ufcmt_prior.toml")
    # the frozen oracle model of tests/validation/test_oracle_accuracy.py, then the prior
    oracle_model = GOLDEN.with_name("oracle_model.toml")
    paths = [oracle_model, prior] if args.quick else [package_file("ufcmt.toml"),
                                                      oracle_model, prior]
    if args.write_reference:
        print("(the chains' ru_maxrss below includes the reference computation)")
        for path in paths:
            for n_el in MESHES:
                reference(path, n_el, golden)          # recomputed when stale
                GOLDEN.write_text(json.dumps(golden, indent=1) + "\n")
                print(f"wrote {GOLDEN} ({path.name}, {n_el} elements)", flush=True)
    # the chains first: ru_maxrss is the process's peak, which the references raise
    print("\nchains of rigid bodies (6-DOF elastic hinges, the first grounded), sparse "
          "band solve:")
    chain_run(300, 20.0)
    if not args.quick:
        chain_run(1000, 5.0)
    if args.old:
        old_rows(args.old)
    for path in paths:
        accuracy_table(path, golden)


if __name__ == "__main__":
    # one BLAS thread for every timing (a multi-threaded eigh on a loaded 2-core machine
    # swings by 100x); the accuracy table's "2 threads" column sets its own limit
    with threadpool_limits(1):
        main()
