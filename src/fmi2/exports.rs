//! The 44 functions of the FMI 2.0 C API, exported unmangled from the cdylib. Each one only
//! turns C arguments into safe ones (NULL into `None`, pointer + length into a slice) and calls
//! into [`Instance`] inside a panic barrier: a panic must not unwind into the host, so it is
//! logged, the instance becomes Fatal, and the call returns fmi2Fatal. Every export is checked
//! at compile time against fmi-sys's `fmi2XxxTYPE` typedef from the official headers.
//!
//! # Safety
//! Every export has the same contract, the FMI 2.0 standard's: `c` is NULL or an instance
//! from this FMU's `fmi2Instantiate` not yet freed, used by one thread at a time; arrays hold
//! the number of elements the count argument says (or are NULL, which is reported); strings
//! are NUL-terminated. It is stated here once instead of on each function.
// The C names of the standard, not Rust's.
#![allow(non_snake_case)]
#![allow(clippy::missing_safety_doc)]

use super::instance::{Instance, Outcome};
use super::state_machine::Function;
use super::status::ERROR;
use crate::model::{HalfCarModel, Model};
use fmi_sys::fmi2::*;
use std::ffi::{CStr, c_char};
use std::panic::{AssertUnwindSafe, catch_unwind};

/// The instance type behind this FMU's exports.
pub type Component = Instance<HalfCarModel>;

// Hosts may create instances on one thread and use them on another.
const _: () = {
    const fn assert_send<T: Send>() {}
    assert_send::<Component>();
};

/// A C string argument; None for NULL.
///
/// # Safety
/// `p` is NULL or a NUL-terminated string valid for `'a`.
unsafe fn cstr<'a>(p: *const c_char) -> Option<&'a CStr> {
    // SAFETY: per the contract.
    (!p.is_null()).then(|| unsafe { CStr::from_ptr(p) })
}

/// An input array of `n` elements; None for NULL when n > 0 (a NULL empty array is fine).
///
/// # Safety
/// `p` is NULL or points to `n` initialised elements valid for `'a`.
unsafe fn slice<'a, T>(p: *const T, n: usize) -> Option<&'a [T]> {
    match (p.is_null(), n) {
        (_, 0) => Some(&[]),
        (true, _) => None,
        // SAFETY: per the contract.
        (false, n) => Some(unsafe { std::slice::from_raw_parts(p, n) }),
    }
}

/// An output array of `n` elements; None for NULL when n > 0.
///
/// # Safety
/// `p` is NULL or points to `n` writable elements valid for `'a` and not aliased.
unsafe fn slice_mut<'a, T>(p: *mut T, n: usize) -> Option<&'a mut [T]> {
    match (p.is_null(), n) {
        (_, 0) => Some(&mut []),
        (true, _) => None,
        // SAFETY: per the contract.
        (false, n) => Some(unsafe { std::slice::from_raw_parts_mut(p, n) }),
    }
}

/// An array of `n` C strings, each None for NULL; None for a NULL array when n > 0.
///
/// # Safety
/// As [`slice`], and every non-NULL entry as [`cstr`].
unsafe fn cstrs<'a>(p: *const fmi2String, n: usize) -> Option<Vec<Option<&'a CStr>>> {
    // SAFETY: per the contract.
    unsafe { slice(p, n) }.map(|s| s.iter().map(|&e| unsafe { cstr(e) }).collect())
}

/// A single output value; None for NULL.
///
/// # Safety
/// `p` is NULL or writable and not aliased for `'a`.
unsafe fn out<'a, T>(p: *mut T) -> Option<&'a mut T> {
    // SAFETY: per the contract.
    unsafe { p.as_mut() }
}

