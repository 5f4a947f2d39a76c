//! Tests of the exact stepper and of the subnormal flush, through the model's public face.

use super::*;
use crate::model::damper::DamperMode;
use crate::model::road::Road;
use crate::model::{HalfCarModel, Model, solver};
use crate::variables::{Kind, N_STATES, VARIABLES, slot};

fn model(mode: DamperMode, road: Road, setup: &[(usize, f64)]) -> HalfCarModel {
    let mut m = HalfCarModel::new(None);
    m.set_integer(slot::DAMPER_MODE, mode as i32).unwrap();
    for &(s, v) in setup {
        m.set_real(s, v).unwrap();
    }
    m.set_start_time(0.0);
    m.exit_initialization_with_road(road).unwrap();
    m
}

fn states(m: &HalfCarModel) -> [f64; N_STATES] {
    let mut x = [0.0; N_STATES];
    m.get_states(&mut x);
    x
}

/// A car released from a displaced, moving state on a flat road under a pitch moment that
/// ramps through its input derivative: no breakpoint, every step exact but for semi-active
/// switches that cannot be located, which take RK4 substeps of 1e-5 s (the reference's own
/// step, so that a comparison measures the exact steps). Returns the final state, each
/// state's peak magnitude along the run, the number of exact steps and of the switches
/// located inside them.
fn released(mode: DamperMode, h: f64, t_end: f64) -> ([f64; N_STATES], [f64; N_STATES], u64, u64) {
    let (x, peak, m) = released_with(mode, h, t_end, &[]);
    (x, peak, m.exact_steps(), m.switches_located())
}

/// [`released`] with the parameters `setup` set too; the final state, the peaks and the model.
fn released_with(
    mode: DamperMode,
    h: f64,
    t_end: f64,
    setup: &[(usize, f64)],
) -> ([f64; N_STATES], [f64; N_STATES], HalfCarModel) {
    let base = [(slot::PITCH_MOMENT, 200.0), (slot::INTERNAL_STEP, 1e-5)];
    let all: Vec<_> = base.iter().chain(setup).copied().collect();
    let mut m = model(mode, Road::flat(), &all);
    let mut x = states(&m);
    x[..8].copy_from_slice(&[0.05, -0.01, 0.02, -0.01, 0.3, 0.1, -0.5, 0.4]);
    m.set_states(&x);
    let steps = (t_end / h).round() as usize;
    let mut peak = x.map(f64::abs);
    for k in 0..steps {
        // M(t) = 200 + 50·t N·m, given to the FMU as value and slope at each step start.
        m.set_real(slot::PITCH_MOMENT, 200.0 + 50.0 * k as f64 * h)
            .unwrap();
        m.set_input_derivative(slot::PITCH_MOMENT, 1, 50.0).unwrap();
        m.do_step(h).unwrap();
        for (p, v) in peak.iter_mut().zip(states(&m)) {
            *p = p.max(v.abs());
        }
    }
    (states(&m), peak, m)
}

#[test]
fn exact_steps_do_not_depend_on_the_communication_step() {
    let (fine, peak, _, _) = released(DamperMode::Passive, 1e-4, 2.0);
    let (reference, _, _, _) = released(DamperMode::Passive, 1e-3, 2.0);
    for (h, against, tolerance) in [
        // 20,000 products of e^{F·0.1ms}, each exact to rounding (≈1e-16), against 2,000:
        // the rounding of the matrix exponential adds up to ≈2e-12 (measured 1.6e-12).
        (1e-4, fine, 5e-12),
        // At most 2,000 products on either side.
        (1e-2, reference, 1e-12),
        (5e-2, reference, 1e-12),
    ] {
        let x = if h == 1e-4 {
            reference
        } else {
            released(DamperMode::Passive, h, 2.0).0
        };
        for i in 0..N_STATES {
            let d = (x[i] - against[i]).abs();
            // Relative to the state's peak over the run (states cross zero).
            assert!(
                d <= tolerance * peak[i],
                "h = {h}: state {i}: {} vs {} (peak {})",
                x[i],
                against[i],
                peak[i]
            );
        }
    }
}

