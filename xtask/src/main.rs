//! `cargo xtask`: the project's build, packaging, test and demo tasks, in Rust so they run
//! wherever cargo does (no make, no shell scripts beyond `.ci/run`).

mod bench;
mod cmd;
mod coupled;
mod demo;
mod doc;
mod driveline;
mod fmu;
mod fuzz;
mod report;
mod runner;
mod sanitize;
mod sweep;
mod test;
mod win64;
mod wine;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// The error type of every task: a message for a person, no recovery needed.
pub type Error = Box<dyn std::error::Error>;
/// Result of a task step.
pub type Result<T> = std::result::Result<T, Error>;

const USAGE: &str = "\
usage: cargo xtask <task>

tasks:
  fmu    build the cdylib in release mode and package target/fmu/HalfCarSuspension.fmu
  driveline  compile the C stand-in driveline (coupled/driveline) with cc and package
         target/coupled/Driveline.fmu
  coupled [--driveline PATH]  build HalfCarSuspension.fmu and Driveline.fmu (or take PATH),
         write target/coupled/ (OspSystemStructure.xml, HalfCarWithDriveline.ssp, both FMUs),
         run the braking and launch manoeuvres through libcosim and FMPy, measure the coupling
         error, and write the report target/coupled/index.html
  demo   build the .fmu, run passive/semi_active/self_tuning at 40 km/h and a 10-100 km/h
         sweep (1 km/h steps, 2 threads) through it; writes the report target/report/index.html
         (figures as PNG and SVG, metrics.csv, series/)
  bench  ns and callgrind instructions per fmi2DoStep(1 ms), as ratios to a baseline
         measured in the same run (`cargo xtask bench --callgrind` for instruction counts)
  sweep [--set NAME=a,b,c | NAME=start:stop:step]... [--stop-time S] [--step S] [--out DIR]
         [--threads N] [--fmu PATH] [--bench]
         every combination of the given parameter/input values through the .fmu (one FMU
         instance per core), one row of metrics per run in target/sweep/metrics.csv;
         `--bench` times the 10,000-run grid (`cargo xtask sweep --help` for details)
  fuzz [SECONDS]  each cargo-fuzz target for SECONDS (default 45) on the committed corpus
  sanitize  valgrind memcheck: FMPy CS+ME 1 s and the importer tests
  wine   build the .fmu, then run the Rust tests for x86_64-pc-windows-gnu under Wine on its
         win64 DLL (the `windows tests (wine)` stage of `test`)
  test   fmt check, clippy, cargo test, build the .fmu, set up target/venv, run pytest";

/// The workspace root: xtask lives one level below it.
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask has a parent directory")
        .to_path_buf()
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let root = workspace_root();
    let outcome = match args.first().map(String::as_str) {
        Some("fmu") => fmu::build_fmu(&root).map(|_| ()),
        Some("driveline") => {
            driveline::build_driveline_fmu(&root, &driveline::default_out_dir(&root)).map(|_| ())
        }
        Some("demo") => demo::run(&root),
        Some("coupled") => coupled::run(&root, &args[1..]),
        Some("test") => test::run(&root),
        Some("sanitize") => sanitize::run(&root),
        Some("wine") => fmu::build_fmu(&root).and_then(|fmu| wine::run(&root, &fmu)),
        Some("fuzz") => match args.get(1).map(|a| a.parse::<u64>()) {
            None => fuzz::run(&root, fuzz::SECONDS_PER_TARGET),
            Some(Ok(seconds)) => fuzz::run(&root, seconds),
            Some(Err(_)) => Err(format!("fuzz takes seconds per target, not `{}`", args[1]).into()),
        },
        Some("sweep") => sweep::run(&root, &args[1..]),
        Some("bench") => bench::run(&root, &args[1..]),
        Some("-h" | "--help" | "help") => {
            println!("{USAGE}");
            Ok(())
        }
        Some(other) => Err(format!("unknown task `{other}`\n\n{USAGE}").into()),
        None => Err(USAGE.into()),
    };
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("xtask: error: {e}");
            ExitCode::FAILURE
        }
    }
}
