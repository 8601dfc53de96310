//! `dhcal-model`: flags and files only; `fk` and `check` live in the library, URDF import and
//! write-back in `dhcal_core::formats::urdf`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use dhcal_core::cli;
use dhcal_core::{artefact, Error, Result};

/// Inspect a dhcal.robot/1 model: forward kinematics, structural checks, URDF export and import.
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
    /// Write a URDF whose joint origins reproduce the DH model (stdout unless --output); with
    /// --onto, the original URDF with the chain's joint origins calibrated instead.
    ///
    /// With --onto (and --base, --tip as at import-urdf) every element of the original is kept and
    /// only the <origin> of the chain's movable joints is replaced, so that the chain's forward
    /// kinematics equals the calibrated model's; the fixed joints between them stay as written.
    /// Added: a fixed frame <TIP>_measured_point under the tip link (the calibrated measured
    /// point) and, when the calibrated base differs from the nominal import's, a fixed frame
    /// dhcal_measurement_frame under the base link, in which the measured point's position is the
    /// calibrated model's FK. Refused (exit 2) when the model's movable links do not match the
    /// chain's movable joints by name, number and kind.
    Urdf {
        /// Model, dhcal.robot/1 JSON (with --onto: the calibrated model of an imported chain).
        #[arg(long, value_name = "FILE")]
        robot: PathBuf,
        /// Original URDF the model was imported from (import-urdf); write it back calibrated.
        #[arg(long, value_name = "FILE", requires_all = ["base", "tip"])]
        onto: Option<PathBuf>,
        /// With --onto: the chain's base link, as at import.
        #[arg(long, value_name = "LINK", requires = "onto")]
        base: Option<String>,
        /// With --onto: the chain's tip link, as at import.
        #[arg(long, value_name = "LINK", requires = "onto")]
        tip: Option<String>,
        /// With --onto: the measured point at import, X,Y,Z in m in the tip link's frame
        /// (recorded in a comment; the frame written is the calibrated model's point).
        #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true, requires = "onto")]
        point: Option<String>,
        /// URDF file to write (`-` = stdout).
        #[arg(long, value_name = "FILE", default_value = "-")]
        output: PathBuf,
    },
    /// Import the serial chain from link --base to link --tip of a URDF as a dhcal.robot/1 model
    /// (standard DH).
    ///
    /// Every movable URDF joint (revolute, continuous, prismatic) becomes a model link of the
    /// same name whose joint value is the URDF joint position (rad or m); fixed joints go into
    /// the common normals, the base and the tool point. The base places DH frame 0 in the base
    /// link's frame; the tool point is --point in the last DH frame. URDF joint limits become
    /// limits_deg / limits_m, and each link's rigidly attached <inertial> masses mass_kg and com_m
    /// (kg; m in the link's own frame). Planar, floating and mimic joints on the chain are refused
    /// (exit 2), as are a tip that is not below the base, loops and malformed numbers.
    ImportUrdf {
        /// URDF file to read.
        #[arg(long, value_name = "FILE")]
        urdf: PathBuf,
        /// Link the chain starts from: the model's positions are in its frame (the base places DH
        /// frame 0 in it).
        #[arg(long, value_name = "LINK")]
        base: String,
        /// Link the chain ends at (a descendant of --base).
        #[arg(long, value_name = "LINK")]
        tip: String,
        /// The measured point, X,Y,Z in m in the tip link's frame.
        #[arg(
            long,
            value_name = "X,Y,Z",
            allow_hyphen_values = true,
            default_value = "0,0,0"
        )]
        point: String,
        /// Model to write, dhcal.robot/1 JSON (`-` = stdout).
        #[arg(long, value_name = "FILE")]
        output: PathBuf,
    },
}

/// `--point X,Y,Z` in metres.
fn parse_point(s: &str) -> Result<nalgebra::Vector3<f64>> {
    let v = dhcal_core::cli::parse_list("--point", s)?;
    if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
        return Err(Error::usage(format!(
            "--point: expected three finite numbers X,Y,Z (m), got {s:?}"
        )));
    }
    Ok(nalgebra::Vector3::new(v[0], v[1], v[2]))
}

/// A URDF file read and parsed; its bytes for the provenance.
fn read_urdf(path: &std::path::Path) -> Result<(Vec<u8>, dhcal_core::formats::urdf::Urdf)> {
    let bytes = artefact::read_input(path)?;
    let file = path.display().to_string();
    let text = std::str::from_utf8(&bytes).map_err(|e| {
        Error::input(
            &file,
            format!("byte {}", e.valid_up_to()),
            "not UTF-8; expected a URDF (XML) text file",
        )
    })?;
    let urdf = dhcal_core::formats::urdf::Urdf::parse(&file, text)?;
    Ok((bytes, urdf))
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
        Command::Urdf {
            robot,
            onto: None,
            output,
            ..
        } => {
            artefact::check_output_not_input(&output, &[robot.as_path()])?;
            let robot_m = artefact::read_robot(&robot)?;
            artefact::write_atomic(&output, dhcal_core::urdf::to_urdf(&robot_m).as_bytes())
        }
        Command::Urdf {
            robot,
            onto: Some(onto),
            base,
            tip,
            point,
            output,
        } => {
            artefact::check_output_not_input(&output, &[robot.as_path(), onto.as_path()])?;
            let point = parse_point(point.as_deref().unwrap_or("0,0,0"))?;
            let (base, tip) = match (base, tip) {
                (Some(b), Some(t)) => (b, t),
                _ => return Err(Error::usage("--onto needs --base and --tip")),
            };
            let robot_bytes = artefact::read_input(&robot)?;
            let robot_file = robot.display().to_string();
            let doc = artefact::decode_json(&robot_file, &robot_bytes, dhcal_core::robot::SCHEMA)?;
            let calibrated = dhcal_core::Robot::from_doc(doc, &robot_file)?;
            let (urdf_bytes, urdf) = read_urdf(&onto)?;
            let text = std::str::from_utf8(&urdf_bytes).expect("checked by read_urdf");
            let note = format!(
                "dhcal-model {} from {} sha256 {} onto {} sha256 {}",
                dhcal_core::VERSION,
                artefact::portable_name(&robot),
                artefact::sha256_hex(&robot_bytes),
                artefact::portable_name(&onto),
                artefact::sha256_hex(&urdf_bytes)
            );
            let out = dhcal_core::formats::urdf::calibrated_onto(&dhcal_core::formats::urdf::OntoInputs {
                text,
                urdf: &urdf,
                base: &base,
                tip: &tip,
                point,
                calibrated: &calibrated,
                calibrated_file: &robot_file,
                note: &note,
            })?;
            artefact::write_atomic(&output, out.as_bytes())
        }
        Command::ImportUrdf {
            urdf,
            base,
            tip,
            point,
            output,
        } => {
            artefact::check_output_not_input(&output, &[urdf.as_path()])?;
            let p = parse_point(&point)?;
            let (bytes, parsed) = read_urdf(&urdf)?;
            let imported = dhcal_core::formats::urdf::import(&parsed, &base, &tip, p)?;
            let mut prov = artefact::Provenance::new("dhcal-model");
            prov.input_bytes("urdf", &urdf, &bytes);
            prov.parameters = serde_json::json!({
                "command": "import-urdf",
                "base": base,
                "tip": tip,
                "point_m": [p.x, p.y, p.z],
            });
            let mut doc = imported.robot.to_doc();
            doc.extra.insert(
                "provenance".into(),
                serde_json::to_value(&prov).expect("provenance is JSON"),
            );
            artefact::write_json_atomic(&output, &doc)
        }
    }
}
