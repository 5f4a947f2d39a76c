//! One FMU instance: its interface, state-machine state, model, logger, experiment setup and
//! the buffers that outlive a call (fmi2GetString results). Every method is safe: the C ABI
//! layer (`exports`) has already turned pointers into slices, NULL into `None`.
//!
//! Methods return [`Outcome`]: `Ok(status)` when the call did its work, `Err(status)` when it
//! did not, with the reason already logged. Errors in the arguments (unknown value reference,
//! wrong state, invalid value) leave the instance in its state, so a host may correct the
//! call; failures of the model while it computes (fmi2ExitInitializationMode, fmi2DoStep) put
//! it in Error, from which only inspection, fmi2Reset and fmi2FreeInstance lead on.

use super::fmu_state;
use super::logger::Logger;
use super::resource;
use super::state_machine::{self, Function, Interface, State};
use super::status::{
    CO_SIMULATION, DISCARD, DO_STEP_STATUS, ERROR, FATAL, LAST_SUCCESSFUL_TIME, MODEL_EXCHANGE, OK,
    PENDING_STATUS, Status, TERMINATED,
};
use crate::model::Model;
use crate::variables::{self, Causality, Kind, VARIABLES, Variable};
use fmi_sys::fmi2::{
    fmi2Boolean, fmi2CallbackFunctions, fmi2EventInfo, fmi2StatusKind, fmi2String, fmi2Type,
};
use std::any::Any;
use std::ffi::{CStr, CString};
use std::path::PathBuf;

/// `Ok(status)`: the call did its work; `Err(status)`: it failed and the reason is logged.
pub type Outcome = Result<Status, Status>;

/// Relative tolerance on time comparisons (communication points, stop time): hosts compute
/// `t + h` or `n·h` in their own order, which differs from ours by a few ulps.
const TIME_TOLERANCE: f64 = 1e-12;

fn close_in_time(a: f64, b: f64) -> bool {
    (a - b).abs() <= TIME_TOLERANCE * a.abs().max(b.abs()).max(1.0)
}

fn bool_of(value: fmi2Boolean) -> bool {
    value != 0
}

/// The variables of each fmi2 type family, indexed by value reference: the Get/Set paths
/// run every communication step (a sweep asks for several outputs per step), and a table
/// lookup costs a tenth of a binary search. The references are small and dense (the
/// generated table numbers them from 0, a few hundred in all), so each table is short.
#[derive(Debug)]
struct VariableIndex {
    families: [Vec<Option<&'static Variable>>; 4],
}

fn family(kind: Kind) -> usize {
    match kind {
        Kind::Real => 0,
        Kind::Integer | Kind::Enumeration => 1,
        Kind::Boolean => 2,
        Kind::String => 3,
    }
}

impl VariableIndex {
    fn new() -> Self {
        let mut families: [Vec<Option<&'static Variable>>; 4] = Default::default();
        for v in VARIABLES.iter() {
            let f = &mut families[family(v.kind)];
            let i = v.value_reference as usize;
            if f.len() <= i {
                f.resize(i + 1, None);
            }
            f[i] = Some(v);
        }
        Self { families }
    }

    fn find(&self, kind: Kind, vr: u32) -> Option<&'static Variable> {
        self.families[family(kind)]
            .get(usize::try_from(vr).ok()?)
            .copied()
            .flatten()
    }
}

/// One instance of the FMU for model `M`.
#[derive(Debug)]
pub struct Instance<M: Model> {
    // Shared with `fmu_state`, which saves and restores them.
    pub(super) interface: Interface,
    pub(super) state: State,
    pub(super) model: M,
    logger: Logger,
    /// The host's resource folder, for models rebuilt from serialized FMU states.
    pub(super) resources: Option<PathBuf>,
    pub(super) start_time: f64,
    pub(super) stop_time: Option<f64>,
    /// CS: the current communication point, which the next fmi2DoStep must start from.
    pub(super) time: f64,
    /// Whether modelDescription.xml declares canGetAndSetFMUstate for this interface.
    pub(super) fmu_state_enabled: bool,
    /// Every FMU state this instance handed out and the host has not freed: the registry the
    /// host's pointers are checked against (`fmu_state`), and their owner.
    pub(super) fmu_states: Vec<Box<fmu_state::FmuState<M>>>,
    /// fmi2GetString results, valid until the next fmi2GetString on this instance.
    strings: Vec<CString>,
    index: VariableIndex,
    /// fmi2SetReal's (variable, value) pairs, kept so that a call does not allocate.
    real_writes: Vec<(&'static Variable, f64)>,
}

impl<M: Model> Instance<M> {
    /// fmi2Instantiate. Returns None (after logging why, if there is a logger to log with)
    /// for a NULL callback struct or logger, a NULL or empty instance name, an unknown fmuType
    /// or a GUID that is not this FMU's. Everything kept is copied: the callback struct and
    /// the strings are only valid during the call.
    pub fn instantiate(
        instance_name: Option<&CStr>,
        fmu_type: fmi2Type,
        guid: Option<&CStr>,
        resource_location: Option<&CStr>,
        functions: Option<&fmi2CallbackFunctions>,
        logging_on: bool,
    ) -> Option<Box<Self>> {
        // Without a logger the host could not learn why we refuse; FMI 2.0 requires one.
        let functions = functions?;
        let callback = functions.logger?;
        let environment = functions.componentEnvironment;
        let name = match instance_name {
            Some(name) if !name.is_empty() => name,
            _ => {
                Logger::new(Some(callback), environment, c"", logging_on)
                    .error("fmi2Instantiate: instanceName is NULL or empty");
                return None;
            }
        };
        let logger = Logger::new(Some(callback), environment, name, logging_on);
        let interface = match fmu_type {
            MODEL_EXCHANGE => Interface::ModelExchange,
            CO_SIMULATION => Interface::CoSimulation,
            other => {
                logger.error(&format!("fmi2Instantiate: unknown fmuType {other}"));
                return None;
            }
        };
        let Some(guid) = guid else {
            logger.error("fmi2Instantiate: fmuGUID is NULL");
            return None;
        };
        if guid.to_bytes() != variables::GUID.as_bytes() {
            logger.error(&format!(
                "fmi2Instantiate: GUID mismatch: expected {}, got {}",
                variables::GUID,
                guid.to_string_lossy()
            ));
            return None;
        }
        let location = resource_location.map(CStr::to_string_lossy);
        let resolved = resource::resolve(location.as_deref());
        // An unusable location is an error of the host, but not fatal: a road table given as
        // an absolute path needs no resource folder, so initialisation decides.
        match &resolved.note {
            Some(resource::Note::Warning(w)) => logger.warning(&format!("fmi2Instantiate: {w}")),
            Some(resource::Note::Error(e)) => logger.error(&format!("fmi2Instantiate: {e}")),
            None => {}
        }
        let model = M::new(resolved.folder.clone());
        logger.event(&format!(
            "fmi2Instantiate: {interface} instance, resources {}",
            resolved
                .folder
                .as_deref()
                .map_or("none".into(), |p| p.display().to_string())
        ));
        Some(Box::new(Self {
            interface,
            state: State::Instantiated,
            model,
            logger,
            resources: resolved.folder,
            start_time: 0.0,
            stop_time: None,
            time: 0.0,
            strings: Vec::new(),
            fmu_states: Vec::new(),
            index: VariableIndex::new(),
            real_writes: Vec::new(),
            fmu_state_enabled: fmu_state::capabilities(interface).can_get_and_set_fmu_state,
        }))
    }

    /// The interface this instance was created for.
    pub fn interface(&self) -> Interface {
        self.interface
    }

    /// The current state-machine state.
    pub fn state(&self) -> State {
        self.state
    }

    /// The model (for tests and tools).
    pub fn model(&self) -> &M {
        &self.model
    }

    /// Records a panic caught at the ABI boundary: the instance becomes unusable (Fatal) and
    /// the host is told why. Returns fmi2Fatal.
    pub fn panicked(&mut self, function: Function, payload: &(dyn Any + Send)) -> Status {
        let what = payload
            .downcast_ref::<&str>()
            .copied()
            .or_else(|| payload.downcast_ref::<String>().map(String::as_str))
            .unwrap_or("unknown panic");
        self.state = State::Fatal;
        self.logger.fatal(&format!(
            "{function}: internal error ({what}); the instance is unusable, free it"
        ));
        FATAL
    }

    pub(super) fn fail(&self, message: &str) -> Status {
        self.logger.error(message);
        ERROR
    }

    // For failures of the model's computation: the spec's Error state.
    fn fail_into_error_state(&mut self, message: &str) -> Status {
        self.state = State::Error;
        self.fail(message)
    }

