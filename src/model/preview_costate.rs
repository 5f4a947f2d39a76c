//! The preview feed-forward as a state of the exact step (DESIGN §3.3, §7).
//!
//! With the front wheel at p, channel ch (0 front, 1 rear) previews the window
//! (p − offset_ch, p + Lp] of width W_ch, and its feed-forward is
//! u_ch = V·M_a·Σ_j e^{A_clᵀτ_j}·(−c_j·P·E_ch) + s_far·Kint_ch(W_ch) − s_ch·Kint_ch(0), summed
//! over the slope changes c_j inside the window, τ_j = (d_j − p + offset_ch)/V their preview
//! time, s_far and s_ch the slopes at the window's far end and at the wheel. At constant speed
//! every τ_j falls at rate 1, so the costate g = V·Σ_ch Σ_j e^{A_clᵀτ_j}·(−c_j·P·E_ch) obeys
//! ġ = −A_clᵀ·g and u_ff = M_a·g + (the window-end terms, constant between breakpoints):
//! linear, like the car. g jumps only where a breakpoint enters a window (at p + Lp) or
//! leaves it (at a wheel), by the vectors of [`CostateEnds`]; between those moments an exact
//! step carries it in closed form, so a step with the paper bump inside the window needs no
//! RK4. Membership follows the road's rule for the wheels, [`LOOKAHEAD`] ahead of a line: a
//! breakpoint d belongs to the window while p − offset_ch + LOOKAHEAD < d ≤ p + Lp + LOOKAHEAD.

use super::preview::{MIN_PREVIEW_SPEED, PreviewController};
use super::road::Road;
use nalgebra::{SMatrix, SVector};

type M8 = SMatrix<f64, 8, 8>;

/// How far ahead of a wheel or window end (m) a breakpoint counts as reached: the road
/// lookup's 1 nm (see `car_model::SEGMENT_LOOKAHEAD`), so that g jumps where the road rate does.
pub const LOOKAHEAD: f64 = 1e-9;

/// The costate's jumps and window-end forces for one speed, preview distance and wheelbase.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CostateEnds {
    /// Speed (m/s), preview distance (m) and wheelbase (m) these were made for.
    pub key: (f64, f64, f64),
    /// Offsets of the channels' wheels behind the front one, m.
    pub offset: [f64; 2],
    /// Window widths W_ch, m (a channel with W ≤ 0 previews nothing).
    pub window: [f64; 2],
    /// V·e^{A_clᵀ(W_ch + LOOKAHEAD)/V}·P·E_ch: g falls by c times this when a slope change c
    /// enters window ch.
    pub enter: [SVector<f64, 8>; 2],
    /// V·e^{A_clᵀ·LOOKAHEAD/V}·P·E_ch: g rises by c times this when it leaves at wheel ch.
    pub leave: [SVector<f64, 8>; 2],
    /// Kint_ch(W_ch) and Kint_ch(0) (N per unit slope, [front, rear] force).
    pub kint_end: [[f64; 2]; 2],
    pub kint_start: [[f64; 2]; 2],
}

