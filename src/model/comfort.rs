//! Comfort figures (DESIGN §3.4). Every running integral is a continuous state, so the figures
//! work in Model Exchange as well as in Co-Simulation:
//! - the running RMS of the body heave acceleration, from ∫z̈²dt;
//! - the ISO 2631-1 Wk-weighted acceleration a_w, from an 8-state linear filter driven by z̈,
//!   its running RMS from ∫a_w²dt and the vibration dose value (∫a_w⁴dt)^¼.
//!
//! Wk = Hh·Hl·Ht·Hs (ISO 2631-1:1997 Annex A, parameters as in ISO 8041 Table 3.1):
//! - Hh, band-limiting high-pass: s²/(s² + s·ω1/Q1 + ω1²), f1 = 0.4 Hz, Q1 = 1/√2;
//! - Hl, band-limiting low-pass: ω2²/(s² + s·ω2/Q2 + ω2²), f2 = 100 Hz, Q2 = 1/√2;
//! - Ht, acceleration–velocity transition: (1 + s/ω3)/(1 + s/(Q4·ω4) + s²/ω4²),
//!   f3 = f4 = 12.5 Hz, Q4 = 0.63;
//! - Hs, upward step: (1 + s/(Q5·ω5) + s²/ω5²)/(1 + s/(Q6·ω6) + s²/ω6²)·(ω5/ω6)²,
//!   f5 = 2.37 Hz, f6 = 3.35 Hz, Q5 = Q6 = 0.91.

use nalgebra::{SMatrix, SVector};
use std::f64::consts::{FRAC_1_SQRT_2, PI};

/// Number of states of the Wk weighting filter (four second-order sections).
pub const WK_STATES: usize = 8;
/// Number of comfort states: the Wk filter, then ∫a_w²dt and ∫a_w⁴dt.
pub const COMFORT_STATES: usize = WK_STATES + 2;

/// Band-limiting high-pass corner f1 (Hz) and quality factor Q1.
const F1: f64 = 0.4;
const Q1: f64 = FRAC_1_SQRT_2;
/// Band-limiting low-pass corner f2 (Hz) and quality factor Q2.
const F2: f64 = 100.0;
const Q2: f64 = FRAC_1_SQRT_2;
/// Acceleration–velocity transition: zero f3 (Hz), pole pair f4 (Hz) with quality Q4.
const F3: f64 = 12.5;
const F4: f64 = 12.5;
const Q4: f64 = 0.63;
/// Upward step: zero pair f5 (Hz) with Q5, pole pair f6 (Hz) with Q6.
const F5: f64 = 2.37;
const Q5: f64 = 0.91;
const F6: f64 = 3.35;
const Q6: f64 = 0.91;

/// Running RMS `sqrt(energy / elapsed)` (m/s²) from `energy` = ∫a²dt (m²/s³) over `elapsed`
/// seconds; 0 before any time has passed, and never NaN (a slightly negative energy from
/// round-off counts as 0).
pub fn rms_from_energy(energy: f64, elapsed: f64) -> f64 {
    if elapsed > 0.0 && energy > 0.0 {
        (energy / elapsed).sqrt()
    } else {
        0.0
    }
}

/// Vibration dose value `(∫a⁴dt)^¼` (m/s^1.75) from `dose` = ∫a⁴dt (m⁴/s⁷); never NaN (a
/// slightly negative dose from round-off counts as 0).
pub fn vdv_from_dose(dose: f64) -> f64 {
    if dose > 0.0 { dose.sqrt().sqrt() } else { 0.0 }
}

/// One second-order section `(b2·s² + b1·s + b0)/(s² + a1·s + w0²)`, w0 in rad/s.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Section {
    b2: f64,
    b1: f64,
    b0: f64,
    a1: f64,
    w0: f64,
}

impl Section {
    /// State-space form with both states in the unit of the input: v = w0²/(s² + a1·s + w0²)·u
    /// (unit DC gain) and w = v′/w0. The controllable canonical form would make the states of
    /// the 100 Hz section ~1e-5 of the input, which host tolerances and nominals handle badly.
    /// Returns (A, B, C, D) of the section.
    fn state_space(&self) -> (SMatrix<f64, 2, 2>, SVector<f64, 2>, SVector<f64, 2>, f64) {
        let w0 = self.w0;
        let a = SMatrix::<f64, 2, 2>::new(0.0, w0, -w0, -self.a1);
        let b = SVector::<f64, 2>::new(0.0, w0);
        // y = b2·u + cv·v + cw·w reproduces the numerator, using v″ = w0²·u − a1·v′ − w0²·v.
        let c = SVector::<f64, 2>::new(
            (self.b0 - self.b2 * w0 * w0) / (w0 * w0),
            (self.b1 - self.b2 * self.a1) / w0,
        );
        (a, b, c, self.b2)
    }
}

