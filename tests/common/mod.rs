//! Host-side scaffolding shared by the integration tests that drive the exported `fmi2*`
//! functions through the C ABI: a recording logger, instantiation, resource URIs and access
//! to Real variables by name. Each test crate compiles this module on its own and uses only
//! part of it.
#![allow(dead_code)]

use fmi_sys::fmi2::{
    fmi2CallbackFunctions, fmi2CallbackLogger, fmi2Component, fmi2ComponentEnvironment, fmi2Status,
    fmi2Status_fmi2OK as OK, fmi2Type, fmi2Type_fmi2CoSimulation as CS,
};
use halfcar_fmu::fmi2::exports::{
    fmi2EnterInitializationMode, fmi2ExitInitializationMode, fmi2GetReal, fmi2Instantiate,
    fmi2SetReal, fmi2SetupExperiment,
};
use halfcar_fmu::variables::{self, Causality, Kind, VARIABLES, by_name};
use std::ffi::{CStr, CString, c_char};
use std::path::{Path, PathBuf};
use std::ptr::null;
use std::sync::Mutex;

/// One message as the logger received it.
#[derive(Debug, Clone)]
pub struct Record {
    pub instance: String,
    pub status: fmi2Status,
    pub category: String,
    pub message: String,
}

/// What the logger stores; the componentEnvironment points here.
#[derive(Default)]
pub struct Sink(Mutex<Vec<Record>>);

impl Sink {
    pub fn records(&self) -> Vec<Record> {
        self.0.lock().unwrap().clone()
    }

    pub fn len(&self) -> usize {
        self.0.lock().unwrap().len()
    }

    /// The last record; clones only that one, as tests call it once per refused call.
    pub fn last(&self) -> Record {
        self.0
            .lock()
            .unwrap()
            .last()
            .cloned()
            .expect("a log record")
    }

    /// The records logged from index `start` on.
    pub fn since(&self, start: usize) -> Vec<Record> {
        self.records().split_off(start)
    }

    pub fn env(&self) -> fmi2ComponentEnvironment {
        self as *const Sink as *mut _
    }
}

/// The host's logger. The FMU calls it as the C variadic function that FMI declares, always
/// with the format "%s" and exactly one string argument. Stable Rust cannot define a variadic
/// function, but on x86_64 System V (and AArch64) a variadic call whose arguments are all
/// integers or pointers passes them exactly as this six-pointer-parameter function receives
/// them, so this non-variadic definition reads the message correctly for that call shape.
/// The same holds on Windows x64, whose variadic calls use the ordinary convention (four
/// registers, then the stack) for integer and pointer arguments.
unsafe extern "C" fn record(
    env: fmi2ComponentEnvironment,
    instance: *const c_char,
    status: fmi2Status,
    category: *const c_char,
    format: *const c_char,
    message: *const c_char,
) {
    // SAFETY: the FMU passes valid C strings; env is the test's Sink.
    unsafe {
        let text = |p: *const c_char| CStr::from_ptr(p).to_string_lossy().into_owned();
        assert_eq!(
            text(format),
            "%s",
            "the FMU must not pass its text as a format"
        );
        (*(env as *const Sink)).0.lock().unwrap().push(Record {
            instance: text(instance),
            status,
            category: text(category),
            message: text(message),
        });
    }
}

type Fixed = unsafe extern "C" fn(
    fmi2ComponentEnvironment,
    *const c_char,
    fmi2Status,
    *const c_char,
    *const c_char,
    *const c_char,
);

pub fn logger() -> fmi2CallbackLogger {
    type Variadic = unsafe extern "C" fn(
        fmi2ComponentEnvironment,
        *const c_char,
        fmi2Status,
        *const c_char,
        *const c_char,
        ...
    );
    // SAFETY: see `record`: for the FMU's one call shape the two signatures agree.
    Some(unsafe { std::mem::transmute::<Fixed, Variadic>(record as Fixed) })
}

/// Callbacks that log into `sink` and leave memory management to the FMU.
pub fn callbacks(sink: &Sink) -> fmi2CallbackFunctions {
    fmi2CallbackFunctions {
        logger: logger(),
        allocateMemory: None,
        freeMemory: None,
        stepFinished: None,
        componentEnvironment: sink.env(),
    }
}

