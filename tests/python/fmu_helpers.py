"""Helpers shared by the FMPy tests (imported by conftest.py and the test modules)."""

from __future__ import annotations

import reference

# ----------------------------------------------------------------------------- FMU files

def fmu_file(env_var, default, build_command):
    """The .fmu named by $env_var, else `default`. Missing is a test FAILURE, not a skip."""
    import os
    import pathlib
    import pytest
    env = os.environ.get(env_var)
    path = pathlib.Path(env) if env else default
    if not path.is_file():
        pytest.fail(f"FMU not found at {path}: run `{build_command}` first "
                    f"(or set {env_var} to the .fmu to test)", pytrace=False)
    return path


def extract(fmu_path, tmp_path_factory, name):
    """The FMU extracted into a fresh temporary directory (fmpy accepts the directory)."""
    import fmpy
    target = tmp_path_factory.mktemp(name)
    fmpy.extract(str(fmu_path), str(target))
    return target


# ----------------------------------------------------------------------------- FMU runs

SPEEDS_KMH = (20, 40, 80)
MODES = {"passive": reference.PASSIVE, "self_tuning": reference.SELF_TUNING}

COMPARED = (
    "body_heave_acceleration", "body_pitch_acceleration",
    "wheel_displacement_front", "wheel_displacement_rear",
    "suspension_deflection_front", "suspension_deflection_rear",
)
RECORDED = COMPARED + (
    "actuator_force_front", "actuator_force_rear", "road_height_front", "road_height_rear",
    "distance_travelled", "rms_heave_acceleration", "body_heave", "body_pitch",
    "body_heave_velocity", "body_pitch_rate", "wheel_velocity_front", "wheel_velocity_rear",
    "equivalent_damping_front", "equivalent_damping_rear", "tire_force_front", "tire_force_rear",
    "tire_load_front", "tire_load_rear", "tire_deflection_front", "tire_deflection_rear",
)

# host name -> (simulate_fmu keyword arguments, sampling interval of the result)
HOSTS = {
    "cs_1ms": (dict(fmi_type="CoSimulation", output_interval=1e-3), 1e-3),
    "cs_0.1ms": (dict(fmi_type="CoSimulation", output_interval=1e-4), 1e-4),
    "cs_10ms": (dict(fmi_type="CoSimulation", output_interval=1e-2), 1e-2),
    "me_cvode": (dict(fmi_type="ModelExchange", solver="CVode", relative_tolerance=1e-8,
                      output_interval=1e-3, record_events=False), 1e-3),
}

_RUNS = {}


def run_fmu(unzipped, host, mode, kmh, stop_time=5.0, extra_start=None):
    """simulate_fmu with the damper mode and constant speed set as start values; cached."""
    import fmpy
    key = (host, mode, kmh, stop_time, tuple(sorted((extra_start or {}).items())))
    if key not in _RUNS:
        kwargs, _ = HOSTS[host]
        start = {"damper_mode": mode, "vehicle_speed": kmh / 3.6}
        start.update(extra_start or {})
        _RUNS[key] = fmpy.simulate_fmu(str(unzipped), start_time=0.0, stop_time=stop_time,
                                       start_values=start, output=list(RECORDED), **kwargs)
    return _RUNS[key]


# ----------------------------------------------------------------------------- figures

FIGURES = []  # rows appended by the tests, printed in the terminal summary


# ----------------------------------------------------------------------------- low-level helpers

# fmpy's native logger proxy (fmpy.logging.addLoggerProxy, which formats the variadic message)
# keeps ONE process-wide pointer to the Python logger it forwards to, and fmpy's own default
# callbacks go through it too. A logger that is garbage-collected after a test would leave that
# pointer dangling and crash a later simulate_fmu. So: one logger, registered once, kept alive
# for the whole process, dispatching to the list that the current test installed.
_SINK = [None]
_CALLBACKS = []


def _dispatch(env, instance, status, category, message):
    row = (int(status), (category or b"").decode(errors="replace"), (message or b"").decode(errors="replace"))
    if _SINK[0] is not None:
        _SINK[0].append(row)


def make_callbacks(messages):
    """fmi2CallbackFunctions whose logger appends (status, category, message) to `messages`."""
    _SINK[0] = messages
    if not _CALLBACKS:
        from ctypes import byref
        from fmpy.fmi2 import (fmi2CallbackFunctions, fmi2CallbackLoggerTYPE,
                               fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE)
        from fmpy import calloc, free
        from fmpy.logging import addLoggerProxy
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(_dispatch)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        keep = (cb, cb.logger)
        addLoggerProxy(byref(cb))
        _CALLBACKS.append(keep)
    return _CALLBACKS[0][0]