/// One export: `export!(fmi2Xxx(args…) as Xxx: fmi2XxxTYPE => |i| body);` defines
/// `extern "C" fn fmi2Xxx(c: fmi2Component, args…) -> fmi2Status` that runs `body` on the
/// instance behind `c` through [`guard`] (NULL check, catch_unwind, a panic logged and turned
/// into fmi2Fatal), and checks its signature against fmi-sys's `fmi2XxxTYPE` from the official
/// headers. `body` runs in an `unsafe` block: the argument conversions ([`slice`], [`cstr`],
/// [`out`], …) rely on the FMI 2.0 calling contract stated once in the module doc.
macro_rules! export {
    (
        $(#[$doc:meta])*
        $name:ident($($arg:ident: $ty:ty),* $(,)?) as $function:ident: $signature:ident =>
        |$i:ident| $body:expr
    ) => {
        $(#[$doc])*
        #[unsafe(no_mangle)]
        pub unsafe extern "C" fn $name(c: fmi2Component, $($arg: $ty),*) -> fmi2Status {
            // SAFETY: the FMI 2.0 calling contract (module doc) holds for c and every argument.
            unsafe { guard::<HalfCarModel>(c, Function::$function, |$i| $body) }
        }
        const _: $signature = Some($name);
    };
}

/// Runs `body` on the instance behind `c` inside the panic barrier.
///
/// # Safety
/// `c` is NULL or a pointer returned by `fmi2Instantiate` of this FMU and not yet freed, and
/// no other call on it runs concurrently (FMI 2.0's rule for hosts).
unsafe fn guard<M: Model>(
    c: fmi2Component,
    function: Function,
    body: impl FnOnce(&mut Instance<M>) -> Outcome,
) -> fmi2Status {
    if c.is_null() {
        // No instance, hence no logger to say so.
        return ERROR;
    }
    // SAFETY: per the contract.
    let instance = unsafe { &mut *c.cast::<Instance<M>>() };
    // Unwind safety: after a panic the instance is only marked Fatal and logged through; no
    // half-updated model state is used again.
    match catch_unwind(AssertUnwindSafe(|| body(&mut *instance))) {
        Ok(Ok(status) | Err(status)) => status,
        Err(payload) => instance.panicked(function, payload.as_ref()),
    }
}

/// fmi2Instantiate for model `M`, inside the panic barrier.
///
/// # Safety
/// The strings are NULL or NUL-terminated; `functions` is NULL or valid during the call.
unsafe fn instantiate<M: Model>(
    instance_name: fmi2String,
    fmu_type: fmi2Type,
    fmu_guid: fmi2String,
    resource_location: fmi2String,
    functions: *const fmi2CallbackFunctions,
    logging_on: fmi2Boolean,
) -> fmi2Component {
    // SAFETY: per the contract.
    let created = catch_unwind(|| unsafe {
        Instance::<M>::instantiate(
            cstr(instance_name),
            fmu_type,
            cstr(fmu_guid),
            cstr(resource_location),
            functions.as_ref(),
            logging_on != 0,
        )
    });
    match created {
        Ok(Some(instance)) => Box::into_raw(instance).cast(),
        _ => std::ptr::null_mut(),
    }
}

// ---- Common functions ----

/// Returns "default", the platform of the fmi2 types used (static string).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
    fmi2TypesPlatform.as_ptr().cast()
}
const _: fmi2GetTypesPlatformTYPE = Some(fmi2GetTypesPlatform);

/// Returns "2.0", the FMI version of the headers (static string).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetVersion() -> *const c_char {
    fmi2Version.as_ptr().cast()
}
const _: fmi2GetVersionTYPE = Some(fmi2GetVersion);

export!(
    /// Switches debug logging on or off, for all or the named log categories.
    fmi2SetDebugLogging(
        loggingOn: fmi2Boolean,
        nCategories: usize,
        categories: *const fmi2String,
    ) as SetDebugLogging: fmi2SetDebugLoggingTYPE =>
    |i| i.set_debug_logging(loggingOn != 0, cstrs(categories, nCategories).as_deref())
);

/// Creates an instance; NULL (after a log line) for a bad name, GUID, type or callbacks.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2Instantiate(
    instanceName: fmi2String,
    fmuType: fmi2Type,
    fmuGUID: fmi2String,
    fmuResourceLocation: fmi2String,
    functions: *const fmi2CallbackFunctions,
    _visible: fmi2Boolean,
    loggingOn: fmi2Boolean,
) -> fmi2Component {
    // SAFETY: the FMI 2.0 calling contract (module doc) holds for c and the arrays.
    unsafe {
        instantiate::<HalfCarModel>(
            instanceName,
            fmuType,
            fmuGUID,
            fmuResourceLocation,
            functions,
            loggingOn,
        )
    }
}
const _: fmi2InstantiateTYPE = Some(fmi2Instantiate);

