//! Figures of merit from recorded series, the paper's claims checked against them, and the
//! console tables and CSV files of the demo.

use crate::Result;
use crate::runner::{DamperMode, Series};
use std::fmt::Write as _;
use std::fs;
use std::path::Path;

/// Largest absolute value (0 for an empty slice).
pub fn peak(x: &[f64]) -> f64 {
    x.iter().fold(0.0_f64, |m, v| m.max(v.abs()))
}

/// Root mean square over the samples (0 for an empty slice).
pub fn rms(x: &[f64]) -> f64 {
    if x.is_empty() {
        return 0.0;
    }
    (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt()
}

/// `a / b`, or NaN when the baseline is zero (an honest "no ratio" rather than inf).
pub fn ratio(a: f64, b: f64) -> f64 {
    if b == 0.0 { f64::NAN } else { a / b }
}

/// Last time at which `|x|` exceeds `band` times its peak (0 when it never does).
pub fn settling_time(time: &[f64], x: &[f64], band: f64) -> f64 {
    let limit = band * peak(x);
    x.iter()
        .rposition(|v| v.abs() > limit)
        .map_or(0.0, |i| time[i])
}

/// `x` with `digits` decimals, or "-" for NaN (a ratio to a zero baseline).
pub fn fixed(x: f64, digits: usize) -> String {
    if x.is_nan() {
        "-".to_string()
    } else {
        format!("{x:.digits$}")
    }
}

/// `x` with 4 significant digits, or "-" for NaN: what a table cell shows.
pub fn sig4(x: f64) -> String {
    if x.is_nan() {
        return "-".to_string();
    }
    if x == 0.0 {
        return "0".to_string();
    }
    let decimals = (3 - x.abs().log10().floor() as i32).max(0) as usize;
    if decimals > 6 {
        format!("{x:.3e}")
    } else {
        format!("{x:.decimals$}")
    }
}

/// The value of a comfort output at the end of the run (NaN when the FMU lacks it).
fn final_value(s: &Series, name: &str) -> f64 {
    s.get(name)
        .and_then(|c| c.last().copied())
        .unwrap_or(f64::NAN)
}

/// Largest of the two corners' peaks of `front` and `rear`.
fn peak_of_both(s: &Series, front: &str, rear: &str) -> f64 {
    peak(s.column(front)).max(peak(s.column(rear)))
}

/// Peak |dynamic tire force| over the static load, worst corner. The static load is read from
/// the FMU itself: total load minus dynamic force (the same at every sample).
fn tire_force_ratio(s: &Series) -> f64 {
    [("front"), ("rear")]
        .iter()
        .map(|c| {
            let force = s.column(&format!("tire_force_{c}"));
            let load = s.column(&format!("tire_load_{c}"));
            let stat = load[0] - force[0];
            peak(force) / stat
        })
        .fold(0.0, f64::max)
}

/// Time during which at least one tire's total load is negative (a real tire would lift off).
fn lift_off_time(s: &Series) -> f64 {
    let (front, rear) = (s.column("tire_load_front"), s.column("tire_load_rear"));
    let dt = s.time.get(1).copied().unwrap_or(0.0) - s.time[0];
    let n = front
        .iter()
        .zip(rear)
        .filter(|(f, r)| f.min(**r) < 0.0)
        .count();
    n as f64 * dt
}

/// One figure of merit of a run.
pub struct MetricDef {
    /// CSV column name.
    pub key: &'static str,
    /// Heading for a person.
    pub label: &'static str,
    /// SI unit as shown.
    pub unit: &'static str,
    /// The recorded outputs `compute` reads (a run must record at least these).
    pub signals: &'static [&'static str],
    /// Computes the figure from a run.
    pub compute: fn(&Series) -> f64,
}

/// Number of figures per run.
pub const N_METRICS: usize = 13;

