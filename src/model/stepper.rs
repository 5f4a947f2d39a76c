//! Exact Co-Simulation steps of the passive and self-tuning car (DESIGN §4, §7), and the flush of negligible
//! states that keeps every step off subnormal numbers.
//!
//! At constant speed V the mechanical states (8) and the Wk filter (8) form one linear
//! time-invariant system driven by the road heights and rates under the two wheels and by the
//! pitch moment. On a step where neither wheel crosses a road breakpoint, each road height is
//! affine in time and its rate constant, and the pitch moment is affine (its input derivative):
//! appending `[zr1, zr2, żr1, żr2, M, Ṁ]` to the state makes the system autonomous, `z′ = F·z`,
//! so `z(t + τ) = e^{Fτ}·z(t)` exactly (a first-order hold that is no approximation here).
//! `e^{Fτ}` is computed once per (sub-step length, speed, parameter set) and cached.
//!
//! The comfort integrals ∫z̈²dt, ∫a_w²dt and ∫a_w⁴dt are integrals of polynomials (degree 2 and
//! 4) of z̈ and a_w, which are linear in z: they are integrated by 5-point Gauss–Legendre on
//! sub-intervals of at most [`MAX_SUBINTERVAL`], with z̈ and a_w at the nodes obtained exactly
//! from rows `c·e^{Fτ_i}` cached with the key. 5 nodes integrate degree 9 exactly; the
//! integrands are smooth between breakpoints and carried by the car's modes (|λ| ≲ 100 1/s;
//! the Wk filter's own fast poles are barely excited by a smooth z̈), so on 1 ms the rule is
//! accurate to rounding: the test `exact_steps_do_not_depend_on_the_communication_step` finds
//! 0.1 ms and 1 ms sub-intervals agreeing to 5e-12 of the peak on every comfort integral.
//!
//! The self-tuning law u = sat(−K·xr + u_ff) is linear too while unsaturated and while its
//! feed-forward is constant, which it is whenever no preview window (nor wheel) meets a change
//! of road slope within the step: the feed-forward is then an input held over the step and
//! −K·xr closes the loop inside F. The force is checked at the step's ends and at every
//! Gauss node; where it nears the limit the step is redone by RK4.
//!
//! The semi-active projection u_i = −c_i·v_i, c_i = clamp(−d_i/v_i, c_min, c_max), is linear
//! on each of its three regions per corner (the demand passes; c_min; c_max): the region pair
//! at the step start gives the law of the step, cached per pair in a few slots, and a
//! sub-interval (or piece of road) is kept if the switching functions v_i, d_i + c_min·v_i and
//! d_i + c_max·v_i (linear in the state: the fused rows give d and v) keep their signs, clear
//! of 0 by a bending margin, at the two ends of each sub-interval (where that is too tight to
//! call, at its 5 Gauss nodes too, with their gaps' margin). Where one changes sign, the stretch is
//! redone on its Taylor series and the switch located on it (module `switches`): the state there,
//! the pair flipped, the rest of the step under the new pair.
//!
//! While a road breakpoint lies inside a preview window the feed-forward is not constant, but
//! it is linear too: u_ff = M_a·g + (window-end forces), with the preview costate g
//! ([`super::preview_costate`]) appended to the state (8 more columns, ġ = −A_clᵀ·g) and
//! jumping where a breakpoint enters a window or leaves it at a wheel; a step without the
//! costate uses only the first `BASE` columns, at the cost it had before.
//!
//! A ramping speed, saturated stretches and semi-active switches that cannot be decided (a
//! switching function grazing 0 at a sample, more than 4 in a step)
//! fall back to the RK4 substeps of [`super::solver`].

use super::comfort::{WK_STATES, WeightingFilter};
use super::dense::has_fma;
use super::exponential::exp_minus_identity;
use super::halfcar::{Forces, HalfCar, MechState, RATE, RoadInput};
use nalgebra::{SMatrix, SVector};
use switches::{Series, Switching, add_sums, horner, regions_of, semi_active_start};

/// Size of the augmented state `[mech (8), Wk (8), zr1, zr2, żr1, żr2, M, Ṁ, u_ff1, u_ff2,
/// g (8)]`.
pub const AUGMENTED: usize = 32;
/// The columns a step without a preview costate uses (all but g).
const BASE: usize = 24;
/// Position of the Wk filter states in the augmented state.
const WK: usize = 8;
/// Position of the road heights zr1, zr2 (m).
const ROAD_HEIGHT: usize = 16;
/// Position of the road rates żr1, żr2 (m/s).
const ROAD_RATE: usize = 18;
/// Position of the pitch moment M (N·m).
const MOMENT: usize = 20;
/// Position of its rate Ṁ (N·m/s).
const MOMENT_RATE: usize = 21;
/// Position of the preview feed-forward's window-end forces [front, rear] (N), constant over
/// a step or piece.
const FEEDFORWARD: usize = 22;
/// Position of the preview costate g (see [`super::preview_costate`]): u_ff adds M_a·g.
const COSTATE: usize = 24;
/// Fraction of the actuator limit the force may reach at the checked points of an exact
/// self-tuning step. Between the points (at most 0.25 ms apart) the force, a sum of the car's
/// modes (|λ| ≤ 100 1/s for the force), bends by less than |ü|·Δt²/8 ≈ 1e7·6e-8/8 N, far
/// below the 1 % left: the unchecked stretches cannot saturate.
const FORCE_MARGIN: f64 = 0.99;
/// Longest sub-interval of the comfort quadrature (and of one cached propagation), s.
pub const MAX_SUBINTERVAL: f64 = 1e-3;
/// Gauss–Legendre nodes on [−1, 1] and their weights (5 points: exact to degree 9).
const GAUSS_NODES: [f64; 5] = [
    -0.906_179_845_938_664,
    -0.538_469_310_105_683,
    0.0,
    0.538_469_310_105_683,
    0.906_179_845_938_664,
];
const GAUSS_WEIGHTS: [f64; 5] = [
    0.236_926_885_056_189_1,
    0.478_628_670_499_366_5,
    0.568_888_888_888_888_9,
    0.478_628_670_499_366_5,
    0.236_926_885_056_189_1,
];

type Augmented = SVector<f64, AUGMENTED>;
type Transition = SMatrix<f64, AUGMENTED, AUGMENTED>;

/// Rows of the fused propagation of one sub-interval, in the order that lets each law take a
/// prefix: the moving states (mechanical and Wk) and z̈ and a_w at the 5 Gauss nodes (every
/// law), the two demands and relative velocities at the sub-interval's end (the semi-active
/// law's checks), the demands at the 5 nodes (the self-tuning law's), the preview costate,
/// then the relative velocities at the 5 nodes (the semi-active law's second look, see
/// [`switching_margins`]). A semi-active step without a costate combines 30 rows, not 58.
const FUSED: usize = VELOCITY_NODES + 10;
/// Where z̈ at the nodes starts in the fused rows (then a_w).
const HEAVE_AT: usize = ROAD_HEIGHT;
const WEIGHTED_AT: usize = HEAVE_AT + 5;
/// The fused rows a law without a force to check needs.
const UNCHECKED: usize = WEIGHTED_AT + 5;
/// The demands [front, rear] at the sub-interval's end, N.
const DEMAND_END: usize = UNCHECKED;
/// The relative velocities [front, rear] at the end, m/s: only the semi-active law reads them
/// (its switching functions are d + c·v, checked at the ends of a sub-interval: see
/// [`switching_margins`]).
const VELOCITY_AT: usize = DEMAND_END + 2;
/// The rows a semi-active step without a costate needs end here.
const SWITCHED: usize = VELOCITY_AT + 2;
/// The demands [front, rear] at the 5 nodes, N: the self-tuning law checks its bound there.
const DEMAND_NODES: usize = SWITCHED;
/// Where the costate rows start: the rows a law with a force to check needs end here.
const COSTATE_AT: usize = DEMAND_NODES + 10;
const CHECKED: usize = COSTATE_AT;
/// The rows a law with a force to check and a costate needs end here.
const WITH_COSTATE: usize = COSTATE_AT + 8;
/// The relative velocities [front, rear] at the 5 nodes, m/s.
const VELOCITY_NODES: usize = WITH_COSTATE;

/// The fused rows, column by column: a sub-interval is then the sum of the columns scaled by
/// the state's entries, which vectorises (the SSE2 path skips the entries that are 0: the
/// inputs on a level road, the pitch moment, the feed-forward of a passive car; with FMA a
/// branch per column costs more than the 4-wide work it saves).
type Fused = [[f64; FUSED]; AUGMENTED];

/// Rows of the Taylor generator ([`Discretisation::generator`]), in the order that lets a
/// series take a prefix from its second term on: F on the moving states (mechanical and Wk),
/// the z̈ and a_w rows, the two demands, the two relative velocities, F on the costate, then
/// F on the inputs. The inputs are affine in time, so their rows give the second term's
/// input part only, from the first; later terms' input parts are 0 (a semi-active series
/// without the costate then combines 22 rows, not 38).
const TAYLOR_HEAVE: usize = ROAD_HEIGHT;
const TAYLOR_WEIGHTED: usize = TAYLOR_HEAVE + 1;
const TAYLOR_DEMAND: usize = TAYLOR_HEAVE + 2;
/// The relative velocities' rows: only a semi-active piece reads them.
const TAYLOR_VELOCITY: usize = TAYLOR_DEMAND + 2;
const TAYLOR_COSTATE: usize = TAYLOR_VELOCITY + 2;
const TAYLOR_INPUTS: usize = TAYLOR_COSTATE + 8;
/// The generator rows a passive piece needs after its first term, those of a semi-active
/// piece without the costate, and those of a piece with it.
const TAYLOR_PASSIVE: usize = TAYLOR_DEMAND;
const TAYLOR_PLAIN: usize = TAYLOR_COSTATE;
const TAYLOR_ROWS: usize = TAYLOR_INPUTS;
/// All the generator's rows (a series' first term takes them all).
const TAYLOR_ALL: usize = TAYLOR_INPUTS + 8;
/// The generator's columns: F and its rows, as [`Fused`] holds a sub-interval's.
type Generator = [[f64; TAYLOR_ALL]; AUGMENTED];

