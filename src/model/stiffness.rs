//! The substep a parameter set allows: the stepper's stability limit
//! ([`solver::stable_substep`]) against every linear model a run can visit (the passive car,
//! the car with the semi-active damper at its hardest, the self-tuning closed loop, the Wk
//! filter). Run at initialisation and on every re-tune, so a stiff car is met with shorter
//! substeps, or refused with the parameter to blame, before a step can diverge.

use super::comfort::WeightingFilter;
use super::halfcar::HalfCar;
use super::params::{self, VehicleParams};
use super::preview::PreviewController;
use super::solver;
use crate::number::num;
use crate::variables::{Causality, Kind, N_REALS, Start, VARIABLES, Variable};
use nalgebra::{Complex, SMatrix};

/// Substeps stay this fraction inside the stability limit: at the limit a mode neither grows
/// nor decays, and the limit itself is found to 1e-16 only for the computed eigenvalues.
const SAFETY: f64 = 0.9;

/// The substep chosen for one parameter set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepLimit {
    /// The longest substep the stepper may take, s: `internal_step` or shorter.
    pub substep: f64,
    /// The stepper's stability limit for this parameter set, s.
    pub stable: f64,
    /// The eigenvalue (1/s) that sets the limit.
    pub fastest: Complex<f64>,
    /// Which linear model it belongs to.
    pub source: &'static str,
}

/// The closed-loop matrix of a controller designed for `vehicle` (None if none exists).
pub fn closed_loop_for(
    vehicle: &VehicleParams,
    reals: &[f64; N_REALS],
) -> Option<SMatrix<f64, 8, 8>> {
    let (_, control) = params::from_reals(reals).ok()?;
    PreviewController::synthesize(&HalfCar::new(*vehicle).relative_model(), &control.weights)
        .ok()
        .map(|c| *c.closed_loop())
}

/// Eigenvalues of the first-order form of `M·q̈ + C·q̇ + K·q = 0` for `vehicle`.
fn plant_modes(vehicle: &VehicleParams) -> [Complex<f64>; 8] {
    let (m, c, k) = HalfCar::new(*vehicle).mck();
    // M is diagonal with positive entries (validated), so its inverse is exact and cheap.
    let minv = SMatrix::<f64, 4, 4>::from_diagonal(&m.diagonal().map(|x| 1.0 / x));
    let mut a = SMatrix::<f64, 8, 8>::zeros();
    a.fixed_view_mut::<4, 4>(0, 4)
        .copy_from(&SMatrix::<f64, 4, 4>::identity());
    a.fixed_view_mut::<4, 4>(4, 0).copy_from(&(-minv * k));
    a.fixed_view_mut::<4, 4>(4, 4).copy_from(&(-minv * c));
    eigenvalues(&a)
}

fn eigenvalues(a: &SMatrix<f64, 8, 8>) -> [Complex<f64>; 8] {
    let e = a.complex_eigenvalues();
    std::array::from_fn(|i| e[i])
}

/// The shortest stability limit over the linear models of this parameter set.
fn stability_limit(
    vehicle: &VehicleParams,
    damping_max: f64,
    closed_loop: Option<&SMatrix<f64, 8, 8>>,
) -> (f64, Complex<f64>, &'static str) {
    // The semi-active damper adds up to damping_max in parallel with the passive one.
    let hardest = VehicleParams {
        damping_front: vehicle.damping_front + damping_max,
        damping_rear: vehicle.damping_rear + damping_max,
        ..*vehicle
    };
    let mut worst = (f64::INFINITY, Complex::new(0.0, 0.0), "");
    let mut consider = |modes: &[Complex<f64>], source: &'static str| {
        for &lambda in modes {
            let h = solver::stable_substep(lambda);
            if h < worst.0 {
                worst = (h, lambda, source);
            }
        }
    };
    consider(&plant_modes(vehicle), "passive car");
    consider(
        &plant_modes(&hardest),
        "car with the semi-active damper at damping_max",
    );
    if let Some(a) = closed_loop {
        consider(&eigenvalues(a), "self-tuning closed loop");
    }
    consider(
        &eigenvalues(WeightingFilter::wk().a()),
        "ISO 2631-1 Wk filter",
    );
    worst
}