/// The model's own right-hand side (Model Exchange) integrated by RK4 at `dt`, with the pitch
/// moment ramp of [`released`] passed as a time-dependent input: an integrator independent of
/// the exact stepper.
fn rk4_reference(mode: DamperMode, dt: f64, t_end: f64) -> [f64; N_STATES] {
    rk4_reference_with(mode, dt, t_end, &[])
}

/// [`rk4_reference`] with the parameters `setup` set too.
fn rk4_reference_with(
    mode: DamperMode,
    dt: f64,
    t_end: f64,
    setup: &[(usize, f64)],
) -> [f64; N_STATES] {
    let base = [(slot::PITCH_MOMENT, 200.0)];
    let all: Vec<_> = base.iter().chain(setup).copied().collect();
    let mut me = model(mode, Road::flat(), &all);
    let mut x = states(&me);
    x[..8].copy_from_slice(&[0.05, -0.01, 0.02, -0.01, 0.3, 0.1, -0.5, 0.4]);
    let mut f = |t: f64, x: &[f64; N_STATES]| {
        me.set_real(slot::PITCH_MOMENT, 200.0 + 50.0 * t).unwrap();
        me.set_time(t);
        me.set_states(x);
        let mut dx = [0.0; N_STATES];
        me.derivatives(&mut dx);
        dx
    };
    solver::integrate(&mut f, 0.0, &x, t_end, dt).unwrap()
}

#[test]
fn exact_steps_match_fine_rk4_on_every_state_and_comfort_integral() {
    let t_end = 0.5;
    let (exact, _, _, _) = released(DamperMode::Passive, 1e-3, t_end);
    let fine = rk4_reference(DamperMode::Passive, 1e-5, t_end);
    for i in 0..N_STATES {
        let d = (exact[i] - fine[i]).abs();
        // RK4's global error at 1e-5 s on modes up to |λ| ≈ 900 1/s (Wk's 100 Hz low-pass) is
        // ≈ t·|λ|⁵·dt⁴/120 ≈ 2e-8 of the state, far less on the slower mechanical modes; the
        // exact stepper is exact to rounding and to the 1e-13 of its quadrature.
        assert!(
            d <= 1e-7 * fine[i].abs().max(1e-3),
            "state {i}: exact {} vs RK4 {}",
            exact[i],
            fine[i]
        );
    }
}

#[test]
fn semi_active_exact_steps_match_fine_rk4_across_damper_switches() {
    let t_end = 0.5;
    let (exact, peak, taken, located) = released(DamperMode::SemiActive, 1e-3, t_end);
    let fine = rk4_reference(DamperMode::SemiActive, 1e-5, t_end);
    eprintln!("exact steps: {taken} of 500, {located} switches located inside them");
    // The stretch must hold switches, located inside exact steps (a step whose switch cannot
    // be decided falls back to RK4 at the 1e-5 s substeps of `released`).
    assert!(
        located >= 10 && taken >= 400,
        "{taken} exact steps of 500, {located} switches"
    );
    let worst = (0..N_STATES)
        .map(|i| (exact[i] - fine[i]).abs() / peak[i].max(1e-3))
        .fold(0.0, f64::max);
    eprintln!("largest deviation from RK4 at 1e-5 s: {worst:e} of the state's peak");
    assert_within_switching_rk4(&exact, &fine, &peak);
}

/// Asserts that every state of `exact` is within 1e-8 of its `peak` (at least 1e-3) of the
/// fine RK4 reference `fine` across semi-active switches: they are located on the Taylor
/// series to rounding, the reference locates them in its 1e-5 s substeps; its own error is
/// ≤ 1/15 of its difference to RK4 at 2e-5 s, measured ≤ 1.6e-8 of the peak: ≈1e-9.
fn assert_within_switching_rk4(
    exact: &[f64; N_STATES],
    fine: &[f64; N_STATES],
    peak: &[f64; N_STATES],
) {
    for i in 0..N_STATES {
        let d = (exact[i] - fine[i]).abs();
        assert!(
            d <= 1e-8 * peak[i].max(1e-3),
            "state {i}: exact {} vs RK4 {}",
            exact[i],
            fine[i]
        );
    }
}

