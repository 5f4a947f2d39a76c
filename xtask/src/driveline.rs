//! `cargo xtask driveline`: compile the C stand-in driveline (coupled/driveline) with the C
//! compiler the `cc` crate picks, against the FMI 2.0 headers fmi-sys ships, and package
//! Driveline.fmu the way a foreign tool would: its hand-written modelDescription.xml plus one
//! binary per platform.

use crate::{Result, cmd, fmu};
use serde_json::Value;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The model identifier: the binary's file stem and the .fmu's name.
const MODEL_IDENTIFIER: &str = "Driveline";

/// The C sources, relative to the workspace root.
const SOURCES: [&str; 2] = [
    "coupled/driveline/driveline.c",
    "coupled/driveline/driveline_model.c",
];

/// The hand-written model description, relative to the workspace root.
const MODEL_DESCRIPTION: &str = "coupled/driveline/modelDescription.xml";

/// One platform an FMU binary is built for; a new platform is one more constant.
#[derive(Debug)]
pub struct Platform {
    /// Target triple handed to `cc` (it picks the compiler from it).
    pub triple: &'static str,
    /// The FMI 2.0 `binaries/<dir>` name.
    pub fmi_dir: &'static str,
    /// Shared-library file extension.
    pub extension: &'static str,
    /// Flags that make a shared library with only the fmi2 functions exported.
    pub link_flags: &'static [&'static str],
    /// The only shared libraries the binary may need (prefixes of readelf's NEEDED names).
    pub allowed_libs: &'static [&'static str],
}

/// 64-bit Linux, the FMI platform `linux64`.
pub const LINUX64: Platform = Platform {
    triple: "x86_64-unknown-linux-gnu",
    fmi_dir: "linux64",
    extension: "so",
    link_flags: &["-shared", "-fvisibility=hidden"],
    allowed_libs: &["libc.so", "libm.so"],
};

/// Where xtask itself runs: `cc` needs the host triple to tell a cross build.
fn host_triple() -> Result<&'static str> {
    match (std::env::consts::ARCH, std::env::consts::OS) {
        ("x86_64", "linux") => Ok("x86_64-unknown-linux-gnu"),
        ("aarch64", "linux") => Ok("aarch64-unknown-linux-gnu"),
        (arch, os) => Err(format!("building Driveline.fmu on {arch}-{os} is not supported").into()),
    }
}

/// The FMI 2.0 headers directory of the fmi-sys package in `cargo metadata` output.
pub fn fmi2_headers_in_metadata(metadata: &str) -> Result<PathBuf> {
    let metadata: Value = serde_json::from_str(metadata)
        .map_err(|e| format!("cargo metadata printed no JSON: {e}"))?;
    let manifests: Vec<&str> = metadata["packages"]
        .as_array()
        .into_iter()
        .flatten()
        .filter(|p| p["name"] == "fmi-sys")
        .filter_map(|p| p["manifest_path"].as_str())
        .collect();
    match manifests.as_slice() {
        [manifest] => Ok(Path::new(manifest)
            .parent()
            .ok_or("fmi-sys manifest_path has no parent directory")?
            .join("fmi-standard2")
            .join("headers")),
        [] => Err("cargo metadata lists no fmi-sys package (the `fmi` crate depends on it)".into()),
        _ => Err(format!("cargo metadata lists several fmi-sys packages: {manifests:?}").into()),
    }
}

/// Finds the FMI 2.0 headers through `cargo metadata` (never a hard-coded registry path).
fn fmi2_headers(root: &Path, host: &str) -> Result<PathBuf> {
    let mut metadata = cmd::cargo();
    // Without the filter cargo downloads the crates of every platform just to list them.
    metadata
        .args([
            "metadata",
            "--format-version",
            "1",
            "--filter-platform",
            host,
        ])
        .current_dir(root);
    let headers = fmi2_headers_in_metadata(&cmd::captured(&mut metadata)?)?;
    if !headers.join("fmi2Functions.h").is_file() {
        return Err(format!("no fmi2Functions.h in {}", headers.display()).into());
    }
    Ok(headers)
}

/// The compiler command `cc` picks for `platform`, with the project's warning and C flags.
fn compiler(platform: &Platform, host: &str, headers: &Path, scratch: &Path) -> Result<Command> {
    let tool = cc::Build::new()
        .target(platform.triple)
        .host(host)
        .opt_level(2)
        .debug(false)
        .pic(true)
        .std("c11")
        .warnings(true)
        .extra_warnings(true)
        .warnings_into_errors(true)
        .include(headers)
        .out_dir(scratch)
        // Not a build script: no cargo: lines on stdout.
        .cargo_metadata(false)
        .cargo_warnings(false)
        .emit_rerun_if_env_changed(false)
        .try_get_compiler()
        .map_err(|e| format!("cc found no C compiler for {}: {e}", platform.triple))?;
    Ok(tool.to_command())
}

