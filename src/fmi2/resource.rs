//! `fmuResourceLocation` (a URI, FMI 2.0 §2.1.6) to the folder it names. Hosts spell the same
//! folder several ways: `file:///abs`, `file:/abs`, `file://localhost/abs`, on Windows
//! `file:///C:/abs` and UNC `file://server/share/abs`, with or without a trailing slash, with
//! percent-escapes; a few hand over a bare absolute path.
//!
//! The conversion to a path is the `url` crate's (`Url::to_file_path`), which knows each
//! system's rules (a remote host is a UNC share on Windows and an error elsewhere). Only what
//! the WHATWG parser forgives but a resource location must not be (a relative `file:` path, a
//! broken escape, `%00`) is checked here first.

use std::path::{Path, PathBuf};
use url::Url;

/// What the log should say about a resource location.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Note {
    /// Used, but not as the standard says (a bare path instead of a URI).
    Warning(String),
    /// Not usable: malformed, not `file:`, or not a folder of this machine.
    Error(String),
}

/// What became of a resource location: the folder (if usable) and what to log about it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Resolved {
    /// The resources folder, if the location named one on this machine.
    pub folder: Option<PathBuf>,
    /// Why the location was refused or only half understood, for the log.
    pub note: Option<Note>,
}

/// Resolves `location` (None for a NULL pointer). NULL and empty mean "no resources" with
/// nothing to log; a bare absolute path is used with a warning; anything else that is not a
/// `file:` URI of a local (or, on Windows, UNC) absolute path is refused with an error.
pub fn resolve(location: Option<&str>) -> Resolved {
    let Some(location) = location.filter(|s| !s.is_empty()) else {
        return Resolved {
            folder: None,
            note: None,
        };
    };
    if Path::new(location).is_absolute() {
        // Not a URI, but unambiguous: some importers pass the folder itself.
        return Resolved {
            folder: Some(PathBuf::from(location)),
            note: Some(Note::Warning(format!(
                "fmuResourceLocation \"{location}\" is a path, not a file: URI; used as a path"
            ))),
        };
    }
    match file_uri_to_path(location) {
        Ok(folder) => Resolved {
            folder: Some(folder),
            note: None,
        },
        Err(why) => Resolved {
            folder: None,
            note: Some(Note::Error(format!(
                "fmuResourceLocation \"{location}\" is not usable: {why}"
            ))),
        },
    }
}

/// The path a `file:` URI names on this system, or why it names none.
fn file_uri_to_path(location: &str) -> Result<PathBuf, String> {
    check_escapes(location)?;
    let url = Url::parse(location).map_err(|e| format!("not a URI ({e}; relative path?)"))?;
    if url.scheme() != "file" {
        return Err(format!("scheme \"{}\" is not file:", url.scheme()));
    }
    // WHATWG resolves `file:x` and `file://` against an empty base; a host must not.
    let rest = &location[location.find(':').map_or(0, |colon| colon + 1)..];
    let after_host = match rest.strip_prefix("//") {
        Some(authority) => authority.find('/').map(|slash| &authority[slash..]),
        None => Some(rest),
    };
    if !after_host.is_some_and(|p| p.starts_with('/')) {
        return Err("not an absolute path".into());
    }
    let path = url.to_file_path().map_err(|()| match url.host_str() {
        Some(host) if !cfg!(windows) => format!("host \"{host}\" is not this machine"),
        _ => "not an absolute path on this system".to_string(),
    })?;
    if path.as_os_str().as_encoded_bytes().contains(&0) {
        return Err("it contains %00".into());
    }
    Ok(path)
}