#[test]
fn semi_active_exact_steps_without_a_switch_do_not_depend_on_the_step() {
    // From the release of `released`, the first 10 ms stay in one region pair (both
    // corners' relative velocities are large, the demand well inside its region).
    let run = |h: f64, n: usize| {
        let mut m = model(
            DamperMode::SemiActive,
            Road::flat(),
            &[(slot::PITCH_MOMENT, 200.0)],
        );
        let mut x = states(&m);
        x[..8].copy_from_slice(&[0.05, -0.01, 0.02, -0.01, 0.3, 0.1, -0.5, 0.4]);
        m.set_states(&x);
        for _ in 0..n {
            m.do_step(h).unwrap();
        }
        assert_eq!(
            m.exact_steps(),
            n as u64,
            "h = {h}: not every step was exact"
        );
        states(&m)
    };
    let (one, ten) = (run(1e-2, 1), run(1e-3, 10));
    for i in 0..N_STATES {
        // Ten products of e^{F·1ms} against one e^{F·10ms} split into the same ten
        // sub-intervals: equal up to the rounding of the exponentials (≈1e-15 each).
        let scale = one[i].abs().max(ten[i].abs());
        assert!(
            (one[i] - ten[i]).abs() <= 1e-12 * scale,
            "state {i}: {} vs {}",
            one[i],
            ten[i]
        );
    }
}

#[test]
fn most_semi_active_steps_on_the_paper_bump_are_exact() {
    let mut m = model(DamperMode::SemiActive, Road::paper_bump(), &[]);
    let steps = 5000;
    for _ in 0..steps {
        m.do_step(1e-3).unwrap();
    }
    let share = 1.0 - m.exact_steps() as f64 / steps as f64;
    eprintln!(
        "semi_active steps on RK4 over 5 s at 1 ms: {:.1} %",
        100.0 * share
    );
    // 1.9 % at dab165b (2.3 % at 501f998): the 89 steps before the bump where the car rests
    // and only its costate moves (not the stepper's), and the RK4 fallback's 4 (a corner on
    // a saturated demand; 28 before the corners off a saturated demand were held and
    // velocities below 1e-9 m/s at samples accepted). 5 % catches a check that starts
    // refusing steps it held.
    assert!(share < 0.05, "{:.1} % of steps on RK4", 100.0 * share);
}

/// Asserts that no state, derivative or Real variable (inputs, parameters and the cached
/// outputs) of `m` is subnormal at time `t` (s).
fn assert_no_subnormal(m: &mut HalfCarModel, reals: &[usize], t: f64) {
    let x = states(m);
    for (i, v) in x.iter().enumerate() {
        assert!(!v.is_subnormal(), "state {i} = {v:e} at {t} s");
    }
    let mut dx = [0.0; N_STATES];
    m.derivatives(&mut dx);
    for (i, v) in dx.iter().enumerate() {
        assert!(!v.is_subnormal(), "derivative {i} = {v:e} at {t} s");
    }
    for &s in reals {
        let v = m.get_real(s);
        assert!(!v.is_subnormal(), "Real slot {s} = {v:e} at {t} s");
    }
}

