//! dhcal-ingest-poses: a table of measured static poses — joint readings and the measured
//! position (sometimes orientation) of a marker or target in the tracker's frame, one pose per
//! row — becomes a `dhcal.observations/1` document, for data sets that come as such a table
//! rather than as motion-capture and encoder recordings. Two layouts are read (by
//! `dhcal_core::formats::poses`): a CSV table with a header row (FIGAROH's tables) and the
//! `measurements.yaml` of ROS-Industrial's industrial_calibration.
//!
//! Joint values are written as read (rad, m for a prismatic joint); positions in m (a table in
//! mm is converted). The document's `frame` is `measurement` (the instrument's frame, the robot
//! base's pose in it unknown) unless the table is already in the base frame (`base`). Each
//! point may carry `sigma_m`, `orientation_wxyz` (unit quaternion of the measured frame) and
//! `marker` (which marker of the pose it is). Before anything is written the table is checked
//! for plausibility: positions whose median magnitude or spread exceeds [`MAX_PLAUSIBLE_M`] read
//! as metres are most likely millimetres, and a revolute joint value beyond
//! [`MAX_PLAUSIBLE_RAD`] is most likely degrees; both are refused, saying so (and so are
//! positions read as mm that all lie within [`MIN_PLAUSIBLE_M`]: metres).

use std::path::{Path, PathBuf};

use dhcal_core::artefact::{self, Provenance};
use dhcal_core::formats::poses::{self, PoseTable};
use dhcal_core::{Error, JointKind, Result};
use serde::Serialize;
use serde_json::json;

/// Largest plausible median position magnitude and spread (per axis) in metres: a tracking
/// volume is a few metres across, so a table beyond this in "m" is in millimetres.
pub const MAX_PLAUSIBLE_M: f64 = 20.0;

/// Read as mm, positions whose median magnitude and spread are both below this (m) are most
/// likely in metres: a data set within 2 cm of the instrument's origin is not a robot's.
pub const MIN_PLAUSIBLE_M: f64 = 0.02;

/// Largest plausible revolute joint value, rad (one and a half turns either way): a value beyond
/// is most likely in degrees.
pub const MAX_PLAUSIBLE_RAD: f64 = 2.0 * std::f64::consts::PI * 1.5;

/// The layout of the input table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// A CSV table with a header row, one static pose per row.
    Csv,
    /// industrial_calibration's `measurements.yaml`.
    IcalYaml,
}

impl Format {
    /// The format a file name's extension implies (`.csv`; `.yaml`, `.yml`), if any.
    pub fn from_path(path: &Path) -> Option<Format> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "csv" => Some(Format::Csv),
            "yaml" | "yml" => Some(Format::IcalYaml),
            _ => None,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Format::Csv => "csv",
            Format::IcalYaml => "ical-yaml",
        }
    }
}

/// The unit of the table's positions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Units {
    M,
    Mm,
}

/// The frame the table's positions are in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Frame {
    /// The measuring instrument's frame; the robot base's pose in it is unknown.
    Measurement,
    /// The robot base frame.
    Base,
}

impl Frame {
    fn name(self) -> &'static str {
        match self {
            Frame::Measurement => "measurement",
            Frame::Base => "base",
        }
    }
}

/// Everything one ingestion needs; the flags of the binary.
#[derive(Debug, Clone)]
pub struct Settings {
    pub input: PathBuf,
    /// `None`: from the input's extension.
    pub format: Option<Format>,
    pub robot: Option<PathBuf>,
    /// CSV: the joint columns in link order (`None`: the robot's movable link names).
    pub joints: Option<Vec<String>>,
    /// CSV: the position columns x, y, z.
    pub position: Option<Vec<String>>,
    /// CSV: the orientation columns w, x, y, z.
    pub orientation: Option<Vec<String>>,
    /// CSV: the id column (`None`: `row<N>`).
    pub id: Option<String>,
    pub units: Units,
    pub sigma_m: Option<f64>,
    pub marker: Option<String>,
    pub frame: Frame,
    /// Ids of rows to leave out (a known bad row); each must be in the table.
    pub exclude: Vec<String>,
    pub output: PathBuf,
}

