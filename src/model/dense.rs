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
#[inline(always)]
fn product<const FMA: bool, const R: usize, const K: usize, const C: usize>(
    a: &SMatrix<f64, R, K>,
    b: &SMatrix<f64, K, C>,
) -> SMatrix<f64, R, C> {
    let mut out = SMatrix::<f64, R, C>::zeros();
    let columns = a.as_slice();
    for (j, column) in out.as_mut_slice().chunks_exact_mut(R).enumerate() {
        for k in 0..K {
            let bkj = b[(k, j)];
            if bkj == 0.0 {
                continue;
            }
            let ak = &columns[k * R..(k + 1) * R];
            for (o, &x) in column.iter_mut().zip(ak) {
                *o = if FMA { x.mul_add(bkj, *o) } else { *o + x * bkj };
            }
        }
    }
    out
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
        assert!((ours - theirs).amax() <= 4.0 * f64::EPSILON * scale, "{ours} vs {theirs}");
        assert_eq!(product::<false, 7, 5, 3>(&a, &b).shape(), (7, 3));
        assert!((product::<false, 7, 5, 3>(&a, &b) - theirs).amax() <= 4.0 * f64::EPSILON * scale);
    }
}
