//! The road preview of the self-tuning damper (DESIGN §3.3): the feed-forward evaluated in
//! closed form per road segment from a tabulated antiderivative of the preview kernel, so the
//! step path does no matrix exponential and no allocation. For a known road
//! ([`PreviewController::set_preview_on`]) the per-breakpoint terms are pre-summed over blocks
//! of breakpoints that share one anchor, through a speed-independent table of the kernel in
//! preview time, so a window costs one lookup per block (a few) instead of one per breakpoint
//! (601 on the paper bump).

use super::halfcar::RelativeModel;
use super::lqr::{self, LqrDesign};
use super::params::LqrWeights;
use super::road::Road;
use nalgebra::{SMatrix, SVector};
use std::sync::Arc;

/// Speeds at or below this (m/s) preview nothing: no road approaches the wheels.
pub const MIN_PREVIEW_SPEED: f64 = 1e-9;

type M8 = SMatrix<f64, 8, 8>;

/// The preview LQR: state feedback from the CARE plus the road-preview feed-forward.
#[derive(Debug, Clone)]
pub struct PreviewController {
    gain: SMatrix<f64, 2, 8>,
    a_cl: M8,
    riccati: M8,
    residual: f64,
    // −R⁻¹Bᵀ: maps the preview costate to forces.
    force_map: SMatrix<f64, 2, 8>,
    // −R⁻¹Bᵀ·A_cl⁻ᵀ: the antiderivative map (times V) of the same.
    antiderivative_map: SMatrix<f64, 2, 8>,
    // P·E: the costate injected by a unit road rate at each wheel.
    road_costate: SMatrix<f64, 8, 2>,
    // Slowest and fastest closed-loop rates |Re λ|min and |λ|max, 1/s: size the kernel table.
    slowest_rate: f64,
    fastest_rate: f64,
    table: KernelTable,
    // Speed-independent kernel rows in preview time; shared by clones, built on first use.
    rows: Option<Arc<RowTable>>,
    blocks: BlockSums,
}

/// The preview kernel rows M_a·e^{A_clᵀτ} (M_a = −R⁻¹Bᵀ·A_cl⁻ᵀ) tabulated in preview time τ:
/// Kint_ch(ξ) = V·rows(ξ/V)·P·E[:,ch] at every speed, so a speed change needs no new table.
#[derive(Debug)]
struct RowTable {
    // τ of the first node (≤ 0: block anchors may lie behind the window start), s.
    tau0: f64,
    // Last tabulated τ, s.
    tau_end: f64,
    // Node spacing and its inverse, s and 1/s.
    step: f64,
    inv_step: f64,
    // Per node: M_a·e^{A_clᵀτ} (2×8, column-major), then its τ-derivative −R⁻¹Bᵀ·e^{A_clᵀτ}.
    rows: Vec<[f64; 32]>,
    // Per node from τ = 0 on: e^{A_clᵀτ}·P·E (8×2, column-major) times A_clᵀ⁰ … A_clᵀ^(ORDER+1):
    // the Hermite pieces of the levels 0..=FOLLOW_ORDER (each level's slope is the next one).
    costate: Vec<[[f64; 16]; FOLLOW_ORDER + 2]>,
}

/// (speed, preview_distance, wheelbase) a preview was prepared for.
type PreviewKey = (f64, f64, f64);
/// A road's number of breakpoints, first and last distance: tells roads apart cheaply.
type RoadKey = (usize, f64, f64);

/// The feed-forward regrouped by blocks of consecutive road breakpoints for one speed and
/// road: a block's terms share one anchor, so a window costs one row lookup per block instead
/// of one kernel lookup per breakpoint.
#[derive(Debug, Clone, Default)]
struct BlockSums {
    // (speed, preview_distance, wheelbase) and the road (length, first and last distance).
    key: Option<(PreviewKey, RoadKey)>,
    speed: f64,
    inv_speed: f64,
    offset: [f64; 2],
    window: [f64; 2],
    // Kint_ch at ξ = 0 and at the window's far end, N·m.
    window_start: [[f64; 2]; 2],
    window_end: [[f64; 2]; 2],
    // Per breakpoint: index of its block's first breakpoint, and of the next block's first.
    anchor: Vec<u32>,
    next: Vec<u32>,
    // Per breakpoint: non-zero slope changes up to and including it.
    nonzero: Vec<u32>,
    // Per breakpoint: Σ over its block up to it of −c_j·e^{A_clᵀ(d_j − d_anchor)/V}·P·E (8×2).
    prefix: Vec<[f64; 16]>,
    // The same sums with the terms times (δ_j·A_clᵀ)ⁿ/n! for n = 1..=FOLLOW_ORDER (δ_j = d_j −
    // d_anchor, m): the Taylor coefficients in 1/V, which let the sums follow a speed near V
    // (see `set_preview_between`).
    moments: Vec<[[f64; 16]; FOLLOW_ORDER]>,
    // Whether `moments` were built (only for a range of speeds: they take FOLLOW_ORDER times
    // the memory of `prefix`).
    followable: bool,
    // M_a·P·E[:,ch] (Kint_ch(0) per unit speed), m·s.
    start_per_speed: [[f64; 2]; 2],
    // First and last breakpoint with a slope change, m, and the slopes before and after them:
    // a window wholly outside that span sees one straight road.
    rough: (f64, f64),
    straight: (f64, f64),
    // False when only the window ends were prepared (see `set_preview_along`).
    prefix_valid: bool,
}

/// The preview kernel tabulated on a uniform grid of look-ahead distance ξ for one speed.
#[derive(Debug, Clone, Default)]
struct KernelTable {
    // (speed, preview_distance, wheelbase) the table was built for; None = not built.
    key: Option<(f64, f64, f64)>,
    // False when the speed is too low to preview anything.
    active: bool,
    // Offsets of the wheels behind the front one, m.
    offset: [f64; 2],
    // Look-ahead windows Lp_ch, m.
    window: [f64; 2],
    // Grid spacing and its inverse, m and 1/m.
    step: f64,
    inv_step: f64,
    // Per channel and node: [Kint_0, Kint_1, k_0, k_1] (Kint in N·m, k in N), one buffer per
    // channel so that a channel's lookups stay within one contiguous block.
    nodes: [Vec<[f64; 4]>; 2],
    // Kint_ch at the far end of each window, exact (N·m).
    window_end: [[f64; 2]; 2],
}

/// Grid nodes per unit of (fastest closed-loop rate × table length / V): the cubic Hermite
/// error of a mode e^{−λξ/V} is ≈ (λh/V)⁴/384 of its size, 1e-10 at λh/V = 0.02.
const NODES_PER_RATE_LENGTH: f64 = 50.0;
/// Fewest kernel nodes (the brief's 1025).
const MIN_NODES: usize = 1025;
/// Most kernel nodes: bounds memory (64 B a node) and the cost of a retune.
const MAX_NODES: usize = 32769;
/// Decay, in slowest time constants, after which the kernel is taken as 0: e^{−40} = 4e-18.
const DECAY_TIME_CONSTANTS: f64 = 40.0;
/// Nodes between exact re-anchoring of the kernel recurrence, to stop rounding drift.
const REANCHOR_EVERY: usize = 256;
/// Row-table nodes per unit of (fastest closed-loop rate × preview time): twice the kernel
/// table's density, since a block sum carries a lookup's error over several breakpoints.
const ROW_NODES_PER_RATE_TIME: f64 = 100.0;
/// Most row-table nodes (256 B each); past it (crawling speeds) the kernel table is used.
const MAX_ROW_NODES: usize = 16385;
/// Block span in fastest closed-loop time constants: carrying a block's sum back to a window
/// start inside the block multiplies its rounding by at most e^2.
const BLOCK_TIME_CONSTANTS: f64 = 2.0;
/// Order of the Taylor series in 1/V by which [`PreviewController::feedforward_at`] follows a
/// speed other than the one the block sums were built for.
const FOLLOW_ORDER: usize = 3;
/// Largest relative deviation of 1/V from the speed the block sums were built for at which
/// [`PreviewController::feedforward_at`] follows V by their Taylor expansion to FOLLOW_ORDER.
/// Over a block (|A_cl·δ/V| ≤ BLOCK_TIME_CONSTANTS = 2 in the fastest mode) the first term left
/// out is (2·5e-3)⁴/24 ≈ 4.2e-10 of a block's sum, e² ≈ 7.4 times that after carrying it back
/// to the window start: 3e-9 of the feed-forward at worst, against the 1e-5 that preparing the
/// kernel at a substep's mid-speed costs (half a 0.1 ms substep of a 1 m/s² ramp at 8 m/s). A
/// wider band means fewer rebuilds (each 76 ms on a 1 m/s² ramp at 8 m/s); a third order keeps
/// each evaluation one row lookup per block, as the series is summed into the block's sum.
const SPEED_BAND: f64 = 5e-3;
/// The row table reaches this many times the longest preview time asked for, so a speed
/// that drops by a third needs no new table.
const ROW_HEADROOM: f64 = 1.5;

impl PreviewController {
    /// Solves the CARE for the relative model and weights; Err (clear message) when there is no
    /// stabilising solution or the weights are unusable.
    pub fn synthesize(model: &RelativeModel, weights: &LqrWeights) -> Result<Self, String> {
        let LqrDesign {
            gain,
            a_cl,
            riccati,
            residual,
            r_inv,
            slowest_rate,
            fastest_rate,
        } = lqr::design(model, weights)?;
        let fail = |what: &str| format!("self-tuning design failed: {what}");
        let b = &model.b;
        let a_cl_t_inv = a_cl
            .transpose()
            .try_inverse()
            .ok_or_else(|| fail("the closed loop matrix is singular"))?;
        let force_map = -(r_inv * b.transpose());
        Ok(Self {
            gain,
            a_cl,
            riccati,
            residual,
            force_map,
            antiderivative_map: force_map * a_cl_t_inv,
            road_costate: riccati * model.e,
            slowest_rate,
            fastest_rate,
            table: KernelTable::default(),
            rows: None,
            blocks: BlockSums::default(),
        })
    }

    /// The state-feedback gain K (u = −K·xr + u_ff), N per unit of xr.
    pub fn gain(&self) -> &SMatrix<f64, 2, 8> {
        &self.gain
    }

    /// The closed-loop matrix A_cl = A − B·K, 1/s.
    pub fn closed_loop(&self) -> &SMatrix<f64, 8, 8> {
        &self.a_cl
    }

