//! Runs one simulation case through the packaged .fmu with the `fmi` importer (Co-Simulation),
//! exactly as an FMI host would: nothing here links the model crate.

use crate::Result;
use fmi::fmi2::import::Fmi2Import;
use fmi::fmi2::instance::{CoSimulation, Common};
use fmi::traits::{FmiImport, FmiInstance};
use std::path::Path;

/// Outputs every run records, in CSV column order.
pub const SIGNALS: [&str; 18] = [
    "body_heave",
    "body_pitch",
    "body_heave_acceleration",
    "body_pitch_acceleration",
    "wheel_displacement_front",
    "wheel_displacement_rear",
    "suspension_deflection_front",
    "suspension_deflection_rear",
    "tire_force_front",
    "tire_force_rear",
    "tire_load_front",
    "tire_load_rear",
    "actuator_force_front",
    "actuator_force_rear",
    "equivalent_damping_front",
    "equivalent_damping_rear",
    "road_height_front",
    "road_height_rear",
];

/// Outputs recorded when the FMU has them (the comfort figures came later in the interface).
pub const OPTIONAL_SIGNALS: [&str; 4] = [
    "rms_heave_acceleration",
    "weighted_heave_acceleration",
    "weighted_rms_heave_acceleration",
    "vibration_dose_value",
];

/// The `damper_mode` enumeration (values as in modelDescription.xml).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DamperMode {
    /// Passive spring and damper only.
    Passive = 1,
    /// Self-tuning demand projected onto a dissipative damper.
    SemiActive = 2,
    /// Active preview LQR.
    SelfTuning = 3,
}

impl DamperMode {
    /// All modes, in enumeration order.
    pub const ALL: [DamperMode; 3] = [Self::Passive, Self::SemiActive, Self::SelfTuning];

    /// The enumeration item name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Passive => "passive",
            Self::SemiActive => "semi_active",
            Self::SelfTuning => "self_tuning",
        }
    }
}

/// One simulation: a damper mode at a constant speed.
#[derive(Debug, Clone, Copy)]
pub struct Case {
    /// Damper law.
    pub mode: DamperMode,
    /// Vehicle speed in m/s, held constant.
    pub speed: f64,
    /// End time in s (start is 0).
    pub stop_time: f64,
    /// Communication step in s.
    pub step: f64,
}

/// Recorded outputs at every communication point, column-major.
#[derive(Debug, Clone)]
pub struct Series {
    /// Communication points, starting at 0.
    pub time: Vec<f64>,
    /// Signal names, one per column.
    pub names: Vec<&'static str>,
    /// One column per name, each as long as `time`.
    pub columns: Vec<Vec<f64>>,
}

impl Series {
    /// The column of `name`, or None when the FMU does not have that output.
    pub fn get(&self, name: &str) -> Option<&[f64]> {
        let i = self.names.iter().position(|n| *n == name)?;
        Some(&self.columns[i])
    }

    /// The column of `name`; panics on a name that was not recorded (a bug in the caller).
    pub fn column(&self, name: &str) -> &[f64] {
        let i = self
            .names
            .iter()
            .position(|n| *n == name)
            .unwrap_or_else(|| panic!("signal {name} was not recorded"));
        &self.columns[i]
    }
}

/// A value a run sets before initialisation, by the variable's FMI type.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    /// An FMI `Real`, set with fmi2SetReal.
    Real(f64),
    /// An FMI `Integer`, set with fmi2SetInteger.
    Integer(i32),
}

/// One start value of a run: a value reference and what to set it to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Start {
    /// Value reference of the parameter or input.
    pub vr: u32,
    /// The value, typed as the variable is.
    pub value: Value,
}

/// The Co-Simulation instance type of the importer.
pub type Instance = fmi::fmi2::instance::InstanceCS;

/// An extracted .fmu with the value references the runs need.
pub struct Runner {
    import: Fmi2Import,
    names: Vec<&'static str>,
    outputs: Vec<u32>,
    vehicle_speed: u32,
    damper_mode: u32,
}