    pub(super) fn check(&self, function: Function) -> Result<(), Status> {
        state_machine::check(function, self.interface, self.state).map_err(|m| self.fail(&m))
    }

    fn forward_messages(&mut self) {
        let logger = &self.logger;
        self.model.drain_messages(&mut |m| logger.event(m));
    }

    /// The variable of kind `kind` with reference `vr`, or the logged error of an unknown one.
    /// Inlined (a host reads a few variables after every step): the error is out of line.
    #[inline]
    fn variable(
        &self,
        function: Function,
        kind: Kind,
        vr: u32,
    ) -> Result<&'static Variable, Status> {
        match self.index.find(kind, vr) {
            Some(v) => Ok(v),
            None => Err(self.unknown_variable(function, kind, vr)),
        }
    }

    /// Logs that no variable of kind `kind` has reference `vr` and returns the error status.
    #[cold]
    #[inline(never)]
    fn unknown_variable(&self, function: Function, kind: Kind, vr: u32) -> Status {
        // The likely mistake is the right reference through the wrong function: say so.
        let others: Vec<String> = VARIABLES
            .iter()
            .filter(|v| v.value_reference == vr)
            .map(|v| format!("{} ({:?})", v.name, v.kind))
            .collect();
        let family = if kind == Kind::Enumeration {
            Kind::Integer
        } else {
            kind
        };
        self.fail(&if others.is_empty() {
            format!("{function}: unknown value reference {vr} for type {family:?}")
        } else {
            format!(
                "{function}: value reference {vr} is not {} {family:?} variable; it is {}",
                if family == Kind::Integer { "an" } else { "a" },
                others.join(", ")
            )
        })
    }

    pub(super) fn non_null<T>(
        &self,
        function: Function,
        what: &str,
        value: Option<T>,
    ) -> Result<T, Status> {
        value.ok_or_else(|| self.fail(&format!("{function}: {what} is NULL")))
    }

    fn expect_len(
        &self,
        function: Function,
        what: &str,
        got: usize,
        want: usize,
    ) -> Result<(), Status> {
        if got == want {
            Ok(())
        } else {
            Err(self.fail(&format!("{function}: {what} = {got}, this FMU has {want}")))
        }
    }

    /// fmi2SetDebugLogging; `categories` is None for a NULL array, entries None for NULL names.
    pub fn set_debug_logging(
        &mut self,
        logging_on: bool,
        categories: Option<&[Option<&CStr>]>,
    ) -> Outcome {
        let f = Function::SetDebugLogging;
        self.check(f)?;
        let categories = self.non_null(f, "categories[]", categories)?;
        self.logger
            .set_debug_logging(logging_on, categories)
            .map_err(|m| self.fail(&format!("{f}: {m}")))?;
        Ok(OK)
    }

    /// fmi2SetupExperiment: records the start time and, if defined, the stop time.
    pub fn setup_experiment(&mut self, start_time: f64, stop_time: Option<f64>) -> Outcome {
        let f = Function::SetupExperiment;
        self.check(f)?;
        if !start_time.is_finite() {
            return Err(self.fail(&format!("{f}: startTime {start_time} is not finite")));
        }
        if let Some(stop) = stop_time
            && !(stop.is_finite() && stop >= start_time)
        {
            return Err(self.fail(&format!(
                "{f}: stopTime {stop} must be finite and not before startTime {start_time}"
            )));
        }
        self.start_time = start_time;
        self.stop_time = stop_time;
        Ok(OK)
    }

    /// fmi2EnterInitializationMode.
    pub fn enter_initialization_mode(&mut self) -> Outcome {
        self.check(Function::EnterInitializationMode)?;
        self.model.set_start_time(self.start_time);
        self.time = self.start_time;
        self.state = State::InitializationMode;
        self.forward_messages();
        Ok(OK)
    }

    /// fmi2ExitInitializationMode: the model validates its parameters and initialises; a
    /// failure puts the instance in Error.
    pub fn exit_initialization_mode(&mut self) -> Outcome {
        let f = Function::ExitInitializationMode;
        self.check(f)?;
        let result = self.model.exit_initialization();
        self.forward_messages();
        if let Err(m) = result {
            return Err(self.fail_into_error_state(&format!("{f}: {m}")));
        }
        self.state = match self.interface {
            Interface::ModelExchange => State::EventMode,
            Interface::CoSimulation => State::StepComplete,
        };
        Ok(OK)
    }

    /// fmi2Terminate.
    pub fn terminate(&mut self) -> Outcome {
        self.check(Function::Terminate)?;
        self.state = State::Terminated;
        Ok(OK)
    }

    /// fmi2Reset: a fresh model at its start values, back to Instantiated (also from Error).
    /// The logging setup is the host's and stays.
    pub fn reset(&mut self) -> Outcome {
        self.check(Function::Reset)?;
        self.model.reset(self.resources.clone());
        self.state = State::Instantiated;
        self.start_time = 0.0;
        self.stop_time = None;
        self.time = 0.0;
        self.strings.clear();
        Ok(OK)
    }

