//! Directional derivatives of [`HalfCarModel`] for fmi2GetDirectionalDerivative: a central
//! difference `(f(x + h·v) − f(x − h·v)) / 2h` along the direction on the model's own output
//! evaluation, the instance's states and inputs untouched. The plant is linear in the
//! mechanical states and the pitch moment, the comfort integrand is quadratic and the road
//! piecewise linear, and a central difference is exact (up to rounding) on polynomials of
//! degree ≤ 2; only the kinks (actuator saturation, the semi-active projection, a road
//! breakpoint within ±h) and the smooth nonlinear outputs (running RMS, equivalent damping)
//! carry an O(h²) or one-sided error.

use super::{DERIVATIVE_SLOTS, DISTANCE, HalfCarModel, STATE_SLOTS, real_variable};
use crate::model::Model;
use crate::variables::{Causality, N_REALS, N_STATES, slot};

/// Largest perturbation of any known, relative to its scale. Rounding costs ≈ 1e-16/1e-6 =
/// 1e-10 relative; the O(h²) error of the smooth nonlinear outputs ≈ (1e-6)² relative.
const RELATIVE_STEP: f64 = 1e-6;
/// Scale of the travelled distance (m), so it moves by 0.1 µm: 1e-4 of a 1 mm road segment,
/// which makes straddling a breakpoint rare, and still 5e7 ulps of a 20 m distance.
const DISTANCE_SCALE: f64 = 0.1;
/// Smallest scale of vehicle_speed (m/s) and pitch_moment (N·m): their size on the paper's run.
const INPUT_SCALES: [f64; 2] = [10.0, 1000.0];
/// Smallest scale of the road height inputs (m): a road's typical centimetres.
const ROAD_SCALE: f64 = 0.01;
/// A state's scale is at least this fraction of its nominal: a state that happens to be near
/// 0 still moves well above rounding (the error ≈ 1e-16·|f|/h grows as h shrinks), while the
/// running integrals, small early in a run, keep the O((h/x)²) error of sqrt and ⁴√ small.
const NOMINAL_FLOOR: f64 = 0.1;

