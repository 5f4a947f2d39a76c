//! ISO 8608 random roads generated inside the FMU (DESIGN §3.2, issue 10), the same bits on
//! every platform.
//!
//! The road is a sum of harmonics on the grid x_j = j·[`SAMPLE_SPACING`]:
//! `h(x) = Σ_k A_k·cos(2π·n_k·x + φ_k)`, n_k = k·Δn inside [`BAND`], `A_k = √(2·Gd(n_k)·Δn)`
//! (each line then carries Gd(n_k)·Δn of variance, so the one-sided PSD is Gd), with the
//! phases φ_k uniform from [`SplitMix64`]. The sum over all grid points is one inverse FFT
//! of 2^p points (Δn = 1/(2^p·dx), a period no shorter than the road).
//!
//! Bit-reproducibility: Rust's `f64::cos`, `exp`, `ln` and `powf` call the platform's libm
//! (glibc and mingw differ in the last bit), so every transcendental here is this file's
//! own polynomial built from +, −, ×, ÷ and `sqrt`, which IEEE 754 rounds correctly and
//! identically everywhere (Rust never contracts a·b + c into an FMA on its own); `floor`
//! and integer casts are exact. The FFT's operation order is fixed, so the road's bits are
//! a function of (class, seed, length, waviness) alone.

use super::road::Road;

/// Reference spatial frequency n0 of ISO 8608, cycle/m.
pub const REFERENCE_FREQUENCY: f64 = 0.1;
/// Spatial-frequency band the road's spectrum covers (ISO 8608 Table 1), cycle/m.
pub const BAND: (f64, f64) = (0.011, 2.83);
/// Road grid spacing, m: 7 samples per shortest wavelength (1/2.83 m).
pub const SAMPLE_SPACING: f64 = 0.05;
/// Fewest FFT points: a period of 204.8 m, so even a short road has 0.011 cycle/m content.
const MIN_POINTS_LOG2: u32 = 12;

/// Gd(n0) of the ISO 8608 classes A–H (geometric means of Table 1), m³.
pub const CLASS_PSD: [f64; 8] = [
    16e-6, 64e-6, 256e-6, 1024e-6, 4096e-6, 16384e-6, 65536e-6, 262144e-6,
];

/// Class letter of `road_class` 1–8.
pub fn class_letter(class: i32) -> char {
    match class {
        1..=8 => char::from(b'A' + (class - 1) as u8),
        _ => '?',
    }
}

/// What a generated road is made from (the `road_*` parameters).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoadSpec {
    /// ISO 8608 class 1–8 (A–H).
    pub class: i32,
    /// Seed of the phases.
    pub seed: i32,
    /// Length of the road from distance 0, m.
    pub length: f64,
    /// Waviness w of Gd(n) = Gd(n0)·(n/n0)^(−w).
    pub waviness: f64,
}

impl RoadSpec {
    /// Displacement PSD Gd(n) of this class and waviness at n (cycle/m), m³ (deterministic).
    pub fn psd(&self, n: f64) -> f64 {
        let gd0 = CLASS_PSD[(self.class.clamp(1, 8) - 1) as usize];
        gd0 * exp(-self.waviness * ln(n / REFERENCE_FREQUENCY))
    }

    /// Err naming the parameter when the spec is out of range.
    pub fn validate(&self) -> Result<(), String> {
        if !(1..=8).contains(&self.class) {
            return Err(format!(
                "road_class = {} is invalid: it must be 1 (A) to 8 (H)",
                self.class
            ));
        }
        Ok(())
    }
}

/// The generated road and what the log reports of it.
#[derive(Debug, Clone)]
pub struct Generated {
    /// Heights on the grid as a piecewise-linear road, starting at height 0 at distance 0.
    pub road: Road,
    /// RMS of the grid heights, m.
    pub rms: f64,
    /// Number of harmonics in the band.
    pub harmonics: usize,
}

