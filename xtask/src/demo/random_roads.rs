//! The demo's ISO 8608 part (issue 10): every damper mode on generated roads of classes A–D at
//! 40–120 km/h, with ride comfort against the ISO 2631-1 bands, the actuator's force and
//! saturation, and the time a tire would lift off; the self_tuning/passive ratios per class
//! and speed. Modest road lengths keep it to a few seconds of the demo.

use super::color;
use super::plots::{Figure, Line, Mark, Panel};
use crate::Result;
use crate::report::fixed;
use crate::runner::{Case, DamperMode, Runner, Series, Value};
use plotters::style::RGBColor;
use std::fmt::Write as _;
use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::thread;
use std::time::Instant;

/// Road classes driven (1–4 = A–D).
pub const CLASSES: [i32; 4] = [1, 2, 3, 4];
/// Speeds, km/h (those of the frequency-domain test).
pub const SPEEDS_KMH: [f64; 3] = [40.0, 80.0, 120.0];
/// Driving time per run, s: the RMS settles within ≈ ½/√(B·T) ≈ 6 % (B ≈ 3 Hz); every mode
/// drives the same road, so the ratios between modes scatter much less.
pub const DRIVE_TIME: f64 = 20.0;
/// Worker threads, each with its own FMU instance.
const THREADS: usize = 2;
/// Communication step, s.
pub const STEP: f64 = 1e-3;
/// Seed of every road (one road per class; the class only scales it).
pub const SEED: i32 = 2026;

/// Figures of one run on a generated road.
#[derive(Debug, Clone, Copy)]
pub struct RoadRow {
    /// ISO 8608 class 1–8.
    pub class: i32,
    /// Speed, km/h.
    pub speed_kmh: f64,
    /// Damper mode.
    pub mode: DamperMode,
    /// ISO 2631-1 weighted RMS body heave acceleration at the end, m/s².
    pub weighted_rms: f64,
    /// Vibration dose value at the end, m/s^1.75.
    pub vdv: f64,
    /// RMS actuator force over both corners, N.
    pub force_rms: f64,
    /// Share of samples with an actuator at its force limit (either corner).
    pub saturated: f64,
    /// Time with a total tire load below zero at either wheel, s.
    pub lift_off: f64,
}

/// The class letter of 1–8.
fn letter(class: i32) -> char {
    char::from(b'A' + (class - 1) as u8)
}

fn row(class: i32, speed_kmh: f64, mode: DamperMode, s: &Series, limit: f64) -> RoadRow {
    let last = |name: &str| {
        s.get(name)
            .and_then(|c| c.last().copied())
            .unwrap_or(f64::NAN)
    };
    let (f, r) = (
        s.column("actuator_force_front"),
        s.column("actuator_force_rear"),
    );
    let n = f.len().max(1) as f64;
    let force_rms = (f.iter().chain(r).map(|u| u * u).sum::<f64>() / (2.0 * n)).sqrt();
    let saturated = f
        .iter()
        .zip(r)
        .filter(|(a, b)| a.abs().max(b.abs()) >= 0.999 * limit)
        .count() as f64
        / n;
    let (lf, lr) = (s.column("tire_load_front"), s.column("tire_load_rear"));
    let lift_off = lf.iter().zip(lr).filter(|(a, b)| a.min(**b) < 0.0).count() as f64 * STEP;
    RoadRow {
        class,
        speed_kmh,
        mode,
        weighted_rms: last("weighted_rms_heave_acceleration"),
        vdv: last("vibration_dose_value"),
        force_rms,
        saturated,
        lift_off,
    }
}

