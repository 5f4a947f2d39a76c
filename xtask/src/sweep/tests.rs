//! Unit tests of the sweep's grid, command line and table; one end-to-end test through the
//! packaged .fmu (ignored in a plain `cargo test`; `cargo xtask test` runs it after packaging:
//! `HALFCAR_FMU=target/fmu/HalfCarSuspension.fmu cargo test -p xtask sweep -- --ignored`).

use super::grid::{self, Grid, Spec, Values};
use super::{cli, metrics, table, worker};
use crate::doc;
use crate::runner::{Runner, Value};

fn strings(args: &[&str]) -> Vec<String> {
    args.iter().map(|s| s.to_string()).collect()
}

fn spec(arg: &str) -> Spec {
    grid::parse_setting(arg).expect("a valid --set").spec
}

fn err_of<T: std::fmt::Debug>(r: crate::Result<T>) -> String {
    r.expect_err("an error").to_string()
}

#[test]
fn sweep_grid_parses_lists_and_ranges() {
    let s = grid::parse_setting(" damper_mode = 1, 3 ").unwrap();
    assert_eq!(s.name, "damper_mode");
    assert_eq!(s.spec, Spec::List(vec!["1".into(), "3".into()]));
    assert_eq!(
        spec("sprung_mass=1500:1900:50"),
        Spec::Range {
            start: "1500".into(),
            stop: "1900".into(),
            step: "50".into()
        }
    );
    assert_eq!(spec("sprung_mass=1700"), Spec::List(vec!["1700".into()]));
}

#[test]
fn sweep_grid_range_includes_stop_on_the_grid_and_does_not_drift() {
    let v = grid::real_values("vehicle_speed", &spec("v=2.5:27.5:0.25")).unwrap();
    assert_eq!(v.len(), 101);
    assert_eq!((v[0], v[100]), (2.5, 27.5));
    // 0.1 is not exact in binary: the k-th value is start + k·step, never a running sum
    // (which would give 0.30000000000000004 for the 4th value of 0:1:0.1 from 0.1+0.1+0.1).
    let tenths = grid::real_values("x", &spec("x=0:1:0.1")).unwrap();
    assert_eq!(tenths.len(), 11);
    for (k, x) in tenths.iter().enumerate() {
        assert_eq!(*x, k as f64 * 0.1, "value {k}");
    }
    assert_eq!(tenths[10], 1.0);
    // (0.3 − 0)/0.1 = 2.9999999999999996 in binary: stop still counts as on the grid.
    assert_eq!(
        grid::real_values("x", &spec("x=0:0.3:0.1")).unwrap().len(),
        4
    );
    // stop off the grid: the values stop below it.
    assert_eq!(
        grid::real_values("x", &spec("x=0:1:0.3")).unwrap(),
        vec![0.0, 0.3, 0.6, 0.3 * 3.0]
    );
    assert_eq!(grid::real_values("x", &spec("x=5:5:1")).unwrap(), vec![5.0]);
}

#[test]
fn sweep_grid_integer_values() {
    assert_eq!(
        grid::integer_values("m", &spec("m=1,3")).unwrap(),
        vec![1, 3]
    );
    assert_eq!(
        grid::integer_values("m", &spec("m=1:3:1")).unwrap(),
        vec![1, 2, 3]
    );
    assert_eq!(
        grid::integer_values("m", &spec("m=0:10:4")).unwrap(),
        vec![0, 4, 8]
    );
    assert!(err_of(grid::integer_values("damper_mode", &spec("m=1.5"))).contains("not an integer"));
    assert!(err_of(grid::integer_values("m", &spec("m=1:3:0.5"))).contains("not an integer"));
    assert!(err_of(grid::integer_values("m", &spec("m=1:2:1e10"))).contains("not an integer"));
}

