//! Where the road under the wheels comes from (`road_profile`, DESIGN §3.2): the table file,
//! an ISO 8608 road generated at initialisation (both a [`Road`] the preview reads ahead on),
//! or two Real inputs from a test rig or a road FMU, with nothing ahead to preview.

use super::halfcar::RoadInput;
use super::iso8608::{self, RoadSpec};
use super::road::Road;
use crate::number::num;
use crate::variables::{N_INTEGERS, N_REALS, slot};

/// The `road_profile` choices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RoadProfile {
    /// The `road_table` file (default).
    Table = 1,
    /// An ISO 8608 random road generated from the `road_*` parameters.
    Iso8608 = 2,
    /// The inputs `road_height_input_front|rear`.
    Inputs = 3,
}

impl RoadProfile {
    /// The profile of a `road_profile` value; Err names the valid ones.
    pub fn from_value(value: i32) -> Result<Self, String> {
        match value {
            1 => Ok(Self::Table),
            2 => Ok(Self::Iso8608),
            3 => Ok(Self::Inputs),
            _ => Err(format!(
                "road_profile = {value} is invalid: it must be 1 (table), 2 (iso8608) or 3 (inputs)"
            )),
        }
    }

    /// True when the road ahead of the wheels is known, so the preview can read it.
    pub fn previews(self) -> bool {
        self != Self::Inputs
    }
}

/// The generated road's parameters from the value stores.
pub fn spec_from(integers: &[i32; N_INTEGERS], reals: &[f64; N_REALS]) -> RoadSpec {
    RoadSpec {
        class: integers[slot::ROAD_CLASS],
        seed: integers[slot::ROAD_SEED],
        length: reals[slot::ROAD_LENGTH],
        waviness: reals[slot::ROAD_WAVINESS],
    }
}

/// Generates the ISO 8608 road of the stores, with the log line that reports it.
pub fn generate(
    integers: &[i32; N_INTEGERS],
    reals: &[f64; N_REALS],
) -> Result<(Road, String), String> {
    let spec = spec_from(integers, reals);
    let g = iso8608::generate(&spec)?;
    let message = format!(
        "generated ISO 8608 class {} road: {} m, waviness {}, seed {}, {} harmonics on {} \
         points every {} m, RMS height {} m",
        iso8608::class_letter(spec.class),
        num(spec.length),
        num(spec.waviness),
        spec.seed,
        g.harmonics,
        g.road.distances().len(),
        num(iso8608::SAMPLE_SPACING),
        num(g.rms)
    );
    Ok((g.road, message))
}

/// The log line of the inputs profile (once, at initialisation).
pub const INPUTS_MESSAGE: &str = "road_profile = 3 (inputs): the road comes from \
    road_height_input_front/rear with nothing ahead to preview, so self_tuning runs its LQR \
    feedback without the preview feed-forward";

/// The road heights given as inputs: the values the model continues from and their rates
/// for the next step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ExternalRoad {
    /// Heights [front, rear], m: the host's values, or the end of their extrapolation.
    pub height: [f64; 2],
    /// Their input derivatives for the next fmi2DoStep only, m/s (0: the heights hold).
    pub rate: [f64; 2],
}

impl ExternalRoad {
    /// Heights and rates `tau` seconds into the step (linear in time).
    pub fn at(&self, tau: f64) -> RoadInput {
        RoadInput {
            height: [
                self.height[0] + self.rate[0] * tau,
                self.height[1] + self.rate[1] * tau,
            ],
            rate: self.rate,
        }
    }

    /// The inputs at the step's end, without rates (FMI applies derivatives to one step).
    pub fn after(&self, h: f64) -> Self {
        Self {
            height: self.at(h).height,
            rate: [0.0; 2],
        }
    }
}

/// Road heights (m) and rates (m/s) under the wheels at `front`/`rear` (m) and speed V (m/s):
/// from `road` for the table and generated profiles (through `ahead`, the segment choice of
/// the right-hand side, given the road, a distance and the wheel: 0 front, 1 rear), else the
/// `external` inputs.
pub fn under_wheels(
    profile: RoadProfile,
    road: &Road,
    mut ahead: impl FnMut(&Road, f64, usize) -> (f64, f64),
    (front, rear): (f64, f64),
    speed: f64,
    external: &RoadInput,
) -> RoadInput {
    if profile == RoadProfile::Inputs {
        return *external;
    }
    let (y1, slope1) = ahead(road, front, 0);
    let (y2, slope2) = ahead(road, rear, 1);
    RoadInput {
        height: [y1, y2],
        rate: [speed * slope1, speed * slope2],
    }
}
