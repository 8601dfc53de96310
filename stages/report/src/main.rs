//! `dhcal-report`: flags and files only; the writing is in the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

/// Write report.md (and with --html report.html): the verification table (errors in mm, the paper's Table 4), the DH
/// parameters of every model (m and deg, Table 5) and each fit's identifiability summary.
#[derive(Parser)]
#[command(name = "dhcal-report", version)]
struct Args {
    /// session.json (`dhcal.session/1`, or `dhcal.pose-session/1` with --poses).
    #[arg(long, value_name = "FILE")]
    session: PathBuf,
    /// The nominal model (`dhcal.robot/1`).
    #[arg(long, value_name = "FILE")]
    nominal: PathBuf,
    /// verification.json (`dhcal.verification/1`, mm); a recorded session's.
    #[arg(long, value_name = "FILE", required_unless_present = "poses")]
    verification: Option<PathBuf>,
    /// A static-pose session (`dhcal.pose-session/1`): judged by --crossval, not --verification.
    #[arg(long, requires_all = ["crossval", "urdf"], conflicts_with_all = ["verification", "truth"])]
    poses: bool,
    /// crossval.json (`dhcal.crossval/1`, mm) of a static-pose session.
    #[arg(long, value_name = "FILE", requires = "poses")]
    crossval: Option<PathBuf>,
    /// The calibrated URDF of a static-pose session (named in the report).
    #[arg(long, value_name = "FILE", requires = "poses")]
    urdf: Option<PathBuf>,
    /// A fit folder `fit-NAME/` with fit.json and calibrated.robot.json; repeatable, in table order.
    #[arg(long, value_name = "DIR")]
    fit: Vec<PathBuf>,
    /// The true model, when known (simulation).
    #[arg(long, value_name = "FILE")]
    truth: Option<PathBuf>,
    /// Output report.md.
    #[arg(long, value_name = "FILE")]
    output: PathBuf,
    /// Also write the self-contained report.html (inline CSS and SVG plots, no script).
    #[arg(long, value_name = "FILE")]
    html: Option<PathBuf>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    dhcal_core::cli::run("dhcal-report", || {
        let fits: Vec<dhcal_report::FitInput> = args.fit.iter().map(|d| dhcal_report::fit_dir(d)).collect();
        if args.poses {
            let inputs = dhcal_report::poses::PoseInputs {
                session: &args.session,
                nominal: &args.nominal,
                crossval: args.crossval.as_deref().expect("clap requires it"),
                fits: &fits,
                urdf: args.urdf.as_deref().expect("clap requires it"),
            };
            return dhcal_report::run_poses(&inputs, &args.output, args.html.as_deref());
        }
        let inputs = dhcal_report::Inputs {
            session: &args.session,
            nominal: &args.nominal,
            verification: args.verification.as_deref().expect("clap requires it"),
            fits: &fits,
            truth: args.truth.as_deref(),
        };
        dhcal_report::run(&inputs, &args.output, args.html.as_deref())
    })
}