impl CostateEnds {
    /// The ends for speed V (m/s); None where the preview is off (V ≤ MIN_PREVIEW_SPEED or
    /// not finite, or bad geometry).
    pub fn new(c: &PreviewController, speed: f64, preview: f64, wheelbase: f64) -> Option<Self> {
        let usable = speed.is_finite()
            && speed > MIN_PREVIEW_SPEED
            && preview.is_finite()
            && wheelbase.is_finite()
            && wheelbase >= 0.0;
        if !usable {
            return None;
        }
        let (force, pe, decay) = c.costate_maps();
        let a_t = c.closed_loop().transpose();
        let lp = preview.max(0.0);
        let window = [lp, lp + wheelbase];
        // Past the decay time the kernel is below 1e-17 of its start: clamping keeps exp()
        // away from huge arguments at a crawl.
        let propagator = |tau: f64| (a_t * tau.min(decay)).exp();
        let leave_map = propagator(LOOKAHEAD / speed) * pe * speed;
        let mut ends = Self {
            key: (speed, preview, wheelbase),
            offset: [0.0, wheelbase],
            window,
            enter: [SVector::zeros(); 2],
            leave: [SVector::zeros(); 2],
            kint_end: [[0.0; 2]; 2],
            kint_start: [[0.0; 2]; 2],
        };
        for (ch, &w) in window.iter().enumerate() {
            if w <= 0.0 {
                continue;
            }
            let enter = propagator((w + LOOKAHEAD) / speed) * pe.column(ch) * speed;
            let end = force * propagator(w / speed) * pe.column(ch) * speed;
            let start = force * pe.column(ch) * speed;
            ends.enter[ch] = enter;
            ends.leave[ch] = leave_map.column(ch).into();
            ends.kint_end[ch] = [end[0], end[1]];
            ends.kint_start[ch] = [start[0], start[1]];
        }
        Some(ends)
    }

    /// The window-end part of u_ff (N, [front, rear]) with the front wheel at `front` (m):
    /// the slopes just ahead of the far end and of each wheel, as the road lookup sees them.
    /// `hints` are the segments [far end, front, rear] were last found on (updated).
    pub fn end_terms(&self, road: &Road, front: f64, hints: &mut [usize; 3]) -> [f64; 2] {
        let slope = |x: f64, hint: &mut usize| match road.segment_index_near(x + LOOKAHEAD, *hint) {
            Some(k) => {
                *hint = k;
                road.slopes().get(k).copied().unwrap_or(0.0)
            }
            None => road.height_and_slope(x + LOOKAHEAD).1,
        };
        let [far_hint, front_hint, rear_hint] = hints;
        let far = slope(front + self.window[0], far_hint);
        let near = [
            slope(front - self.offset[0], front_hint),
            slope(front - self.offset[1], rear_hint),
        ];
        let mut u = [0.0; 2];
        for (ch, slope) in near.into_iter().enumerate() {
            if self.window[ch] <= 0.0 {
                continue;
            }
            for (i, ui) in u.iter_mut().enumerate() {
                *ui += far * self.kint_end[ch][i] - slope * self.kint_start[ch][i];
            }
        }
        u
    }

    /// e^{−A_clᵀτ}·g: the costate `tau` s on with no crossing, by Taylor series on pieces of at
    /// most 1 ms (|A_cl|·1 ms stays below a few), each summed to rounding.
    pub fn propagate_series(
        c: &PreviewController,
        g: &SVector<f64, 8>,
        tau: f64,
    ) -> SVector<f64, 8> {
        let minus_a_t = -c.closed_loop().transpose();
        let columns: [[f64; 8]; 8] = minus_a_t.into();
        let g = (*g).into();
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the running CPU has just reported AVX2.
            return unsafe { series_avx2(&columns, g, tau) }.into();
        }
        series(&columns, g, tau).into()
    }

    /// g from its definition with the front wheel at `front` (m), for a step that has no
    /// carried costate (the first one with a breakpoint in a window, after a change of speed):
    /// per channel, Σ_j e^{A_clᵀτ_j}·w_j by a Horner chain from the farthest breakpoint, one
    /// 8×8 exponential per distinct spacing (a uniform table needs one), exact to rounding.
    pub fn costate_at(&self, c: &PreviewController, road: &Road, front: f64) -> [f64; 8] {
        let (speed, _, _) = self.key;
        let (_, pe, decay) = c.costate_maps();
        let a_t = c.closed_loop().transpose();
        let d = road.distances();
        let change = road.slope_changes();
        let far = front + self.window[0] + LOOKAHEAD;
        let mut g = SVector::<f64, 8>::zeros();
        for ch in 0..2 {
            if self.window[ch] <= 0.0 {
                continue;
            }
            let lo = front - self.offset[ch];
            let first = d.partition_point(|&x| x <= lo + LOOKAHEAD);
            let last = d.partition_point(|&x| x <= far);
            let w = -pe.column(ch) * speed;
            // (spacing in m, e^{A_clᵀ·spacing/V}) of the last link.
            let mut link: Option<(f64, M8)> = None;
            let mut acc = SVector::<f64, 8>::zeros();
            let mut above: Option<f64> = None;
            for j in (first..last.max(first)).rev() {
                if change[j] == 0.0 {
                    continue;
                }
                if let Some(up) = above {
                    let gap = up - d[j];
                    let reuse = link.is_some_and(|(s, _)| (s - gap).abs() <= 1e-12 * gap);
                    if !reuse {
                        link = Some((gap, (a_t * (gap / speed).min(decay)).exp()));
                    }
                    acc = link.as_ref().map_or(acc, |(_, e)| e * acc);
                }
                acc += w * change[j];
                above = Some(d[j]);
            }
            if let Some(nearest) = above {
                g += (a_t * ((nearest - lo) / speed).min(decay)).exp() * acc;
            }
        }
        g.into()
    }
}

