//! Tests of the half-car model behind the `Model` trait: stepping, accuracy against exact
//! solutions, parameters, outputs, event indicators, allocation.

use super::*;
use crate::variables::{Causality, STATE_DERIVATIVES};
use nalgebra::{SMatrix, SVector};

const V: f64 = 40.0 / 3.6;

fn model(mode: DamperMode, road: Road) -> HalfCarModel {
    let mut m = HalfCarModel::new(None);
    m.set_integer(slot::DAMPER_MODE, mode as i32).unwrap();
    m.set_start_time(0.0);
    m.exit_initialization_with_road(road).unwrap();
    m
}

/// Steps `m` with communication step `h` to `t_end`, recording the state every `every` s.
fn run(m: &mut HalfCarModel, h: f64, t_end: f64, every: f64) -> Vec<[f64; N_STATES]> {
    let steps = (t_end / h).round() as usize;
    let record = (every / h).round() as usize;
    let mut out = vec![m.state()];
    for k in 1..=steps {
        m.do_step(h).unwrap();
        if k % record == 0 {
            out.push(m.state());
        }
    }
    out
}

/// Largest difference between two recorded runs, per state relative to the state's peak
/// magnitude over the reference run (states cross zero, so pointwise relative is useless).
fn max_relative_difference(a: &[[f64; N_STATES]], b: &[[f64; N_STATES]], states: usize) -> f64 {
    assert_eq!(a.len(), b.len());
    let mut worst: f64 = 0.0;
    for i in 0..states {
        let peak = b.iter().map(|x| x[i].abs()).fold(0.0, f64::max);
        let diff = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x[i] - y[i]).abs())
            .fold(0.0, f64::max);
        if peak > 0.0 {
            worst = worst.max(diff / peak);
        }
    }
    worst
}

#[test]
fn state_layout_matches_the_interface() {
    // The generated STATE_DERIVATIVES (from the XML `derivative` attributes) must name the
    // same variables as the layout the physics uses.
    for (i, &(state, derivative)) in STATE_DERIVATIVES.iter().enumerate() {
        assert_eq!(
            VARIABLES[state].slot, STATE_SLOTS[i],
            "state {i} is {}",
            VARIABLES[state].name
        );
        assert_eq!(
            VARIABLES[derivative].slot, DERIVATIVE_SLOTS[i],
            "derivative {i} is {}",
            VARIABLES[derivative].name
        );
    }
}

#[test]
fn at_rest_on_a_flat_road_stays_at_rest() {
    for mode in [
        DamperMode::Passive,
        DamperMode::SemiActive,
        DamperMode::SelfTuning,
    ] {
        let mut m = model(mode, Road::flat());
        for _ in 0..500 {
            m.do_step(1e-3).unwrap();
        }
        let x = m.state();
        // Zero state, zero road, zero moment: every derivative is exactly zero.
        assert!(x[..8].iter().all(|&v| v == 0.0), "{mode:?}: {x:?}");
        assert_eq!(x[ENERGY], 0.0);
        // ds/dt = V integrates exactly; 500 additions of V·1 ms round off at ≲ 1e-13 m.
        assert!((x[DISTANCE] - V * 0.5).abs() < 1e-12, "{}", x[DISTANCE]);
        assert_eq!(m.get_real(slot::RMS_HEAVE_ACCELERATION), 0.0);
        assert_eq!(m.get_real(slot::ACTUATOR_FORCE_FRONT), 0.0);
        // Static loads from Table 1, computed by hand: Ms·g·L2/L + mu1·g and Ms·g·L1/L + mu2·g.
        let front = 1700.0 * 9.81 * 1.1 / 2.7 + 100.0 * 9.81;
        let rear = 1700.0 * 9.81 * 1.6 / 2.7 + 80.0 * 9.81;
        assert!((m.get_real(slot::TIRE_LOAD_FRONT) - front).abs() < 1e-9);
        assert!((m.get_real(slot::TIRE_LOAD_REAR) - rear).abs() < 1e-9);
    }
}

#[test]
fn do_step_lands_exactly_on_t_plus_h() {
    let mut m = model(DamperMode::Passive, Road::paper_bump());
    m.set_start_time(0.25);
    m.exit_initialization_with_road(Road::paper_bump()).unwrap();
    // 0.37 ms is not a multiple of the 0.1 ms internal step: 4 substeps of 92.5 µs.
    for h in [3.7e-4, 1e-3, 1e-2, 1.23456e-5] {
        let t0 = m.time();
        m.do_step(h).unwrap();
        assert_eq!(m.time(), t0 + h);
        assert_eq!(m.get_real(slot::TIME), t0 + h);
    }
    assert!(m.do_step(0.0).is_err());
    assert!(m.do_step(-1e-3).is_err());
    assert!(m.do_step(f64::NAN).is_err());
}

#[test]
fn co_simulation_does_not_depend_on_the_communication_step() {
    // The default experiment (5 s: the bump, then the car settling on flat road). Every step
    // is exact (the self-tuning one carries the preview costate across the breakpoints), so
    // runs with different steps differ only by rounding, which must not add up: e^{Fh} is
    // kept as e^{Fh} − I and the travelled distance is summed with its rounding carried, else
    // 50,000 steps of 0.1 ms drift 3e-12 of a peak from 100 steps of 50 ms (issue 8 asks for
    // 1e-12 of each peak, over all 20 states). The default actuator limit (2500 N) is
    // reached for ≈ 20 ms at the bump's far edge; a step that saturates takes RK4 substeps,
    // which stop at the road's kinks and at the saturation's onset and end (located to
    // 1e-13 of a substep), and the runs then differ by RK4's error on the Wk filter's poles
    // (the exception: "except where saturation switches lie inside a step"); a limit
    // no demand reaches keeps every step exact. Measured: passive 4.7e-13; self-tuning
    // without saturation 1.1e-12 at 1 and 10 ms, 2.2e-12 at 50 ms (in the pitch, which
    // integrates the pitch rate's 4e-13 after the bump: the LQR feeds the rounding back),
    // hence 5e-12 there (the 1e-12 is for the default experiment, where self-tuning
    // saturates and the exception applies); with saturation 6e-9.
    for (mode, limit, bound) in [
        (DamperMode::Passive, None, 1e-12),
        (DamperMode::SelfTuning, Some(1e6), 5e-12),
        (DamperMode::SelfTuning, None, 1e-8),
    ] {
        let runs: Vec<_> = [1e-4, 1e-3, 1e-2, 5e-2]
            .iter()
            .map(|&h| {
                let mut m = model(mode, Road::paper_bump());
                if let Some(limit) = limit {
                    m.set_real(slot::ACTUATOR_FORCE_LIMIT, limit).unwrap();
                }
                run(&mut m, h, 5.0, 5e-2)
            })
            .collect();
        for (run, h) in runs[1..].iter().zip([1e-3, 1e-2, 5e-2]) {
            let d = max_relative_difference(run, &runs[0], N_STATES);
            eprintln!("{mode:?} (limit {limit:?}): {h} s vs 0.1 ms {d:e}");
            assert!(d < bound, "{mode:?} (limit {limit:?}), {h} s: {d:e}");
        }
    }
}