/// Frees an instance; NULL is a no-op. Frees in any state, Fatal included, so nothing leaks.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2FreeInstance(c: fmi2Component) {
    if c.is_null() {
        return;
    }
    // SAFETY: a pointer from fmi2Instantiate, freed once (the host's obligation).
    let instance = unsafe { Box::from_raw(c.cast::<Component>()) };
    let _ = catch_unwind(AssertUnwindSafe(move || drop(instance)));
}
const _: fmi2FreeInstanceTYPE = Some(fmi2FreeInstance);

export!(
    /// Records start time and (if defined) stop time; the tolerance is not used.
    fmi2SetupExperiment(
        _toleranceDefined: fmi2Boolean,
        _tolerance: fmi2Real,
        startTime: fmi2Real,
        stopTimeDefined: fmi2Boolean,
        stopTime: fmi2Real,
    ) as SetupExperiment: fmi2SetupExperimentTYPE =>
    |i| {
        let stop = (stopTimeDefined != 0).then_some(stopTime);
        i.setup_experiment(startTime, stop)
    }
);

export!(
    /// Enters Initialization Mode.
    fmi2EnterInitializationMode() as EnterInitializationMode: fmi2EnterInitializationModeTYPE =>
    |i| i.enter_initialization_mode()
);

export!(
    /// Leaves Initialization Mode: the model validates and initialises itself.
    fmi2ExitInitializationMode() as ExitInitializationMode: fmi2ExitInitializationModeTYPE =>
    |i| i.exit_initialization_mode()
);

export!(
    /// Ends the simulation run.
    fmi2Terminate() as Terminate: fmi2TerminateTYPE =>
    |i| i.terminate()
);

export!(
    /// Resets the instance to a fresh model in state Instantiated.
    fmi2Reset() as Reset: fmi2ResetTYPE =>
    |i| i.reset()
);

export!(
    /// Reads Real variables.
    fmi2GetReal(
        vr: *const fmi2ValueReference,
        nvr: usize,
        value: *mut fmi2Real,
    ) as GetReal: fmi2GetRealTYPE =>
    |i| i.get_real(slice(vr, nvr), slice_mut(value, nvr))
);

export!(
    /// Reads Integer and Enumeration variables.
    fmi2GetInteger(
        vr: *const fmi2ValueReference,
        nvr: usize,
        value: *mut fmi2Integer,
    ) as GetInteger: fmi2GetIntegerTYPE =>
    |i| i.get_integer(slice(vr, nvr), slice_mut(value, nvr))
);

export!(
    /// Reads Boolean variables.
    fmi2GetBoolean(
        vr: *const fmi2ValueReference,
        nvr: usize,
        value: *mut fmi2Boolean,
    ) as GetBoolean: fmi2GetBooleanTYPE =>
    |i| i.get_boolean(slice(vr, nvr), slice_mut(value, nvr))
);

export!(
    /// Reads String variables; the strings stay valid until the next fmi2GetString.
    fmi2GetString(
        vr: *const fmi2ValueReference,
        nvr: usize,
        value: *mut fmi2String,
    ) as GetString: fmi2GetStringTYPE =>
    |i| i.get_string(slice(vr, nvr), slice_mut(value, nvr))
);

export!(
    /// Writes Real parameters, inputs and state start values.
    fmi2SetReal(
        vr: *const fmi2ValueReference,
        nvr: usize,
        value: *const fmi2Real,
    ) as SetReal: fmi2SetRealTYPE =>
    |i| i.set_real(slice(vr, nvr), slice(value, nvr))
);

export!(
    /// Writes Integer and Enumeration parameters.
    fmi2SetInteger(
        vr: *const fmi2ValueReference,
        nvr: usize,
        value: *const fmi2Integer,
    ) as SetInteger: fmi2SetIntegerTYPE =>
    |i| i.set_integer(slice(vr, nvr), slice(value, nvr))
);

export!(
    /// Writes Boolean parameters.
    fmi2SetBoolean(
        vr: *const fmi2ValueReference,
        nvr: usize,
        value: *const fmi2Boolean,
    ) as SetBoolean: fmi2SetBooleanTYPE =>
    |i| i.set_boolean(slice(vr, nvr), slice(value, nvr))
);

export!(
    /// Writes String parameters (copied).
    fmi2SetString(
        vr: *const fmi2ValueReference,
        nvr: usize,
        value: *const fmi2String,
    ) as SetString: fmi2SetStringTYPE =>
    |i| i.set_string(slice(vr, nvr), cstrs(value, nvr).as_deref())
);

