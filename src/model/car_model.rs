//! [`HalfCarModel`]: the half-car, its road and its damper behind the [`Model`] trait. It owns
//! the value stores the variable table addresses, keeps the continuous states in the Real store
//! at their variables' slots, and computes every other output from the state on demand.

use super::comfort::{COMFORT_STATES, WeightingFilter, rms_from_energy, vdv_from_dose};
use super::damper::{self, DamperMode, PreviewController};
use super::halfcar::{Corners, Forces, HalfCar, MechState, RATE, RoadInput};
use super::params::{self, ControlParams, VehicleParams};
use super::road::Road;
use super::road_source::{self, ExternalRoad, RoadProfile};
use super::stiffness::{self, StepLimit};
use super::{Model, solver};
use crate::number::num;
use crate::variables::{Kind, N_INTEGERS, N_REALS, N_STATES, Start, VARIABLES, Variable, slot};
use nalgebra::SMatrix;
use std::path::{Path, PathBuf};

// Children, so they reach the model's private parts without widening its API.
#[path = "linearize.rs"]
mod linearize;
#[path = "output_rates.rs"]
mod output_rates;
#[cfg(test)]
#[path = "road_inputs_tests.rs"]
mod road_inputs_tests;
#[path = "set_values.rs"]
mod set_values;
#[path = "snapshot.rs"]
pub mod snapshot;

/// Real-store slots of the continuous states, in state-vector order
/// `[z, θ, zu1, zu2, ż, θ̇, żu1, żu2, distance_travelled, heave_acceleration_energy,
/// wk_filter_state_1..8, weighted_acceleration_energy, weighted_acceleration_dose]`.
pub const STATE_SLOTS: [usize; N_STATES] = [
    slot::BODY_HEAVE,
    slot::BODY_PITCH,
    slot::WHEEL_DISPLACEMENT_FRONT,
    slot::WHEEL_DISPLACEMENT_REAR,
    slot::BODY_HEAVE_VELOCITY,
    slot::BODY_PITCH_RATE,
    slot::WHEEL_VELOCITY_FRONT,
    slot::WHEEL_VELOCITY_REAR,
    slot::DISTANCE_TRAVELLED,
    slot::HEAVE_ACCELERATION_ENERGY,
    slot::WK_FILTER_STATE_1,
    slot::WK_FILTER_STATE_2,
    slot::WK_FILTER_STATE_3,
    slot::WK_FILTER_STATE_4,
    slot::WK_FILTER_STATE_5,
    slot::WK_FILTER_STATE_6,
    slot::WK_FILTER_STATE_7,
    slot::WK_FILTER_STATE_8,
    slot::WEIGHTED_ACCELERATION_ENERGY,
    slot::WEIGHTED_ACCELERATION_DOSE,
];

/// Real-store slots of the state derivatives, in the same order as [`STATE_SLOTS`].
pub const DERIVATIVE_SLOTS: [usize; N_STATES] = [
    slot::DER_BODY_HEAVE,
    slot::DER_BODY_PITCH,
    slot::DER_WHEEL_DISPLACEMENT_FRONT,
    slot::DER_WHEEL_DISPLACEMENT_REAR,
    slot::BODY_HEAVE_ACCELERATION,
    slot::BODY_PITCH_ACCELERATION,
    slot::WHEEL_ACCELERATION_FRONT,
    slot::WHEEL_ACCELERATION_REAR,
    slot::DER_DISTANCE_TRAVELLED,
    slot::DER_HEAVE_ACCELERATION_ENERGY,
    slot::DER_WK_FILTER_STATE_1,
    slot::DER_WK_FILTER_STATE_2,
    slot::DER_WK_FILTER_STATE_3,
    slot::DER_WK_FILTER_STATE_4,
    slot::DER_WK_FILTER_STATE_5,
    slot::DER_WK_FILTER_STATE_6,
    slot::DER_WK_FILTER_STATE_7,
    slot::DER_WK_FILTER_STATE_8,
    slot::DER_WEIGHTED_ACCELERATION_ENERGY,
    slot::DER_WEIGHTED_ACCELERATION_DOSE,
];

/// Position of the travelled distance in the state vector.
const DISTANCE: usize = 8;
/// Position of ∫z̈²dt in the state vector.
const ENERGY: usize = 9;
/// Position of the first comfort state (Wk filter, then ∫a_w²dt and ∫a_w⁴dt).
const COMFORT: usize = 10;
/// Position of ∫a_w²dt in the state vector.
const WEIGHTED_ENERGY: usize = COMFORT + COMFORT_STATES - 2;
/// Position of ∫a_w⁴dt in the state vector.
const WEIGHTED_DOSE: usize = COMFORT + COMFORT_STATES - 1;
/// Largest |body or wheel displacement| (m) a step may end with, beyond the road's own
/// largest |height|: a linear car of any sensible tuning amplifies a road input a few times at
/// resonance (the paper's car: 1.6×), so 1 m more than ten times the road is no longer
/// motion but divergence.
const DISPLACEMENT_MARGIN: f64 = 1.0;
/// Factor on the road's largest |height| in the displacement bound (see above).
const ROAD_AMPLIFICATION: f64 = 10.0;
/// Largest |body pitch| (rad) a step may end with: the small-angle model has lost its meaning
/// long before a car stands at 57°.
const PITCH_BOUND: f64 = 1.0;

