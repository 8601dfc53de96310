//! `dhcal-verify`: flags and files only; the judging is in the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use dhcal_core::cli;

/// Judge models on held-out verification observations: per point the error of each model in
/// mm (mean and 95% confidence half-width over the frames of the dwell), the average error in mm
/// and the improvement over the nominal model in percent (the paper's Table 4); and, for
/// closed-loop runs, ISO 9283 pose and path figures and the paper's Table 6.
#[derive(Parser)]
#[command(name = "dhcal-verify", version)]
struct Args {
    /// The nominal model (`dhcal.robot/1`), the baseline of the improvement.
    #[arg(long, value_name = "FILE")]
    nominal: PathBuf,
    /// A calibrated model, `NAME=FILE` or `FILE` (named by its `fit-NAME` folder); repeatable.
    #[arg(long, value_name = "[NAME=]FILE")]
    calibrated: Vec<String>,
    /// The true model when it is known (simulation): its error is the noise floor.
    #[arg(long, value_name = "FILE")]
    truth: Option<PathBuf>,
    /// Verification observations (`dhcal.observations/1`, positions in m, optional frames_m).
    #[arg(long, value_name = "FILE")]
    observations: PathBuf,
    /// A closed-loop run (`dhcal.run/1` from `dhcal-extract --run`); repeatable. Its ISO 9283
    /// figures (AP, RP, AD, RD, AT, RT in mm) and Table 6 go into `closed_loop`.
    #[arg(long = "run", value_name = "FILE")]
    runs: Vec<PathBuf>,
    /// Commanded points per trajectory at which ISO 9283 path accuracy and repeatability are
    /// taken (normal planes spread evenly along the path; a count).
    #[arg(long, value_name = "N", default_value_t = 50, value_parser = cli::at_least(2))]
    path_points: usize,
    /// Output verification.json (`dhcal.verification/1`, errors in mm).
    #[arg(long, value_name = "FILE")]
    output: PathBuf,
}

fn main() -> ExitCode {
    let args = Args::parse();
    dhcal_core::cli::run("dhcal-verify", || {
        let mut models = vec![dhcal_verify::ModelInput {
            name: "nominal".into(),
            role: "nominal".into(),
            path: args.nominal.clone(),
        }];
        models.extend(
            args.calibrated
                .iter()
                .map(|c| dhcal_verify::parse_model(c, "calibrated")),
        );
        if let Some(t) = &args.truth {
            models.push(dhcal_verify::ModelInput {
                name: "truth".into(),
                role: "truth".into(),
                path: t.clone(),
            });
        }
        dhcal_verify::run(
            &models,
            &args.observations,
            &args.runs,
            args.path_points,
            &args.output,
        )
        .map(|_| ())
    })
}
