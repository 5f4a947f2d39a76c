//! The packaged FMU driven by the Rust `fmi` 0.8 importer, in Co-Simulation and Model Exchange.
//!
//! These tests need the packaged `.fmu`, which `cargo test` does not build: they are
//! `#[ignore]`d in a plain `cargo test` and run explicitly after packaging:
//!
//! ```text
//! cargo xtask fmu
//! HALFCAR_FMU=target/fmu/HalfCarSuspension.fmu cargo test --test importer -- --ignored
//! ```
//!
//! The FMU is `$HALFCAR_FMU`, else `target/fmu/HalfCarSuspension.fmu` under the workspace.
//! If it is missing the tests FAIL (they never skip silently).
//!
//! Expected figures quoted below come from the independent Python reference model
//! (`tests/python/reference.py`: scipy DOP853 at rtol 1e-10 of DESIGN 3.1 + 3.3), not from
//! the FMU.

use std::path::{Path, PathBuf};

use fmi::EventFlags;
use fmi::fmi2::import::Fmi2Import;
use fmi::fmi2::instance::{CoSimulation, Common, InstanceCS, InstanceME, ModelExchange};
use fmi::traits::FmiImport;

const SPEED: f64 = 40.0 / 3.6; // m/s
const STOP: f64 = 2.0; // s
const H_CS: f64 = 1e-3; // communication step, s
const SELF_TUNING: i32 = 3;
const PASSIVE: i32 = 1;
/// Time at which the front wheel reaches the bump (x = 1.0 m) at 40 km/h.
const T_BUMP: f64 = 1.0 / SPEED;

fn fmu_path() -> PathBuf {
    match std::env::var_os("HALFCAR_FMU") {
        Some(p) => PathBuf::from(p),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("target/fmu/HalfCarSuspension.fmu"),
    }
}

fn import() -> Fmi2Import {
    let path = fmu_path();
    assert!(
        path.is_file(),
        "FMU not found at {}: run `cargo xtask fmu` first (or set HALFCAR_FMU to the .fmu)",
        path.display()
    );
    fmi::import::from_path(&path)
        .unwrap_or_else(|e| panic!("fmi 0.8 cannot import {}: {e}", path.display()))
}

fn vr(import: &Fmi2Import, name: &str) -> u32 {
    import
        .model_description()
        .model_variable_by_name(name)
        .unwrap_or_else(|_| panic!("variable {name} not in modelDescription.xml"))
        .value_reference
}

/// Outputs sampled by both runs, in this order.
const OUTPUTS: [&str; 7] = [
    "body_heave",
    "body_pitch",
    "wheel_displacement_front",
    "wheel_displacement_rear",
    "body_heave_acceleration",
    "suspension_deflection_front",
    "road_height_front",
];
const I_HEAVE_ACC: usize = 4;
const I_ROAD: usize = 6;

struct Vrs {
    outputs: Vec<u32>,
    speed: u32,
    mode: u32,
    distance: u32,
}

fn vrs(import: &Fmi2Import) -> Vrs {
    Vrs {
        outputs: OUTPUTS.iter().map(|n| vr(import, n)).collect(),
        speed: vr(import, "vehicle_speed"),
        mode: vr(import, "damper_mode"),
        distance: vr(import, "distance_travelled"),
    }
}

fn read<I: Common>(inst: &mut I, v: &Vrs) -> Vec<f64> {
    let mut out = vec![0.0; v.outputs.len()];
    inst.get_real(&v.outputs, &mut out)
        .expect("fmi2GetReal outputs");
    out
}

