"""Shared fixtures of the scenario tests: one UFCMT FMU per session, built the way the
README builds it (``ufcmt fmu build --tunable 30.k_z --tunable 44.k_z``) into a temporary folder, so the
scenarios are checked against the current FMU source, never a stale ``dist/``."""

import pytest


@pytest.fixture(scope="session")
def scenario_fmu(tmp_path_factory):
    """Path of the freshly built FMU (hinge30.k_z, hinge44.k_z tunable, modes <= 2000 Hz)."""
    from fmu_src.build import build_fmu
    from scenarios.engine import FMAX_HZ, TUNABLES
    out = tmp_path_factory.mktemp("scenario_fmu") / "UFCMT.fmu"
    return build_fmu(output=out, tunables=list(TUNABLES), fmax_hz=FMAX_HZ, crosscheck=False).fmu
