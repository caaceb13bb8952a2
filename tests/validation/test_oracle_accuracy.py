"""Accuracy of the global (FE) oracle against high-precision references, and its sparse
band solver on large chains.

Source of the reference values: ``tests/validation/golden/oracle_reference.json``, the
first 24 eigenvalues ``omega^2`` of a UFCMT model's discrete model (the same element
formulas, constraints and masses) computed in 256-bit ball arithmetic by
``benchmarks/oracle_reference.py`` (python-flint ``arb``; exact constraint elimination,
inverse-form subspace iteration, Rayleigh-Ritz), each with a residual bound stored next to
it (< 1e-20 relative).  Two models:

* ``golden/oracle_model.toml``, a frozen copy of the UFCMT prior of 2026-12-16 (rigid head,
  two 9 cm shafts), at every mesh of ``MESHES``: the oracle's accuracy is a property of
  the global formulation, so a fixed model keeps these references valid when the machine
  model is redesigned;
* the current prior ``ufcmt_prior.toml`` (flexible head: six beams), at the meshes whose
  256-bit references have been computed (``PRIOR_MESHES``; 64 elements take over an hour
  on this 2-core machine).

Regenerate only after a change of the prior or of the element formulas:
``python benchmarks/bench_oracle.py --write-reference --quick`` and review the diff.
"""

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from mstmm import Hinge, RigidBody, System
from mstmm import global_form, pencil
from mstmm.global_form import GlobalModel
from mstmm.modelfile import load_model, package_file

GOLDEN = Path(__file__).parent / "golden" / "oracle_reference.json"
TWO_PI = 2 * np.pi
MESHES = (4, 8, 16, 24, 40, 64)
# The target: 1e-6 relative on every mode in the band, whatever the mesh and the
# BLAS thread count.  Measured ~1e-12 (4 elements) to ~1e-9 (40 elements): what is left
# is the double rounding of the element matrices (entries up to 1e16 for 64 elements of
# the 9 cm shafts), amplified by lambda_max / lambda_1 ~ 1e18 only through the second
# order of the compensated Rayleigh quotient.  The plain eigh(K, M) the oracle used before
# erred by 6e-3 at 24 elements, 0.8 at 64; eigh(M, K) by up to 4e-5.
RTOL = 1e-6


ORACLE_MODEL = Path(__file__).parent / "golden" / "oracle_model.toml"
PRIOR_MESHES = (4, 8, 16, 24, 40)


def _reference(n_el, path=ORACLE_MODEL):
    doc = json.loads(GOLDEN.read_text())
    e = doc["entries"][f"{path.name}:{n_el}"]
    assert e["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest(), (
        f"{path.name} changed: regenerate the references (see the module docstring)")
    assert max(e["rel_bound"]) < 1e-20
    return np.array([float(x) for x in e["lambda"]])


@pytest.fixture(scope="module")
def prior():
    """The frozen oracle model (see the module docstring)."""
    return load_model(ORACLE_MODEL)


@pytest.mark.parametrize("n_el", PRIOR_MESHES)
def test_current_prior_band_matches_the_reference(n_el):
    # the flexible-head prior (six beams, 100 mm arms and the 26 cm shaft) at every mesh
    # with a 256-bit reference; same tolerance and reason as the frozen model below
    path = package_file("ufcmt_prior.toml")
    ref = _reference(n_el, path)
    gm = GlobalModel(load_model(path), beam_elements=n_el)
    lam = (TWO_PI * gm.frequencies_hz(fmax_hz=1.01 * np.sqrt(ref[-1]) / TWO_PI)) ** 2
    assert lam.size == ref.size == 24
    np.testing.assert_allclose(lam, ref, rtol=RTOL)


@pytest.mark.parametrize("n_el", MESHES)
def test_band_eigenvalues_match_the_reference(prior, n_el):
    ref = _reference(n_el)
    gm = GlobalModel(prior, beam_elements=n_el)
    fmax = 1.01 * np.sqrt(ref[-1]) / TWO_PI
    lam = (TWO_PI * gm.frequencies_hz(fmax_hz=fmax)) ** 2
    assert lam.size == ref.size == 24
    np.testing.assert_allclose(lam, ref, rtol=RTOL)
    # the count of the same band, and the band with vectors, agree with the values
    assert gm.count(0.0, fmax) == 24
    modes = gm.modes(fmax)
    np.testing.assert_allclose(modes.eigenvalues, ref, rtol=RTOL)
    phi = modes.modes_reduced
    np.testing.assert_allclose(phi.T @ gm.M @ phi, np.eye(24), atol=1e-9)


@pytest.mark.parametrize("n_el", (8, 40))
def test_whole_spectrum_low_part_matches_the_reference(prior, n_el):
    # frequencies_hz() without a band: inverse form below the crossover, standard above
    ref = _reference(n_el)
    f = GlobalModel(prior, beam_elements=n_el).frequencies_hz()
    np.testing.assert_allclose((TWO_PI * f[:24]) ** 2, ref, rtol=RTOL)
    assert np.all(np.diff(f) >= 0)