    /// The stabilising solution P of the CARE (units of the cost per unit xr²).
    pub fn riccati_solution(&self) -> &SMatrix<f64, 8, 8> {
        &self.riccati
    }

    /// ||AᵀP + PA − (PB+N)R⁻¹(BᵀP+Nᵀ) + Q||_F divided by ||Q||_F + 2||AᵀP||_F +
    /// ||(PB+N)R⁻¹(BᵀP+Nᵀ)||_F: the residual relative to the size of the equation's terms.
    pub fn riccati_residual(&self) -> f64 {
        self.residual
    }

    /// Number of nodes of the current preview kernel table (0 before `set_preview`).
    pub fn kernel_nodes(&self) -> usize {
        if self.table.active {
            self.table.nodes[0].len()
        } else {
            0
        }
    }

    /// Prepares the preview kernel for speed V (m/s), preview distance (m) and wheelbase (m);
    /// cheap when nothing changed since the last call. Never allocates once warmed up.
    pub fn set_preview(&mut self, speed: f64, preview_distance: f64, wheelbase: f64) {
        let key = (speed, preview_distance, wheelbase);
        // Block sums for another speed would shadow this table in `feedforward`.
        if self.blocks.key.is_some_and(|(k, _)| k != key) {
            self.blocks.key = None;
        }
        if self.table.key == Some(key) {
            return;
        }
        self.table.key = Some(key);
        self.table.active = false;
        let usable = speed.is_finite()
            && speed > MIN_PREVIEW_SPEED
            && preview_distance.is_finite()
            && wheelbase.is_finite()
            && wheelbase >= 0.0;
        let window = [
            preview_distance.max(0.0),
            preview_distance.max(0.0) + wheelbase,
        ];
        if !usable || window[1] <= 0.0 {
            return;
        }
        // Past DECAY_TIME_CONSTANTS slowest time constants the kernel is below 1e-17 of its
        // start; the table stops there and the (≈0) last node stands for the rest.
        let decay_length = DECAY_TIME_CONSTANTS * speed / self.slowest_rate;
        let length = window[1].min(decay_length);
        let wanted = (NODES_PER_RATE_LENGTH * self.fastest_rate * length / speed).ceil();
        let n = if wanted.is_finite() {
            (wanted as usize).clamp(MIN_NODES, MAX_NODES)
        } else {
            MAX_NODES
        };
        let step = length / (n - 1) as f64;
        let a_t = self.a_cl.transpose();
        let kint_at = |xi: f64| {
            self.antiderivative_map * (a_t * (xi / speed)).exp() * self.road_costate * speed
        };
        // Beyond the decay length the kernel is ≈0; clamping keeps exp() away from huge arguments.
        let end = [
            kint_at(window[0].min(decay_length)),
            kint_at(window[1].min(decay_length)),
        ];
        let t = &mut self.table;
        t.offset = [0.0, wheelbase];
        t.window = window;
        t.step = step;
        t.inv_step = 1.0 / step;
        for ch in 0..2 {
            t.window_end[ch] = [end[ch][(0, ch)], end[ch][(1, ch)]];
            // Grows only: the same or a smaller grid later reuses the buffer.
            t.nodes[ch].clear();
            t.nodes[ch].reserve(n);
        }
        let advance = (a_t * (step / speed)).exp();
        let mut v = self.road_costate;
        for j in 0..n {
            if j > 0 {
                v = if j % REANCHOR_EVERY == 0 {
                    (a_t * (j as f64 * step / speed)).exp() * self.road_costate
                } else {
                    advance * v
                };
            }
            let kint = self.antiderivative_map * v * speed;
            let k = self.force_map * v;
            for ch in 0..2 {
                t.nodes[ch].push([kint[(0, ch)], kint[(1, ch)], k[(0, ch)], k[(1, ch)]]);
            }
        }
        t.active = true;
    }

    /// Like [`set_preview`](Self::set_preview), and prepares the block sums of `road` at this
    /// speed, which make [`feedforward`](Self::feedforward) on that road cost one table lookup
    /// per block of breakpoints; later calls must pass the same road. Cheap when nothing
    /// changed; allocates only when the road grows or the speed falls below 2/3 of the lowest
    /// one prepared so far.
    pub fn set_preview_on(
        &mut self,
        road: &Road,
        speed: f64,
        preview_distance: f64,
        wheelbase: f64,
    ) {
        let everywhere = (f64::NEG_INFINITY, f64::INFINITY);
        self.set_preview_along(road, speed, preview_distance, wheelbase, everywhere);
    }

    /// [`set_preview_on`](Self::set_preview_on) for a front wheel that stays within `fronts`
    /// (m) until the next call: the block sums, the costly part, are skipped when no window
    /// can see a slope change from there (a speed ramp on a smooth stretch). Feed-forward
    /// outside that range stays exact, only slower.
    pub fn set_preview_along(
        &mut self,
        road: &Road,
        speed: f64,
        preview_distance: f64,
        wheelbase: f64,
        fronts: (f64, f64),
    ) {
        let geometry = (preview_distance, wheelbase, fronts);
        if !self.blocks.serve(road, geometry, |v| v == speed) {
            self.build_blocks(road, speed, geometry, false);
        }
    }

    /// [`set_preview_along`](Self::set_preview_along) for every speed V between `speeds.0` and
    /// `speeds.1` (m/s) at once: the block sums are built for a speed near them and followed
    /// to V by their Taylor expansion in 1/V ([`feedforward_at`](Self::feedforward_at)), so a
    /// speed ramp rebuilds them only when 1/V leaves the band of ±`SPEED_BAND` around the
    /// built one (each 76 ms on a 1 m/s² ramp at 8 m/s), not at every substep. Where the
    /// speeds are unusable for the row table (a standstill, a crawl) or span more than the
    /// band, the preview is prepared at their mid-speed, as for one speed. True when the
    /// preparation changed, so that feed-forward values computed before may differ (by the
    /// truncation of the speed following) from those computed now.
    pub fn set_preview_between(
        &mut self,
        road: &Road,
        speeds: (f64, f64),
        preview_distance: f64,
        wheelbase: f64,
        fronts: (f64, f64),
    ) -> bool {
        let geometry = (preview_distance, wheelbase, fronts);
        let (first, last) = (1.0 / speeds.0, 1.0 / speeds.1);
        let followable = self.blocks.followable;
        let within = |v: f64| {
            (v == speeds.0 && v == speeds.1)
                || (followable
                    && (first * v - 1.0).abs() <= SPEED_BAND
                    && (last * v - 1.0).abs() <= SPEED_BAND)
        };
        if self.blocks.serve(road, geometry, within) {
            return false;
        }
        let narrow = speeds.0.min(speeds.1) > MIN_PREVIEW_SPEED
            && speeds.0.max(speeds.1).is_finite()
            && (last - first).abs() <= SPEED_BAND * first;
        let speed = if speeds.0 == speeds.1 {
            speeds.0
        } else if narrow {
            // 1/V of the build 0.9 of the band ahead of the first speed in the ramp's
            // direction, so the ramp stays within it as long as it can.
            1.0 / (first * (1.0 + 0.9 * SPEED_BAND * (last - first).signum()))
        } else {
            0.5 * (speeds.0 + speeds.1)
        };
        self.build_blocks(road, speed, geometry, speeds.0 != speeds.1);
        true
    }

    /// Builds the block sums of `road` at `speed` (m/s) for `geometry` (preview distance and
    /// wheelbase, m, and the range of front-wheel positions, m), or falls back to the kernel
    /// table where the row table cannot serve that speed; with `moments` when they are to be
    /// followed to other speeds.
    fn build_blocks(
        &mut self,
        road: &Road,
        speed: f64,
        geometry: (f64, f64, (f64, f64)),
        moments: bool,
    ) {
        let with_moments = moments;
        let (preview_distance, wheelbase, _) = geometry;
        let key = (speed, preview_distance, wheelbase);
        let d = road.distances();
        let n = d.len();
        let road_key = (n, d[0], d[n - 1]);
        self.blocks.key = None;
        let usable = speed.is_finite()
            && speed > MIN_PREVIEW_SPEED
            && preview_distance.is_finite()
            && wheelbase.is_finite()
            && wheelbase >= 0.0
            && u32::try_from(n).is_ok();
        let window = [
            preview_distance.max(0.0),
            preview_distance.max(0.0) + wheelbase,
        ];
        if !usable || window[1] <= 0.0 || !self.ensure_rows(window[1] / speed) {
            // Nothing to preview, or a crawl too slow for the row table: the kernel table.
            self.set_preview(speed, preview_distance, wheelbase);
            return;
        }
        let Some(rows) = self.rows.clone() else {
            return;
        };
        let pe_all = self.road_costate.as_slice();
        let b = &mut self.blocks;
        b.speed = speed;
        b.inv_speed = 1.0 / speed;
        // A partial build follows any speed exactly (one row lookup per breakpoint).
        b.followable = with_moments;
        b.offset = [0.0, wheelbase];
        b.window = window;
        let change = road.slope_changes();
        let nonzero = |j: &usize| change[*j] != 0.0;
        let slope = road.slopes();
        b.rough = match ((0..n).find(nonzero), (0..n).rev().find(nonzero)) {
            (Some(f), Some(l)) => {
                b.straight = (
                    if f >= 1 { slope[f - 1] } else { 0.0 },
                    if l + 1 < n { slope[l] } else { 0.0 },
                );
                (d[f], d[l])
            }
            // No slope change anywhere: one straight (level) road; the span is empty.
            _ => {
                b.straight = (slope[0], slope[0]);
                (f64::INFINITY, f64::INFINITY)
            }
        };
        for (ch, &lp) in window.iter().enumerate() {
            // Kint_ch(ξ) = V·rows(ξ/V)·P·E[:,ch]; at ξ = 0 it is V·M_a·P·E[:,ch] exactly.
            let pe = self.road_costate.column(ch);
            let unit = self.antiderivative_map * pe;
            let k0 = unit * speed;
            b.start_per_speed[ch] = [unit[0], unit[1]];
            b.window_start[ch] = [k0[0], k0[1]];
            b.window_end[ch] = rows.kint(lp / speed, &pe_all[8 * ch..8 * ch + 8], speed);
        }
        b.prefix_valid = b.windows_meet_slope_changes(geometry);
        if !b.prefix_valid {
            b.key = Some((key, road_key));
            return;
        }
        // Blocks of breakpoints no more than BLOCK_TIME_CONSTANTS fastest time constants
        // (converted to distance at V) past their first one.
        let span = speed * BLOCK_TIME_CONSTANTS / self.fastest_rate;
        for v in [&mut b.anchor, &mut b.next, &mut b.nonzero] {
            v.clear();
        }
        b.prefix.clear();
        b.moments.clear();
        let (mut first, mut count) = (0usize, 0u32);
        let (mut sum, mut moments) = ([0.0; 16], [[0.0; 16]; FOLLOW_ORDER]);
        // Only the sums of a ramp need the costate's higher levels A_clᵀⁿ·q.
        let levels = if with_moments { FOLLOW_ORDER + 1 } else { 1 };
        for j in 0..n {
            if j == 0 || d[j] - d[first] > span {
                first = j;
                sum = [0.0; 16];
                moments = [[0.0; 16]; FOLLOW_ORDER];
            }
            if change[j] != 0.0 {
                count += 1;
                let delta = d[j] - d[first];
                let q = rows.costate_lookup(delta * b.inv_speed, levels);
                for (k, qv) in q[0].into_iter().enumerate() {
                    sum[k] -= change[j] * qv;
                }
                // −c_j·(δ_j·A_clᵀ)ⁿ/n!·q: A_clᵀⁿ·q is the interpolated costate's level n.
                let mut weight = change[j];
                for (n, moment) in moments.iter_mut().enumerate().take(levels - 1) {
                    weight *= delta / (n + 1) as f64;
                    for (m, qv) in moment.iter_mut().zip(q[n + 1]) {
                        *m -= weight * qv;
                    }
                }
            }
            b.anchor.push(first as u32);
            b.nonzero.push(count);
            b.prefix.push(sum);
            if with_moments {
                b.moments.push(moments);
            }
        }
        // Walk back to give every breakpoint the start of the block after its own.
        b.next.resize(n, n as u32);
        let mut following = n as u32;
        for j in (0..n).rev() {
            b.next[j] = following;
            if b.anchor[j] as usize == j {
                following = j as u32;
            }
        }
        b.key = Some((key, road_key));
    }

