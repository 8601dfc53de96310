//! `dhcal-ingest-vicon`: flags and files only; the conversion is in the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

/// Convert a Vicon recording (Nexus CSV Trajectories export in mm, cm or m, or C3D) into mocap.mcap
/// (`/mocap/markers`, positions in m, log_time = frame time in ns from the first frame).
#[derive(Parser)]
#[command(name = "dhcal-ingest-vicon", version)]
struct Args {
    /// The Vicon recording: a Nexus CSV (or tab-delimited .txt) export, or a .c3d file.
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