    fn get<T>(
        &mut self,
        f: Function,
        kind: Kind,
        vr: Option<&[u32]>,
        values: Option<&mut [T]>,
        mut read: impl FnMut(&mut Self, &'static Variable) -> T,
    ) -> Outcome {
        self.check(f)?;
        let vr = self.non_null(f, "vr[]", vr)?;
        let values = self.non_null(f, "value[]", values)?;
        for (&r, out) in vr.iter().zip(values.iter_mut()) {
            let v = self.variable(f, kind, r)?;
            *out = read(self, v);
        }
        Ok(OK)
    }

    /// fmi2GetReal.
    pub fn get_real(&mut self, vr: Option<&[u32]>, values: Option<&mut [f64]>) -> Outcome {
        self.get(Function::GetReal, Kind::Real, vr, values, |this, v| {
            if v.causality == Causality::Independent {
                this.model.time()
            } else {
                this.model.get_real(v.slot)
            }
        })
    }

    /// fmi2GetInteger (Integer and Enumeration variables).
    pub fn get_integer(&mut self, vr: Option<&[u32]>, values: Option<&mut [i32]>) -> Outcome {
        self.get(
            Function::GetInteger,
            Kind::Integer,
            vr,
            values,
            |this, v| this.model.get_integer(v.slot),
        )
    }

    /// fmi2GetBoolean.
    pub fn get_boolean(
        &mut self,
        vr: Option<&[u32]>,
        values: Option<&mut [fmi2Boolean]>,
    ) -> Outcome {
        self.get(
            Function::GetBoolean,
            Kind::Boolean,
            vr,
            values,
            |this, v| fmi2Boolean::from(this.model.get_boolean(v.slot)),
        )
    }

    /// fmi2GetString: the pointers stay valid until the next fmi2GetString on this instance.
    pub fn get_string(&mut self, vr: Option<&[u32]>, values: Option<&mut [fmi2String]>) -> Outcome {
        let f = Function::GetString;
        self.check(f)?;
        let vr = self.non_null(f, "vr[]", vr)?;
        let values = self.non_null(f, "value[]", values)?;
        self.strings.clear();
        for &r in vr {
            let v = self.variable(f, Kind::String, r)?;
            let text = self.model.get_string(v.slot);
            // C sees a string up to its first NUL; keep exactly that much.
            let text = text.split('\0').next().unwrap_or("");
            self.strings.push(CString::new(text).unwrap_or_default());
        }
        // A CString's buffer does not move when the Vec holding it grows.
        for (out, s) in values.iter_mut().zip(&self.strings) {
            *out = s.as_ptr();
        }
        Ok(OK)
    }

    /// The variables of one Set call paired with their values, every reference and access
    /// checked before the model sees any of them: the call is refused whole or handed on whole.
    fn resolve<T: Copy>(
        &self,
        f: Function,
        kind: Kind,
        vr: Option<&[u32]>,
        values: Option<&[T]>,
        pairs: &mut Vec<(&'static Variable, T)>,
    ) -> Result<(), Status> {
        self.check(f)?;
        let vr = self.non_null(f, "vr[]", vr)?;
        let values = self.non_null(f, "value[]", values)?;
        pairs.clear();
        for (&r, &value) in vr.iter().zip(values) {
            let v = self.variable(f, kind, r)?;
            state_machine::check_set(f, v, self.interface, self.state)
                .map_err(|m| self.fail(&m))?;
            pairs.push((v, value));
        }
        Ok(())
    }

    /// Hands one resolved Set call to the model and forwards its messages; an invalid value
    /// is the caller's to correct: logged, and the instance keeps its state (module doc).
    fn apply(&mut self, f: Function, result: Result<(), String>) -> Outcome {
        self.forward_messages();
        result.map_err(|m| self.fail(&format!("{f}: {m}")))?;
        Ok(OK)
    }

    /// fmi2SetReal: all values of the call are applied together, or none.
    pub fn set_real(&mut self, vr: Option<&[u32]>, values: Option<&[f64]>) -> Outcome {
        let f = Function::SetReal;
        // The buffer is kept between calls, so setting inputs every step does not allocate.
        let mut pairs = std::mem::take(&mut self.real_writes);
        let resolved = self.resolve(f, Kind::Real, vr, values, &mut pairs);
        let result = resolved.map(|()| self.model.set_reals(&pairs));
        self.real_writes = pairs;
        self.apply(f, result?)
    }

    /// fmi2SetInteger (Integer and Enumeration variables): all values or none.
    pub fn set_integer(&mut self, vr: Option<&[u32]>, values: Option<&[i32]>) -> Outcome {
        let f = Function::SetInteger;
        let mut pairs = Vec::new();
        self.resolve(f, Kind::Integer, vr, values, &mut pairs)?;
        let result = self.model.set_integers(&pairs);
        self.apply(f, result)
    }

    /// Boolean and String calls: this model has no Booleans and one String, so the values are
    /// checked whole and then written one by one.
    fn set_each<T: Copy>(
        &mut self,
        f: Function,
        kind: Kind,
        vr: Option<&[u32]>,
        values: Option<&[T]>,
        mut write: impl FnMut(&mut M, usize, T) -> Result<(), String>,
    ) -> Outcome {
        let mut pairs = Vec::new();
        self.resolve(f, kind, vr, values, &mut pairs)?;
        let result = pairs
            .iter()
            .try_for_each(|&(v, value)| write(&mut self.model, v.slot, value));
        self.apply(f, result)
    }

    /// fmi2SetBoolean (any non-zero value is true).
    pub fn set_boolean(&mut self, vr: Option<&[u32]>, values: Option<&[fmi2Boolean]>) -> Outcome {
        self.set_each(
            Function::SetBoolean,
            Kind::Boolean,
            vr,
            values,
            |m, slot, x| m.set_boolean(slot, bool_of(x)),
        )
    }

    /// fmi2SetString; entries are None for NULL pointers.
    pub fn set_string(&mut self, vr: Option<&[u32]>, values: Option<&[Option<&CStr>]>) -> Outcome {
        self.set_each(
            Function::SetString,
            Kind::String,
            vr,
            values,
            |m, slot, x| {
                let x = x.ok_or("a value[] entry is NULL")?;
                let x = x.to_str().map_err(|_| format!("{:?} is not UTF-8", x))?;
                m.set_string(slot, x)
            },
        )
    }

    pub(super) fn unsupported(&self, f: Function, flag: &str) -> Outcome {
        self.check(f)?;
        Err(self.fail(&format!(
            "{f} is not supported ({flag}=\"false\" in modelDescription.xml)"
        )))
    }

    /// fmi2GetDirectionalDerivative: `dv_unknown` = J·`dv_known` with J the partial derivatives
    /// of the unknowns (outputs, state derivatives) with respect to the knowns (inputs; in
    /// Model Exchange also states, by the state variables' value references) at the current
    /// point, which stays as it is.
    pub fn get_directional_derivative(
        &mut self,
        unknowns: Option<&[u32]>,
        knowns: Option<&[u32]>,
        dv_known: Option<&[f64]>,
        dv_unknown: Option<&mut [f64]>,
    ) -> Outcome {
        let f = Function::GetDirectionalDerivative;
        self.check(f)?;
        if !fmu_state::capabilities(self.interface).provides_directional_derivative {
            return self.unsupported(f, "providesDirectionalDerivative");
        }
        let unknowns = self.non_null(f, "vUnknown_ref[]", unknowns)?;
        let knowns = self.non_null(f, "vKnown_ref[]", knowns)?;
        let dv_known = self.non_null(f, "dvKnown[]", dv_known)?;
        let dv_unknown = self.non_null(f, "dvUnknown[]", dv_unknown)?;
        let is_state = |v: &Variable| {
            variables::STATE_DERIVATIVES
                .iter()
                .any(|&(x, _)| std::ptr::eq(&VARIABLES[x], v))
        };
        let is_derivative = |v: &Variable| {
            variables::STATE_DERIVATIVES
                .iter()
                .any(|&(_, d)| std::ptr::eq(&VARIABLES[d], v))
        };
        let mut unknown_slots = Vec::with_capacity(unknowns.len());
        for &r in unknowns {
            let v = self.variable(f, Kind::Real, r)?;
            if !(v.causality == Causality::Output || is_derivative(v)) {
                return Err(self.fail(&format!(
                    "{f}: unknown {} (vr {r}) is neither an output nor a state derivative",
                    v.name
                )));
            }
            unknown_slots.push(v.slot);
        }
        let me = self.interface == Interface::ModelExchange;
        let mut known_slots = Vec::with_capacity(knowns.len());
        for &r in knowns {
            let v = self.variable(f, Kind::Real, r)?;
            if !(v.causality == Causality::Input || (me && is_state(v))) {
                return Err(self.fail(&format!(
                    "{f}: known {} (vr {r}) is not an input{}",
                    v.name,
                    if me {
                        " or a continuous state"
                    } else if is_state(v) {
                        " (states are knowns in Model Exchange only)"
                    } else {
                        ""
                    }
                )));
            }
            known_slots.push(v.slot);
        }
        self.model
            .directional_derivative(&unknown_slots, &known_slots, dv_known, dv_unknown)
            .map_err(|m| self.fail(&format!("{f}: {m}")))?;
        Ok(OK)
    }

    // ---- Model Exchange ----

    /// fmi2EnterEventMode.
    pub fn enter_event_mode(&mut self) -> Outcome {
        self.check(Function::EnterEventMode)?;
        self.state = State::EventMode;
        Ok(OK)
    }

    /// fmi2NewDiscreteStates: this model has no discrete states and no time events, so one
    /// iteration always converges and nothing changes.
    pub fn new_discrete_states(&mut self, info: Option<&mut fmi2EventInfo>) -> Outcome {
        let f = Function::NewDiscreteStates;
        self.check(f)?;
        let info = self.non_null(f, "eventInfo", info)?;
        *info = fmi2EventInfo {
            newDiscreteStatesNeeded: 0,
            terminateSimulation: 0,
            nominalsOfContinuousStatesChanged: 0,
            valuesOfContinuousStatesChanged: 0,
            nextEventTimeDefined: 0,
            nextEventTime: 0.0,
        };
        self.forward_messages();
        Ok(OK)
    }

    /// fmi2EnterContinuousTimeMode.
    pub fn enter_continuous_time_mode(&mut self) -> Outcome {
        self.check(Function::EnterContinuousTimeMode)?;
        self.state = State::ContinuousTimeMode;
        Ok(OK)
    }

    /// fmi2CompletedIntegratorStep: no step events, no termination request.
    pub fn completed_integrator_step(
        &mut self,
        enter_event_mode: Option<&mut fmi2Boolean>,
        terminate_simulation: Option<&mut fmi2Boolean>,
    ) -> Outcome {
        let f = Function::CompletedIntegratorStep;
        self.check(f)?;
        let enter = self.non_null(f, "enterEventMode", enter_event_mode)?;
        let terminate = self.non_null(f, "terminateSimulation", terminate_simulation)?;
        *enter = 0;
        *terminate = 0;
        self.forward_messages();
        Ok(OK)
    }

    /// fmi2SetTime.
    pub fn set_time(&mut self, time: f64) -> Outcome {
        let f = Function::SetTime;
        self.check(f)?;
        if !time.is_finite() {
            return Err(self.fail(&format!("{f}: time {time} is not finite")));
        }
        self.model.set_time(time);
        Ok(OK)
    }

    /// fmi2SetContinuousStates; `nx` is the host's count, `x` None for a NULL array.
    pub fn set_continuous_states(&mut self, x: Option<&[f64]>, nx: usize) -> Outcome {
        let f = Function::SetContinuousStates;
        self.check(f)?;
        self.expect_len(f, "nx", nx, M::N_STATES)?;
        let x = self.non_null(f, "x[]", x)?;
        // A NaN state would silently poison every later derivative and output.
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(self.fail(&format!("{f}: x[{i}] = {} is not finite", x[i])));
        }
        self.model.set_states(x);
        Ok(OK)
    }

    fn fill(
        &mut self,
        f: Function,
        what: (&str, &str),
        out: Option<&mut [f64]>,
        n: usize,
        want: usize,
        compute: impl FnOnce(&mut M, &mut [f64]),
    ) -> Outcome {
        self.check(f)?;
        self.expect_len(f, what.0, n, want)?;
        let out = self.non_null(f, what.1, out)?;
        compute(&mut self.model, out);
        Ok(OK)
    }

    /// fmi2GetDerivatives.
    pub fn get_derivatives(&mut self, dx: Option<&mut [f64]>, nx: usize) -> Outcome {
        let f = Function::GetDerivatives;
        self.fill(f, ("nx", "derivatives[]"), dx, nx, M::N_STATES, |m, dx| {
            m.derivatives(dx)
        })
    }

    /// fmi2GetEventIndicators.
    pub fn get_event_indicators(&mut self, z: Option<&mut [f64]>, ni: usize) -> Outcome {
        let f = Function::GetEventIndicators;
        let n = M::N_EVENT_INDICATORS;
        self.fill(f, ("ni", "eventIndicators[]"), z, ni, n, |m, z| {
            m.event_indicators(z)
        })
    }

    /// fmi2GetContinuousStates.
    pub fn get_continuous_states(&mut self, x: Option<&mut [f64]>, nx: usize) -> Outcome {
        let f = Function::GetContinuousStates;
        self.fill(f, ("nx", "x[]"), x, nx, M::N_STATES, |m, x| m.get_states(x))
    }

    /// fmi2GetNominalsOfContinuousStates.
    pub fn get_nominals(&mut self, nominals: Option<&mut [f64]>, nx: usize) -> Outcome {
        let f = Function::GetNominalsOfContinuousStates;
        self.fill(
            f,
            ("nx", "x_nominal[]"),
            nominals,
            nx,
            M::N_STATES,
            |m, n| m.nominals(n),
        )
    }

    // ---- Co-Simulation ----

    /// fmi2DoStep from `t` over `h`: `t` must be the current communication point (the start
    /// time first), h > 0, and t + h not past a defined stop time. A failure of the model's
    /// integration puts the instance in Error. Allocates nothing on success.
    pub fn do_step(&mut self, t: f64, h: f64) -> Outcome {
        let f = Function::DoStep;
        self.check(f)?;
        if !(t.is_finite() && h.is_finite() && h > 0.0) {
            return Err(self.fail(&format!(
                "{f}: communicationStepSize must be finite and > 0 and currentCommunicationPoint \
                 finite, got h = {h} at t = {t}"
            )));
        }
        if !close_in_time(t, self.time) {
            return Err(self.fail(&format!(
                "{f}: currentCommunicationPoint {t} is not the current time {}",
                self.time
            )));
        }
        let end = t + h;
        if let Some(stop) = self.stop_time
            && end > stop
            && !close_in_time(end, stop)
        {
            return Err(self.fail(&format!("{f}: t + h = {end} is past stopTime {stop}")));
        }
        // Continue from the host's t and land on the host's t + h exactly: the two clocks may
        // differ by rounding, and results must sit on the communication points.
        if self.model.time() != t {
            self.model.set_time(t);
        }
        let result = self.model.do_step(h);
        self.forward_messages();
        if let Err(m) = result {
            return Err(self.fail_into_error_state(&format!("{f}: at t = {t} with h = {h}: {m}")));
        }
        if self.model.time() != end {
            self.model.set_time(end);
        }
        self.time = end;
        Ok(OK)
    }

    /// fmi2CancelStep: there is never an asynchronous step to cancel.
    pub fn cancel_step(&self) -> Outcome {
        let f = Function::CancelStep;
        if !state_machine::belongs_to(f, self.interface) {
            self.check(f)?;
        }
        Err(self.fail(&format!(
            "{f} called in state {}: no step in progress (fmi2DoStep is synchronous)",
            self.state
        )))
    }

    fn real_of_causality(
        &self,
        f: Function,
        vr: u32,
        causality: Causality,
        what: &str,
    ) -> Result<&'static Variable, Status> {
        let v = self.variable(f, Kind::Real, vr)?;
        if v.causality == causality {
            Ok(v)
        } else {
            Err(self.fail(&format!("{f}: {} (vr {vr}) is not {what}", v.name)))
        }
    }

