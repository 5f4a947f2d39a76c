"""Co-Simulation accuracy at communication steps 0.1, 1, 10 and 50 ms in every damper mode.

Issue 8 item 3 and DESIGN §7: against the independent reference (reference.py), peaks and RMS
within 0.01 % at every communication step, and the result at a communication point must not
depend on the step size (to 1e-12 relative). Scenario: the paper's bump at 40 km/h over the
default experiment (5 s), every parameter at its default.

How the comparison avoids judging the sampling instead of the stepper: the peak of a signal
sampled every 50 ms is not the peak of the same signal sampled every 0.1 ms. So the reference
is evaluated (dense output of solve_ivp) at exactly the FMU's communication points, and the
peak and RMS of the FMU's samples are compared with those of the reference's samples at the
same instants. The FMU's own running integrals (rms_heave_acceleration,
weighted_rms_heave_acceleration, vibration_dose_value) do not depend on sampling and are
compared at 5 s with the reference's exact integrals (integrated as states).

Tolerance (DESIGN §7, 0.01 %): 1e-4 of the signal's peak for the error at each instant, 1e-4
relative for peaks, RMS values and the three integrals. The reference's own error is far
below that: it integrates with DOP853 at rtol 1e-10 / atol 1e-13, restarting at every road
kink and force-law switch, and `test_reference_self_converged` checks inside this file that a
run at 100x looser tolerances (1e-8 / 1e-11) differs from it by at most 1e-6 of each peak;
DOP853's error is proportional to its tolerance, so the 1e-10 run is within ~1e-8 of the
truth, 1/10,000 of the budget. Its remaining modelling difference to the FMU (analytic sine
road in the dynamics vs the 1 mm table, see reference.py) is at most 3.4e-7 m, 3.4e-6 of the bump height.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

import reference as r
from fmu_helpers import FIGURES

STEPS = (1e-4, 1e-3, 1e-2, 5e-2)  # s, communication steps
MODES = {"passive": r.PASSIVE, "semi_active": r.SEMI_ACTIVE, "self_tuning": r.SELF_TUNING}
SPEED = 40 / 3.6  # m/s
STOP = 5.0  # s, the default experiment

# The paper's figures (README: wheel displacements, body acceleration and displacement) and
# the others the demo plots: pitch acceleration, suspension travel, tire force and load.
SIGNALS = (
    "body_heave", "body_heave_acceleration", "body_pitch_acceleration",
    "wheel_displacement_front", "wheel_displacement_rear",
    "suspension_deflection_front", "suspension_deflection_rear",
    "tire_force_front", "tire_force_rear", "tire_load_front", "tire_load_rear",
)
ACTUATOR = ("actuator_force_front", "actuator_force_rear")
INTEGRALS = ("rms_heave_acceleration", "weighted_rms_heave_acceleration", "vibration_dose_value")

TOLERANCE = 1e-4  # DESIGN §7: 0.01 %
REFERENCE_TOLERANCES = ((1e-10, 1e-13), (1e-8, 1e-11))  # (rtol, atol): used, and the check
REFERENCE_CONVERGED = 1e-6  # of each peak: 1 % of TOLERANCE

# Step-size independence: every 50 ms (the coarsest step), relative to each signal's peak.
INDEPENDENCE = 1e-12


def signals(mode):
    return SIGNALS + (ACTUATOR if mode != "passive" else ())


# Semi-active failed the pointwise bound while its RK4 fallback (a damper switch inside a
# step) ran its fixed 0.1 ms grid over the instant a wheel reaches the bump edge (road slope
# 0 -> 0.52, so dzr jumps by 5.8 m/s): the substep ending there took its last stage with the
# bump's slope, the wheel gained 1/6 h ct dzr / mu = 1.2e-4 m/s too early, and the damper
# turned it into c*v = 0.6 N, 2-3e-4 of the actuator peak. The fallback's substeps now stop
# at every kink of the wheels (Plant::kink_cuts), so every mode meets the bound at every step.
def _cases():
    return [pytest.param(mode, step, id=f"{mode}-{step * 1e3:g}ms") for mode in MODES for step in STEPS]


# ----------------------------------------------------------------------------- runs

@functools.lru_cache(maxsize=None)
def reference_trajectory(mode, tolerances=REFERENCE_TOLERANCES[0]):
    sim = r.Simulator(MODES[mode], SPEED, comfort=True)
    sim.RTOL, sim.ATOL = tolerances
    return sim.integrate(STOP)


@functools.lru_cache(maxsize=None)
def reference_peaks(mode):
    """Each signal's peak over the 0.1 ms grid: the scale of the pointwise errors."""
    out, _ = reference_trajectory(mode).sample(np.linspace(0.0, STOP, int(round(STOP / 1e-4)) + 1))
    return {name: float(np.max(np.abs(values))) for name, values in out.items()}


