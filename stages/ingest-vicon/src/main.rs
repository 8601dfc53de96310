//! `dhcal-ingest-vicon`: flags and files only; the conversion is in the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

/// Convert a Vicon recording (Nexus CSV Trajectories export in mm, cm or m, C3D, or a ROS 2 bag of
/// rigid-body poses) into mocap.mcap (`/mocap/markers`, positions in m, log_time = frame time in
/// ns from the first frame).
///
/// C3D: the points the file's POINT group lists as model outputs (ANGLES, FORCES, MOMENTS,
/// POWERS, SCALARS, REACTIONS: joint angles in degrees and the like, not positions) are left
/// out, with a note on stderr; --keep-model-outputs keeps them.
///
/// ROS 2 bags: every marker is written in one frame, the poses' parent frame
/// (header.frame_id): poses of more than one parent are refused (exit 2) naming the parents and
/// how many transforms each has, unless --tf-parent picks one. Static transforms (/tf_static)
/// are left out, with a note: they never change and are stamped whenever (often 0), so they are
/// no samples of a tracked body. Frames are the distinct header stamps in increasing order (the
/// bag's order does not matter), the poses of one stamp in one frame; time_s counts from the
/// first stamp. A body with two different poses at one stamp is refused; a non-finite
/// translation is a gap (null).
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
    /// TransformStamped and PoseStamped topic. Repeatable. Static transforms (/tf_static) are
    /// left out even when named.
    #[arg(long, value_name = "TOPIC")]
    topic: Vec<String>,
    /// ROS 2 bags: keep only bodies (child frames) matching these globs. Repeatable.
    #[arg(long, value_name = "GLOB")]
    body: Vec<String>,
    /// ROS 2 bags: ingest only the poses whose parent frame (header.frame_id) is NAME, e.g.
    /// `odom` or `world`; the others are skipped, with a note saying how many. Needed when the
    /// poses to ingest have more than one parent frame (a /tf tree).
    #[arg(long, value_name = "NAME")]
    tf_parent: Option<String>,
    /// C3D: keep the model outputs (the points POINT:ANGLES, FORCES, MOMENTS, POWERS, SCALARS,
    /// REACTIONS name) as markers, in the file's units as if they were positions.
    #[arg(long)]
    keep_model_outputs: bool,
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
        let done = if dhcal_ingest_vicon::is_mcap(&args.input) {
            if args.keep_model_outputs {
                return Err(dhcal_core::Error::usage(
                    "--keep-model-outputs applies to C3D files only",
                ));
            }
            let options = dhcal_ingest_vicon::Ros2Options {
                topics: args.topic.clone(),
                bodies: args.body.clone(),
                tf_parent: args.tf_parent.clone(),
            };
            dhcal_ingest_vicon::run_ros2(&args.input, output, &options, args.quiet)?
        } else if !args.topic.is_empty() || !args.body.is_empty() || args.tf_parent.is_some() {
            return Err(dhcal_core::Error::usage(
                "--topic, --body and --tf-parent apply to ROS 2 bags (.mcap) only",
            ));
        } else {
            dhcal_ingest_vicon::run(&args.input, output, args.keep_model_outputs, args.quiet)?
        };
        for note in &done.notes {
            eprintln!("dhcal-ingest-vicon: note: {note}");
        }
        Ok(())
    })
}
