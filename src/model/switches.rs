//! The semi-active law inside exact steps (see [`super`]): the switching functions a step
//! keeps the signs of, and the location of a switch where one changes sign inside a step, on
//! the Taylor series of the stretch, so that the step stays exact across it.

use super::*;

/// Most switches of the semi-active law one step locates ([`ExactStepper::across_switches`]);
/// a step with more takes the RK4 substeps.
pub(super) const MAX_SWITCHES: usize = 4;

/// Longest interval a stretch's switching functions are sampled on before a switch is
/// bracketed, s (a 1 ms stretch: 8 intervals; a 90 µs piece of the bump: 1).
pub(super) const SAMPLE_SPACING: f64 = 125e-6;

/// The Taylor series of one stretch kept term by term: z(θ) = Σ `terms[n]`·θ^n for θ ∈ [0, 1]
/// (θ = t / length), and the coefficients of z̈, a_w, the demands and the relative
/// velocities in θ.
#[derive(Debug, Clone)]
pub(super) struct Series {
    terms: [[f64; AUGMENTED]; TAYLOR_TERMS + 1],
    /// Terms of the state kept (the last one negligible).
    states: usize,
    /// Coefficients of the signals kept.
    used: usize,
    heave: [f64; TAYLOR_TERMS],
    weighted: [f64; TAYLOR_TERMS],
    /// [d1, d2, v1, v2].
    signals: [[f64; TAYLOR_TERMS]; 4],
    /// The switching functions and demands under the stretch's dampings, term by term (the
    /// first `used` set by [`Series::set_lanes`]).
    lanes: Lanes,
}

impl Series {
    /// The state at the stretch's end, θ = 1: the terms summed as [`Series::state_at`] sums
    /// them, without its multiplications by 1 (exact), so to the same bits.
    #[inline]
    pub(super) fn end_state(&self) -> [f64; AUGMENTED] {
        let mut z = self.terms[self.states - 1];
        for term in self.terms[..self.states - 1].iter().rev() {
            for (zi, ti) in z.iter_mut().zip(term) {
                *zi += ti;
            }
        }
        z
    }

    /// The state at θ.
    #[inline]
    pub(super) fn state_at(&self, theta: f64) -> [f64; AUGMENTED] {
        let mut z = self.terms[self.states - 1];
        for term in self.terms[..self.states - 1].iter().rev() {
            for (zi, ti) in z.iter_mut().zip(term) {
                *zi = *zi * theta + ti;
            }
        }
        z
    }

    /// Adds the comfort integrals over [0, θ·length] to `sums` ([`add_comfort`]).
    #[inline]
    pub(super) fn add_comfort(&self, sums: &mut [f64; 3], theta: f64, length: f64) {
        let used = self.used;
        add_comfort(
            sums,
            &self.heave[..used],
            &self.weighted[..used],
            theta,
            length,
        );
    }

    /// Sets [`Series::lanes`] from the signals for the dampings `c` (N·s/m).
    pub(super) fn set_lanes(&mut self, c: [f64; 2]) {
        let [d1, d2, v1, v2] = &self.signals;
        for (n, term) in self.lanes.terms[..self.used].iter_mut().enumerate() {
            let s = Switching::values(c, &[d1[n], d2[n]], &[v1[n], v2[n]]);
            term[..6].copy_from_slice(&s);
            term[DEMAND_LANE] = d1[n];
            term[DEMAND_LANE + 1] = d2[n];
        }
    }

    /// A buffer for a series (allocated with the instance: 11 kB).
    pub(super) fn buffer() -> Box<Self> {
        Box::new(Self {
            terms: [[0.0; AUGMENTED]; TAYLOR_TERMS + 1],
            states: 0,
            used: 0,
            heave: [0.0; TAYLOR_TERMS],
            weighted: [0.0; TAYLOR_TERMS],
            signals: [[0.0; TAYLOR_TERMS]; 4],
            lanes: Lanes {
                terms: [[0.0; 8]; TAYLOR_TERMS],
            },
        })
    }
}

/// The Taylor series of `length` s from `z` under the generator `g`, kept term by term in
/// `out` until a term is below [`TAYLOR_TOLERANCE`] of every state's largest; None when that
/// takes more than [`TAYLOR_TERMS`]. Columns that are 0 in every term are skipped: the
/// costate's when none is carried, the inputs' from the third term on (they are affine).
pub(super) fn fill_series(
    g: &Generator,
    fma: bool,
    length: f64,
    z: &[f64; AUGMENTED],
    damping: [f64; 2],
    out: &mut Series,
) -> Option<()> {
    #[cfg(target_arch = "x86_64")]
    if fma {
        // SAFETY: `fma` is true only where the running CPU reported AVX2 and FMA.
        return unsafe { fill_series_avx(g, (length, z, damping), out) };
    }
    fill_series_body(g, fma, (length, z, damping), out)
}

/// [`fill_series`] compiled for AVX2 and FMA: the terms' kernel inlines into it and its
/// per-state loops run 4 wide (nothing fused that the portable body does not fuse).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn fill_series_avx(g: &Generator, stretch: Stretch, out: &mut Series) -> Option<()> {
    fill_series_body(g, true, stretch, out)
}

/// A stretch a series is summed for: its length (s), the state at its start and the dampings
/// [c_min, c_max] (N·s/m) its switching functions are formed with.
type Stretch<'a> = (f64, &'a [f64; AUGMENTED], [f64; 2]);