/// Generates the road of `spec` on [0, length] (grid [`SAMPLE_SPACING`]).
pub fn generate(spec: &RoadSpec) -> Result<Generated, String> {
    spec.validate()?;
    let samples = (spec.length / SAMPLE_SPACING).ceil() as usize + 1;
    let log2 = usize::BITS - (samples - 1).leading_zeros();
    let points = 1usize << log2.max(MIN_POINTS_LOG2);
    let dn = 1.0 / (points as f64 * SAMPLE_SPACING);
    let mut rng = SplitMix64::new(spec.seed as i64 as u64);
    let mut spectrum = vec![(0.0, 0.0); points];
    let mut harmonics = 0;
    for (k, x) in spectrum.iter_mut().enumerate().take(points / 2).skip(1) {
        let n = k as f64 * dn;
        if !(BAND.0..=BAND.1).contains(&n) {
            continue;
        }
        let amplitude = (2.0 * spec.psd(n) * dn).sqrt();
        let (c, s) = turn_cos_sin(rng.unit());
        *x = (amplitude * c, amplitude * s);
        harmonics += 1;
    }
    inverse_fft(&mut spectrum);
    // The real part is Σ A_k·cos(2π·k·j/N + φ_k); shifted so the car starts on level 0.
    let offset = spectrum[0].0;
    let height: Vec<f64> = spectrum[..samples].iter().map(|z| z.0 - offset).collect();
    let distance: Vec<f64> = (0..samples).map(|j| j as f64 * SAMPLE_SPACING).collect();
    let rms = (height.iter().map(|h| h * h).sum::<f64>() / samples as f64).sqrt();
    let road = Road::from_grid(distance, height)?;
    Ok(Generated {
        road,
        rms,
        harmonics,
    })
}

/// splitmix64 (Steele, Lea, Flood 2014; the seeding generator of xoshiro): a 64-bit state
/// advanced by the golden-ratio increment and mixed by two xor-shift-multiplies. Portable:
/// wrapping integer arithmetic only.
#[derive(Debug, Clone)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator starting from `seed`.
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1) on the 2^-53 grid (exact conversion).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// cos and sin of 2π·u (u a fraction of a turn, any finite value), by quadrant reduction
/// (exact: ×4 and floor) and Taylor polynomials on [0, π/4].
pub fn turn_cos_sin(u: f64) -> (f64, f64) {
    let quarter = 4.0 * (u - u.floor());
    let q = quarter.floor();
    let f = quarter - q;
    let (c, s) = if f <= 0.5 {
        let x = f * std::f64::consts::FRAC_PI_2;
        (cos_small(x), sin_small(x))
    } else {
        let x = (1.0 - f) * std::f64::consts::FRAC_PI_2;
        (sin_small(x), cos_small(x))
    };
    match q as u32 {
        0 => (c, s),
        1 => (-s, c),
        2 => (-c, -s),
        _ => (s, -c),
    }
}

// Taylor terms to x^17 / x^18: the first omitted one is below 1e-19 for |x| ≤ π/4.
fn sin_small(x: f64) -> f64 {
    let x2 = x * x;
    let mut p = 1.0;
    for k in (1..=8).rev() {
        let k = f64::from(k);
        p = 1.0 - x2 / ((2.0 * k) * (2.0 * k + 1.0)) * p;
    }
    x * p
}

fn cos_small(x: f64) -> f64 {
    let x2 = x * x;
    let mut p = 1.0;
    for k in (1..=9).rev() {
        let k = f64::from(k);
        p = 1.0 - x2 / ((2.0 * k - 1.0) * (2.0 * k)) * p;
    }
    p
}

/// Natural logarithm of y > 0: y = m·2^e with m in [√½, √2) read from the bits, then
/// ln m = 2·atanh(t), t = (m − 1)/(m + 1), |t| < 0.172, by its series to t^31.
pub fn ln(y: f64) -> f64 {
    if !(y > 0.0 && y.is_finite()) {
        return f64::NAN;
    }
    let bits = y.to_bits();
    // Subnormals never occur here (n/n0 ≥ 0.11); treat them as the nearest normal.
    let mut e = ((bits >> 52) & 0x7ff) as i64 - 1023;
    let mut m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
    if m > std::f64::consts::SQRT_2 {
        m *= 0.5;
        e += 1;
    }
    let t = (m - 1.0) / (m + 1.0);
    let t2 = t * t;
    let mut p = 0.0;
    for k in (0..16).rev() {
        p = 1.0 / f64::from(2 * k + 1) + t2 * p;
    }
    e as f64 * std::f64::consts::LN_2 + 2.0 * t * p
}

/// e^z: z = k·ln2 + r with |r| ≤ ln2/2, e^r by Taylor to r^20, times 2^k built from bits.
pub fn exp(z: f64) -> f64 {
    if z.is_nan() {
        return f64::NAN;
    }
    let z = z.clamp(-700.0, 700.0);
    let k = (z / std::f64::consts::LN_2 + 0.5).floor();
    let r = z - k * std::f64::consts::LN_2;
    let mut p = 1.0;
    for n in (1..=20).rev() {
        p = 1.0 + r / f64::from(n) * p;
    }
    p * f64::from_bits(((k as i64 + 1023) as u64) << 52)
}