#[test]
fn a_long_self_tuning_run_never_computes_on_subnormals() {
    // 600 s at 40 km/h: the bump (1–1.6 m, both wheels past it before 1 s), then flat road,
    // where every state decays towards 0 (body heave reached 1e-321 m after 300 s before the
    // flush). The bump is stepped at 1 ms (RK4 substeps of 1 ms, inside RK4's stability limit
    // for this car), the flat road by exact steps of 50 ms: the decay rates are the car's,
    // not the integrator's, so the long steps reach the same subnormal range, and every
    // communication point is checked.
    let mut m = model(
        DamperMode::SelfTuning,
        Road::paper_bump(),
        &[(slot::INTERNAL_STEP, 1e-3)],
    );
    let reals: Vec<usize> = VARIABLES
        .iter()
        .filter(|v| v.kind == Kind::Real)
        .map(|v| v.slot)
        .collect();
    let mut smallest = f64::INFINITY;
    let mut track = |m: &mut HalfCarModel, t: f64| {
        assert_no_subnormal(m, &reals, t);
        for v in states(m) {
            if v != 0.0 {
                smallest = smallest.min(v.abs());
            }
        }
    };
    let bump_steps = 2000;
    for k in 1..=bump_steps {
        m.do_step(1e-3).unwrap();
        track(&mut m, k as f64 * 1e-3);
    }
    let long_steps = 11_960;
    for k in 1..=long_steps {
        m.do_step(0.05).unwrap();
        track(&mut m, 2.0 + k as f64 * 0.05);
    }
    assert!((m.time() - 600.0).abs() < 1e-9, "ended at {} s", m.time());
    // The flush must have had something to do: the car is back at rest to the last bit.
    let x = states(&m);
    assert_eq!(&x[..8], &[0.0; 8], "mechanical states at 600 s: {x:?}");
    // And the decay did pass through the range where subnormals would have appeared.
    assert!(
        smallest < 1e-25,
        "smallest non-zero state magnitude: {smallest:e}"
    );
    eprintln!("smallest non-zero state magnitude seen: {smallest:e}");
}

#[test]
fn negligible_states_are_flushed_and_others_kept() {
    let nominal = [0.1, 1.0, 10.0];
    let mut x = [0.99e-31, -1e-30, 1e-320];
    assert!(flush_negligible(&mut x, &nominal));
    assert_eq!(x, [0.0, -1e-30, 0.0]);
    // It reports any state that is not finite, whatever its place, and keeps it.
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        for i in 0..3 {
            let mut x = [1.0, -2.0, 1e-320];
            x[i] = bad;
            assert!(!flush_negligible(&mut x, &nominal), "{bad} at {i}");
            assert_eq!(x[i].to_bits(), bad.to_bits());
        }
    }
    let mut x = [f64::MAX, -f64::MAX, f64::MIN_POSITIVE];
    assert!(flush_negligible(&mut x, &nominal), "finite extremes");
    // Anything the flush keeps has normal squares and fourth powers, as the comfort
    // integrals form them.
    let kept = NEGLIGIBLE * 0.05;
    assert!((kept * kept * kept * kept).is_normal());
}

/// What a host does: communication points k·h, steps t_{k+1} − t_k that differ from h and from
/// each other in their last bits. One discretisation must serve them all (else every step
/// builds matrix exponentials), and the run must agree with steps of exactly h.
#[test]
fn steps_that_differ_in_their_last_bits_share_one_discretisation() {
    let setup = [(slot::PITCH_MOMENT, 200.0)];
    let start = [0.05, -0.01, 0.02, -0.01, 0.3, 0.1, -0.5, 0.4];
    let run = |host_points: bool| {
        let mut m = model(DamperMode::Passive, Road::flat(), &setup);
        let mut x = states(&m);
        x[..8].copy_from_slice(&start);
        m.set_states(&x);
        // From t = 100 s the points' rounding (ulp(100) = 1.4e-14) is 1e-11 of a 1 ms step.
        let (t0, h, n) = (100.0, 1e-3, 2000);
        let mut distinct = std::collections::BTreeSet::new();
        for k in 0..n {
            let step = if host_points {
                (t0 + (k + 1) as f64 * h) - (t0 + k as f64 * h)
            } else {
                h
            };
            distinct.insert(step.to_bits());
            m.do_step(step).unwrap();
        }
        (states(&m), m.discretisations_built(), distinct.len())
    };
    let (exact, built_exact, _) = run(false);
    let (host, built_host, distinct) = run(true);
    assert!(
        distinct > 1,
        "the host's steps all had the same bits: the test tests nothing"
    );
    assert_eq!(built_exact, 1);
    assert_eq!(
        built_host, 1,
        "{distinct} distinct step lengths built {built_host} tables"
    );
    // Each reused step spans the cached length, off by ≤ 1.4e-14 s of the host's: over 2,000
    // steps the time base differs by < 3e-11 s, i.e. < 1e-8 of any state's change per second.
    for i in 0..8 {
        let scale = start[i].abs().max(1e-3);
        assert!(
            (exact[i] - host[i]).abs() <= 1e-8 * scale,
            "state {i}: {} vs {}",
            exact[i],
            host[i]
        );
    }
}