/// Exact solution of the passive plant over the piecewise-linear road, built from
/// M, C, K alone: on each interval where both wheels stay on one road segment the road
/// input is affine in time, so [x; w; ẇ] evolves by one matrix exponential.
fn exact_passive(road: &Road, t_end: f64, every: f64) -> Vec<[f64; 8]> {
    let car = HalfCar::new(VehicleParams::default());
    let p = car.params;
    let (m, c, k) = car.mck();
    let minv = m.try_inverse().unwrap();
    // ẋ = A·x + G·w, w = [zr1, zr2, żr1, żr2]: the tires push the wheels with kt·zr + ct·żr.
    let mut a = SMatrix::<f64, 16, 16>::zeros();
    let mut top = SMatrix::<f64, 8, 8>::zeros();
    top.fixed_view_mut::<4, 4>(0, 4)
        .copy_from(&SMatrix::<f64, 4, 4>::identity());
    top.fixed_view_mut::<4, 4>(4, 0).copy_from(&(-minv * k));
    top.fixed_view_mut::<4, 4>(4, 4).copy_from(&(-minv * c));
    let mut road_force = SMatrix::<f64, 4, 4>::zeros();
    road_force[(2, 0)] = p.tire_stiffness_front;
    road_force[(3, 1)] = p.tire_stiffness_rear;
    road_force[(2, 2)] = p.tire_damping_front;
    road_force[(3, 3)] = p.tire_damping_rear;
    a.fixed_view_mut::<8, 8>(0, 0).copy_from(&top);
    a.fixed_view_mut::<4, 4>(4, 8)
        .copy_from(&(minv * road_force));
    // ẇ is constant on the interval: d/dt [w; ẇ] = [ẇ; 0].
    a.fixed_view_mut::<4, 4>(8, 12)
        .copy_from(&SMatrix::<f64, 4, 4>::identity());
    let wb = p.wheelbase();
    // Instants where a wheel crosses a breakpoint, and the recording instants.
    let mut times: Vec<f64> = road
        .distances()
        .iter()
        .flat_map(|&d| [d / V, (d + wb) / V])
        .filter(|&t| t > 0.0 && t < t_end)
        .collect();
    let records = (t_end / every).round() as usize;
    times.extend((1..=records).map(|i| i as f64 * every));
    times.sort_by(f64::total_cmp);
    // Segment of x decided by a point strictly inside the interval, so ties cannot mislead.
    let (xs, ys) = (road.distances(), road.heights());
    let segment = |x: f64| -> (f64, f64) {
        match xs.windows(2).position(|w| w[0] <= x && x < w[1]) {
            Some(j) => {
                let s = (ys[j + 1] - ys[j]) / (xs[j + 1] - xs[j]);
                (ys[j] - s * xs[j], s)
            }
            None if x < xs[0] => (ys[0], 0.0),
            None => (ys[ys.len() - 1], 0.0),
        }
    };
    let mut x = SVector::<f64, 8>::zeros();
    let mut t = 0.0;
    let mut out = vec![[0.0; 8]];
    let mut next_record = 1;
    for &tb in &times {
        if tb > t {
            let mid = 0.5 * (t + tb);
            let (i1, s1) = segment(V * mid);
            let (i2, s2) = segment(V * mid - wb);
            let w = [i1 + s1 * V * t, i2 + s2 * (V * t - wb), V * s1, V * s2];
            let mut y = SVector::<f64, 16>::zeros();
            y.fixed_rows_mut::<8>(0).copy_from(&x);
            for j in 0..4 {
                y[8 + j] = w[j];
            }
            y[12] = V * s1;
            y[13] = V * s2;
            let y = (a * (tb - t)).exp() * y;
            x = y.fixed_rows::<8>(0).into_owned();
            t = tb;
        }
        if next_record <= records && (tb - next_record as f64 * every).abs() < 1e-12 {
            out.push(std::array::from_fn(|i| x[i]));
            next_record += 1;
        }
    }
    out
}

#[test]
fn passive_run_over_the_bump_matches_the_exact_solution() {
    let road = Road::paper_bump();
    let exact = exact_passive(&road, 1.0, 1e-2);
    let fmu: Vec<[f64; 8]> = run(&mut model(DamperMode::Passive, road), 1e-3, 1.0, 1e-2)
        .iter()
        .map(|x| std::array::from_fn(|i| x[i]))
        .collect();
    assert_eq!(fmu.len(), exact.len());
    let mut worst: f64 = 0.0;
    for i in 0..8 {
        let peak = exact.iter().map(|x| x[i].abs()).fold(0.0, f64::max);
        let diff = fmu
            .iter()
            .zip(&exact)
            .map(|(a, b)| (a[i] - b[i]).abs())
            .fold(0.0, f64::max);
        worst = worst.max(diff / peak);
    }
    let peak_heave = exact.iter().map(|x| x[0].abs()).fold(0.0, f64::max);
    eprintln!("passive vs exact: max relative difference {worst:e}, peak heave {peak_heave} m");
    assert!(worst < 1e-4, "{worst:e}");
}

#[test]
fn invalid_parameters_are_rejected_with_their_name() {
    // At the end of initialisation.
    let mut m = HalfCarModel::new(None);
    m.set_real(slot::SPRUNG_MASS, -5.0).unwrap();
    let err = m.exit_initialization_with_road(Road::flat()).unwrap_err();
    assert!(err.starts_with("sprung_mass = -5 is invalid"), "{err}");
    let mut m = HalfCarModel::new(None);
    m.set_real(slot::DAMPING_MIN, 6000.0).unwrap();
    let err = m.exit_initialization().unwrap_err();
    assert!(
        err.contains("damping_max = 5000") && err.contains("damping_min = 6000"),
        "{err}"
    );
    // After it: rejected at once and not applied.
    let mut m = model(DamperMode::SelfTuning, Road::flat());
    for (s, value, name) in [
        (slot::SPRUNG_MASS, 0.0, "sprung_mass = 0"),
        (slot::PREVIEW_DISTANCE, -1.0, "preview_distance = -1"),
        (
            slot::ACTUATOR_FORCE_LIMIT,
            -3.0,
            "actuator_force_limit = -3",
        ),
        (slot::DAMPING_MAX, -1.0, "damping_max = -1"),
        (slot::TIRE_DAMPING_REAR, f64::NAN, "tire_damping_rear = NaN"),
    ] {
        let before = m.get_real(s);
        let err = m.set_real(s, value).unwrap_err();
        assert!(err.starts_with(name), "{err:?} should start with {name:?}");
        assert_eq!(m.get_real(s).to_bits(), before.to_bits());
    }
    // Fixed parameters cannot change after initialisation.
    assert!(
        m.set_real(slot::INTERNAL_STEP, 1e-3)
            .unwrap_err()
            .contains("internal_step")
    );
    assert!(m.set_string(slot::ROAD_TABLE, "other.csv").is_err());
    // Enumeration values outside the type.
    let err = m.set_integer(slot::DAMPER_MODE, 4).unwrap_err();
    assert!(err.starts_with("damper_mode = 4 is invalid"), "{err}");
    assert_eq!(m.get_integer(slot::DAMPER_MODE), 3);
    // Computed outputs cannot be set.
    assert!(m.set_real(slot::TIRE_LOAD_FRONT, 1.0).is_err());
}

#[test]
fn speed_and_moment_inputs_are_checked() {
    let mut m = model(DamperMode::SelfTuning, Road::flat());
    let err = m.set_real(slot::VEHICLE_SPEED, -1.0).unwrap_err();
    assert!(
        err.starts_with("vehicle_speed = -1 m/s is invalid"),
        "{err}"
    );
    assert!(m.set_real(slot::VEHICLE_SPEED, f64::INFINITY).is_err());
    assert_eq!(m.get_real(slot::VEHICLE_SPEED), V);
    let err = m.set_real(slot::PITCH_MOMENT, f64::NAN).unwrap_err();
    assert!(err.starts_with("pitch_moment = NaN is invalid"), "{err}");
    m.set_real(slot::VEHICLE_SPEED, 0.0).unwrap();
    m.set_real(slot::PITCH_MOMENT, 500.0).unwrap();
    // Before initialisation too.
    let mut m = HalfCarModel::new(None);
    assert!(m.set_real(slot::VEHICLE_SPEED, -0.1).is_err());
}

