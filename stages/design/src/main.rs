//! `dhcal-design`: flags and files only; the design itself is in the library.

use std::path::PathBuf;

use clap::{Parser, Subcommand, ValueEnum};
use dhcal_core::artefact::{self, Provenance};
use dhcal_core::Result;
use dhcal_design::{Objective, Options, DEFAULT_SIGMA_M};

#[derive(Clone, Copy, ValueEnum)]
enum ObjectiveArg {
    /// Maximise ln det of the information matrix (smallest joint confidence region).
    DOptimal,
    /// Minimise trace of its inverse (smallest sum of the scaled parameter variances).
    AOptimal,
}

/// Plan the measurement before recording: choose K of a set of candidate poses so that the free
/// DH parameters (dhcal-fit's free set and bounds, same flags) are best identified, and predict
/// their standard errors and the position error left, against all candidates and a random
/// K-subset.
#[derive(Parser)]
#[command(
    name = "dhcal-design",
    version,
    about,
    long_about = None,
    subcommand_negates_reqs = true,
    args_conflicts_with_subcommands = true
)]
struct Args {
    #[command(subcommand)]
    command: Option<Command>,
    /// Nominal model, dhcal.robot/1 JSON.
    #[arg(long, value_name = "FILE", required = true)]
    robot: Option<PathBuf>,
    /// Candidate poses, dhcal.candidates/1 JSON.
    #[arg(long, value_name = "FILE", required = true)]
    candidates: Option<PathBuf>,
    /// Number of poses to choose (points; at least a third of the identifiable parameters).
    #[arg(long, value_name = "K", required = true)]
    count: Option<usize>,
    /// Design to write, dhcal.design/1 JSON.
    #[arg(long, value_name = "FILE", required = true)]
    output: Option<PathBuf>,
    /// Design criterion.
    #[arg(long, value_enum, default_value = "d-optimal")]
    objective: ObjectiveArg,
    /// Also free these parameters (names or globs: j2.d_m, j1.*, base.*, tool.*), as dhcal-fit.
    /// Default free set: d, a, alpha of every link and theta of every moving link.
    #[arg(long, value_name = "PATTERN", value_delimiter = ',')]
    free: Vec<String>,
    /// Hold these parameters at nominal (names or globs), as dhcal-fit: --free beats a glob
    /// here, an exact name here beats a glob in --free.
    #[arg(long, value_name = "PATTERN", value_delimiter = ',')]
    fix: Vec<String>,
    /// Box bound KEY=VALUE in the key's unit, as dhcal-fit (d_m=0.005, theta_deg=2, a_m=0.005,
    /// alpha_deg=2 by default; x_m, y_m, z_m 0.05; roll/pitch/yaw_deg 5). The bounds are the
    /// Jacobian's column scales. Repeatable.
    #[arg(long, value_name = "KEY=VALUE")]
    bound: Vec<String>,
    /// 1-sigma isotropic measurement noise per point (m) the predictions assume.
    #[arg(long, value_name = "M", default_value_t = DEFAULT_SIGMA_M)]
    sigma_m: f64,
    /// Seed of the random K-subset the design is compared with.
    #[arg(long, value_name = "N", default_value_t = 1)]
    seed: u64,
}

#[derive(Subcommand)]
enum Command {
    /// Write candidate poses uniform in joint space within the model's joint limits (links'
    /// `limits_deg`, `limits_m`; a revolute joint without limits in [-pi, pi] rad; a prismatic joint without
    /// limits is refused), deterministic from the seed.
    Candidates {
        /// Model whose joint limits bound the poses, dhcal.robot/1 JSON.
        #[arg(long, value_name = "FILE")]
        robot: PathBuf,
        /// Number of poses (points).
        #[arg(long, value_name = "N")]
        count: usize,
        /// Seed of the samples.
        #[arg(long, value_name = "S", default_value_t = 1)]
        seed: u64,
        /// Candidate set to write, dhcal.candidates/1 JSON.
        #[arg(long, value_name = "FILE")]
        output: PathBuf,
    },
}

fn main() -> std::process::ExitCode {
    dhcal_core::cli::run("dhcal-design", || run(Args::parse()))
}

fn run(args: Args) -> Result<()> {
    if let Some(Command::Candidates {
        robot,
        count,
        seed,
        output,
    }) = args.command
    {
        artefact::check_output_not_input(&output, &[robot.as_path()])?;
        let (model, bytes) = dhcal_design::read_robot(&robot)?;
        let mut c = dhcal_design::generate_candidates(&model, &robot.display().to_string(), count, seed)?;
        let mut prov = Provenance::new("dhcal-design");
        prov.input_bytes("robot", &robot, &bytes);
        prov.parameters = serde_json::json!({"command": "candidates", "count": count, "seed": seed});
        c.provenance = Some(prov);
        return artefact::write_json_atomic(&output, &c);
    }
    // clap requires these when there is no subcommand.
    let (robot, candidates, count, output) = (
        args.robot.expect("required"),
        args.candidates.expect("required"),
        args.count.expect("required"),
        args.output.expect("required"),
    );
    artefact::check_output_not_input(&output, &[robot.as_path(), candidates.as_path()])?;
    let (model, robot_bytes) = dhcal_design::read_robot(&robot)?;
    let (cands, cand_bytes) = dhcal_design::read_candidates(&candidates)?;
    let opts = Options {
        count,
        objective: match args.objective {
            ObjectiveArg::DOptimal => Objective::DOptimal,
            ObjectiveArg::AOptimal => Objective::AOptimal,
        },
        free: args.free,
        fix: args.fix,
        bounds: args.bound,
        sigma_m: args.sigma_m,
        seed: args.seed,
    };
    let mut prov = Provenance::new("dhcal-design");
    prov.input_bytes("robot", &robot, &robot_bytes);
    prov.input_bytes("candidates", &candidates, &cand_bytes);
    prov.parameters = serde_json::json!({
        "command": "design",
        "count": opts.count,
        "objective": opts.objective.name(),
        "free": opts.free,
        "fix": opts.fix,
        "bound": opts.bounds,
        "sigma_m": opts.sigma_m,
        "seed": opts.seed,
        "ridge": dhcal_design::RIDGE,
    });
    let d = dhcal_design::design(&model, &cands, &candidates.display().to_string(), &opts, prov)?;
    artefact::write_json_atomic(&output, &d)
}