def recorded_names(model_description):
    """Every output and every continuous state (the variables the derivatives belong to)."""
    outputs = [u.variable.name for u in model_description.outputs]
    states = [u.variable.derivative.name for u in model_description.derivatives]
    return tuple(dict.fromkeys(outputs + states))


_FMU_RUNS = {}


def fmu_cs(unzipped, model_description, mode, step):
    """CS run of the default experiment with communication step `step`, cached."""
    import fmpy
    key = (mode, step)
    if key not in _FMU_RUNS:
        _FMU_RUNS[key] = fmpy.simulate_fmu(
            str(unzipped), fmi_type="CoSimulation", start_time=0.0, stop_time=STOP,
            output_interval=step, start_values={"damper_mode": MODES[mode], "vehicle_speed": SPEED},
            output=list(recorded_names(model_description)))
    return _FMU_RUNS[key]


def matched_reference(fmu_values, out, other, name):
    """The reference at the FMU's instants. Where the road slope jumps at that very instant
    (a table knot or bump edge, for outputs with ct*dzr in them) both one-sided values are the
    output's value: take the one nearer the FMU's."""
    ref = out[name]
    if name in other:
        ref = np.where(np.abs(fmu_values - other[name]) < np.abs(fmu_values - ref), other[name], ref)
    return ref


def rms(values):
    return float(np.sqrt(np.mean(values ** 2)))


# ----------------------------------------------------------------------------- the reference

@pytest.mark.parametrize("mode", list(MODES))
def test_reference_self_converged(mode):
    """The reference at 1e-10 vs 1e-8: at most 1e-6 of each peak apart on the 0.1 ms grid, and
    1e-6 relative on the integrals (so its own error is negligible against 1e-4)."""
    t = np.linspace(0.0, STOP, int(round(STOP / 1e-4)) + 1)
    fine, loose = (reference_trajectory(mode, tol) for tol in REFERENCE_TOLERANCES)
    (out_f, other_f), (out_l, other_l) = fine.sample(t), loose.sample(t)
    peaks = reference_peaks(mode)
    worst = {}
    for name in signals(mode):
        dev = np.max(np.abs(out_f[name] - out_l[name])) / peaks[name]
        if name in other_f:
            dev = max(dev, np.max(np.abs(other_f[name] - other_l[name])) / peaks[name])
        worst[name] = float(dev)
    for name, value in fine.final_comfort().items():
        worst[name] = abs(value - loose.final_comfort()[name]) / value
    FIGURES.append(f"reference {mode:11s} rtol 1e-10 vs 1e-8: max dev {max(worst.values()):.1e} "
                   f"({max(worst, key=worst.get)}); {fine.switches} force-law switches located")
    bad = {k: v for k, v in worst.items() if v > REFERENCE_CONVERGED}
    assert not bad, bad


# ----------------------------------------------------------------------------- FMU vs reference

@pytest.mark.parametrize("mode, step", _cases())
def test_signals_match_reference_at_every_communication_point(unzipped, model_description, mode, step):
    """|FMU - reference| at each communication point <= 1e-4 of the signal's peak."""
    res = fmu_cs(unzipped, model_description, mode, step)
    t = res["time"]
    assert t[-1] == pytest.approx(STOP, abs=1e-9) and t.size == int(round(STOP / step)) + 1
    out, other = reference_trajectory(mode).sample(t)
    peaks = reference_peaks(mode)
    worst = {}
    for name in signals(mode):
        y = res[name]
        assert np.all(np.isfinite(y)), name
        err = np.abs(y - matched_reference(y, out, other, name)) / peaks[name]
        worst[name] = (float(err.max()), float(t[err.argmax()]))
    name, (dev, at) = max(worst.items(), key=lambda kv: kv[1][0])
    FIGURES.append(f"pointwise {mode:11s} {step * 1e3:4g} ms: max |dev|/peak {dev:.1e} ({name} at {at:.4f} s)")
    bad = {k: f"{v:.2e} at {at_:.4f} s" for k, (v, at_) in worst.items() if v > TOLERANCE}
    assert not bad, bad


@pytest.mark.parametrize("mode, step", _cases())
def test_peaks_and_rms_match_reference(unzipped, model_description, mode, step):
    """Peak and RMS of the FMU's samples vs the reference's at the same instants: 1e-4."""
    res = fmu_cs(unzipped, model_description, mode, step)
    out, other = reference_trajectory(mode).sample(res["time"])
    devs = {}
    for name in signals(mode):
        y = res[name]
        ref = matched_reference(y, out, other, name)
        peak_ref = float(np.max(np.abs(ref)))
        devs[f"peak {name}"] = abs(float(np.max(np.abs(y))) - peak_ref) / peak_ref
        devs[f"rms {name}"] = abs(rms(y) - rms(ref)) / rms(ref)
    worst = max(devs, key=devs.get)
    FIGURES.append(f"peak/rms  {mode:11s} {step * 1e3:4g} ms: max dev {devs[worst]:.1e} ({worst})")
    bad = {k: f"{v:.2e}" for k, v in devs.items() if v > TOLERANCE}
    assert not bad, bad


