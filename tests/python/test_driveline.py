"""Driveline.fmu (coupled/driveline, C, FMI 2.0 CS) against independent physics, through FMPy.

The FMU is taken from DRIVELINE_FMU (set by `cargo xtask test`), else target/coupled/
Driveline.fmu. A missing FMU is a FAILURE: run `cargo xtask driveline` first.

Expected values are computed here from the interface's equations (DRIVELINE_INTERFACE /
coupled/README.md): closed forms where they exist, otherwise scipy's solve_ivp on a model
written in this file. The FMU integrates with RK4 at internal_step = 1e-4 s, whose error on
these smooth phases is below 1e-10 m/s, so the tolerances are set by rounding and by the
reference integrator (rtol 1e-12), each stated where it is used.
"""

from __future__ import annotations

import math
import pathlib
import time

import numpy as np
import pytest

import fmpy
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Model, FMU2Slave
from scipy.integrate import solve_ivp

from fmu_helpers import FIGURES, extract, fmu_file, make_callbacks

WORKSPACE = pathlib.Path(__file__).resolve().parent.parent.parent
ERROR = 3  # fmi2Error
G = 9.81  # m/s2, the interface's gravity

# The interface's defaults (DRIVELINE_INTERFACE.md), written out independently of the XML.
M, M_SPRUNG, H_CG, R = 1880.0, 1700.0, 0.55, 0.3
T_ENGINE, GEAR, P_MAX, T_BRAKE = 250.0, 12.0, 100000.0, 6000.0
BRAKE_FRONT, MU, C_RR, CDA, RHO = 0.65, 1.0, 0.012, 0.7, 1.2
LOAD_F, LOAD_R = 7775.3, 10667.7

OUTPUTS = ("vehicle_speed", "pitch_moment", "longitudinal_acceleration", "distance",
           "tire_force_front", "tire_force_rear", "drive_torque", "brake_torque")
NO_RESISTANCE = {"rolling_resistance": 0.0, "drag_area": 0.0}


# ----------------------------------------------------------------------------- fixtures

@pytest.fixture(scope="module")
def driveline_path() -> pathlib.Path:
    return fmu_file("DRIVELINE_FMU", WORKSPACE / "target" / "coupled" / "Driveline.fmu",
                    "cargo xtask driveline")


@pytest.fixture(scope="module")
def unzipped(driveline_path, tmp_path_factory) -> pathlib.Path:
    return extract(driveline_path, tmp_path_factory, "driveline")


@pytest.fixture(scope="module")
def md(unzipped):
    return fmpy.read_model_description(str(unzipped))


@pytest.fixture(scope="module")
def vr(md):
    return {v.name: v.valueReference for v in md.modelVariables}


def _slave(unzipped, md, messages, logging=False, cls=FMU2Slave, guid=None):
    fmu = cls(guid=guid or md.guid, unzipDirectory=str(unzipped), modelIdentifier="Driveline",
              instanceName="driveline_test")
    try:
        fmu.instantiate(callbacks=make_callbacks(messages), loggingOn=logging)
    except Exception:
        fmu.freeLibrary()
        raise
    return fmu


_RUNS = {}


def run(unzipped, md, vr, params=None, loads=None, stop=10.0, dt=1e-3, logging=False):
    """A plain master loop: parameters and constant loads set, outputs sampled every dt.
    Returns (dict name -> array with "time", messages, wall seconds of the stepping loop)."""
    key = (tuple(sorted((params or {}).items())), loads, stop, dt, logging)
    if key in _RUNS:
        return _RUNS[key]
    messages = []
    fmu = _slave(unzipped, md, messages, logging)
    fmu.setupExperiment(startTime=0.0, stopTime=stop)
    fmu.enterInitializationMode()
    for name, value in (params or {}).items():
        fmu.setReal([vr[name]], [float(value)])
    if loads is not None:
        fmu.setReal([vr["tire_load_front"], vr["tire_load_rear"]], list(loads))
    fmu.exitInitializationMode()
    n = round(stop / dt)
    refs = [vr[o] for o in OUTPUTS]
    rows = np.empty((n + 1, len(OUTPUTS)))
    started = time.perf_counter()
    for k in range(n + 1):
        rows[k] = fmu.getReal(refs)
        if k < n:
            fmu.doStep(k * dt, dt)
    wall = time.perf_counter() - started
    fmu.terminate()
    fmu.freeInstance()
    result = {"time": np.arange(n + 1) * dt}
    result.update({name: rows[:, i] for i, name in enumerate(OUTPUTS)})
    _RUNS[key] = (result, messages, wall)
    return _RUNS[key]


