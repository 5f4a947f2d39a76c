//! The "windows tests (wine)" stage: the Rust integration tests built for
//! `x86_64-pc-windows-gnu` and run under Wine (cargo's target runner) against the win64 DLL of
//! the packaged .fmu: the `fmi` importer tests (CS, ME, the CS series compared with the
//! Linux run to 1e-12, and a generated ISO 8608 road compared with Linux to the bit), the state-machine / bad-input matrix, FMU-state serialization, and the
//! Windows forms of the resource-location tests.
//!
//! Wine runs headless in its own prefix under target/, so runs do not depend on ~/.wine.

use crate::{Result, cmd, win64};
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

/// Rust's std (Windows 10+) imports `ProcessPrng` from bcryptprimitives.dll, which Wine 8.0
/// lacks. This stand-in, for the test rig only and never part of the .fmu, draws from
/// `RtlGenRandom` (advapi32's SystemFunction036), which Wine has.
const PRNG_STUB: &str = r#"/* Test rig only: Wine 8.0 has no bcryptprimitives.dll. Never ship. */
#include <windows.h>

BOOLEAN WINAPI SystemFunction036(PVOID buffer, ULONG length);

__declspec(dllexport) BOOL WINAPI ProcessPrng(PBYTE data, SIZE_T length)
{
    while (length > 0) {
        ULONG chunk = length > 0x10000000 ? 0x10000000 : (ULONG)length;
        if (!SystemFunction036(data, chunk))
            return FALSE;
        data += chunk;
        length -= chunk;
    }
    return TRUE;
}
"#;

/// The test targets run under Wine, each with the arguments after `--`.
const SUITES: [(&str, &[&str], &[&str]); 4] = [
    (
        "importer (CS, ME, series vs Linux)",
        &["--test", "importer"],
        &["--ignored"],
    ),
    (
        "state-machine and bad-input matrix",
        &["--test", "fmi2_matrix"],
        &[],
    ),
    ("FMU-state serialization", &["--test", "fmu_state"], &[]),
    (
        "resource locations (Windows forms)",
        &["--lib"],
        &["fmi2::resource"],
    ),
];

/// `Z:\...`: the Windows name Wine gives an absolute Unix path (Z: is `/` in a new prefix).
pub fn windows_path(unix: &Path) -> String {
    format!("Z:{}", unix.display()).replace('/', "\\")
}

/// Builds the ProcessPrng stub into `dir` and returns the folder to put on WINEPATH.
fn build_prng_stub(dir: &Path) -> Result<PathBuf> {
    fs::create_dir_all(dir)?;
    let source = dir.join("bcryptprimitives.c");
    fs::write(&source, PRNG_STUB)?;
    // Linked beside it and renamed: a Wine process starting meanwhile (a second run) must
    // never find a half-written DLL (it exits with STATUS_DLL_NOT_FOUND).
    let part = dir.join("bcryptprimitives.dll.part");
    cmd::run_in(
        Command::new(win64::LINKER)
            .args(["-shared", "-O2", "-s", "-o"])
            .arg(&part)
            .arg(&source)
            .arg("-ladvapi32"),
        dir,
    )?;
    fs::rename(&part, dir.join("bcryptprimitives.dll"))?;
    Ok(dir.to_path_buf())
}

/// The environment every Wine process of the stage gets.
fn wine_env(cmd: &mut Command, prefix: &Path, stub: &Path) {
    cmd.env("WINEPREFIX", prefix)
        .env("WINEARCH", "win64")
        .env("WINEDEBUG", "-all")
        // No Mono or Gecko download prompts (console programs need neither), and no display.
        .env("WINEDLLOVERRIDES", "mscoree,mshtml=")
        .env_remove("DISPLAY")
        .env("WINEPATH", windows_path(stub));
}

