//! Reads the final modelDescription.xml and renders `documentation/index.html` from it, so the
//! documentation shipped inside the .fmu can never disagree with the interface it describes.

use crate::Result;
use quick_xml::Reader;
use quick_xml::events::{BytesStart, Event};
use std::collections::HashMap;
use std::fmt::Write as _;

/// One `<ScalarVariable>` as far as the documentation needs it.
#[derive(Debug, Default, Clone)]
pub struct Variable {
    /// Variable name.
    pub name: String,
    /// Value reference.
    pub value_reference: String,
    /// Causality (FMI default `local` filled in).
    pub causality: String,
    /// Variability (FMI default `continuous` filled in).
    pub variability: String,
    /// The `initial` attribute, if given.
    pub initial: Option<String>,
    /// Type element: Real, Integer, Boolean, String or Enumeration.
    pub kind: String,
    /// `declaredType` of the type element, if any.
    pub declared_type: Option<String>,
    /// Unit, if any.
    pub unit: Option<String>,
    /// Start value, if any.
    pub start: Option<String>,
    /// Lower bound, if any.
    pub min: Option<String>,
    /// Upper bound, if any.
    pub max: Option<String>,
    /// One-line description.
    pub description: String,
}

/// One item of an enumeration type.
#[derive(Debug, Clone)]
pub struct EnumItem {
    /// Item name.
    pub name: String,
    /// Integer value.
    pub value: String,
    /// Item description.
    pub description: String,
}

/// An enumeration `<SimpleType>`.
#[derive(Debug, Clone)]
pub struct EnumType {
    /// Type name, as referenced by `declaredType`.
    pub name: String,
    /// Type description.
    pub description: String,
    /// Items in declaration order.
    pub items: Vec<EnumItem>,
}

/// One `<Unit>` of `<UnitDefinitions>`: its name and the `<BaseUnit>` attributes, if any.
#[derive(Debug, Clone)]
pub struct UnitDef {
    /// Unit name, as referenced by a variable's `unit`.
    pub name: String,
    /// `<BaseUnit>` attributes (kg, m, s, A, K, mol, cd, rad, factor, offset) in document order.
    pub base: Vec<(String, String)>,
}

/// What the packager and the documentation need from modelDescription.xml.
#[derive(Debug, Default)]
pub struct ModelInfo {
    /// Root element attributes (fmiVersion, modelName, guid, description, version, ...).
    pub root: HashMap<String, String>,
    /// modelIdentifier of `<ModelExchange>`, if the FMU offers it.
    pub model_exchange: Option<String>,
    /// modelIdentifier of `<CoSimulation>`, if the FMU offers it.
    pub co_simulation: Option<String>,
    /// `<DefaultExperiment>` attributes in document order.
    pub default_experiment: Vec<(String, String)>,
    /// Enumeration types.
    pub enums: Vec<EnumType>,
    /// Every variable, in document order.
    pub variables: Vec<Variable>,
    /// `<UnitDefinitions>`, in document order.
    pub units: Vec<UnitDef>,
}

impl ModelInfo {
    /// The variable called `name`, if the FMU has one.
    pub fn variable(&self, name: &str) -> Option<&Variable> {
        self.variables.iter().find(|v| v.name == name)
    }

    /// Root attribute or "" when absent.
    pub fn attr(&self, key: &str) -> &str {
        self.root.get(key).map(String::as_str).unwrap_or("")
    }

    /// The one model identifier of the FMU (ME and CS must agree: one binary serves both).
    pub fn model_identifier(&self) -> Result<&str> {
        match (&self.model_exchange, &self.co_simulation) {
            (Some(a), Some(b)) if a != b => Err(format!(
                "modelIdentifier differs between ModelExchange ({a}) and CoSimulation ({b})"
            )
            .into()),
            (Some(a), _) | (None, Some(a)) => Ok(a),
            (None, None) => {
                Err("modelDescription.xml declares neither ModelExchange nor CoSimulation".into())
            }
        }
    }
}