# ----------------------------------------------------------------------------- the standard

def test_fmpy_validate_reports_no_problems(driveline_path):
    from fmpy.validation import validate_fmu
    problems = validate_fmu(str(driveline_path))
    assert problems == [], "\n".join(problems)


def test_fmpy_simulates_the_default_experiment(driveline_path, md):
    """A foreign master with only the XML's defaults: 10 s at 1 ms, the car stands still."""
    experiment = md.defaultExperiment
    assert (float(experiment.stopTime), float(experiment.stepSize)) == (10.0, 1e-3)
    result = fmpy.simulate_fmu(str(driveline_path), output=list(OUTPUTS))
    assert result["time"][-1] == pytest.approx(10.0, abs=1e-9)
    assert np.all(result["vehicle_speed"] == 0.0)


def test_declared_output_dependencies_match_finite_differences(unzipped, md, vr):
    """Each output changes with an input exactly when ModelStructure lists that input.
    State: braking at 20 m/s with loads low enough that both axles sit on the mu limit, so
    the limit (the only feedthrough) is active; a 1 N load change then moves a limited force
    by mu * 1 N, far above rounding (1e-12 N)."""
    declared = {u.variable.name: {d.name for d in (u.dependencies or [])} for u in md.outputs}
    assert set(declared) == set(OUTPUTS)
    inputs = ("tire_load_front", "tire_load_rear")
    messages = []
    fmu = _slave(unzipped, md, messages)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setReal([vr["initial_speed"], vr["brake_start_time"], vr["brake_level"]], [20.0, 0.0, 1.0])
    fmu.setReal([vr[i] for i in inputs], [2000.0, 3000.0])
    fmu.exitInitializationMode()
    fmu.doStep(0.0, 0.1)
    refs = [vr[o] for o in OUTPUTS]
    base = np.array(fmu.getReal(refs))
    for name in inputs:
        before = fmu.getReal([vr[name]])[0]
        fmu.setReal([vr[name]], [before + 1.0])
        changed = np.array(fmu.getReal(refs)) - base
        fmu.setReal([vr[name]], [before])
        for output, delta in zip(OUTPUTS, changed):
            depends = name in declared[output]
            assert (abs(delta) > 1e-9) == depends, \
                f"d {output} / d {name} = {delta}, declared {'dependent' if depends else 'independent'}"
    fmu.terminate()
    fmu.freeInstance()


# ----------------------------------------------------------------------------- physics