/// Co-Simulation run at 1 ms for 2 s; returns (time, outputs) at every communication point.
fn run_cs(import: &Fmi2Import, mode: i32) -> Vec<(f64, Vec<f64>)> {
    let v = vrs(import);
    let mut cs: InstanceCS = import
        .instantiate_cs("importer_cs", false, false)
        .expect("fmi2Instantiate (CS)");
    assert_eq!(Common::get_version(&cs), "2.0");
    assert_eq!(cs.get_types_platform(), "default");
    cs.setup_experiment(None, 0.0, Some(STOP))
        .expect("fmi2SetupExperiment");
    cs.set_integer(&[v.mode], &[mode]).expect("set damper_mode");
    cs.set_real(&[v.speed], &[SPEED])
        .expect("set vehicle_speed");
    Common::enter_initialization_mode(&mut cs).expect("fmi2EnterInitializationMode");
    Common::exit_initialization_mode(&mut cs).expect("fmi2ExitInitializationMode");
    let n = (STOP / H_CS).round() as usize;
    let mut rows = vec![(0.0, read(&mut cs, &v))];
    for k in 0..n {
        let t = k as f64 * H_CS;
        // the last step is chosen to end exactly on STOP
        let h = if k + 1 == n { STOP - t } else { H_CS };
        cs.do_step(t, h, true)
            .unwrap_or_else(|e| panic!("fmi2DoStep at t = {t}: {e}"));
        let t_end = if k + 1 == n {
            STOP
        } else {
            (k + 1) as f64 * H_CS
        };
        let y = read(&mut cs, &v);
        assert!(
            y.iter().all(|x| x.is_finite()),
            "non-finite output at t = {t_end}: {y:?}"
        );
        rows.push((t_end, y));
    }
    // the FMU's own clock landed on STOP: distance_travelled = integral of V dt = V * 2 s
    let mut dist = [0.0];
    cs.get_real(&[v.distance], &mut dist)
        .expect("get distance_travelled");
    assert!(
        (dist[0] - SPEED * STOP).abs() <= 1e-9 * SPEED * STOP,
        "distance_travelled {} != V * t_stop {}",
        dist[0],
        SPEED * STOP
    );
    // and stepping past the stop time that was set is an error (DESIGN 5)
    assert!(
        cs.do_step(STOP, H_CS, true).is_err(),
        "a step past stopTime was accepted"
    );
    rows
}

fn peak(rows: &[(f64, Vec<f64>)], i: usize) -> f64 {
    rows.iter().map(|(_, y)| y[i].abs()).fold(0.0, f64::max)
}

fn at(rows: &[(f64, Vec<f64>)], t: f64) -> &Vec<f64> {
    let k = (t / H_CS).round() as usize;
    assert!((rows[k].0 - t).abs() < 1e-12);
    &rows[k].1
}

#[test]
#[ignore = "needs the packaged FMU: cargo xtask fmu, then cargo test --test importer -- --ignored"]
fn co_simulation_self_tuning_40kmh() {
    let import = import();
    let rows = run_cs(&import, SELF_TUNING);
    assert_eq!(rows.len(), 2001);
    assert_eq!(rows.last().unwrap().0, STOP);
    // road: flat before the bump, 0.1 sin(pi (x - 1)/0.6) on it (x = V t): at t = 0.1 s,
    // x = 1.111 m and y = 0.054951 m; the 1 mm table is exact to 3.4e-8 m.
    assert_eq!(at(&rows, 0.08)[I_ROAD], 0.0);
    let y = at(&rows, 0.1)[I_ROAD];
    assert!(
        (y - 0.054951).abs() < 1e-5,
        "road_height_front(0.1 s) = {y}"
    );
    // body acceleration: well away from zero once the wheel is on the bump
    let a = at(&rows, 0.1)[I_HEAVE_ACC];
    assert!(a.abs() > 0.5, "body_heave_acceleration(0.1 s) = {a}");
    // peak over 2 s: reference 1.76407 m/s2 (at t = 0.179 s); 2 % as in the FMPy tests
    let p = peak(&rows, I_HEAVE_ACC);
    assert!(
        (p - 1.76407).abs() <= 0.02 * 1.76407,
        "peak body_heave_acceleration {p}, reference 1.76407"
    );
}

