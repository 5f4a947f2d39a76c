"""FMU (through FMPy) vs the independent reference model, per mode x speed x host.

Tolerances on the peaks over 5 s (the brief's acceptance figures):
* passive 0.5 %: the plant is linear and both sides integrate it accurately (reference
  DOP853 at rtol 1e-10; FMU RK4 at <= 0.1 ms or exact discretisation, CVode at rtol 1e-8), the
  only modelling difference is the 1 mm road table (3.4e-6 relative height error), so any
  deviation above ~1e-4 is a bug; 0.5 % leaves margin for CVode's error control.
* self_tuning 2 %: additionally the LQR gain (a different Riccati solver), the preview
  integral (tabulated kernel vs our closed form) and the saturation instants (located by our
  event detection; inside a step by the FMU) may differ slightly.
Peaks are taken over the SAME sample instants on both sides (1 ms, 0.1 ms or 10 ms), so a
coarse communication step is not penalised for missing the true continuous maximum.
"""

import numpy as np
import pytest

import reference as r
from fmu_helpers import COMPARED, FIGURES, HOSTS, MODES, SPEEDS_KMH

PEAK_TOL = {"passive": 0.005, "self_tuning": 0.02}
# Whole-trajectory check (CS 1 ms only): max |FMU - ref| over all samples relative to the peak.
# Same error sources as above (all << 1e-3 of the peak), but a pointwise error also catches
# phase/time-shift bugs that a peak can hide: a shift of one 1 ms output interval in the wheel
# hop (~8 Hz) is a 5 % error, far above 0.5 % / 1 % of the peak.
SERIES_TOL = {"passive": 0.005, "self_tuning": 0.01}


def _reference_on(ref, mode, kmh, dt):
    """Reference sampled at the host's sampling instants."""
    if dt >= 1e-3:
        sol = ref(MODES[mode], kmh, 1e-3)
        stride = int(round(dt / 1e-3))
        return sol.t[::stride], {k: v[::stride] for k, v in sol.outputs.items()}, sol
    sol = ref(MODES[mode], kmh, dt)
    return sol.t, sol.outputs, sol


@pytest.mark.parametrize("host", list(HOSTS))
@pytest.mark.parametrize("kmh", SPEEDS_KMH)
@pytest.mark.parametrize("mode", list(MODES))
def test_peaks_agree_with_reference(fmu_run, ref, mode, kmh, host):
    res = fmu_run(host, MODES[mode], kmh)
    _, dt = HOSTS[host]
    t_ref, out_ref, _ = _reference_on(ref, mode, kmh, dt)
    # CS lands exactly on the communication points; ME is sampled on the same grid
    assert res["time"].shape == t_ref.shape, (res["time"][:5], res["time"][-5:])
    np.testing.assert_allclose(res["time"], t_ref, rtol=0, atol=1e-9)
    names = list(COMPARED)
    if mode == "self_tuning":
        names += ["actuator_force_front", "actuator_force_rear"]
    failures = []
    devs = []
    for name in names:
        y = res[name]
        assert np.all(np.isfinite(y)), name
        p_fmu = float(np.max(np.abs(y)))
        p_ref = float(np.max(np.abs(out_ref[name])))
        dev = abs(p_fmu - p_ref) / p_ref
        devs.append(f"{name}={dev * 100:.4f}%")
        if dev > PEAK_TOL[mode]:
            failures.append(f"{name}: FMU peak {p_fmu:.6g}, reference {p_ref:.6g} ({dev * 100:.3f} %)")
    FIGURES.append(f"peaks {mode:11s} {kmh:3d} km/h {host:9s} " + " ".join(devs))
    assert not failures, "\n".join(failures)


@pytest.mark.parametrize("kmh", SPEEDS_KMH)
@pytest.mark.parametrize("mode", list(MODES))
def test_trajectories_agree_with_reference(fmu_run, ref, mode, kmh):
    res = fmu_run("cs_1ms", MODES[mode], kmh)
    sol = ref(MODES[mode], kmh, 1e-3)
    worst = {}
    for name in COMPARED:
        err = np.max(np.abs(res[name] - sol.outputs[name])) / sol.peak(name)
        worst[name] = err
    FIGURES.append(f"series {mode:11s} {kmh:3d} km/h cs_1ms   max|dev|/peak: "
                   + " ".join(f"{k}={v * 100:.4f}%" for k, v in worst.items()))
    bad = {k: v for k, v in worst.items() if v > SERIES_TOL[mode]}
    assert not bad, bad


