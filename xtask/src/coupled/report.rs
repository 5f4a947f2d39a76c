//! target/coupled/index.html: the coupled manoeuvres (figures per manoeuvre, passive against
//! self_tuning), the metrics, the libcosim–FMPy agreement and the coupling-error table, all
//! read from the runner's CSV files beside it. It links only files in that directory.

use super::scenario::{self, BrakingDesign};
use crate::Result;
use crate::demo::plots::{self, Figure, Line, Mark, Panel};
use crate::doc::esc;
use plotters::style::RGBColor;
use std::collections::HashMap;
use std::fmt::Write as _;
use std::fs;
use std::path::Path;

/// A CSV file as a header and rows of text cells.
struct Table {
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl Table {
    /// Reads `dir/name`; the runner writes plain CSV (no quoted commas).
    fn read(dir: &Path, name: &str) -> Result<Self> {
        let path = dir.join(name);
        let text = fs::read_to_string(&path)
            .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        let mut lines = text.lines().filter(|l| !l.is_empty());
        let header: Vec<String> = lines
            .next()
            .ok_or_else(|| format!("{} is empty", path.display()))?
            .split(',')
            .map(str::to_string)
            .collect();
        let rows: Vec<Vec<String>> = lines
            .map(|l| l.split(',').map(str::to_string).collect())
            .collect();
        if let Some(bad) = rows.iter().position(|r| r.len() != header.len()) {
            return Err(format!("{}: row {} has the wrong width", path.display(), bad + 2).into());
        }
        Ok(Self { header, rows })
    }

    fn col(&self, name: &str) -> Result<usize> {
        self.header
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| format!("no column `{name}`").into())
    }

    /// The cell `name` of `row`.
    fn cell<'a>(&self, row: &'a [String], name: &str) -> Result<&'a str> {
        Ok(&row[self.col(name)?])
    }

    /// The cell `name` of `row` as a number.
    fn num(&self, row: &[String], name: &str) -> Result<f64> {
        let c = self.cell(row, name)?;
        c.parse()
            .map_err(|e| format!("`{c}` in column {name}: {e}").into())
    }
}

/// One run's time series: column name → values, from a long-format results file.
type Runs = HashMap<String, HashMap<String, Vec<f64>>>;

fn read_runs(dir: &Path, name: &str) -> Result<Runs> {
    let t = Table::read(dir, name)?;
    let mut out: Runs = HashMap::new();
    for row in &t.rows {
        let run = out.entry(row[0].clone()).or_default();
        for (h, cell) in t.header.iter().zip(row).skip(1) {
            let x: f64 = cell
                .parse()
                .map_err(|e| format!("{name}: `{cell}` in column {h}: {e}"))?;
            run.entry(h.clone()).or_default().push(x);
        }
    }
    Ok(out)
}

/// Line colour per (damper mode, rear axle?): the demo's grey and blue, lighter for the rear.
fn color(mode: &str, rear: bool) -> RGBColor {
    match (mode, rear) {
        ("passive", false) => RGBColor(60, 60, 60),
        ("passive", true) => RGBColor(160, 160, 160),
        (_, false) => RGBColor(30, 110, 200),
        (_, true) => RGBColor(130, 180, 235),
    }
}

/// (label suffix, column, scale to the plotted unit, rear?) per curve of a panel.
type Curves = &'static [(&'static str, &'static str, f64, bool)];

/// The panels of a manoeuvre figure: title, y label, curves.
const PANELS: [(&str, &str, Curves); 5] = [
    (
        "Body pitch (nose up +): dive when braking, squat when accelerating",
        "pitch [deg]",
        &[("", "car.body_pitch", 180.0 / std::f64::consts::PI, false)],
    ),
    (
        "Body heave acceleration at the CG",
        "acceleration [m/s²]",
        &[("", "car.body_heave_acceleration", 1.0, false)],
    ),
    (
        "Total tire loads (below 0 a real tire lifts off)",
        "load [kN]",
        &[
            (" front", "car.tire_load_front", 1e-3, false),
            (" rear", "car.tire_load_rear", 1e-3, true),
        ],
    ),
    (
        "Vehicle speed (driveline output, the car's input)",
        "speed [km/h]",
        &[("", "driveline.vehicle_speed", 3.6, false)],
    ),
    (
        "Pitch moment from the driveline (m_s·a·h_cg)",
        "moment [kN·m]",
        &[("", "driveline.pitch_moment", 1e-3, false)],
    ),
];