#[test]
#[ignore = "needs the packaged FMU: cargo xtask fmu, then cargo test --test importer -- --ignored"]
fn co_simulation_passive_40kmh() {
    let import = import();
    let rows = run_cs(&import, PASSIVE);
    // passive: nothing moves until the front wheel reaches the bump at t = 0.09 s ...
    for (t, y) in rows.iter().filter(|(t, _)| *t < T_BUMP - 1e-9) {
        assert!(
            y[I_HEAVE_ACC].abs() < 1e-12,
            "body_heave_acceleration({t}) = {} before the bump",
            y[I_HEAVE_ACC]
        );
    }
    // ... then it does: reference 0.30269 m/s2 at t = 0.1 s, 2.00466 at 0.12 s
    let a = at(&rows, 0.1)[I_HEAVE_ACC];
    assert!(
        (a - 0.302694).abs() <= 0.01 * 0.302694,
        "body_heave_acceleration(0.1 s) = {a}, reference 0.302694"
    );
    let a = at(&rows, 0.12)[I_HEAVE_ACC];
    assert!(
        (a - 2.004662).abs() <= 0.005 * 2.004662,
        "body_heave_acceleration(0.12 s) = {a}, reference 2.004662"
    );
    // peak over 2 s: reference 2.84630 m/s2 (t = 0.376 s); 0.5 % as in the FMPy tests
    let p = peak(&rows, I_HEAVE_ACC);
    assert!(
        (p - 2.84630).abs() <= 0.005 * 2.84630,
        "peak body_heave_acceleration {p}, reference 2.84630"
    );
}

/// Event iteration after initialisation or a state event (FMI 2.0 ME, section 3.2.2).
fn event_iteration(me: &mut InstanceME, x: &mut [f64]) {
    let mut flags = EventFlags::default();
    loop {
        flags.reset();
        me.new_discrete_states(&mut flags)
            .expect("fmi2NewDiscreteStates");
        assert!(!flags.terminate_simulation, "FMU asked to terminate");
        if !flags.discrete_states_need_update {
            break;
        }
    }
    ModelExchange::enter_continuous_time_mode(me).expect("fmi2EnterContinuousTimeMode");
    if flags.values_of_continuous_states_changed {
        me.get_continuous_states(x)
            .expect("fmi2GetContinuousStates");
    }
}

