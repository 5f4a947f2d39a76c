"""A driveline pitches the body through `pitch_moment` alone: the tire loads must then move by
exactly the static load transfer ∓M/(L1+L2), whatever the damper law.

Statics, independent of the suspension: with the body at rest the suspension forces satisfy
F1 + F2 = 0 and L1·F1 − L2·F2 + M = 0, so F1 = −M/(L1+L2) = −F2, and each wheel at rest passes
its suspension force to its tire. So tire_load_front = static_front − M/(L1+L2) and
tire_load_rear = static_rear + M/(L1+L2), with the static loads Ms·g·L2/(L1+L2) + mu1·g and
Ms·g·L1/(L1+L2) + mu2·g (g = 9.81, DESIGN 3.1).
"""

from __future__ import annotations

import numpy as np
import pytest

import reference

from fmpy import simulate_fmu

G = 9.81
MOMENT = 2000.0  # N·m, nose up: the size of a 0.2 g launch through a 0.55 m CG height
# The step response must have died out: tire loads within 1e-6 of M/L of the statics.
RTOL = 1e-6
CAR = reference.Params()  # the FMU's defaults (the paper's Table 1), from the test's reference


def slowest_passive_decay_rate():
    """−max Re(λ) (1/s) of the passive half-car, from the independent reference's own A."""
    a, _, _ = reference.Plant(CAR).relative_model()
    return -max(np.linalg.eigvals(a).real)


# Long enough for the slowest passive mode (σ ≈ 0.32 1/s, the lightly damped body) to decay
# by 1e-8, a hundredth of the tolerance; the semi-active damper only adds damping
# (c ≥ damping_min ≥ 0 on top of the passive damper) and the LQR loop is faster still.
SETTLE = float(np.ceil(np.log(1e8) / slowest_passive_decay_rate()))


@pytest.mark.parametrize("mode", [1, 2, 3], ids=["passive", "semi_active", "self_tuning"])
def test_a_pitch_moment_moves_the_tire_loads_by_the_static_load_transfer(unzipped, mode):
    wheelbase = CAR.cg_to_front_axle + CAR.cg_to_rear_axle
    static_front = CAR.sprung_mass * G * CAR.cg_to_rear_axle / wheelbase + CAR.unsprung_mass_front * G
    static_rear = CAR.sprung_mass * G * CAR.cg_to_front_axle / wheelbase + CAR.unsprung_mass_rear * G
    transfer = MOMENT / wheelbase
    # At standstill on the flat start of the road (the bump begins 1 m ahead).
    res = simulate_fmu(str(unzipped), fmi_type="CoSimulation", stop_time=SETTLE, output_interval=0.01,
                       start_values={"damper_mode": mode, "vehicle_speed": 0.0,
                                     "pitch_moment": MOMENT},
                       output=["tire_load_front", "tire_load_rear", "body_pitch", "distance_travelled"])
    assert res["distance_travelled"][-1] == 0.0
    assert res["body_pitch"][-1] > 0.0, "a nose-up moment pitches the nose up"
    front, rear = res["tire_load_front"][-1], res["tire_load_rear"][-1]
    assert front == pytest.approx(static_front - transfer, abs=RTOL * transfer)
    assert rear == pytest.approx(static_rear + transfer, abs=RTOL * transfer)
    # The total load is the weight: a moment moves load, it does not make any.
    assert front + rear == pytest.approx(static_front + static_rear, abs=RTOL * transfer)