    /// Makes sure the row table reaches preview time `tau` (s); false when that would take
    /// more than MAX_ROW_NODES nodes.
    fn ensure_rows(&mut self, tau: f64) -> bool {
        let decay = DECAY_TIME_CONSTANTS / self.slowest_rate;
        let wanted = tau.min(decay);
        if self.rows.as_ref().is_some_and(|r| r.tau_end >= wanted) {
            return true;
        }
        let tau_end = (tau * ROW_HEADROOM).min(decay);
        let step = 1.0 / (ROW_NODES_PER_RATE_TIME * self.fastest_rate);
        let tau0 = -BLOCK_TIME_CONSTANTS / self.fastest_rate;
        let nodes = ((tau_end - tau0) / step).ceil() + 2.0;
        if !(nodes.is_finite() && step > 0.0 && nodes <= MAX_ROW_NODES as f64) {
            return false;
        }
        let nodes = nodes as usize;
        let a_t = self.a_cl.transpose();
        let advance = (a_t * step).exp();
        let mut rows = Vec::with_capacity(nodes);
        let mut r = SMatrix::<f64, 2, 8>::zeros();
        for j in 0..nodes {
            r = if j % REANCHOR_EVERY == 0 {
                self.antiderivative_map * (a_t * (tau0 + j as f64 * step)).exp()
            } else {
                r * advance
            };
            rows.push(concat(r.as_slice(), (r * a_t).as_slice()));
        }
        let costate_nodes = (-tau0 / step).ceil() as usize + 2;
        let mut costate = Vec::with_capacity(costate_nodes);
        let mut q = self.road_costate;
        for j in 0..costate_nodes {
            if j > 0 {
                q = advance * q;
            }
            let mut level = q;
            costate.push(std::array::from_fn(|_| {
                let mut out = [0.0; 16];
                out.copy_from_slice(level.as_slice());
                level = a_t * level;
                out
            }));
        }
        self.rows = Some(Arc::new(RowTable {
            tau0,
            tau_end: tau0 + (nodes - 1) as f64 * step,
            step,
            inv_step: 1.0 / step,
            rows,
            costate,
        }));
        true
    }

    /// The preview feed-forward force [front, rear] (N) with the front wheel at road distance
    /// `front_position` (m); the rear wheel is one wheelbase behind.
    pub fn feedforward(&self, road: &Road, front_position: f64) -> [f64; 2] {
        self.past_the_rough(road, front_position, None)
            .unwrap_or_else(|| {
                self.window_sums::<false>(road, front_position, None, &mut no_hints())
                    .0
            })
    }

    /// The feed-forward where every window lies past the road's last slope change at the
    /// blocks' build speed (`speed` None or that speed): each window sees one straight road
    /// (most of a drive), summed as `block_sums` sums it, without its set-up. None elsewhere.
    #[inline(always)]
    fn past_the_rough(
        &self,
        road: &Road,
        front_position: f64,
        speed: Option<f64>,
    ) -> Option<[f64; 2]> {
        // The cheapest test first, so that a step on the rough part pays little for it: the
        // rearmost window's start past the last slope change (a NaN position fails it too).
        let b = &self.blocks;
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        if !(front_position - b.offset[0].max(b.offset[1]) >= b.rough.1) {
            return None;
        }
        let (Some((_, key)), Some(_)) = (self.blocks.key, self.rows.as_deref()) else {
            return None;
        };
        if key != road_key(road) || speed.is_some_and(|v| v != self.blocks.speed) {
            return None;
        }
        self.blocks.past_the_rough(road, front_position)
    }

    /// [`feedforward`](Self::feedforward) at speed `speed` (m/s), which must lie within the
    /// range last given to [`set_preview_between`](Self::set_preview_between) (or be the speed
    /// last prepared): the block sums are carried from their build speed to this one.
    pub fn feedforward_at(&self, road: &Road, front_position: f64, speed: f64) -> [f64; 2] {
        self.feedforward_near(road, front_position, speed, &mut no_hints())
    }

    /// [`feedforward_at`](Self::feedforward_at) with the breakpoints that bounded the windows
    /// at the last evaluation (`hints`, updated; any value is safe): a window moves on by a
    /// breakpoint or less between an integrator's stages, so the bounds are found next to
    /// them instead of by a search of the whole road.
    pub fn feedforward_near(
        &self,
        road: &Road,
        front_position: f64,
        speed: f64,
        hints: &mut WindowHints,
    ) -> [f64; 2] {
        self.past_the_rough(road, front_position, Some(speed))
            .unwrap_or_else(|| {
                self.window_sums::<false>(road, front_position, Some(speed), hints)
                    .0
            })
    }

    /// The feed-forward force (N) and its derivative with respect to `front_position` (N/m)
    /// at fixed speed, in one pass: lets an integrator carry u_ff across a substep. The
    /// derivative jumps where a breakpoint enters or leaves a window.
    pub fn feedforward_with_gradient(
        &self,
        road: &Road,
        front_position: f64,
    ) -> ([f64; 2], [f64; 2]) {
        self.window_sums::<true>(road, front_position, None, &mut no_hints())
    }

    /// The feed-forward (and, if GRADIENT, its gradient at the prepared speed) at `speed`
    /// (m/s; None = the speed prepared). The kernel table knows one speed only.
    fn window_sums<const GRADIENT: bool>(
        &self,
        road: &Road,
        front_position: f64,
        speed: Option<f64>,
        hints: &mut WindowHints,
    ) -> ([f64; 2], [f64; 2]) {
        if let (Some((_, key)), Some(rows)) = (self.blocks.key, self.rows.as_deref()) {
            if key == road_key(road) {
                // The build speed's path stays free of the following's work.
                return match speed {
                    Some(v) if v != self.blocks.speed => {
                        self.block_sums::<GRADIENT, true>(rows, road, front_position, v, hints)
                    }
                    _ => self.block_sums::<GRADIENT, false>(
                        rows,
                        road,
                        front_position,
                        self.blocks.speed,
                        hints,
                    ),
                };
            }
            debug_assert!(false, "feedforward on another road than set_preview_on's");
        }
        let t = &self.table;
        let (mut u, mut du) = ([0.0; 2], [0.0; 2]);
        if !t.active || !front_position.is_finite() {
            return (u, du);
        }
        let d = road.distances();
        let slope = road.slopes();
        let change = road.slope_changes();
        let n = d.len();
        // Slope of segment k − 1, the one ending at breakpoint k; 0 off the table.
        let slope_before = |k: usize| if k >= 1 && k < n { slope[k - 1] } else { 0.0 };
        for ch in 0..2 {
            let lo = front_position - t.offset[ch];
            let hi = lo + t.window[ch];
            if t.window[ch] <= 0.0 || hi <= d[0] || lo >= d[n - 1] {
                continue;
            }
            // Σ_k slope_k·(Kint(b_k) − Kint(a_k)) regrouped by breakpoint: each breakpoint
            // inside the window carries −(its slope change)·Kint, the window ends carry the
            // slopes there. One kernel lookup per breakpoint. Moving the window moves only
            // the breakpoint terms: d/dx[−c·Kint(d_j − x)] = c·k(d_j − x).
            let start = d.partition_point(|&x| x <= lo);
            let kint0 = &t.nodes[ch][0];
            let end = &t.window_end[ch];
            let mut j = start;
            let (mut acc, mut acc_rate) = ([0.0; 2], [0.0; 2]);
            for (&x, &c) in d[start..].iter().zip(&change[start..]) {
                if x >= hi {
                    break;
                }
                j += 1;
                if c != 0.0 {
                    let (k, rate) = t.lookup::<GRADIENT>(ch, x - lo);
                    acc[0] -= c * k[0];
                    acc[1] -= c * k[1];
                    if GRADIENT {
                        acc_rate[0] += c * rate[0];
                        acc_rate[1] += c * rate[1];
                    }
                }
            }
            let (s_lo, s_hi) = (slope_before(start), slope_before(j));
            for i in 0..2 {
                u[i] += acc[i] + s_hi * end[i] - s_lo * kint0[i];
                du[i] += acc_rate[i];
            }
        }
        (u, du)
    }

