//! `dhcal-table`: flags and files only; the registration is in the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

/// Average the static board and base markers of a recording, register board -> Vicon and
/// robot base -> Vicon (least-squares rigid fits), and write every cavity in the robot base
/// frame (m) with its uncertainty (m) and the registration residuals (m); with --base-only,
/// the base registration alone.
#[derive(Parser)]
#[command(name = "dhcal-table", version)]
struct Args {
    /// Board layout (`dhcal.board/1`): markers and cavities in the board frame, m.
    #[arg(
        long,
        value_name = "FILE",
        required_unless_present = "base_only",
        conflicts_with = "base_only"
    )]
    board: Option<PathBuf>,
    /// Register the robot base alone (no board, no cavities): for closed-loop runs, whose
    /// extraction needs only the base frame, recorded with the board out of view or away.
    #[arg(long)]
    base_only: bool,
    /// mocap.mcap of the recording (`/mocap/markers`, positions in m).
    #[arg(long, value_name = "FILE")]
    mocap: PathBuf,
    /// session.json: base markers (m, base frame) and the residual tolerance (m).
    #[arg(long, value_name = "FILE")]
    session: PathBuf,
    /// Output cavities.json (`dhcal.cavities/1`).
    #[arg(long, value_name = "FILE")]
    output: PathBuf,
}

fn main() -> ExitCode {
    let args = Args::parse();
    dhcal_core::cli::run("dhcal-table", || {
        dhcal_table::run(args.board.as_deref(), &args.mocap, &args.session, &args.output)
    })
}
