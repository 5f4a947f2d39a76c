//! [`HalfCarModel`]: the half-car, its road and its damper behind the [`Model`] trait. It owns
//! the value stores the variable table addresses, keeps the continuous states in the Real store
//! at their variables' slots, and computes every other output from the state on demand.

use super::comfort::{COMFORT_STATES, WK_STATES, WeightingFilter, rms_from_energy, vdv_from_dose};
use super::damper::{self, DamperMode};
use super::halfcar::{Corners, Forces, HalfCar, MechState, RATE, RoadInput};
use super::params::{self, ControlParams, VehicleParams};
use super::preview::PreviewController;
use super::preview_costate::{Costate, CostateEnds, CostateFlows};
use super::reuse::Reused;
use super::road::Road;
use super::road_source::{self, ExternalRoad, RoadProfile};
use super::stepper::{self, ExactStepper, LinearLaw};
use super::stiffness::StepLimit;
use super::{Model, solver};
use crate::number::num;
use crate::variables::{Kind, N_INTEGERS, N_REALS, N_STATES, Start, VARIABLES, Variable, slot};
use nalgebra::SMatrix;
use std::path::{Path, PathBuf};
use step_system::{StageFeedforward, StepSystem};

// Children, so they reach the model's private parts without widening its API.
#[path = "linearize.rs"]
mod linearize;
#[path = "output_rates.rs"]
mod output_rates;
#[path = "preview_steps.rs"]
mod preview_steps;
#[cfg(test)]
#[path = "road_inputs_tests.rs"]
mod road_inputs_tests;
#[path = "set_values.rs"]
mod set_values;
#[path = "snapshot.rs"]
pub mod snapshot;
#[path = "step_system.rs"]
mod step_system;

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

/// Typical magnitudes of the states on the paper's 0.1 m bump: m, rad, m, m, m/s, rad/s, m/s,
/// m/s, a few metres travelled, and ∫z̈²dt of order 1 m²/s³. The Wk filter states carry the
/// unit of z̈ with unit DC gain per section (m/s², peaks of a few m/s² over the bump), and
/// ∫a_w²dt, ∫a_w⁴dt reach about 1 m²/s³ and 10 m⁴/s⁷ there.
const NOMINALS: [f64; N_STATES] = [
    0.1, 0.05, 0.05, 0.05, 1.0, 0.5, 1.0, 1.0, 10.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0,
    1.0, 10.0,
];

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
    /// The road segments the wheels [front, rear] were last found on (a cache for
    /// [`road_ahead_near`], checked at every use).
    road_hints: [usize; 2],
    /// The same for the preview lines [windows' far end, front wheel, rear wheel].
    window_hints: [usize; 3],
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
    /// The exact passive discretisation last used (derived data, see [`ExactStepper`]).
    exact: ExactStepper,
    /// The preview costate where the last exact step with a breakpoint in a window ended.
    costate: Option<Costate>,
    /// The costate's jumps and window-end forces for the last speed asked (derived data).
    costate_ends: Option<CostateEnds>,
    /// The costate's flows over recurring lengths (derived data, see [`CostateFlows`]).
    costate_flows: CostateFlows,
    /// The pieces of the step in progress, allocated with the instance (a 6 kB array
    /// initialised on the stack at every step across breakpoints cost more than the rest of
    /// the step's bookkeeping).
    pieces: Box<[stepper::Piece; stepper::MAX_PIECES]>,
    /// The kink times and cuts of an RK4 fallback step ([`Plant::kink_cuts`]), allocated
    /// with the instance.
    kinks: Vec<f64>,
}

/// One evaluation of the right-hand side with the intermediate quantities the outputs need.
#[derive(Debug, Clone, Copy)]
struct Eval {
    dx: [f64; N_STATES],
    u: [f64; 2],
    /// The controller's unsaturated demand, N (0 when passive).
    demand: [f64; 2],
    road: RoadInput,
    relative_velocity: [f64; 2],
    /// Wk-weighted body heave acceleration a_w, m/s².
    weighted: f64,
}

impl Plant {
    /// A plant on a flat road, with the exact stepper `exact` (new, or recycled from the
    /// plant it replaces).
    fn new(
        vehicle: VehicleParams,
        control: ControlParams,
        mode: DamperMode,
        exact: ExactStepper,
    ) -> Self {
        Self {
            car: HalfCar::new(vehicle),
            control,
            mode,
            road: Road::flat(),
            profile: RoadProfile::Table,
            external: ExternalRoad::default().at(0.0),
            rough: None,
            road_hints: [0; 2],
            window_hints: [0; 3],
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
            exact,
            costate: None,
            costate_ends: None,
            costate_flows: CostateFlows::default(),
            pieces: Box::new([stepper::Piece::default(); stepper::MAX_PIECES]),
            kinks: vec![0.0; 3 * MAX_KINKS],
        }
    }

