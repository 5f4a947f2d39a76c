//! `cargo xtask demo`: the paper's scenario run through the packaged .fmu (as a host would),
//! the 10–100 km/h sweep of every damper mode, the paper's claims checked, and the HTML report
//! in target/report/.

mod html;
pub(crate) mod plots;
mod random_roads;

pub(crate) use html::STYLE;

use crate::report::{self, METRICS, Row, Sweep};
use crate::runner::{Case, DamperMode, Runner, Series};
use crate::sweep::grid::{self, Grid, Values};
use crate::sweep::worker;
use crate::{Result, doc, fmu};
use plots::{Figure, Line, Mark, Panel};
use plotters::style::RGBColor;
use std::fs;
use std::path::Path;
use std::time::Instant;

/// The paper's speed, km/h.
pub const SPEED_KMH: f64 = 40.0;
/// Simulated time per run, s (the rear wheel clears the bump by then even at 10 km/h).
pub const STOP_TIME: f64 = 5.0;
/// Communication step, s.
pub const STEP: f64 = 1e-3;
/// Sweep speeds: 10 to 100 km/h in 1 km/h steps.
pub const SWEEP_KMH: std::ops::RangeInclusive<u32> = 10..=100;
/// The FMU's default `actuator_force_limit`, N: what "saturated" means in the road runs.
const ACTUATOR_FORCE_LIMIT: f64 = 3000.0;
/// Worker threads of the sweep, each with its own FMU instance (the CI machines have 2 cores).
const THREADS: usize = 2;

/// The case of `mode` at `speed_kmh`.
pub fn case(mode: DamperMode, speed_kmh: f64) -> Case {
    Case {
        mode,
        speed: speed_kmh / 3.6,
        stop_time: STOP_TIME,
        step: STEP,
    }
}

/// Line colour of each damper mode, the same in every figure.
pub fn color(mode: DamperMode) -> RGBColor {
    match mode {
        DamperMode::Passive => RGBColor(60, 60, 60),
        DamperMode::SemiActive => RGBColor(230, 130, 0),
        DamperMode::SelfTuning => RGBColor(30, 110, 200),
    }
}

/// Per-case series file of the 40 km/h runs, relative to the report directory.
pub fn series_file(mode: DamperMode) -> String {
    format!("series/{}_{SPEED_KMH:.0}kmh.csv", mode.name())
}

/// Wall-clock figures of one demo, for the console and the report.
pub struct Timing {
    /// Runs in the sweep.
    pub runs: usize,
    /// Sweep wall time, s.
    pub sweep_s: f64,
    /// Mean wall time of one run per mode (single run, one thread), s.
    pub per_run_s: [f64; 3],
    /// Whole demo after the .fmu was built, s.
    pub total_s: f64,
}