#[test]
fn sweep_grid_syntax_errors_are_clear() {
    let parse = |a: &str| err_of(grid::parse_setting(a));
    assert!(parse("sprung_mass").contains("expected NAME=VALUES"));
    assert!(parse("=1,2").contains("no variable name"));
    assert!(parse("x=1:2").contains("start:stop:step"));
    assert!(parse("x=1:2:3:4").contains("start:stop:step"));
    assert!(parse("x=1,,2").contains("empty value"));
    let real = |a: &str| err_of(grid::real_values("x", &spec(a)));
    assert!(real("x=1:2:0").contains("step of a range must be > 0"));
    assert!(real("x=1:2:-1").contains("step of a range must be > 0"));
    assert!(real("x=3:2:1").contains("low to high"));
    assert!(real("x=abc").contains("`abc` is not a finite number"));
    assert!(real("x=inf").contains("not a finite number"));
    assert!(real("x=0:1:1e-9").contains("more than a sweep may hold"));
}

/// A model description with one variable of each kind the checks tell apart.
fn model() -> doc::ModelInfo {
    doc::parse(
        r#"<fmiModelDescription fmiVersion="2.0" modelName="m" guid="g">
  <CoSimulation modelIdentifier="m"/>
  <ModelVariables>
    <ScalarVariable name="sprung_mass" valueReference="1" causality="parameter" variability="tunable">
      <Real unit="kg" start="1700" min="0" max="1e5"/></ScalarVariable>
    <ScalarVariable name="damper_mode" valueReference="100" causality="parameter" variability="tunable">
      <Integer start="3" min="1" max="3"/></ScalarVariable>
    <ScalarVariable name="road_table" valueReference="200" causality="parameter" variability="fixed">
      <String start="bump_road.csv"/></ScalarVariable>
    <ScalarVariable name="vehicle_speed" valueReference="26" causality="input">
      <Real unit="m/s" start="11" min="0"/></ScalarVariable>
    <ScalarVariable name="body_heave" valueReference="40" causality="output">
      <Real unit="m"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure/>
</fmiModelDescription>"#,
    )
    .expect("a valid model description")
}

fn build(args: &[&str]) -> crate::Result<Grid> {
    let settings: Vec<_> = args
        .iter()
        .map(|a| grid::parse_setting(a))
        .collect::<crate::Result<_>>()?;
    grid::build(&settings, &model())
}

#[test]
fn sweep_grid_is_checked_against_the_model() {
    let unknown = err_of(build(&["sprung_mas=1700"]));
    assert!(
        unknown.contains("sprung_mas: no such variable"),
        "{unknown}"
    );
    assert!(
        unknown.contains("sprung_mass, damper_mode, vehicle_speed"),
        "{unknown}"
    );
    let output = err_of(build(&["body_heave=0"]));
    assert!(
        output.contains("continuous output") && output.contains("parameters and inputs only"),
        "{output}"
    );
    assert!(err_of(build(&["road_table=1"])).contains("is a String"));
    let above = err_of(build(&["sprung_mass=1500,2e5"]));
    assert!(
        above.contains("200000 kg is above its declared max 100000 kg"),
        "{above}"
    );
    assert!(err_of(build(&["damper_mode=0:3:1"])).contains("0 is below its declared min 1"));
    assert!(err_of(build(&["vehicle_speed=-1"])).contains("below its declared min 0"));
    assert!(err_of(build(&["damper_mode=2.5"])).contains("not an integer"));
    assert!(err_of(build(&["damper_mode=1", "damper_mode=3"])).contains("given twice"));
    assert!(
        err_of(build(&["sprung_mass=0:9999:1", "vehicle_speed=0:9999:1"]))
            .contains("more than 10000000 runs")
    );
}

#[test]
fn sweep_grid_order_is_first_axis_slowest() {
    let g = build(&["damper_mode=1,3", "vehicle_speed=2.5:3:0.25"]).unwrap();
    assert_eq!(g.len(), 6);
    assert_eq!(g.axes[0].values, Values::Integer(vec![1, 3]));
    let points: Vec<(Value, Value)> = (0..g.len())
        .map(|i| {
            let s = g.starts(i);
            assert_eq!((s[0].vr, s[1].vr), (100, 26), "set in axis order");
            (s[0].value, s[1].value)
        })
        .collect();
    let expected: Vec<(Value, Value)> = [1, 3]
        .iter()
        .flat_map(|m| [2.5, 2.75, 3.0].map(|v| (Value::Integer(*m), Value::Real(v))))
        .collect();
    assert_eq!(points, expected);
    assert_eq!(g.describe(4), "run 4 (damper_mode=3, vehicle_speed=2.75)");
    // No axis: one run with every default.
    assert_eq!(build(&[]).unwrap().len(), 1);
}

