//! Derived data one instance keeps across fmi2Reset, each piece keyed by exactly what it was
//! derived from: a host that runs many cases on one instance (a parameter sweep resets
//! between runs) then parses the road table once per table, and designs the LQR and finds
//! the RK4 stability limit once per vehicle and control parameters, instead of once per run. Only successes are kept; a key that differs
//! in any bit derives afresh. Each instance owns its copy (clones for FMU states share the
//! immutable data behind an `Arc`): nothing is shared between instances.

use super::halfcar::RelativeModel;
use super::params::LqrWeights;
use super::preview::PreviewController;
use super::road::Road;
use super::stiffness::{self, StepLimit};
use crate::variables::N_REALS;
use nalgebra::SMatrix;
use std::sync::Arc;

/// A road table parsed from `text`, read from the file named `origin`.
#[derive(Debug)]
struct ParsedRoad {
    origin: String,
    text: String,
    road: Road,
}

/// A controller as [`PreviewController::synthesize`] returned it (no preview prepared yet),
/// with the bits of the model and weights it was designed for.
#[derive(Debug)]
struct Design {
    key: Vec<u64>,
    controller: PreviewController,
}

/// The last road table, controller design and step limit of one instance.
#[derive(Debug, Clone, Default)]
pub struct Reused {
    road: Option<Arc<ParsedRoad>>,
    design: Option<Arc<Design>>,
    /// The limit with its key: the parameters as `{:?}` prints them (every field, each f64
    /// in its shortest round-trip form, so equal text is equal bits) and the closed loop's bits.
    limit: Option<(String, Vec<u64>, StepLimit)>,
}

impl Reused {
    /// [`Road::parse`] of `text` from `origin`, or a copy of the road last parsed from the same
    /// text and origin.
    pub fn road(&mut self, text: &str, origin: &str) -> Result<Road, String> {
        if let Some(p) = &self.road
            && p.text == text
            && p.origin == origin
        {
            return Ok(p.road.clone());
        }
        let road = Road::parse(text, origin)?;
        self.road = Some(Arc::new(ParsedRoad {
            origin: origin.to_owned(),
            text: text.to_owned(),
            road: road.clone(),
        }));
        Ok(road)
    }

    /// [`PreviewController::synthesize`] for `model` and `weights`, or a copy of the design
    /// last made for the same bits of both.
    pub fn controller(
        &mut self,
        model: &RelativeModel,
        weights: &LqrWeights,
    ) -> Result<PreviewController, String> {
        let key = design_key(model, weights);
        if let Some(d) = &self.design
            && d.key == key
        {
            return Ok(d.controller.clone());
        }
        let controller = PreviewController::synthesize(model, weights)?;
        self.design = Some(Arc::new(Design {
            key,
            controller: controller.clone(),
        }));
        Ok(controller)
    }
}

impl Reused {
    /// [`stiffness::step_limit`] for `reals` and `closed_loop`, or the limit last found for
    /// the same vehicle and control parameters (all it reads of `reals`) and closed loop.
    pub fn step_limit(
        &mut self,
        reals: &[f64; N_REALS],
        closed_loop: &SMatrix<f64, 8, 8>,
    ) -> Result<StepLimit, String> {
        let (vehicle, control) = super::params::from_reals(reals)?;
        let params = format!("{vehicle:?} {control:?}");
        let bits: Vec<u64> = closed_loop.iter().map(|x| x.to_bits()).collect();
        if let Some((p, b, limit)) = &self.limit
            && *p == params
            && *b == bits
        {
            return Ok(*limit);
        }
        let limit = stiffness::step_limit(reals, Some(closed_loop))?;
        self.limit = Some((params, bits, limit));
        Ok(limit)
    }
}

