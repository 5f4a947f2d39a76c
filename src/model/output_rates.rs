//! Exact time derivatives of the outputs for fmi2GetRealOutputDerivatives, from the model's
//! own equations rather than a difference quotient: every output is a linear map of the
//! mechanical state, the road under the wheels and the actuator forces (or a simple function
//! of such maps and the comfort states), so its rate is the same map applied to the state
//! derivative, the road rates and the actuator force rates. On a road segment the height rate
//! is V·y′ and the height-rate rate V̇·y′ (the segment's y″ is 0); the actuator rate is
//! −K·ẋr plus the preview feed-forward's exact gradient along the road times V, or 0 where
//! the force is saturated or the semi-active damper sits at a bound (then −c·v̇).
//!
//! Not included: the feed-forward's dependence on a *changing* speed (with an input
//! derivative d(vehicle_speed)/dt ≠ 0 the preview kernel moves too); at constant speed the
//! rates are exact.

use super::{
    COMFORT, DERIVATIVE_SLOTS, DISTANCE, ENERGY, Eval, HalfCarModel, Plant, STATE_SLOTS,
    WEIGHTED_DOSE, WEIGHTED_ENERGY, road_ahead, write_corners,
};
use crate::model::comfort::COMFORT_STATES;
use crate::model::damper::DamperMode;
use crate::model::halfcar::{Forces, MechState, RATE, RoadInput};
use crate::variables::{Causality, N_REALS, N_STATES, Variable, slot};

/// See [`crate::model::Model::output_derivative`].
pub(super) fn output_derivative(
    m: &mut HalfCarModel,
    var: &'static Variable,
    order: i32,
) -> Result<f64, String> {
    if order != 1 {
        return Err(format!(
            "derivative of order {order} of {}: only order 1 is available",
            var.name
        ));
    }
    if !matches!(var.causality, Causality::Output | Causality::Local) {
        return Err(format!("{} is not an output", var.name));
    }
    let x = m.state();
    let [v, moment] = m.inputs;
    m.plant.ensure_preview(v);
    let elapsed = m.time - m.start_time;
    let mut out = [f64::NAN; N_REALS];
    m.plant
        .output_rates(&x, elapsed, [v, moment], m.input_derivatives, &mut out);
    let rate = out[var.slot];
    if rate.is_nan() {
        return Err(format!("{} has no time derivative in this model", var.name));
    }
    Ok(rate)
}

/// d/dt sqrt(E/t) (1/s times the RMS unit) from E, Ė and t; 0 where the RMS is defined as 0.
fn rms_rate(energy: f64, energy_rate: f64, elapsed: f64) -> f64 {
    if elapsed > 0.0 && energy > 0.0 {
        let rms = (energy / elapsed).sqrt();
        (energy_rate / elapsed - energy / (elapsed * elapsed)) / (2.0 * rms)
    } else {
        0.0
    }
}