#[test]
fn sweep_runs_are_taken_parameters_slowest_and_inputs_fastest() {
    // Grid order: vehicle_speed (an input) slowest, sprung_mass fastest.
    let g = build(&[
        "vehicle_speed=5,10,15",
        "damper_mode=1,3",
        "sprung_mass=1500,1600",
    ])
    .unwrap();
    let order: Vec<usize> = (0..g.len()).map(|k| g.run_at(k)).collect();
    let mut sorted = order.clone();
    sorted.sort_unstable();
    assert_eq!(sorted, (0..g.len()).collect::<Vec<_>>(), "a permutation");
    let point = |i: usize| g.starts(i).into_iter().map(|s| s.value).collect::<Vec<_>>();
    // Taken: damper_mode slowest, then sprung_mass, vehicle_speed fastest.
    let expected: Vec<Vec<Value>> = [1, 3]
        .iter()
        .flat_map(|&m| {
            [1500.0, 1600.0].iter().flat_map(move |&kg| {
                [5.0, 10.0, 15.0].map(|v| vec![Value::Real(v), Value::Integer(m), Value::Real(kg)])
            })
        })
        .collect();
    assert_eq!(
        order.iter().map(|&i| point(i)).collect::<Vec<_>>(),
        expected
    );
    // Parameters only: grid order itself.
    let p = build(&["damper_mode=1,3", "sprung_mass=1500,1600"]).unwrap();
    assert_eq!(
        (0..4).map(|k| p.run_at(k)).collect::<Vec<_>>(),
        [0, 1, 2, 3]
    );
}

#[test]
fn sweep_cli_defaults_and_errors() {
    let o = cli::parse(&strings(&["--set", "damper_mode=1,3", "--stop-time", "2"])).unwrap();
    assert_eq!((o.stop_time, o.step, o.bench), (2.0, 1e-3, false));
    assert_eq!(o.settings.len(), 1);
    let e = |a: &[&str]| err_of(cli::parse(&strings(a)));
    assert!(e(&["--stop-time", "1.0005"]).contains("not a whole number of --step"));
    assert!(e(&["--step", "0"]).contains("positive number of seconds"));
    assert!(e(&["--step"]).contains("needs a value"));
    assert!(e(&["--threads", "0"]).contains("count >= 1"));
    assert!(e(&["--sett", "x=1"]).contains("unknown option `--sett`"));
    assert!(e(&["--bench", "--set", "x=1"]).contains("give no --set"));
}

#[test]
fn sweep_bench_grid_has_ten_thousand_runs() {
    let o = cli::parse(&strings(&["--bench"])).unwrap();
    assert_eq!((o.stop_time, o.step), (5.0, 1e-3));
    let counts: Vec<usize> = o
        .settings
        .iter()
        .map(|s| match s.name.as_str() {
            "damper_mode" => grid::integer_values(&s.name, &s.spec).unwrap().len(),
            _ => grid::real_values(&s.name, &s.spec).unwrap().len(),
        })
        .collect();
    assert_eq!(counts, vec![2, 100, 50]);
}

