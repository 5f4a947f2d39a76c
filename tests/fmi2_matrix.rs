//! Misuse matrices for the exported `fmi2*` functions, driven through the C ABI as a host
//! would: every function in every reachable state of both interfaces against the FMI 2.0
//! tables (spec §3.2.3 and §4.2.4, written out here independently of `state_machine.rs`),
//! argument checks, road tables, resource locations, many instances on many threads and, with
//! the `panic-probe` feature, the panic barrier.
//!
//! Cases that could crash run one per child process: the test binary re-executes itself with
//! the case named in `HALFCAR_MATRIX_CASE`, so one crash cannot hide another. A child counts as
//! passed only if it exits 0 and prints its end marker.

mod common;

use common::{
    Moved, Record, Sink, callbacks, file_uri, get, guid, instantiate_logging, resources,
    resources_dir, set, uri_path, vr,
};
use fmi_sys::fmi2::{
    fmi2CallbackFunctions, fmi2Component, fmi2EventInfo, fmi2FMUstate, fmi2Status,
    fmi2Status_fmi2Discard as DISCARD, fmi2Status_fmi2Error as ERROR,
    fmi2Status_fmi2Fatal as FATAL, fmi2Status_fmi2OK as OK, fmi2Status_fmi2Warning as WARNING,
    fmi2StatusKind_fmi2DoStepStatus as DO_STEP_STATUS,
    fmi2StatusKind_fmi2LastSuccessfulTime as LAST_SUCCESSFUL_TIME,
    fmi2StatusKind_fmi2PendingStatus as PENDING_STATUS,
    fmi2StatusKind_fmi2Terminated as TERMINATED, fmi2String, fmi2Type,
    fmi2Type_fmi2CoSimulation as CS, fmi2Type_fmi2ModelExchange as ME,
};
use halfcar_fmu::fmi2::exports::*;
use halfcar_fmu::model::{HalfCarModel, Model};
use halfcar_fmu::variables;
use std::ffi::{CStr, CString, c_char};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::ptr::{null, null_mut};
use std::sync::Mutex;
use std::time::{Duration, Instant};

// ---------------------------------------------------------------------------- host side

/// An instance "matrix" (NULL if refused); the callbacks are gone when this returns.
fn instantiate_at(
    sink: &Sink,
    kind: fmi2Type,
    location: Option<&CStr>,
    logging_on: bool,
) -> fmi2Component {
    instantiate_logging(sink, c"matrix", kind, location, logging_on)
}

fn instantiate(sink: &Sink, kind: fmi2Type) -> fmi2Component {
    let c = instantiate_at(sink, kind, Some(&resources()), false);
    assert!(!c.is_null(), "fmi2Instantiate failed: {:?}", sink.records());
    c
}

fn set_string(c: fmi2Component, name: &str, value: &CStr) -> fmi2Status {
    // SAFETY: one vr, one value.
    unsafe { fmi2SetString(c, &vr(name), 1, &value.as_ptr()) }
}

/// Whether the modelDescription.xml element of `kind` declares `attribute="true"`.
fn capability(kind: fmi2Type, attribute: &str) -> bool {
    let xml = variables::MODEL_DESCRIPTION;
    let tag = if kind == ME {
        "<ModelExchange"
    } else {
        "<CoSimulation"
    };
    let start = xml
        .find(tag)
        .unwrap_or_else(|| panic!("no {tag} in the XML"));
    let element = &xml[start..start + xml[start..].find('>').unwrap()];
    element.contains(&format!("{attribute}=\"true\""))
}

fn n_states() -> usize {
    variables::N_STATES
}

fn n_indicators() -> usize {
    HalfCarModel::N_EVENT_INDICATORS
}

/// The last Error (or Fatal) record logged since `start`, if any.
fn error_since(sink: &Sink, start: usize) -> Option<Record> {
    sink.since(start)
        .into_iter()
        .rev()
        .find(|r| r.status == ERROR || r.status == FATAL)
}

/// Asserts that the call returned fmi2Error and logged an error naming `function` and every
/// one of `words`.
fn assert_refused(sink: &Sink, start: usize, status: fmi2Status, function: &str, words: &[&str]) {
    assert_eq!(
        status,
        ERROR,
        "{function} should fail: {:?}",
        sink.since(start)
    );
    let r = error_since(sink, start)
        .unwrap_or_else(|| panic!("{function} failed without an error log line"));
    assert!(
        r.message.contains(function),
        "log line does not name {function}: {r:?}"
    );
    for w in words {
        assert!(r.message.contains(w), "log line lacks {w:?}: {r:?}");
    }
}

/// Makes the call and asserts that it was refused as `assert_refused` says, judged on the log
/// lines from the call on.
fn refuses(sink: &Sink, function: &str, words: &[&str], call: impl FnOnce() -> fmi2Status) {
    let start = sink.len();
    let status = call();
    assert_refused(sink, start, status, function, words);
}

// ---------------------------------------------------------------------------- isolation

const CASE_VAR: &str = "HALFCAR_MATRIX_CASE";
const DONE: &str = "HALFCAR-MATRIX-CASE-DONE";

/// The child process: runs the one case named in HALFCAR_MATRIX_CASE (or, run by hand without
/// it, a representative case so that the test still tests something).
#[test]
#[ignore = "run by the matrix tests in a child process, one case each"]
fn isolated_case() {
    let case =
        std::env::var(CASE_VAR).unwrap_or_else(|_| "state:CS:StepComplete:fmi2DoStep".into());
    run_case(&case);
    println!("{DONE} {case}");
}

fn run_case(case: &str) {
    let mut parts = case.splitn(2, ':');
    let (group, rest) = (parts.next().unwrap(), parts.next().unwrap_or(""));
    let table: &[(&str, fn())] = match group {
        "state" => return state_case(rest),
        "null" => return null_instance_case(rest),
        "args" => ARGUMENT_CASES,
        "road" => ROAD_CASES,
        "resource" => RESOURCE_CASES,
        other => panic!("unknown case group {other}"),
    };
    let (_, f) = table
        .iter()
        .find(|(name, _)| *name == rest)
        .unwrap_or_else(|| panic!("unknown case {case}"));
    f();
}

/// What became of the isolated cases.
struct Summary {
    tried: usize,
    failed: Vec<String>,
    crashed: usize,
}

/// How long one case may take before its child counts as hung (10^6-row table included).
const CASE_TIMEOUT: Duration = Duration::from_secs(300);

/// Runs one case in a child process; a child that outlives CASE_TIMEOUT is killed.
fn run_child(exe: &Path, case: &str) -> Output {
    let mut child = spawn_child(exe, case);
    let mut stdout = child.stdout.take().unwrap();
    let mut stderr = child.stderr.take().unwrap();
    let read_out = std::thread::spawn(move || {
        let mut v = Vec::new();
        let _ = stdout.read_to_end(&mut v);
        v
    });
    let read_err = std::thread::spawn(move || {
        let mut v = Vec::new();
        let _ = stderr.read_to_end(&mut v);
        v
    });
    let deadline = Instant::now() + CASE_TIMEOUT;
    let status = loop {
        if let Some(status) = child.try_wait().expect("wait for the child") {
            break status;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            break child.wait().expect("wait for the killed child");
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    Output {
        status,
        stdout: read_out.join().unwrap(),
        stderr: read_err.join().unwrap(),
    }
}

/// How often a refused process creation is retried before the case counts as failed.
const SPAWN_ATTEMPTS: u32 = 5;

/// Starts the child for one case; Wine sometimes refuses a CreateProcess under load
/// ("Internal error", 1359), which says nothing about the FMU, so a refusal is retried.
fn spawn_child(exe: &Path, case: &str) -> std::process::Child {
    let mut attempt = 1;
    loop {
        let spawned = Command::new(exe)
            .args([
                "--ignored",
                "--exact",
                "isolated_case",
                "--nocapture",
                "--test-threads=1",
            ])
            .env(CASE_VAR, case)
            .env("RUST_BACKTRACE", "0")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn();
        match spawned {
            Ok(child) => return child,
            Err(e) if attempt < SPAWN_ATTEMPTS => {
                eprintln!("{case}: spawning the child failed ({e}), attempt {attempt}; retrying");
                std::thread::sleep(Duration::from_millis(500 * u64::from(attempt)));
                attempt += 1;
            }
            Err(e) => panic!("spawn the test binary for {case}: {e} after {attempt} attempts"),
        }
    }
}

/// Runs each case in its own child process, a few at a time.
fn run_isolated(cases: Vec<String>) -> Summary {
    let exe = std::env::current_exe().expect("the test binary");
    let total = cases.len();
    let queue = Mutex::new(cases.into_iter());
    let failed = Mutex::new(Vec::new());
    let crashed = Mutex::new(0usize);
    let workers = std::thread::available_parallelism().map_or(2, |n| n.get()) + 1;
    std::thread::scope(|s| {
        for _ in 0..workers {
            s.spawn(|| {
                loop {
                    let Some(case) = queue.lock().unwrap().next() else {
                        break;
                    };
                    let out = run_child(&exe, &case);
                    let stdout = String::from_utf8_lossy(&out.stdout);
                    let marker = stdout.contains(&format!("{DONE} {case}"));
                    // Figures the cases measured, for the report.
                    for line in stdout.lines() {
                        if let Some(at) = line.find("MATRIX: ") {
                            println!("{case}: {}", &line[at + 8..]);
                        }
                    }
                    // 101 is a failed assertion (a panic in the harness); anything else, a
                    // signal included, is a crash of the process.
                    if !matches!(out.status.code(), Some(0) | Some(101)) {
                        *crashed.lock().unwrap() += 1;
                    }
                    if !(out.status.success() && marker) {
                        let stderr = String::from_utf8_lossy(&out.stderr);
                        let why: String = stdout
                            .lines()
                            .chain(stderr.lines())
                            .filter(|l| {
                                !l.is_empty()
                                    && !l.starts_with("running ")
                                    && !l.starts_with("test ")
                                    && !l.starts_with("note: ")
                                    && !l.starts_with("failures:")
                                    && !l.starts_with("    isolated_case")
                            })
                            .take(8)
                            .collect::<Vec<_>>()
                            .join("\n      ");
                        failed
                            .lock()
                            .unwrap()
                            .push(format!("{case} ({:?}):\n      {why}", out.status));
                    }
                }
            });
        }
    });
    let mut failed = failed.into_inner().unwrap();
    failed.sort();
    Summary {
        tried: total,
        failed,
        crashed: crashed.into_inner().unwrap(),
    }
}

fn assert_all_passed(what: &str, summary: Summary) {
    println!(
        "{what}: {} cases, {} failed, {} crashed",
        summary.tried,
        summary.failed.len(),
        summary.crashed
    );
    assert!(
        summary.failed.is_empty() && summary.crashed == 0,
        "{what}: {} of {} cases failed ({} crashed):\n  {}",
        summary.failed.len(),
        summary.tried,
        summary.crashed,
        summary.failed.join("\n  ")
    );
}

// ---------------------------------------------------------------------------- the spec tables

/// The states an instance can be driven into (the CS states stepInProgress, stepFailed and
/// stepCanceled cannot be reached: fmi2DoStep is synchronous).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum St {
    Instantiated,
    InitializationMode,
    EventMode,
    ContinuousTimeMode,
    StepComplete,
    Terminated,
    Error,
}

const ME_STATES: [St; 6] = [
    St::Instantiated,
    St::InitializationMode,
    St::EventMode,
    St::ContinuousTimeMode,
    St::Terminated,
    St::Error,
];
const CS_STATES: [St; 5] = [
    St::Instantiated,
    St::InitializationMode,
    St::StepComplete,
    St::Terminated,
    St::Error,
];

/// All 44 functions of the FMI 2.0 C API.
const FUNCTIONS: [&str; 44] = [
    "fmi2GetTypesPlatform",
    "fmi2GetVersion",
    "fmi2SetDebugLogging",
    "fmi2Instantiate",
    "fmi2FreeInstance",
    "fmi2SetupExperiment",
    "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode",
    "fmi2Terminate",
    "fmi2Reset",
    "fmi2GetReal",
    "fmi2GetInteger",
    "fmi2GetBoolean",
    "fmi2GetString",
    "fmi2SetReal",
    "fmi2SetInteger",
    "fmi2SetBoolean",
    "fmi2SetString",
    "fmi2GetFMUstate",
    "fmi2SetFMUstate",
    "fmi2FreeFMUstate",
    "fmi2SerializedFMUstateSize",
    "fmi2SerializeFMUstate",
    "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative",
    "fmi2EnterEventMode",
    "fmi2NewDiscreteStates",
    "fmi2EnterContinuousTimeMode",
    "fmi2CompletedIntegratorStep",
    "fmi2SetTime",
    "fmi2SetContinuousStates",
    "fmi2GetDerivatives",
    "fmi2GetEventIndicators",
    "fmi2GetContinuousStates",
    "fmi2GetNominalsOfContinuousStates",
    "fmi2SetRealInputDerivatives",
    "fmi2GetRealOutputDerivatives",
    "fmi2DoStep",
    "fmi2CancelStep",
    "fmi2GetStatus",
    "fmi2GetRealStatus",
    "fmi2GetIntegerStatus",
    "fmi2GetBooleanStatus",
    "fmi2GetStringStatus",
];

/// What the spec says about `function` in `state`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Rule {
    Allowed,
    Forbidden,
    /// The FMI 2.0 (2014) table and the 2.0.1 errata disagree: either answer is accepted, as
    /// long as a refusal is a logged fmi2Error.
    Either,
}