/// Model Exchange with a classical RK4 loop written here (h = 0.1 ms, events handled at the
/// end of the step in which an indicator changes sign), compared with the CS run.
#[test]
#[ignore = "needs the packaged FMU: cargo xtask fmu, then cargo test --test importer -- --ignored"]
fn model_exchange_rk4_matches_co_simulation() {
    let import = import();
    let cs_rows = run_cs(&import, SELF_TUNING);
    let v = vrs(&import);
    let nx = import.model_description().num_states();
    let ni = import.model_description().num_event_indicators();
    assert!(
        nx >= 9,
        "expected >= 9 continuous states (8 mechanical + distance), got {nx}"
    );

    let mut me: InstanceME = import
        .instantiate_me("importer_me", false, false)
        .expect("fmi2Instantiate (ME)");
    me.setup_experiment(None, 0.0, Some(STOP))
        .expect("fmi2SetupExperiment");
    me.set_integer(&[v.mode], &[SELF_TUNING])
        .expect("set damper_mode");
    me.set_real(&[v.speed], &[SPEED])
        .expect("set vehicle_speed");
    Common::enter_initialization_mode(&mut me).expect("fmi2EnterInitializationMode");
    Common::exit_initialization_mode(&mut me).expect("fmi2ExitInitializationMode");
    let mut x = vec![0.0; nx];
    me.get_continuous_states(&mut x)
        .expect("fmi2GetContinuousStates");
    event_iteration(&mut me, &mut x);
    let mut nominals = vec![0.0; nx];
    me.get_nominals_of_continuous_states(&mut nominals)
        .expect("nominals");
    assert!(
        nominals.iter().all(|n| *n > 0.0),
        "nominals must be > 0: {nominals:?}"
    );

    let mut z = vec![0.0; ni];
    let mut z_new = vec![0.0; ni];
    me.get_event_indicators(&mut z)
        .expect("fmi2GetEventIndicators");

    const H: f64 = 1e-4;
    let steps = (STOP / H).round() as usize;
    let per_sample = (H_CS / H).round() as usize;
    let deriv = |me: &mut InstanceME, t: f64, x: &[f64], dx: &mut [f64]| {
        me.set_time(t).expect("fmi2SetTime");
        me.set_continuous_states(x)
            .expect("fmi2SetContinuousStates");
        me.get_derivatives(dx).expect("fmi2GetDerivatives");
    };
    let (mut k1, mut k2, mut k3, mut k4) =
        (vec![0.0; nx], vec![0.0; nx], vec![0.0; nx], vec![0.0; nx]);
    let mut tmp = vec![0.0; nx];
    let mut me_rows: Vec<(f64, Vec<f64>)> = vec![(0.0, read(&mut me, &v))];
    let mut events = 0;
    for s in 0..steps {
        let t = s as f64 * H;
        deriv(&mut me, t, &x, &mut k1);
        for i in 0..nx {
            tmp[i] = x[i] + 0.5 * H * k1[i];
        }
        deriv(&mut me, t + 0.5 * H, &tmp, &mut k2);
        for i in 0..nx {
            tmp[i] = x[i] + 0.5 * H * k2[i];
        }
        deriv(&mut me, t + 0.5 * H, &tmp, &mut k3);
        for i in 0..nx {
            tmp[i] = x[i] + H * k3[i];
        }
        deriv(&mut me, t + H, &tmp, &mut k4);
        for i in 0..nx {
            x[i] += H / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        let t_new = (s + 1) as f64 * H;
        me.set_time(t_new).expect("fmi2SetTime");
        me.set_continuous_states(&x)
            .expect("fmi2SetContinuousStates");
        me.get_event_indicators(&mut z_new)
            .expect("fmi2GetEventIndicators");
        let (mut enter_event, mut terminate) = (false, false);
        me.completed_integrator_step(true, &mut enter_event, &mut terminate)
            .expect("fmi2CompletedIntegratorStep");
        assert!(!terminate);
        let crossed = z.iter().zip(&z_new).any(|(a, b)| (*a > 0.0) != (*b > 0.0));
        if crossed || enter_event {
            events += 1;
            ModelExchange::enter_event_mode(&mut me).expect("fmi2EnterEventMode");
            event_iteration(&mut me, &mut x);
            me.get_event_indicators(&mut z_new)
                .expect("fmi2GetEventIndicators");
        }
        std::mem::swap(&mut z, &mut z_new);
        if (s + 1) % per_sample == 0 {
            let y = read(&mut me, &v);
            assert!(
                y.iter().all(|q| q.is_finite()),
                "non-finite ME output at t = {t_new}"
            );
            me_rows.push((t_new, y));
        }
    }
    // the bump has 2 edges per wheel and the preview point crosses 2 more: >= 4 events by 2 s
    // (front wheel at 0.09 / 0.144 s, rear at 0.333 / 0.387 s) if the FMU has event indicators
    if ni > 0 {
        assert!(
            events >= 4,
            "only {events} state events seen by 2 s with {ni} event indicators"
        );
    }
    assert_eq!(me_rows.len(), cs_rows.len());

    // Compare at a few instants. Tolerance: 1 % of the signal's peak over the run. Both sides
    // integrate the same equations with 0.1 ms RK4-class steps (CS internally, ME here); the
    // errors are dominated by this loop stepping over the road-slope jumps at the bump edges
    // (event located only to within one 0.1 ms step: a slope jump of V * 0.52 = 5.8 m/s acting
    // through ct/mu for < 0.1 ms shifts the wheel velocity by < 1e-3 m/s, ~0.1 % of its peak).
    let mut worst = 0.0_f64;
    for t in [0.1, 0.2, 0.3, 0.5, 1.0, 2.0] {
        let a = at(&cs_rows, t);
        let b = at(&me_rows, t);
        for (i, name) in OUTPUTS.iter().enumerate() {
            let scale = peak(&cs_rows, i);
            assert!(scale > 0.0, "{name} never moves in CS");
            worst = worst.max((a[i] - b[i]).abs() / scale);
            assert!(
                (a[i] - b[i]).abs() <= 0.01 * scale,
                "{name} at t = {t}: CS {} vs ME/RK4 {} (peak {scale})",
                a[i],
                b[i]
            );
        }
    }
    eprintln!(
        "ME/RK4 vs CS: {events} state events, worst |dev|/peak = {:.3e}",
        worst
    );
    Common::terminate(&mut me).expect("fmi2Terminate");
}

/// This build's platform folder name, as in `binaries/<platform>/`.
const PLATFORM: &str = if cfg!(windows) { "win64" } else { "linux64" };

/// Where the CS series are written: `$HALFCAR_SERIES_DIR`, else target/platform-series.
fn series_dir() -> PathBuf {
    match std::env::var_os("HALFCAR_SERIES_DIR") {
        Some(p) => PathBuf::from(p),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("target/platform-series"),
    }
}

/// Passive and self-tuning CS series, one line per (mode, time), every float written with
/// `{:?}` (the shortest text that reads back to the same bits).
fn series_text(import: &Fmi2Import) -> String {
    let mut text = format!("mode,time,{}\n", OUTPUTS.join(","));
    for mode in [PASSIVE, SELF_TUNING] {
        for (t, y) in run_cs(import, mode) {
            let values: Vec<String> = y.iter().map(|v| format!("{v:?}")).collect();
            text.push_str(&format!("{mode},{t:?},{}\n", values.join(",")));
        }
    }
    text
}

fn parse_series(text: &str) -> Vec<Vec<f64>> {
    text.lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().expect("a number")).collect())
        .collect()
}

