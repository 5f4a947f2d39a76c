//! Running child processes with messages that say which command failed and how.

use crate::Result;
use std::ffi::OsStr;
use std::path::Path;
use std::process::{Command, ExitStatus};

/// The cargo that runs us, so a toolchain chosen by rustup or `CARGO` is used throughout.
pub fn cargo() -> Command {
    Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()))
}

/// A command line as a person would type it, for messages.
pub fn display(cmd: &Command) -> String {
    let mut s = cmd.get_program().to_string_lossy().into_owned();
    for a in cmd.get_args() {
        s.push(' ');
        s.push_str(&a.to_string_lossy());
    }
    s
}

/// Describes an exit status in words (a signal is not an exit code).
pub fn describe(status: ExitStatus) -> String {
    match status.code() {
        Some(c) => format!("exit code {c}"),
        None => "killed by a signal".to_string(),
    }
}

/// Runs `cmd` in `dir` with inherited stdio; Ok(status) once it ran, Err if it could not start.
pub fn status_in(cmd: &mut Command, dir: &Path) -> Result<ExitStatus> {
    cmd.current_dir(dir);
    cmd.status()
        .map_err(|e| format!("cannot run `{}`: {e}", display(cmd)).into())
}

/// Runs `cmd` in `dir` and fails unless it exits 0.
pub fn run_in(cmd: &mut Command, dir: &Path) -> Result<()> {
    let status = status_in(cmd, dir)?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("`{}` failed ({})", display(cmd), describe(status)).into())
    }
}

/// Runs a program and returns its stdout, failing unless it exits 0.
pub fn output<I, S>(program: &str, args: I) -> Result<String>
where
    I: IntoIterator<Item = S>,
    S: AsRef<OsStr>,
{
    let mut cmd = Command::new(program);
    cmd.args(args);
    captured(&mut cmd)
}

/// Runs `cmd` and returns its stdout; Err (with its stderr) unless it exits 0.
pub fn captured(cmd: &mut Command) -> Result<String> {
    let out = cmd
        .output()
        .map_err(|e| format!("cannot run `{}`: {e}", display(cmd)))?;
    if !out.status.success() {
        return Err(format!(
            "`{}` failed ({}): {}",
            display(cmd),
            describe(out.status),
            String::from_utf8_lossy(&out.stderr).trim()
        )
        .into());
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}
