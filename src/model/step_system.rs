//! [`StepSystem`]: the plant as the RK4 substeps of one communication step see it, with the
//! inputs interpolated linearly in time and the preview feed-forward shared by the stages that
//! fall on the same instant.

use super::{DISTANCE, Eval, Plant};
use crate::model::damper::DamperMode;
use crate::model::preview::WindowHints;
use crate::model::road_source::ExternalRoad;
use crate::model::solver;
use crate::variables::N_STATES;

/// The plant over one communication step, with the inputs interpolated linearly in time.
pub(super) struct StepSystem<'a> {
    pub(super) plant: &'a mut Plant,
    /// Start of the communication step, s.
    pub(super) t0: f64,
    /// vehicle_speed (m/s) and pitch_moment (N·m) at t0.
    pub(super) inputs: [f64; 2],
    /// Their time derivatives for this step (m/s², N·m/s).
    pub(super) rates: [f64; 2],
    /// The input road at t0 and its rates (profile `Inputs`).
    pub(super) road: ExternalRoad,
    /// The preview feed-forward at the latest stage times.
    pub(super) feedforward: StageFeedforward,
    /// The last evaluation [`solver::System::switching`] made: (t, x, dx/dt); the next
    /// substep's first stage is that same point.
    pub(super) last: Option<(f64, [f64; N_STATES], [f64; N_STATES])>,
}

/// The preview feed-forward of the substep in progress by stage time. Within a step it is a
/// function of time alone, not of the car's state: it depends on the front wheel's position
/// and the speed, and the speed is linear in t, so the position is its exact integral. RK4's
/// two midpoint stages then share one evaluation, and a substep's end serves the next
/// substep's start: two evaluations a substep instead of four. (The stages' own positions
/// differ from the exact one by O(h²·dV/dt), an error of the method's order the exact
/// position does not make.)
#[derive(Debug, Clone, Copy)]
pub(super) struct StageFeedforward {
    /// Time (s), front-wheel position (m) and speed (m/s) at the start of the substep.
    anchor: [f64; 3],
    /// (time in s, u_ff in N) of the two latest evaluations; a NaN time holds nothing.
    recent: [(f64, [f64; 2]); 2],
    /// The entry of `recent` the next evaluation replaces.
    oldest: usize,
    /// Where the preview windows' breakpoints began at the last evaluation (a search hint).
    windows: WindowHints,
}

impl Default for StageFeedforward {
    fn default() -> Self {
        Self {
            anchor: [f64::NAN; 3],
            recent: [(f64::NAN, [0.0; 2]); 2],
            oldest: 0,
            windows: [[0; 2]; 2],
        }
    }
}

impl StageFeedforward {
    /// Drops the values kept: the preview preparation changed under them.
    fn forget(&mut self) {
        *self = Self {
            anchor: self.anchor,
            windows: self.windows,
            ..Self::default()
        };
    }
}

impl StepSystem<'_> {
    fn inputs_at(&self, t: f64) -> [f64; 2] {
        let tau = t - self.t0;
        [
            self.inputs[0] + self.rates[0] * tau,
            self.inputs[1] + self.rates[1] * tau,
        ]
    }

    /// The preview feed-forward (N) at time `t` (s), when the damper law reads one, at the
    /// front wheel's exact position then and the speed `speed` (m/s) it has then.
    fn feedforward_at(&mut self, t: f64, speed: f64) -> Option<[f64; 2]> {
        let plant = &*self.plant;
        let controlled = plant.mode != DamperMode::Passive && plant.profile.previews();
        let controller = plant.controller.as_ref().filter(|_| controlled)?;
        let cache = &mut self.feedforward;
        if let Some(&(_, u)) = cache.recent.iter().find(|(at, _)| *at == t) {
            return Some(u);
        }
        let [start, front, start_speed] = cache.anchor;
        debug_assert!(start.is_finite(), "a stage before its substep began");
        let front = front + (t - start) * 0.5 * (start_speed + speed);
        let u = controller.feedforward_near(&plant.road, front, speed, &mut cache.windows);
        cache.recent[cache.oldest] = (t, u);
        cache.oldest ^= 1;
        Some(u)
    }
}

impl solver::System<N_STATES> for StepSystem<'_> {
    fn begin_substep(&mut self, t: f64, h: f64, x: &[f64; N_STATES]) {
        let front = self.plant.control.start_position + x[DISTANCE];
        // While the speed ramps, the preview is prepared for the substep's range of speeds:
        // the road's block sums (one kernel lookup per breakpoint) are built for a speed near
        // them and each evaluation carries them to its exact V(t) (see
        // `PreviewController::set_preview_between`), so they are rebuilt only every few
        // milliseconds of a ramp. They are built only while a preview window can reach a
        // slope change from the positions the front wheel takes in this substep (at most
        // h·max V ahead; V is linear in t).
        if self.rates[0] != 0.0 {
            let (v0, v1) = (self.inputs_at(t)[0], self.inputs_at(t + h)[0]);
            let reach = h * v0.max(v1);
            if self
                .plant
                .ensure_preview_between((v0, v1), (front, front + reach))
            {
                // A value from before would make the result depend on where the
                // communication steps (which start afresh) fall.
                self.feedforward.forget();
            }
        }
        self.feedforward.anchor = [t, front, self.inputs_at(t)[0]];
    }

    fn rate(&mut self, t: f64, x: &[f64; N_STATES]) -> [f64; N_STATES] {
        if let Some((at, state, dx)) = &self.last
            && *at == t
            && state == x
        {
            return *dx;
        }
        self.evaluation(t, x).dx
    }

    fn switching(&mut self, t: f64, x: &[f64; N_STATES]) -> Option<[f64; solver::SWITCHES]> {
        if self.plant.mode == DamperMode::Passive {
            return None;
        }
        let e = self.evaluation(t, x);
        self.last = Some((t, *x, e.dx));
        self.plant.law_switches(&e)
    }
}

impl StepSystem<'_> {
    /// The plant's evaluation at time `t` (s) and state `x`.
    #[inline(always)]
    fn evaluation(&mut self, t: f64, x: &[f64; N_STATES]) -> Eval {
        let [v, m] = self.inputs_at(t);
        self.plant.external = self.road.at(t - self.t0);
        let feedforward = self.feedforward_at(t, v);
        // The wheels move on by less than a road segment from stage to stage: start the
        // segment search where they were.
        let mut hints = self.plant.road_hints;
        let e = self.plant.evaluate_given(x, v, m, feedforward, &mut hints);
        self.plant.road_hints = hints;
        e
    }
}