#[test]
fn one_set_call_is_one_change_whatever_the_order_of_its_values() {
    // Issue 11, finding 1. Raising both damper bounds past the old damping_max works in
    // either order, as one change.
    let pair = [
        (var(slot::DAMPING_MIN), 6000.0),
        (var(slot::DAMPING_MAX), 8000.0),
    ];
    for writes in [[pair[0], pair[1]], [pair[1], pair[0]]] {
        let mut m = model(DamperMode::SemiActive, Road::flat());
        m.set_reals(&writes).unwrap();
        assert_eq!(m.get_real(slot::DAMPING_MIN), 6000.0);
        assert_eq!(m.get_real(slot::DAMPING_MAX), 8000.0);
    }
    // An invalid value anywhere in the call: nothing is applied, and the message names
    // both the reason and what the host wrote.
    let mut m = model(DamperMode::SelfTuning, Road::flat());
    m.drain_messages(&mut |_| {});
    let k0 = m.controller_gain().unwrap();
    let err = m
        .set_reals(&[
            (var(slot::SPRUNG_MASS), 1500.0),
            (var(slot::DAMPING_MIN), -5.0),
        ])
        .unwrap_err();
    assert_eq!(
        err,
        "damping_min = -5 is invalid: it must be finite and >= 0 (this call set \
         sprung_mass = 1500 kg, damping_min = -5 N.s/m; nothing was changed)"
    );
    assert_eq!(m.get_real(slot::SPRUNG_MASS), 1700.0);
    assert_eq!(m.controller_gain().unwrap(), k0);
    m.drain_messages(&mut |s| panic!("nothing was re-tuned, yet: {s}"));
    // Ten vehicle parameters in one call: one synthesis, one log line, and the gain of the
    // new car designed here independently.
    let vehicle = VehicleParams {
        sprung_mass: 1500.0,
        pitch_inertia: 2500.0,
        unsprung_mass_front: 90.0,
        unsprung_mass_rear: 70.0,
        spring_stiffness_front: 32000.0,
        spring_stiffness_rear: 21000.0,
        damping_front: 800.0,
        damping_rear: 700.0,
        tire_stiffness_front: 210000.0,
        tire_stiffness_rear: 190000.0,
        ..VehicleParams::default()
    };
    let writes = [
        (slot::SPRUNG_MASS, vehicle.sprung_mass),
        (slot::PITCH_INERTIA, vehicle.pitch_inertia),
        (slot::UNSPRUNG_MASS_FRONT, vehicle.unsprung_mass_front),
        (slot::UNSPRUNG_MASS_REAR, vehicle.unsprung_mass_rear),
        (slot::SPRING_STIFFNESS_FRONT, vehicle.spring_stiffness_front),
        (slot::SPRING_STIFFNESS_REAR, vehicle.spring_stiffness_rear),
        (slot::DAMPING_FRONT, vehicle.damping_front),
        (slot::DAMPING_REAR, vehicle.damping_rear),
        (slot::TIRE_STIFFNESS_FRONT, vehicle.tire_stiffness_front),
        (slot::TIRE_STIFFNESS_REAR, vehicle.tire_stiffness_rear),
    ]
    .map(|(s, x)| (var(s), x));
    m.set_reals(&writes).unwrap();
    let mut log = Vec::new();
    m.drain_messages(&mut |s| log.push(s.to_string()));
    assert_eq!(log.len(), 1, "{log:?}");
    assert!(
        log[0].starts_with(
            "re-tuned LQR for sprung_mass = 1500 kg, pitch_inertia = 2500 kg.m2, \
             unsprung_mass_front = 90 kg"
        ) && log[0].contains(" and 4 more, K = [["),
        "{}",
        log[0]
    );
    let expect =
        PreviewController::synthesize(&HalfCar::new(vehicle).relative_model(), &Default::default())
            .unwrap();
    assert_eq!(m.controller_gain().unwrap(), *expect.gain());
}

#[test]
fn declared_bounds_of_the_variable_table_are_enforced() {
    // Every Real parameter with a declared max refuses a value above it, by the table's
    // own number: at the end of initialisation, and (tunable ones) on a re-tune.
    let mut checked = 0;
    for v in VARIABLES
        .iter()
        .filter(|v| v.causality == Causality::Parameter)
    {
        let Some(max) = v.max else { continue };
        let above = max * 2.0 + 1.0;
        let mut m = HalfCarModel::new(None);
        m.set_reals(&[(v, above)]).unwrap();
        let err = m.exit_initialization_with_road(Road::flat()).unwrap_err();
        let max_text = format!("{} {}", num(max), v.unit);
        // damping_min above its max is also above any allowed damping_max, which the
        // consistency check reports first, naming both.
        let named = err.contains(&format!("{} = {}", v.name, num(above)));
        assert!(
            named && (err.contains(&max_text) || v.name == "damping_min"),
            "{}: {err}",
            v.name
        );
        if v.variability == crate::variables::Variability::Tunable {
            let mut m = model(DamperMode::Passive, Road::flat());
            let before = m.get_real(v.slot);
            let err = m.set_reals(&[(v, above)]).unwrap_err();
            assert!(
                err.contains("its declared max") || v.name == "damping_min",
                "{}: {err}",
                v.name
            );
            assert_eq!(m.get_real(v.slot), before);
        }
        checked += 1;
    }
    assert!(checked >= 1);
}

#[test]
fn changing_the_car_after_initialisation_retunes_the_controller() {
    let mut m = model(DamperMode::SelfTuning, Road::paper_bump());
    m.drain_messages(&mut |_| {});
    let k0 = m.controller_gain().unwrap();
    m.set_real(slot::SPRUNG_MASS, 2500.0).unwrap();
    let mut log = Vec::new();
    m.drain_messages(&mut |s| log.push(s.to_string()));
    assert_eq!(log.len(), 1, "{log:?}");
    assert!(
        log[0].starts_with("re-tuned LQR for sprung_mass = 2500 kg, K = [["),
        "{}",
        log[0]
    );
    let k1 = m.controller_gain().unwrap();
    // The gain is the design for the new car, synthesised here independently of the model.
    let car = HalfCar::new(VehicleParams {
        sprung_mass: 2500.0,
        ..VehicleParams::default()
    });
    let expect = PreviewController::synthesize(&car.relative_model(), &Default::default()).unwrap();
    assert_eq!(k1, *expect.gain());
    let change = (k1 - k0).norm() / k0.norm();
    eprintln!("retune: relative change of K for Ms 1700 -> 2500 kg: {change:e}");
    assert!(change > 1e-3, "{change:e}");
    // A limit change needs no new design: no message, same gain.
    m.set_real(slot::ACTUATOR_FORCE_LIMIT, 2000.0).unwrap();
    m.drain_messages(&mut |s| panic!("unexpected message {s}"));
    assert_eq!(m.controller_gain().unwrap(), k1);
    // A weight change does retune.
    m.set_real(slot::WEIGHT_ACTUATOR_FORCE, 1e-7).unwrap();
    let mut n = 0;
    m.drain_messages(&mut |s| {
        assert!(
            s.starts_with("re-tuned LQR for weight_actuator_force = 1e-7 1/N2"),
            "{s}"
        );
        n += 1
    });
    assert_eq!(n, 1);
}

#[test]
fn road_table_is_found_in_resources_or_by_absolute_path() {
    let mut m = HalfCarModel::new(None);
    assert_eq!(
        m.exit_initialization().unwrap_err(),
        "road_table 'bump_road.csv': no resource location given by the host"
    );
    let resources = Path::new(env!("CARGO_MANIFEST_DIR")).join("resources");
    let mut m = HalfCarModel::new(Some(resources));
    m.exit_initialization().unwrap();
    assert_eq!(m.plant.road, Road::paper_bump());
    // An absolute path is used as is, without a resource location.
    let path = std::env::temp_dir().join(format!("halfcar-road-{}.csv", std::process::id()));
    std::fs::write(&path, "distance_m,height_m\n0,0\n1,0.5\n").unwrap();
    let mut m = HalfCarModel::new(None);
    m.set_string(slot::ROAD_TABLE, path.to_str().unwrap())
        .unwrap();
    m.exit_initialization().unwrap();
    std::fs::remove_file(&path).ok();
    // Front wheel at 0.5 m on the ramp 0 → 0.5 m over 1 m: 0.25 m.
    m.set_states(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.0]);
    assert!((m.get_real(slot::ROAD_HEIGHT_FRONT) - 0.25).abs() < 1e-15);
    let mut m = HalfCarModel::new(Some(PathBuf::from("/nonexistent")));
    let err = m.exit_initialization().unwrap_err();
    assert!(
        err.starts_with("road_table 'bump_road.csv': cannot read /nonexistent/bump_road.csv"),
        "{err}"
    );
}