    /// fmi2SetRealInputDerivatives: derivatives of Real inputs, held over the next step.
    pub fn set_real_input_derivatives(
        &mut self,
        vr: Option<&[u32]>,
        order: Option<&[i32]>,
        values: Option<&[f64]>,
    ) -> Outcome {
        let f = Function::SetRealInputDerivatives;
        self.check(f)?;
        let vr = self.non_null(f, "vr[]", vr)?;
        let order = self.non_null(f, "order[]", order)?;
        let values = self.non_null(f, "value[]", values)?;
        for ((&r, &k), &value) in vr.iter().zip(order).zip(values) {
            let v = self.real_of_causality(f, r, Causality::Input, "an input")?;
            if k < 1 {
                return Err(self.fail(&format!("{f}: order {k} for {} must be >= 1", v.name)));
            }
            self.model
                .set_input_derivative(v.slot, k, value)
                .map_err(|m| self.fail(&format!("{f}: {m}")))?;
        }
        Ok(OK)
    }

    /// fmi2GetRealOutputDerivatives: time derivatives of Real outputs at the current time.
    pub fn get_real_output_derivatives(
        &mut self,
        vr: Option<&[u32]>,
        order: Option<&[i32]>,
        values: Option<&mut [f64]>,
    ) -> Outcome {
        let f = Function::GetRealOutputDerivatives;
        self.check(f)?;
        let vr = self.non_null(f, "vr[]", vr)?;
        let order = self.non_null(f, "order[]", order)?;
        let values = self.non_null(f, "value[]", values)?;
        for ((&r, &k), out) in vr.iter().zip(order).zip(values.iter_mut()) {
            let v = self.real_of_causality(f, r, Causality::Output, "an output")?;
            if k < 1 {
                return Err(self.fail(&format!("{f}: order {k} for {} must be >= 1", v.name)));
            }
            *out = self
                .model
                .output_derivative(v, k)
                .map_err(|m| self.fail(&format!("{f}: {m}")))?;
        }
        Ok(OK)
    }

    // The status functions: fmi2Discard says "not available" for every kind this synchronous
    // slave cannot report; only a status kind outside the enumeration is an error.
    fn status_query<T>(
        &self,
        f: Function,
        kind: fmi2StatusKind,
        value: Option<&mut T>,
        answer: impl FnOnce(fmi2StatusKind) -> Option<T>,
    ) -> Outcome {
        self.check(f)?;
        let value = self.non_null(f, "value", value)?;
        let name = match kind {
            DO_STEP_STATUS => "fmi2DoStepStatus",
            PENDING_STATUS => "fmi2PendingStatus",
            LAST_SUCCESSFUL_TIME => "fmi2LastSuccessfulTime",
            TERMINATED => "fmi2Terminated",
            other => return Err(self.fail(&format!("{f}: unknown status kind {other}"))),
        };
        match answer(kind) {
            Some(v) => {
                *value = v;
                Ok(OK)
            }
            None => {
                self.logger.discard(&format!(
                    "{f}: {name} is not available (fmi2DoStep is synchronous and never returns \
                     fmi2Pending)"
                ));
                Err(DISCARD)
            }
        }
    }

    /// fmi2GetStatus: no kind is available, as no step is ever pending.
    pub fn get_status(&self, kind: fmi2StatusKind, value: Option<&mut Status>) -> Outcome {
        self.status_query(Function::GetStatus, kind, value, |_| None)
    }

    /// fmi2GetRealStatus: fmi2LastSuccessfulTime is the current communication point.
    pub fn get_real_status(&self, kind: fmi2StatusKind, value: Option<&mut f64>) -> Outcome {
        let time = self.time;
        self.status_query(Function::GetRealStatus, kind, value, |k| {
            (k == LAST_SUCCESSFUL_TIME).then_some(time)
        })
    }

    /// fmi2GetIntegerStatus: FMI 2.0 defines no Integer status.
    pub fn get_integer_status(&self, kind: fmi2StatusKind, value: Option<&mut i32>) -> Outcome {
        self.status_query(Function::GetIntegerStatus, kind, value, |_| None)
    }

    /// fmi2GetBooleanStatus: fmi2Terminated is false: the slave never asks to stop.
    pub fn get_boolean_status(
        &self,
        kind: fmi2StatusKind,
        value: Option<&mut fmi2Boolean>,
    ) -> Outcome {
        self.status_query(Function::GetBooleanStatus, kind, value, |k| {
            (k == TERMINATED).then_some(0)
        })
    }