/// Compiles the sources into `out` for `platform`.
fn compile(root: &Path, platform: &Platform, host: &str, out: &Path) -> Result<()> {
    let headers = fmi2_headers(root, host)?;
    let scratch = out.parent().ok_or("binary path has no directory")?;
    let mut cc = compiler(platform, host, &headers, scratch)?;
    cc.args(platform.link_flags).arg("-o").arg(out);
    cc.args(SOURCES.iter().map(|s| root.join(s)));
    // libm last, after the objects that use it.
    cc.arg("-lm");
    println!("xtask driveline: {}", cmd::display(&cc));
    cmd::run_in(&mut cc, root)
}

/// Builds every platform's binary and zips `out_dir/Driveline.fmu`; returns its path.
fn package(root: &Path, out_dir: &Path, platforms: &[&Platform]) -> Result<PathBuf> {
    let host = host_triple()?;
    let md_path = root.join(MODEL_DESCRIPTION);
    let xml = fs::read(&md_path).map_err(|e| format!("cannot read {}: {e}", md_path.display()))?;
    let build_dir = out_dir.join("driveline-build");
    fs::create_dir_all(&build_dir)?;
    let mut entries: Vec<(String, Vec<u8>, u32)> =
        vec![("modelDescription.xml".into(), xml, 0o644)];
    for platform in platforms {
        let binary = build_dir.join(format!("{MODEL_IDENTIFIER}.{}", platform.extension));
        compile(root, platform, host, &binary)?;
        fmu::check_binary(&binary, platform.allowed_libs)?;
        entries.push((
            format!(
                "binaries/{}/{MODEL_IDENTIFIER}.{}",
                platform.fmi_dir, platform.extension
            ),
            fs::read(&binary)?,
            0o755,
        ));
    }
    let fmu_path = out_dir.join(format!("{MODEL_IDENTIFIER}.fmu"));
    fmu::write_zip(&fmu_path, &entries)?;
    println!(
        "xtask driveline: wrote {} ({} bytes)",
        fmu_path.display(),
        fs::metadata(&fmu_path)?.len()
    );
    Ok(fmu_path)
}

/// Compiles the C driveline for linux64 and writes `out_dir/Driveline.fmu`; returns its path.
pub fn build_driveline_fmu(root: &Path, out_dir: &Path) -> Result<PathBuf> {
    package(root, out_dir, &[&LINUX64])
}

/// `target/coupled`, where `cargo xtask driveline` writes Driveline.fmu.
pub fn default_out_dir(root: &Path) -> PathBuf {
    root.join("target").join("coupled")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn headers_are_beside_the_fmi_sys_manifest() {
        let metadata = r#"{"packages":[
            {"name":"fmi","manifest_path":"/reg/fmi-0.8.0/Cargo.toml"},
            {"name":"fmi-sys","manifest_path":"/reg/fmi-sys-0.6.0/Cargo.toml"}]}"#;
        assert_eq!(
            fmi2_headers_in_metadata(metadata).unwrap(),
            Path::new("/reg/fmi-sys-0.6.0/fmi-standard2/headers")
        );
    }

    #[test]
    fn missing_or_ambiguous_fmi_sys_is_an_error() {
        let none = r#"{"packages":[{"name":"fmi","manifest_path":"/r/fmi/Cargo.toml"}]}"#;
        assert!(fmi2_headers_in_metadata(none).is_err());
        let two = r#"{"packages":[
            {"name":"fmi-sys","manifest_path":"/r/a/Cargo.toml"},
            {"name":"fmi-sys","manifest_path":"/r/b/Cargo.toml"}]}"#;
        assert!(fmi2_headers_in_metadata(two).is_err());
        assert!(fmi2_headers_in_metadata("warning: not json").is_err());
    }

    #[test]
    fn the_real_metadata_finds_the_headers() {
        // The workspace's own lock file: fmi-sys is a dependency of xtask through `fmi`.
        let headers = fmi2_headers(&crate::workspace_root(), host_triple().unwrap()).unwrap();
        assert!(headers.join("fmi2FunctionTypes.h").is_file());
    }
}