export!(
    /// Saves the instance into a new or the given FMU state (if the XML allows FMU states).
    fmi2GetFMUstate(FMUstate: *mut fmi2FMUstate) as GetFMUstate: fmi2GetFMUstateTYPE =>
    |i| i.get_fmu_state(out(FMUstate))
);

export!(
    /// Restores the instance from an FMU state (if the XML allows FMU states).
    fmi2SetFMUstate(FMUstate: fmi2FMUstate) as SetFMUstate: fmi2SetFMUstateTYPE =>
    |i| i.set_fmu_state(FMUstate)
);

export!(
    /// Frees an FMU state and sets the pointer to NULL; NULL is a no-op.
    fmi2FreeFMUstate(FMUstate: *mut fmi2FMUstate) as FreeFMUstate: fmi2FreeFMUstateTYPE =>
    |i| i.free_fmu_state(out(FMUstate))
);

export!(
    /// The number of bytes fmi2SerializeFMUstate needs for the FMU state.
    fmi2SerializedFMUstateSize(
        FMUstate: fmi2FMUstate,
        size: *mut usize,
    ) as SerializedFMUstateSize: fmi2SerializedFMUstateSizeTYPE =>
    |i| i.serialized_fmu_state_size(FMUstate, out(size))
);

export!(
    /// Writes the FMU state as `size` bytes (magic, version, GUID, length, payload, checksum).
    fmi2SerializeFMUstate(
        FMUstate: fmi2FMUstate,
        serializedState: *mut fmi2Byte,
        size: usize,
    ) as SerializeFMUstate: fmi2SerializeFMUstateTYPE =>
    |i| i.serialize_fmu_state(FMUstate, slice_mut(serializedState.cast::<u8>(), size))
);

export!(
    /// Rebuilds an FMU state from serialized bytes, refusing (with the reason logged) anything
    /// that is not intact bytes of this FMU.
    fmi2DeSerializeFMUstate(
        serializedState: *const fmi2Byte,
        size: usize,
        FMUstate: *mut fmi2FMUstate,
    ) as DeSerializeFMUstate: fmi2DeSerializeFMUstateTYPE =>
    |i| {
        let bytes = if serializedState.is_null() {
            None
        } else {
            slice(serializedState.cast::<u8>(), size)
        };
        i.deserialize_fmu_state(bytes, out(FMUstate))
    }
);

export!(
    /// dvUnknown = J·dvKnown for outputs and state derivatives with respect to inputs and (in
    /// Model Exchange) states.
    fmi2GetDirectionalDerivative(
        vUnknown_ref: *const fmi2ValueReference,
        nUnknown: usize,
        vKnown_ref: *const fmi2ValueReference,
        nKnown: usize,
        dvKnown: *const fmi2Real,
        dvUnknown: *mut fmi2Real,
    ) as GetDirectionalDerivative: fmi2GetDirectionalDerivativeTYPE =>
    |i| {
        i.get_directional_derivative(
            slice(vUnknown_ref, nUnknown),
            slice(vKnown_ref, nKnown),
            slice(dvKnown, nKnown),
            slice_mut(dvUnknown, nUnknown),
        )
    }
);

// ---- Model Exchange ----

export!(
    /// Enters Event Mode.
    fmi2EnterEventMode() as EnterEventMode: fmi2EnterEventModeTYPE =>
    |i| i.enter_event_mode()
);

export!(
    /// One event iteration: nothing discrete changes, so it always converges at once.
    fmi2NewDiscreteStates(
        eventInfo: *mut fmi2EventInfo,
    ) as NewDiscreteStates: fmi2NewDiscreteStatesTYPE =>
    |i| i.new_discrete_states(out(eventInfo))
);

export!(
    /// Enters Continuous-Time Mode.
    fmi2EnterContinuousTimeMode() as EnterContinuousTimeMode: fmi2EnterContinuousTimeModeTYPE =>
    |i| i.enter_continuous_time_mode()
);

export!(
    /// Acknowledges an integrator step: no event, no termination.
    fmi2CompletedIntegratorStep(
        _noSetFMUStatePriorToCurrentPoint: fmi2Boolean,
        enterEventMode: *mut fmi2Boolean,
        terminateSimulation: *mut fmi2Boolean,
    ) as CompletedIntegratorStep: fmi2CompletedIntegratorStepTYPE =>
    |i| i.completed_integrator_step(out(enterEventMode), out(terminateSimulation))
);

