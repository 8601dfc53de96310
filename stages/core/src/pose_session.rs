//! `dhcal.pose-session/1`: a session of static poses, as a real robot brings it — a URDF (the
//! chain from a base link to a tip link, the measured point on the tip), a table of measured
//! poses (joint readings and the marker's position, often in a tracker's own frame; FIGAROH's
//! CSV tables, industrial_calibration's YAML), and no Vicon or encoder recordings. dhcal-plan
//! turns it into the make variables of `pipelines/poses.mk`: import the URDF, ingest the table,
//! fit, cross-validate (a real data set has no separate verification recording), write the
//! calibrated URDF and the report. Read with the field path in every error and checked for what
//! serde cannot see (names make can carry, known units and frames, sane fold counts).

use std::collections::BTreeSet;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Schema tag of a pose session.
pub const POSE_SESSION_SCHEMA: &str = "dhcal.pose-session/1";

/// The robot, from its URDF.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UrdfChain {
    /// The URDF file, relative to the session folder.
    pub urdf: String,
    /// First link of the chain (the robot's base).
    pub base: String,
    /// Last link of the chain (the measured point is fixed to it).
    pub tip: String,
    /// The measured point in the tip link's frame (m): the nominal start of the tool point.
    #[serde(default)]
    pub point_m: [f64; 3],
}

/// The table of measured poses and how to read it (the flags of `dhcal-ingest-poses`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseTable {
    /// The table, relative to the session folder: a CSV (one row per pose) or an
    /// industrial_calibration YAML.
    pub file: String,
    /// The three position columns (CSV).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position: Option<[String; 3]>,
    /// The joint columns in link order (CSV); default: the model's movable link names, which a
    /// URDF import takes from the URDF's joint names.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joints: Option<Vec<String>>,
    /// A column of point ids (CSV); default: the row number.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub id: Option<String>,
    /// Ids of rows left out of everything (a known bad row); named in the observations'
    /// provenance.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub exclude: Vec<String>,
    /// Unit of the positions: `m` (default) or `mm`.
    #[serde(default = "metres")]
    pub units: String,
    /// `measurement` (default: the tracker's frame, the base pose unknown) or `base`.
    #[serde(default = "measurement")]
    pub frame: String,
    /// 1-sigma uncertainty of every position (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_m: Option<f64>,
}

fn metres() -> String {
    "m".into()
}

fn measurement() -> String {
    "measurement".into()
}

/// How the held-out error is measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CrossValidation {
    /// Number of folds K.
    #[serde(default = "five")]
    pub folds: usize,
    /// Seed of the deal into folds.
    #[serde(default = "one")]
    pub seed: u64,
}

fn five() -> usize {
    5
}

fn one() -> u64 {
    1
}

impl Default for CrossValidation {
    fn default() -> Self {
        CrossValidation { folds: 5, seed: 1 }
    }
}

/// One fit: a name and the dhcal-fit flags that shape it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseFit {
    /// Name, also the output folder `fit-<name>`; `[A-Za-z0-9_-]+`, not `registration`.
    pub name: String,
    /// `sum-norm` (default), `least-squares` or `huber`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub objective: Option<String>,
    /// As `--free` (names or globs).
    #[serde(default)]
    pub free: Vec<String>,
    /// As `--fix`.
    #[serde(default)]
    pub fix: Vec<String>,
    /// As `--bound KEY=VALUE`.
    #[serde(default)]
    pub bound: Vec<String>,
    /// As `--reject-outliers`.
    #[serde(default)]
    pub reject_outliers: bool,
}

impl PoseFit {
    /// The dhcal-fit flags of this fit, each a shell word quoted for a make recipe.
    pub fn flags(&self) -> Vec<String> {
        let mut out = Vec::new();
        if let Some(o) = &self.objective {
            out.push(format!("--objective {o}"));
        }
        for (flag, values) in [
            ("--free", &self.free),
            ("--fix", &self.fix),
            ("--bound", &self.bound),
        ] {
            for v in values {
                out.push(format!("{flag} '{v}'"));
            }
        }
        if self.reject_outliers {
            out.push("--reject-outliers".into());
        }
        out
    }
}

fn default_fits() -> Vec<PoseFit> {
    vec![PoseFit {
        name: "default".into(),
        objective: None,
        free: vec![],
        fix: vec![],
        bound: vec![],
        reject_outliers: false,
    }]
}

/// `dhcal.pose-session/1`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseSession {
    pub schema: String,
    pub name: String,
    /// What the data set is, for the report.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    pub robot: UrdfChain,
    pub poses: PoseTable,
    #[serde(default)]
    pub cross_validation: CrossValidation,
    /// The fits; default one, `default`, with dhcal-fit's defaults. The first is the one the
    /// calibrated URDF is written from.
    #[serde(default = "default_fits")]
    pub fits: Vec<PoseFit>,
}