/// The body of [`fill_series`].
#[inline(always)]
fn fill_series_body(
    g: &Generator,
    fma: bool,
    (length, z, damping): Stretch,
    out: &mut Series,
) -> Option<()> {
    let carried = !all_zero(&z[COSTATE..]);
    let inputs = !all_zero(&z[ROAD_HEIGHT..BASE]);
    out.terms[0] = *z;
    let mut largest = z.map(f64::abs);
    let mut acc = [0.0; TAYLOR_ALL];
    for n in 0..TAYLOR_TERMS {
        let term = &out.terms[n];
        // The first term takes every row (the inputs' give the second term's input part),
        // the later ones the rows of the moving states and the signals (and the costate's).
        match (n, carried) {
            (0, true) => combine_into::<TAYLOR_ALL, AUGMENTED>(g, term, fma, &mut acc),
            (0, false) => combine_into::<TAYLOR_ALL, BASE>(g, term, fma, &mut acc),
            (1, true) => combine_into::<TAYLOR_ROWS, AUGMENTED>(g, term, fma, &mut acc),
            (_, true) => combine_costate_into::<TAYLOR_ROWS>(g, term, fma, &mut acc),
            (1, false) if inputs => combine_into::<TAYLOR_PLAIN, BASE>(g, term, fma, &mut acc),
            _ => combine_into::<TAYLOR_PLAIN, ROAD_HEIGHT>(g, term, fma, &mut acc),
        }
        out.heave[n] = acc[TAYLOR_HEAVE];
        out.weighted[n] = acc[TAYLOR_WEIGHTED];
        out.signals[0][n] = acc[TAYLOR_DEMAND];
        out.signals[1][n] = acc[TAYLOR_DEMAND + 1];
        out.signals[2][n] = acc[TAYLOR_VELOCITY];
        out.signals[3][n] = acc[TAYLOR_VELOCITY + 1];
        let scale = length / (n + 1) as f64;
        let mut going = false;
        let next = &mut out.terms[n + 1];
        // Runs of fixed length without a branch per state, so that they vectorise.
        let mut add = |states: std::ops::Range<usize>, rows: std::ops::Range<usize>| {
            for (i, &rate) in states.zip(&acc[rows]) {
                let t = rate * scale;
                next[i] = t;
                largest[i] = largest[i].max(t.abs());
                going |= t.abs() > TAYLOR_TOLERANCE * largest[i];
            }
        };
        add(0..ROAD_HEIGHT, 0..ROAD_HEIGHT);
        if n == 0 {
            add(ROAD_HEIGHT..BASE, TAYLOR_INPUTS..TAYLOR_ALL);
        }
        if carried {
            add(COSTATE..AUGMENTED, TAYLOR_COSTATE..TAYLOR_COSTATE + 8);
        } else {
            next[COSTATE..].fill(0.0);
        }
        if n > 0 {
            next[ROAD_HEIGHT..BASE].fill(0.0);
        }
        if !going {
            out.used = n + 1;
            out.states = n + 2;
            out.set_lanes(damping);
            return Some(());
        }
    }
    None
}

/// Where the switching functions of a stretch first change sign.
pub(super) enum Crossing {
    /// Nowhere in the stretch: its law holds to its end.
    None,
    /// Function `index` changes sign just before θ (s at θ has the new sign).
    At { theta: f64, index: usize },
}

/// The checks of a semi-active step: the signs its switching functions v, d + c_min·v and
/// d + c_max·v keep from the step's start (the region pair of the whole step), the dampings
/// [c_min, c_max] (N·s/m) and the bound on |d| (N), or on c·|v| for a corner off its demand
/// ([`Switching::clear_over`]).
#[derive(Debug, Clone, Copy)]
pub(super) struct Switching {
    pub(super) damping: [f64; 2],
    pub(super) signs: [f64; 6],
    pub(super) bound: f64,
}

impl Switching {
    /// The checks of a step starting at demands `d` and relative velocities `v`.
    pub(super) fn new(damping: [f64; 2], d: &[f64], v: &[f64], bound: f64) -> Self {
        let signs = Self::values(damping, d, v).map(f64::signum);
        Self {
            damping,
            signs,
            bound,
        }
    }

    /// The switching functions [v1, v2, d1 + c_min·v1, d2 + c_min·v2, d1 + c_max·v1, d2 +
    /// c_max·v2].
    #[inline(always)]
    pub(super) fn values(c: [f64; 2], d: &[f64], v: &[f64]) -> [f64; 6] {
        [
            v[0],
            v[1],
            d[0] + c[0] * v[0],
            d[1] + c[0] * v[1],
            d[0] + c[1] * v[0],
            d[1] + c[1] * v[1],
        ]
    }

    /// Whether at an end of a sub-interval the demands `d` stay within the bound and every
    /// switching function keeps its sign, clear of 0 by `margin` (and |v| ≥ 1e-9 m/s, so the
    /// projection's rule for tiny v cannot apply there; between the ends a dip below 1e-9 m/s
    /// changes the force by under c_max·1e-9 N). The demand's own bending bound, |d̈| ≤
    /// |(d + c_min·v)¨| + c_min·|v̈|, keeps it within the bound between the ends too.
    #[inline(always)]
    pub(super) fn clear(&self, d: &[f64], v: &[f64], margin: &[f64; 6]) -> bool {
        (0..2).all(|i| self.within(i, d, margin)) && self.keeps(d, v, margin)
    }

    /// Whether corner `i`'s demand `d` (N), with its bending margin from `margin`, is within
    /// the bound ([`Switching::clear`]).
    #[inline(always)]
    fn within(&self, i: usize, d: &[f64], margin: &[f64; 6]) -> bool {
        d[i].abs() + margin[2 + i] + self.damping[0] * margin[i] <= self.bound
    }

    /// Whether every switching function at demands `d` and relative velocities `v` keeps its
    /// sign clear of `margin` (and |v| ≥ 1e-9 m/s: see [`Switching::clear`]).
    #[inline(always)]
    fn keeps(&self, d: &[f64], v: &[f64], margin: &[f64; 6]) -> bool {
        let s = Self::values(self.damping, d, v);
        (0..6).all(|i| {
            let x = s[i] * self.signs[i];
            x > margin[i] && (i >= 2 || x >= 1e-9)
        })
    }

