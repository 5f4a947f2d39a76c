//! One fmi2SetReal or fmi2SetInteger call as one change of [`HalfCarModel`]: every value is
//! written into a candidate copy of the stores, the candidate is validated as a whole (ranges,
//! consistency, the stiffness check) and the controller synthesised once, and only then is
//! everything committed; on any error nothing changes and the message names what the host
//! wrote. The order of the values in the call does not matter.

use super::{HalfCarModel, STATE_SLOTS, format_gain, substep_message};
use crate::model::damper::DamperMode;
use crate::model::halfcar::HalfCar;
use crate::model::params;
use crate::model::preview::PreviewController;
use crate::model::road_source::RoadProfile;
use crate::model::stiffness;
use crate::number::num;
use crate::variables::{Causality, Variability, Variable, slot};

/// At most this many of a call's values are listed in a message.
const LISTED: usize = 6;

/// "name = value unit, …" of the values of one call, for messages.
fn written<T: Copy>(writes: &[(&'static Variable, T)], show: impl Fn(T) -> String) -> String {
    let mut text = writes
        .iter()
        .take(LISTED)
        .map(|&(v, x)| {
            let unit = if v.unit.is_empty() { "" } else { " " };
            format!("{} = {}{unit}{}", v.name, show(x), v.unit)
        })
        .collect::<Vec<_>>()
        .join(", ");
    if writes.len() > LISTED {
        text += &format!(" and {} more", writes.len() - LISTED);
    }
    text
}

/// See [`crate::model::Model::set_reals`].
pub(super) fn set_reals(
    m: &mut HalfCarModel,
    writes: &[(&'static Variable, f64)],
) -> Result<(), String> {
    let mut inputs = m.inputs;
    let mut road_heights = m.external.height;
    let mut parameters = false;
    for &(var, value) in writes {
        if !value.is_finite() {
            return Err(format!(
                "{} = {} is invalid: it must be finite",
                var.name,
                num(value)
            ));
        }
        match var.causality {
            Causality::Input if var.slot == slot::VEHICLE_SPEED => {
                params::check_speed(value)?;
                inputs[0] = value;
            }
            Causality::Input if var.slot == slot::ROAD_HEIGHT_INPUT_FRONT => {
                road_heights[0] = value
            }
            Causality::Input if var.slot == slot::ROAD_HEIGHT_INPUT_REAR => road_heights[1] = value,
            Causality::Input => inputs[1] = value,
            Causality::Parameter => {
                if m.initialized && var.variability != Variability::Tunable {
                    return Err(format!(
                        "{} is a fixed parameter: it cannot change after initialisation",
                        var.name
                    ));
                }
                parameters = true;
            }
            // Start values of the states (initial="exact") may be set before initialisation ends.
            _ if !m.initialized && STATE_SLOTS.contains(&var.slot) => {}
            _ => {
                return Err(format!(
                    "{} is computed by the model and cannot be set",
                    var.name
                ));
            }
        }
    }
    if parameters {
        // Only a parameter change needs the whole candidate store (a host sets inputs at
        // every step: copying the 90 Reals twice per call cost more than the checks).
        let mut candidate = m.reals;
        for &(var, value) in writes {
            candidate[var.slot] = value;
        }
        if m.initialized {
            retune(m, &candidate, writes).map_err(|e| {
                format!(
                    "{e} (this call set {}; nothing was changed)",
                    written(writes, |x| num(x).to_string())
                )
            })?;
        } else if let Ok((vehicle, control)) = params::from_reals(&candidate) {
            // Keep the pre-initialisation outputs consistent with the parameters while they
            // are valid; full validation happens at exit_initialization.
            m.plant.set_params(vehicle, control);
        }
    }
    for &(var, value) in writes {
        m.reals[var.slot] = value;
    }
    m.inputs = inputs;
    m.external.height = road_heights;
    m.outputs_valid = false;
    Ok(())
}

/// Validates the candidate Real store of a run-time parameter change, synthesises the
/// controller once if the design changed, checks the substep, and commits the plant's side.
fn retune(
    m: &mut HalfCarModel,
    candidate: &[f64; crate::variables::N_REALS],
    writes: &[(&'static Variable, f64)],
) -> Result<(), String> {
    let (vehicle, control) = params::from_reals(candidate)?;
    let design_changed =
        vehicle != m.plant.car.params || control.weights != m.plant.control.weights;
    let controller = if design_changed {
        let car = HalfCar::new(vehicle);
        Some(
            PreviewController::synthesize(&car.relative_model(), &control.weights)
                .map_err(|e| format!("the controller cannot be re-tuned: {e}"))?,
        )
    } else {
        None
    };
    let closed_loop = controller
        .as_ref()
        .or(m.plant.controller.as_ref())
        .map(|c| *c.closed_loop());
    let limit = stiffness::step_limit(candidate, closed_loop.as_ref())?;
    // Everything is valid: commit.
    if let Some(c) = controller {
        let tuned: Vec<_> = writes
            .iter()
            .copied()
            .filter(|(v, _)| v.causality == Causality::Parameter)
            .collect();
        m.messages.push(format!(
            "re-tuned LQR for {}, K = {}",
            written(&tuned, |x| num(x).to_string()),
            format_gain(c.gain())
        ));
        m.plant.controller = Some(c);
    }
    if limit.substep != m.plant.limit.substep {
        m.messages
            .extend(substep_message(&limit, control.internal_step));
    }
    m.plant.set_params(vehicle, control);
    m.plant.limit = limit;
    Ok(())
}

/// See [`crate::model::Model::set_integers`].
pub(super) fn set_integers(
    m: &mut HalfCarModel,
    writes: &[(&'static Variable, i32)],
) -> Result<(), String> {
    let mut chosen = None;
    let mut road = m.integers;
    for &(var, value) in writes {
        if var.slot == slot::DAMPER_MODE {
            chosen = Some((DamperMode::from_value(value)?, value));
            continue;
        }
        if ![slot::ROAD_PROFILE, slot::ROAD_CLASS, slot::ROAD_SEED].contains(&var.slot) {
            return Err(format!("{} is not a settable Integer variable", var.name));
        }
        if m.initialized {
            return Err(format!(
                "{} is a fixed parameter: it cannot change after initialisation",
                var.name
            ));
        }
        road_checks(var, value)?;
        road[var.slot] = value;
    }
    // The road's parameters are fixed: they only take effect at initialisation.
    for s in [slot::ROAD_PROFILE, slot::ROAD_CLASS, slot::ROAD_SEED] {
        m.integers[s] = road[s];
    }
    let Some((mode, value)) = chosen else {
        return Ok(());
    };
    if m.initialized && mode != m.plant.mode {
        let name = match mode {
            DamperMode::Passive => "passive",
            DamperMode::SemiActive => "semi_active",
            DamperMode::SelfTuning => "self_tuning",
        };
        m.messages
            .push(format!("damper_mode changed to {name} ({value})"));
    }
    m.integers[slot::DAMPER_MODE] = value;
    m.plant.mode = mode;
    m.outputs_valid = false;
    Ok(())
}

/// Range checks of the road's Integer parameters (their declared min and max).
fn road_checks(var: &'static Variable, value: i32) -> Result<(), String> {
    match var.slot {
        slot::ROAD_PROFILE => RoadProfile::from_value(value).map(|_| ()),
        slot::ROAD_CLASS if !(1..=8).contains(&value) => Err(format!(
            "road_class = {value} is invalid: it must be 1 (A) to 8 (H)"
        )),
        _ => Ok(()),
    }
}
