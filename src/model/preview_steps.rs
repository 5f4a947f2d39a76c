//! Exact steps of the preview LQR while a road breakpoint lies in a preview window (the paper
//! bump for 0.4 s at 40 km/h, a random road always): the feed-forward is carried as the
//! preview costate g of [`crate::model::preview_costate`], a state of the exact step, and
//! the step is split where a breakpoint meets a wheel (the road rate and g jump) or the
//! windows' far end (g jumps). A step refused as exact (saturation, a semi-active switch that
//! cannot be decided) goes to RK4, and g is still carried across it on its own (it does not
//! depend on the car), so the next step starts exact again.

use super::{
    COMFORT, DISTANCE, MAX_HALVINGS, N_STATES, Plant, SEGMENT_LOOKAHEAD, Span, exact_result,
    linear_law, mech_and_wk, road_ahead_near, road_under,
};
use crate::model::comfort::WK_STATES;
use crate::model::damper::DamperMode;
use crate::model::preview_costate::{Costate, CostateEnds, LOOKAHEAD};
use crate::model::stepper;
use crate::model::stepper::all_zero;
use nalgebra::SVector;

/// Most breakpoint crossings (all lines together) one stretch collects: each may start a
/// piece. A stretch with more is halved.
const MAX_EVENTS: usize = stepper::MAX_PIECES - 1;

/// The crossings of one stretch: when (s after its start), the slope change and the line
/// (0 front wheel, 1 rear wheel, 2 the windows' far end). Compact: it is zeroed per step.
struct Events {
    time: [f64; MAX_EVENTS],
    change: [f64; MAX_EVENTS],
    line: [u8; MAX_EVENTS],
    n: usize,
}

impl Events {
    /// The costate's jump at crossing `k` (see [`CostateEnds`]).
    fn jump(&self, k: usize, ends: &CostateEnds) -> SVector<f64, 8> {
        let c = self.change[k];
        match self.line[k] {
            line @ (0 | 1) => ends.leave[line as usize] * c,
            _ => -(ends.enter[0] + ends.enter[1]) * c,
        }
    }
}

impl Plant {
    /// The exact step of `span` from `x` with a breakpoint inside the windows (or entering
    /// them), starting from the costate `carried` if it belongs to this position and speed.
    /// Some(state) when exact; None for RK4, with `self.costate` set for the step's end.
    pub(super) fn preview_across_breakpoints(
        &mut self,
        x: &[f64; N_STATES],
        span: Span,
        carried: Option<Costate>,
    ) -> Option<[f64; N_STATES]> {
        if self.semi_active_at_rest(x, span) {
            // v = 0 at both corners: the semi-active damper exerts no force whatever the
            // preview demands (damper::semi_active), so on a level stretch without pitch
            // moment the car stays exactly at rest, as RK4 would keep it. g moves nothing
            // meanwhile and is not carried: the first step that moves builds it where it
            // starts (one `costate_at`), where carrying it would propagate it across every
            // window breakpoint of every resting step (6,000 instructions a step on the bump).
            let mut next = *x;
            next[DISTANCE] = x[DISTANCE] + span.speed * span.h;
            self.costate = None;
            return Some(next);
        }
        let ends = self.ensure_costate_ends(span.speed)?;
        let front = self.control.start_position + x[DISTANCE];
        let g0 = if !self.window_holds_breakpoint(front, &ends) {
            [0.0; 8]
        } else {
            match carried {
                Some(c) if c.front == front && c.speed == span.speed => c.g,
                _ => ends.costate_at(self.controller.as_ref()?, &self.road, front),
            }
        };
        if let Some((next, g)) = self.preview_span(x, span, g0, &ends, 0) {
            self.costate = Some(Costate {
                front: self.control.start_position + next[DISTANCE],
                speed: span.speed,
                g,
            });
            return Some(next);
        }
        // RK4 takes the step; g follows the road on its own to where it ends (do_step ends
        // a constant-speed step at exactly x + V·h).
        let end = x[DISTANCE] + span.speed * span.h;
        let g = self.costate_through(x[DISTANCE], span.h, span.speed, g0, &ends, 0)?;
        self.costate = Some(Costate {
            front: self.control.start_position + end,
            speed: span.speed,
            g,
        });
        None
    }