fn attributes(e: &BytesStart) -> Result<Vec<(String, String)>> {
    let mut out = Vec::new();
    for a in e.attributes() {
        let a = a?;
        let key = String::from_utf8_lossy(a.key.as_ref()).into_owned();
        let value = a.unescape_value()?.into_owned();
        out.push((key, value));
    }
    Ok(out)
}

/// Reads and parses the modelDescription.xml inside the .fmu archive `fmu`.
pub fn read_fmu(fmu: &std::path::Path) -> Result<ModelInfo> {
    use std::io::Read as _;
    let archive =
        std::fs::File::open(fmu).map_err(|e| format!("cannot open {}: {e}", fmu.display()))?;
    let mut zip = zip::ZipArchive::new(archive)
        .map_err(|e| format!("{} is not a zip archive: {e}", fmu.display()))?;
    let mut xml = String::new();
    zip.by_name("modelDescription.xml")
        .map_err(|e| format!("{}: no modelDescription.xml ({e})", fmu.display()))?
        .read_to_string(&mut xml)?;
    parse(&xml).map_err(|e| format!("{}: {e}", fmu.display()).into())
}

/// Parses a modelDescription.xml text.
pub fn parse(xml: &str) -> Result<ModelInfo> {
    let mut info = ModelInfo::default();
    let mut reader = Reader::from_str(xml);
    let mut in_variable = false;
    let mut in_enum_type: Option<EnumType> = None;
    loop {
        let event = reader
            .read_event()
            .map_err(|e| format!("modelDescription.xml: {e}"))?;
        match event {
            Event::Start(ref e) | Event::Empty(ref e) => {
                let tag = String::from_utf8_lossy(e.name().as_ref()).into_owned();
                let list = attributes(e)?;
                let a: HashMap<String, String> = list.iter().cloned().collect();
                let get = |k: &str| a.get(k).cloned();
                match tag.as_str() {
                    "fmiModelDescription" => info.root = a,
                    "ModelExchange" => info.model_exchange = get("modelIdentifier"),
                    "CoSimulation" => info.co_simulation = get("modelIdentifier"),
                    "DefaultExperiment" => info.default_experiment = list,
                    "Unit" => info.units.push(UnitDef {
                        name: get("name").unwrap_or_default(),
                        base: Vec::new(),
                    }),
                    "BaseUnit" => {
                        if let Some(u) = info.units.last_mut() {
                            u.base = list.clone();
                        }
                    }
                    "SimpleType" => {
                        in_enum_type = Some(EnumType {
                            name: get("name").unwrap_or_default(),
                            description: get("description").unwrap_or_default(),
                            items: Vec::new(),
                        });
                    }
                    "Item" => {
                        if let Some(t) = in_enum_type.as_mut() {
                            t.items.push(EnumItem {
                                name: get("name").unwrap_or_default(),
                                value: get("value").unwrap_or_default(),
                                description: get("description").unwrap_or_default(),
                            });
                        }
                    }
                    "ScalarVariable" => {
                        in_variable = matches!(event, Event::Start(_));
                        info.variables.push(Variable {
                            name: get("name").unwrap_or_default(),
                            value_reference: get("valueReference").unwrap_or_default(),
                            causality: get("causality").unwrap_or_else(|| "local".into()),
                            variability: get("variability").unwrap_or_else(|| "continuous".into()),
                            initial: get("initial"),
                            description: get("description").unwrap_or_default(),
                            ..Variable::default()
                        });
                    }
                    "Real" | "Integer" | "Boolean" | "String" | "Enumeration" if in_variable => {
                        let v = info.variables.last_mut().expect("inside a ScalarVariable");
                        v.kind = tag;
                        v.declared_type = get("declaredType");
                        v.unit = get("unit");
                        v.start = get("start");
                        v.min = get("min");
                        v.max = get("max");
                    }
                    _ => {}
                }
            }
            Event::End(ref e) => match e.name().as_ref() {
                b"ScalarVariable" => in_variable = false,
                b"SimpleType" => {
                    if let Some(t) = in_enum_type.take().filter(|t| !t.items.is_empty()) {
                        info.enums.push(t);
                    }
                }
                _ => {}
            },
            Event::Eof => break,
            _ => {}
        }
    }
    if info.root.is_empty() {
        return Err("modelDescription.xml has no <fmiModelDescription> root".into());
    }
    Ok(info)
}