/// [`CostateEnds::propagate_series`] compiled for AVX2 (4-wide, no fused multiply-add: the
/// same roundings).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn series_avx2(columns: &[[f64; 8]; 8], g: [f64; 8], tau: f64) -> [f64; 8] {
    series(columns, g, tau)
}

/// e^{M·τ}·g by Taylor series on pieces of at most 1 ms, M given by its `columns`, each term
/// summed until it is below 1e-17 of g (in the largest entries). The product runs as nalgebra's
/// matrix-vector product does (column by column, a multiply then an add), so the result is
/// the same to the last bit; 8-wide loops over plain arrays, a quarter of its instructions.
#[inline(always)]
fn series(columns: &[[f64; 8]; 8], g: [f64; 8], tau: f64) -> [f64; 8] {
    let largest = |x: &[f64; 8]| x.iter().fold(0.0, |m: f64, v| m.max(v.abs()));
    let parts = super::solver::substeps(tau.max(0.0), 1e-3);
    let dt = tau.max(0.0) / parts as f64;
    let mut g = g;
    for _ in 0..parts {
        let mut term = g;
        for n in 1..60 {
            let scale = dt / n as f64;
            let mut product = columns[0].map(|a| a * term[0]);
            for (column, &t) in columns.iter().zip(&term).skip(1) {
                for (p, a) in product.iter_mut().zip(column) {
                    *p += a * t;
                }
            }
            for ((t, p), gi) in term.iter_mut().zip(product).zip(g.iter_mut()) {
                *t = p * scale;
                *gi += *t;
            }
            if largest(&term) <= 1e-17 * largest(&g) {
                break;
            }
        }
    }
    g
}

/// Flows e^{−A_clᵀτ} kept for the lengths τ that recur between crossings (the paper bump's
/// 1 mm segments pass a line every 90 µs at 40 km/h), so that carrying g across one costs an
/// 8×8 product instead of a Taylor series; derived data, dropped with the controller.
#[derive(Debug, Clone, Default)]
pub struct CostateFlows {
    /// (τ in s, e^{−A_clᵀτ}); τ = 0 marks an empty entry.
    flows: [(f64, M8); FLOWS],
    /// The entry the next new length replaces (oldest first).
    next: usize,
    /// The last length no flow served: a second one within reach gets a flow.
    wanted: f64,
}

/// Flows kept at once: the three lines' crossings interleave into a few recurring gaps.
const FLOWS: usize = 4;

/// How far (relative) a length may be from a kept flow's and still use it, corrected to first
/// order: τ comes from differences of distances and differs in its last bits from step to step
/// (1e-13 of 90 µs), and for |τ − τ0| ≤ 1e-9·τ0 ≤ 1e-12 s the neglected ½‖A_cl·(τ − τ0)‖² is
/// below 1e-17 (‖A_cl‖ ≲ 5000 1/s, a tire's stiffness over an unsprung mass).
const FLOW_REACH: f64 = 1e-9;