    /// Whether a semi-active car at `x` is at rest (mechanical and Wk states all 0) with a
    /// level road under both wheels (height and slope 0, no slope change met) and no pitch
    /// moment over `span`.
    fn semi_active_at_rest(&mut self, x: &[f64; N_STATES], span: Span) -> bool {
        if self.mode != DamperMode::SemiActive
            || span.moment != [0.0; 2]
            || !all_zero(&x[..8])
            || !all_zero(&x[COMFORT..COMFORT + WK_STATES])
        {
            return false;
        }
        let front = self.control.start_position + x[DISTANCE];
        let wheels = [front, front - self.car.params.wheelbase()];
        let travel = span.speed * span.h;
        let road = road_under(&self.road, &mut self.road_hints, wheels, span.speed);
        all_zero(&road.height)
            && all_zero(&road.rate)
            && wheels
                .iter()
                .all(|&p| !self.crosses_breakpoint(p, p + travel))
    }

    /// The costate's jumps and window-end forces at `speed` (m/s), made once per speed.
    fn ensure_costate_ends(&mut self, speed: f64) -> Option<CostateEnds> {
        let key = (
            speed,
            self.control.preview_distance,
            self.car.params.wheelbase(),
        );
        if let Some(ends) = self.costate_ends.filter(|e| e.key == key) {
            return Some(ends);
        }
        let ends = CostateEnds::new(self.controller.as_ref()?, key.0, key.1, key.2)?;
        self.costate_ends = Some(ends);
        Some(ends)
    }

    /// Whether a window of the front wheel at `front` (m) holds a slope change, by the
    /// membership rule of [`crate::model::preview_costate`].
    fn window_holds_breakpoint(&self, front: f64, ends: &CostateEnds) -> bool {
        let d = self.road.distances();
        let lo = front - ends.offset[1].max(0.0) + LOOKAHEAD;
        let hi = front + ends.window[0] + LOOKAHEAD;
        let j0 = d.partition_point(|&b| b <= lo);
        let j1 = d.partition_point(|&b| b <= hi).max(j0);
        self.road.slope_changes()[j0..j1].iter().any(|&c| c != 0.0)
    }

    /// [`Plant::preview_across_breakpoints`]'s exact part over `span` from `x` and costate
    /// `g`: one call of the stepper, or its two halves (too many crossings), at most
    /// [`MAX_HALVINGS`] deep. The state and costate at the end, or None (refused).
    fn preview_span(
        &mut self,
        x: &[f64; N_STATES],
        span: Span,
        g: [f64; 8],
        ends: &CostateEnds,
        depth: u32,
    ) -> Option<([f64; N_STATES], [f64; 8])> {
        let mut events = self.events_in(x[DISTANCE], span.h, span.speed, ends);
        if let Some(events) = events.as_mut() {
            return self.preview_chunk(x, span, g, ends, events);
        }
        if depth >= MAX_HALVINGS {
            return None;
        }
        let (first, second) = span.halves();
        let (mid, g) = self.preview_span(x, first, g, ends, depth + 1)?;
        self.preview_span(&mid, second, g, ends, depth + 1)
    }

    /// The crossings of the lines (front wheel, rear wheel, windows' far end) from the front
    /// wheel at `start_position + distance` over `h` s at `speed`, sorted by time; None when
    /// more than [`MAX_EVENTS`]. A breakpoint d is crossed by a line going from a to b when
    /// a + LOOKAHEAD < d ≤ b + LOOKAHEAD, b computed as the next step computes its a.
    fn events_in(&self, distance: f64, h: f64, speed: f64, ends: &CostateEnds) -> Option<Events> {
        let mut ev = Events {
            time: [0.0; MAX_EVENTS],
            change: [0.0; MAX_EVENTS],
            line: [0; MAX_EVENTS],
            n: 0,
        };
        let (p0, p1) = (
            self.control.start_position + distance,
            self.control.start_position + (distance + speed * h),
        );
        let d = self.road.distances();
        let changes = self.road.slope_changes();
        for (line, offset) in [-ends.offset[0], -ends.offset[1], ends.window[0]]
            .into_iter()
            .enumerate()
        {
            let (lo, hi) = (p0 + offset + LOOKAHEAD, p1 + offset + LOOKAHEAD);
            let j0 = d.partition_point(|&b| b <= lo);
            let j1 = d.partition_point(|&b| b <= hi).max(j0);
            for j in j0..j1 {
                let c = changes[j];
                if c == 0.0 {
                    continue;
                }
                let n = ev.n;
                if n == MAX_EVENTS {
                    return None;
                }
                ev.time[n] = ((d[j] - lo) / speed).clamp(0.0, h);
                ev.change[n] = c;
                ev.line[n] = line as u8;
                ev.n += 1;
            }
        }
        // Up to three ascending runs, one per line: an insertion sort of a few entries.
        for i in 1..ev.n {
            let mut k = i;
            while k > 0 && ev.time[k - 1] > ev.time[k] {
                ev.time.swap(k - 1, k);
                ev.change.swap(k - 1, k);
                ev.line.swap(k - 1, k);
                k -= 1;
            }
        }
        Some(ev)
    }

