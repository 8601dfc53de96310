//! `dhcal-ingest-poses`: flags and files only; the reading and the checks are in the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, ValueEnum};
use dhcal_ingest_poses::{Format, Frame, Settings, Units};

#[derive(Clone, Copy, ValueEnum)]
enum FormatArg {
    /// A CSV table with a header row, one static pose per row (FIGAROH's tables).
    Csv,
    /// ROS-Industrial industrial_calibration measurements.yaml: id -> {camera_joints: [],
    /// pose: {x, y, z, qw, qx, qy, qz}, target_joints: [...]}.
    IcalYaml,
}

#[derive(Clone, Copy, ValueEnum)]
enum UnitsArg {
    /// Metres.
    M,
    /// Millimetres (converted to m).
    Mm,
}

#[derive(Clone, Copy, ValueEnum)]
enum FrameArg {
    /// The measuring instrument's frame; the robot base's pose in it is unknown.
    Measurement,
    /// The robot base frame (the table is already expressed in it).
    Base,
}

/// Convert a table of measured static poses — joint readings and the measured position (and
/// orientation, when the table has one) of a marker or target — into dhcal.observations/1 (joints
/// in rad, m for a prismatic joint, as read; positions in m). Positions that read as metres look
/// like millimetres (median magnitude or spread over 20 m), positions read as millimetres that
/// all lie within 2 cm (metres), and revolute joint values beyond 1.5 turns (likely degrees,
/// checked with --robot) are refused.
#[derive(Parser)]
#[command(name = "dhcal-ingest-poses", version)]
struct Args {
    /// The pose table: a CSV file (.csv) or an industrial_calibration measurements file
    /// (.yaml, .yml); `-` reads standard input (then --format is needed).
    #[arg(long, value_name = "FILE")]
    input: PathBuf,
    /// The table's layout (default: from the extension, .csv -> csv, .yaml/.yml -> ical-yaml).
    #[arg(long, value_enum)]
    format: Option<FormatArg>,
    /// The nominal model (`dhcal.robot/1`): checks the joint count, and the units of the joint
    /// values (revolute rad, prismatic m); CSV without --joints: its movable link names are the
    /// joint columns (a URDF-imported model names its links after the URDF joints).
    #[arg(long, value_name = "ROBOT.json")]
    robot: Option<PathBuf>,
    /// CSV: the joint columns, in link order (values in rad, m for a prismatic joint).
    #[arg(long, value_name = "COL,...", value_delimiter = ',')]
    joints: Option<Vec<String>>,
    /// CSV: the three position columns x, y, z (in --units).
    #[arg(long, value_name = "X,Y,Z", value_delimiter = ',')]
    position: Option<Vec<String>>,
    /// CSV: the four orientation columns of a unit quaternion w, x, y, z (unitless; a norm off 1
    /// by more than 1e-3 is refused, the rest normalised).
    #[arg(long, value_name = "QW,QX,QY,QZ", value_delimiter = ',')]
    orientation: Option<Vec<String>>,
    /// CSV: the id column (default: row<N>, N the 1-based data-row number, zero-padded); ids
    /// must be unique.
    #[arg(long, value_name = "COL")]
    id: Option<String>,
    /// Unit of the positions in the table (converted to m).
    #[arg(long, value_enum, default_value = "m")]
    units: UnitsArg,
    /// 1-sigma isotropic uncertainty of every position, m (written as each point's sigma_m).
    #[arg(long, value_name = "S")]
    sigma_m: Option<f64>,
    /// Name of the measured marker, written into every point (one document per marker of a
    /// pose).
    #[arg(long, value_name = "NAME")]
    marker: Option<String>,
    /// The frame the positions are in.
    #[arg(long, value_enum, default_value = "measurement")]
    frame: FrameArg,
    /// Leave out the rows of these ids (a known bad row), recorded in the provenance.
    #[arg(long, value_name = "ID,...", value_delimiter = ',')]
    exclude: Vec<String>,
    /// Output observations (`dhcal.observations/1`; `-` writes standard output).
    #[arg(long, value_name = "FILE")]
    output: PathBuf,
}

fn main() -> ExitCode {
    let a = Args::parse();
    dhcal_core::cli::run("dhcal-ingest-poses", || {
        let settings = Settings {
            input: a.input,
            format: a.format.map(|f| match f {
                FormatArg::Csv => Format::Csv,
                FormatArg::IcalYaml => Format::IcalYaml,
            }),
            robot: a.robot,
            joints: a.joints,
            position: a.position,
            orientation: a.orientation,
            id: a.id,
            units: match a.units {
                UnitsArg::M => Units::M,
                UnitsArg::Mm => Units::Mm,
            },
            sigma_m: a.sigma_m,
            marker: a.marker,
            frame: match a.frame {
                FrameArg::Measurement => Frame::Measurement,
                FrameArg::Base => Frame::Base,
            },
            exclude: a.exclude,
            output: a.output,
        };
        dhcal_ingest_poses::run(&settings).map(|_| ())
    })
}
