//! `dhcal-ingest-vicon`: flags and files only; the conversion is in the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

/// Convert a Vicon recording (Nexus CSV Trajectories export in mm, cm or m, C3D, or a ROS 2 bag of
/// rigid-body poses) into mocap.mcap (`/mocap/markers`, positions in m, log_time = frame time in
/// ns from the first frame).
#[derive(Parser)]
#[command(name = "dhcal-ingest-vicon", version)]
struct Args {
    /// The recording: a Nexus CSV (or tab-delimited .txt) export, a .c3d file, or a ROS 2 .mcap.
    #[arg(long, value_name = "FILE")]
    input: PathBuf,
    /// Output mocap.mcap.
    #[arg(long, value_name = "FILE", required_unless_present = "list")]
    output: Option<PathBuf>,
    /// ROS 2 bags: print the topics (name, type, encoding, messages) and exit.
    #[arg(long)]
    list: bool,
    /// ROS 2 bags: pose topics to read (TFMessage, TransformStamped, PoseStamped; also
    /// PoseWithCovarianceStamped and Odometry when named). Default: every TFMessage,
    /// TransformStamped and PoseStamped topic. Repeatable.
    #[arg(long, value_name = "TOPIC")]
    topic: Vec<String>,
    /// ROS 2 bags: keep only bodies (child frames) matching these globs. Repeatable.
    #[arg(long, value_name = "GLOB")]
    body: Vec<String>,
    /// No progress line on stderr (there is none anyway unless stderr is a terminal).
    #[arg(long, short)]
    quiet: bool,
}

fn main() -> ExitCode {
    let args = Args::parse();
    dhcal_core::cli::run("dhcal-ingest-vicon", || {
        if args.list {
            if !dhcal_ingest_vicon::is_mcap(&args.input) {
                return Err(dhcal_core::Error::usage("--list reads ROS 2 bags (.mcap) only"));
            }
            print!("{}", dhcal_ingest_vicon::list(&args.input)?);
            return Ok(());
        }
        let output = args.output.as_deref().expect("clap requires --output");
        if dhcal_ingest_vicon::is_mcap(&args.input) {
            dhcal_ingest_vicon::run_ros2(&args.input, output, &args.topic, &args.body, args.quiet).map(|_| ())
        } else if !args.topic.is_empty() || !args.body.is_empty() {
            Err(dhcal_core::Error::usage(
                "--topic and --body apply to ROS 2 bags (.mcap) only",
            ))
        } else {
            dhcal_ingest_vicon::run(&args.input, output, args.quiet).map(|_| ())
        }
    })
}