/// The passive car over the paper bump integrated independently of the model: the plant's
/// own equations ([`HalfCar::derivative`], [`WeightingFilter::comfort_rates`]) with the road
/// under each wheel taken explicitly from the segment it is on, by RK4 of at most `dt` on
/// every piece between two breakpoints (of either wheel) or communication points, so no RK4
/// step straddles a kink. Returns `[mech (8), Wk (8), ∫z̈², ∫a_w²]` at each multiple of `h`.
fn piecewise_reference(h: f64, steps: usize, dt: f64) -> Vec<[f64; 18]> {
    use crate::model::params::{ControlParams, VehicleParams};
    let car = HalfCar::new(VehicleParams::default());
    let wk = WeightingFilter::wk();
    let road = Road::paper_bump();
    let speed = 40.0 / 3.6;
    let start = ControlParams::default().start_position;
    let wheelbase = car.params.wheelbase();
    let mut cuts: Vec<f64> = (1..=steps).map(|k| k as f64 * h).collect();
    // The model puts a wheel on the segment holding its position + 1 nm (car_model's
    // SEGMENT_LOOKAHEAD, against round-off at breakpoints): the kinks come 1 nm early.
    let lookahead = 1e-9;
    for (&d, &c) in road.distances().iter().zip(road.slope_changes()) {
        if c != 0.0 {
            cuts.push((d - lookahead - start) / speed);
            cuts.push((d - lookahead + wheelbase - start) / speed);
        }
    }
    let t_end = steps as f64 * h;
    cuts.retain(|&t| t > 0.0 && t <= t_end);
    cuts.sort_by(f64::total_cmp);
    let rate = |y: &[f64; 18], t: f64, mid: f64| -> [f64; 18] {
        let mut inputs = RoadInput::default();
        for (i, offset) in [0.0, wheelbase].into_iter().enumerate() {
            // The segment the wheel is on over the whole piece (found at its middle, 1 nm
            // ahead as the model looks), its line evaluated where the wheel is.
            let ahead = start - offset + speed * mid + lookahead;
            let (y_ahead, slope) = road.height_and_slope(ahead);
            inputs.height[i] = y_ahead + slope * (speed * (t - mid) - lookahead);
            inputs.rate[i] = slope * speed;
        }
        let mech = MechState::from_fn(|i, _| y[i]);
        let d = car.derivative(&mech, &Forces::zeros(), &inputs, 0.0);
        let mut comfort = [0.0; crate::model::comfort::COMFORT_STATES];
        let x: [f64; crate::model::comfort::COMFORT_STATES] =
            std::array::from_fn(|i| if i < WK_STATES { y[8 + i] } else { 0.0 });
        wk.comfort_rates(&x, d[RATE], &mut comfort);
        let mut dy = [0.0; 18];
        dy[..8].copy_from_slice(d.as_slice());
        dy[8..16].copy_from_slice(&comfort[..WK_STATES]);
        dy[16] = d[RATE] * d[RATE];
        dy[17] = comfort[WK_STATES];
        dy
    };
    let mut y = [0.0; 18];
    let mut t = 0.0;
    let mut out = Vec::new();
    let mut next_sample = 1;
    for &cut in &cuts {
        let length = cut - t;
        if length <= 0.0 {
            continue;
        }
        let mid = 0.5 * (t + cut);
        let n = solver::substeps(length, dt);
        let s = length / n as f64;
        for k in 0..n {
            let tk = t + k as f64 * s;
            let add = |y: &[f64; 18], d: &[f64; 18], f: f64| -> [f64; 18] {
                std::array::from_fn(|i| y[i] + f * d[i])
            };
            let k1 = rate(&y, tk, mid);
            let k2 = rate(&add(&y, &k1, 0.5 * s), tk + 0.5 * s, mid);
            let k3 = rate(&add(&y, &k2, 0.5 * s), tk + 0.5 * s, mid);
            let k4 = rate(&add(&y, &k3, s), tk + s, mid);
            y = std::array::from_fn(|i| y[i] + s / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]));
        }
        t = cut;
        if (cut - next_sample as f64 * h).abs() < 1e-12 {
            out.push(y);
            next_sample += 1;
        }
    }
    out
}