/// Escapes text for HTML element content and attribute values.
pub fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// Start value as shown to a user: enumeration values get their item name.
fn start_text(info: &ModelInfo, v: &Variable) -> String {
    let Some(start) = &v.start else {
        return match v.initial.as_deref() {
            Some("calculated") | None if v.causality != "independent" => "(calculated)".to_string(),
            _ => String::new(),
        };
    };
    let item = v
        .declared_type
        .as_ref()
        .and_then(|t| info.enums.iter().find(|e| &e.name == t))
        .and_then(|e| e.items.iter().find(|i| &i.value == start));
    match item {
        Some(i) => format!("{start} ({})", i.name),
        None if v.kind == "String" => format!("\"{start}\""),
        None => start.clone(),
    }
}

fn range_text(v: &Variable) -> String {
    match (&v.min, &v.max) {
        (Some(a), Some(b)) => format!("[{}, {}]", esc(a), esc(b)),
        (Some(a), None) => format!("&ge; {}", esc(a)),
        (None, Some(b)) => format!("&le; {}", esc(b)),
        (None, None) => String::new(),
    }
}

const STYLE: &str = "body{font-family:system-ui,sans-serif;max-width:70em;margin:2em auto;padding:0 1em;line-height:1.45;color:#222}\
table{border-collapse:collapse;margin:1em 0;font-size:.92em}th,td{border:1px solid #ccc;padding:.25em .5em;text-align:left;vertical-align:top}\
th{background:#f0f0f0}code,pre{font-family:ui-monospace,monospace}pre{background:#f6f6f6;padding:.8em;overflow-x:auto}\
td.n{white-space:nowrap}h2{margin-top:1.6em;border-bottom:1px solid #ddd}";

/// Variables grouped for reading: what a user sets first, then what they read.
const GROUPS: [(&str, &str); 5] = [
    ("parameter", "Parameters"),
    ("input", "Inputs"),
    ("output", "Outputs"),
    ("local", "Local variables (states and derivatives)"),
    ("independent", "Independent variable"),
];