/// The substep for the parameters in `reals` (validated) with the self-tuning closed loop
/// `closed_loop`; Err when even the shortest allowed substep is unstable, naming the
/// parameter whose return to its default relieves the stiffness most.
pub fn step_limit(
    reals: &[f64; N_REALS],
    closed_loop: Option<&SMatrix<f64, 8, 8>>,
) -> Result<StepLimit, String> {
    let (vehicle, control) = params::from_reals(reals)?;
    let (stable, fastest, source) = stability_limit(&vehicle, control.damping_max, closed_loop);
    let substep = control.internal_step.min(SAFETY * stable);
    let (shortest, _) = params::internal_step_range();
    if substep >= shortest {
        return Ok(StepLimit {
            substep,
            stable,
            fastest,
            source,
        });
    }
    let mut message = format!(
        "the car is too stiff for the RK4 stepper: the {source} has a mode at {} 1/s \
         (eigenvalue {} {:+}i), stable only with substeps <= {} s, below the shortest allowed \
         internal step {} s",
        num(fastest.norm()),
        num(fastest.re),
        num(fastest.im),
        num(stable),
        num(shortest)
    );
    if let Some(v) = culprit(reals, stable) {
        message += &format!(
            "; {} = {} {unit} makes it so (at its default {} {unit} the limit is met)",
            v.name,
            num(reals[v.slot]),
            num(start_of(v).unwrap_or(f64::NAN)),
            unit = v.unit
        );
    }
    Err(message)
}

/// The Real parameter whose reset to its start value lengthens the stability limit most.
/// Refusal path only: it re-synthesises the controller per candidate.
fn culprit(reals: &[f64; N_REALS], stable: f64) -> Option<&'static Variable> {
    let mut best: Option<(f64, &'static Variable)> = None;
    for v in VARIABLES.iter() {
        let Some(default) = start_of(v) else {
            continue;
        };
        if v.causality != Causality::Parameter || reals[v.slot] == default {
            continue;
        }
        let mut r = *reals;
        r[v.slot] = default;
        let Ok((vehicle, control)) = params::from_reals(&r) else {
            continue;
        };
        let closed = closed_loop_for(&vehicle, &r);
        let (h, _, _) = stability_limit(&vehicle, control.damping_max, closed.as_ref());
        if h > stable && best.is_none_or(|(b, _)| h > b) {
            best = Some((h, v));
        }
    }
    best.map(|(_, v)| v)
}

/// The start value of a Real variable.
fn start_of(v: &Variable) -> Option<f64> {
    match (v.kind, v.start) {
        (Kind::Real, Start::Real(x)) => Some(x),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::params::start_reals;
    use crate::variables::slot;

    #[test]
    fn the_default_car_keeps_its_internal_step() {
        let r = start_reals();
        let (vehicle, _) = params::from_reals(&r).unwrap();
        let closed = closed_loop_for(&vehicle, &r);
        let limit = step_limit(&r, closed.as_ref()).unwrap();
        eprintln!("default car: {limit:?}");
        assert_eq!(limit.substep, 1e-4);
        // The fastest mode is the Wk filter's 100 Hz band limit or faster, so the limit is
        // below 2.83/(2π·100) s.
        assert!(limit.stable < 2.83 / (2.0 * std::f64::consts::PI * 100.0));
    }

    #[test]
    fn the_wheel_hop_mode_sets_the_limit_of_a_light_wheel() {
        // A wheel of mass m = 0.01 kg on kt + ks = 230 kN/m with c = cs + ct + damping_max
        // = 5875 N·s/m (the semi-active damper at its hardest is the stiffest case): heavily
        // overdamped (ζ = c/(2√(k·m)) = 61), its fast pole is −c/m·(1 − k·m/c² …) ≈ −587,500
        // 1/s (the body, 17,000× heavier, barely moves at that rate), so RK4 needs
        // h ≤ 2.785/587,500 s on the negative real axis.
        let mut r = start_reals();
        r[slot::UNSPRUNG_MASS_FRONT] = 0.01;
        let limit = step_limit(&r, None).unwrap();
        let c_over_m = (750.0 + 125.0 + 5000.0) / 0.01;
        let expect = 2.785_293_563 / c_over_m;
        assert!(
            (limit.stable - expect).abs() < 0.01 * expect,
            "{limit:?}, expected about {expect:e}"
        );
        assert_eq!(
            limit.source,
            "car with the semi-active damper at damping_max"
        );
        assert_eq!(limit.substep, SAFETY * limit.stable);
    }

    #[test]
    fn a_car_too_stiff_for_any_allowed_substep_is_refused_with_the_culprit() {
        let mut r = start_reals();
        r[slot::UNSPRUNG_MASS_FRONT] = 1e-6;
        let err = step_limit(&r, None).unwrap_err();
        assert!(
            err.starts_with("the car is too stiff for the RK4 stepper"),
            "{err}"
        );
        assert!(
            err.contains("unsprung_mass_front = 1e-6 kg makes it so (at its default 100 kg"),
            "{err}"
        );
    }
}
