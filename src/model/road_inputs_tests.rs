//! Road heights as inputs (`road_profile` = 3) against the same road as a table.

use super::*;
use crate::model::iso8608::{self, RoadSpec};

/// 10 m/s and 1 ms steps move the wheels 1 cm a step; the generated grid is 5 cm and the
/// wheelbase 2.7 m, so both wheels cross breakpoints only at step ends and the road under
/// each wheel is one straight segment within a step, in both models alike.
const SPEED: f64 = 10.0;
const STEP: f64 = 1e-3;

fn road() -> Road {
    let spec = RoadSpec {
        class: 4,
        seed: 11,
        length: 60.0,
        waviness: 2.0,
    };
    iso8608::generate(&spec).unwrap().road
}

fn model(mode: DamperMode, profile: RoadProfile, road: Road) -> HalfCarModel {
    model_with(mode, profile, road, &[])
}

fn model_with(
    mode: DamperMode,
    profile: RoadProfile,
    road: Road,
    setup: &[(usize, f64)],
) -> HalfCarModel {
    let mut m = HalfCarModel::new(None);
    for &(s, v) in setup {
        m.set_real(s, v).unwrap();
    }
    m.set_integer(slot::DAMPER_MODE, mode as i32).unwrap();
    m.set_integer(slot::ROAD_PROFILE, profile as i32).unwrap();
    m.set_real(slot::VEHICLE_SPEED, SPEED).unwrap();
    m.set_start_time(0.0);
    m.exit_initialization_with_road(road).unwrap();
    m
}

/// Feeds `rig` the heights and rates the table model `table` sees now, as inputs with
/// derivatives for the next step.
fn feed(rig: &mut HalfCarModel, table: &HalfCarModel, road: &Road) {
    let front = table.reals[slot::DISTANCE_TRAVELLED];
    let rear = front - table.plant.car.params.wheelbase();
    for (x, s) in [
        (front, slot::ROAD_HEIGHT_INPUT_FRONT),
        (rear, slot::ROAD_HEIGHT_INPUT_REAR),
    ] {
        let (y, slope) = road_ahead(road, x);
        rig.set_real(s, y).unwrap();
        rig.set_input_derivative(s, 1, SPEED * slope).unwrap();
    }
}

/// Without tire damping: the road rate then enters nowhere, and the table model's designed
/// look-ahead (its last RK4 stage of a step that ends on a breakpoint already takes the next
/// segment's slope, see SEGMENT_LOOKAHEAD) changes nothing, so the two must agree to
/// round-off. The heights still come from the input derivatives (y0 + ẏ·τ within a step).
const NO_TIRE_DAMPING: [(usize, f64); 2] = [
    (slot::TIRE_DAMPING_FRONT, 0.0),
    (slot::TIRE_DAMPING_REAR, 0.0),
];

#[test]
fn passive_on_input_heights_equals_the_table() {
    let road = road();
    let mut table = model_with(
        DamperMode::Passive,
        RoadProfile::Table,
        road.clone(),
        &NO_TIRE_DAMPING,
    );
    let mut rig = model_with(
        DamperMode::Passive,
        RoadProfile::Inputs,
        Road::flat(),
        &NO_TIRE_DAMPING,
    );
    let mut worst: f64 = 0.0;
    let mut largest: f64 = 0.0;
    // 5 s: 50 m, the rear wheel over 47 m of the road.
    for _ in 0..5000 {
        feed(&mut rig, &table, &road);
        table.do_step(STEP).unwrap();
        rig.do_step(STEP).unwrap();
        let (a, b) = (table.state(), rig.state());
        for i in 0..8 {
            worst = worst.max((a[i] - b[i]).abs());
            largest = largest.max(a[i].abs());
        }
    }
    // Both take exact steps on the same affine road per step (the breakpoints fall on step
    // ends, see SPEED; the rig's heights are its input derivatives' lines).
    // So they agree to rounding (measured 1.3e-13 of the largest state); 1e-12 bounds it,
    // where RK4 on either side would differ by ≈ 4e-11.
    eprintln!("rig vs table: {:e} of the largest state", worst / largest);
    assert!(largest > 1e-3, "the road must move the car: {largest}");
    assert!(
        worst <= 1e-12 * largest,
        "largest state difference {worst:e} (states up to {largest:e})"
    );
}

