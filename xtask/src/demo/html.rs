//! target/report/index.html: one self-contained page (inline CSS, relative links only) with
//! the model, the corrected equation, the paper's claims checked, every figure and the tables.

use super::plots::Figure;
use super::{SPEED_KMH, STEP, STOP_TIME, Timing};
use crate::Result;
use crate::report::{self, Claim, METRICS, Sweep};
use crate::runner::DamperMode;
use std::fmt::Write as _;
use std::fs;
use std::path::Path;

/// What the page shows.
pub struct Report<'a> {
    /// Figures already written next to index.html.
    pub figures: &'a [Figure],
    /// The speed sweep.
    pub sweep: &'a Sweep,
    /// The paper's claims, evaluated.
    pub claims: &'a [Claim],
    /// Wall-clock figures.
    pub timing: &'a Timing,
    /// The .fmu that was run.
    pub fmu: &'a Path,
    /// The ISO 8608 section (HTML), its figures written beside index.html.
    pub random_roads: &'a str,
}

/// `s` with the HTML special characters escaped.
fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The report's CSS, shared with the coupled report so both pages look alike.
pub(crate) const STYLE: &str = "
body { font-family: sans-serif; max-width: 1100px; margin: 1em auto; padding: 0 1em;
       line-height: 1.45; color: #222; }
h1 { font-size: 1.6em; } h2 { margin-top: 1.6em; border-bottom: 1px solid #ccc; }
pre { background: #f6f6f6; padding: .6em; overflow-x: auto; }
figure { margin: 1.2em 0; } figure img { width: 100%; border: 1px solid #ddd; }
figcaption { font-size: .92em; color: #444; }
table { border-collapse: collapse; font-size: .82em; margin: .6em 0; }
th, td { border: 1px solid #ccc; padding: 2px 5px; text-align: right; vertical-align: top; }
th { background: #eee; } td.l, th.l { text-align: left; }
tr.passive td { background: #fafafa; } tr.sep td { border-top: 2px solid #888; }
span.r { color: #666; font-size: .9em; }
.holds { color: #070; font-weight: bold; } .fails { color: #b00; font-weight: bold; }
table.claims td { text-align: left; font-size: 1.05em; }
";

/// Writes index.html.
pub fn write(path: &Path, r: &Report) -> Result<()> {
    let mut h = String::new();
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <title>HalfCarSuspension.fmu: the paper's scenario</title>\n<style>{STYLE}</style>\n\
         </head>\n<body>\n<h1>HalfCarSuspension.fmu: passive, semi-active and self-tuning \
         suspension over a 0.1 m bump</h1>\n"
    );
    intro(&mut h, r);
    claims(&mut h, r.claims);
    model(&mut h);
    figures(&mut h, r);
    tables(&mut h, r.sweep);
    h.push_str(r.random_roads);
    files(&mut h, r);
    coupled_link(&mut h, path);
    h.push_str("</body>\n</html>\n");
    fs::write(path, h).map_err(|e| format!("cannot write {}: {e}", path.display()).into())
}

fn intro(h: &mut String, r: &Report) {
    let name = r
        .fmu
        .file_name()
        .map_or("the .fmu".into(), |n| n.to_string_lossy().into_owned());
    let _ = writeln!(
        h,
        "<p>Every number and curve on this page comes from <code>{}</code> run as an FMI host \
         runs it: the Rust <code>fmi</code> 0.8 importer loads the packaged FMU and drives it in \
         Co-Simulation with {:.0} ms communication steps for {STOP_TIME} s, at a constant speed, \
         damper mode and every other parameter at its default (the paper's Table 1). The \
         page was written by <code>cargo xtask demo</code>; the sweep of {} runs took {:.1} s on \
         two threads, one 5 s run {:.3} s (passive), {:.3} s (semi_active) and {:.3} s \
         (self_tuning).</p>",
        esc(&name),
        STEP * 1e3,
        r.timing.runs,
        r.timing.sweep_s,
        r.timing.per_run_s[0],
        r.timing.per_run_s[1],
        r.timing.per_run_s[2]
    );
}

fn claims(h: &mut String, claims: &[Claim]) {
    h.push_str(
        "<h2 id=\"claims\">The paper's claims, checked</h2>\n<p>Each claim is turned into a \
         test on the sweep (self_tuning against passive at the same speed); the verdict is for \
         this model, with the paper's parameters.</p>\n<table class=\"claims\">\n<tr>\
         <th class=\"l\">the paper says</th><th class=\"l\">test</th>\
         <th class=\"l\">measured</th><th class=\"l\">verdict</th><th class=\"l\">why</th></tr>\n",
    );
    for c in claims {
        let _ = writeln!(
            h,
            "<tr><td>“{}”</td><td>{}</td><td>{}</td><td class=\"{}\">{}</td><td>{}</td></tr>",
            esc(c.paper),
            esc(&c.criterion),
            esc(&c.measured),
            if c.holds { "holds" } else { "fails" },
            if c.holds { "holds" } else { "does not hold" },
            esc(&c.why)
        );
    }
    h.push_str("</table>\n");
}

fn model(h: &mut String) {
    h.push_str(
        "<h2 id=\"model\">The model</h2>\n<p>A linear 4-DOF half-car: body heave <i>z</i> and \
         pitch <i>θ</i> (1700 kg, 2704 kg·m²), a front and a rear wheel (100 kg, 80 kg) on \
         linear tires (200 kN/m, 125 N·s/m), springs of 30 and 20 kN/m and dampers of \
         750 N·s/m, the front axle 1.6 m and the rear 1.1 m from the centre of gravity. The road \
         is the paper's bump, <i>y</i>(<i>x</i>) = 0.1·sin(π(<i>x</i> − 1)/0.6) m for \
         1 ≤ <i>x</i> ≤ 1.6 m, met by the front wheel 1 m after the start and by the rear wheel \
         2.7 m later. All displacements are deviations from static equilibrium (up +, nose up \
         +); index 1 is the front, 2 the rear.</p>\n<pre>\
zs1 = z + L1·θ,   zs2 = z − L2·θ                 body corners
d_i = zs_i − zu_i                                suspension deflection
F_i = −ks_i·d_i − cs_i·d_i′ + u_i                suspension force on the body (+ up)
Ms·z″  = F1 + F2
I·θ″   = L1·F1 − L2·F2
mu_i·zu_i″ = −F_i + kt_i·(zr_i − zu_i) + ct_i·(zr_i′ − zu_i′)

(′ and ″: first and second time derivatives)</pre>\n\
         <p><b>The correction to the paper.</b> The paper's eq. (2) for the wheel prints the \
         spring term as <code>−Ks(Zs − Zt)</code>. The spring pulls the wheel towards the body, \
         so the term is <code>+Ks(Zs − Zt)</code>: with the printed sign the wheel would be \
         pushed away from the body as it compresses the spring, the stiffness matrix would not \
         be symmetric, and a passive car could gain energy. The FMU uses the corrected \
         equation (written above as −F_i on the wheel):</p>\n<pre>\
Mu·Zt″ = Cs(Zs′ − Zt′) + Ks(Zs − Zt) − Kt(Zt − Yr) + Ca(Zs′ − Zt′)      (eq. 2, corrected)</pre>\n\
         <p>The damper modes: <b>passive</b> (u = 0, the paper's baseline); \
         <b>self_tuning</b>, an active preview LQR synthesised inside the FMU from the current \
         parameters, with feed-forward from the road table ahead of each wheel (the paper's \
         detector that reads the tabulated road before the wheel reaches it), force limited to \
         ±3 kN per corner; <b>semi_active</b>, the same demand projected onto a damper that can \
         only dissipate (0–5000 N·s/m). The paper's equivalent damping coefficient \
         <i>Ca</i> = −u/(żs − żu) is reported for every mode.</p>\n\
         <p>Comfort figures: RMS of the body heave acceleration over the run; the ISO 2631-1 \
         Wk frequency-weighted RMS and the vibration dose value VDV = (∫a_w⁴dt)^¼, both \
         computed inside the FMU. The <b>critical speed</b> is the speed of the passive \
         car's largest RMS body acceleration in the sweep.</p>\n",
    );
}

/// The text under each figure, keyed by file stem.
fn caption(stem: &str, s: &Sweep) -> String {
    let row = |m| s.find(SPEED_KMH, m);
    let r = |key: &str| {
        let i = report::metric_index(key);
        row(DamperMode::SelfTuning).map_or(f64::NAN, |x| s.ratio_to_passive(x, i))
    };
    let v = |m, key: &str| row(m).map_or(f64::NAN, |x| x.get(key));
    use DamperMode::{Passive, SelfTuning, SemiActive};
    match stem {
        "fig2_wheel_displacement" => format!(
            "Wheel-centre displacement with the road under each wheel. The wheels follow the \
             0.1 m bump closely in every mode: peak front {:.1} mm passive, {:.1} mm self_tuning \
             (ratio {:.2}); rear ratio {:.2}. The 200 kN/m tire, not the suspension, decides how \
             the wheel moves.",
            1e3 * v(Passive, "peak_wheel_displacement_front"),
            1e3 * v(SelfTuning, "peak_wheel_displacement_front"),
            r("peak_wheel_displacement_front"),
            r("peak_wheel_displacement_rear")
        ),
        "fig3_body_acceleration" => format!(
            "Body CG heave acceleration (top) and its ISO 2631-1 Wk-weighted version (bottom). \
             Peak: passive {:.2} m/s², semi_active {:.2}, self_tuning {:.2} (ratio {:.2}); \
             RMS ratio {:.2}.",
            v(Passive, "peak_heave_acceleration"),
            v(SemiActive, "peak_heave_acceleration"),
            v(SelfTuning, "peak_heave_acceleration"),
            r("peak_heave_acceleration"),
            r("rms_heave_acceleration")
        ),
        "fig4_body_displacement" => format!(
            "Body CG heave. Settling time (last exit from the 2 % band of the peak): passive \
             {:.2} s, semi_active {:.2} s, self_tuning {:.2} s.",
            v(Passive, "settling_time_heave"),
            v(SemiActive, "settling_time_heave"),
            v(SelfTuning, "settling_time_heave")
        ),
        "pitch" => format!(
            "Body pitch angle and pitch acceleration; peak pitch acceleration ratio to passive \
             {:.2}. The rear wheel meets the bump {:.2} s after the front one.",
            r("peak_pitch_acceleration"),
            2.7 / (SPEED_KMH / 3.6)
        ),
        "actuator_force" => format!(
            "Force of the controlled element on the body at each corner (0 for passive). Peak \
             |u|: semi_active {:.0} N, self_tuning {:.0} N (limit 3000 N). The self-tuning \
             actuator starts acting before the wheel reaches the bump: that is the preview.",
            v(SemiActive, "peak_actuator_force"),
            v(SelfTuning, "peak_actuator_force")
        ),
        "equivalent_damping" => "The paper's equivalent damping Ca = −u/(żs − żu) (0 when \
             |żs − żu| < 1 mm/s). Semi-active Ca stays in 0–5000 N·s/m by construction; the \
             self-tuning Ca goes negative wherever the actuator feeds energy in, which no \
             damper can do."
            .into(),
        "tire_load" => format!(
            "Total tire load (static + dynamic). The shaded band is lift-off: a real tire \
             would leave the road there; the linear tire model pulls instead. Peak |dynamic \
             tire force| / static load: passive {:.2}, self_tuning {:.2}.",
            v(Passive, "peak_tire_force_ratio"),
            v(SelfTuning, "peak_tire_force_ratio")
        ),
        "fig5_rms_vs_speed" => {
            let (vc, ac) = s.argmax(Passive, "rms_heave_acceleration");
            let (vw, aw) = s.argmax(Passive, "weighted_rms_heave_acceleration");
            format!(
                "RMS (top) and Wk-weighted RMS (middle) body heave acceleration over the 5 s run, \
                 10–100 km/h in 1 km/h steps, and the ratio to passive (bottom). The passive \
                 maximum, the critical speed, is at {vc:.0} km/h ({ac:.3} m/s²) unweighted and \
                 {vw:.0} km/h ({aw:.3} m/s²) weighted. Mean ratio over the speeds: self_tuning \
                 RMS {:.2}, peak {:.2}; semi_active RMS {:.2}.",
                s.mean_ratio(SelfTuning, "rms_heave_acceleration"),
                s.mean_ratio(SelfTuning, "peak_heave_acceleration"),
                s.mean_ratio(SemiActive, "rms_heave_acceleration")
            )
        }
        _ => String::new(),
    }
}

fn figures(h: &mut String, r: &Report) {
    let _ = writeln!(
        h,
        "<h2 id=\"figures\">Figures</h2>\n<p>All at {SPEED_KMH:.0} km/h (the paper's critical \
         speed) except the last; passive in grey, semi_active in orange, self_tuning in blue. \
         Each figure is also available as SVG.</p>"
    );
    for f in r.figures {
        let _ = writeln!(
            h,
            "<figure id=\"{0}\"><img src=\"{0}.png\" alt=\"{1}\">\n<figcaption><b>{1}.</b> {2} \
             (<a href=\"{0}.svg\">SVG</a>)</figcaption></figure>",
            esc(&f.stem),
            esc(&f.title),
            esc(&caption(&f.stem, r.sweep))
        );
    }
}

/// Links the coupled report (`cargo xtask coupled`) when it exists beside this one: a link to
/// a file that is not there would be a broken page.
fn coupled_link(h: &mut String, index: &Path) {
    let coupled = index
        .parent()
        .and_then(Path::parent)
        .map(|target| target.join("coupled").join("index.html"));
    h.push_str("<h2 id=\"coupled\">Coupled with a driveline</h2>\n");
    if coupled.is_some_and(|p| p.is_file()) {
        h.push_str(
            "<p>The car in libcosim and FMPy with a driveline FMU (braking into the bump, a \
             launch over it, the coupling error against communication step): \
             <a href=\"../coupled/index.html\">the coupled report</a>.</p>\n",
        );
    } else {
        h.push_str(
            "<p>Not run yet: <code>cargo xtask coupled</code> writes the coupled report \
             (target/coupled/index.html) and this page links it from then on.</p>\n",
        );
    }
}

/// One table row per mode at `v`, each cell the value and its ratio to passive.
fn table_rows(h: &mut String, s: &Sweep, v: f64) {
    for (k, m) in DamperMode::ALL.iter().enumerate() {
        let Some(row) = s.find(v, *m) else { continue };
        let class = match (k, m) {
            (0, DamperMode::Passive) => "sep passive",
            (0, _) => "sep",
            (_, DamperMode::Passive) => "passive",
            _ => "",
        };
        let _ = write!(
            h,
            "<tr class=\"{class}\" data-speed=\"{v}\" data-mode=\"{}\"><td>{v:.0}</td>\
             <td class=\"l\">{}</td>",
            m.name(),
            m.name()
        );
        for (i, metric) in METRICS.iter().enumerate() {
            let x = row.values[i];
            let ratio = s.ratio_to_passive(row, i);
            if metric.key == "settling_time_heave" && x >= STOP_TIME - 0.5 * STEP {
                // The band is still left at the last sample: the true settling time is longer.
                let _ = write!(
                    h,
                    "<td title=\"not settled within the run\">&gt; {STOP_TIME}</td>"
                );
            } else if *m == DamperMode::Passive || ratio.is_nan() {
                let _ = write!(h, "<td>{}</td>", report::sig4(x));
            } else {
                // Against a passive run that never settled, the ratio is only an upper bound.
                let bound = metric.key == "settling_time_heave"
                    && s.find(v, DamperMode::Passive)
                        .is_some_and(|p| p.values[i] >= STOP_TIME - 0.5 * STEP);
                let _ = write!(
                    h,
                    "<td>{}<br><span class=\"r\">×{}{}</span></td>",
                    report::sig4(x),
                    if bound { "&lt;" } else { "" },
                    report::fixed(ratio, 2)
                );
            }
        }
        h.push_str("</tr>\n");
    }
}

fn table_head(h: &mut String) {
    h.push_str("<tr><th>km/h</th><th class=\"l\">mode</th>");
    for m in &METRICS {
        let _ = write!(h, "<th>{}<br>[{}]</th>", esc(m.label), esc(m.unit));
    }
    h.push_str("</tr>\n");
}

fn tables(h: &mut String, s: &Sweep) {
    h.push_str(
        "<h2 id=\"metrics\">Metrics per mode and speed</h2>\n<p>Each cell: the figure over the \
         5 s run, and below it (×) its ratio to the passive car at the same speed. Suspension \
         travel, tire force ratio and actuator force are the worse of the two corners; the tire \
         force ratio is peak |dynamic tire force| over the static load (above 1 the linear tire \
         is in tension: lift-off); settling time is the last time |z| exceeds 2 % of its peak, \
         from t = 0. The same rows, at every speed, are in \
         <a href=\"metrics.csv\">metrics.csv</a>.</p>\n<table id=\"metrics-decades\">\n",
    );
    table_head(h);
    for v in s.speeds() {
        if v % 10.0 == 0.0 {
            table_rows(h, s, v);
        }
    }
    h.push_str(
        "</table>\n<details><summary>Every speed, 10–100 km/h in 1 km/h steps</summary>\n\
         <table id=\"metrics-all\">\n",
    );
    table_head(h);
    for v in s.speeds() {
        table_rows(h, s, v);
    }
    h.push_str("</table>\n</details>\n");
}

fn files(h: &mut String, r: &Report) {
    h.push_str(
        "<h2 id=\"files\">Data files</h2>\n<ul>\n<li><a href=\"metrics.csv\">metrics.csv</a>: \
         every figure of the table, every speed and mode, with ratios to passive</li>\n\
         <li><a href=\"demo.csv\">demo.csv</a>: the three 40 km/h runs side by side</li>\n",
    );
    for m in DamperMode::ALL {
        let f = super::series_file(m);
        let _ = writeln!(
            h,
            "<li><a href=\"{f}\">{f}</a>: every recorded output of the {} run at \
             {SPEED_KMH:.0} km/h, full precision</li>",
            m.name()
        );
    }
    h.push_str("</ul>\n");
    let _ = writeln!(
        h,
        "<p>Whole demo after the build: {:.1} s.</p>",
        r.timing.total_s
    );
}