impl Plant {
    /// Writes the time derivative of every calculated output (and state-derivative local) at
    /// state `x`, `elapsed` s after the start, inputs [V, M] and their rates, indexed by Real
    /// slot; slots without one are left as they are.
    pub(super) fn output_rates(
        &self,
        x: &[f64; N_STATES],
        elapsed: f64,
        [speed, moment]: [f64; 2],
        [speed_rate, moment_rate]: [f64; 2],
        out: &mut [f64; N_REALS],
    ) {
        let e = self.evaluate(x, speed, moment);
        let front = self.control.start_position + x[DISTANCE];
        let rear = front - self.car.params.wheelbase();
        let slopes = [
            road_ahead(&self.road, front).1,
            road_ahead(&self.road, rear).1,
        ];
        let road_rate = RoadInput {
            height: e.road.rate,
            rate: slopes.map(|s| speed_rate * s),
        };
        let mut mech = MechState::zeros();
        let mut mech_rate = MechState::zeros();
        for i in 0..8 {
            mech[i] = x[i];
            mech_rate[i] = e.dx[i];
        }
        let du = self.actuator_rates(&mech, &mech_rate, &e, &road_rate, speed, front);
        // Every term of the equations of motion is linear and homogeneous (deviations from
        // equilibrium), so they map rates to rates.
        let jerk = self
            .car
            .derivative(&mech_rate, &Forces::from(du), &road_rate, moment_rate);
        let c = self.car.corners(&mech_rate, &Forces::from(du), &road_rate);
        for (i, &s) in STATE_SLOTS.iter().enumerate() {
            out[s] = e.dx[i];
        }
        for i in 0..8 {
            out[DERIVATIVE_SLOTS[i]] = jerk[i];
        }
        out[slot::DER_DISTANCE_TRAVELLED] = speed_rate;
        // The static loads are constant: a load changes at the rate of its tire force.
        let damping = equivalent_damping_rate(&e, du, c.suspension_velocity);
        write_corners(out, &c, c.tire_force, du, damping, road_rate.height);
        // Comfort: the Wk filter is linear in (x_w, z̈), the integrals are of a² and a⁴.
        let zdd = e.dx[RATE];
        let zddd = jerk[RATE];
        let xc: [f64; COMFORT_STATES] = std::array::from_fn(|i| e.dx[COMFORT + i]);
        let mut xc_rate = [0.0; COMFORT_STATES];
        let aw_rate = self.wk.comfort_rates(&xc, zddd, &mut xc_rate);
        for i in 0..COMFORT_STATES - 2 {
            out[DERIVATIVE_SLOTS[COMFORT + i]] = xc_rate[i];
        }
        let aw = e.weighted;
        out[DERIVATIVE_SLOTS[ENERGY]] = 2.0 * zdd * zddd;
        out[DERIVATIVE_SLOTS[WEIGHTED_ENERGY]] = 2.0 * aw * aw_rate;
        out[DERIVATIVE_SLOTS[WEIGHTED_DOSE]] = 4.0 * aw * aw * aw * aw_rate;
        out[slot::RMS_HEAVE_ACCELERATION] = rms_rate(x[ENERGY], e.dx[ENERGY], elapsed);
        out[slot::WEIGHTED_HEAVE_ACCELERATION] = aw_rate;
        out[slot::WEIGHTED_RMS_HEAVE_ACCELERATION] =
            rms_rate(x[WEIGHTED_ENERGY], e.dx[WEIGHTED_ENERGY], elapsed);
        let dose = x[WEIGHTED_DOSE];
        out[slot::VIBRATION_DOSE_VALUE] = if dose > 0.0 {
            e.dx[WEIGHTED_DOSE] / (4.0 * dose.sqrt() * dose.sqrt().sqrt())
        } else {
            0.0
        };
    }

    /// du/dt (N/s) of the damper law of the current mode (see the module doc).
    fn actuator_rates(
        &self,
        mech: &MechState,
        mech_rate: &MechState,
        e: &Eval,
        road_rate: &RoadInput,
        speed: f64,
        front: f64,
    ) -> [f64; 2] {
        let Some(controller) = self.controller.as_ref() else {
            return [0.0; 2];
        };
        if self.mode == DamperMode::Passive {
            return [0.0; 2];
        }
        let xr = self.car.relative_state(mech, &e.road);
        let xr_rate = self.car.relative_state(mech_rate, road_rate);
        let (ff, gradient) = controller.feedforward_with_gradient(&self.road, front);
        let fb = -(controller.gain() * xr);
        let fb_rate = -(controller.gain() * xr_rate);
        let limit = self.control.actuator_force_limit;
        let mut demand_rate = [0.0; 2];
        let mut demand = [0.0; 2];
        for i in 0..2 {
            demand[i] = (fb[i] + ff[i]).clamp(-limit, limit);
            let rate = fb_rate[i] + gradient[i] * speed;
            // At or beyond the limit the clamped force moves only if the demand turns back.
            let held = (fb[i] + ff[i]).abs() >= limit && (fb[i] + ff[i]) * rate >= 0.0;
            demand_rate[i] = if held { 0.0 } else { rate };
        }
        if self.mode == DamperMode::SelfTuning {
            return demand_rate;
        }
        // Semi-active: u = −c·v with c = −demand/v clamped to [c_min, c_max] (and ≥ 0).
        let (c_min, c_max) = (self.control.damping_min, self.control.damping_max);
        let acceleration = self
            .car
            .corners(mech_rate, &Forces::zeros(), road_rate)
            .suspension_velocity;
        std::array::from_fn(|i| {
            let v = e.relative_velocity[i];
            let wanted = if v.abs() >= 1e-9 {
                -demand[i] / v
            } else {
                c_min
            };
            let c = wanted.max(c_min).min(c_max).max(0.0);
            if c == wanted && v.abs() >= 1e-9 {
                demand_rate[i]
            } else {
                -c * acceleration[i]
            }
        })
    }
}

/// d/dt of Ca = −u/v (N·s/m per s) where |v| ≥ 1e-3 m/s, else 0 (Ca is 0 there).
fn equivalent_damping_rate(e: &Eval, du: [f64; 2], dv: [f64; 2]) -> [f64; 2] {
    std::array::from_fn(|i| {
        let v = e.relative_velocity[i];
        if v.abs() >= 1e-3 {
            -(du[i] * v - e.u[i] * dv[i]) / (v * v)
        } else {
            0.0
        }
    })
}
