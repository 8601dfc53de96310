//! `dhcal-ingest-encoders`: flags and files only; the conversion is in the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

/// Convert an encoder log CSV (time in s, counts per joint) into joints.mcap (`/joints`,
/// joint angles in rad) using the encoder configuration of a session, or the
/// `sensor_msgs/msg/JointState` samples of a ROS 2 bag (.mcap).
#[derive(Parser)]
#[command(name = "dhcal-ingest-encoders", version)]
struct Args {
    /// Encoder log CSV: a time column (s, encoder clock) and one integer counts column per joint.
    #[arg(long, value_name = "FILE")]
    input: PathBuf,
    /// session.json (`dhcal.session/1`) whose `encoders` section maps counts to rad
    /// (counts per revolution, gear ratio, zero count, sign).
    #[arg(long, value_name = "FILE")]
    session: PathBuf,
    /// Output joints.mcap (log_time = sample time in ns on the encoder clock).
    #[arg(long, value_name = "FILE")]
    output: PathBuf,
    /// ROS 2 bags (.mcap input): JointState topics to read (default: every JointState topic).
    /// Each session joint is matched to a JointState name by its `column`, else its link name.
    #[arg(long, value_name = "TOPIC")]
    topic: Vec<String>,
    /// No progress line on stderr (there is none anyway unless stderr is a terminal).
    #[arg(long, short)]
    quiet: bool,
}

fn main() -> ExitCode {
    let args = Args::parse();
    dhcal_core::cli::run("dhcal-ingest-encoders", || {
        let is_mcap = args
            .input
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
        if is_mcap {
            dhcal_ingest_encoders::run_ros2(&args.input, &args.session, &args.output, &args.topic).map(|_| ())
        } else if !args.topic.is_empty() {
            Err(dhcal_core::Error::usage(
                "--topic applies to ROS 2 bags (.mcap) only",
            ))
        } else {
            dhcal_ingest_encoders::run(&args.input, &args.session, &args.output, args.quiet).map(|_| ())
        }
    })
}