impl Runner {
    /// Extracts the .fmu once and looks up every value reference by name; records
    /// [`SIGNALS`] and those of [`OPTIONAL_SIGNALS`] the FMU has.
    pub fn new(fmu: &Path) -> Result<Self> {
        Self::recording(fmu, &SIGNALS, &OPTIONAL_SIGNALS)
    }

    /// Like [`Runner::new`], recording only `signals` (each must exist) and those of
    /// `optional` the FMU has.
    pub fn recording(
        fmu: &Path,
        signals: &[&'static str],
        optional: &[&'static str],
    ) -> Result<Self> {
        let import: Fmi2Import = fmi::import::from_path(fmu)
            .map_err(|e| format!("cannot import {}: {e}", fmu.display()))?;
        let md = import.model_description();
        let vr = |name: &str| -> Result<u32> {
            md.model_variable_by_name(name)
                .map(|v| v.value_reference)
                .map_err(|e| format!("{}: {e}", fmu.display()).into())
        };
        let mut names: Vec<&'static str> = signals.to_vec();
        names.extend(
            optional
                .iter()
                .filter(|n| md.model_variable_by_name(n).is_ok()),
        );
        let outputs = names.iter().map(|n| vr(n)).collect::<Result<Vec<_>>>()?;
        Ok(Self {
            vehicle_speed: vr("vehicle_speed")?,
            damper_mode: vr("damper_mode")?,
            import,
            names,
            outputs,
        })
    }

    /// A fresh Co-Simulation instance called `name` (logging on, so errors reach stderr).
    pub fn instantiate(&self, name: &str) -> Result<Instance> {
        self.import
            .instantiate_cs(name, false, true)
            .map_err(|e| format!("{name}: fmi2Instantiate failed: {e}").into())
    }

    /// Runs one case in Co-Simulation on a fresh instance and returns the outputs at every
    /// communication point.
    pub fn run(&self, case: &Case) -> Result<Series> {
        self.run_with(case, &[])
    }

    /// [`Runner::run`] with further start values by variable name (e.g. a generated road),
    /// set after the case's own, before initialisation.
    pub fn run_with(&self, case: &Case, extra: &[(&str, Value)]) -> Result<Series> {
        let label = format!("{} at {:.1} m/s", case.mode.name(), case.speed);
        let md = self.import.model_description();
        let mut starts = vec![
            Start {
                vr: self.damper_mode,
                value: Value::Integer(case.mode as i32),
            },
            Start {
                vr: self.vehicle_speed,
                value: Value::Real(case.speed),
            },
        ];
        for &(name, value) in extra {
            let vr = md
                .model_variable_by_name(name)
                .map(|v| v.value_reference)
                .map_err(|e| format!("{label}: {name}: {e}"))?;
            starts.push(Start { vr, value });
        }
        let mut inst = self.instantiate(case.mode.name())?;
        self.simulate(&mut inst, &label, &starts, case.stop_time, case.step)
    }

    /// Runs `inst` (freshly instantiated or reset) from 0 to `stop_time` in steps of `step`
    /// (s), setting `starts` in their order before fmi2SetupExperiment, and returns the
    /// outputs at every communication point. `label` names the run in errors.
    pub fn simulate(
        &self,
        inst: &mut Instance,
        label: &str,
        starts: &[Start],
        stop_time: f64,
        step: f64,
    ) -> Result<Series> {
        if !(step > 0.0 && stop_time > 0.0) {
            return Err(
                format!("{label}: step {step} s and stop time {stop_time} s must be > 0").into(),
            );
        }
        let ctx = |what: &str, t: f64, e: fmi::fmi2::Fmi2Error| -> crate::Error {
            let why = take_fmu_messages();
            let why = if why.is_empty() {
                String::new()
            } else {
                format!(" ({})", why.join("; "))
            };
            format!("{label}: {what} at t = {t} s returned {e:?}{why}").into()
        };
        // Only this run's messages may explain its error.
        take_fmu_messages();
        for s in starts {
            match s.value {
                Value::Integer(v) => inst
                    .set_integer(&[s.vr], &[v])
                    .map_err(|e| ctx(&format!("fmi2SetInteger(vr {})", s.vr), 0.0, e))?,
                Value::Real(v) => inst
                    .set_real(&[s.vr], &[v])
                    .map_err(|e| ctx(&format!("fmi2SetReal(vr {})", s.vr), 0.0, e))?,
            };
        }
        // FmiInstance's version also calls fmi2SetupExperiment with the stop time.
        FmiInstance::enter_initialization_mode(inst, None, 0.0, Some(stop_time))
            .map_err(|e| ctx("fmi2EnterInitializationMode", 0.0, e))?;
        Common::exit_initialization_mode(inst)
            .map_err(|e| ctx("fmi2ExitInitializationMode", 0.0, e))?;

        let n = steps(stop_time, step);
        let mut series = Series {
            time: Vec::with_capacity(n + 1),
            names: self.names.clone(),
            // Not `vec![Vec::with_capacity(n + 1); len]`: its clones would come without the
            // capacity and grow by doubling, copying each column a dozen times a run.
            columns: (0..self.names.len())
                .map(|_| Vec::with_capacity(n + 1))
                .collect(),
        };
        let mut values = vec![0.0; self.outputs.len()];
        let mut record = |inst: &mut Instance, t: f64| -> Result<()> {
            inst.get_real(&self.outputs, &mut values)
                .map_err(|e| ctx("fmi2GetReal", t, e))?;
            series.time.push(t);
            for (col, v) in series.columns.iter_mut().zip(&values) {
                col.push(*v);
            }
            Ok(())
        };
        record(inst, 0.0)?;
        for k in 0..n {
            let (t, t_next) = (
                communication_point(stop_time, n, k),
                communication_point(stop_time, n, k + 1),
            );
            inst.do_step(t, t_next - t, true)
                .map_err(|e| ctx("fmi2DoStep", t, e))?;
            record(inst, t_next)?;
        }
        Common::terminate(inst).map_err(|e| ctx("fmi2Terminate", stop_time, e))?;
        Ok(series)
    }
}

/// Number of communication steps of a run of `stop_time` s at about `step` s (at least one).
pub fn steps(stop_time: f64, step: f64) -> usize {
    (stop_time / step).round().max(1.0) as usize
}

/// Communication point `k` of `n` up to `stop_time` (s): computed from k, not accumulated, so
/// the last step lands exactly on stop_time (sweep/fmpy_run.py computes the same).
pub fn communication_point(stop_time: f64, n: usize, k: usize) -> f64 {
    stop_time * k as f64 / n as f64
}

// The sweep shares one Runner between threads (each makes its own instance): keep it Sync.
const _: fn() = || {
    fn sync<T: Sync>() {}
    sync::<Runner>();
};

/// Prints the FMU's warnings and errors, which `fmi` hands to the `log` crate.
struct StderrLogger;

impl log::Log for StderrLogger {
    fn enabled(&self, metadata: &log::Metadata) -> bool {
        metadata.level() <= log::Level::Warn
    }

    fn log(&self, record: &log::Record) {
        if self.enabled(record.metadata()) {
            eprintln!("[{} {}] {}", record.target(), record.level(), record.args());
            // The FMU logs from inside the FMI call, on the calling thread: keep the message
            // there so the caller's error can say why.
            let text = record.args().to_string();
            FMU_MESSAGES.with_borrow_mut(|m| {
                if m.len() == KEPT_MESSAGES {
                    m.remove(0);
                }
                m.push(text);
            });
        }
    }

    fn flush(&self) {}
}

static LOGGER: StderrLogger = StderrLogger;

/// Most FMU messages kept per thread between two [`take_fmu_messages`].
const KEPT_MESSAGES: usize = 4;

thread_local! {
    /// The FMU's latest warnings and errors on this thread (with [`init_logging`] only).
    static FMU_MESSAGES: std::cell::RefCell<Vec<String>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// The FMU's warnings and errors logged on this thread since the last call, oldest first.
pub fn take_fmu_messages() -> Vec<String> {
    FMU_MESSAGES.with_borrow_mut(std::mem::take)
}

/// Routes FMU log messages to stderr; call once before instantiating.
pub fn init_logging() {
    // Err only when a logger is already set, which is then just as good.
    let _ = log::set_logger(&LOGGER);
    log::set_max_level(log::LevelFilter::Warn);
}