/// The figure of one manoeuvre: passive against self_tuning in every panel.
fn figure(runs: &Runs, manoeuvre: &str, title: &str) -> Result<Figure> {
    let mut panels = Vec::new();
    for (panel_title, y_label, curves) in PANELS {
        let mut lines = Vec::new();
        for (mode, _) in scenario::MODES {
            let name = format!("{manoeuvre}_{mode}");
            let run = runs
                .get(&name)
                .ok_or_else(|| format!("results_libcosim.csv has no run {name}"))?;
            let time = run.get("time").ok_or("no time column")?;
            for (suffix, col, scale, rear) in curves {
                let y = run.get(*col).ok_or_else(|| format!("no column {col}"))?;
                lines.push(Line {
                    label: format!("{mode}{suffix}"),
                    color: color(mode, *rear),
                    points: time.iter().zip(y).map(|(t, v)| (*t, v * scale)).collect(),
                });
            }
        }
        let marks = if y_label.starts_with("load") {
            vec![Mark::Below {
                y: 0.0,
                label: "lift-off (load < 0)".into(),
                color: RGBColor(220, 60, 60),
            }]
        } else {
            Vec::new()
        };
        panels.push(Panel {
            title: panel_title.into(),
            y_label: y_label.into(),
            lines,
            marks,
            y_limits: None,
        });
    }
    Ok(Figure {
        stem: manoeuvre.into(),
        title: title.into(),
        x_label: "time [s]".into(),
        panels,
    })
}

/// Columns of metrics.csv shown in the report: (column, heading, digits).
const METRIC_COLUMNS: [(&str, &str, usize); 10] = [
    ("pitch_dive_deg", "pitch dive (min) [deg]", 3),
    ("pitch_squat_deg", "pitch squat (max) [deg]", 3),
    (
        "peak_heave_acceleration_m_s2",
        "peak |heave acc.| [m/s²]",
        3,
    ),
    ("min_tire_load_front_N", "min front load [N]", 0),
    ("min_tire_load_rear_N", "min rear load [N]", 0),
    ("lift_off_front_s", "front lifted off [s]", 3),
    ("lift_off_rear_s", "rear lifted off [s]", 3),
    ("wall_libcosim_osp_s", "wall libcosim (OSP) [s]", 2),
    ("wall_libcosim_ssp_s", "wall libcosim (.ssp) [s]", 2),
    ("wall_fmpy_s", "wall FMPy [s]", 2),
];

fn metrics_table(h: &mut String, t: &Table) -> Result<()> {
    h.push_str("<table id=\"metrics\">\n<tr><th class=\"l\">run</th>");
    for (_, head, _) in METRIC_COLUMNS {
        let _ = write!(h, "<th>{}</th>", esc(head));
    }
    h.push_str("</tr>\n");
    for row in &t.rows {
        let _ = write!(
            h,
            "<tr><td class=\"l\">{}</td>",
            esc(t.cell(row, "scenario")?)
        );
        for (col, _, digits) in METRIC_COLUMNS {
            let _ = write!(h, "<td>{:.digits$}</td>", t.num(row, col)?);
        }
        h.push_str("</tr>\n");
    }
    h.push_str("</table>\n");
    Ok(())
}

