//! `dhcal-ingest-vicon`: flags and files only; the conversion is in the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

/// Convert a Vicon Nexus CSV Trajectories export (mm, cm or m) into mocap.mcap
/// (`/mocap/markers`, positions in m, log_time = frame time in ns from the first frame).
#[derive(Parser)]
#[command(name = "dhcal-ingest-vicon", version)]
struct Args {
    /// The Vicon recording: a Nexus CSV (or tab-delimited .txt) export.
    #[arg(long, value_name = "FILE")]
    input: PathBuf,
    /// Output mocap.mcap.
    #[arg(long, value_name = "FILE")]
    output: PathBuf,
}

fn main() -> ExitCode {
    let args = Args::parse();
    dhcal_core::cli::run("dhcal-ingest-vicon", || {
        dhcal_ingest_vicon::run(&args.input, &args.output).map(|_| ())
    })
}
