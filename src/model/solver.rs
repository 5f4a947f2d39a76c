//! The Co-Simulation integrator (DESIGN §4): classical RK4 on a fixed grid of equal substeps.
//! Everything is on fixed-size arrays, so a step never allocates.
//!
//! [`stable_substep`] states the method's stability limit; the model asks it (through
//! `super::stiffness`) at initialisation and on every re-tune, so a stepper that replaces RK4
//! only has to replace that function to keep the substep choice honest.

use nalgebra::Complex;

/// Number of equal substeps, no longer than `max_step`, that cover a step of `h` seconds.
/// The 1e-9 slack keeps a step that is a whole multiple of `max_step` up to round-off (10 × 0.1 ms
/// computed as 1e-3/1e-4 = 10.000000000000002) from gaining a needless eleventh substep, which
/// would change the grid and make results depend on the communication step.
pub fn substeps(h: f64, max_step: f64) -> usize {
    let n = (h / max_step - 1e-9).ceil();
    // `as` saturates, so an absurd ratio cannot wrap; at least one substep always.
    (n as usize).max(1)
}

/// |R(z)| of classical RK4, R(z) = 1 + z + z²/2 + z³/6 + z⁴/24: the growth of a mode
/// ẋ = λx over one substep h with z = h·λ.
pub fn amplification(z: Complex<f64>) -> f64 {
    let one = Complex::new(1.0, 0.0);
    (one + z * (one + z * (one / 2.0 + z * (one / 6.0 + z / 24.0)))).norm()
}

/// The longest substep (s) over which RK4 does not amplify the mode of eigenvalue `lambda`
/// (1/s): the largest h with |R(h·λ)| ≤ 1. Infinite for λ = 0 and for growing modes
/// (Re λ > 0), whose growth is the plant's own and no substep can stop.
pub fn stable_substep(lambda: Complex<f64>) -> f64 {
    let size = lambda.norm();
    if size == 0.0 || lambda.re > 0.0 {
        return f64::INFINITY;
    }
    // Along a ray into the left half-plane the region {|R| ≤ 1} is one interval from 0, and
    // it lies inside |z| < 2.9 (its reach on the negative real axis is 2.785, on the imaginary
    // axis 2√2): bisect between 0 and |z| = 4, where |R| ≥ 4⁴/24 − 4³/6 − … > 1.
    let direction = lambda / size;
    let (mut lo, mut hi) = (0.0, 4.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if amplification(direction * mid) <= 1.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo / size
}

/// A right-hand side `dx/dt = f(t, x)` for [`integrate`]. Closures are systems too.
pub trait System<const N: usize> {
    /// Called once before the substep [t, t + h] (s) from state x; lets a model refresh slow
    /// internals (a controller kernel) once per substep instead of once per RK4 stage.
    fn begin_substep(&mut self, _t: f64, _h: f64, _x: &[f64; N]) {}
    /// The rate dx/dt at time t (s) and state x.
    fn rate(&mut self, t: f64, x: &[f64; N]) -> [f64; N];
    /// Functions of (t, x) whose sign selects a branch of a piecewise right-hand side (a force
    /// law reaching a limit): [`integrate`] ends a substep where one changes sign. None: the
    /// right-hand side is smooth.
    fn switching(&mut self, _t: f64, _x: &[f64; N]) -> Option<[f64; SWITCHES]> {
        None
    }
}

/// Most switching functions a [`System`] reports.
pub const SWITCHES: usize = 8;

/// Regula-falsi iterations that locate a switch inside a substep; each costs one RK4 substep.
const LOCATE_ITERATIONS: usize = 30;

/// Where a substep from (t, x) over `h` first meets a sign change of the switching functions,
/// given their values `s0` at its start and `s1` at its end: the substep length τ just past
/// the switch (s after t), by Illinois regula falsi on the RK4 substep's length, to 1e-10 of
/// h. None when no function changes sign.
fn locate_switch<const N: usize>(
    f: &mut impl System<N>,
    t: f64,
    x: &[f64; N],
    h: f64,
    s0: &[f64; SWITCHES],
    s1: &[f64; SWITCHES],
) -> Option<f64> {
    // The function whose linear interpolation crosses first (the first of equals); a plain
    // loop, as it runs at every substep and the iterator chain compiled poorly.
    let mut first: Option<(usize, f64)> = None;
    for i in 0..SWITCHES {
        let (a, b) = (s0[i], s1[i]);
        if a.is_finite() && b.is_finite() && (a > 0.0) != (b > 0.0) {
            let at = a / (a - b);
            if first.is_none_or(|(_, earliest)| at.total_cmp(&earliest).is_lt()) {
                first = Some((i, at));
            }
        }
    }
    let (i, _) = first?;
    let (mut a, mut fa, mut b, mut fb) = (0.0, s0[i], h, s1[i]);
    let mut side = 0;
    for _ in 0..LOCATE_ITERATIONS {
        if b - a <= 1e-7 * h {
            break;
        }
        let c = (a * fb - b * fa) / (fb - fa);
        // Off the bracket (or NaN, where the state blew up): bisect.
        let c = if c > a && c < b { c } else { 0.5 * (a + b) };
        let xc = rk4_step(f, t, x, c);
        let fc = f.switching(t + c, &xc).map_or(fb, |s| s[i]);
        if !fc.is_finite() {
            return None;
        }
        if (fc > 0.0) == (fa > 0.0) {
            (a, fa) = (c, fc);
            if side == -1 {
                fb *= 0.5;
            }
            side = -1;
        } else {
            (b, fb) = (c, fc);
            if side == 1 {
                fa *= 0.5;
            }
            side = 1;
        }
    }
    Some(b)
}

impl<const N: usize, F: FnMut(f64, &[f64; N]) -> [f64; N]> System<N> for F {
    fn rate(&mut self, t: f64, x: &[f64; N]) -> [f64; N] {
        self(t, x)
    }
}

/// One classical RK4 step of `dx/dt = f(t, x)` from (t, x) over `h`.
pub fn rk4_step<const N: usize>(f: &mut impl System<N>, t: f64, x: &[f64; N], h: f64) -> [f64; N] {
    // Built element by element: a copy of x updated in place cost a memcpy call per stage.
    let axpy = |a: f64, k: &[f64; N]| -> [f64; N] { std::array::from_fn(|i| x[i] + a * k[i]) };
    let k1 = f.rate(t, x);
    let k2 = f.rate(t + 0.5 * h, &axpy(0.5 * h, &k1));
    let k3 = f.rate(t + 0.5 * h, &axpy(0.5 * h, &k2));
    let k4 = f.rate(t + h, &axpy(h, &k3));
    std::array::from_fn(|i| x[i] + h / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]))
}