/// Every figure per run, in table and CSV column order.
pub const METRICS: [MetricDef; N_METRICS] = [
    MetricDef {
        key: "peak_heave_acceleration",
        label: "peak |body heave acc.|",
        unit: "m/s²",
        signals: &["body_heave_acceleration"],
        compute: |s| peak(s.column("body_heave_acceleration")),
    },
    MetricDef {
        key: "rms_heave_acceleration",
        label: "RMS body heave acc.",
        unit: "m/s²",
        signals: &["body_heave_acceleration"],
        compute: |s| rms(s.column("body_heave_acceleration")),
    },
    MetricDef {
        key: "peak_pitch_acceleration",
        label: "peak |body pitch acc.|",
        unit: "rad/s²",
        signals: &["body_pitch_acceleration"],
        compute: |s| peak(s.column("body_pitch_acceleration")),
    },
    MetricDef {
        key: "rms_pitch_acceleration",
        label: "RMS body pitch acc.",
        unit: "rad/s²",
        signals: &["body_pitch_acceleration"],
        compute: |s| rms(s.column("body_pitch_acceleration")),
    },
    MetricDef {
        key: "weighted_rms_heave_acceleration",
        label: "ISO 2631 Wk-weighted RMS heave acc.",
        unit: "m/s²",
        signals: &["weighted_rms_heave_acceleration"],
        compute: |s| final_value(s, "weighted_rms_heave_acceleration"),
    },
    MetricDef {
        key: "vibration_dose_value",
        label: "VDV",
        unit: "m/s^1.75",
        signals: &["vibration_dose_value"],
        compute: |s| final_value(s, "vibration_dose_value"),
    },
    MetricDef {
        key: "peak_suspension_travel",
        label: "peak |suspension travel|",
        unit: "m",
        signals: &["suspension_deflection_front", "suspension_deflection_rear"],
        compute: |s| {
            peak_of_both(
                s,
                "suspension_deflection_front",
                "suspension_deflection_rear",
            )
        },
    },
    MetricDef {
        key: "peak_tire_force_ratio",
        label: "peak |dyn. tire force| / static load",
        unit: "-",
        signals: &[
            "tire_force_front",
            "tire_force_rear",
            "tire_load_front",
            "tire_load_rear",
        ],
        compute: tire_force_ratio,
    },
    MetricDef {
        key: "settling_time_heave",
        label: "settling time of body heave (2 %)",
        unit: "s",
        signals: &["body_heave"],
        compute: |s| settling_time(&s.time, s.column("body_heave"), 0.02),
    },
    MetricDef {
        key: "peak_actuator_force",
        label: "peak |actuator force|",
        unit: "N",
        signals: &["actuator_force_front", "actuator_force_rear"],
        compute: |s| peak_of_both(s, "actuator_force_front", "actuator_force_rear"),
    },
    MetricDef {
        key: "peak_wheel_displacement_front",
        label: "peak |front wheel displ.|",
        unit: "m",
        signals: &["wheel_displacement_front"],
        compute: |s| peak(s.column("wheel_displacement_front")),
    },
    MetricDef {
        key: "peak_wheel_displacement_rear",
        label: "peak |rear wheel displ.|",
        unit: "m",
        signals: &["wheel_displacement_rear"],
        compute: |s| peak(s.column("wheel_displacement_rear")),
    },
    MetricDef {
        key: "lift_off_time",
        label: "time with a tire load < 0",
        unit: "s",
        signals: &["tire_load_front", "tire_load_rear"],
        compute: lift_off_time,
    },
];

/// Index of a metric by key; panics on an unknown key (a bug in the caller).
pub fn metric_index(key: &str) -> usize {
    METRICS
        .iter()
        .position(|m| m.key == key)
        .unwrap_or_else(|| panic!("no metric {key}"))
}

/// The figures of one run.
#[derive(Debug, Clone, Copy)]
pub struct Row {
    /// Speed in km/h.
    pub speed_kmh: f64,
    /// Damper law.
    pub mode: DamperMode,
    /// One value per entry of [`METRICS`].
    pub values: [f64; N_METRICS],
}

impl Row {
    /// Figures of `series`, a run of `mode` at `speed_kmh`.
    pub fn from_series(speed_kmh: f64, mode: DamperMode, series: &Series) -> Self {
        Self {
            speed_kmh,
            mode,
            values: METRICS.map(|m| (m.compute)(series)),
        }
    }

    /// The value of metric `key`.
    pub fn get(&self, key: &str) -> f64 {
        self.values[metric_index(key)]
    }
}

