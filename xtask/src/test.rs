//! `cargo xtask test`: every check the project has, in order, stopping at the first failure.

use crate::{Result, cmd, fmu};
use std::fs;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

/// Python packages for the host tests, pinned (with their dependencies) so runs are repeatable.
const REQUIREMENTS: &str = "xtask/python-requirements.txt";

/// pytest's exit code when it collected no tests: a pass with nothing tested is a failure here.
const PYTEST_NO_TESTS: i32 = 5;

struct Stage {
    name: &'static str,
    seconds: f64,
    ok: bool,
}

fn print_summary(stages: &[Stage], names: &[&str]) {
    println!("\nxtask test summary:");
    for s in stages {
        println!(
            "  {:<8} {:<28} {:>7.1} s",
            if s.ok { "ok" } else { "FAILED" },
            s.name,
            s.seconds
        );
    }
    for name in &names[stages.len()..] {
        println!("  {:<8} {name}", "skipped");
    }
}

/// Creates target/venv when missing and installs the pinned packages when they changed.
pub(crate) fn ensure_venv(root: &Path, venv: &Path) -> Result<PathBuf> {
    let python = venv.join("bin").join("python");
    if !python.exists() {
        println!("creating {}", venv.display());
        let host = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
        cmd::run_in(Command::new(&host).args(["-m", "venv"]).arg(venv), root).map_err(|e| {
            format!("{e}\n(on Debian/Ubuntu `python3 -m venv` needs: apt-get install python3-venv)")
        })?;
    }
    let requirements = root.join(REQUIREMENTS);
    let wanted = fs::read_to_string(&requirements)
        .map_err(|e| format!("cannot read {}: {e}", requirements.display()))?;
    // A stamp of what was installed makes the second run skip pip entirely.
    let stamp = venv.join(".xtask-requirements");
    if fs::read_to_string(&stamp).ok().as_deref() == Some(wanted.as_str()) {
        println!("venv is up to date ({})", requirements.display());
        return Ok(python);
    }
    cmd::run_in(
        Command::new(&python)
            .args([
                "-m",
                "pip",
                "install",
                "--disable-pip-version-check",
                "--no-input",
                "--quiet",
                "-r",
            ])
            .arg(&requirements),
        root,
    )?;
    fs::write(&stamp, wanted)?;
    Ok(python)
}

/// Runs pytest on tests/python against the packaged .fmu (and Driveline.fmu when built).
fn pytest(root: &Path, python: &Path, fmu: &Path, driveline: Option<&Path>) -> Result<()> {
    let mut cmd = Command::new(python);
    cmd.args(["-m", "pytest", "-v", "tests/python"])
        .env("HALFCAR_FMU", fmu)
        .env("PYTHONDONTWRITEBYTECODE", "1");
    if let Some(driveline) = driveline {
        cmd.env("DRIVELINE_FMU", driveline);
    }
    let status = cmd::status_in(&mut cmd, root)?;
    match status.code() {
        Some(0) => Ok(()),
        Some(PYTEST_NO_TESTS) => {
            Err("pytest collected no tests in tests/python: a run that tests nothing fails".into())
        }
        _ => Err(format!(
            "`{}` failed ({})",
            cmd::display(&cmd),
            cmd::describe(status)
        )
        .into()),
    }
}

/// What the stages hand on to each other.
#[derive(Default)]
struct Context {
    fmu: Option<PathBuf>,
    driveline: Option<PathBuf>,
    python: Option<PathBuf>,
}

impl Context {
    fn fmu(&self) -> Result<&Path> {
        self.fmu
            .as_deref()
            .ok_or_else(|| "the .fmu was not packaged".into())
    }
    fn python(&self) -> Result<&Path> {
        self.python
            .as_deref()
            .ok_or_else(|| "the venv was not made".into())
    }
}

/// `cargo <args>` in the workspace root.
fn cargo(root: &Path, args: &[&str]) -> Result<()> {
    cmd::run_in(cmd::cargo().args(args), root)
}

/// A named stage of the pipeline.
type StageFn = fn(&Path, &mut Context) -> Result<()>;

