//! The LQR synthesis of the self-tuning damper (DESIGN §3.3): the CARE solved by the matrix
//! sign function of the Hamiltonian and polished by Newton–Kleinman steps on Lyapunov
//! equations. Initialisation only; nothing here runs in a step.

use super::halfcar::RelativeModel;
use super::params::LqrWeights;
use nalgebra::{DMatrix, DVector, SMatrix, SVector};

/// Relative Riccati residual below which a design is accepted (see
/// [`PreviewController::riccati_residual`](super::preview::PreviewController::riccati_residual)).
pub const RICCATI_TOLERANCE: f64 = 1e-9;

type M8 = SMatrix<f64, 8, 8>;
type M16 = SMatrix<f64, 16, 16>;

/// A stabilising LQR design for the relative model: u = −K·xr.
#[derive(Debug, Clone)]
pub struct LqrDesign {
    /// The state-feedback gain K, N per unit of xr.
    pub gain: SMatrix<f64, 2, 8>,
    /// The closed-loop matrix A − B·K, 1/s.
    pub a_cl: M8,
    /// The stabilising solution P of the CARE.
    pub riccati: M8,
    /// The relative CARE residual of P (see `PreviewController::riccati_residual`).
    pub residual: f64,
    /// R⁻¹ of the cost, 1/N² per cost unit inverted.
    pub r_inv: SMatrix<f64, 2, 2>,
    /// Slowest closed-loop rate |Re λ|min, 1/s.
    pub slowest_rate: f64,
    /// Fastest closed-loop rate |λ|max, 1/s.
    pub fastest_rate: f64,
}

/// Solves the CARE for the relative model and weights; Err (clear message) when there is no
/// stabilising solution or the weights are unusable.
pub fn design(model: &RelativeModel, weights: &LqrWeights) -> Result<LqrDesign, String> {
    weights.validate()?;
    let fail = |what: &str| format!("self-tuning design failed: {what}");
    let finite = model
        .a
        .iter()
        .chain(model.b.iter())
        .chain(model.e.iter())
        .all(|v| v.is_finite())
        && model
            .ca
            .iter()
            .chain(model.da.iter())
            .all(|v| v.is_finite());
    if !finite {
        return Err(fail("the vehicle model has non-finite entries"));
    }
    let (a, b) = (&model.a, &model.b);
    let w = SMatrix::<f64, 2, 2>::from_diagonal(&SVector::from([
        weights.heave_acceleration,
        weights.pitch_acceleration,
    ]));
    let state_weight = M8::from_diagonal(&SVector::from([
        weights.suspension_deflection,
        weights.suspension_deflection,
        weights.tire_deflection,
        weights.tire_deflection,
        0.0,
        0.0,
        0.0,
        0.0,
    ]));
    let q = symmetric(&(model.ca.transpose() * w * model.ca + state_weight));
    let r = symmetric(
        &(model.da.transpose() * w * model.da
            + SMatrix::<f64, 2, 2>::identity() * weights.actuator_force),
    );
    let n = model.ca.transpose() * w * model.da;
    let r_inv = r
        .try_inverse()
        .map(|m| symmetric(&m))
        .ok_or_else(|| fail("the actuator weight matrix R is singular"))?;
    // Remove the cross term: u = û − R⁻¹Nᵀx turns the cost into xᵀQ̂x + ûᵀRû with
    // Q̂ = Caᵀ(W − W·Da·R⁻¹·Daᵀ·W)·Ca + diag. The 2×2 bracket is formed first because
    // Q − N·R⁻¹·Nᵀ cancels almost completely when r is small.
    let a_hat = a - b * r_inv * n.transpose();
    let w_reduced = symmetric(&(w - w * model.da * r_inv * model.da.transpose() * w));
    let q_hat = symmetric(&(model.ca.transpose() * w_reduced * model.ca + state_weight));
    let g = symmetric(&(b * r_inv * b.transpose()));

    let care_residual = |p: &M8| -> M8 {
        let pbn = p * b + n;
        a.transpose() * p + p * a - pbn * r_inv * pbn.transpose() + q
    };
    // Normalised by the largest term of the equation, so that the figure measures the
    // solve, not the scale of P (||Q|| alone can be far smaller than ||AᵀP||).
    let relative = |p: &M8| -> f64 {
        let pbn = p * b + n;
        let scale =
            q.norm() + 2.0 * (a.transpose() * p).norm() + (pbn * r_inv * pbn.transpose()).norm();
        let res = care_residual(p).norm();
        if scale > 0.0 { res / scale } else { res }
    };

    let mut p = sign_function_riccati(&a_hat, &g, &q_hat).map_err(|e| fail(&e))?;
    let mut best = relative(&p);
    // Newton–Kleinman polishing: quadratic convergence from the sign-function estimate.
    for _ in 0..4 {
        let f = a_hat - g * p;
        let c = q_hat + p * g * p;
        let Some(next) = lyapunov(&f, &c) else { break };
        let next = symmetric(&next);
        let rel = relative(&next);
        if rel.is_nan() || rel >= best {
            break;
        }
        p = next;
        best = rel;
    }
    if !best.is_finite() || best >= RICCATI_TOLERANCE {
        return Err(fail(&format!(
            "the Riccati equation has no accurate solution (relative residual {best:.3e}, \
             tolerance {RICCATI_TOLERANCE:.0e}); check the weights and vehicle parameters"
        )));
    }
    let gain = r_inv * (b.transpose() * p + n.transpose());
    let a_cl = a - b * gain;
    if !a_cl.iter().all(|v| v.is_finite()) {
        return Err(fail("the closed loop has non-finite entries"));
    }
    let eig = a_cl.complex_eigenvalues();
    if eig.iter().any(|l| !(l.re.is_finite() && l.im.is_finite())) {
        return Err(fail("the closed-loop eigenvalues could not be computed"));
    }
    let max_re = eig.iter().map(|l| l.re).fold(f64::NEG_INFINITY, f64::max);
    if max_re.is_nan() || max_re >= 0.0 {
        return Err(fail(&format!(
            "the closed loop is not stable (eigenvalue real part {max_re:.3e} 1/s >= 0)"
        )));
    }
    let slowest_rate = -max_re;
    let fastest_rate = eig.iter().map(|l| l.norm()).fold(0.0, f64::max);
    Ok(LqrDesign {
        gain,
        a_cl,
        riccati: p,
        residual: best,
        r_inv,
        slowest_rate,
        fastest_rate,
    })
}