def test_constant_braking_gives_the_analytic_deceleration_and_stops_at_zero(unzipped, md, vr):
    # 19.73 m/s stops at 3.70924 s, inside a substep: the stop crossing is interpolated.
    v0, level = 19.73, 0.5
    decel = level * T_BRAKE / (R * M)  # 5.3191 m/s2; front demand 0.65*10000 N < mu*7775 N
    res, _, _ = run(unzipped, md, vr, dict(NO_RESISTANCE, initial_speed=v0, brake_start_time=0.0,
                                            brake_level=level))
    t, v, x = res["time"], res["vehicle_speed"], res["distance"]
    t_stop = v0 / decel
    braking = t < t_stop - 1e-3
    # Constant deceleration: RK4 is exact, so only rounding of ~4000 substeps remains.
    assert np.max(np.abs(v[braking] - (v0 - decel * t[braking]))) < 1e-9
    assert np.max(np.abs(res["longitudinal_acceleration"][braking] + decel)) < 1e-9
    assert np.max(np.abs(x[braking] - (v0 * t[braking] - 0.5 * decel * t[braking] ** 2))) < 1e-8
    # The brake forces split 65/35 and nothing is mu limited.
    assert np.allclose(res["tire_force_front"][braking], -BRAKE_FRONT * level * T_BRAKE / R, rtol=1e-12)
    assert np.allclose(res["tire_force_rear"][braking], -(1 - BRAKE_FRONT) * level * T_BRAKE / R, rtol=1e-12)
    # pitch_moment = sprung_mass * a * cg_height: negative (nose down) while braking.
    assert np.allclose(res["pitch_moment"][braking], -M_SPRUNG * decel * H_CG, rtol=1e-9)
    # Exactly 0 from the stop on, never negative; the stop lands where the closed form says.
    stopped = t > t_stop + 1e-3
    assert np.all(v >= 0.0)
    assert np.all(v[stopped] == 0.0)
    assert np.all(res["longitudinal_acceleration"][stopped] == 0.0)
    assert np.all(res["pitch_moment"][stopped] == 0.0)
    # The crossing is interpolated inside a substep: the stopping distance is exact.
    assert x[-1] == pytest.approx(v0 ** 2 / (2 * decel), abs=1e-9)
    FIGURES.append(f"driveline braking: a {res['longitudinal_acceleration'][1]:.12f} vs analytic "
                   f"{-decel:.12f} m/s2, stop distance error {x[-1] - v0 ** 2 / (2 * decel):.2e} m")


@pytest.mark.parametrize("mu", [1.0, 0.7])
def test_mu_limit_caps_braking_at_mu_times_the_tire_loads(unzipped, md, vr, mu):
    loads = (2000.0, 3000.0)  # full brake demands 13000 N front, 7000 N rear: both limited
    res, _, _ = run(unzipped, md, vr, dict(NO_RESISTANCE, initial_speed=20.0, brake_start_time=0.0,
                                            brake_level=1.0, friction_coefficient=mu), loads=loads)
    moving = res["vehicle_speed"] > 0.5
    decel = mu * sum(loads) / M
    assert np.max(np.abs(res["longitudinal_acceleration"][moving] + decel)) < 1e-12
    assert np.allclose(res["tire_force_front"][moving], -mu * loads[0], rtol=1e-12)
    assert np.allclose(res["tire_force_rear"][moving], -mu * loads[1], rtol=1e-12)
    # The brake torque output is the demand before the limit.
    assert np.allclose(res["brake_torque"][moving], T_BRAKE, rtol=1e-12)


def test_a_lifted_axle_transmits_no_force(unzipped, md, vr):
    """A negative tire load (the wheel off the ground) limits that axle's force to 0."""
    loads = (-500.0, 3000.0)
    res, _, _ = run(unzipped, md, vr, dict(NO_RESISTANCE, initial_speed=20.0, brake_start_time=0.0,
                                            brake_level=1.0), loads=loads, stop=1.0)
    assert np.all(res["tire_force_front"] == 0.0)
    assert np.allclose(res["longitudinal_acceleration"], -MU * loads[1] / M, rtol=1e-12)


def test_mu_limit_caps_the_driven_rear_axle_only(unzipped, md, vr):
    loads = (LOAD_F, 4000.0)  # full-throttle demand 10000 N on the rear, limited to 4000 N
    res, _, _ = run(unzipped, md, vr, dict(NO_RESISTANCE, throttle_level=1.0), loads=loads, stop=1.0)
    assert np.allclose(res["longitudinal_acceleration"][1:], MU * loads[1] / M, rtol=1e-12)
    assert np.all(res["tire_force_front"] == 0.0)