    /// Whether a sub-interval from demands and relative velocities `a` to `b` keeps its
    /// region pair where [`Switching::clear`] refuses an end for a demand past the bound:
    /// every switching function keeps its sign at both ends as there, and each corner either
    /// keeps |d| within the bound at both ends or is off its demand (softest or hardest) with
    /// c·|v| within it at both ends (c its region's damping, v's bending margin added). Such
    /// a corner's force −c·v does not read the demand, which the actuator saturates at ±L;
    /// and while c·|v| < L the saturated demand sat(d) lies on the same side of −c·v as d
    /// does (sat is the identity on (−L, L)), so the region the model takes from sat(d) is the
    /// one these signs give (softest: −sat(d)/v < c_min; hardest: −sat(d)/v > c_max, hence
    /// not softest). A corner on its demand needs |d| < L: its force is d.
    #[cold]
    #[inline(never)]
    pub(super) fn clear_over(
        &self,
        a: ([f64; 2], [f64; 2]),
        b: ([f64; 2], [f64; 2]),
        margin: &[f64; 6],
    ) -> bool {
        self.keeps(&a.0, &a.1, margin)
            && self.keeps(&b.0, &b.1, margin)
            && (0..2).all(|i| {
                (self.within(i, &a.0, margin) && self.within(i, &b.0, margin))
                    || self.holds(i, a.1[i], b.1[i], margin[i])
            })
    }

    /// Whether corner `i` is off its demand under these signs with c·(|v| + `margin_v`)
    /// within the bound at both relative velocities `va` and `vb` (m/s), c its region's
    /// damping: its region then does not depend on the demand's saturation in between (see
    /// [`Switching::clear_over`]).
    pub(super) fn holds(&self, i: usize, va: f64, vb: f64, margin_v: f64) -> bool {
        let c = match regions_of(&self.signs)[i] {
            Region::Demand => return false,
            Region::Softest => self.damping[0],
            Region::Hardest => self.damping[1],
        };
        c * (va.abs() + margin_v) <= self.bound && c * (vb.abs() + margin_v) <= self.bound
    }
}

/// Σ c_n·θ^n.
#[inline(always)]
pub(super) fn horner(c: &[f64], theta: f64) -> f64 {
    c.iter().rev().fold(0.0, |p, &x| p * theta + x)
}

/// Σ n(n−1)·|c_n|: a bound on |p''(θ)| over θ ∈ [0, 1] of the polynomial p = Σ c_n·θ^n.
pub(super) fn bending_bound(c: &[f64]) -> f64 {
    debug_assert!(
        c.len() <= TAYLOR_TERMS,
        "a series keeps at most TAYLOR_TERMS terms"
    );
    c.iter().zip(&BENDING).map(|(x, k)| k * x.abs()).sum()
}

/// n(n−1) for n = 0, 1, …: the factors of [`bending_bound`], worked out once (an integer
/// product and its conversion per coefficient cost as much as the sum).
const BENDING: [f64; TAYLOR_TERMS] = {
    let mut k = [0.0; TAYLOR_TERMS];
    let mut n = 2;
    while n < TAYLOR_TERMS {
        k[n] = (n * (n - 1)) as f64;
        n += 1;
    }
    k
};

/// The region pair of the semi-active damper from the signs of its switching functions
/// ([`Switching::values`]): −d/v < c_min where d + c_min·v has the sign of v, −d/v > c_max
/// where d + c_max·v has the other (as [`region`] decides it for |v| ≥ 1e-9 m/s).
pub(super) fn regions_of(signs: &[f64; 6]) -> [Region; 2] {
    [0, 1].map(|i| {
        if signs[2 + i] * signs[i] > 0.0 {
            Region::Softest
        } else if signs[4 + i] * signs[i] < 0.0 {
            Region::Hardest
        } else {
            Region::Demand
        }
    })
}

/// The demands (N) and relative velocities (m/s) of the augmented state `z` under the
/// preview LQR `k`, and the region pair they put the semi-active damper with dampings `c` in.
pub(super) fn semi_active_start(
    car: &HalfCar,
    k: &Controller,
    c: [f64; 2],
    z: &[f64; AUGMENTED],
) -> ([f64; 2], [f64; 2], [Region; 2]) {
    let mech = MechState::from_fn(|i, _| z[i]);
    let road = RoadInput {
        height: [z[ROAD_HEIGHT], z[ROAD_HEIGHT + 1]],
        rate: [z[ROAD_RATE], z[ROAD_RATE + 1]],
    };
    let g = SVector::<f64, 8>::from_fn(|i, _| z[COSTATE + i]);
    let feedforward = Forces::new(z[FEEDFORWARD], z[FEEDFORWARD + 1]);
    let demand = feedforward + k.costate_force * g - k.gain * car.relative_state(&mech, &road);
    let v = relative_velocity(car, &z[..8]);
    let regions = [0, 1].map(|i| region(demand[i], v[i], c[0], c[1]));
    (demand.into(), v, regions)
}

/// Adds comfort increments.
pub(super) fn add_sums(sums: &mut [f64; 3], more: [f64; 3]) {
    for (s, m) in sums.iter_mut().zip(more) {
        *s += m;
    }
}

/// Where the switching functions of `series` under `switching` first change sign over the
/// stretch, or None where that cannot be decided: a demand beyond the bound at a sample, or a
/// function within its margin of 0 at one (the margin M = B·Δθ²/8 of its bending bound B over
/// the samples' spacing Δθ: a function beyond M at two neighbouring samples with one sign
/// keeps it between them). The function `fresh` has just changed sign at θ = 0: it is held to
/// leave 0 with its new sign at a rate its bending cannot undo before the first sample.
pub(super) fn first_crossing(
    series: &Series,
    switching: &Switching,
    fresh: [bool; 6],
    samples: usize,
    fma: bool,
) -> Option<Crossing> {
    #[cfg(target_arch = "x86_64")]
    if fma {
        // SAFETY: `fma` is true only where the running CPU reported AVX2 and FMA.
        return unsafe { first_crossing_avx(series, switching, fresh, samples) };
    }
    let _ = fma;
    first_crossing_body(series, switching, fresh, samples)
}