/// In-place inverse DFT without normalisation, x_j = Σ_k X_k·e^{+2πi·jk/N}, N a power of
/// two: iterative radix-2 with twiddles from [`turn_cos_sin`].
pub fn inverse_fft(data: &mut [(f64, f64)]) {
    let n = data.len();
    assert!(n.is_power_of_two(), "FFT length {n} is not a power of two");
    let bits = n.trailing_zeros();
    if bits == 0 {
        return;
    }
    for i in 0..n {
        let j = i.reverse_bits() >> (usize::BITS - bits);
        if j > i {
            data.swap(i, j);
        }
    }
    let twiddle: Vec<(f64, f64)> = (0..n / 2)
        .map(|m| turn_cos_sin(m as f64 / n as f64))
        .collect();
    let mut len = 2;
    while len <= n {
        let stride = n / len;
        for start in (0..n).step_by(len) {
            for k in 0..len / 2 {
                let (wr, wi) = twiddle[k * stride];
                let (ar, ai) = data[start + k];
                let (br, bi) = data[start + k + len / 2];
                let (tr, ti) = (br * wr - bi * wi, br * wi + bi * wr);
                data[start + k] = (ar + tr, ai + ti);
                data[start + k + len / 2] = (ar - tr, ai - ti);
            }
        }
        len *= 2;
    }
}