/// The first `R` generator rows applied to the first `C` entries of `term`, into the first
/// `R` entries of `acc` (a series' terms take different prefixes into one buffer).
#[inline(always)]
fn combine_into<const R: usize, const C: usize>(
    g: &Generator,
    term: &[f64; AUGMENTED],
    fma: bool,
    acc: &mut [f64; TAYLOR_ALL],
) {
    #[cfg(target_arch = "x86_64")]
    if fma {
        // SAFETY: `fma` is true only where the running CPU reported AVX2 and FMA.
        unsafe { combine_fma_into::<R, C>(g, term, acc) };
        return;
    }
    acc[..R].copy_from_slice(&combine::<R, C, TAYLOR_ALL>(g, term, fma));
}

/// [`combine_into`] with AVX2 and FMA: [`combine_fma`] inlined here, so that its sums are
/// written into `acc` where they are made (returned across the feature boundary, the array
/// was copied into it by a library call at every term).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
fn combine_fma_into<const R: usize, const C: usize>(
    g: &Generator,
    term: &[f64; AUGMENTED],
    acc: &mut [f64; TAYLOR_ALL],
) {
    acc[..R].copy_from_slice(&combine_fma::<R, C, TAYLOR_ALL>(g, term));
}
/// [`combine_into`] of the first `R` generator rows (the costate's among them) on a term whose
/// inputs are 0 (a series' third term on): their columns are skipped, and the car's and Wk's
/// columns sum into the rows before the costate's only (the costate reads nothing else: its
/// rows are 0 there). The same sums in the same order as `combine_into::<R, AUGMENTED>`, less
/// products that are 0: 24 column updates of 6 vectors where there were 32 of 8.
#[inline(always)]
fn combine_costate_into<const R: usize>(
    g: &Generator,
    term: &[f64; AUGMENTED],
    fma: bool,
    acc: &mut [f64; TAYLOR_ALL],
) {
    const { assert!(R <= TAYLOR_ALL) };
    #[cfg(target_arch = "x86_64")]
    if fma && R > TAYLOR_COSTATE {
        // SAFETY: `fma` is true only where the running CPU reported AVX2 and FMA.
        unsafe { combine_costate_fma::<R>(g, term, acc) };
        return;
    }
    combine_into::<R, AUGMENTED>(g, term, fma, acc);
}

/// [`combine_costate_into`] with AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
fn combine_costate_fma<const R: usize>(
    g: &Generator,
    term: &[f64; AUGMENTED],
    acc: &mut [f64; TAYLOR_ALL],
) {
    let mut sum = [0.0; R];
    for (column, &zj) in g[..ROAD_HEIGHT].iter().zip(term) {
        for (a, &cj) in sum[..TAYLOR_COSTATE.min(R)].iter_mut().zip(column) {
            *a = cj.mul_add(zj, *a);
        }
    }
    for (column, &zj) in g[COSTATE..].iter().zip(&term[COSTATE..]) {
        for (a, &cj) in sum.iter_mut().zip(column) {
            *a = cj.mul_add(zj, *a);
        }
    }
    acc[..R].copy_from_slice(&sum);
}

/// Most terms of a Taylor propagation; a piece whose series has not converged by then goes
/// to RK4.
const TAYLOR_TERMS: usize = 40;
/// A Taylor series stops at the first term below this fraction of every state's largest term
/// so far: the rest sum to less than the rounding of that state.
const TAYLOR_TOLERANCE: f64 = 1e-17;
/// Longest stretch one Taylor series propagates, s; longer pieces are cut into equal parts.
/// The terms of e^{Fτ}·z grow as (τ·‖F‖)^n/n! before they decay; ‖F‖ ≈ 5000 1/s (a tire's
/// stiffness over an unsprung mass) keeps the largest term below ≈ 1e2 of the result at
/// 1 ms, i.e. the cancellation costs 2 of 16 digits at worst.
const TAYLOR_LONGEST: f64 = 1e-3;
/// Most pieces an exact passive step is split into at road breakpoints; a step with more
/// takes the RK4 substeps.
pub const MAX_PIECES: usize = 48;

/// The first `R` fused rows applied to the first `C` entries of `z`: Σ_j z_j·column_j, by
/// 4-wide fused multiply-adds where the CPU has them (`fma`, see [`ExactStepper::fma`]).
#[inline(always)]
fn combine<const R: usize, const C: usize, const L: usize>(
    columns: &[[f64; L]; AUGMENTED],
    z: &[f64; AUGMENTED],
    fma: bool,
) -> [f64; R] {
    const { assert!(R <= L && C <= AUGMENTED) };
    #[cfg(target_arch = "x86_64")]
    if fma {
        // SAFETY: `fma` is true only where the running CPU reported AVX2 and FMA.
        return unsafe { combine_fma::<R, C, L>(columns, z) };
    }
    let _ = fma;
    combine_portable::<R, C, L>(columns, z)
}

/// [`combine`] over the first [`BASE`] columns, or only the moving states' where no input is
/// non-zero (`inputs` false: a level road without pitch moment or feed-forward, most of a
/// drive), a third fewer multiply-adds. All-zero inputs stay so over a step (their rates are
/// 0 too): the caller tests them once.
#[inline(always)]
fn combine_base<const R: usize>(
    columns: &Fused,
    z: &[f64; AUGMENTED],
    inputs: bool,
    fma: bool,
) -> [f64; R] {
    if !inputs {
        combine::<R, ROAD_HEIGHT, FUSED>(columns, z, fma)
    } else {
        combine::<R, BASE, FUSED>(columns, z, fma)
    }
}

/// [`combine`] with AVX2 and FMA: the C columns are C runs of vfmadd over the rows, a
/// quarter of the SSE2 instructions. A fused multiply-add rounds once where mul + add rounds
/// twice: the two paths agree to the last bit or two, far below the model's accuracy.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
fn combine_fma<const R: usize, const C: usize, const L: usize>(
    columns: &[[f64; L]; AUGMENTED],
    z: &[f64; AUGMENTED],
) -> [f64; R] {
    let mut acc = [0.0; R];
    for (column, &zj) in columns[..C].iter().zip(z) {
        for (a, &cj) in acc.iter_mut().zip(column) {
            *a = cj.mul_add(zj, *a);
        }
    }
    acc
}

/// [`combine`] on any CPU (x86-64's baseline SSE2: 2-wide mul and add).
#[inline(always)]
fn combine_portable<const R: usize, const C: usize, const L: usize>(
    columns: &[[f64; L]; AUGMENTED],
    z: &[f64; AUGMENTED],
) -> [f64; R] {
    let mut acc = [0.0; R];
    for (column, &zj) in columns[..C].iter().zip(z) {
        if zj != 0.0 {
            // R ≤ L: the zip ends with acc.
            for (a, &cj) in acc.iter_mut().zip(column) {
                *a += cj * zj;
            }
        }
    }
    acc
}

/// Whether every entry of `x` is ±0, without a branch per entry (an OR of the bits but the
/// sign's vectorises; `iter().all(|v| v == 0.0)` compares and branches 32 times a step).
#[inline(always)]
pub fn all_zero(x: &[f64]) -> bool {
    x.iter().fold(0, |bits, v| bits | (v.to_bits() << 1)) == 0
}

/// States below this fraction of their nominal magnitude are set to exactly 0 after a step.
///
/// On a flat road every state decays towards 0 and, left alone, reaches subnormal numbers
/// (body heave ≈ 1e-321 m after 300 s), where each floating-point operation costs 10–100×.
/// 1e-30 of a nominal (1e-31 m of heave) means nothing physically, and every quantity a step
/// forms from states this large or larger (products with the model's coefficients, squares
/// and fourth powers in the comfort integrals: (1e-32)⁴ = 1e-128) stays a normal number.
pub const NEGLIGIBLE: f64 = 1e-30;

/// Sets to exactly 0 every `x[i]` with `|x[i]| < NEGLIGIBLE·nominal[i]` (see [`NEGLIGIBLE`]) and
/// returns whether every `x[i]` is finite: one pass, 4 states at a time where the CPU has AVX2
/// (the baseline's 2-wide loop cost 8 instructions a state, a tenth of a passive step).
#[inline]
pub fn flush_negligible<const N: usize>(x: &mut [f64; N], nominal: &[f64; N]) -> bool {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the running CPU has just reported AVX2.
        return unsafe { flush_avx2(x, nominal) };
    }
    flush_portable(x, nominal)
}

/// [`flush_negligible`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn flush_avx2<const N: usize>(x: &mut [f64; N], nominal: &[f64; N]) -> bool {
    flush_portable(x, nominal)
}

/// [`flush_negligible`] on any CPU: selects, not branches, and an integer finiteness test (an
/// entry whose exponent bits are all 1, ±inf or NaN, carries into the sign bit when 1 is added
/// to its exponent), so that the loop vectorises.
#[inline(always)]
fn flush_portable<const N: usize>(x: &mut [f64; N], nominal: &[f64; N]) -> bool {
    const EXPONENT: u64 = 0x7ff << 52;
    let mut carried = 0;
    for (v, n) in x.iter_mut().zip(nominal) {
        carried |= (v.to_bits() & EXPONENT).wrapping_add(1 << 52);
        *v = if v.abs() < NEGLIGIBLE * n { 0.0 } else { *v };
    }
    carried >> 63 == 0
}

