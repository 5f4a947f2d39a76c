//! Line charts of the report, each written as PNG and SVG by the same drawing code (plotters).
//! Text uses the bundled DejaVu Sans, loaded from bytes, so no system font is needed.

use crate::Result;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

/// The bundled font (Bitstream Vera licence, see assets/DejaVuSans-LICENSE.txt).
static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
/// Font family name the charts ask for; registered with the bundled font.
const FAMILY: &str = "sans-serif";
/// Pixel size of one panel of a figure.
const PANEL: (u32, u32) = (1000, 330);
/// Height of the figure title band.
const TITLE: u32 = 40;

/// One curve.
pub struct Line {
    /// Legend text.
    pub label: String,
    /// Stroke colour.
    pub color: RGBColor,
    /// (x, y) points in order.
    pub points: Vec<(f64, f64)>,
}

/// An annotation drawn behind the curves.
pub enum Mark {
    /// A horizontal reference line with a legend entry.
    HLine {
        y: f64,
        label: String,
        color: RGBColor,
    },
    /// A vertical line with its label written at the top.
    VLine {
        x: f64,
        label: String,
        color: RGBColor,
    },
    /// The band below `y`, shaded, with a legend entry.
    Below {
        y: f64,
        label: String,
        color: RGBColor,
    },
    /// The band from `lo` to `hi`, shaded (overlapping bands add up), with a legend entry; it
    /// does not widen the y range.
    Band {
        lo: f64,
        hi: f64,
        label: String,
        color: RGBColor,
    },
}

/// One chart: curves sharing axes.
pub struct Panel {
    /// Caption above the chart.
    pub title: String,
    /// Y axis description with unit.
    pub y_label: String,
    /// The curves.
    pub lines: Vec<Line>,
    /// Reference lines and bands.
    pub marks: Vec<Mark>,
    /// Fixed y range; curves are clipped to it (for signals with rare huge spikes).
    pub y_limits: Option<(f64, f64)>,
}

/// A figure: panels stacked vertically over a common x axis quantity.
pub struct Figure {
    /// File name without extension (`<stem>.png`, `<stem>.svg`).
    pub stem: String,
    /// Title over the whole figure.
    pub title: String,
    /// X axis description with unit.
    pub x_label: String,
    /// The charts, top to bottom.
    pub panels: Vec<Panel>,
}

/// Registers the bundled font once for the whole process.
fn register_font() -> Result<()> {
    static ONCE: Once = Once::new();
    let mut failed = false;
    ONCE.call_once(|| {
        failed = plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_err();
    });
    if failed {
        return Err("the bundled DejaVuSans.ttf is not a valid font".into());
    }
    Ok(())
}

/// Writes `<dir>/<stem>.png` and `<dir>/<stem>.svg`.
pub fn write(fig: &Figure, dir: &Path) -> Result<()> {
    register_font()?;
    let size = (PANEL.0, TITLE + PANEL.1 * fig.panels.len() as u32);
    let png = dir.join(format!("{}.png", fig.stem));
    let svg = dir.join(format!("{}.svg", fig.stem));
    draw(BitMapBackend::new(&png, size).into_drawing_area(), fig)
        .map_err(|e| format!("{}: {e}", png.display()))?;
    draw(SVGBackend::new(&svg, size).into_drawing_area(), fig)
        .map_err(|e| format!("{}: {e}", svg.display()))?;
    Ok(())
}

