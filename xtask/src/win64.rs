//! The win64 binary of the .fmu: the same crate cross-built for `x86_64-pc-windows-gnu` with
//! Debian's mingw-w64 as linker (`.cargo/config.toml`), and checked as the Linux one is:
//! system DLLs only, all 44 FMI 2.0 functions exported.

use crate::fmu::{self, Artifacts};
use crate::{Result, cmd};
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The Rust target of the win64 binary.
pub const TARGET: &str = "x86_64-pc-windows-gnu";
/// The linker `.cargo/config.toml` names for TARGET (Debian: gcc-mingw-w64-x86-64).
pub const LINKER: &str = "x86_64-w64-mingw32-gcc";
/// Reads a PE file's import and export tables (Debian: binutils-mingw-w64-x86-64).
const OBJDUMP: &str = "x86_64-w64-mingw32-objdump";

/// DLLs that every Windows 10 or later has in System32 (compared case-insensitively). What
/// Rust's std and the mingw runtime import; a MinGW runtime DLL (libgcc_s_seh-1,
/// libwinpthread-1, libstdc++-6) would not be found on a user's machine.
const SYSTEM_DLLS: [&str; 9] = [
    "kernel32.dll",
    "ntdll.dll",
    "msvcrt.dll",
    "bcryptprimitives.dll",
    "api-ms-win-core-synch-l1-2-0.dll",
    "advapi32.dll",
    "userenv.dll",
    "ws2_32.dll",
    "bcrypt.dll",
];

