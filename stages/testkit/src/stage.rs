//! Running a stage binary (a test passes `env!("CARGO_BIN_EXE_<name>")`) and asserting its exit
//! code with its stderr and stdout in the failure message, so a failing run says why.

use std::ffi::OsStr;
use std::process::{Command, Output};

/// Run `bin` with `args` to completion and return what it did.
pub fn run_stage<I, S>(bin: impl AsRef<OsStr>, args: I) -> Output
where
    I: IntoIterator<Item = S>,
    S: AsRef<OsStr>,
{
    let bin = bin.as_ref();
    Command::new(bin)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", bin.to_string_lossy()))
}

/// Assert that `out` exited with `code`; on failure the message holds its stderr and stdout.
#[track_caller]
pub fn assert_exit(out: &Output, code: i32) {
    assert_eq!(
        out.status.code(),
        Some(code),
        "exit status {} where {code} was expected\n--- stderr:\n{}\n--- stdout:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr),
        String::from_utf8_lossy(&out.stdout)
    );
}
