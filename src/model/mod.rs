//! The physics of the half-car, its road and its damper laws. Nothing here knows of FMI: the
//! glue in `crate::fmi2` reaches the model only through [`Model`] and the variable table.

pub mod car_model;
pub mod comfort;
pub mod damper;
pub mod dense;
pub mod exponential;
pub mod halfcar;
pub mod iso8608;
pub mod lqr;
pub mod params;
pub mod preview;
pub mod preview_costate;
pub mod reuse;
pub mod road;
pub mod road_source;
pub mod solver;
pub mod stepper;
pub mod stiffness;

pub use car_model::HalfCarModel;

use crate::variables::Variable;
use std::path::PathBuf;

/// What a host-facing wrapper needs from a model. Values are addressed by their slot in the
/// store of their kind (see `crate::variables::Variable::slot`); the wrapper has already checked
/// that the variable exists and may be accessed in the current state.
pub trait Model: Clone + Send + 'static {
    /// Number of continuous states.
    const N_STATES: usize;
    /// Number of event indicators.
    const N_EVENT_INDICATORS: usize;

    /// A model with every variable at its start value. `resources` is the folder that relative
    /// file names (the road table) are resolved against, if the host gave one.
    fn new(resources: Option<PathBuf>) -> Self;

    /// Back to [`Model::new`]'s model, for fmi2Reset. A model may keep data derived from
    /// inputs it compares again before any use (a parsed table, a controller design), so
    /// that runs after a reset need not derive them anew.
    fn reset(&mut self, resources: Option<PathBuf>) {
        *self = Self::new(resources);
    }

    /// Reads a Real; outputs are brought up to date first.
    fn get_real(&mut self, slot: usize) -> f64;
    /// Writes the Real parameters, inputs or state start values of one fmi2SetReal call as
    /// one change: all of them or, with Err naming what is wrong, none.
    fn set_reals(&mut self, writes: &[(&'static Variable, f64)]) -> Result<(), String>;
    /// Reads an Integer or Enumeration.
    fn get_integer(&mut self, slot: usize) -> i32;
    /// Writes the Integer or Enumeration parameters of one fmi2SetInteger call: all or none.
    fn set_integers(&mut self, writes: &[(&'static Variable, i32)]) -> Result<(), String>;
    /// Reads a Boolean.
    fn get_boolean(&mut self, slot: usize) -> bool;
    /// Writes a Boolean parameter.
    fn set_boolean(&mut self, slot: usize, value: bool) -> Result<(), String>;
    /// Reads a String.
    fn get_string(&mut self, slot: usize) -> &str;
    /// Writes a String parameter.
    fn set_string(&mut self, slot: usize, value: &str) -> Result<(), String>;

    /// Sets the start time (entering initialisation).
    fn set_start_time(&mut self, start_time: f64);
    /// Validates every parameter, loads the road, synthesises the controller: the end of
    /// initialisation. Err is a complete message for the user.
    fn exit_initialization(&mut self) -> Result<(), String>;
    /// Current model time, s.
    fn time(&self) -> f64;
    /// Sets the model time (Model Exchange).
    fn set_time(&mut self, time: f64);

    /// Copies the continuous states into `x` (length N_STATES).
    fn get_states(&self, x: &mut [f64]);
    /// Sets the continuous states from `x` (length N_STATES).
    fn set_states(&mut self, x: &[f64]);
    /// Writes the state derivatives at the current time and states into `dx`.
    fn derivatives(&mut self, dx: &mut [f64]);
    /// Writes the event indicators (length N_EVENT_INDICATORS).
    fn event_indicators(&mut self, z: &mut [f64]);
    /// Writes positive nominal magnitudes of the states.
    fn nominals(&self, nominal: &mut [f64]);

    /// Integrates from the current time to time + h (Co-Simulation). Err, and the state left
    /// as it was, when the step fails or its result is not finite or beyond what the physics
    /// allows: a diverging step never succeeds, whatever the stepper.
    fn do_step(&mut self, h: f64) -> Result<(), String>;
    /// Sets the `order`-th time derivative of a Real input, used over the next step only;
    /// the input's value as the host set it is never changed by the model.
    fn set_input_derivative(&mut self, slot: usize, order: i32, value: f64) -> Result<(), String>;
    /// The `order`-th time derivative of a Real output at the current time, computed exactly
    /// from the model's equations.
    fn output_derivative(&mut self, var: &'static Variable, order: i32) -> Result<f64, String>;

    /// Hands over informational messages (re-tuning, mode changes) produced since the last call.
    fn drain_messages(&mut self, sink: &mut dyn FnMut(&str));

    /// Appends to `out` everything that decides the model's future (an FMU state's payload).
    fn save(&self, out: &mut Vec<u8>);
    /// Continues from bytes written by [`Model::save`]; Err names what is wrong with them,
    /// and `self` is then left as it was.
    fn restore(&mut self, bytes: &[u8]) -> Result<(), String>;
    /// `out[i] = Σ_j ∂unknowns[i]/∂knowns[j] · dv[j]` at the current time, states and inputs,
    /// without changing them. Unknowns are Real slots of outputs or state derivatives, knowns
    /// Real slots of states or inputs; Err names a slot that is neither.
    fn directional_derivative(
        &mut self,
        unknowns: &[usize],
        knowns: &[usize],
        dv: &[f64],
        out: &mut [f64],
    ) -> Result<(), String>;
}
