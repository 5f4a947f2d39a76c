//! `cargo xtask bench`: DoStep(1 ms) cost per damper mode (benches/do_step.rs), as wall-clock
//! ratios to the DESIGN §7 floor and to passive; `--callgrind` counts instructions instead,
//! which a loaded machine does not disturb.

use crate::cmd::{cargo, display, run_in};
use crate::{Result, fmu};
use std::path::Path;
use std::process::Command;

/// Cases of benches/do_step.rs, the floor first; `feedforward` counts one call, not a step.
const CASES: [&str; 6] = [
    "floor",
    "passive",
    "semi_active",
    "self_tuning",
    "ramp",
    "feedforward",
];
/// DoSteps per callgrind run (5 s at 1 ms).
const STEPS: usize = 5000;

/// Runs the benchmark; `args` may hold `--callgrind` and `--case A,B` (only those cases,
/// with the floor and passive that the ratios need).
pub fn run(root: &Path, args: &[String]) -> Result<()> {
    if !args.iter().any(|a| a == "--callgrind") {
        return run_in(
            cargo().args(["bench", "-p", "halfcar-fmu", "--bench", "do_step"]),
            root,
        );
    }
    // benches/do_step.rs, built in release mode.
    let exe = fmu::built_executable(
        root,
        &["bench", "-p", "halfcar-fmu", "--bench", "do_step"],
        "do_step",
    )?;
    let count = |case: &str, steps: usize| -> Result<f64> {
        let mut cmd = Command::new("valgrind");
        cmd.args(["--tool=callgrind", "--callgrind-out-file=/dev/null"])
            .arg(&exe)
            .args(["--only", case, "--steps", &steps.to_string()]);
        let out = cmd.output().map_err(|e| {
            format!(
                "cannot run `{}` (is valgrind installed?): {e}",
                display(&cmd)
            )
        })?;
        let text = String::from_utf8_lossy(&out.stderr);
        text.lines()
            .find_map(|l| l.split("Collected :").nth(1))
            .and_then(|n| n.trim().parse::<f64>().ok())
            .ok_or_else(|| format!("`{}`: no instruction count in\n{text}", display(&cmd)).into())
    };
    let only: Option<Vec<&str>> = args
        .iter()
        .position(|a| a == "--case")
        .and_then(|i| args.get(i + 1))
        .map(|list| list.split(',').collect());
    let mut per_step = Vec::new();
    for case in CASES {
        if only
            .as_ref()
            .is_some_and(|o| !o.contains(&case) && case != "floor" && case != "passive")
        {
            continue;
        }
        // The difference of two runs removes set-up (synthesis, tables) from the figure.
        let base = count(case, 1)?;
        let full = count(case, STEPS + 1)?;
        per_step.push((case, (full - base) / STEPS as f64));
    }
    let floor = per_step[0].1;
    let passive = per_step[1].1;
    println!("instructions per DoStep(1 ms) over 5 s on the paper bump, per feedforward call");
    println!("on the bump (callgrind):");
    for (case, n) in per_step {
        println!(
            "  {case:<12} {n:10.0}  {:8.1} x floor  {:6.2} x passive",
            n / floor,
            n / passive
        );
    }
    Ok(())
}