/// Every number the design reads, as bits: equal keys mean the very same arithmetic. The
/// patterns name every field, so a field added to either struct cannot be left out.
fn design_key(model: &RelativeModel, weights: &LqrWeights) -> Vec<u64> {
    let RelativeModel { a, b, e, ca, da } = model;
    let LqrWeights {
        heave_acceleration,
        pitch_acceleration,
        suspension_deflection,
        tire_deflection,
        actuator_force,
    } = *weights;
    let w = [
        heave_acceleration,
        pitch_acceleration,
        suspension_deflection,
        tire_deflection,
        actuator_force,
    ];
    [
        a.as_slice(),
        b.as_slice(),
        e.as_slice(),
        ca.as_slice(),
        da.as_slice(),
        &w,
    ]
    .into_iter()
    .flatten()
    .map(|x| x.to_bits())
    .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::halfcar::HalfCar;
    use crate::model::params::VehicleParams;

    const TABLE: &str = "distance_m,height_m\n0,0\n1,0.05\n2,0\n";

    #[test]
    fn a_road_is_parsed_again_when_its_text_or_origin_changes() {
        let mut r = Reused::default();
        let first = r.road(TABLE, "a.csv").unwrap();
        let kept = Arc::as_ptr(r.road.as_ref().unwrap());
        assert_eq!(r.road(TABLE, "a.csv").unwrap(), first);
        assert_eq!(
            Arc::as_ptr(r.road.as_ref().unwrap()),
            kept,
            "same text: kept"
        );
        let other = "distance_m,height_m\n0,0\n1,0.07\n2,0\n";
        assert_eq!(
            r.road(other, "a.csv").unwrap(),
            Road::parse(other, "a.csv").unwrap()
        );
        assert_ne!(r.road(other, "a.csv").unwrap(), first);
        r.road(other, "b.csv").unwrap();
        assert_eq!(r.road.as_ref().unwrap().origin, "b.csv");
        // An error is the parser's own and keeps nothing.
        let bad = "distance_m,height_m\n0,0\n";
        assert_eq!(r.road(bad, "c.csv"), Road::parse(bad, "c.csv"));
        assert_eq!(r.road.as_ref().unwrap().origin, "b.csv");
    }

    /// Through the model: a reset keeps the derived data, yet every run after it sees its own
    /// road file and its own vehicle, exactly as a fresh instance would.
    #[test]
    fn a_reset_model_initialises_as_a_fresh_one() {
        use crate::model::{HalfCarModel, Model};
        use crate::variables::slot;
        let path = std::env::temp_dir().join(format!("halfcar-reuse-{}.csv", std::process::id()));
        let init = |m: &mut HalfCarModel, top: f64, mass: f64| {
            std::fs::write(&path, format!("distance_m,height_m\n0,0\n1,{top}\n")).unwrap();
            m.set_string(slot::ROAD_TABLE, path.to_str().unwrap())
                .unwrap();
            m.set_real(slot::SPRUNG_MASS, mass).unwrap();
            m.exit_initialization().unwrap();
            // Front wheel at 0.5 m on the ramp 0 → top over 1 m.
            m.set_states(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.0]);
            (
                m.get_real(slot::ROAD_HEIGHT_FRONT),
                m.controller_gain().unwrap(),
            )
        };
        let mut m = HalfCarModel::new(None);
        let (h1, k1) = init(&mut m, 0.5, 1500.0);
        assert_eq!(h1, 0.25);
        m.reset(None);
        assert_eq!(
            m.get_real(slot::SPRUNG_MASS),
            HalfCarModel::new(None).get_real(slot::SPRUNG_MASS)
        );
        // The same file name with other contents, and another car.
        let (h2, k2) = init(&mut m, 1.0, 1600.0);
        assert_eq!(h2, 0.5);
        let (_, fresh) = init(&mut HalfCarModel::new(None), 1.0, 1600.0);
        assert_eq!(k2, fresh);
        assert_ne!(k2, k1);
        // Back to the first car after a reset: its design again, bit for bit.
        m.reset(None);
        let (h3, k3) = init(&mut m, 0.5, 1500.0);
        std::fs::remove_file(&path).ok();
        assert_eq!((h3, k3), (h1, k1));
    }

    #[test]
    fn a_kept_step_limit_equals_a_fresh_one_and_follows_every_parameter() {
        use crate::variables::{Kind, Start, VARIABLES, slot};
        let mut reals = [0.0; N_REALS];
        for v in VARIABLES.iter().filter(|v| v.kind == Kind::Real) {
            if let Start::Real(x) = v.start {
                reals[v.slot] = x;
            }
        }
        let (vehicle, control) = crate::model::params::from_reals(&reals).unwrap();
        let design = |vehicle| {
            PreviewController::synthesize(&HalfCar::new(vehicle).relative_model(), &control.weights)
                .unwrap()
        };
        let a_cl = *design(vehicle).closed_loop();
        let mut r = Reused::default();
        let first = r.step_limit(&reals, &a_cl).unwrap();
        assert_eq!(first, stiffness::step_limit(&reals, Some(&a_cl)).unwrap());
        assert_eq!(r.step_limit(&reals, &a_cl).unwrap(), first);
        // An input is not a parameter: the kept limit serves.
        reals[slot::VEHICLE_SPEED] = 3.0;
        assert_eq!(r.step_limit(&reals, &a_cl).unwrap(), first);
        // A stiffer tyre (the Wk filter still sets the limit) and a shorter internal step
        // (which shortens the substep): each gives the fresh limit.
        for (s, x, differs) in [
            (slot::TIRE_STIFFNESS_FRONT, 4e6, false),
            (slot::INTERNAL_STEP, 1e-5, true),
        ] {
            reals[s] = x;
            let (vehicle, _) = crate::model::params::from_reals(&reals).unwrap();
            let a_cl = *design(vehicle).closed_loop();
            let fresh = stiffness::step_limit(&reals, Some(&a_cl)).unwrap();
            assert_eq!(r.step_limit(&reals, &a_cl).unwrap(), fresh);
            assert_eq!(fresh != first, differs, "{fresh:?}");
        }
    }

    #[test]
    fn a_kept_design_equals_a_fresh_one_and_any_changed_bit_designs_again() {
        let weights = LqrWeights::default();
        let model = |mass: f64| {
            HalfCar::new(VehicleParams {
                sprung_mass: mass,
                ..VehicleParams::default()
            })
            .relative_model()
        };
        let mut r = Reused::default();
        let a = r.controller(&model(1500.0), &weights).unwrap();
        let again = r.controller(&model(1500.0), &weights).unwrap();
        assert_eq!(again.gain(), a.gain());
        let fresh = PreviewController::synthesize(&model(1500.0), &weights).unwrap();
        assert_eq!(again.gain(), fresh.gain());
        assert_eq!(again.closed_loop(), fresh.closed_loop());
        assert_eq!(again.riccati_solution(), fresh.riccati_solution());
        // The next representable mass: a new design, equal to its own fresh synthesis.
        let next = f64::from_bits(1500f64.to_bits() + 1);
        let b = r.controller(&model(next), &weights).unwrap();
        let fresh = PreviewController::synthesize(&model(next), &weights).unwrap();
        assert_eq!(b.gain(), fresh.gain());
        let heavier = LqrWeights {
            actuator_force: 2.0 * weights.actuator_force,
            ..weights
        };
        let c = r.controller(&model(next), &heavier).unwrap();
        assert_ne!(c.gain(), b.gain());
    }
}