/// The four sections of ISO 2631-1 Wk in the order Hh, Hl, Ht, Hs.
fn wk_sections() -> [Section; 4] {
    let w = |f: f64| 2.0 * PI * f;
    let (w1, w2, w3, w4, w5, w6) = (w(F1), w(F2), w(F3), w(F4), w(F5), w(F6));
    [
        Section {
            b2: 1.0,
            b1: 0.0,
            b0: 0.0,
            a1: w1 / Q1,
            w0: w1,
        },
        Section {
            b2: 0.0,
            b1: 0.0,
            b0: w2 * w2,
            a1: w2 / Q2,
            w0: w2,
        },
        // (1 + s/ω3)/(1 + s/(Q4ω4) + s²/ω4²), numerator and denominator times ω4².
        Section {
            b2: 0.0,
            b1: w4 * w4 / w3,
            b0: w4 * w4,
            a1: w4 / Q4,
            w0: w4,
        },
        // The gain (ω5/ω6)² cancels the ω6²/ω5² left by writing both quadratics monic.
        Section {
            b2: 1.0,
            b1: w5 / Q5,
            b0: w5 * w5,
            a1: w6 / Q6,
            w0: w6,
        },
    ]
}

/// A single-input single-output linear filter `ẋ = A·x + B·u`, `y = C·x + D·u` with
/// [`WK_STATES`] states; [`WeightingFilter::wk`] is ISO 2631-1 Wk.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WeightingFilter {
    a: SMatrix<f64, WK_STATES, WK_STATES>,
    b: SVector<f64, WK_STATES>,
    c: SVector<f64, WK_STATES>,
    d: f64,
    /// The same filter section by section, for the rates: A is mostly zeros (17 of 64
    /// entries), and the dense product cost more than the rest of an RK4 stage's plant.
    cascade: [Stage; WK_STATES / 2],
}

/// One section of the cascade in the state-space form of [`Section::state_space`]:
/// v′ = w0·w, w′ = w0·(u − v) − a1·w, y = b2·u + cv·v + cw·w.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Stage {
    w0: f64,
    a1: f64,
    b2: f64,
    cv: f64,
    cw: f64,
}

impl WeightingFilter {
    /// ISO 2631-1 Wk as the cascade Hh → Hl → Ht → Hs, two states per section.
    pub fn wk() -> Self {
        let mut a = SMatrix::<f64, WK_STATES, WK_STATES>::zeros();
        let mut b = SVector::<f64, WK_STATES>::zeros();
        // The input of the current section as a function of the whole state and of u.
        let mut c_in = SVector::<f64, WK_STATES>::zeros();
        let mut d_in = 1.0;
        let sections = wk_sections();
        let cascade = sections.map(|s| {
            let (_, _, c, b2) = s.state_space();
            Stage {
                w0: s.w0,
                a1: s.a1,
                b2,
                cv: c[0],
                cw: c[1],
            }
        });
        for (k, section) in sections.iter().enumerate() {
            let (ak, bk, ck, dk) = section.state_space();
            let r = 2 * k;
            for i in 0..2 {
                for j in 0..WK_STATES {
                    a[(r + i, j)] += bk[i] * c_in[j];
                }
                for j in 0..2 {
                    a[(r + i, r + j)] += ak[(i, j)];
                }
                b[r + i] = bk[i] * d_in;
            }
            c_in *= dk;
            c_in[r] += ck[0];
            c_in[r + 1] += ck[1];
            d_in *= dk;
        }
        Self {
            a,
            b,
            c: c_in,
            d: d_in,
            cascade,
        }
    }

    /// The state matrix A (1/s).
    pub fn a(&self) -> &SMatrix<f64, WK_STATES, WK_STATES> {
        &self.a
    }

    /// The input vector B (1/s).
    pub fn b(&self) -> &SVector<f64, WK_STATES> {
        &self.b
    }

    /// The output row C, stored as a column.
    pub fn c(&self) -> &SVector<f64, WK_STATES> {
        &self.c
    }

    /// The feed-through D (0 for Wk: the low-pass makes it strictly proper).
    pub fn d(&self) -> f64 {
        self.d
    }