/// The Model Exchange table of spec §3.2.3 (functions of Co-Simulation: never).
fn me_rule(function: &str, state: St) -> Rule {
    use St::*;
    let all = [
        Instantiated,
        InitializationMode,
        EventMode,
        ContinuousTimeMode,
        Terminated,
        Error,
    ];
    let inspect = [
        InitializationMode,
        EventMode,
        ContinuousTimeMode,
        Terminated,
        Error,
    ];
    let allowed: &[St] = match function {
        "fmi2GetTypesPlatform" | "fmi2GetVersion" | "fmi2Instantiate" => &all,
        "fmi2SetDebugLogging" | "fmi2FreeInstance" | "fmi2Reset" => &all,
        "fmi2GetFMUstate" | "fmi2SetFMUstate" | "fmi2FreeFMUstate" => &all,
        "fmi2SerializedFMUstateSize" | "fmi2SerializeFMUstate" | "fmi2DeSerializeFMUstate" => &all,
        "fmi2SetupExperiment" | "fmi2EnterInitializationMode" => &[Instantiated],
        "fmi2ExitInitializationMode" => &[InitializationMode],
        "fmi2Terminate" | "fmi2EnterEventMode" | "fmi2SetTime" => &[EventMode, ContinuousTimeMode],
        "fmi2GetReal" | "fmi2GetInteger" | "fmi2GetBoolean" | "fmi2GetString" => &inspect,
        "fmi2GetDirectionalDerivative" | "fmi2GetEventIndicators" => &inspect,
        "fmi2SetReal" => &[
            Instantiated,
            InitializationMode,
            EventMode,
            ContinuousTimeMode,
        ],
        "fmi2SetInteger" | "fmi2SetBoolean" | "fmi2SetString" => {
            &[Instantiated, InitializationMode, EventMode]
        }
        "fmi2NewDiscreteStates" | "fmi2EnterContinuousTimeMode" => &[EventMode],
        "fmi2CompletedIntegratorStep" | "fmi2SetContinuousStates" => &[ContinuousTimeMode],
        // 2.0 lists these three in Initialization Mode one way, the 2.0.1 errata (ticket
        // #301) the other way round.
        "fmi2GetContinuousStates" | "fmi2GetDerivatives" | "fmi2GetNominalsOfContinuousStates"
            if state == InitializationMode =>
        {
            return Rule::Either;
        }
        "fmi2GetContinuousStates" | "fmi2GetDerivatives" => {
            &[EventMode, ContinuousTimeMode, Terminated, Error]
        }
        "fmi2GetNominalsOfContinuousStates" => &[
            Instantiated,
            EventMode,
            ContinuousTimeMode,
            Terminated,
            Error,
        ],
        _ => &[],
    };
    if allowed.contains(&state) {
        Rule::Allowed
    } else {
        Rule::Forbidden
    }
}

/// The Co-Simulation table of spec §4.2.4 (functions of Model Exchange: never).
fn cs_rule(function: &str, state: St) -> Rule {
    use St::*;
    let all = [
        Instantiated,
        InitializationMode,
        StepComplete,
        Terminated,
        Error,
    ];
    let inspect = [InitializationMode, StepComplete, Terminated, Error];
    let allowed: &[St] = match function {
        "fmi2GetTypesPlatform" | "fmi2GetVersion" | "fmi2Instantiate" => &all,
        "fmi2SetDebugLogging" | "fmi2FreeInstance" | "fmi2Reset" => &all,
        "fmi2GetFMUstate" | "fmi2SetFMUstate" | "fmi2FreeFMUstate" => &all,
        "fmi2SerializedFMUstateSize" | "fmi2SerializeFMUstate" | "fmi2DeSerializeFMUstate" => &all,
        "fmi2SetupExperiment" | "fmi2EnterInitializationMode" => &[Instantiated],
        "fmi2ExitInitializationMode" => &[InitializationMode],
        "fmi2Terminate" | "fmi2DoStep" => &[StepComplete],
        "fmi2GetReal" | "fmi2GetInteger" | "fmi2GetBoolean" | "fmi2GetString" => &inspect,
        "fmi2GetDirectionalDerivative" => &inspect,
        "fmi2SetReal" | "fmi2SetInteger" | "fmi2SetBoolean" | "fmi2SetString" => {
            &[Instantiated, InitializationMode, StepComplete]
        }
        "fmi2SetRealInputDerivatives" => &[Instantiated, InitializationMode, StepComplete],
        "fmi2GetRealOutputDerivatives" => &[StepComplete, Terminated, Error],
        // stepInProgress only, which a synchronous slave never is in.
        "fmi2CancelStep" => &[],
        "fmi2GetStatus" | "fmi2GetRealStatus" | "fmi2GetIntegerStatus" => {
            &[StepComplete, Terminated]
        }
        "fmi2GetBooleanStatus" | "fmi2GetStringStatus" => &[StepComplete, Terminated],
        _ => &[],
    };
    if allowed.contains(&state) {
        Rule::Allowed
    } else {
        Rule::Forbidden
    }
}

fn parse_state(s: &str) -> St {
    [
        St::Instantiated,
        St::InitializationMode,
        St::EventMode,
        St::ContinuousTimeMode,
        St::StepComplete,
        St::Terminated,
        St::Error,
    ]
    .into_iter()
    .find(|st| format!("{st:?}") == s)
    .unwrap_or_else(|| panic!("unknown state {s}"))
}

/// A fresh instance of `kind` driven into `state`, every call on the way checked.
fn drive(sink: &Sink, kind: fmi2Type, state: St) -> fmi2Component {
    let c = instantiate(sink, kind);
    let ok = |what: &str, status: fmi2Status| {
        assert_eq!(
            status,
            OK,
            "{what} on the way to {state:?}: {:?}",
            sink.records()
        );
    };
    if state == St::Instantiated {
        return c;
    }
    if state == St::Error {
        // A road table that does not exist makes initialisation fail: the spec's Error state.
        ok(
            "set road_table",
            set_string(c, "road_table", c"/nonexistent/road.csv"),
        );
    }
    // SAFETY: a live instance.
    unsafe {
        ok(
            "fmi2SetupExperiment",
            fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0),
        );
        ok(
            "fmi2EnterInitializationMode",
            fmi2EnterInitializationMode(c),
        );
        if state == St::InitializationMode {
            return c;
        }
        let exit = fmi2ExitInitializationMode(c);
        if state == St::Error {
            assert_eq!(
                exit, ERROR,
                "initialisation with a missing road table must fail"
            );
            return c;
        }
        ok("fmi2ExitInitializationMode", exit);
        if kind == ME && state == St::ContinuousTimeMode {
            let mut info = fmi2EventInfo::default();
            ok("fmi2NewDiscreteStates", fmi2NewDiscreteStates(c, &mut info));
            ok(
                "fmi2EnterContinuousTimeMode",
                fmi2EnterContinuousTimeMode(c),
            );
        }
        if state == St::Terminated {
            ok("fmi2Terminate", fmi2Terminate(c));
        }
    }
    c
}

