//! `dhcal-plan`: flags and files only; the plan is in the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

/// Check a session.json and write the make variables of its plan (recordings, fits, raw
/// files, with paths under `$(RAW)/`) for the Makefile to include.
#[derive(Parser)]
#[command(name = "dhcal-plan", version)]
struct Args {
    /// session.json (`dhcal.session/1`).
    #[arg(long, value_name = "FILE")]
    session: PathBuf,
    /// Output session.mk.
    #[arg(long, value_name = "FILE")]
    output: PathBuf,
}

fn main() -> ExitCode {
    let args = Args::parse();
    dhcal_core::cli::run("dhcal-plan", || dhcal_plan::run(&args.session, &args.output))
}