/// Creates the prefix once (`wineboot --init`); later runs reuse it.
fn ensure_prefix(prefix: &Path, stub: &Path) -> Result<()> {
    if prefix.join("system.reg").is_file() {
        return Ok(());
    }
    println!("creating the Wine prefix {}", prefix.display());
    let t = Instant::now();
    fs::create_dir_all(prefix)?;
    let mut boot = Command::new("wine");
    boot.args(["wineboot", "--init"]);
    wine_env(&mut boot, prefix, stub);
    cmd::run_in(&mut boot, prefix)?;
    // wineboot returns before wineserver has written the registry; wait for it.
    let mut wait = Command::new("wineserver");
    wait.arg("--wait");
    wine_env(&mut wait, prefix, stub);
    cmd::run_in(&mut wait, prefix)?;
    println!("Wine prefix ready in {:.1} s", t.elapsed().as_secs_f64());
    Ok(())
}

/// Why this machine cannot run the stage, or None.
fn missing_tools() -> Option<String> {
    if let Some(why) = win64::missing_toolchain() {
        return Some(why);
    }
    let wine = Command::new("wine").arg("--version").output();
    if !wine.is_ok_and(|o| o.status.success()) {
        return Some("wine is missing (apt-get install wine)".into());
    }
    None
}

/// Fails unless the .fmu carries the win64 DLL: the stage tests that binary, not a rebuild.
fn check_fmu_has_win64(fmu: &Path) -> Result<()> {
    let archive = zip::ZipArchive::new(fs::File::open(fmu)?)?;
    if archive
        .file_names()
        .any(|n| n.starts_with("binaries/win64/") && n.ends_with(".dll"))
    {
        Ok(())
    } else {
        Err(format!(
            "{} has no binaries/win64/*.dll (see `cargo xtask fmu`'s message)",
            fmu.display()
        )
        .into())
    }
}

/// Runs the Windows suites under Wine against `fmu`.
pub fn run(root: &Path, fmu: &Path) -> Result<()> {
    if let Some(why) = missing_tools() {
        return Err(format!("cannot run the Windows tests: {why} (.ci/run installs both)").into());
    }
    check_fmu_has_win64(fmu)?;
    let target = fmu
        .parent()
        .and_then(Path::parent)
        .ok_or("unexpected .fmu location")?;
    let stub = build_prng_stub(&target.join("wine").join("stub"))?;
    let prefix = target.join("wine").join("prefix");
    ensure_prefix(&prefix, &stub)?;

    // The Linux series the Windows run compares with, from this very .fmu.
    let series = target.join("platform-series");
    let mut native = cmd::cargo();
    native
        // Both `..._agree_across_platforms` tests: the CS series and the generated road's bits.
        .args(["test", "--test", "importer", "--", "--ignored"])
        .arg("agree_across_platforms")
        .env("HALFCAR_FMU", fmu)
        .env("HALFCAR_SERIES_DIR", &series);
    cmd::run_in(&mut native, root)?;

    let runner = format!(
        "CARGO_TARGET_{}_RUNNER",
        win64::TARGET.to_uppercase().replace('-', "_")
    );
    for (what, selection, args) in SUITES {
        println!("\n--- under Wine: {what}");
        let t = Instant::now();
        let mut c = cmd::cargo();
        c.args(["test", "--target", win64::TARGET])
            .args(selection)
            .arg("--")
            .args(args)
            .env(&runner, "wine")
            .env("HALFCAR_FMU", windows_path(fmu))
            .env("HALFCAR_SERIES_DIR", windows_path(&series))
            .env("HALFCAR_COMPARE_PLATFORM", "linux64");
        wine_env(&mut c, &prefix, &stub);
        win64::set_bindgen_env(&mut c)?;
        cmd::run_in(&mut c, root)?;
        println!("--- {what}: passed in {:.1} s", t.elapsed().as_secs_f64());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unix_paths_become_drive_z_paths() {
        assert_eq!(
            windows_path(Path::new("/work/target/fmu/X.fmu")),
            r"Z:\work\target\fmu\X.fmu"
        );
    }
}
