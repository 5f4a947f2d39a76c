//! The command line of `cargo xtask sweep`.

use super::grid::{self, Setting};
use super::worker::Timing;
use crate::Result;
use std::path::PathBuf;

/// Usage text of the subcommand.
pub const USAGE: &str = "\
usage: cargo xtask sweep [--set NAME=VALUES]... [--stop-time S] [--step S] [--out DIR]
                         [--threads N] [--fmu PATH] [--bench]
  --set NAME=a,b,c          the values of a parameter or input (repeat for more axes)
  --set NAME=start:stop:step  start + k*step up to stop (stop included when on the grid)
  --stop-time S             simulated time per run, s (default 5)
  --step S                  communication step, s (default 1e-3)
  --out DIR                 where metrics.csv goes (default target/sweep)
  --threads N               worker threads, each with its own FMU instance (default: cores)
  --fmu PATH                run this .fmu instead of building target/fmu/HalfCarSuspension.fmu
  --bench                   the 10,000-run throughput grid (no --set): damper_mode=1,3 x
                            vehicle_speed=2.5:27.25:0.25 x sprung_mass=1500:1990:10, 5 s at 1 ms
The grid is every combination, the first --set varying slowest.";

/// The `--bench` grid: 2 × 100 × 50 = 10,000 runs.
pub const BENCH_GRID: [&str; 3] = [
    "damper_mode=1,3",
    "vehicle_speed=2.5:27.25:0.25",
    "sprung_mass=1500:1990:10",
];

/// Default simulated time per run, s (the demo's).
pub const STOP_TIME: f64 = crate::demo::STOP_TIME;
/// Default communication step, s (the demo's).
pub const STEP: f64 = crate::demo::STEP;

/// Relative slack with which stop time / step must be a whole number of steps.
const WHOLE_STEPS: f64 = 1e-9;

/// Everything the command line chose.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// The `--set` arguments in order.
    pub settings: Vec<Setting>,
    /// Simulated time of each run, s.
    pub stop_time: f64,
    /// Communication step, s.
    pub step: f64,
    /// Output directory, when given.
    pub out: Option<PathBuf>,
    /// Worker threads, when given.
    pub threads: Option<usize>,
    /// The .fmu to run, when given (else it is built).
    pub fmu: Option<PathBuf>,
    /// Whether this is the throughput benchmark.
    pub bench: bool,
}

impl Options {
    /// Stop time and step as the workers take them.
    pub fn timing(&self) -> Timing {
        Timing {
            stop_time: self.stop_time,
            step: self.step,
        }
    }
}

/// A positive finite number of seconds for `flag`.
fn seconds(flag: &str, text: &str) -> Result<f64> {
    match text.parse::<f64>() {
        Ok(x) if x.is_finite() && x > 0.0 => Ok(x),
        _ => Err(format!("{flag} `{text}`: expected a positive number of seconds").into()),
    }
}

/// Parses the arguments after `sweep`.
pub fn parse(args: &[String]) -> Result<Options> {
    let mut o = Options {
        settings: Vec::new(),
        stop_time: STOP_TIME,
        step: STEP,
        out: None,
        threads: None,
        fmu: None,
        bench: false,
    };
    let mut it = args.iter();
    while let Some(flag) = it.next() {
        if flag == "--bench" {
            o.bench = true;
            continue;
        }
        let value = it
            .next()
            .ok_or_else(|| format!("{flag} needs a value\n\n{USAGE}"))?;
        match flag.as_str() {
            "--set" => o.settings.push(grid::parse_setting(value)?),
            "--stop-time" => o.stop_time = seconds(flag, value)?,
            "--step" => o.step = seconds(flag, value)?,
            "--out" => o.out = Some(PathBuf::from(value)),
            "--fmu" => o.fmu = Some(PathBuf::from(value)),
            "--threads" => {
                o.threads = Some(
                    value
                        .parse::<usize>()
                        .ok()
                        .filter(|n| *n > 0)
                        .ok_or_else(|| format!("--threads `{value}`: expected a count >= 1"))?,
                )
            }
            other => return Err(format!("unknown option `{other}`\n\n{USAGE}").into()),
        }
    }
    if o.bench {
        if !o.settings.is_empty() {
            return Err("--bench runs its own grid: give no --set with it".into());
        }
        o.settings = BENCH_GRID
            .iter()
            .map(|s| grid::parse_setting(s))
            .collect::<Result<_>>()?;
    }
    let n = o.stop_time / o.step;
    if (n - n.round()).abs() > WHOLE_STEPS * n.round() {
        return Err(format!(
            "--stop-time {} is not a whole number of --step {} (stop time / step = {n})",
            o.stop_time, o.step
        )
        .into());
    }
    Ok(o)
}