/// All runs of the sweep, with look-ups by speed and mode.
pub struct Sweep {
    /// Rows sorted by speed, then mode.
    pub rows: Vec<Row>,
}

impl Sweep {
    /// Sorts the rows so tables and files list speeds in order, modes in enumeration order.
    pub fn new(mut rows: Vec<Row>) -> Self {
        rows.sort_by(|a, b| {
            a.speed_kmh
                .total_cmp(&b.speed_kmh)
                .then((a.mode as i32).cmp(&(b.mode as i32)))
        });
        Self { rows }
    }

    /// The row of `mode` at `speed_kmh`.
    pub fn find(&self, speed_kmh: f64, mode: DamperMode) -> Option<&Row> {
        self.rows
            .iter()
            .find(|r| r.speed_kmh == speed_kmh && r.mode == mode)
    }

    /// The speeds, in order, once each.
    pub fn speeds(&self) -> Vec<f64> {
        let mut v: Vec<f64> = self.rows.iter().map(|r| r.speed_kmh).collect();
        v.dedup();
        v
    }

    /// `row`'s metric `i` over the passive run's at the same speed (NaN without a baseline).
    pub fn ratio_to_passive(&self, row: &Row, i: usize) -> f64 {
        self.find(row.speed_kmh, DamperMode::Passive)
            .map_or(f64::NAN, |p| ratio(row.values[i], p.values[i]))
    }

    /// `(speed, value)` of metric `key` for `mode` over all speeds.
    pub fn curve(&self, mode: DamperMode, key: &str) -> Vec<(f64, f64)> {
        let i = metric_index(key);
        self.rows
            .iter()
            .filter(|r| r.mode == mode)
            .map(|r| (r.speed_kmh, r.values[i]))
            .collect()
    }

    /// Mean over all speeds of `mode`'s ratio to passive of metric `key`.
    pub fn mean_ratio(&self, mode: DamperMode, key: &str) -> f64 {
        let i = metric_index(key);
        let r: Vec<f64> = self
            .rows
            .iter()
            .filter(|r| r.mode == mode)
            .map(|r| self.ratio_to_passive(r, i))
            .filter(|v| v.is_finite())
            .collect();
        r.iter().sum::<f64>() / r.len() as f64
    }

    /// The speed at which `mode`'s metric `key` is largest: the paper's "critical speed".
    pub fn argmax(&self, mode: DamperMode, key: &str) -> (f64, f64) {
        self.curve(mode, key)
            .into_iter()
            .fold((f64::NAN, f64::NEG_INFINITY), |best, p| {
                if p.1 > best.1 { p } else { best }
            })
    }

    /// Writes metrics.csv: one row per speed and mode, every figure and its ratio to passive.
    pub fn write_csv(&self, path: &Path) -> Result<()> {
        let mut s = String::from("speed_kmh,damper_mode");
        for m in &METRICS {
            let _ = write!(s, ",{}", m.key);
        }
        for m in &METRICS {
            let _ = write!(s, ",{}_ratio_to_passive", m.key);
        }
        s.push('\n');
        for r in &self.rows {
            let _ = write!(s, "{},{}", r.speed_kmh, r.mode.name());
            for v in &r.values {
                let _ = write!(s, ",{v:e}");
            }
            for i in 0..N_METRICS {
                let _ = write!(s, ",{:e}", self.ratio_to_passive(r, i));
            }
            s.push('\n');
        }
        fs::write(path, s).map_err(|e| format!("cannot write {}: {e}", path.display()).into())
    }

