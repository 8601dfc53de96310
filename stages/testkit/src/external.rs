//! Data kept outside the repository (licences that forbid copying it in, or sheer size), read
//! from the shared folder: `DHCAL_SHARED`, else `<workspace root>/../shared`. Where a file is
//! absent a test prints one `SKIP:` line and returns, unless `DHCAL_REQUIRE_EXTERNAL=1`
//! (CI's `.ci/run` sets it), where the absence is a failure: a test that cannot see its data
//! must not pass there.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

/// The variable naming the shared data folder.
pub const SHARED_VAR: &str = "DHCAL_SHARED";
/// The variable that turns a skip for missing external data into a failure (`1`).
pub const REQUIRE_VAR: &str = "DHCAL_REQUIRE_EXTERNAL";

/// The shared data folder: `DHCAL_SHARED` when set and not empty, else the `shared` folder
/// beside the workspace root.
pub fn shared_root() -> PathBuf {
    shared_root_from(std::env::var_os(SHARED_VAR))
}

fn shared_root_from(var: Option<OsString>) -> PathBuf {
    match var {
        Some(v) if !v.is_empty() => PathBuf::from(v),
        _ => crate::workspace_root()
            .parent()
            .expect("the workspace root has a parent")
            .join("shared"),
    }
}

/// Whether missing external data is a failure (`DHCAL_REQUIRE_EXTERNAL=1`).
pub fn require_external() -> bool {
    std::env::var_os(REQUIRE_VAR).is_some_and(|v| v == "1")
}

/// The file or folder `rel` of the shared data folder (`external("data/paper/tables.json")`),
/// or None after one `SKIP:` line on stderr when it is absent. Panics instead where
/// `DHCAL_REQUIRE_EXTERNAL=1`.
#[track_caller]
pub fn external(rel: &str) -> Option<PathBuf> {
    resolve(&shared_root(), rel, require_external())
}

#[track_caller]
fn resolve(root: &Path, rel: &str, require: bool) -> Option<PathBuf> {
    let p = root.join(rel);
    if p.exists() {
        return Some(p);
    }
    report_absent(
        &format!("{} is absent", p.display()),
        &format!("external test data; set {SHARED_VAR} to the shared data folder"),
        require,
    );
    None
}

/// Something a test needs from outside the repository (`what`, with a `hint` on how to
/// provide it) is missing: one `SKIP:` line on stderr, or a panic where
/// `DHCAL_REQUIRE_EXTERNAL=1`. The caller returns early after it.
#[track_caller]
pub fn absent(what: &str, hint: &str) {
    report_absent(what, hint, require_external());
}

#[track_caller]
fn report_absent(what: &str, hint: &str, require: bool) {
    let test = std::thread::current().name().unwrap_or("?").to_string();
    if require {
        panic!("{test}: {what} ({hint}); {REQUIRE_VAR}=1 makes missing external data a failure");
    }
    eprintln!("SKIP: {test}: {what} ({hint}; {REQUIRE_VAR}=1 makes this a failure)");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_variable_names_the_root_and_an_empty_one_is_the_default() {
        assert_eq!(shared_root_from(Some("/x/y".into())), PathBuf::from("/x/y"));
        let default = crate::workspace_root().parent().unwrap().join("shared");
        assert_eq!(shared_root_from(Some("".into())), default);
        assert_eq!(shared_root_from(None), default);
    }

    #[test]
    fn a_present_file_is_found_and_a_missing_one_skips_or_panics() {
        let root = crate::workspace_root();
        assert_eq!(resolve(&root, "Cargo.toml", true), Some(root.join("Cargo.toml")));
        assert_eq!(resolve(&root, "no/such/file", false), None);
        let e = std::panic::catch_unwind(|| resolve(&root, "no/such/file", true)).unwrap_err();
        let msg = e.downcast_ref::<String>().expect("a formatted panic message");
        assert!(
            msg.contains("no/such/file is absent") && msg.contains(REQUIRE_VAR),
            "{msg}"
        );
    }
}
