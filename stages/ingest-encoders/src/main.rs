//! `dhcal-ingest-encoders`: flags and files only; the conversion is in the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

/// Convert an encoder log CSV (time in s, counts per joint) into joints.mcap (`/joints`,
/// joint angles in rad) using the encoder configuration of a session.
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
}

fn main() -> ExitCode {
    let args = Args::parse();
    dhcal_core::cli::run("dhcal-ingest-encoders", || {
        dhcal_ingest_encoders::run(&args.input, &args.session, &args.output).map(|_| ())
    })
}
