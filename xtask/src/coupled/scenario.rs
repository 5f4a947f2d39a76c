//! The manoeuvres of issue 7, as parameter values of the two FMUs: a 0.6 g stop from 60 km/h
//! timed against the bump, and a full-throttle launch from standstill over it, each with the
//! passive and the self-tuning damper. The brake level and the car's start position are computed
//! from the driveline's own parameters (read from its modelDescription), not typed in.

use super::system::{CAR, DRIVELINE, System};
use crate::Result;
use std::fmt::Write as _;
use std::fs;
use std::path::Path;

/// Standard gravity of the driveline's interface, m/s².
const G: f64 = 9.81;
/// Cruise speed before braking, m/s (60 km/h).
pub const CRUISE_SPEED: f64 = 60.0 / 3.6;
/// Target deceleration at the start of braking, m/s² (0.6 g).
pub const BRAKE_DECELERATION: f64 = 0.6 * G;
/// The brakes go on this long before the front wheel meets the bump, s.
pub const BRAKE_LEAD: f64 = 0.5;
/// The car cruises at constant speed for this long before braking, s.
pub const CRUISE_TIME: f64 = 1.0;
/// Speed at which the driver releases the brake and goes to full throttle, m/s (20 km/h).
pub const RELEASE_SPEED: f64 = 20.0 / 3.6;
/// Simulated time of every run, s.
pub const STOP_TIME: f64 = 10.0;
/// Step of the integration that finds the distance covered while braking, s.
const BRAKING_DT: f64 = 1e-5;

/// A typed parameter value, as FMI and SSP distinguish them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Value {
    /// fmi2Real.
    Real(f64),
    /// fmi2Integer.
    Integer(i64),
}

impl Value {
    /// The FMI/SSP/OSP type element name.
    pub fn kind(self) -> &'static str {
        match self {
            Value::Real(_) => "Real",
            Value::Integer(_) => "Integer",
        }
    }

    /// The value as XML attribute text (shortest text that reads back to the same f64).
    pub fn text(self) -> String {
        match self {
            Value::Real(x) => format!("{x}"),
            Value::Integer(i) => format!("{i}"),
        }
    }
}

/// One parameter value of one instance.
#[derive(Clone, Debug)]
pub struct Setting {
    /// Instance name.
    pub component: &'static str,
    /// Variable name.
    pub variable: &'static str,
    /// The value, typed after the variable's declaration.
    pub value: Value,
}

/// The damper modes the scenarios compare (values of the car's `damper_mode`).
pub const MODES: [(&str, i64); 2] = [("passive", 1), ("self_tuning", 3)];

/// One run: a manoeuvre with a damper mode.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// `<manoeuvre>_<mode>`.
    pub name: String,
    /// `braking` or `launch`.
    pub manoeuvre: &'static str,
    /// Damper mode name.
    pub mode: &'static str,
    /// Every parameter value the run sets, car and driveline.
    pub settings: Vec<Setting>,
}

/// The driveline parameters the scenario design needs, from its modelDescription start values.
struct Vehicle {
    mass: f64,
    wheel_radius: f64,
    brake_torque_max: f64,
    brake_share_front: f64,
    friction: f64,
    rolling: f64,
    drag_area: f64,
    air_density: f64,
    /// Static front and rear tire loads, N (the start values of the driveline's inputs).
    static_loads: [f64; 2],
}

impl Vehicle {
    fn from(system: &System) -> Result<Self> {
        let d = system.component(DRIVELINE)?;
        let start = |name: &str| -> Result<f64> {
            let v = d.variable(name)?;
            v.start
                .as_deref()
                .ok_or_else(|| format!("driveline.{name} has no start value"))?
                .trim()
                .parse::<f64>()
                .map_err(|e| format!("driveline.{name}: {e}").into())
        };
        Ok(Self {
            mass: start("vehicle_mass")?,
            wheel_radius: start("wheel_radius")?,
            brake_torque_max: start("brake_torque_max")?,
            brake_share_front: start("brake_share_front")?,
            friction: start("friction_coefficient")?,
            rolling: start("rolling_resistance")?,
            drag_area: start("drag_area")?,
            air_density: start("air_density")?,
            static_loads: [start("tire_load_front")?, start("tire_load_rear")?],
        })
    }

    /// Rolling plus aerodynamic resistance at speed `v` > 0, N.
    fn resistance(&self, v: f64) -> f64 {
        self.rolling * self.mass * G + 0.5 * self.air_density * self.drag_area * v * v
    }

