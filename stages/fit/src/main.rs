//! `dhcal-fit`: flags and files only; the identification itself is in the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, ValueEnum};
use dhcal_core::artefact::{self, Provenance};
use dhcal_core::{Error, Result};
use dhcal_fit::{FitOptions, Objective, Settings, Status, Subproblem};

#[derive(Clone, Copy, ValueEnum)]
enum ObjectiveArg {
    /// E = sum_j |r_j| (m), the paper's Eq. 4.
    SumNorm,
    /// sum_j |r_j|^2 (m^2).
    LeastSquares,
    /// Huber loss of |r_j| with threshold --huber-delta-m.
    Huber,
}

#[derive(Clone, Copy, ValueEnum)]
enum SubproblemArg {
    /// Quadratic steps, then exact cone steps to finish (sum-norm, Huber; up to 5000 points).
    Auto,
    /// Box QP on the quadratic model: P variables whatever N (fast).
    Quadratic,
    /// Exact linearised objective as a second-order cone program (N cones).
    Cone,
}

/// Identify DH deviations from static poses under box bounds (the paper's Eq. 4).
#[derive(Parser)]
#[command(name = "dhcal-fit", version, about, long_about = None)]
struct Args {
    /// Nominal model, dhcal.robot/1 JSON.
    #[arg(long, value_name = "FILE")]
    robot: PathBuf,
    /// Calibration points, dhcal.observations/1 JSON (`-` = stdin).
    #[arg(long, value_name = "FILE")]
    observations: PathBuf,
    /// Calibrated model to write, dhcal.robot/1 JSON (`-` = stdout).
    #[arg(long, value_name = "FILE")]
    output: PathBuf,
    /// Fit report to write, dhcal.fit/1 JSON.
    #[arg(long, value_name = "FILE")]
    report: Option<PathBuf>,
    /// Objective to minimise.
    #[arg(long, value_enum, default_value = "sum-norm")]
    objective: ObjectiveArg,
    /// Huber threshold in metres (with --objective huber).
    #[arg(long, value_name = "M", default_value_t = 0.001)]
    huber_delta_m: f64,
    /// Also fit these parameters (names or globs: j2.d_m, j1.*, base.*, tool.*). Default free
    /// set: d, a, alpha of every link and theta of every moving link.
    #[arg(long, value_name = "PATTERN", value_delimiter = ',')]
    free: Vec<String>,
    /// Hold these parameters at nominal (names or globs). An exact name in --free beats a glob here.
    #[arg(long, value_name = "PATTERN", value_delimiter = ',')]
    fix: Vec<String>,
    /// Box bound KEY=VALUE, in the key's unit: a field (d_m=0.005, theta_deg=2, a_m=0.005,
    /// alpha_deg=2 are the defaults; x_m, y_m, z_m default 0.05; roll/pitch/yaw_deg 5) or a
    /// parameter name or glob (j1.d_m=0.001). Repeatable.
    #[arg(long, value_name = "KEY=VALUE")]
    bound: Vec<String>,
    /// Report whether the mean error after the fit is at most this (m): the paper's E <= k a.
    #[arg(long, value_name = "M")]
    target_mean_error_m: Option<f64>,
    /// Let unidentifiable parameters move instead of holding them at nominal (not advised).
    #[arg(long)]
    keep_unidentifiable: bool,
    /// Convex subproblem of each SCP iteration.
    #[arg(long, value_enum, default_value = "auto")]
    subproblem: SubproblemArg,
    /// Maximum SCP iterations (per identifiability round).
    #[arg(long, default_value_t = 1000)]
    max_iterations: usize,
    /// Stop when the predicted decrease is below this fraction of the objective.
    #[arg(long, default_value_t = 1e-13)]
    ftol: f64,
    /// No notes on stderr.
    #[arg(long, short)]
    quiet: bool,
}

fn main() -> ExitCode {
    dhcal_core::cli::run("dhcal-fit", || {
        let args = Args::parse();
        run(args)
    })
}

