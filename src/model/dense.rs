//! Products of the fixed-size matrices an exact step's discretisation is built from (the
//! exponential's powers, the rows' series), as column updates that vectorise: nalgebra's
//! generic product takes about three instructions per multiply-add at these sizes (24 to 32),
//! these take under one with AVX2 and FMA, and skip the zeros of a sparse factor and the zero
//! block of a block upper-triangular one (an exact step's generator and all its powers).

use nalgebra::SMatrix;

/// Whether the running CPU has AVX2 and FMA (the standard library caches the answer).
pub fn has_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// a·b, by AVX2 and FMA where the CPU has them.
pub fn mul<const R: usize, const K: usize, const C: usize>(
    a: &SMatrix<f64, R, K>,
    b: &SMatrix<f64, K, C>,
) -> SMatrix<f64, R, C> {
    #[cfg(target_arch = "x86_64")]
    if has_fma() {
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
    from_columns(b, |_, bj| {
        let mut sum = [0.0; R];
        for (ak, &bkj) in columns.chunks_exact(R).zip(bj) {
            if bkj != 0.0 {
                accumulate::<FMA>(&mut sum, ak, bkj);
            }
        }
        sum
    })
}

/// The matrix whose column j is `column(j, column j of b)`, each written once into
/// uninitialised storage (no zeroed 8 kB output to write over).
#[inline(always)]
pub(super) fn from_columns<const R: usize, const K: usize, const C: usize>(
    b: &SMatrix<f64, K, C>,
    mut column: impl FnMut(usize, &[f64]) -> [f64; R],
) -> SMatrix<f64, R, C> {
    let mut out = std::mem::MaybeUninit::<[[f64; R]; C]>::uninit();
    // SAFETY: MaybeUninit<[f64; R]> has the layout of [f64; R], so the uninitialised array is
    // C uninitialised columns; each is written below before `assume_init`.
    let slots = unsafe {
        &mut *out
            .as_mut_ptr()
            .cast::<[std::mem::MaybeUninit<[f64; R]>; C]>()
    };
    for (j, (slot, bj)) in slots
        .iter_mut()
        .zip(b.as_slice().chunks_exact(K))
        .enumerate()
    {
        slot.write(column(j, bj));
    }
    // SAFETY: all C columns were written.
    SMatrix::from_array_storage(nalgebra::ArrayStorage(unsafe { out.assume_init() }))
}

/// Whether `a` is block upper-triangular with a leading block of `LEAD` (its rows from
/// `LEAD` on 0 in the columns before it; never for N ≤ LEAD): products and solves of such
/// matrices may skip that block ([`mul_triangular`], [`solve`]).
pub fn is_triangular<const N: usize>(a: &SMatrix<f64, N, N>) -> bool {
    N > LEAD
        && a.as_slice()
            .chunks_exact(N)
            .take(LEAD)
            .all(|column| column[LEAD..].iter().all(|&v| v == 0.0))
}

/// a·b of two matrices that are [`is_triangular`], as [`mul`] would give it (the skipped
/// terms are products with 0) at about half its work: a column before `LEAD` sums the
/// leading columns of a over their leading rows, a later one those and then the rest whole.
pub fn mul_triangular<const N: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, N>,
) -> SMatrix<f64, N, N> {
    debug_assert!(is_triangular(a) && is_triangular(b));
    #[cfg(target_arch = "x86_64")]
    if has_fma() {
        // SAFETY: the running CPU reported AVX2 and FMA.
        return unsafe { mul_triangular_fma(a, b) };
    }
    product_triangular::<false, N>(a, b)
}

/// [`mul_triangular`] compiled for AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn mul_triangular_fma<const N: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, N>,
) -> SMatrix<f64, N, N> {
    product_triangular::<true, N>(a, b)
}

/// `sum[i] += x[i]·scale` for every i (see [`product`] for `FMA`).
#[inline(always)]
fn accumulate<const FMA: bool>(sum: &mut [f64], x: &[f64], scale: f64) {
    for (o, &x) in sum.iter_mut().zip(x) {
        *o = if FMA {
            x.mul_add(scale, *o)
        } else {
            *o + x * scale
        };
    }
}

/// The body of [`mul_triangular`], in [`product`]'s order of terms.
#[inline(always)]
fn product_triangular<const FMA: bool, const N: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, N>,
) -> SMatrix<f64, N, N> {
    let columns = a.as_slice();
    from_columns(b, |j, bj| {
        let mut sum = [0.0; N];
        for (ak, &bkj) in columns.chunks_exact(N).zip(&bj[..LEAD]) {
            if bkj != 0.0 {
                accumulate::<FMA>(&mut sum[..LEAD], &ak[..LEAD], bkj);
            }
        }
        if j >= LEAD {
            for (ak, &bkj) in columns.chunks_exact(N).zip(bj).skip(LEAD) {
                if bkj != 0.0 {
                    accumulate::<FMA>(&mut sum, ak, bkj);
                }
            }
        }
        sum
    })
}