#[test]
fn outputs_follow_the_state() {
    let mut m = model(DamperMode::Passive, Road::paper_bump());
    // Front wheel 1.15 m down the road: on the bump; rear wheel at −1.55 m: flat.
    let x = [0.01, 0.002, 0.003, -0.001, 0.2, -0.1, 0.5, 0.0, 1.15, 0.04];
    m.set_states(&x);
    m.set_time(0.1);
    // By hand from DESIGN §3.1: d1 = z + L1θ − zu1, d2 = z − L2θ − zu2, e = zu − zr.
    let zr1 = 0.1 * (std::f64::consts::PI * 0.15 / 0.6).sin();
    let close = |a: f64, b: f64, tol: f64| assert!((a - b).abs() <= tol, "{a} vs {b}");
    close(
        m.get_real(slot::SUSPENSION_DEFLECTION_FRONT),
        0.01 + 1.6 * 0.002 - 0.003,
        1e-15,
    );
    close(
        m.get_real(slot::SUSPENSION_DEFLECTION_REAR),
        0.01 - 1.1 * 0.002 + 0.001,
        1e-15,
    );
    // The table interpolates the sine linearly over 1 mm: |error| ≤ h²·max|y″|/8 = 3.5e-8 m.
    close(m.get_real(slot::ROAD_HEIGHT_FRONT), zr1, 4e-8);
    close(m.get_real(slot::TIRE_DEFLECTION_FRONT), 0.003 - zr1, 4e-8);
    close(m.get_real(slot::TIRE_DEFLECTION_REAR), -0.001, 1e-15);
    // Rear: on the flat, so the dynamic tire force is kt2·(0 − zu2) + ct2·(0 − żu2).
    close(m.get_real(slot::TIRE_FORCE_REAR), 200000.0 * 0.001, 1e-9);
    close(
        m.get_real(slot::RMS_HEAVE_ACCELERATION),
        (0.04f64 / 0.1).sqrt(),
        1e-15,
    );
    close(m.get_real(slot::DER_DISTANCE_TRAVELLED), V, 0.0);
    let a = m.get_real(slot::BODY_HEAVE_ACCELERATION);
    close(m.get_real(slot::DER_HEAVE_ACCELERATION_ENERGY), a * a, 0.0);
    // Passive: no actuator force and no equivalent damping.
    assert_eq!(m.get_real(slot::ACTUATOR_FORCE_FRONT), 0.0);
    assert_eq!(m.get_real(slot::EQUIVALENT_DAMPING_REAR), 0.0);
    // Model Exchange sees the same derivatives.
    let mut dx = [0.0; N_STATES];
    m.derivatives(&mut dx);
    for (i, &s) in DERIVATIVE_SLOTS.iter().enumerate() {
        assert_eq!(dx[i], m.get_real(s));
    }
}

#[test]
fn rms_output_matches_a_quadrature_of_the_acceleration() {
    let mut m = model(DamperMode::Passive, Road::paper_bump());
    let h = 1e-4;
    let mut energy = 0.0;
    let mut previous = m.get_real(slot::BODY_HEAVE_ACCELERATION).powi(2);
    for _ in 0..5000 {
        m.do_step(h).unwrap();
        let a2 = m.get_real(slot::BODY_HEAVE_ACCELERATION).powi(2);
        energy += 0.5 * h * (previous + a2);
        previous = a2;
    }
    let expect = (energy / 0.5).sqrt();
    let got = m.get_real(slot::RMS_HEAVE_ACCELERATION);
    eprintln!("rms over 0.5 s: model {got}, trapezoid {expect}");
    // Trapezoid error O(h²·a″): a″ ~ ω²·a with ω ≲ 60 rad/s gives ~ 1e-5 relative; 1e-4 allows
    // for the road's slope jumps.
    assert!((got - expect).abs() < 1e-4 * expect, "{got} vs {expect}");
}

#[test]
fn comfort_outputs_and_rates_follow_the_comfort_states() {
    let mut m = model(DamperMode::Passive, Road::paper_bump());
    let mut x = [0.0; N_STATES];
    x[..10].copy_from_slice(&[0.01, 0.002, 0.003, -0.001, 0.2, -0.1, 0.5, 0.0, 1.15, 0.04]);
    for i in 0..8 {
        x[COMFORT + i] = 0.3 - 0.1 * i as f64;
    }
    x[WEIGHTED_ENERGY] = 0.09;
    x[WEIGHTED_DOSE] = 0.0081;
    m.set_states(&x);
    m.set_time(0.25);
    let wk = WeightingFilter::wk();
    let xc: [f64; COMFORT_STATES] = std::array::from_fn(|i| x[COMFORT + i]);
    let zdd = m.get_real(slot::BODY_HEAVE_ACCELERATION);
    let aw = wk.output(&xc, zdd);
    // Copies and one-line formulas of the state: exact up to the sqrt's last bit.
    assert_eq!(m.get_real(slot::WEIGHTED_HEAVE_ACCELERATION), aw);
    let rms = m.get_real(slot::WEIGHTED_RMS_HEAVE_ACCELERATION);
    assert!((rms - (0.09f64 / 0.25).sqrt()).abs() < 1e-15, "{rms}");
    // 0.0081 = 0.3⁴: the VDV is 0.3 m/s^1.75 within round-off of two square roots.
    let vdv = m.get_real(slot::VIBRATION_DOSE_VALUE);
    assert!((vdv - 0.3).abs() < 1e-15, "{vdv}");
    // The filter is driven by this evaluation's z̈, and the integrals by a_w² and a_w⁴.
    let mut dx = [0.0; N_STATES];
    m.derivatives(&mut dx);
    let mut expect = [0.0; COMFORT_STATES];
    wk.comfort_rates(&xc, zdd, &mut expect);
    assert_eq!(dx[COMFORT..], expect[..]);
    assert_eq!(
        m.get_real(slot::DER_WEIGHTED_ACCELERATION_DOSE),
        aw.powi(2).powi(2)
    );
}

#[test]
fn event_indicators_bracket_the_bump() {
    let mut m = model(DamperMode::SelfTuning, Road::paper_bump());
    m.set_states(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.0]);
    let mut z = [0.0; N_EVENT_INDICATORS];
    m.event_indicators(&mut z);
    // Front 0.5 m, rear 0.5 − 2.7 m, preview point 0.5 + 1.0 m against the bump [1.0, 1.6] m.
    let expect = [-0.5, -1.1, -3.2, -3.8, 0.5, -0.1];
    for i in 0..6 {
        assert!((z[i] - expect[i]).abs() < 2e-9, "{z:?}");
    }
    // A point exactly on an edge (the preview point at the start) gives a non-zero indicator.
    m.set_states(&[0.0; N_STATES]);
    m.event_indicators(&mut z);
    assert!(z.iter().all(|&v| v != 0.0), "{z:?}");
    let mut m = model(DamperMode::SelfTuning, Road::flat());
    m.event_indicators(&mut z);
    assert_eq!(z, [1.0; N_EVENT_INDICATORS]);
    let mut n = [0.0; N_STATES];
    m.nominals(&mut n);
    assert!(n.iter().all(|&v| v > 0.0));
}

/// The Real variable of `slot`, as the glue hands it to the model.
fn var(slot: usize) -> &'static Variable {
    real_variable(slot).unwrap()
}

#[test]
fn output_derivatives() {
    let mut m = model(DamperMode::SelfTuning, Road::paper_bump());
    // Mid-segment (1.1505 m) so the finite difference stays on one 1 mm road segment.
    m.set_states(&[0.01, 0.002, 0.003, -0.001, 0.2, -0.1, 0.5, 0.0, 1.1505, 0.0]);
    m.set_time(0.2);
    // States: exact, their derivative variables.
    assert_eq!(m.output_derivative(var(slot::BODY_HEAVE), 1).unwrap(), 0.2);
    let acc = m.get_real(slot::BODY_HEAVE_ACCELERATION);
    assert_eq!(
        m.output_derivative(var(slot::BODY_HEAVE_VELOCITY), 1)
            .unwrap(),
        acc
    );
    assert_eq!(
        m.output_derivative(var(slot::DISTANCE_TRAVELLED), 1)
            .unwrap(),
        V
    );
    // d(zr1)/dt = V·y′(x1): the segment's slope is the sine's slope at its midpoint
    // within h²·|y‴|/24 ≈ 1e-6 relative; the central difference is exact on a line.
    let slope = 0.1 * std::f64::consts::PI / 0.6 * (std::f64::consts::PI * 0.1505 / 0.6).cos();
    let d = m
        .output_derivative(var(slot::ROAD_HEIGHT_FRONT), 1)
        .unwrap();
    assert!(
        (d - V * slope).abs() < 1e-5 * V * slope,
        "{d} vs {}",
        V * slope
    );
    // Suspension deflection is linear in the state: its derivative is ḋ1 = ż + L1θ̇ − żu1,
    // up to the central difference's round-off ≈ 1e-16·0.01/1e-6 m/s.
    let d = m
        .output_derivative(var(slot::SUSPENSION_DEFLECTION_FRONT), 1)
        .unwrap();
    assert!((d - (0.2 - 1.6 * 0.1 - 0.5)).abs() < 1e-8, "{d}");
    assert!(m.output_derivative(var(slot::BODY_HEAVE), 2).is_err());
    assert!(m.output_derivative(var(slot::SPRUNG_MASS), 1).is_err());
}

