//! Vehicle (paper Table 1), controller and road parameters, with validation.

use crate::number::num;
use crate::variables::{Causality, Kind, N_REALS, VARIABLES, Variable, slot};

/// The half-car's mechanical data (SI units; defaults are the paper's Table 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleParams {
    /// Body mass Ms, kg.
    pub sprung_mass: f64,
    /// Body pitch inertia I about the CG, kg·m².
    pub pitch_inertia: f64,
    /// Front wheel mass mu1, kg.
    pub unsprung_mass_front: f64,
    /// Rear wheel mass mu2, kg.
    pub unsprung_mass_rear: f64,
    /// Front spring ks1, N/m.
    pub spring_stiffness_front: f64,
    /// Rear spring ks2, N/m.
    pub spring_stiffness_rear: f64,
    /// Front passive damper cs1, N·s/m.
    pub damping_front: f64,
    /// Rear passive damper cs2, N·s/m.
    pub damping_rear: f64,
    /// Front tire stiffness kt1, N/m.
    pub tire_stiffness_front: f64,
    /// Rear tire stiffness kt2, N/m.
    pub tire_stiffness_rear: f64,
    /// Front tire damping ct1, N·s/m.
    pub tire_damping_front: f64,
    /// Rear tire damping ct2, N·s/m.
    pub tire_damping_rear: f64,
    /// CG to front axle L1, m.
    pub cg_to_front_axle: f64,
    /// CG to rear axle L2, m.
    pub cg_to_rear_axle: f64,
}

/// Standard gravity used for the static tire loads, m/s².
pub const GRAVITY: f64 = 9.81;

impl Default for VehicleParams {
    fn default() -> Self {
        Self {
            sprung_mass: 1700.0,
            pitch_inertia: 2704.0,
            unsprung_mass_front: 100.0,
            unsprung_mass_rear: 80.0,
            spring_stiffness_front: 30000.0,
            spring_stiffness_rear: 20000.0,
            damping_front: 750.0,
            damping_rear: 750.0,
            tire_stiffness_front: 200000.0,
            tire_stiffness_rear: 200000.0,
            tire_damping_front: 125.0,
            tire_damping_rear: 125.0,
            cg_to_front_axle: 1.6,
            cg_to_rear_axle: 1.1,
        }
    }
}

impl VehicleParams {
    /// Distance between the axles L1 + L2, m.
    pub fn wheelbase(&self) -> f64 {
        self.cg_to_front_axle + self.cg_to_rear_axle
    }

    /// Static (equilibrium) tire loads [front, rear], N.
    pub fn static_tire_loads(&self) -> [f64; 2] {
        let l = self.wheelbase();
        [
            self.sprung_mass * GRAVITY * self.cg_to_rear_axle / l
                + self.unsprung_mass_front * GRAVITY,
            self.sprung_mass * GRAVITY * self.cg_to_front_axle / l
                + self.unsprung_mass_rear * GRAVITY,
        ]
    }

    /// Checks that masses, inertia, stiffnesses and lengths are > 0 and dampings ≥ 0, all finite.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("sprung_mass", self.sprung_mass),
            ("pitch_inertia", self.pitch_inertia),
            ("unsprung_mass_front", self.unsprung_mass_front),
            ("unsprung_mass_rear", self.unsprung_mass_rear),
            ("spring_stiffness_front", self.spring_stiffness_front),
            ("spring_stiffness_rear", self.spring_stiffness_rear),
            ("tire_stiffness_front", self.tire_stiffness_front),
            ("tire_stiffness_rear", self.tire_stiffness_rear),
            ("cg_to_front_axle", self.cg_to_front_axle),
            ("cg_to_rear_axle", self.cg_to_rear_axle),
        ];
        let non_negative = [
            ("damping_front", self.damping_front),
            ("damping_rear", self.damping_rear),
            ("tire_damping_front", self.tire_damping_front),
            ("tire_damping_rear", self.tire_damping_rear),
        ];
        for (name, value) in positive {
            check_positive(name, value)?;
        }
        for (name, value) in non_negative {
            check_non_negative(name, value)?;
        }
        Ok(())
    }
}

