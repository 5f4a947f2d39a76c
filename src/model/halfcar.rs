//! The 4-DOF half-car: state layout, equations of motion (DESIGN §3.1, with the paper's eq. (2)
//! sign corrected) and the relative-coordinate model that the controller is designed on.

use super::params::VehicleParams;
use nalgebra::{SMatrix, SVector};

/// Mechanical state `[z, θ, zu1, zu2, ż, θ̇, żu1, żu2]` (m, rad, m, m, m/s, rad/s, m/s, m/s),
/// deviations from static equilibrium.
pub type MechState = SVector<f64, 8>;
/// Actuator forces `[u1, u2]` on the body at the front and rear corners (up +), N.
pub type Forces = SVector<f64, 2>;

/// Index of body heave z in [`MechState`].
pub const HEAVE: usize = 0;
/// Index of body pitch θ.
pub const PITCH: usize = 1;
/// Index of front wheel displacement zu1.
pub const WHEEL_FRONT: usize = 2;
/// Index of rear wheel displacement zu2.
pub const WHEEL_REAR: usize = 3;
/// Offset of the rates: index of ż is `RATE + HEAVE`, and so on.
pub const RATE: usize = 4;

/// Road input under the two wheels: heights `zr` (m) and rates `żr` (m/s), [front, rear].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RoadInput {
    /// Road heights under the front and rear wheels, m.
    pub height: [f64; 2],
    /// Time rates of those heights, m/s.
    pub rate: [f64; 2],
}

/// Corner kinematics and forces derived from a state (all the outputs of §3.5 but the comfort
/// figures).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Corners {
    /// Suspension deflections `d_i = zs_i − zu_i`, m.
    pub suspension_deflection: [f64; 2],
    /// Suspension deflection rates `ḋ_i`, m/s.
    pub suspension_velocity: [f64; 2],
    /// Tire deflections `e_i = zu_i − zr_i`, m.
    pub tire_deflection: [f64; 2],
    /// Suspension forces on the body `F_i` (up +), N.
    pub suspension_force: [f64; 2],
    /// Dynamic tire forces `kt_i·(zr_i − zu_i) + ct_i·(żr_i − żu_i)`, N.
    pub tire_force: [f64; 2],
}

/// The half-car's equations of motion for one parameter set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HalfCar {
    /// The parameters these equations were built from.
    pub params: VehicleParams,
}

impl HalfCar {
    /// Equations for a validated parameter set.
    pub fn new(params: VehicleParams) -> Self {
        Self { params }
    }

    /// Deflections and forces at both corners.
    #[inline]
    pub fn corners(&self, x: &MechState, u: &Forces, road: &RoadInput) -> Corners {
        let p = &self.params;
        let (l1, l2) = (p.cg_to_front_axle, p.cg_to_rear_axle);
        let body = [x[HEAVE] + l1 * x[PITCH], x[HEAVE] - l2 * x[PITCH]];
        let body_rate = [
            x[RATE + HEAVE] + l1 * x[RATE + PITCH],
            x[RATE + HEAVE] - l2 * x[RATE + PITCH],
        ];
        let wheel = [x[WHEEL_FRONT], x[WHEEL_REAR]];
        let wheel_rate = [x[RATE + WHEEL_FRONT], x[RATE + WHEEL_REAR]];
        let ks = [p.spring_stiffness_front, p.spring_stiffness_rear];
        let cs = [p.damping_front, p.damping_rear];
        let kt = [p.tire_stiffness_front, p.tire_stiffness_rear];
        let ct = [p.tire_damping_front, p.tire_damping_rear];
        let mut c = Corners::default();
        for i in 0..2 {
            c.suspension_deflection[i] = body[i] - wheel[i];
            c.suspension_velocity[i] = body_rate[i] - wheel_rate[i];
            c.tire_deflection[i] = wheel[i] - road.height[i];
            c.suspension_force[i] =
                -ks[i] * c.suspension_deflection[i] - cs[i] * c.suspension_velocity[i] + u[i];
            c.tire_force[i] =
                kt[i] * (road.height[i] - wheel[i]) + ct[i] * (road.rate[i] - wheel_rate[i]);
        }
        c
    }

    /// Time derivative of the mechanical state under actuator forces `u`, road input and an
    /// external pitch moment (N·m, nose up +).
    #[inline]
    pub fn derivative(
        &self,
        x: &MechState,
        u: &Forces,
        road: &RoadInput,
        pitch_moment: f64,
    ) -> MechState {
        let p = &self.params;
        let c = self.corners(x, u, road);
        let [f1, f2] = c.suspension_force;
        let mut dx = MechState::zeros();
        for i in 0..4 {
            dx[i] = x[RATE + i];
        }
        dx[RATE + HEAVE] = (f1 + f2) / p.sprung_mass;
        dx[RATE + PITCH] =
            (p.cg_to_front_axle * f1 - p.cg_to_rear_axle * f2 + pitch_moment) / p.pitch_inertia;
        dx[RATE + WHEEL_FRONT] = (-f1 + c.tire_force[0]) / p.unsprung_mass_front;
        dx[RATE + WHEEL_REAR] = (-f2 + c.tire_force[1]) / p.unsprung_mass_rear;
        dx
    }