    /// Console table of every figure of the three modes at one speed, with ratios to passive.
    pub fn speed_table(&self, speed_kmh: f64) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "  {:<38} {:>8} {:>11} {:>11} {:>11} {:>8} {:>8}",
            format!("{speed_kmh:.0} km/h"),
            "unit",
            "passive",
            "semi_active",
            "self_tuning",
            "semi r",
            "self r"
        );
        let rows = DamperMode::ALL.map(|m| self.find(speed_kmh, m));
        for (i, m) in METRICS.iter().enumerate() {
            let _ = write!(s, "  {:<38} {:>8}", m.label, m.unit);
            for r in &rows {
                let _ = write!(s, " {:>11}", r.map_or("-".into(), |r| sig4(r.values[i])));
            }
            for r in &rows[1..] {
                let x = r.map_or(f64::NAN, |r| self.ratio_to_passive(r, i));
                let _ = write!(s, " {:>8}", fixed(x, 3));
            }
            let _ = writeln!(s);
        }
        s
    }

    /// Console table: the headline figures per mode at every `every`-th km/h, of runs of
    /// `stop_time` s sampled every `step` s.
    pub fn console_table(&self, every: f64, stop_time: f64, step: f64) -> String {
        const KEYS: [&str; 4] = [
            "peak_heave_acceleration",
            "rms_heave_acceleration",
            "weighted_rms_heave_acceleration",
            "settling_time_heave",
        ];
        let mut s = String::new();
        let _ = writeln!(
            s,
            "peak / RMS / ISO-weighted RMS body heave acceleration [m/s2], settling time [s]; \
             (x) = ratio to passive, n.s. = not settled within the run"
        );
        let _ = write!(s, "  {:>5}", "km/h");
        for m in DamperMode::ALL {
            let _ = write!(s, " | {:^46}", m.name());
        }
        let _ = writeln!(s);
        for v in self.speeds() {
            if (v / every).fract() != 0.0 {
                continue;
            }
            let _ = write!(s, "  {v:>5.0}");
            for m in DamperMode::ALL {
                let Some(r) = self.find(v, m) else {
                    let _ = write!(s, " | {:^46}", "-");
                    continue;
                };
                let _ = write!(s, " |");
                for k in KEYS {
                    let i = metric_index(k);
                    let x = r.values[i];
                    if k == "settling_time_heave" && x >= stop_time - 0.5 * step {
                        let _ = write!(s, " {:>10}", "n.s.");
                    } else if m == DamperMode::Passive || k == "settling_time_heave" {
                        let _ = write!(s, " {:>10}", fixed(x, 3));
                    } else {
                        let _ =
                            write!(s, " {:>5}({:.2})", fixed(x, 2), self.ratio_to_passive(r, i));
                    }
                }
            }
            let _ = writeln!(s);
        }
        s
    }
}

/// A claim of the paper, checked against the sweep.
pub struct Claim {
    /// What the paper says, in its words.
    pub paper: &'static str,
    /// The test applied, stated precisely.
    pub criterion: String,
    /// The measured figures.
    pub measured: String,
    /// Whether the criterion is met.
    pub holds: bool,
    /// Why, in physical terms.
    pub why: String,
}

/// The actuator force limit, N: the FMU's default `actuator_force_limit` (DESIGN §3.3).
pub const ACTUATOR_LIMIT: f64 = 3000.0;

/// "x.xx s", or "not settled within the run" when the band is still left at the last sample.
pub fn settling_text(t: f64, stop_time: f64, step: f64) -> String {
    if t >= stop_time - 0.5 * step {
        format!("not settled within {stop_time:.0} s")
    } else {
        format!("{t:.2} s")
    }
}

/// Speeds of the local maxima of `mode`'s metric `key`, largest value first.
pub fn local_maxima(sweep: &Sweep, mode: DamperMode, key: &str) -> Vec<(f64, f64)> {
    let c = sweep.curve(mode, key);
    let mut m: Vec<(f64, f64)> = (1..c.len().saturating_sub(1))
        .filter(|&i| c[i].1 > c[i - 1].1 && c[i].1 >= c[i + 1].1)
        .map(|i| c[i])
        .collect();
    m.sort_by(|a, b| b.1.total_cmp(&a.1));
    m
}