@pytest.mark.parametrize("kmh", SPEEDS_KMH)
@pytest.mark.parametrize("mode", list(MODES))
def test_road_distance_and_rms_outputs(fmu_run, ref, mode, kmh):
    """Road seen by each wheel, the travelled distance and the running RMS at 5 s."""
    res = fmu_run("cs_1ms", MODES[mode], kmh)
    sol = ref(MODES[mode], kmh, 1e-3)
    v = kmh / 3.6
    t = res["time"]
    np.testing.assert_allclose(res["distance_travelled"], v * t, rtol=1e-9, atol=1e-9)
    # 1 mm linear table vs analytic sine: chord error <= 3.4e-7 m (see reference.py); 1e-6 m
    # also absorbs the rounding of V*t at the sample instants.
    np.testing.assert_allclose(res["road_height_front"], r.road_height(v * t), rtol=0, atol=1e-6)
    np.testing.assert_allclose(res["road_height_rear"], r.road_height(v * t - 2.7), rtol=0, atol=1e-6)
    # rms_heave_acceleration(5 s) = sqrt(int_0^5 zdd^2 dt / 5); the reference integrates zdd^2
    # as an extra state (exact to rtol 1e-10), so the tolerance is the peak tolerance.
    rms_ref = np.sqrt(sol.heave_energy / 5.0)
    rms_fmu = float(res["rms_heave_acceleration"][-1])
    FIGURES.append(f"rms   {mode:11s} {kmh:3d} km/h FMU {rms_fmu:.5f} ref {rms_ref:.5f} m/s2 "
                   f"({abs(rms_fmu - rms_ref) / rms_ref * 100:.4f}%)")
    assert abs(rms_fmu - rms_ref) <= PEAK_TOL[mode] * rms_ref


@pytest.mark.parametrize("coarse", [1e-2, 5e-2])
@pytest.mark.parametrize("mode", list(MODES))
def test_coarse_communication_steps_match_fine(fmu_run, unzipped, mode, coarse):
    """DESIGN 7: CS at 10 ms and 50 ms within 0.5 % of CS at 0.1 ms at the communication points
    (0.5 % of each signal's peak)."""
    import fmpy
    from fmu_helpers import RECORDED
    fine = fmu_run("cs_0.1ms", MODES[mode], 40)
    res = fmpy.simulate_fmu(str(unzipped), fmi_type="CoSimulation", output_interval=coarse, start_time=0.0,
                            stop_time=5.0, start_values={"damper_mode": MODES[mode], "vehicle_speed": 40 / 3.6},
                            output=list(RECORDED))
    stride = int(round(coarse / 1e-4))
    sub = fine[::stride]
    np.testing.assert_allclose(res["time"], sub["time"], rtol=0, atol=1e-9)
    worst = {}
    for name in COMPARED:
        worst[name] = float(np.max(np.abs(res[name] - sub[name])) / np.max(np.abs(fine[name])))
    FIGURES.append(f"cs {coarse * 1e3:.0f} ms vs 0.1 ms {mode:11s} 40 km/h max|dev|/peak: "
                   + " ".join(f"{k}={v * 100:.4f}%" for k, v in worst.items()))
    bad = {k: v for k, v in worst.items() if v > 0.005}
    assert not bad, bad


RETUNED = dict(sprung_mass=1500.0, pitch_inertia=2300.0, weight_tire_deflection=1000.0)


@pytest.mark.parametrize("host", ["cs_1ms", "me_cvode"])
def test_controller_retunes_to_changed_parameters(fmu_run, host):
    """Self-tuning: the LQR + preview are synthesised from the CURRENT parameters. With a
    lighter body and a heavier tire-deflection weight the reference (its own CARE for these
    parameters) must still be matched to 2 %; a controller designed for the default parameters
    would not (reference with the default-parameter LQR on this car: the peaks differ by 9-19 %)."""
    params = r.Params(**RETUNED)
    sol = r.Simulator(r.SELF_TUNING, 40 / 3.6, params).run(t_end=5.0, dt=1e-3)
    res = fmu_run(host, MODES["self_tuning"], 40, extra_start=RETUNED)
    devs = {}
    for name in COMPARED:
        devs[name] = abs(float(np.max(np.abs(res[name]))) - sol.peak(name)) / sol.peak(name)
    FIGURES.append(f"retuned self_tuning 40 km/h {host:9s} " + " ".join(f"{k}={v * 100:.4f}%" for k, v in devs.items()))
    bad = {k: v for k, v in devs.items() if v > PEAK_TOL["self_tuning"]}
    assert not bad, bad
