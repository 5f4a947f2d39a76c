//! Drives the exported `fmi2*` functions directly, as a C host would: raw pointers, C strings,
//! a C logger callback, and the half-car model behind them.

mod common;

use common::{
    Moved, Sink, callbacks, get, guid, initialised_cs, instantiate, real_outputs, resources, set,
    vr,
};
use fmi_sys::fmi2::{
    fmi2EventInfo, fmi2Status_fmi2Error as ERROR, fmi2Status_fmi2OK as OK,
    fmi2StatusKind_fmi2LastSuccessfulTime, fmi2String, fmi2Type_fmi2CoSimulation as CS,
    fmi2Type_fmi2ModelExchange as ME,
};
use halfcar_fmu::fmi2::exports::*;
use halfcar_fmu::model::{HalfCarModel, Model};
use halfcar_fmu::variables::{self, Causality, Kind, VARIABLES};
use std::ffi::{CStr, CString};
use std::ptr::{null, null_mut};

#[test]
fn types_platform_and_version() {
    // SAFETY: static strings.
    unsafe {
        assert_eq!(CStr::from_ptr(fmi2GetTypesPlatform()), c"default");
        assert_eq!(CStr::from_ptr(fmi2GetVersion()), c"2.0");
    }
}

#[test]
fn model_and_interface_agree_on_sizes() {
    assert_eq!(HalfCarModel::N_STATES, variables::N_STATES);
    let xml = variables::MODEL_DESCRIPTION;
    let declared = format!(
        "numberOfEventIndicators=\"{}\"",
        HalfCarModel::N_EVENT_INDICATORS
    );
    assert!(
        xml.contains(&declared),
        "modelDescription.xml lacks {declared}"
    );
}

#[test]
fn wrong_guid_gives_null_and_a_log_line() {
    let sink = Sink::default();
    let functions = callbacks(&sink);
    // SAFETY: valid arguments.
    let c = unsafe {
        fmi2Instantiate(
            c"car".as_ptr(),
            CS,
            c"{0000}".as_ptr(),
            null(),
            &functions,
            0,
            0,
        )
    };
    assert!(c.is_null());
    let r = sink.last();
    assert_eq!(
        (r.status, r.category.as_str(), r.instance.as_str()),
        (ERROR, "logStatusError", "car")
    );
    assert_eq!(
        r.message,
        format!(
            "fmi2Instantiate: GUID mismatch: expected {}, got {{0000}}",
            variables::GUID
        )
    );
}

#[test]
fn null_or_empty_name_and_missing_callbacks_give_null() {
    let sink = Sink::default();
    let functions = callbacks(&sink);
    let g = guid();
    // SAFETY: valid or NULL arguments.
    unsafe {
        assert!(fmi2Instantiate(null(), CS, g.as_ptr(), null(), &functions, 0, 0).is_null());
        assert!(fmi2Instantiate(c"".as_ptr(), ME, g.as_ptr(), null(), &functions, 0, 0).is_null());
        assert!(fmi2Instantiate(c"x".as_ptr(), 2, g.as_ptr(), null(), &functions, 0, 0).is_null());
        assert!(fmi2Instantiate(c"x".as_ptr(), CS, g.as_ptr(), null(), null(), 0, 0).is_null());
    }
    let messages: Vec<_> = sink.records().into_iter().map(|r| r.message).collect();
    assert_eq!(
        messages,
        [
            "fmi2Instantiate: instanceName is NULL or empty",
            "fmi2Instantiate: instanceName is NULL or empty",
            "fmi2Instantiate: unknown fmuType 2",
        ]
    );
}

#[test]
fn free_instance_of_null_is_a_no_op_and_null_component_is_an_error() {
    // SAFETY: NULL is allowed.
    unsafe {
        fmi2FreeInstance(null_mut());
        assert_eq!(fmi2DoStep(null_mut(), 0.0, 0.1, 0), ERROR);
        assert_eq!(fmi2GetReal(null_mut(), null(), 0, null_mut()), ERROR);
    }
}