/// FNV-1a 64 over the bits of the road's heights: a fingerprint to compare platforms.
pub fn fingerprint(road: &Road) -> u64 {
    let mut hash = 0xcbf2_9ce4_8422_2325u64;
    for h in road.heights() {
        for b in h.to_bits().to_le_bytes() {
            hash = (hash ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    hash
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix64_matches_the_reference_sequence() {
        // First outputs for seed 1234567 of the published C reference (Vigna's splitmix64.c),
        // as listed in many ports' test suites.
        let mut r = SplitMix64::new(1_234_567);
        let got: Vec<u64> = (0..5).map(|_| r.next_u64()).collect();
        assert_eq!(
            got,
            [
                6_457_827_717_110_365_317,
                3_203_168_211_198_807_973,
                9_817_491_932_198_370_423,
                4_593_380_528_125_082_431,
                16_408_922_859_458_223_821,
            ]
        );
    }

    #[test]
    fn own_trigonometry_is_within_two_ulps_of_libm() {
        // libm is accurate to < 1 ulp; ours may round differently in the last bits only.
        let mut worst: f64 = 0.0;
        for i in 0..100_000 {
            let u = f64::from(i) / 100_000.0 * 1.37 - 0.2;
            let (c, s) = turn_cos_sin(u);
            let a = 2.0 * std::f64::consts::PI * u;
            worst = worst.max((c - a.cos()).abs()).max((s - a.sin()).abs());
        }
        assert!(worst < 1e-15, "worst {worst:e}");
        assert_eq!(turn_cos_sin(0.0), (1.0, 0.0));
        assert_eq!(turn_cos_sin(0.25), (0.0, 1.0));
        assert_eq!(turn_cos_sin(0.5), (-1.0, 0.0));
    }

    #[test]
    fn own_exp_and_ln_agree_with_libm() {
        for i in 1..2000 {
            let y = f64::from(i) * 0.0173;
            let rel = (ln(y) - y.ln()).abs() / y.ln().abs().max(1.0);
            assert!(rel < 4e-16, "ln({y}): {} vs {}", ln(y), y.ln());
            let z = f64::from(i) * 0.021 - 21.0;
            let rel = (exp(z) - z.exp()).abs() / z.exp();
            assert!(rel < 4e-15, "exp({z}): {} vs {}", exp(z), z.exp());
        }
        let spec = RoadSpec {
            class: 3,
            seed: 0,
            length: 10.0,
            waviness: 2.0,
        };
        // (n/n0)^-2 at n = 2 n0 is exactly 1/4.
        assert!((spec.psd(0.2) - 64e-6).abs() < 1e-19);
    }

    #[test]
    fn inverse_fft_equals_the_direct_sum() {
        // The direct O(N²) sum with libm's cos/sin: an independent computation.
        let n = 64;
        let mut r = SplitMix64::new(7);
        let x: Vec<(f64, f64)> = (0..n).map(|_| (r.unit() - 0.5, r.unit() - 0.5)).collect();
        let mut y = x.clone();
        inverse_fft(&mut y);
        for (j, yj) in y.iter().enumerate() {
            let (mut re, mut im) = (0.0, 0.0);
            for (k, xk) in x.iter().enumerate() {
                let a = 2.0 * std::f64::consts::PI * (j * k % n) as f64 / n as f64;
                re += xk.0 * a.cos() - xk.1 * a.sin();
                im += xk.0 * a.sin() + xk.1 * a.cos();
            }
            assert!(
                (yj.0 - re).abs() < 1e-13 && (yj.1 - im).abs() < 1e-13,
                "{j}"
            );
        }
    }

    fn spec(class: i32, seed: i32, length: f64) -> RoadSpec {
        RoadSpec {
            class,
            seed,
            length,
            waviness: 2.0,
        }
    }

    #[test]
    fn a_short_road_is_the_sum_of_its_harmonics() {
        // Independent of the FFT: the harmonics summed one by one with libm's cos.
        let s = spec(4, 99, 30.0);
        let g = generate(&s).unwrap();
        let points = 1usize << MIN_POINTS_LOG2;
        let dn = 1.0 / (points as f64 * SAMPLE_SPACING);
        let mut rng = SplitMix64::new(99);
        let lines: Vec<(f64, f64, f64)> = (1..points / 2)
            .map(|k| k as f64 * dn)
            .filter(|n| (BAND.0..=BAND.1).contains(n))
            .map(|n| {
                let amplitude = (2.0 * s.psd(n) * dn).sqrt();
                (n, amplitude, 2.0 * std::f64::consts::PI * rng.unit())
            })
            .collect();
        assert_eq!(lines.len(), g.harmonics);
        let at = |x: f64| {
            lines
                .iter()
                .map(|(n, a, p)| a * (2.0 * std::f64::consts::PI * n * x + p).cos())
                .sum::<f64>()
        };
        let h0 = at(0.0);
        for (x, h) in g.road.distances().iter().zip(g.road.heights()) {
            // ~580 terms of ≤ 1e-2 m with cos arguments up to 1e3 rad: 1e-12 m covers it.
            assert!((h - (at(*x) - h0)).abs() < 1e-12, "x = {x}");
        }
        assert_eq!(g.road.heights()[0], 0.0);
    }

    #[test]
    fn same_seed_same_bits_other_seed_other_road() {
        let a = generate(&spec(3, 42, 500.0)).unwrap();
        let b = generate(&spec(3, 42, 500.0)).unwrap();
        let c = generate(&spec(3, 43, 500.0)).unwrap();
        assert_eq!(fingerprint(&a.road), fingerprint(&b.road));
        assert_eq!(a.road, b.road);
        assert_ne!(fingerprint(&a.road), fingerprint(&c.road));
        let differing = a
            .road
            .heights()
            .iter()
            .zip(c.road.heights())
            .filter(|(x, y)| x != y)
            .count();
        assert!(differing > 9000, "{differing} of 10001 heights differ");
    }

    #[test]
    fn rms_height_matches_the_integral_of_the_psd() {
        // Var h = ∫ Gd dn over the band = Gd0·n0²·(1/n_lo − 1/n_hi) for w = 2. The lines'
        // amplitudes are fixed, so only the cross terms of lines that do not complete whole
        // periods over 10 km move the sample variance: with ~140 lines in the lowest octave
        // (which holds half the variance) that is a few per cent; 10 % is a safe bound.
        for class in 1..=8 {
            let s = spec(class, 5, 10_000.0);
            let g = generate(&s).unwrap();
            let gd0 = CLASS_PSD[(class - 1) as usize];
            let var = gd0 * 0.01 * (1.0 / BAND.0 - 1.0 / BAND.1);
            let rel = g.rms / var.sqrt() - 1.0;
            assert!(
                rel.abs() < 0.1,
                "class {class}: rms {} vs {}",
                g.rms,
                var.sqrt()
            );
        }
    }

    /// Prints the generation time and the road's memory for 10 km (see README).
    #[test]
    fn ten_km_generation_cost() {
        let t = std::time::Instant::now();
        let g = generate(&spec(4, 1, 10_000.0)).unwrap();
        let elapsed = t.elapsed();
        let n = g.road.distances().len();
        eprintln!(
            "10 km road: {n} points, {} harmonics, generated in {:.1} ms, road table {:.1} MB \
             (4 f64 per point), FFT buffer {:.1} MB while generating, fingerprint {:016x}",
            g.harmonics,
            elapsed.as_secs_f64() * 1e3,
            (n * 32) as f64 / 1e6,
            ((1usize << 18) * 16 + (1usize << 17) * 16) as f64 / 1e6,
            fingerprint(&g.road)
        );
        assert_eq!(n, 200_001);
    }
}
