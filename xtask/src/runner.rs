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

/// Start values a run sets beyond its [`Case`], by variable name.
#[derive(Debug, Clone, Default)]
pub struct Start {
    /// Integer parameters.
    pub integers: Vec<(&'static str, i32)>,
    /// Real parameters.
    pub reals: Vec<(&'static str, f64)>,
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

/// An extracted .fmu with the value references the runs need.
pub struct Runner {
    import: Fmi2Import,
    names: Vec<&'static str>,
    outputs: Vec<u32>,
    vehicle_speed: u32,
    damper_mode: u32,
}

impl Runner {
    /// Extracts the .fmu once and looks up every value reference by name.
    pub fn new(fmu: &Path) -> Result<Self> {
        let import: Fmi2Import = fmi::import::from_path(fmu)
            .map_err(|e| format!("cannot import {}: {e}", fmu.display()))?;
        let md = import.model_description();
        let vr = |name: &str| -> Result<u32> {
            md.model_variable_by_name(name)
                .map(|v| v.value_reference)
                .map_err(|e| format!("{}: {e}", fmu.display()).into())
        };
        let mut names: Vec<&'static str> = SIGNALS.to_vec();
        names.extend(
            OPTIONAL_SIGNALS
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

    /// Runs one case in Co-Simulation and returns the outputs at every communication point.
    pub fn run(&self, case: &Case) -> Result<Series> {
        self.run_with(case, &Start::default())
    }

    /// [`Runner::run`] with further start values (e.g. a generated road) set before
    /// initialisation.
    pub fn run_with(&self, case: &Case, start: &Start) -> Result<Series> {
        if !(case.step > 0.0 && case.stop_time > 0.0) {
            return Err(format!("bad case {case:?}: step and stop time must be > 0").into());
        }
        let label = format!("{} at {:.1} m/s", case.mode.name(), case.speed);
        let ctx = |what: &str, t: f64, e: fmi::fmi2::Fmi2Error| -> crate::Error {
            format!("{label}: {what} at t = {t} s returned {e:?}").into()
        };
        let mut inst = self
            .import
            .instantiate_cs(case.mode.name(), false, true)
            .map_err(|e| format!("{label}: fmi2Instantiate failed: {e}"))?;
        inst.set_integer(&[self.damper_mode], &[case.mode as i32])
            .map_err(|e| ctx("fmi2SetInteger(damper_mode)", 0.0, e))?;
        inst.set_real(&[self.vehicle_speed], &[case.speed])
            .map_err(|e| ctx("fmi2SetReal(vehicle_speed)", 0.0, e))?;
        let md = self.import.model_description();
        let vr = |name: &str| {
            md.model_variable_by_name(name)
                .map(|v| v.value_reference)
                .map_err(|e| format!("{label}: {name}: {e}"))
        };
        for &(name, value) in &start.integers {
            inst.set_integer(&[vr(name)?], &[value])
                .map_err(|e| ctx(&format!("fmi2SetInteger({name})"), 0.0, e))?;
        }
        for &(name, value) in &start.reals {
            inst.set_real(&[vr(name)?], &[value])
                .map_err(|e| ctx(&format!("fmi2SetReal({name})"), 0.0, e))?;
        }
        // FmiInstance's version also calls fmi2SetupExperiment with the stop time.
        FmiInstance::enter_initialization_mode(&mut inst, None, 0.0, Some(case.stop_time))
            .map_err(|e| ctx("fmi2EnterInitializationMode", 0.0, e))?;
        Common::exit_initialization_mode(&mut inst)
            .map_err(|e| ctx("fmi2ExitInitializationMode", 0.0, e))?;

        let n = (case.stop_time / case.step).round().max(1.0) as usize;
        let mut series = Series {
            time: Vec::with_capacity(n + 1),
            names: self.names.clone(),
            columns: vec![Vec::with_capacity(n + 1); self.names.len()],
        };
        let mut values = vec![0.0; self.outputs.len()];
        let mut record = |inst: &mut fmi::fmi2::instance::InstanceCS, t: f64| -> Result<()> {
            inst.get_real(&self.outputs, &mut values)
                .map_err(|e| ctx("fmi2GetReal", t, e))?;
            series.time.push(t);
            for (col, v) in series.columns.iter_mut().zip(&values) {
                col.push(*v);
            }
            Ok(())
        };
        record(&mut inst, 0.0)?;
        // Points computed from k, not accumulated, so the last step lands exactly on stop_time.
        let point = |k: usize| case.stop_time * k as f64 / n as f64;
        for k in 0..n {
            let (t, t_next) = (point(k), point(k + 1));
            inst.do_step(t, t_next - t, true)
                .map_err(|e| ctx("fmi2DoStep", t, e))?;
            record(&mut inst, t_next)?;
        }
        Common::terminate(&mut inst).map_err(|e| ctx("fmi2Terminate", case.stop_time, e))?;
        Ok(series)
    }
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
        }
    }

    fn flush(&self) {}
}

static LOGGER: StderrLogger = StderrLogger;

/// Routes FMU log messages to stderr; call once before instantiating.
pub fn init_logging() {
    // Err only when a logger is already set, which is then just as good.
    let _ = log::set_logger(&LOGGER);
    log::set_max_level(log::LevelFilter::Warn);
}