fn run(args: Args) -> Result<()> {
    let mut inputs = vec![args.robot.as_path(), args.observations.as_path()];
    artefact::check_output_not_input(&args.output, &inputs)?;
    if let Some(r) = &args.report {
        artefact::check_output_not_input(r, &inputs)?;
        if r == &args.output {
            return Err(Error::usage("--report and --output must be different files"));
        }
    }
    inputs.clear();
    let robot_bytes = artefact::read_input(&args.robot)?;
    let robot_doc = artefact::decode_json(
        &args.robot.display().to_string(),
        &robot_bytes,
        dhcal_core::robot::SCHEMA,
    )?;
    let robot = dhcal_core::Robot::from_doc(robot_doc, &args.robot.display().to_string())?;
    let obs_bytes = std::sync::Arc::new(artefact::read_input_large(&args.observations)?);
    // The fit needs only the contract's fields of each point, as columns.
    let obs = dhcal_core::observations::decode_table(
        &args.observations.display().to_string(),
        &obs_bytes,
        robot.dof(),
    )?;
    // The provenance hash of a large input is worth a core of its own while the fit runs.
    let hasher = {
        let bytes = obs_bytes.clone();
        std::thread::spawn(move || artefact::sha256_hex(&bytes))
    };

    let opts = FitOptions {
        objective: match args.objective {
            ObjectiveArg::SumNorm => Objective::SumNorm,
            ObjectiveArg::LeastSquares => Objective::LeastSquares,
            ObjectiveArg::Huber => Objective::Huber,
        },
        huber_delta_m: args.huber_delta_m,
        free: args.free.clone(),
        fix: args.fix.clone(),
        bounds: args.bound.clone(),
        hold_unidentifiable: !args.keep_unidentifiable,
        target_mean_error_m: args.target_mean_error_m,
        settings: Settings {
            subproblem: match args.subproblem {
                SubproblemArg::Auto => Subproblem::Auto,
                SubproblemArg::Quadratic => Subproblem::Quadratic,
                SubproblemArg::Cone => Subproblem::Cone,
            },
            max_iterations: args.max_iterations,
            ftol: args.ftol,
            ..Settings::default()
        },
        ..FitOptions::default()
    };
    let fit = dhcal_fit::fit(&robot, &obs, &opts)?;

    let mut prov = Provenance::new("dhcal-fit");
    prov.input_bytes("robot", &args.robot, &robot_bytes);
    let obs_sha = hasher.join().expect("the hashing thread does not panic");
    prov.input_hashed("observations", &args.observations, obs_sha);
    prov.parameters = serde_json::json!({
        "objective": opts.objective,
        "huber_delta_m": opts.huber_delta_m,
        "free": opts.free,
        "fix": opts.fix,
        "bound": opts.bounds,
        "hold_unidentifiable": opts.hold_unidentifiable,
        "settings": opts.settings,
    });

    let mut doc = fit.calibrated.to_doc();
    doc.extra.insert(
        "provenance".into(),
        serde_json::to_value(&prov).expect("provenance is JSON"),
    );
    let mut report = fit.report;
    report.provenance = Some(prov);
    if !args.quiet {
        for n in &fit.notes {
            eprintln!("dhcal-fit: {n}");
        }
    }
    if let Some(path) = &args.report {
        artefact::write_json_atomic(path, &report)?;
    }
    artefact::write_json_atomic(&args.output, &doc)?;
    let outcome = match fit.status {
        Status::Converged | Status::TrustRegionCollapsed => Ok(()),
        s => Err(Error::Failed(format!(
            "the fit did not converge ({s:?}: {}); the outputs were written for inspection",
            report.message
        ))),
    };
    // (The report borrows the points' ids; its own vectors are freed at once.)
    drop(report);
    dhcal_core::cli::free_in_background((obs, obs_bytes));
    outcome
}