/// Runs every (class, speed, mode) once on [`THREADS`] threads, printing a progress line per
/// run; the rows come back in (class, speed, mode) order.
pub fn run(runner: &Runner, force_limit: f64) -> Result<Vec<RoadRow>> {
    let jobs: Vec<(i32, f64, DamperMode)> = CLASSES
        .iter()
        .flat_map(|&c| {
            SPEEDS_KMH
                .iter()
                .flat_map(move |&v| DamperMode::ALL.map(|m| (c, v, m)))
        })
        .collect();
    let total = jobs.len();
    println!(
        "\nxtask demo: ISO 8608 roads, classes A-D at {}-{} km/h, {total} runs of {DRIVE_TIME} s \
         on {THREADS} threads",
        SPEEDS_KMH[0],
        SPEEDS_KMH[SPEEDS_KMH.len() - 1]
    );
    let started = Instant::now();
    let next = AtomicUsize::new(0);
    let rows = Mutex::new(Vec::with_capacity(total));
    let first_error: Mutex<Option<String>> = Mutex::new(None);
    thread::scope(|scope| {
        for _ in 0..THREADS {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&(class, kmh, mode)) = jobs.get(i) else {
                        break;
                    };
                    if first_error.lock().expect("no panics holding it").is_some() {
                        break;
                    }
                    let speed = kmh / 3.6;
                    let start = [
                        ("road_profile", Value::Integer(2)),
                        ("road_class", Value::Integer(class)),
                        ("road_seed", Value::Integer(SEED)),
                        ("road_length", Value::Real(speed * DRIVE_TIME + 10.0)),
                    ];
                    let case = Case {
                        mode,
                        speed,
                        stop_time: DRIVE_TIME,
                        step: STEP,
                    };
                    let t = Instant::now();
                    match runner.run_with(&case, &start) {
                        Ok(s) => {
                            let r = row(class, kmh, mode, &s, force_limit);
                            let mut rows = rows.lock().expect("no panics holding it");
                            rows.push(r);
                            println!(
                                "  road {} {kmh:>3.0} km/h {:<11} a_w {} m/s2, VDV {}, {:.1} s \
                                 ({}/{total}, {:.0} s elapsed)",
                                letter(class),
                                mode.name(),
                                fixed(r.weighted_rms, 3),
                                fixed(r.vdv, 2),
                                t.elapsed().as_secs_f64(),
                                rows.len(),
                                started.elapsed().as_secs_f64()
                            );
                        }
                        Err(e) => {
                            first_error
                                .lock()
                                .expect("no panics holding it")
                                .get_or_insert(e.to_string());
                        }
                    }
                }
            });
        }
    });
    if let Some(e) = first_error.into_inner().expect("threads joined") {
        return Err(format!("ISO 8608 runs failed: {e}").into());
    }
    let mut rows = rows.into_inner().expect("threads joined");
    let key = |r: &RoadRow| {
        jobs.iter()
            .position(|&(c, v, m)| c == r.class && v == r.speed_kmh && m == r.mode)
    };
    rows.sort_by_key(key);
    Ok(rows)
}

fn find(rows: &[RoadRow], class: i32, kmh: f64, mode: DamperMode) -> Option<&RoadRow> {
    rows.iter()
        .find(|r| r.class == class && r.speed_kmh == kmh && r.mode == mode)
}

/// Lighter shades for the lower classes, so the four classes of one mode read as a family.
fn shade(mode: DamperMode, class: i32) -> RGBColor {
    let RGBColor(r, g, b) = color(mode);
    let t = 0.55 * f64::from(4 - class) / 3.0;
    let mix = |c: u8| (f64::from(c) + (255.0 - f64::from(c)) * t) as u8;
    RGBColor(mix(r), mix(g), mix(b))
}

fn lines(rows: &[RoadRow], metric: fn(&RoadRow) -> f64) -> Vec<Line> {
    let mut out = Vec::new();
    for mode in DamperMode::ALL {
        for class in CLASSES {
            out.push(Line {
                label: format!("{} {}", mode.name(), letter(class)),
                color: shade(mode, class),
                points: SPEEDS_KMH
                    .iter()
                    .filter_map(|&v| find(rows, class, v, mode).map(|r| (v, metric(r))))
                    .collect(),
            });
        }
    }
    out
}

/// The comfort bands of ISO 2631-1 Annex C (they overlap as the standard gives them), m/s².
const COMFORT_BANDS: [(f64, f64, &str, RGBColor); 6] = [
    (0.0, 0.315, "< 0.315 not uncomfortable", RGBColor(0, 150, 0)),
    (
        0.315,
        0.63,
        "0.315-0.63 a little uncomfortable",
        RGBColor(140, 190, 0),
    ),
    (
        0.5,
        1.0,
        "0.5-1 fairly uncomfortable",
        RGBColor(230, 200, 0),
    ),
    (0.8, 1.6, "0.8-1.6 uncomfortable", RGBColor(240, 140, 0)),
    (
        1.25,
        2.5,
        "1.25-2.5 very uncomfortable",
        RGBColor(220, 60, 0),
    ),
    (
        2.0,
        f64::INFINITY,
        "> 2 extremely uncomfortable",
        RGBColor(160, 0, 0),
    ),
];