    /// `window_sums` through the block sums at `speed` V (m/s): per channel, Σ over the blocks
    /// that meet the window of V·rows((d_anchor − lo)/V)·(the block's part of the prefix
    /// inside the window). Away from the build speed V₀ the prefix of a block, Σ −c_j·
    /// e^{A_clᵀδ_j/V}·P·E, is its Taylor series in η = 1/V − 1/V₀ to FOLLOW_ORDER,
    /// prefix + Σₙ ηⁿ·momentₙ (momentₙ = Σ −c_j·(δ_j·A_clᵀ)ⁿ/n!·e^{A_clᵀδ_j/V₀}·P·E): no new
    /// sums and still one row lookup per block. The gradient (GRADIENT) is the build speed's.
    /// FOLLOW: `speed` is not the build speed.
    fn block_sums<const GRADIENT: bool, const FOLLOW: bool>(
        &self,
        rows: &RowTable,
        road: &Road,
        front_position: f64,
        speed: f64,
        hints: &mut WindowHints,
    ) -> ([f64; 2], [f64; 2]) {
        let b = &self.blocks;
        let pe_all = self.road_costate.as_slice();
        let (mut u, mut du) = ([0.0; 2], [0.0; 2]);
        if !front_position.is_finite() {
            return (u, du);
        }
        // At the build speed the prepared window ends serve; elsewhere they are looked up.
        let follow = FOLLOW;
        debug_assert!(
            !GRADIENT || !follow,
            "the feed-forward gradient is the build speed's"
        );
        let inv_speed = if follow { 1.0 / speed } else { b.inv_speed };
        let eta = inv_speed - b.inv_speed;
        debug_assert!(
            !b.prefix_valid || (eta * b.speed).abs() <= 1.01 * SPEED_BAND || !eta.is_finite(),
            "feed-forward at {speed} m/s from block sums built at {} m/s",
            b.speed
        );
        // Kint_ch at the window's start and far end: the start is V·M_a·P·E[:,ch] exactly;
        // the far end, a row lookup away from the build speed, only where a slope meets it.
        let window_start = |ch: usize| {
            if follow {
                b.start_per_speed[ch].map(|k| k * speed)
            } else {
                b.window_start[ch]
            }
        };
        let window_end = |ch: usize| {
            if follow {
                rows.kint(b.window[ch] * inv_speed, &pe_all[8 * ch..8 * ch + 8], speed)
            } else {
                b.window_end[ch]
            }
        };
        let d = road.distances();
        let slope = road.slopes();
        let n = d.len();
        let slope_before = |k: usize| if k >= 1 && k < n { slope[k - 1] } else { 0.0 };
        for (ch, [low_hint, high_hint]) in hints.iter_mut().enumerate() {
            let lo = front_position - b.offset[ch];
            let hi = lo + b.window[ch];
            if b.window[ch] <= 0.0 || hi <= d[0] || lo >= d[n - 1] {
                continue;
            }
            // Most of a drive: the window sees no slope change, u_ch = y′·(Kint(Lp) − Kint(0)).
            if hi <= b.rough.0 || lo >= b.rough.1 {
                let s = if hi <= b.rough.0 {
                    b.straight.0
                } else {
                    b.straight.1
                };
                if s != 0.0 {
                    let (k0, k1) = (window_start(ch), window_end(ch));
                    for (ui, (k1, k0)) in u.iter_mut().zip(k1.iter().zip(&k0)) {
                        *ui += s * (k1 - k0);
                    }
                }
                continue;
            }
            // Breakpoints strictly inside (lo, hi), as in the kernel-table loop.
            let start = partition_near(d, low_hint, |x| x <= lo);
            let end = partition_near(d, high_hint, |x| x < hi);
            let (mut acc, mut acc_rate) = ([0.0; 2], [0.0; 2]);
            if !b.prefix_valid {
                // Outside the range prepared for: one row lookup per breakpoint, each its own
                // anchor (ξ = d_j − lo within the table), so the same sum, only slower.
                let change = road.slope_changes();
                let pe = self.road_costate.column(ch);
                for j in (start..end).filter(|&j| change[j] != 0.0) {
                    let (r, dr) = rows.lookup::<GRADIENT>((d[j] - lo) * inv_speed);
                    for (k, &p) in pe.iter().enumerate() {
                        let c = change[j] * p;
                        acc[0] -= r[2 * k] * c;
                        acc[1] -= r[2 * k + 1] * c;
                        if GRADIENT {
                            acc_rate[0] += dr[2 * k] * c;
                            acc_rate[1] += dr[2 * k + 1] * c;
                        }
                    }
                }
            }
            let mut i = if b.prefix_valid { start } else { end };
            while i < end {
                let first = b.anchor[i] as usize;
                let stop = (b.next[i] as usize).min(end);
                let before = if i > 0 { b.nonzero[i - 1] } else { 0 };
                if b.nonzero[stop - 1] != before {
                    let top = &b.prefix[stop - 1][8 * ch..8 * ch + 8];
                    let mut sum = [0.0; 8];
                    if i > first {
                        let low = &b.prefix[i - 1][8 * ch..8 * ch + 8];
                        for k in 0..8 {
                            sum[k] = top[k] - low[k];
                        }
                    } else {
                        sum.copy_from_slice(top);
                    }
                    let tau = (d[first] - lo) * inv_speed;
                    debug_assert!(!follow || b.followable, "block sums without moments");
                    if follow && b.followable {
                        // The block's sum at 1/V: its Taylor series in η, by Horner's rule, on
                        // the part in [i, stop) of the block's moment sums. Plain loops: the
                        // array-building closures they replace were not always inlined.
                        let top = &b.moments[stop - 1];
                        let low = (i > first).then(|| &b.moments[i - 1]);
                        for (k, s) in sum.iter_mut().enumerate() {
                            let mut series = 0.0;
                            for n in (0..FOLLOW_ORDER).rev() {
                                let below = low.map_or(0.0, |l| l[n][8 * ch + k]);
                                series = (series + (top[n][8 * ch + k] - below)) * eta;
                            }
                            *s += series;
                        }
                    }
                    let (r, dr) = rows.lookup::<GRADIENT>(tau);
                    for k in 0..8 {
                        acc[0] += r[2 * k] * sum[k];
                        acc[1] += r[2 * k + 1] * sum[k];
                        if GRADIENT {
                            acc_rate[0] -= dr[2 * k] * sum[k];
                            acc_rate[1] -= dr[2 * k + 1] * sum[k];
                        }
                    }
                }
                i = stop;
            }
            let (s_lo, s_hi) = (slope_before(start), slope_before(end));
            let k0 = if s_lo != 0.0 {
                window_start(ch)
            } else {
                [0.0; 2]
            };
            let k1 = if s_hi != 0.0 {
                window_end(ch)
            } else {
                [0.0; 2]
            };
            for i in 0..2 {
                u[i] += acc[i] * speed + s_hi * k1[i] - s_lo * k0[i];
                du[i] += acc_rate[i];
            }
        }
        (u, du)
    }

    /// The unsaturated demand −K·xr + u_ff, N, with u_ff at `speed` (m/s) as in
    /// [`feedforward_at`](Self::feedforward_at).
    pub fn demand(
        &self,
        xr: &SVector<f64, 8>,
        road: &Road,
        front_position: f64,
        speed: f64,
    ) -> [f64; 2] {
        let fb = -(self.gain * xr);
        let ff = self.feedforward_at(road, front_position, speed);
        [fb[0] + ff[0], fb[1] + ff[1]]
    }

    /// What the preview costate of an exact step needs ([`super::preview_costate`]): M_a
    /// (u_ff = M_a·g, N per unit of g), P·E (the costate a unit road rate injects at each
    /// wheel) and the preview time (s) past which the kernel has decayed below 1e-17.
    pub fn costate_maps(&self) -> (&SMatrix<f64, 2, 8>, &SMatrix<f64, 8, 2>, f64) {
        (
            &self.antiderivative_map,
            &self.road_costate,
            DECAY_TIME_CONSTANTS / self.slowest_rate,
        )
    }
}

/// Per channel, where the last window's breakpoints [inside, after it] began: see
/// [`PreviewController::feedforward_near`].
pub type WindowHints = [[usize; 2]; 2];

/// Hints that send [`partition_near`] straight to the search.
fn no_hints() -> WindowHints {
    [[usize::MAX; 2]; 2]
}

/// Steps from the hint [`partition_near`] walks before it searches.
const NEAR_STEPS: usize = 4;

/// `d.partition_point(|&x| below(x))` for a predicate true then false along `d`, walked to
/// from `hint` (updated) when that is within [`NEAR_STEPS`] of it, searched for otherwise.
fn partition_near(d: &[f64], hint: &mut usize, below: impl Fn(f64) -> bool) -> usize {
    let n = d.len();
    let mut p = *hint;
    if p <= n {
        for _ in 0..NEAR_STEPS {
            if p > 0 && !below(d[p - 1]) {
                p -= 1;
            } else if p < n && below(d[p]) {
                p += 1;
            } else {
                *hint = p;
                return p;
            }
        }
    }
    p = d.partition_point(|&x| below(x));
    *hint = p;
    p
}

/// The key that tells `road` apart from other roads cheaply.
fn road_key(road: &Road) -> RoadKey {
    let d = road.distances();
    (d.len(), d[0], d[d.len() - 1])
}

impl BlockSums {
    /// The feed-forward [front, rear] (N) with the front wheel at `front_position` (m) where
    /// every window on the road lies past its last slope change; None elsewhere. The same
    /// sums in the same order as [`PreviewController::block_sums`] at the build speed.
    #[inline(always)]
    fn past_the_rough(&self, road: &Road, front_position: f64) -> Option<[f64; 2]> {
        let d = road.distances();
        let (first, last) = (d[0], d[d.len() - 1]);
        let mut u = [0.0; 2];
        for ch in 0..2 {
            let lo = front_position - self.offset[ch];
            let hi = lo + self.window[ch];
            if self.window[ch] <= 0.0 || hi <= first || lo >= last {
                continue;
            }
            // Not `!(lo >= rough.1)`: a NaN position takes the full path, which zeroes it.
            if !(lo >= self.rough.1 && lo.is_finite()) {
                return None;
            }
            let s = self.straight.1;
            if s != 0.0 {
                let (k0, k1) = (self.window_start[ch], self.window_end[ch]);
                for (ui, (k1, k0)) in u.iter_mut().zip(k1.iter().zip(&k0)) {
                    *ui += s * (k1 - k0);
                }
            }
        }
        Some(u)
    }