fn agreement_table(h: &mut String, t: &Table) -> Result<()> {
    // Worst over the runs, per signal: one figure per signal and comparison.
    let mut worst: Vec<(String, f64, f64)> = Vec::new();
    for row in &t.rows {
        let signal = t.cell(row, "signal")?.to_string();
        let (a, b) = (
            t.num(row, "fmpy_vs_libcosim")?,
            t.num(row, "libcosim_ssp_vs_osp")?,
        );
        match worst.iter_mut().find(|w| w.0 == signal) {
            Some(w) => {
                w.1 = w.1.max(a);
                w.2 = w.2.max(b);
            }
            None => worst.push((signal, a, b)),
        }
    }
    h.push_str(
        "<table id=\"agreement\">\n<tr><th class=\"l\">signal</th><th>FMPy vs libcosim \
         (OSP)</th><th>libcosim .ssp vs OSP</th></tr>\n",
    );
    for (signal, a, b) in &worst {
        let _ = writeln!(
            h,
            "<tr><td class=\"l\">{}</td><td>{a:.1e}</td><td>{b:.1e}</td></tr>",
            esc(signal)
        );
    }
    h.push_str("</table>\n");
    Ok(())
}

/// Columns of coupling_error.csv shown: (column, heading).
const ERROR_COLUMNS: [(&str, &str); 5] = [
    ("speed_error_m_s", "speed [m/s]"),
    ("distance_error_m", "car distance [m]"),
    ("pitch_error_rad", "body pitch [rad]"),
    ("pitch_error_rel", "body pitch / its peak"),
    ("peak_acceleration_error_rel", "peak heave acc. (relative)"),
];

fn coupling_table(h: &mut String, t: &Table) -> Result<()> {
    h.push_str(
        "<table id=\"coupling-error\">\n<tr><th class=\"l\">manoeuvre</th><th>step [ms]</th>\
         <th class=\"l\">inputs</th>",
    );
    for (_, head) in ERROR_COLUMNS {
        let _ = write!(h, "<th>{}</th>", esc(head));
    }
    h.push_str("</tr>\n");
    for row in &t.rows {
        let _ = write!(
            h,
            "<tr><td class=\"l\">{}</td><td>{}</td><td class=\"l\">{}</td>",
            esc(t.cell(row, "manoeuvre")?),
            esc(t.cell(row, "step_ms")?),
            esc(t.cell(row, "method")?)
        );
        for (col, _) in ERROR_COLUMNS {
            let _ = write!(h, "<td>{:.2e}</td>", t.num(row, col)?);
        }
        h.push_str("</tr>\n");
    }
    h.push_str("</table>\n");
    Ok(())
}

/// Data files beside index.html that the page links, with what they hold.
const FILES: [(&str, &str); 10] = [
    (
        "OspSystemStructure.xml",
        "the system for libcosim (FMUs beside it)",
    ),
    (
        "HalfCarWithDriveline.ssp",
        "the system as SSP 1.0 (SystemStructure.ssd + both FMUs)",
    ),
    ("HalfCarSuspension.fmu", "the car"),
    ("Driveline.fmu", "the driveline"),
    ("scenarios.json", "every run's parameter values"),
    (
        "results_libcosim.csv",
        "every run through libcosim, every recorded signal",
    ),
    ("results_fmpy.csv", "the same runs through the FMPy master"),
    (
        "metrics.csv",
        "the figures of the metrics table, full precision",
    ),
    ("agreement.csv", "FMPy vs libcosim per run and signal"),
    (
        "coupling_error.csv",
        "the coupling-error table, full precision",
    ),
];