#[test]
fn co_simulation_over_one_second_in_millisecond_steps() {
    let sink = Sink::default();
    let c = initialised_cs(&sink, Some(1.0));
    let reals: Vec<u32> = VARIABLES
        .iter()
        .filter(|v| v.kind == Kind::Real)
        .map(|v| v.value_reference)
        .collect();
    let mut values = vec![0.0; reals.len()];
    let h = 1e-3;
    let mut peak_heave: f64 = 0.0;
    for n in 0..1000 {
        let t = n as f64 * h;
        // SAFETY: a live instance; arrays of reals.len() elements.
        unsafe {
            assert_eq!(fmi2DoStep(c, t, h, 1), OK, "step {n}: {:?}", sink.records());
            assert_eq!(
                fmi2GetReal(c, reals.as_ptr(), reals.len(), values.as_mut_ptr()),
                OK
            );
        }
        assert!(
            values.iter().all(|x| x.is_finite()),
            "non-finite output after step {n}"
        );
        // Time lands exactly on the host's communication point.
        assert_eq!(get(c, "time"), t + h);
        peak_heave = peak_heave.max(get(c, "body_heave").abs());
    }
    let mut last = 0.0;
    // SAFETY: a live instance.
    unsafe {
        assert_eq!(
            fmi2GetRealStatus(c, fmi2StatusKind_fmi2LastSuccessfulTime, &mut last),
            OK
        );
    }
    assert_eq!(last, 999.0 * h + h);
    // 40 km/h for 1 s, and the front wheel has crossed the bump 1 m down the road.
    let speed = 40.0 / 3.6;
    assert!((get(c, "distance_travelled") - speed).abs() < 1e-9 * speed);
    assert!(
        peak_heave > 1e-3,
        "the body never moved: peak {peak_heave} m"
    );
    // Past the stop time is refused.
    // SAFETY: a live instance.
    unsafe {
        assert_eq!(fmi2DoStep(c, last, h, 1), ERROR);
        assert!(
            sink.last().message.contains("past stopTime"),
            "{:?}",
            sink.last()
        );
        assert_eq!(fmi2Terminate(c), OK);
        fmi2FreeInstance(c);
    }
}