/// x with a·x = b, by Gaussian elimination with partial pivoting (column updates, AVX2 and
/// FMA where the CPU has them); None where a pivot is 0 or the result not finite. Both are
/// taken by value and worked on in place (no copies of them).
pub fn solve<const N: usize, const C: usize>(
    a: SMatrix<f64, N, N>,
    b: SMatrix<f64, N, C>,
) -> Option<SMatrix<f64, N, C>> {
    #[cfg(target_arch = "x86_64")]
    if has_fma() {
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

/// The leading block of the block upper-triangular matrices whose zero block [`solve`] and
/// [`mul_triangular`] skip: an exact step's generator moves its first 16 states (the car and
/// the Wk filter) by the inputs and the costate, never the other way, and so does every
/// polynomial in it (the Padé terms).
const LEAD: usize = 16;

/// The body of [`solve`]: where the rows from [`LEAD`] on are 0 in the columns before it, the
/// elimination of those columns and the back substitution of their multipliers run over the
/// leading rows only (the other rows' updates would subtract 0 from each entry).
#[inline(always)]
fn elimination<const FMA: bool, const N: usize, const C: usize>(
    a: SMatrix<f64, N, N>,
    x: SMatrix<f64, N, C>,
) -> Option<SMatrix<f64, N, C>> {
    if is_triangular(&a) {
        blocked::<FMA, N, C, LEAD>(a, x)
    } else {
        blocked::<FMA, N, C, N>(a, x)
    }
}

/// [`elimination`] with the rows from `S` on 0 in the columns before it (`S` = N: none).
#[inline(always)]
fn blocked<const FMA: bool, const N: usize, const C: usize, const S: usize>(
    mut a: SMatrix<f64, N, N>,
    mut x: SMatrix<f64, N, C>,
) -> Option<SMatrix<f64, N, C>> {
    for k in 0..S {
        eliminate::<FMA, N, C>(&mut a, &mut x, k, 0, S)?;
    }
    for k in S..N {
        eliminate::<FMA, N, C>(&mut a, &mut x, k, S, N)?;
    }
    // Back substitution with the upper triangle, column by column of it: its columns above
    // the diagonal padded with zeros to whole columns, for the same fixed-length updates
    // (those before `S` have no entry from `S` on).
    let mut upper = a;
    let entries = upper.as_mut_slice();
    let mut diagonal = [0.0; N];
    for (k, column) in entries.chunks_exact_mut(N).enumerate() {
        diagonal[k] = column[k];
        column[k..].fill(0.0);
    }
    for column in x.as_mut_slice().chunks_exact_mut(N) {
        for k in (S..N).rev() {
            substitute::<FMA, N>(column, entries, &diagonal, k, N);
        }
        for k in (0..S).rev() {
            substitute::<FMA, N>(column, entries, &diagonal, k, S);
        }
    }
    // A fold, not `all`: no early exit, so it vectorises.
    x.as_slice()
        .iter()
        .fold(true, |finite, v| finite & v.is_finite())
        .then_some(x)
}

/// Eliminates column `k` below its pivot, whose nonzero entries lie in rows `lo..hi` (as do
/// the multipliers, so the updates run over those rows only). None where the pivot is 0.
#[inline(always)]
fn eliminate<const FMA: bool, const N: usize, const C: usize>(
    a: &mut SMatrix<f64, N, N>,
    x: &mut SMatrix<f64, N, C>,
    k: usize,
    lo: usize,
    hi: usize,
) -> Option<()> {
    let entries = a.as_mut_slice();
    // The last of the largest |a_ik|, i ≥ k (as `max_by` would pick it; rows from `hi` on
    // are 0, and a 0 pivot is refused wherever it is found).
    let column = &entries[k * N..(k + 1) * N];
    let (mut pivot, mut largest) = (k, column[k].abs());
    for (i, v) in column.iter().enumerate().take(hi).skip(k + 1) {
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
    // whole column of N with zeros at i ≤ k: the updates then run over whole rows lo..hi, a
    // fixed length the compiler unrolls, instead of hi − k − 1 entries with a remainder
    // loop each (a zero multiplier leaves its entry as it was).
    let inverse = 1.0 / entries[k * N + k];
    let mut multipliers = [0.0; N];
    for (m, v) in multipliers[k + 1..hi]
        .iter_mut()
        .zip(&mut entries[k * N + k + 1..k * N + hi])
    {
        *v *= inverse;
        *m = *v;
    }
    for column in entries[(k + 1) * N..].chunks_exact_mut(N) {
        let pivot_row = column[k];
        if pivot_row != 0.0 {
            accumulate::<FMA>(&mut column[lo..hi], &multipliers[lo..hi], -pivot_row);
        }
    }
    for column in x.as_mut_slice().chunks_exact_mut(N) {
        let pivot_row = column[k];
        if pivot_row != 0.0 {
            accumulate::<FMA>(&mut column[lo..hi], &multipliers[lo..hi], -pivot_row);
        }
    }
    Some(())
}

/// Solves row `k` of one right-hand side `column` and removes it from the rows above, which
/// the upper triangle's column k (zero-padded, in `upper`) has entries in only below `hi`.
#[inline(always)]
fn substitute<const FMA: bool, const N: usize>(
    column: &mut [f64],
    upper: &[f64],
    diagonal: &[f64; N],
    k: usize,
    hi: usize,
) {
    let value = column[k] / diagonal[k];
    column[k] = value;
    if value != 0.0 {
        accumulate::<FMA>(&mut column[..hi], &upper[k * N..k * N + hi], -value);
    }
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

    /// The block-triangular product equals the whole one value for value, both paths (the
    /// terms it skips are products with 0); a matrix with one entry in the block, or of no
    /// more than LEAD states, is not taken for triangular.
    #[test]
    fn block_triangular_products_skip_the_zero_block_exactly() {
        let triangular = |seed: usize| {
            SMatrix::<f64, 24, 24>::from_fn(|i, j| {
                if i >= LEAD && j < LEAD {
                    0.0
                } else {
                    ((seed * i + 5 * j) % 13) as f64 / 7.0 - 0.9
                }
            })
        };
        let (a, b) = (triangular(3), triangular(7));
        assert!(is_triangular(&a) && is_triangular(&b));
        assert_eq!(
            product_triangular::<false, 24>(&a, &b),
            product::<false, 24, 24, 24>(&a, &b)
        );
        assert_eq!(
            product_triangular::<true, 24>(&a, &b),
            product::<true, 24, 24, 24>(&a, &b)
        );
        assert_eq!(mul_triangular(&a, &b), mul(&a, &b));
        let mut coupled = a;
        coupled[(LEAD, 0)] = 1e-300;
        assert!(!is_triangular(&coupled));
        assert!(!is_triangular(&SMatrix::<f64, 8, 8>::zeros()));
    }

    /// A block upper-triangular system (rows 16.. zero in columns ..16, pivoting needed in
    /// both blocks) solved over the leading rows only equals, value for value, the solve that
    /// updates whole columns (the skipped updates subtract 0), and its known solution to
    /// 1e-12 of its largest entry (the matrix's 1-norm condition number is 950: rounding
    /// leaves about 2e-13 at worst; measured 7e-15); a system with one entry in that block is
    /// solved whole, as well.
    #[test]
    fn block_triangular_systems_skip_the_zero_block_exactly() {
        let mut a = SMatrix::<f64, 24, 24>::from_fn(|i, j| {
            let v = ((3 * i + 7 * j) % 11) as f64 - 5.0;
            if i >= LEAD && j < LEAD {
                0.0
            } else {
                v + if i == j { 40.0 } else { 0.0 }
            }
        });
        // Zeros on the diagonal in each block: the pivots come from further down.
        a[(3, 3)] = 0.0;
        a[(20, 20)] = 0.0;
        let x = SMatrix::<f64, 24, 3>::from_fn(|i, j| (i as f64 - 7.5) * (j as f64 + 1.0));
        let b = a * x;
        // Both paths: multiply and add, and fused (a library call without the instruction).
        let whole = blocked::<false, 24, 3, 24>(a, b).expect("a regular system");
        assert_eq!(blocked::<false, 24, 3, LEAD>(a, b), Some(whole));
        assert_eq!(elimination::<false, 24, 3>(a, b), Some(whole));
        let fused = blocked::<true, 24, 3, 24>(a, b).expect("a regular system");
        assert_eq!(blocked::<true, 24, 3, LEAD>(a, b), Some(fused));
        for solved in [whole, fused, solve(a, b).expect("a regular system")] {
            assert!((solved - x).amax() <= 1e-12 * x.amax(), "{solved} vs {x}");
        }
        // Coupled: the lower-left block not 0, so the leading-rows solve would be wrong.
        a[(LEAD + 2, 5)] = 3.0;
        let b = a * x;
        let solved = solve(a, b).expect("a regular system");
        assert!((solved - x).amax() <= 1e-12 * x.amax(), "{solved} vs {x}");
    }
}
