//! `cargo xtask coupled`: the half-car coupled with a driveline FMU in real co-simulation
//! masters. Builds both FMUs, writes the system files (`OspSystemStructure.xml` for libcosim,
//! `HalfCarWithDriveline.ssp` for SSP tools) into target/coupled/, runs the manoeuvres through
//! libcosim and FMPy (coupled/run_coupled.py), and writes the report target/coupled/index.html.

mod osp;
mod report;
mod scenario;
mod ssp;
mod system;

use crate::{Result, cmd, fmu};
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;
use system::{CAR, Component, DRIVELINE, System};

/// Communication step of the system files and of the masters' comparison runs, s.
pub const STEP: f64 = 1e-3;
/// File name of the driveline FMU inside target/coupled/ and the .ssp.
const DRIVELINE_FILE: &str = "Driveline.fmu";
/// The .ssp's file name.
const SSP_FILE: &str = "HalfCarWithDriveline.ssp";
/// The OSP system structure's file name (libcosim looks for exactly this name in a directory).
const OSP_FILE: &str = "OspSystemStructure.xml";
/// The runs, for the Python runner.
const SCENARIOS_FILE: &str = "scenarios.json";
/// The run that the system files carry as their parameter values.
const DEFAULT_SCENARIO: &str = "braking_self_tuning";
/// The Python runner, relative to the workspace root.
const RUNNER: &str = "coupled/run_coupled.py";

/// Where the coupled files go: `<target>/coupled`, beside `<target>/fmu`.
pub fn coupled_dir(car_fmu: &Path) -> Result<PathBuf> {
    Ok(car_fmu
        .parent()
        .and_then(Path::parent)
        .ok_or("unexpected .fmu location")?
        .join("coupled"))
}

/// Copies `from` to `dir/name` (the system files reference FMUs by these names).
fn place(from: &Path, dir: &Path, name: &str) -> Result<PathBuf> {
    let to = dir.join(name);
    if from != to {
        fs::copy(from, &to)
            .map_err(|e| format!("cannot copy {} to {}: {e}", from.display(), to.display()))?;
    }
    Ok(to)
}

/// The road table the car reads by default: its `road_table` start value, in resources/.
fn road_table(root: &Path, system: &System) -> Result<String> {
    let name = system
        .component(CAR)?
        .variable("road_table")?
        .start
        .clone()
        .ok_or("car.road_table has no start value")?;
    let path = root.join("resources").join(&name);
    fs::read_to_string(&path).map_err(|e| format!("cannot read {}: {e}", path.display()).into())
}

/// Writes the system files for `car` and `driveline` (both already in `dir`); returns the design
/// of the braking run for the report.
pub fn write_system_files(
    root: &Path,
    dir: &Path,
    car: &Path,
    driveline: &Path,
) -> Result<scenario::BrakingDesign> {
    let system = System::new(vec![
        Component::load(CAR, car)?,
        Component::load(DRIVELINE, driveline)?,
    ])?;
    let bump = scenario::bump_start(&road_table(root, &system)?)?;
    let design = scenario::braking_design(&system, bump)?;
    let runs = scenario::scenarios(&system, &design)?;
    let default = runs
        .iter()
        .find(|s| s.name == DEFAULT_SCENARIO)
        .ok_or("no default scenario")?;
    fs::write(dir.join(OSP_FILE), osp::render(&system, default, STEP)?)?;
    ssp::write(
        &dir.join(SSP_FILE),
        &ssp::render(&system, default, STEP)?,
        &[car, driveline],
    )?;
    scenario::write_json(&dir.join(SCENARIOS_FILE), &runs, DEFAULT_SCENARIO, STEP)?;
    println!(
        "xtask coupled: wrote {OSP_FILE}, {SSP_FILE} and {SCENARIOS_FILE} in {}\n  braking run: {}",
        dir.display(),
        scenario::design_text(&design)
    );
    Ok(design)
}

/// The driveline FMU: `--driveline PATH` (a user's own), else the project's stand-in.
fn driveline_fmu(root: &Path, dir: &Path, args: &[String]) -> Result<PathBuf> {
    match args {
        [] => crate::driveline::build_driveline_fmu(root, dir),
        [flag, path] if flag == "--driveline" => Ok(PathBuf::from(path)),
        _ => Err(format!("coupled takes only `--driveline PATH`, not {args:?}").into()),
    }
}

/// Runs the whole task; `args` are the words after `coupled`.
pub fn run(root: &Path, args: &[String]) -> Result<()> {
    let car_built = fmu::build_fmu(root)?;
    let dir = coupled_dir(&car_built)?;
    fs::create_dir_all(&dir)?;
    let driveline_built = driveline_fmu(root, &dir, args)?;
    let car = place(&car_built, &dir, "HalfCarSuspension.fmu")?;
    let driveline = place(&driveline_built, &dir, DRIVELINE_FILE)?;
    let design = write_system_files(root, &dir, &car, &driveline)?;

    let target = dir.parent().ok_or("target/coupled has no parent")?;
    let python = crate::test::ensure_venv(root, &target.join("venv"))?;
    println!("xtask coupled: running the manoeuvres through libcosim and FMPy ({RUNNER})");
    cmd::run_in(
        Command::new(&python)
            .arg(RUNNER)
            .arg(&dir)
            .env("PYTHONDONTWRITEBYTECODE", "1"),
        root,
    )?;
    report::write(&dir, &design)?;
    println!("xtask coupled: report {}", dir.join("index.html").display());
    Ok(())
}
