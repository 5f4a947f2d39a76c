//! `OspSystemStructure.xml` for libcosim (OSP system structure 0.1, the schema libcosim 0.11
//! validates against): both FMUs beside it, the fixed-step algorithm, the four wires, and the
//! default scenario's parameter values as initial values.

use super::scenario::Scenario;
use super::system::{CONNECTIONS, System};
use crate::Result;
use crate::doc::esc;
use std::fmt::Write as _;

/// The OSP file's text; the FMUs are referenced by file name, so they must lie beside it.
pub fn render(system: &System, default: &Scenario, step: f64) -> Result<String> {
    let mut x = String::new();
    let _ = write!(
        x,
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n\
         <!-- The half-car coupled with a driveline, for libcosim. Written by `cargo xtask \
         coupled`; the initial values are the `{}` run. -->\n\
         <OspSystemStructure xmlns=\"http://opensimulationplatform.com/MSMI/OSPSystemStructure\" \
         version=\"0.1\">\n  <StartTime>0.0</StartTime>\n  <BaseStepSize>{step}</BaseStepSize>\n  \
         <!-- libcosim 0.11 rejects a file without it, although the schema has a default -->\n  \
         <Algorithm>fixedStep</Algorithm>\n  <Simulators>\n",
        esc(&default.name)
    );
    for c in &system.components {
        let _ = writeln!(
            x,
            "    <Simulator name=\"{}\" source=\"{}\">\n      <InitialValues>",
            esc(c.name),
            esc(&c.file)
        );
        for s in default.settings.iter().filter(|s| s.component == c.name) {
            let _ = writeln!(
                x,
                "        <InitialValue variable=\"{}\"><{} value=\"{}\"/></InitialValue>",
                esc(s.variable),
                s.value.kind(),
                s.value.text()
            );
        }
        x.push_str("      </InitialValues>\n    </Simulator>\n");
    }
    x.push_str("  </Simulators>\n  <Connections>\n");
    for ((fc, fv), (tc, tv)) in CONNECTIONS {
        let _ = writeln!(
            x,
            "    <VariableConnection>\n      <Variable simulator=\"{fc}\" name=\"{fv}\"/>\n      \
             <Variable simulator=\"{tc}\" name=\"{tv}\"/>\n    </VariableConnection>"
        );
    }
    x.push_str("  </Connections>\n</OspSystemStructure>\n");
    Ok(x)
}
