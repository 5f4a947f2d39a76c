//! Products of the fixed-size matrices an exact step's discretisation is built from (the
//! exponential's powers, the rows' series), as column updates that vectorise: nalgebra's
//! generic product takes about three instructions per multiply-add at these sizes (24 to 32),
//! these take under one with AVX2 and FMA, and skip the zeros of a sparse factor.

use nalgebra::SMatrix;

/// a·b, by AVX2 and FMA where the CPU has them.
pub fn mul<const R: usize, const K: usize, const C: usize>(
    a: &SMatrix<f64, R, K>,
    b: &SMatrix<f64, K, C>,
) -> SMatrix<f64, R, C> {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the running CPU reported AVX2 and FMA.
        return unsafe { mul_fma(a, b) };
    }
    product::<false, R, K, C>(a, b)
}

/// [`mul`] compiled for AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn mul_fma<const R: usize, const K: usize, const C: usize>(
    a: &SMatrix<f64, R, K>,
    b: &SMatrix<f64, K, C>,
) -> SMatrix<f64, R, C> {
    product::<true, R, K, C>(a, b)
}

/// Column j of a·b as Σ_k b_kj·(column k of a), skipping b_kj = 0; fused multiply-adds with
/// `FMA` (a library call without the instruction: the portable path multiplies and adds).
/// Each column is summed in a local array (registers at these sizes) and written once: no
/// zeroed output to load and store at every k.
#[inline(always)]
fn product<const FMA: bool, const R: usize, const K: usize, const C: usize>(
    a: &SMatrix<f64, R, K>,
    b: &SMatrix<f64, K, C>,
) -> SMatrix<f64, R, C> {
    let columns = a.as_slice();
    let mut out = std::mem::MaybeUninit::<[[f64; R]; C]>::uninit();
    // SAFETY: MaybeUninit<[f64; R]> has the layout of [f64; R], so the uninitialised array is
    // C uninitialised columns; each is written below before `assume_init`.
    let slots = unsafe {
        &mut *out
            .as_mut_ptr()
            .cast::<[std::mem::MaybeUninit<[f64; R]>; C]>()
    };
    for (column, bj) in slots.iter_mut().zip(b.as_slice().chunks_exact(K)) {
        let mut sum = [0.0; R];
        for (ak, &bkj) in columns.chunks_exact(R).zip(bj) {
            if bkj == 0.0 {
                continue;
            }
            for (o, &x) in sum.iter_mut().zip(ak) {
                *o = if FMA {
                    x.mul_add(bkj, *o)
                } else {
                    *o + x * bkj
                };
            }
        }
        column.write(sum);
    }
    // SAFETY: all C columns were written.
    SMatrix::from_array_storage(nalgebra::ArrayStorage(unsafe { out.assume_init() }))
}

/// x with a·x = b, by Gaussian elimination with partial pivoting (column updates, AVX2 and
/// FMA where the CPU has them); None where a pivot is 0 or the result not finite. Both are
/// taken by value and worked on in place (no copies of them).
pub fn solve<const N: usize, const C: usize>(
    a: SMatrix<f64, N, N>,
    b: SMatrix<f64, N, C>,
) -> Option<SMatrix<f64, N, C>> {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the running CPU reported AVX2 and FMA.
        return unsafe { solve_fma(a, b) };
    }
    elimination::<false, N, C>(a, b)
}

/// [`solve`] compiled for AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn solve_fma<const N: usize, const C: usize>(
    a: SMatrix<f64, N, N>,
    b: SMatrix<f64, N, C>,
) -> Option<SMatrix<f64, N, C>> {
    elimination::<true, N, C>(a, b)
}

/// `column[i] −= factor[i]·scale` for every i (see [`product`] for `FMA`).
#[inline(always)]
fn subtract<const FMA: bool>(column: &mut [f64], factor: &[f64], scale: f64) {
    for (o, &f) in column.iter_mut().zip(factor) {
        *o = if FMA {
            (-f).mul_add(scale, *o)
        } else {
            *o - f * scale
        };
    }
}

