//! `fmi2DoStep(1 ms)` cost per damper mode, as ratios to the DESIGN §7 floor (one 8×8
//! matrix-vector product plus the input term) and to the passive step, measured in one run.
//!
//! `cargo bench --bench do_step` (or `cargo xtask bench`) prints wall-clock figures; the load on
//! a shared machine moves them, the ratios much less. `-- --only CASE --steps N` runs one case
//! (or `floor`, or `feedforward`: N calls on the bump) and nothing else, for
//! `valgrind --tool=callgrind` instruction counts (run it with N + 1 and 1 steps and divide the
//! difference by N).

use halfcar_fmu::model::halfcar::HalfCar;
use halfcar_fmu::model::params::VehicleParams;
use halfcar_fmu::model::preview::PreviewController;
use halfcar_fmu::model::road::Road;
use halfcar_fmu::model::{HalfCarModel, Model};
use halfcar_fmu::variables::slot;
use nalgebra::{SMatrix, SVector};
use std::hint::black_box;
use std::time::Instant;

/// Communication step, s.
const H: f64 = 1e-3;
/// Steps per run: 5 s at 40 km/h, so the bump (front wheel at 1.0–1.6 m) and the flat road
/// after it are both in the average.
const STEPS: usize = 5000;
/// Speed ramp of the `ramp` case: from 8 m/s at 1 m/s² through input derivatives.
const RAMP_START: f64 = 8.0;
const RAMP_RATE: f64 = 1.0;

/// Steps of the long-run case: 600 s at 1 ms, self_tuning over the bump and then flat road.
const LONG_STEPS: usize = 600_000;
/// Steps in each timed end of the long run (100 s).
const LONG_WINDOW: usize = 100_000;

/// The cases, by name: the three damper modes at constant speed and self_tuning on a ramp.
const CASES: [&str; 4] = ["passive", "semi_active", "self_tuning", "ramp"];

fn model(case: &str) -> HalfCarModel {
    let mode = match case {
        "passive" => 1,
        "semi_active" => 2,
        _ => 3,
    };
    let mut m = HalfCarModel::new(None);
    m.set_integer(slot::DAMPER_MODE, mode).unwrap();
    if case == "ramp" {
        m.set_real(slot::VEHICLE_SPEED, RAMP_START).unwrap();
    }
    m.set_start_time(0.0);
    m.exit_initialization_with_road(Road::paper_bump()).unwrap();
    m
}

/// Runs `steps` DoSteps of case `case` on a prepared model; returns a checksum.
fn run(m: &mut HalfCarModel, case: &str, steps: usize) -> f64 {
    for k in 0..steps {
        if case == "ramp" {
            // What a host does: the input and its slope at each communication point.
            m.set_real(slot::VEHICLE_SPEED, RAMP_START + RAMP_RATE * k as f64 * H)
                .unwrap();
            m.set_input_derivative(slot::VEHICLE_SPEED, 1, RAMP_RATE)
                .unwrap();
        }
        m.do_step(H).unwrap();
    }
    m.get_real(slot::BODY_HEAVE)
}

/// Seconds per iteration of the DESIGN §7 floor: x ← Φ·x + Γ·w on the 8 states and 4 road
/// inputs (exact discretisation of the linear plant over one step).
fn floor_seconds(iterations: usize) -> f64 {
    let phi =
        SMatrix::<f64, 8, 8>::from_fn(|i, j| if i == j { 0.999 } else { 1e-4 * (i + j) as f64 });
    let gamma = SMatrix::<f64, 8, 4>::from_fn(|i, j| 1e-3 * (i + 2 * j) as f64);
    let w = SVector::<f64, 4>::from([0.01, 0.02, 0.1, 0.2]);
    let mut x = SVector::<f64, 8>::from_element(1.0);
    let start = Instant::now();
    for _ in 0..iterations {
        x = black_box(&phi) * x + black_box(&gamma) * black_box(&w);
    }
    black_box(x);
    start.elapsed().as_secs_f64() / iterations as f64
}

/// Seconds per DoStep(1 ms) of `case`, best of `repeats` 5 s runs (the least disturbed).
fn case_seconds(case: &str, repeats: usize) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..repeats {
        let mut m = model(case);
        let start = Instant::now();
        black_box(run(&mut m, case, STEPS));
        best = best.min(start.elapsed().as_secs_f64() / STEPS as f64);
    }
    best
}