#[test]
fn road_height_rates_are_exact_over_the_bump_at_40_kmh() {
    // Issue 11, finding 4: d(road_height_front)/dt against the analytic slope of
    // y(x) = 0.1·sin(π(x − 1)/0.6) on [1, 1.6] m (0 elsewhere) times V, at 5,400 positions
    // across the bump and at ±5 µm around both edges, where the slope jumps by 0.52 m/m
    // (5.8 m/s at 40 km/h). The table is the sine sampled every h = 1 mm, so its segment
    // slope is y′ at some point of the segment: it differs from y′(x) by at most
    // h·max|y″| = 1e-3·0.1·(π/0.6)² = 2.74e-3 m/m, i.e. 0.031 m/s at V = 11.1 m/s.
    let mut m = model(DamperMode::Passive, Road::paper_bump());
    let slope = |x: f64| {
        use std::f64::consts::PI;
        if (1.0..=1.6).contains(&x) {
            0.1 * PI / 0.6 * (PI * (x - 1.0) / 0.6).cos()
        } else {
            0.0
        }
    };
    let tolerance = V * 1e-3 * 0.1 * (std::f64::consts::PI / 0.6).powi(2);
    let mut positions: Vec<f64> = (0..5400).map(|k| 0.99 + 0.62 * k as f64 / 5400.0).collect();
    positions.extend([1.0 - 5e-6, 1.0 + 5e-6, 1.6 - 5e-6, 1.6 + 5e-6]);
    let mut worst: f64 = 0.0;
    let mut x = [0.0; N_STATES];
    for &p in &positions {
        x[DISTANCE] = p;
        m.set_states(&x);
        let d = m
            .output_derivative(var(slot::ROAD_HEIGHT_FRONT), 1)
            .unwrap();
        let error = (d - V * slope(p)).abs();
        assert!(error <= tolerance, "at x = {p} m: {d} vs {}", V * slope(p));
        worst = worst.max(error);
    }
    eprintln!("d(road_height_front)/dt: worst error {worst:e} m/s, tolerance {tolerance:e}");
    // The tire force's rate from the same segment slope, by hand from DESIGN §3.1 at rest:
    // Ft = kt·zr + ct·żr, z̈u1 = Ft/mu1, so dFt/dt = kt·żr − ct·z̈u1 (z̈r = 0 on a segment).
    let road = Road::paper_bump();
    let (xs, ys) = (road.distances(), road.heights());
    x[DISTANCE] = 1.2345;
    m.set_states(&x);
    let j = xs.iter().position(|&d| d > 1.2345).unwrap() - 1;
    let chord = (ys[j + 1] - ys[j]) / (xs[j + 1] - xs[j]);
    let zr = ys[j] + chord * (1.2345 - xs[j]);
    let (kt, ct, mu) = (200000.0, 125.0, 100.0);
    let force = kt * zr + ct * V * chord;
    let expect = kt * V * chord - ct * force / mu;
    let d = m.output_derivative(var(slot::TIRE_FORCE_FRONT), 1).unwrap();
    // Round-off of a handful of products of size 2e5·V·0.5: ≈ 1e-10 relative.
    assert!((d - expect).abs() < 1e-9 * expect.abs(), "{d} vs {expect}");
}

#[test]
fn input_derivatives_apply_to_one_step() {
    let mut m = model(DamperMode::Passive, Road::flat());
    m.set_real(slot::VEHICLE_SPEED, 10.0).unwrap();
    m.set_input_derivative(slot::VEHICLE_SPEED, 1, 2.0).unwrap();
    m.do_step(0.01).unwrap();
    // s = V0·h + dV·h²/2 exactly: RK4 integrates a linear rate without error.
    let s1 = m.get_real(slot::DISTANCE_TRAVELLED);
    assert!((s1 - (0.1 + 1e-4)).abs() < 1e-15, "{s1}");
    // The host's input is left exactly as set (issue 11, finding 3); the model continues
    // from the extrapolated 10.02 m/s.
    assert_eq!(m.get_real(slot::VEHICLE_SPEED), 10.0);
    // Cleared: the next step holds the speed it reached.
    m.do_step(0.01).unwrap();
    let s2 = m.get_real(slot::DISTANCE_TRAVELLED);
    assert!((s2 - s1 - 0.1002).abs() < 1e-14, "{}", s2 - s1);
    assert!(m.set_input_derivative(slot::VEHICLE_SPEED, 2, 1.0).is_err());
    assert!(m.set_input_derivative(slot::SPRUNG_MASS, 1, 1.0).is_err());
    // A ramp that would reverse the car is refused and nothing moves.
    m.set_input_derivative(slot::VEHICLE_SPEED, 1, -2000.0)
        .unwrap();
    let err = m.do_step(0.01).unwrap_err();
    assert!(err.starts_with("vehicle_speed would reach"), "{err}");
    assert_eq!(m.get_real(slot::DISTANCE_TRAVELLED), s2);
}

