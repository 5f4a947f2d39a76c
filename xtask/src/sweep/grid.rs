//! The sweep's grid: `--set name=values` arguments parsed into axes, checked against the
//! .fmu's modelDescription.xml, and enumerated in grid order (the first axis varies slowest,
//! the last fastest). sweep/grid.py implements the same rules for the Dask sweep.

use crate::Result;
use crate::doc::{ModelInfo, Variable};
use crate::runner::{Start, Value};

/// Most runs a grid may hold: beyond this a typo (a step of 1e-9) is far likelier than intent.
pub const MAX_RUNS: usize = 10_000_000;

/// Slack on a range's last index, in steps: `stop` counts as on the grid when it lies within
/// 1e-9 of a step of `start + k·step` (decimal steps such as 0.1 are not exact in binary).
const ON_GRID: f64 = 1e-9;

/// What the user wrote after `name=`: a comma-separated list or an inclusive range.
#[derive(Debug, Clone, PartialEq)]
pub enum Spec {
    /// `a,b,c` (one value is a list of one).
    List(Vec<String>),
    /// `start:stop:step`.
    Range {
        /// First value.
        start: String,
        /// Last value, included when it lies on the grid.
        stop: String,
        /// Increment, > 0.
        step: String,
    },
}

/// One `--set` argument before it is checked against the model.
#[derive(Debug, Clone, PartialEq)]
pub struct Setting {
    /// Variable name.
    pub name: String,
    /// Its values as written.
    pub spec: Spec,
}

/// The values of one axis, typed as the variable is.
#[derive(Debug, Clone, PartialEq)]
pub enum Values {
    /// Values of a `Real` variable.
    Real(Vec<f64>),
    /// Values of an `Integer` variable.
    Integer(Vec<i32>),
}

impl Values {
    /// Number of values.
    pub fn len(&self) -> usize {
        match self {
            Self::Real(v) => v.len(),
            Self::Integer(v) => v.len(),
        }
    }

    /// Value `i` as an FMI value.
    pub fn get(&self, i: usize) -> Value {
        match self {
            Self::Real(v) => Value::Real(v[i]),
            Self::Integer(v) => Value::Integer(v[i]),
        }
    }
}

/// One dimension of the grid: a variable and its values.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// Variable name (a CSV column).
    pub name: String,
    /// Its value reference.
    pub vr: u32,
    /// Its values in order.
    pub values: Values,
    /// Whether the variable is an input (else a parameter): see [`Grid::run_at`].
    pub input: bool,
}

/// Every combination of the axes' values.
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    /// Axes in command-line order.
    pub axes: Vec<Axis>,
}

impl Grid {
    /// Number of runs (the product of the axes' lengths; 1 for no axes).
    pub fn len(&self) -> usize {
        self.axes.iter().map(|a| a.values.len()).product()
    }

    /// The start values of run `i` in grid order, in axis order (the order they are set in).
    pub fn starts(&self, i: usize) -> Vec<Start> {
        let mut rest = i;
        let mut out: Vec<Start> = self
            .axes
            .iter()
            .rev()
            .map(|a| {
                let n = a.values.len();
                let s = Start {
                    vr: a.vr,
                    value: a.values.get(rest % n),
                };
                rest /= n;
                s
            })
            .collect();
        out.reverse();
        out
    }

    /// The grid index of the `k`-th run the workers take: the parameters' axes vary slowest
    /// and the inputs' fastest, each group in axis order. An FMU derives its designs from
    /// parameters at initialisation and may keep them across fmi2Reset while they stay equal
    /// (this FMU keeps its last LQR design), so runs that share every parameter go one after
    /// another. A permutation of `0..len()`: the table stays in grid order.
    pub fn run_at(&self, k: usize) -> usize {
        let params = self.axes.iter().enumerate().filter(|(_, a)| !a.input);
        let inputs = self.axes.iter().enumerate().filter(|(_, a)| a.input);
        let mut digits = vec![0; self.axes.len()];
        let mut rest = k;
        for (i, a) in params.chain(inputs).collect::<Vec<_>>().into_iter().rev() {
            let n = a.values.len();
            digits[i] = rest % n;
            rest /= n;
        }
        digits
            .iter()
            .zip(&self.axes)
            .fold(0, |index, (d, a)| index * a.values.len() + d)
    }

    /// Run `i` for a person: `run 7 (damper_mode=3, vehicle_speed=2.75)`.
    pub fn describe(&self, i: usize) -> String {
        let values: Vec<String> = self
            .axes
            .iter()
            .zip(self.starts(i))
            .map(|(a, s)| format!("{}={}", a.name, text(s.value)))
            .collect();
        format!("run {i} ({})", values.join(", "))
    }
}

