"""Third-party checkers and the binary's exported symbols (DESIGN 5, 6)."""

import pathlib
import re
import shutil
import subprocess
import sys
import zipfile

import pytest

FMI2_FUNCTIONS = {
    # common (25)
    "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate",
    "fmi2FreeInstance", "fmi2SetupExperiment", "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset", "fmi2GetReal", "fmi2GetInteger",
    "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean",
    "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate",
    "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative",
    # model exchange (10)
    "fmi2EnterEventMode", "fmi2NewDiscreteStates", "fmi2EnterContinuousTimeMode",
    "fmi2CompletedIntegratorStep", "fmi2SetTime", "fmi2SetContinuousStates", "fmi2GetDerivatives",
    "fmi2GetEventIndicators", "fmi2GetContinuousStates", "fmi2GetNominalsOfContinuousStates",
    # co-simulation (9)
    "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives", "fmi2DoStep", "fmi2CancelStep",
    "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus", "fmi2GetBooleanStatus",
    "fmi2GetStringStatus",
}
assert len(FMI2_FUNCTIONS) == 44


def test_fmpy_validate_reports_no_problems(fmu_path):
    from fmpy.validation import validate_fmu
    problems = validate_fmu(str(fmu_path))
    assert problems == [], "\n".join(problems)


def _fmutool():
    exe = pathlib.Path(sys.executable).parent / "fmutool"
    if exe.is_file():
        return [str(exe)]
    found = shutil.which("fmutool")
    if found:
        return [found]
    pytest.fail("fmutool (fmu-manipulation-toolbox 2.0) not found next to the Python interpreter or on PATH")


def test_fmutool_check_no_errors_no_warnings(fmu_path):
    proc = subprocess.run(_fmutool() + ["-input", str(fmu_path), "-check"],
                          capture_output=True, text=True, timeout=120)
    out = re.sub(r"\x1b\[[0-9;]*m", "", proc.stdout + proc.stderr)  # strip colour codes
    assert proc.returncode == 0, out
    bad = [line for line in out.splitlines() if re.match(r"\s*(WARNING|ERROR|CRITICAL)\b", line)]
    assert bad == [], out


@pytest.fixture(scope="module")
def shared_object(unzipped):
    so = unzipped / "binaries" / "linux64" / "HalfCarSuspension.so"
    assert so.is_file(), "binaries/linux64/HalfCarSuspension.so missing from the FMU"
    return so


def test_exports_exactly_the_44_fmi2_functions(shared_object):
    out = subprocess.run(["nm", "-D", "--defined-only", str(shared_object)],
                         capture_output=True, text=True, check=True).stdout
    exported = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 3 and parts[2].startswith("fmi2"):
            exported[parts[2]] = parts[1]
    assert set(exported) == FMI2_FUNCTIONS, (
        f"missing: {sorted(FMI2_FUNCTIONS - set(exported))}, extra: {sorted(set(exported) - FMI2_FUNCTIONS)}")
    assert all(kind == "T" for kind in exported.values()), exported


def test_no_unresolved_dependencies(shared_object):
    out = subprocess.run(["ldd", str(shared_object)], capture_output=True, text=True).stdout
    assert "not found" not in out, out


def test_archive_layout(fmu_path):
    with zipfile.ZipFile(fmu_path) as z:
        names = z.namelist()
        assert all("\\" not in n for n in names), names
        for required in ("modelDescription.xml", "binaries/linux64/HalfCarSuspension.so",
                         "resources/bump_road.csv", "documentation/index.html"):
            assert required in names, f"{required} missing: {names}"
        for info in z.infolist():
            assert info.compress_type in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED), info
            if info.compress_type == zipfile.ZIP_STORED:
                assert not info.flag_bits & 0x08, f"data descriptor on stored entry {info.filename}"
        assert z.testzip() is None


def test_model_description_interface(model_description):
    md = model_description
    assert md.fmiVersion == "2.0"
    assert md.modelExchange.modelIdentifier == "HalfCarSuspension"
    assert md.coSimulation.modelIdentifier == "HalfCarSuspension"
    assert md.coSimulation.canHandleVariableCommunicationStepSize
    names = {v.name: v for v in md.modelVariables}
    # An Integer, not an Enumeration: libcosim ignores Enumeration variables, and every
    # parameter must be settable in every master. The names travel in the description.
    mode = names["damper_mode"]
    assert mode.type == "Integer" and mode.start == "3", mode
    assert (mode.min, mode.max) == ("1", "3"), (mode.min, mode.max)
    for item in ("1 = passive", "2 = semi_active", "3 = self_tuning"):
        assert item in mode.description, mode.description
    assert not md.typeDefinitions, "no Enumeration type is left"
    assert names["vehicle_speed"].causality == "input" and names["vehicle_speed"].unit == "m/s"
    assert names["road_table"].type == "String" and names["road_table"].start == "bump_road.csv"
    for out in ("body_heave_acceleration", "body_pitch_acceleration", "wheel_displacement_front",
                "wheel_displacement_rear", "suspension_deflection_front", "suspension_deflection_rear",
                "actuator_force_front", "actuator_force_rear", "rms_heave_acceleration"):
        assert names[out].causality == "output", out
    # 8 mechanical states + distance + comfort integrals (DESIGN 4)
    assert len(md.derivatives) >= 9