#[test]
fn passive_steps_across_the_bump_are_exact_pieces() {
    let (h, steps) = (1e-3, 400);
    let mut m = model(DamperMode::Passive, Road::paper_bump(), &[]);
    let reference = piecewise_reference(h, steps, 1e-5);
    assert_eq!(reference.len(), steps);
    let mut peak = [0.0f64; 18];
    for r in &reference {
        for (p, v) in peak.iter_mut().zip(r) {
            *p = p.max(v.abs());
        }
    }
    let mut worst = [0.0f64; 18];
    for r in &reference {
        m.do_step(h).unwrap();
        let x = states(&m);
        let got: [f64; 18] = std::array::from_fn(|i| match i {
            0..8 => x[i],
            8..16 => x[10 + i - 8],
            16 => x[9],
            _ => x[18],
        });
        for i in 0..18 {
            worst[i] = worst[i].max((got[i] - r[i]).abs() / peak[i].max(1e-300));
        }
    }
    eprintln!(
        "exact {} of {steps} steps, {} discretisations; worst deviation / peak: {:?}",
        m.exact_steps(),
        m.discretisations_built(),
        worst.map(|w| format!("{w:.1e}"))
    );
    // Both wheels cross all 600 breakpoints of the bump within the 0.4 s: every step exact.
    assert_eq!(m.exact_steps(), steps as u64);
    // RK4 at 1e-5 s on the car's modes (|λ| ≤ 70 1/s) errs by ≈ t·|λ|⁵·dt⁴/120 ≈ 1e-13 of a
    // state, and Wk's fast poles are barely excited by the smooth z̈ (measured: 3.4e-12 at
    // worst, on the body heave). 1e-10 leaves room; RK4 substeps of 1e-4 s across the kinks
    // (the fallback this replaces) err by ≈ 1e-9.
    for (i, w) in worst.iter().enumerate() {
        assert!(*w <= 1e-10, "state {i}: {w:e} of its peak");
    }
}

#[test]
fn the_fma_and_sse2_kernels_agree() {
    // The two paths of `combine` differ only in rounding (one rounding per fused
    // multiply-add against two): over the bump, 5,000 steps, every state within 1e-12 of its
    // peak. Where the CPU has no FMA both runs take the SSE2 path and agree exactly.
    let run = |fma: bool| {
        let mut m = model(DamperMode::Passive, Road::paper_bump(), &[]);
        m.set_fma(fma);
        let mut peak = [0.0f64; N_STATES];
        let mut trace = Vec::new();
        for _ in 0..5000 {
            m.do_step(1e-3).unwrap();
            let x = states(&m);
            for (p, v) in peak.iter_mut().zip(x) {
                *p = p.max(v.abs());
            }
            trace.push(x);
        }
        (trace, peak)
    };
    let (fast, peak) = run(true);
    let (plain, _) = run(false);
    for (a, b) in fast.iter().zip(&plain) {
        for i in 0..N_STATES {
            assert!(
                (a[i] - b[i]).abs() <= 1e-12 * peak[i].max(1e-300),
                "state {i}: {} vs {}",
                a[i],
                b[i]
            );
        }
    }
}