/// The range of `v` widened by 5 % each side, never empty (a flat curve still gets an axis).
fn padded(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = v
        .filter(|x| x.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let span = hi - lo;
    let pad = if span > 0.0 {
        0.05 * span
    } else {
        0.5 * lo.abs().max(1.0)
    };
    (lo - pad, hi + pad)
}

/// Draws `fig` on any plotters backend.
fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    fig: &Figure,
) -> std::result::Result<(), String> {
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(err)?;
    let (top, body) = root.split_vertically(TITLE);
    top.titled(&fig.title, (FAMILY, 22)).map_err(err)?;
    for (area, p) in body
        .split_evenly((fig.panels.len(), 1))
        .iter()
        .zip(&fig.panels)
    {
        let xs = p.lines.iter().flat_map(|l| l.points.iter().map(|q| q.0));
        // Time and speed axes span exactly the data.
        let (x0, x1) = {
            let (a, b) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                (a.min(x), b.max(x))
            });
            if a < b { (a, b) } else { (0.0, 1.0) }
        };
        let ys = p
            .lines
            .iter()
            .flat_map(|l| l.points.iter().map(|q| q.1))
            .chain(p.marks.iter().filter_map(|m| match m {
                Mark::HLine { y, .. } | Mark::Below { y, .. } => Some(*y),
                Mark::VLine { .. } | Mark::Band { .. } => None,
            }));
        let (y0, y1) = p.y_limits.unwrap_or_else(|| padded(ys));
        let mut chart = ChartBuilder::on(area)
            .caption(&p.title, (FAMILY, 16))
            .margin_left(10)
            .margin_right(20)
            .margin_top(5)
            .margin_bottom(5)
            .x_label_area_size(42)
            .y_label_area_size(80)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(fig.x_label.as_str())
            .y_desc(p.y_label.as_str())
            .label_style((FAMILY, 13))
            .axis_desc_style((FAMILY, 14))
            .light_line_style(RGBColor(235, 235, 235))
            .bold_line_style(RGBColor(215, 215, 215))
            .draw()
            .map_err(err)?;
        for m in &p.marks {
            match m {
                Mark::Below { y, label, color } => {
                    let c = *color;
                    chart
                        .draw_series(std::iter::once(Rectangle::new(
                            [(x0, y0), (x1, *y)],
                            c.mix(0.12).filled(),
                        )))
                        .map_err(err)?
                        .label(label.as_str())
                        .legend(move |(x, y)| {
                            Rectangle::new([(x, y - 5), (x + 20, y + 5)], c.mix(0.25).filled())
                        });
                }
                Mark::Band {
                    lo,
                    hi,
                    label,
                    color,
                } => {
                    let c = *color;
                    let (a, b) = (lo.max(y0), hi.min(y1));
                    if a < b {
                        chart
                            .draw_series(std::iter::once(Rectangle::new(
                                [(x0, a), (x1, b)],
                                c.mix(0.15).filled(),
                            )))
                            .map_err(err)?
                            .label(label.as_str())
                            .legend(move |(x, y)| {
                                Rectangle::new([(x, y - 5), (x + 20, y + 5)], c.mix(0.3).filled())
                            });
                    }
                }
                Mark::HLine { y, label, color } => {
                    let c = *color;
                    chart
                        .draw_series(LineSeries::new([(x0, *y), (x1, *y)], c.stroke_width(1)))
                        .map_err(err)?
                        .label(label.as_str())
                        .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c));
                }
                Mark::VLine { x, label, color } => {
                    let c = *color;
                    chart
                        .draw_series(LineSeries::new([(*x, y0), (*x, y1)], c.stroke_width(2)))
                        .map_err(err)?;
                    chart
                        .draw_series(std::iter::once(Text::new(
                            label.clone(),
                            (*x + 0.01 * (x1 - x0), y1 - 0.04 * (y1 - y0)),
                            (FAMILY, 14).into_font().color(&c),
                        )))
                        .map_err(err)?;
                }
            }
        }
        // Thick strokes of near-vertical spikes overshoot in plotters' polygon stroker, so
        // clipped (spiky) panels get 1 px lines.
        let width = if p.y_limits.is_some() { 1 } else { 2 };
        for l in &p.lines {
            let c = l.color;
            chart
                .draw_series(LineSeries::new(
                    l.points.iter().map(|&(x, y)| (x, y.clamp(y0, y1))),
                    c.stroke_width(width),
                ))
                .map_err(err)?
                .label(l.label.as_str())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font((FAMILY, 13))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .draw()
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn padded_range_is_never_empty() {
        assert_eq!(padded([0.0, 0.0].into_iter()), (-0.5, 0.5));
        let (a, b) = padded([1.0, 3.0].into_iter());
        assert!((a - 0.9).abs() < 1e-12 && (b - 3.1).abs() < 1e-12);
        assert_eq!(padded(std::iter::empty()), (-1.0, 1.0));
    }

    #[test]
    fn writes_png_and_svg_with_the_bundled_font() {
        let dir = std::env::temp_dir().join(format!("xtask-plots-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let fig = Figure {
            stem: "t".into(),
            title: "test".into(),
            x_label: "time [s]".into(),
            panels: vec![Panel {
                title: "a panel".into(),
                y_label: "y [m]".into(),
                lines: vec![Line {
                    label: "line".into(),
                    color: BLUE,
                    points: vec![(0.0, 0.0), (1.0, 2.0)],
                }],
                marks: vec![Mark::HLine {
                    y: 1.0,
                    label: "ref".into(),
                    color: RED,
                }],
                y_limits: None,
            }],
        };
        write(&fig, &dir).unwrap();
        let png = std::fs::read(dir.join("t.png")).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        let svg = std::fs::read_to_string(dir.join("t.svg")).unwrap();
        assert!(svg.contains("<svg") && svg.contains("a panel"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