/// Calls `function` on `c` with valid arguments. None: the function returns no status (it
/// was checked here). Some((status, capability)): capability names the modelDescription
/// attribute that, when "false", makes the function legitimately unsupported.
///
/// # Safety
/// `c` is a live instance of `kind`.
unsafe fn call(
    function: &str,
    c: fmi2Component,
    kind: fmi2Type,
    state_now: St,
    sink: &Sink,
) -> Option<(fmi2Status, Option<&'static str>)> {
    let n = n_states();
    let (mut x, mut dx) = (vec![0.0; n], vec![0.0; n]);
    let mut z = vec![0.0; n_indicators()];
    let (mut real, mut int, mut boolean) = (0.0, 0, 0);
    let mut string: fmi2String = null();
    let mut status = OK;
    let mut state: fmi2FMUstate = null_mut();
    let fmu_state = Some("canGetAndSetFMUstate");
    let serialize = Some("canSerializeFMUstate");
    let plain = |s: fmi2Status| Some((s, None));
    // SAFETY: the arguments are valid for each call; c is live.
    unsafe {
        match function {
            "fmi2GetTypesPlatform" => {
                assert_eq!(CStr::from_ptr(fmi2GetTypesPlatform()), c"default");
                None
            }
            "fmi2GetVersion" => {
                assert_eq!(CStr::from_ptr(fmi2GetVersion()), c"2.0");
                None
            }
            "fmi2Instantiate" => {
                let other = instantiate(sink, kind);
                fmi2FreeInstance(other);
                None
            }
            "fmi2FreeInstance" => {
                fmi2FreeInstance(c);
                None
            }
            "fmi2SetDebugLogging" => plain(fmi2SetDebugLogging(c, 0, 0, null())),
            "fmi2SetupExperiment" => plain(fmi2SetupExperiment(c, 1, 1e-6, 0.0, 1, 2.0)),
            "fmi2EnterInitializationMode" => plain(fmi2EnterInitializationMode(c)),
            "fmi2ExitInitializationMode" => plain(fmi2ExitInitializationMode(c)),
            "fmi2Terminate" => plain(fmi2Terminate(c)),
            "fmi2Reset" => plain(fmi2Reset(c)),
            "fmi2GetReal" => plain(fmi2GetReal(c, &vr("sprung_mass"), 1, &mut real)),
            "fmi2GetInteger" => plain(fmi2GetInteger(c, &vr("damper_mode"), 1, &mut int)),
            // There are no Boolean variables: an empty request is the valid call.
            "fmi2GetBoolean" => plain(fmi2GetBoolean(c, &0, 0, &mut boolean)),
            "fmi2GetString" => plain(fmi2GetString(c, &vr("road_table"), 1, &mut string)),
            // A continuous input: settable in every state the function is.
            "fmi2SetReal" => plain(fmi2SetReal(c, &vr("vehicle_speed"), 1, &12.0)),
            // A tunable parameter: settable in every state the function is.
            "fmi2SetInteger" => plain(fmi2SetInteger(c, &vr("damper_mode"), 1, &1)),
            "fmi2SetBoolean" => plain(fmi2SetBoolean(c, &0, 0, &0)),
            // road_table is fixed, so only before initialisation ends; else an empty request.
            "fmi2SetString" => {
                let path = CString::new(
                    resources_dir()
                        .join("bump_road.csv")
                        .to_str()
                        .unwrap()
                        .to_owned(),
                )
                .unwrap();
                let n = usize::from(matches!(
                    state_now,
                    St::Instantiated | St::InitializationMode
                ));
                plain(fmi2SetString(c, &vr("road_table"), n, &path.as_ptr()))
            }
            "fmi2GetFMUstate" => {
                let s = fmi2GetFMUstate(c, &mut state);
                fmi2FreeFMUstate(c, &mut state);
                Some((s, fmu_state))
            }
            "fmi2SetFMUstate" => {
                // Set is called even when Get failed (unsupported, or Fatal), with NULL.
                let got = fmi2GetFMUstate(c, &mut state);
                let s = fmi2SetFMUstate(c, state);
                fmi2FreeFMUstate(c, &mut state);
                Some((if got == OK { s } else { got.max(s) }, fmu_state))
            }
            "fmi2FreeFMUstate" => {
                let got = fmi2GetFMUstate(c, &mut state);
                let s = fmi2FreeFMUstate(c, &mut state);
                assert!(
                    state.is_null(),
                    "fmi2FreeFMUstate must set the pointer to NULL"
                );
                Some((if got == OK { s } else { got }, fmu_state))
            }
            "fmi2SerializedFMUstateSize" | "fmi2SerializeFMUstate" | "fmi2DeSerializeFMUstate" => {
                let got = fmi2GetFMUstate(c, &mut state);
                let mut size = 0;
                let s = if got != OK {
                    // Unsupported: still ask, with whatever state there is.
                    match function {
                        "fmi2SerializedFMUstateSize" => {
                            fmi2SerializedFMUstateSize(c, state, &mut size)
                        }
                        "fmi2SerializeFMUstate" => {
                            let mut byte = 0;
                            fmi2SerializeFMUstate(c, state, &mut byte, 1)
                        }
                        _ => fmi2DeSerializeFMUstate(c, [0u8; 1].as_ptr().cast(), 1, &mut state),
                    }
                } else {
                    let mut s = fmi2SerializedFMUstateSize(c, state, &mut size);
                    if s == OK && function != "fmi2SerializedFMUstateSize" {
                        let mut bytes = vec![0 as c_char; size];
                        s = fmi2SerializeFMUstate(c, state, bytes.as_mut_ptr(), size);
                        if s == OK && function == "fmi2DeSerializeFMUstate" {
                            let mut back: fmi2FMUstate = null_mut();
                            s = fmi2DeSerializeFMUstate(c, bytes.as_ptr(), size, &mut back);
                            fmi2FreeFMUstate(c, &mut back);
                        }
                    }
                    s
                };
                fmi2FreeFMUstate(c, &mut state);
                Some((
                    s,
                    if got == OK {
                        serialize
                    } else {
                        fmu_state.or(serialize)
                    },
                ))
            }
            "fmi2GetDirectionalDerivative" => {
                let unknown = vr("body_heave_acceleration");
                let known = vr("pitch_moment");
                let s = fmi2GetDirectionalDerivative(c, &unknown, 1, &known, 1, &1.0, &mut real);
                Some((s, Some("providesDirectionalDerivative")))
            }
            "fmi2EnterEventMode" => plain(fmi2EnterEventMode(c)),
            "fmi2NewDiscreteStates" => {
                let mut info = fmi2EventInfo::default();
                plain(fmi2NewDiscreteStates(c, &mut info))
            }
            "fmi2EnterContinuousTimeMode" => plain(fmi2EnterContinuousTimeMode(c)),
            "fmi2CompletedIntegratorStep" => {
                let (mut enter, mut stop) = (0, 0);
                plain(fmi2CompletedIntegratorStep(c, 1, &mut enter, &mut stop))
            }
            "fmi2SetTime" => plain(fmi2SetTime(c, 1e-3)),
            "fmi2SetContinuousStates" => plain(fmi2SetContinuousStates(c, x.as_ptr(), n)),
            "fmi2GetDerivatives" => plain(fmi2GetDerivatives(c, dx.as_mut_ptr(), n)),
            "fmi2GetEventIndicators" => plain(fmi2GetEventIndicators(c, z.as_mut_ptr(), z.len())),
            "fmi2GetContinuousStates" => plain(fmi2GetContinuousStates(c, x.as_mut_ptr(), n)),
            "fmi2GetNominalsOfContinuousStates" => {
                plain(fmi2GetNominalsOfContinuousStates(c, x.as_mut_ptr(), n))
            }
            "fmi2SetRealInputDerivatives" => plain(fmi2SetRealInputDerivatives(
                c,
                &vr("vehicle_speed"),
                1,
                &1,
                &0.5,
            )),
            "fmi2GetRealOutputDerivatives" => plain(fmi2GetRealOutputDerivatives(
                c,
                &vr("distance_travelled"),
                1,
                &1,
                &mut real,
            )),
            "fmi2DoStep" => plain(fmi2DoStep(c, 0.0, 1e-3, 1)),
            "fmi2CancelStep" => plain(fmi2CancelStep(c)),
            "fmi2GetStatus" => plain(fmi2GetStatus(c, DO_STEP_STATUS, &mut status)),
            "fmi2GetRealStatus" => plain(fmi2GetRealStatus(c, LAST_SUCCESSFUL_TIME, &mut real)),
            // FMI 2.0 defines no Integer status kind; any kind is a valid question.
            "fmi2GetIntegerStatus" => plain(fmi2GetIntegerStatus(c, DO_STEP_STATUS, &mut int)),
            "fmi2GetBooleanStatus" => plain(fmi2GetBooleanStatus(c, TERMINATED, &mut boolean)),
            "fmi2GetStringStatus" => plain(fmi2GetStringStatus(c, PENDING_STATUS, &mut string)),
            other => panic!("no call for {other}"),
        }
    }
}

/// One cell of the matrix: "ME:EventMode:fmi2GetReal".
fn state_case(spec: &str) {
    let parts: Vec<&str> = spec.split(':').collect();
    let [interface, state, function] = parts[..] else {
        panic!("bad state case {spec}");
    };
    let kind = if interface == "ME" { ME } else { CS };
    let state = parse_state(state);
    let rule = if kind == ME {
        me_rule(function, state)
    } else {
        cs_rule(function, state)
    };
    let sink = Sink::default();
    let c = drive(&sink, kind, state);
    let start = sink.len();
    // SAFETY: c is live and of `kind`.
    let result = unsafe { call(function, c, kind, state, &sink) };
    let logged = error_since(&sink, start);
    let names_state = |r: &Record| {
        r.message.contains("called in state") || r.message.contains("is not available in")
    };
    match (result, rule) {
        (None, Rule::Forbidden) => panic!("{function} has no status to refuse with"),
        (None, _) => {}
        (Some((status, flag)), Rule::Allowed | Rule::Either) if status == ERROR => {
            let r = logged.unwrap_or_else(|| panic!("{function} failed without a log line"));
            assert!(
                r.message.contains(function),
                "{r:?} does not name {function}"
            );
            if rule == Rule::Allowed {
                // Allowed by the table: an error is acceptable only for a capability this
                // FMU declares "false", and the log must say so, not blame the state.
                let cap = flag.filter(|a| !capability(kind, a)).unwrap_or_else(|| {
                    panic!("{function} allowed in {state:?} but returned fmi2Error: {r:?}")
                });
                assert!(!names_state(&r), "allowed call blamed on the state: {r:?}");
                assert!(r.message.contains(cap), "{r:?} does not name {cap}");
            }
        }
        (Some((status, _)), Rule::Allowed | Rule::Either) => {
            assert!(
                [OK, WARNING, DISCARD].contains(&status),
                "{function} in {state:?} returned {status}: {:?}",
                sink.since(start)
            );
        }
        (Some((status, _)), Rule::Forbidden) => {
            assert_eq!(
                status,
                ERROR,
                "{function} in {state:?}: {:?}",
                sink.since(start)
            );
            let r = logged.unwrap_or_else(|| panic!("{function} refused without a log line"));
            assert!(
                r.message.contains(function),
                "{r:?} does not name {function}"
            );
        }
    }
    if function != "fmi2FreeInstance" {
        // SAFETY: still live; freed once.
        unsafe { fmi2FreeInstance(c) };
    }
}