/// The step sizes explicit Model Exchange solvers need. The eigenvalues are those of the
/// default parameters' linear model (tests/python/test_step_limits.py recomputes them with
/// scipy and checks every figure in the cells with an id, and that FMPy's Euler is stable
/// just below the limit and diverges just above it). A stable step is stable on any input:
/// `h·λ` must lie in the solver's stability region for every eigenvalue `λ`.
const EXPLICIT_STEPS: &str = "<h2>Step sizes for explicit Model Exchange solvers</h2>
<p>Co-Simulation needs none of this: the FMU integrates itself exactly per road piece. In Model
Exchange the host's solver sets the step. The fastest dynamics of the default model are the
ISO 2631-1 weighting filter's 100 Hz band limit (part of the comfort outputs) and the two
wheel-hop modes near 8 Hz with about 9 % damping; an explicit solver whose step puts
<code>h&middot;&lambda;</code> outside its stability region for any eigenvalue
<code>&lambda;</code> diverges (the FMU then returns <code>fmi2Error</code>: a state is not
finite). Eigenvalues <code>&lambda; = &minus;&zeta;&omega; &plusmn; i&omega;&radic;(1&minus;&zeta;&sup2;)</code>
of the default parameters, and the largest stable step of explicit Euler
(<code>h &lt; 2&zeta;/&omega;</code>) and of classical RK4:</p>
<table>
<tr><th>mode</th><th>f = &omega;/2&pi;</th><th>&zeta;</th><th>Euler: h &lt;</th><th>RK4: h &lt;</th></tr>
<tr><td>Wk filter band limit (comfort outputs)</td><td id=\"wk-f\">100.0 Hz</td><td id=\"wk-zeta\">0.707</td><td id=\"wk-euler\">2.25 ms</td><td id=\"wk-rk4\">4.30 ms</td></tr>
<tr><td>wheel hop front, passive</td><td id=\"hop-front-passive-f\">7.63 Hz</td><td id=\"hop-front-passive-zeta\">0.094</td><td id=\"hop-front-passive-euler\">3.93 ms</td><td id=\"hop-front-passive-rk4\">61.5 ms</td></tr>
<tr><td>wheel hop rear, passive</td><td id=\"hop-rear-passive-f\">8.34 Hz</td><td id=\"hop-rear-passive-zeta\">0.106</td><td id=\"hop-rear-passive-euler\">4.03 ms</td><td id=\"hop-rear-passive-rk4\">56.4 ms</td></tr>
<tr><td>wheel hop front, self_tuning (unsaturated)</td><td id=\"hop-front-self_tuning-f\">7.17 Hz</td><td id=\"hop-front-self_tuning-zeta\">0.065</td><td id=\"hop-front-self_tuning-euler\">2.90 ms</td><td id=\"hop-front-self_tuning-rk4\">65.0 ms</td></tr>
<tr><td>wheel hop rear, self_tuning (unsaturated)</td><td id=\"hop-rear-self_tuning-f\">8.02 Hz</td><td id=\"hop-rear-self_tuning-zeta\">0.075</td><td id=\"hop-rear-self_tuning-euler\">2.99 ms</td><td id=\"hop-rear-self_tuning-rk4\">58.3 ms</td></tr>
</table>
<p>So explicit Euler needs <strong>h &lt; 2.25 ms</strong> and RK4 <strong>h &lt; 4.3 ms</strong>
for stability; for accuracy use 1 ms or less (FMPy's <code>Euler</code> at 0.1 ms is within
about 1 % of the reference on the bump). The FMU Compliance Checker's default Model Exchange
run, explicit Euler at <code>stopTime/500</code> = 10 ms, is beyond both limits and diverges:
run it with <code>-h 1e-3</code>. The body modes (0.6&ndash;1.0 Hz) need no care, and
saturation of the actuator turns the self-tuning car into the passive one, whose limits are
above. The <code>semi_active</code> damper may drop to <code>damping_min</code> (0 by default),
where only the tire damps the body modes: explicit Euler then slowly adds energy at any
practical step, so use RK4, CVode or Co-Simulation for that mode.</p>";