export!(
    /// Sets the model time.
    fmi2SetTime(time: fmi2Real) as SetTime: fmi2SetTimeTYPE =>
    |i| i.set_time(time)
);

export!(
    /// Sets the continuous states (nx must be the number of states).
    fmi2SetContinuousStates(
        x: *const fmi2Real,
        nx: usize,
    ) as SetContinuousStates: fmi2SetContinuousStatesTYPE =>
    |i| i.set_continuous_states(slice(x, nx), nx)
);

export!(
    /// Computes the state derivatives.
    fmi2GetDerivatives(
        derivatives: *mut fmi2Real,
        nx: usize,
    ) as GetDerivatives: fmi2GetDerivativesTYPE =>
    |i| i.get_derivatives(slice_mut(derivatives, nx), nx)
);

export!(
    /// Computes the event indicators.
    fmi2GetEventIndicators(
        eventIndicators: *mut fmi2Real,
        ni: usize,
    ) as GetEventIndicators: fmi2GetEventIndicatorsTYPE =>
    |i| i.get_event_indicators(slice_mut(eventIndicators, ni), ni)
);

export!(
    /// Reads the continuous states.
    fmi2GetContinuousStates(
        x: *mut fmi2Real,
        nx: usize,
    ) as GetContinuousStates: fmi2GetContinuousStatesTYPE =>
    |i| i.get_continuous_states(slice_mut(x, nx), nx)
);

export!(
    /// Reads the (positive) nominal magnitudes of the continuous states.
    fmi2GetNominalsOfContinuousStates(
        x_nominal: *mut fmi2Real,
        nx: usize,
    ) as GetNominalsOfContinuousStates: fmi2GetNominalsOfContinuousStatesTYPE =>
    |i| i.get_nominals(slice_mut(x_nominal, nx), nx)
);

// ---- Co-Simulation ----

export!(
    /// Sets time derivatives of Real inputs for the next step.
    fmi2SetRealInputDerivatives(
        vr: *const fmi2ValueReference,
        nvr: usize,
        order: *const fmi2Integer,
        value: *const fmi2Real,
    ) as SetRealInputDerivatives: fmi2SetRealInputDerivativesTYPE =>
    |i| i.set_real_input_derivatives(slice(vr, nvr), slice(order, nvr), slice(value, nvr))
);

export!(
    /// Reads time derivatives of Real outputs.
    fmi2GetRealOutputDerivatives(
        vr: *const fmi2ValueReference,
        nvr: usize,
        order: *const fmi2Integer,
        value: *mut fmi2Real,
    ) as GetRealOutputDerivatives: fmi2GetRealOutputDerivativesTYPE =>
    |i| i.get_real_output_derivatives(slice(vr, nvr), slice(order, nvr), slice_mut(value, nvr))
);

export!(
    /// Integrates from currentCommunicationPoint over communicationStepSize (synchronously).
    fmi2DoStep(
        currentCommunicationPoint: fmi2Real,
        communicationStepSize: fmi2Real,
        _noSetFMUStatePriorToCurrentPoint: fmi2Boolean,
    ) as DoStep: fmi2DoStepTYPE =>
    |i| i.do_step(currentCommunicationPoint, communicationStepSize)
);

export!(
    /// Nothing to cancel (fmi2DoStep is synchronous): logs and returns fmi2Error.
    fmi2CancelStep() as CancelStep: fmi2CancelStepTYPE =>
    |i| i.cancel_step()
);

export!(
    /// fmi2DoStepStatus is never available (no pending step): fmi2Discard.
    fmi2GetStatus(s: fmi2StatusKind, value: *mut fmi2Status) as GetStatus: fmi2GetStatusTYPE =>
    |i| i.get_status(s, out(value))
);

export!(
    /// fmi2LastSuccessfulTime is the current communication point; other kinds: fmi2Discard.
    fmi2GetRealStatus(
        s: fmi2StatusKind,
        value: *mut fmi2Real,
    ) as GetRealStatus: fmi2GetRealStatusTYPE =>
    |i| i.get_real_status(s, out(value))
);

