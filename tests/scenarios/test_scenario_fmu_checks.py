"""The scenarios' FMU checks: a stale cached FMU is rebuilt, a given one refused, and an
FMU without a tunable a scenario sets is refused up front."""

import subprocess
import sys
import zipfile

import pytest

from scenarios.engine import (check_fmu_tunables, ensure_fmu, fmu_model_sha256,
                              model_file_sha256)


def _stale_copy(src, dst):
    """``src`` with its resources/ model file changed (a comment line appended)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename.startswith("resources/") and item.filename.endswith(".toml") \
                    and item.filename.count("/") == 1:
                data += b"\n# an older model\n"
            zout.writestr(item, data)
    return dst


def test_the_fmu_records_the_model_it_was_built_from(scenario_fmu):
    assert fmu_model_sha256(scenario_fmu) == model_file_sha256()


def test_a_stale_cached_fmu_is_rebuilt_and_a_given_one_refused(tmp_path, scenario_fmu):
    cached = _stale_copy(scenario_fmu, tmp_path / "UFCMT.fmu")
    assert fmu_model_sha256(cached) != model_file_sha256()
    with pytest.raises(ValueError, match="built from another model file"):
        ensure_fmu(cached)
    p = ensure_fmu(None, tmp_path)                 # the cache: rebuilt from the current model
    assert p == cached and fmu_model_sha256(p) == model_file_sha256()


@pytest.fixture(scope="module")
def fmu_without_pads(tmp_path_factory):
    from fmu_src.build import build_fmu
    from scenarios.engine import FMAX_HZ
    out = tmp_path_factory.mktemp("fmu30") / "UFCMT.fmu"
    return build_fmu(output=out, tunables=["30.k_z"], fmax_hz=FMAX_HZ, crosscheck=False).fmu


def test_an_fmu_without_a_needed_tunable_is_refused_up_front(tmp_path, fmu_without_pads):
    with pytest.raises(ValueError, match=r"hinge44.k_z \(44.k_z\)"):
        check_fmu_tunables(fmu_without_pads)
    check_fmu_tunables(fmu_without_pads, ("30.k_z",))
    # `scenario all` stops before the first scenario runs (it failed only at ambient)
    p = subprocess.run([sys.executable, "-m", "mstmm.cli", "scenario", "all", "--quick",
                        "--fmu", str(fmu_without_pads), "--out", str(tmp_path), "--json",
                        "--no-progress"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and "hinge44.k_z" in p.stderr and p.stdout == ""
    assert not list(tmp_path.glob("cutting_*"))