/// Renders documentation/index.html.
pub fn render(info: &ModelInfo) -> String {
    let name = esc(info.attr("modelName"));
    let mut h = String::new();
    let w = &mut h;
    let _ = write!(
        w,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <title>{name}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n<h1>{name}</h1>\n"
    );
    let _ = writeln!(w, "<p>{}</p>", esc(info.attr("description")));
    let interfaces: Vec<&str> = [
        info.model_exchange.as_ref().map(|_| "Model Exchange"),
        info.co_simulation.as_ref().map(|_| "Co-Simulation"),
    ]
    .into_iter()
    .flatten()
    .collect();
    let _ = writeln!(
        w,
        "<p>This is an FMI {} Functional Mock-up Unit offering {} from one binary \
         (modelIdentifier <code>{}</code>). It models a 4-DOF half-car (body heave and pitch, \
         front and rear wheel hop) driving at <code>vehicle_speed</code> over a tabulated road \
         profile packaged in <code>resources/</code>. All quantities are SI; all displacements \
         are deviations from static equilibrium.</p>",
        esc(info.attr("fmiVersion")),
        interfaces.join(" and "),
        esc(info.model_identifier().unwrap_or("?")),
    );
    let _ = writeln!(
        w,
        "<table>\n<tr><th>version</th><td>{}</td></tr>\n<tr><th>GUID</th><td><code>{}</code></td></tr>\n\
         <tr><th>generated by</th><td>{}</td></tr>\n<tr><th>variables</th><td>{}</td></tr>\n</table>",
        esc(info.attr("version")),
        esc(info.attr("guid")),
        esc(info.attr("generationTool")),
        info.variables.len()
    );
    if !info.default_experiment.is_empty() {
        let items: Vec<String> = info
            .default_experiment
            .iter()
            .map(|(k, v)| format!("<code>{}</code> = {}", esc(k), esc(v)))
            .collect();
        let _ = writeln!(
            w,
            "<h2>Default experiment</h2>\n<p>{}</p>",
            items.join(", ")
        );
    }
    for e in &info.enums {
        let users: Vec<String> = info
            .variables
            .iter()
            .filter(|v| v.declared_type.as_deref() == Some(&e.name))
            .map(|v| format!("<code>{}</code>", esc(&v.name)))
            .collect();
        let _ = writeln!(
            w,
            "<h2>{} ({})</h2>\n<p>Enumeration items. Used by {}.</p>\n<table>\n<tr><th>value</th><th>name</th><th>description</th></tr>",
            esc(&e.name),
            esc(&e.description),
            if users.is_empty() {
                "no variable".to_string()
            } else {
                users.join(", ")
            }
        );
        for i in &e.items {
            let _ = writeln!(
                w,
                "<tr><td>{}</td><td class=\"n\"><code>{}</code></td><td>{}</td></tr>",
                esc(&i.value),
                esc(&i.name),
                esc(&i.description)
            );
        }
        let _ = writeln!(w, "</table>");
    }
    if info.variable("road_profile").is_some() {
        let _ = writeln!(
            w,
            "<h2>Road sources (<code>road_profile</code>)</h2>\n<p>1 = <code>table</code>: the \
             CSV file <code>road_table</code>. 2 = <code>iso8608</code>: an ISO 8608 random road \
             generated at initialisation from <code>road_class</code> (1&ndash;8 = A&ndash;H), \
             <code>road_seed</code>, <code>road_length</code> and <code>road_waviness</code>, \
             the same bits for the same seed on every platform. 3 = <code>inputs</code>: the \
             road heights are the inputs <code>road_height_input_front</code>/<code>_rear</code>, \
             their rates the input derivatives of the next step (0 without one). With road \
             inputs there is no road ahead to preview: <code>self_tuning</code> and \
             <code>semi_active</code> run the LQR feedback without the preview feed-forward.</p>"
        );
    }
    let _ = writeln!(w, "<h2>Variables</h2>");
    let known: Vec<&str> = GROUPS.iter().map(|g| g.0).collect();
    let mut groups: Vec<(String, String)> = GROUPS
        .iter()
        .map(|(c, t)| (c.to_string(), t.to_string()))
        .collect();
    // Causalities we have no heading for still get listed, never dropped.
    for v in &info.variables {
        if !known.contains(&v.causality.as_str()) && !groups.iter().any(|g| g.0 == v.causality) {
            groups.push((v.causality.clone(), v.causality.clone()));
        }
    }
    for (causality, title) in &groups {
        let vars: Vec<&Variable> = info
            .variables
            .iter()
            .filter(|v| &v.causality == causality)
            .collect();
        if vars.is_empty() {
            continue;
        }
        let _ = writeln!(
            w,
            "<h3>{} ({})</h3>\n<table>\n<tr><th>name</th><th>vr</th><th>type</th><th>causality</th>\
             <th>variability</th><th>unit</th><th>start / default</th><th>range</th><th>description</th></tr>",
            esc(title),
            vars.len()
        );
        for v in vars {
            let kind = match &v.declared_type {
                Some(t) => format!("{} ({})", v.kind, t),
                None => v.kind.clone(),
            };
            let _ = writeln!(
                w,
                "<tr><td class=\"n\"><code>{}</code></td><td>{}</td><td>{}</td><td>{}</td><td>{}</td>\
                 <td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td>{}</td></tr>",
                esc(&v.name),
                esc(&v.value_reference),
                esc(&kind),
                esc(&v.causality),
                esc(&v.variability),
                esc(v.unit.as_deref().unwrap_or("")),
                esc(&start_text(info, v)),
                range_text(v),
                esc(&v.description)
            );
        }
        let _ = writeln!(w, "</table>");
    }
    let _ = writeln!(w, "{EXPLICIT_STEPS}");
    let _ = writeln!(
        w,
        "<h2>Using it from Python (FMPy)</h2>\n<pre><code>from fmpy import simulate_fmu\n\
         res = simulate_fmu('{file}.fmu', stop_time=5, start_values={{'damper_mode': 3}})\n\
         print(res['time'][-1], abs(res['body_heave_acceleration']).max())</code></pre>\n\
         <p>Any FMI 2.0 importer works the same way: set parameters before initialisation, \
         drive <code>vehicle_speed</code> (and optionally <code>pitch_moment</code>) as inputs, \
         read the outputs.</p>\n</body>\n</html>",
        file = esc(info.attr("modelName"))
    );
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    const XML: &str = r#"<?xml version="1.0"?>
<fmiModelDescription fmiVersion="2.0" modelName="M&amp;N" guid="{g}" description="d">
  <ModelExchange modelIdentifier="M"/>
  <CoSimulation modelIdentifier="M"/>
  <TypeDefinitions><SimpleType name="Mode" description="law"><Enumeration>
    <Item name="a" value="1" description="first"/><Item name="b" value="2"/>
  </Enumeration></SimpleType></TypeDefinitions>
  <DefaultExperiment startTime="0" stopTime="5"/>
  <ModelVariables>
    <ScalarVariable name="time" valueReference="0" causality="independent"><Real unit="s"/></ScalarVariable>
    <ScalarVariable name="mode" valueReference="1" causality="parameter" variability="tunable"><Enumeration declaredType="Mode" start="2"/></ScalarVariable>
    <ScalarVariable name="x" valueReference="2" causality="output" initial="calculated" description="a &lt; b"><Real unit="m" min="0"/></ScalarVariable>
  </ModelVariables>
</fmiModelDescription>"#;

    #[test]
    fn parses_variables_types_and_enums() {
        let info = parse(XML).unwrap();
        assert_eq!(info.model_identifier().unwrap(), "M");
        assert_eq!(info.attr("modelName"), "M&N");
        assert_eq!(info.variables.len(), 3);
        assert_eq!(info.variables[1].kind, "Enumeration");
        assert_eq!(info.variables[2].unit.as_deref(), Some("m"));
        assert_eq!(info.variables[2].variability, "continuous");
        assert_eq!(info.enums[0].items.len(), 2);
        assert_eq!(start_text(&info, &info.variables[1]), "2 (b)");
    }

    #[test]
    fn renders_escaped_html_with_every_variable() {
        let html = render(&parse(XML).unwrap());
        assert!(html.contains("<h1>M&amp;N</h1>"));
        assert!(html.contains("a &lt; b"));
        for name in ["time", "mode", "x"] {
            assert!(
                html.contains(&format!("<code>{name}</code>")),
                "{name} missing"
            );
        }
        assert!(html.contains("from fmpy import simulate_fmu"));
    }

    #[test]
    fn differing_model_identifiers_are_an_error() {
        let xml = XML.replace(
            "<CoSimulation modelIdentifier=\"M\"/>",
            "<CoSimulation modelIdentifier=\"X\"/>",
        );
        assert!(parse(&xml).unwrap().model_identifier().is_err());
    }
}