#[test]
fn state_machine_matrix_follows_the_spec_tables() {
    let mut cases = Vec::new();
    for (interface, states) in [("ME", &ME_STATES[..]), ("CS", &CS_STATES[..])] {
        for state in states {
            for f in FUNCTIONS {
                cases.push(format!("state:{interface}:{state:?}:{f}"));
            }
        }
    }
    assert_eq!(cases.len(), 44 * 11);
    assert_all_passed("state-machine matrix", run_isolated(cases));
}

#[test]
fn the_tables_here_forbid_and_allow_what_the_spec_says() {
    // Spot checks of the hand-written tables against the spec text, so a typo in them
    // cannot make the matrix vacuous.
    assert_eq!(cs_rule("fmi2DoStep", St::StepComplete), Rule::Allowed);
    assert_eq!(
        cs_rule("fmi2DoStep", St::InitializationMode),
        Rule::Forbidden
    );
    assert_eq!(cs_rule("fmi2SetTime", St::StepComplete), Rule::Forbidden);
    assert_eq!(cs_rule("fmi2CancelStep", St::StepComplete), Rule::Forbidden);
    assert_eq!(me_rule("fmi2DoStep", St::EventMode), Rule::Forbidden);
    assert_eq!(
        me_rule("fmi2SetInteger", St::ContinuousTimeMode),
        Rule::Forbidden
    );
    assert_eq!(
        me_rule("fmi2SetReal", St::ContinuousTimeMode),
        Rule::Allowed
    );
    assert_eq!(me_rule("fmi2GetReal", St::Instantiated), Rule::Forbidden);
    assert_eq!(me_rule("fmi2Reset", St::Error), Rule::Allowed);
    assert_eq!(me_rule("fmi2Terminate", St::Error), Rule::Forbidden);
    let forbidden: usize = FUNCTIONS
        .iter()
        .flat_map(|f| {
            ME_STATES
                .map(|s| me_rule(f, s))
                .into_iter()
                .chain(CS_STATES.map(|s| cs_rule(f, s)))
        })
        .filter(|&r| r == Rule::Forbidden)
        .count();
    assert!(forbidden > 200, "only {forbidden} forbidden cells");
}

// ---------------------------------------------------------------------------- NULL instance

/// Every function that takes an instance, called with NULL: fmi2Error (no logger to tell),
/// and fmi2FreeInstance(NULL) is a no-op.
fn null_instance_case(function: &str) {
    let mut real = 0.0;
    let mut int = 0;
    let mut string: fmi2String = null();
    let mut status = OK;
    let mut state: fmi2FMUstate = null_mut();
    let mut info = fmi2EventInfo::default();
    let mut size = 0;
    let c: fmi2Component = null_mut();
    let v = vr("sprung_mass");
    // SAFETY: NULL instance, otherwise valid arguments.
    let got = unsafe {
        match function {
            "fmi2FreeInstance" => {
                fmi2FreeInstance(c);
                return;
            }
            "fmi2SetDebugLogging" => fmi2SetDebugLogging(c, 1, 0, null()),
            "fmi2SetupExperiment" => fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0),
            "fmi2EnterInitializationMode" => fmi2EnterInitializationMode(c),
            "fmi2ExitInitializationMode" => fmi2ExitInitializationMode(c),
            "fmi2Terminate" => fmi2Terminate(c),
            "fmi2Reset" => fmi2Reset(c),
            "fmi2GetReal" => fmi2GetReal(c, &v, 1, &mut real),
            "fmi2GetInteger" => fmi2GetInteger(c, &v, 1, &mut int),
            "fmi2GetBoolean" => fmi2GetBoolean(c, &v, 1, &mut int),
            "fmi2GetString" => fmi2GetString(c, &v, 1, &mut string),
            "fmi2SetReal" => fmi2SetReal(c, &v, 1, &1.0),
            "fmi2SetInteger" => fmi2SetInteger(c, &v, 1, &1),
            "fmi2SetBoolean" => fmi2SetBoolean(c, &v, 1, &1),
            "fmi2SetString" => fmi2SetString(c, &v, 1, &c"x".as_ptr()),
            "fmi2GetFMUstate" => fmi2GetFMUstate(c, &mut state),
            "fmi2SetFMUstate" => fmi2SetFMUstate(c, state),
            "fmi2FreeFMUstate" => fmi2FreeFMUstate(c, &mut state),
            "fmi2SerializedFMUstateSize" => fmi2SerializedFMUstateSize(c, state, &mut size),
            "fmi2SerializeFMUstate" => fmi2SerializeFMUstate(c, state, &mut 0, 1),
            "fmi2DeSerializeFMUstate" => fmi2DeSerializeFMUstate(c, &0, 1, &mut state),
            "fmi2GetDirectionalDerivative" => {
                fmi2GetDirectionalDerivative(c, &v, 1, &v, 1, &1.0, &mut real)
            }
            "fmi2EnterEventMode" => fmi2EnterEventMode(c),
            "fmi2NewDiscreteStates" => fmi2NewDiscreteStates(c, &mut info),
            "fmi2EnterContinuousTimeMode" => fmi2EnterContinuousTimeMode(c),
            "fmi2CompletedIntegratorStep" => {
                let mut stop = 0;
                fmi2CompletedIntegratorStep(c, 1, &mut int, &mut stop)
            }
            "fmi2SetTime" => fmi2SetTime(c, 0.0),
            "fmi2SetContinuousStates" => fmi2SetContinuousStates(c, &real, 1),
            "fmi2GetDerivatives" => fmi2GetDerivatives(c, &mut real, 1),
            "fmi2GetEventIndicators" => fmi2GetEventIndicators(c, &mut real, 1),
            "fmi2GetContinuousStates" => fmi2GetContinuousStates(c, &mut real, 1),
            "fmi2GetNominalsOfContinuousStates" => {
                fmi2GetNominalsOfContinuousStates(c, &mut real, 1)
            }
            "fmi2SetRealInputDerivatives" => fmi2SetRealInputDerivatives(c, &v, 1, &1, &1.0),
            "fmi2GetRealOutputDerivatives" => fmi2GetRealOutputDerivatives(c, &v, 1, &1, &mut real),
            "fmi2DoStep" => fmi2DoStep(c, 0.0, 1e-3, 1),
            "fmi2CancelStep" => fmi2CancelStep(c),
            "fmi2GetStatus" => fmi2GetStatus(c, DO_STEP_STATUS, &mut status),
            "fmi2GetRealStatus" => fmi2GetRealStatus(c, LAST_SUCCESSFUL_TIME, &mut real),
            "fmi2GetIntegerStatus" => fmi2GetIntegerStatus(c, DO_STEP_STATUS, &mut int),
            "fmi2GetBooleanStatus" => fmi2GetBooleanStatus(c, TERMINATED, &mut int),
            "fmi2GetStringStatus" => fmi2GetStringStatus(c, PENDING_STATUS, &mut string),
            other => panic!("{other} takes no instance"),
        }
    };
    assert_eq!(got, ERROR, "{function}(NULL, ...)");
}

#[test]
fn a_null_instance_is_an_error_for_every_function() {
    let cases: Vec<String> = FUNCTIONS
        .iter()
        .filter(|f| {
            !matches!(
                **f,
                "fmi2GetTypesPlatform" | "fmi2GetVersion" | "fmi2Instantiate"
            )
        })
        .map(|f| format!("null:{f}"))
        .collect();
    assert_eq!(cases.len(), 41);
    assert_all_passed("NULL instance", run_isolated(cases));
}

// ---------------------------------------------------------------------------- arguments

fn initialised(sink: &Sink, kind: fmi2Type) -> fmi2Component {
    drive(
        sink,
        kind,
        if kind == ME {
            St::EventMode
        } else {
            St::StepComplete
        },
    )
}

/// Each argument case: a fresh instance, one kind of misuse, the refusal checked.
const ARGUMENT_CASES: &[(&str, fn())] = &[
    (
        "null_arrays_with_n_above_zero",
        null_arrays_with_n_above_zero,
    ),
    ("unknown_value_references", unknown_value_references),
    ("wrong_types", wrong_types),
    (
        "fixed_parameter_after_initialisation",
        fixed_parameter_after_initialisation,
    ),
    (
        "outputs_and_time_cannot_be_set",
        outputs_and_time_cannot_be_set,
    ),
    (
        "non_finite_parameters_and_inputs",
        non_finite_parameters_and_inputs,
    ),
    ("non_finite_times_and_steps", non_finite_times_and_steps),
    ("non_finite_states", non_finite_states),
    ("road_table_not_utf8", road_table_not_utf8),
    ("null_string_pointer", null_string_pointer),
    ("wrong_vector_lengths", wrong_vector_lengths),
    ("bad_status_kinds_and_orders", bad_status_kinds_and_orders),
    ("instantiate_arguments", instantiate_arguments),
    (
        "fmu_state_pointers_not_handed_out",
        fmu_state_pointers_not_handed_out,
    ),
];

/// A named call that should be refused.
type Probe<'a> = Box<dyn Fn() -> fmi2Status + 'a>;

fn probe<'a>(function: &'a str, call: impl Fn() -> fmi2Status + 'a) -> (&'a str, Probe<'a>) {
    (function, Box::new(call))
}