/// See [`Model::directional_derivative`].
pub(super) fn directional_derivative(
    m: &mut HalfCarModel,
    unknowns: &[usize],
    knowns: &[usize],
    dv: &[f64],
    out: &mut [f64],
) -> Result<(), String> {
    let name = |s: usize| real_variable(s).map_or("?", |v| v.name);
    if knowns.len() != dv.len() || unknowns.len() != out.len() {
        return Err("the value arrays do not match the reference arrays".into());
    }
    for &u in unknowns {
        let output = real_variable(u).is_some_and(|v| v.causality == Causality::Output);
        if !(output || DERIVATIVE_SLOTS.contains(&u)) {
            return Err(format!(
                "{} is neither an output nor a state derivative",
                name(u)
            ));
        }
    }
    let x = m.state();
    let inputs = m.inputs;
    let mut nominal = [0.0; N_STATES];
    m.nominals(&mut nominal);
    let (mut dx, mut du, mut dr) = ([0.0; N_STATES], [0.0; 2], [0.0; 2]);
    let road = m.external;
    // max |dv_j| / scale_j: h is chosen so that no known moves by more than RELATIVE_STEP of
    // its scale.
    let mut reach: f64 = 0.0;
    for (&k, &d) in knowns.iter().zip(dv) {
        if !d.is_finite() {
            return Err(format!("dvKnown for {} is {d}: it must be finite", name(k)));
        }
        let scale = if let Some(i) = STATE_SLOTS.iter().position(|&s| s == k) {
            dx[i] += d;
            if i == DISTANCE {
                DISTANCE_SCALE
            } else {
                x[i].abs().max(NOMINAL_FLOOR * nominal[i])
            }
        } else if let Some(i) = [slot::VEHICLE_SPEED, slot::PITCH_MOMENT]
            .iter()
            .position(|&s| s == k)
        {
            du[i] += d;
            inputs[i].abs().max(INPUT_SCALES[i])
        } else if let Some(i) = [slot::ROAD_HEIGHT_INPUT_FRONT, slot::ROAD_HEIGHT_INPUT_REAR]
            .iter()
            .position(|&s| s == k)
        {
            dr[i] += d;
            road.height[i].abs().max(ROAD_SCALE)
        } else {
            return Err(format!(
                "{} is neither a continuous state nor an input",
                name(k)
            ));
        };
        reach = reach.max(d.abs() / scale);
    }
    if reach == 0.0 {
        out.fill(0.0);
        return Ok(());
    }
    let h = RELATIVE_STEP / reach;
    let elapsed = m.time - m.start_time;
    // NaN marks an output slot that the evaluation does not write.
    let (mut plus, mut minus) = ([f64::NAN; N_REALS], [f64::NAN; N_REALS]);
    for (k, buffer) in [(1.0, &mut plus), (-1.0, &mut minus)] {
        let xk: [f64; N_STATES] = std::array::from_fn(|i| x[i] + k * h * dx[i]);
        let [v, moment] = [0, 1].map(|i| inputs[i] + k * h * du[i]);
        // The preview kernel depends on the speed: follow it, as fmi2SetReal would.
        m.plant.ensure_preview(v);
        let mut shifted = road;
        for (y, d) in shifted.height.iter_mut().zip(dr) {
            *y += k * h * d;
        }
        m.plant.external = shifted.at(0.0);
        m.plant.outputs(&xk, elapsed, v, moment, buffer);
    }
    // The kernel is a pure function of the speed, so this leaves the model as it was.
    m.plant.ensure_preview(inputs[0]);
    m.plant.external = road.at(0.0);
    for (o, &u) in out.iter_mut().zip(unknowns) {
        let (p, q) = (plus[u], minus[u]);
        if p.is_nan() && q.is_nan() {
            return Err(format!("{} is not computed by the model", name(u)));
        }
        *o = (p - q) / (2.0 * h);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::road::Road;

    fn model() -> HalfCarModel {
        let mut m = HalfCarModel::new(None);
        m.set_start_time(0.0);
        m.exit_initialization_with_road(Road::paper_bump()).unwrap();
        // Mid-segment on the bump, with motion, so every term is non-zero.
        let mut x = [0.0; N_STATES];
        x[..10].copy_from_slice(&[
            0.01, 0.002, 0.003, -0.001, 0.2, -0.1, 0.5, 0.0, 1.1505, 0.01,
        ]);
        m.set_states(&x);
        m.set_time(0.2);
        m
    }

    #[test]
    fn exact_entries_of_the_linear_part() {
        let mut m = model();
        let before: Vec<u64> = (0..N_REALS).map(|s| m.get_real(s).to_bits()).collect();
        let mut out = [0.0; 3];
        // d(body_heave)/d(body_heave) = 1; der(s) = V; der(z) = ż does not depend on ż's dv 0.
        m.directional_derivative(
            &[
                slot::BODY_HEAVE,
                slot::DER_DISTANCE_TRAVELLED,
                slot::BODY_HEAVE_VELOCITY,
            ],
            &[
                slot::BODY_HEAVE,
                slot::VEHICLE_SPEED,
                slot::BODY_HEAVE_VELOCITY,
            ],
            &[1.0, 2.0, 0.0],
            &mut out,
        )
        .unwrap();
        // Only the rounding of x ± h·v: h = 1e-8 (set by the 0.01 m heave), so ulp(0.01)/2h ≈
        // 1e-10 relative for the heave and ulp(11.1)/(2h·2) ≈ 5e-8 for the speed.
        assert!((out[0] - 1.0).abs() < 1e-9, "{out:?}");
        assert!((out[1] - 2.0).abs() < 2.0 * 1e-7, "{out:?}");
        // The states and outputs are untouched.
        let after: Vec<u64> = (0..N_REALS).map(|s| m.get_real(s).to_bits()).collect();
        assert_eq!(before, after);
        // d(z̈)/d(pitch_moment) = 0 and d(θ̈)/d(pitch_moment) = 1/I (the moment enters θ̈ only,
        // and the controller does not see it).
        let mut d = [0.0; 2];
        m.directional_derivative(
            &[slot::BODY_HEAVE_ACCELERATION, slot::BODY_PITCH_ACCELERATION],
            &[slot::PITCH_MOMENT],
            &[1.0],
            &mut d,
        )
        .unwrap();
        assert!(d[0].abs() < 1e-9, "{d:?}");
        assert!((d[1] - 1.0 / 2704.0).abs() < 1e-9 / 2704.0, "{d:?}");
    }

    #[test]
    fn refuses_what_is_not_an_unknown_or_a_known() {
        let mut m = model();
        let mut out = [0.0];
        let e = m
            .directional_derivative(&[slot::SPRUNG_MASS], &[slot::BODY_HEAVE], &[1.0], &mut out)
            .unwrap_err();
        assert_eq!(e, "sprung_mass is neither an output nor a state derivative");
        let e = m
            .directional_derivative(&[slot::BODY_HEAVE], &[slot::SPRUNG_MASS], &[1.0], &mut out)
            .unwrap_err();
        assert_eq!(e, "sprung_mass is neither a continuous state nor an input");
        m.directional_derivative(&[slot::BODY_HEAVE], &[slot::BODY_PITCH], &[0.0], &mut out)
            .unwrap();
        assert_eq!(out, [0.0]);
    }
}