/// Err unless `value` is finite and > 0.
pub fn check_positive(name: &str, value: f64) -> Result<(), String> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(format!(
            "{name} = {} is invalid: it must be finite and > 0",
            num(value)
        ))
    }
}

/// Err unless `value` is finite and ≥ 0.
pub fn check_non_negative(name: &str, value: f64) -> Result<(), String> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(format!(
            "{name} = {} is invalid: it must be finite and >= 0",
            num(value)
        ))
    }
}

/// LQR weights of DESIGN §3.3.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LqrWeights {
    /// qa on z̈², s⁴/m².
    pub heave_acceleration: f64,
    /// qp on θ̈², s⁴/rad².
    pub pitch_acceleration: f64,
    /// qd on each d_i², 1/m².
    pub suspension_deflection: f64,
    /// qe on each e_i², 1/m².
    pub tire_deflection: f64,
    /// r on each u_i², 1/N².
    pub actuator_force: f64,
}

impl Default for LqrWeights {
    fn default() -> Self {
        Self {
            heave_acceleration: 1.0,
            pitch_acceleration: 1.0,
            suspension_deflection: 100.0,
            tire_deflection: 300.0,
            actuator_force: 3e-8,
        }
    }
}

impl LqrWeights {
    /// Err naming the FMU parameter unless qa, qp, qd, qe are finite and ≥ 0 and r is finite
    /// and > 0.
    pub fn validate(&self) -> Result<(), String> {
        check_non_negative("weight_heave_acceleration", self.heave_acceleration)?;
        check_non_negative("weight_pitch_acceleration", self.pitch_acceleration)?;
        check_non_negative("weight_suspension_deflection", self.suspension_deflection)?;
        check_non_negative("weight_tire_deflection", self.tire_deflection)?;
        check_positive("weight_actuator_force", self.actuator_force)
    }
}

/// Controller, road and integrator settings that sit beside the vehicle data (DESIGN §3.3, §4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlParams {
    /// LQR weights (`weight_*`).
    pub weights: LqrWeights,
    /// Road preview distance ahead of the front wheel, m.
    pub preview_distance: f64,
    /// Saturation of each actuator force, N.
    pub actuator_force_limit: f64,
    /// Lowest damping of the semi-active damper, N·s/m.
    pub damping_min: f64,
    /// Highest damping of the semi-active damper, N·s/m.
    pub damping_max: f64,
    /// Road distance of the front wheel at the start time, m.
    pub start_position: f64,
    /// Longest Co-Simulation substep, s.
    pub internal_step: f64,
}

impl Default for ControlParams {
    fn default() -> Self {
        Self {
            weights: LqrWeights::default(),
            preview_distance: 1.0,
            actuator_force_limit: 3000.0,
            damping_min: 0.0,
            damping_max: 5000.0,
            start_position: 0.0,
            internal_step: 1e-4,
        }
    }
}

/// The declared (min, max) of `internal_step`, s: the variable table is their one source.
pub fn internal_step_range() -> (f64, f64) {
    let v = crate::variables::by_name("internal_step");
    let bound = |b: Option<f64>| b.expect("internal_step declares min and max");
    v.map_or((f64::NAN, f64::NAN), |v| (bound(v.min), bound(v.max)))
}

