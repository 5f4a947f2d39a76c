//! The coupled system as both system files describe it: the two FMUs, the four wires between
//! them and the outputs a user looks at, each checked against the FMUs' own modelDescription so
//! the files follow the interface instead of repeating it.

use crate::Result;
use crate::doc::{self, ModelInfo, UnitDef, Variable};
use std::path::Path;

/// Instance name of the half-car in both system files.
pub const CAR: &str = "car";
/// Instance name of the driveline in both system files.
pub const DRIVELINE: &str = "driveline";

/// One end of a wire: (instance, variable).
pub type End = (&'static str, &'static str);

/// The wires, (from instance, output) → (to instance, input): a two-way coupling.
pub const CONNECTIONS: [(End, End); 4] = [
    ((DRIVELINE, "vehicle_speed"), (CAR, "vehicle_speed")),
    ((DRIVELINE, "pitch_moment"), (CAR, "pitch_moment")),
    ((CAR, "tire_load_front"), (DRIVELINE, "tire_load_front")),
    ((CAR, "tire_load_rear"), (DRIVELINE, "tire_load_rear")),
];

/// Unconnected outputs declared as connectors too, so a user opening the .ssp sees where to
/// look for the ride figures (pitch dive/squat, body acceleration).
pub const OBSERVED: [End; 2] = [(CAR, "body_pitch"), (CAR, "body_heave_acceleration")];

/// One FMU of the system.
pub struct Component {
    /// Instance name.
    pub name: &'static str,
    /// File name of the .fmu (beside the OSP file, under resources/ in the .ssp).
    pub file: String,
    /// Its modelDescription.xml.
    pub info: ModelInfo,
}

impl Component {
    /// Reads `fmu`'s modelDescription.xml; the instance is called `name`.
    pub fn load(name: &'static str, fmu: &Path) -> Result<Self> {
        let file = fmu
            .file_name()
            .ok_or_else(|| format!("{} has no file name", fmu.display()))?
            .to_string_lossy()
            .into_owned();
        let info = doc::read_fmu(fmu)?;
        if info.co_simulation.is_none() {
            return Err(format!(
                "{} offers no Co-Simulation: masters cannot step it",
                fmu.display()
            )
            .into());
        }
        Ok(Self { name, file, info })
    }

    /// The variable `name`, or an error naming the FMU.
    pub fn variable(&self, name: &str) -> Result<&Variable> {
        self.info
            .variable(name)
            .ok_or_else(|| format!("{} ({}) has no variable `{name}`", self.name, self.file).into())
    }
}

/// A connector of one instance, as the .ssd lists it.
pub struct Connector<'a> {
    /// Variable name.
    pub name: &'a str,
    /// SSP kind: input or output.
    pub kind: &'static str,
    /// The variable behind it.
    pub variable: &'a Variable,
}

/// Both FMUs and their wiring, checked.
pub struct System {
    /// The instances, car first.
    pub components: Vec<Component>,
}

impl System {
    /// Checks every wire: an output to an input of the same type and the same unit.
    pub fn new(components: Vec<Component>) -> Result<Self> {
        let s = Self { components };
        for ((fc, fv), (tc, tv)) in CONNECTIONS {
            let from = s.component(fc)?.variable(fv)?;
            let to = s.component(tc)?.variable(tv)?;
            if from.causality != "output" || to.causality != "input" {
                return Err(format!(
                    "{fc}.{fv} ({}) → {tc}.{tv} ({}): a wire runs from an output to an input",
                    from.causality, to.causality
                )
                .into());
            }
            if from.kind != to.kind || from.unit != to.unit {
                return Err(format!(
                    "{fc}.{fv} is {} [{}] but {tc}.{tv} is {} [{}]: the interfaces disagree",
                    from.kind,
                    from.unit.as_deref().unwrap_or("no unit"),
                    to.kind,
                    to.unit.as_deref().unwrap_or("no unit")
                )
                .into());
            }
        }
        for (c, v) in OBSERVED {
            s.component(c)?.variable(v)?;
        }
        Ok(s)
    }

    /// The instance called `name`.
    pub fn component(&self, name: &str) -> Result<&Component> {
        self.components
            .iter()
            .find(|c| c.name == name)
            .ok_or_else(|| format!("the system has no instance `{name}`").into())
    }

    /// The connectors of instance `name`: its wired inputs and outputs, then the observed ones.
    pub fn connectors(&self, name: &str) -> Result<Vec<Connector<'_>>> {
        let c = self.component(name)?;
        let mut out: Vec<Connector> = Vec::new();
        let wired = CONNECTIONS
            .iter()
            .flat_map(|(from, to)| [(*from, "output"), (*to, "input")])
            .chain(OBSERVED.iter().map(|e| (*e, "output")));
        for ((comp, var), kind) in wired {
            if comp == name && !out.iter().any(|k| k.name == var) {
                out.push(Connector {
                    name: var,
                    kind,
                    variable: c.variable(var)?,
                });
            }
        }
        Ok(out)
    }

    /// The unit definitions the connectors use, taken from the FMU that declares them.
    pub fn connector_units(&self) -> Result<Vec<&UnitDef>> {
        let mut out: Vec<&UnitDef> = Vec::new();
        for c in &self.components {
            for k in self.connectors(c.name)? {
                let Some(unit) = &k.variable.unit else {
                    continue;
                };
                if out.iter().any(|u| &u.name == unit) {
                    continue;
                }
                let def = c
                    .info
                    .units
                    .iter()
                    .find(|u| &u.name == unit)
                    .ok_or_else(|| {
                        format!(
                            "{}.{}: unit `{unit}` is not in its UnitDefinitions",
                            c.name, k.name
                        )
                    })?;
                out.push(def);
            }
        }
        Ok(out)
    }
}