/// Evaluates the paper's four claims on the sweep (self_tuning against passive), with runs of
/// `stop_time` s sampled every `step` s.
pub fn claims(sweep: &Sweep, at_kmh: f64, stop_time: f64, step: f64) -> Result<Vec<Claim>> {
    use DamperMode::{Passive, SelfTuning, SemiActive};
    let at = |m| {
        sweep
            .find(at_kmh, m)
            .ok_or_else(|| format!("no {} run at {at_kmh} km/h", m.name()))
    };
    let (p, st, sa) = (at(Passive)?, at(SelfTuning)?, at(SemiActive)?);
    let r = |row: &Row, k: &str| ratio(row.get(k), p.get(k));
    // "About half" read generously: a reduction by at least 1/0.6 = 1.67 times.
    const HALF: f64 = 0.6;
    let mut out = Vec::new();

    // 1. body acceleration halved
    let keys = ["peak_heave_acceleration", "rms_heave_acceleration"];
    let figs: Vec<f64> = keys
        .iter()
        .flat_map(|k| [r(st, k), sweep.mean_ratio(SelfTuning, k)])
        .collect();
    let holds = figs.iter().all(|v| *v <= HALF);
    let saturated = st.get("peak_actuator_force") >= 0.999 * ACTUATOR_LIMIT;
    let mut why = String::new();
    if !holds {
        let _ = write!(
            why,
            "Averaged over the speeds the active suspension does reach about half (peak {:.2}, \
             RMS {:.2}), but not at {at_kmh:.0} km/h{}. ",
            figs[1],
            figs[3],
            if saturated {
                format!(
                    ", where the actuator runs into its {ACTUATOR_LIMIT:.0} N limit: the spring \
                     alone passes up to ks·0.1 m = 3 kN into the body at the front, the damper \
                     up to {:.1} kN more while the wheel climbs at {:.1} m/s",
                    750.0 * 0.1 * std::f64::consts::PI / 0.6 * at_kmh / 3.6 / 1e3,
                    0.1 * std::f64::consts::PI / 0.6 * at_kmh / 3.6
                )
            } else {
                String::new()
            }
        );
    }
    let _ = write!(
        why,
        "The semi-active damper only reaches {:.2} (peak) and {:.2} (RMS) at {at_kmh:.0} km/h: \
         a damper can only dissipate, so the best it can do while the wheel climbs is switch its \
         own force off; the bump still reaches the body through the spring, which no dissipative \
         device can cancel. Halving needs an actuator that pushes (self_tuning).",
        r(sa, keys[0]),
        r(sa, keys[1])
    );
    out.push(Claim {
        paper: "the reduction of the vertical acceleration is about 2 times",
        criterion: format!(
            "self_tuning / passive body heave acceleration, peak and RMS, at {at_kmh:.0} km/h and \
             averaged over 10–100 km/h: holds if all four ratios are ≤ {HALF}"
        ),
        measured: format!(
            "at {at_kmh:.0} km/h: peak {:.3}, RMS {:.3}; mean over speeds: peak {:.3}, RMS {:.3}",
            figs[0], figs[2], figs[1], figs[3],
        ),
        holds,
        why,
    });

    // 2. wheel displacement halved
    let wf = "peak_wheel_displacement_front";
    let wr = "peak_wheel_displacement_rear";
    let w = [
        r(st, wf),
        r(st, wr),
        sweep.mean_ratio(SelfTuning, wf),
        sweep.mean_ratio(SelfTuning, wr),
    ];
    out.push(Claim {
        paper: "front and rear wheel vertical displacement amplitude reduced to about the half",
        criterion: format!(
            "self_tuning / passive peak |wheel displacement|, front and rear, at {at_kmh:.0} km/h \
             and averaged over speeds: holds if all four ratios are ≤ {HALF}"
        ),
        measured: format!(
            "at {at_kmh:.0} km/h: front {:.3}, rear {:.3}; mean over speeds: front {:.3}, rear \
             {:.3} (passive peaks {:.1} mm / {:.1} mm over the 100 mm bump)",
            w[0],
            w[1],
            w[2],
            w[3],
            1e3 * p.get(wf),
            1e3 * p.get(wr)
        ),
        holds: w.iter().all(|v| *v <= HALF),
        why: format!(
            "A wheel on a tire of 200 kN/m, against a 20–30 kN/m spring, follows the road: the \
             whole {ACTUATOR_LIMIT:.0} N of the actuator changes the tire deflection by only \
             {:.0} mm against the 100 mm bump. Halving the wheel's travel over the bump would \
             mean lifting it off the road; wheel motion is governed by the tire, not by the \
             suspension.",
            ACTUATOR_LIMIT / 200e3 * 1e3
        ),
    });

    // 3. critical speed near 40 km/h
    let key = "rms_heave_acceleration";
    let (v_rms, a_rms) = sweep.argmax(Passive, key);
    let (v_w, a_w) = sweep.argmax(Passive, "weighted_rms_heave_acceleration");
    let (v_pk, _) = sweep.argmax(Passive, "peak_heave_acceleration");
    let maxima: Vec<String> = local_maxima(sweep, Passive, key)
        .iter()
        .map(|(v, a)| format!("{v:.0} km/h ({a:.3} m/s²)"))
        .collect();
    let holds = (30.0..=50.0).contains(&v_rms);
    out.push(Claim {
        paper: "a critical speed mainly at 40 km/h",
        criterion: "the speed of the passive car's largest RMS body heave acceleration over \
                    10–100 km/h in 1 km/h steps (the critical speed): holds if it lies in \
                    30–50 km/h"
            .into(),
        measured: format!(
            "passive RMS largest at {v_rms:.0} km/h ({a_rms:.3} m/s²); ISO-weighted RMS largest \
             at {v_w:.0} km/h ({a_w:.3} m/s²); peak acceleration largest at {v_pk:.0} km/h; local \
             maxima of the RMS: {}",
            maxima.join(", ")
        ),
        holds,
        why: format!(
            "The passive RMS against speed has several local maxima rather than one critical \
             speed: they depend on how the bump's duration 0.6 m/V compares with the wheel-hop \
             period (7.6 and 8.3 Hz, about 0.13 s) and on how the front and rear inputs, 2.7 m/V \
             apart, combine in the lightly damped body modes (0.69 and 1.01 Hz). {}",
            if holds {
                "The largest lies near the paper's 40 km/h.".to_string()
            } else {
                let near = local_maxima(sweep, Passive, key)
                    .into_iter()
                    .map(|(v, _)| v)
                    .min_by(|a, b| (a - at_kmh).abs().total_cmp(&(b - at_kmh).abs()));
                match near {
                    Some(v) if v == at_kmh => format!(
                        "The largest is at {v_rms:.0} km/h; {at_kmh:.0} km/h is a local \
                         maximum, not the largest."
                    ),
                    Some(v) => format!(
                        "The largest is at {v_rms:.0} km/h; the nearest maximum to the \
                         paper's {at_kmh:.0} km/h is at {v:.0} km/h, and {at_kmh:.0} km/h \
                         itself is not a maximum of this model's curve."
                    ),
                    None => format!("The largest is at {v_rms:.0} km/h."),
                }
            }
        ),
    });

    // 4. settling in about 2 s
    let ts = "settling_time_heave";
    let t_st = st.get(ts);
    let holds = t_st <= 2.5;
    out.push(Claim {
        paper: "the critical time needed from the system to reply is about two seconds",
        criterion: format!(
            "self_tuning settling time of body heave at {at_kmh:.0} km/h (last time |z| exceeds \
             2 % of its peak, counted from t = 0; the front wheel meets the bump at {:.2} s): \
             holds if ≤ 2.5 s",
            1.0 / (at_kmh / 3.6)
        ),
        measured: format!(
            "self_tuning {}, semi_active {}, passive {}",
            settling_text(t_st, stop_time, step),
            settling_text(sa.get(ts), stop_time, step),
            settling_text(p.get(ts), stop_time, step)
        ),
        holds,
        why: format!(
            "The passive body modes (0.69 and 1.01 Hz) have only about 7 % of critical damping, \
             so the passive body rings for about ln(50)/(ζω) ≈ 12 s before it stays within 2 %. \
             {}",
            if holds {
                "The LQR adds damping to the body modes and the preview removes much of the \
                 excitation, so the self-tuning body settles about as fast as the paper says."
            } else {
                "The LQR's added damping is not enough to settle the body within the paper's \
                 2 s."
            }
        ),
    });
    Ok(out)
}