/// Builds the .fmu, runs the 40 km/h comparison and the speed sweep, writes target/report/.
pub fn run(root: &Path) -> Result<()> {
    let fmu = fmu::build_fmu(root)?;
    let started = Instant::now();
    crate::runner::init_logging();
    let runner = Runner::new(&fmu)?;
    let report_dir = fmu
        .parent()
        .and_then(Path::parent)
        .ok_or("unexpected .fmu location")?
        .join("report");
    // Start from an empty directory so the report never links a stale file of an older demo.
    if report_dir.exists() {
        fs::remove_dir_all(&report_dir)
            .map_err(|e| format!("cannot clear {}: {e}", report_dir.display()))?;
    }
    fs::create_dir_all(report_dir.join("series"))?;

    println!(
        "\nxtask demo: passive, semi_active and self_tuning at {SPEED_KMH} km/h through {}",
        fmu.display()
    );
    let mut runs = Vec::new();
    let mut per_run_s = [0.0; 3];
    for (i, mode) in DamperMode::ALL.into_iter().enumerate() {
        let t = Instant::now();
        let s = runner.run(&case(mode, SPEED_KMH))?;
        per_run_s[i] = t.elapsed().as_secs_f64();
        report::write_series_csv(&report_dir.join(series_file(mode)), &[("", &s)])?;
        runs.push(s);
    }
    let labelled: Vec<(&str, &Series)> = DamperMode::ALL
        .iter()
        .map(|m| m.name())
        .zip(&runs)
        .collect();
    report::write_series_csv(&report_dir.join("demo.csv"), &labelled)?;
    let at40 = Sweep::new(
        DamperMode::ALL
            .iter()
            .zip(&runs)
            .map(|(m, s)| Row::from_series(SPEED_KMH, *m, s))
            .collect(),
    );
    print!("{}", at40.speed_table(SPEED_KMH));
    println!(
        "  one 5 s run, wall time: passive {:.3} s, semi_active {:.3} s, self_tuning {:.3} s",
        per_run_s[0], per_run_s[1], per_run_s[2]
    );

    let speeds: Vec<f64> = SWEEP_KMH.map(f64::from).collect();
    let t = Instant::now();
    let sweep = Sweep::new(sweep(&runner, &doc::read_fmu(&fmu)?, &speeds)?);
    let sweep_s = t.elapsed().as_secs_f64();
    let metrics_csv = report_dir.join("metrics.csv");
    sweep.write_csv(&metrics_csv)?;
    print!("\n{}", sweep.console_table(10.0, STOP_TIME, STEP));

    let claims = report::claims(&sweep, SPEED_KMH, STOP_TIME, STEP)?;
    println!("\nxtask demo: the paper's claims, checked on this model");
    print!("{}", report::claims_text(&claims));

    let figures = figures(&runs, &sweep);
    for f in &figures {
        plots::write(f, &report_dir)?;
    }

    let t = Instant::now();
    let road_rows = random_roads::run(&runner, ACTUATOR_FORCE_LIMIT)?;
    random_roads::write_csv(&road_rows, &report_dir.join("iso8608.csv"))?;
    println!("\nxtask demo: ISO 8608 roads, ratios to passive (st = self_tuning)");
    print!("{}", random_roads::ratio_table(&road_rows));
    let road_figures = random_roads::figures(&road_rows);
    for f in &road_figures {
        plots::write(f, &report_dir)?;
    }
    println!(
        "  {} ISO 8608 runs in {:.1} s",
        road_rows.len(),
        t.elapsed().as_secs_f64()
    );
    let timing = Timing {
        runs: sweep.rows.len(),
        sweep_s,
        per_run_s,
        total_s: started.elapsed().as_secs_f64(),
    };
    let index = report_dir.join("index.html");
    html::write(
        &index,
        &html::Report {
            figures: &figures,
            sweep: &sweep,
            claims: &claims,
            timing: &timing,
            fmu: &fmu,
            random_roads: &random_roads::html(&road_rows, &road_figures),
        },
    )?;
    println!(
        "\nxtask demo: {} sweep runs in {:.1} s on {THREADS} threads; whole demo {:.1} s after \
         the build\n  report: {}\n  metrics: {}",
        timing.runs,
        sweep_s,
        started.elapsed().as_secs_f64(),
        index.display(),
        metrics_csv.display()
    );
    Ok(())
}

/// Runs every mode at every speed on [`THREADS`] threads (the sweep's workers, each with its
/// own FMU instance) and returns one row per run.
fn sweep(runner: &Runner, md: &doc::ModelInfo, speeds: &[f64]) -> Result<Vec<Row>> {
    // Speed slowest, mode fastest: self-tuning runs cost the most, and interleaving the modes
    // keeps both threads busy to the end.
    let grid = Grid {
        axes: vec![
            grid::axis(
                md,
                "vehicle_speed",
                Values::Real(
                    speeds
                        .iter()
                        .map(|v| case(DamperMode::Passive, *v).speed)
                        .collect(),
                ),
            )?,
            grid::axis(
                md,
                "damper_mode",
                Values::Integer(DamperMode::ALL.iter().map(|m| *m as i32).collect()),
            )?,
        ],
    };
    println!(
        "\nxtask demo: sweep {:.0}-{:.0} km/h in 1 km/h steps, {} runs of {STOP_TIME} s on \
         {THREADS} threads",
        speeds[0],
        speeds[speeds.len() - 1],
        grid.len()
    );
    let timing = worker::Timing {
        stop_time: STOP_TIME,
        step: STEP,
    };
    let figures = |s: &Series| METRICS.map(|m| (m.compute)(s));
    let outcomes = worker::run_all_with(runner, &grid, timing, THREADS, &figures);
    let modes = DamperMode::ALL.len();
    outcomes
        .into_iter()
        .enumerate()
        .map(|(i, o)| {
            let values = o.map_err(|e| format!("sweep failed: {e}"))?;
            Ok(Row {
                speed_kmh: speeds[i / modes],
                mode: DamperMode::ALL[i % modes],
                values,
            })
        })
        .collect()
}

/// Curves of `signal` for each mode, scaled by `scale`.
fn mode_lines(runs: &[Series], signal: &str, scale: f64) -> Vec<Line> {
    DamperMode::ALL
        .iter()
        .zip(runs)
        .map(|(m, s)| Line {
            label: m.name().to_string(),
            color: color(*m),
            points: s
                .time
                .iter()
                .zip(s.column(signal))
                .map(|(t, v)| (*t, v * scale))
                .collect(),
        })
        .collect()
}