    /// Whether these sums serve `road` and `geometry` (preview distance and wheelbase, m, and
    /// the front-wheel range, m) at a build speed that `speed_ok` accepts.
    fn serve(
        &self,
        road: &Road,
        geometry: (f64, f64, (f64, f64)),
        speed_ok: impl Fn(f64) -> bool,
    ) -> bool {
        let (preview_distance, wheelbase, _) = geometry;
        match self.key {
            Some(((v, p, w), r)) if (p, w, r) == (preview_distance, wheelbase, road_key(road)) => {
                speed_ok(v) && (self.prefix_valid || !self.windows_meet_slope_changes(geometry))
            }
            _ => false,
        }
    }

    /// Whether a preview window over the front-wheel range of `geometry` can see a slope
    /// change: every window lies in [fronts.0 − wheelbase, fronts.1 + preview].
    fn windows_meet_slope_changes(&self, geometry: (f64, f64, (f64, f64))) -> bool {
        let (preview_distance, wheelbase, fronts) = geometry;
        fronts.1 + preview_distance.max(0.0) > self.rough.0 && fronts.0 - wheelbase < self.rough.1
    }
}

impl KernelTable {
    /// Kint_ch(ξ) (N·m) by cubic Hermite interpolation; ξ is clamped to the table.
    #[cfg(test)]
    fn antiderivative(&self, ch: usize, xi: f64) -> [f64; 2] {
        self.lookup::<false>(ch, xi).0
    }

    /// Kint_ch(ξ) (N·m) and, if RATE, its ξ-derivative k_ch(ξ) (N/m per unit slope) from the
    /// same cubic; ξ is clamped to the table.
    #[inline]
    fn lookup<const RATE: bool>(&self, ch: usize, xi: f64) -> ([f64; 2], [f64; 2]) {
        let nodes = &self.nodes[ch];
        let last = nodes.len() - 1;
        let s = (xi * self.inv_step).max(0.0);
        if s >= last as f64 {
            let node = &nodes[last];
            return ([node[0], node[1]], [node[2], node[3]]);
        }
        let j = s as usize;
        let t = s - j as f64;
        let pair = &nodes[j..j + 2];
        let (n0, n1) = (&pair[0], &pair[1]);
        let t2 = t * t;
        let t3 = t2 * t;
        let h00 = 2.0 * t3 - 3.0 * t2 + 1.0;
        let h10 = (t3 - 2.0 * t2 + t) * self.step;
        let h01 = -2.0 * t3 + 3.0 * t2;
        let h11 = (t3 - t2) * self.step;
        let value = [
            h00 * n0[0] + h10 * n0[2] + h01 * n1[0] + h11 * n1[2],
            h00 * n0[1] + h10 * n0[3] + h01 * n1[1] + h11 * n1[3],
        ];
        if !RATE {
            return (value, [0.0; 2]);
        }
        let d00 = (6.0 * t2 - 6.0 * t) * self.inv_step;
        let d10 = 3.0 * t2 - 4.0 * t + 1.0;
        let d01 = -d00;
        let d11 = 3.0 * t2 - 2.0 * t;
        let rate = [
            d00 * n0[0] + d10 * n0[2] + d01 * n1[0] + d11 * n1[2],
            d00 * n0[1] + d10 * n0[3] + d01 * n1[1] + d11 * n1[3],
        ];
        (value, rate)
    }
}

impl RowTable {
    /// M_a·e^{A_clᵀτ} (2×8, column-major) and, if RATE, its τ-derivative, by cubic Hermite;
    /// τ is clamped to the table.
    #[inline]
    fn lookup<const RATE: bool>(&self, tau: f64) -> ([f64; 16], [f64; 16]) {
        hermite::<RATE>(&self.rows, (tau - self.tau0) * self.inv_step, self.step)
    }

    /// Kint_ch(ξ) = V·rows(τ)·P·E[:,ch] (N·m) at preview time τ = ξ/V (s) and speed V (m/s);
    /// `road_costate` is P·E[:,ch].
    fn kint(&self, tau: f64, road_costate: &[f64], speed: f64) -> [f64; 2] {
        let (r, _) = self.lookup::<false>(tau);
        let mut k = [0.0; 2];
        for (j, &p) in road_costate.iter().enumerate() {
            k[0] += r[2 * j] * p;
            k[1] += r[2 * j + 1] * p;
        }
        k.map(|v| v * speed)
    }

    /// e^{A_clᵀτ}·P·E (8×2, column-major) times A_clᵀⁿ for n < `levels` (at most
    /// FOLLOW_ORDER + 1; the rest are 0), for τ ≥ 0 within the first block span, by cubic
    /// Hermite: level n is A_clᵀⁿ times level 0 exactly, as the pieces are linear in the nodes.
    #[inline]
    fn costate_lookup(&self, tau: f64, levels: usize) -> [[f64; 16]; FOLLOW_ORDER + 1] {
        let nodes = &self.costate;
        let mut out = [[0.0; 16]; FOLLOW_ORDER + 1];
        let s = (tau * self.inv_step).max(0.0);
        let last = nodes.len() - 1;
        if s >= last as f64 {
            out[..levels].copy_from_slice(&nodes[last][..levels]);
            return out;
        }
        let j = s as usize;
        let t = s - j as f64;
        let (n0, n1) = (&nodes[j], &nodes[j + 1]);
        let t2 = t * t;
        let t3 = t2 * t;
        let h00 = 2.0 * t3 - 3.0 * t2 + 1.0;
        let h10 = (t3 - 2.0 * t2 + t) * self.step;
        let h01 = -2.0 * t3 + 3.0 * t2;
        let h11 = (t3 - t2) * self.step;
        for (n, level) in out.iter_mut().enumerate().take(levels) {
            for k in 0..16 {
                level[k] =
                    h00 * n0[n][k] + h10 * n0[n + 1][k] + h01 * n1[n][k] + h11 * n1[n + 1][k];
            }
        }
        out
    }
}

/// Cubic Hermite interpolation at grid coordinate `s` (clamped) of nodes holding 16 values
/// and then their derivatives; `step` is the grid spacing. Returns values and, if RATE,
/// derivatives.
#[inline]
fn hermite<const RATE: bool>(nodes: &[[f64; 32]], s: f64, step: f64) -> ([f64; 16], [f64; 16]) {
    let last = nodes.len() - 1;
    let s = s.max(0.0);
    let (mut value, mut rate) = ([0.0; 16], [0.0; 16]);
    if s >= last as f64 {
        value.copy_from_slice(&nodes[last][..16]);
        rate.copy_from_slice(&nodes[last][16..]);
        return (value, rate);
    }
    let j = s as usize;
    let t = s - j as f64;
    let pair = &nodes[j..j + 2];
    let (n0, n1) = (&pair[0], &pair[1]);
    let t2 = t * t;
    let t3 = t2 * t;
    let h00 = 2.0 * t3 - 3.0 * t2 + 1.0;
    let h10 = (t3 - 2.0 * t2 + t) * step;
    let h01 = -2.0 * t3 + 3.0 * t2;
    let h11 = (t3 - t2) * step;
    for k in 0..16 {
        value[k] = h00 * n0[k] + h10 * n0[16 + k] + h01 * n1[k] + h11 * n1[16 + k];
    }
    if RATE {
        let inv = 1.0 / step;
        let d00 = (6.0 * t2 - 6.0 * t) * inv;
        let d10 = 3.0 * t2 - 4.0 * t + 1.0;
        let d11 = 3.0 * t2 - 2.0 * t;
        for k in 0..16 {
            rate[k] = d00 * (n0[k] - n1[k]) + d10 * n0[16 + k] + d11 * n1[16 + k];
        }
    }
    (value, rate)
}

