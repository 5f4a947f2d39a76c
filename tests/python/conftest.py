"""Shared fixtures for the FMPy tests of HalfCarSuspension.fmu.

The FMU is taken from the environment variable HALFCAR_FMU (set by `cargo xtask test`), else
from target/fmu/HalfCarSuspension.fmu in the workspace. A missing FMU is a test FAILURE (not a
skip): run `cargo xtask fmu` first.
"""

from __future__ import annotations

import pathlib
import sys

import pytest

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import fmu_helpers  # noqa: E402
import reference  # noqa: E402

WORKSPACE = HERE.parent.parent


@pytest.fixture(scope="session")
def fmu_path() -> pathlib.Path:
    return fmu_helpers.fmu_file("HALFCAR_FMU", WORKSPACE / "target" / "fmu" / "HalfCarSuspension.fmu",
                                "cargo xtask fmu")


@pytest.fixture(scope="session")
def unzipped(fmu_path, tmp_path_factory) -> pathlib.Path:
    """The FMU extracted once per session; simulate_fmu accepts the directory (no re-extract)."""
    return fmu_helpers.extract(fmu_path, tmp_path_factory, "fmu")


@pytest.fixture(scope="session")
def model_description(unzipped):
    import fmpy
    return fmpy.read_model_description(str(unzipped))


@pytest.fixture(scope="session")
def vr(model_description):
    """name -> value reference."""
    return {v.name: v.valueReference for v in model_description.modelVariables}


@pytest.fixture(scope="session")
def ref():
    """reference.reference(mode, kmh, dt): solutions cached for the whole session."""
    return reference.reference


@pytest.fixture(scope="session")
def fmu_run(unzipped):
    """fmu_run(host, mode, kmh, stop_time=5.0, extra_start=None) -> fmpy result (cached)."""
    return lambda host, mode, kmh, **kw: fmu_helpers.run_fmu(unzipped, host, mode, kmh, **kw)


def pytest_terminal_summary(terminalreporter):
    if not fmu_helpers.FIGURES:
        return
    terminalreporter.section("HalfCarSuspension: FMU vs reference (measured)")
    for row in fmu_helpers.FIGURES:
        terminalreporter.write_line(row)