fn null_arrays_with_n_above_zero() {
    for kind in [ME, CS] {
        let sink = Sink::default();
        let c = initialised(&sink, kind);
        let v = vr("sprung_mass");
        let n = n_states();
        let mut real = 0.0;
        let mut int = 0;
        let mut string: fmi2String = null();
        let mut state: fmi2FMUstate = null_mut();
        let cases: Vec<(&str, Probe)> = vec![
            // SAFETY (all below): NULL where the spec wants an array of nvr > 0 elements.
            probe("fmi2GetReal", || unsafe {
                fmi2GetReal(c, null(), 1, null_mut())
            }),
            probe("fmi2GetReal", || unsafe {
                fmi2GetReal(c, &v, 1, null_mut())
            }),
            probe("fmi2GetInteger", || unsafe {
                fmi2GetInteger(c, null(), 2, null_mut())
            }),
            probe("fmi2GetBoolean", || unsafe {
                fmi2GetBoolean(c, null(), 1, null_mut())
            }),
            probe("fmi2GetString", || unsafe {
                fmi2GetString(c, null(), 1, null_mut())
            }),
            probe("fmi2GetString", move || unsafe {
                fmi2GetString(c, &vr("road_table"), 1, null_mut())
            }),
            probe("fmi2SetReal", || unsafe {
                fmi2SetReal(c, null(), 1, null())
            }),
            probe("fmi2SetReal", || unsafe { fmi2SetReal(c, &v, 1, null()) }),
            probe("fmi2SetInteger", || unsafe {
                fmi2SetInteger(c, null(), 1, null())
            }),
            probe("fmi2SetBoolean", || unsafe {
                fmi2SetBoolean(c, null(), 1, null())
            }),
            probe("fmi2SetString", || unsafe {
                fmi2SetString(c, null(), 1, null())
            }),
            probe("fmi2SetDebugLogging", || unsafe {
                fmi2SetDebugLogging(c, 1, 3, null())
            }),
            probe("fmi2GetDirectionalDerivative", || unsafe {
                fmi2GetDirectionalDerivative(c, null(), 1, null(), 1, null(), null_mut())
            }),
            probe("fmi2GetFMUstate", || unsafe {
                fmi2GetFMUstate(c, null_mut())
            }),
            probe("fmi2SerializedFMUstateSize", move || unsafe {
                fmi2SerializedFMUstateSize(c, state, null_mut())
            }),
            probe("fmi2DeSerializeFMUstate", || unsafe {
                fmi2DeSerializeFMUstate(c, null(), 8, null_mut())
            }),
        ];
        let me_cases: Vec<(&str, Probe)> = vec![
            probe("fmi2NewDiscreteStates", || unsafe {
                fmi2NewDiscreteStates(c, null_mut())
            }),
            probe("fmi2GetDerivatives", move || unsafe {
                fmi2GetDerivatives(c, null_mut(), n)
            }),
            probe("fmi2GetContinuousStates", move || unsafe {
                fmi2GetContinuousStates(c, null_mut(), n)
            }),
            probe("fmi2GetNominalsOfContinuousStates", move || unsafe {
                fmi2GetNominalsOfContinuousStates(c, null_mut(), n)
            }),
            probe("fmi2GetEventIndicators", || unsafe {
                fmi2GetEventIndicators(c, null_mut(), n_indicators())
            }),
        ];
        let cs_cases: Vec<(&str, Probe)> = vec![
            probe("fmi2GetRealStatus", || unsafe {
                fmi2GetRealStatus(c, LAST_SUCCESSFUL_TIME, null_mut())
            }),
            probe("fmi2GetBooleanStatus", || unsafe {
                fmi2GetBooleanStatus(c, TERMINATED, null_mut())
            }),
            probe("fmi2SetRealInputDerivatives", || unsafe {
                fmi2SetRealInputDerivatives(c, null(), 1, null(), null())
            }),
            probe("fmi2SetRealInputDerivatives", move || unsafe {
                fmi2SetRealInputDerivatives(c, &vr("vehicle_speed"), 1, null(), &1.0)
            }),
            probe("fmi2GetRealOutputDerivatives", || unsafe {
                fmi2GetRealOutputDerivatives(c, null(), 1, null(), null_mut())
            }),
            probe("fmi2GetStatus", || unsafe {
                fmi2GetStatus(c, DO_STEP_STATUS, null_mut())
            }),
        ];
        let extra = if kind == ME { me_cases } else { cs_cases };
        for (function, f) in cases.iter().chain(&extra) {
            refuses(&sink, function, &["NULL"], f);
        }
        // An empty request with NULL arrays is valid (nvr = 0), and the instance still works.
        // SAFETY: nvr = 0.
        unsafe {
            assert_eq!(fmi2GetReal(c, null(), 0, null_mut()), OK);
            assert_eq!(fmi2GetReal(c, &v, 1, &mut real), OK);
            assert_eq!(fmi2GetInteger(c, &vr("damper_mode"), 1, &mut int), OK);
            assert_eq!(fmi2GetString(c, &vr("road_table"), 1, &mut string), OK);
            fmi2FreeFMUstate(c, &mut state);
            fmi2FreeInstance(c);
        }
    }
}

fn unknown_value_references() {
    for kind in [ME, CS] {
        let sink = Sink::default();
        let c = initialised(&sink, kind);
        let mut real = [0.0; 2];
        let mut int = 0;
        let mut string: fmi2String = null();
        for bad in [12345, u32::MAX, 99] {
            // SAFETY: valid arrays of 1 or 2 elements.
            refuses(&sink, "fmi2GetReal", &[&bad.to_string()], || unsafe {
                fmi2GetReal(c, &bad, 1, real.as_mut_ptr())
            });
            // SAFETY: as above.
            refuses(&sink, "fmi2SetReal", &[&bad.to_string()], || unsafe {
                fmi2SetReal(c, &bad, 1, &1.0)
            });
            // A good reference followed by a bad one still fails as a whole.
            let both = [vr("sprung_mass"), bad];
            // SAFETY: as above.
            refuses(&sink, "fmi2GetReal", &[&bad.to_string()], || unsafe {
                fmi2GetReal(c, both.as_ptr(), 2, real.as_mut_ptr())
            });
            // SAFETY: as above.
            refuses(&sink, "fmi2GetInteger", &[&bad.to_string()], || unsafe {
                fmi2GetInteger(c, &bad, 1, &mut int)
            });
            // SAFETY: as above.
            refuses(&sink, "fmi2GetString", &[&bad.to_string()], || unsafe {
                fmi2GetString(c, &bad, 1, &mut string)
            });
            // SAFETY: as above.
            refuses(&sink, "fmi2SetString", &[&bad.to_string()], || unsafe {
                fmi2SetString(c, &bad, 1, &c"x".as_ptr())
            });
            // SAFETY: as above.
            refuses(&sink, "fmi2GetBoolean", &[&bad.to_string()], || unsafe {
                fmi2GetBoolean(c, &bad, 1, &mut int)
            });
            if kind == CS {
                // SAFETY: as above.
                refuses(&sink, "fmi2SetRealInputDerivatives", &[], || unsafe {
                    fmi2SetRealInputDerivatives(c, &bad, 1, &1, &1.0)
                });
                // SAFETY: as above.
                refuses(&sink, "fmi2GetRealOutputDerivatives", &[], || unsafe {
                    fmi2GetRealOutputDerivatives(c, &bad, 1, &1, &mut real[0])
                });
            }
        }
        // The refusals changed nothing: the instance steps on.
        // SAFETY: live instance.
        unsafe {
            if kind == CS {
                assert_eq!(fmi2DoStep(c, 0.0, 1e-3, 1), OK);
            } else {
                let mut info = fmi2EventInfo::default();
                assert_eq!(fmi2NewDiscreteStates(c, &mut info), OK);
            }
            fmi2FreeInstance(c);
        }
    }
}

fn wrong_types() {
    for kind in [ME, CS] {
        let sink = Sink::default();
        let c = initialised(&sink, kind);
        let mut real = 0.0;
        let mut int = 0;
        let mut string: fmi2String = null();
        let mode = vr("damper_mode");
        let mass = vr("sprung_mass");
        let road = vr("road_table");
        // SAFETY (all): one-element arrays.
        let cases: [(&str, fmi2Status, &str); 7] = unsafe {
            [
                (
                    "fmi2GetReal",
                    fmi2GetReal(c, &mode, 1, &mut real),
                    "damper_mode",
                ),
                ("fmi2SetReal", fmi2SetReal(c, &mode, 1, &1.0), "damper_mode"),
                (
                    "fmi2SetInteger",
                    fmi2SetInteger(c, &mass, 1, &1),
                    "sprung_mass",
                ),
                (
                    "fmi2GetInteger",
                    fmi2GetInteger(c, &road, 1, &mut int),
                    "road_table",
                ),
                (
                    "fmi2GetString",
                    fmi2GetString(c, &mass, 1, &mut string),
                    "sprung_mass",
                ),
                (
                    "fmi2SetBoolean",
                    fmi2SetBoolean(c, &mode, 1, &1),
                    "damper_mode",
                ),
                (
                    "fmi2SetString",
                    fmi2SetString(c, &mass, 1, &c"1".as_ptr()),
                    "sprung_mass",
                ),
            ]
        };
        let records = sink.records();
        // Each call logged one error that names the function and what the reference really is.
        let errors: Vec<&Record> = records.iter().filter(|r| r.status == ERROR).collect();
        assert_eq!(errors.len(), cases.len(), "{records:?}");
        for ((function, status, other), r) in cases.iter().zip(errors) {
            assert_eq!(*status, ERROR, "{function}");
            assert!(
                r.message.contains(function) && r.message.contains(other),
                "{r:?}"
            );
        }
        // Out-of-range enumeration value.
        // SAFETY: one-element arrays.
        refuses(&sink, "fmi2SetInteger", &["damper_mode"], || unsafe {
            fmi2SetInteger(c, &mode, 1, &7)
        });
        assert_eq!(
            {
                // SAFETY: one-element arrays.
                unsafe { fmi2GetInteger(c, &mode, 1, &mut int) };
                int
            },
            3,
            "a refused value must not stick"
        );
        // SAFETY: freed once.
        unsafe { fmi2FreeInstance(c) };
    }
}

fn fixed_parameter_after_initialisation() {
    for kind in [ME, CS] {
        let sink = Sink::default();
        let c = initialised(&sink, kind);
        refuses(&sink, "fmi2SetReal", &["start_position"], || {
            set(c, "start_position", 3.0)
        });
        let path = CString::new(resources_dir().join("bump_road.csv").to_str().unwrap()).unwrap();
        refuses(&sink, "fmi2SetString", &["road_table"], || {
            set_string(c, "road_table", &path)
        });
        assert_ne!(get(c, "start_position"), 3.0);
        // A tunable parameter is fine at this point.
        assert_eq!(set(c, "sprung_mass", 1600.0), OK);
        // SAFETY: freed once.
        unsafe { fmi2FreeInstance(c) };
    }
}