/// [`first_crossing`] compiled for AVX2: its eight lanes of Horner's rule run as two 4-wide
/// vectors (the same multiplies and adds, so the same bits).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn first_crossing_avx(
    series: &Series,
    switching: &Switching,
    fresh: [bool; 6],
    samples: usize,
) -> Option<Crossing> {
    first_crossing_body(series, switching, fresh, samples)
}

/// The body of [`first_crossing`].
#[inline(always)]
fn first_crossing_body(
    series: &Series,
    switching: &Switching,
    fresh: [bool; 6],
    samples: usize,
) -> Option<Crossing> {
    let lanes = &series.lanes;
    let used = series.used;
    let spacing = 1.0 / samples as f64;
    let mut margin = [0.0; 6];
    let bending = lanes.bending_bounds(used);
    for (m, b) in margin.iter_mut().zip(bending) {
        *m = b * spacing * spacing / 8.0;
    }
    // A function 0 throughout (a corner at rest) never switches: its force is 0 either way.
    let idle = lanes.idle(used);
    // A velocity leaving 0 may stay below the projection's 1e-9 m/s for a while: there the
    // law's force and the projection's differ by under c_max·1e-9 N, as between samples.
    let clear = |k: usize, value: f64| {
        let x = value * switching.signs[k];
        idle[k] || (x > margin[k] && (k >= 2 || fresh[k] || x >= 1e-9))
    };
    for k in 0..6 {
        if idle[k] {
            continue;
        }
        if fresh[k] {
            if !leaves_zero(
                &lanes.function(k, used)[..used],
                switching.signs[k],
                spacing,
            ) {
                return None;
            }
        } else if !clear(k, lanes.terms[0][k]) {
            return None;
        }
    }
    // Each gap between samples keeps its corners' demands within the bound at both ends, or
    // holds a corner off its demand by c·|v| ([`Switching::holds`], v's margin added).
    // The velocities are summed only where a demand is past the bound.
    let velocity = |i: usize, theta: f64| horner(&series.signals[2 + i][..used], theta);
    let within = |d: f64| d.abs() <= switching.bound;
    let mut before = lanes.at(used, 0.0);
    for j in 1..=samples {
        let (a, b) = ((j - 1) as f64 * spacing, j as f64 * spacing);
        let after = lanes.at(used, b);
        let kept = (0..2).all(|i| {
            (within(before[DEMAND_LANE + i]) && within(after[DEMAND_LANE + i]))
                || switching.holds(i, velocity(i, a), velocity(i, b), margin[i])
        });
        if !kept {
            return None;
        }
        let before = std::mem::replace(&mut before, after);
        let mut first: Option<(f64, usize)> = None;
        for k in 0..6 {
            let value = after[k];
            if !idle[k] && value * switching.signs[k] < 0.0 {
                let c = lanes.function(k, used);
                let sign = switching.signs[k];
                let f = |theta: f64| horner(&c[..used], theta) * sign;
                let hi = sign_change(f, (a, before[k] * sign), (b, value * sign));
                if first.is_none_or(|(t, _)| hi < t) {
                    first = Some((hi, k));
                }
            } else if !(idle[k] || value * switching.signs[k] > margin[k]) {
                // Past the start a relative velocity may sit below the projection's 1e-9 m/s
                // at a sample as it may between samples (under c_max·1e-9 N of force either
                // way): only its sign must be certain there.
                return None;
            }
        }
        if let Some((theta, index)) = first {
            return Some(Crossing::At { theta, index });
        }
    }
    Some(Crossing::None)
}

/// The point just past the sign change of `f` between `lo` (f ≥ 0 there) and `hi` (f < 0),
/// each given with its value: the bracket is narrowed until its ends are neighbouring
/// doubles, and its upper end returned (f < 0 there, f ≥ 0 at the double below). Regula
/// falsi with the Illinois rule (the end kept twice running has its value halved), which
/// converges superlinearly on these smooth polynomials, each point kept a few units in the
/// last place inside the bracket, and a bisection wherever that leaves no room or the
/// bracket failed to halve over two steps: a few evaluations where bisection takes about 50.
fn sign_change(f: impl Fn(f64) -> f64, lo: (f64, f64), hi: (f64, f64)) -> f64 {
    let ((mut lo, mut f_lo), (mut hi, mut f_hi)) = (lo, hi);
    let mut kept = 0i32;
    let mut width = hi - lo;
    for step in 0..200 {
        let half = 0.5 * (lo + hi);
        if half <= lo || half >= hi {
            break;
        }
        let mut mid = lo + f_lo / (f_lo - f_hi) * (hi - lo);
        if step % 2 == 1 {
            // Every second step the bracket must have halved, or the next point bisects.
            if hi - lo > 0.5 * width {
                mid = half;
            }
            width = hi - lo;
        }
        // At least a few units in the last place from either end: an end that has reached
        // the root draws the interpolation onto itself, and this step then lands the next
        // point just across it (Brent's minimum step).
        let least = 4.0 * f64::EPSILON * lo.abs().max(hi.abs());
        mid = mid.max(lo + least).min(hi - least);
        if !(mid > lo && mid < hi) {
            mid = half;
        }
        let value = f(mid);
        if value < 0.0 {
            (hi, f_hi) = (mid, value);
            if kept < 0 {
                f_lo *= 0.5;
            }
            kept = kept.min(0) - 1;
        } else {
            (lo, f_lo) = (mid, value);
            if kept > 0 {
                f_hi *= 0.5;
            }
            kept = kept.max(0) + 1;
        }
    }
    hi
}

/// Where the front demand's lane starts in [`Lanes`] (after the six switching functions).
const DEMAND_LANE: usize = 6;