/// A time-series panel of `signal` in every mode.
fn panel(runs: &[Series], title: &str, y_label: &str, signal: &str, scale: f64) -> Panel {
    Panel {
        title: title.to_string(),
        y_label: y_label.to_string(),
        lines: mode_lines(runs, signal, scale),
        marks: Vec::new(),
        y_limits: None,
    }
}

/// Road profile under a wheel, drawn under the wheel curves for reference.
fn road_line(s: &Series, signal: &str) -> Line {
    Line {
        label: "road under the wheel".into(),
        color: RGBColor(190, 160, 120),
        points: s
            .time
            .iter()
            .zip(s.column(signal))
            .map(|(t, v)| (*t, v * 1e3))
            .collect(),
    }
}

/// The `q` quantile of |x| over the nonzero samples (0 when there are none).
fn abs_quantile(x: impl Iterator<Item = f64>, q: f64) -> f64 {
    let mut v: Vec<f64> = x.map(f64::abs).filter(|a| *a > 0.0).collect();
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q) as usize]
}

/// Every figure of the report: the paper's figures at 40 km/h, the comfort sweep.
fn figures(runs: &[Series], sweep: &Sweep) -> Vec<Figure> {
    let at = format!("{SPEED_KMH:.0} km/h over the 0.1 m bump");
    let time = "time [s]".to_string();
    let mut figs = Vec::new();

    let mut wheel = vec![
        panel(
            runs,
            "front wheel",
            "wheel displacement [mm]",
            "wheel_displacement_front",
            1e3,
        ),
        panel(
            runs,
            "rear wheel",
            "wheel displacement [mm]",
            "wheel_displacement_rear",
            1e3,
        ),
    ];
    wheel[0]
        .lines
        .insert(0, road_line(&runs[0], "road_height_front"));
    wheel[1]
        .lines
        .insert(0, road_line(&runs[0], "road_height_rear"));
    figs.push(Figure {
        stem: "fig2_wheel_displacement".into(),
        title: format!("Front and rear wheel displacement, {at} (paper's fig. 2)"),
        x_label: time.clone(),
        panels: wheel,
    });

    let mut accel = vec![panel(
        runs,
        "body CG heave acceleration",
        "acceleration [m/s²]",
        "body_heave_acceleration",
        1.0,
    )];
    if runs[0].get("weighted_heave_acceleration").is_some() {
        accel.push(panel(
            runs,
            "ISO 2631-1 Wk-weighted body heave acceleration",
            "weighted acc. [m/s²]",
            "weighted_heave_acceleration",
            1.0,
        ));
    }
    figs.push(Figure {
        stem: "fig3_body_acceleration".into(),
        title: format!("Body CG acceleration, {at} (paper's fig. 3)"),
        x_label: time.clone(),
        panels: accel,
    });

    figs.push(Figure {
        stem: "fig4_body_displacement".into(),
        title: format!("Body CG displacement, {at} (paper's fig. 4)"),
        x_label: time.clone(),
        panels: vec![panel(
            runs,
            "body CG heave",
            "heave [mm]",
            "body_heave",
            1e3,
        )],
    });

    figs.push(Figure {
        stem: "pitch".into(),
        title: format!("Body pitch, {at}"),
        x_label: time.clone(),
        panels: vec![
            panel(
                runs,
                "pitch angle (nose up +)",
                "pitch [mrad]",
                "body_pitch",
                1e3,
            ),
            panel(
                runs,
                "pitch acceleration",
                "pitch acc. [rad/s²]",
                "body_pitch_acceleration",
                1.0,
            ),
        ],
    });

    figs.push(Figure {
        stem: "actuator_force".into(),
        title: format!("Actuator force (on the body, up +), {at}"),
        x_label: time.clone(),
        panels: vec![
            panel(
                runs,
                "front corner",
                "force [N]",
                "actuator_force_front",
                1.0,
            ),
            panel(runs, "rear corner", "force [N]", "actuator_force_rear", 1.0),
        ],
    });

    let mut damping = vec![
        panel(
            runs,
            "front corner",
            "Ca [N·s/m]",
            "equivalent_damping_front",
            1.0,
        ),
        panel(
            runs,
            "rear corner",
            "Ca [N·s/m]",
            "equivalent_damping_rear",
            1.0,
        ),
    ];
    for p in &mut damping {
        // −u/v is huge wherever the relative velocity passes near zero: clip to the bulk.
        let lim = 1.1
            * abs_quantile(
                p.lines.iter().flat_map(|l| l.points.iter().map(|q| q.1)),
                0.98,
            )
            .max(1.0);
        p.y_limits = Some((-lim, lim));
        p.title
            .push_str(" (axis clipped at the 98th percentile of |Ca|)");
    }
    figs.push(Figure {
        stem: "equivalent_damping".into(),
        title: format!("Equivalent damping Ca = −u/(żs − żu), {at}"),
        x_label: time.clone(),
        panels: damping,
    });

    let mut load = vec![
        panel(
            runs,
            "front tire",
            "total tire load [N]",
            "tire_load_front",
            1.0,
        ),
        panel(
            runs,
            "rear tire",
            "total tire load [N]",
            "tire_load_rear",
            1.0,
        ),
    ];
    for (p, c) in load.iter_mut().zip(["front", "rear"]) {
        let s = &runs[0];
        let stat = s.column(&format!("tire_load_{c}"))[0] - s.column(&format!("tire_force_{c}"))[0];
        p.marks.push(Mark::Below {
            y: 0.0,
            label: "lift-off (total load < 0)".into(),
            color: RGBColor(220, 0, 0),
        });
        p.marks.push(Mark::HLine {
            y: stat,
            label: format!("static load {stat:.0} N"),
            color: RGBColor(150, 150, 150),
        });
        for l in &mut p.lines {
            let dt = STEP;
            let off = l.points.iter().filter(|q| q.1 < 0.0).count() as f64 * dt;
            l.label = format!("{} (load < 0 for {off:.3} s)", l.label);
        }
    }
    figs.push(Figure {
        stem: "tire_load".into(),
        title: format!("Total tire load, static + dynamic, {at}"),
        x_label: time,
        panels: load,
    });

    figs.push(speed_figure(sweep));
    figs
}