/// One point as written: the contract's fields, then the optional ones in name order (the
/// order every dhcal writer puts its further fields in).
#[derive(Serialize)]
struct Point {
    id: String,
    joints_rad: Vec<f64>,
    position_m: [f64; 3],
    #[serde(skip_serializing_if = "Option::is_none")]
    sigma_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    marker: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    orientation_wxyz: Option<[f64; 4]>,
}

/// The document, in the key order of every observations writer: schema, frame, points,
/// provenance.
#[derive(Serialize)]
struct Doc {
    schema: &'static str,
    frame: &'static str,
    points: Vec<Point>,
    provenance: Provenance,
}

/// A flag's comma-separated column names, exactly `n` of them when `n` is given.
fn columns(flag: &str, names: &[String], n: Option<usize>, what: &str) -> Result<Vec<String>> {
    let names: Vec<String> = names.iter().map(|s| s.trim().to_string()).collect();
    if names.iter().any(String::is_empty) {
        return Err(Error::usage(format!(
            "{flag}: an empty column name in {}",
            names.join(",")
        )));
    }
    if let Some(n) = n {
        if names.len() != n {
            return Err(Error::usage(format!(
                "{flag}: expected {n} column names ({what}), got {}",
                names.len()
            )));
        }
    }
    if let Some((i, j)) = dhcal_core::names::first_repeat(names.iter()) {
        return Err(Error::usage(format!(
            "{flag}: column {:?} is named twice (names {} and {}): expected each column once",
            names[i],
            i + 1,
            j + 1
        )));
    }
    Ok(names)
}

/// The median of `v` (not empty).
fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Refuse positions whose unit looks wrong: read as metres, a median magnitude or a spread along
/// an axis beyond [`MAX_PLAUSIBLE_M`] (millimetres); read as millimetres, a median magnitude and
/// spread both below [`MIN_PLAUSIBLE_M`] once converted (metres).
pub fn check_position_units(file: &str, table: &PoseTable, units: Units) -> Result<()> {
    let to_m = |v: f64| match units {
        Units::M => v,
        Units::Mm => v / 1000.0,
    };
    let norms: Vec<f64> = table
        .rows
        .iter()
        .map(|r| r.position.iter().map(|&v| to_m(v) * to_m(v)).sum::<f64>().sqrt())
        .collect();
    let med = median(norms);
    let spread = (0..3)
        .map(|a| {
            let (lo, hi) = table
                .rows
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), r| {
                    (lo.min(r.position[a]), hi.max(r.position[a]))
                });
            to_m(hi - lo)
        })
        .fold(0.0, f64::max);
    let columns = format!(
        "{}s {} (all rows)",
        table.field_word,
        table.position_fields.join(",")
    );
    if units == Units::Mm && med < MIN_PLAUSIBLE_M && spread < MIN_PLAUSIBLE_M {
        return Err(Error::input(
            file,
            &columns,
            format!(
                "read as millimetres (--units mm) the positions have a median magnitude of {med:.6} m \
                 and spread over {spread:.6} m, less than {MIN_PLAUSIBLE_M} m: the unit is likely m, \
                 and --units m (the default) reads them so"
            ),
        ));
    }
    if units == Units::M && (med > MAX_PLAUSIBLE_M || spread > MAX_PLAUSIBLE_M) {
        return Err(Error::input(
            file,
            &columns,
            format!(
                "read as metres (--units m, the default) the positions have a median magnitude of \
                 {med:.3} m and spread over {spread:.3} m, more than a tracking volume's \
                 {MAX_PLAUSIBLE_M} m: the unit is likely mm, and --units mm reads them so"
            ),
        ));
    }
    Ok(())
}

