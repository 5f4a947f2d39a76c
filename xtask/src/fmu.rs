//! `cargo xtask fmu`: build the cdylib and package the .fmu (DESIGN §5 zip rules).

use crate::{Result, cmd, doc};
use serde_json::Value;
use std::collections::HashMap;
use std::fs;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::Stdio;
use zip::CompressionMethod;
use zip::write::{SimpleFileOptions, ZipWriter};

/// Library target name of the FMU crate, as cargo reports it in artifact messages.
const LIB_TARGET: &str = "halfcar_fmu";

/// Every function of the FMI 2.0 C API; hosts resolve them all when they load the binary.
pub const FMI2_FUNCTIONS: [&str; 44] = [
    "fmi2GetTypesPlatform",
    "fmi2GetVersion",
    "fmi2SetDebugLogging",
    "fmi2Instantiate",
    "fmi2FreeInstance",
    "fmi2SetupExperiment",
    "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode",
    "fmi2Terminate",
    "fmi2Reset",
    "fmi2GetReal",
    "fmi2GetInteger",
    "fmi2GetBoolean",
    "fmi2GetString",
    "fmi2SetReal",
    "fmi2SetInteger",
    "fmi2SetBoolean",
    "fmi2SetString",
    "fmi2GetFMUstate",
    "fmi2SetFMUstate",
    "fmi2FreeFMUstate",
    "fmi2SerializedFMUstateSize",
    "fmi2SerializeFMUstate",
    "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative",
    "fmi2EnterEventMode",
    "fmi2NewDiscreteStates",
    "fmi2EnterContinuousTimeMode",
    "fmi2CompletedIntegratorStep",
    "fmi2SetTime",
    "fmi2SetContinuousStates",
    "fmi2GetDerivatives",
    "fmi2GetEventIndicators",
    "fmi2GetContinuousStates",
    "fmi2GetNominalsOfContinuousStates",
    "fmi2SetRealInputDerivatives",
    "fmi2GetRealOutputDerivatives",
    "fmi2DoStep",
    "fmi2CancelStep",
    "fmi2GetStatus",
    "fmi2GetRealStatus",
    "fmi2GetIntegerStatus",
    "fmi2GetBooleanStatus",
    "fmi2GetStringStatus",
];

/// Shared objects every Linux host already has; anything else would fail to load elsewhere.
const SYSTEM_LIBS: [&str; 10] = [
    "libc.so",
    "libm.so",
    "libgcc_s.so",
    "libpthread.so",
    "libdl.so",
    "librt.so",
    "libutil.so",
    "ld-linux-x86-64.so",
    "ld-linux-aarch64.so",
    "linux-vdso.so",
];

/// What `cargo build` produced for the FMU crate.
#[derive(Debug, PartialEq)]
pub struct Artifacts {
    /// The cdylib (`lib<name>.so`).
    pub cdylib: PathBuf,
    /// The build script's OUT_DIR, which holds the final modelDescription.xml.
    pub out_dir: PathBuf,
}

/// Finds the cdylib and the build script OUT_DIR of the FMU crate in cargo's JSON messages.
pub fn parse_cargo_messages<'a>(lines: impl IntoIterator<Item = &'a str>) -> Result<Artifacts> {
    let mut out_dirs: HashMap<String, PathBuf> = HashMap::new();
    let mut cdylib: Option<(String, PathBuf)> = None;
    let mut finished_ok = None;
    for line in lines {
        // Non-JSON lines (a build script's stray output) are not ours to interpret.
        let Ok(msg) = serde_json::from_str::<Value>(line) else {
            continue;
        };
        let package_id = msg["package_id"].as_str().unwrap_or_default().to_string();
        match msg["reason"].as_str() {
            Some("build-script-executed") => {
                if let Some(dir) = msg["out_dir"].as_str() {
                    out_dirs.insert(package_id, PathBuf::from(dir));
                }
            }
            Some("compiler-artifact") => {
                let target = &msg["target"];
                let is_cdylib = target["kind"]
                    .as_array()
                    .is_some_and(|k| k.iter().any(|k| k == "cdylib"));
                if target["name"] == LIB_TARGET && is_cdylib {
                    let so = msg["filenames"]
                        .as_array()
                        .into_iter()
                        .flatten()
                        .filter_map(Value::as_str)
                        .find(|f| f.ends_with(".so"));
                    if let Some(so) = so {
                        cdylib = Some((package_id, PathBuf::from(so)));
                    }
                }
            }
            Some("build-finished") => finished_ok = msg["success"].as_bool(),
            _ => {}
        }
    }
    if finished_ok == Some(false) {
        return Err("cargo build of halfcar-fmu failed (see the diagnostics above)".into());
    }
    let (package_id, cdylib) = cdylib.ok_or("cargo reported no cdylib for halfcar_fmu")?;
    let out_dir = out_dirs.remove(&package_id).ok_or(
        "cargo reported no build-script output for halfcar-fmu (build.rs writes modelDescription.xml)",
    )?;
    Ok(Artifacts { cdylib, out_dir })
}