/// Number of event indicators: (enter, leave) the rough road for the front wheel, the rear
/// wheel and the preview point.
pub const N_EVENT_INDICATORS: usize = 6;

/// Everything the right-hand side needs, kept apart from the value stores so that the
/// integrator's [`StepSystem`] can borrow it alone.
#[derive(Debug, Clone)]
struct Plant {
    car: HalfCar,
    control: ControlParams,
    mode: DamperMode,
    road: Road,
    profile: RoadProfile,
    /// The input road at the evaluation in progress (profile `Inputs` only).
    external: RoadInput,
    /// First and last non-smooth road distance (m), for the event indicators.
    rough: Option<(f64, f64)>,
    controller: Option<PreviewController>,
    /// Speed (m/s) the controller's preview kernel was last prepared for; NaN = not prepared.
    preview_speed: f64,
    static_loads: [f64; 2],
    /// ISO 2631-1 Wk weighting of the body heave acceleration (fixed, no parameters).
    wk: WeightingFilter,
    /// The substep the stepper may take for these parameters (set at initialisation and on
    /// every re-tune by [`stiffness::step_limit`]).
    limit: StepLimit,
    /// Largest |displacement| (m) a step may end with ([`DISPLACEMENT_MARGIN`]).
    displacement_bound: f64,
}

/// One evaluation of the right-hand side with the intermediate quantities the outputs need.
#[derive(Debug, Clone, Copy)]
struct Eval {
    dx: [f64; N_STATES],
    u: [f64; 2],
    road: RoadInput,
    relative_velocity: [f64; 2],
    /// Wk-weighted body heave acceleration a_w, m/s².
    weighted: f64,
}

impl Plant {
    fn new(vehicle: VehicleParams, control: ControlParams, mode: DamperMode) -> Self {
        Self {
            car: HalfCar::new(vehicle),
            control,
            mode,
            road: Road::flat(),
            profile: RoadProfile::Table,
            external: ExternalRoad::default().at(0.0),
            rough: None,
            controller: None,
            preview_speed: f64::NAN,
            static_loads: vehicle.static_tire_loads(),
            wk: WeightingFilter::wk(),
            limit: StepLimit {
                substep: control.internal_step,
                stable: f64::INFINITY,
                fastest: Default::default(),
                source: "",
            },
            displacement_bound: DISPLACEMENT_MARGIN,
        }
    }

    /// Sets the road and the displacement bound that goes with it.
    fn set_road(&mut self, road: Road) {
        self.rough = road.rough_region();
        let highest = road.heights().iter().fold(0.0, |m: f64, h| m.max(h.abs()));
        self.displacement_bound = DISPLACEMENT_MARGIN + ROAD_AMPLIFICATION * highest;
        self.road = road;
    }