impl CostateFlows {
    /// Forgets the flows (the controller changed).
    pub fn clear(&mut self) {
        *self = Self::default();
    }

    /// e^{−A_clᵀτ}·g as [`CostateEnds::propagate_series`] computes it, by a kept flow where `tau`
    /// recurs.
    pub fn propagate(
        &mut self,
        c: &PreviewController,
        g: &SVector<f64, 8>,
        tau: f64,
    ) -> SVector<f64, 8> {
        let near = |t: f64| t > 0.0 && (tau - t).abs() <= FLOW_REACH * t;
        if let Some((t, flow)) = self.flows.iter().find(|(t, _)| near(*t)) {
            let moved = flow * g;
            // e^{−A_clᵀ(τ − τ0)} ≈ I − A_clᵀ·(τ − τ0): exact to rounding this close.
            return moved - c.closed_loop().tr_mul(&moved) * (tau - t);
        }
        if !near(self.wanted) {
            self.wanted = tau;
            return CostateEnds::propagate_series(c, g, tau);
        }
        let flow = M8::from_fn(|i, j| {
            let unit = SVector::<f64, 8>::from_fn(|k, _| if k == j { 1.0 } else { 0.0 });
            CostateEnds::propagate_series(c, &unit, tau)[i]
        });
        self.flows[self.next] = (tau, flow);
        self.next = (self.next + 1) % FLOWS;
        self.wanted = f64::NAN;
        flow * g
    }
}

/// The costate carried from one exact step to the next: g (see the module) with the front
/// wheel at `front` (m) and speed `speed` (m/s), where the last step ended. A step that starts
/// elsewhere, or at another speed, rebuilds g by [`CostateEnds::costate_at`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Costate {
    /// Front-wheel road distance, m.
    pub front: f64,
    /// Speed, m/s.
    pub speed: f64,
    /// g, N·s per unit of M_a's rows (u_ff = M_a·g + window-end terms).
    pub g: [f64; 8],
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The series as nalgebra's products compute it (the code the plain-array loops replaced).
    fn nalgebra_series(m: &M8, g: &SVector<f64, 8>, tau: f64) -> SVector<f64, 8> {
        let parts = crate::model::solver::substeps(tau.max(0.0), 1e-3);
        let dt = tau.max(0.0) / parts as f64;
        let mut g = *g;
        for _ in 0..parts {
            let mut term = g;
            for n in 1..60 {
                term = m * term * (dt / n as f64);
                g += term;
                if term.amax() <= 1e-17 * g.amax() {
                    break;
                }
            }
        }
        g
    }

    #[test]
    fn the_costate_series_is_nalgebras_to_the_last_bit_and_the_exponential_to_rounding() {
        let m = M8::from_fn(|i, j| {
            let coupling = ((i * 7 + j * 3) % 11) as f64 * 10.0 - 50.0;
            if i == j { coupling - 200.0 } else { coupling }
        });
        let g = SVector::<f64, 8>::from_fn(|i, _| (i as f64 - 3.5) * 0.25);
        let columns: [[f64; 8]; 8] = m.into();
        for tau in [0.0, 1e-5, 9e-5, 1e-3, 2.5e-3] {
            let expected: [f64; 8] = nalgebra_series(&m, &g, tau).into();
            assert_eq!(series(&columns, g.into(), tau), expected, "tau = {tau}");
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the running CPU has just reported AVX2.
                let fast = unsafe { series_avx2(&columns, g.into(), tau) };
                assert_eq!(fast, expected, "tau = {tau} (AVX2)");
            }
            // ‖M·τ‖ ≤ 1 on each 1 ms piece: nalgebra's Padé exponential is exact to about
            // 1e-15 of the result, the series to its 1e-17 cut-off plus roundings.
            let exact = (m * tau).exp() * g;
            let scale = exact.amax();
            for (x, e) in expected.iter().zip(exact.iter()) {
                assert!((x - e).abs() <= 1e-13 * scale, "tau = {tau}: {x} vs {e}");
            }
        }
    }
}