/// A value as the CSV writes it: Rust's shortest round-trip form (`{}`), which reads back
/// to the same f64.
pub fn text(v: Value) -> String {
    match v {
        Value::Real(x) => format!("{x}"),
        Value::Integer(i) => format!("{i}"),
    }
}

/// Parses `name=values` (the argument after `--set`).
pub fn parse_setting(arg: &str) -> Result<Setting> {
    let (name, spec) = arg
        .split_once('=')
        .ok_or_else(|| format!("--set `{arg}`: expected NAME=VALUES (a,b,c or start:stop:step)"))?;
    let name = name.trim();
    if name.is_empty() {
        return Err(format!("--set `{arg}`: no variable name before `=`").into());
    }
    let spec = spec.trim();
    let spec = if spec.contains(':') {
        let parts: Vec<&str> = spec.split(':').map(str::trim).collect();
        let [start, stop, step] = parts[..] else {
            return Err(format!(
                "--set {name}: range `{spec}` must be start:stop:step (three numbers)"
            )
            .into());
        };
        Spec::Range {
            start: start.into(),
            stop: stop.into(),
            step: step.into(),
        }
    } else {
        let items: Vec<String> = spec.split(',').map(|s| s.trim().to_string()).collect();
        if items.iter().any(String::is_empty) {
            return Err(format!("--set {name}: empty value in list `{spec}`").into());
        }
        Spec::List(items)
    };
    Ok(Setting {
        name: name.into(),
        spec,
    })
}

/// A finite f64, or an error naming the variable.
fn real(name: &str, text: &str) -> Result<f64> {
    match text.parse::<f64>() {
        Ok(x) if x.is_finite() => Ok(x),
        _ => Err(format!("--set {name}: `{text}` is not a finite number").into()),
    }
}

/// An i32, or an error naming the variable (`1.5` for an Integer is an error, not a rounding).
fn integer(name: &str, text: &str) -> Result<i64> {
    text.parse::<i32>().map(i64::from).map_err(|_| {
        format!("--set {name}: `{text}` is not an integer, and {name} is an Integer").into()
    })
}

/// Checks that a range's step is positive and that it runs from low to high.
fn check_range(name: &str, step_positive: bool, ordered: bool) -> Result<()> {
    if !step_positive {
        return Err(format!("--set {name}: the step of a range must be > 0").into());
    }
    if !ordered {
        return Err(format!("--set {name}: a range runs from low to high (start <= stop)").into());
    }
    Ok(())
}

/// Fails when an axis alone would exceed [`MAX_RUNS`].
fn check_count(name: &str, count: f64) -> Result<()> {
    if count > MAX_RUNS as f64 {
        return Err(format!(
            "--set {name}: {count:.0} values, more than a sweep may hold ({MAX_RUNS})"
        )
        .into());
    }
    Ok(())
}

/// The values of `spec` for a `Real` variable: lists as written, ranges as start + k·step.
pub fn real_values(name: &str, spec: &Spec) -> Result<Vec<f64>> {
    match spec {
        Spec::List(items) => items.iter().map(|t| real(name, t)).collect(),
        Spec::Range { start, stop, step } => {
            let (a, b, h) = (real(name, start)?, real(name, stop)?, real(name, step)?);
            check_range(name, h > 0.0, a <= b)?;
            let last = ((b - a) / h + ON_GRID).floor();
            check_count(name, last + 1.0)?;
            // From k, not accumulated, so the 100th value carries no drift of 99 additions.
            Ok((0..=last as usize).map(|k| a + k as f64 * h).collect())
        }
    }
}

/// The values of `spec` for an `Integer` variable.
pub fn integer_values(name: &str, spec: &Spec) -> Result<Vec<i32>> {
    let narrow = |x: i64| {
        i32::try_from(x).map_err(|_| -> crate::Error {
            format!("--set {name}: {x} does not fit an FMI Integer").into()
        })
    };
    match spec {
        Spec::List(items) => items
            .iter()
            .map(|t| integer(name, t).and_then(narrow))
            .collect(),
        Spec::Range { start, stop, step } => {
            let (a, b, h) = (
                integer(name, start)?,
                integer(name, stop)?,
                integer(name, step)?,
            );
            check_range(name, h > 0, a <= b)?;
            let last = (b - a) / h;
            check_count(name, (last + 1) as f64)?;
            (0..=last).map(|k| narrow(a + k * h)).collect()
        }
    }
}