    /// Brake level (0..1 of brake_torque_max) giving `decel` at speed `v`: the brake force
    /// supplies what the resistance does not, m·decel = F_brake + F_resistance(v).
    fn brake_level(&self, decel: f64, v: f64) -> f64 {
        (self.mass * decel - self.resistance(v)) * self.wheel_radius / self.brake_torque_max
    }

    /// Distance covered in `duration` s of braking at `level` from `v0`, m (RK4 on
    /// m·v' = −F_brake − F_resistance(v); the brake force is below μ·load on both axles).
    fn braking_distance(&self, level: f64, v0: f64, duration: f64) -> f64 {
        let brake = level * self.brake_torque_max / self.wheel_radius;
        let accel = |v: f64| -(brake + self.resistance(v)) / self.mass;
        let n = (duration / BRAKING_DT).round() as usize;
        let h = duration / n as f64;
        let (mut v, mut x) = (v0, 0.0);
        for _ in 0..n {
            let (k1v, k1x) = (accel(v), v);
            let (k2v, k2x) = (accel(v + 0.5 * h * k1v), v + 0.5 * h * k1v);
            let (k3v, k3x) = (accel(v + 0.5 * h * k2v), v + 0.5 * h * k2v);
            let (k4v, k4x) = (accel(v + h * k3v), v + h * k3v);
            v += h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
            x += h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x);
        }
        x
    }
}

/// Road distance where the bump starts: the last zero height before the first non-zero one.
pub fn bump_start(road_csv: &str) -> Result<f64> {
    let mut last_flat = None;
    for line in road_csv.lines() {
        let line = line.trim();
        let Some((x, y)) = line.split_once(',') else {
            continue;
        };
        let (Ok(x), Ok(y)) = (x.trim().parse::<f64>(), y.trim().parse::<f64>()) else {
            continue; // comment or header
        };
        if y != 0.0 {
            return last_flat.ok_or_else(|| "the road table starts inside the bump".into());
        }
        last_flat = Some(x);
    }
    Err("the road table has no bump (every height is 0)".into())
}

/// What the braking run was designed from, for the report and the README.
#[derive(Debug)]
pub struct BrakingDesign {
    /// Brake level, 1.
    pub brake_level: f64,
    /// Distance covered between brake onset and the bump, m.
    pub lead_distance: f64,
    /// Car start position, m.
    pub start_position: f64,
    /// Road distance where the bump starts, m.
    pub bump_start: f64,
}

/// Computes the braking run's brake level and start position.
pub fn braking_design(system: &System, bump: f64) -> Result<BrakingDesign> {
    let v = Vehicle::from(system)?;
    let brake_level = v.brake_level(BRAKE_DECELERATION, CRUISE_SPEED);
    if !(0.0..=1.0).contains(&brake_level) {
        return Err(format!(
            "0.6 g needs brake level {brake_level:.3}, outside 0..1 with this driveline"
        )
        .into());
    }
    // Each axle's brake force must stay below μ·(its static load), or the tire limit and not
    // the brake level would set the deceleration at brake onset (before any load transfer).
    let brake = brake_level * v.brake_torque_max / v.wheel_radius;
    let shares = [v.brake_share_front, 1.0 - v.brake_share_front];
    for (share, load) in shares.iter().zip(v.static_loads) {
        if brake * share > v.friction * load {
            return Err("the 0.6 g stop would be limited by tire friction, not the brake".into());
        }
    }
    let lead_distance = v.braking_distance(brake_level, CRUISE_SPEED, BRAKE_LEAD);
    Ok(BrakingDesign {
        brake_level,
        lead_distance,
        start_position: bump - CRUISE_SPEED * CRUISE_TIME - lead_distance,
        bump_start: bump,
    })
}

/// A setting typed after the variable's declaration (Real, or Integer for Integer/Enumeration).
fn typed(
    system: &System,
    component: &'static str,
    variable: &'static str,
    x: f64,
) -> Result<Setting> {
    let v = system.component(component)?.variable(variable)?;
    if v.causality != "parameter" {
        return Err(format!("{component}.{variable} is {}, not a parameter", v.causality).into());
    }
    let value = match v.kind.as_str() {
        "Real" => Value::Real(x),
        "Integer" | "Enumeration" => Value::Integer(x as i64),
        other => {
            return Err(
                format!("{component}.{variable} is {other}: not set by the scenarios").into(),
            );
        }
    };
    Ok(Setting {
        component,
        variable,
        value,
    })
}

