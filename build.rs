//! Reads `modelDescription.xml.in`, checks it, and generates into OUT_DIR:
//! `variables.rs` (the variable table used for dispatch and start values) and the final
//! `modelDescription.xml` (GUID and ModelStructure filled in).

use quick_xml::Reader;
use quick_xml::events::{BytesStart, Event};
use std::collections::{BTreeSet, HashMap, HashSet};
use std::fmt::Write as _;
use std::path::PathBuf;

struct Var {
    name: String,
    vr: u32,
    causality: String,
    variability: String,
    initial: Option<String>,
    description: String,
    kind: String,
    start: Option<String>,
    unit: Option<String>,
    /// 1-based index of the state this variable is the derivative of (resolved from a name).
    derivative: Option<usize>,
    /// The `derivative` attribute as written: a variable name (or a 1-based index).
    derivative_of: Option<String>,
    /// ModelStructure dependencies as variable names (`dependencies` attribute of the .in).
    dependencies: Option<Vec<String>>,
    /// One `dependenciesKind` per dependency (a single kind in the .in applies to all).
    dependencies_kind: Vec<String>,
    /// Declared `min` and `max` (Reals), for the model's range checks.
    min: Option<String>,
    max: Option<String>,
}

/// Removes every ` name="…"` attribute (with the white space before it) from `xml`: the .in
/// carries the ModelStructure dependencies on each variable, the final file in ModelStructure.
fn strip_attribute(xml: &str, name: &str) -> String {
    let key = format!("{name}=\"");
    let mut out = String::with_capacity(xml.len());
    let mut rest = xml;
    while let Some(at) = rest.find(&key) {
        let before = &rest[..at];
        // Only a whole attribute name: preceded by white space.
        if !before.ends_with(char::is_whitespace) {
            out.push_str(&rest[..at + key.len()]);
            rest = &rest[at + key.len()..];
            continue;
        }
        out.push_str(before.trim_end());
        let value_end = rest[at + key.len()..]
            .find('"')
            .expect("unterminated attribute");
        rest = &rest[at + key.len() + value_end + 1..];
    }
    out.push_str(rest);
    out
}

/// Replaces each `derivative="name"` by the 1-based index of that variable, as FMI requires.
fn resolve_derivative_names(xml: &str, index_of: &HashMap<String, usize>) -> String {
    let key = "derivative=\"";
    let mut out = String::with_capacity(xml.len());
    let mut rest = xml;
    while let Some(at) = rest.find(key) {
        out.push_str(&rest[..at + key.len()]);
        rest = &rest[at + key.len()..];
        let end = rest.find('"').expect("unterminated derivative attribute");
        let value = &rest[..end];
        match index_of.get(value) {
            Some(i) => write!(out, "{}", i + 1).unwrap(),
            None => out.push_str(value),
        }
        rest = &rest[end..];
    }
    out.push_str(rest);
    out
}

fn attrs(e: &BytesStart) -> HashMap<String, String> {
    e.attributes()
        .map(|a| {
            let a = a.expect("malformed attribute in modelDescription.xml.in");
            let key = String::from_utf8(a.key.as_ref().to_vec()).unwrap();
            let value = a.unescape_value().expect("bad escape").into_owned();
            (key, value)
        })
        .collect()
}