/// Two 16-value slices side by side: a table node's values and derivatives.
fn concat(a: &[f64], b: &[f64]) -> [f64; 32] {
    let mut out = [0.0; 32];
    out[..16].copy_from_slice(a);
    out[16..].copy_from_slice(b);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::halfcar::{Forces, HalfCar, MechState, RoadInput};
    use crate::model::params::VehicleParams;

    fn design(
        params: VehicleParams,
        weights: LqrWeights,
    ) -> (HalfCar, RelativeModel, PreviewController) {
        let car = HalfCar::new(params);
        let model = car.relative_model();
        let c = PreviewController::synthesize(&model, &weights).unwrap();
        (car, model, c)
    }

    /// Parameter sets beyond Table 1: lighter and heavier body, other weights, r = 1e-6.
    fn cases() -> Vec<(VehicleParams, LqrWeights)> {
        let d = VehicleParams::default();
        let w = LqrWeights::default();
        vec![
            (d, w),
            (
                VehicleParams {
                    sprung_mass: 1200.0,
                    ..d
                },
                LqrWeights {
                    actuator_force: 1e-6,
                    ..w
                },
            ),
            (
                VehicleParams {
                    sprung_mass: 2500.0,
                    pitch_inertia: 4000.0,
                    ..d
                },
                w,
            ),
            (
                d,
                LqrWeights {
                    actuator_force: 1e-10,
                    ..w
                },
            ),
            (
                VehicleParams {
                    damping_front: 0.0,
                    damping_rear: 0.0,
                    ..d
                },
                LqrWeights {
                    heave_acceleration: 0.0,
                    pitch_acceleration: 0.0,
                    ..w
                },
            ),
        ]
    }

    /// (R⁻¹, N, Q) rebuilt from the weights exactly as DESIGN §3.3 writes them.
    fn cost_matrices(
        m: &RelativeModel,
        w: &LqrWeights,
    ) -> (SMatrix<f64, 2, 2>, SMatrix<f64, 8, 2>, M8) {
        let wm = SMatrix::<f64, 2, 2>::new(w.heave_acceleration, 0.0, 0.0, w.pitch_acceleration);
        let mut q = m.ca.transpose() * wm * m.ca;
        for i in 0..2 {
            q[(i, i)] += w.suspension_deflection;
            q[(i + 2, i + 2)] += w.tire_deflection;
        }
        let r = m.da.transpose() * wm * m.da + SMatrix::<f64, 2, 2>::identity() * w.actuator_force;
        (r.try_inverse().unwrap(), m.ca.transpose() * wm * m.da, q)
    }

    #[test]
    fn riccati_residual_is_tiny_and_closed_loop_is_stable() {
        for (params, weights) in cases() {
            let (_, m, c) = design(params, weights);
            assert!(
                c.riccati_residual() < 1e-12,
                "{params:?} {weights:?}: {}",
                c.riccati_residual()
            );
            // Recompute the residual here, relative to ||Q|| alone (the stricter normalisation).
            let (r_inv, n, q) = cost_matrices(&m, &weights);
            let p = c.riccati_solution();
            let pbn = p * m.b + n;
            let res = m.a.transpose() * p + p * m.a - pbn * r_inv * pbn.transpose() + q;
            assert!(res.norm() / q.norm() < 1e-9, "{:e}", res.norm() / q.norm());
            let max_re = c
                .closed_loop()
                .complex_eigenvalues()
                .iter()
                .map(|l| l.re)
                .fold(f64::MIN, f64::max);
            assert!(max_re < -0.5, "{max_re}");
            // K from its definition, and A_cl from K.
            let k = r_inv * (m.b.transpose() * p + n.transpose());
            assert!((k - c.gain()).norm() <= 1e-12 * k.norm());
            assert!((m.a - m.b * k - c.closed_loop()).norm() <= 1e-12 * m.a.norm());
            // P symmetric positive definite.
            assert!((p - p.transpose()).norm() <= 1e-14 * p.norm());
            assert!(p.cholesky().is_some());
        }
    }

    /// ∫₀^T cost dt under u = −K·xr from x0, integrated with RK4 on the absolute equations
    /// of motion (HalfCar::derivative) and the cost as written in DESIGN §3.3.
    fn simulated_cost(
        car: &HalfCar,
        k: &SMatrix<f64, 2, 8>,
        w: &LqrWeights,
        x0: &MechState,
    ) -> f64 {
        let flat = RoadInput::default();
        let f = |x: &MechState| -> (MechState, f64) {
            let xr = car.relative_state(x, &flat);
            let u: Forces = -(k * xr);
            let dx = car.derivative(x, &u, &flat, 0.0);
            let cost = w.heave_acceleration * dx[4].powi(2)
                + w.pitch_acceleration * dx[5].powi(2)
                + w.suspension_deflection * (xr[0].powi(2) + xr[1].powi(2))
                + w.tire_deflection * (xr[2].powi(2) + xr[3].powi(2))
                + w.actuator_force * u.norm_squared();
            (dx, cost)
        };
        // The slowest closed-loop rate is ≈2.4 1/s: after 12 s the remaining cost is below
        // e^{−57} of the start; |λ|max·dt = 0.01 keeps RK4's error near 1e-9.
        let dt = 2e-4;
        let (mut x, mut j) = (*x0, 0.0);
        for _ in 0..60_000 {
            let (k1, c1) = f(&x);
            let (k2, c2) = f(&(x + k1 * (dt / 2.0)));
            let (k3, c3) = f(&(x + k2 * (dt / 2.0)));
            let (k4, c4) = f(&(x + k3 * dt));
            x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (dt / 6.0);
            j += (c1 + 2.0 * c2 + 2.0 * c3 + c4) * (dt / 6.0);
        }
        j
    }

    #[test]
    fn gain_is_optimal_for_the_physical_cost() {
        let weights = LqrWeights::default();
        let (car, _, c) = design(VehicleParams::default(), weights);
        let x0 = MechState::from([0.02, -0.01, 0.005, -0.004, 0.1, -0.05, 0.3, -0.2]);
        let j = simulated_cost(&car, c.gain(), &weights, &x0);
        let xr0 = car.relative_state(&x0, &RoadInput::default());
        let expect = (xr0.transpose() * c.riccati_solution() * xr0)[0];
        // RK4 at |λ|dt = 0.01 has a global error ~(λdt)⁴ = 1e-8 of the fastest, least costly
        // modes; the measured agreement is 1e-11.
        assert!(
            (j - expect).abs() <= 1e-9 * expect,
            "{j} vs x0ᵀPx0 = {expect}"
        );
        // Stationarity: perturbing K either way raises the cost (a wrong K has a linear term).
        let delta = SMatrix::<f64, 2, 8>::from_fn(|i, k| ((i * 8 + k) as f64 * 0.7).sin()) * 0.02;
        let delta = delta.component_mul(c.gain());
        for s in [-1.0, 1.0] {
            let jp = simulated_cost(&car, &(c.gain() + delta * s), &weights, &x0);
            assert!(jp > j * (1.0 + 1e-6), "sign {s}: {jp} vs optimum {j}");
        }
    }

    #[test]
    fn nothing_weighted_but_force_means_no_control() {
        // With Q = 0 the optimum is u = 0 (the passive car is already stable): P = 0, K = 0.
        let m = HalfCar::new(VehicleParams::default()).relative_model();
        let w = LqrWeights {
            heave_acceleration: 0.0,
            pitch_acceleration: 0.0,
            suspension_deflection: 0.0,
            tire_deflection: 0.0,
            actuator_force: 3e-8,
        };
        let c = PreviewController::synthesize(&m, &w).unwrap();
        // 1e-9 of K's default size (≈2e4 N/m): rounding of the sign-function iteration.
        assert!(c.gain().norm() < 1e-5, "{}", c.gain());
        assert!((c.closed_loop() - m.a).norm() < 1e-9 * m.a.norm());
    }

    #[test]
    fn bad_weights_are_rejected_by_name() {
        let m = HalfCar::new(VehicleParams::default()).relative_model();
        let d = LqrWeights::default();
        for (w, name) in [
            (
                LqrWeights {
                    heave_acceleration: -1.0,
                    ..d
                },
                "weight_heave_acceleration",
            ),
            (
                LqrWeights {
                    pitch_acceleration: f64::NAN,
                    ..d
                },
                "weight_pitch_acceleration",
            ),
            (
                LqrWeights {
                    suspension_deflection: f64::INFINITY,
                    ..d
                },
                "weight_suspension_deflection",
            ),
            (
                LqrWeights {
                    tire_deflection: -1e-3,
                    ..d
                },
                "weight_tire_deflection",
            ),
            (
                LqrWeights {
                    actuator_force: 0.0,
                    ..d
                },
                "weight_actuator_force",
            ),
            (
                LqrWeights {
                    actuator_force: -3e-8,
                    ..d
                },
                "weight_actuator_force",
            ),
        ] {
            let e = PreviewController::synthesize(&m, &w).unwrap_err();
            assert!(e.starts_with(name), "{e}");
        }
    }

    #[test]
    fn design_without_stabilising_solution_fails_cleanly() {
        // No damping anywhere and nothing weighted: A has imaginary-axis modes that Q cannot
        // see, so the Hamiltonian has imaginary eigenvalues and no stabilising P exists.
        let params = VehicleParams {
            damping_front: 0.0,
            damping_rear: 0.0,
            tire_damping_front: 0.0,
            tire_damping_rear: 0.0,
            ..Default::default()
        };
        let m = HalfCar::new(params).relative_model();
        let w = LqrWeights {
            heave_acceleration: 0.0,
            pitch_acceleration: 0.0,
            suspension_deflection: 0.0,
            tire_deflection: 0.0,
            actuator_force: 1.0,
        };
        let e = PreviewController::synthesize(&m, &w).unwrap_err();
        assert!(e.starts_with("self-tuning design failed: "), "{e}");
        let mut bad = m;
        bad.a[(0, 0)] = f64::NAN;
        let e = PreviewController::synthesize(&bad, &LqrWeights::default()).unwrap_err();
        assert!(e.starts_with("self-tuning design failed: "), "{e}");
    }

    /// Kint_ch(ξ) straight from its formula with a matrix exponential.
    fn direct_kint(c: &PreviewController, v: f64, ch: usize, xi: f64) -> [f64; 2] {
        let e = (c.closed_loop().transpose() * (xi / v)).exp() * c.road_costate.column(ch);
        let k = c.antiderivative_map * e * v;
        [k[0], k[1]]
    }

    #[test]
    fn kernel_table_matches_the_matrix_exponential() {
        let (_, _, mut c) = design(VehicleParams::default(), LqrWeights::default());
        let wheelbase = 2.7;
        let mut worst: f64 = 0.0;
        for kmh in [20.0, 40.0, 80.0, 3.6] {
            let v = kmh / 3.6;
            c.set_preview(v, 1.0, wheelbase);
            let t = &c.table;
            let mut scale: f64 = 0.0;
            let mut err: f64 = 0.0;
            for ch in 0..2 {
                // Cell midpoints and quarter points: where the Hermite error peaks.
                let cells = (t.window[ch] / t.step) as usize;
                for j in (0..cells).step_by(7) {
                    for frac in [0.25, 0.5, 0.8] {
                        let xi = (j as f64 + frac) * t.step;
                        let got = t.antiderivative(ch, xi);
                        let exact = direct_kint(&c, v, ch, xi);
                        for i in 0..2 {
                            scale = scale.max(exact[i].abs());
                            err = err.max((got[i] - exact[i]).abs());
                        }
                    }
                }
            }
            worst = worst.max(err / scale);
        }
        // Design target (λh/V)⁴/384 ≈ 1e-10 per mode; 1e-9 of the kernel's largest value.
        assert!(worst < 1e-9, "relative kernel error {worst:e}");
    }

    /// u_ff by Simpson's rule on the DESIGN §3.3 time integral, each road segment on its own
    /// (the integrand jumps where the slope does), with a matrix exponential at every point.
    fn brute_force_feedforward(
        c: &PreviewController,
        m: &RelativeModel,
        w: &LqrWeights,
        road: &Road,
        v: f64,
        front: f64,
    ) -> [f64; 2] {
        let (r_inv, _, _) = cost_matrices(m, w);
        let pe = c.riccati_solution() * m.e;
        let wheelbase = 2.7;
        let mut g = SVector::<f64, 8>::zeros();
        for (ch, tp) in [(0, 1.0 / v), (1, (1.0 + wheelbase) / v)] {
            let x_ch = front - if ch == 0 { 0.0 } else { wheelbase };
            let integrand = |tau: f64| -> SVector<f64, 8> {
                let (_, slope) = road.height_and_slope(x_ch + v * tau);
                (c.closed_loop().transpose() * tau).exp() * pe.column(ch) * (v * slope)
            };
            let d = road.distances();
            let mut cuts: Vec<f64> = vec![0.0];
            cuts.extend(
                d.iter()
                    .map(|x| (x - x_ch) / v)
                    .filter(|&t| t > 0.0 && t < tp),
            );
            cuts.push(tp);
            for s in cuts.windows(2) {
                let (a, b) = (s[0], s[1]);
                let mid = 0.5 * (a + b);
                // Evaluate inside the segment: its slope, not the neighbour's at the ends.
                let fa = {
                    let (_, sl) = road.height_and_slope(x_ch + v * mid);
                    (c.closed_loop().transpose() * a).exp() * pe.column(ch) * (v * sl)
                };
                let fb = {
                    let (_, sl) = road.height_and_slope(x_ch + v * mid);
                    (c.closed_loop().transpose() * b).exp() * pe.column(ch) * (v * sl)
                };
                g += (fa + integrand(mid) * 4.0 + fb) * ((b - a) / 6.0);
            }
        }
        let u = -(r_inv * m.b.transpose()) * g;
        [u[0], u[1]]
    }

    #[test]
    fn feedforward_matches_quadrature_on_the_paper_bump() {
        let weights = LqrWeights::default();
        let (_, m, mut c) = design(VehicleParams::default(), weights);
        let road = Road::paper_bump();
        for kmh in [20.0, 40.0, 80.0] {
            let v = kmh / 3.6;
            c.set_preview(v, 1.0, 2.7);
            let mut peak: f64 = 0.0;
            let mut err: f64 = 0.0;
            for front in [0.25, 0.7, 1.3, 4.0] {
                let got = c.feedforward(&road, front);
                let exact = brute_force_feedforward(&c, &m, &weights, &road, v, front);
                for i in 0..2 {
                    peak = peak.max(exact[i].abs());
                    err = err.max((got[i] - exact[i]).abs());
                }
            }
            assert!(
                peak > 100.0,
                "the positions must see the bump: peak {peak} N"
            );
            assert!(
                err <= 1e-9 * peak,
                "{kmh} km/h: error {err:e} N of peak {peak:e} N"
            );
        }
    }

    #[test]
    fn feedforward_is_zero_on_a_flat_road_and_at_standstill() {
        let (_, _, mut c) = design(VehicleParams::default(), LqrWeights::default());
        assert_eq!(
            c.feedforward(&Road::paper_bump(), 0.5),
            [0.0; 2],
            "before set_preview"
        );
        c.set_preview(40.0 / 3.6, 1.0, 2.7);
        let level = Road::parse("distance_m,height_m\n0,0.3\n5,0.3\n", "t").unwrap();
        for front in [-10.0, 0.0, 0.5, 1.3, 4.0, 20.0] {
            assert_eq!(c.feedforward(&Road::flat(), front), [0.0; 2]);
            assert_eq!(c.feedforward(&level, front), [0.0; 2]);
        }
        // Past the bump, and with the bump wholly behind the rear wheel: nothing ahead.
        assert_eq!(c.feedforward(&Road::paper_bump(), 4.5), [0.0; 2]);
        assert_ne!(c.feedforward(&Road::paper_bump(), 0.7), [0.0; 2]);
        for v in [0.0, 1e-10, -3.0, f64::NAN] {
            c.set_preview(v, 1.0, 2.7);
            assert_eq!(c.feedforward(&Road::paper_bump(), 0.7), [0.0; 2], "V = {v}");
            assert_eq!(c.kernel_nodes(), 0);
        }
        assert_eq!(c.feedforward(&Road::paper_bump(), f64::NAN), [0.0; 2]);
    }

    #[test]
    fn feedforward_on_a_ramp_has_the_closed_form() {
        // A ramp of slope s under the whole of both windows gives
        // u_ff = s·Σ_ch (Kint_ch(Lp_ch) − Kint_ch(0)), evaluated here by matrix exponential.
        let (_, _, mut c) = design(VehicleParams::default(), LqrWeights::default());
        let v = 15.0;
        c.set_preview(v, 1.0, 2.7);
        let ramp = Road::parse("distance_m,height_m\n-10,0\n10,0.2\n", "t").unwrap();
        let s = 0.01;
        let mut expect = [0.0; 2];
        for (ch, lp) in [(0, 1.0), (1, 3.7)] {
            let (k0, k1) = (direct_kint(&c, v, ch, 0.0), direct_kint(&c, v, ch, lp));
            for i in 0..2 {
                expect[i] += s * (k1[i] - k0[i]);
            }
        }
        let got = c.feedforward(&ramp, 2.0);
        for i in 0..2 {
            // Only the kernel table's error (≤1e-10 of its size, see the kernel test) remains.
            assert!(
                (got[i] - expect[i]).abs() <= 1e-9 * expect[i].abs(),
                "{got:?} vs {expect:?}"
            );
        }
    }

    #[test]
    fn feedforward_gradient_matches_finite_differences() {
        let (_, _, mut c) = design(VehicleParams::default(), LqrWeights::default());
        let road = Road::paper_bump();
        c.set_preview(40.0 / 3.6, 1.0, 2.7);
        for front in [0.2503, 0.7004, 1.3002, 3.9996] {
            let (u, du) = c.feedforward_with_gradient(&road, front);
            assert_eq!(u, c.feedforward(&road, front));
            // Central difference over ±0.1 µm: these positions keep every window edge off the
            // 1 mm breakpoints, so u is smooth there. Its rounding (~1e-13·u/δ) and the cubic's
            // derivative error ~(λh/V)³ are both ~1e-7 of the ~1e3 N/m scale; measured ≤1e-7.
            let delta = 1e-7;
            let (up, um) = (
                c.feedforward(&road, front + delta),
                c.feedforward(&road, front - delta),
            );
            for i in 0..2 {
                let fd = (up[i] - um[i]) / (2.0 * delta);
                assert!(
                    (du[i] - fd).abs() <= 1e-6 * fd.abs().max(1e3),
                    "{front} {i}: {} vs {fd}",
                    du[i]
                );
            }
        }
    }

    /// The DESIGN §3.3 cost of driving over `road` at `v` (m/s) under u = −K·xr (+ u_ff if
    /// `preview`), with RK4 on the absolute equations of motion, unsaturated.
    fn bump_cost(car: &HalfCar, c: &PreviewController, road: &Road, v: f64, preview: bool) -> f64 {
        let wb = car.params.wheelbase();
        let w = LqrWeights::default();
        let f = |x: &MechState, s: f64| -> (MechState, f64) {
            let (y1, s1) = road.height_and_slope(s);
            let (y2, s2) = road.height_and_slope(s - wb);
            let ri = RoadInput {
                height: [y1, y2],
                rate: [v * s1, v * s2],
            };
            let xr = car.relative_state(x, &ri);
            let u = if preview {
                c.demand(&xr, road, s, v)
            } else {
                let fb = -(c.gain() * xr);
                [fb[0], fb[1]]
            };
            let dx = car.derivative(x, &Forces::from(u), &ri, 0.0);
            let cost = w.heave_acceleration * dx[4].powi(2)
                + w.pitch_acceleration * dx[5].powi(2)
                + w.suspension_deflection * (xr[0].powi(2) + xr[1].powi(2))
                + w.tire_deflection * (xr[2].powi(2) + xr[3].powi(2))
                + w.actuator_force * (u[0].powi(2) + u[1].powi(2));
            (dx, cost)
        };
        // |λ|max·dt = 0.05: RK4 is accurate to ~1e-6 here, far below the gaps tested.
        let dt = 1e-3;
        let (mut x, mut s, mut j) = (MechState::zeros(), 0.0, 0.0);
        for _ in 0..3000 {
            let (k1, c1) = f(&x, s);
            let (k2, c2) = f(&(x + k1 * (dt / 2.0)), s + v * dt / 2.0);
            let (k3, c3) = f(&(x + k2 * (dt / 2.0)), s + v * dt / 2.0);
            let (k4, c4) = f(&(x + k3 * dt), s + v * dt);
            x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (dt / 6.0);
            j += (c1 + 2.0 * c2 + 2.0 * c3 + c4) * (dt / 6.0);
            s += v * dt;
        }
        j
    }

    #[test]
    fn preview_lowers_the_design_cost_on_the_bump() {
        // Feedback alone is one of the policies the preview law optimises over, so adding the
        // preview must lower J; a sign or offset error in u_ff raises it. Measured ratios at
        // dt = 0.1 ms: 0.75 (20 km/h), 0.87 (40), 0.89 (80).
        let car = HalfCar::new(VehicleParams::default());
        let (_, _, mut c) = design(VehicleParams::default(), LqrWeights::default());
        let road = Road::paper_bump();
        for kmh in [20.0, 40.0, 80.0] {
            let v = kmh / 3.6;
            c.set_preview(v, 1.0, car.params.wheelbase());
            let with = bump_cost(&car, &c, &road, v, true);
            let without = bump_cost(&car, &c, &road, v, false);
            assert!(
                with < 0.95 * without,
                "{kmh} km/h: J {with} with preview, {without} without"
            );
        }
    }

    #[test]
    fn set_preview_reuses_its_table() {
        let (_, _, mut c) = design(VehicleParams::default(), LqrWeights::default());
        c.set_preview(20.0, 1.0, 2.7);
        let (ptr, nodes) = (c.table.nodes[1].as_ptr(), c.kernel_nodes());
        let before = c.feedforward(&Road::paper_bump(), 0.9);
        c.set_preview(20.0, 1.0, 2.7);
        assert_eq!((c.table.nodes[1].as_ptr(), c.kernel_nodes()), (ptr, nodes));
        // Another speed with the same grid size retabulates in place.
        c.set_preview(25.0, 1.0, 2.7);
        assert_eq!((c.table.nodes[1].as_ptr(), c.kernel_nodes()), (ptr, nodes));
        assert_ne!(c.feedforward(&Road::paper_bump(), 0.9), before);
        c.set_preview(20.0, 1.0, 2.7);
        assert_eq!(c.feedforward(&Road::paper_bump(), 0.9), before);
        // Crawling speed: the grid is capped, and the result stays finite.
        c.set_preview(0.01, 1.0, 2.7);
        assert_eq!(c.kernel_nodes(), MAX_NODES);
        assert!(
            c.feedforward(&Road::paper_bump(), 0.999)
                .iter()
                .all(|u| u.is_finite())
        );
        c.set_preview(1e-8, 1.0, 2.7);
        assert!(
            c.feedforward(&Road::paper_bump(), 0.999)
                .iter()
                .all(|u| u.is_finite())
        );
    }

    /// u_ff from its per-breakpoint sum with a matrix exponential for every kernel value.
    fn direct_feedforward(c: &PreviewController, road: &Road, v: f64, front: f64) -> [f64; 2] {
        let (d, slope, change) = (road.distances(), road.slopes(), road.slope_changes());
        let n = d.len();
        let slope_before = |k: usize| if k >= 1 && k < n { slope[k - 1] } else { 0.0 };
        let mut u = [0.0; 2];
        for (ch, (offset, window)) in [(0.0, 1.0), (2.7, 3.7)].into_iter().enumerate() {
            let lo = front - offset;
            let hi = lo + window;
            let start = d.partition_point(|&x| x <= lo);
            let end = d.partition_point(|&x| x < hi);
            for j in start..end {
                let k = direct_kint(c, v, ch, d[j] - lo);
                for i in 0..2 {
                    u[i] -= change[j] * k[i];
                }
            }
            let (k0, k1) = (direct_kint(c, v, ch, 0.0), direct_kint(c, v, ch, window));
            for i in 0..2 {
                u[i] += slope_before(end) * k1[i] - slope_before(start) * k0[i];
            }
        }
        u
    }

    #[test]
    fn block_sums_match_the_direct_sum() {
        let (_, _, mut c) = design(VehicleParams::default(), LqrWeights::default());
        // Besides the bump, an irregular road: uneven spacing from 0.5 mm to 0.8 m, a wavy
        // profile with 2 mm of roughness on it.
        let mut csv = String::from("distance_m,height_m\n-3,0\n");
        let mut x: f64 = 0.0;
        for i in 0..400 {
            let i = f64::from(i);
            x += 0.0005 + 0.02 * (i * 0.91).sin().abs() + if i % 97.0 == 0.0 { 0.8 } else { 0.0 };
            let y = 0.05 * (3.0 * x).sin() + 0.002 * (i * 0.37).sin();
            csv.push_str(&format!("{x},{y}\n"));
        }
        let rough = Road::parse(&csv, "t").unwrap();
        let mut worst = [0.0f64; 2];
        for kmh in [10.0, 20.0, 40.0, 80.0, 150.0] {
            let v = kmh / 3.6;
            for road in [Road::paper_bump(), rough.clone()] {
                let (mut err, mut err_rate, mut peak, mut peak_rate) =
                    (0.0f64, 0.0f64, 0.0f64, 0.0f64);
                for i in 0..40 {
                    let front = -0.5 + (x + 1.0) * (f64::from(i) + 0.37) / 40.0;
                    let exact = direct_feedforward(&c, &road, v, front);
                    // The gradient against the kernel table's, which the finite-difference test
                    // checks.
                    c.set_preview(v, 1.0, 2.7);
                    c.blocks.key = None;
                    let (_, rate) = c.feedforward_with_gradient(&road, front);
                    c.set_preview_on(&road, v, 1.0, 2.7);
                    assert!(c.blocks.key.is_some(), "{kmh} km/h: no block sums");
                    let (u, du) = c.feedforward_with_gradient(&road, front);
                    assert_eq!(u, c.feedforward(&road, front));
                    // Prepared for a front wheel far before the road: no block sums, one row
                    // lookup per breakpoint instead (prepared block sums would be kept).
                    c.blocks.key = None;
                    c.set_preview_along(&road, v, 1.0, 2.7, (-90.0, -89.0));
                    assert!(c.blocks.key.is_some() && !c.blocks.prefix_valid);
                    let (u2, du2) = c.feedforward_with_gradient(&road, front);
                    for i in 0..2 {
                        peak = peak.max(exact[i].abs());
                        peak_rate = peak_rate.max(rate[i].abs());
                        err = err
                            .max((u[i] - exact[i]).abs())
                            .max((u2[i] - exact[i]).abs());
                        err_rate = err_rate
                            .max((du[i] - rate[i]).abs())
                            .max((du2[i] - rate[i]).abs());
                    }
                }
                assert!(peak > 100.0, "{kmh} km/h: the positions must see the road");
                worst = [worst[0].max(err / peak), worst[1].max(err_rate / peak_rate)];
            }
        }
        eprintln!(
            "block sums: u_ff error {:e}, gradient {:e}",
            worst[0], worst[1]
        );
        // As for the kernel table: 1e-9 of the peak; gradients agree as the cubics' slopes do.
        assert!(worst[0] < 1e-9 && worst[1] < 1e-6, "{worst:?}");
    }

    #[test]
    fn past_the_last_slope_change_the_feed_forward_is_the_straight_roads() {
        // A bump, a climb of 2 % and a level stretch to the table's end at 60 m: past the
        // last slope change (30 m) both windows see one level road.
        let (_, _, mut c) = design(VehicleParams::default(), LqrWeights::default());
        let road = Road::parse(
            "distance_m,height_m\n0,0\n1,0\n1.2,0.05\n1.4,0\n2,0\n30,0.56\n60,0.56\n",
            "t",
        )
        .unwrap();
        let v = 40.0 / 3.6;
        c.set_preview_on(&road, v, 1.0, 2.7);
        let (mut fast, mut peak) = (0, 0.0f64);
        for i in 0..200 {
            // From before the bump to past the table's end, both windows included.
            let front = -1.0 + 0.33 * f64::from(i);
            let u = c.feedforward(&road, front);
            let full = c
                .window_sums::<false>(&road, front, None, &mut no_hints())
                .0;
            // The shortcut sums what the block sums sum, in their order: to the last bit.
            assert_eq!(u, full, "at {front} m");
            fast += usize::from(c.past_the_rough(&road, front, None).is_some());
            let exact = direct_feedforward(&c, &road, v, front);
            for k in 0..2 {
                peak = peak.max(exact[k].abs());
                // As `block_sums_match_the_direct_sum`: 1e-9 of a feed-forward of 1 kN.
                assert!(
                    (u[k] - exact[k]).abs() <= 1e-6,
                    "{front} m: {u:?} vs {exact:?}"
                );
            }
        }
        // From 32.7 m on (the rear window past the last change at 30 m) to 64.7 m: 97
        // positions (past the table's end both windows add nothing).
        assert_eq!(fast, 97, "the straight-road path's positions");
        assert!(
            peak > 100.0,
            "the bump and the climb have a feed-forward: {peak} N"
        );
        assert_eq!(c.past_the_rough(&road, f64::NAN, None), None);
        assert_eq!(c.feedforward(&road, f64::NAN), [0.0; 2]);
    }

    #[test]
    fn feedforward_follows_a_ramping_speed_within_the_band() {
        // Block sums built once for a ramp's range of speeds, then evaluated at speeds across
        // it, against the per-breakpoint sum with a matrix exponential per kernel value at that
        // exact speed. SPEED_BAND's bound is 1e-8 of the peak (truncation of the Taylor series
        // carried back over a block) on top of the 1e-9 of the tables.
        let (_, _, mut c) = design(VehicleParams::default(), LqrWeights::default());
        let road = Road::paper_bump();
        let everywhere = (f64::NEG_INFINITY, f64::INFINITY);
        let (mut worst, mut unfollowed) = (0.0f64, 0.0f64);
        for (first, rate) in [(8.0, 1.0), (40.0 / 3.6, -1.0), (25.0, 1.0)] {
            // A substep's worth of speeds and then the next ones the same build serves.
            let last = first * (1.0 + rate * 0.8 * SPEED_BAND);
            c.set_preview_between(&road, (first, first + rate * 1e-5), 1.0, 2.7, everywhere);
            let built = c.blocks.speed;
            c.set_preview_between(&road, (first, last), 1.0, 2.7, everywhere);
            assert_eq!(c.blocks.speed, built, "the ramp stays within one build");
            assert!(c.blocks.prefix_valid);
            let mut peak = 0.0f64;
            for s in 0..3 {
                let v = first + (last - first) * f64::from(s) / 2.0;
                for i in 0..8 {
                    let front = 0.05 + 4.2 * (f64::from(i) + 0.31) / 8.0;
                    let exact = direct_feedforward(&c, &road, v, front);
                    let got = c.feedforward_at(&road, front, v);
                    let stale = c.feedforward(&road, front);
                    for k in 0..2 {
                        peak = peak.max(exact[k].abs());
                        worst = worst.max((got[k] - exact[k]).abs() / peak.max(1.0));
                        unfollowed = unfollowed.max((stale[k] - exact[k]).abs() / peak.max(1.0));
                    }
                }
            }
            assert!(peak > 100.0, "the positions must see the bump");
        }
        eprintln!(
            "feed-forward at a ramping speed: error {worst:e} of the peak, {unfollowed:e} at the build speed"
        );
        assert!(worst < 1e-8, "{worst:e}");
        // The test can tell: held at the build speed, u_ff misses by far more.
        assert!(unfollowed > 100.0 * worst, "{unfollowed:e} vs {worst:e}");
    }

    #[test]
    fn block_sums_follow_speed_and_fall_back_when_unusable() {
        let (_, _, mut c) = design(VehicleParams::default(), LqrWeights::default());
        let road = Road::paper_bump();
        c.set_preview_on(&road, 20.0, 1.0, 2.7);
        let at20 = c.feedforward(&road, 0.9);
        let table = Arc::as_ptr(c.rows.as_ref().unwrap());
        // A faster speed and back: the row table is reused, the result is reproduced.
        c.set_preview_on(&road, 25.0, 1.0, 2.7);
        assert_ne!(c.feedforward(&road, 0.9), at20);
        c.set_preview_on(&road, 20.0, 1.0, 2.7);
        assert_eq!(c.feedforward(&road, 0.9), at20);
        assert_eq!(Arc::as_ptr(c.rows.as_ref().unwrap()), table);
        // set_preview at another speed drops the block sums; at the same speed it keeps them.
        c.set_preview(20.0, 1.0, 2.7);
        assert!(c.blocks.key.is_some());
        c.set_preview(21.0, 1.0, 2.7);
        assert!(c.blocks.key.is_none());
        // Standstill previews nothing; a crawl falls back to the kernel table.
        for v in [0.0, 1e-10, -3.0, f64::NAN] {
            c.set_preview_on(&road, v, 1.0, 2.7);
            assert_eq!(c.feedforward(&road, 0.7), [0.0; 2], "V = {v}");
        }
        c.set_preview_on(&road, 0.01, 1.0, 2.7);
        assert!(c.blocks.key.is_none());
        assert_eq!(c.kernel_nodes(), MAX_NODES);
        assert!(c.feedforward(&road, 0.999).iter().all(|u| u.is_finite()));
        let level = Road::parse("distance_m,height_m\n0,0.3\n5,0.3\n", "t").unwrap();
        c.set_preview_on(&level, 10.0, 1.0, 2.7);
        assert!(c.blocks.key.is_some());
        for front in [-10.0, 0.0, 0.5, 1.3, 4.0, 20.0] {
            assert_eq!(c.feedforward(&level, front), [0.0; 2]);
        }
    }
}