#[test]
fn a_blow_up_is_an_error_not_a_panic() {
    let mut m = model(DamperMode::Passive, Road::flat());
    m.set_states(&[1e306, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let err = m.do_step(1e-3).unwrap_err();
    // The exact passive step returns 1e306-sized states, which the physical guard refuses;
    // RK4 substeps (other modes) overflow and say so.
    assert!(err.starts_with("the solution diverge"), "{err}");
    assert_eq!(m.time(), 0.0);
    let mut m = model(DamperMode::SelfTuning, Road::flat());
    m.set_states(&[1e306, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let err = m.do_step(1e-3).unwrap_err();
    assert!(err.starts_with("state became non-finite at t = "), "{err}");
    assert_eq!(m.time(), 0.0);
}

/// A run of 1 ms steps at `internal_step` = 1e-3 s with the front wheel's parameters
/// set (before initialisation): the number of steps that returned Ok, and how it ended.
fn stiff_run(setup: &[(usize, f64)], steps: usize) -> (usize, Result<(), String>, f64) {
    let mut m = HalfCarModel::new(None);
    m.set_integer(slot::DAMPER_MODE, DamperMode::Passive as i32)
        .unwrap();
    m.set_real(slot::INTERNAL_STEP, 1e-3).unwrap();
    for &(s, v) in setup {
        m.set_real(s, v).unwrap();
    }
    if let Err(e) = m.exit_initialization_with_road(Road::paper_bump()) {
        return (0, Err(e), 0.0);
    }
    let mut peak: f64 = 0.0;
    for k in 0..steps {
        if let Err(e) = m.do_step(1e-3) {
            return (k, Err(e), peak);
        }
        peak = peak.max(m.get_real(slot::WHEEL_DISPLACEMENT_FRONT).abs());
    }
    (steps, Ok(()), peak)
}

#[test]
fn a_stiff_wheel_gets_stable_substeps_instead_of_a_diverging_run() {
    // Issue 11, finding 2, with the bounds of today's interface: a 0.01 kg wheel on the
    // default 200 kN/m tire. Its fastest mode (≈ −587,500 1/s with the semi-active damper
    // at damping_max, overdamped) needs RK4 substeps ≤ 4.7e-6 s; at internal_step = 1e-3 s
    // the old code diverged as soon as the wheel met the bump (t = 0.09 s).
    let (ok, end, peak) = stiff_run(&[(slot::UNSPRUNG_MASS_FRONT, 0.01)], 200);
    assert_eq!((ok, &end), (200, &Ok(())), "peak |zu1| {peak}");
    // Over the 0.1 m bump a wheel this light follows the road: |zu1| ≤ 0.1 m plus the
    // 1e-3 of it the suspension's pull adds (ks/kt = 0.15 times the body's motion).
    assert!(peak < 0.12, "peak |zu1| = {peak} m");
    // And the choice is logged once, with its reason.
    let mut m = HalfCarModel::new(None);
    m.set_real(slot::INTERNAL_STEP, 1e-3).unwrap();
    m.set_real(slot::UNSPRUNG_MASS_FRONT, 0.01).unwrap();
    m.exit_initialization_with_road(Road::flat()).unwrap();
    let mut log = Vec::new();
    m.drain_messages(&mut |s| log.push(s.to_string()));
    assert!(
        log.iter()
            .any(|l| l.starts_with("internal_step = 0.001 s is beyond the RK4 stability limit")),
        "{log:?}"
    );
}

#[test]
fn a_car_too_stiff_for_any_substep_is_refused_at_initialisation_and_on_retune() {
    let (_, end, _) = stiff_run(&[(slot::UNSPRUNG_MASS_FRONT, 1e-7)], 1);
    let err = end.unwrap_err();
    assert!(
        err.contains("too stiff") && err.contains("unsprung_mass_front = 1e-7 kg makes it so"),
        "{err}"
    );
    // On a re-tune: refused, nothing applied, the run goes on.
    let mut m = model(DamperMode::Passive, Road::paper_bump());
    let err = m.set_real(slot::UNSPRUNG_MASS_REAR, 1e-7).unwrap_err();
    assert!(
        err.contains("unsprung_mass_rear = 1e-7 kg makes it so"),
        "{err}"
    );
    assert!(
        err.ends_with("(this call set unsprung_mass_rear = 1e-7 kg; nothing was changed)"),
        "{err}"
    );
    assert_eq!(m.get_real(slot::UNSPRUNG_MASS_REAR), 80.0);
    m.do_step(1e-3).unwrap();
}

#[test]
fn a_diverging_state_is_an_error_whatever_the_stepper() {
    // A state no physical run reaches, finite: the post-step guard refuses the step.
    let mut m = model(DamperMode::Passive, Road::paper_bump());
    m.set_states(&[0.0, 0.0, 50.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let err = m.do_step(1e-3).unwrap_err();
    assert!(
        err.starts_with("the solution diverges: wheel_displacement_front = ")
            && err.contains("beyond the physical bound 2 m"),
        "{err}"
    );
    assert_eq!(m.time(), 0.0);
    let mut m = model(DamperMode::Passive, Road::flat());
    m.set_states(&[0.0, 1.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    assert!(m.do_step(1e-3).unwrap_err().contains("body_pitch = "));
}

#[test]
fn model_exchange_derivatives_reproduce_co_simulation() {
    // The host's view: integrate the ME right-hand side with RK4 at 0.1 ms and compare
    // with CS.
    for mode in [DamperMode::Passive, DamperMode::SelfTuning] {
        let mut cs = model(mode, Road::paper_bump());
        // No saturation (see co_simulation_does_not_depend_on_the_communication_step): every
        // CS step is exact.
        cs.set_real(slot::ACTUATOR_FORCE_LIMIT, 1e6).unwrap();
        let mut me = cs.clone();
        let mut x = [0.0; N_STATES];
        me.get_states(&mut x);
        let mut f = |t: f64, x: &[f64; N_STATES]| {
            me.set_time(t);
            me.set_states(x);
            let mut dx = [0.0; N_STATES];
            me.derivatives(&mut dx);
            dx
        };
        // The passive CS step is exact across the bump's kinks; a host integrating the ME
        // right-hand side must stop at them to match it (RK4 straddling a kink errs by
        // ≈ 1e-4 m/s there). The model places each kink SEGMENT_LOOKAHEAD before a
        // breakpoint (a wheel sits on the segment holding its position + 1 nm); the host
        // stops 0.5 nm before and 0.5 nm after it, so every stage of a substep but those of
        // the 1 nm one across the kink (≈ 1e-10 s: an error ≈ 1e-9 m/s at the bump's edge)
        // sees the segment its substep lies on.
        let mut kinks = Vec::new();
        {
            let road = Road::paper_bump();
            let v = cs.get_real(slot::VEHICLE_SPEED);
            let wheelbase = VehicleParams::default().wheelbase();
            for (&d, &c) in road.distances().iter().zip(road.slope_changes()) {
                if c != 0.0 {
                    for offset in [0.0, wheelbase] {
                        for side in [1.5, 0.5] {
                            kinks.push((d + offset - side * SEGMENT_LOOKAHEAD) / v);
                        }
                    }
                    if mode == DamperMode::SelfTuning {
                        // The feed-forward's curvature jumps where a breakpoint enters the
                        // windows' far end, preview_distance ahead of the front wheel.
                        kinks.push((d - cs.get_real(slot::PREVIEW_DISTANCE)) / v);
                    }
                }
            }
        }
        let mut worst: f64 = 0.0;
        for k in 0..50 {
            let t = k as f64 * 1e-2;
            let mut cuts: Vec<f64> = kinks
                .iter()
                .copied()
                .filter(|&c| c > t && c < t + 1e-2)
                .collect();
            cuts.sort_by(f64::total_cmp);
            cuts.push(t + 1e-2);
            let mut from = t;
            for cut in cuts {
                x = solver::integrate(&mut f, from, &x, cut - from, 1e-4).unwrap();
                from = cut;
            }
            cs.do_step(1e-2).unwrap();
            let y = cs.state();
            for i in 0..8 {
                worst = worst.max((x[i] - y[i]).abs() / (1e-3 + y[i].abs()));
            }
        }
        eprintln!("{mode:?}: ME vs CS over 0.5 s: {worst:e}");
        // The CS step is exact, so the difference is the ME run's error: RK4 at 0.1 ms
        // between kinks (≈ t·|λ|⁵·dt⁴/120 ≈ 1e-9 of a state) and the 1 nm substeps across
        // them, ≈ 18 m/s² · 1e-10 s ≈ 2e-9 m/s at the bump's edge against the 1e-3 floor
        // (measured 2.2e-7 passive; CS on RK4 across the kinks would differ by 1e-1). The
        // self-tuning feed-forward has no kink of its own (its slope is continuous; only its
        // curvature jumps where a breakpoint enters a window), so the same bound holds.
        assert!(worst < 1e-6, "{mode:?}: {worst:e}");
    }
}

/// Peak |z̈| (m/s²), final running RMS (m/s²) and peak |u| (N) over `t_end` seconds.
fn comfort(mode: DamperMode, t_end: f64) -> (f64, f64, f64) {
    let mut m = model(mode, Road::paper_bump());
    let (mut peak, mut force): (f64, f64) = (0.0, 0.0);
    for _ in 0..(t_end / 1e-3).round() as usize {
        m.do_step(1e-3).unwrap();
        peak = peak.max(m.get_real(slot::BODY_HEAVE_ACCELERATION).abs());
        force = force
            .max(m.get_real(slot::ACTUATOR_FORCE_FRONT).abs())
            .max(m.get_real(slot::ACTUATOR_FORCE_REAR).abs());
    }
    (peak, m.get_real(slot::RMS_HEAVE_ACCELERATION), force)
}

#[test]
fn self_tuning_improves_comfort_within_the_force_limit() {
    let passive = comfort(DamperMode::Passive, 3.0);
    let active = comfort(DamperMode::SelfTuning, 3.0);
    eprintln!("passive (peak, rms, |u|max) {passive:?}, self_tuning {active:?}");
    assert_eq!(passive.2, 0.0);
    // The limit is 3000 N; saturate() clamps exactly.
    assert!(active.2 <= 3000.0, "{}", active.2);
    // DESIGN §3.3 expects roughly half; demand a clear improvement.
    assert!(
        active.1 < 0.8 * passive.1,
        "rms {} vs {}",
        active.1,
        passive.1
    );
    assert!(
        active.0 < 0.8 * passive.0,
        "peak {} vs {}",
        active.0,
        passive.0
    );
}

#[test]
fn semi_active_only_dissipates() {
    let mut m = model(DamperMode::SemiActive, Road::paper_bump());
    let mut worked = false;
    for _ in 0..600 {
        m.do_step(1e-3).unwrap();
        for (u, c) in [
            (slot::ACTUATOR_FORCE_FRONT, slot::EQUIVALENT_DAMPING_FRONT),
            (slot::ACTUATOR_FORCE_REAR, slot::EQUIVALENT_DAMPING_REAR),
        ] {
            let (u, c) = (m.get_real(u), m.get_real(c));
            // Ca = −u/v is the damping the actuator shows: within [damping_min, damping_max];
            // the 1e-9 allows round-off in −(−c·v)/v.
            assert!((-1e-9..=5000.0 * (1.0 + 1e-12)).contains(&c), "Ca = {c}");
            worked |= u.abs() > 1.0;
        }
    }
    assert!(worked, "the semi-active damper never acted over the bump");
}

#[test]
fn damper_mode_can_switch_at_run_time() {
    let mut m = model(DamperMode::Passive, Road::paper_bump());
    m.drain_messages(&mut |_| {});
    m.set_states(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.7, 0.0]);
    assert_eq!(m.get_real(slot::ACTUATOR_FORCE_FRONT), 0.0);
    m.set_integer(slot::DAMPER_MODE, 3).unwrap();
    let mut log = Vec::new();
    m.drain_messages(&mut |s| log.push(s.to_string()));
    assert_eq!(log, ["damper_mode changed to self_tuning (3)"]);
    // 0.3 m before the bump, inside the 1 m preview: the feed-forward already acts.
    assert!(m.get_real(slot::ACTUATOR_FORCE_FRONT).abs() > 1.0);
}

mod allocations {
    use std::alloc::{GlobalAlloc, Layout, System};
    use std::cell::Cell;

    thread_local! {
        static COUNT: Cell<usize> = const { Cell::new(0) };
    }

    /// Counts this thread's allocations and passes everything on to the system allocator.
    struct Counting;

    // SAFETY: defers to System for every operation; the counter has no effect on memory.
    unsafe impl GlobalAlloc for Counting {
        unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
            COUNT.with(|c| c.set(c.get() + 1));
            // SAFETY: same contract as the caller's.
            unsafe { System.alloc(layout) }
        }
        unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
            // SAFETY: same contract as the caller's.
            unsafe { System.dealloc(ptr, layout) }
        }
        unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, size: usize) -> *mut u8 {
            COUNT.with(|c| c.set(c.get() + 1));
            // SAFETY: same contract as the caller's.
            unsafe { System.realloc(ptr, layout, size) }
        }
    }

    #[global_allocator]
    static ALLOCATOR: Counting = Counting;

    /// Allocations made on this thread so far.
    pub fn count() -> usize {
        COUNT.with(Cell::get)
    }
}

#[test]
fn stepping_and_derivatives_do_not_allocate() {
    for mode in [
        DamperMode::Passive,
        DamperMode::SemiActive,
        DamperMode::SelfTuning,
    ] {
        let mut m = model(mode, Road::paper_bump());
        let mut dx = [0.0; N_STATES];
        let mut z = [0.0; N_EVENT_INDICATORS];
        let before = allocations::count();
        // 0.3 s of 1 ms steps: both wheels and the preview window cross the bump.
        for _ in 0..300 {
            m.do_step(1e-3).unwrap();
            m.derivatives(&mut dx);
            m.event_indicators(&mut z);
            m.get_real(slot::TIRE_LOAD_FRONT);
        }
        assert_eq!(allocations::count() - before, 0, "{mode:?}");
    }
}

/// Runs `t_end` seconds in steps of `h` with V ramping at 12 m/s² from 8 m/s through
/// input derivatives, front wheel starting at `start` m; records the state every 10 ms.
fn ramp(mode: DamperMode, start: f64, h: f64, t_end: f64) -> Vec<[f64; N_STATES]> {
    let mut m = HalfCarModel::new(None);
    m.set_integer(slot::DAMPER_MODE, mode as i32).unwrap();
    m.set_real(slot::START_POSITION, start).unwrap();
    m.set_real(slot::VEHICLE_SPEED, 8.0).unwrap();
    m.exit_initialization_with_road(Road::paper_bump()).unwrap();
    let mut out = Vec::new();
    let every = (1e-2 / h).round() as usize;
    for k in 0..(t_end / h).round() as usize {
        // What a host does: the input and its slope at each communication point.
        m.set_real(slot::VEHICLE_SPEED, 8.0 + 12.0 * k as f64 * h)
            .unwrap();
        m.set_input_derivative(slot::VEHICLE_SPEED, 1, 12.0)
            .unwrap();
        m.do_step(h).unwrap();
        if (k + 1) % every == 0 {
            out.push(m.state());
        }
    }
    out
}

#[test]
fn a_speed_ramp_is_followed_within_the_step() {
    // The plant sees V(t) exactly, so 1 ms and 10 ms steps agree as at constant speed.
    let (a, b) = (
        ramp(DamperMode::Passive, 0.0, 1e-3, 0.5),
        ramp(DamperMode::Passive, 0.0, 1e-2, 0.5),
    );
    // s = 8·t + 6·t² = 5.5 m at 0.5 s: RK4 is exact on this polynomial.
    let s_end = b.last().unwrap()[DISTANCE];
    assert!((s_end - 5.5).abs() < 1e-12, "{s_end}");
    let d = max_relative_difference(&a, &b, 8);
    eprintln!("speed ramp, passive: 1 ms vs 10 ms {d:e}");
    assert!(d < 1e-9, "{d:e}");
    // Self-tuning: the preview kernel follows the ramp once per substep, on the same
    // substep grid for both step sizes. Short: each kernel rebuild is costly in debug.
    let (a, b) = (
        ramp(DamperMode::SelfTuning, 0.9, 1e-3, 0.02),
        ramp(DamperMode::SelfTuning, 0.9, 1e-2, 0.02),
    );
    let d = max_relative_difference(&a, &b, 8);
    eprintln!("speed ramp, self_tuning: 1 ms vs 10 ms {d:e}");
    assert!(d < 1e-9, "{d:e}");
}

#[test]
fn a_self_tuning_ramp_over_the_bump_matches_constant_speed_tenth_steps() {
    // Reference: the same car stepped at constant speed in 0.1 ms steps, each at the ramp's
    // speed at its midpoint (so the distance is exact and the preview is built for that
    // speed, the per-substep preparation of the old ramp path), against the 1 ms ramp
    // through input derivatives, whose preview follows V(t) within the step. Both use the
    // same 0.1 ms RK4 grid over the bump and exact steps elsewhere, so they differ by the
    // reference's speed error: |V − V_mid| ≤ 12 m/s²·0.05 ms = 6e-4 m/s (7.5e-5 of V), which
    // moves u_ff by about 5× that (preview test: 9e-3 for 1.7e-3), ≤ 4e-4 of its peak, with
    // opposite signs in the two halves of each step. The car (|λ| ≤ 100 1/s, |λ|·0.1 ms ≤
    // 0.01) sees it averaged, ≲ 0.01 of it: 4e-6 of the peak (measured 2.9e-7 while both
    // runs took the same RK4 substeps). The constant-speed reference now steps exactly across
    // the bump while the ramp still takes RK4 substeps there, whose error straddling the
    // bump's kinks is ≈ 1e-4 of the peak (the ME test's "1e-1" over 0.5 s of 1e-2 floors):
    // the bound is that, 1e-4 (measured 4.2e-5); a ramp holding its build speed instead of
    // following V(t) is off by 8e-3 and still fails it.
    let (rate, h_ref, t_end): (f64, f64, f64) = (12.0, 1e-4, 0.5);
    let a = ramp(DamperMode::SelfTuning, 0.0, 1e-3, t_end);
    let mut m = HalfCarModel::new(None);
    m.set_integer(slot::DAMPER_MODE, DamperMode::SelfTuning as i32)
        .unwrap();
    m.set_real(slot::VEHICLE_SPEED, 8.0).unwrap();
    m.exit_initialization_with_road(Road::paper_bump()).unwrap();
    let mut b = Vec::new();
    let every = (1e-2 / h_ref).round() as usize;
    for k in 0..(t_end / h_ref).round() as usize {
        let v_mid = 8.0 + rate * (k as f64 + 0.5) * h_ref;
        m.set_real(slot::VEHICLE_SPEED, v_mid).unwrap();
        m.do_step(h_ref).unwrap();
        if (k + 1) % every == 0 {
            b.push(m.state());
        }
    }
    // s = 8·t + 6·t²: both integrate a linear speed exactly.
    let s_end = [a.last().unwrap()[DISTANCE], b.last().unwrap()[DISTANCE]];
    assert!(s_end.iter().all(|s| (s - 5.5).abs() < 1e-9), "{s_end:?}");
    let d = max_relative_difference(&a, &b, 8);
    eprintln!("self_tuning ramp over the bump: 1 ms vs 0.1 ms constant-speed steps {d:e}");
    assert!(d < 1e-4, "{d:e}");
}

#[test]
#[ignore = "timing, run with --release --ignored --nocapture"]
fn bench_do_step() {
    for mode in [DamperMode::Passive, DamperMode::SelfTuning] {
        let mut m = model(mode, Road::paper_bump());
        let start = std::time::Instant::now();
        let n = 5000;
        for _ in 0..n {
            m.do_step(1e-3).unwrap();
        }
        let per = start.elapsed().as_secs_f64() / n as f64;
        eprintln!("{mode:?}: do_step(1 ms) {:.0} ns", per * 1e9);
    }
}

#[test]
fn the_preview_costate_carries_the_feed_forward_across_the_bump() {
    // Every 1 ms step with the bump inside a preview window is exact (no actuator limit
    // reached), and the costate it ends with gives the feed-forward of the kernel-table
    // path (an independent computation: block sums of a Hermite-tabulated kernel, accurate
    // to ≈ 1e-10 of the peak) and equals the costate rebuilt from its definition (a Horner
    // chain over the window's breakpoints) at that position. Bound 1e-9 of the peak
    // feed-forward for both: far above the table's error, far below the 1e-4 of a costate
    // missing one breakpoint's jump (each of the 601 carries ≈ 1/600 of the bump).
    let mut m = model(DamperMode::SelfTuning, Road::paper_bump());
    m.set_real(slot::ACTUATOR_FORCE_LIMIT, 1e6).unwrap();
    let mut table = m.plant.controller.clone().unwrap();
    let preview = m.plant.control.preview_distance;
    table.set_preview_on(&m.plant.road, V, preview, m.plant.car.params.wheelbase());
    let (mut carried, mut rebuilt, mut peak, mut checked) = (0.0_f64, 0.0_f64, 0.0_f64, 0);
    for _ in 0..450 {
        let before = m.exact_steps();
        m.do_step(1e-3).unwrap();
        assert!(
            m.exact_steps() > before,
            "a step at t = {} was not exact",
            m.time
        );
        let (Some(c), Some(ends)) = (m.plant.costate, m.plant.costate_ends) else {
            continue;
        };
        let controller = m.plant.controller.as_ref().unwrap();
        let force = controller.costate_maps().0;
        let ends_u = ends.end_terms(&m.plant.road, c.front, &mut [0; 3]);
        let expected = table.feedforward(&m.plant.road, c.front);
        let scratch = ends.costate_at(controller, &m.plant.road, c.front);
        let u = force * SVector::<f64, 8>::from(c.g);
        let us = force * SVector::<f64, 8>::from(scratch);
        for i in 0..2 {
            carried = carried.max((u[i] + ends_u[i] - expected[i]).abs());
            rebuilt = rebuilt.max((us[i] - u[i]).abs());
            peak = peak.max(expected[i].abs());
        }
        checked += 1;
    }
    eprintln!(
        "costate over {checked} steps: carried {carried:e} N, rebuilt {rebuilt:e} N, peak {peak:e} N"
    );
    assert!(checked > 300, "{checked}");
    assert!(
        carried < 1e-9 * peak && rebuilt < 1e-9 * peak,
        "{carried:e} {rebuilt:e} {peak:e}"
    );
}

#[test]
fn a_state_saved_inside_the_preview_window_continues_to_rounding() {
    // The costate is part of the saved state: a restore in the middle of the bump continues
    // as the run that was saved, to rounding. Not to the bit: the cached discretisations are
    // derived data, rebuilt on restore, and whether a piece of road meets a cached e^{Fτ} or
    // a Taylor series depends on the pieces seen before (both exact to ≈ 1e-15). Bound 1e-12
    // of each state (measured 5.6e-13); the costate itself must come back to the bit.
    let mut m = model(DamperMode::SelfTuning, Road::paper_bump());
    for _ in 0..120 {
        m.do_step(1e-3).unwrap();
    }
    assert!(m.plant.costate.is_some());
    let mut bytes = Vec::new();
    m.save(&mut bytes);
    let mut r = model(DamperMode::SelfTuning, Road::flat());
    r.restore(&bytes).unwrap();
    assert_eq!(r.plant.costate, m.plant.costate);
    for _ in 0..200 {
        m.do_step(1e-3).unwrap();
        r.do_step(1e-3).unwrap();
    }
    let d = max_relative_difference(&[m.state()], &[r.state()], 8);
    eprintln!("restored inside the window: {d:e}");
    assert!(d < 1e-12, "{d:e}");
}

#[test]
fn a_semi_active_car_before_the_bump_stays_at_rest_then_carries_its_costate() {
    // While the bump is in the preview window but not yet under a wheel, the semi-active
    // damper has v = 0 and exerts no force whatever the preview demands (damper::semi_active):
    // the car must stay exactly at rest, and carries no costate (it moves nothing yet). Once
    // the car moves, the costate built where it starts and carried from step to step must
    // give the kernel-table path's feed-forward (bound 1e-9 of the peak, as for the
    // self-tuning costate above), and most window steps must be exact pieces.
    let mut m = model(DamperMode::SemiActive, Road::paper_bump());
    let mut table = m.plant.controller.clone().unwrap();
    let preview = m.plant.control.preview_distance;
    table.set_preview_on(&m.plant.road, V, preview, m.plant.car.params.wheelbase());
    let first = m.plant.rough.unwrap().0;
    let mut at_rest = 0;
    loop {
        let front = m.plant.control.start_position + m.state()[DISTANCE];
        if front + 2.0 * V * 1e-3 >= first {
            break;
        }
        m.do_step(1e-3).unwrap();
        let x = m.state();
        assert!(
            x[..8]
                .iter()
                .chain(&x[COMFORT..COMFORT + 8])
                .all(|&v| v == 0.0),
            "moved at t = {}: {x:?}",
            m.time
        );
        assert!(m.plant.costate.is_none(), "carried at rest, t = {}", m.time);
        at_rest += 1;
    }
    assert!(at_rest > 50, "{at_rest}");
    let (before, mut window_steps) = (m.exact_steps(), 0);
    let (mut worst, mut peak, mut carried) = (0.0_f64, 0.0_f64, 0);
    // Up to the end of the window steps: the costate carried, then no longer needed.
    while (carried == 0 || m.plant.costate.is_some()) && window_steps < 2000 {
        m.do_step(1e-3).unwrap();
        window_steps += 1;
        let Some(c) = m.plant.costate else { continue };
        let (controller, ends) = (
            m.plant.controller.as_ref().unwrap(),
            m.plant.costate_ends.unwrap(),
        );
        let u = controller.costate_maps().0 * SVector::<f64, 8>::from(c.g);
        let ends_u = ends.end_terms(&m.plant.road, c.front, &mut [0; 3]);
        let expected = table.feedforward(&m.plant.road, c.front);
        for i in 0..2 {
            worst = worst.max((u[i] + ends_u[i] - expected[i]).abs());
            peak = peak.max(expected[i].abs());
        }
        carried += 1;
    }
    eprintln!(
        "semi-active at rest for {at_rest} steps; costate carried over {carried} window steps: \
         {worst:e} N of {peak:e} N"
    );
    assert!(carried > 100, "{carried}");
    assert!(worst < 1e-9 * peak, "{worst:e} {peak:e}");
    let exact = m.exact_steps() - before;
    eprintln!("semi-active over the bump: {exact} of {window_steps} window steps exact");
    assert!(2 * exact > window_steps as u64, "{exact} of {window_steps}");
}

#[test]
fn a_reset_instance_keeps_no_discretisation_of_its_last_run() {
    // fmi2Reset keeps the exact stepper's slots (their allocation), not what they hold: a run
    // after a reset with another sprung mass must equal, bit for bit, the run of a new
    // instance with that mass (a cached e^{Fh} of the old car would move every state).
    let run = |m: &mut HalfCarModel| {
        m.set_integer(slot::DAMPER_MODE, DamperMode::SemiActive as i32)
            .unwrap();
        m.set_real(slot::SPRUNG_MASS, 1800.0).unwrap();
        m.set_start_time(0.0);
        m.exit_initialization_with_road(Road::paper_bump()).unwrap();
        for _ in 0..400 {
            m.do_step(1e-3).unwrap();
        }
        (m.state(), m.discretisations_built())
    };
    let mut used = model(DamperMode::SemiActive, Road::paper_bump());
    for _ in 0..400 {
        used.do_step(1e-3).unwrap();
    }
    assert!(used.discretisations_built() > 0);
    used.reset(None);
    let (after_reset, built) = run(&mut used);
    let (fresh, fresh_built) = run(&mut HalfCarModel::new(None));
    assert_eq!(after_reset, fresh);
    assert_eq!(
        built, fresh_built,
        "the reset instance reused a discretisation"
    );
}