    /// Sets the road and the displacement bound that goes with it.
    fn set_road(&mut self, road: Road) {
        self.rough = road.rough_region();
        let highest = road.heights().iter().fold(0.0, |m: f64, h| m.max(h.abs()));
        self.displacement_bound = DISPLACEMENT_MARGIN + ROAD_AMPLIFICATION * highest;
        self.road = road;
    }

    /// Err naming the first state of `x` that is not finite (`finite` false: the flush's
    /// answer) or lies beyond what the physics allows: the post-step guard, applied to whatever
    /// the stepper returned.
    fn check_physical(&self, x: &[f64; N_STATES], finite: bool) -> Result<(), String> {
        let name = |i: usize| {
            VARIABLES
                .iter()
                .find(|v| v.kind == Kind::Real && v.slot == STATE_SLOTS[i])
                .map_or("?", |v| v.name)
        };
        if !finite {
            let i = x.iter().position(|v| !v.is_finite()).unwrap_or(0);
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
        self.exact.invalidate();
        self.costate = None;
        self.costate_ends = None;
        self.costate_flows.clear();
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
    /// preparation, and for every speed between `speeds.0` and `speeds.1` (m/s): the block
    /// sums are skipped when no preview window can use them there, and those built for a
    /// nearby speed are kept and followed to the speed of each evaluation (a ramp's substep).
    /// True when the preparation changed (see `PreviewController::set_preview_between`).
    fn ensure_preview_between(&mut self, speeds: (f64, f64), fronts: (f64, f64)) -> bool {
        if self.mode == DamperMode::Passive {
            return false;
        }
        // The preparation may be partial: the next ensure_preview must look again.
        self.preview_speed = f64::NAN;
        self.controller.as_mut().is_some_and(|c| {
            let (road, wheelbase) = (&self.road, self.car.params.wheelbase());
            let preview = self.control.preview_distance;
            c.set_preview_between(road, speeds, preview, wheelbase, fronts)
        })
    }

    /// The state after an exact step of `h` s (see [`stepper`]), or None where the step needs
    /// the RK4 substeps: a semi-active region switch, a ramping speed (`speed_rate` ≠ 0), a wheel or
    /// (self-tuning) a preview window meeting a road breakpoint within the step, or a
    /// saturating actuator.
    fn exact_step(
        &mut self,
        x: &[f64; N_STATES],
        h: f64,
        speed: f64,
        moment: [f64; 2],
        speed_rate: f64,
    ) -> Option<[f64; N_STATES]> {
        let carried = self.costate.take();
        if speed_rate != 0.0 {
            return None;
        }
        let front = self.control.start_position + x[DISTANCE];
        let wheelbase = self.car.params.wheelbase();
        let travel = speed * h;
        if self.profile == RoadProfile::Inputs {
            // The host's heights are affine over the step (their input derivatives, or held):
            // one exact step, under the LQR feedback without feed-forward where there is one.
            // do_step has put the inputs at the step's start here.
            let road = self.external;
            let span = Span { h, speed, moment };
            let e = self.exact_on(x, span, &road, [0.0; 2], &mut [0.0; 8])?;
            return Some(exact_result(x, &e, travel));
        }
        let road = road_under(
            &self.road,
            &mut self.road_hints,
            [front, front - wheelbase],
            speed,
        );
        if self.mode == DamperMode::Passive {
            // Only the wheels meet the road: split the step where they cross breakpoints.
            let span = Span { h, speed, moment };
            if let Some(x) = self.passive_across_breakpoints(x, span) {
                return x;
            }
        } else {
            // Every window lies within [rear wheel, front wheel + preview] over the step.
            let ahead = front + travel + self.control.preview_distance.max(0.0);
            if self.crosses_breakpoint(front - wheelbase - SEGMENT_LOOKAHEAD, ahead) {
                let span = Span { h, speed, moment };
                return self.preview_across_breakpoints(x, span, carried);
            }
        }
        let feedforward = match (self.mode, self.controller.as_ref()) {
            (DamperMode::Passive, _) | (_, None) => [0.0; 2],
            (_, Some(c)) => c.feedforward(&self.road, front),
        };
        let span = Span { h, speed, moment };
        let e = self.exact_on(x, span, &road, feedforward, &mut [0.0; 8])?;
        Some(exact_result(x, &e, travel))
    }

    /// [`ExactStepper::step`] of `span` from the state `x` under the damper mode's linear law,
    /// on the road `road` under the wheels, with the feed-forward's window-end forces
    /// `feedforward` (N) and the preview costate `costate` (written back at the end).
    fn exact_on(
        &mut self,
        x: &[f64; N_STATES],
        span: Span,
        road: &RoadInput,
        feedforward: [f64; 2],
        costate: &mut [f64; 8],
    ) -> Option<stepper::ExactStep> {
        let (law, limit) = linear_law(self.mode, self.controller.as_ref(), &self.control)?;
        let (mech, wk) = mech_and_wk(x);
        let Span { h, speed, moment } = span;
        self.exact.step(
            &self.car,
            &self.wk,
            law,
            h,
            speed,
            mech,
            wk,
            road,
            moment,
            feedforward,
            costate,
            limit,
        )
    }

    /// The passive step of `h` s split into pieces where the wheels cross road breakpoints
    /// ([`ExactStepper::passive_pieces`]): Some(the result, None when even that failed and
    /// RK4 must step) where a wheel crosses one, None when none does (one cached step then).
    fn passive_across_breakpoints(
        &mut self,
        x: &[f64; N_STATES],
        span: Span,
    ) -> Option<Option<[f64; N_STATES]>> {
        let front = self.control.start_position + x[DISTANCE];
        let travel = span.speed * span.h;
        let behind = front - self.car.params.wheelbase();
        if !(self.crosses_breakpoint(front, front + travel)
            || self.crosses_breakpoint(behind, behind + travel))
        {
            return None;
        }
        Some(self.passive_span(x, span, 0))
    }

    /// `h` s of [`Plant::passive_across_breakpoints`] from `x`: one call of the stepper, or
    /// (more breakpoints than [`stepper::MAX_PIECES`] holds: 10 ms across the paper bump
    /// meets 111 per wheel) its two halves, each as this, at most [`MAX_HALVINGS`] deep.
    fn passive_span(
        &mut self,
        x: &[f64; N_STATES],
        span: Span,
        depth: u32,
    ) -> Option<[f64; N_STATES]> {
        if let Some(next) = self.passive_chunk(x, span) {
            return next;
        }
        if depth >= MAX_HALVINGS {
            return None;
        }
        let (first, second) = span.halves();
        let mid = self.passive_span(x, first, depth + 1)?;
        self.passive_span(&mid, second, depth + 1)
    }

    /// [`Plant::passive_span`] in one call of the stepper: None when the breakpoints do not
    /// fit in [`stepper::MAX_PIECES`], Some(None) when the stepper refused.
    fn passive_chunk(
        &mut self,
        x: &[f64; N_STATES],
        span: Span,
    ) -> Option<Option<[f64; N_STATES]>> {
        let front = self.control.start_position + x[DISTANCE];
        let wheels = [front, front - self.car.params.wheelbase()];
        let mut times = [0.0; stepper::MAX_PIECES - 1];
        let n = self.breakpoint_times(wheels, span.speed * span.h, span.speed, &mut times)?;
        Some(self.pieces_from(x, span, wheels, &times[..n]))
    }

    /// The passive step of `h` s from `x`, the wheels at `wheels` (m), in the pieces between
    /// the breakpoint `times`.
    fn pieces_from(
        &mut self,
        x: &[f64; N_STATES],
        span: Span,
        wheels: [f64; 2],
        times: &[f64],
    ) -> Option<[f64; N_STATES]> {
        let Span { h, speed, moment } = span;
        let n = times.len();
        let travel = speed * h;
        let pieces = &mut self.pieces;
        for k in 0..=n {
            let start = if k == 0 { 0.0 } else { times[k - 1] };
            let end = if k == n { h } else { times[k] };
            let mut road = RoadInput::default();
            for (i, p) in wheels.into_iter().enumerate() {
                // The segment is the one under the wheel mid-piece: at the piece's start the
                // wheel sits on a breakpoint, where round-off would pick a side.
                let middle = p + speed * 0.5 * (start + end);
                let (y, slope) = road_ahead_near(&self.road, middle, &mut self.road_hints[i]);
                road.height[i] = y - slope * speed * 0.5 * (end - start);
                road.rate[i] = speed * slope;
            }
            pieces[k] = stepper::Piece {
                start,
                road,
                ..Default::default()
            };
        }
        let (mech, wk) = mech_and_wk(x);
        let e = self.exact.pieces(
            &self.car,
            &self.wk,
            LinearLaw::Passive,
            h,
            speed,
            mech,
            wk,
            &self.pieces[..=n],
            moment,
            &mut [0.0; 8],
            f64::INFINITY,
        )?;
        Some(exact_result(x, &e, travel))
    }

    /// Times (s after the step's start, ascending, into `times`) at which the wheels at
    /// `wheels` (m) meet a change of road slope while travelling `travel` m at `speed` m/s,
    /// as [`road_ahead`] sees the road; their number, or None when there are more than
    /// `times` holds.
    fn breakpoint_times(
        &self,
        wheels: [f64; 2],
        travel: f64,
        speed: f64,
        times: &mut [f64],
    ) -> Option<usize> {
        let Some((first, last)) = self.rough else {
            return Some(0);
        };
        let d = self.road.distances();
        let changes = self.road.slope_changes();
        let mut n = 0;
        for p in wheels {
            let (lo, hi) = (p + SEGMENT_LOOKAHEAD, p + travel + SEGMENT_LOOKAHEAD);
            if !(hi >= first && lo < last) {
                continue;
            }
            let j0 = d.partition_point(|&b| b <= lo);
            let j1 = d.partition_point(|&b| b < hi).max(j0);
            for j in j0..j1 {
                if changes[j] != 0.0 {
                    *times.get_mut(n)? = (d[j] - lo) / speed;
                    n += 1;
                }
            }
        }
        // Two ascending runs, one per wheel, merged in place (no allocation).
        times[..n].sort_unstable_by(f64::total_cmp);
        Some(n)
    }

    /// Where RK4 substeps of a constant-speed step of `h` s at `speed` from `x` stop around the
    /// wheels' kinks (into `cuts`, ascending, inside (0, h)): 0.5 nm of travel before and after
    /// each, as the road lookup places it, so every stage but those of the 1 nm substep across
    /// it sees the segment its substep lies on. Their number; 0 when there are too many (the
    /// substeps then run straight through, as before).
    fn kink_cuts(&self, x: &[f64; N_STATES], h: f64, speed: f64, buffer: &mut [f64]) -> usize {
        if self.profile == RoadProfile::Inputs || speed.is_nan() || speed <= 0.0 {
            return 0;
        }
        if buffer.len() < 3 * MAX_KINKS {
            return 0;
        }
        let front = self.control.start_position + x[DISTANCE];
        let wheels = [front, front - self.car.params.wheelbase()];
        // The kink times in the buffer's last third, the cuts written before them.
        let (cuts, times) = buffer.split_at_mut(2 * MAX_KINKS);
        let Some(n) = self.breakpoint_times(wheels, speed * h, speed, times) else {
            return 0;
        };
        let half = 0.5 * SEGMENT_LOOKAHEAD / speed;
        let mut m = 0;
        for &t in &times[..n] {
            for c in [t - half, t + half] {
                if c > 0.0 && c < h && m < cuts.len() {
                    cuts[m] = c;
                    m += 1;
                }
            }
        }
        m
    }

    /// Whether a speed ramp from `speeds[0]` to `speeds[1]` (m/s, linear in time) over `h` s
    /// from state `x` meets only level road (slope 0, no slope change) from the rear wheel to
    /// the farthest preview point the front wheel reaches. There the speed enters neither
    /// the road rates (V·y′ = 0) nor the feed-forward (a sum of slopes), so the motion
    /// relative to the road is that of a car standing on it: [`Plant::exact_step`] at speed 0,
    /// which keeps one cached discretisation for the whole ramp, moved on by the ramp's
    /// travel (V0 + V1)/2·h.
    fn ramp_is_level(&self, x: &[f64; N_STATES], h: f64, speeds: [f64; 2]) -> bool {
        if self.profile == RoadProfile::Inputs {
            return false;
        }
        let travel = 0.5 * (speeds[0] + speeds[1]) * h;
        let front = self.control.start_position + x[DISTANCE];
        let behind = front - self.car.params.wheelbase() - SEGMENT_LOOKAHEAD;
        let ahead = front + travel + self.control.preview_distance.max(0.0);
        // The rear wheel's segment at the last step's start is the place to look first.
        let mut hint = self.road_hints[1];
        road_ahead_near(&self.road, behind, &mut hint).1 == 0.0
            && !self.crosses_breakpoint(behind, ahead)
    }

    /// Whether a wheel going from `from` to `to` (m) meets a change of road slope on the way,
    /// as [`road_ahead`] sees the road (SEGMENT_LOOKAHEAD ahead of the wheel).
    fn crosses_breakpoint(&self, from: f64, to: f64) -> bool {
        let (lo, hi) = (from + SEGMENT_LOOKAHEAD, to + SEGMENT_LOOKAHEAD);
        match self.rough {
            Some((first, last)) if hi >= first && lo < last => {
                let d = self.road.distances();
                let j0 = d.partition_point(|&b| b <= lo);
                let j1 = d.partition_point(|&b| b < hi);
                self.road.slope_changes()[j0..j1.max(j0)]
                    .iter()
                    .any(|&c| c != 0.0)
            }
            _ => false,
        }
    }

    /// The functions whose signs select the damper law's branch in evaluation `e`, for the
    /// RK4 fallback to stop at their switches: |demand| − the actuator limit per corner, and
    /// (semi-active) the relative velocities v and d + c_min·v, d + c_max·v of the saturated
    /// demand d (see [`damper::semi_active`]). None: passive.
    fn law_switches(&self, e: &Eval) -> Option<[f64; solver::SWITCHES]> {
        if self.mode == DamperMode::Passive {
            return None;
        }
        let limit = self.control.actuator_force_limit;
        let d = e.demand;
        let mut s = [1.0; solver::SWITCHES];
        s[0] = d[0].abs() - limit;
        s[1] = d[1].abs() - limit;
        if self.mode == DamperMode::SemiActive {
            let ds = damper::saturate(d, limit);
            let v = e.relative_velocity;
            for i in 0..2 {
                s[2 + i] = v[i];
                s[4 + i] = ds[i] + self.control.damping_min * v[i];
                s[6 + i] = ds[i] + self.control.damping_max * v[i];
            }
        }
        Some(s)
    }

    /// The right-hand side at state `x`, speed V (m/s) and pitch moment (N·m), with the
    /// preview kernel as last prepared by [`Plant::ensure_preview`].
    fn evaluate(&self, x: &[f64; N_STATES], speed: f64, moment: f64) -> Eval {
        self.evaluate_given(x, speed, moment, None, &mut [0; 2])
    }

    /// [`Plant::evaluate`] with the preview feed-forward (N) given when it is known already
    /// (None: from the front wheel's position in `x`), and the road segments [front, rear]
    /// the wheels were last found on (a hint, updated; any value is safe). Inlined so that
    /// a caller keeping only the rates gets them written in place, not copied out of an Eval.
    #[inline(always)]
    fn evaluate_given(
        &self,
        x: &[f64; N_STATES],
        speed: f64,
        moment: f64,
        feedforward: Option<[f64; 2]>,
        road_hints: &mut [usize; 2],
    ) -> Eval {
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
            |road, x, wheel| road_ahead_near(road, x, &mut road_hints[wheel]),
            (front, rear),
            speed,
            &self.external,
        );
        let (l1, l2) = (p.cg_to_front_axle, p.cg_to_rear_axle);
        let relative_velocity = [
            mech[RATE] + l1 * mech[RATE + 1] - mech[RATE + 2],
            mech[RATE] - l2 * mech[RATE + 1] - mech[RATE + 3],
        ];
        let demand = match (self.mode, self.controller.as_ref()) {
            (DamperMode::Passive, _) | (_, None) => [0.0; 2],
            (_, Some(c)) => {
                let xr = self.car.relative_state(&mech, &road);
                let fb = -(c.gain() * xr);
                // Nothing ahead to preview (road inputs): the LQR feedback alone.
                let ff = match feedforward {
                    Some(ff) => ff,
                    None if self.profile.previews() => c.feedforward_at(&self.road, front, speed),
                    None => [0.0; 2],
                };
                [fb[0] + ff[0], fb[1] + ff[1]]
            }
        };
        let saturated = damper::saturate(demand, self.control.actuator_force_limit);
        let u = match self.mode {
            DamperMode::Passive => [0.0; 2],
            DamperMode::SelfTuning => saturated,
            DamperMode::SemiActive => damper::semi_active(
                saturated,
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
            demand,
            road,
            relative_velocity,
            weighted,
        }
    }

    /// Writes every calculated output (and derivative local) for state `x`, `elapsed` seconds
    /// after the start, into `out`, indexed by Real slot.
    fn outputs(
        &mut self,
        x: &[f64; N_STATES],
        elapsed: f64,
        speed: f64,
        moment: f64,
        out: &mut [f64; N_REALS],
    ) {
        // From the segments the stepper last found the wheels on: a host reading outputs
        // after every step would otherwise search the road table twice per read.
        let mut hints = self.road_hints;
        let e = self.evaluate_given(x, speed, moment, None, &mut hints);
        self.road_hints = hints;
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

/// The linear law of an exact step in `mode` and its actuator limit (N): passive, or the LQR
/// feedback of `controller` (the semi-active projection on top; the stepper finds its region
/// pair at the step start). None where a controlled mode has no controller.
fn linear_law<'a>(
    mode: DamperMode,
    controller: Option<&'a PreviewController>,
    control: &ControlParams,
) -> Option<(LinearLaw<'a>, f64)> {
    let limit = control.actuator_force_limit;
    match (mode, controller) {
        (DamperMode::Passive, _) => Some((LinearLaw::Passive, f64::INFINITY)),
        (DamperMode::SelfTuning, Some(c)) => {
            Some((LinearLaw::Feedback(exact_controller(c)), limit))
        }
        (DamperMode::SemiActive, Some(c)) => {
            let damping = [control.damping_min, control.damping_max];
            let regions = [stepper::Region::Demand; 2];
            Some((
                LinearLaw::SemiActive(exact_controller(c), damping, regions),
                limit,
            ))
        }
        _ => None,
    }
}

/// The preview LQR's maps an exact step needs.
fn exact_controller(c: &PreviewController) -> stepper::Controller<'_> {
    stepper::Controller {
        gain: c.gain(),
        closed_loop: c.closed_loop(),
        costate_force: c.costate_maps().0,
    }
}

/// The road heights (m) and rates (m/s) under the wheels at `wheels` (m, [front, rear]) at
/// `speed` (m/s), found from the segments `hints` they were last on (updated).
fn road_under(road: &Road, hints: &mut [usize; 2], wheels: [f64; 2], speed: f64) -> RoadInput {
    let mut under = RoadInput::default();
    for (i, p) in wheels.into_iter().enumerate() {
        let (y, slope) = road_ahead_near(road, p, &mut hints[i]);
        under.height[i] = y;
        under.rate[i] = speed * slope;
    }
    under
}

/// [`road_ahead`] from the segment `hint` on, which it updates.
fn road_ahead_near(road: &Road, x: f64, hint: &mut usize) -> (f64, f64) {
    match road.segment_index_near(x + SEGMENT_LOOKAHEAD, *hint) {
        Some(k) => {
            *hint = k;
            let (d, h, s) = (road.distances(), road.heights(), road.slopes());
            match (d.get(k), h.get(k), s.get(k)) {
                (Some(&dk), Some(&hk), Some(&sk)) => (hk + sk * (x - dk), sk),
                _ => road.height_and_slope(x),
            }
        }
        None => road.height_and_slope(x),
    }
}

/// `distance` + `travel` (m) with the rounding of the sums so far, `carry`, added back and the
/// new one kept there (Knuth's TwoSum, exact): the distance is the sum of thousands of small
/// steps, and rounding each in turn drifted it by 1e-13 of itself per second at 0.1 ms steps
/// (the same at every step, so it added up), moving the road under the wheels by that much
/// and the run away from one with other steps by 1e-12 of a peak.
fn add_travel(distance: f64, travel: f64, carry: &mut f64) -> f64 {
    let increment = travel + *carry;
    let sum = distance + increment;
    let back = sum - distance;
    *carry = (distance - (sum - back)) + (increment - back);
    sum
}

/// The mechanical and Wk states of `x`, as the exact step takes them (borrowed, not copied).
fn mech_and_wk(x: &[f64; N_STATES]) -> (&[f64; 8], &[f64; WK_STATES]) {
    // Both chunks lie inside the 20 states: the compiler drops the unreachable branches.
    let (mech, rest) = x.split_first_chunk::<8>().unwrap_or_else(|| unreachable!());
    let wk = rest[COMFORT - 8..]
        .first_chunk::<WK_STATES>()
        .unwrap_or_else(|| unreachable!());
    (mech, wk)
}

/// The full state after an exact step from `x` that travelled `travel` m.
fn exact_result(x: &[f64; N_STATES], e: &stepper::ExactStep, travel: f64) -> [f64; N_STATES] {
    let mut out = *x;
    out[..8].copy_from_slice(&e.mech);
    out[COMFORT..COMFORT + WK_STATES].copy_from_slice(&e.wk);
    out[DISTANCE] = x[DISTANCE] + travel;
    out[ENERGY] = x[ENERGY] + e.energy;
    out[WEIGHTED_ENERGY] = x[WEIGHTED_ENERGY] + e.weighted_energy;
    out[WEIGHTED_DOSE] = x[WEIGHTED_DOSE] + e.weighted_dose;
    out
}

/// A stretch of a step: its length h (s), the speed (m/s), and the pitch moment M (N·m) and
/// its rate Ṁ (N·m/s) at its start.
#[derive(Debug, Clone, Copy)]
struct Span {
    h: f64,
    speed: f64,
    moment: [f64; 2],
}

impl Span {
    /// The span's first and second halves.
    fn halves(self) -> (Span, Span) {
        let h = 0.5 * self.h;
        let [m, dm] = self.moment;
        let first = Span { h, ..self };
        let second = Span {
            h,
            moment: [m + dm * h, dm],
            ..self
        };
        (first, second)
    }
}

/// Longest stretch of an RK4 fallback step taken by one Euler step: the substep across a kink
/// (1 nm of travel) is far shorter at any speed above 1 m/s.
const KINK_SPAN: f64 = 1e-9;

/// Most kinks an RK4 fallback step stops at: a 50 ms step over the paper bump meets 555.
const MAX_KINKS: usize = 1024;

/// How often a passive step with more breakpoints than the stepper takes at once is halved.
const MAX_HALVINGS: u32 = 16;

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
    road_ahead_near(road, x, &mut 0)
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

/// The Real variable stored at `slot`, if any, for messages and tools (the FMI value paths
/// get their `&Variable` from the instance's index); by table, since a host-like tool writes
/// an input before every step.
fn real_variable(slot: usize) -> Option<&'static Variable> {
    VARIABLES.get(usize::from(*REAL_AT_SLOT.get(slot)?))
}

/// Per Real slot, the position in VARIABLES of the first Real variable stored there
/// (u16::MAX: none), built at compile time.
static REAL_AT_SLOT: [u16; N_REALS] = {
    let mut table = [u16::MAX; N_REALS];
    let mut i = 0;
    while i < VARIABLES.len() {
        let v = &VARIABLES[i];
        if matches!(v.kind, Kind::Real) && v.slot < N_REALS && table[v.slot] == u16::MAX {
            table[v.slot] = i as u16;
        }
        i += 1;
    }
    table
};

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
    /// What rounding the travelled distance has dropped so far (m), added back at the next
    /// step (see [`add_travel`]).
    distance_carry: f64,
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
    /// The road table and controller design of earlier runs, kept across fmi2Reset.
    reused: Reused,
}