/// What an exact propagation was prepared for: step length (s), speed (m/s), sub-intervals,
/// and the law ([`LinearLaw::tag`]).
type Key = (f64, f64, usize, u8);

/// Relative difference of step lengths below which a cached discretisation is reused.
///
/// Hosts step by `t_{k+1} − t_k` of communication points computed as `k·h`, so one nominal
/// step arrives with different last bits each time (1e-12 of 1 ms at t = 5 s, 1e-10 at 600 s,
/// 5e-10 at an hour): exact equality would rebuild the matrix exponentials on nearly every
/// step (measured: 95 µs per step instead of 1–3 µs in a sweep). Reusing the cached length
/// moves one step's end by at most 1e-9 of the step, an error far below the model's 1e-4.
const SAME_STEP: f64 = 1e-9;

/// The key of a step of `h` s at `speed` m/s under `law`.
fn key(law: LinearLaw, h: f64, speed: f64) -> Key {
    (
        h,
        speed,
        super::solver::substeps(h, MAX_SUBINTERVAL),
        law.tag(),
    )
}

/// Whether a cached key serves a step: same law, speed and sub-interval count, and a step
/// length within [`SAME_STEP`] of the cached one.
fn same_key(cached: Key, wanted: Key) -> bool {
    cached.1 == wanted.1
        && cached.2 == wanted.2
        && cached.3 == wanted.3
        && (cached.0 - wanted.0).abs() <= SAME_STEP * cached.0
}

/// Discretisations kept at once: the passive or self-tuning one and all 9 region pairs of the
/// semi-active damper, so that a car switching between regions rebuilds none of them (a build
/// costs ≈ 300 exact steps), and the pairs a car is in while its wheels and preview windows
/// cross the paper bump's 1 mm segments, at that segments' length.
const SLOTS: usize = 18;

/// Which piece of the semi-active projection a corner is on (see [`super::damper::semi_active`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Region {
    /// c_min ≤ −demand/v ≤ c_max: the force is the demand.
    Demand = 0,
    /// −demand/v < c_min: u = −c_min·v.
    Softest = 1,
    /// −demand/v > c_max: u = −c_max·v.
    Hardest = 2,
}

/// The preview LQR as an exact step sees it: u = −K·xr + u_ff, u_ff = M_a·g + (window ends),
/// ġ = −A_clᵀ·g (see [`super::preview_costate`]).
#[derive(Debug, Clone, Copy)]
pub struct Controller<'a> {
    /// K, N per unit of xr.
    pub gain: &'a SMatrix<f64, 2, 8>,
    /// A_cl, 1/s.
    pub closed_loop: &'a SMatrix<f64, 8, 8>,
    /// M_a, N per unit of g.
    pub costate_force: &'a SMatrix<f64, 2, 8>,
}

/// The damper law of an exact step: the linear part of u = −K·xr + u_ff (self-tuning while
/// unsaturated) or none (passive).
#[derive(Debug, Clone, Copy)]
pub enum LinearLaw<'a> {
    /// u ≡ 0.
    Passive,
    /// u = −K·xr + u_ff.
    Feedback(Controller<'a>),
    /// The demand −K·xr + u_ff projected onto a damper in [c_min, c_max] (N·s/m), on the
    /// given region per corner.
    SemiActive(Controller<'a>, [f64; 2], [Region; 2]),
}

impl LinearLaw<'_> {
    /// The law's part of the cache key: 0 passive, 1 self-tuning, 2 + 3·front + rear region.
    fn tag(&self) -> u8 {
        match self {
            Self::Passive => 0,
            Self::Feedback(_) => 1,
            Self::SemiActive(_, _, [a, b]) => 2 + 3 * *a as u8 + *b as u8,
        }
    }
}

/// The region of one corner from its demand `d` (N) and relative velocity `v` (m/s), as
/// [`super::damper::semi_active`] decides it (|v| < 1e-9 m/s: the softest setting).
pub fn region(d: f64, v: f64, c_min: f64, c_max: f64) -> Region {
    if v.abs() < 1e-9 {
        return Region::Softest;
    }
    let c = -d / v;
    if c < c_min {
        Region::Softest
    } else if c > c_max {
        Region::Hardest
    } else {
        Region::Demand
    }
}

/// The exact discretisation of the car under a linear law for one key; derived data.
#[derive(Debug, Clone)]
struct Discretisation {
    key: Option<Key>,
    /// The rows of e^{F·h_sub} − I (h_sub = h / sub-intervals) that move the car and the Wk
    /// filter (the inputs below them are propagated in closed form), then the rows mapping
    /// the state at a sub-interval's start to z̈ (m/s²) and a_w (m/s²) at each Gauss node and
    /// to the demands (N) at the nodes and the end, column by column ([`Fused`]).
    fused: Fused,
    /// h_sub, s.
    sub: f64,
    /// F itself, then the rows giving z̈ and a_w, column by column: the Taylor series of a
    /// piece of road whose length has no cached e^{Fτ} ([`ExactStepper::taylor`]).
    generator: Generator,
    /// Rows giving the checked signals ([`Checks`]) at a sub-interval's start.
    check: Checks,
    /// Bound on the bending of each switching function between the two ends of a
    /// sub-interval, per unit of |z_j| at its start (see [`switching_margins`]).
    bend: SMatrix<f64, 6, AUGMENTED>,
    weights: [f64; 5],
}

/// The signals an exact step checks, as rows on the augmented state: the demands d1, d2 (N)
/// and the relative velocities v1, v2 (m/s), from which the semi-active switching functions
/// d_i + c_min·v_i and d_i + c_max·v_i (N) follow.
type Checks = SMatrix<f64, 4, AUGMENTED>;

impl Default for Discretisation {
    fn default() -> Self {
        Self {
            key: None,
            fused: [[0.0; FUSED]; AUGMENTED],
            sub: 0.0,
            generator: [[0.0; TAYLOR_ALL]; AUGMENTED],
            check: Checks::zeros(),
            bend: SMatrix::zeros(),
            weights: [0.0; 5],
        }
    }
}

/// The cached exact discretisations of the car under its linear laws, one per key in
/// `SLOTS` slots allocated with the instance (none in a step); rebuilt whenever the
/// parameters change (never serialised).
#[derive(Debug, Clone)]
pub struct ExactStepper {
    /// 490 kB in all: on the heap, off the stack of whoever builds the model.
    slots: Box<[Discretisation]>,
    /// The slot the next new key replaces (oldest first).
    next: usize,
    /// Exact steps taken so far (a statistic for tests and tools).
    taken: u64,
    /// Discretisations built so far (each costs several matrix exponentials).
    built: u64,
    /// Semi-active switches located inside exact steps so far.
    located: u64,
    /// Whether the CPU has AVX2 and FMA, asked once per instance (see [`combine_fma`]).
    fma: bool,
    /// The slot the last prepared step used.
    last: usize,
    /// The length (s) of the last piece between two breakpoints that found no cached
    /// discretisation: a second piece of that length gets one (a uniformly spaced table
    /// repeats it), a table of ever-different spacings stays on Taylor series.
    wanted: f64,
    /// The slot the last piece between two breakpoints found: tried first for the next one.
    last_piece: usize,
    /// The series of a stretch whose semi-active law switches ([`ExactStepper::across_switches`]).
    /// None only in [`ExactStepper::unallocated`].
    series: Option<Box<Series>>,
}

/// What [`ExactStepper::step`] steps: its length (s) and speed (m/s), the mechanical and Wk
/// states, the road under the wheels, the pitch moment and its rate, and the feed-forward's
/// window-end forces.
type StepInputs<'a> = (
    f64,
    f64,
    &'a [f64; 8],
    &'a [f64; WK_STATES],
    &'a RoadInput,
    [f64; 2],
    [f64; 2],
);

/// One piece of an exact step between road breakpoints: where it starts (s after the step's
/// start), the road under the wheels from there (heights and rates, constant rates until the
/// next piece) and the preview's inputs.
#[derive(Debug, Clone, Copy, Default)]
pub struct Piece {
    /// Start, s after the step's start.
    pub start: f64,
    /// Road heights (m) and rates (m/s) under the wheels at the start.
    pub road: RoadInput,
    /// The feed-forward's window-end forces over the piece, N.
    pub feedforward: [f64; 2],
    /// What the preview costate gains at the start (breakpoints entering or leaving a window).
    pub jump: [f64; 8],
}

/// The end of one exact step: the mechanical and Wk states and the three comfort increments
/// (the preview costate goes back through the caller's array).
#[derive(Debug, Clone, Copy)]
pub struct ExactStep {
    /// `[z, θ, zu1, zu2, ż, θ̇, żu1, żu2]` at the end.
    pub mech: [f64; 8],
    /// Wk filter states at the end.
    pub wk: [f64; WK_STATES],
    /// ∫z̈²dt (m²/s³), ∫a_w²dt (m²/s³), ∫a_w⁴dt (m⁴/s⁷) over the step.
    pub energy: f64,
    pub weighted_energy: f64,
    pub weighted_dose: f64,
}

impl ExactStep {
    /// The end of a step from the augmented state `z` and the comfort increments `sums`.
    fn from_augmented(z: &[f64; AUGMENTED], sums: [f64; 3]) -> Self {
        Self {
            mech: std::array::from_fn(|i| z[i]),
            wk: std::array::from_fn(|i| z[WK + i]),
            energy: sums[0],
            weighted_energy: sums[1],
            weighted_dose: sums[2],
        }
    }
}

/// The corners' relative velocities v_i = żs_i − żu_i (m/s) of mechanical state `mech`.
fn relative_velocity(car: &HalfCar, mech: &[f64]) -> [f64; 2] {
    let (l1, l2) = (car.params.cg_to_front_axle, car.params.cg_to_rear_axle);
    [
        mech[RATE] + l1 * mech[RATE + 1] - mech[RATE + 2],
        mech[RATE] - l2 * mech[RATE + 1] - mech[RATE + 3],
    ]
}