/// A path as a URI path: forward slashes, and on Windows a leading `/` before the drive
/// (`C:\\x` becomes `/C:/x`, as in `file:///C:/x`).
pub fn uri_path(path: &Path) -> String {
    let text = path.to_str().unwrap();
    if cfg!(windows) {
        format!("/{}", text.replace('\\', "/"))
    } else {
        text.to_string()
    }
}

/// `file://` URI of a folder, percent-escaping everything but unreserved characters, `/` and
/// (for a Windows drive letter) `:`.
pub fn file_uri(path: &Path) -> String {
    let mut uri = String::from("file://");
    for b in uri_path(path).bytes() {
        if b.is_ascii_alphanumeric() || b"/-._~".contains(&b) || (cfg!(windows) && b == b':') {
            uri.push(b as char);
        } else {
            uri.push_str(&format!("%{b:02X}"));
        }
    }
    uri
}

/// The repository's resources folder, absolute on this system. Built on Linux for Windows,
/// the manifest path has no drive; the Windows runtime (Wine: `Z:`) supplies it.
pub fn resources_dir() -> PathBuf {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("resources");
    std::path::absolute(&dir).unwrap_or(dir)
}

/// The resource folder's `file://` URI, as fmi2Instantiate takes it.
pub fn resources() -> CString {
    CString::new(file_uri(&resources_dir())).unwrap()
}

pub fn guid() -> CString {
    CString::new(variables::GUID).unwrap()
}

/// Instantiates with a callback struct that is gone when this returns: the FMU must have
/// copied what it keeps.
pub fn instantiate_logging(
    sink: &Sink,
    name: &CStr,
    kind: fmi2Type,
    location: Option<&CStr>,
    logging_on: bool,
) -> fmi2Component {
    let functions = Box::new(callbacks(sink));
    let g = guid();
    let location = location.map_or(null(), CStr::as_ptr);
    // SAFETY: valid strings and callbacks for the duration of the call.
    let c = unsafe {
        fmi2Instantiate(
            name.as_ptr(),
            kind,
            g.as_ptr(),
            location,
            &*functions,
            0,
            i32::from(logging_on),
        )
    };
    drop(functions);
    c
}

/// As `instantiate_logging`, with debug logging off.
pub fn instantiate(
    sink: &Sink,
    name: &CStr,
    kind: fmi2Type,
    location: Option<&CStr>,
) -> fmi2Component {
    instantiate_logging(sink, name, kind, location, false)
}

/// A CS instance "cs" on the resource folder, initialised at t = 0 with `stop` as stop time.
pub fn initialised_cs(sink: &Sink, stop: Option<f64>) -> fmi2Component {
    let c = instantiate(sink, c"cs", CS, Some(&resources()));
    assert!(!c.is_null(), "{:?}", sink.records());
    // SAFETY: a live instance.
    unsafe {
        assert_eq!(
            fmi2SetupExperiment(c, 0, 0.0, 0.0, stop.is_some() as i32, stop.unwrap_or(0.0)),
            OK
        );
        assert_eq!(fmi2EnterInitializationMode(c), OK);
        assert_eq!(fmi2ExitInitializationMode(c), OK, "{:?}", sink.records());
    }
    c
}

pub fn vr(name: &str) -> u32 {
    by_name(name)
        .unwrap_or_else(|| panic!("{name}"))
        .value_reference
}

/// The Real variable `name`; the read must succeed.
pub fn get(c: fmi2Component, name: &str) -> f64 {
    let mut out = f64::NAN;
    // SAFETY: one vr, one value.
    assert_eq!(
        unsafe { fmi2GetReal(c, &vr(name), 1, &mut out) },
        OK,
        "{name}"
    );
    out
}

pub fn set(c: fmi2Component, name: &str, value: f64) -> fmi2Status {
    // SAFETY: one vr, one value.
    unsafe { fmi2SetReal(c, &vr(name), 1, &value) }
}

/// Value references of every Real output, in table order.
pub fn real_outputs() -> Vec<u32> {
    VARIABLES
        .iter()
        .filter(|v| v.kind == Kind::Real && v.causality == Causality::Output)
        .map(|v| v.value_reference)
        .collect()
}

/// A component pointer moved to another thread: FMI allows it as long as calls do not overlap.
pub struct Moved(pub fmi2Component);
// SAFETY: only the receiving thread uses the instance.
unsafe impl Send for Moved {}
