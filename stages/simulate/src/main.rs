//! `dhcal-simulate`: flags and files only; the simulation is in the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

/// Write a complete raw calibration session (Vicon Nexus CSV and encoder CSV per recording,
/// session.json, board.json, robot.json, truth.robot.json; with a `closed_loop` section also
/// closed-loop.targets.json and a copy of the scenario) from a truth model and a scenario.
/// With `--execute`, play one closed-loop run's setpoints on the truth arm instead and write
/// that run's vicon.csv and encoders.csv.
#[derive(Parser)]
#[command(name = "dhcal-simulate", version)]
struct Args {
    /// The real arm's geometry (`dhcal.robot/1`; lengths m, angles deg).
    #[arg(long, value_name = "FILE")]
    truth: PathBuf,
    /// The scenario (`dhcal.scenario/1`): board layout and poses (m, deg), recordings, Vicon
    /// rate (Hz) and noise (m), encoder rate (Hz) and clock offset (s), backlash (rad),
    /// compliance (rad/N m), seed, closed-loop targets and cycles.
    #[arg(long, value_name = "FILE")]
    scenario: PathBuf,
    /// Folder the session (or, with --execute, the run's recordings) is written into.
    #[arg(long, value_name = "DIR")]
    output_dir: PathBuf,
    /// Execute these setpoints (`dhcal.setpoints/1`, rad) as closed-loop run --run of --session.
    #[arg(long, value_name = "FILE", requires_all = ["run", "session"])]
    execute: Option<PathBuf>,
    /// The closed-loop run's name (with --execute).
    #[arg(long, value_name = "NAME")]
    run: Option<String>,
    /// The simulated session.json holding the run's protocol (with --execute).
    #[arg(long, value_name = "FILE")]
    session: Option<PathBuf>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    dhcal_core::cli::run("dhcal-simulate", || match &args.execute {
        Some(setpoints) => dhcal_simulate::closed_loop::execute(&dhcal_simulate::closed_loop::Execute {
            truth: &args.truth,
            scenario: &args.scenario,
            session: args.session.as_deref().expect("clap: requires"),
            run: args.run.as_deref().expect("clap: requires"),
            setpoints,
            output_dir: &args.output_dir,
        })
        .map(|_| ()),
        None => dhcal_simulate::run(&args.truth, &args.scenario, &args.output_dir).map(|_| ()),
    })
}