#[test]
fn model_exchange_basic_loop() {
    let sink = Sink::default();
    let c = instantiate(&sink, c"me", ME, Some(&resources()));
    assert!(!c.is_null());
    let n = HalfCarModel::N_STATES;
    let (mut x, mut dx, mut nominal) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut z = vec![0.0; HalfCarModel::N_EVENT_INDICATORS];
    // SAFETY: a live instance; arrays of the sizes passed.
    unsafe {
        assert_eq!(
            fmi2GetNominalsOfContinuousStates(c, nominal.as_mut_ptr(), n),
            OK
        );
        assert!(nominal.iter().all(|&v| v > 0.0), "{nominal:?}");
        assert_eq!(fmi2SetupExperiment(c, 1, 1e-6, 0.0, 0, 0.0), OK);
        assert_eq!(fmi2EnterInitializationMode(c), OK);
        assert_eq!(fmi2ExitInitializationMode(c), OK, "{:?}", sink.records());
        let mut info = fmi2EventInfo::default();
        assert_eq!(fmi2NewDiscreteStates(c, &mut info), OK);
        assert_eq!(info.newDiscreteStatesNeeded, 0);
        assert_eq!(info.terminateSimulation, 0);
        assert_eq!(fmi2EnterContinuousTimeMode(c), OK);
        assert_eq!(fmi2GetContinuousStates(c, x.as_mut_ptr(), n), OK);
        // Explicit Euler for 0.2 s, as the simplest host would.
        let h = 1e-4;
        for k in 1..=2000 {
            assert_eq!(fmi2GetDerivatives(c, dx.as_mut_ptr(), n), OK);
            for (xi, di) in x.iter_mut().zip(&dx) {
                *xi += h * di;
            }
            assert_eq!(fmi2SetTime(c, k as f64 * h), OK);
            assert_eq!(fmi2SetContinuousStates(c, x.as_ptr(), n), OK);
            let (mut enter, mut stop) = (1, 1);
            assert_eq!(fmi2CompletedIntegratorStep(c, 1, &mut enter, &mut stop), OK);
            assert_eq!((enter, stop), (0, 0));
        }
        assert_eq!(fmi2GetEventIndicators(c, z.as_mut_ptr(), z.len()), OK);
        assert!(x.iter().chain(&z).all(|v| v.is_finite()));
        // The travelled distance integrates the speed.
        let speed = 40.0 / 3.6;
        assert!((get(c, "distance_travelled") - 0.2 * speed).abs() < 1e-6);
        // Wrong vector length.
        assert_eq!(fmi2SetContinuousStates(c, x.as_ptr(), n - 1), ERROR);
        assert!(
            sink.last().message.contains("fmi2SetContinuousStates: nx"),
            "{:?}",
            sink.last()
        );
        // A non-finite state is refused and the states stay as they were.
        let mut poisoned = x.clone();
        poisoned[3] = f64::NAN;
        assert_eq!(fmi2SetContinuousStates(c, poisoned.as_ptr(), n), ERROR);
        assert!(sink.last().message.contains("x[3]"), "{:?}", sink.last());
        let mut after = vec![0.0; n];
        assert_eq!(fmi2GetContinuousStates(c, after.as_mut_ptr(), n), OK);
        assert_eq!(after, x);
        assert_eq!(fmi2EnterEventMode(c), OK);
        assert_eq!(fmi2Terminate(c), OK);
        fmi2FreeInstance(c);
    }
}

#[test]
fn calls_in_the_wrong_state_fail_with_a_log_line_naming_the_function() {
    let sink = Sink::default();
    let c = instantiate(&sink, c"car", CS, Some(&resources()));
    // SAFETY: a live instance.
    unsafe {
        assert_eq!(fmi2DoStep(c, 0.0, 1e-3, 1), ERROR);
        let r = sink.last();
        assert_eq!(
            (r.status, r.category.as_str(), r.instance.as_str()),
            (ERROR, "logStatusError", "car")
        );
        assert_eq!(r.message, "fmi2DoStep called in state Instantiated");
        assert_eq!(fmi2ExitInitializationMode(c), ERROR);
        assert!(
            sink.last()
                .message
                .starts_with("fmi2ExitInitializationMode called")
        );
        assert_eq!(fmi2SetTime(c, 0.0), ERROR);
        assert!(
            sink.last()
                .message
                .starts_with("fmi2SetTime is not available in Co-Simulation")
        );
        assert_eq!(fmi2EnterInitializationMode(c), OK);
        assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), ERROR);
        assert_eq!(
            sink.last().message,
            "fmi2SetupExperiment called in state InitializationMode"
        );
        fmi2FreeInstance(c);
    }
}

#[test]
fn bad_value_references_and_wrong_types_fail() {
    let sink = Sink::default();
    let c = initialised_cs(&sink, None);
    let mut out = 0.0;
    let mut i = 0;
    // SAFETY: a live instance; one-element arrays.
    unsafe {
        assert_eq!(fmi2GetReal(c, &12345, 1, &mut out), ERROR);
        assert_eq!(
            sink.last().message,
            "fmi2GetReal: unknown value reference 12345 for type Real"
        );
        assert_eq!(fmi2SetReal(c, &vr("damper_mode"), 1, &1.0), ERROR);
        assert!(
            sink.last()
                .message
                .contains("not a Real variable; it is damper_mode (Integer)")
        );
        assert_eq!(fmi2GetInteger(c, &vr("sprung_mass"), 1, &mut i), ERROR);
        assert!(
            sink.last()
                .message
                .contains("value reference 1 is not an Integer variable; it is sprung_mass (Real)")
        );
        assert_eq!(fmi2GetReal(c, null(), 1, &mut out), ERROR);
        assert_eq!(sink.last().message, "fmi2GetReal: vr[] is NULL");
        assert_eq!(fmi2GetReal(c, null(), 0, null_mut()), OK);
        fmi2FreeInstance(c);
    }
}