/// The pipeline, in order: cheap static checks first, host tests last.
const STAGES: &[(&str, StageFn)] = &[
    ("rustfmt check", |root, _| {
        let mut fmt = cmd::cargo();
        fmt.args(["fmt", "--all", "--", "--check"]);
        // rustfmt colours its diffs even into a CI log file; keep logs plain text.
        if !std::io::stdout().is_terminal() {
            fmt.arg("--color=never");
        }
        cmd::run_in(&mut fmt, root)
    }),
    ("clippy -D warnings", |root, _| {
        cargo(
            root,
            &[
                "clippy",
                "--workspace",
                "--all-targets",
                "--",
                "-D",
                "warnings",
            ],
        )
    }),
    ("clippy, panic-probe build", |root, _| {
        cargo(
            root,
            &[
                "clippy",
                "--all-targets",
                "--features",
                "panic-probe",
                "--",
                "-D",
                "warnings",
            ],
        )
    }),
    ("cargo test --workspace", |root, _| {
        cargo(root, &["test", "--workspace"])
    }),
    ("panic barrier (panic-probe)", |root, _| {
        // A test-only build whose probe panics inside an export: it must come back as fmi2Fatal.
        cargo(
            root,
            &[
                "test",
                "--features",
                "panic-probe",
                "--test",
                "fmi2_matrix",
                "--",
                "--exact",
                "a_panic_inside_an_export_is_fatal_and_logged_never_an_abort",
            ],
        )
    }),
    ("package .fmu", |root, ctx| {
        ctx.fmu = Some(fmu::build_fmu(root)?);
        Ok(())
    }),
    ("driveline .fmu (C)", |root, ctx| {
        // Beside the car's .fmu: <target>/fmu/X.fmu -> <target>/coupled/Driveline.fmu.
        let fmu = ctx.fmu()?.to_path_buf();
        let target = fmu
            .parent()
            .and_then(Path::parent)
            .ok_or("unexpected .fmu location")?;
        let out = target.join("coupled");
        ctx.driveline = Some(crate::driveline::build_driveline_fmu(root, &out)?);
        Ok(())
    }),
    ("fmi 0.8 importer tests", |root, ctx| {
        // These load the packaged .fmu, so they run after packaging, not in `cargo test`.
        let mut c = cmd::cargo();
        c.args(["test", "--test", "importer", "--", "--ignored"])
            .env("HALFCAR_FMU", ctx.fmu()?);
        cmd::run_in(&mut c, root)
    }),
    ("xtask sweep tests", |root, ctx| {
        // `cargo xtask sweep` against the packaged .fmu: rows equal single importer runs.
        let mut c = cmd::cargo();
        c.args(["test", "-p", "xtask", "sweep", "--", "--ignored"])
            .env("HALFCAR_FMU", ctx.fmu()?);
        cmd::run_in(&mut c, root)
    }),
    ("windows tests (wine)", |root, ctx| {
        // The same Rust tests, built for win64 and run under Wine on the .fmu's DLL.
        crate::wine::run(root, ctx.fmu()?)
    }),
    ("python venv", |root, ctx| {
        // The venv lives in the same target dir as the .fmu: <target>/fmu/X.fmu.
        let fmu = ctx.fmu()?.to_path_buf();
        let target = fmu.parent().and_then(Path::parent).unwrap_or(root);
        ctx.python = Some(ensure_venv(root, &target.join("venv"))?);
        Ok(())
    }),
    ("coupled (libcosim + FMPy)", |root, _| {
        // Before the demo, so the main report links the coupled one; tests/python/
        // test_coupled.py checks target/coupled/.
        crate::coupled::run(root, &[])
    }),
    ("demo report", |root, _| {
        // tests/python/test_demo.py checks target/report/; it builds without a browser.
        crate::demo::run(root)
    }),
    ("pytest tests/python", |root, ctx| {
        pytest(root, ctx.python()?, ctx.fmu()?, ctx.driveline.as_deref())
    }),
    ("valgrind memcheck", |root, _| crate::sanitize::run(root)),
    ("fuzz smoke run (cargo-fuzz)", |root, _| {
        crate::fuzz::run(root, crate::fuzz::SECONDS_PER_TARGET)
    }),
];

/// Runs every stage; Err names the first one that failed.
pub fn run(root: &Path) -> Result<()> {
    let started = Instant::now();
    let mut stages: Vec<Stage> = Vec::new();
    let mut ctx = Context::default();
    let total = STAGES.len();
    let names: Vec<&str> = STAGES.iter().map(|(n, _)| *n).collect();
    for (i, (name, stage)) in STAGES.iter().enumerate() {
        println!("\n==> xtask test [{}/{total}] {name}", i + 1);
        let t = Instant::now();
        let outcome = stage(root, &mut ctx);
        stages.push(Stage {
            name,
            seconds: t.elapsed().as_secs_f64(),
            ok: outcome.is_ok(),
        });
        if let Err(e) = outcome {
            print_summary(&stages, &names);
            return Err(format!("stage {}/{total} `{name}` failed: {e}", i + 1).into());
        }
    }
    print_summary(&stages, &names);
    println!(
        "xtask test: all {total} stages passed in {:.1} s",
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