/// The six switching functions and the two demands of a series, coefficient by coefficient:
/// `terms[n]` holds the eight coefficients of θ^n, so that one Horner pass evaluates all
/// eight at a sample with the same operations, in the same order, as eight passes would.
#[derive(Debug, Clone)]
struct Lanes {
    terms: [[f64; 8]; TAYLOR_TERMS],
}

impl Lanes {
    /// The eight polynomials at θ (switching functions, then the demands).
    #[inline(always)]
    fn at(&self, used: usize, theta: f64) -> [f64; 8] {
        let mut p = [0.0; 8];
        for term in self.terms[..used].iter().rev() {
            for (pi, ci) in p.iter_mut().zip(term) {
                *pi = *pi * theta + ci;
            }
        }
        p
    }

    /// The switching functions' bending bounds ([`bending_bound`]).
    fn bending_bounds(&self, used: usize) -> [f64; 6] {
        let mut b = [0.0; 6];
        for (term, k) in self.terms[..used].iter().zip(&BENDING) {
            for (bi, ci) in b.iter_mut().zip(term) {
                *bi += k * ci.abs();
            }
        }
        b
    }

    /// Which switching functions are 0 in every coefficient.
    fn idle(&self, used: usize) -> [bool; 6] {
        let mut idle = [true; 6];
        for term in &self.terms[..used] {
            for (i, ci) in idle.iter_mut().zip(term) {
                *i &= *ci == 0.0;
            }
        }
        idle
    }

    /// The coefficients of switching function `k` (the first `used` of them set).
    fn function(&self, k: usize, used: usize) -> [f64; TAYLOR_TERMS] {
        let mut c = [0.0; TAYLOR_TERMS];
        for (ci, term) in c.iter_mut().zip(&self.terms[..used]) {
            *ci = term[k];
        }
        c
    }
}

/// The first coefficient after the constant one that is not 0: s(θ) − s(0) ≈ c_m·θ^m near 0.
fn leading(c: &[f64]) -> Option<(usize, f64)> {
    c.iter()
        .enumerate()
        .skip(1)
        .find(|(_, x)| **x != 0.0)
        .map(|(m, x)| (m, *x))
}

/// Whether a function `c` that is 0 at θ = 0 (to rounding) leaves it with `sign` and keeps it up
/// to the first sample at `spacing`: on (0, w] it does if w·Σ_{n>m}|c_n| < |c_m| (then
/// |c_m·θ^m| outweighs the rest), and from w the points w·2^i up to the sample clear their
/// intervals' bending margins (B·Δθ²/8, each interval half the next).
fn leaves_zero(c: &[f64], sign: f64, spacing: f64) -> bool {
    let Some((m, lead)) = leading(c) else {
        return false;
    };
    if lead * sign <= 0.0 {
        return false;
    }
    let tail: f64 = c.iter().skip(m + 1).map(|x| x.abs()).sum();
    let bend = bending_bound(c);
    let mut point = spacing;
    for _ in 0..60 {
        if point * tail < lead.abs() {
            return true;
        }
        // [point/2, point] must keep the sign: both ends beyond its margin.
        let margin = bend * (0.5 * point) * (0.5 * point) / 8.0;
        let clear = |theta: f64| (horner(c, theta) - c[0]) * sign > margin;
        if !(clear(point) && clear(0.5 * point)) {
            return false;
        }
        point *= 0.5;
    }
    false
}

/// Marks in `fresh` the switching functions of `series` that start at 0 (a relative velocity
/// below the projection's 1e-9 m/s: a corner at rest) but move, and gives each the sign it
/// leaves 0 with (its leading term's); whether a sign changed (the region pair with it).
fn leaving_zero(series: &Series, switching: &mut Switching, fresh: &mut [bool; 6]) -> bool {
    let [d1, d2, v1, v2] = &series.signals;
    // The six functions' coefficients of θ^n, from the signals' (as Switching::values).
    let coefficients =
        |n: usize| Switching::values(switching.damping, &[d1[n], d2[n]], &[v1[n], v2[n]]);
    let start = coefficients(0);
    let mut changed = false;
    for (k, leaving) in fresh.iter_mut().enumerate() {
        let at_zero = if k < 2 {
            start[k].abs() < 1e-9
        } else {
            start[k] == 0.0
        };
        let lead = (1..series.used)
            .map(|n| coefficients(n)[k])
            .find(|x| *x != 0.0);
        if let (true, Some(lead)) = (at_zero, lead) {
            *leaving = true;
            let sign = lead.signum();
            changed |= sign != switching.signs[k];
            switching.signs[k] = sign;
        }
    }
    changed
}

/// The margins `bend`·|z| (see [`switching_margins`]), the bound's columns read in place, over
/// the first `columns` entries of z (the rest 0: the inputs on a level road, the costate with
/// nothing in the preview); with AVX2 where the CPU has it (`fma`): the same multiplies and
/// adds, 4 rows at a time (a sixth of the plain step's instructions went to this loop).
#[inline(always)]
pub(super) fn bending_margin(
    bend: &SMatrix<f64, 6, AUGMENTED>,
    z: &[f64; AUGMENTED],
    columns: usize,
    fma: bool,
) -> [f64; 6] {
    #[cfg(target_arch = "x86_64")]
    if fma {
        // SAFETY: `fma` is true only where the running CPU reported AVX2 and FMA.
        return unsafe { bending_margin_avx(bend, z, columns) };
    }
    let _ = fma;
    bending_margin_with(bend, z, columns)
}

/// [`bending_margin`] compiled for AVX2 (no fused multiply-adds: the same roundings).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
fn bending_margin_avx(
    bend: &SMatrix<f64, 6, AUGMENTED>,
    z: &[f64; AUGMENTED],
    columns: usize,
) -> [f64; 6] {
    bending_margin_with(bend, z, columns)
}