    /// fmi2GetStringStatus: nothing is ever pending, so fmi2PendingStatus is not available.
    pub fn get_string_status(
        &self,
        kind: fmi2StatusKind,
        value: Option<&mut fmi2String>,
    ) -> Outcome {
        self.status_query(Function::GetStringStatus, kind, value, |_| None)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::super::logger::tests::{Record, Sink, callback};
    use super::*;
    use crate::variables::{N_INTEGERS, N_REALS, N_STRINGS, Start, by_name};

    /// A tiny model on the real variable table: two states (x, v) of a unit oscillator,
    /// value stores at their start values, `sprung_mass` must be > 0.
    #[derive(Debug, Clone)]
    pub(crate) struct TestModel {
        reals: [f64; N_REALS],
        integers: [i32; N_INTEGERS],
        strings: Vec<String>,
        time: f64,
        pub(crate) x: [f64; 2],
        initialized: bool,
        messages: Vec<String>,
        resources: Option<PathBuf>,
        input_derivative: f64,
    }

    impl Model for TestModel {
        const N_STATES: usize = 2;
        const N_EVENT_INDICATORS: usize = 1;

        fn new(resources: Option<PathBuf>) -> Self {
            let mut m = TestModel {
                reals: [0.0; N_REALS],
                integers: [0; N_INTEGERS],
                strings: vec![String::new(); N_STRINGS],
                time: 0.0,
                x: [1.0, 0.0],
                initialized: false,
                messages: Vec::new(),
                resources,
                input_derivative: 0.0,
            };
            for v in VARIABLES.iter() {
                match v.start {
                    Start::Real(x) => m.reals[v.slot] = x,
                    Start::Integer(i) => m.integers[v.slot] = i,
                    Start::String(s) => m.strings[v.slot] = s.into(),
                    _ => {}
                }
            }
            m
        }
        fn get_real(&mut self, slot: usize) -> f64 {
            self.reals[slot]
        }
        fn set_reals(&mut self, writes: &[(&'static Variable, f64)]) -> Result<(), String> {
            // All or nothing, as the real model: check every value before writing any.
            for &(v, value) in writes {
                if v.name == "sprung_mass"
                    && value.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)
                {
                    return Err(format!("sprung_mass must be > 0, got {value}"));
                }
            }
            for &(v, value) in writes {
                if self.initialized {
                    self.messages.push(format!("retuned slot {}", v.slot));
                }
                self.reals[v.slot] = value;
            }
            Ok(())
        }
        fn get_integer(&mut self, slot: usize) -> i32 {
            self.integers[slot]
        }
        fn set_integers(&mut self, writes: &[(&'static Variable, i32)]) -> Result<(), String> {
            if let Some(&(_, value)) = writes.iter().find(|(_, x)| !(1..=3).contains(x)) {
                return Err(format!("damper_mode {value} is not 1, 2 or 3"));
            }
            for &(v, value) in writes {
                self.integers[v.slot] = value;
            }
            Ok(())
        }
        fn get_boolean(&mut self, _slot: usize) -> bool {
            false
        }
        fn set_boolean(&mut self, _slot: usize, _value: bool) -> Result<(), String> {
            Err("no Booleans".into())
        }
        fn get_string(&mut self, slot: usize) -> &str {
            &self.strings[slot]
        }
        fn set_string(&mut self, slot: usize, value: &str) -> Result<(), String> {
            self.strings[slot] = value.into();
            Ok(())
        }
        fn set_start_time(&mut self, start_time: f64) {
            self.time = start_time;
        }
        fn exit_initialization(&mut self) -> Result<(), String> {
            if self.strings[0] == "missing.csv" {
                return Err("road_table 'missing.csv': cannot read it".into());
            }
            self.initialized = true;
            self.messages.push("initialised".into());
            Ok(())
        }
        fn time(&self) -> f64 {
            self.time
        }
        fn set_time(&mut self, time: f64) {
            self.time = time;
        }
        fn get_states(&self, x: &mut [f64]) {
            x.copy_from_slice(&self.x);
        }
        fn set_states(&mut self, x: &[f64]) {
            self.x.copy_from_slice(x);
        }
        fn derivatives(&mut self, dx: &mut [f64]) {
            dx.copy_from_slice(&[self.x[1], -self.x[0]]);
        }
        fn event_indicators(&mut self, z: &mut [f64]) {
            z[0] = self.x[0];
        }
        fn nominals(&self, nominal: &mut [f64]) {
            nominal.fill(1.0);
        }
        fn do_step(&mut self, h: f64) -> Result<(), String> {
            if h > 0.5 {
                return Err(format!("step {h} too long"));
            }
            if h == 0.25 {
                panic!("boom");
            }
            // Ten substeps, so the model's own clock drifts from t + h by rounding.
            for _ in 0..10 {
                self.time += h / 10.0;
            }
            self.x[0] += h * self.input_derivative;
            Ok(())
        }
        fn set_input_derivative(
            &mut self,
            _slot: usize,
            order: i32,
            value: f64,
        ) -> Result<(), String> {
            if order != 1 {
                return Err(format!("order {order} not supported"));
            }
            self.input_derivative = value;
            Ok(())
        }
        fn output_derivative(
            &mut self,
            _var: &'static Variable,
            order: i32,
        ) -> Result<f64, String> {
            if order != 1 {
                return Err(format!("order {order} not available"));
            }
            Ok(self.x[1])
        }
        fn drain_messages(&mut self, sink: &mut dyn FnMut(&str)) {
            for m in self.messages.drain(..) {
                sink(&m);
            }
        }
        fn save(&self, out: &mut Vec<u8>) {
            use crate::model::car_model::snapshot::{put_f64, put_u8};
            for v in self.x.iter().chain(&[self.time, self.input_derivative]) {
                put_f64(out, *v);
            }
            put_u8(out, u8::from(self.initialized));
            for v in &self.reals {
                put_f64(out, *v);
            }
        }
        fn restore(&mut self, bytes: &[u8]) -> Result<(), String> {
            let mut r = crate::model::car_model::snapshot::Reader::new(bytes);
            let mut m = self.clone();
            for v in m.x.iter_mut() {
                *v = r.f64("x")?;
            }
            m.time = r.f64("time")?;
            m.input_derivative = r.f64("input derivative")?;
            m.initialized = r.bool("initialized")?;
            for v in m.reals.iter_mut() {
                *v = r.f64("a Real")?;
            }
            r.finish("the test model")?;
            *self = m;
            Ok(())
        }
        fn directional_derivative(
            &mut self,
            unknowns: &[usize],
            _knowns: &[usize],
            dv: &[f64],
            out: &mut [f64],
        ) -> Result<(), String> {
            // Every unknown is the sum of the knowns: enough to see the glue pass them on.
            if unknowns.contains(&by_name("tire_force_front").unwrap().slot) {
                return Err("tire_force_front is not differentiable here".into());
            }
            out.fill(dv.iter().sum());
            Ok(())
        }
    }

    pub(crate) type Inst = Instance<TestModel>;

    fn functions(sink: &Sink) -> fmi2CallbackFunctions {
        fmi2CallbackFunctions {
            logger: callback(),
            allocateMemory: None,
            freeMemory: None,
            stepFinished: None,
            componentEnvironment: sink as *const Sink as *mut _,
        }
    }

    fn guid() -> CString {
        CString::new(variables::GUID).unwrap()
    }

    fn new(sink: &Sink, interface: fmi2Type, logging_on: bool) -> Box<Inst> {
        let f = functions(sink);
        let g = guid();
        Inst::instantiate(
            Some(c"car"),
            interface,
            Some(&g),
            Some(c"file:///tmp/res"),
            Some(&f),
            logging_on,
        )
        .expect("instantiated")
    }

    fn cs(sink: &Sink) -> Box<Inst> {
        new(sink, CO_SIMULATION, false)
    }

    fn me(sink: &Sink) -> Box<Inst> {
        new(sink, MODEL_EXCHANGE, false)
    }

    fn messages(sink: &Sink) -> Vec<String> {
        sink.lock()
            .unwrap()
            .iter()
            .map(|r| r.message.clone())
            .collect()
    }

    pub(crate) fn last(sink: &Sink) -> Record {
        sink.lock().unwrap().last().cloned().expect("a log record")
    }

    fn vr(name: &str) -> u32 {
        by_name(name).unwrap().value_reference
    }

    pub(crate) fn get1(i: &mut Inst, name: &str) -> f64 {
        let mut out = [f64::NAN];
        i.get_real(Some(&[vr(name)]), Some(&mut out)).unwrap();
        out[0]
    }

    pub(crate) fn initialised_cs(sink: &Sink) -> Box<Inst> {
        let mut i = cs(sink);
        i.setup_experiment(0.0, Some(1.0)).unwrap();
        i.enter_initialization_mode().unwrap();
        i.exit_initialization_mode().unwrap();
        i
    }

    #[test]
    fn instantiate_copies_name_and_resolves_resources() {
        let sink = Sink::default();
        let i = new(&sink, CO_SIMULATION, true);
        assert_eq!(i.interface(), Interface::CoSimulation);
        assert_eq!(i.state(), State::Instantiated);
        assert_eq!(i.model().resources, Some(PathBuf::from("/tmp/res")));
        let r = last(&sink);
        assert_eq!(r.instance, "car");
        assert!(
            r.message
                .contains("Co-Simulation instance, resources /tmp/res"),
            "{r:?}"
        );
    }

    #[test]
    fn instantiate_rejects_wrong_guid_with_a_log_line() {
        let sink = Sink::default();
        let f = functions(&sink);
        let got = Inst::instantiate(Some(c"car"), 1, Some(c"{nope}"), None, Some(&f), false);
        assert!(got.is_none());
        let r = last(&sink);
        assert_eq!(r.status, ERROR);
        assert_eq!(
            r.message,
            format!(
                "fmi2Instantiate: GUID mismatch: expected {}, got {{nope}}",
                variables::GUID
            )
        );
    }

    #[test]
    fn instantiate_rejects_missing_name_type_guid_and_callbacks() {
        let sink = Sink::default();
        let f = functions(&sink);
        let g = guid();
        assert!(Inst::instantiate(None, 1, Some(&g), None, Some(&f), false).is_none());
        assert!(Inst::instantiate(Some(c""), 1, Some(&g), None, Some(&f), false).is_none());
        assert!(Inst::instantiate(Some(c"a"), 7, Some(&g), None, Some(&f), false).is_none());
        assert!(Inst::instantiate(Some(c"a"), 1, None, None, Some(&f), false).is_none());
        assert_eq!(
            messages(&sink),
            [
                "fmi2Instantiate: instanceName is NULL or empty",
                "fmi2Instantiate: instanceName is NULL or empty",
                "fmi2Instantiate: unknown fmuType 7",
                "fmi2Instantiate: fmuGUID is NULL",
            ]
        );
        assert!(Inst::instantiate(Some(c"a"), 1, Some(&g), None, None, false).is_none());
        let no_logger = fmi2CallbackFunctions { logger: None, ..f };
        assert!(
            Inst::instantiate(Some(c"a"), 1, Some(&g), None, Some(&no_logger), false).is_none()
        );
    }

    #[test]
    fn bad_resource_location_is_a_logged_error_not_a_refusal() {
        let sink = Sink::default();
        let f = functions(&sink);
        let g = guid();
        let i = Inst::instantiate(Some(c"a"), 1, Some(&g), Some(c"http://x/r"), Some(&f), true)
            .unwrap();
        assert_eq!(i.model().resources, None);
        let first = sink.lock().unwrap()[0].clone();
        assert_eq!(first.status, ERROR);
        assert!(first.message.contains("scheme \"http\""), "{first:?}");
    }

    #[test]
    fn co_simulation_steps_land_exactly_on_the_communication_points() {
        let sink = Sink::default();
        let mut i = initialised_cs(&sink);
        assert_eq!(i.state(), State::StepComplete);
        let h = 0.001;
        for n in 0..1000 {
            // The host's clock: n·h, not a running sum.
            let t = n as f64 * h;
            i.do_step(t, h).unwrap();
            assert_eq!(i.model().time, t + h);
        }
        assert!(messages(&sink).is_empty(), "{:?}", messages(&sink));
    }

    #[test]
    fn do_step_checks_its_arguments_and_keeps_the_state() {
        let sink = Sink::default();
        let mut i = initialised_cs(&sink);
        assert_eq!(i.do_step(0.1, 0.01), Err(ERROR));
        assert_eq!(
            last(&sink).message,
            "fmi2DoStep: currentCommunicationPoint 0.1 is not the current time 0"
        );
        assert_eq!(i.do_step(0.0, 0.0), Err(ERROR));
        assert!(last(&sink).message.contains("h = 0 at t = 0"));
        assert_eq!(i.do_step(0.0, f64::NAN), Err(ERROR));
        i.do_step(0.0, 0.4).unwrap();
        i.do_step(0.4, 0.4).unwrap();
        assert_eq!(i.do_step(0.8, 0.2 + 1e-6), Err(ERROR));
        assert!(
            last(&sink).message.contains("past stopTime 1"),
            "{:?}",
            last(&sink)
        );
        assert_eq!(i.state(), State::StepComplete);
        // Rounding noise beyond the stop time is fine.
        i.do_step(0.8, 0.2 * (1.0 + 1e-14)).unwrap();
        assert!(i.time > 1.0);
    }

    #[test]
    fn a_failing_step_enters_error_and_reset_recovers() {
        let sink = Sink::default();
        let mut i = initialised_cs(&sink);
        assert_eq!(i.do_step(0.0, 0.75), Err(ERROR));
        assert_eq!(i.state(), State::Error);
        assert_eq!(
            last(&sink).message,
            "fmi2DoStep: at t = 0 with h = 0.75: step 0.75 too long"
        );
        // Inspection still works, stepping does not.
        assert!(get1(&mut i, "body_heave").is_finite());
        assert_eq!(i.do_step(0.0, 0.1), Err(ERROR));
        assert_eq!(last(&sink).message, "fmi2DoStep called in state Error");
        i.reset().unwrap();
        assert_eq!(i.state(), State::Instantiated);
        assert!(!i.model().initialized);
    }

    #[test]
    fn first_step_is_at_the_start_time() {
        let sink = Sink::default();
        let mut i = cs(&sink);
        i.setup_experiment(2.0, None).unwrap();
        i.enter_initialization_mode().unwrap();
        assert_eq!(i.model().time, 2.0);
        i.exit_initialization_mode().unwrap();
        assert_eq!(i.do_step(0.0, 0.1), Err(ERROR));
        i.do_step(2.0, 0.1).unwrap();
        let mut t = 0.0;
        i.get_real_status(LAST_SUCCESSFUL_TIME, Some(&mut t))
            .unwrap();
        assert_eq!(t, 2.1);
    }

    #[test]
    fn setup_experiment_validates_times() {
        let sink = Sink::default();
        let mut i = cs(&sink);
        assert_eq!(i.setup_experiment(1.0, Some(0.5)), Err(ERROR));
        assert_eq!(i.setup_experiment(f64::INFINITY, None), Err(ERROR));
        i.setup_experiment(1.0, Some(1.0)).unwrap();
    }

    #[test]
    fn exit_initialization_failure_is_logged_and_enters_error() {
        let sink = Sink::default();
        let mut i = cs(&sink);
        i.set_string(Some(&[vr("road_table")]), Some(&[Some(c"missing.csv")]))
            .unwrap();
        i.enter_initialization_mode().unwrap();
        assert_eq!(i.exit_initialization_mode(), Err(ERROR));
        assert_eq!(i.state(), State::Error);
        let r = last(&sink);
        assert_eq!(r.category, "logStatusError");
        assert_eq!(
            r.message,
            "fmi2ExitInitializationMode: road_table 'missing.csv': cannot read it"
        );
    }

    #[test]
    fn calls_in_the_wrong_state_are_refused_and_logged() {
        let sink = Sink::default();
        let mut i = cs(&sink);
        assert_eq!(i.do_step(0.0, 0.1), Err(ERROR));
        assert_eq!(
            last(&sink).message,
            "fmi2DoStep called in state Instantiated"
        );
        assert_eq!(i.exit_initialization_mode(), Err(ERROR));
        assert_eq!(
            last(&sink).message,
            "fmi2ExitInitializationMode called in state Instantiated"
        );
        let mut out = [0.0];
        assert_eq!(i.get_real(Some(&[1]), Some(&mut out)), Err(ERROR));
        assert_eq!(
            last(&sink).message,
            "fmi2GetReal called in state Instantiated"
        );
        assert_eq!(i.set_time(1.0), Err(ERROR));
        assert!(
            last(&sink)
                .message
                .contains("fmi2SetTime is not available in Co-Simulation")
        );
        assert_eq!(i.state(), State::Instantiated);
    }

    #[test]
    fn the_index_finds_every_variable_by_family_and_nothing_else() {
        let index = VariableIndex::new();
        for v in VARIABLES.iter() {
            let found = index.find(v.kind, v.value_reference).map(|f| f.name);
            assert_eq!(found, Some(v.name), "{} ({:?})", v.name, v.kind);
        }
        // Enumerations share the Integer functions' family.
        let mode = by_name("damper_mode").unwrap();
        assert_eq!(
            index
                .find(Kind::Integer, mode.value_reference)
                .map(|v| v.name),
            Some("damper_mode")
        );
        assert!(index.find(Kind::Real, mode.value_reference).is_none());
        assert!(index.find(Kind::Boolean, 0).is_none());
        assert!(index.find(Kind::Real, u32::MAX).is_none());
        // The tables are indexed by reference: they stay small only while the references
        // do (a few per variable; the generated table numbers them densely).
        let slots: usize = index.families.iter().map(Vec::len).sum();
        assert!(slots <= 8 * VARIABLES.len(), "{slots} slots");
    }

    #[test]
    fn unknown_and_mistyped_value_references_name_the_problem() {
        let sink = Sink::default();
        let mut i = initialised_cs(&sink);
        let mut out = [0.0];
        assert_eq!(i.get_real(Some(&[9999]), Some(&mut out)), Err(ERROR));
        assert_eq!(
            last(&sink).message,
            "fmi2GetReal: unknown value reference 9999 for type Real"
        );
        assert_eq!(
            i.set_real(Some(&[vr("damper_mode")]), Some(&[1.0])),
            Err(ERROR)
        );
        assert_eq!(
            last(&sink).message,
            "fmi2SetReal: value reference 100 is not a Real variable; it is damper_mode (Integer)"
        );
        let mut n = [0];
        i.get_integer(Some(&[vr("damper_mode")]), Some(&mut n))
            .unwrap();
        assert_eq!(n, [3]);
    }

    #[test]
    fn null_arrays_are_errors_but_empty_calls_are_fine() {
        let sink = Sink::default();
        let mut i = initialised_cs(&sink);
        assert_eq!(i.get_real(None, Some(&mut [0.0])), Err(ERROR));
        assert_eq!(last(&sink).message, "fmi2GetReal: vr[] is NULL");
        assert_eq!(i.set_real(Some(&[1]), None), Err(ERROR));
        assert_eq!(last(&sink).message, "fmi2SetReal: value[] is NULL");
        i.get_real(Some(&[]), Some(&mut [])).unwrap();
    }

    #[test]
    fn setting_computed_variables_or_time_is_refused() {
        let sink = Sink::default();
        let mut i = initialised_cs(&sink);
        assert_eq!(
            i.set_real(Some(&[vr("tire_force_front")]), Some(&[1.0])),
            Err(ERROR)
        );
        assert!(
            last(&sink)
                .message
                .contains("tire_force_front (vr 48) is an output")
        );
        assert_eq!(
            i.set_real(Some(&[vr("body_heave")]), Some(&[1.0])),
            Err(ERROR)
        );
        assert_eq!(i.set_real(Some(&[vr("time")]), Some(&[1.0])), Err(ERROR));
        assert!(
            last(&sink)
                .message
                .contains("time (vr 0) is the independent variable")
        );
        assert_eq!(i.state(), State::StepComplete);
    }

    #[test]
    fn invalid_values_are_logged_and_keep_the_state() {
        let sink = Sink::default();
        let mut i = initialised_cs(&sink);
        let m = vr("sprung_mass");
        assert_eq!(i.set_real(Some(&[m]), Some(&[-1.0])), Err(ERROR));
        let r = last(&sink);
        assert_eq!((r.status, r.category.as_str()), (ERROR, "logStatusError"));
        assert_eq!(r.message, "fmi2SetReal: sprung_mass must be > 0, got -1");
        assert_eq!(i.state(), State::StepComplete);
        i.set_real(Some(&[m]), Some(&[1500.0])).unwrap();
        assert_eq!(get1(&mut i, "sprung_mass"), 1500.0);
        assert_eq!(
            i.set_integer(Some(&[vr("damper_mode")]), Some(&[9])),
            Err(ERROR)
        );
        assert_eq!(
            last(&sink).message,
            "fmi2SetInteger: damper_mode 9 is not 1, 2 or 3"
        );
    }

    #[test]
    fn model_messages_go_to_log_events_when_enabled() {
        let sink = Sink::default();
        let mut i = cs(&sink);
        i.enter_initialization_mode().unwrap();
        i.exit_initialization_mode().unwrap();
        assert!(messages(&sink).is_empty(), "logging is off");
        i.set_debug_logging(true, Some(&[Some(c"logEvents")]))
            .unwrap();
        i.set_real(Some(&[vr("sprung_mass")]), Some(&[1600.0]))
            .unwrap();
        let r = last(&sink);
        assert_eq!((r.status, r.category.as_str()), (OK, "logEvents"));
        assert_eq!(
            r.message,
            format!("retuned slot {}", by_name("sprung_mass").unwrap().slot)
        );
    }

    #[test]
    fn set_debug_logging_rejects_unknown_categories() {
        let sink = Sink::default();
        let mut i = cs(&sink);
        assert_eq!(
            i.set_debug_logging(true, Some(&[Some(c"logFoo")])),
            Err(ERROR)
        );
        assert!(
            last(&sink)
                .message
                .starts_with("fmi2SetDebugLogging: unknown log category \"logFoo\"")
        );
        assert_eq!(i.set_debug_logging(true, None), Err(ERROR));
        i.set_debug_logging(true, Some(&[])).unwrap();
    }

    #[test]
    fn strings_round_trip_and_stay_valid_until_the_next_get_string() {
        let sink = Sink::default();
        let mut i = cs(&sink);
        let road = vr("road_table");
        i.set_string(Some(&[road]), Some(&[Some(c"other road.csv")]))
            .unwrap();
        i.enter_initialization_mode().unwrap();
        let mut out = [std::ptr::null(); 2];
        i.get_string(Some(&[road, road]), Some(&mut out)).unwrap();
        // SAFETY: valid until the next fmi2GetString.
        let got = unsafe { [CStr::from_ptr(out[0]), CStr::from_ptr(out[1])] };
        assert_eq!(got, [c"other road.csv", c"other road.csv"]);
        assert_eq!(i.set_string(Some(&[road]), Some(&[None])), Err(ERROR));
        assert!(last(&sink).message.contains("a value[] entry is NULL"));
    }

    #[test]
    fn fixed_parameters_are_frozen_after_initialisation() {
        let sink = Sink::default();
        let mut i = initialised_cs(&sink);
        assert_eq!(
            i.set_string(Some(&[vr("road_table")]), Some(&[Some(c"x.csv")])),
            Err(ERROR)
        );
        assert!(
            last(&sink)
                .message
                .contains("road_table (vr 200) is a fixed parameter")
        );
    }

    #[test]
    fn model_exchange_loop() {
        let sink = Sink::default();
        let mut i = me(&sink);
        let mut nominals = [0.0; 2];
        i.get_nominals(Some(&mut nominals), 2).unwrap();
        assert_eq!(nominals, [1.0, 1.0]);
        i.setup_experiment(0.0, None).unwrap();
        i.enter_initialization_mode().unwrap();
        i.exit_initialization_mode().unwrap();
        assert_eq!(i.state(), State::EventMode);
        let mut info = fmi2EventInfo {
            newDiscreteStatesNeeded: 1,
            valuesOfContinuousStatesChanged: 1,
            ..Default::default()
        };
        i.new_discrete_states(Some(&mut info)).unwrap();
        assert_eq!(info.newDiscreteStatesNeeded, 0);
        assert_eq!(info.valuesOfContinuousStatesChanged, 0);
        assert_eq!(info.nextEventTimeDefined, 0);
        i.enter_continuous_time_mode().unwrap();
        // Explicit Euler on the oscillator through the ABI-level calls.
        let (mut x, mut dx) = ([0.0; 2], [0.0; 2]);
        i.get_continuous_states(Some(&mut x), 2).unwrap();
        assert_eq!(x, [1.0, 0.0]);
        let h = 0.01;
        for n in 1..=100 {
            i.get_derivatives(Some(&mut dx), 2).unwrap();
            i.set_time(n as f64 * h).unwrap();
            x = [x[0] + h * dx[0], x[1] + h * dx[1]];
            i.set_continuous_states(Some(&x), 2).unwrap();
            let (mut enter, mut stop) = (1, 1);
            i.completed_integrator_step(Some(&mut enter), Some(&mut stop))
                .unwrap();
            assert_eq!((enter, stop), (0, 0));
        }
        assert!((x[0] - 1f64.cos()).abs() < 0.01, "{x:?}");
        assert_eq!(i.model().time, 1.0);
        let mut z = [0.0];
        i.get_event_indicators(Some(&mut z), 1).unwrap();
        assert_eq!(z, [x[0]]);
        i.enter_event_mode().unwrap();
        i.terminate().unwrap();
        assert_eq!(i.state(), State::Terminated);
    }

    #[test]
    fn model_exchange_checks_vector_lengths_and_state() {
        let sink = Sink::default();
        let mut i = me(&sink);
        i.enter_initialization_mode().unwrap();
        i.exit_initialization_mode().unwrap();
        assert_eq!(i.set_continuous_states(Some(&[0.0; 2]), 2), Err(ERROR));
        assert_eq!(
            last(&sink).message,
            "fmi2SetContinuousStates called in state EventMode"
        );
        i.enter_continuous_time_mode().unwrap();
        assert_eq!(i.set_continuous_states(Some(&[0.0; 3]), 3), Err(ERROR));
        assert_eq!(
            last(&sink).message,
            "fmi2SetContinuousStates: nx = 3, this FMU has 2"
        );
        assert_eq!(i.get_derivatives(None, 2), Err(ERROR));
        assert_eq!(
            last(&sink).message,
            "fmi2GetDerivatives: derivatives[] is NULL"
        );
        assert_eq!(i.get_event_indicators(Some(&mut [0.0; 2]), 2), Err(ERROR));
        assert_eq!(i.set_time(f64::NAN), Err(ERROR));
        assert_eq!(i.do_step(0.0, 0.1), Err(ERROR));
        assert!(
            last(&sink)
                .message
                .contains("fmi2DoStep is not available in Model Exchange")
        );
        // Tunable parameters wait for Event Mode; inputs do not.
        assert_eq!(
            i.set_real(Some(&[vr("sprung_mass")]), Some(&[1.0])),
            Err(ERROR)
        );
        i.set_real(Some(&[vr("vehicle_speed")]), Some(&[5.0]))
            .unwrap();
        assert_eq!(
            i.set_integer(Some(&[vr("damper_mode")]), Some(&[1])),
            Err(ERROR)
        );
        assert_eq!(
            last(&sink).message,
            "fmi2SetInteger called in state ContinuousTimeMode"
        );
    }

    #[test]
    fn state_start_values_can_be_set_before_initialisation() {
        let sink = Sink::default();
        let mut i = cs(&sink);
        i.set_real(Some(&[vr("body_heave")]), Some(&[0.02]))
            .unwrap();
        i.enter_initialization_mode().unwrap();
        assert_eq!(get1(&mut i, "body_heave"), 0.02);
    }

    #[test]
    fn input_and_output_derivatives() {
        let sink = Sink::default();
        let mut i = initialised_cs(&sink);
        let speed = vr("vehicle_speed");
        i.set_real_input_derivatives(Some(&[speed]), Some(&[1]), Some(&[2.0]))
            .unwrap();
        assert_eq!(i.model().input_derivative, 2.0);
        let heave = vr("body_heave");
        assert_eq!(
            i.set_real_input_derivatives(Some(&[heave]), Some(&[1]), Some(&[2.0])),
            Err(ERROR)
        );
        assert_eq!(
            last(&sink).message,
            "fmi2SetRealInputDerivatives: body_heave (vr 28) is not an input"
        );
        assert_eq!(
            i.set_real_input_derivatives(Some(&[speed]), Some(&[0]), Some(&[2.0])),
            Err(ERROR)
        );
        assert_eq!(
            i.set_real_input_derivatives(Some(&[speed]), Some(&[2]), Some(&[2.0])),
            Err(ERROR)
        );
        assert_eq!(
            last(&sink).message,
            "fmi2SetRealInputDerivatives: order 2 not supported"
        );
        let mut d = [f64::NAN];
        i.get_real_output_derivatives(Some(&[heave]), Some(&[1]), Some(&mut d))
            .unwrap();
        assert_eq!(d, [0.0]);
        assert_eq!(
            i.get_real_output_derivatives(Some(&[speed]), Some(&[1]), Some(&mut d)),
            Err(ERROR)
        );
        assert!(
            last(&sink)
                .message
                .contains("vehicle_speed (vr 26) is not an output")
        );
    }

    #[test]
    fn status_functions() {
        let sink = Sink::default();
        let mut i = initialised_cs(&sink);
        i.set_debug_logging(true, Some(&[])).unwrap();
        let mut s = OK;
        assert_eq!(i.get_status(DO_STEP_STATUS, Some(&mut s)), Err(DISCARD));
        let r = last(&sink);
        assert_eq!(
            (r.status, r.category.as_str()),
            (DISCARD, "logStatusDiscard")
        );
        assert!(
            r.message
                .starts_with("fmi2GetStatus: fmi2DoStepStatus is not available")
        );
        let mut b = 1;
        i.get_boolean_status(TERMINATED, Some(&mut b)).unwrap();
        assert_eq!(b, 0);
        let mut p = std::ptr::null();
        assert_eq!(
            i.get_string_status(PENDING_STATUS, Some(&mut p)),
            Err(DISCARD)
        );
        assert_eq!(
            i.get_integer_status(DO_STEP_STATUS, Some(&mut 0)),
            Err(DISCARD)
        );
        assert_eq!(i.get_real_status(17, Some(&mut 0.0)), Err(ERROR));
        assert_eq!(i.get_real_status(LAST_SUCCESSFUL_TIME, None), Err(ERROR));
        i.terminate().unwrap();
        i.get_real_status(LAST_SUCCESSFUL_TIME, Some(&mut 0.0))
            .unwrap();
    }

    #[test]
    fn unsupported_functions_log_and_fail() {
        let sink = Sink::default();
        let i = initialised_cs(&sink);
        assert_eq!(i.cancel_step(), Err(ERROR));
        assert!(last(&sink).message.contains("no step in progress"));
    }

    #[test]
    fn directional_derivatives_check_unknowns_and_knowns() {
        let sink = Sink::default();
        let mut i = initialised_cs(&sink);
        let (heave, speed, moment) = (vr("body_heave"), vr("vehicle_speed"), vr("pitch_moment"));
        let mut out = [0.0; 2];
        let dd = |i: &mut Inst, u: &[u32], k: &[u32], out: &mut [f64]| {
            let dv = vec![1.5; k.len()];
            i.get_directional_derivative(Some(u), Some(k), Some(&dv), Some(out))
        };
        dd(
            &mut i,
            &[heave, vr("body_heave_acceleration")],
            &[speed, moment],
            &mut out,
        )
        .unwrap();
        assert_eq!(out, [3.0, 3.0]);
        assert_eq!(
            dd(&mut i, &[vr("sprung_mass")], &[speed], &mut out[..1]),
            Err(ERROR)
        );
        assert_eq!(
            last(&sink).message,
            "fmi2GetDirectionalDerivative: unknown sprung_mass (vr 1) is neither an output nor a \
             state derivative"
        );
        assert_eq!(dd(&mut i, &[heave], &[heave], &mut out[..1]), Err(ERROR));
        assert_eq!(
            last(&sink).message,
            "fmi2GetDirectionalDerivative: known body_heave (vr 28) is not an input (states are \
             knowns in Model Exchange only)"
        );
        assert_eq!(dd(&mut i, &[9999], &[speed], &mut out[..1]), Err(ERROR));
        assert!(last(&sink).message.contains("unknown value reference 9999"));
        let tire = vr("tire_force_front");
        assert_eq!(dd(&mut i, &[tire], &[speed], &mut out[..1]), Err(ERROR));
        assert_eq!(
            last(&sink).message,
            "fmi2GetDirectionalDerivative: tire_force_front is not differentiable here"
        );
        assert_eq!(
            i.get_directional_derivative(Some(&[heave]), None, Some(&[]), Some(&mut out[..1])),
            Err(ERROR)
        );
        assert_eq!(
            last(&sink).message,
            "fmi2GetDirectionalDerivative: vKnown_ref[] is NULL"
        );
        // Model Exchange: states are knowns, by the state variables' references; the state
        // derivatives (here a local) are unknowns.
        let mut i = me(&sink);
        i.enter_initialization_mode().unwrap();
        i.exit_initialization_mode().unwrap();
        let der = vr("wheel_acceleration_front");
        dd(&mut i, &[der], &[heave, speed], &mut out[..1]).unwrap();
        assert_eq!(out[0], 3.0);
        assert_eq!(
            dd(&mut i, &[heave], &[vr("sprung_mass")], &mut out[..1]),
            Err(ERROR)
        );
        assert_eq!(
            last(&sink).message,
            "fmi2GetDirectionalDerivative: known sprung_mass (vr 1) is not an input or a \
             continuous state"
        );
        let mut i = cs(&sink);
        assert_eq!(dd(&mut i, &[heave], &[speed], &mut out[..1]), Err(ERROR));
        assert!(last(&sink).message.contains("called in state Instantiated"));
    }

    #[test]
    fn a_panic_makes_the_instance_fatal() {
        let sink = Sink::default();
        let mut i = initialised_cs(&sink);
        let payload = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            let _ = i.do_step(0.0, 0.25);
        }))
        .unwrap_err();
        assert_eq!(i.panicked(Function::DoStep, payload.as_ref()), FATAL);
        assert_eq!(i.state(), State::Fatal);
        let r = last(&sink);
        assert_eq!((r.status, r.category.as_str()), (FATAL, "logStatusFatal"));
        assert_eq!(
            r.message,
            "fmi2DoStep: internal error (boom); the instance is unusable, free it"
        );
        assert_eq!(i.reset(), Err(ERROR));
    }

    #[test]
    fn instances_are_send() {
        fn send<T: Send>() {}
        send::<Inst>();
    }
}