/// The same FMU source built for Linux and for Windows must compute the same CS series, to
/// 1e-12 of each signal's peak over the run. Both binaries come from one source through one
/// rustc/LLVM for the same x86_64 SSE2 arithmetic, so +-*/ and sqrt round identically; only
/// libm's transcendental functions (glibc's on Linux, mingw-w64's msvcrt-based ones on
/// Windows) may differ in the last bit. Measured: passive is bit-identical; self_tuning, whose
/// preview controller is synthesised with exp/sin/cos, differs by at most 4e-14 of the peak.
/// A point-by-point relative bound would not hold where a signal crosses zero (1e-11 there),
/// which says nothing about the model, so the peak is the scale.
/// Writes `<series dir>/<platform>.csv`; with `HALFCAR_COMPARE_PLATFORM=linux64` (as the
/// Wine stage sets) compares with that platform's file, which must exist.
#[test]
#[ignore = "needs the packaged FMU: cargo xtask fmu, then cargo test --test importer -- --ignored"]
fn co_simulation_series_agree_across_platforms() {
    let import = import();
    let text = series_text(&import);
    let dir = series_dir();
    std::fs::create_dir_all(&dir).unwrap();
    let mine = dir.join(format!("{PLATFORM}.csv"));
    std::fs::write(&mine, &text).unwrap();
    eprintln!("wrote {}", mine.display());
    let Some(other) = std::env::var_os("HALFCAR_COMPARE_PLATFORM") else {
        return;
    };
    let other = dir.join(format!("{}.csv", other.to_string_lossy()));
    let theirs = std::fs::read_to_string(&other)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", other.display()));
    let (a, b) = (parse_series(&text), parse_series(&theirs));
    assert_eq!(a.len(), b.len(), "row counts differ");
    assert_eq!(a.len(), 2 * 2001);
    let columns = OUTPUTS.len();
    let (mut worst_of_peak, mut worst_relative, mut differing) = (0.0_f64, 0.0_f64, 0);
    for mode in [PASSIVE, SELF_TUNING] {
        let rows = |s: &[Vec<f64>]| -> Vec<Vec<f64>> {
            s.iter()
                .filter(|r| r[0] == f64::from(mode))
                .cloned()
                .collect()
        };
        let (ra, rb) = (rows(&a), rows(&b));
        let differing_before = differing;
        for c in 2..2 + columns {
            let peak = ra.iter().map(|r| r[c].abs()).fold(0.0, f64::max);
            for (x, y) in ra.iter().zip(&rb) {
                assert_eq!(x[1], y[1], "times differ");
                let (p, q) = (x[c], y[c]);
                if p.to_bits() != q.to_bits() {
                    differing += 1;
                }
                let d = (p - q).abs();
                worst_of_peak = worst_of_peak.max(d / peak.max(f64::MIN_POSITIVE));
                assert!(
                    d <= 1e-12 * peak,
                    "mode {mode} {} t = {}: {PLATFORM} {p:e} vs {q:e} (peak {peak:e})",
                    OUTPUTS[c - 2],
                    x[1]
                );
                // Reported, not asserted (see above): relative to values above 1e-3 of peak.
                let size = p.abs().max(q.abs());
                if size > 1e-3 * peak {
                    worst_relative = worst_relative.max(d / size);
                }
            }
        }
        eprintln!(
            "mode {mode}: {} of {} values differ in any bit",
            differing - differing_before,
            ra.len() * columns
        );
    }
    eprintln!(
        "{PLATFORM} vs {}: {differing} of {} values differ in any bit; max |d|/peak = {worst_of_peak:.3e}, max relative above 1e-3 of peak = {worst_relative:.3e}",
        other.display(),
        a.len() * columns
    );
}

