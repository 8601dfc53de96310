//! `dhcal-table`: flags and files only; the registration is in the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

/// Average the static board and base markers of a recording, register board -> Vicon and
/// robot base -> Vicon (least-squares rigid fits), and write every cavity in the robot base
/// frame (m) with its uncertainty (m) and the registration residuals (m).
#[derive(Parser)]
#[command(name = "dhcal-table", version)]
struct Args {
    /// Board layout (`dhcal.board/1`): markers and cavities in the board frame, m.
    #[arg(long, value_name = "FILE")]
    board: PathBuf,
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
        dhcal_table::run(&args.board, &args.mocap, &args.session, &args.output)
    })
}