/// Issue 11, finding 5: FMU-state pointers this instance did not hand out, or already freed,
/// are refused with a log line and never read through. Before, the unmapped addresses
/// crashed this child process (SIGSEGV, reported as a crash by the matrix) and the double free
/// read freed memory.
fn fmu_state_pointers_not_handed_out() {
    for kind in [ME, CS] {
        let sink = Sink::default();
        let c = initialised(&sink, kind);
        let other = initialised(&sink, kind);
        let mut theirs: fmi2FMUstate = null_mut();
        let mut mine: fmi2FMUstate = null_mut();
        // SAFETY: live instances; the pointers below are refused, never dereferenced.
        unsafe {
            assert_eq!(fmi2GetFMUstate(other, &mut theirs), OK);
            assert_eq!(fmi2GetFMUstate(c, &mut mine), OK);
            let freed = mine;
            assert_eq!(fmi2FreeFMUstate(c, &mut mine), OK);
            assert!(mine.is_null());
            let words = ["is not an FMU state of this instance"];
            for p in [8usize as fmi2FMUstate, 0x7 as fmi2FMUstate, theirs, freed] {
                refuses(&sink, "fmi2SetFMUstate", &words, || fmi2SetFMUstate(c, p));
                let mut q = p;
                refuses(&sink, "fmi2FreeFMUstate", &words, || {
                    fmi2FreeFMUstate(c, &mut q)
                });
                assert_eq!(q, p);
                let mut n = 0;
                refuses(&sink, "fmi2SerializedFMUstateSize", &words, || {
                    fmi2SerializedFMUstateSize(c, p, &mut n)
                });
                let mut bytes = [0u8; 16];
                refuses(&sink, "fmi2SerializeFMUstate", &words, || {
                    fmi2SerializeFMUstate(c, p, bytes.as_mut_ptr().cast(), bytes.len())
                });
                let mut q = p;
                refuses(&sink, "fmi2GetFMUstate", &words, || {
                    fmi2GetFMUstate(c, &mut q)
                });
            }
            // Both instances still work.
            assert_eq!(fmi2GetFMUstate(c, &mut mine), OK);
            assert_eq!(fmi2SetFMUstate(c, mine), OK);
            assert_eq!(fmi2FreeFMUstate(c, &mut mine), OK);
            assert_eq!(fmi2FreeFMUstate(other, &mut theirs), OK);
            fmi2FreeInstance(other);
            fmi2FreeInstance(c);
        }
    }
}

fn outputs_and_time_cannot_be_set() {
    for kind in [ME, CS] {
        let sink = Sink::default();
        let c = initialised(&sink, kind);
        for name in [
            "body_heave_acceleration",
            "tire_force_front",
            "time",
            "distance_travelled",
        ] {
            let before = get(c, name);
            refuses(&sink, "fmi2SetReal", &[name], || set(c, name, 42.0));
            assert_eq!(get(c, name).to_bits(), before.to_bits(), "{name} changed");
        }
        // SAFETY: freed once.
        unsafe { fmi2FreeInstance(c) };
    }
}

fn non_finite_parameters_and_inputs() {
    for kind in [ME, CS] {
        let running = if kind == ME {
            St::EventMode
        } else {
            St::StepComplete
        };
        for state in [St::Instantiated, St::InitializationMode, running] {
            let sink = Sink::default();
            let c = drive(&sink, kind, state);
            for name in [
                "sprung_mass",
                "tire_stiffness_front",
                "vehicle_speed",
                "pitch_moment",
            ] {
                for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                    refuses(&sink, "fmi2SetReal", &[name], || set(c, name, bad));
                }
            }
            // SAFETY: live instance.
            unsafe {
                if state == St::Instantiated {
                    assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), OK);
                    assert_eq!(fmi2EnterInitializationMode(c), OK);
                }
                if matches!(state, St::Instantiated | St::InitializationMode) {
                    assert_eq!(fmi2ExitInitializationMode(c), OK, "{:?}", sink.records());
                }
                // Nothing non-finite got in.
                for name in ["sprung_mass", "vehicle_speed", "pitch_moment"] {
                    assert!(get(c, name).is_finite(), "{name}");
                }
                if kind == CS {
                    assert_eq!(fmi2DoStep(c, 0.0, 1e-3, 1), OK);
                    assert!(get(c, "body_heave_acceleration").is_finite());
                }
                fmi2FreeInstance(c);
            }
        }
    }
}

fn non_finite_times_and_steps() {
    let sink = Sink::default();
    let c = instantiate(&sink, CS);
    // SAFETY: live instances.
    unsafe {
        for bad in [f64::NAN, f64::INFINITY] {
            refuses(&sink, "fmi2SetupExperiment", &[], || {
                fmi2SetupExperiment(c, 0, 0.0, bad, 0, 0.0)
            });
            refuses(&sink, "fmi2SetupExperiment", &[], || {
                fmi2SetupExperiment(c, 0, 0.0, 0.0, 1, bad)
            });
        }
        fmi2FreeInstance(c);
        let c = initialised(&sink, CS);
        for (t, h) in [
            (0.0, f64::NAN),
            (0.0, f64::INFINITY),
            (f64::NAN, 1e-3),
            (0.0, 0.0),
            (0.0, -1e-3),
        ] {
            refuses(&sink, "fmi2DoStep", &[], || fmi2DoStep(c, t, h, 1));
        }
        assert_eq!(
            fmi2DoStep(c, 0.0, 1e-3, 1),
            OK,
            "a refused step leaves the slave usable"
        );
        fmi2FreeInstance(c);
        let c = initialised(&sink, ME);
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            refuses(&sink, "fmi2SetTime", &[], || fmi2SetTime(c, bad));
        }
        assert_eq!(get(c, "time"), 0.0);
        fmi2FreeInstance(c);
    }
}

/// Non-finite continuous states from the host: either refused with a log line, or taken and
/// then reported honestly (never a crash). Which one is recorded in the output.
fn non_finite_states() {
    let sink = Sink::default();
    let c = drive(&sink, ME, St::ContinuousTimeMode);
    let n = n_states();
    let mut x = vec![0.0; n];
    x[0] = f64::NAN;
    let mut dx = vec![0.0; n];
    // SAFETY: arrays of n elements.
    unsafe {
        let start = sink.len();
        let s = fmi2SetContinuousStates(c, x.as_ptr(), n);
        if s == ERROR {
            assert_refused(&sink, start, s, "fmi2SetContinuousStates", &[]);
            println!("MATRIX: non-finite states: refused");
        } else {
            assert_eq!(s, OK);
            let d = fmi2GetDerivatives(c, dx.as_mut_ptr(), n);
            println!("MATRIX: non-finite states: accepted; fmi2GetDerivatives then returns {d}");
        }
        fmi2FreeInstance(c);
    }
}

fn road_table_not_utf8() {
    let sink = Sink::default();
    let c = instantiate(&sink, CS);
    refuses(&sink, "fmi2SetString", &["UTF-8"], || {
        set_string(c, "road_table", c"/tmp/road\xff\xfe.csv")
    });
    // The refused name was not taken: the default still initialises.
    // SAFETY: live instance.
    unsafe {
        assert_eq!(fmi2EnterInitializationMode(c), OK);
        assert_eq!(fmi2ExitInitializationMode(c), OK, "{:?}", sink.records());
        fmi2FreeInstance(c);
    }
}

fn null_string_pointer() {
    let sink = Sink::default();
    let c = instantiate(&sink, CS);
    let entries: [fmi2String; 1] = [null()];
    // SAFETY: an array of one (NULL) string.
    refuses(&sink, "fmi2SetString", &["NULL"], || unsafe {
        fmi2SetString(c, &vr("road_table"), 1, entries.as_ptr())
    });
    // Also an empty string: no road table named at all.
    assert_eq!(set_string(c, "road_table", c""), OK);
    // SAFETY: live instance.
    unsafe {
        assert_eq!(fmi2EnterInitializationMode(c), OK);
        refuses(&sink, "fmi2ExitInitializationMode", &["road_table"], || {
            fmi2ExitInitializationMode(c)
        });
        fmi2FreeInstance(c);
    }
}

fn wrong_vector_lengths() {
    let sink = Sink::default();
    let c = drive(&sink, ME, St::ContinuousTimeMode);
    let n = n_states();
    let mut x = vec![0.0; n + 1];
    let mut z = vec![0.0; n_indicators() + 1];
    // SAFETY: arrays longer than the counts passed.
    unsafe {
        for nx in [0, n - 1, n + 1] {
            refuses(&sink, "fmi2GetContinuousStates", &["nx"], || {
                fmi2GetContinuousStates(c, x.as_mut_ptr(), nx)
            });
            refuses(&sink, "fmi2SetContinuousStates", &["nx"], || {
                fmi2SetContinuousStates(c, x.as_ptr(), nx)
            });
            refuses(&sink, "fmi2GetDerivatives", &["nx"], || {
                fmi2GetDerivatives(c, x.as_mut_ptr(), nx)
            });
            refuses(&sink, "fmi2GetNominalsOfContinuousStates", &["nx"], || {
                fmi2GetNominalsOfContinuousStates(c, x.as_mut_ptr(), nx)
            });
        }
        refuses(&sink, "fmi2GetEventIndicators", &["ni"], || {
            fmi2GetEventIndicators(c, z.as_mut_ptr(), n_indicators() + 1)
        });
        fmi2FreeInstance(c);
    }
}

fn bad_status_kinds_and_orders() {
    let sink = Sink::default();
    let c = initialised(&sink, CS);
    let mut real = 0.0;
    // SAFETY: one-element arrays.
    unsafe {
        refuses(&sink, "fmi2GetRealStatus", &["77"], || {
            fmi2GetRealStatus(c, 77, &mut real)
        });
        for order in [0, -1] {
            refuses(&sink, "fmi2SetRealInputDerivatives", &["order"], || {
                fmi2SetRealInputDerivatives(c, &vr("vehicle_speed"), 1, &order, &1.0)
            });
            refuses(&sink, "fmi2GetRealOutputDerivatives", &["order"], || {
                fmi2GetRealOutputDerivatives(c, &vr("distance_travelled"), 1, &order, &mut real)
            });
        }
        refuses(
            &sink,
            "fmi2SetRealInputDerivatives",
            &["body_heave"],
            || fmi2SetRealInputDerivatives(c, &vr("body_heave"), 1, &1, &1.0),
        );
        let start = sink.len();
        let s = fmi2SetRealInputDerivatives(c, &vr("vehicle_speed"), 1, &1, &f64::NAN);
        assert_eq!(s, ERROR, "a NaN input derivative: {:?}", sink.since(start));
        fmi2FreeInstance(c);
    }
}

