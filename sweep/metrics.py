"""The sweep's metrics, named and computed as xtask's report::METRICS computes them (the
demo's metrics.csv): the same operations in the same order, so the floats are identical.
Plain Python loops on purpose: numpy's sum is pairwise, Rust's is left to right."""

from __future__ import annotations

import math

# Column order of metrics.csv (xtask/src/sweep/metrics.rs KEYS).
KEYS = (
    "peak_heave_acceleration",
    "rms_heave_acceleration",
    "peak_pitch_acceleration",
    "rms_pitch_acceleration",
    "weighted_rms_heave_acceleration",
    "vibration_dose_value",
    "peak_suspension_travel",
    "settling_time_heave",
)

# The outputs the metrics read, recorded at every communication point.
SIGNALS = (
    "body_heave_acceleration",
    "body_pitch_acceleration",
    "weighted_rms_heave_acceleration",
    "vibration_dose_value",
    "suspension_deflection_front",
    "suspension_deflection_rear",
    "body_heave",
)

# Band of the settling time: 2 % of the peak.
SETTLING_BAND = 0.02


def peak(x) -> float:
    """Largest |value| (0 for none): Rust's fold with f64::max from 0."""
    m = 0.0
    for v in x:
        a = abs(v)
        if a > m:
            m = a
    return m


def rms(x) -> float:
    """Root mean square, the squares summed left to right from 0."""
    if not x:
        return 0.0
    s = 0.0
    for v in x:
        s += v * v
    return math.sqrt(s / len(x))


def settling_time(time, x, band: float) -> float:
    """Last time |x| exceeds band * peak (0 when it never does)."""
    limit = band * peak(x)
    for i in range(len(x) - 1, -1, -1):
        if abs(x[i]) > limit:
            return time[i]
    return 0.0


def compute(time, columns: dict[str, list[float]]) -> list[float]:
    """The figures of one run in KEYS order, from the outputs at every communication point."""
    heave_acc = columns["body_heave_acceleration"]
    pitch_acc = columns["body_pitch_acceleration"]
    return [
        peak(heave_acc),
        rms(heave_acc),
        peak(pitch_acc),
        rms(pitch_acc),
        columns["weighted_rms_heave_acceleration"][-1],
        columns["vibration_dose_value"][-1],
        max(peak(columns["suspension_deflection_front"]),
            peak(columns["suspension_deflection_rear"])),
        settling_time(time, columns["body_heave"], SETTLING_BAND),
    ]
