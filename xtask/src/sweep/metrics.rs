//! Which of the demo's figures of merit a sweep reports. They are defined once, in
//! [`crate::report::METRICS`]; sweep/metrics.py mirrors the same arithmetic in the same order.

use crate::report::{METRICS, MetricDef};
use crate::runner::Series;

/// The sweep's metrics, in CSV column order, named as in the demo's metrics.csv.
pub const KEYS: [&str; 8] = [
    "peak_heave_acceleration",
    "rms_heave_acceleration",
    "peak_pitch_acceleration",
    "rms_pitch_acceleration",
    "weighted_rms_heave_acceleration",
    "vibration_dose_value",
    "peak_suspension_travel",
    "settling_time_heave",
];

/// The definitions of [`KEYS`], in that order.
pub fn defs() -> Vec<&'static MetricDef> {
    KEYS.iter()
        .map(|k| {
            METRICS
                .iter()
                .find(|m| m.key == *k)
                .unwrap_or_else(|| panic!("sweep metric {k} is not in report::METRICS"))
        })
        .collect()
}

/// The outputs a run must record for [`KEYS`], each once, in first-use order.
pub fn signals() -> Vec<&'static str> {
    let mut out: Vec<&'static str> = Vec::new();
    for s in defs().iter().flat_map(|m| m.signals) {
        if !out.contains(s) {
            out.push(s);
        }
    }
    out
}

/// The figures of one run, in [`KEYS`] order.
pub fn compute(series: &Series) -> Vec<f64> {
    defs().iter().map(|m| (m.compute)(series)).collect()
}