/// Writes the figures and index.html into `dir`.
pub fn write(dir: &Path, design: &BrakingDesign) -> Result<()> {
    let runs = read_runs(dir, "results_libcosim.csv")?;
    let figures = [
        figure(
            &runs,
            "braking",
            "Braking at 0.6 g from 60 km/h into the bump, release at 20 km/h, full throttle",
        )?,
        figure(
            &runs,
            "launch",
            "Full-throttle launch from standstill over the bump",
        )?,
    ];
    for f in &figures {
        plots::write(f, dir)?;
    }
    let metrics = Table::read(dir, "metrics.csv")?;
    let agreement = Table::read(dir, "agreement.csv")?;
    let coupling = Table::read(dir, "coupling_error.csv")?;

    let mut h = String::new();
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <title>HalfCarSuspension.fmu coupled with a driveline</title>\n<style>{}</style>\n\
         </head>\n<body>\n<h1>HalfCarSuspension.fmu coupled with a driveline</h1>\n\
         <p>Two FMUs in a co-simulation master: the driveline (a separate FMU written in C) \
         sends <code>vehicle_speed</code> and <code>pitch_moment</code> to the car, the car sends \
         <code>tire_load_front</code> and <code>tire_load_rear</code> back (they limit traction \
         and braking at μ·load). Every curve below is libcosim loading \
         <a href=\"OspSystemStructure.xml\">OspSystemStructure.xml</a> with a fixed 1 ms step \
         ({} s per run); the same runs through libcosim loading \
         <a href=\"HalfCarWithDriveline.ssp\">HalfCarWithDriveline.ssp</a> and through the FMPy \
         master are compared at the end. Page written by <code>cargo xtask coupled</code>.</p>\n\
         <p><b>Braking run.</b> {}.</p>\n",
        crate::demo::STYLE,
        scenario::STOP_TIME,
        esc(&scenario::design_text(design))
    );
    h.push_str("<h2 id=\"figures\">Manoeuvres</h2>\n");
    for f in &figures {
        let _ = writeln!(
            h,
            "<figure id=\"{0}\"><img src=\"{0}.png\" alt=\"{1}\">\n<figcaption><b>{1}.</b> \
             Passive in grey, self_tuning in blue; rear axle in the lighter shade \
             (<a href=\"{0}.svg\">SVG</a>)</figcaption></figure>",
            esc(&f.stem),
            esc(&f.title)
        );
    }
    h.push_str(
        "<h2 id=\"metrics-h\">Passive against self_tuning</h2>\n<p>Pitch dive and squat are \
         the extremes of the body pitch; the wall time is one coupled 10 s run, loading both \
         FMUs included.</p>\n",
    );
    metrics_table(&mut h, &metrics)?;
    h.push_str(
        "<h2 id=\"coupling\">Coupling error</h2>\n<p>The FMPy master at each communication \
         step against the same system at 0.1 ms (with input derivatives), compared at the \
         coarse run's communication points; largest absolute difference over the 10 s, and \
         the peak |heave acceleration| as a relative difference of the peaks over those points. \
         <i>zoh</i>: inputs held over a step; <i>derivatives</i>: the car also gets \
         d/dt of <code>vehicle_speed</code> and <code>pitch_moment</code> from the driveline's \
         last two outputs (<code>fmi2SetRealInputDerivatives</code>, the car declares \
         <code>canInterpolateInputs</code>); the driveline cannot interpolate, so the tire \
         loads are held in both. Passive car: the error is the coupling's, not the damper's.</p>\n",
    );
    coupling_table(&mut h, &coupling)?;
    h.push_str(
        "<h2 id=\"agreement-h\">libcosim and FMPy agree</h2>\n<p>Per signal, the largest \
         difference over every run, over the largest |value| of the libcosim run. The FMPy \
         master repeats libcosim's fixed-step algorithm call for call (initial-value \
         propagation, Jacobi steps, libcosim's integer-nanosecond time), so the figures are \
         expected to be 0.</p>\n",
    );
    agreement_table(&mut h, &agreement)?;
    h.push_str("<h2 id=\"files\">Files</h2>\n<ul>\n");
    for (f, what) in FILES {
        let _ = writeln!(h, "<li><a href=\"{f}\">{f}</a>: {}</li>", esc(what));
    }
    h.push_str("</ul>\n</body>\n</html>\n");
    let path = dir.join("index.html");
    fs::write(&path, h).map_err(|e| format!("cannot write {}: {e}", path.display()).into())
}
