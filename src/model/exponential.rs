//! e^A − I of the exact step's generator, accurate to rounding in every entry.
//!
//! An exact step applies Φ = e^{F·h} once per sub-interval, the same matrix thousands of times.
//! Φ's entries rounded to doubles then err by 1e-16 of Φ ≈ I in every step, the same way each
//! time, so a run's error grows with the number of steps: 50,000 steps of 0.1 ms ended 3e-12
//! of a peak away from 100 steps of 50 ms. Stored as E = Φ − I (of size ‖F‖·h) and applied as
//! z + E·z, the rounding is 1e-16 of E: a step's error shrinks with h, and the run's no longer
//! depends on how it is cut.
//!
//! E comes from a Padé approximant (degree 3 to 13 by the norm, as Higham 2005 chooses them)
//! written as 2·(V − U)⁻¹·U (no cancellation against I) for B = A/2^s, squared back by e^{2X} − I = (e^X − I)² + 2·(e^X − I), on A
//! balanced first: its states' units differ by orders of magnitude (a Wk filter state couples to the heave acceleration
//! with ω² ≈ 4e5 s⁻², a road height to a tire with 1), and a norm a thousand times the spectral
//! radius would cost digits in the small entries and squarings for nothing.

use super::dense::{is_triangular, mul, mul_triangular, solve};
use nalgebra::{Const, DimMin, SMatrix};

/// Radix of the balancing: powers of 2 scale a matrix exactly.
const RADIX: f64 = 2.0;

/// Sweeps of the balancing at most (a few suffice; the bound only guards the loop).
const SWEEPS: usize = 32;

/// Coefficients b_0..b_13 of the degree-13 Padé approximant of e^x (Higham 2005).
const PADE_13: [f64; 14] = [
    64764752532480000.0,
    32382376266240000.0,
    7771770303897600.0,
    1187353796428800.0,
    129060195264000.0,
    10559470521600.0,
    670442572800.0,
    33522128640.0,
    1323241920.0,
    40840800.0,
    960960.0,
    16380.0,
    182.0,
    1.0,
];

/// The lower-degree approximants, b_0..b_m, and the 1-norm up to which each is exact to
/// rounding (θ_m, Higham 2005): a short sub-interval's generator needs fewer products.
const PADE_LOW: [(&[f64], f64); 4] = [
    (&[120.0, 60.0, 12.0, 1.0], 1.495585217958292e-2),
    (
        &[30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0],
        2.53939833006323e-1,
    ),
    (
        &[
            17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0,
        ],
        9.504178996162932e-1,
    ),
    (
        &[
            17643225600.0,
            8821612800.0,
            2075673600.0,
            302702400.0,
            30270240.0,
            2162160.0,
            110880.0,
            3960.0,
            90.0,
            1.0,
        ],
        2.097847961257068,
    ),
];

/// The 1-norm up to which the degree-13 approximant is exact to rounding (θ₁₃).
const THETA_13: f64 = 5.371920351148152;

/// The diagonal D (powers of 2) with D⁻¹·A·D balanced (Parlett and Reinsch: each state's row
/// and column of off-diagonal entries of similar 1-norm), and that balanced matrix.
fn balance<const N: usize>(b: &mut SMatrix<f64, N, N>) -> [f64; N] {
    let mut d = [1.0; N];
    for _ in 0..SWEEPS {
        let mut done = true;
        for i in 0..N {
            // Column-major: column i is contiguous, row i every N entries (nalgebra's
            // row and column iterators cost several times these loops).
            let entries = b.as_slice();
            let diagonal = entries[i * N + i].abs();
            let column: f64 = entries[i * N..(i + 1) * N]
                .iter()
                .map(|v| v.abs())
                .sum::<f64>()
                - diagonal;
            let row: f64 = (0..N).map(|j| entries[j * N + i].abs()).sum::<f64>() - diagonal;
            if column <= 0.0 || row <= 0.0 || !(column + row).is_finite() {
                continue;
            }
            // Column i times f and row i over f make the norms column·f and row/f; `c`
            // follows column·f² against row until they are within a factor RADIX.
            let (mut c, mut f) = (column, 1.0);
            while c < row / RADIX {
                f *= RADIX;
                c *= RADIX * RADIX;
            }
            while c > row * RADIX {
                f /= RADIX;
                c /= RADIX * RADIX;
            }
            // Kept where it shrinks the pair's norm by 5 % or more, so that the sweeps end.
            if (c + row) / f < 0.95 * (column + row) {
                done = false;
                d[i] *= f;
                b.row_mut(i).scale_mut(1.0 / f);
                b.column_mut(i).scale_mut(f);
            }
        }
        if done {
            break;
        }
    }
    d
}

/// `y` ← a·`x` + b·`y`, in place.
fn add_scaled<const N: usize>(y: &mut SMatrix<f64, N, N>, a: f64, x: &SMatrix<f64, N, N>, b: f64) {
    for (yi, xi) in y.as_mut_slice().iter_mut().zip(x.as_slice()) {
        *yi = a * xi + b * *yi;
    }
}