/// The generator F of the augmented system, the rows giving z̈ and a_w and the checked
/// signals, built from the model's own right-hand side and law: both are linear, so their
/// columns are their values at unit vectors.
fn generator(
    car: &HalfCar,
    wk: &WeightingFilter,
    law: LinearLaw,
) -> (Transition, Augmented, Augmented, Checks) {
    let mut f = Transition::zeros();
    let mut check = Checks::zeros();
    for j in 0..AUGMENTED {
        let mut mech = MechState::zeros();
        let mut road = RoadInput::default();
        let mut moment = 0.0;
        let mut feedforward = Forces::zeros();
        let controller = match law {
            LinearLaw::Passive => None,
            LinearLaw::Feedback(c) | LinearLaw::SemiActive(c, ..) => Some(c),
        };
        match j {
            0..8 => mech[j] = 1.0,
            ROAD_HEIGHT | 17 => road.height[j - ROAD_HEIGHT] = 1.0,
            ROAD_RATE | 19 => road.rate[j - ROAD_RATE] = 1.0,
            MOMENT => moment = 1.0,
            FEEDFORWARD | 23 => feedforward[j - FEEDFORWARD] = 1.0,
            COSTATE.. => {
                if let Some(c) = controller {
                    let k = j - COSTATE;
                    feedforward = c.costate_force.column(k).into();
                    // ġ = −A_clᵀ·g.
                    for i in 0..8 {
                        f[(COSTATE + i, j)] = -c.closed_loop[(k, i)];
                    }
                }
            }
            _ => {}
        }
        let v = relative_velocity(car, mech.as_slice());
        let demand = match controller {
            None => Forces::zeros(),
            Some(k) => feedforward - k.gain * car.relative_state(&mech, &road),
        };
        let u = match law {
            LinearLaw::SemiActive(_, c, regions) => {
                Forces::from(std::array::from_fn(|i| match regions[i] {
                    Region::Demand => demand[i],
                    Region::Softest => -c[0] * v[i],
                    Region::Hardest => -c[1] * v[i],
                }))
            }
            _ => demand,
        };
        for i in 0..2 {
            check[(i, j)] = demand[i];
            check[(2 + i, j)] = v[i];
        }
        if !(WK..ROAD_HEIGHT).contains(&j)
            && j != MOMENT_RATE
            && (j < COSTATE || controller.is_some())
        {
            let d = car.derivative(&mech, &u, &road, moment);
            for i in 0..8 {
                f[(i, j)] = d[i];
            }
        }
    }
    // Wk: ẋ_w = A_w·x_w + b_w·z̈, with z̈ the heave-acceleration row of F.
    let heave: Augmented = f.row(RATE).transpose();
    for i in 0..WK_STATES {
        for j in 0..AUGMENTED {
            f[(WK + i, j)] = wk.b()[i] * heave[j];
        }
        for j in 0..WK_STATES {
            f[(WK + i, WK + j)] += wk.a()[(i, j)];
        }
    }
    for entry in UNIT_ENTRIES {
        f[entry] = 1.0;
    }
    let mut weighted = heave * wk.d();
    for j in 0..WK_STATES {
        weighted[WK + j] += wk.c()[j];
    }
    (f, heave, weighted, check)
}

/// The rows `c`·e^{Fτ_i} at every `taus[i]` by one series Σ c·F^n·τ_i^n/n!: the products c·F^n
/// are shared, each point only scales them. Summed until the term of the longest τ is below
/// [`TAYLOR_TOLERANCE`] of every entry's largest term (τ ≤ 1 ms: see [`TAYLOR_LONGEST`] for the
/// digits the growing terms cost, 2 at worst); 60 terms at most, far more than 1 ms needs.
/// With `bending`, also their second derivatives c·F²·e^{Fτ_i} = Σ c·F^n·τ_i^{n−2}/(n−2)!
/// from the same products (without `bending` they are not computed: left as `c`). Given
/// `f_t` = Fᵀ and `c_t` = cᵀ, both handed to `emit` transposed (row r of the rows is column
/// r), by reference: returned, the 7 points' 11 kB would be copied whole. `product` is
/// Fᵀ·term ([`generator_product`] for the generator's own structure).
#[inline(always)]
fn rows_at<const R: usize, const N: usize, const P: usize>(
    f_t: &SMatrix<f64, N, N>,
    c_t: &SMatrix<f64, N, R>,
    taus: &[f64; P],
    bending: bool,
    product: impl Fn(&SMatrix<f64, N, N>, &SMatrix<f64, N, R>) -> SMatrix<f64, N, R>,
    emit: impl FnOnce(&[SMatrix<f64, N, R>; P], &[SMatrix<f64, N, R>; P]),
) {
    let longest = taus.iter().fold(0.0, |m: f64, t| m.max(*t));
    let mut term = *c_t;
    let mut sums = [term; P];
    // Each point's second derivative is assigned at n = 2 and summed after: no zeroed start
    // (a series that ends before its third term has none: zeroed then).
    let mut second = [term; P];
    if longest <= 0.0 {
        second = [SMatrix::zeros(); P];
        emit(&sums, &second);
        return;
    }
    let ratios = taus.map(|t| t / longest);
    let mut powers = [1.0; P];
    // (τ_i/τ_max)^(n−2) from the term n = 2 on.
    let mut lagged = [1.0; P];
    let mut largest = term.abs();
    let add = |sum: &mut SMatrix<f64, N, R>, term: &SMatrix<f64, N, R>, scale: f64| {
        for (s, t) in sum.as_mut_slice().iter_mut().zip(term.as_slice()) {
            *s += t * scale;
        }
    };
    for n in 1..60 {
        // Transposed, the rows are columns: Fᵀ·termᵀ runs down columns of N (see `dense`).
        term = product(f_t, &term);
        let scale = longest / n as f64;
        let mut going = false;
        for (t, l) in term.as_mut_slice().iter_mut().zip(largest.as_mut_slice()) {
            *t *= scale;
            *l = l.max(t.abs());
            going |= t.abs() > TAYLOR_TOLERANCE * *l;
        }
        // A point at τ = 0 (the sub-interval's start) is its first term alone: the later ones
        // would add term·0 to it.
        for ((sum, power), ratio) in sums.iter_mut().zip(&mut powers).zip(ratios) {
            if ratio != 0.0 {
                *power *= ratio;
                add(sum, &term, *power);
            }
        }
        if bending && n >= 2 {
            // term = c·F^n·τ_max^n/n!: times n(n−1)/τ_max² it is c·F^n·τ_max^(n−2)/(n−2)!.
            let weight = (n * (n - 1)) as f64 / (longest * longest);
            for ((d2, lag), ratio) in second.iter_mut().zip(&mut lagged).zip(ratios) {
                if n == 2 {
                    *d2 = term * weight;
                } else if ratio != 0.0 {
                    add(d2, &term, weight * *lag);
                }
                *lag *= ratio;
            }
        }
        if !going {
            if bending && n < 2 {
                second = [SMatrix::zeros(); P];
            }
            break;
        }
    }
    emit(&sums, &second);
}

/// The entries (row of F, column) of the inputs' rows of the generator that are not 0: each
/// road height and the pitch moment move with their rates, by 1.
const UNIT_ENTRIES: [(usize, usize); 3] = [
    (ROAD_HEIGHT, ROAD_RATE),
    (ROAD_HEIGHT + 1, ROAD_RATE + 1),
    (MOMENT, MOMENT_RATE),
];

/// Fᵀ·`term` for the transposed generator `f_t` of [`generator`] on its first N states (BASE
/// or AUGMENTED), as [`super::dense::mul`] sums it (each column of the result over the rows
/// of F in order, skipping a zero entry of `term`), less products with its structural zeros:
/// of the inputs' rows of F only the road heights' and the pitch moment's have an entry, a 1
/// moving their rates' state, and the costate's rows read the costate alone. The skipped
/// products are 0, so the sums are the same to the last bit: 16 full columns of Fᵀ instead
/// of N, a third to a half of the work of the rows' series.
fn generator_product<const N: usize, const R: usize>(
    f_t: &SMatrix<f64, N, N>,
    term: &SMatrix<f64, N, R>,
) -> SMatrix<f64, N, R> {
    debug_assert!(
        (ROAD_HEIGHT..N).all(|k| (0..N).all(|i| {
            let unit = UNIT_ENTRIES.contains(&(k, i));
            let x = f_t[(i, k)];
            if unit {
                x == 1.0
            } else {
                (k >= COSTATE && i >= COSTATE) || x == 0.0
            }
        })),
        "a generator of another shape"
    );
    #[cfg(target_arch = "x86_64")]
    if super::dense::has_fma() {
        // SAFETY: the running CPU reported AVX2 and FMA.
        return unsafe { generator_product_fma(f_t, term) };
    }
    generator_product_with::<false, N, R>(f_t, term)
}

/// [`generator_product`] compiled for AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn generator_product_fma<const N: usize, const R: usize>(
    f_t: &SMatrix<f64, N, N>,
    term: &SMatrix<f64, N, R>,
) -> SMatrix<f64, N, R> {
    generator_product_with::<true, N, R>(f_t, term)
}