#[test]
fn outputs_time_and_bad_values_cannot_be_set() {
    let sink = Sink::default();
    let c = initialised_cs(&sink, None);
    for (name, value, why) in [
        (
            "tire_force_front",
            1.0,
            "tire_force_front (vr 48) is an output",
        ),
        ("body_heave", 0.1, "body_heave (vr 28) is an output"),
        ("time", 3.0, "time (vr 0) is the independent variable"),
        (
            "start_position",
            3.0,
            "start_position (vr 15) is a fixed parameter",
        ),
    ] {
        assert_eq!(set(c, name, value), ERROR, "{name}");
        assert!(sink.last().message.contains(why), "{:?}", sink.last());
    }
    // The model's own validation: logged with its message, the instance stays usable.
    assert_eq!(set(c, "sprung_mass", -5.0), ERROR);
    let r = sink.last();
    assert_eq!(r.category, "logStatusError");
    assert!(
        r.message.starts_with("fmi2SetReal: ") && r.message.contains("sprung_mass"),
        "{r:?}"
    );
    assert_eq!(get(c, "sprung_mass"), 1700.0);
    assert_eq!(set(c, "sprung_mass", 1600.0), OK);
    assert_eq!(get(c, "sprung_mass"), 1600.0);
    // SAFETY: a live instance.
    unsafe {
        assert_eq!(fmi2DoStep(c, 0.0, 1e-3, 1), OK);
        fmi2FreeInstance(c);
    }
}

#[test]
fn every_computed_variable_is_refused_by_set() {
    let sink = Sink::default();
    let c = initialised_cs(&sink, None);
    for v in VARIABLES.iter().filter(|v| v.kind == Kind::Real) {
        if matches!(
            v.causality,
            Causality::Output | Causality::Local | Causality::Independent
        ) {
            assert_eq!(set(c, v.name, 0.0), ERROR, "{}", v.name);
            assert!(sink.last().message.contains(v.name));
        }
    }
    // SAFETY: a live instance.
    unsafe { fmi2FreeInstance(c) };
}

#[test]
fn strings_enumerations_and_logging_categories() {
    let sink = Sink::default();
    let c = instantiate(&sink, c"car", CS, Some(&resources()));
    let road = vr("road_table");
    let mut s: fmi2String = null();
    let mut mode = 0;
    // SAFETY: a live instance; one-element arrays.
    unsafe {
        assert_eq!(fmi2EnterInitializationMode(c), OK);
        assert_eq!(fmi2GetString(c, &road, 1, &mut s), OK);
        assert_eq!(CStr::from_ptr(s), c"bump_road.csv");
        assert_eq!(fmi2GetInteger(c, &vr("damper_mode"), 1, &mut mode), OK);
        assert_eq!(mode, 3);
        assert_eq!(fmi2SetInteger(c, &vr("damper_mode"), 1, &1), OK);
        assert_eq!(fmi2GetInteger(c, &vr("damper_mode"), 1, &mut mode), OK);
        assert_eq!(mode, 1);
        let bad = [c"logEvents".as_ptr(), c"logEverything".as_ptr()];
        assert_eq!(fmi2SetDebugLogging(c, 1, 2, bad.as_ptr()), ERROR);
        assert!(
            sink.last()
                .message
                .contains("unknown log category \"logEverything\"")
        );
        let good = [c"logAll".as_ptr()];
        assert_eq!(fmi2SetDebugLogging(c, 1, 1, good.as_ptr()), OK);
        let before = sink.records().len();
        assert_eq!(fmi2ExitInitializationMode(c), OK);
        // With logEvents on, the controller synthesis is reported.
        let events: Vec<_> = sink.records()[before..]
            .iter()
            .filter(|r| r.category == "logEvents")
            .map(|r| r.message.clone())
            .collect();
        assert!(!events.is_empty(), "no logEvents message at initialisation");
        fmi2FreeInstance(c);
    }
}