impl ControlParams {
    /// Checks every setting; Err names the parameter and its value.
    pub fn validate(&self) -> Result<(), String> {
        self.weights.validate()?;
        check_non_negative("preview_distance", self.preview_distance)?;
        check_non_negative("damping_min", self.damping_min)?;
        check_positive("actuator_force_limit", self.actuator_force_limit)?;
        // Below 1 µs a DoStep is millions of substeps (a host could hang itself); above 1 ms RK4
        // nears its stability limit on the 100 Hz Wk poles and the wheel-hop mode.
        let (shortest, longest) = internal_step_range();
        if !(self.internal_step.is_finite() && (shortest..=longest).contains(&self.internal_step)) {
            return Err(format!(
                "internal_step = {} s is invalid: it must be between {} and {} s",
                num(self.internal_step),
                num(shortest),
                num(longest)
            ));
        }
        check_finite("start_position", self.start_position)?;
        // Only now is damping_min known to be a finite number, so the comparison is meaningful.
        if !(self.damping_max.is_finite() && self.damping_max >= self.damping_min) {
            return Err(format!(
                "damping_max = {} is invalid: it must be finite and >= damping_min = {}",
                num(self.damping_max),
                num(self.damping_min)
            ));
        }
        Ok(())
    }
}

/// Builds and validates the vehicle and control parameters from the Real store (indexed by
/// `crate::variables::slot`). Err names the first offending parameter and its value.
pub fn from_reals(reals: &[f64; N_REALS]) -> Result<(VehicleParams, ControlParams), String> {
    let vehicle = VehicleParams {
        sprung_mass: reals[slot::SPRUNG_MASS],
        pitch_inertia: reals[slot::PITCH_INERTIA],
        unsprung_mass_front: reals[slot::UNSPRUNG_MASS_FRONT],
        unsprung_mass_rear: reals[slot::UNSPRUNG_MASS_REAR],
        spring_stiffness_front: reals[slot::SPRING_STIFFNESS_FRONT],
        spring_stiffness_rear: reals[slot::SPRING_STIFFNESS_REAR],
        damping_front: reals[slot::DAMPING_FRONT],
        damping_rear: reals[slot::DAMPING_REAR],
        tire_stiffness_front: reals[slot::TIRE_STIFFNESS_FRONT],
        tire_stiffness_rear: reals[slot::TIRE_STIFFNESS_REAR],
        tire_damping_front: reals[slot::TIRE_DAMPING_FRONT],
        tire_damping_rear: reals[slot::TIRE_DAMPING_REAR],
        cg_to_front_axle: reals[slot::CG_TO_FRONT_AXLE],
        cg_to_rear_axle: reals[slot::CG_TO_REAR_AXLE],
    };
    let control = ControlParams {
        weights: LqrWeights {
            heave_acceleration: reals[slot::WEIGHT_HEAVE_ACCELERATION],
            pitch_acceleration: reals[slot::WEIGHT_PITCH_ACCELERATION],
            suspension_deflection: reals[slot::WEIGHT_SUSPENSION_DEFLECTION],
            tire_deflection: reals[slot::WEIGHT_TIRE_DEFLECTION],
            actuator_force: reals[slot::WEIGHT_ACTUATOR_FORCE],
        },
        preview_distance: reals[slot::PREVIEW_DISTANCE],
        actuator_force_limit: reals[slot::ACTUATOR_FORCE_LIMIT],
        damping_min: reals[slot::DAMPING_MIN],
        damping_max: reals[slot::DAMPING_MAX],
        start_position: reals[slot::START_POSITION],
        internal_step: reals[slot::INTERNAL_STEP],
    };
    vehicle.validate()?;
    control.validate()?;
    for v in VARIABLES.iter() {
        if v.kind == Kind::Real && v.causality == Causality::Parameter {
            check_declared_range(v, reals[v.slot])?;
        }
    }
    Ok((vehicle, control))
}

/// Err unless `value` lies within the `min` and `max` that modelDescription.xml declares for
/// `var` (the variable table is the one source of these bounds).
pub fn check_declared_range(var: &Variable, value: f64) -> Result<(), String> {
    let unit = if var.unit.is_empty() { "" } else { " " };
    if let Some(max) = var.max
        && value > max
    {
        return Err(format!(
            "{} = {}{unit}{} is invalid: it must be <= {}{unit}{} (its declared max)",
            var.name,
            num(value),
            var.unit,
            num(max),
            var.unit
        ));
    }
    if let Some(min) = var.min
        && value < min
    {
        return Err(format!(
            "{} = {}{unit}{} is invalid: it must be >= {}{unit}{} (its declared min)",
            var.name,
            num(value),
            var.unit,
            num(min),
            var.unit
        ));
    }
    Ok(())
}