/// FNV-1a 64 over the little-endian bits of `values`.
fn fnv1a64(values: &[f64]) -> u64 {
    let mut hash = 0xcbf2_9ce4_8422_2325u64;
    for v in values {
        for b in v.to_bits().to_le_bytes() {
            hash = (hash ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    hash
}

/// The heights of a generated ISO 8608 road (road_profile = 2), read through road_height_front
/// every 1 ms at 50 m/s, i.e. on the road's 0.05 m grid, from this platform's binary.
fn generated_road_heights(import: &Fmi2Import) -> Vec<f64> {
    let mut cs: InstanceCS = import
        .instantiate_cs("importer_road", false, false)
        .expect("fmi2Instantiate (CS)");
    cs.setup_experiment(None, 0.0, None)
        .expect("fmi2SetupExperiment");
    let int = |name| vr(import, name);
    cs.set_integer(
        &[
            int("damper_mode"),
            int("road_profile"),
            int("road_class"),
            int("road_seed"),
        ],
        &[PASSIVE, 2, 4, 20_261_217],
    )
    .expect("set the road's Integer parameters");
    cs.set_real(
        &[vr(import, "vehicle_speed"), vr(import, "road_length")],
        &[50.0, 250.0],
    )
    .expect("set the speed and road_length");
    Common::enter_initialization_mode(&mut cs).expect("fmi2EnterInitializationMode");
    Common::exit_initialization_mode(&mut cs).expect("fmi2ExitInitializationMode");
    let road = [vr(import, "road_height_front")];
    let mut heights = Vec::new();
    let mut y = [0.0];
    for k in 0..5000 {
        cs.get_real(&road, &mut y).expect("get road_height_front");
        heights.push(y[0]);
        cs.do_step(k as f64 * 1e-3, 1e-3, true)
            .expect("fmi2DoStep on the generated road");
    }
    heights
}

/// The generated road is the same to the bit on every platform (issue 10): the Linux run
/// writes the fingerprint of 5000 heights (250 m of a class D road) to
/// `<series dir>/<platform>-road.txt`, the Wine run (HALFCAR_COMPARE_PLATFORM=linux64)
/// compares its own with it. The generator uses no libm function, so no tolerance.
#[test]
#[ignore = "needs the packaged FMU: cargo xtask fmu, then cargo test --test importer -- --ignored"]
fn generated_road_bits_agree_across_platforms() {
    let import = import();
    let heights = generated_road_heights(&import);
    // Not a flat road: the class D heights move by centimetres.
    let spread = heights.iter().fold(0.0_f64, |m, h| m.max(h.abs()));
    assert!(spread > 1e-3, "largest |height| {spread} m");
    let text = format!("{:016x}\n", fnv1a64(&heights));
    let dir = series_dir();
    std::fs::create_dir_all(&dir).unwrap();
    let mine = dir.join(format!("{PLATFORM}-road.txt"));
    std::fs::write(&mine, &text).unwrap();
    eprintln!("wrote {} ({})", mine.display(), text.trim());
    let Some(other) = std::env::var_os("HALFCAR_COMPARE_PLATFORM") else {
        return;
    };
    let other = dir.join(format!("{}-road.txt", other.to_string_lossy()));
    let theirs = std::fs::read_to_string(&other)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", other.display()));
    assert_eq!(
        text, theirs,
        "the generated road's heights differ between {PLATFORM} and the other platform"
    );
}