def _power_phase(t0, v0, t_end, c_rr=C_RR, cda=0.0):
    """m v' = P / v - c_rr m g - 1/2 rho CdA v^2 from (t0, v0): the reference above the corner."""
    def rhs(_, y):
        return [(P_MAX / y[0] - c_rr * M * G - 0.5 * RHO * cda * y[0] ** 2) / M, y[0]]
    return solve_ivp(rhs, (t0, t_end), [v0, 0.0], method="DOP853", rtol=1e-12, atol=1e-12,
                     dense_output=True)


def test_full_throttle_from_standstill_torque_then_power_limited(unzipped, md, vr):
    res, _, _ = run(unzipped, md, vr, dict(throttle_level=1.0, drag_area=0.0))
    t, v = res["time"], res["vehicle_speed"]
    a_torque = T_ENGINE * GEAR / (R * M) - C_RR * G  # 5.2016 m/s2; 10000 N < mu * 10667.7 N
    v_corner = P_MAX * R / (GEAR * T_ENGINE)  # 10 m/s, where T*omega reaches P_MAX
    t_corner = v_corner / a_torque
    below = t < t_corner - 1e-3
    assert np.max(np.abs(v[below] - a_torque * t[below])) < 1e-9  # constant a: RK4 exact
    assert np.allclose(res["longitudinal_acceleration"][below], a_torque, rtol=1e-12)
    assert np.allclose(res["pitch_moment"][below], M_SPRUNG * a_torque * H_CG, rtol=1e-12)
    above = t > t_corner + 1e-3
    # The power limit: tire force times speed is the engine power (no driveline losses).
    power = res["tire_force_rear"][above] * v[above]
    assert np.max(np.abs(power / P_MAX - 1.0)) < 1e-12
    assert np.max(np.abs(res["drive_torque"][above] * v[above] / R / P_MAX - 1.0)) < 1e-12
    # And the speed follows m v' = P/v - c_rr m g. The kink at the corner falls inside one
    # substep, where RK4 is only 2nd order: about a' jump * h^2 = 2.8 m/s3 * 1e-8 s2 < 1e-7 m/s.
    ref = _power_phase(t_corner, v_corner, t[-1])
    error = np.max(np.abs(v[above] - ref.sol(t[above])[0]))
    assert error < 1e-7
    FIGURES.append(f"driveline full throttle: corner at {t_corner:.4f} s, speed error above "
                   f"it vs solve_ivp {error:.2e} m/s")


@pytest.mark.parametrize("v0,comes_to_rest", [(30.0, False), (0.8, True)],
                         ids=["coast_10s", "coast_to_rest"])
def test_coasting_matches_solve_ivp_and_comes_to_rest(unzipped, md, vr, v0, comes_to_rest):
    """m v' = -c_rr m g - 1/2 rho CdA v^2 until v = 0, then the car stays at rest."""
    res, _, _ = run(unzipped, md, vr, dict(initial_speed=v0))

    def rhs(_, y):
        return [-C_RR * G - 0.5 * RHO * CDA * y[0] ** 2 / M, y[0]]

    def stop(_, y):
        return y[0]
    stop.terminal = True
    ref = solve_ivp(rhs, (0.0, 10.0), [v0, 0.0], method="DOP853", rtol=1e-12, atol=1e-12,
                    dense_output=True, events=stop)
    t, v, x = res["time"], res["vehicle_speed"], res["distance"]
    assert bool(ref.t_events[0].size) == comes_to_rest
    t_rest = ref.t_events[0][0] if comes_to_rest else math.inf
    moving = t < t_rest - 1e-3
    # RK4 at 1e-4 s on this smooth right-hand side: error ~1e-14 m/s; solve_ivp 1e-12 relative.
    assert np.max(np.abs(v[moving] - ref.sol(t[moving])[0])) < 1e-9
    assert np.max(np.abs(x[moving] - ref.sol(t[moving])[1])) < 1e-8
    assert np.all(v >= 0.0)
    if comes_to_rest:
        # Static rolling resistance holds the car: no creep, the distance stays put.
        at_rest = t > t_rest + 1e-3
        assert np.all(v[at_rest] == 0.0)
        assert np.all(res["longitudinal_acceleration"][at_rest] == 0.0)
        assert np.all(x[at_rest] == x[-1])
        # The stop inside a substep is found by linear interpolation of v: exact to h^2 |a'|.
        assert x[-1] == pytest.approx(ref.y_events[0][0][1], abs=1e-8)