fn fnv1a(seed: u64, data: &[u8]) -> u64 {
    data.iter().fold(seed, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

fn const_name(name: &str) -> String {
    let mut out = String::new();
    for c in name.chars() {
        if c.is_ascii_alphanumeric() {
            out.push(c.to_ascii_uppercase());
        } else if !out.ends_with('_') && !out.is_empty() {
            out.push('_');
        }
    }
    out.trim_end_matches('_').to_string()
}

/// The FMI kinds of dependency of an output or derivative on an input or state.
const DEPENDENCY_KINDS: [&str; 5] = ["dependent", "constant", "fixed", "tunable", "discrete"];

/// The dependencies of output or derivative `i` as (0-based variable index, kind), sorted by
/// index: those the .in declares, or, for a state exposed as an output, the state itself.
/// Every dependency must be an input, a continuous state or the independent variable.
fn dependencies_of(
    vars: &[Var],
    index_of: &HashMap<String, usize>,
    states: &BTreeSet<usize>,
    i: usize,
) -> Vec<(usize, String)> {
    let v = &vars[i];
    let Some(names) = &v.dependencies else {
        assert!(
            states.contains(&i),
            "{} is an output or derivative and needs a dependencies attribute",
            v.name
        );
        return vec![(i, "constant".to_string())];
    };
    let kinds = match v.dependencies_kind.len() {
        // FMI's default: no particular structure.
        0 => vec!["dependent".to_string(); names.len()],
        1 => vec![v.dependencies_kind[0].clone(); names.len()],
        n => {
            assert_eq!(
                n,
                names.len(),
                "{}: one dependenciesKind per dependency",
                v.name
            );
            v.dependencies_kind.clone()
        }
    };
    let mut deps: Vec<(usize, String)> = names
        .iter()
        .zip(kinds)
        .map(|(name, kind)| {
            let d = *index_of
                .get(name)
                .unwrap_or_else(|| panic!("{}: dependency {name} is no variable", v.name));
            let w = &vars[d];
            assert!(
                matches!(w.causality.as_str(), "input" | "independent") || states.contains(&d),
                "{}: dependency {name} is not an input, a state or the independent variable",
                v.name
            );
            assert!(
                DEPENDENCY_KINDS.contains(&kind.as_str()),
                "{}: kind {kind}",
                v.name
            );
            (d, kind)
        })
        .collect();
    deps.sort();
    assert!(
        deps.windows(2).all(|w| w[0].0 != w[1].0),
        "{}: a dependency is listed twice",
        v.name
    );
    deps
}

/// What the parser reads from modelDescription.xml.in.
struct Parsed {
    /// Every ScalarVariable, in file order, `derivative` resolved to a 1-based index.
    vars: Vec<Var>,
    /// The units of UnitDefinitions.
    units: HashSet<String>,
    /// The attributes of `<ModelExchange>` and `<CoSimulation>`, by tag.
    interfaces: HashMap<String, HashMap<String, String>>,
    /// Position in `vars` by variable name.
    index_of: HashMap<String, usize>,
}

/// Reads the variables, units and interface elements of the .in (panics on malformed XML).
fn parse(text: &str) -> Parsed {
    let mut reader = Reader::from_str(text);
    let mut vars: Vec<Var> = Vec::new();
    let mut units: HashSet<String> = HashSet::new();
    let mut interfaces: HashMap<String, HashMap<String, String>> = HashMap::new();
    let mut in_variable = false;
    loop {
        match reader
            .read_event()
            .expect("modelDescription.xml.in is not well-formed XML")
        {
            Event::Start(e) | Event::Empty(e) => {
                let tag = String::from_utf8(e.name().as_ref().to_vec()).unwrap();
                let a = attrs(&e);
                match tag.as_str() {
                    "Unit" => {
                        units.insert(a["name"].clone());
                    }
                    "ModelExchange" | "CoSimulation" => {
                        interfaces.insert(tag.clone(), a.clone());
                    }
                    "ScalarVariable" => {
                        in_variable = true;
                        vars.push(Var {
                            name: a["name"].clone(),
                            vr: a["valueReference"].parse().expect("valueReference"),
                            causality: a.get("causality").cloned().unwrap_or("local".into()),
                            variability: a
                                .get("variability")
                                .cloned()
                                .unwrap_or("continuous".into()),
                            initial: a.get("initial").cloned(),
                            description: a.get("description").cloned().unwrap_or_default(),
                            kind: String::new(),
                            start: None,
                            unit: None,
                            derivative: None,
                            derivative_of: None,
                            min: None,
                            max: None,
                            dependencies: a
                                .get("dependencies")
                                .map(|d| d.split_whitespace().map(String::from).collect()),
                            dependencies_kind: a
                                .get("dependenciesKind")
                                .map(|d| d.split_whitespace().map(String::from).collect())
                                .unwrap_or_default(),
                        });
                    }
                    "Real" | "Integer" | "Enumeration" | "Boolean" | "String" if in_variable => {
                        let v = vars.last_mut().unwrap();
                        v.kind = tag.clone();
                        v.start = a.get("start").cloned();
                        v.unit = a.get("unit").cloned();
                        v.derivative_of = a.get("derivative").cloned();
                        v.min = a.get("min").cloned();
                        v.max = a.get("max").cloned();
                    }
                    _ => {}
                }
            }
            Event::End(e) if e.name().as_ref() == b"ScalarVariable" => in_variable = false,
            Event::Eof => break,
            _ => {}
        }
    }

    // `derivative` names a variable (or gives its 1-based index).
    let index_of: HashMap<String, usize> = vars
        .iter()
        .enumerate()
        .map(|(i, v)| (v.name.clone(), i))
        .collect();
    for v in &mut vars {
        v.derivative = v.derivative_of.as_deref().map(|d| match index_of.get(d) {
            Some(&i) => i + 1,
            None => d
                .parse()
                .unwrap_or_else(|_| panic!("{}: derivative {d} is no variable", v.name)),
        });
    }

    Parsed {
        vars,
        units,
        interfaces,
        index_of,
    }
}

/// Panics, naming the variable, on anything that would make the interface inconsistent.
fn check(parsed: &Parsed) {
    let (vars, units) = (&parsed.vars, &parsed.units);
    // Checks that keep the interface self-consistent.
    let mut names = HashSet::new();
    let mut refs = HashSet::new();
    for v in vars {
        assert!(
            names.insert(v.name.clone()),
            "duplicate variable name {}",
            v.name
        );
        let family = if v.kind == "Enumeration" {
            "Integer"
        } else {
            v.kind.as_str()
        };
        assert!(
            refs.insert((family.to_string(), v.vr)),
            "duplicate value reference {} ({family})",
            v.vr
        );
        assert!(
            !v.kind.is_empty(),
            "variable {} has no type element",
            v.name
        );
        if v.kind == "Real" {
            let unit = v
                .unit
                .as_deref()
                .unwrap_or_else(|| panic!("Real {} has no unit", v.name));
            assert!(
                units.contains(unit),
                "unit {unit} of {} is not in UnitDefinitions",
                v.name
            );
        }
        let needs_start = matches!(v.causality.as_str(), "parameter" | "input")
            || v.initial.as_deref() == Some("exact");
        assert!(
            !needs_start || v.start.is_some(),
            "{} needs a start value",
            v.name
        );
        if let Some(d) = v.derivative {
            assert!(
                d >= 1 && d <= vars.len() && vars[d - 1].kind == "Real",
                "{}: bad derivative index",
                v.name
            );
        }
    }
    // A state or a derivative that is an input or parameter means a mis-numbered index.
    for v in vars.iter().filter(|v| v.derivative.is_some()) {
        let state = &vars[v.derivative.unwrap() - 1];
        for w in [v, state] {
            assert!(
                matches!(w.causality.as_str(), "output" | "local") && w.variability == "continuous",
                "{} is a state or derivative but not a continuous output/local (derivative of {})",
                w.name,
                state.name
            );
        }
    }
    assert_eq!(
        vars.iter().filter(|v| v.causality == "independent").count(),
        1,
        "need exactly one independent variable"
    );
}

/// The GUID: a hash of the .in, so it changes exactly when the interface does.
fn guid_of(text: &str) -> String {
    // GUID: a hash of the interface, so it changes exactly when the interface does.
    let body = text.as_bytes();
    let (h1, h2) = (
        fnv1a(0xcbf2_9ce4_8422_2325, body),
        fnv1a(0x6c62_272e_07bb_0142, body),
    );
    format!(
        "{{{:08x}-{:04x}-{:04x}-{:04x}-{:012x}}}",
        h1 >> 32,
        (h1 >> 16) & 0xffff,
        h1 & 0xffff,
        h2 >> 48,
        h2 & 0xffff_ffff_ffff
    )
}

/// The final modelDescription.xml: GUID, version and ModelStructure filled in.
fn emit_model_description(text: &str, parsed: &Parsed, guid: &str) -> String {
    let (vars, index_of) = (&parsed.vars, &parsed.index_of);
    // ModelStructure (indices are 1-based positions in ModelVariables).
    let index = |i: usize| i + 1;
    let outputs: Vec<usize> = (0..vars.len())
        .filter(|&i| vars[i].causality == "output")
        .collect();
    let derivatives: Vec<usize> = (0..vars.len())
        .filter(|&i| vars[i].derivative.is_some())
        .collect();
    let states: BTreeSet<usize> = derivatives
        .iter()
        .map(|&i| vars[i].derivative.unwrap() - 1)
        .collect();
    let not_exact = |i: usize| {
        matches!(
            vars[i].initial.as_deref(),
            Some("approx") | Some("calculated")
        )
    };
    let mut initial_unknowns: BTreeSet<usize> =
        outputs.iter().copied().filter(|&i| not_exact(i)).collect();
    initial_unknowns
        .extend((0..vars.len()).filter(|&i| vars[i].causality == "calculatedParameter"));
    initial_unknowns.extend(
        states
            .iter()
            .chain(derivatives.iter())
            .copied()
            .filter(|&i| not_exact(i)),
    );
    let dependencies: HashMap<usize, Vec<(usize, String)>> = outputs
        .iter()
        .chain(&derivatives)
        .map(|&i| (i, dependencies_of(vars, index_of, &states, i)))
        .collect();
    let list = |tag: &str, items: &mut dyn Iterator<Item = usize>, with_dependencies: bool| {
        let mut s = format!("    <{tag}>\n");
        for i in items {
            write!(s, "      <Unknown index=\"{}\"", index(i)).unwrap();
            if with_dependencies {
                let deps = &dependencies[&i];
                let join = |f: &dyn Fn(&(usize, String)) -> String| {
                    deps.iter().map(f).collect::<Vec<_>>().join(" ")
                };
                write!(
                    s,
                    " dependencies=\"{}\" dependenciesKind=\"{}\"",
                    join(&|(d, _)| index(*d).to_string()),
                    join(&|(_, k)| k.clone())
                )
                .unwrap();
            }
            s.push_str("/>\n");
        }
        s + &format!("    </{tag}>\n")
    };
    // InitialUnknowns keep the default (depend on every known): exact for Initialization Mode
    // would also have to name the parameters, which no master needs to break a loop.
    let structure = format!(
        "  <ModelStructure>\n{}{}{}  </ModelStructure>",
        list("Outputs", &mut outputs.iter().copied(), true),
        list("Derivatives", &mut derivatives.iter().copied(), true),
        list(
            "InitialUnknowns",
            &mut initial_unknowns.iter().copied(),
            false
        )
    );
    let text = strip_attribute(&strip_attribute(text, "dependenciesKind"), "dependencies");
    let text = resolve_derivative_names(&text, index_of);
    let xml = text
        .replace("@GUID@", guid)
        .replace("@VERSION@", &std::env::var("CARGO_PKG_VERSION").unwrap())
        .replace("@MODEL_STRUCTURE@", &structure);
    // The comment on how this file is made is for the .in only.
    match (xml.find("<!--"), xml.find("-->")) {
        (Some(a), Some(b)) => format!("{}{}", &xml[..a], xml[b + 3..].trim_start()),
        _ => xml,
    }
}

/// The Rust variable table (`variables.rs` in OUT_DIR).
fn emit_table(parsed: &Parsed, guid: &str, xml: &str) -> String {
    let (vars, interfaces) = (&parsed.vars, &parsed.interfaces);
    let derivatives: Vec<usize> = (0..vars.len())
        .filter(|&i| vars[i].derivative.is_some())
        .collect();
    // The Rust table.
    let mut slots = HashMap::<&str, usize>::new();
    let mut rs = String::new();
    writeln!(
        rs,
        "/// GUID of this interface (hash of modelDescription.xml.in)."
    )
    .unwrap();
    writeln!(rs, "pub const GUID: &str = {guid:?};").unwrap();
    // The capability flags as constants, so the binary never scans its own XML at run time.
    for (tag, konst) in [
        ("ModelExchange", "MODEL_EXCHANGE_CAPABILITIES"),
        ("CoSimulation", "CO_SIMULATION_CAPABILITIES"),
    ] {
        let a = interfaces
            .get(tag)
            .unwrap_or_else(|| panic!("no <{tag}> element"));
        let flag = |name: &str| a.get(name).is_some_and(|v| v == "true");
        writeln!(
            rs,
            "/// The capability flags of `<{tag}>`.\npub const {konst}: Capabilities = Capabilities {{ can_get_and_set_fmu_state: {}, can_serialize_fmu_state: {}, provides_directional_derivative: {} }};",
            flag("canGetAndSetFMUstate"),
            flag("canSerializeFMUstate"),
            flag("providesDirectionalDerivative")
        )
        .unwrap();
    }
    writeln!(rs, "/// The final modelDescription.xml.").unwrap();
    writeln!(rs, "pub const MODEL_DESCRIPTION: &str = {xml:?};").unwrap();
    writeln!(rs, "/// Every variable, in modelDescription.xml order.").unwrap();
    writeln!(rs, "pub static VARIABLES: [Variable; {}] = [", vars.len()).unwrap();
    let mut slot_of = Vec::new();
    for v in vars {
        let store = match v.kind.as_str() {
            "Enumeration" | "Integer" => "Integer",
            k => k,
        };
        let slot = slots.entry(store).or_insert(0);
        slot_of.push(*slot);
        let start = match (v.kind.as_str(), &v.start) {
            (_, None) => "Start::None".to_string(),
            ("Real", Some(s)) => {
                format!("Start::Real({:?})", s.parse::<f64>().expect("real start"))
            }
            ("Integer" | "Enumeration", Some(s)) => {
                format!("Start::Integer({})", s.parse::<i32>().expect("int start"))
            }
            ("Boolean", Some(s)) => format!("Start::Boolean({})", s == "true" || s == "1"),
            (_, Some(s)) => format!("Start::String({s:?})"),
        };
        let cap = |s: &str| {
            let mut c = s.chars();
            c.next()
                .map(|f| f.to_uppercase().collect::<String>() + c.as_str())
                .unwrap_or_default()
        };
        // Bounds of Reals only: Integer bounds are checked by the model's own enumerations.
        let bound = |b: &Option<String>| match (v.kind.as_str(), b) {
            ("Real", Some(x)) => format!("Some({:?})", x.parse::<f64>().expect("real bound")),
            _ => "None".to_string(),
        };
        writeln!(
            rs,
            "    Variable {{ name: {:?}, value_reference: {}, kind: Kind::{}, causality: Causality::{}, variability: Variability::{}, initial: Initial::{}, start: {}, min: {}, max: {}, unit: {:?}, description: {:?}, slot: {} }},",
            v.name,
            v.vr,
            v.kind,
            cap(&v.causality),
            cap(&v.variability),
            cap(v.initial.as_deref().unwrap_or("none")),
            start,
            bound(&v.min),
            bound(&v.max),
            v.unit.as_deref().unwrap_or(""),
            v.description,
            *slot
        )
        .unwrap();
        *slot += 1;
    }
    writeln!(rs, "];").unwrap();
    for (store, konst) in [
        ("Real", "N_REALS"),
        ("Integer", "N_INTEGERS"),
        ("Boolean", "N_BOOLEANS"),
        ("String", "N_STRINGS"),
    ] {
        writeln!(rs, "/// Number of slots in the {store} store.").unwrap();
        writeln!(
            rs,
            "pub const {konst}: usize = {};",
            slots.get(store).copied().unwrap_or(0)
        )
        .unwrap();
    }
    writeln!(
        rs,
        "/// Number of continuous states (one per `<Derivatives>` entry)."
    )
    .unwrap();
    writeln!(rs, "pub const N_STATES: usize = {};", derivatives.len()).unwrap();
    writeln!(
        rs,
        "/// (state, derivative) positions in VARIABLES, in continuous-state vector order."
    )
    .unwrap();
    write!(
        rs,
        "pub const STATE_DERIVATIVES: [(usize, usize); N_STATES] = ["
    )
    .unwrap();
    for &d in &derivatives {
        write!(rs, "({}, {d}), ", vars[d].derivative.unwrap() - 1).unwrap();
    }
    writeln!(rs, "];").unwrap();
    writeln!(
        rs,
        "/// Value references by variable name.\n#[allow(dead_code)]\npub mod vr {{"
    )
    .unwrap();
    for v in vars {
        writeln!(
            rs,
            "    /// `{}`\n    pub const {}: u32 = {};",
            v.name,
            const_name(&v.name),
            v.vr
        )
        .unwrap();
    }
    writeln!(rs, "}}\n/// Store slots by variable name (index into the store of the variable's kind).\n#[allow(dead_code)]\npub mod slot {{").unwrap();
    for (v, s) in vars.iter().zip(&slot_of) {
        writeln!(
            rs,
            "    /// `{}`\n    pub const {}: usize = {};",
            v.name,
            const_name(&v.name),
            s
        )
        .unwrap();
    }
    writeln!(rs, "}}").unwrap();

    rs
}

fn main() {
    let src = "modelDescription.xml.in";
    println!("cargo:rerun-if-changed={src}");
    println!("cargo:rerun-if-changed=build.rs");
    let text = std::fs::read_to_string(src).expect("cannot read modelDescription.xml.in");
    let parsed = parse(&text);
    check(&parsed);
    let guid = guid_of(&text);
    let xml = emit_model_description(&text, &parsed, &guid);
    let rs = emit_table(&parsed, &guid, &xml);
    let out = PathBuf::from(std::env::var("OUT_DIR").unwrap());
    std::fs::write(out.join("variables.rs"), rs).unwrap();
    std::fs::write(out.join("modelDescription.xml"), xml).unwrap();
}
