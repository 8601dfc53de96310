//! `dhcal-model`: flags and files only; `fk` and `check` live in the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use dhcal_core::cli;
use dhcal_core::{artefact, Error, Result};

/// Inspect a dhcal.robot/1 model: forward kinematics, structural checks, URDF export.
#[derive(Parser)]
#[command(name = "dhcal-model", version, about)]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print position_m and the 4x4 matrix of the tool frame for one configuration.
    Fk {
        /// Model, dhcal.robot/1 JSON.
        #[arg(long, value_name = "FILE")]
        robot: PathBuf,
        /// Joint values in rad (m for prismatic joints), comma-separated, link order.
        #[arg(
            long,
            value_name = "Q1,Q2,..",
            allow_hyphen_values = true,
            conflicts_with = "joints_deg"
        )]
        joints_rad: Option<String>,
        /// Joint values in degrees (m for prismatic joints), comma-separated, link order.
        #[arg(long, value_name = "Q1,Q2,..", allow_hyphen_values = true)]
        joints_deg: Option<String>,
    },
    /// Validate the model and print its structure and structural null space as JSON.
    Check {
        /// Model, dhcal.robot/1 JSON.
        #[arg(long, value_name = "FILE")]
        robot: PathBuf,
        /// Extra free parameters (names or globs), as for dhcal-fit.
        #[arg(long, value_name = "PATTERN", value_delimiter = ',')]
        free: Vec<String>,
        /// Parameters to hold (names or globs), as for dhcal-fit.
        #[arg(long, value_name = "PATTERN", value_delimiter = ',')]
        fix: Vec<String>,
        /// Random configurations to analyse.
        #[arg(long, default_value_t = 200, value_parser = cli::at_least(1))]
        configurations: usize,
    },
    /// Write a URDF whose joint origins reproduce the DH model (stdout unless --output).
    Urdf {
        /// Model, dhcal.robot/1 JSON.
        #[arg(long, value_name = "FILE")]
        robot: PathBuf,
        /// URDF file to write (`-` = stdout).
        #[arg(long, value_name = "FILE", default_value = "-")]
        output: PathBuf,
    },
}

fn main() -> ExitCode {
    dhcal_core::cli::run("dhcal-model", || run(Args::parse()))
}

fn print_json<T: serde::Serialize>(v: &T) -> Result<()> {
    artefact::write_atomic(std::path::Path::new("-"), &artefact::to_json_bytes(v)?)
}

fn run(args: Args) -> Result<()> {
    match args.command {
        Command::Fk {
            robot,
            joints_rad,
            joints_deg,
        } => {
            let robot_m = artefact::read_robot(&robot)?;
            let (flag, text) = match (joints_rad, joints_deg) {
                (Some(s), None) => ("--joints-rad", s),
                (None, Some(s)) => ("--joints-deg", s),
                _ => return Err(Error::usage("fk needs --joints-rad or --joints-deg")),
            };
            let values = dhcal_core::cli::parse_list(flag, &text)?;
            if let Some(k) = values.iter().position(|v| !v.is_finite()) {
                return Err(Error::usage(format!(
                    "{flag}: value {} of {} is {}; expected finite joint values",
                    k + 1,
                    values.len(),
                    values[k]
                )));
            }
            if values.len() != robot_m.dof() {
                return Err(Error::usage(format!(
                    "{flag}: model {} has {} movable joints, got {} joint values (expected one per \
                     movable link, in link order)",
                    robot.display(),
                    robot_m.dof(),
                    values.len()
                )));
            }
            let movable = robot_m
                .links
                .iter()
                .filter(|l| l.joint != dhcal_core::JointKind::Fixed);
            // Degrees for revolute joints only: a prismatic joint's value is in m either way.
            let q: Vec<f64> = values
                .into_iter()
                .zip(movable)
                .map(|(v, l)| {
                    if flag == "--joints-deg" && l.joint != dhcal_core::JointKind::Prismatic {
                        v.to_radians()
                    } else {
                        v
                    }
                })
                .collect();
            print_json(&dhcal_model::fk(&robot_m, &q))
        }
        Command::Check {
            robot,
            free,
            fix,
            configurations,
        } => {
            let robot_m = artefact::read_robot(&robot)?;
            if configurations == 0 {
                return Err(Error::usage("--configurations must be at least 1"));
            }
            print_json(&dhcal_model::check(&robot_m, &free, &fix, configurations)?)
        }
        Command::Urdf { robot, output } => {
            artefact::check_output_not_input(&output, &[robot.as_path()])?;
            let robot_m = artefact::read_robot(&robot)?;
            artefact::write_atomic(&output, dhcal_core::urdf::to_urdf(&robot_m).as_bytes())
        }
    }
}
