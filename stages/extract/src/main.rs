//! `dhcal-extract`: flags and files only; dwell finding and pairing are in the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use dhcal_core::Error;

/// Find the static dwells of a recording (joint speed below a threshold in rad/s for a minimum
/// time in s), average them, pair them with the cavities (calibration) or targets
/// (verification) in visiting order, and write dhcal.observations/1 (joints in rad, positions in
/// m, base frame). A dwell at the start or end of the recording that is one too many is the arm's
/// rest and is dropped (a note on stderr); a calibration dwell nearer another cavity than its own
/// (after the nominal model's median error is taken off) refuses the visiting order. With --run,
/// extract a closed-loop run (pose visits and trajectory traverses, dhcal.run/1) instead; with
/// --merge, pool observation files.
#[derive(Parser)]
#[command(name = "dhcal-extract", version)]
struct Args {
    /// session.json: the recording's visiting order or targets (m) and the dwell settings
    /// (max_joint_speed_rad_s, max_marker_speed_m_s, min_dwell_s, trim_s, pair_tolerance_m).
    #[arg(long, value_name = "FILE", required_unless_present = "merge")]
    session: Option<PathBuf>,
    /// Name of the recording in the session.
    #[arg(long, value_name = "NAME", required_unless_present_any = ["merge", "run"], conflicts_with = "run")]
    recording: Option<String>,
    /// Name of a closed-loop run in the session: write its dhcal.run/1 (needs --setpoints and
    /// --mocap) instead of observations.
    #[arg(long, value_name = "NAME", requires_all = ["setpoints", "mocap"])]
    run: Option<String>,
    /// The setpoints the run executed (`dhcal.setpoints/1`, rad), with --run.
    #[arg(long, value_name = "FILE")]
    setpoints: Option<PathBuf>,
    /// Nominal robot model (`dhcal.robot/1`), to check each dwell against its cavity.
    #[arg(long, value_name = "FILE", required_unless_present = "merge")]
    robot: Option<PathBuf>,
    /// joints.mcap of the recording (rad, encoder clock).
    #[arg(long, value_name = "FILE", required_unless_present = "merge")]
    joints: Option<PathBuf>,
    /// cavities.json of the recording (cavities in the base frame, base registration).
    #[arg(long, value_name = "FILE", required_unless_present = "merge")]
    cavities: Option<PathBuf>,
    /// mocap.mcap of the recording: the end-effector marker (m); required for verification.
    #[arg(long, value_name = "FILE")]
    mocap: Option<PathBuf>,
    /// Pool these observation files into --output (ids must be unique).
    #[arg(long, value_name = "FILE", num_args = 1.., conflicts_with_all = ["session", "recording", "run", "robot", "joints", "cavities", "mocap"])]
    merge: Vec<PathBuf>,
    /// Output observations (`dhcal.observations/1`), or with --run the run (`dhcal.run/1`).
    #[arg(long, value_name = "FILE")]
    output: PathBuf,
}

fn main() -> ExitCode {
    let args = Args::parse();
    dhcal_core::cli::run("dhcal-extract", || {
        if !args.merge.is_empty() {
            let inputs: Vec<&std::path::Path> = args.merge.iter().map(|p| p.as_path()).collect();
            return dhcal_extract::merge(&inputs, &args.output);
        }
        let need = |o: &Option<PathBuf>, flag: &str| {
            o.clone()
                .ok_or_else(|| Error::usage(format!("--{flag} is required")))
        };
        let (session, robot) = (need(&args.session, "session")?, need(&args.robot, "robot")?);
        let (joints, cavities) = (need(&args.joints, "joints")?, need(&args.cavities, "cavities")?);
        if let Some(run) = &args.run {
            return dhcal_extract::run_closed_loop(
                &dhcal_extract::RunInputs {
                    session: &session,
                    run,
                    robot: &robot,
                    setpoints: &need(&args.setpoints, "setpoints")?,
                    joints: &joints,
                    cavities: &cavities,
                    mocap: &need(&args.mocap, "mocap")?,
                },
                &args.output,
            );
        }
        let recording = args
            .recording
            .clone()
            .ok_or_else(|| Error::usage("--recording is required"))?;
        let inputs = dhcal_extract::Inputs {
            session: &session,
            recording: &recording,
            robot: &robot,
            joints: &joints,
            cavities: &cavities,
            mocap: args.mocap.as_deref(),
        };
        dhcal_extract::run(&inputs, &args.output)
    })
}