/// The body of [`bending_margin`].
#[inline(always)]
fn bending_margin_with(
    bend: &SMatrix<f64, 6, AUGMENTED>,
    z: &[f64; AUGMENTED],
    columns: usize,
) -> [f64; 6] {
    let mut margin = [0.0; 6];
    for (column, zj) in bend.as_slice().chunks_exact(6).zip(&z[..columns]) {
        let size = zj.abs();
        for (m, b) in margin.iter_mut().zip(column) {
            *m += b * size;
        }
    }
    margin
}

impl ExactStepper {
    /// A semi-active stretch of `length` s from `z` (its inputs constant-rate over it) whose
    /// law switches inside: on the Taylor series of the stretch under the region pair of the
    /// signs in `switching`, the first sign change of a switching function is bracketed
    /// between points at most [`SAMPLE_SPACING`] apart (each clear of 0 by the series' own bending bound) and
    /// located by bisection; the state is taken there from the kept terms, the pair switched
    /// by the signs, and the rest of the stretch continued the same way, [`MAX_SWITCHES`]
    /// times at most. `h` is the step's length (its slot holds each pair's generator, F not
    /// depending on it). The state at the end, the comfort increments and the signs there;
    /// None (RK4 then) where the demand nears the actuator limit, a sample is too close to
    /// 0 to decide, or the series does not converge.
    #[allow(clippy::too_many_arguments)]
    #[cold]
    #[inline(never)]
    pub(super) fn across_switches(
        &mut self,
        car: &HalfCar,
        wk: &WeightingFilter,
        k: Controller,
        switching: Switching,
        h: f64,
        length: f64,
        speed: f64,
        z: &[f64; AUGMENTED],
    ) -> Option<([f64; AUGMENTED], [f64; 3], Switching)> {
        let stretch = (h, length, speed, z);
        #[cfg(target_arch = "x86_64")]
        if self.fma {
            // SAFETY: `fma` is true only where the running CPU reported AVX2 and FMA.
            return unsafe { self.across_switches_avx(car, wk, k, switching, stretch) };
        }
        self.across_switches_body(car, wk, k, switching, stretch)
    }

    /// [`ExactStepper::across_switches`] compiled for AVX2 and FMA: the series' own steps
    /// (its state at a point, its comfort integrals) inline into it 4 wide, nothing fused
    /// that the portable body does not fuse.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn across_switches_avx(
        &mut self,
        car: &HalfCar,
        wk: &WeightingFilter,
        k: Controller,
        switching: Switching,
        stretch: (f64, f64, f64, &[f64; AUGMENTED]),
    ) -> Option<([f64; AUGMENTED], [f64; 3], Switching)> {
        self.across_switches_body(car, wk, k, switching, stretch)
    }

    /// The body of [`ExactStepper::across_switches`]: `(h, length, speed, z)` as there.
    #[inline(always)]
    fn across_switches_body(
        &mut self,
        car: &HalfCar,
        wk: &WeightingFilter,
        k: Controller,
        switching: Switching,
        (h, length, speed, z): (f64, f64, f64, &[f64; AUGMENTED]),
    ) -> Option<([f64; AUGMENTED], [f64; 3], Switching)> {
        let mut switching = switching;
        let (mut z, mut sums, mut done) = (*z, [0.0; 3], 0.0);
        let mut fresh = [false; 6];
        for stretch in 0..=MAX_SWITCHES {
            let rest = length - done;
            let stretch_of = |this: &mut Self, switching: &Switching| {
                let law = LinearLaw::SemiActive(k, switching.damping, regions_of(&switching.signs));
                let slot = this.prepare(car, wk, law, h, speed);
                let series = this.series.as_deref_mut()?;
                let g = &this.slots[slot].generator;
                fill_series(g, this.fma, rest, &z, switching.damping, series)
            };
            stretch_of(self, &switching)?;
            let series = self.series.as_deref()?;
            if stretch == 0 && leaving_zero(series, &mut switching, &mut fresh) {
                // A corner starting at rest leaves it the other way: the other pair's series.
                stretch_of(self, &switching)?;
            }
            let series = self.series.as_deref()?;
            let samples = crate::model::solver::substeps(rest, SAMPLE_SPACING);
            match first_crossing(series, &switching, fresh, samples, self.fma)? {
                Crossing::None => {
                    let end = series.end_state();
                    series.add_comfort(&mut sums, 1.0, rest);
                    return Some((end, sums, switching));
                }
                Crossing::At { theta, index } => {
                    z = series.state_at(theta);
                    series.add_comfort(&mut sums, theta, rest);
                    done += theta * rest;
                    switching.signs[index] = -switching.signs[index];
                    fresh = [false; 6];
                    fresh[index] = true;
                    self.located += 1;
                }
            }
        }
        None
    }
}