/// Runs the release build, streaming cargo's rendered diagnostics to stderr.
pub fn cargo_build(root: &Path) -> Result<Artifacts> {
    let mut cmd = cmd::cargo();
    cmd.args([
        "build",
        "--release",
        "--package",
        "halfcar-fmu",
        "--message-format=json-render-diagnostics",
    ])
    .current_dir(root)
    .stdout(Stdio::piped());
    let mut child = cmd
        .spawn()
        .map_err(|e| format!("cannot run `{}`: {e}", cmd::display(&cmd)))?;
    let stdout = child.stdout.take().expect("stdout is piped");
    let lines: Vec<String> = BufReader::new(stdout)
        .lines()
        .collect::<std::io::Result<_>>()?;
    let status = child.wait()?;
    if !status.success() {
        return Err(format!(
            "`{}` failed ({}); cargo's diagnostics are above",
            cmd::display(&cmd),
            cmd::describe(status)
        )
        .into());
    }
    parse_cargo_messages(lines.iter().map(String::as_str))
}

/// Builds a test or bench target without running it (`cargo <args> --no-run
/// --message-format=json` in `root`) and returns the path of the executable cargo reports
/// for the target named `target`.
pub fn built_executable(root: &Path, args: &[&str], target: &str) -> Result<PathBuf> {
    let mut cmd = cmd::cargo();
    cmd.args(args)
        .args(["--no-run", "--message-format=json"])
        .current_dir(root);
    let stdout = cmd::captured(&mut cmd)?;
    for line in stdout.lines() {
        let Ok(msg) = serde_json::from_str::<Value>(line) else {
            continue;
        };
        if msg["reason"] == "compiler-artifact"
            && msg["target"]["name"] == target
            && let Some(exe) = msg["executable"].as_str()
        {
            return Ok(PathBuf::from(exe));
        }
    }
    Err(format!("`{}` named no {target} executable", cmd::display(&cmd)).into())
}

/// Library names from `readelf -d` output's NEEDED entries.
pub fn needed_libs(readelf_dynamic: &str) -> Vec<String> {
    readelf_dynamic
        .lines()
        .filter(|l| l.contains("(NEEDED)"))
        .filter_map(|l| {
            let start = l.find('[')? + 1;
            let end = l[start..].find(']')? + start;
            Some(l[start..end].to_string())
        })
        .collect()
}

/// Defined dynamic symbols from `nm -D --defined-only` output.
pub fn defined_symbols(nm: &str) -> Vec<String> {
    nm.lines()
        .filter_map(|l| l.split_whitespace().last())
        .map(|s| s.split('@').next().unwrap_or(s).to_string())
        .collect()
}

/// The binary must need only `allowed_libs` (prefixes of NEEDED names), so it loads on any
/// Linux host, and export the whole FMI 2.0 API.
pub(crate) fn check_binary(so: &Path, allowed_libs: &[&str]) -> Result<()> {
    let dynamic = cmd::output("readelf", ["-d".as_ref(), so.as_os_str()])
        .map_err(|e| format!("{e}\n(readelf comes with binutils: apt-get install binutils)"))?;
    let foreign: Vec<String> = needed_libs(&dynamic)
        .into_iter()
        .filter(|lib| !allowed_libs.iter().any(|s| lib.starts_with(s)))
        .collect();
    if !foreign.is_empty() {
        return Err(format!(
            "{} needs non-system shared libraries {foreign:?}; the .fmu would not load elsewhere",
            so.display()
        )
        .into());
    }
    let nm = cmd::output(
        "nm",
        ["-D".as_ref(), "--defined-only".as_ref(), so.as_os_str()],
    )?;
    let symbols = defined_symbols(&nm);
    let missing: Vec<&str> = FMI2_FUNCTIONS
        .iter()
        .copied()
        .filter(|f| !symbols.iter().any(|s| s == f))
        .collect();
    if !missing.is_empty() {
        return Err(format!(
            "{} does not export {} of the 44 FMI 2.0 functions: {}",
            so.display(),
            missing.len(),
            missing.join(", ")
        )
        .into());
    }
    Ok(())
}

/// Files under `dir`, recursively, as (path, forward-slash name relative to `dir`), sorted.
fn files_under(dir: &Path) -> Result<Vec<(PathBuf, String)>> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in fs::read_dir(&d).map_err(|e| format!("cannot read {}: {e}", d.display()))? {
            let path = entry?.path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let rel = path.strip_prefix(dir)?;
                let name: Vec<String> = rel
                    .components()
                    .map(|c| c.as_os_str().to_string_lossy().into_owned())
                    .collect();
                out.push((path, name.join("/")));
            }
        }
    }
    out.sort_by(|a, b| a.1.cmp(&b.1));
    Ok(out)
}