/// The largest column 1-norm of `a`.
fn one_norm<const N: usize>(a: &SMatrix<f64, N, N>) -> f64 {
    a.as_slice()
        .chunks_exact(N)
        .map(|c| c.iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

/// e^A − I, each entry to a few roundings of itself (see the module's documentation); None
/// where the Padé denominator is singular (a generator no finite step reaches).
pub fn exp_minus_identity<const N: usize>(a: &SMatrix<f64, N, N>) -> Option<SMatrix<f64, N, N>>
where
    Const<N>: DimMin<Const<N>, Output = Const<N>>,
{
    // Worked on in place: each 32-state matrix is 8 kB, and every copy of one costs as much as
    // a tenth of a product.
    let mut b = *a;
    let d = balance(&mut b);
    let norm = one_norm(&b);
    // The car's and Wk's states never move the inputs or the costate: every power of the
    // generator keeps that zero block, and its products can skip it.
    let triangular = is_triangular(&b);
    let product = |x: &SMatrix<f64, N, N>, y: &SMatrix<f64, N, N>| {
        if triangular {
            mul_triangular(x, y)
        } else {
            mul(x, y)
        }
    };
    // r(x) = (V − U)⁻¹(V + U) with U odd, V even; r − I = 2·(V − U)⁻¹·U has no I to cancel.
    let identity = SMatrix::<f64, N, N>::identity();
    let (mut u, mut v);
    let mut squarings = 0;
    match PADE_LOW.iter().find(|(_, theta)| norm <= *theta) {
        Some((c, _)) => {
            // Σ b_k·x^k split by parity, from the even powers x², x⁴, … up to x^{m−1}.
            let x2 = product(&b, &b);
            let mut odd = identity * c[1];
            v = identity * c[0];
            let mut power = x2;
            for k in (2..c.len()).step_by(2) {
                if k > 2 {
                    power = product(&power, &x2);
                }
                add_scaled(&mut v, c[k], &power, 1.0);
                if let Some(&ck) = c.get(k + 1) {
                    add_scaled(&mut odd, ck, &power, 1.0);
                }
            }
            u = product(&b, &odd);
        }
        None => {
            squarings = (norm / THETA_13).log2().ceil().max(0.0) as i32;
            let x = b * 2f64.powi(-squarings);
            let x2 = product(&x, &x);
            let x4 = product(&x2, &x2);
            let x6 = product(&x4, &x2);
            let c = &PADE_13;
            u = product(
                &x,
                &(product(&x6, &(x6 * c[13] + x4 * c[11] + x2 * c[9]))
                    + x6 * c[7]
                    + x4 * c[5]
                    + x2 * c[3]
                    + identity * c[1]),
            );
            v = product(&x6, &(x6 * c[12] + x4 * c[10] + x2 * c[8]))
                + x6 * c[6]
                + x4 * c[4]
                + x2 * c[2]
                + identity * c[0];
        }
    }
    // V − U and 2·U, in place.
    v -= &u;
    u *= 2.0;
    let mut e = solve(v, u)?;
    for _ in 0..squarings {
        // e^{2X} − I = (e^X − I)² + 2·(e^X − I).
        let square = product(&e, &e);
        add_scaled(&mut e, 1.0, &square, 2.0);
    }
    for (j, column) in e.as_mut_slice().chunks_exact_mut(N).enumerate() {
        for (x, di) in column.iter_mut().zip(d) {
            *x *= di / d[j];
        }
    }
    Some(e)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A badly scaled triangular generator (a slow state driving a fast one through a large
    /// coefficient, as the heave acceleration drives the Wk filter): closed form
    /// e^{[[−a, 0], [k, −b]]t} − I, with the small diagonal entries e^{−at} − 1 to 1e-15 of
    /// themselves (from e^x − 1 = expm1). Subtracting I from e^A rounds them to 1e-16 of 1.
    #[test]
    fn a_badly_scaled_generator_matches_its_closed_form_entry_by_entry() {
        let (a, b, k, t) = (3.0, 600.0, 4e5, 2e-6);
        let m = SMatrix::<f64, 2, 2>::new(-a, 0.0, k, -b) * t;
        let e = exp_minus_identity(&m).unwrap();
        let (ea, eb) = ((-a * t).exp_m1(), (-b * t).exp_m1());
        let expected = SMatrix::<f64, 2, 2>::new(ea, 0.0, k * (ea - eb) / (b - a), eb);
        for (x, y) in e.iter().zip(expected.iter()) {
            assert!(
                (x - y).abs() <= 1e-15 * y.abs(),
                "{x:e} vs {y:e} (relative {:e})",
                (x - y).abs() / y.abs()
            );
        }
    }

    /// A generator that needs squarings (norm 40): e^A − I against nalgebra's e^A minus I,
    /// to 1e-14 of ‖e^A‖ (both are accurate to a few roundings of the largest entries here).
    #[test]
    fn a_large_generator_agrees_with_the_plain_exponential() {
        let m = SMatrix::<f64, 3, 3>::new(-1.0, 20.0, 0.0, -20.0, -1.0, 5.0, 0.0, 0.0, -3.0);
        let e = exp_minus_identity(&m).unwrap();
        let plain = m.exp() - SMatrix::<f64, 3, 3>::identity();
        let scale = m.exp().amax().max(1.0);
        assert!((e - plain).amax() <= 1e-14 * scale, "{e} vs {plain}");
    }
}