#[test]
fn a_decoupled_generator_is_exponentiated_by_its_blocks() {
    // A generator whose costate neither drives nor is driven by the other states (a
    // semi-active pair with no corner on the demand): e^{Fτ} − I by the 24- and 8-state
    // blocks equals the whole one's to a few roundings of the entries' scale (both are
    // Padé approximants exact to rounding; the blocks' are balanced and scaled apart). A
    // coupled one is refused.
    let mut f = Transition::from_fn(|i, j| {
        let x = ((i * 7 + j * 13) % 17) as f64 - 8.0;
        if i == j { -40.0 - i as f64 } else { 3.0 * x }
    });
    for i in 0..BASE {
        for j in COSTATE..AUGMENTED {
            f[(i, j)] = 0.0;
            f[(j, i)] = 0.0;
        }
    }
    let tau = 1e-3;
    let blocks = exp_minus_identity_of_blocks(&f, tau).expect("decoupled");
    let whole = increment_of(&(f * tau));
    let scale = whole.amax();
    assert!(
        (blocks - whole).amax() <= 1e-14 * scale,
        "{:e}",
        (blocks - whole).amax() / scale
    );
    for i in 0..BASE {
        for j in COSTATE..AUGMENTED {
            assert_eq!(blocks[(i, j)], 0.0);
            assert_eq!(blocks[(j, i)], 0.0);
        }
    }
    f[(3, COSTATE + 2)] = 1.0;
    assert!(exp_minus_identity_of_blocks(&f, tau).is_none());
}

/// The rows' series and their second derivatives c·F²·e^{Fτ} against the closed form for
/// F = λ·I (c·e^{λτ} and λ²·e^{λτ}·c, to 1e-13 relative: a handful of roundings per term),
/// and for F = 0, whose series ends at its first term: no bending there (exactly 0, not c).
#[test]
fn the_rows_series_bends_as_its_closed_form_and_not_at_all_without_a_generator() {
    let c_t = SMatrix::<f64, 4, 2>::from_fn(|i, j| 1.0 + i as f64 - 2.0 * j as f64);
    let mut taus = [0.0; 7];
    for (k, t) in taus.iter_mut().enumerate() {
        *t = 1e-3 * k as f64 / 6.0;
    }
    for lambda in [0.0, -50.0, 120.0] {
        let f_t = SMatrix::<f64, 4, 4>::identity() * lambda;
        rows_at(
            &f_t,
            &c_t,
            &taus,
            true,
            super::super::dense::mul,
            |values, second| {
                for (k, &tau) in taus.iter().enumerate() {
                    let growth = (lambda * tau).exp();
                    for (i, &c) in c_t.iter().enumerate() {
                        let (value, bend) = (values[k].as_slice()[i], second[k].as_slice()[i]);
                        let (want, want_bend) = (c * growth, lambda * lambda * growth * c);
                        assert!(
                            (value - want).abs() <= 1e-13 * want.abs(),
                            "{value} vs {want}"
                        );
                        if lambda == 0.0 {
                            assert_eq!(bend, 0.0, "τ = {tau}: a constant row does not bend");
                        } else {
                            assert!(
                                (bend - want_bend).abs() <= 1e-13 * want_bend.abs(),
                                "λ = {lambda}, τ = {tau}: {bend} vs {want_bend}"
                            );
                        }
                    }
                }
            },
        );
    }
}