@pytest.mark.parametrize("n_el", (24, 64))
def test_independent_of_the_blas_thread_count(prior, n_el):
    ref = _reference(n_el)
    fmax = 1.01 * np.sqrt(ref[-1]) / TWO_PI
    out = {}
    for threads in (1, 2):
        with threadpool_limits(threads):
            out[threads] = (TWO_PI * GlobalModel(prior, n_el).frequencies_hz(fmax)) ** 2
    for threads, lam in out.items():
        np.testing.assert_allclose(lam, ref, rtol=RTOL, err_msg=f"{threads} threads")
    # and between thread counts (the old oracle's mode 1 moved by 4 % at 40 elements)
    np.testing.assert_allclose(out[1], out[2], rtol=1e-8)


def test_variant_equals_a_rebuilt_model(prior):
    # with_elements (what model updating calls per evaluation) = a fresh model
    import dataclasses
    h = prior.by_id[44]
    b = prior.by_id[33]
    new = [dataclasses.replace(h, k=h.k * np.array([1, 1, 1.3])),
           dataclasses.replace(b, cm=b.cm + np.array([0.0, 0.0, -0.02]),
                               inertia=b.inertia * 0.8)]
    gm0 = GlobalModel(prior, beam_elements=6)
    var = gm0.with_elements(new)
    fresh = GlobalModel(prior.replace(elements=tuple(
        {e.id: e for e in new}.get(e.id, e) for e in prior.elements)), beam_elements=6)
    np.testing.assert_allclose(var.frequencies_hz(1200.0), fresh.frequencies_hz(1200.0),
                               rtol=1e-12)
    K0 = fresh.K_full
    np.testing.assert_allclose(var.K_full, K0, rtol=0, atol=1e-15 * np.abs(K0).max())


# ---------------------------------------------------------------------- large chains
def chain(n, m=10.0, J=(0.1, 0.2, 0.3), k=(1e7, 2e7, 3e7), kr=(1e5, 2e5, 3e5),
          grounded=True):
    """``n`` equal rigid bodies on the x axis joined by equal 6-DOF elastic hinges at the
    midpoints (the first to the ground unless ``grounded`` is False)."""
    els = []
    for i in range(n):
        els.append(RigidBody(i + 1, mass=m, cm=(float(i + 1), 0.0, 0.0), inertia=J))
        if i or grounded:
            els.append(Hinge(100000 + i, (i + 1, "ground" if i == 0 else i),
                             at=(i + 0.5, 0.0, 0.0), k=k, kr=kr))
    return System(tuple(els), name=f"chain of {n}")


def _axial_closed_form(n, m, k):
    # fixed-free chain of n equal masses m and springs k (the axial family is exactly
    # uncoupled): omega_j = 2 sqrt(k/m) sin((2j - 1) pi / (2 (2n + 1)))
    j = np.arange(1, n + 1)
    return 2 * np.sqrt(k / m) * np.sin((2 * j - 1) * np.pi / (2 * (2 * n + 1))) / TWO_PI


def test_large_chain_sparse_band():
    # 300 bodies: 1800 DOFs > DENSE_MAX, so shift-invert Lanczos on the band with Sturm
    # counts (~1 s and ~35 MB of numpy/Python allocations; the old dense oracle held
    # every matrix densely: 2.6 GB for 1500 bodies)
    import tracemalloc
    n, fmax = 300, 20.0
    tracemalloc.start()
    gm = GlobalModel(chain(n))
    assert gm.n > pencil.DENSE_MAX
    f = gm.frequencies_hz(fmax)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert gm.count(0.0, fmax) == f.size > 100
    ax = _axial_closed_form(n, 10.0, 1e7)
    ax = ax[ax < 0.999 * fmax]
    assert ax.size >= 10
    # every closed-form axial frequency is one of the computed ones (round-off only)
    np.testing.assert_allclose(f[np.abs(f[None, :] / ax[:, None] - 1).argmin(1)], ax,
                               rtol=1e-10)
    assert peak < 100 * 2 ** 20      # the old dense assembly alone: 3 x 26 MB


@pytest.mark.parametrize("grounded", [True, False])
def test_sparse_band_equals_dense(monkeypatch, grounded):
    # the sparse path on a model small enough for the dense one
    s = chain(60, grounded=grounded)
    dense = GlobalModel(s)
    f_dense = dense.frequencies_hz(40.0)
    f_all = dense.frequencies_hz()
    monkeypatch.setattr(pencil, "DENSE_MAX", 50)
    sparse = GlobalModel(s)
    f_sparse = sparse.frequencies_hz(40.0)
    np.testing.assert_allclose(f_sparse, f_dense, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(f_dense, f_all[f_all <= 40.0], rtol=1e-10, atol=1e-12)
    assert sparse.count(0.0, 40.0) == np.count_nonzero(f_dense > 0)
    assert sparse.count(5.0, 40.0) == np.count_nonzero(f_dense > 5.0)
    low = sparse.lowest(12)
    np.testing.assert_allclose(low.frequencies_hz, f_all[:12], rtol=1e-10, atol=1e-12)
    if not grounded:
        assert np.all(f_sparse[:6] == 0.0) and f_sparse[6] > 0.0
    phi = low.modes_reduced
    np.testing.assert_allclose(phi.T @ sparse.M @ phi, np.eye(12), atol=1e-9)


def test_large_model_logs_progress(caplog):
    import logging
    with caplog.at_level(logging.INFO, logger=global_form.__name__):
        GlobalModel(chain(20), verbose=True).frequencies_hz(10.0)
    assert any("full DOFs" in r.message for r in caplog.records)
