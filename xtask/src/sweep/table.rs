//! metrics.csv of a sweep: one row per run in grid order, the grid values under their
//! variable names, the metrics, and the error of a failed run (empty when it ran).

use super::grid::{Grid, text};
use super::metrics;
use super::worker::Outcome;
use crate::Result;
use crate::runner::Value;
use std::fmt::Write as _;
use std::fs;
use std::path::Path;

/// Name of the last column.
pub const ERROR_COLUMN: &str = "error";

/// `s` as one CSV field: quoted when it holds a comma or a quote, on one line.
fn field(s: &str) -> String {
    let s = s.replace(['\n', '\r'], " ");
    if s.contains([',', '"']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s
    }
}

/// The CSV text of `outcomes` (one per run of `grid`, in grid order).
pub fn render(grid: &Grid, outcomes: &[Outcome]) -> String {
    let mut s = String::new();
    let header: Vec<&str> = grid
        .axes
        .iter()
        .map(|a| a.name.as_str())
        .chain(metrics::KEYS)
        .chain([ERROR_COLUMN])
        .collect();
    s.push_str(&header.join(","));
    s.push('\n');
    for (i, outcome) in outcomes.iter().enumerate() {
        for start in grid.starts(i) {
            let _ = write!(s, "{},", text(start.value));
        }
        match outcome {
            Ok(values) => {
                for v in values {
                    let _ = write!(s, "{},", text(Value::Real(*v)));
                }
            }
            Err(e) => {
                s.push_str(&",".repeat(metrics::KEYS.len()));
                s.push_str(&field(e));
            }
        }
        s.push('\n');
    }
    s
}

/// Writes [`render`] to `path`, making its directory.
pub fn write(path: &Path, grid: &Grid, outcomes: &[Outcome]) -> Result<()> {
    if let Some(dir) = path.parent() {
        fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    }
    fs::write(path, render(grid, outcomes))
        .map_err(|e| format!("cannot write {}: {e}", path.display()).into())
}