/// The body of [`generator_product`] (fused multiply-adds with `FMA`, as `dense::mul`).
#[inline(always)]
fn generator_product_with<const FMA: bool, const N: usize, const R: usize>(
    f_t: &SMatrix<f64, N, N>,
    term: &SMatrix<f64, N, R>,
) -> SMatrix<f64, N, R> {
    let add = |sum: &mut [f64], column: &[f64], x: f64| {
        for (s, &c) in sum.iter_mut().zip(column) {
            *s = if FMA { c.mul_add(x, *s) } else { *s + c * x };
        }
    };
    let columns = f_t.as_slice();
    // Each column written once into uninitialised storage, as dense::mul writes its own.
    super::dense::from_columns(term, |_, t| {
        let mut sum = [0.0; N];
        for (column, &x) in columns.chunks_exact(N).zip(t).take(ROAD_HEIGHT) {
            if x != 0.0 {
                add(&mut sum, column, x);
            }
        }
        // 1·x, once rounded either way.
        for (k, i) in UNIT_ENTRIES {
            if t[k] != 0.0 {
                sum[i] += t[k];
            }
        }
        for (column, &x) in columns.chunks_exact(N).zip(t).skip(COSTATE) {
            if x != 0.0 {
                add(&mut sum[COSTATE..], &column[COSTATE..], x);
            }
        }
        sum
    })
}

/// Writes the rows at the 5 Gauss nodes and the end (`values[1..]`, transposed: z̈, a_w, the
/// demands, the relative velocities, on the first `N` states; those a law has not 0) into the
/// fused rows.
#[inline(always)]
fn set_node_rows<const N: usize, const R: usize>(
    fused: &mut Fused,
    values: &[SMatrix<f64, N, R>; 7],
) {
    for (j, column) in fused.iter_mut().enumerate() {
        let at = |i: usize, r: usize| {
            if j < N && r < R {
                values[i][(j, r)]
            } else {
                0.0
            }
        };
        for i in 0..5 {
            column[HEAVE_AT + i] = at(i + 1, 0);
            column[WEIGHTED_AT + i] = at(i + 1, 1);
            column[DEMAND_NODES + 2 * i] = at(i + 1, 2);
            column[DEMAND_NODES + 2 * i + 1] = at(i + 1, 3);
            column[VELOCITY_NODES + 2 * i] = at(i + 1, 4);
            column[VELOCITY_NODES + 2 * i + 1] = at(i + 1, 5);
        }
        column[DEMAND_END] = at(6, 2);
        column[DEMAND_END + 1] = at(6, 3);
        column[VELOCITY_AT] = at(6, 4);
        column[VELOCITY_AT + 1] = at(6, 5);
    }
}

/// e^{F·τ} − I of an F whose states from [`BASE`] on neither move nor move the others (their
/// rows and columns are 0): that of the leading block, 0 after it.
fn exp_minus_identity_of_base(f: &Transition, tau: f64) -> Transition {
    let block: SMatrix<f64, BASE, BASE> = f.fixed_view::<BASE, BASE>(0, 0).into_owned() * tau;
    let mut out = Transition::zeros();
    out.fixed_view_mut::<BASE, BASE>(0, 0)
        .copy_from(&increment_of(&block));
    out
}

/// e^{F·τ} − I where the costate drives no other state (a semi-active pair with neither
/// corner on the demand: its forces −c·v read only the relative velocities, and the costate
/// only the checked demands): F is block diagonal, and so is e^{Fτ} − I, two exponentials of
/// 24 and 8 states at (24³ + 8³)/32³ = 44 % of the work. None where F couples them.
fn exp_minus_identity_of_blocks(f: &Transition, tau: f64) -> Option<Transition> {
    let coupled = f
        .fixed_view::<BASE, 8>(0, COSTATE)
        .iter()
        .any(|&x| x != 0.0)
        || f.fixed_view::<8, BASE>(COSTATE, 0)
            .iter()
            .any(|&x| x != 0.0);
    if coupled {
        return None;
    }
    let mut out = exp_minus_identity_of_base(f, tau);
    let costate: SMatrix<f64, 8, 8> = f.fixed_view::<8, 8>(COSTATE, COSTATE).into_owned() * tau;
    out.fixed_view_mut::<8, 8>(COSTATE, COSTATE)
        .copy_from(&increment_of(&costate));
    Some(out)
}

/// e^A − I by [`exp_minus_identity`], or (its Padé denominator singular, which no physical
/// car's generator makes) e^A − I from the plain exponential, a rounding of I less exact.
fn increment_of<const N: usize>(a: &SMatrix<f64, N, N>) -> SMatrix<f64, N, N>
where
    nalgebra::Const<N>: nalgebra::DimMin<nalgebra::Const<N>, Output = nalgebra::Const<N>>,
{
    exp_minus_identity(a).unwrap_or_else(|| a.exp() - SMatrix::<f64, N, N>::identity())
}

/// Adds to `sums` ∫z̈², ∫a_w², ∫a_w⁴ over [0, θ·`length`] of a piece whose z̈ and a_w are the
/// polynomials `heave` and `weighted` in θ, by 5-point Gauss–Legendre (smooth there).
#[inline(always)]
fn add_comfort(sums: &mut [f64; 3], heave: &[f64], weighted: &[f64], theta: f64, length: f64) {
    for (x, w) in GAUSS_NODES.iter().zip(GAUSS_WEIGHTS) {
        let at = 0.5 * theta * (1.0 + x);
        let zdd = horner(heave, at);
        let aw = horner(weighted, at);
        let aw2 = aw * aw;
        let weight = 0.5 * theta * length * w;
        sums[0] += weight * zdd * zdd;
        sums[1] += weight * aw2;
        sums[2] += weight * aw2 * aw2;
    }
}

/// The demands (N) and relative velocities (m/s) at `z` from the check rows `check`: the
/// columns summed in order, with AVX2 where the CPU has it (`fma`; the same multiplies and
/// adds, no fused ones, so the same bits). Borrowed: a product with a cached slot's field by
/// value moves its kilobyte into the product first.
#[inline(always)]
fn signals_at(check: &Checks, z: &[f64; AUGMENTED], fma: bool) -> ([f64; 2], [f64; 2]) {
    #[cfg(target_arch = "x86_64")]
    if fma {
        // SAFETY: `fma` is true only where the running CPU reported AVX2 and FMA.
        return unsafe { signals_avx(check, z) };
    }
    let _ = fma;
    signals_with(check, z)
}

/// [`signals_at`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
fn signals_avx(check: &Checks, z: &[f64; AUGMENTED]) -> ([f64; 2], [f64; 2]) {
    signals_with(check, z)
}

/// The body of [`signals_at`].
#[inline(always)]
fn signals_with(check: &Checks, z: &[f64; AUGMENTED]) -> ([f64; 2], [f64; 2]) {
    let mut s = [0.0; 4];
    for (column, zj) in check.as_slice().chunks_exact(4).zip(z) {
        for (si, cj) in s.iter_mut().zip(column) {
            *si += cj * zj;
        }
    }
    ([s[0], s[1]], [s[2], s[3]])
}

/// Whether every force in `u` (N) is within `bound` (N) in magnitude.
fn within(u: &[f64], bound: f64) -> bool {
    u.iter().all(|f| f.abs() <= bound)
}

/// Whether the self-tuning law's demands in the fused rows `acc` (at the 5 nodes and the
/// end) stay within `bound` (N).
fn demands_within(acc: &[f64], bound: f64) -> bool {
    within(&acc[DEMAND_END..VELOCITY_AT], bound) && within(&acc[DEMAND_NODES..CHECKED], bound)
}

/// Longest gap between two checked points of a sub-interval, as a fraction of it: its start,
/// the 5 Gauss nodes and its end (nodes 2–3 and 3–4 are 0.269 apart).
pub(super) const CHECK_GAP: f64 = 0.27;

/// The bending bound of the switching functions s = S·z over a sub-interval of `length` s: a
/// function with the same sign and |s| > M at its two ends cannot reach 0 between them if
/// M ≥ max|s̈|·length²/8. s̈ = S·F²·e^{Fτ}·z0, so |s̈| ≤ Σ_j |(S·F²·e^{Fτ})_j|·|z0_j|; the row
/// maxima are taken at the start, the 5 Gauss nodes and the end (`bending`: S·F²·e^{Fτ} at
/// each) and doubled for the stretches between them (the rows are sums of the car's modes
/// and vary by far less than 2× over the 0.27 of a sub-interval between two of them). A step
/// checks the ends only, with this margin; where that is too tight to call, it looks again at
/// the 5 nodes with the margin of their gaps, CHECK_GAP² of it, before it takes the Taylor
/// series (the ends alone cost 127 fewer instructions a step than the nodes at every step; the
/// second look spares most of the series the ends' wider margin would ask for).
fn switching_margins<const P: usize>(
    second: &[SMatrix<f64, AUGMENTED, 6>; P],
    c: [f64; 2],
    length: f64,
) -> SMatrix<f64, 6, AUGMENTED> {
    let mut bend = SMatrix::<f64, 6, AUGMENTED>::zeros();
    let scale = 2.0 * length * length / 8.0;
    for (j, column) in bend.as_mut_slice().chunks_exact_mut(6).enumerate() {
        for rows in second {
            // The rows' order in the build: z̈, a_w, d1, d2, v1, v2.
            let (d, v) = ([rows[(j, 2)], rows[(j, 3)]], [rows[(j, 4)], rows[(j, 5)]]);
            for (m, s) in column.iter_mut().zip(Switching::values(c, &d, &v)) {
                *m = m.max(s.abs());
            }
        }
        for m in column.iter_mut() {
            *m *= scale;
        }
    }
    bend
}

/// Where a Taylor piece's signals are checked, as fractions θ of the piece: its start, the
/// 5 Gauss nodes and its end.
const CHECK_POINTS: [f64; 7] = [
    0.0,
    0.5 * (1.0 + GAUSS_NODES[0]),
    0.5 * (1.0 + GAUSS_NODES[1]),
    0.5 * (1.0 + GAUSS_NODES[2]),
    0.5 * (1.0 + GAUSS_NODES[3]),
    0.5 * (1.0 + GAUSS_NODES[4]),
    1.0,
];