/// Integrates from (t0, x0) to exactly t0 + h in `substeps(h, max_step)` equal RK4 substeps.
/// Substep k ends at `t0 + h·k/n`, computed afresh rather than accumulated, so the last one
/// lands on t0 + h exactly. Err when the state stops being finite (the instant is named).
pub fn integrate<const N: usize>(
    f: &mut impl System<N>,
    t0: f64,
    x0: &[f64; N],
    h: f64,
    max_step: f64,
) -> Result<[f64; N], String> {
    let n = substeps(h, max_step);
    let end = t0 + h;
    let mut x = *x0;
    let mut t = t0;
    let mut s0 = None;
    for k in 1..=n {
        let t_next = if k == n {
            end
        } else {
            t0 + h * (k as f64 / n as f64)
        };
        f.begin_substep(t, t_next - t, &x);
        if k == 1 {
            // After begin_substep: the system may prepare what the functions read.
            s0 = f.switching(t0, x0);
        }
        let next = rk4_step(f, t, &x, t_next - t);
        let s1 = f.switching(t_next, &next);
        // A switch inside the substep: RK4 across the kink it puts in the rate loses its
        // order, so the substep is split just past the switch (a second switch in the rest of
        // the substep is not located).
        let split = match (&s0, &s1) {
            (Some(a), Some(b)) => match locate_switch(f, t, &x, t_next - t, a, b) {
                Some(tau) if tau < t_next - t => {
                    let middle = rk4_step(f, t, &x, tau);
                    Some(rk4_step(f, t + tau, &middle, t_next - t - tau))
                }
                _ => None,
            },
            _ => None,
        };
        (x, s0) = match split {
            Some(y) => {
                let s = f.switching(t_next, &y);
                (y, s)
            }
            None => (next, s1),
        };
        if !x.iter().all(|v| v.is_finite()) {
            return Err(format!("state became non-finite at t = {t_next} s"));
        }
        t = t_next;
    }
    Ok(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ẋ = 1 + max(0, x − 0.53): continuous, its slope kinks at x = 0.53 (t = 0.53 s, inside a
    /// substep), as the car's force does where the actuator saturates.
    struct Kinked {
        report: bool,
    }

    impl System<1> for Kinked {
        fn rate(&mut self, _t: f64, x: &[f64; 1]) -> [f64; 1] {
            [1.0 + (x[0] - 0.53).max(0.0)]
        }
        fn switching(&mut self, _t: f64, x: &[f64; 1]) -> Option<[f64; SWITCHES]> {
            self.report.then(|| {
                let mut s = [1.0; SWITCHES];
                s[0] = x[0] - 0.53;
                s
            })
        }
    }

    #[test]
    fn a_switch_inside_a_substep_is_located() {
        // Exactly x(1) = 0.53 + e^0.47 − 1. RK4 at 0.1 s errs by ≈ h⁴/120 per unit time on the
        // smooth branches (≈ 1e-6, bound 1e-5 located); straddling the kink it loses an order
        // (≈ h³·Δẍ/24, ≈ 4e-5 here), which the unlocated run must show.
        let exact = 0.53 + 0.47_f64.exp() - 1.0;
        let located = integrate(&mut Kinked { report: true }, 0.0, &[0.0], 1.0, 0.1).unwrap();
        let straight = integrate(&mut Kinked { report: false }, 0.0, &[0.0], 1.0, 0.1).unwrap();
        let (e1, e2) = ((located[0] - exact).abs(), (straight[0] - exact).abs());
        eprintln!("located {e1:e}, straight {e2:e}");
        assert!(e1 < 1e-5 && e2 > 2.0 * e1, "{e1:e} {e2:e}");
    }

    #[test]
    fn substep_count_ignores_round_off_in_whole_multiples() {
        assert_eq!(substeps(1e-3, 1e-4), 10);
        assert_eq!(substeps(1e-4, 1e-4), 1);
        assert_eq!(substeps(1e-2, 1e-4), 100);
        assert_eq!(substeps(1.5e-4, 1e-4), 2);
        assert_eq!(substeps(1e-9, 1e-4), 1);
        assert_eq!(substeps(f64::MAX, 1e-300), usize::MAX);
    }

    #[test]
    fn rk4_error_on_an_oscillator_matches_its_order() {
        // ẍ = −ω²x from (1, 0): exact x(t) = cos ωt. RK4's global error is O(h⁴), so halving
        // the substep must cut it by ≈ 16 (accept 14..18, the asymptotic regime at ωh ≤ 0.1).
        let w = 10.0;
        let mut f = |_t: f64, x: &[f64; 2]| [x[1], -w * w * x[0]];
        let mut err = |dt: f64| {
            let x = integrate(&mut f, 0.0, &[1.0, 0.0], 1.0, dt).unwrap();
            (x[0] - (w * 1.0f64).cos()).abs()
        };
        let (e1, e2) = (err(0.01), err(0.005));
        let ratio = e1 / e2;
        assert!(
            (14.0..18.0).contains(&ratio),
            "ratio {ratio}, errors {e1:e} {e2:e}"
        );
        // RK4's phase error on this oscillator is (ωh)⁵/120 per step: 200 steps of ωh = 0.05
        // give 5.2e-7 rad, an error of at most that in x.
        assert!(e2 < 5.3e-7, "{e2:e}");
    }

    #[test]
    fn lands_exactly_on_the_end_time() {
        // ẋ = 1 integrates exactly, so x is the time RK4 reached.
        let f = |_t: f64, _x: &[f64; 1]| [1.0];
        let (t0, h) = (0.1, 0.3);
        let mut last_t = 0.0;
        let mut g = |t: f64, x: &[f64; 1]| {
            last_t = t;
            f(t, x)
        };
        integrate(&mut g, t0, &[t0], h, 7e-3).unwrap();
        assert_eq!(last_t, t0 + h);
    }

    #[test]
    fn each_substep_is_announced_once_on_the_grid() {
        struct Recorder(Vec<(f64, f64)>);
        impl System<1> for Recorder {
            fn begin_substep(&mut self, t: f64, h: f64, _x: &[f64; 1]) {
                self.0.push((t, h));
            }
            fn rate(&mut self, _t: f64, _x: &[f64; 1]) -> [f64; 1] {
                [0.0]
            }
        }
        let mut r = Recorder(Vec::new());
        integrate(&mut r, 1.0, &[0.0], 0.3, 0.1).unwrap();
        assert_eq!(r.0.len(), 3);
        for (k, &(t, h)) in r.0.iter().enumerate() {
            // Substep k starts at 1 + 0.1·k up to round-off and they tile [1, 1.3].
            assert!((t - (1.0 + 0.1 * k as f64)).abs() < 1e-15 && (h - 0.1).abs() < 1e-15);
        }
        assert_eq!(r.0[2].0 + r.0[2].1, 1.3);
    }

    #[test]
    fn stability_limit_is_rk4s_on_the_axes() {
        // Classical values: 2.785293563 on the negative real axis, 2√2 on the imaginary axis.
        let real = stable_substep(Complex::new(-1000.0, 0.0));
        assert!((real * 1000.0 - 2.785_293_563).abs() < 1e-8, "{real}");
        let imaginary = stable_substep(Complex::new(-1e-12, 50.0));
        assert!((imaginary * 50.0 - 8f64.sqrt()).abs() < 1e-6, "{imaginary}");
        assert_eq!(stable_substep(Complex::new(0.0, 0.0)), f64::INFINITY);
        // Just inside the limit a mode decays, just outside it grows, as integrate() shows.
        for (factor, grows) in [(0.99, false), (1.01, true)] {
            let lambda = -300.0;
            let h = factor * stable_substep(Complex::new(lambda, 0.0));
            let mut f = |_t: f64, x: &[f64; 1]| [lambda * x[0]];
            let x = integrate(&mut f, 0.0, &[1.0], 200.0 * h, h).unwrap();
            assert_eq!(x[0].abs() > 1.0, grows, "{factor}: {}", x[0]);
        }
    }

    #[test]
    fn blow_up_is_reported_with_the_time() {
        let mut f = |_t: f64, x: &[f64; 1]| [x[0] * x[0] * 1e300];
        let err = integrate(&mut f, 0.0, &[1e10], 1.0, 0.5).unwrap_err();
        assert!(err.starts_with("state became non-finite at t = "), "{err}");
    }
}