#[test]
fn sweep_table_rows_read_back_exactly_and_failures_keep_their_row() {
    let g = build(&["damper_mode=1,3"]).unwrap();
    let third = 0.1 + 0.2; // 0.30000000000000004: needs all 17 digits to read back
    let outcomes: Vec<worker::Outcome> = vec![
        Ok(vec![third, 1e-300, 5.0, 0.0, 1.0, 2.0, 3.0, 4.0]),
        Err("run 1 (damper_mode=3): fmi2DoStep at t = 0.5 s returned Error, \"x\"".into()),
    ];
    let text = table::render(&g, &outcomes);
    let lines: Vec<&str> = text.lines().collect();
    let header = format!("damper_mode,{},error", metrics::KEYS.join(","));
    assert_eq!(lines[0], header);
    let row: Vec<&str> = lines[1].split(',').collect();
    assert_eq!(row.len(), 2 + metrics::KEYS.len());
    assert_eq!(row[0], "1");
    assert_eq!(row[1].parse::<f64>().unwrap().to_bits(), third.to_bits());
    assert_eq!(row[2].parse::<f64>().unwrap(), 1e-300);
    assert_eq!(row[9], "", "no error");
    assert_eq!(
        lines[2],
        format!(
            "3{},\"run 1 (damper_mode=3): fmi2DoStep at t = 0.5 s returned Error, \"\"x\"\"\"",
            ",".repeat(metrics::KEYS.len())
        )
    );
}

#[test]
fn sweep_metrics_signals_cover_every_metric() {
    // Each sweep metric computed on a run that recorded only metrics::signals() (the columns
    // the sweep asks the FMU for): a missing column would panic here, not in a worker.
    let names = metrics::signals();
    let series = crate::runner::Series {
        time: vec![0.0, 1.0, 2.0],
        names: names.clone(),
        columns: names.iter().map(|_| vec![0.0, -2.0, 1.0]).collect(),
    };
    let v = metrics::compute(&series);
    assert_eq!(v.len(), metrics::KEYS.len());
    // peak, RMS, final value and settling time of [0, -2, 1], computed by hand:
    let rms = (5.0_f64 / 3.0).sqrt();
    assert_eq!(v, vec![2.0, rms, 2.0, rms, 1.0, 1.0, 2.0, 2.0]);
}

// ------------------------------------------------------------------ through the .fmu

fn fmu_path() -> std::path::PathBuf {
    // cargo runs tests in xtask/: a relative $HALFCAR_FMU means one from the workspace root.
    let path = crate::workspace_root().join(
        std::env::var_os("HALFCAR_FMU")
            .unwrap_or_else(|| "target/fmu/HalfCarSuspension.fmu".into()),
    );
    assert!(
        path.is_file(),
        "FMU not found at {}: run `cargo xtask fmu` first (or set HALFCAR_FMU)",
        path.display()
    );
    path
}

