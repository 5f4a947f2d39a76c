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
//! at the step start gives the law of the step, cached per pair in a few slots, and the step
//! is kept only if the switching functions v_i, d_i + c_min·v_i and d_i + c_max·v_i (linear
//! in the state) keep their signs, clear of 0 by a bending margin, at every checked point.
//!
//! Steps where a wheel or a preview window meets a breakpoint (the paper bump, 1 mm apart),
//! a ramping speed, a semi-active switch and saturated stretches fall back to the RK4
//! substeps of [`super::solver`].

use super::comfort::{WK_STATES, WeightingFilter};
use super::halfcar::{Forces, HalfCar, MechState, RATE, RoadInput};
use nalgebra::{SMatrix, SVector};

/// Size of the augmented state `[mech (8), Wk (8), zr1, zr2, żr1, żr2, M, Ṁ, u_ff1, u_ff2]`.
pub const AUGMENTED: usize = 24;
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
/// Position of the preview feed-forward forces [front, rear] (N), constant over a step.
const FEEDFORWARD: usize = 22;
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

/// States below this fraction of their nominal magnitude are set to exactly 0 after a step.
///
/// On a flat road every state decays towards 0 and, left alone, reaches subnormal numbers
/// (body heave ≈ 1e-321 m after 300 s), where each floating-point operation costs 10–100×.
/// 1e-30 of a nominal (1e-31 m of heave) means nothing physically, and every quantity a step
/// forms from states this large or larger (products with the model's coefficients, squares
/// and fourth powers in the comfort integrals: (1e-32)⁴ = 1e-128) stays a normal number.
pub const NEGLIGIBLE: f64 = 1e-30;