    /// Err naming the first state of `x` that is not finite or lies beyond what the physics
    /// allows: the post-step guard, applied to whatever the stepper returned.
    fn check_physical(&self, x: &[f64; N_STATES]) -> Result<(), String> {
        let name = |i: usize| {
            VARIABLES
                .iter()
                .find(|v| v.kind == Kind::Real && v.slot == STATE_SLOTS[i])
                .map_or("?", |v| v.name)
        };
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(format!(
                "the solution diverged: {} = {}",
                name(i),
                num(x[i])
            ));
        }
        let bound = self.displacement_bound;
        for i in [0, 2, 3] {
            if x[i].abs() > bound {
                return Err(format!(
                    "the solution diverges: {} = {} m is beyond the physical bound {} m \
                     ({} m plus {}x the road's largest height)",
                    name(i),
                    num(x[i]),
                    num(bound),
                    num(DISPLACEMENT_MARGIN),
                    num(ROAD_AMPLIFICATION)
                ));
            }
        }
        if x[1].abs() > PITCH_BOUND {
            return Err(format!(
                "the solution diverges or left the small-angle model: body_pitch = {} rad is \
                 beyond {} rad",
                num(x[1]),
                num(PITCH_BOUND)
            ));
        }
        Ok(())
    }

    fn set_params(&mut self, vehicle: VehicleParams, control: ControlParams) {
        self.car = HalfCar::new(vehicle);
        self.static_loads = vehicle.static_tire_loads();
        self.control = control;
        // Wheelbase or preview distance may have changed: prepare the kernel again on next use.
        self.preview_speed = f64::NAN;
    }

    fn ensure_preview(&mut self, speed: f64) {
        // The passive law never reads the kernel; a later switch of mode prepares it then.
        if self.mode == DamperMode::Passive {
            return;
        }
        // `!=` is also true when preview_speed is NaN (never prepared).
        if speed != self.preview_speed {
            if let Some(c) = self.controller.as_mut() {
                // Block sums of this road: one kernel lookup per block of breakpoints, not one
                // per breakpoint, at every RK4 stage.
                c.set_preview_on(
                    &self.road,
                    speed,
                    self.control.preview_distance,
                    self.car.params.wheelbase(),
                );
            }
            self.preview_speed = speed;
        }
    }

    /// [`Plant::ensure_preview`] for a front wheel within `fronts` (m) until the next
    /// preparation: the block sums are skipped when no preview window can use them there.
    fn ensure_preview_along(&mut self, speed: f64, fronts: (f64, f64)) {
        if self.mode == DamperMode::Passive {
            return;
        }
        if let Some(c) = self.controller.as_mut() {
            c.set_preview_along(
                &self.road,
                speed,
                self.control.preview_distance,
                self.car.params.wheelbase(),
                fronts,
            );
        }
        // The preparation may be partial: the next ensure_preview must look again.
        self.preview_speed = f64::NAN;
    }

    /// The right-hand side at state `x`, speed V (m/s) and pitch moment (N·m), with the
    /// preview kernel as last prepared by [`Plant::ensure_preview`].
    fn evaluate(&self, x: &[f64; N_STATES], speed: f64, moment: f64) -> Eval {
        let mut mech = MechState::zeros();
        for i in 0..8 {
            mech[i] = x[i];
        }
        let p = &self.car.params;
        let front = self.control.start_position + x[DISTANCE];
        let rear = front - p.wheelbase();
        let road = road_source::under_wheels(
            self.profile,
            &self.road,
            road_ahead,
            (front, rear),
            speed,
            &self.external,
        );
        let (l1, l2) = (p.cg_to_front_axle, p.cg_to_rear_axle);
        let relative_velocity = [
            mech[RATE] + l1 * mech[RATE + 1] - mech[RATE + 2],
            mech[RATE] - l2 * mech[RATE + 1] - mech[RATE + 3],
        ];
        let demand = |plant: &Self| match plant.controller.as_ref() {
            Some(c) => {
                let xr = plant.car.relative_state(&mech, &road);
                let demand = if plant.profile.previews() {
                    c.demand(&xr, &plant.road, front)
                } else {
                    // Nothing ahead to preview: the LQR feedback alone.
                    let fb = -(c.gain() * xr);
                    [fb[0], fb[1]]
                };
                damper::saturate(demand, plant.control.actuator_force_limit)
            }
            None => [0.0; 2],
        };
        let u = match self.mode {
            DamperMode::Passive => [0.0; 2],
            DamperMode::SelfTuning => demand(self),
            DamperMode::SemiActive => damper::semi_active(
                demand(self),
                relative_velocity,
                self.control.damping_min,
                self.control.damping_max,
            ),
        };
        let dmech = self.car.derivative(&mech, &Forces::from(u), &road, moment);
        let mut dx = [0.0; N_STATES];
        for i in 0..8 {
            dx[i] = dmech[i];
        }
        dx[DISTANCE] = speed;
        dx[ENERGY] = dmech[RATE] * dmech[RATE];
        // Wk is driven by z̈ of this same evaluation (it depends on u: no algebraic loop, as
        // the filter only integrates it).
        let xc: [f64; COMFORT_STATES] = std::array::from_fn(|i| x[COMFORT + i]);
        let mut dxc = [0.0; COMFORT_STATES];
        let weighted = self.wk.comfort_rates(&xc, dmech[RATE], &mut dxc);
        dx[COMFORT..].copy_from_slice(&dxc);
        Eval {
            dx,
            u,
            road,
            relative_velocity,
            weighted,
        }
    }

    /// Writes every calculated output (and derivative local) for state `x`, `elapsed` seconds
    /// after the start, into `out`, indexed by Real slot.
    fn outputs(
        &self,
        x: &[f64; N_STATES],
        elapsed: f64,
        speed: f64,
        moment: f64,
        out: &mut [f64; N_REALS],
    ) {
        let e = self.evaluate(x, speed, moment);
        for (i, &s) in DERIVATIVE_SLOTS.iter().enumerate() {
            out[s] = e.dx[i];
        }
        for (i, &s) in STATE_SLOTS.iter().enumerate() {
            out[s] = x[i];
        }
        let mut mech = MechState::zeros();
        for i in 0..8 {
            mech[i] = x[i];
        }
        let c = self.car.corners(&mech, &Forces::from(e.u), &e.road);
        let ca = damper::equivalent_damping(e.u, e.relative_velocity);
        let load = [
            self.static_loads[0] + c.tire_force[0],
            self.static_loads[1] + c.tire_force[1],
        ];
        write_corners(out, &c, load, e.u, ca, e.road.height);
        out[slot::RMS_HEAVE_ACCELERATION] = rms_from_energy(x[ENERGY], elapsed);
        out[slot::WEIGHTED_HEAVE_ACCELERATION] = e.weighted;
        out[slot::WEIGHTED_RMS_HEAVE_ACCELERATION] = rms_from_energy(x[WEIGHTED_ENERGY], elapsed);
        out[slot::VIBRATION_DOSE_VALUE] = vdv_from_dose(x[WEIGHTED_DOSE]);
    }
}