# ----------------------------------------------------------------------------- the schedule

SCHEDULE = dict(initial_speed=20.0, hold_until=1.0, throttle_start_time=1.5, throttle_level=0.3,
                brake_start_time=2.5, brake_level=0.4, brake_release_speed=12.0)


def _schedule_reference(p, t_end):
    """The interface's schedule, integrated phase by phase with solve_ivp (release as an
    event). Returns (t, v) samplers and the release time."""
    def drive_force(v, level):
        torque = level * T_ENGINE
        omega = GEAR * v / R
        if torque * omega > P_MAX:
            torque = P_MAX / omega
        return GEAR * torque / R

    def resistance(v):
        return C_RR * M * G + 0.5 * RHO * CDA * v * v

    def phase(force):
        return lambda _, y: [(force(y[0]) - resistance(y[0])) / M, y[0]]

    brake = p["brake_level"] * T_BRAKE / R  # both axles below mu * load at these levels
    pieces = [(0.0, p["hold_until"], lambda v: resistance(v)),
              (p["hold_until"], p["throttle_start_time"], lambda v: 0.0),
              (p["throttle_start_time"], p["brake_start_time"], lambda v: drive_force(v, p["throttle_level"])),
              (p["brake_start_time"], None, lambda v: -brake)]
    y = [p["initial_speed"], 0.0]
    sols = []
    for t0, t1, force in pieces:
        if t1 is None:
            def released(_, yy):
                return yy[0] - p["brake_release_speed"]
            released.terminal = True
            sol = solve_ivp(phase(force), (t0, t_end), y, method="DOP853", rtol=1e-12, atol=1e-12,
                            dense_output=True, events=released)
            t_release = sol.t_events[0][0]
            sols.append((t0, t_release, sol))
            y = [p["brake_release_speed"], sol.y_events[0][0][1]]
            sol = solve_ivp(phase(lambda v: drive_force(v, p["throttle_level"])), (t_release, t_end),
                            y, method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)
            sols.append((t_release, t_end, sol))
        else:
            sol = solve_ivp(phase(force), (t0, t1), y, method="DOP853", rtol=1e-12, atol=1e-12,
                            dense_output=True)
            sols.append((t0, t1, sol))
            y = list(sol.y[:, -1])

    def speed(t):
        out = np.empty_like(t)
        for t0, t1, sol in sols:
            inside = (t >= t0) & (t <= t1)
            out[inside] = sol.sol(t[inside])[0]
        return out
    return speed, t_release


