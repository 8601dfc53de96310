//! `dhcal-simulate`: flags and files only; the simulation is in the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

/// Write a complete raw calibration session (Vicon Nexus CSV and encoder CSV per recording,
/// session.json, board.json, robot.json, truth.robot.json) from a truth model and a scenario.
#[derive(Parser)]
#[command(name = "dhcal-simulate", version)]
struct Args {
    /// The real arm's geometry (`dhcal.robot/1`; lengths m, angles deg).
    #[arg(long, value_name = "FILE")]
    truth: PathBuf,
    /// The scenario (`dhcal.scenario/1`): board layout and poses (m, deg), recordings, Vicon
    /// rate (Hz) and noise (m), encoder rate (Hz) and clock offset (s), backlash (rad),
    /// compliance (rad/N m), seed.
    #[arg(long, value_name = "FILE")]
    scenario: PathBuf,
    /// Folder the session is written into (created if missing).
    #[arg(long, value_name = "DIR")]
    output_dir: PathBuf,
}

fn main() -> ExitCode {
    let args = Args::parse();
    dhcal_core::cli::run("dhcal-simulate", || {
        dhcal_simulate::run(&args.truth, &args.scenario, &args.output_dir).map(|_| ())
    })
}
