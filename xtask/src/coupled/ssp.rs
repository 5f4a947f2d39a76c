//! `HalfCarWithDriveline.ssp` (SSP 1.0): SystemStructure.ssd plus both FMUs under resources/.
//! Connectors carry the units of the FMUs' variables, defined once in ssd:Units; the default
//! scenario's parameter values are inline ssv:ParameterSets; the default experiment is 0–10 s
//! with an OSP annotation giving libcosim its fixed step (other tools ignore it).

use super::scenario::{STOP_TIME, Scenario};
use super::system::{CONNECTIONS, System};
use crate::Result;
use crate::doc::esc;
use std::fmt::Write as _;
use std::fs;
use std::path::Path;

/// Name of the system inside the .ssd.
pub const SYSTEM_NAME: &str = "HalfCarWithDriveline";

/// The SystemStructure.ssd text.
pub fn render(system: &System, default: &Scenario, step: f64) -> Result<String> {
    let mut x = String::new();
    let _ = writeln!(
        x,
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n\
         <ssd:SystemStructureDescription \
         xmlns:ssd=\"http://ssp-standard.org/SSP1/SystemStructureDescription\" \
         xmlns:ssc=\"http://ssp-standard.org/SSP1/SystemStructureCommon\" \
         xmlns:ssv=\"http://ssp-standard.org/SSP1/SystemStructureParameterValues\" \
         xmlns:osp=\"http://opensimulationplatform.com/SSP/OSPAnnotations\" \
         name=\"{SYSTEM_NAME}\" version=\"1.0\" generationTool=\"cargo xtask coupled\">\n  \
         <ssd:System name=\"{SYSTEM_NAME}\" description=\"HalfCarSuspension.fmu coupled with a \
         driveline: speed and pitch moment one way, tire loads the other\">\n    <ssd:Elements>"
    );
    for c in &system.components {
        let _ = writeln!(
            x,
            "      <ssd:Component name=\"{}\" type=\"application/x-fmu-sharedlibrary\" \
             source=\"resources/{}\">\n        <ssd:Connectors>",
            esc(c.name),
            esc(&c.file)
        );
        for k in system.connectors(c.name)? {
            let unit = k
                .variable
                .unit
                .as_deref()
                .map(|u| format!(" unit=\"{}\"", esc(u)))
                .unwrap_or_default();
            let _ = writeln!(
                x,
                "          <ssd:Connector name=\"{}\" kind=\"{}\"><ssc:{}{unit}/></ssd:Connector>",
                esc(k.name),
                k.kind,
                k.variable.kind
            );
        }
        let _ = writeln!(
            x,
            "        </ssd:Connectors>\n        <ssd:ParameterBindings>\n          \
             <ssd:ParameterBinding>\n            <ssd:ParameterValues>\n              \
             <ssv:ParameterSet version=\"1.0\" name=\"{}\">\n                <ssv:Parameters>",
            esc(&default.name)
        );
        for s in default.settings.iter().filter(|s| s.component == c.name) {
            let _ = writeln!(
                x,
                "                  <ssv:Parameter name=\"{}\"><ssv:{} value=\"{}\"/></ssv:Parameter>",
                esc(s.variable),
                s.value.kind(),
                s.value.text()
            );
        }
        x.push_str(
            "                </ssv:Parameters>\n              </ssv:ParameterSet>\n            \
             </ssd:ParameterValues>\n          </ssd:ParameterBinding>\n        \
             </ssd:ParameterBindings>\n      </ssd:Component>\n",
        );
    }
    x.push_str("    </ssd:Elements>\n    <ssd:Connections>\n");
    for ((fc, fv), (tc, tv)) in CONNECTIONS {
        let _ = writeln!(
            x,
            "      <ssd:Connection startElement=\"{fc}\" startConnector=\"{fv}\" \
             endElement=\"{tc}\" endConnector=\"{tv}\"/>"
        );
    }
    x.push_str("    </ssd:Connections>\n  </ssd:System>\n  <ssd:Units>\n");
    for u in system.connector_units()? {
        if u.base.is_empty() {
            return Err(format!("unit `{}` has no BaseUnit: SSP needs one", u.name).into());
        }
        let base: String = u
            .base
            .iter()
            .map(|(k, v)| format!(" {}=\"{}\"", esc(k), esc(v)))
            .collect();
        let _ = writeln!(
            x,
            "    <ssc:Unit name=\"{}\"><ssc:BaseUnit{base}/></ssc:Unit>",
            esc(&u.name)
        );
    }
    let _ = write!(
        x,
        "  </ssd:Units>\n  <ssd:DefaultExperiment startTime=\"0\" stopTime=\"{STOP_TIME}\">\n    \
         <ssd:Annotations>\n      <ssc:Annotation type=\"com.opensimulationplatform\">\n        \
         <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize=\"{step}\"/></osp:Algorithm>\n      \
         </ssc:Annotation>\n    </ssd:Annotations>\n  </ssd:DefaultExperiment>\n\
         </ssd:SystemStructureDescription>\n"
    );
    Ok(x)
}

/// Writes the .ssp: SystemStructure.ssd and resources/<fmu> for every component.
pub fn write(path: &Path, ssd: &str, fmus: &[&Path]) -> Result<()> {
    let mut entries = vec![(
        "SystemStructure.ssd".to_string(),
        ssd.as_bytes().to_vec(),
        0o644,
    )];
    for f in fmus {
        let name = f
            .file_name()
            .ok_or("an FMU path without a file name")?
            .to_string_lossy();
        let bytes = fs::read(f).map_err(|e| format!("cannot read {}: {e}", f.display()))?;
        entries.push((format!("resources/{name}"), bytes, 0o644));
    }
    crate::fmu::write_zip(path, &entries)
}