def test_schedule_hold_coast_throttle_brake_release_latch(unzipped, md, vr):
    res, messages, wall = run(unzipped, md, vr, SCHEDULE, logging=True)
    t, v = res["time"], res["vehicle_speed"]
    speed, t_release = _schedule_reference(SCHEDULE, 10.0)
    # Hold: drive torque balances the resistances, so v stays at the initial speed.
    hold = t < 1.0
    assert np.max(np.abs(v[hold] - 20.0)) < 1e-9
    assert np.allclose(res["drive_torque"][hold], R * (C_RR * M * G + 0.5 * RHO * CDA * 400.0), rtol=1e-12)
    # Every phase against the piecewise reference; the schedule switches land on substep
    # boundaries and the release crossing is interpolated, so the error stays at the
    # reference integrator's level (1e-12 relative) plus 1e-10 for the power-corner kink.
    error = np.max(np.abs(v - speed(t)))
    assert error < 1e-7
    # Braking only between brake_start_time and the release, then never again (latched),
    # although v later rises above the release speed again.
    braking = res["brake_torque"] > 0.0
    assert np.all(t[braking] >= 2.5) and np.all(t[braking] < t_release + 1e-3)
    assert t[braking][-1] == pytest.approx(t_release, abs=1e-3)
    after = t > t_release + 1e-3
    assert np.all(res["brake_torque"][after] == 0.0)
    assert v[-1] > SCHEDULE["brake_release_speed"] + 1.0
    # The driver mode changes are logged (category logEvents) at their times.
    events = [m[2] for m in messages if m[1] == "logEvents" and "driver mode change" in m[2]]
    assert [e.split("(")[1].split(")")[0] for e in events] == \
        ["hold -> coast", "coast -> throttle", "throttle -> brake", "brake -> throttle"], events
    logged_release = float(events[-1].split("t = ")[1].split(" s")[0])
    assert logged_release == pytest.approx(t_release, abs=1e-6)
    FIGURES.append(f"driveline schedule: speed error vs piecewise solve_ivp {error:.2e} m/s, "
                   f"release at {logged_release:.6f} s (reference {t_release:.6f} s), "
                   f"wall time of the 10 s run at 1 ms through FMPy {wall:.3f} s")


def test_results_do_not_depend_on_the_communication_step(unzipped, md, vr):
    """Constant inputs: 1 ms and 10 ms communication steps give the same trajectory, since the
    internal substeps, schedule switches and release crossing do not depend on it."""
    fine, _, _ = run(unzipped, md, vr, SCHEDULE, dt=1e-3)
    coarse, _, _ = run(unzipped, md, vr, SCHEDULE, dt=1e-2)
    for name in ("vehicle_speed", "distance", "longitudinal_acceleration", "pitch_moment"):
        a, b = fine[name][::10], coarse[name]
        dev = np.max(np.abs(a - b))
        # Rounding of differently grouped substeps only: 1e-9 of the signal's scale.
        assert dev <= 1e-9 * max(1.0, np.max(np.abs(a))), f"{name}: 1 ms vs 10 ms differ by {dev}"


# ----------------------------------------------------------------------------- bad input

def _refused(call, messages, *words):
    before = len(messages)
    with pytest.raises(FMICallException):
        call()
    logged = [m for m in messages[before:] if m[0] >= ERROR]
    assert logged, "fmi2Error returned without a log line"
    text = " ".join(m[2] for m in logged)
    for word in words:
        assert word in text, text
    assert all(m[1] == "logStatusError" for m in logged)


@pytest.mark.parametrize("name,value,word", [
    ("vehicle_mass", float("nan"), "vehicle_mass"),
    ("vehicle_mass", -1880.0, "vehicle_mass"),
    ("internal_step", 0.0, "internal_step"),
    ("brake_level", 1.5, "brake_level"),
    ("hold_until", float("inf"), "hold_until"),
])
def test_bad_parameter_is_refused_and_the_instance_still_works(unzipped, md, vr, name, value, word):
    messages = []
    fmu = _slave(unzipped, md, messages)
    fmu.setupExperiment(startTime=0.0)
    _refused(lambda: fmu.setReal([vr[name]], [value]), messages, word, "refused")
    # Refused means unchanged: the run proceeds with the default.
    fmu.enterInitializationMode()
    assert fmu.getReal([vr[name]])[0] == _start({v.name: v for v in md.modelVariables}[name])
    fmu.exitInitializationMode()
    fmu.doStep(0.0, 1e-3)
    fmu.terminate()
    fmu.freeInstance()


def _start(var):
    return float(var.start)