/// Writes the per-corner outputs [front, rear] into `out` by Real slot: deflections and tire
/// force from `c`, then tire load, actuator force, equivalent damping and road height. The
/// values and their time derivatives ([`Plant::output_rates`]) go through the same map.
fn write_corners(
    out: &mut [f64; N_REALS],
    c: &Corners,
    load: [f64; 2],
    force: [f64; 2],
    damping: [f64; 2],
    road: [f64; 2],
) {
    let pairs = [
        (
            slot::SUSPENSION_DEFLECTION_FRONT,
            slot::SUSPENSION_DEFLECTION_REAR,
            c.suspension_deflection,
        ),
        (
            slot::TIRE_DEFLECTION_FRONT,
            slot::TIRE_DEFLECTION_REAR,
            c.tire_deflection,
        ),
        (slot::TIRE_FORCE_FRONT, slot::TIRE_FORCE_REAR, c.tire_force),
        (slot::TIRE_LOAD_FRONT, slot::TIRE_LOAD_REAR, load),
        (slot::ACTUATOR_FORCE_FRONT, slot::ACTUATOR_FORCE_REAR, force),
        (
            slot::EQUIVALENT_DAMPING_FRONT,
            slot::EQUIVALENT_DAMPING_REAR,
            damping,
        ),
        (slot::ROAD_HEIGHT_FRONT, slot::ROAD_HEIGHT_REAR, road),
    ];
    for (front, rear, v) in pairs {
        out[front] = v[0];
        out[rear] = v[1];
    }
}

/// How far ahead of a wheel (m) the road segment is chosen. The road rate jumps at every
/// breakpoint, and RK4 stages land exactly on breakpoints whenever the distance per substep is
/// commensurate with the table spacing (40 km/h, 0.1 ms and 1 mm: every 9th substep). Which
/// side round-off puts a stage on would then decide a 5.8 m/s jump in żr, making results
/// depend on the communication step at 5e-5; 1 nm is far above the ≈ 1e-12 m round-off drift
/// of the travelled distance and far below any road feature.
const SEGMENT_LOOKAHEAD: f64 = 1e-9;

/// Height y(x) (m) and slope y′ (m/m) at x (m) on the segment that holds x + SEGMENT_LOOKAHEAD,
/// so a wheel on (or a hair before) a breakpoint sees the road it is driving onto.
fn road_ahead(road: &Road, x: f64) -> (f64, f64) {
    match road.segment_index(x + SEGMENT_LOOKAHEAD) {
        Some(k) => {
            let (d, h, s) = (road.distances(), road.heights(), road.slopes());
            match (d.get(k), h.get(k), s.get(k)) {
                (Some(&dk), Some(&hk), Some(&sk)) => (hk + sk * (x - dk), sk),
                _ => road.height_and_slope(x),
            }
        }
        None => road.height_and_slope(x),
    }
}

/// The plant over one communication step, with the inputs interpolated linearly in time.
struct StepSystem<'a> {
    plant: &'a mut Plant,
    /// Start of the communication step, s.
    t0: f64,
    /// vehicle_speed (m/s) and pitch_moment (N·m) at t0.
    inputs: [f64; 2],
    /// Their time derivatives for this step (m/s², N·m/s).
    rates: [f64; 2],
    /// The input road at t0 and its rates (profile `Inputs`).
    road: ExternalRoad,
}

impl StepSystem<'_> {
    fn inputs_at(&self, t: f64) -> [f64; 2] {
        let tau = t - self.t0;
        [
            self.inputs[0] + self.rates[0] * tau,
            self.inputs[1] + self.rates[1] * tau,
        ]
    }
}

impl solver::System<N_STATES> for StepSystem<'_> {
    fn begin_substep(&mut self, t: f64, h: f64, x: &[f64; N_STATES]) {
        // While the speed ramps, the preview kernel follows it once per substep, at the
        // substep's mid-speed: the road's block sums (one kernel lookup per breakpoint) are
        // too costly per RK4 stage, and the controller's speed is then at most half a substep
        // old. They are redone only while a preview window can reach a slope change from the
        // positions the front wheel takes in this substep (at most h·max V ahead; V is linear
        // in t). The plant itself (ds/dt, żr = V·y′) always sees the exact V(t).
        if self.rates[0] != 0.0 {
            let [v, _] = self.inputs_at(t + 0.5 * h);
            let reach = h * self.inputs_at(t)[0].max(self.inputs_at(t + h)[0]);
            let front = self.plant.control.start_position + x[DISTANCE];
            self.plant.ensure_preview_along(v, (front, front + reach));
        }
    }

    fn rate(&mut self, t: f64, x: &[f64; N_STATES]) -> [f64; N_STATES] {
        let [v, m] = self.inputs_at(t);
        self.plant.external = self.road.at(t - self.t0);
        self.plant.evaluate(x, v, m).dx
    }
}