/// The body of [`solve`].
#[inline(always)]
fn elimination<const FMA: bool, const N: usize, const C: usize>(
    mut a: SMatrix<f64, N, N>,
    mut x: SMatrix<f64, N, C>,
) -> Option<SMatrix<f64, N, C>> {
    for k in 0..N {
        let entries = a.as_mut_slice();
        // The last of the largest |a_ik|, i ≥ k (as `max_by` would pick it).
        let column = &entries[k * N..(k + 1) * N];
        let (mut pivot, mut largest) = (k, column[k].abs());
        for (i, v) in column.iter().enumerate().skip(k + 1) {
            if v.abs() >= largest {
                (pivot, largest) = (i, v.abs());
            }
        }
        if column[pivot] == 0.0 {
            return None;
        }
        if pivot != k {
            // The columns left of k hold multipliers no later step reads: left as they are.
            for column in entries[k * N..].chunks_exact_mut(N) {
                column.swap(k, pivot);
            }
            for column in x.as_mut_slice().chunks_exact_mut(N) {
                column.swap(k, pivot);
            }
        }
        // Column k below the pivot becomes the multipliers l_ik = a_ik / a_kk, copied into a
        // whole column of N with zeros at i ≤ k: the updates then run over whole columns, a
        // fixed length the compiler unrolls, instead of N − k − 1 entries with a remainder
        // loop each (a zero multiplier leaves its entry as it was).
        let inverse = 1.0 / entries[k * N + k];
        let mut multipliers = [0.0; N];
        for (m, v) in multipliers[k + 1..]
            .iter_mut()
            .zip(&mut entries[k * N + k + 1..(k + 1) * N])
        {
            *v *= inverse;
            *m = *v;
        }
        for column in entries[(k + 1) * N..].chunks_exact_mut(N) {
            let pivot_row = column[k];
            if pivot_row != 0.0 {
                subtract::<FMA>(column, &multipliers, pivot_row);
            }
        }
        for column in x.as_mut_slice().chunks_exact_mut(N) {
            let pivot_row = column[k];
            if pivot_row != 0.0 {
                subtract::<FMA>(column, &multipliers, pivot_row);
            }
        }
    }
    // Back substitution with the upper triangle, column by column of it: its columns above
    // the diagonal padded with zeros to whole columns, for the same fixed-length updates.
    let mut upper = a;
    let entries = upper.as_mut_slice();
    let mut diagonal = [0.0; N];
    for (k, column) in entries.chunks_exact_mut(N).enumerate() {
        diagonal[k] = column[k];
        column[k..].fill(0.0);
    }
    for column in x.as_mut_slice().chunks_exact_mut(N) {
        for k in (0..N).rev() {
            let value = column[k] / diagonal[k];
            column[k] = value;
            if value != 0.0 {
                subtract::<FMA>(column, &entries[k * N..(k + 1) * N], value);
            }
        }
    }
    // A fold, not `all`: no early exit, so it vectorises.
    x.as_slice()
        .iter()
        .fold(true, |finite, v| finite & v.is_finite())
        .then_some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The product against nalgebra's on a dense and a sparse factor, to a rounding of the
    /// entries' scale (a fused multiply-add rounds once where nalgebra rounds twice).
    #[test]
    fn products_match_nalgebra() {
        let a = SMatrix::<f64, 7, 5>::from_fn(|i, j| (i as f64 - 2.5) * (j as f64 + 0.5).sqrt());
        let mut b = SMatrix::<f64, 5, 3>::from_fn(|i, j| 1.0 / (1.0 + i as f64 + 2.0 * j as f64));
        b[(2, 1)] = 0.0;
        b[(4, 0)] = 0.0;
        let ours = mul(&a, &b);
        let theirs = a * b;
        let scale = (a.abs() * b.abs()).amax();
        assert!(
            (ours - theirs).amax() <= 4.0 * f64::EPSILON * scale,
            "{ours} vs {theirs}"
        );
        assert_eq!(product::<false, 7, 5, 3>(&a, &b).shape(), (7, 3));
        assert!((product::<false, 7, 5, 3>(&a, &b) - theirs).amax() <= 4.0 * f64::EPSILON * scale);
    }

    /// A system that needs pivoting (a 0 on the diagonal) against its known solution, both
    /// paths, to 1e-14 (the matrix's condition number is about 30); a singular one gives None.
    #[test]
    fn systems_are_solved_with_pivoting() {
        let a = SMatrix::<f64, 4, 4>::new(
            0.0, 2.0, 1.0, 0.5, 1.0, 0.0, 3.0, 1.0, 4.0, 1.0, 0.0, 2.0, 1.0, 1.0, 1.0, 5.0,
        );
        let x = SMatrix::<f64, 4, 2>::from_fn(|i, j| {
            (i as f64 + 1.0) * if j == 0 { 1.0 } else { -0.5 }
        });
        let b = a * x;
        for solved in [solve(a, b), elimination::<false, 4, 2>(a, b)] {
            let solved = solved.expect("a regular system");
            assert!((solved - x).amax() <= 1e-14 * x.amax(), "{solved} vs {x}");
        }
        let mut singular = a;
        singular.set_column(2, &SMatrix::<f64, 4, 1>::zeros());
        assert!(solve(singular, b).is_none());
    }
}