impl Discretisation {
    /// Moves `z` over `parts` sub-intervals under the semi-active law whose checks
    /// `switching` holds, from the demands and relative velocities `start` at z: the switching
    /// functions must keep their signs, clear of 0 by the bending margin, at both ends of each
    /// sub-interval (the fused rows give d and v at its end), or else at its start, its 5
    /// nodes and its end with the nodes' gaps' margin. None where a check fails, z and `sums`
    /// then as at the start of the sub-interval that failed (one sub-interval: untouched).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub(super) fn propagate_switching(
        &self,
        parts: usize,
        z: &mut [f64; AUGMENTED],
        sums: &mut [f64; 3],
        start: ([f64; 2], [f64; 2]),
        switching: &Switching,
        inputs: bool,
        fma: bool,
    ) -> Option<()> {
        let carried = !all_zero(&z[COSTATE..]);
        let (mut demand, mut velocity) = start;
        let columns = match (carried, inputs) {
            (true, _) => AUGMENTED,
            (false, true) => BASE,
            (false, false) => ROAD_HEIGHT,
        };
        for _ in 0..parts {
            let margin = bending_margin(&self.bend, z, columns, fma);
            let start_clear = switching.clear(&demand, &velocity, &margin);
            let (full, base);
            let mut acc: &[f64] = if carried {
                full = combine::<WITH_COSTATE, AUGMENTED, FUSED>(&self.fused, z, fma);
                &full
            } else {
                // Without a costate its rows would only add 0 to it, and the nodes' demands
                // are the self-tuning law's.
                base = combine_base::<SWITCHED>(&self.fused, z, inputs, fma);
                &base
            };
            let end = (
                [acc[DEMAND_END], acc[DEMAND_END + 1]],
                [acc[VELOCITY_AT], acc[VELOCITY_AT + 1]],
            );
            let nodes;
            let ends_clear = start_clear && switching.clear(&end.0, &end.1, &margin);
            if !ends_clear && !switching.clear_over((demand, velocity), end, &margin) {
                // Too tight to call from the ends: the nodes too, each gap with its margin.
                let narrow = margin.map(|m| m * CHECK_GAP * CHECK_GAP);
                nodes = if carried {
                    combine::<FUSED, AUGMENTED, FUSED>(&self.fused, z, fma)
                } else {
                    combine_base::<FUSED>(&self.fused, z, inputs, fma)
                };
                let at = |i: usize| {
                    let (d, v) = (DEMAND_NODES + 2 * i, VELOCITY_NODES + 2 * i);
                    ([nodes[d], nodes[d + 1]], [nodes[v], nodes[v + 1]])
                };
                let clear = |(d, v): ([f64; 2], [f64; 2])| switching.clear(&d, &v, &narrow);
                if !(clear((demand, velocity)) && (0..5).all(|i| clear(at(i))) && clear(end)) {
                    return None;
                }
                acc = &nodes;
            }
            (demand, velocity) = end;
            self.advance(acc, z, sums);
        }
        Some(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A series with the given demand and relative velocity polynomials in θ (coefficients).
    /// (Its lanes for the dampings `damping`, N·s/m.)
    fn series(signals: [&[f64]; 4], damping: [f64; 2]) -> Box<Series> {
        let mut s = Series::buffer();
        s.used = signals.iter().map(|c| c.len()).max().unwrap();
        for (row, c) in s.signals.iter_mut().zip(signals) {
            row[..c.len()].copy_from_slice(c);
        }
        s.set_lanes(damping);
        s
    }

    fn checks(series: &Series, damping: [f64; 2]) -> Switching {
        let [d1, d2, v1, v2] = &series.signals;
        Switching::new(damping, &[d1[0], d2[0]], &[v1[0], v2[0]], 1e9)
    }

    /// v1 = 0.45 − θ crosses first (d1 + c_max·v1 = 550 − 1000·θ only at 0.55): located at
    /// 0.45 to rounding, just past the function's own root.
    #[test]
    fn the_first_sign_change_is_located_to_rounding() {
        let s = series([&[100.0], &[100.0], &[0.45, -1.0], &[1.0]], [0.0, 1000.0]);
        let checks = checks(&s, [0.0, 1000.0]);
        match first_crossing(&s, &checks, [false; 6], 8, has_fma()) {
            Some(Crossing::At { theta, index }) => {
                assert_eq!(index, 0);
                assert!((theta - 0.45).abs() <= 4.0 * f64::EPSILON, "{theta}");
                assert!(0.45 - theta <= 0.0, "just past the root: {theta}");
            }
            _ => panic!("no crossing found"),
        }
    }

    /// v1 = 4.5e-9 − 1.6e-8·θ + 1.6e-8·θ² (m/s) dips to 5e-10, below the projection's
    /// 1e-9 m/s, at the samples θ = 0.375 … 0.625 without crossing 0 and clear of its bending
    /// margin (2·1.6e-8·(1/8)²/8 = 6e-11): a step whose velocities decay through 1e-9 m/s
    /// there is not refused (it was, and took RK4, four times in the bench's 5 s); below
    /// 1e-9 m/s at the start (not leaving 0) it still is.
    #[test]
    fn a_velocity_below_the_projections_threshold_inside_a_stretch_is_not_refused() {
        let dip = series(
            [&[100.0], &[100.0], &[4.5e-9, -1.6e-8, 1.6e-8], &[1.0]],
            [0.0, 1000.0],
        );
        assert!(matches!(
            first_crossing(&dip, &checks(&dip, [0.0, 1000.0]), [false; 6], 8, has_fma()),
            Some(Crossing::None)
        ));
        let low = series([&[100.0], &[100.0], &[5e-10, 1e-12], &[1.0]], [0.0, 1000.0]);
        assert!(
            first_crossing(&low, &checks(&low, [0.0, 1000.0]), [false; 6], 8, has_fma()).is_none()
        );
    }

    /// The sign change of polynomials with a simple root, a root of order 3 and one near an
    /// end, from brackets as `first_crossing` gives them: neighbouring doubles (f < 0 at the
    /// returned point, f ≥ 0 at the double below), for the simple roots the ones bisection
    /// finds, in at most 12 evaluations where bisection takes about 50 (3 for the line, 10
    /// for the others when written). A triple root's rounding noise changes sign many times
    /// within a few units in the last place: there bisection may settle on another such pair.
    #[test]
    fn a_sign_change_is_narrowed_to_neighbouring_doubles_in_few_evaluations() {
        let cases: [(&[f64], f64, f64, bool); 4] = [
            (&[0.45, -1.0], 0.375, 0.5, true),
            (&[0.3, -0.2, -1.5, 0.4], 0.25, 0.5, true),
            (
                &[0.125f64.powi(3), -3.0 * 0.125 * 0.125, 3.0 * 0.125, -1.0],
                0.0,
                0.25,
                false,
            ),
            (&[1e-3, -1.0, 5.0], 0.0, 0.125, true),
        ];
        for (c, a, b, simple) in cases {
            let calls = std::cell::Cell::new(0);
            let f = |t: f64| {
                calls.set(calls.get() + 1);
                horner(c, t)
            };
            let hi = sign_change(f, (a, horner(c, a)), (b, horner(c, b)));
            let (mut lo, mut top) = (a, b);
            while 0.5 * (lo + top) > lo && 0.5 * (lo + top) < top {
                let mid = 0.5 * (lo + top);
                if horner(c, mid) < 0.0 {
                    top = mid
                } else {
                    lo = mid
                }
            }
            if simple {
                assert_eq!(hi, top, "{c:?}");
            }
            assert!(
                horner(c, hi) < 0.0 && horner(c, hi.next_down()) >= 0.0,
                "{c:?}"
            );
            assert!(calls.get() <= 12, "{c:?}: {} evaluations", calls.get());
        }
    }

    /// v1 = (θ − 0.5)² + 1e-6 comes within 1e-6 of 0 between samples without crossing: within
    /// its bending margin (2·(1/8)²/8 ≈ 4e-3) at the sample θ = 0.5, so it is not called
    /// either way (RK4 takes it); one that stays clear of its margin passes as no crossing.
    #[test]
    fn a_near_touch_is_left_undecided_and_a_clear_function_passes() {
        let touch = series(
            [&[100.0], &[100.0], &[0.250001, -1.0, 1.0], &[1.0]],
            [0.0, 1.0],
        );
        assert!(
            first_crossing(
                &touch,
                &checks(&touch, [0.0, 1.0]),
                [false; 6],
                8,
                has_fma()
            )
            .is_none()
        );
        let clear = series([&[100.0], &[100.0], &[0.3, -1.0, 1.0], &[1.0]], [0.0, 1.0]);
        assert!(matches!(
            first_crossing(
                &clear,
                &checks(&clear, [0.0, 1.0]),
                [false; 6],
                8,
                has_fma()
            ),
            Some(Crossing::None)
        ));
    }

    /// θ − 3θ² leaves 0 upwards and returns to it at θ = 1/3: certified up to a first sample
    /// at 0.25, refused for one at 0.5 (negative there) and for the wrong sign; θ² (leading
    /// term of order 2) is certified too.
    #[test]
    fn leaving_zero_is_certified_only_up_to_the_return() {
        let c = [0.0, 1.0, -3.0];
        assert!(leaves_zero(&c, 1.0, 0.25));
        assert!(!leaves_zero(&c, 1.0, 0.5));
        assert!(!leaves_zero(&c, -1.0, 0.25));
        assert!(leaves_zero(&[0.0, 0.0, 1.0, -0.5], 1.0, 0.5));
        assert!(!leaves_zero(&[0.0; 4], 1.0, 0.5));
    }

    /// A demand 2,900 N at both ends of a sub-interval, under a bound of 2,970 N: clear with
    /// no bending and with a bending bound |(d + c_min·v)¨| + c_min·|v̈| of 60 + 1·0.5 N in
    /// the margins, refused with one of 70 + 0.5 N, which could carry it past the bound
    /// between the ends; and a switching function refused where its margin exceeds its value.
    #[test]
    fn the_demand_and_the_switching_functions_keep_their_bending_margins() {
        let switching = Switching::new([1.0, 2.0], &[2900.0, 2900.0], &[1.0, 1.0], 2970.0);
        let (d, v) = ([2900.0, 2900.0], [1.0, 1.0]);
        assert!(switching.clear(&d, &v, &[0.0; 6]));
        assert!(switching.clear(&d, &v, &[0.5, 0.0, 60.0, 0.0, 0.0, 0.0]));
        assert!(!switching.clear(&d, &v, &[0.5, 0.0, 70.0, 0.0, 0.0, 0.0]));
        // d + c_max·v = 2,902 N, its margin 2,903 N.
        assert!(!switching.clear(&d, &v, &[0.0, 0.0, 0.0, 0.0, 2903.0, 0.0]));
    }

    /// A corner off its demand whose demand is past the bound is held to c·|v| (c its
    /// region's damping) at both ends of a stretch; on its demand, |d| is checked as before.
    #[test]
    fn a_corner_off_a_demand_past_the_bound_is_held_to_its_damping() {
        let (c, bound, none) = ([100.0, 5000.0], 1000.0, [0.0; 6]);
        // Front softest (−d/v = −6,000 < c_min), rear on the demand (−d/v = 500).
        let a = ([3000.0, -50.0], [0.5, 0.1]);
        let softest = Switching::new(c, &a.0, &a.1, bound);
        assert!(!softest.clear(&a.0, &a.1, &none), "|d| is past the bound");
        // c_min·|v| = 50 N, with v's margin of 0.2 m/s 70 N: within, whatever d does.
        let b = ([5000.0, -40.0], [0.4, 0.1]);
        assert!(softest.clear_over(a, b, &none));
        assert!(softest.clear_over(a, b, &[0.2, 0.0, 0.0, 0.0, 0.0, 0.0]));
        // Front hardest (−d/v = 15,789 > c_max): c_max·|v| = 950 N at 0.19 m/s, within; with
        // v's margin of 0.05 m/s 1,200 N, and at 0.3 m/s 1,500 N, not.
        let a = ([-3000.0, -50.0], [0.19, 0.1]);
        let hardest = Switching::new(c, &a.0, &a.1, bound);
        assert!(hardest.clear_over(a, a, &none));
        assert!(!hardest.clear_over(a, a, &[0.05, 0.0, 0.0, 0.0, 0.0, 0.0]));
        let b = ([-3000.0, -50.0], [0.3, 0.1]);
        assert!(!hardest.clear_over(a, b, &none));
        // Front on the demand (−d/v = 3,000) past the bound: its force would be the
        // saturated demand, which no exact step takes.
        let a = ([1500.0, -50.0], [-0.5, 0.1]);
        let demand = Switching::new(c, &a.0, &a.1, bound);
        assert!(!demand.holds(0, -0.5, -0.5, 0.0));
        assert!(!demand.clear_over(a, a, &none));
    }
}