#[test]
fn a_corner_off_a_saturated_demand_steps_exactly() {
    // A 1500 N actuator under the released car's demands (several kN at the start): the
    // corners spend part of the stretch softest or hardest with their demand past the limit,
    // where the force −c·v does not read it and the steps stay exact. Measured: 499 exact
    // steps; 389 before the corners were held to c·|v| (a40b3f0), so ≥ 450 fails without.
    let setup = [(slot::ACTUATOR_FORCE_LIMIT, 1500.0)];
    let t_end = 0.5;
    let (exact, peak, m) = released_with(DamperMode::SemiActive, 1e-3, t_end, &setup);
    let fine = rk4_reference_with(DamperMode::SemiActive, 1e-5, t_end, &setup);
    let taken = m.exact_steps();
    eprintln!("exact steps: {taken} of 500");
    assert!(taken >= 450, "{taken} exact steps of 500");
    // The reference also stops its substeps at the saturation's kinks.
    assert_within_switching_rk4(&exact, &fine, &peak);
}

#[test]
fn the_costate_terms_combine_to_the_bits_of_the_whole_product() {
    // combine_costate_into skips the inputs' columns (0 from a series' third term on) and the
    // costate's rows of the car's and Wk's columns (0 in every generator): on a generator and
    // a term of that shape it must give combine_into's sums to the last bit, with AVX2 and
    // FMA where the CPU has them and without.
    let mut g: Generator = [[0.0; TAYLOR_ALL]; AUGMENTED];
    for (j, column) in g.iter_mut().enumerate() {
        for (i, x) in column.iter_mut().enumerate() {
            let costate_row = (TAYLOR_COSTATE..TAYLOR_INPUTS).contains(&i);
            if !(costate_row && j < COSTATE) {
                *x = ((i * 37 + j * 11) % 23) as f64 / 7.0 - 1.5 + 1e-3 * j as f64;
            }
        }
    }
    let mut term = [0.0; AUGMENTED];
    for (j, t) in term.iter_mut().enumerate() {
        if !(ROAD_HEIGHT..BASE).contains(&j) {
            *t = (j as f64 * 0.37).sin() * 10f64.powi(j as i32 % 5 - 2);
        }
    }
    for fma in [false, has_fma()] {
        let (mut whole, mut skipped) = ([0.0; TAYLOR_ALL], [0.0; TAYLOR_ALL]);
        combine_into::<TAYLOR_ROWS, AUGMENTED>(&g, &term, fma, &mut whole);
        combine_costate_into::<TAYLOR_ROWS>(&g, &term, fma, &mut skipped);
        for (a, b) in whole.iter().zip(&skipped) {
            assert_eq!(a.to_bits(), b.to_bits(), "fma {fma}: {a:e} vs {b:e}");
        }
    }
}

#[test]
fn the_generator_product_is_the_whole_product_to_the_last_bit() {
    // generator_product skips the structural zeros of a generator's transpose (the inputs'
    // rows of F but their unit entries, the costate's rows outside the costate): on a matrix
    // of that shape and terms with zero and non-zero entries it must give dense::mul's
    // columns bit for bit, on the passive head (24 states) and on the whole (32).
    fn check<const N: usize>() {
        let f_t = SMatrix::<f64, N, N>::from_fn(|i, k| {
            if UNIT_ENTRIES.contains(&(k, i)) {
                1.0
            } else if k < ROAD_HEIGHT || (k >= COSTATE && i >= COSTATE) {
                ((i * 29 + k * 13) % 17) as f64 / 3.0 - 2.5 + 1e-3 * i as f64
            } else {
                0.0
            }
        });
        let term = SMatrix::<f64, N, 6>::from_fn(|k, r| {
            if (k + r) % 7 == 3 {
                0.0
            } else {
                ((k as f64 + 0.3) * (r as f64 + 1.7)).sin() * 10f64.powi((k % 5) as i32 - 2)
            }
        });
        let (whole, skipped) = (
            super::super::dense::mul(&f_t, &term),
            generator_product(&f_t, &term),
        );
        for (a, b) in whole.iter().zip(skipped.iter()) {
            assert_eq!(a.to_bits(), b.to_bits(), "N = {N}: {a:e} vs {b:e}");
        }
    }
    check::<BASE>();
    check::<AUGMENTED>();
}