/// One run written out here call by call, as a host would, on a fresh instance: the outputs
/// the sweep metrics read, at every communication point.
fn single_run(fmu: &std::path::Path, mode: i32, speed: f64, stop: f64, step: f64) -> Vec<f64> {
    use fmi::fmi2::import::Fmi2Import;
    use fmi::fmi2::instance::{CoSimulation, Common};
    use fmi::traits::FmiImport;
    let import: Fmi2Import = fmi::import::from_path(fmu).unwrap();
    let md = import.model_description();
    let vr = |n: &str| md.model_variable_by_name(n).unwrap().value_reference;
    // Whatever the sweep records; the figures below pick their columns by name.
    let names = metrics::signals();
    let outputs: Vec<u32> = names.iter().map(|n| vr(n)).collect();
    let mut cs = import.instantiate_cs("single", false, false).unwrap();
    cs.set_integer(&[vr("damper_mode")], &[mode]).unwrap();
    cs.set_real(&[vr("vehicle_speed")], &[speed]).unwrap();
    cs.setup_experiment(None, 0.0, Some(stop)).unwrap();
    Common::enter_initialization_mode(&mut cs).unwrap();
    Common::exit_initialization_mode(&mut cs).unwrap();
    let n = (stop / step).round() as usize;
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    let mut time = Vec::new();
    let mut y = vec![0.0; names.len()];
    for k in 0..=n {
        // The documented call sequence: point k is stop·k/n, the step the difference.
        let t = stop * k as f64 / n as f64;
        if k > 0 {
            let t0 = stop * (k - 1) as f64 / n as f64;
            cs.do_step(t0, t - t0, true).unwrap();
        }
        cs.get_real(&outputs, &mut y).unwrap();
        time.push(t);
        for (c, v) in cols.iter_mut().zip(&y) {
            c.push(*v);
        }
    }
    // The figures, each written out here from its definition in the demo's metrics.csv.
    let peak = |x: &[f64]| x.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    let rms = |x: &[f64]| (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt();
    let col = |n: &str| &cols[names.iter().position(|m| *m == n).unwrap()][..];
    let heave = col("body_heave");
    let band = 0.02 * peak(heave);
    let settle = heave
        .iter()
        .rposition(|v| v.abs() > band)
        .map_or(0.0, |i| time[i]);
    vec![
        peak(col("body_heave_acceleration")),
        rms(col("body_heave_acceleration")),
        peak(col("body_pitch_acceleration")),
        rms(col("body_pitch_acceleration")),
        *col("weighted_rms_heave_acceleration").last().unwrap(),
        *col("vibration_dose_value").last().unwrap(),
        peak(col("suspension_deflection_front")).max(peak(col("suspension_deflection_rear"))),
        settle,
    ]
}

/// A 2 × 2 sweep of 1 s on two threads (instances reset between runs) gives, row by row, the
/// figures of a single run of the same settings on a fresh instance. Exact equality: the same
/// binary, the same calls with the same arguments and the same arithmetic in the same order,
/// so any difference is a bug (a row for the wrong grid point, state left over by fmi2Reset).
#[test]
#[ignore = "needs the packaged FMU: cargo xtask fmu, then cargo test -p xtask sweep -- --ignored"]
fn sweep_rows_equal_single_runs_through_the_importer() {
    let fmu = fmu_path();
    let (stop, step) = (1.0, 1e-3);
    let args = ["damper_mode=1,3", "vehicle_speed=5,20"];
    let settings: Vec<_> = args
        .iter()
        .map(|a| grid::parse_setting(a).unwrap())
        .collect();
    let g = grid::build(&settings, &doc::read_fmu(&fmu).unwrap()).unwrap();
    let runner = Runner::recording(&fmu, &metrics::signals(), &[]).unwrap();
    let timing = worker::Timing {
        stop_time: stop,
        step,
    };
    // Two threads for four runs: each thread's instance is reset and reused for its later runs.
    let outcomes = worker::run_all(&runner, &g, timing, 2);
    let mut i = 0;
    for mode in [1, 3] {
        for speed in [5.0, 20.0] {
            let row = outcomes[i].as_ref().expect("the run succeeds");
            let single = single_run(&fmu, mode, speed, stop, step);
            assert_eq!(row, &single, "run {i}: damper_mode {mode}, {speed} m/s");
            i += 1;
        }
    }
    // The same grid on one thread, where one instance runs all four after resets.
    assert_eq!(worker::run_all(&runner, &g, timing, 1), outcomes);
}

/// A run the FMU refuses (an unsprung mass of 0, inside the declared bounds but not a car)
/// is a row with the FMU's error, and the runs after it on the same thread still succeed.
#[test]
#[ignore = "needs the packaged FMU: cargo xtask fmu, then cargo test -p xtask sweep -- --ignored"]
fn sweep_failed_run_is_a_row_not_a_crash() {
    let fmu = fmu_path();
    let settings = vec![grid::parse_setting("unsprung_mass_front=0,100").unwrap()];
    let g = grid::build(&settings, &doc::read_fmu(&fmu).unwrap()).unwrap();
    crate::runner::init_logging(); // the FMU's reason reaches the error through the logger
    let runner = Runner::recording(&fmu, &metrics::signals(), &[]).unwrap();
    let timing = worker::Timing {
        stop_time: 0.2,
        step: 1e-3,
    };
    let outcomes = worker::run_all(&runner, &g, timing, 1);
    let e = outcomes[0]
        .as_ref()
        .expect_err("a wheel without mass is refused");
    assert!(
        e.contains("unsprung_mass_front=0")
            && e.contains("fmi2ExitInitializationMode")
            && e.contains("unsprung_mass_front = 0 is invalid"),
        "{e}"
    );
    let ok = outcomes[1]
        .as_ref()
        .expect("the next run on a new instance succeeds");
    assert!(ok.iter().all(|v| v.is_finite()));
    assert!(
        table::render(&g, &outcomes)
            .lines()
            .nth(1)
            .unwrap()
            .contains("returned Error")
    );
}