impl Default for ExactStepper {
    fn default() -> Self {
        Self {
            slots: (0..SLOTS).map(|_| Discretisation::default()).collect(),
            series: Some(Series::buffer()),
            ..Self::unallocated()
        }
    }
}

impl ExactStepper {
    /// A placeholder without slots (nothing allocated) to move a stepper out of a plant with;
    /// [`ExactStepper::recycled`] makes it whole.
    pub fn unallocated() -> Self {
        Self {
            slots: Box::default(),
            next: 0,
            taken: 0,
            built: 0,
            located: 0,
            fma: has_fma(),
            last: 0,
            wanted: f64::NAN,
            last_piece: 0,
            series: None,
        }
    }

    /// This stepper as [`ExactStepper::default`] makes one, but in its own allocation: a sweep
    /// resets and initialises an instance per run, and allocating and zeroing 490 kB of new
    /// slots at each (twice a run) is work a run need not do.
    pub fn recycled(mut self) -> Self {
        if self.slots.len() != SLOTS || self.series.is_none() {
            return Self::default();
        }
        self.invalidate();
        Self {
            slots: self.slots,
            series: self.series,
            ..Self::unallocated()
        }
    }
}

impl ExactStepper {
    /// The slot already holding the discretisation for `key`, if any.
    fn cached(&self, key: Key) -> Option<usize> {
        self.slots
            .iter()
            .position(|d| d.key.is_some_and(|k| same_key(k, key)))
    }

    /// The slot of a step of `h` s at `speed` under `law` if it is the one the last step
    /// used: no sub-interval count to work out (the same h has the same count).
    fn last_used(&self, law: LinearLaw, h: f64, speed: f64) -> Option<usize> {
        let k = self.slots.get(self.last)?.key?;
        (k.1 == speed && k.3 == law.tag() && (k.0 - h).abs() <= SAME_STEP * k.0)
            .then_some(self.last)
    }

    /// Whether steps use the AVX2/FMA kernel; tests switch it off to compare both paths.
    pub fn set_fma(&mut self, on: bool) {
        self.fma = on && has_fma();
    }

    /// Exact steps taken since the instance was created.
    pub fn taken(&self) -> u64 {
        self.taken
    }

    /// Discretisations built since the instance was created.
    pub fn built(&self) -> u64 {
        self.built
    }

    /// Semi-active switches located inside exact steps since the instance was created.
    pub fn located(&self) -> u64 {
        self.located
    }

    /// Forgets the cached discretisations (the car changed).
    pub fn invalidate(&mut self) {
        for d in &mut self.slots {
            d.key = None;
        }
    }

    /// The slot holding the discretisation for a step of `h` s at `speed` m/s under `law`;
    /// cheap when cached, else built in the oldest slot.
    fn prepare(
        &mut self,
        car: &HalfCar,
        wk: &WeightingFilter,
        law: LinearLaw,
        h: f64,
        speed: f64,
    ) -> usize {
        if let Some(i) = self.last_used(law, h, speed) {
            return i;
        }
        let key = key(law, h, speed);
        if let Some(i) = self.cached(key) {
            self.last = i;
            return i;
        }
        self.last = self.next;
        let slot = self.next;
        self.next = (slot + 1) % SLOTS;
        self.built += 1;
        #[cfg(target_arch = "x86_64")]
        if self.fma {
            // SAFETY: `fma` is true only where the running CPU reported AVX2 and FMA.
            unsafe { self.slots[slot].build_avx(car, wk, law, key) };
            return slot;
        }
        self.slots[slot].build(car, wk, law, key);
        slot
    }
}

impl Discretisation {
    /// Fills this slot for `key` under `law`. Out of line and cold: its 40 kB of matrices
    /// would otherwise make every cached lookup probe that much stack.
    #[cold]
    #[inline(never)]
    fn build(&mut self, car: &HalfCar, wk: &WeightingFilter, law: LinearLaw, key: Key) {
        self.fill(car, wk, law, key);
    }

    /// [`Discretisation::build`] compiled for AVX2 and FMA: the rows' series and the copies
    /// into the fused columns run 4 entries at a time.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    #[cold]
    #[inline(never)]
    fn build_avx(&mut self, car: &HalfCar, wk: &WeightingFilter, law: LinearLaw, key: Key) {
        self.fill(car, wk, law, key);
    }

    /// The body of [`Discretisation::build`].
    #[inline(always)]
    fn fill(&mut self, car: &HalfCar, wk: &WeightingFilter, law: LinearLaw, key: Key) {
        let d = self;
        let sub = key.0 / key.2 as f64;
        let (f, heave, weighted, check) = generator(car, wk, law);
        // A passive car has no costate: its e^{Fτ} is that of the first BASE states (the
        // rest stays the identity), at (24/32)³ of the work. The propagation keeps e^{Fτ} − I
        // (see [`super::exponential`]); the checks take e^{Fτ} itself.
        let passive = matches!(law, LinearLaw::Passive);
        let increment = if passive {
            exp_minus_identity_of_base(&f, sub)
        } else {
            exp_minus_identity_of_blocks(&f, sub).unwrap_or_else(|| increment_of(&(f * sub)))
        };
        d.sub = sub;
        for (j, column) in d.generator.iter_mut().enumerate() {
            for i in 0..ROAD_HEIGHT {
                column[i] = f[(i, j)];
            }
            column[TAYLOR_HEAVE] = heave[j];
            column[TAYLOR_WEIGHTED] = weighted[j];
            column[TAYLOR_DEMAND] = check[(0, j)];
            column[TAYLOR_DEMAND + 1] = check[(1, j)];
            column[TAYLOR_VELOCITY] = check[(2, j)];
            column[TAYLOR_VELOCITY + 1] = check[(3, j)];
            for i in 0..8 {
                column[TAYLOR_COSTATE + i] = f[(COSTATE + i, j)];
                column[TAYLOR_INPUTS + i] = f[(ROAD_HEIGHT + i, j)];
            }
        }
        d.check = check;
        // Only rows of e^{Fτ} are needed, c·e^{Fτ}, at the sub-interval's start, its five
        // nodes and its end, by one shared series: z̈, a_w and the demands, and for the
        // semi-active law the relative velocities and, from the same series, their second
        // derivatives and the demands' (the bending of its switching functions).
        let mut taus = [sub; 7];
        taus[0] = 0.0;
        for (t, x) in taus[1..6].iter_mut().zip(GAUSS_NODES) {
            *t = 0.5 * sub * (1.0 + x);
        }
        // The rows transposed, as the series takes them: z̈, a_w, d1, d2, v1, v2.
        let mut rows = SMatrix::<f64, AUGMENTED, 6>::zeros();
        rows.set_column(0, &heave);
        rows.set_column(1, &weighted);
        rows.fixed_columns_mut::<4>(2).copy_from(&check.transpose());
        let f_t = f.transpose();
        let fused = &mut d.fused;
        d.bend = SMatrix::zeros();
        match law {
            LinearLaw::Passive => {
                let head = rows.fixed_view::<BASE, 4>(0, 0).into_owned();
                let f_head = f_t.fixed_view::<BASE, BASE>(0, 0).into_owned();
                rows_at(
                    &f_head,
                    &head,
                    &taus,
                    false,
                    generator_product,
                    |values, _| set_node_rows(fused, values),
                );
            }
            LinearLaw::Feedback(_) => {
                let head = rows.fixed_columns::<4>(0).into_owned();
                rows_at(&f_t, &head, &taus, false, generator_product, |values, _| {
                    set_node_rows(fused, values)
                });
            }
            LinearLaw::SemiActive(_, c, _) => {
                let bend = &mut d.bend;
                rows_at(
                    &f_t,
                    &rows,
                    &taus,
                    true,
                    generator_product,
                    |values, second| {
                        set_node_rows(fused, values);
                        *bend = switching_margins(second, c, sub);
                    },
                );
            }
        }
        for (w, g) in d.weights.iter_mut().zip(GAUSS_WEIGHTS) {
            *w = 0.5 * sub * g;
        }
        for (j, column) in d.fused.iter_mut().enumerate() {
            for i in 0..ROAD_HEIGHT {
                column[i] = increment[(i, j)];
            }
            for i in 0..8 {
                column[COSTATE_AT + i] = increment[(COSTATE + i, j)];
            }
        }
        d.key = Some(key);
    }
}