/// Every `%` must start a two-digit hex escape: the URL parser would keep a broken one as text.
fn check_escapes(location: &str) -> Result<(), String> {
    let bytes = location.as_bytes();
    for (i, _) in bytes.iter().enumerate().filter(|(_, b)| **b == b'%') {
        let hex = |k: usize| bytes.get(k).is_some_and(u8::is_ascii_hexdigit);
        if !(hex(i + 1) && hex(i + 2)) {
            return Err(format!("bad percent-escape at byte {i}"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn folder(location: &str) -> Option<PathBuf> {
        let r = resolve(Some(location));
        if r.folder.is_some() && location.starts_with("file:") {
            assert_eq!(r.note, None, "{location}");
        }
        r.folder
    }

    fn p(s: &str) -> Option<PathBuf> {
        Some(PathBuf::from(s))
    }

    fn refused(location: &str, why: &str) {
        let r = resolve(Some(location));
        assert_eq!(r.folder, None, "{location}");
        match r.note {
            Some(Note::Error(e)) => assert!(e.contains(location) && e.contains(why), "{e}"),
            other => panic!("{location}: expected an error, got {other:?}"),
        }
    }

    #[test]
    fn null_and_empty_mean_no_resources_without_a_note() {
        for location in [None, Some("")] {
            assert_eq!(
                resolve(location),
                Resolved {
                    folder: None,
                    note: None
                }
            );
        }
    }

    #[test]
    fn other_schemes_and_relative_paths_are_refused_with_an_error() {
        refused("http://example.com/resources", "scheme \"http\"");
        refused("https:///tmp/r", "scheme \"https\"");
        refused("resources", "not a URI");
        refused("./resources", "not a URI");
        refused("file:resources", "not an absolute path");
        refused("file://", "not an absolute path");
        refused("file://server", "not an absolute path");
    }

    #[test]
    fn bad_escapes_are_refused_with_an_error() {
        refused("file:///tmp/%", "bad percent-escape");
        refused("file:///tmp/%2", "bad percent-escape");
        refused("file:///tmp/%zz", "bad percent-escape");
        refused("file:///tmp/%+1", "bad percent-escape");
        refused("file:///tmp/a%00b", "%00");
    }

    /// The forms of a Unix host (Linux, macOS).
    #[cfg(unix)]
    mod unix {
        use super::*;

        #[test]
        fn three_slashes() {
            assert_eq!(folder("file:///tmp/fmu/resources"), p("/tmp/fmu/resources"));
            assert_eq!(
                folder("file:///tmp/fmu/resources/"),
                p("/tmp/fmu/resources/")
            );
            assert_eq!(folder("file:///"), p("/"));
        }

        #[test]
        fn one_slash() {
            assert_eq!(folder("file:/tmp/fmu/resources"), p("/tmp/fmu/resources"));
            assert_eq!(folder("file:/tmp/fmu/resources/"), p("/tmp/fmu/resources/"));
        }

        #[test]
        fn localhost() {
            assert_eq!(folder("file://localhost/tmp/r"), p("/tmp/r"));
            assert_eq!(folder("file://LOCALHOST/tmp/r/"), p("/tmp/r/"));
            assert_eq!(folder("FILE:///tmp/r"), p("/tmp/r"));
        }

        #[test]
        fn percent_escapes_are_decoded() {
            assert_eq!(folder("file:///tmp/my%20fmu/res"), p("/tmp/my fmu/res"));
            assert_eq!(folder("file:///tmp/%C3%A9t%c3%a9"), p("/tmp/été"));
            assert_eq!(folder("file:///tmp/100%25"), p("/tmp/100%"));
            // Bytes that are not UTF-8 are still a valid Unix path.
            let r = resolve(Some("file:///tmp/%FF")).folder.unwrap();
            assert_eq!(r.as_os_str().as_encoded_bytes(), b"/tmp/\xff");
        }

        #[test]
        fn query_and_fragment_are_not_path() {
            assert_eq!(folder("file:///tmp/r?x=1"), p("/tmp/r"));
            assert_eq!(folder("file:///tmp/r#top"), p("/tmp/r"));
        }

        #[test]
        fn bare_absolute_path_is_used_with_a_warning() {
            let r = resolve(Some("/tmp/fmu/resources"));
            assert_eq!(r.folder, p("/tmp/fmu/resources"));
            assert!(
                matches!(r.note, Some(Note::Warning(w)) if w.contains("not a file: URI")),
                "a warning"
            );
        }

        #[test]
        fn a_remote_host_is_not_this_machine() {
            refused("file://server/share/r", "host \"server\"");
        }
    }

    /// The forms of a Windows host (run natively or under Wine).
    #[cfg(windows)]
    mod windows {
        use super::*;

        #[test]
        fn drive_letter_forms() {
            assert_eq!(folder("file:///C:/x"), p(r"C:\x"));
            assert_eq!(folder("file:/C:/x"), p(r"C:\x"));
            assert_eq!(folder("file://localhost/C:/x"), p(r"C:\x"));
            assert_eq!(
                folder("FILE:///c:/models/resources/"),
                p(r"c:\models\resources\")
            );
            assert_eq!(folder("file:///C%3A/x"), p(r"C:\x"));
        }

        #[test]
        fn unc_share() {
            assert_eq!(folder("file://server/share/x"), p(r"\\server\share\x"));
        }

        #[test]
        fn percent_escapes_are_decoded() {
            assert_eq!(folder("file:///C:/my%20fmu/res"), p(r"C:\my fmu\res"));
            assert_eq!(folder("file:///C:/%C3%A9t%c3%a9"), p(r"C:\été"));
            assert_eq!(folder("file:///C:/100%25"), p(r"C:\100%"));
            // Windows paths are Unicode: a byte that is not UTF-8 names no file.
            refused("file:///C:/%FF", "not an absolute path on this system");
        }

        #[test]
        fn query_and_fragment_are_not_path() {
            assert_eq!(folder("file:///C:/r?x=1"), p(r"C:\r"));
            assert_eq!(folder("file:///C:/r#top"), p(r"C:\r"));
        }

        #[test]
        fn bare_absolute_path_is_used_with_a_warning() {
            let r = resolve(Some(r"C:\models\resources"));
            assert_eq!(r.folder, p(r"C:\models\resources"));
            assert!(matches!(r.note, Some(Note::Warning(_))), "a warning");
        }

        #[test]
        fn a_path_without_a_drive_is_refused() {
            refused("file:///tmp/r", "not an absolute path on this system");
        }
    }
}
