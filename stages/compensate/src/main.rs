//! `dhcal-compensate`: flags and files only; the work is in the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use dhcal_core::cli;
use dhcal_core::ik::IkSettings;

/// Joint setpoints that put the calibrated model's tool point on given targets: inverse
/// kinematics (damped least squares, within joint limits) started from the nominal model's
/// solution. Trajectories (waypoints with velocities) follow the paper's Eq. 3 Cartesian cubic.
/// A model with play or compliance gets encoder commands that invert its joint model, and every
/// static target a pre-target point so that it is approached from one side (--approach).
/// Exit 0 on success, 2 on bad usage or input, 1 when a target is out of reach.
#[derive(Debug, Parser)]
#[command(name = "dhcal-compensate", version, about, long_about = None)]
struct Args {
    /// Calibrated model (dhcal.robot/1) that the setpoints are for.
    #[arg(long, value_name = "FILE")]
    robot: PathBuf,
    /// Targets (dhcal.targets/1): points and/or trajectories, positions in m in the base frame.
    #[arg(long, value_name = "FILE")]
    targets: PathBuf,
    /// Output setpoints (dhcal.setpoints/1 JSON); `-` writes to stdout.
    #[arg(long, value_name = "FILE")]
    output: PathBuf,
    /// Nominal model (dhcal.robot/1): its IK solution seeds the calibrated one and is written
    /// beside it as `nominal_joints_rad` (the uncompensated command).
    #[arg(long, value_name = "FILE")]
    nominal: Option<PathBuf>,
    /// Encoder scales (dhcal.encoders/1), or else --session's; without either, the robot's
    /// per-link `encoder` fields, if any (without scales no `encoder_counts` are written).
    #[arg(long, value_name = "FILE", conflicts_with = "session")]
    encoders: Option<PathBuf>,
    /// session.json (dhcal.session/1): take the encoder scales (counts per revolution, gear
    /// ratio, zero in counts, sign) from its `encoders` section, the ones dhcal-ingest-encoders
    /// reads the recorded counts with, matched to the robot's joints by link name.
    #[arg(long, value_name = "FILE")]
    session: Option<PathBuf>,
    /// Also write the trajectory setpoints as MCAP (channel /setpoints, log_time = sample time).
    #[arg(long, value_name = "FILE")]
    output_mcap: Option<PathBuf>,
    /// Trajectory sampling rate, in Hz. All trajectories together may take at most 1000000
    /// samples (duration x rate, plus the end), else the run is refused (exit 2).
    #[arg(long, value_name = "HZ", default_value_t = 100.0, value_parser = cli::finite_positive)]
    rate_hz: f64,
    /// A target counts as reached when the calibrated model's tool point is within this
    /// distance of it, in m.
    #[arg(long, value_name = "M", default_value_t = IkSettings::default().tolerance_m, value_parser = cli::finite_positive)]
    tolerance_m: f64,
    /// Damped least-squares iterations per start, at most (a count).
    #[arg(long, value_name = "N", default_value_t = IkSettings::default().max_iterations, value_parser = cli::at_least(1))]
    max_iterations: usize,
    /// Quasi-random IK starts tried besides the reference configuration (a count).
    #[arg(long, value_name = "N", default_value_t = IkSettings::default().seeds, value_parser = cli::at_least(0))]
    seeds: usize,
    /// Side every joint approaches static targets from, when the calibrated model has play:
    /// +1 or -1 per movable joint, comma-separated (default +1 for all). Each target is preceded
    /// by a pre-target point max(2 x play, 2 mrad) short of it against this side.
    #[arg(long, value_name = "SIGNS", value_parser = dhcal_compensate::parse_approach, allow_hyphen_values = true)]
    approach: Option<Signs>,
}

/// One sign per joint (an alias, so that clap takes the flag as one value).
type Signs = Vec<i8>;

fn main() -> ExitCode {
    let a = Args::parse();
    dhcal_core::cli::run(dhcal_compensate::STAGE, || {
        dhcal_compensate::run(&dhcal_compensate::Options {
            robot: a.robot,
            targets: a.targets,
            output: a.output,
            nominal: a.nominal,
            encoders: a.encoders,
            session: a.session,
            output_mcap: a.output_mcap,
            rate_hz: a.rate_hz,
            ik: IkSettings {
                tolerance_m: a.tolerance_m,
                max_iterations: a.max_iterations,
                seeds: a.seeds,
                ..IkSettings::default()
            },
            approach: a.approach,
        })
    })
}
