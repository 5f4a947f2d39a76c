//! The damper laws of DESIGN §3.3: the mode, the actuator limit and the projection of a
//! demand onto a dissipative damper. The LQR synthesis is in [`super::lqr`], the road preview
//! in [`super::preview`].

/// The damper law selected by `damper_mode`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DamperMode {
    /// u ≡ 0: the passive spring and damper only.
    Passive = 1,
    /// The self-tuning demand projected onto a dissipative damper in [c_min, c_max].
    SemiActive = 2,
    /// The active preview LQR.
    SelfTuning = 3,
}

impl DamperMode {
    /// The mode for an enumeration value, or Err naming the allowed values.
    pub fn from_value(value: i32) -> Result<Self, String> {
        match value {
            1 => Ok(Self::Passive),
            2 => Ok(Self::SemiActive),
            3 => Ok(Self::SelfTuning),
            _ => Err(format!(
                "damper_mode = {value} is invalid: use 1 (passive), 2 (semi_active) or 3 (self_tuning)"
            )),
        }
    }
}

/// Clamps each force to ±limit (N).
pub fn saturate(u: [f64; 2], limit: f64) -> [f64; 2] {
    u.map(|f| f.clamp(-limit, limit))
}

/// Projects a demand onto a dissipative damper: `u_i = −c_i·v_i` with c_i in [c_min, c_max],
/// where v_i = żs_i − żu_i (m/s) is the corner's relative velocity.
pub fn semi_active(
    demand: [f64; 2],
    relative_velocity: [f64; 2],
    c_min: f64,
    c_max: f64,
) -> [f64; 2] {
    let mut u = [0.0; 2];
    for i in 0..2 {
        let v = relative_velocity[i];
        // Below 1 nm/s the coefficient −demand/v is meaningless; the softest setting is
        // what a real damper gives when it is told nothing useful.
        let c = if v.abs() >= 1e-9 {
            -demand[i] / v
        } else {
            c_min
        };
        // max/min rather than clamp: no panic on c_min > c_max, and NaN falls to a bound. The
        // final max(0) keeps the damper dissipative even if handed a negative c_min.
        let c = c.max(c_min).min(c_max).max(0.0);
        u[i] = -c * v;
    }
    u
}

/// The paper's equivalent damping `Ca_i = −u_i/v_i` (N·s/m), 0 when |v_i| < 1e-3 m/s.
pub fn equivalent_damping(u: [f64; 2], relative_velocity: [f64; 2]) -> [f64; 2] {
    let mut c = [0.0; 2];
    for i in 0..2 {
        if relative_velocity[i].abs() >= 1e-3 {
            c[i] = -u[i] / relative_velocity[i];
        }
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn semi_active_only_dissipates_within_bounds() {
        let (c_min, c_max) = (200.0, 5000.0);
        let values = [-3000.0, -250.0, -1.0, 0.0, 1e-12, 2.0, 400.0, 2500.0];
        let speeds = [-1.5, -0.2, -1e-3, -1e-10, 0.0, 1e-10, 1e-9, 0.05, 0.7];
        for d0 in values {
            for d1 in values {
                for v0 in speeds {
                    for v1 in speeds {
                        let (demand, v) = ([d0, d1], [v0, v1]);
                        let u = semi_active(demand, v, c_min, c_max);
                        for i in 0..2 {
                            assert!(u[i] * v[i] <= 0.0, "adds energy: {demand:?} {v:?} -> {u:?}");
                            if v[i].abs() >= 1e-9 {
                                let c = -u[i] / v[i];
                                assert!((c_min..=c_max).contains(&c), "c = {c}");
                                // Inside the bounds the demand is met exactly.
                                let wanted = -demand[i] / v[i];
                                if (c_min..=c_max).contains(&wanted) {
                                    assert!((u[i] - demand[i]).abs() <= 1e-12 * demand[i].abs());
                                }
                            } else {
                                assert_eq!(u[i], -c_min * v[i]);
                            }
                        }
                    }
                }
            }
        }
        assert_eq!(
            semi_active([500.0, -500.0], [0.1, 0.1], 0.0, 5000.0),
            [0.0, -500.0]
        );
        assert_eq!(
            semi_active([-9e3, 0.0], [0.1, f64::NAN], 0.0, 5000.0)[0],
            -500.0
        );
    }
}