impl ExactStepper {
    /// One exact step of `h` s at constant `speed` under `law` from mechanical state `mech`
    /// and Wk state `wk_state`, with road heights and rates `road` constant-rate over the whole
    /// step (no breakpoint crossed), the pitch moment `moment[0]` + `moment[1]`·t, the
    /// feed-forward's constant window-end forces `feedforward` (N) and its costate `costate`
    /// (no breakpoint enters or leaves a window; g at the end is written back). None when the step is not linear: the demand
    /// reaches FORCE_MARGIN·`force_limit` at a checked point, or (semi-active) a corner's
    /// region is not the same, with a margin, at every checked point.
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        car: &HalfCar,
        wk: &WeightingFilter,
        law: LinearLaw,
        h: f64,
        speed: f64,
        mech: &[f64; 8],
        wk_state: &[f64; WK_STATES],
        road: &RoadInput,
        moment: [f64; 2],
        feedforward: [f64; 2],
        costate: &mut [f64; 8],
        force_limit: f64,
    ) -> Option<ExactStep> {
        let inputs = (h, speed, mech, wk_state, road, moment, feedforward);
        #[cfg(target_arch = "x86_64")]
        if self.fma && matches!(law, LinearLaw::SemiActive(..)) {
            // SAFETY: `fma` is true only where the running CPU reported AVX2 and FMA.
            return unsafe { self.step_avx(car, wk, law, inputs, costate, force_limit) };
        }
        self.step_body(car, wk, law, inputs, costate, force_limit)
    }

    /// [`ExactStepper::step`] compiled for AVX2 and FMA: its kernels inline into it (a
    /// function of those features cannot inline into one without them, and each returned
    /// array was copied out), and its copies and tests of the augmented state run 4 wide.
    /// No multiply and add is fused that [`ExactStepper::step_body`] does not fuse: the same
    /// bits. Taken by the semi-active law only (the others' steps measured slower so).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn step_avx(
        &mut self,
        car: &HalfCar,
        wk: &WeightingFilter,
        law: LinearLaw,
        inputs: StepInputs,
        costate: &mut [f64; 8],
        force_limit: f64,
    ) -> Option<ExactStep> {
        self.step_body(car, wk, law, inputs, costate, force_limit)
    }

    /// The body of [`ExactStepper::step`].
    #[inline(always)]
    fn step_body(
        &mut self,
        car: &HalfCar,
        wk: &WeightingFilter,
        law: LinearLaw,
        (h, speed, mech, wk_state, road, moment, feedforward): StepInputs,
        costate: &mut [f64; 8],
        force_limit: f64,
    ) -> Option<ExactStep> {
        let mut z = [0.0; AUGMENTED];
        z[COSTATE..].copy_from_slice(costate);
        z[..8].copy_from_slice(mech);
        z[WK..WK + WK_STATES].copy_from_slice(wk_state);
        z[ROAD_HEIGHT] = road.height[0];
        z[ROAD_HEIGHT + 1] = road.height[1];
        z[ROAD_RATE] = road.rate[0];
        z[ROAD_RATE + 1] = road.rate[1];
        z[MOMENT] = moment[0];
        z[MOMENT_RATE] = moment[1];
        z[FEEDFORWARD] = feedforward[0];
        z[FEEDFORWARD + 1] = feedforward[1];
        let inputs = !all_zero(&z[ROAD_HEIGHT..BASE]);
        if !inputs && all_zero(&z[..ROAD_HEIGHT]) && all_zero(&z[COSTATE..]) {
            // A car at rest on a level road with no input stays there, exactly: after the
            // flush has zeroed the decayed states, a long flat stretch costs nothing.
            self.taken += 1;
            return Some(ExactStep {
                mech: [0.0; 8],
                wk: [0.0; WK_STATES],
                energy: 0.0,
                weighted_energy: 0.0,
                weighted_dose: 0.0,
            });
        }
        let bound = FORCE_MARGIN * force_limit;
        // The demands (N) and relative velocities (m/s) at the start (semi-active only).
        let mut start = ([0.0; 2], [0.0; 2]);
        let law = match law {
            LinearLaw::SemiActive(k, c, _) => {
                // The region pair at the step start decides the law of the whole step.
                if !(0.0 <= c[0] && c[0] < c[1]) {
                    return None;
                }
                let (demand, v, regions) = semi_active_start(car, &k, c, &z);
                start = (demand, v);
                LinearLaw::SemiActive(k, c, regions)
            }
            other => other,
        };
        let slot = self.prepare(car, wk, law, h, speed);
        let d = &self.slots[slot];
        let parts = d.key.map_or(1, |k| k.2);
        let mut sums = [0.0; 3];
        let carried = !all_zero(costate);
        match law {
            LinearLaw::Passive => d.propagate(parts, &mut z, &mut sums, inputs, self.fma),
            LinearLaw::Feedback(_) => {
                let start = d.check.fixed_rows::<2>(0) * Augmented::from(z);
                if !within(start.as_slice(), bound) {
                    return None;
                }
                for _ in 0..parts {
                    // The demands at the nodes and at the end; the end is the next start.
                    if carried {
                        let acc = combine::<WITH_COSTATE, AUGMENTED, FUSED>(&d.fused, &z, self.fma);
                        if !demands_within(&acc, bound) {
                            return None;
                        }
                        d.advance(&acc, &mut z, &mut sums);
                    } else {
                        let acc = combine_base::<CHECKED>(&d.fused, &z, inputs, self.fma);
                        if !demands_within(&acc, bound) {
                            return None;
                        }
                        d.advance(&acc, &mut z, &mut sums);
                    }
                }
            }
            LinearLaw::SemiActive(k, c, _) => {
                let mut checks = Switching::new(c, &start.0, &start.1, bound);
                let (mut slot, mut start) = (slot, start);
                for part in 0..parts {
                    let d = &self.slots[slot];
                    if part > 0 {
                        start = signals_at(&d.check, &z, self.fma);
                    }
                    // One sub-interval: a failed check leaves z and sums as they were.
                    let exact = d.propagate_switching(
                        1, &mut z, &mut sums, start, &checks, inputs, self.fma,
                    );
                    if exact.is_none() {
                        // The law switches inside this sub-interval (or a check was too
                        // close to call): locate the switches, then go on under the new pair.
                        let sub = d.sub;
                        let (end, more, next) =
                            self.across_switches(car, wk, k, checks, h, sub, speed, &z)?;
                        z = end;
                        add_sums(&mut sums, more);
                        if next.signs != checks.signs && part + 1 < parts {
                            let law = LinearLaw::SemiActive(k, c, regions_of(&next.signs));
                            slot = self.prepare(car, wk, law, h, speed);
                        }
                        checks = next;
                    }
                }
            }
        }
        if carried {
            costate.copy_from_slice(&z[COSTATE..]);
        }
        self.taken += 1;
        Some(ExactStep::from_augmented(&z, sums))
    }
}

impl ExactStepper {
    /// One exact step of `h` s at constant `speed` across road breakpoints, passive or under
    /// the preview LQR (`law`): the `pieces` (sorted by start, the first at 0) each hold a
    /// road of constant rates, the feed-forward's window-end forces and the jump of the preview
    /// costate at their start, until the next one; `costate` is g at the step's start. A piece
    /// whose length has a cached e^{Fτ} (the 1 mm segments of the paper bump all have one
    /// length at one speed) is propagated by it; the others (the partial pieces at the step's
    /// ends) by the Taylor series of e^{Fτ}·z, summed to rounding. ∫z̈², ∫a_w², ∫a_w⁴ by
    /// 5-point Gauss–Legendre on every piece, where they are smooth. None (RK4 then) when a
    /// Taylor series does not converge or the demand reaches FORCE_MARGIN·`force_limit` at a
    /// checked point (each piece's start, Gauss nodes and end).
    #[allow(clippy::too_many_arguments)]
    pub fn pieces(
        &mut self,
        car: &HalfCar,
        wk: &WeightingFilter,
        law: LinearLaw,
        h: f64,
        speed: f64,
        mech: &[f64; 8],
        wk_state: &[f64; WK_STATES],
        pieces: &[Piece],
        moment: [f64; 2],
        costate: &mut [f64; 8],
        force_limit: f64,
    ) -> Option<ExactStep> {
        let checked = !matches!(law, LinearLaw::Passive);
        let bound = FORCE_MARGIN * force_limit;
        // Semi-active: the region pair at the step's start, switched where a switching
        // function changes sign inside a piece.
        let mut law = law;
        let mut switching = None;
        let mut z = [0.0; AUGMENTED];
        z[..8].copy_from_slice(mech);
        z[WK..WK + WK_STATES].copy_from_slice(wk_state);
        z[COSTATE..].copy_from_slice(costate);
        let mut sums = [0.0; 3];
        for (k, piece) in pieces.iter().enumerate() {
            for (g, jump) in z[COSTATE..].iter_mut().zip(&piece.jump) {
                *g += jump;
            }
            let end = pieces.get(k + 1).map_or(h, |p| p.start);
            let length = end - piece.start;
            if length <= 0.0 {
                continue;
            }
            // The road and moment are re-anchored at every piece: nothing drifts.
            z[ROAD_HEIGHT..ROAD_HEIGHT + 2].copy_from_slice(&piece.road.height);
            z[ROAD_RATE..ROAD_RATE + 2].copy_from_slice(&piece.road.rate);
            z[MOMENT] = moment[0] + moment[1] * piece.start;
            z[MOMENT_RATE] = moment[1];
            z[FEEDFORWARD..COSTATE].copy_from_slice(&piece.feedforward);
            if let (LinearLaw::SemiActive(k, c, _), None) = (law, switching) {
                if !(0.0 <= c[0] && c[0] < c[1]) {
                    return None;
                }
                let (demand, v, regions) = semi_active_start(car, &k, c, &z);
                switching = Some(Switching::new(c, &demand, &v, bound));
                law = LinearLaw::SemiActive(k, c, regions);
            }
            // Both ends on breakpoints: a whole segment, whose length recurs.
            let between = k > 0 && k + 1 < pieces.len();
            let key = key(law, length, speed);
            let hit = self.slots[self.last_piece]
                .key
                .is_some_and(|k| same_key(k, key));
            let found = if hit {
                Some(self.last_piece)
            } else {
                self.cached(key)
            };
            if let (Some(slot), true) = (found, between) {
                self.last_piece = slot;
            }
            let slot = match found {
                Some(slot) => Some(slot),
                None if between && same_key((self.wanted, speed, key.2, key.3), key) => {
                    Some(self.prepare(car, wk, law, length, speed))
                }
                None => {
                    if between {
                        self.wanted = length;
                    }
                    None
                }
            };
            match (slot, switching) {
                (slot, Some(checks)) => {
                    let LinearLaw::SemiActive(k, c, _) = law else {
                        unreachable!("semi-active checks without the semi-active law")
                    };
                    let (z0, sums0) = (z, sums);
                    let cached = slot.and_then(|slot| {
                        let d = &self.slots[slot];
                        let start = signals_at(&d.check, &z, self.fma);
                        let inputs = !all_zero(&z[ROAD_HEIGHT..BASE]);
                        d.propagate_switching(
                            key.2, &mut z, &mut sums, start, &checks, inputs, self.fma,
                        )
                    });
                    if cached.is_none() {
                        // No cached piece, or its law switches inside: by Taylor series,
                        // switching the region pair where a switching function changes sign.
                        (z, sums) = (z0, sums0);
                        let mut checks = checks;
                        let parts = super::solver::substeps(length, TAYLOR_LONGEST);
                        for _ in 0..parts {
                            let piece = length / parts as f64;
                            let (end, more, next) =
                                self.across_switches(car, wk, k, checks, h, piece, speed, &z)?;
                            (z, checks) = (end, next);
                            add_sums(&mut sums, more);
                        }
                        switching = Some(checks);
                        law = LinearLaw::SemiActive(k, c, regions_of(&checks.signs));
                    }
                }
                (Some(slot), None) if checked => {
                    let d = &self.slots[slot];
                    let start = d.check.fixed_rows::<2>(0) * Augmented::from(z);
                    if !within(start.as_slice(), bound) {
                        return None;
                    }
                    for _ in 0..key.2 {
                        let acc = combine::<WITH_COSTATE, AUGMENTED, FUSED>(&d.fused, &z, self.fma);
                        if !demands_within(&acc, bound) {
                            return None;
                        }
                        d.advance(&acc, &mut z, &mut sums);
                    }
                }
                (Some(slot), None) => {
                    let inputs = !all_zero(&z[ROAD_HEIGHT..BASE]);
                    self.slots[slot].propagate(key.2, &mut z, &mut sums, inputs, self.fma)
                }
                (None, _) => {
                    // Any slot of this law at this speed holds F (it does not depend on h).
                    let slot = self.prepare(car, wk, law, h, speed);
                    let parts = super::solver::substeps(length, TAYLOR_LONGEST);
                    for _ in 0..parts {
                        let piece = length / parts as f64;
                        if checked {
                            let demands = self
                                .taylor::<TAYLOR_ROWS, AUGMENTED>(slot, piece, &mut z, &mut sums)?;
                            if !demands.iter().all(|d| within(d, bound)) {
                                return None;
                            }
                        } else {
                            self.taylor::<TAYLOR_PASSIVE, BASE>(slot, piece, &mut z, &mut sums)?;
                        }
                    }
                }
            }
        }
        costate.copy_from_slice(&z[COSTATE..]);
        self.taken += 1;
        Some(ExactStep::from_augmented(&z, sums))
    }

