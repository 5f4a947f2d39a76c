//! `cargo xtask sweep`: a grid over any parameters and inputs, every run through the packaged
//! .fmu (the `fmi` importer in Co-Simulation, one instance per worker thread, all cores), one
//! row of metrics per run in target/sweep/metrics.csv. sweep/dask_sweep.py runs the same grid
//! on a Dask cluster and writes the same file.

pub mod cli;
pub mod grid;
pub mod metrics;
pub mod table;
pub mod worker;

#[cfg(test)]
mod tests;

use crate::runner::{self, Runner};
use crate::{Result, doc, fmu};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// File name of the sweep's table in the output directory.
pub const CSV_FILE: &str = "metrics.csv";

/// DESIGN §7's target for `--bench`: 10,000 runs of 5 s at 1 ms on 2 cores, s.
const BENCH_TARGET_S: f64 = 20.0;

/// Runs `cargo xtask sweep` with the arguments after `sweep`.
pub fn run(root: &Path, args: &[String]) -> Result<()> {
    if args.iter().any(|a| a == "-h" || a == "--help") {
        println!("{}", cli::USAGE);
        return Ok(());
    }
    let opts = cli::parse(args)?;
    let fmu = match &opts.fmu {
        Some(p) if p.is_file() => p.clone(),
        Some(p) => return Err(format!("--fmu {}: no such file", p.display()).into()),
        None => fmu::build_fmu(root)?,
    };
    let grid = grid::build(&opts.settings, &doc::read_fmu(&fmu)?)?;
    let out_dir = match &opts.out {
        Some(d) => d.clone(),
        None => default_out_dir(root, &fmu, opts.bench),
    };
    let total = grid.len();
    // No more threads than runs (the summary reports the threads that ran).
    let threads = opts
        .threads
        .unwrap_or_else(|| {
            std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
        })
        .min(total);
    runner::init_logging();
    let runner = Runner::recording(&fmu, &metrics::signals(), &[])?;
    println!(
        "xtask sweep: {total} runs of {} s at {} s steps through {} on {threads} threads",
        opts.stop_time,
        opts.step,
        fmu.display()
    );
    let started = Instant::now();
    let outcomes = worker::run_all(&runner, &grid, opts.timing(), threads);
    let wall = started.elapsed().as_secs_f64();
    let csv = out_dir.join(CSV_FILE);
    table::write(&csv, &grid, &outcomes)?;
    let failed = outcomes.iter().filter(|o| o.is_err()).count();
    println!(
        "xtask sweep: {total} runs in {wall:.2} s ({:.1} runs/s on {threads} threads), {failed} \
         failed{}\n  metrics: {}",
        total as f64 / wall,
        if failed > 0 {
            " (their rows carry the error)"
        } else {
            ""
        },
        csv.display()
    );
    if opts.bench {
        println!(
            "xtask sweep --bench: {total} runs in {wall:.2} s, {:.0} µs of wall time per run, \
             {:.2} µs of a thread per step; DESIGN §7 target {BENCH_TARGET_S} s: {}",
            wall / total as f64 * 1e6,
            wall / (total * runner::steps(opts.stop_time, opts.step)) as f64 * 1e6 * threads as f64,
            if wall <= BENCH_TARGET_S {
                "met"
            } else {
                "NOT met"
            }
        );
    }
    Ok(())
}

/// `<target>/sweep` (or `<target>/sweep/bench`), `<target>` being where the .fmu was built
/// (`<target>/fmu/X.fmu`), else the workspace's target/.
fn default_out_dir(root: &Path, fmu: &Path, bench: bool) -> PathBuf {
    let target = fmu
        .parent()
        .filter(|d| d.file_name().is_some_and(|n| n == "fmu"))
        .and_then(Path::parent)
        .map_or_else(|| root.join("target"), Path::to_path_buf);
    let dir = target.join("sweep");
    if bench { dir.join("bench") } else { dir }
}