export!(
    /// No Integer status exists in FMI 2.0: fmi2Discard.
    fmi2GetIntegerStatus(
        s: fmi2StatusKind,
        value: *mut fmi2Integer,
    ) as GetIntegerStatus: fmi2GetIntegerStatusTYPE =>
    |i| i.get_integer_status(s, out(value))
);

export!(
    /// fmi2Terminated is false (the slave never asks to stop); other kinds: fmi2Discard.
    fmi2GetBooleanStatus(
        s: fmi2StatusKind,
        value: *mut fmi2Boolean,
    ) as GetBooleanStatus: fmi2GetBooleanStatusTYPE =>
    |i| i.get_boolean_status(s, out(value))
);

export!(
    /// fmi2PendingStatus is never available (nothing pending): fmi2Discard.
    fmi2GetStringStatus(
        s: fmi2StatusKind,
        value: *mut fmi2String,
    ) as GetStringStatus: fmi2GetStringStatusTYPE =>
    |i| i.get_string_status(s, out(value))
);

#[cfg(test)]
mod tests {
    use super::super::instance::tests::{Inst, TestModel, initialised_cs, last};
    use super::super::logger::tests::Sink;
    use super::super::state_machine::State;
    use super::super::status::{FATAL, OK};
    use super::*;
    use std::ptr::null;

    #[test]
    fn a_panic_is_caught_logged_and_leaves_the_instance_fatal() {
        let sink = Sink::default();
        let c: fmi2Component = Box::into_raw(initialised_cs(&sink)).cast();
        // SAFETY: c is a live Instance<TestModel> until freed below.
        unsafe {
            // The test model panics on h = 0.25.
            let status = guard::<TestModel>(c, Function::DoStep, |i| i.do_step(0.0, 0.25));
            assert_eq!(status, FATAL);
            let instance = &*c.cast::<Inst>();
            assert_eq!(instance.state(), State::Fatal);
            assert_eq!(last(&sink).category, "logStatusFatal");
            assert!(last(&sink).message.contains("internal error (boom)"));
            // Nothing works any more, but the call still returns.
            let status = guard::<TestModel>(c, Function::Reset, |i| i.reset());
            assert_eq!(status, ERROR);
            drop(Box::from_raw(c.cast::<Inst>()));
        }
    }

    #[test]
    fn generic_instantiate_returns_null_or_an_instance() {
        let sink = Sink::default();
        let functions = fmi2CallbackFunctions {
            logger: super::super::logger::tests::callback(),
            allocateMemory: None,
            freeMemory: None,
            stepFinished: None,
            componentEnvironment: (&raw const sink).cast_mut().cast(),
        };
        let guid = std::ffi::CString::new(crate::variables::GUID).unwrap();
        // SAFETY: valid strings and callbacks for the call; the instance is freed below.
        unsafe {
            let bad =
                instantiate::<TestModel>(c"a".as_ptr(), 1, c"{x}".as_ptr(), null(), &functions, 0);
            assert!(bad.is_null());
            let c =
                instantiate::<TestModel>(c"a".as_ptr(), 1, guid.as_ptr(), null(), &functions, 0);
            assert!(!c.is_null());
            assert_eq!(
                guard::<TestModel>(c, Function::Terminate, |i| i.terminate()),
                ERROR
            );
            assert_eq!(guard::<TestModel>(c, Function::Reset, |i| i.reset()), OK);
            drop(Box::from_raw(c.cast::<Inst>()));
        }
    }

    #[test]
    fn null_slices_only_matter_when_not_empty() {
        // SAFETY: NULL or a live local array.
        unsafe {
            assert_eq!(slice::<f64>(null(), 0), Some(&[][..]));
            assert_eq!(slice::<f64>(null(), 3), None);
            let x = [1.0, 2.0];
            assert_eq!(slice(x.as_ptr(), 2), Some(&x[..]));
            assert!(slice_mut::<f64>(std::ptr::null_mut(), 1).is_none());
            assert_eq!(cstrs(null(), 1), None);
            let names = [c"a".as_ptr(), null()];
            assert_eq!(cstrs(names.as_ptr(), 2), Some(vec![Some(c"a"), None]));
        }
    }

    #[test]
    fn version_strings_are_the_headers() {
        // SAFETY: static strings.
        unsafe {
            assert_eq!(CStr::from_ptr(fmi2GetTypesPlatform()), c"default");
            assert_eq!(CStr::from_ptr(fmi2GetVersion()), c"2.0");
        }
    }
}