/// Err unless `value` is finite.
pub fn check_finite(name: &str, value: f64) -> Result<(), String> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(format!(
            "{name} = {} is invalid: it must be finite",
            num(value)
        ))
    }
}

/// Err unless a vehicle speed (m/s) is finite and ≥ 0.
pub fn check_speed(value: f64) -> Result<(), String> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(format!(
            "vehicle_speed = {} m/s is invalid: it must be finite and >= 0 (the model drives \
             forward only)",
            num(value)
        ))
    }
}

/// The Real store at every variable's start value (tests).
#[cfg(test)]
pub(crate) fn start_reals() -> [f64; N_REALS] {
    let mut r = [0.0; N_REALS];
    for v in VARIABLES.iter() {
        if let crate::variables::Start::Real(x) = v.start {
            r[v.slot] = x;
        }
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn start_values_are_the_documented_defaults() {
        let (vehicle, control) = from_reals(&start_reals()).unwrap();
        assert_eq!(vehicle, VehicleParams::default());
        assert_eq!(control, ControlParams::default());
    }

    #[test]
    fn each_invalid_value_is_named_in_the_error() {
        let cases = [
            (slot::SPRUNG_MASS, 0.0, "sprung_mass = 0"),
            (slot::CG_TO_REAR_AXLE, f64::NAN, "cg_to_rear_axle = NaN"),
            (slot::DAMPING_FRONT, -1.0, "damping_front = -1"),
            (slot::PREVIEW_DISTANCE, -0.5, "preview_distance = -0.5"),
            (slot::ACTUATOR_FORCE_LIMIT, 0.0, "actuator_force_limit = 0"),
            (slot::DAMPING_MIN, -10.0, "damping_min = -10"),
            (slot::DAMPING_MAX, 100.0, "damping_max = 100"),
            (slot::INTERNAL_STEP, 0.0, "internal_step = 0 s"),
            (slot::INTERNAL_STEP, 1e-300, "internal_step = 1e-300 s"),
            (slot::INTERNAL_STEP, 0.01, "internal_step = 0.01 s"),
            // Display-formatted, these printed 300 digits (issue 11, finding 6).
            (
                slot::SPRUNG_MASS,
                -1e-300,
                "sprung_mass = -1e-300 is invalid",
            ),
            (
                slot::DAMPING_REAR,
                -1e-300,
                "damping_rear = -1e-300 is invalid",
            ),
            (
                slot::PREVIEW_DISTANCE,
                -2.5e-200,
                "preview_distance = -2.5e-200 is",
            ),
            (slot::START_POSITION, f64::INFINITY, "start_position = inf"),
            (
                slot::WEIGHT_ACTUATOR_FORCE,
                -3e-8,
                "weight_actuator_force = -3e-8 is invalid",
            ),
        ];
        for (s, value, expect) in cases {
            let mut r = start_reals();
            r[s] = value;
            if s == slot::DAMPING_MAX {
                r[slot::DAMPING_MIN] = 200.0;
            }
            let err = from_reals(&r).unwrap_err();
            assert!(
                err.starts_with(expect),
                "{err:?} should start with {expect:?}"
            );
        }
    }

    #[test]
    fn negative_speed_is_rejected_with_its_value() {
        assert_eq!(check_speed(0.0), Ok(()));
        let err = check_speed(-1.0).unwrap_err();
        assert!(
            err.starts_with("vehicle_speed = -1 m/s is invalid"),
            "{err}"
        );
        assert!(check_speed(f64::NAN).is_err());
    }
}