/// Console text of the claims: one "holds / does not hold" line each with the figures.
pub fn claims_text(claims: &[Claim]) -> String {
    let mut s = String::new();
    for (i, c) in claims.iter().enumerate() {
        let _ = writeln!(
            s,
            "  {}. \"{}\": {} in this model\n     test: {}\n     measured: {}\n     why: {}",
            i + 1,
            c.paper,
            if c.holds { "HOLDS" } else { "DOES NOT HOLD" },
            c.criterion,
            c.measured,
            c.why
        );
    }
    s
}

/// Writes the time series of several runs side by side: `time,<run>_<signal>,...`, every value
/// in Rust's shortest round-trip form so a reader recovers the exact f64.
pub fn write_series_csv(path: &Path, runs: &[(&str, &Series)]) -> Result<()> {
    let Some((_, first)) = runs.first() else {
        return Err("no runs to write".into());
    };
    if runs.iter().any(|(_, r)| r.time.len() != first.time.len()) {
        return Err("runs to write side by side have different lengths".into());
    }
    let mut s = String::from("time");
    for (label, r) in runs {
        for n in &r.names {
            if label.is_empty() {
                let _ = write!(s, ",{n}");
            } else {
                let _ = write!(s, ",{label}_{n}");
            }
        }
    }
    s.push('\n');
    for (i, t) in first.time.iter().enumerate() {
        let _ = write!(s, "{t:e}");
        for (_, r) in runs {
            for c in &r.columns {
                let _ = write!(s, ",{:e}", c[i]);
            }
        }
        s.push('\n');
    }
    fs::write(path, s).map_err(|e| format!("cannot write {}: {e}", path.display()).into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peak_rms_ratio() {
        assert_eq!(peak(&[1.0, -3.0, 2.0]), 3.0);
        assert!((rms(&[3.0, -3.0]) - 3.0).abs() < 1e-12);
        assert_eq!(rms(&[]), 0.0);
        assert!(ratio(1.0, 0.0).is_nan());
        assert_eq!(ratio(1.0, 2.0), 0.5);
    }

    #[test]
    fn settling_time_is_the_last_exit_from_the_band() {
        let t = [0.0, 1.0, 2.0, 3.0, 4.0];
        // peak 1, band 0.02: the last sample above 0.02 in magnitude is -0.05 at t = 2.
        assert_eq!(settling_time(&t, &[0.0, 1.0, -0.05, 0.01, 0.0], 0.02), 2.0);
        assert_eq!(settling_time(&t, &[0.0; 5], 0.02), 0.0);
    }

    #[test]
    fn every_metric_needs_only_the_signals_it_declares() {
        // A run that recorded only a metric's declared signals: a column it reads but does not
        // declare would panic in Series::column (a sweep records only the declared ones).
        for m in &METRICS {
            let s = Series {
                time: vec![0.0, 1.0, 2.0],
                names: m.signals.to_vec(),
                columns: m.signals.iter().map(|_| vec![-1.0, 3.0, 2.0]).collect(),
            };
            let v = std::panic::catch_unwind(|| (m.compute)(&s))
                .unwrap_or_else(|_| panic!("{} reads a signal it does not declare", m.key));
            assert!(!v.is_nan(), "{}: NaN from its own signals", m.key);
        }
    }

    #[test]
    fn sig4_keeps_four_significant_digits() {
        assert_eq!(sig4(1234.56), "1235");
        assert_eq!(sig4(0.012345), "0.01235");
        assert_eq!(sig4(-2.5), "-2.500");
        assert_eq!(sig4(f64::NAN), "-");
    }

    fn row(v: f64, mode: DamperMode, x: f64) -> Row {
        Row {
            speed_kmh: v,
            mode,
            values: [x; N_METRICS],
        }
    }

    #[test]
    fn ratios_use_the_passive_run_at_the_same_speed() {
        let sweep = Sweep::new(vec![
            row(20.0, DamperMode::SelfTuning, 1.0),
            row(10.0, DamperMode::Passive, 2.0),
            row(20.0, DamperMode::Passive, 4.0),
            row(10.0, DamperMode::SelfTuning, 1.0),
        ]);
        assert_eq!(sweep.speeds(), vec![10.0, 20.0]);
        let st20 = sweep.find(20.0, DamperMode::SelfTuning).unwrap();
        assert_eq!(sweep.ratio_to_passive(st20, 0), 0.25);
        let mean = sweep.mean_ratio(DamperMode::SelfTuning, "peak_heave_acceleration");
        assert!((mean - 0.375).abs() < 1e-15);
        assert_eq!(
            sweep.argmax(DamperMode::Passive, "rms_heave_acceleration"),
            (20.0, 4.0)
        );
    }
}