fn valid_name(s: &str) -> bool {
    !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

/// A word make and a shell carry unquoted-safe inside single quotes: no quote, no `$`, no
/// newline, no whitespace.
pub(crate) fn make_safe(s: &str) -> bool {
    !s.is_empty()
        && !s
            .chars()
            .any(|c| c.is_whitespace() || matches!(c, '\'' | '"' | '$' | '\\' | '#' | '%' | ':'))
}

impl PoseSession {
    /// Read and check a pose session.
    pub fn read(path: &Path) -> Result<Self> {
        let s: PoseSession = crate::artefact::read_json(path, POSE_SESSION_SCHEMA)?;
        s.check(&path.display().to_string())?;
        Ok(s)
    }

    /// The checks serde cannot make.
    pub fn check(&self, file: &str) -> Result<()> {
        let bad = |field: String, what: String| Err(Error::input(file, format!("field {field}"), what));
        for (field, v) in [("robot.base", &self.robot.base), ("robot.tip", &self.robot.tip)] {
            if !make_safe(v) {
                return bad(
                    field.into(),
                    format!("{v:?}: expected a link name without spaces, quotes, $ # % : or \\"),
                );
            }
        }
        if let Some(k) = self.robot.point_m.iter().position(|v| !v.is_finite()) {
            return bad(
                format!("robot.point_m[{k}]"),
                "expected a finite number of metres".into(),
            );
        }
        if !matches!(self.poses.units.as_str(), "m" | "mm") {
            return bad(
                "poses.units".into(),
                format!("{:?}: expected \"m\" or \"mm\"", self.poses.units),
            );
        }
        if !matches!(self.poses.frame.as_str(), "measurement" | "base") {
            return bad(
                "poses.frame".into(),
                format!(
                    "{:?}: expected \"measurement\" (the tracker's frame) or \"base\"",
                    self.poses.frame
                ),
            );
        }
        if let Some(s) = self.poses.sigma_m {
            if !(s.is_finite() && s > 0.0) {
                return bad(
                    "poses.sigma_m".into(),
                    format!("{s}: expected a positive number of metres"),
                );
            }
        }
        let columns = self
            .poses
            .position
            .iter()
            .flatten()
            .chain(self.poses.joints.iter().flatten())
            .chain(&self.poses.id);
        for c in columns {
            if !make_safe(c) || c.contains(',') {
                return bad(
                    "poses".into(),
                    format!("column {c:?}: expected a name without spaces, commas, quotes, $ # % : or \\"),
                );
            }
        }
        if self.cross_validation.folds < 2 {
            return bad(
                "cross_validation.folds".into(),
                format!("{}: expected at least 2 folds", self.cross_validation.folds),
            );
        }
        if self.fits.is_empty() {
            return bad("fits".into(), "expected at least one fit".into());
        }
        let mut names = BTreeSet::new();
        for (i, f) in self.fits.iter().enumerate() {
            if !valid_name(&f.name) || f.name == "registration" {
                return bad(
                    format!("fits[{i}].name"),
                    format!("{:?}: expected letters, digits, '_' or '-', and not \"registration\" (the registration-only model's name)", f.name),
                );
            }
            if !names.insert(f.name.as_str()) {
                return bad(
                    format!("fits[{i}].name"),
                    format!("fit {:?} appears twice", f.name),
                );
            }
            if let Some(o) = &f.objective {
                if !matches!(o.as_str(), "sum-norm" | "least-squares" | "huber") {
                    return bad(
                        format!("fits[{i}].objective"),
                        format!("{o:?}: expected \"sum-norm\", \"least-squares\" or \"huber\""),
                    );
                }
            }
            for (field, values) in [("free", &f.free), ("fix", &f.fix), ("bound", &f.bound)] {
                if let Some(v) = values.iter().find(|v| !make_safe(v)) {
                    return bad(
                        format!("fits[{i}].{field}"),
                        format!("{v:?}: expected a name or glob without spaces, quotes, $ # % : or \\"),
                    );
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn session(extra: &str) -> std::result::Result<PoseSession, String> {
        let text = format!(
            r#"{{"schema": "dhcal.pose-session/1", "name": "t",
                "robot": {{"urdf": "r.urdf", "base": "base_link", "tip": "tool"}},
                "poses": {{"file": "p.csv", "position": ["x", "y", "z"]}}{extra}}}"#
        );
        let s: PoseSession = serde_json::from_str(&text).map_err(|e| e.to_string())?;
        s.check("session.json").map_err(|e| e.to_string())?;
        Ok(s)
    }

    #[test]
    fn defaults_and_refusals() {
        let s = session("").expect("valid");
        assert_eq!(s.fits[0].name, "default");
        assert_eq!((s.cross_validation.folds, s.cross_validation.seed), (5, 1));
        assert_eq!(s.poses.frame, "measurement");
        let f = session(r#", "fits": [{"name": "lsq", "objective": "least-squares", "fix": ["j1.*"], "reject_outliers": true}]"#)
            .expect("valid");
        assert_eq!(
            f.fits[0].flags(),
            ["--objective least-squares", "--fix 'j1.*'", "--reject-outliers"]
        );
        for (bad, says) in [
            (r#", "cross_validation": {"folds": 1}"#, "cross_validation.folds"),
            (r#", "fits": [{"name": "registration"}]"#, "fits[0].name"),
            (r#", "fits": [{"name": "a", "fix": ["it's"]}]"#, "fits[0].fix"),
            (
                r#", "fits": [{"name": "a", "objective": "l1"}]"#,
                "fits[0].objective",
            ),
            (r#", "fits": [{"name": "a"}, {"name": "a"}]"#, "appears twice"),
        ] {
            let e = session(bad).unwrap_err();
            assert!(e.contains(says), "{bad}: {e}");
        }
    }
}