#[test]
fn missing_resources_fail_initialisation_and_reset_recovers() {
    let sink = Sink::default();
    let c = instantiate(&sink, c"car", CS, None);
    assert!(!c.is_null());
    // SAFETY: a live instance.
    unsafe {
        assert_eq!(fmi2EnterInitializationMode(c), OK);
        assert_eq!(fmi2ExitInitializationMode(c), ERROR);
        assert!(
            sink.last()
                .message
                .starts_with("fmi2ExitInitializationMode: "),
            "{:?}",
            sink.last()
        );
        assert!(sink.last().message.contains("road_table"));
        assert_eq!(fmi2DoStep(c, 0.0, 1e-3, 1), ERROR);
        assert_eq!(sink.last().message, "fmi2DoStep called in state Error");
        // Still inspectable in Error, then Reset is a fresh instance.
        get(c, "sprung_mass");
        assert_eq!(fmi2Reset(c), OK);
        let path = CString::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/resources/bump_road.csv"
        ))
        .unwrap();
        assert_eq!(fmi2SetString(c, &vr("road_table"), 1, &path.as_ptr()), OK);
        assert_eq!(fmi2EnterInitializationMode(c), OK);
        assert_eq!(fmi2ExitInitializationMode(c), OK, "{:?}", sink.last());
        assert_eq!(fmi2DoStep(c, 0.0, 1e-3, 1), OK);
        fmi2FreeInstance(c);
    }
}

#[test]
fn unsupported_functions_log_and_return_error() {
    let sink = Sink::default();
    let c = initialised_cs(&sink, None);
    let mut status = OK;
    // FMU states and directional derivatives are supported now: tests/fmu_state.rs.
    // SAFETY: a live instance.
    unsafe {
        assert_eq!(fmi2CancelStep(c), ERROR);
        assert!(sink.last().message.contains("fmi2CancelStep"));
        assert_ne!(fmi2GetStatus(c, 0, &mut status), OK);
        fmi2FreeInstance(c);
    }
}

#[test]
fn input_and_output_derivatives_in_co_simulation() {
    let sink = Sink::default();
    let c = initialised_cs(&sink, None);
    let mut d = f64::NAN;
    // SAFETY: a live instance; one-element arrays.
    unsafe {
        assert_eq!(
            fmi2SetRealInputDerivatives(c, &vr("vehicle_speed"), 1, &1, &2.0),
            OK
        );
        assert_eq!(
            fmi2SetRealInputDerivatives(c, &vr("body_heave"), 1, &1, &2.0),
            ERROR
        );
        assert!(
            sink.last()
                .message
                .contains("body_heave (vr 28) is not an input")
        );
        assert_eq!(fmi2DoStep(c, 0.0, 0.01, 1), OK);
        // The host's input is as it set it; the model drives on at 40/3.6 + 2 m/s² · 0.01 s.
        assert_eq!(get(c, "vehicle_speed"), 40.0 / 3.6);
        assert_eq!(
            fmi2GetRealOutputDerivatives(c, &vr("distance_travelled"), 1, &1, &mut d),
            OK
        );
        assert!((d - (40.0 / 3.6 + 0.02)).abs() < 1e-12, "{d}");
        assert_eq!(
            fmi2GetRealOutputDerivatives(c, &vr("vehicle_speed"), 1, &1, &mut d),
            ERROR
        );
        fmi2FreeInstance(c);
    }
}