/// Writes the archive; entries are (name inside the zip, bytes, unix mode).
pub(crate) fn write_zip(path: &Path, entries: &[(String, Vec<u8>, u32)]) -> Result<()> {
    // Written beside the target and renamed, so a host never sees a half-written .fmu.
    let tmp = path.with_extension("fmu.part");
    let file =
        fs::File::create(&tmp).map_err(|e| format!("cannot create {}: {e}", tmp.display()))?;
    // A seekable File lets zip patch sizes into the local headers: no data descriptors.
    let mut zip = ZipWriter::new(file);
    for (name, bytes, mode) in entries {
        let options = SimpleFileOptions::default()
            .compression_method(CompressionMethod::Deflated)
            .unix_permissions(*mode);
        zip.start_file(name.as_str(), options)?;
        zip.write_all(bytes)?;
    }
    zip.finish()?.sync_all()?;
    fs::rename(&tmp, path)?;
    Ok(())
}

/// Builds and packages the .fmu; returns its path.
pub fn build_fmu(root: &Path) -> Result<PathBuf> {
    println!("xtask fmu: building halfcar-fmu (release)");
    let art = cargo_build(root)?;
    let md_path = art.out_dir.join("modelDescription.xml");
    let xml = fs::read_to_string(&md_path)
        .map_err(|e| format!("cannot read {}: {e}", md_path.display()))?;
    let info = doc::parse(&xml)?;
    let id = info.model_identifier()?.to_string();
    check_binary(&art.cdylib, &SYSTEM_LIBS)?;

    let mut entries: Vec<(String, Vec<u8>, u32)> = vec![
        (
            "modelDescription.xml".into(),
            xml.clone().into_bytes(),
            0o644,
        ),
        (
            format!("binaries/linux64/{id}.so"),
            fs::read(&art.cdylib)?,
            0o755,
        ),
    ];
    let resources = root.join("resources");
    if resources.is_dir() {
        for (path, rel) in files_under(&resources)? {
            entries.push((format!("resources/{rel}"), fs::read(path)?, 0o644));
        }
    }
    entries.push((
        "documentation/index.html".into(),
        doc::render(&info).into_bytes(),
        0o644,
    ));

    // target/ is wherever cargo put the cdylib: <target>/release/lib….so.
    let target_dir = art
        .cdylib
        .parent()
        .and_then(Path::parent)
        .ok_or("unexpected cdylib location")?;
    let fmu_dir = target_dir.join("fmu");
    fs::create_dir_all(&fmu_dir)?;
    let fmu = fmu_dir.join(format!("{id}.fmu"));
    write_zip(&fmu, &entries)?;
    let size = fs::metadata(&fmu)?.len();
    println!(
        "xtask fmu: wrote {} ({size} bytes, {} entries: {})",
        fmu.display(),
        entries.len(),
        entries
            .iter()
            .map(|e| e.0.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(fmu)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_cdylib_and_out_dir_of_the_same_package() {
        let lines = [
            r#"{"reason":"build-script-executed","package_id":"other 1.0","out_dir":"/x/other"}"#,
            r#"{"reason":"build-script-executed","package_id":"path+file:///w#halfcar-fmu@0.1.0","out_dir":"/t/build/h-1/out"}"#,
            "not json",
            r#"{"reason":"compiler-artifact","package_id":"path+file:///w#halfcar-fmu@0.1.0","target":{"name":"halfcar_fmu","kind":["cdylib","rlib"]},"filenames":["/t/release/libhalfcar_fmu.so","/t/release/libhalfcar_fmu.rlib"]}"#,
            r#"{"reason":"build-finished","success":true}"#,
        ];
        let a = parse_cargo_messages(lines).unwrap();
        assert_eq!(a.cdylib, PathBuf::from("/t/release/libhalfcar_fmu.so"));
        assert_eq!(a.out_dir, PathBuf::from("/t/build/h-1/out"));
    }

    #[test]
    fn failed_build_is_an_error() {
        let lines = [r#"{"reason":"build-finished","success":false}"#];
        assert!(parse_cargo_messages(lines).is_err());
    }

    #[test]
    fn reads_needed_entries_and_symbols() {
        let dynamic = " 0x0000000000000001 (NEEDED)             Shared library: [libgcc_s.so.1]\n \
                       0x0000000000000001 (NEEDED)             Shared library: [libc.so.6]\n \
                       0x000000000000000e (SONAME)             Library soname: [x.so]\n";
        assert_eq!(needed_libs(dynamic), ["libgcc_s.so.1", "libc.so.6"]);
        let nm = "0000000000012340 T fmi2DoStep\n0000000000012350 T fmi2GetReal@@V1\n";
        assert_eq!(defined_symbols(nm), ["fmi2DoStep", "fmi2GetReal"]);
    }
}