/// The paper's fig. 5: RMS and weighted RMS body acceleration against speed, critical speed
/// marked, and each mode's ratio to passive.
fn speed_figure(sweep: &Sweep) -> Figure {
    let curve = |m: DamperMode, key: &str, label: String| Line {
        label,
        color: color(m),
        points: sweep.curve(m, key),
    };
    let critical = |key: &str| {
        let (v, _) = sweep.argmax(DamperMode::Passive, key);
        Mark::VLine {
            x: v,
            label: format!("critical speed {v:.0} km/h (passive maximum)"),
            color: RGBColor(200, 0, 0),
        }
    };
    let mut panels = Vec::new();
    for (key, title, unit) in [
        (
            "rms_heave_acceleration",
            "RMS body heave acceleration over the 5 s run",
            "RMS acc. [m/s²]",
        ),
        (
            "weighted_rms_heave_acceleration",
            "ISO 2631-1 Wk-weighted RMS body heave acceleration over the 5 s run",
            "weighted RMS [m/s²]",
        ),
    ] {
        panels.push(Panel {
            title: title.into(),
            y_label: unit.into(),
            lines: DamperMode::ALL
                .iter()
                .map(|m| curve(*m, key, m.name().into()))
                .collect(),
            marks: vec![critical(key)],
            y_limits: None,
        });
    }
    let ratio = |m: DamperMode, key: &str, what: &str| {
        let i = report::metric_index(key);
        let mut l = curve(m, key, format!("{} {what}", m.name()));
        l.points = sweep
            .rows
            .iter()
            .filter(|r| r.mode == m)
            .map(|r| (r.speed_kmh, sweep.ratio_to_passive(r, i)))
            .collect();
        l
    };
    let mut ratios = vec![
        ratio(DamperMode::SemiActive, "rms_heave_acceleration", "RMS"),
        ratio(DamperMode::SelfTuning, "rms_heave_acceleration", "RMS"),
        ratio(DamperMode::SelfTuning, "peak_heave_acceleration", "peak"),
    ];
    ratios[2].color = RGBColor(120, 180, 240);
    panels.push(Panel {
        title: "ratio to passive at the same speed".into(),
        y_label: "ratio [-]".into(),
        lines: ratios,
        marks: vec![
            Mark::HLine {
                y: 1.0,
                label: "passive".into(),
                color: RGBColor(60, 60, 60),
            },
            Mark::HLine {
                y: 0.5,
                label: "the paper's 2× reduction".into(),
                color: RGBColor(200, 0, 0),
            },
        ],
        y_limits: None,
    });
    Figure {
        stem: "fig5_rms_vs_speed".into(),
        title: "Body acceleration against speed, 10–100 km/h (paper's fig. 5)".into(),
        x_label: "vehicle speed [km/h]".into(),
        panels,
    }
}