/// The controller at 40 km/h on the paper bump, as the self-tuning model prepares it.
fn controller(road: &Road) -> PreviewController {
    let car = HalfCar::new(VehicleParams::default());
    let mut c = PreviewController::synthesize(&car.relative_model(), &Default::default()).unwrap();
    c.set_preview_on(road, 40.0 / 3.6, 1.0, car.params.wheelbase());
    c
}

/// `calls` feed-forward evaluations with the front wheel spread over the span where the
/// preview sees the bump (0 to 4.3 m at the default 1 m preview and 2.7 m wheelbase).
fn feedforward_calls(c: &PreviewController, road: &Road, calls: usize) -> f64 {
    let mut sum = 0.0;
    for i in 0..calls {
        let u = c.feedforward(black_box(road), 4.3 * i as f64 / calls as f64);
        sum += u[0] + u[1];
    }
    sum
}

/// Seconds per `feedforward` call on the bump, best of `repeats` runs of 4000 calls.
fn feedforward_seconds(repeats: usize) -> f64 {
    let road = Road::paper_bump();
    let c = controller(&road);
    let n = 4000;
    let mut best = f64::INFINITY;
    for _ in 0..repeats {
        let start = Instant::now();
        black_box(feedforward_calls(&c, &road, n));
        best = best.min(start.elapsed().as_secs_f64() / n as f64);
    }
    best
}

/// Seconds per DoStep(1 ms) in each 100 s of a 600 s self_tuning run (bump, then flat road
/// where the states decay towards 0 and, unflushed, pass through the subnormal numbers
/// somewhere after 300 s before they underflow to 0).
fn long_run_seconds() -> [f64; LONG_STEPS / LONG_WINDOW] {
    let mut m = model("self_tuning");
    let mut blocks = [0.0; LONG_STEPS / LONG_WINDOW];
    for b in &mut blocks {
        let start = Instant::now();
        black_box(run(&mut m, "self_tuning", LONG_WINDOW));
        *b = start.elapsed().as_secs_f64() / LONG_WINDOW as f64;
    }
    blocks
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let value = |flag: &str| {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    if let Some(case) = value("--only") {
        let steps = value("--steps").map_or(STEPS, |s| s.parse().expect("--steps N"));
        if case == "floor" {
            black_box(floor_seconds(steps.max(1)));
        } else if case == "feedforward" {
            let road = Road::paper_bump();
            black_box(feedforward_calls(&controller(&road), &road, steps));
        } else {
            assert!(CASES.contains(&case.as_str()), "--only {}", CASES.join("|"));
            let mut m = model(&case);
            println!(
                "{case}: {} steps, checksum {}",
                steps,
                run(&mut m, &case, steps)
            );
        }
        return;
    }
    let repeats = 3;
    let floor = (0..repeats)
        .map(|_| floor_seconds(2_000_000))
        .fold(f64::INFINITY, f64::min);
    println!("floor (8x8 mat-vec + input term): {:8.1} ns", floor * 1e9);
    let passive = case_seconds("passive", repeats);
    for case in CASES {
        let s = if case == "passive" {
            passive
        } else {
            case_seconds(case, repeats)
        };
        println!(
            "DoStep(1 ms) {case:<12} {:9.0} ns  {:7.1} x floor  {:6.2} x passive",
            s * 1e9,
            s / floor,
            s / passive
        );
    }
    let blocks = long_run_seconds();
    let per_block: Vec<String> = blocks.iter().map(|b| format!("{:.0}", b * 1e9)).collect();
    let worst = blocks.iter().copied().fold(0.0, f64::max);
    println!(
        "long run (600 s self_tuning, 1 ms), ns/step per 100 s: {}; last/first {:5.2}, \
         worst/first {:5.2}",
        per_block.join(" "),
        blocks[blocks.len() - 1] / blocks[0],
        worst / blocks[0]
    );
    let ff = feedforward_seconds(repeats);
    println!(
        "feedforward on the bump   {:9.0} ns  {:7.1} x floor  {:6.3} x passive DoStep",
        ff * 1e9,
        ff / floor,
        ff / passive
    );
}