    /// Writes the rates of the comfort states `[x_w, ∫a_w²dt, ∫a_w⁴dt]` into `dx` for the
    /// filter driven by the body heave acceleration `zdd` (m/s²), and returns a_w (m/s²).
    pub fn comfort_rates(
        &self,
        x: &[f64; COMFORT_STATES],
        zdd: f64,
        dx: &mut [f64; COMFORT_STATES],
    ) -> f64 {
        // Each section is driven by the output of the one before (A·x + B·u, C·x + D·u).
        let mut u = zdd;
        for (k, s) in self.cascade.iter().enumerate() {
            let (v, w) = (x[2 * k], x[2 * k + 1]);
            dx[2 * k] = s.w0 * w;
            dx[2 * k + 1] = s.w0 * (u - v) - s.a1 * w;
            u = s.b2 * u + s.cv * v + s.cw * w;
        }
        let aw = u;
        let aw2 = aw * aw;
        dx[WK_STATES] = aw2;
        dx[WK_STATES + 1] = aw2 * aw2;
        aw
    }

    /// The weighted acceleration a_w (m/s²) for comfort states `x` and input `zdd` (m/s²).
    pub fn output(&self, x: &[f64; COMFORT_STATES], zdd: f64) -> f64 {
        self.cascade.iter().enumerate().fold(zdd, |u, (k, s)| {
            s.b2 * u + s.cv * x[2 * k] + s.cw * x[2 * k + 1]
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Complex;

    type C64 = Complex<f64>;

    #[test]
    fn rms_of_a_sine_from_its_energy() {
        // ∫₀^T (A sin ωt)² dt = A²T/2 over whole periods, so the RMS is A/√2.
        let (a, w, t) = (2.0_f64, 2.0 * std::f64::consts::PI, 3.0);
        let energy = a * a * t / 2.0 - a * a * (2.0 * w * t).sin() / (4.0 * w);
        assert!((rms_from_energy(energy, t) - a / 2.0_f64.sqrt()).abs() < 1e-14);
    }

    #[test]
    fn rms_is_zero_at_the_start_and_never_nan() {
        assert_eq!(rms_from_energy(0.0, 0.0), 0.0);
        assert_eq!(rms_from_energy(1.0, 0.0), 0.0);
        assert_eq!(rms_from_energy(-1e-18, 1.0), 0.0);
    }

    #[test]
    fn vdv_is_the_fourth_root_and_never_nan() {
        // 16 = 2⁴ and 0.0625 = 0.5⁴ are exact in binary, and so are their square roots.
        assert_eq!(vdv_from_dose(16.0), 2.0);
        assert_eq!(vdv_from_dose(0.0625), 0.5);
        assert_eq!(vdv_from_dose(0.0), 0.0);
        assert_eq!(vdv_from_dose(-1e-18), 0.0);
    }

    /// |Wk(j2πf)| straight from the ISO 2631-1 Annex A product formula, written independently
    /// of the sections above (the standard's own normalised forms, in complex arithmetic).
    fn wk_formula(f: f64) -> f64 {
        let w = |f: f64| 2.0 * PI * f;
        let p = C64::new(0.0, w(f));
        let one = C64::new(1.0, 0.0);
        let (w1, w2, w3, w4, w5, w6) = (w(0.4), w(100.0), w(12.5), w(12.5), w(2.37), w(3.35));
        let q = 1.0 / 2.0_f64.sqrt();
        let hh = one / (one + w1 / (q * p) + (w1 / p) * (w1 / p));
        let hl = one / (one + p / (q * w2) + (p / w2) * (p / w2));
        let ht = (one + p / w3) / (one + p / (0.63 * w4) + (p / w4) * (p / w4));
        let hs = (one + p / (0.91 * w5) + (p / w5) * (p / w5))
            / (one + p / (0.91 * w6) + (p / w6) * (p / w6))
            * ((w5 / w6) * (w5 / w6));
        (hh * hl * ht * hs).norm()
    }

    /// |C·(j2πf·I − A)⁻¹·B + D| of the filter's state-space matrices.
    fn state_space_magnitude(filter: &WeightingFilter, f: f64) -> f64 {
        let jw = C64::new(0.0, 2.0 * PI * f);
        let a = filter.a().map(|v| C64::new(v, 0.0));
        let m = SMatrix::<C64, WK_STATES, WK_STATES>::identity() * jw - a;
        let x = m
            .lu()
            .solve(&filter.b().map(|v| C64::new(v, 0.0)))
            .expect("jωI − A is regular: A has no imaginary-axis eigenvalues");
        let y = filter
            .c()
            .iter()
            .zip(x.iter())
            .fold(C64::new(filter.d(), 0.0), |s, (&c, &xi)| s + xi * c);
        y.norm()
    }

    #[test]
    fn state_space_matches_the_product_formula() {
        let filter = WeightingFilter::wk();
        // Octave and one-third-octave points across the band and beyond its limits.
        for f in [0.1, 0.5, 1.0, 2.0, 4.0, 6.3, 8.0, 16.0, 31.5, 100.0, 400.0] {
            let (ss, formula) = (state_space_magnitude(&filter, f), wk_formula(f));
            eprintln!("Wk({f} Hz): state space {ss:.6}, formula {formula:.6}");
            // Both are exact forms of one rational function; the LU solve of a matrix whose
            // entries span 1 to 630 rad/s loses at most a few hundred ulps.
            assert!(
                (ss - formula).abs() <= 1e-12 * formula,
                "{f} Hz: {ss} vs {formula}"
            );
        }
    }

    #[test]
    fn magnitude_matches_the_tabulated_iso_2631_1_factors() {
        // ISO 2631-1:1997 Table 3, Wk, at the nominal one-third-octave centre frequencies
        // (the table gives factors × 1000 to three significant figures). NB 4 Hz is 0.967: 1.012
        // at 4 Hz belongs to no Wk table (Wc reads 1.012 at 2 Hz).
        let table = [
            (0.5, 0.418),
            (1.0, 0.482),
            (2.0, 0.531),
            (4.0, 0.967),
            (6.3, 1.054),
            (8.0, 1.036),
            (16.0, 0.768),
            (31.5, 0.405),
        ];
        let filter = WeightingFilter::wk();
        for (f, factor) in table {
            let got = state_space_magnitude(&filter, f);
            eprintln!("Wk({f} Hz) = {got:.4}, ISO 2631-1 Table 3: {factor}");
            // Rounding to three digits is at most 0.5 in the last digit: 0.13 % at 0.405;
            // 0.2 % leaves room for the table's own rounding of the parameters.
            assert!(
                (got - factor).abs() <= 2e-3 * factor,
                "{f} Hz: {got} vs {factor}"
            );
        }
    }

    #[test]
    fn filter_is_stable_strictly_proper_and_blind_to_dc() {
        let filter = WeightingFilter::wk();
        assert_eq!(filter.d(), 0.0);
        // A cascade feeds each section from earlier ones only: A is block lower-triangular, so
        // its eigenvalues are those of the 2×2 diagonal blocks, and a 2×2 block is Hurwitz iff
        // trace < 0 and det > 0.
        for k in 0..4 {
            for j in (2 * k + 2)..WK_STATES {
                assert_eq!(filter.a()[(2 * k, j)], 0.0);
                assert_eq!(filter.a()[(2 * k + 1, j)], 0.0);
            }
            let block = filter.a().fixed_view::<2, 2>(2 * k, 2 * k);
            let (tr, det) = (block.trace(), block.determinant());
            assert!(tr < 0.0 && det > 0.0, "section {k}: trace {tr}, det {det}");
        }
        // DC gain −C·A⁻¹·B + D is 0 (the band-limiting high-pass), so a constant z̈ — e.g. a
        // mis-set gravity offset — would not accumulate in ∫a_w²; |C·A⁻¹·B| is O(1) per unit
        // input otherwise, so 1e-12 is round-off.
        let x = filter.a().lu().solve(filter.b()).unwrap();
        assert!(filter.c().dot(&x).abs() < 1e-12, "{}", filter.c().dot(&x));
    }

    #[test]
    fn comfort_rates_integrate_the_squares_of_the_output() {
        let filter = WeightingFilter::wk();
        let x: [f64; COMFORT_STATES] = std::array::from_fn(|i| 0.1 * (i as f64 + 1.0));
        let zdd = 2.5;
        let mut dx = [0.0; COMFORT_STATES];
        let aw = filter.comfort_rates(&x, zdd, &mut dx);
        assert_eq!(aw, filter.output(&x, zdd));
        // a_w by hand from the matrices.
        let by_hand: f64 = (0..WK_STATES).map(|i| filter.c()[i] * x[i]).sum();
        assert!((aw - by_hand).abs() <= 1e-12 * by_hand.abs());
        for (i, &got) in dx[..WK_STATES].iter().enumerate() {
            let rate: f64 = (0..WK_STATES)
                .map(|j| filter.a()[(i, j)] * x[j])
                .sum::<f64>()
                + filter.b()[i] * zdd;
            // Same products summed in another order: a few ulps of the largest term (≈ 600).
            assert!((got - rate).abs() <= 1e-12 * (1.0 + rate.abs()), "{i}");
        }
        assert_eq!(dx[WK_STATES], aw * aw);
        assert_eq!(dx[WK_STATES + 1], aw * aw * (aw * aw));
    }
}