/// The K matrix written for a log message, N per unit of the relative state.
fn format_gain(k: &SMatrix<f64, 2, 8>) -> String {
    let row = |r: usize| {
        (0..8)
            .map(|c| format!("{:.4e}", k[(r, c)]))
            .collect::<Vec<_>>()
            .join(", ")
    };
    format!("[[{}], [{}]]", row(0), row(1))
}

/// The Real variable stored at `slot`, if any: a scan, for messages and tools only; the
/// value paths get their `&Variable` from the instance's index.
fn real_variable(slot: usize) -> Option<&'static Variable> {
    VARIABLES
        .iter()
        .find(|v| v.kind == Kind::Real && v.slot == slot)
}

/// The half-car FMU's model: value stores, states, road and controller.
#[derive(Debug, Clone)]
pub struct HalfCarModel {
    reals: [f64; N_REALS],
    integers: [i32; N_INTEGERS],
    strings: Vec<String>,
    resources: Option<PathBuf>,
    time: f64,
    start_time: f64,
    initialized: bool,
    plant: Plant,
    /// d(vehicle_speed)/dt (m/s²) and d(pitch_moment)/dt (N·m/s) for the next step only.
    input_derivatives: [f64; 2],
    /// vehicle_speed (m/s) and pitch_moment (N·m) the model continues from: the host's values
    /// once set, the end of their extrapolation after a step with input derivatives. The Real
    /// store keeps the host's values untouched.
    inputs: [f64; 2],
    /// The road inputs the model continues from and their derivatives for the next step.
    external: ExternalRoad,
    outputs_valid: bool,
    messages: Vec<String>,
}

impl HalfCarModel {
    /// Writes one Real by its slot (tests and tools): [`Model::set_reals`] with one value.
    pub fn set_real(&mut self, slot: usize, value: f64) -> Result<(), String> {
        let var = real_variable(slot).ok_or_else(|| format!("no Real variable has slot {slot}"))?;
        self.set_reals(&[(var, value)])
    }

    /// Writes one Integer by its slot (tests and tools): [`Model::set_integers`] with one value.
    pub fn set_integer(&mut self, slot: usize, value: i32) -> Result<(), String> {
        let var = VARIABLES
            .iter()
            .find(|v| matches!(v.kind, Kind::Integer | Kind::Enumeration) && v.slot == slot)
            .ok_or_else(|| format!("no Integer variable has slot {slot}"))?;
        self.set_integers(&[(var, value)])
    }

    /// Ends initialisation with a road given directly instead of loaded from `road_table`
    /// (tests and tools). Validates and synthesises exactly as
    /// [`Model::exit_initialization`] does.
    pub fn exit_initialization_with_road(&mut self, road: Road) -> Result<(), String> {
        let (vehicle, control) = params::from_reals(&self.reals)?;
        params::check_speed(self.reals[slot::VEHICLE_SPEED])?;
        params::check_finite("pitch_moment", self.reals[slot::PITCH_MOMENT])?;
        let mode = DamperMode::from_value(self.integers[slot::DAMPER_MODE])?;
        let profile = RoadProfile::from_value(self.integers[slot::ROAD_PROFILE])?;
        // Synthesised in every mode so a switch to self_tuning at run time needs no design.
        let car = HalfCar::new(vehicle);
        let controller = PreviewController::synthesize(&car.relative_model(), &control.weights)
            .map_err(|e| format!("cannot synthesise the self-tuning controller: {e}"))?;
        let limit = stiffness::step_limit(&self.reals, Some(controller.closed_loop()))?;
        let message = format!("synthesised LQR, K = {}", format_gain(controller.gain()));
        let mut plant = Plant::new(vehicle, control, mode);
        plant.set_road(road);
        plant.profile = profile;
        plant.external = self.external.at(0.0);
        plant.controller = Some(controller);
        plant.limit = limit;
        self.inputs = [
            self.reals[slot::VEHICLE_SPEED],
            self.reals[slot::PITCH_MOMENT],
        ];
        plant.ensure_preview(self.inputs[0]);
        self.plant = plant;
        self.messages.push(message);
        if !profile.previews() {
            self.messages.push(road_source::INPUTS_MESSAGE.into());
        }
        self.messages
            .extend(substep_message(&limit, control.internal_step));
        self.initialized = true;
        self.outputs_valid = false;
        Ok(())
    }

    /// The current state-feedback gain K, once initialised.
    pub fn controller_gain(&self) -> Option<SMatrix<f64, 2, 8>> {
        self.plant.controller.as_ref().map(|c| *c.gain())
    }