/// The four runs: braking and launch, each passive and self_tuning.
pub fn scenarios(system: &System, design: &BrakingDesign) -> Result<Vec<Scenario>> {
    let braking: Vec<(&'static str, &'static str, f64)> = vec![
        (CAR, "start_position", design.start_position),
        (DRIVELINE, "initial_speed", CRUISE_SPEED),
        (DRIVELINE, "hold_until", CRUISE_TIME),
        (DRIVELINE, "brake_start_time", CRUISE_TIME),
        (DRIVELINE, "brake_level", design.brake_level),
        (DRIVELINE, "brake_release_speed", RELEASE_SPEED),
        (DRIVELINE, "throttle_level", 1.0),
        (DRIVELINE, "throttle_start_time", CRUISE_TIME),
    ];
    let launch: Vec<(&'static str, &'static str, f64)> = vec![
        (CAR, "start_position", 0.0),
        (DRIVELINE, "initial_speed", 0.0),
        (DRIVELINE, "hold_until", 0.0),
        (DRIVELINE, "throttle_level", 1.0),
        (DRIVELINE, "throttle_start_time", 0.0),
    ];
    let mut out = Vec::new();
    for (manoeuvre, values) in [("braking", &braking), ("launch", &launch)] {
        for (mode, mode_value) in MODES {
            let mut settings = vec![typed(system, CAR, "damper_mode", mode_value as f64)?];
            for (c, v, x) in values {
                settings.push(typed(system, c, v, *x)?);
            }
            out.push(Scenario {
                name: format!("{manoeuvre}_{mode}"),
                manoeuvre,
                mode,
                settings,
            });
        }
    }
    Ok(out)
}

/// Writes the runs as JSON for the Python runner (one source of truth for both masters).
pub fn write_json(path: &Path, runs: &[Scenario], default: &str, step: f64) -> Result<()> {
    let mut list = Vec::new();
    for s in runs {
        let mut settings = Vec::new();
        for x in &s.settings {
            let value = match x.value {
                Value::Real(v) => serde_json::json!(v),
                Value::Integer(v) => serde_json::json!(v),
            };
            settings.push(serde_json::json!({
                "component": x.component, "variable": x.variable, "type": x.value.kind(),
                "value": value
            }));
        }
        list.push(serde_json::json!({
            "name": s.name, "manoeuvre": s.manoeuvre, "mode": s.mode, "settings": settings
        }));
    }
    let doc = serde_json::json!({
        "stop_time": STOP_TIME, "step": step, "default": default, "scenarios": list
    });
    fs::write(path, serde_json::to_string_pretty(&doc)? + "\n")
        .map_err(|e| format!("cannot write {}: {e}", path.display()).into())
}

/// One line per computed figure of the braking design, for the console and the report.
pub fn design_text(d: &BrakingDesign) -> String {
    let mut s = String::new();
    let _ = write!(
        s,
        "brake level {:.4} (0.6 g at 60 km/h: m·0.6g − rolling − aero, times the wheel radius, \
         over brake_torque_max); {:.3} m covered in the {BRAKE_LEAD} s before the bump; car \
         start_position {:.3} m (bump at {} m, {CRUISE_TIME} s of cruise at 60 km/h first)",
        d.brake_level, d.lead_distance, d.start_position, d.bump_start
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bump_start_is_the_last_flat_point() {
        let csv = "# c\ndistance_m,height_m\n0,0\n1,0\n1.001,0.0005\n1.6,0\n";
        assert_eq!(bump_start(csv).unwrap(), 1.0);
        assert!(bump_start("0,0\n2,0\n").is_err());
    }

    #[test]
    fn braking_distance_matches_constant_deceleration_without_drag() {
        // With no drag the deceleration is constant: x = v0·t − a·t²/2 exactly.
        let v = Vehicle {
            mass: 1000.0,
            wheel_radius: 0.3,
            brake_torque_max: 3000.0,
            brake_share_front: 0.6,
            friction: 1.0,
            rolling: 0.01,
            drag_area: 0.0,
            air_density: 1.2,
            static_loads: [5000.0, 5000.0],
        };
        let level = v.brake_level(5.0, 20.0);
        assert!((level * 3000.0 / 0.3 + 0.01 * 1000.0 * G - 5000.0).abs() < 1e-9);
        let x = v.braking_distance(level, 20.0, 0.5);
        assert!((x - (20.0 * 0.5 - 0.5 * 5.0 * 0.25)).abs() < 1e-9, "{x}");
    }
}