#[test]
fn instances_are_independent_across_threads() {
    let run = |mass: f64| {
        let sink = Sink::default();
        let c = initialised_cs(&sink, None);
        assert_eq!(set(c, "sprung_mass", mass), OK);
        let moved = Moved(c);
        let heave = std::thread::spawn(move || {
            let moved = moved;
            for n in 0..300 {
                // SAFETY: the only user of this instance.
                assert_eq!(unsafe { fmi2DoStep(moved.0, n as f64 * 1e-3, 1e-3, 1) }, OK);
            }
            let h = get(moved.0, "body_heave");
            // SAFETY: freed once.
            unsafe { fmi2FreeInstance(moved.0) };
            h
        });
        heave.join().unwrap()
    };
    let (a, b) = std::thread::scope(|s| {
        let a = s.spawn(|| run(1700.0));
        let b = s.spawn(|| run(1700.0));
        (a.join().unwrap(), b.join().unwrap())
    });
    assert_eq!(a, b, "two identical instances in parallel must agree");
    assert_ne!(a, run(1200.0), "a lighter body moves differently");
}

/// Counts heap allocations made by the current thread, to hold fmi2DoStep to DESIGN §4.
struct CountingAllocator;

thread_local! {
    static ALLOCATIONS: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

// SAFETY: forwards to the system allocator; the counter is a thread-local Cell without Drop,
// so touching it never allocates or recurses.
unsafe impl std::alloc::GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
        ALLOCATIONS.with(|n| n.set(n.get() + 1));
        // SAFETY: the caller's layout contract is passed on unchanged.
        unsafe { std::alloc::System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
        // SAFETY: ptr came from alloc above with this layout.
        unsafe { std::alloc::System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

fn allocations() -> usize {
    ALLOCATIONS.with(|n| n.get())
}

#[test]
fn do_step_and_get_real_do_not_allocate() {
    let sink = Sink::default();
    let c = initialised_cs(&sink, None);
    let outputs = real_outputs();
    let mut values = vec![0.0; outputs.len()];
    // SAFETY: a live instance; arrays of outputs.len() elements.
    unsafe {
        // Warm up: the first steps may build caches.
        for n in 0..10 {
            assert_eq!(fmi2DoStep(c, n as f64 * 1e-3, 1e-3, 1), OK);
        }
        let before = allocations();
        for n in 10..300 {
            assert_eq!(fmi2DoStep(c, n as f64 * 1e-3, 1e-3, 1), OK);
            assert_eq!(
                fmi2GetReal(c, outputs.as_ptr(), outputs.len(), values.as_mut_ptr()),
                OK
            );
        }
        let made = allocations() - before;
        assert_eq!(made, 0, "{made} heap allocations in 290 steps");
        // The counter does count: a failing call formats its log message on the heap.
        assert_eq!(fmi2DoStep(c, 0.0, 1e-3, 1), ERROR);
        assert!(
            allocations() > before,
            "the allocation counter is not counting"
        );
        fmi2FreeInstance(c);
    }
}

/// fmi2SetReal of several values through the C ABI.
fn set_many(c: fmi_sys::fmi2::fmi2Component, pairs: &[(&str, f64)]) -> fmi_sys::fmi2::fmi2Status {
    let refs: Vec<u32> = pairs.iter().map(|(n, _)| vr(n)).collect();
    let values: Vec<f64> = pairs.iter().map(|&(_, x)| x).collect();
    // SAFETY: a live instance; arrays of refs.len() elements.
    unsafe { fmi2SetReal(c, refs.as_ptr(), refs.len(), values.as_ptr()) }
}

#[test]
fn a_multi_value_set_real_is_all_or_nothing_in_any_order() {
    // Issue 11, finding 1, as the review's ctypes probe did it.
    for pairs in [
        [("damping_min", 6000.0), ("damping_max", 8000.0)],
        [("damping_max", 8000.0), ("damping_min", 6000.0)],
    ] {
        let sink = Sink::default();
        let c = initialised_cs(&sink, None);
        assert_eq!(set_many(c, &pairs), OK, "{pairs:?}: {:?}", sink.records());
        assert_eq!(
            (get(c, "damping_min"), get(c, "damping_max")),
            (6000.0, 8000.0)
        );
        // SAFETY: a live instance.
        unsafe { fmi2FreeInstance(c) };
    }
    let sink = Sink::default();
    let c = initialised_cs(&sink, None);
    let start = sink.len();
    assert_eq!(
        set_many(c, &[("sprung_mass", 1500.0), ("damping_min", -5.0)]),
        ERROR
    );
    assert_eq!(get(c, "sprung_mass"), 1700.0);
    let lines = sink.since(start);
    assert_eq!(lines.len(), 1, "{lines:?}");
    assert!(
        lines[0]
            .message
            .starts_with("fmi2SetReal: damping_min = -5 is invalid")
            && lines[0]
                .message
                .contains("this call set sprung_mass = 1500 kg, damping_min = -5"),
        "{:?}",
        lines[0]
    );
    // SAFETY: a live instance.
    unsafe { fmi2FreeInstance(c) };
}

#[test]
fn do_step_leaves_the_hosts_inputs_exactly_as_set() {
    // Issue 11, finding 3: speed 10 m/s with d/dt = 1 m/s², one step of 0.5 s.
    let sink = Sink::default();
    let c = initialised_cs(&sink, None);
    assert_eq!(set(c, "vehicle_speed", 10.0), OK);
    // SAFETY: a live instance; one-element arrays.
    unsafe {
        assert_eq!(
            fmi2SetRealInputDerivatives(c, &vr("vehicle_speed"), 1, &1, &1.0),
            OK
        );
        assert_eq!(fmi2DoStep(c, 0.0, 0.5, 1), OK);
    }
    assert_eq!(get(c, "vehicle_speed"), 10.0);
    // The extrapolation happened inside: s = 10·0.5 + 1·0.5²/2 = 5.125 m (RK4 is exact on it).
    assert!((get(c, "distance_travelled") - 5.125).abs() < 1e-12);
    // SAFETY: a live instance.
    unsafe { fmi2FreeInstance(c) };
}

#[test]
fn a_stiff_car_is_stepped_stably_or_refused_never_ok_on_a_diverging_state() {
    // Issue 11, finding 2: internal_step = 1e-3 s (inside its declared range) on a car whose
    // front wheel mode (0.05 kg, overdamped: a pole near −(cs + ct + damping_max)/m = −117,500
    // 1/s) needs RK4 substeps below 2.4e-5 s: every step is OK and the wheel stays on the
    // 0.1 m bump, or it is refused; never OK while blowing up (the old code diverged on the
    // bump). 150 steps: the front wheel crosses the bump at 0.09–0.144 s.
    let sink = Sink::default();
    let c = instantiate(&sink, c"cs", CS, Some(&resources()));
    assert_eq!(set(c, "internal_step", 1e-3), OK);
    assert_eq!(set(c, "unsprung_mass_front", 0.05), OK);
    // SAFETY: a live instance.
    unsafe {
        assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), OK);
        assert_eq!(fmi2EnterInitializationMode(c), OK);
        assert_eq!(fmi2ExitInitializationMode(c), OK, "{:?}", sink.records());
        let mut peak: f64 = 0.0;
        for n in 0..150 {
            assert_eq!(fmi2DoStep(c, n as f64 * 1e-3, 1e-3, 1), OK, "step {n}");
            peak = peak.max(get(c, "wheel_displacement_front").abs());
        }
        // A wheel this light follows the road (0.1 m) plus a little of the body's motion.
        assert!(peak < 0.12, "{peak}");
        // Too stiff for any allowed substep: the re-tune is refused with the culprit named.
        assert_eq!(set(c, "unsprung_mass_front", 1e-7), ERROR);
        assert!(
            sink.last()
                .message
                .contains("unsprung_mass_front = 1e-7 kg makes it so"),
            "{:?}",
            sink.last()
        );
        assert_eq!(fmi2DoStep(c, 0.15, 1e-3, 1), OK);
        fmi2FreeInstance(c);
    }
}