@pytest.mark.parametrize("mode, step", _cases())
def test_comfort_integrals_match_reference(unzipped, model_description, mode, step):
    """The FMU's running RMS, Wk-weighted RMS and VDV at 5 s vs the reference's exact integrals."""
    res = fmu_cs(unzipped, model_description, mode, step)
    exact = reference_trajectory(mode).final_comfort()
    devs = {name: abs(float(res[name][-1]) - exact[name]) / exact[name] for name in INTEGRALS}
    FIGURES.append(f"integrals {mode:11s} {step * 1e3:4g} ms: "
                   + " ".join(f"{k}={v:.1e}" for k, v in devs.items()))
    bad = {k: f"{v:.2e}" for k, v in devs.items() if v > TOLERANCE}
    assert not bad, bad


# ----------------------------------------------------------------------------- step-size independence

# Every Co-Simulation step is exact (matrix exponentials, split where a wheel or a preview
# window meets a kink of the road table, the preview feed-forward carried as a state) except
# where the force law switches inside the step: the actuator reaching its limit (self-tuning,
# 20 ms at the bump's far edge at the default 2500 N) or a semi-active region change. Such a
# step takes RK4 substeps of 0.1 ms that stop at the road's kinks and at each switch (located
# to 1e-13 of a substep), so the runs differ by RK4's own error on the stretches it covers,
# which depend on h: its local error on the fastest mode it meets (the Wk filter's 100 Hz
# poles, |lambda| = 628 1/s) is (h|lambda|)^5/5! = 8e-9 relative per substep, and 1e-7 of a
# peak bounds the runs (measured 8.9e-9 semi_active, 3.6e-9 self_tuning, in a Wk state; 1.4e-8
# semi_active at ce16d8e; 9e-5 and 3e-5 while the switches were not located). Where a
# semi-active corner is off a demand past the actuator's limit the steps stay exact (its
# region is held by c*|v| instead); while only the 0.1-10 ms steps were, the 50 ms step over
# the bump still being RK4's, the runs differed by that RK4's own error there, 1.2e-7 of Wk
# state 4 at 0.15 s. That is issue 8 item 3's exception ("except where saturation switches
# lie inside a step"). Passive has no switch: its runs agree to
# rounding, and to the item's 1e-12 of each peak, because the exact step keeps e^{Fh} - I
# (not e^{Fh}, whose rounding recurs identically in every step and added up to 3e-12 over
# 50,000 steps of 0.1 ms) and sums the travelled distance with its rounding carried.
INDEPENDENCE_WITH_SWITCHES = 1e-7
EXACT_MODES = {"passive"}


def _independence(unzipped, model_description, mode):
    """Worst deviation across the steps 0.1, 1, 10 and 50 ms of every output and state at the
    common communication points (every 50 ms), relative to its peak: (dev, name, step, time)."""
    runs = {step: fmu_cs(unzipped, model_description, mode, step) for step in STEPS}
    base = runs[STEPS[0]]
    stride = {step: int(round(STEPS[-1] / step)) for step in STEPS}
    common = {step: runs[step][::stride[step]] for step in STEPS}
    worst = (0.0, "", 0.0, 0.0)
    for name in recorded_names(model_description):
        scale = float(np.max(np.abs(base[name])))
        for step in STEPS[1:]:
            diff = np.abs(common[step][name] - common[STEPS[0]][name])
            if scale == 0.0:
                assert np.all(diff == 0.0), (name, step)
                continue
            dev = float(diff.max()) / scale
            if dev > worst[0]:
                worst = (dev, name, step, float(common[step]["time"][diff.argmax()]))
    dev, name, step, at = worst
    FIGURES.append(f"step independence {mode:11s}: max |dev|/peak {dev:.1e} ({name}, {step * 1e3:g} ms "
                   f"vs 0.1 ms at {at:.2f} s)")
    return worst


@pytest.mark.parametrize("mode", sorted(set(MODES) - EXACT_MODES))
def test_result_does_not_depend_on_the_communication_step(unzipped, model_description, mode):
    """Every output and state at the common communication points agrees across the steps 0.1, 1,
    10 and 50 ms to RK4's error where exact steps and the RK4 substeps of steps with a force-law
    switch (the actuator limit, the semi-active regions) mix."""
    worst = _independence(unzipped, model_description, mode)
    assert worst[0] <= INDEPENDENCE_WITH_SWITCHES, worst


@pytest.mark.parametrize("mode", sorted(EXACT_MODES))
def test_result_does_not_depend_on_the_communication_step_to_rounding(unzipped, model_description, mode):
    """Issue 8 item 3's figure: 1e-12 of each peak where no force law switches inside a step."""
    worst = _independence(unzipped, model_description, mode)
    assert worst[0] <= INDEPENDENCE, worst