    /// The exact step of `span` from `x` and costate `g` across `events` (all of the span's
    /// crossings): the stepper's plain step where nothing is crossed, its pieces otherwise.
    fn preview_chunk(
        &mut self,
        x: &[f64; N_STATES],
        span: Span,
        mut g: [f64; 8],
        ends: &CostateEnds,
        events: &Events,
    ) -> Option<([f64; N_STATES], [f64; 8])> {
        let Span { h, speed, moment } = span;
        let travel = speed * h;
        let front = self.control.start_position + x[DISTANCE];
        let wheels = [front, front - self.car.params.wheelbase()];
        let e = if events.n == 0 {
            let road = road_under(&self.road, &mut self.road_hints, wheels, speed);
            let feedforward = ends.end_terms(&self.road, front, &mut self.window_hints);
            self.exact_on(x, span, &road, feedforward, &mut g)?
        } else {
            let (law, limit) = linear_law(self.mode, self.controller.as_ref(), &self.control)?;
            let (mech, wk) = mech_and_wk(x);
            let pieces = &mut self.pieces;
            pieces[0] = stepper::Piece::default();
            let mut n = 1;
            for k in 0..events.n {
                let t = events.time[k];
                if t > pieces[n - 1].start {
                    if n == stepper::MAX_PIECES {
                        return None;
                    }
                    pieces[n] = stepper::Piece {
                        start: t,
                        ..Default::default()
                    };
                    n += 1;
                }
                // Crossings at one moment add up; those at the start go to the first piece,
                // those at the end to an empty last one (its jump still counts).
                let jump = events.jump(k, ends);
                for (a, b) in pieces[n - 1].jump.iter_mut().zip(jump.iter()) {
                    *a += b;
                }
            }
            for k in 0..n {
                let start = pieces[k].start;
                let end = if k + 1 < n { pieces[k + 1].start } else { h };
                let middle = 0.5 * (start + end);
                for (i, p) in wheels.into_iter().enumerate() {
                    // The segment under the wheel mid-piece: at the piece's start the wheel
                    // sits on a breakpoint, where round-off would pick a side.
                    let at = p + speed * middle;
                    let (y, slope) = road_ahead_near(&self.road, at, &mut self.road_hints[i]);
                    pieces[k].road.height[i] = y - slope * speed * (middle - start);
                    pieces[k].road.rate[i] = speed * slope;
                }
                pieces[k].feedforward =
                    ends.end_terms(&self.road, front + speed * middle, &mut self.window_hints);
            }
            self.exact.pieces(
                &self.car,
                &self.wk,
                law,
                h,
                speed,
                mech,
                wk,
                &self.pieces[..n],
                moment,
                &mut g,
                limit,
            )?
        };
        Some((exact_result(x, &e, travel), g))
    }

    /// The costate alone from the front wheel at `start_position + distance` over `h` s at
    /// `speed` (a step that RK4 takes): e^{−A_clᵀτ} between the crossings, their jumps at
    /// them.
    fn costate_through(
        &mut self,
        distance: f64,
        h: f64,
        speed: f64,
        g: [f64; 8],
        ends: &CostateEnds,
        depth: u32,
    ) -> Option<[f64; 8]> {
        let Some(events) = self.events_in(distance, h, speed, ends) else {
            if depth >= MAX_HALVINGS {
                return None;
            }
            let half = 0.5 * h;
            let g = self.costate_through(distance, half, speed, g, ends, depth + 1)?;
            return self.costate_through(distance + speed * half, half, speed, g, ends, depth + 1);
        };
        let c = self.controller.as_ref()?;
        let mut g = SVector::<f64, 8>::from(g);
        let mut t = 0.0;
        for k in 0..events.n {
            g = self.costate_flows.propagate(c, &g, events.time[k] - t);
            g += events.jump(k, ends);
            t = events.time[k];
        }
        Some(self.costate_flows.propagate(c, &g, h - t).into())
    }
}

/// The wheels' road lookahead equals the costate's: g jumps where the road rate does.
const _: () = assert!(SEGMENT_LOOKAHEAD == LOOKAHEAD);