/// Why `v` cannot be swept, or None when it can: parameters (fixed or tunable) and inputs,
/// of type Real or Integer.
fn unsweepable(v: &Variable) -> Option<String> {
    let settable = (v.causality == "parameter"
        && (v.variability == "fixed" || v.variability == "tunable"))
        || v.causality == "input";
    if !settable {
        return Some(format!(
            "{} is a {} {} variable; a sweep sets parameters and inputs only",
            v.name, v.variability, v.causality
        ));
    }
    if v.kind != "Real" && v.kind != "Integer" {
        return Some(format!(
            "{} is a {}; a sweep sets Real and Integer variables only",
            v.name, v.kind
        ));
    }
    None
}

/// The names a sweep can set, for error messages.
fn sweepable_names(md: &ModelInfo) -> String {
    md.variables
        .iter()
        .filter(|v| unsweepable(v).is_none())
        .map(|v| v.name.as_str())
        .collect::<Vec<_>>()
        .join(", ")
}

/// Fails when a value lies outside the variable's declared `min`/`max`.
fn check_bounds(v: &Variable, values: &[f64]) -> Result<()> {
    let unit = v
        .unit
        .as_deref()
        .map(|u| format!(" {u}"))
        .unwrap_or_default();
    let bound = |b: &Option<String>| -> Result<Option<f64>> {
        b.as_deref()
            .map(|t| {
                t.trim().parse::<f64>().map_err(|_| -> crate::Error {
                    format!("modelDescription.xml: {} has a bad bound `{t}`", v.name).into()
                })
            })
            .transpose()
    };
    let (min, max) = (bound(&v.min)?, bound(&v.max)?);
    for &x in values {
        if let Some(lo) = min.filter(|lo| x < *lo) {
            return Err(format!(
                "--set {}: {x}{unit} is below its declared min {lo}{unit}",
                v.name
            )
            .into());
        }
        if let Some(hi) = max.filter(|hi| x > *hi) {
            return Err(format!(
                "--set {}: {x}{unit} is above its declared max {hi}{unit}",
                v.name
            )
            .into());
        }
    }
    Ok(())
}

/// The axis of variable `name` of `md` over `values`: the variable settable, of the values'
/// type, every value inside its declared bounds.
pub fn axis(md: &ModelInfo, name: &str, values: Values) -> Result<Axis> {
    let v = md
        .variable(name)
        .ok_or_else(|| format!("modelDescription.xml has no variable {name}"))?;
    if let Some(why) = unsweepable(v) {
        return Err(format!("--set {name}: {why}").into());
    }
    match &values {
        Values::Integer(ints) if v.kind == "Integer" => {
            check_bounds(v, &ints.iter().map(|&i| f64::from(i)).collect::<Vec<_>>())?
        }
        Values::Real(reals) if v.kind == "Real" => check_bounds(v, reals)?,
        _ => return Err(format!("--set {name}: values of the wrong type for a {}", v.kind).into()),
    }
    let vr: u32 = v.value_reference.parse().map_err(|_| {
        format!(
            "modelDescription.xml: {} has a bad valueReference `{}`",
            v.name, v.value_reference
        )
    })?;
    Ok(Axis {
        name: name.into(),
        vr,
        values,
        input: v.causality == "input",
    })
}

/// The grid of `settings` on the model `md`: every name known and settable, typed values,
/// inside the declared bounds, no name twice, at most [`MAX_RUNS`] runs.
pub fn build(settings: &[Setting], md: &ModelInfo) -> Result<Grid> {
    let mut axes: Vec<Axis> = Vec::new();
    for s in settings {
        let Some(v) = md.variable(&s.name) else {
            return Err(format!(
                "--set {}: no such variable in modelDescription.xml; a sweep can set: {}",
                s.name,
                sweepable_names(md)
            )
            .into());
        };
        // Before the values: `road_table=abc` is refused for its type, not for `abc`.
        if let Some(why) = unsweepable(v) {
            return Err(format!("--set {}: {why}", s.name).into());
        }
        if axes.iter().any(|a| a.name == s.name) {
            return Err(format!("--set {}: given twice", s.name).into());
        }
        let values = if v.kind == "Integer" {
            Values::Integer(integer_values(&s.name, &s.spec)?)
        } else {
            Values::Real(real_values(&s.name, &s.spec)?)
        };
        axes.push(axis(md, &s.name, values)?);
    }
    let runs = axes
        .iter()
        .try_fold(1_usize, |n, a| n.checked_mul(a.values.len()))
        .filter(|n| *n <= MAX_RUNS);
    match runs {
        Some(_) => Ok(Grid { axes }),
        None => Err(format!("the grid holds more than {MAX_RUNS} runs").into()),
    }
}
