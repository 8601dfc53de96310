//! `dhcal-crossval`: flags and files only; the folds and the pooling are in the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// K-fold cross-validation for data sets without a verification recording: `split` deals the
/// observations into folds, `dhcal-fit` fits each fold's training points, `pool` judges every
/// held-out point with the model fitted without it.
#[derive(Parser)]
#[command(name = "dhcal-crossval", version)]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Write fold-<k>.train/test.observations.json and folds.json (dhcal.folds/1) into a folder.
    Split {
        /// Observations to deal (dhcal.observations/1, any frame).
        #[arg(long, value_name = "FILE")]
        observations: PathBuf,
        /// Number of folds K (>= 2, at most the number of points).
        #[arg(long, value_name = "K", default_value_t = 5)]
        folds: usize,
        /// Seed of the deal (an integer; the same seed gives the same folds everywhere).
        #[arg(long, value_name = "N", default_value_t = 1)]
        seed: u64,
        /// Existing folder for the fold files.
        #[arg(long, value_name = "DIR")]
        output_dir: PathBuf,
    },
    /// Pool the held-out errors (mm) of each model over the folds into dhcal.crossval/1.
    Pool {
        /// The manifest `split` wrote (folds.json).
        #[arg(long, value_name = "FILE")]
        folds: PathBuf,
        /// A model per fold, NAME=PATH with {k} for the fold number; repeatable.
        #[arg(long = "model", value_name = "NAME=PATH")]
        models: Vec<String>,
        /// Output crossval.json.
        #[arg(long, value_name = "FILE")]
        output: PathBuf,
    },
}

fn main() -> ExitCode {
    let args = Args::parse();
    dhcal_core::cli::run("dhcal-crossval", || match args.command {
        Command::Split {
            observations,
            folds,
            seed,
            output_dir,
        } => dhcal_crossval::split(&observations, folds, seed, &output_dir),
        Command::Pool {
            folds,
            models,
            output,
        } => {
            let models = models
                .iter()
                .map(|m| dhcal_crossval::parse_model(m))
                .collect::<dhcal_core::Result<Vec<_>>>()?;
            dhcal_crossval::pool(&folds, &models, &output).map(|_| ())
        }
    })
}