    /// Moves `z` over `length` s by the Taylor series Σ (length·F)^n·z/n! of the generator in
    /// `slot` (its first `R` rows on the first `C` states: without or with the costate and the
    /// demands), adding the piece's comfort integrals to `sums` from the series of z̈ and a_w
    /// at the Gauss nodes. Returns the demands (N, [front, rear]) at the piece's start, its
    /// Gauss nodes and its end (zeros without them). None when the series has not converged
    /// in [`TAYLOR_TERMS`].
    fn taylor<const R: usize, const C: usize>(
        &self,
        slot: usize,
        length: f64,
        z: &mut [f64; AUGMENTED],
        sums: &mut [f64; 3],
    ) -> Option<[[f64; 2]; 7]> {
        #[cfg(target_arch = "x86_64")]
        if self.fma {
            // SAFETY: `fma` is true only where the running CPU reported AVX2 and FMA.
            return unsafe { self.taylor_avx::<R, C>(slot, length, z, sums) };
        }
        self.taylor_series::<R, C>(slot, length, z, sums)
    }

    /// [`ExactStepper::taylor`] compiled for AVX2 and FMA: its per-state loops (add a term,
    /// track the largest, test convergence) run 4 states at a time.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn taylor_avx<const R: usize, const C: usize>(
        &self,
        slot: usize,
        length: f64,
        z: &mut [f64; AUGMENTED],
        sums: &mut [f64; 3],
    ) -> Option<[[f64; 2]; 7]> {
        self.taylor_series::<R, C>(slot, length, z, sums)
    }

    /// The body of [`ExactStepper::taylor`].
    #[inline(always)]
    fn taylor_series<const R: usize, const C: usize>(
        &self,
        slot: usize,
        length: f64,
        z: &mut [f64; AUGMENTED],
        sums: &mut [f64; 3],
    ) -> Option<[[f64; 2]; 7]> {
        let g = &self.slots[slot].generator;
        let mut term = *z;
        let mut largest = term.map(f64::abs);
        // The terms summed apart and added once: z itself then takes one rounding a piece.
        let mut increment = [0.0; AUGMENTED];
        // Coefficients of z̈, a_w and the demands at θ·length as polynomials in θ.
        let mut heave = [0.0; TAYLOR_TERMS];
        let mut weighted = [0.0; TAYLOR_TERMS];
        let mut demand = [[0.0; TAYLOR_TERMS]; 2];
        let with_costate = R > TAYLOR_COSTATE;
        let mut used = 0;
        let mut acc = [0.0; TAYLOR_ALL];
        for n in 0..TAYLOR_TERMS {
            // From the third term on the inputs' part of a term is 0 (they are affine in
            // time): a passive series skips their columns. Only the first term needs the
            // inputs' rows.
            if n == 0 {
                combine_into::<TAYLOR_ALL, C>(g, &term, self.fma, &mut acc);
            } else if n >= 2 && C == BASE {
                combine_into::<R, ROAD_HEIGHT>(g, &term, self.fma, &mut acc);
            } else if n >= 2 && R > TAYLOR_COSTATE {
                combine_costate_into::<R>(g, &term, self.fma, &mut acc);
            } else {
                combine_into::<R, C>(g, &term, self.fma, &mut acc);
            }
            heave[n] = acc[TAYLOR_HEAVE];
            weighted[n] = acc[TAYLOR_WEIGHTED];
            if R > TAYLOR_DEMAND {
                demand[0][n] = acc[TAYLOR_DEMAND];
                demand[1][n] = acc[TAYLOR_DEMAND + 1];
            }
            used = n + 1;
            let scale = length / (n + 1) as f64;
            // Fixed-length runs without a branch per state, so that they vectorise: each
            // entry gets its term, and any term above the tolerance keeps the series going.
            let mut going = false;
            let mut add = |states: std::ops::Range<usize>, rows: std::ops::Range<usize>| {
                for (i, &rate) in states.zip(&acc[rows]) {
                    let t = rate * scale;
                    term[i] = t;
                    increment[i] += t;
                    largest[i] = largest[i].max(t.abs());
                    going |= t.abs() > TAYLOR_TOLERANCE * largest[i];
                }
            };
            add(0..ROAD_HEIGHT, 0..ROAD_HEIGHT);
            if n == 0 {
                add(ROAD_HEIGHT..BASE, TAYLOR_INPUTS..TAYLOR_ALL);
            }
            if with_costate {
                add(COSTATE..AUGMENTED, TAYLOR_COSTATE..TAYLOR_COSTATE + 8);
            }
            // The inputs' part is 0 from the third term on; a passive series leaves their
            // (ignored) entries of `term` as they are.
            if n > 0 && C != BASE {
                term[ROAD_HEIGHT..BASE].fill(0.0);
            }
            let negligible = !going;
            if negligible {
                break;
            }
            if n + 1 == TAYLOR_TERMS {
                return None;
            }
        }
        for (zi, dz) in z.iter_mut().zip(&increment) {
            *zi += dz;
        }
        let at = |c: &[f64], theta: f64| horner(&c[..used], theta);
        let mut demands = [[0.0; 2]; 7];
        add_comfort(sums, &heave[..used], &weighted[..used], 1.0, length);
        if with_costate {
            for (p, theta) in CHECK_POINTS.iter().enumerate() {
                for i in 0..2 {
                    demands[p][i] = at(&demand[i], *theta);
                }
            }
        }
        Some(demands)
    }
}

impl Discretisation {
    /// Moves `z` over `parts` sub-intervals under a law with nothing to check, adding their
    /// comfort integrals to `sums` (`inputs`: whether any input of `z` is non-zero).
    #[inline(always)]
    fn propagate(
        &self,
        parts: usize,
        z: &mut [f64; AUGMENTED],
        sums: &mut [f64; 3],
        inputs: bool,
        fma: bool,
    ) {
        for _ in 0..parts {
            let acc = combine_base::<UNCHECKED>(&self.fused, z, inputs, fma);
            self.advance(&acc, z, sums);
        }
    }

    /// Moves `z` over one sub-interval from the fused rows `acc` applied to it, and adds the
    /// sub-interval's ∫z̈², ∫a_w², ∫a_w⁴ to `sums`.
    #[inline(always)]
    fn advance(&self, acc: &[f64], z: &mut [f64; AUGMENTED], sums: &mut [f64; 3]) {
        for i in 0..5 {
            let zdd = acc[HEAVE_AT + i];
            let aw = acc[WEIGHTED_AT + i];
            let aw2 = aw * aw;
            sums[0] += self.weights[i] * zdd * zdd;
            sums[1] += self.weights[i] * aw2;
            sums[2] += self.weights[i] * aw2 * aw2;
        }
        // The rows hold e^{Fτ} − I: the step adds them (see [`super::exponential`]).
        for (zi, dz) in z[..ROAD_HEIGHT].iter_mut().zip(&acc[..ROAD_HEIGHT]) {
            *zi += dz;
        }
        if let Some(g) = acc.get(COSTATE_AT..WITH_COSTATE) {
            for (zi, dz) in z[COSTATE..].iter_mut().zip(g) {
                *zi += dz;
            }
        }
        // Affine road heights and pitch moment, constant rates and feed-forward.
        z[ROAD_HEIGHT] += z[ROAD_RATE] * self.sub;
        z[ROAD_HEIGHT + 1] += z[ROAD_RATE + 1] * self.sub;
        z[MOMENT] += z[MOMENT_RATE] * self.sub;
    }
}

#[path = "switches.rs"]
mod switches;

#[cfg(test)]
#[path = "stepper_tests.rs"]
mod tests;