fn instantiate_arguments() {
    let sink = Sink::default();
    let functions = callbacks(&sink);
    let no_logger = fmi2CallbackFunctions {
        logger: None,
        ..functions
    };
    let guid = guid();
    let res = resources();
    // SAFETY: valid or NULL pointers.
    unsafe {
        let cases = [
            (null(), CS, guid.as_ptr(), &functions as *const _),
            (c"".as_ptr(), CS, guid.as_ptr(), &functions),
            (c"x".as_ptr(), 7, guid.as_ptr(), &functions),
            (c"x".as_ptr(), CS, null(), &functions),
            (c"x".as_ptr(), ME, c"{nope}".as_ptr(), &functions),
            (c"x".as_ptr(), CS, guid.as_ptr(), null()),
            (c"x".as_ptr(), CS, guid.as_ptr(), &no_logger),
        ];
        for (i, (name, kind, g, f)) in cases.into_iter().enumerate() {
            let c = fmi2Instantiate(name, kind, g, res.as_ptr(), f, 0, 0);
            assert!(c.is_null(), "case {i} instantiated");
        }
        // Every refusal that had a logger to log with said why.
        let errors = sink.records().iter().filter(|r| r.status == ERROR).count();
        assert_eq!(errors, 5, "{:?}", sink.records());
    }
}

#[test]
fn argument_checks_refuse_with_a_log_line() {
    let cases = ARGUMENT_CASES
        .iter()
        .map(|(n, _)| format!("args:{n}"))
        .collect();
    assert_all_passed("argument checks", run_isolated(cases));
}

// ---------------------------------------------------------------------------- road tables

/// A scratch folder of this process, removed at the end of the case that made it.
struct Scratch(PathBuf);

impl Scratch {
    fn new(tag: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("halfcar-matrix-{}-{tag}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        Scratch(dir)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Initialises a CS instance logging into `sink` on the road table at `path`.
fn init_with_road(sink: &Sink, path: &Path) -> (fmi2Component, fmi2Status) {
    let c = instantiate(sink, CS);
    let p = CString::new(path.to_str().unwrap()).unwrap();
    assert_eq!(set_string(c, "road_table", &p), OK);
    // SAFETY: live instance.
    let status = unsafe {
        assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), OK);
        assert_eq!(fmi2EnterInitializationMode(c), OK);
        fmi2ExitInitializationMode(c)
    };
    (c, status)
}

/// A bad table: ExitInitializationMode fails with a log line naming the file and `line`.
fn bad_road(tag: &str, text: Option<&str>, line: Option<usize>, words: &[&str]) {
    let scratch = Scratch::new(tag);
    let path = scratch.0.join(format!("{tag}.csv"));
    if let Some(text) = text {
        std::fs::write(&path, text).unwrap();
    }
    let sink = Sink::default();
    let (c, status) = init_with_road(&sink, &path);
    let shown = path.display().to_string();
    let mut expected = vec![shown.clone()];
    if let Some(line) = line {
        expected.push(format!("{shown}:{line}:"));
    }
    let mut all: Vec<&str> = expected.iter().map(String::as_str).collect();
    all.extend(words);
    // From the first record: the whole log of this fresh instance.
    assert_refused(&sink, 0, status, "fmi2ExitInitializationMode", &all);
    // SAFETY: live instance, then a step in Error is refused and the instance freed.
    unsafe {
        assert_eq!(fmi2DoStep(c, 0.0, 1e-3, 1), ERROR);
        assert_eq!(fmi2Reset(c), OK, "Reset recovers from a bad road table");
        fmi2FreeInstance(c);
    }
}

const ROAD_CASES: &[(&str, fn())] = &[
    ("missing_file", || {
        bad_road("missing", None, None, &["cannot read"])
    }),
    ("empty", || bad_road("empty", Some(""), None, &["empty"])),
    ("header_only", || {
        bad_road(
            "header",
            Some("distance_m,height_m\n"),
            Some(1),
            &["0 data row"],
        )
    }),
    ("one_row", || {
        bad_road(
            "one",
            Some("distance_m,height_m\n0,0\n"),
            Some(2),
            &["1 data row"],
        )
    }),
    ("unsorted", || {
        bad_road(
            "unsorted",
            Some("distance_m,height_m\n0,0\n2,0.1\n1,0\n"),
            Some(4),
            &[],
        )
    }),
    ("duplicate_distances", || {
        bad_road(
            "dup",
            Some("distance_m,height_m\n0,0\n1,0.1\n1,0.2\n2,0\n"),
            Some(4),
            &[],
        )
    }),
    ("text_values", || {
        bad_road(
            "text",
            Some("distance_m,height_m\n0,0\n1,high\n2,0\n"),
            Some(3),
            &["high"],
        )
    }),
    ("nan", || {
        bad_road(
            "nan",
            Some("distance_m,height_m\n0,0\n1,NaN\n2,0\n"),
            Some(3),
            &[],
        )
    }),
    ("infinite", || {
        bad_road(
            "inf",
            Some("distance_m,height_m\n0,0\n1e400,0\n"),
            Some(3),
            &[],
        )
    }),
    ("wrong_header", || {
        bad_road("hdr", Some("x,y\n0,0\n1,0\n"), Some(1), &["header"])
    }),
    ("three_columns", || {
        bad_road(
            "cols",
            Some("distance_m,height_m\n0,0,0\n1,0\n"),
            Some(2),
            &["columns"],
        )
    }),
    ("binary_garbage", || {
        let scratch = Scratch::new("binary");
        let path = scratch.0.join("binary.csv");
        std::fs::write(&path, [0xff, 0xfe, 0x00, 0x80, b'\n', 0x00]).unwrap();
        let sink = Sink::default();
        let (c, status) = init_with_road(&sink, &path);
        assert_refused(
            &sink,
            0,
            status,
            "fmi2ExitInitializationMode",
            &[path.to_str().unwrap()],
        );
        // SAFETY: freed once.
        unsafe { fmi2FreeInstance(c) };
    }),
    ("a_directory", || {
        let scratch = Scratch::new("dir");
        let sink = Sink::default();
        let (c, status) = init_with_road(&sink, &scratch.0);
        assert_refused(
            &sink,
            0,
            status,
            "fmi2ExitInitializationMode",
            &[scratch.0.to_str().unwrap()],
        );
        // SAFETY: freed once.
        unsafe { fmi2FreeInstance(c) };
    }),
    ("million_rows", million_rows),
];

/// 10^6 rows (1 mm apart over 1 km, a gentle sine) load and run 1 s of CS in 1 ms steps.
fn million_rows() {
    let scratch = Scratch::new("million");
    let path = scratch.0.join("million.csv");
    let mut text = String::with_capacity(30_000_000);
    text.push_str("distance_m,height_m\n");
    for i in 0..1_000_000u32 {
        let x = f64::from(i) / 1000.0;
        text.push_str(&format!("{x},{}\n", 0.01 * (x * 2.0).sin()));
    }
    std::fs::write(&path, text).unwrap();
    let started = Instant::now();
    let sink = Sink::default();
    let (c, status) = init_with_road(&sink, &path);
    assert_eq!(status, OK, "{:?}", sink.records());
    let loaded = started.elapsed();
    // SAFETY: live instance.
    unsafe {
        for k in 0..1000 {
            assert_eq!(
                fmi2DoStep(c, f64::from(k) * 1e-3, 1e-3, 1),
                OK,
                "{:?}",
                sink.records()
            );
        }
    }
    let total = started.elapsed();
    assert!(get(c, "body_heave_acceleration").is_finite());
    assert!(get(c, "road_height_front").abs() > 0.0);
    println!(
        "MATRIX: 10^6-row road table: loaded and initialised in {:.2} s, 1 s of CS at 1 ms in {:.2} s",
        loaded.as_secs_f64(),
        (total - loaded).as_secs_f64()
    );
    assert!(total.as_secs() < 120, "10^6 rows took {total:?}");
    // SAFETY: freed once.
    unsafe { fmi2FreeInstance(c) };
}

#[test]
fn bad_road_tables_fail_initialisation_naming_file_and_line() {
    let cases = ROAD_CASES
        .iter()
        .map(|(n, _)| format!("road:{n}"))
        .collect();
    assert_all_passed("road tables", run_isolated(cases));
}

// ---------------------------------------------------------------------------- resource locations

/// Instantiates with `location`, initialises with the default road_table (a resource file
/// name) and takes one step; Err(log) if initialisation failed.
fn with_location(location: Option<&str>) -> Result<Vec<Record>, Vec<Record>> {
    let sink = Sink::default();
    let loc = location.map(|l| CString::new(l).unwrap());
    let c = instantiate_at(&sink, CS, loc.as_deref(), true);
    assert!(!c.is_null(), "{location:?}: {:?}", sink.records());
    // SAFETY: live instance.
    unsafe {
        assert_eq!(fmi2EnterInitializationMode(c), OK);
        let exit = fmi2ExitInitializationMode(c);
        let ok = exit == OK && fmi2DoStep(c, 0.0, 1e-3, 1) == OK;
        fmi2FreeInstance(c);
        if ok {
            Ok(sink.records())
        } else {
            Err(sink.records())
        }
    }
}

fn must_work(location: &str) {
    let log = with_location(Some(location)).unwrap_or_else(|log| panic!("{location}: {log:?}"));
    // A proper file: URI resolves without a warning.
    if location.starts_with("file:") {
        assert!(log.iter().all(|r| r.status == OK), "{location}: {log:?}");
    }
}

fn resources_with_space() -> Scratch {
    let scratch = Scratch::new("with space");
    let inner = scratch.0.join("res ources");
    std::fs::create_dir_all(&inner).unwrap();
    std::fs::copy(
        resources_dir().join("bump_road.csv"),
        inner.join("bump_road.csv"),
    )
    .unwrap();
    scratch
}

const RESOURCE_CASES: &[(&str, fn())] = &[
    ("file_triple_slash", || {
        must_work(&format!("file://{}", uri_path(&resources_dir())));
    }),
    ("file_single_slash", || {
        must_work(&format!("file:{}", uri_path(&resources_dir())));
    }),
    ("file_localhost", || {
        must_work(&format!("file://localhost{}", uri_path(&resources_dir())));
    }),
    ("trailing_slash", || {
        must_work(&format!("file://{}/", uri_path(&resources_dir())));
    }),
    ("percent_encoded_spaces", || {
        let scratch = resources_with_space();
        let uri = file_uri(&scratch.0.join("res ources"));
        assert!(uri.contains("%20"), "{uri}");
        must_work(&uri);
        must_work(&format!("{uri}/"));
    }),
    ("percent_encoded_everything", || {
        // Every byte but the slashes escaped (lower-case hex) is still the same folder. A
        // Windows drive letter stays as it is: `file:///%5a%3a/` names no drive (url refuses
        // it, as a host would never write it).
        let path = uri_path(&resources_dir());
        let drive = if cfg!(windows) { 3 } else { 0 };
        let mut uri = format!("file://{}", &path[..drive]);
        for b in path[drive..].bytes() {
            if b == b'/' {
                uri.push('/');
            } else {
                uri.push_str(&format!("%{b:02x}"));
            }
        }
        must_work(&uri);
    }),
    ("bare_absolute_path", || {
        // Not a URI, but accepted as the folder with a warning (documented in resource.rs).
        let log = with_location(Some(resources_dir().to_str().unwrap())).unwrap();
        assert!(log.iter().any(|r| r.status == WARNING), "{log:?}");
    }),
    ("null_location", || {
        // Instantiation works; initialisation fails clearly: the default road_table is a
        // resource file name and there is no resource folder to find it in.
        let log = with_location(None).unwrap_err();
        let r = log
            .iter()
            .rev()
            .find(|r| r.status == ERROR)
            .expect("an error");
        assert!(
            r.message.contains("fmi2ExitInitializationMode") && r.message.contains("road_table"),
            "{r:?}"
        );
    }),
    ("null_location_with_absolute_road_table", || {
        let sink = Sink::default();
        let c = instantiate_at(&sink, CS, None, false);
        let path = CString::new(resources_dir().join("bump_road.csv").to_str().unwrap()).unwrap();
        assert_eq!(set_string(c, "road_table", &path), OK);
        // SAFETY: live instance.
        unsafe {
            assert_eq!(fmi2EnterInitializationMode(c), OK);
            assert_eq!(fmi2ExitInitializationMode(c), OK, "{:?}", sink.records());
            fmi2FreeInstance(c);
        }
    }),
    (
        "unusable_locations_are_logged_errors_and_init_fails",
        || {
            // On Windows a host is a UNC share, a usable form; a path must have a drive instead.
            let elsewhere = if cfg!(windows) {
                "file:///no/drive"
            } else {
                "file://otherhost/tmp"
            };
            for location in [
                "http://example.com/resources",
                elsewhere,
                "relative/path",
                "file:relative",
                "file:///bad%zzescape",
                "file:///nul%00byte",
                "",
            ] {
                let log = with_location(Some(location)).unwrap_err();
                assert!(log.iter().any(|r| r.status == ERROR), "{location}: {log:?}");
                // The location itself is named in an error of fmi2Instantiate (empty means none).
                let named = log.iter().any(|r| {
                    r.status == ERROR
                        && r.message.starts_with("fmi2Instantiate")
                        && r.message.contains(&format!("\"{location}\""))
                });
                assert_eq!(named, !location.is_empty(), "{location}: {log:?}");
            }
        },
    ),
    ("missing_folder", || {
        let folder = std::env::temp_dir().join("nonexistent").join("resources");
        let log = with_location(Some(&file_uri(&folder))).unwrap_err();
        let r = log.iter().rev().find(|r| r.status == ERROR).unwrap();
        assert!(r.message.contains(folder.to_str().unwrap()), "{r:?}");
    }),
];

#[test]
fn every_resource_location_form_is_understood() {
    let cases = RESOURCE_CASES
        .iter()
        .map(|(n, _)| format!("resource:{n}"))
        .collect();
    assert_all_passed("resource locations", run_isolated(cases));
}

// ---------------------------------------------------------------------------- threads

/// The 64 runs: speed (km/h) and damper mode.
fn configurations() -> Vec<(f64, i32)> {
    (0..64)
        .map(|i| (10.0 + 5.0 * f64::from(i % 19), 1 + (i % 3)))
        .collect()
}

const RECORDED: [&str; 4] = [
    "body_heave_acceleration",
    "body_pitch_acceleration",
    "tire_force_front",
    "actuator_force_rear",
];

fn start_run(sink: &Sink, (kmh, mode): (f64, i32)) -> fmi2Component {
    let c = instantiate(sink, CS);
    assert_eq!(set(c, "vehicle_speed", kmh / 3.6), OK);
    // SAFETY: live instance, one-element arrays.
    unsafe {
        assert_eq!(fmi2SetInteger(c, &vr("damper_mode"), 1, &mode), OK);
        assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, 1, 1.0), OK);
        assert_eq!(fmi2EnterInitializationMode(c), OK);
        assert_eq!(fmi2ExitInitializationMode(c), OK, "{:?}", sink.records());
    }
    c
}