/// (M + Mᵀ)/2.
pub fn symmetric<const D: usize>(m: &SMatrix<f64, D, D>) -> SMatrix<f64, D, D> {
    (m + m.transpose()) * 0.5
}

/// Stabilising solution of ÂᵀP + PÂ − PGP + Q̂ = 0 by the determinant-scaled matrix sign
/// function of the Hamiltonian `[[Â, −G], [−Q̂, −Âᵀ]]`.
fn sign_function_riccati(a: &M8, g: &M8, q: &M8) -> Result<M8, String> {
    let mut z = M16::zeros();
    z.fixed_view_mut::<8, 8>(0, 0).copy_from(a);
    z.fixed_view_mut::<8, 8>(0, 8).copy_from(&(-g));
    z.fixed_view_mut::<8, 8>(8, 0).copy_from(&(-q));
    z.fixed_view_mut::<8, 8>(8, 8).copy_from(&(-a.transpose()));
    let mut converged = false;
    let mut scaling = true;
    for _ in 0..100 {
        let lu = z.lu();
        let log_det: f64 = lu.u().diagonal().iter().map(|d| d.abs().ln()).sum();
        let Some(inv) = lu.try_inverse() else {
            return Err(
                "the Hamiltonian has eigenvalues on the imaginary axis (no stabilising \
                        solution: is the vehicle undamped and unweighted?)"
                    .into(),
            );
        };
        // Determinant scaling speeds the early iterations; near convergence it is ≈1 and is
        // switched off so that the iteration settles quadratically.
        let c = if scaling { (log_det / 16.0).exp() } else { 1.0 };
        if !c.is_finite() || c <= 0.0 {
            return Err("the sign-function iteration broke down".into());
        }
        let next = (z / c + inv * c) * 0.5;
        let change = (next - z).norm() / next.norm();
        z = next;
        if !change.is_finite() {
            return Err("the sign-function iteration diverged".into());
        }
        if change < 1e-2 {
            scaling = false;
        }
        if change < 1e-13 {
            converged = true;
            break;
        }
    }
    if !converged {
        return Err(
            "the sign-function iteration did not converge (Hamiltonian eigenvalues on \
                    or near the imaginary axis)"
                .into(),
        );
    }
    // The stable invariant subspace [I; P] is the kernel of sign(H) + I.
    let mut lhs = SMatrix::<f64, 16, 8>::zeros();
    let mut rhs = SMatrix::<f64, 16, 8>::zeros();
    lhs.fixed_view_mut::<8, 8>(0, 0)
        .copy_from(&z.fixed_view::<8, 8>(0, 8));
    lhs.fixed_view_mut::<8, 8>(8, 0)
        .copy_from(&(z.fixed_view::<8, 8>(8, 8) + M8::identity()));
    rhs.fixed_view_mut::<8, 8>(0, 0)
        .copy_from(&(-(z.fixed_view::<8, 8>(0, 0) + M8::identity())));
    rhs.fixed_view_mut::<8, 8>(8, 0)
        .copy_from(&(-z.fixed_view::<8, 8>(8, 0)));
    let qr = lhs.qr();
    let p = qr
        .r()
        .solve_upper_triangular(&(qr.q().transpose() * rhs))
        .ok_or("the stable invariant subspace is not a graph (no stabilising solution)")?;
    if !p.iter().all(|v| v.is_finite()) {
        return Err("the Riccati solution has non-finite entries".into());
    }
    Ok(symmetric(&p))
}

/// X solving FᵀX + XF + C = 0 through the 64×64 Kronecker system (initialisation only).
fn lyapunov(f: &M8, c: &M8) -> Option<M8> {
    const N: usize = 8;
    let mut l = DMatrix::<f64>::zeros(N * N, N * N);
    // Column-major vec: X[i,j] ↦ i + N·j. (FᵀX)[i,j] = Σ_k F[k,i]·X[k,j];
    // (XF)[i,j] = Σ_k X[i,k]·F[k,j].
    for i in 0..N {
        for j in 0..N {
            let row = i + N * j;
            for k in 0..N {
                l[(row, k + N * j)] += f[(k, i)];
                l[(row, i + N * k)] += f[(k, j)];
            }
        }
    }
    let rhs = DVector::<f64>::from_iterator(N * N, c.iter().map(|v| -v));
    let x = l.lu().solve(&rhs)?;
    let x = M8::from_column_slice(x.as_slice());
    x.iter().all(|v| v.is_finite()).then_some(x)
}