    /// Mass, damping and stiffness matrices of `M·q̈ + C·q̇ + K·q = f` for `q = [z, θ, zu1, zu2]`.
    pub fn mck(&self) -> (SMatrix<f64, 4, 4>, SMatrix<f64, 4, 4>, SMatrix<f64, 4, 4>) {
        let p = &self.params;
        let m = SMatrix::<f64, 4, 4>::from_diagonal(&SVector::from([
            p.sprung_mass,
            p.pitch_inertia,
            p.unsprung_mass_front,
            p.unsprung_mass_rear,
        ]));
        let assemble = |front: f64, rear: f64, tire_front: f64, tire_rear: f64| {
            // Each suspension element acts between body corner (z ± Lθ) and wheel: the
            // corner displacement map G gives the element's contribution k·gᵀg.
            let (l1, l2) = (p.cg_to_front_axle, p.cg_to_rear_axle);
            let g1 = SVector::<f64, 4>::from([1.0, l1, -1.0, 0.0]);
            let g2 = SVector::<f64, 4>::from([1.0, -l2, 0.0, -1.0]);
            let t1 = SVector::<f64, 4>::from([0.0, 0.0, 1.0, 0.0]);
            let t2 = SVector::<f64, 4>::from([0.0, 0.0, 0.0, 1.0]);
            g1 * g1.transpose() * front
                + g2 * g2.transpose() * rear
                + t1 * t1.transpose() * tire_front
                + t2 * t2.transpose() * tire_rear
        };
        let c = assemble(
            p.damping_front,
            p.damping_rear,
            p.tire_damping_front,
            p.tire_damping_rear,
        );
        let k = assemble(
            p.spring_stiffness_front,
            p.spring_stiffness_rear,
            p.tire_stiffness_front,
            p.tire_stiffness_rear,
        );
        (m, c, k)
    }

    /// The model in relative coordinates `xr = [d1, d2, e1, e2, ż, θ̇, żu1, żu2]`:
    /// `ẋr = A·xr + B·u + E·żr`, and `[z̈, θ̈] = Ca·xr + Da·u`.
    pub fn relative_model(&self) -> RelativeModel {
        // Build column by column from the force equations: exact because the model is linear.
        let p = &self.params;
        let (l1, l2) = (p.cg_to_front_axle, p.cg_to_rear_axle);
        let (ms, ip) = (p.sprung_mass, p.pitch_inertia);
        let (mu1, mu2) = (p.unsprung_mass_front, p.unsprung_mass_rear);
        let (ks1, ks2) = (p.spring_stiffness_front, p.spring_stiffness_rear);
        let (cs1, cs2) = (p.damping_front, p.damping_rear);
        let (kt1, kt2) = (p.tire_stiffness_front, p.tire_stiffness_rear);
        let (ct1, ct2) = (p.tire_damping_front, p.tire_damping_rear);
        // ḋ1 = ż + L1θ̇ − żu1, ḋ2 = ż − L2θ̇ − żu2 in terms of xr[4..8].
        let rate1 = [0.0, 0.0, 0.0, 0.0, 1.0, l1, -1.0, 0.0];
        let rate2 = [0.0, 0.0, 0.0, 0.0, 1.0, -l2, 0.0, -1.0];
        // F_i = −ks_i d_i − cs_i ḋ_i + u_i as a row over xr.
        let mut f1 = [0.0; 8];
        let mut f2 = [0.0; 8];
        for j in 0..8 {
            f1[j] = -cs1 * rate1[j];
            f2[j] = -cs2 * rate2[j];
        }
        f1[0] -= ks1;
        f2[1] -= ks2;
        let mut a = SMatrix::<f64, 8, 8>::zeros();
        let mut b = SMatrix::<f64, 8, 2>::zeros();
        let mut e = SMatrix::<f64, 8, 2>::zeros();
        for j in 0..8 {
            a[(0, j)] = rate1[j];
            a[(1, j)] = rate2[j];
            a[(4, j)] = (f1[j] + f2[j]) / ms;
            a[(5, j)] = (l1 * f1[j] - l2 * f2[j]) / ip;
            a[(6, j)] = -f1[j] / mu1;
            a[(7, j)] = -f2[j] / mu2;
        }
        // ė_i = żu_i − żr_i.
        a[(2, 6)] = 1.0;
        a[(3, 7)] = 1.0;
        e[(2, 0)] = -1.0;
        e[(3, 1)] = -1.0;
        // Tire force kt(zr − zu) + ct(żr − żu) = −kt e − ct żu + ct żr.
        a[(6, 2)] -= kt1 / mu1;
        a[(6, 6)] -= ct1 / mu1;
        a[(7, 3)] -= kt2 / mu2;
        a[(7, 7)] -= ct2 / mu2;
        e[(6, 0)] = ct1 / mu1;
        e[(7, 1)] = ct2 / mu2;
        b[(4, 0)] = 1.0 / ms;
        b[(4, 1)] = 1.0 / ms;
        b[(5, 0)] = l1 / ip;
        b[(5, 1)] = -l2 / ip;
        b[(6, 0)] = -1.0 / mu1;
        b[(7, 1)] = -1.0 / mu2;
        let ca = a.fixed_rows::<2>(4).into_owned();
        let da = b.fixed_rows::<2>(4).into_owned();
        RelativeModel { a, b, e, ca, da }
    }