    fn load_road(&self) -> Result<Road, String> {
        let name = self
            .strings
            .get(slot::ROAD_TABLE)
            .map(String::as_str)
            .unwrap_or("");
        if name.is_empty() {
            return Err(
                "road_table is empty: name a CSV file in the resources or give an absolute path"
                    .into(),
            );
        }
        let path = if Path::new(name).is_absolute() {
            PathBuf::from(name)
        } else {
            match &self.resources {
                Some(dir) => dir.join(name),
                None => {
                    return Err(format!(
                        "road_table '{name}': no resource location given by the host"
                    ));
                }
            }
        };
        let text = std::fs::read_to_string(&path)
            .map_err(|e| format!("road_table '{name}': cannot read {}: {e}", path.display()))?;
        Road::parse(&text, &path.display().to_string())
            .map_err(|e| format!("road_table '{name}': {e}"))
    }

    fn state(&self) -> [f64; N_STATES] {
        STATE_SLOTS.map(|s| self.reals[s])
    }

    fn refresh_outputs(&mut self) {
        if !self.outputs_valid {
            let x = self.state();
            let [v, m] = self.inputs;
            let elapsed = self.time - self.start_time;
            // Only this position is evaluated: no block sums unless its windows need them.
            let front = self.plant.control.start_position + x[DISTANCE];
            self.plant.ensure_preview_along(v, (front, front));
            self.plant.external = self.external.at(0.0);
            self.plant.outputs(&x, elapsed, v, m, &mut self.reals);
            self.outputs_valid = true;
        }
    }
}

/// The log line for a substep shorter than `internal_step`, if the stiffness check chose one.
fn substep_message(limit: &StepLimit, internal_step: f64) -> Option<String> {
    (limit.substep < internal_step).then(|| {
        format!(
            "internal_step = {} s is beyond the RK4 stability limit {} s of the {} (mode at {} \
             1/s): substeps of {} s are used instead",
            num(internal_step),
            num(limit.stable),
            limit.source,
            num(limit.fastest.norm()),
            num(limit.substep)
        )
    })
}

impl Model for HalfCarModel {
    const N_STATES: usize = N_STATES;
    const N_EVENT_INDICATORS: usize = N_EVENT_INDICATORS;

    fn new(resources: Option<PathBuf>) -> Self {
        let mut reals = [0.0; N_REALS];
        let mut integers = [0; N_INTEGERS];
        let mut strings = vec![String::new(); crate::variables::N_STRINGS];
        for v in VARIABLES.iter() {
            match (v.kind, v.start) {
                (Kind::Real, Start::Real(x)) => reals[v.slot] = x,
                (Kind::Integer | Kind::Enumeration, Start::Integer(i)) => integers[v.slot] = i,
                (Kind::String, Start::String(s)) => strings[v.slot] = s.to_string(),
                _ => {}
            }
        }
        let (vehicle, control) = params::from_reals(&reals).unwrap_or_default();
        let mode =
            DamperMode::from_value(integers[slot::DAMPER_MODE]).unwrap_or(DamperMode::SelfTuning);
        Self {
            reals,
            integers,
            strings,
            resources,
            time: 0.0,
            start_time: 0.0,
            initialized: false,
            plant: Plant::new(vehicle, control, mode),
            input_derivatives: [0.0; 2],
            inputs: [reals[slot::VEHICLE_SPEED], reals[slot::PITCH_MOMENT]],
            external: ExternalRoad {
                height: [
                    reals[slot::ROAD_HEIGHT_INPUT_FRONT],
                    reals[slot::ROAD_HEIGHT_INPUT_REAR],
                ],
                rate: [0.0; 2],
            },
            outputs_valid: false,
            messages: Vec::new(),
        }
    }

    fn get_real(&mut self, slot: usize) -> f64 {
        if slot == slot::TIME {
            return self.time;
        }
        self.refresh_outputs();
        self.reals.get(slot).copied().unwrap_or(f64::NAN)
    }