/// Refuse joint values the model's joint kinds make implausible: a revolute value beyond
/// [`MAX_PLAUSIBLE_RAD`] (likely degrees), a prismatic one beyond [`MAX_PLAUSIBLE_M`] (likely mm).
pub fn check_joint_units(file: &str, table: &PoseTable, kinds: &[(String, JointKind)]) -> Result<()> {
    for row in &table.rows {
        for (k, (&q, (link, kind))) in row.joints.iter().zip(kinds).enumerate() {
            let field = &table.joint_fields[k];
            let msg = match kind {
                JointKind::Revolute if q.abs() > MAX_PLAUSIBLE_RAD => format!(
                    "{q} for revolute joint {link:?}: beyond one and a half turns ({MAX_PLAUSIBLE_RAD:.4} \
                     rad), likely degrees; expected rad (convert the table's joint values)"
                ),
                JointKind::Prismatic if q.abs() > MAX_PLAUSIBLE_M => format!(
                    "{q} for prismatic joint {link:?}: beyond {MAX_PLAUSIBLE_M} m, likely mm; expected m \
                     (convert the table's joint values)"
                ),
                _ => continue,
            };
            return Err(Error::input(file, table.at(row, field), msg));
        }
    }
    Ok(())
}

/// Ingest the table `s.input` into `s.output`. Returns the number of points written.
pub fn run(s: &Settings) -> Result<usize> {
    let mut inputs: Vec<&Path> = vec![&s.input];
    inputs.extend(s.robot.as_deref());
    artefact::check_output_not_input(&s.output, &inputs)?;
    let format = match s.format.or_else(|| Format::from_path(&s.input)) {
        Some(f) => f,
        None => {
            return Err(Error::usage(format!(
                "cannot tell the format of {} from its name: give --format csv or --format ical-yaml",
                s.input.display()
            )))
        }
    };
    if let Some(sig) = s.sigma_m {
        if !(sig.is_finite() && sig > 0.0) {
            return Err(Error::usage(format!(
                "--sigma-m: expected a positive number of m, got {sig}"
            )));
        }
    }
    if s.marker.as_deref().is_some_and(|m| m.trim().is_empty()) {
        return Err(Error::usage("--marker: expected a non-empty marker name"));
    }
    let file = if s.input.as_os_str() == "-" {
        "<stdin>".to_string()
    } else {
        s.input.display().to_string()
    };

    let robot = s.robot.as_deref().map(artefact::read_robot).transpose()?;
    let movable: Option<Vec<(String, JointKind)>> = robot.as_ref().map(|r| {
        r.links
            .iter()
            .filter(|l| l.joint != JointKind::Fixed)
            .map(|l| (l.name.clone(), l.joint))
            .collect()
    });
    let robot_file = s
        .robot
        .as_ref()
        .map(|p| p.display().to_string())
        .unwrap_or_default();
    let link_list =
        |m: &[(String, JointKind)]| m.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>().join(", ");

    let bytes = artefact::read_input(&s.input)?;
    let table = match format {
        Format::Csv => {
            let Some(position) = &s.position else {
                return Err(Error::usage("--position X,Y,Z is required for a CSV table"));
            };
            let position = columns("--position", position, Some(3), "x, y, z")?;
            let orientation = s
                .orientation
                .as_ref()
                .map(|o| columns("--orientation", o, Some(4), "w, x, y, z"))
                .transpose()?;
            let (joints, joints_from) = match (&s.joints, &movable) {
                (Some(j), _) => (columns("--joints", j, None, "")?, "--joints".to_string()),
                (None, Some(m)) => (
                    m.iter().map(|(n, _)| n.clone()).collect(),
                    format!("the movable links of {robot_file}; --joints names other columns"),
                ),
                (None, None) => {
                    return Err(Error::usage(
                        "--joints COL,... (or --robot, whose movable link names are then the columns) \
                         is required for a CSV table",
                    ))
                }
            };
            if let (Some(m), Some(_)) = (&movable, &s.joints) {
                if joints.len() != m.len() {
                    return Err(Error::usage(format!(
                        "--joints names {} columns, but {robot_file} has {} movable links ({}): expected \
                         one column per movable link, in link order",
                        joints.len(),
                        m.len(),
                        link_list(m)
                    )));
                }
            }
            let position: [String; 3] = position.try_into().expect("three names");
            let orientation: Option<[String; 4]> = orientation.map(|o| o.try_into().expect("four names"));
            if let Some(id) = &s.id {
                if id.trim().is_empty() {
                    return Err(Error::usage("--id: expected a column name"));
                }
            }
            poses::read_csv(
                &file,
                &bytes,
                &poses::CsvColumns {
                    joints: &joints,
                    joints_from: &joints_from,
                    position: &position,
                    orientation: orientation.as_ref(),
                    id: s.id.as_deref().map(str::trim),
                },
            )?
        }
        Format::IcalYaml => {
            for (flag, given) in [
                ("--joints", s.joints.is_some()),
                ("--position", s.position.is_some()),
                ("--orientation", s.orientation.is_some()),
                ("--id", s.id.is_some()),
            ] {
                if given {
                    return Err(Error::usage(format!(
                        "{flag} applies to CSV tables only: an industrial_calibration file names its \
                         fields (ids are the keys, joints target_joints, position pose.x/y/z, orientation \
                         pose.qw/qx/qy/qz)"
                    )));
                }
            }
            poses::read_ical_yaml(&file, &bytes)?
        }
    };

    if let Some(m) = &movable {
        let n = table.joint_fields.len();
        if n != m.len() {
            let row = &table.rows[0];
            return Err(Error::input(
                &file,
                table.at(row, &table.joint_fields.join(",")),
                format!(
                    "{n} joint values, but {robot_file} has {} movable links ({}): expected one value \
                     per movable link, in link order",
                    m.len(),
                    link_list(m)
                ),
            ));
        }
        check_joint_units(&file, &table, m)?;
    }
    check_position_units(&file, &table, s.units)?;

    if let Some(x) = s.exclude.iter().find(|x| !table.rows.iter().any(|r| &r.id == *x)) {
        return Err(Error::usage(format!(
            "--exclude {x}: no row of {file} has that id (ids are the --id column, else row<N>)"
        )));
    }
    let points: Vec<Point> = table
        .rows
        .iter()
        .filter(|r| !s.exclude.contains(&r.id))
        .map(|r| Point {
            id: r.id.clone(),
            joints_rad: r.joints.clone(),
            // (Division is exact where multiplication by 0.001 is not: 7 mm is 0.007 m.)
            position_m: match s.units {
                Units::M => r.position,
                Units::Mm => r.position.map(|v| v / 1000.0),
            },
            sigma_m: s.sigma_m,
            marker: s.marker.clone(),
            orientation_wxyz: r.orientation_wxyz,
        })
        .collect();

    let mut prov = Provenance::new("dhcal-ingest-poses");
    prov.input_bytes("poses", &s.input, &bytes);
    if let Some(r) = &s.robot {
        prov.input_file("robot", r)?;
    }
    prov.parameters = json!({
        "format": format.name(),
        "frame": s.frame.name(),
        "id": s.id.as_deref().map(str::trim),
        "joints": table.joint_fields,
        "exclude": s.exclude,
        "marker": s.marker,
        "orientation": table.orientation_fields,
        "position": table.position_fields,
        "sigma_m": s.sigma_m,
        "units": match s.units { Units::M => "m", Units::Mm => "mm" },
    });
    let n = points.len();
    let doc = Doc {
        schema: dhcal_core::observations::SCHEMA,
        frame: s.frame.name(),
        points,
        provenance: prov,
    };
    artefact::write_json_atomic(&s.output, &doc)?;
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_median_of_an_even_count_is_the_mean_of_the_middle_two() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0, 2.0, 3.0]), 2.5);
    }

    #[test]
    fn formats_follow_the_extension() {
        assert_eq!(Format::from_path(Path::new("a.CSV")), Some(Format::Csv));
        assert_eq!(Format::from_path(Path::new("m.yml")), Some(Format::IcalYaml));
        assert_eq!(Format::from_path(Path::new("m.txt")), None);
    }
}