def test_every_declared_range_is_enforced(unzipped, md, vr):
    """min and max in modelDescription.xml are what the C code accepts, bound included."""
    messages = []
    fmu = _slave(unzipped, md, messages)
    checked = 0
    for var in md.modelVariables:
        if var.causality != "parameter":
            continue
        for bound, outside in ((var.min, -1), (var.max, +1)):
            if bound is None:
                continue
            b = float(bound)
            fmu.setReal([var.valueReference], [b])
            step = max(abs(b), 1.0) * 1e-9
            _refused(lambda: fmu.setReal([var.valueReference], [b + outside * step]), messages,
                     var.name)
            fmu.setReal([var.valueReference], [_start(var)])
            checked += 1
    assert checked >= 20
    fmu.freeInstance()


def test_unknown_value_reference_is_refused(unzipped, md, vr):
    messages = []
    fmu = _slave(unzipped, md, messages)
    _refused(lambda: fmu.setReal([999], [1.0]), messages, "999")
    fmu.enterInitializationMode()
    _refused(lambda: fmu.getReal([999]), messages, "999")
    _refused(lambda: fmu.getInteger([1]), messages, "unknown value reference 1")
    fmu.freeInstance()


def test_calls_in_the_wrong_state_are_refused(unzipped, md, vr):
    messages = []
    fmu = _slave(unzipped, md, messages)
    _refused(lambda: fmu.doStep(0.0, 1e-3), messages, "fmi2DoStep", "instantiated")
    _refused(lambda: fmu.getReal([vr["vehicle_speed"]]), messages, "fmi2GetReal")
    fmu.setupExperiment(startTime=0.0, stopTime=0.01)
    fmu.enterInitializationMode()
    _refused(lambda: fmu.doStep(0.0, 1e-3), messages, "initialization mode")
    fmu.exitInitializationMode()
    # A fixed parameter after initialisation, an output, a NaN input, a step past the stop
    # time, a communication point that is not the FMU's time: each refused, nothing changed.
    _refused(lambda: fmu.setReal([vr["vehicle_mass"]], [1500.0]), messages, "fixed parameter")
    _refused(lambda: fmu.setReal([vr["vehicle_speed"]], [3.0]), messages, "output")
    _refused(lambda: fmu.setReal([vr["tire_load_front"]], [float("nan")]), messages, "finite")
    _refused(lambda: fmu.doStep(0.0, 0.02), messages, "stop time")
    _refused(lambda: fmu.doStep(0.5, 1e-3), messages, "communication point")
    _refused(lambda: fmu.doStep(0.0, 0.0), messages, "step > 0")
    fmu.doStep(0.0, 0.01)
    assert fmu.getReal([vr["vehicle_mass"]])[0] == M
    fmu.terminate()
    _refused(lambda: fmu.doStep(0.01, 1e-3), messages, "terminated")
    fmu.freeInstance()


def test_sprung_mass_above_vehicle_mass_fails_initialisation(unzipped, md, vr):
    messages = []
    fmu = _slave(unzipped, md, messages)
    fmu.enterInitializationMode()
    fmu.setReal([vr["sprung_mass"]], [2000.0])
    _refused(fmu.exitInitializationMode, messages, "sprung_mass")
    fmu.freeInstance()


def test_wrong_guid_and_model_exchange_fail_instantiate(unzipped, md):
    for cls, guid, word in ((FMU2Slave, "{00000000-0000-0000-0000-000000000000}", "GUID"),
                            (FMU2Model, None, "Co-Simulation only")):
        messages = []
        with pytest.raises(Exception, match="Failed to instantiate"):
            _slave(unzipped, md, messages, cls=cls, guid=guid)
        assert any(word in m[2] for m in messages if m[0] >= ERROR), messages


def test_unsupported_functions_log_and_return_error(unzipped, md, vr):
    messages = []
    fmu = _slave(unzipped, md, messages)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    _refused(fmu.getFMUstate, messages, "fmi2GetFMUstate", "not supported")
    _refused(lambda: fmu.setRealInputDerivatives([vr["tire_load_front"]], [1], [0.0]), messages,
             "canInterpolateInputs")
    fmu.terminate()
    fmu.freeInstance()