#[test]
fn self_tuning_on_input_heights_lacks_exactly_the_preview_term() {
    // At every step end, each model's actuator force is the saturated LQR feedback of its
    // own state, plus, in the table model only, the preview feed-forward read on the road
    // ahead: the difference between the modes is exactly that term.
    let road = road();
    let mut table = model(DamperMode::SelfTuning, RoadProfile::Table, road.clone());
    let mut rig = model(DamperMode::SelfTuning, RoadProfile::Inputs, Road::flat());
    let limit = table.plant.control.actuator_force_limit;
    let mut largest_ff: f64 = 0.0;
    for step in 0..3000 {
        feed(&mut rig, &table, &road);
        table.do_step(STEP).unwrap();
        rig.do_step(STEP).unwrap();
        if step % 10 != 0 {
            continue;
        }
        feed(&mut rig, &table, &road);
        for (m, preview) in [(&mut table, true), (&mut rig, false)] {
            let x = m.state();
            let force = [
                m.get_real(slot::ACTUATOR_FORCE_FRONT),
                m.get_real(slot::ACTUATOR_FORCE_REAR),
            ];
            let mut mech = MechState::zeros();
            for i in 0..8 {
                mech[i] = x[i];
            }
            let front = x[DISTANCE];
            let rear = front - m.plant.car.params.wheelbase();
            let (y1, s1) = road_ahead(&road, front);
            let (y2, s2) = road_ahead(&road, rear);
            let zr = RoadInput {
                height: [y1, y2],
                rate: [SPEED * s1, SPEED * s2],
            };
            let c = m.plant.controller.as_ref().unwrap();
            let fb = -(c.gain() * m.plant.car.relative_state(&mech, &zr));
            let ff = if preview {
                c.feedforward(&road, front)
            } else {
                [0.0; 2]
            };
            if preview {
                largest_ff = largest_ff.max(ff[0].abs()).max(ff[1].abs());
            }
            let expected = damper::saturate([fb[0] + ff[0], fb[1] + ff[1]], limit);
            for k in 0..2 {
                // Same operations in the same order up to the heights' rounding: 1e-9 N.
                assert!(
                    (force[k] - expected[k]).abs() <= 1e-9 * (1.0 + expected[k].abs()),
                    "step {step}, preview {preview}, corner {k}: {} vs {}",
                    force[k],
                    expected[k]
                );
            }
        }
    }
    // The preview term is not negligible on this road, so the check above separates the modes.
    assert!(largest_ff > 50.0, "largest feed-forward {largest_ff} N");
}

#[test]
fn the_input_derivative_is_the_road_rate_of_the_tire_damper() {
    // Ft = kt·(zr − zu) + ct·( żr − żu) with żr the input derivative (0 once a step used it).
    let mut rig = model(DamperMode::Passive, RoadProfile::Inputs, Road::flat());
    rig.set_real(slot::ROAD_HEIGHT_INPUT_FRONT, 0.02).unwrap();
    rig.set_input_derivative(slot::ROAD_HEIGHT_INPUT_FRONT, 1, 0.3)
        .unwrap();
    let p = rig.plant.car.params;
    let expected = p.tire_stiffness_front * 0.02 + p.tire_damping_front * 0.3;
    let got = rig.get_real(slot::TIRE_FORCE_FRONT);
    assert!(
        (got - expected).abs() <= 1e-12 * expected,
        "{got} vs {expected}"
    );
    assert_eq!(rig.get_real(slot::ROAD_HEIGHT_FRONT), 0.02);
    rig.do_step(0.01).unwrap();
    // The height was extrapolated over the step and now holds.
    assert!((rig.get_real(slot::ROAD_HEIGHT_FRONT) - 0.023).abs() < 1e-15);
    let zu = rig.get_real(slot::WHEEL_DISPLACEMENT_FRONT);
    let vu = rig.get_real(slot::WHEEL_VELOCITY_FRONT);
    let expected = p.tire_stiffness_front * (rig.get_real(slot::ROAD_HEIGHT_FRONT) - zu)
        - p.tire_damping_front * vu;
    let got = rig.get_real(slot::TIRE_FORCE_FRONT);
    assert!(
        (got - expected).abs() <= 1e-9 * expected.abs(),
        "{got} vs {expected}"
    );
}

#[test]
fn inputs_profile_logs_that_it_has_no_preview() {
    let mut m = model(DamperMode::SelfTuning, RoadProfile::Inputs, Road::flat());
    let mut log = Vec::new();
    m.drain_messages(&mut |s| log.push(s.to_string()));
    assert_eq!(
        log.iter()
            .filter(|s| s.contains("without the preview feed-forward"))
            .count(),
        1,
        "{log:?}"
    );
}

#[test]
fn road_parameters_are_fixed_and_checked() {
    let mut m = HalfCarModel::new(None);
    let e = m.set_integer(slot::ROAD_PROFILE, 4).unwrap_err();
    assert!(e.starts_with("road_profile = 4 is invalid"), "{e}");
    let e = m.set_integer(slot::ROAD_CLASS, 9).unwrap_err();
    assert!(e.starts_with("road_class = 9 is invalid"), "{e}");
    m.set_integer(slot::ROAD_PROFILE, 2).unwrap();
    m.set_integer(slot::ROAD_CLASS, 2).unwrap();
    m.set_real(slot::ROAD_LENGTH, 300.0).unwrap();
    m.set_start_time(0.0);
    m.exit_initialization().unwrap();
    let mut log = Vec::new();
    m.drain_messages(&mut |s| log.push(s.to_string()));
    assert!(
        log.iter()
            .any(|s| s.starts_with("generated ISO 8608 class B road: 300 m")),
        "{log:?}"
    );
    assert_eq!(m.plant.road.distances().len(), 6001);
    let e = m.set_integer(slot::ROAD_SEED, 5).unwrap_err();
    assert!(e.contains("fixed parameter"), "{e}");
    // A snapshot regenerates the road from the parameters: the same bits.
    let mut bytes = Vec::new();
    m.save(&mut bytes);
    let mut other = HalfCarModel::new(None);
    other.restore(&bytes).unwrap();
    assert_eq!(other.plant.road, m.plant.road);
    let mut again = Vec::new();
    other.save(&mut again);
    assert_eq!(again, bytes);
}