    /// Relative state `xr = [d1, d2, e1, e2, ż, θ̇, żu1, żu2]` of a mechanical state over a road.
    #[inline]
    pub fn relative_state(&self, x: &MechState, road: &RoadInput) -> SVector<f64, 8> {
        let c = self.corners(x, &Forces::zeros(), road);
        SVector::from([
            c.suspension_deflection[0],
            c.suspension_deflection[1],
            c.tire_deflection[0],
            c.tire_deflection[1],
            x[RATE + HEAVE],
            x[RATE + PITCH],
            x[RATE + WHEEL_FRONT],
            x[RATE + WHEEL_REAR],
        ])
    }
}

/// The linear model in relative coordinates that the LQR is designed on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelativeModel {
    /// State matrix, 8×8.
    pub a: SMatrix<f64, 8, 8>,
    /// Actuator input matrix, 8×2.
    pub b: SMatrix<f64, 8, 2>,
    /// Road-rate input matrix (columns: front, rear żr), 8×2.
    pub e: SMatrix<f64, 8, 2>,
    /// Rows of A giving [z̈, θ̈], 2×8.
    pub ca: SMatrix<f64, 2, 8>,
    /// Rows of B giving [z̈, θ̈], 2×2.
    pub da: SMatrix<f64, 2, 2>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn car() -> HalfCar {
        HalfCar::new(VehicleParams::default())
    }

    #[test]
    fn at_rest_on_flat_road_stays_at_rest() {
        let dx = car().derivative(
            &MechState::zeros(),
            &Forces::zeros(),
            &RoadInput::default(),
            0.0,
        );
        assert_eq!(dx, MechState::zeros());
    }

    #[test]
    fn stiffness_and_damping_matrices_are_symmetric() {
        let (_, c, k) = car().mck();
        assert_eq!(k, k.transpose());
        assert_eq!(c, c.transpose());
        // The corrected eq. (2): the body-heave row couples to the wheels with −ks.
        assert_eq!(k[(0, 2)], -30000.0);
        assert_eq!(k[(0, 0)], 50000.0);
    }

    #[test]
    fn equations_match_the_matrix_form() {
        // M q̈ = −C q̇ − K q + road terms, checked for an arbitrary state on a flat road.
        let h = car();
        let x = MechState::from([0.01, -0.02, 0.003, -0.004, 0.1, 0.2, -0.3, 0.4]);
        let dx = h.derivative(&x, &Forces::zeros(), &RoadInput::default(), 0.0);
        let (m, c, k) = h.mck();
        let q = x.fixed_rows::<4>(0).into_owned();
        let qd = x.fixed_rows::<4>(4).into_owned();
        let qdd = m.try_inverse().unwrap() * (-c * qd - k * q);
        for i in 0..4 {
            assert!((dx[4 + i] - qdd[i]).abs() < 1e-12 * (1.0 + qdd[i].abs()));
        }
    }

    #[test]
    fn relative_model_matches_absolute_equations() {
        let h = car();
        let rel = h.relative_model();
        let x = MechState::from([0.01, -0.02, 0.003, -0.004, 0.1, 0.2, -0.3, 0.4]);
        let road = RoadInput {
            height: [0.02, -0.01],
            rate: [0.5, -0.25],
        };
        let u = Forces::from([120.0, -80.0]);
        let dx = h.derivative(&x, &u, &road, 0.0);
        let xr = h.relative_state(&x, &road);
        let dxr = rel.a * xr + rel.b * u + rel.e * SVector::<f64, 2>::from(road.rate);
        // Rates of the relative states from the absolute derivative.
        let (l1, l2) = (1.6, 1.1);
        let expect = [
            dx[0] + l1 * dx[1] - dx[2],
            dx[0] - l2 * dx[1] - dx[3],
            dx[2] - road.rate[0],
            dx[3] - road.rate[1],
            dx[4],
            dx[5],
            dx[6],
            dx[7],
        ];
        for i in 0..8 {
            assert!(
                (dxr[i] - expect[i]).abs() < 1e-9 * (1.0 + expect[i].abs()),
                "row {i}"
            );
        }
    }
}