/// Sets to exactly 0 every `x[i]` with |x[i]| < NEGLIGIBLE·nominal[i] (see [`NEGLIGIBLE`]).
pub fn flush_negligible<const N: usize>(x: &mut [f64; N], nominal: &[f64; N]) {
    for (v, n) in x.iter_mut().zip(nominal) {
        if v.abs() < NEGLIGIBLE * n {
            *v = 0.0;
        }
    }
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

/// Whether a cached key serves a step: same law, speed and sub-interval count, and a step
/// length within [`SAME_STEP`] of the cached one.
fn same_key(cached: Key, wanted: Key) -> bool {
    cached.1 == wanted.1
        && cached.2 == wanted.2
        && cached.3 == wanted.3
        && (cached.0 - wanted.0).abs() <= SAME_STEP * cached.0
}

/// Discretisations kept at once: the passive or self-tuning one and all 9 region pairs of the
/// semi-active damper, so that a car switching between regions rebuilds none of them (each
/// build is 7 matrix exponentials of 24×24, ≈ 600 exact steps' worth of work).
const SLOTS: usize = 10;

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

/// The damper law of an exact step: the linear part of u = −K·xr + u_ff (self-tuning while
/// unsaturated) or none (passive).
#[derive(Debug, Clone, Copy)]
pub enum LinearLaw<'a> {
    /// u ≡ 0.
    Passive,
    /// u = −K·xr + u_ff with this gain K, N per unit of xr.
    Feedback(&'a SMatrix<f64, 2, 8>),
    /// The demand −K·xr + u_ff projected onto a damper in [c_min, c_max] (N·s/m), on the
    /// given region per corner.
    SemiActive(&'a SMatrix<f64, 2, 8>, [f64; 2], [Region; 2]),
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
    /// The rows of e^{F·h_sub} (h_sub = h / sub-intervals) that move the car and the Wk
    /// filter; the inputs below them are propagated in closed form.
    transition: SMatrix<f64, ROAD_HEIGHT, AUGMENTED>,
    /// h_sub, s.
    sub: f64,
    /// Rows mapping the state at a sub-interval's start to z̈ (m/s²) and a_w (m/s²) at each
    /// Gauss node, and the node weights times h_sub / 2 (s).
    heave_rows: [Augmented; 5],
    weighted_rows: [Augmented; 5],
    /// Rows giving the checked signals ([`Checks`]) at each Gauss node, and at a
    /// sub-interval's start.
    check_rows: [Checks; 5],
    check: Checks,
    /// Their first two rows (the demands) apart, contiguous for the self-tuning check.
    demand_rows: [Demands; 5],
    demand: Demands,
    /// Bound on the bending of each switching function between two checked points, per unit
    /// of |z_j| at the sub-interval's start (see [`switching_margins`]).
    bend: SMatrix<f64, 6, AUGMENTED>,
    weights: [f64; 5],
}

/// The signals an exact step checks, as rows on the augmented state: the demands d1, d2 (N),
/// the relative velocities v1, v2 (m/s), and the semi-active switching functions
/// d_i + c_min·v_i and d_i + c_max·v_i (N).
type Checks = SMatrix<f64, 8, AUGMENTED>;
/// The demand rows d1, d2 (N) of [`Checks`].
type Demands = SMatrix<f64, 2, AUGMENTED>;

impl Default for Discretisation {
    fn default() -> Self {
        Self {
            key: None,
            transition: SMatrix::zeros(),
            sub: 0.0,
            heave_rows: [Augmented::zeros(); 5],
            weighted_rows: [Augmented::zeros(); 5],
            check_rows: [Checks::zeros(); 5],
            check: Checks::zeros(),
            demand_rows: [Demands::zeros(); 5],
            demand: Demands::zeros(),
            bend: SMatrix::zeros(),
            weights: [0.0; 5],
        }
    }
}

/// The cached exact discretisations of the car under its linear laws, one per key in
/// [`SLOTS`] slots allocated with the instance (none in a step); rebuilt whenever the
/// parameters change (never serialised).
#[derive(Debug, Clone)]
pub struct ExactStepper {
    /// 150 kB in all: on the heap, off the stack of whoever builds the model.
    slots: Box<[Discretisation]>,
    /// The slot the next new key replaces (oldest first).
    next: usize,
    /// Exact steps taken so far (a statistic for tests and tools).
    taken: u64,
    /// Discretisations built so far (each costs several matrix exponentials).
    built: u64,
}

/// The end of one exact step: the mechanical and Wk states and the three comfort increments.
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
        match j {
            0..8 => mech[j] = 1.0,
            ROAD_HEIGHT | 17 => road.height[j - ROAD_HEIGHT] = 1.0,
            ROAD_RATE | 19 => road.rate[j - ROAD_RATE] = 1.0,
            MOMENT => moment = 1.0,
            FEEDFORWARD | 23 => feedforward[j - FEEDFORWARD] = 1.0,
            _ => {}
        }
        let v = relative_velocity(car, mech.as_slice());
        let (demand, c) = match law {
            LinearLaw::Passive => (Forces::zeros(), [0.0; 2]),
            LinearLaw::Feedback(k) => {
                (feedforward - k * car.relative_state(&mech, &road), [0.0; 2])
            }
            LinearLaw::SemiActive(k, c, _) => {
                (feedforward - k * car.relative_state(&mech, &road), c)
            }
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
            check[(4 + i, j)] = demand[i] + c[0] * v[i];
            check[(6 + i, j)] = demand[i] + c[1] * v[i];
        }
        if !(WK..ROAD_HEIGHT).contains(&j) && j != MOMENT_RATE {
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
    f[(ROAD_HEIGHT, ROAD_RATE)] = 1.0;
    f[(ROAD_HEIGHT + 1, ROAD_RATE + 1)] = 1.0;
    f[(MOMENT, MOMENT_RATE)] = 1.0;
    let mut weighted = heave * wk.d();
    for j in 0..WK_STATES {
        weighted[WK + j] += wk.c()[j];
    }
    (f, heave, weighted, check)
}

/// Longest gap between two checked points of a sub-interval, as a fraction of it: its start,
/// the 5 Gauss nodes and its end (nodes 2–3 and 3–4 are 0.269 apart).
const CHECK_GAP: f64 = 0.27;

/// The bending bound of the switching functions s = S·z over a sub-interval: a function with
/// the same sign and |s| > M at two checked points Δt apart cannot reach 0 between them if
/// M ≥ max|s̈|·Δt²/8. s̈ = S·F²·e^{Fτ}·z0, so |s̈| ≤ Σ_j |(S·F²·e^{Fτ})_j|·|z0_j|; the row
/// maxima are taken over the checked points and doubled for the stretches between them
/// (the rows are sums of the car's modes and vary by far less than 2× over 0.27 ms).
fn switching_margins(
    f: &Transition,
    check: &Checks,
    phis: &[Transition],
    gap: f64,
) -> SMatrix<f64, 6, AUGMENTED> {
    let rows = check.fixed_rows::<6>(2) * f * f;
    let mut bend = SMatrix::<f64, 6, AUGMENTED>::zeros();
    for phi in phis {
        bend = bend.zip_map(&(rows * phi), |a, b| a.max(b.abs()));
    }
    bend * (2.0 * gap * gap / 8.0)
}

impl Default for ExactStepper {
    fn default() -> Self {
        Self {
            slots: (0..SLOTS).map(|_| Discretisation::default()).collect(),
            next: 0,
            taken: 0,
            built: 0,
        }
    }
}

impl ExactStepper {
    /// Exact steps taken since the instance was created.
    pub fn taken(&self) -> u64 {
        self.taken
    }

    /// Discretisations built since the instance was created.
    pub fn built(&self) -> u64 {
        self.built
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
        let parts = super::solver::substeps(h, MAX_SUBINTERVAL);
        let key = (h, speed, parts, law.tag());
        if let Some(i) = self
            .slots
            .iter()
            .position(|d| d.key.is_some_and(|k| same_key(k, key)))
        {
            return i;
        }
        let slot = self.next;
        self.next = (slot + 1) % SLOTS;
        self.built += 1;
        let d = &mut self.slots[slot];
        let sub = h / parts as f64;
        let (f, heave, weighted, check) = generator(car, wk, law);
        let full = (f * sub).exp();
        d.transition = full.fixed_rows::<ROAD_HEIGHT>(0).into_owned();
        d.sub = sub;
        d.check = check;
        d.demand = check.fixed_rows::<2>(0).into_owned();
        let mut phis = [Transition::identity(); 7];
        for (i, &x) in GAUSS_NODES.iter().enumerate() {
            let tau = 0.5 * sub * (1.0 + x);
            let phi = (f * tau).exp();
            d.heave_rows[i] = (heave.transpose() * phi).transpose();
            d.weighted_rows[i] = (weighted.transpose() * phi).transpose();
            d.check_rows[i] = check * phi;
            d.demand_rows[i] = d.check_rows[i].fixed_rows::<2>(0).into_owned();
            d.weights[i] = 0.5 * sub * GAUSS_WEIGHTS[i];
            phis[i + 1] = phi;
        }
        phis[6] = full;
        d.bend = if matches!(law, LinearLaw::SemiActive(..)) {
            switching_margins(&f, &check, &phis, CHECK_GAP * sub)
        } else {
            SMatrix::zeros()
        };
        d.key = Some(key);
        slot
    }

    /// One exact step of `h` s at constant `speed` under `law` from mechanical state `mech`
    /// and Wk state `wk_state`, with road heights and rates `road` constant-rate over the whole
    /// step (no breakpoint crossed), the pitch moment `moment[0]` + `moment[1]`·t and a
    /// constant feed-forward `feedforward` (N). None when the step is not linear: the demand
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
        force_limit: f64,
    ) -> Option<ExactStep> {
        let mut z = Augmented::zeros();
        z.fixed_rows_mut::<8>(0).copy_from_slice(mech);
        z.fixed_rows_mut::<WK_STATES>(WK).copy_from_slice(wk_state);
        z[ROAD_HEIGHT] = road.height[0];
        z[ROAD_HEIGHT + 1] = road.height[1];
        z[ROAD_RATE] = road.rate[0];
        z[ROAD_RATE + 1] = road.rate[1];
        z[MOMENT] = moment[0];
        z[MOMENT_RATE] = moment[1];
        z[FEEDFORWARD] = feedforward[0];
        z[FEEDFORWARD + 1] = feedforward[1];
        if z.iter().all(|&v| v == 0.0) {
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
        let law = match law {
            LinearLaw::SemiActive(k, c, _) => {
                // The region pair at the step start decides the law of the whole step.
                if !(0.0 <= c[0] && c[0] < c[1]) {
                    return None;
                }
                let xr = car.relative_state(&MechState::from(*mech), road);
                let demand = Forces::from(feedforward) - k * xr;
                let v = relative_velocity(car, mech);
                let regions = [0, 1].map(|i| region(demand[i], v[i], c[0], c[1]));
                LinearLaw::SemiActive(k, c, regions)
            }
            other => other,
        };
        let slot = self.prepare(car, wk, law, h, speed);
        let d = &self.slots[slot];
        let checked = !matches!(law, LinearLaw::Passive);
        let switching = matches!(law, LinearLaw::SemiActive(..));
        let bound = FORCE_MARGIN * force_limit;
        let within = |u: SVector<f64, 2>| u[0].abs() <= bound && u[1].abs() <= bound;
        // Signs the switching functions (v, d + c_min·v, d + c_max·v) keep over the step.
        let signs = if switching {
            (d.check.fixed_rows::<6>(2) * z).map(f64::signum)
        } else {
            SVector::zeros()
        };
        // Every switching function keeps its sign, clear of 0 by the bending margin (and
        // |v| ≥ 1e-9 m/s, so the projection's rule for tiny v cannot apply at the points;
        // between them a dip below 1e-9 m/s changes the force by under c_max·1e-9 N).
        let clear = |s: SVector<f64, 8>, margin: &SVector<f64, 6>| {
            within(s.fixed_rows::<2>(0).into_owned())
                && (!switching
                    || (0..6).all(|i| {
                        let x = s[2 + i] * signs[i];
                        x > margin[i] && (i >= 2 || x >= 1e-9)
                    }))
        };
        // Self-tuning needs only the demand rows.
        let passes = |rows: &Checks, demand: &Demands, z: &Augmented, margin: &SVector<f64, 6>| {
            if switching {
                clear(rows * z, margin)
            } else {
                !checked || within(demand * z)
            }
        };
        let check_start = |z: &Augmented| -> Option<SVector<f64, 6>> {
            let margin = if switching {
                d.bend * z.abs()
            } else {
                SVector::zeros()
            };
            passes(&d.check, &d.demand, z, &margin).then_some(margin)
        };
        let mut margin = check_start(&z)?;
        let (mut energy, mut weighted_energy, mut weighted_dose) = (0.0, 0.0, 0.0);
        let parts = d.key.map_or(1, |k| k.2);
        for _ in 0..parts {
            for i in 0..5 {
                if !passes(&d.check_rows[i], &d.demand_rows[i], &z, &margin) {
                    return None;
                }
                let zdd = d.heave_rows[i].dot(&z);
                let aw = d.weighted_rows[i].dot(&z);
                let aw2 = aw * aw;
                energy += d.weights[i] * zdd * zdd;
                weighted_energy += d.weights[i] * aw2;
                weighted_dose += d.weights[i] * aw2 * aw2;
            }
            let moving = d.transition * z;
            z.fixed_rows_mut::<ROAD_HEIGHT>(0).copy_from(&moving);
            // Affine road heights and pitch moment, constant rates and feed-forward.
            z[ROAD_HEIGHT] += z[ROAD_RATE] * d.sub;
            z[ROAD_HEIGHT + 1] += z[ROAD_RATE + 1] * d.sub;
            z[MOMENT] += z[MOMENT_RATE] * d.sub;
            // The end is checked against this sub-interval's margin and gives the next one's.
            if !passes(&d.check, &d.demand, &z, &margin) {
                return None;
            }
            margin = check_start(&z)?;
        }
        self.taken += 1;
        let mut out = ExactStep {
            mech: [0.0; 8],
            wk: [0.0; WK_STATES],
            energy,
            weighted_energy,
            weighted_dose,
        };
        out.mech.copy_from_slice(z.fixed_rows::<8>(0).as_slice());
        out.wk
            .copy_from_slice(z.fixed_rows::<WK_STATES>(WK).as_slice());
        Some(out)
    }
}

#[cfg(test)]
#[path = "stepper_tests.rs"]
mod tests;
