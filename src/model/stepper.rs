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
//! Steps where a wheel or a preview window meets a breakpoint (the paper bump, 1 mm apart),
//! a ramping speed, the semi-active law and saturated stretches fall back to the RK4 substeps
//! of [`super::solver`].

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
/// and whether the self-tuning law closes the loop.
type Key = (f64, f64, usize, bool);

/// The damper law of an exact step: the linear part of u = −K·xr + u_ff (self-tuning while
/// unsaturated) or none (passive).
#[derive(Debug, Clone, Copy)]
pub enum LinearLaw<'a> {
    /// u ≡ 0.
    Passive,
    /// u = −K·xr + u_ff with this gain K, N per unit of xr.
    Feedback(&'a SMatrix<f64, 2, 8>),
}

/// The cached exact discretisation of the car under a linear law for one key; derived data,
/// rebuilt whenever the key or the parameters change (never serialised).
#[derive(Debug, Clone)]
pub struct ExactStepper {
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
    /// Rows giving the actuator forces at each Gauss node, and at a sub-interval's start.
    force_rows: [SMatrix<f64, 2, AUGMENTED>; 5],
    force: SMatrix<f64, 2, AUGMENTED>,
    weights: [f64; 5],
}

impl Default for ExactStepper {
    fn default() -> Self {
        Self {
            key: None,
            transition: SMatrix::zeros(),
            sub: 0.0,
            heave_rows: [Augmented::zeros(); 5],
            weighted_rows: [Augmented::zeros(); 5],
            force_rows: [SMatrix::zeros(); 5],
            force: SMatrix::zeros(),
            weights: [0.0; 5],
        }
    }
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

/// The generator F of the augmented system, the rows giving z̈ and a_w and the matrix giving
/// the actuator forces, built from the model's own right-hand side and law: both are linear,
/// so their columns are their values at unit vectors.
fn generator(
    car: &HalfCar,
    wk: &WeightingFilter,
    law: LinearLaw,
) -> (Transition, Augmented, Augmented, SMatrix<f64, 2, AUGMENTED>) {
    let mut f = Transition::zeros();
    let mut force = SMatrix::<f64, 2, AUGMENTED>::zeros();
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
        let u = match law {
            LinearLaw::Passive => Forces::zeros(),
            LinearLaw::Feedback(k) => feedforward - k * car.relative_state(&mech, &road),
        };
        force.set_column(j, &u);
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
    (f, heave, weighted, force)
}

impl ExactStepper {
    /// Forgets the cached discretisation (the car changed).
    pub fn invalidate(&mut self) {
        self.key = None;
    }

    /// Prepares the discretisation for a step of `h` s at `speed` m/s; cheap when cached.
    fn prepare(&mut self, car: &HalfCar, wk: &WeightingFilter, law: LinearLaw, h: f64, speed: f64) {
        let parts = super::solver::substeps(h, MAX_SUBINTERVAL);
        let key = (h, speed, parts, matches!(law, LinearLaw::Feedback(_)));
        if self.key == Some(key) {
            return;
        }
        let sub = h / parts as f64;
        let (f, heave, weighted, force) = generator(car, wk, law);
        self.transition = (f * sub).exp().fixed_rows::<ROAD_HEIGHT>(0).into_owned();
        self.sub = sub;
        self.force = force;
        for (i, &x) in GAUSS_NODES.iter().enumerate() {
            let tau = 0.5 * sub * (1.0 + x);
            let phi = (f * tau).exp();
            self.heave_rows[i] = (heave.transpose() * phi).transpose();
            self.weighted_rows[i] = (weighted.transpose() * phi).transpose();
            self.force_rows[i] = force * phi;
            self.weights[i] = 0.5 * sub * GAUSS_WEIGHTS[i];
        }
        self.key = Some(key);
    }

    /// One exact step of `h` s at constant `speed` under `law` from mechanical state `mech`
    /// and Wk state `wk_state`, with road heights and rates `road` constant-rate over the whole
    /// step (no breakpoint crossed), the pitch moment `moment[0]` + `moment[1]`·t and a
    /// constant feed-forward `feedforward` (N). None when the actuator force reaches
    /// FORCE_MARGIN·`force_limit` at a checked point: the step is then not linear.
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
        self.prepare(car, wk, law, h, speed);
        let checked = matches!(law, LinearLaw::Feedback(_));
        let bound = FORCE_MARGIN * force_limit;
        let within = |u: SVector<f64, 2>| u[0].abs() <= bound && u[1].abs() <= bound;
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
            return Some(ExactStep {
                mech: [0.0; 8],
                wk: [0.0; WK_STATES],
                energy: 0.0,
                weighted_energy: 0.0,
                weighted_dose: 0.0,
            });
        }
        if checked && !within(self.force * z) {
            return None;
        }
        let (mut energy, mut weighted_energy, mut weighted_dose) = (0.0, 0.0, 0.0);
        let parts = self.key.map_or(1, |k| k.2);
        for _ in 0..parts {
            for i in 0..5 {
                if checked && !within(self.force_rows[i] * z) {
                    return None;
                }
                let zdd = self.heave_rows[i].dot(&z);
                let aw = self.weighted_rows[i].dot(&z);
                let aw2 = aw * aw;
                energy += self.weights[i] * zdd * zdd;
                weighted_energy += self.weights[i] * aw2;
                weighted_dose += self.weights[i] * aw2 * aw2;
            }
            let moving = self.transition * z;
            z.fixed_rows_mut::<ROAD_HEIGHT>(0).copy_from(&moving);
            // Affine road heights and pitch moment, constant rates and feed-forward.
            z[ROAD_HEIGHT] += z[ROAD_RATE] * self.sub;
            z[ROAD_HEIGHT + 1] += z[ROAD_RATE + 1] * self.sub;
            z[MOMENT] += z[MOMENT_RATE] * self.sub;
            if checked && !within(self.force * z) {
                return None;
            }
        }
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