impl HalfCarModel {
    /// A model at its start values with the exact stepper `exact` (new, or the one of the
    /// model it replaces, recycled).
    fn with_stepper(resources: Option<PathBuf>, exact: ExactStepper) -> Self {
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
            distance_carry: 0.0,
            initialized: false,
            plant: Plant::new(vehicle, control, mode, exact),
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
            reused: Reused::default(),
        }
    }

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
        let controller = self
            .reused
            .controller(&car.relative_model(), &control.weights)
            .map_err(|e| format!("cannot synthesise the self-tuning controller: {e}"))?;
        let limit = self
            .reused
            .step_limit(&self.reals, controller.closed_loop())?;
        let message = format!("synthesised LQR, K = {}", format_gain(controller.gain()));
        let exact = std::mem::replace(&mut self.plant.exact, ExactStepper::unallocated());
        let mut plant = Plant::new(vehicle, control, mode, exact.recycled());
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

    /// Whether exact steps may use the AVX2/FMA kernel (tests compare it with the SSE2 one).
    pub fn set_fma(&mut self, on: bool) {
        self.plant.exact.set_fma(on);
    }

    /// Exact Co-Simulation steps taken so far (the rest went through the RK4 substeps).
    pub fn exact_steps(&self) -> u64 {
        self.plant.exact.taken()
    }

    /// Semi-active switches located inside exact steps so far (a statistic for tests).
    pub fn switches_located(&self) -> u64 {
        self.plant.exact.located()
    }

    /// Exact discretisations built so far (a statistic for tests and tools).
    pub fn discretisations_built(&self) -> u64 {
        self.plant.exact.built()
    }

    /// The current state-feedback gain K, once initialised.
    pub fn controller_gain(&self) -> Option<SMatrix<f64, 2, 8>> {
        self.plant.controller.as_ref().map(|c| *c.gain())
    }

    fn load_road(&mut self) -> Result<Road, String> {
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
        let road = self.reused.road(&text, &path.display().to_string());
        road.map_err(|e| format!("road_table '{name}': {e}"))
    }

    fn state(&self) -> [f64; N_STATES] {
        // A plain gather: `STATE_SLOTS.map` compiled to a 140-instruction fallible map.
        let mut x = [0.0; N_STATES];
        for (xi, &s) in x.iter_mut().zip(&STATE_SLOTS) {
            *xi = self.reals.get(s).copied().unwrap_or(f64::NAN);
        }
        x
    }

    fn refresh_outputs(&mut self) {
        if !self.outputs_valid {
            let x = self.state();
            let [v, m] = self.inputs;
            let elapsed = self.time - self.start_time;
            // Only this position is evaluated: no block sums unless its windows need them, and
            // those of a ramp's last step serve (followed to v) without a rebuild.
            let front = self.plant.control.start_position + x[DISTANCE];
            self.plant.ensure_preview_between((v, v), (front, front));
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
        Self::with_stepper(resources, ExactStepper::default())
    }

    fn reset(&mut self, resources: Option<PathBuf>) {
        let reused = std::mem::take(&mut self.reused);
        let exact = std::mem::replace(&mut self.plant.exact, ExactStepper::unallocated());
        *self = Self::with_stepper(resources, exact.recycled());
        self.reused = reused;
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
        self.plant.external = self.external.at(0.0);
        // A ramp on level road: the exact step of a car standing on it, moved on by the ramp.
        let level_ramp = dv != 0.0 && self.plant.ramp_is_level(&x0, h, [v0, v_end]);
        let exact = if dv == 0.0 || level_ramp {
            let speed = if level_ramp { 0.0 } else { v0 };
            self.plant.exact_step(&x0, h, speed, [m0, dm], 0.0)
        } else {
            None
        };
        let mut x = match exact {
            Some(mut x) if level_ramp => {
                x[DISTANCE] = x0[DISTANCE] + 0.5 * (v0 + v_end) * h;
                x
            }
            Some(x) => x,
            None => {
                // At constant speed the substeps stop at the wheels' kinks (RK4 straddling one
                // errs by ≈ 1e-4 of the peak there, whatever the step size).
                // The instance's buffer: 24 kB zeroed on the stack at every such step cost
                // more than the step's arithmetic.
                let mut cuts = std::mem::take(&mut self.plant.kinks);
                let n = if dv == 0.0 {
                    self.plant.kink_cuts(&x0, h, v0, &mut cuts)
                } else {
                    0
                };
                let mut system = StepSystem {
                    plant: &mut self.plant,
                    t0,
                    inputs: [v0, m0],
                    rates: [dv, dm],
                    road: self.external,
                    feedforward: StageFeedforward::default(),
                    last: None,
                };
                let mut x = x0;
                let mut from = 0.0;
                let mut failed = None;
                for &cut in cuts[..n].iter().chain(&[h]) {
                    let span = cut - from;
                    if span > KINK_SPAN {
                        match solver::integrate(&mut system, t0 + from, &x, span, max_step) {
                            Ok(next) => x = next,
                            Err(e) => {
                                failed = Some(e);
                                break;
                            }
                        }
                    } else if span > 0.0 {
                        // The 1 nm across a kink (0.1 ns at 40 km/h): one Euler step, whose
                        // error ½·|ẍ|·span² (≈ 1e-19 of a state) is below rounding.
                        let rate = solver::System::rate(&mut system, t0 + from, &x);
                        for (xi, r) in x.iter_mut().zip(rate) {
                            *xi += span * r;
                        }
                    }
                    from = from.max(cut);
                }
                // Back before any error returns: the next fallback step needs it.
                self.plant.kinks = cuts;
                if let Some(e) = failed {
                    return Err(e);
                }
                if dv == 0.0 {
                    // The distance of a constant speed, as an exact step would end it (the
                    // substeps' sum differs in its last bits): the preview costate carried
                    // across this step belongs to exactly this position.
                    x[DISTANCE] = x0[DISTANCE] + v0 * h;
                }
                x
            }
        };
        // The speed is linear over the step: it travelled (v0 + v1)/2·h, whatever the stepper.
        let distance = add_travel(
            x0[DISTANCE],
            0.5 * (v0 + v_end) * h,
            &mut self.distance_carry,
        );
        let start = self.plant.control.start_position;
        if let Some(c) = &mut self.plant.costate
            && c.front == start + x[DISTANCE]
        {
            // The costate the stepper carries belongs to where the step ends.
            c.front = start + distance;
        }
        x[DISTANCE] = distance;
        let finite = stepper::flush_negligible(&mut x, &NOMINALS);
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
            .check_physical(&x, finite)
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
#[path = "car_model_tests.rs"]
mod tests;