    fn set_reals(&mut self, writes: &[(&'static Variable, f64)]) -> Result<(), String> {
        set_values::set_reals(self, writes)
    }

    fn get_integer(&mut self, slot: usize) -> i32 {
        self.integers.get(slot).copied().unwrap_or(0)
    }

    fn set_integers(&mut self, writes: &[(&'static Variable, i32)]) -> Result<(), String> {
        set_values::set_integers(self, writes)
    }

    fn get_boolean(&mut self, _slot: usize) -> bool {
        false
    }

    fn set_boolean(&mut self, slot: usize, _value: bool) -> Result<(), String> {
        Err(format!("no Boolean variable has slot {slot}"))
    }

    fn get_string(&mut self, slot: usize) -> &str {
        self.strings.get(slot).map(String::as_str).unwrap_or("")
    }

    fn set_string(&mut self, slot: usize, value: &str) -> Result<(), String> {
        if slot != slot::ROAD_TABLE {
            return Err(format!("no String variable has slot {slot}"));
        }
        if self.initialized {
            return Err(
                "road_table is a fixed parameter: it cannot change after initialisation".into(),
            );
        }
        self.strings[slot] = value.to_string();
        Ok(())
    }

    fn set_start_time(&mut self, start_time: f64) {
        self.time = start_time;
        self.start_time = start_time;
        self.outputs_valid = false;
    }

    fn exit_initialization(&mut self) -> Result<(), String> {
        // Parameters first, so a bad value is reported even when the road is also missing.
        params::from_reals(&self.reals)?;
        let road = match RoadProfile::from_value(self.integers[slot::ROAD_PROFILE])? {
            RoadProfile::Table => self.load_road()?,
            RoadProfile::Iso8608 => {
                let (road, message) = road_source::generate(&self.integers, &self.reals)?;
                self.messages.push(message);
                road
            }
            RoadProfile::Inputs => Road::flat(),
        };
        self.exit_initialization_with_road(road)
    }

    fn time(&self) -> f64 {
        self.time
    }

    fn set_time(&mut self, time: f64) {
        self.time = time;
        self.outputs_valid = false;
    }

    fn get_states(&self, x: &mut [f64]) {
        for (xi, &s) in x.iter_mut().zip(STATE_SLOTS.iter()) {
            *xi = self.reals[s];
        }
    }

    fn set_states(&mut self, x: &[f64]) {
        for (&xi, &s) in x.iter().zip(STATE_SLOTS.iter()) {
            self.reals[s] = xi;
        }
        self.outputs_valid = false;
    }

    fn derivatives(&mut self, dx: &mut [f64]) {
        let x = self.state();
        let [v, m] = self.inputs;
        self.plant.ensure_preview(v);
        self.plant.external = self.external.at(0.0);
        let e = self.plant.evaluate(&x, v, m);
        for (d, &v) in dx.iter_mut().zip(e.dx.iter()) {
            *d = v;
        }
    }

    fn event_indicators(&mut self, z: &mut [f64]) {
        let mut values = [1.0; N_EVENT_INDICATORS];
        if let Some((start, end)) = self.plant.rough {
            let front = self.plant.control.start_position + self.reals[slot::DISTANCE_TRAVELLED];
            let points = [
                front,
                front - self.plant.car.params.wheelbase(),
                front + self.plant.control.preview_distance,
            ];
            // The model switches segment SEGMENT_LOOKAHEAD before a breakpoint, so the indicator
            // crosses zero there too; it also keeps an indicator from being exactly zero when a
            // point starts on an edge (the preview point does at t = 0), which FMI forbids at an
            // event restart.
            for (i, p) in points.iter().enumerate() {
                values[2 * i] = p - start + SEGMENT_LOOKAHEAD;
                values[2 * i + 1] = p - end + SEGMENT_LOOKAHEAD;
            }
        }
        for (zi, &v) in z.iter_mut().zip(values.iter()) {
            *zi = v;
        }
    }

    fn nominals(&self, nominal: &mut [f64]) {
        // Typical magnitudes on the paper's 0.1 m bump: m, rad, m, m, m/s, rad/s, m/s, m/s,
        // a few metres travelled, and ∫z̈²dt of order 1 m²/s³. The Wk filter states carry the
        // unit of z̈ with unit DC gain per section (m/s², peaks of a few m/s² over the bump),
        // and ∫a_w²dt, ∫a_w⁴dt reach about 1 m²/s³ and 10 m⁴/s⁷ there.
        const NOMINALS: [f64; N_STATES] = [
            0.1, 0.05, 0.05, 0.05, 1.0, 0.5, 1.0, 1.0, 10.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0,
            1.0, 1.0, 1.0, 10.0,
        ];
        for (n, &v) in nominal.iter_mut().zip(NOMINALS.iter()) {
            *n = v;
        }
    }

    fn do_step(&mut self, h: f64) -> Result<(), String> {
        if !self.initialized {
            return Err("do_step called before initialisation ended".into());
        }
        if !(h.is_finite() && h > 0.0) {
            return Err(format!(
                "communication step size {h} s is invalid: it must be finite and > 0"
            ));
        }
        let t0 = self.time;
        let [v0, m0] = self.inputs;
        let [dv, dm] = self.input_derivatives;
        let (v_end, m_end) = (v0 + dv * h, m0 + dm * h);
        // The speed is linear over the step, so checking its end suffices.
        if !(v_end.is_finite() && v_end >= 0.0) {
            return Err(format!(
                "vehicle_speed would reach {} m/s at t = {} s with d(vehicle_speed)/dt = {} \
                 m/s2: it must stay >= 0",
                num(v_end),
                num(t0 + h),
                num(dv)
            ));
        }
        let x0 = self.state();
        // The stiffness check's choice: internal_step, or shorter where RK4 needs it.
        let max_step = self.plant.limit.substep;
        // A ramping speed is prepared per substep (StepSystem::begin_substep).
        if dv == 0.0 {
            self.plant.ensure_preview(v0);
        }
        let mut system = StepSystem {
            plant: &mut self.plant,
            t0,
            inputs: [v0, m0],
            rates: [dv, dm],
            road: self.external,
        };
        let x = solver::integrate(&mut system, t0, &x0, h, max_step)?;
        let external = self.external.after(h);
        if self.plant.profile == RoadProfile::Inputs {
            // The bound follows the largest road height seen (a rig may shake by decimetres).
            let highest = external.height.iter().fold(0.0, |m: f64, y| m.max(y.abs()));
            self.plant.displacement_bound = self
                .plant
                .displacement_bound
                .max(DISPLACEMENT_MARGIN + ROAD_AMPLIFICATION * highest);
        }
        // The guard no stepper bypasses: nothing is committed unless the result is physical.
        self.plant
            .check_physical(&x)
            .map_err(|e| format!("{e} at t = {} s", num(t0 + h)))?;
        for (i, &s) in STATE_SLOTS.iter().enumerate() {
            self.reals[s] = x[i];
        }
        self.time = t0 + h;
        // The model continues from the inputs it saw at t + h; the host's values stay as the
        // host set them. FMI applies input derivatives to one step only.
        self.inputs = [v_end, m_end];
        self.input_derivatives = [0.0; 2];
        self.external = external;
        self.outputs_valid = false;
        Ok(())
    }

    fn set_input_derivative(&mut self, slot: usize, order: i32, value: f64) -> Result<(), String> {
        let (index, name) = match slot {
            slot::VEHICLE_SPEED => (0, "vehicle_speed"),
            slot::PITCH_MOMENT => (1, "pitch_moment"),
            slot::ROAD_HEIGHT_INPUT_FRONT => (2, "road_height_input_front"),
            slot::ROAD_HEIGHT_INPUT_REAR => (3, "road_height_input_rear"),
            _ => return Err(format!("slot {slot} is not a Real input")),
        };
        if order != 1 {
            return Err(format!(
                "derivative of order {order} of {name}: only order 1 is supported"
            ));
        }
        if !value.is_finite() {
            return Err(format!(
                "derivative of {name} = {value} is invalid: it must be finite"
            ));
        }
        match index {
            0 | 1 => self.input_derivatives[index] = value,
            _ => self.external.rate[index - 2] = value,
        }
        Ok(())
    }

    fn output_derivative(&mut self, var: &'static Variable, order: i32) -> Result<f64, String> {
        output_rates::output_derivative(self, var, order)
    }

    fn drain_messages(&mut self, sink: &mut dyn FnMut(&str)) {
        for m in self.messages.drain(..) {
            sink(&m);
        }
    }

    fn save(&self, out: &mut Vec<u8>) {
        snapshot::save(self, out);
    }

    fn restore(&mut self, bytes: &[u8]) -> Result<(), String> {
        snapshot::restore(self, bytes)
    }

    fn directional_derivative(
        &mut self,
        unknowns: &[usize],
        knowns: &[usize],
        dv: &[f64],
        out: &mut [f64],
    ) -> Result<(), String> {
        linearize::directional_derivative(self, unknowns, knowns, dv, out)
    }
}

#[cfg(test)]
mod tests {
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
        // Over the whole bump (rear wheel leaves it at 4.3 m / V = 0.387 s).
        for mode in [DamperMode::Passive, DamperMode::SelfTuning] {
            let runs: Vec<_> = [1e-4, 1e-3, 1e-2]
                .iter()
                .map(|&h| run(&mut model(mode, Road::paper_bump()), h, 0.6, 1e-2))
                .collect();
            let d1 = max_relative_difference(&runs[1], &runs[0], 8);
            let d2 = max_relative_difference(&runs[2], &runs[0], 8);
            eprintln!("{mode:?}: 1 ms vs 0.1 ms {d1:e}, 10 ms vs 0.1 ms {d2:e}");
            // The substep grid is the same; only round-off in the substep times differs.
            assert!(d1 < 1e-9 && d2 < 1e-9, "{mode:?}: {d1:e} {d2:e}");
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
        let expect = PreviewController::synthesize(
            &HalfCar::new(vehicle).relative_model(),
            &Default::default(),
        )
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
        let expect =
            PreviewController::synthesize(&car.relative_model(), &Default::default()).unwrap();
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
            log.iter().any(|l| l.starts_with("internal_step = 0.001 s is beyond the RK4 stability limit")),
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
        // The host's view: integrate the ME right-hand side with the same RK4 grid and compare
        // with CS; only the order of floating-point operations may differ.
        for mode in [DamperMode::Passive, DamperMode::SelfTuning] {
            let mut cs = model(mode, Road::paper_bump());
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
            let mut worst: f64 = 0.0;
            for k in 0..50 {
                let t = k as f64 * 1e-2;
                x = solver::integrate(&mut f, t, &x, 1e-2, 1e-4).unwrap();
                cs.do_step(1e-2).unwrap();
                let y = cs.state();
                for i in 0..8 {
                    worst = worst.max((x[i] - y[i]).abs() / (1e-3 + y[i].abs()));
                }
            }
            eprintln!("{mode:?}: ME vs CS over 0.5 s: {worst:e}");
            assert!(worst < 1e-9, "{mode:?}: {worst:e}");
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
}