/// One step and the recorded outputs' bits.
fn step(c: fmi2Component, k: u32, out: &mut Vec<u64>) {
    let vrs = RECORDED.map(vr);
    let mut values = [0.0; RECORDED.len()];
    // SAFETY: live instance; arrays of RECORDED.len() elements.
    unsafe {
        assert_eq!(fmi2DoStep(c, f64::from(k) * 1e-3, 1e-3, 1), OK);
        assert_eq!(
            fmi2GetReal(c, vrs.as_ptr(), vrs.len(), values.as_mut_ptr()),
            OK
        );
    }
    out.extend(values.map(f64::to_bits));
}

#[test]
fn sixty_four_instances_on_eight_threads_match_the_runs_one_by_one() {
    let configs = configurations();
    // The reference runs one by one on one thread, alongside (not interleaved with) the
    // 8-thread batch, to halve the wall time on a 2-core machine.
    let started = Instant::now();
    let sinks: Vec<Sink> = configs.iter().map(|_| Sink::default()).collect();
    let mut together: Vec<Vec<u64>> = vec![Vec::new(); configs.len()];
    let (alone, sequential) = std::thread::scope(|s| {
        let reference = s.spawn(|| {
            let alone: Vec<Vec<u64>> = configs
                .iter()
                .map(|&cfg| {
                    let sink = Sink::default();
                    let c = start_run(&sink, cfg);
                    let mut bits = Vec::with_capacity(4000);
                    for k in 0..1000 {
                        step(c, k, &mut bits);
                    }
                    // SAFETY: freed once.
                    unsafe { fmi2FreeInstance(c) };
                    bits
                })
                .collect();
            (alone, started.elapsed())
        });
        // All 64 live at once; thread t steps instances t, t + 8, ... in turn, so instances
        // on one thread interleave step by step and those on different threads run
        // concurrently.
        let handles: Vec<_> = (0..8)
            .map(|t| {
                let mine: Vec<(usize, Moved)> = (t..configs.len())
                    .step_by(8)
                    .map(|i| (i, Moved(start_run(&sinks[i], configs[i]))))
                    .collect();
                s.spawn(move || {
                    let mine = mine;
                    let mut bits: Vec<(usize, Vec<u64>)> = mine
                        .iter()
                        .map(|(i, _)| (*i, Vec::with_capacity(4000)))
                        .collect();
                    for k in 0..1000 {
                        for ((_, c), (_, out)) in mine.iter().zip(bits.iter_mut()) {
                            step(c.0, k, out);
                        }
                    }
                    for (_, c) in &mine {
                        // SAFETY: freed once, by the thread that owns it.
                        unsafe { fmi2FreeInstance(c.0) };
                    }
                    bits
                })
            })
            .collect();
        for h in handles {
            for (i, bits) in h.join().unwrap() {
                together[i] = bits;
            }
        }
        reference.join().unwrap()
    });
    let threaded = started.elapsed();
    println!(
        "64 runs one by one ({:.1} s) alongside the same 64 on 8 threads: {:.1} s in all",
        sequential.as_secs_f64(),
        threaded.as_secs_f64()
    );
    for (i, (a, b)) in alone.iter().zip(&together).enumerate() {
        assert_eq!(a.len(), 4000);
        assert!(a == b, "run {i} {:?} differs on 8 threads", configs[i]);
    }
    // The runs differ from each other, so equality above is not trivial.
    assert_ne!(alone[0], alone[1]);
}

// ---------------------------------------------------------------------------- panic barrier

/// With the `panic-probe` feature, fmi2SetDebugLogging with this category panics inside the
/// export (src/fmi2/logger.rs).
#[cfg(feature = "panic-probe")]
const PANIC_PROBE: &CStr = c"halfcarPanicProbe";

#[cfg(feature = "panic-probe")]
#[test]
fn a_panic_inside_an_export_is_fatal_and_logged_never_an_abort() {
    for kind in [ME, CS] {
        let sink = Sink::default();
        let c = initialised(&sink, kind);
        let start = sink.len();
        let categories = [PANIC_PROBE.as_ptr()];
        // SAFETY: live instance, one category.
        let status = unsafe { fmi2SetDebugLogging(c, 1, 1, categories.as_ptr()) };
        assert_eq!(status, FATAL);
        let r = sink.since(start).pop().expect("a log line");
        assert_eq!(r.status, FATAL);
        assert!(r.message.contains("fmi2SetDebugLogging"), "{r:?}");
        // Every further call on the instance refuses without crashing; only Free is left.
        for f in FUNCTIONS {
            if matches!(
                f,
                "fmi2FreeInstance" | "fmi2GetTypesPlatform" | "fmi2GetVersion" | "fmi2Instantiate"
            ) {
                continue;
            }
            let start = sink.len();
            // SAFETY: c is live (Fatal) and of `kind`.
            let now = if kind == ME {
                St::EventMode
            } else {
                St::StepComplete
            };
            let result = unsafe { call(f, c, kind, now, &sink) };
            let (status, _) = result.expect("a status");
            assert!(
                status == ERROR || status == FATAL,
                "{f} after Fatal returned {status}"
            );
            assert!(
                sink.since(start)
                    .iter()
                    .any(|r| r.status >= ERROR && r.message.contains(f)),
                "{f} after Fatal: {:?}",
                sink.since(start)
            );
        }
        // SAFETY: freed once.
        unsafe { fmi2FreeInstance(c) };
    }
}