/// The figures: comfort against speed with the ISO bands, VDV, actuator force and
/// saturation, lift-off time.
pub fn figures(rows: &[RoadRow]) -> Vec<Figure> {
    let bands = COMFORT_BANDS
        .iter()
        .map(|&(lo, hi, label, color)| Mark::Band {
            lo,
            hi,
            label: label.to_string(),
            color,
        })
        .collect();
    let panel = |title: &str, y_label: &str, metric: fn(&RoadRow) -> f64, marks| Panel {
        title: title.to_string(),
        y_label: y_label.to_string(),
        lines: lines(rows, metric),
        marks,
        y_limits: None,
    };
    vec![
        Figure {
            stem: "iso8608_comfort".into(),
            title: format!(
                "ISO 8608 roads A-D (seed {SEED}, {DRIVE_TIME} s each): ride comfort against speed"
            ),
            x_label: "vehicle speed (km/h)".into(),
            panels: vec![
                panel(
                    "ISO 2631-1 weighted RMS body heave acceleration, with the comfort bands",
                    "a_w RMS (m/s2)",
                    |r| r.weighted_rms,
                    bands,
                ),
                panel(
                    "vibration dose value",
                    "VDV (m/s1.75)",
                    |r| r.vdv,
                    Vec::new(),
                ),
            ],
        },
        Figure {
            stem: "iso8608_actuator".into(),
            title: "ISO 8608 roads A-D: actuator effort and tire lift-off".into(),
            x_label: "vehicle speed (km/h)".into(),
            panels: vec![
                panel(
                    "RMS actuator force (both corners)",
                    "force (N)",
                    |r| r.force_rms,
                    Vec::new(),
                ),
                panel(
                    "share of time an actuator is at its force limit",
                    "saturated (%)",
                    |r| 100.0 * r.saturated,
                    Vec::new(),
                ),
                panel(
                    "time with a total tire load below zero (either wheel)",
                    "time (s)",
                    |r| r.lift_off,
                    Vec::new(),
                ),
            ],
        },
    ]
}

/// self_tuning / passive of the weighted RMS and VDV, per class and speed, as text lines.
pub fn ratio_table(rows: &[RoadRow]) -> String {
    let mut t = String::from("class  km/h  a_w st/passive  VDV st/passive  a_w semi/passive\n");
    for class in CLASSES {
        for kmh in SPEEDS_KMH {
            let get = |m| find(rows, class, kmh, m);
            if let (Some(p), Some(s), Some(h)) = (
                get(DamperMode::Passive),
                get(DamperMode::SelfTuning),
                get(DamperMode::SemiActive),
            ) {
                let _ = writeln!(
                    t,
                    "  {}    {kmh:>3.0}      {}          {}           {}",
                    letter(class),
                    fixed(s.weighted_rms / p.weighted_rms, 3),
                    fixed(s.vdv / p.vdv, 3),
                    fixed(h.weighted_rms / p.weighted_rms, 3)
                );
            }
        }
    }
    t
}

/// Writes one CSV row per run.
pub fn write_csv(rows: &[RoadRow], path: &Path) -> Result<()> {
    let mut s = String::from(
        "road_class,speed_kmh,mode,weighted_rms_m_s2,vdv,actuator_force_rms_n,\
         saturated_share,lift_off_s\n",
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{}",
            letter(r.class),
            r.speed_kmh,
            r.mode.name(),
            r.weighted_rms,
            r.vdv,
            r.force_rms,
            r.saturated,
            r.lift_off
        );
    }
    std::fs::write(path, s).map_err(|e| format!("cannot write {}: {e}", path.display()).into())
}

/// The report's section: the figures (already written beside index.html), the ratio table.
pub fn html(rows: &[RoadRow], figures: &[Figure]) -> String {
    let mut h = String::from(
        "<h2 id=\"iso8608\">ISO 8608 random roads</h2>\n<p>Every damper mode on roads generated \
         inside the FMU (<code>road_profile</code> = 2), classes A&ndash;D, ",
    );
    let _ = writeln!(
        h,
        "seed {SEED}, {DRIVE_TIME} s of driving per run at 1 ms steps. The comfort bands are \
         those of ISO 2631-1 Annex C, which overlap. Lighter shades are the lower classes. \
         Table: <a href=\"iso8608.csv\">iso8608.csv</a>.</p>"
    );
    for f in figures {
        let _ = writeln!(
            h,
            "<figure><img src=\"{0}.png\" alt=\"{1}\"><figcaption><b>{1}.</b> \
             (<a href=\"{0}.svg\">SVG</a>)</figcaption></figure>",
            f.stem, f.title
        );
    }
    h.push_str("<table><tr><th>class</th><th>km/h</th><th>a_w self_tuning/passive</th><th>VDV self_tuning/passive</th><th>a_w semi_active/passive</th><th>self_tuning saturated</th><th>self_tuning lift-off (s)</th></tr>\n");
    for class in CLASSES {
        for kmh in SPEEDS_KMH {
            let get = |m| find(rows, class, kmh, m);
            if let (Some(p), Some(s), Some(m)) = (
                get(DamperMode::Passive),
                get(DamperMode::SelfTuning),
                get(DamperMode::SemiActive),
            ) {
                let _ = writeln!(
                    h,
                    "<tr><td>{}</td><td>{kmh:.0}</td><td>{}</td><td>{}</td><td>{}</td><td>{} %</td><td>{}</td></tr>",
                    letter(class),
                    fixed(s.weighted_rms / p.weighted_rms, 3),
                    fixed(s.vdv / p.vdv, 3),
                    fixed(m.weighted_rms / p.weighted_rms, 3),
                    fixed(100.0 * s.saturated, 1),
                    fixed(s.lift_off, 3)
                );
            }
        }
    }
    h.push_str("</table>\n");
    h
}