/// Why the win64 binary cannot be built here, or None when the Rust target and the linker are
/// both installed.
pub fn missing_toolchain() -> Option<String> {
    let rustc = std::env::var_os("RUSTC").unwrap_or_else(|| "rustc".into());
    let sysroot = Command::new(&rustc)
        .args(["--print", "sysroot"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| PathBuf::from(String::from_utf8_lossy(&o.stdout).trim()));
    let has_target = sysroot.is_some_and(|s| s.join("lib/rustlib").join(TARGET).is_dir());
    let has_linker = Command::new(LINKER)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    let mut missing = Vec::new();
    if !has_target {
        missing.push(format!(
            "the Rust target {TARGET} is not installed (rustup target add {TARGET})"
        ));
    }
    if !has_linker {
        missing.push(format!(
            "the linker {LINKER} is missing (apt-get install gcc-mingw-w64-x86-64)"
        ));
    }
    (!missing.is_empty()).then(|| missing.join(" and "))
}

/// bindgen's extra clang arguments for TARGET, read by fmi-sys's build script.
const BINDGEN_ARGS_VAR: &str = "BINDGEN_EXTRA_CLANG_ARGS_x86_64_pc_windows_gnu";

/// Points bindgen (in fmi-sys's build script) at the compiler's own headers for TARGET.
/// libclang finds the mingw-w64 C headers by itself, but not the compiler-builtin ones they
/// include (`mm_malloc.h`): Debian's libclang, loaded from /usr/lib/x86_64-linux-gnu,
/// looks for its resource directory beside that path, where there is none, and a native
/// build only works because GCC's Linux headers are found instead. mingw-w64 GCC names its
/// builtin-header folder itself. A value the user set is kept.
pub fn set_bindgen_env(cmd: &mut Command) -> Result<()> {
    if std::env::var_os(BINDGEN_ARGS_VAR).is_some() {
        return Ok(());
    }
    let include = cmd::output(LINKER, ["-print-file-name=include"])?;
    let include = include.trim();
    if !Path::new(include).join("mm_malloc.h").is_file() {
        return Err(format!(
            "`{LINKER} -print-file-name=include` gave {include}, which has no mm_malloc.h"
        )
        .into());
    }
    cmd.env(BINDGEN_ARGS_VAR, format!("-isystem {include}"));
    Ok(())
}

/// DLL names in `objdump -p` output's import table.
pub fn imported_dlls(objdump: &str) -> Vec<String> {
    objdump
        .lines()
        .filter_map(|l| l.trim().strip_prefix("DLL Name:"))
        .map(|n| n.trim().to_string())
        .collect()
}

/// Exported names in `objdump -p` output's `[Ordinal/Name Pointer] Table`.
pub fn exported_names(objdump: &str) -> Vec<String> {
    objdump
        .lines()
        .skip_while(|l| !l.contains("[Ordinal/Name Pointer] Table"))
        .skip(1)
        .map_while(|l| {
            let rest = l.trim().strip_prefix('[')?;
            let (_, name) = rest.split_once(']')?;
            Some(name.trim().to_string())
        })
        .collect()
}

/// Imports of `dll` that are not SYSTEM_DLLS.
pub fn foreign_imports(imports: &[String]) -> Vec<String> {
    imports
        .iter()
        .filter(|d| !SYSTEM_DLLS.iter().any(|s| s.eq_ignore_ascii_case(d)))
        .cloned()
        .collect()
}

/// The DLL must load on any Windows 10+ machine and export the whole FMI 2.0 API.
fn check_dll(dll: &Path) -> Result<Vec<String>> {
    let dump = cmd::output(OBJDUMP, ["-p".as_ref(), dll.as_os_str()])
        .map_err(|e| format!("{e}\n({OBJDUMP} comes with Debian's binutils-mingw-w64-x86-64)"))?;
    let imports = imported_dlls(&dump);
    if imports.is_empty() {
        return Err(format!("{OBJDUMP} -p {} shows no import table", dll.display()).into());
    }
    let foreign = foreign_imports(&imports);
    if !foreign.is_empty() {
        return Err(format!(
            "{} imports non-system DLLs {foreign:?}; it would not load on a user's Windows",
            dll.display()
        )
        .into());
    }
    fmu::check_exports(dll, &exported_names(&dump))?;
    Ok(imports)
}

/// Cross-builds the release DLL, checks it and returns it with the build's OUT_DIR.
pub fn build(root: &Path) -> Result<Artifacts> {
    println!("xtask fmu: building halfcar-fmu (release, {TARGET})");
    let art = fmu::cargo_build(root, Some(TARGET))?;
    let imports = check_dll(&art.cdylib)?;
    println!(
        "xtask fmu: {} ({} bytes) imports only system DLLs: {}",
        art.cdylib.display(),
        fs::metadata(&art.cdylib)?.len(),
        imports.join(", ")
    );
    Ok(art)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shape of `x86_64-w64-mingw32-objdump -p` (binutils 2.40), abridged.
    const DUMP: &str = "\
The Import Tables (interpreted .idata section contents)
 vma:            Hint    Time      Forward  DLL       First
                 Table   Stamp     Chain    Name      Thunk
 0002a000       0002a0a0 00000000 00000000 0002b3c4 0002a4c0

\tDLL Name: api-ms-win-core-synch-l1-2-0.dll
\tvma:  Hint/Ord Member-Name Bound-To
\t2b0c0       0  WakeByAddressAll

\tDLL Name: KERNEL32.dll
\tvma:  Hint/Ord Member-Name Bound-To
\t2b100     123  AddVectoredExceptionHandler

There is an export table in .edata at 0x6d3b8000

[Ordinal/Name Pointer] Table
\t[   0] fmi2CancelStep
\t[   1] fmi2DoStep

The Function Table (interpreted .pdata section contents)
";

    #[test]
    fn reads_imports_and_exports() {
        assert_eq!(
            imported_dlls(DUMP),
            ["api-ms-win-core-synch-l1-2-0.dll", "KERNEL32.dll"]
        );
        assert_eq!(exported_names(DUMP), ["fmi2CancelStep", "fmi2DoStep"]);
    }

    #[test]
    fn mingw_runtime_dlls_are_foreign() {
        let imports: Vec<String> = ["KERNEL32.dll", "libgcc_s_seh-1.dll", "msvcrt.dll"]
            .map(String::from)
            .into();
        assert_eq!(foreign_imports(&imports), ["libgcc_s_seh-1.dll"]);
    }
}
