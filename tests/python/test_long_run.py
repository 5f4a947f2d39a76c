"""A long drive must cost the same per step at its end as at its start (issue 8, DESIGN §7).

600 s of self_tuning at 40 km/h in Co-Simulation with 1 ms steps through FMPy's low-level
FMU2Slave API: the paper's bump in the first 0.4 s, then 6.6 km of flat road on which every
state decays towards 0. Issue 8 measured that the states decay into subnormal numbers (body
heave about 1e-321 after 300 s), where every floating-point operation costs 10-100x, so the
steps after 300 s took 10-16x longer than the first ones.

A wall-time assertion in a unit test would depend on the machine and its load (against the
project's rules), so the test asserts the CAUSE instead: no state and no output is ever
subnormal (checked every simulated second with fmi2GetReal: every output, and every
continuous state through its own variable), and the final values are finite. The per-step
wall time of the first and the last 100 s is measured around blocks of 1000 DoStep calls and
reported (terminal summary and target/long_run/step_times.csv), not asserted.
"""

from __future__ import annotations

import csv
import sys
import time

import numpy as np

from fmu_helpers import FIGURES

DURATION = 600  # s
STEP = 1e-3  # s, the communication step
STEPS_PER_SECOND = 1000
SPEED = 40 / 3.6  # m/s
SELF_TUNING = 3
WINDOW = 100  # s: first and last window of the timing figure
SMALLEST_NORMAL = sys.float_info.min  # 2.2250738585072014e-308


def checked_variables(model_description):
    """Every output and every continuous state (each state is a variable of its own)."""
    chosen = [u.variable for u in model_description.outputs]
    chosen += [u.variable.derivative for u in model_description.derivatives]
    unique = {v.valueReference: v for v in chosen}
    return list(unique.values())


def subnormal(values):
    values = np.abs(np.asarray(values))
    return (values > 0.0) & (values < SMALLEST_NORMAL)


def test_long_run_never_computes_on_subnormal_numbers(unzipped, model_description, vr, fmu_path):
    from fmpy.fmi2 import FMU2Slave, fmi2True

    variables = checked_variables(model_description)
    refs = [v.valueReference for v in variables]
    names = [v.name for v in variables]
    fmu = FMU2Slave(guid=model_description.guid, unzipDirectory=str(unzipped),
                    modelIdentifier=model_description.coSimulation.modelIdentifier,
                    instanceName="long_run")
    fmu.instantiate()
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.setInteger([vr["damper_mode"]], [SELF_TUNING])
        fmu.setReal([vr["vehicle_speed"]], [SPEED])
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        do_step, component = fmu.fmi2DoStep, fmu.component  # no per-call attribute lookups
        block_seconds = []
        first_subnormal = {}  # name -> simulated second it was first seen subnormal
        values = np.array(fmu.getReal(refs))
        n = 0
        for second in range(1, DURATION + 1):
            start = time.perf_counter()
            for _ in range(STEPS_PER_SECOND):
                # t = n * h, not a running sum, so the host's time never drifts from the FMU's
                do_step(component, n * STEP, STEP, fmi2True)
                n += 1
            block_seconds.append(time.perf_counter() - start)
            values = np.array(fmu.getReal(refs))
            for i in np.flatnonzero(subnormal(values)):
                first_subnormal.setdefault(names[i], second)
        finite = bool(np.all(np.isfinite(values)))
        final_heave = float(values[names.index("body_heave")])
        fmu.terminate()
    finally:
        fmu.freeInstance()

    per_step = np.array(block_seconds) / STEPS_PER_SECOND
    first, last = per_step[:WINDOW].mean(), per_step[-WINDOW:].mean()
    out_dir = fmu_path.parent.parent / "long_run"
    out_dir.mkdir(parents=True, exist_ok=True)
    with open(out_dir / "step_times.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["simulated_second", "wall_time_per_step_us"])
        writer.writerows((i + 1, f"{s * 1e6:.3f}") for i, s in enumerate(per_step))
    earliest = min(first_subnormal.values()) if first_subnormal else None
    FIGURES.append(
        f"long run self_tuning 600 s at 1 ms: {sum(block_seconds):.1f} s wall; per DoStep (FMPy "
        f"low-level) first 100 s {first * 1e6:.1f} us, last 100 s {last * 1e6:.1f} us, "
        f"ratio {last / first:.2f} (not asserted; {out_dir / 'step_times.csv'}); "
        f"body_heave at 600 s {final_heave:.3g}; "
        + (f"{len(first_subnormal)} variables subnormal, first at {earliest} s"
           if first_subnormal else "no subnormal"))

    assert finite, "a state or output is not finite after 600 s"
    assert not first_subnormal, (
        "states/outputs became subnormal (name: first simulated second seen): "
        + ", ".join(f"{k}: {v} s" for k, v in sorted(first_subnormal.items(), key=lambda kv: kv[1])))
