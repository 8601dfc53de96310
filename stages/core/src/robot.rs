//! The kinematic model, `dhcal.robot/1`: the serde document exactly as DESIGN.md fixes it, and
//! the typed model the maths works on (SI units, angles in radians). Unknown optional fields of
//! the document (joint limits, encoder scales, ...) are carried through untouched, so a
//! calibrated model written by `dhcal-fit` keeps everything the nominal one had; this holds per
//! link too (a link's `encoder`, say). Optional joint limits are typed: `limits_deg` on a revolute
//! link, `limits_m` on a prismatic one, `[lower, upper]` in joint-value terms (the value added to
//! `theta` or `d`, not the total angle).

use std::collections::BTreeMap;

use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::error::{Error, Result};

/// Schema tag of a robot model document.
pub const SCHEMA: &str = "dhcal.robot/1";

/// Which link transform the model uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Convention {
    /// Standard DH (the paper's appendix): `Tz(d) Rz(theta) Tx(a) Rx(alpha)`.
    Dh,
    /// Modified DH (Craig): `Rx(alpha) Tx(a) Rz(theta) Tz(d)`.
    Mdh,
}

/// What moves in a link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JointKind {
    /// The joint value (rad) is added to `theta`.
    Revolute,
    /// The joint value (m) is added to `d`.
    Prismatic,
    /// No joint value.
    Fixed,
}

/// One link as written in the document (human units). Fields beyond the contract's six are
/// optional: typed joint limits, and anything else (kept in `extra`, written back unchanged).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinkDoc {
    pub name: String,
    pub joint: JointKind,
    pub d_m: f64,
    pub theta_deg: f64,
    pub a_m: f64,
    pub alpha_deg: f64,
    /// `[lower, upper]` joint value of a revolute link, deg.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub limits_deg: Option<[f64; 2]>,
    /// `[lower, upper]` joint value of a prismatic link, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub limits_m: Option<[f64; 2]>,
    /// Mass of everything rigidly attached to this link, kg (e.g. from a URDF's `<inertial>`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mass_kg: Option<f64>,
    /// Centre of that mass, m, in this link's own frame (the frame after its DH/MDH transform).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub com_m: Option<[f64; 3]>,
    /// Total play of the joint's gear train, deg (>= 0; revolute links only). The link lags
    /// the encoder by half of it against the direction of the last motion into a pose.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub backlash_deg: Option<f64>,
    /// Deflection of the joint per N m of static gravity torque about its axis, deg/(N m)
    /// (>= 0; revolute links only; needs masses outboard of the joint).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub compliance_deg_per_nm: Option<f64>,
    /// Optional further per-link fields (encoder scales, ...), kept sorted.
    #[serde(flatten)]
    pub extra: BTreeMap<String, Value>,
}

/// The base placement as written in the document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaseDoc {
    pub xyz_m: [f64; 3],
    /// `[roll, pitch, yaw]`, applied as `Rz(yaw) Ry(pitch) Rx(roll)`.
    pub rpy_deg: [f64; 3],
}

/// The tool point as written in the document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToolDoc {
    pub xyz_m: [f64; 3],
}

/// The `dhcal.robot/1` document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotDoc {
    pub schema: String,
    pub name: String,
    pub convention: Convention,
    pub links: Vec<LinkDoc>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base: Option<BaseDoc>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tool: Option<ToolDoc>,
    /// Optional further fields, kept in a stable (sorted) order.
    #[serde(flatten)]
    pub extra: BTreeMap<String, Value>,
}

/// One link of the typed model. Lengths in metres, angles in radians.
#[derive(Debug, Clone, PartialEq)]
pub struct Link {
    pub name: String,
    pub joint: JointKind,
    pub d: f64,
    pub theta: f64,
    pub a: f64,
    pub alpha: f64,
    /// `[lower, upper]` of the joint value (rad for revolute, m for prismatic), if known.
    pub limits: Option<[f64; 2]>,
    /// Mass rigidly attached to this link (kg), if known.
    pub mass: Option<f64>,
    /// Its centre of mass in this link's frame (m), if known.
    pub com: Option<Vector3<f64>>,
    /// Total joint play (rad), if the document gives one (absent means none).
    pub backlash: Option<f64>,
    /// Joint compliance (rad per N m of gravity torque), if the document gives one.
    pub compliance: Option<f64>,
    /// Optional further document fields of this link, carried through.
    pub extra: BTreeMap<String, Value>,
}

/// A serial arm: links, base placement and tool point. SI units, radians.
#[derive(Debug, Clone, PartialEq)]
pub struct Robot {
    pub name: String,
    pub convention: Convention,
    pub links: Vec<Link>,
    /// Translation of link 0 in the measurement frame (m).
    pub base_xyz: Vector3<f64>,
    /// `[roll, pitch, yaw]` of link 0 in the measurement frame (rad).
    pub base_rpy: Vector3<f64>,
    /// Measured point in the last link's frame (m).
    pub tool: Vector3<f64>,
    /// Whether the document had explicit `base` / `tool` sections (kept on output).
    pub has_base: bool,
    pub has_tool: bool,
    /// Optional further document fields, carried through.
    pub extra: BTreeMap<String, Value>,
}

fn finite(v: f64, file: &str, field: &str) -> Result<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(Error::input(
            file,
            format!("field {field}"),
            "expected a finite number",
        ))
    }
}

impl Robot {
    /// Build the typed model from a parsed document, checking it. `file` names the source in
    /// error messages.
    pub fn from_doc(doc: RobotDoc, file: &str) -> Result<Self> {
        if doc.schema != SCHEMA {
            return Err(crate::artefact::schema_mismatch(file, &doc.schema, SCHEMA));
        }
        if doc.links.is_empty() {
            return Err(Error::input(file, "field links", "expected at least one link"));
        }
        let mut links = Vec::with_capacity(doc.links.len());
        for (i, l) in doc.links.iter().enumerate() {
            if l.name.is_empty() || l.name.contains(['.', '*', '?', ',', '=']) {
                return Err(Error::input(
                    file,
                    format!("field links[{i}].name"),
                    format!(
                        "expected a non-empty name without '.', '*', '?', ',' or '=', got {:?}",
                        l.name
                    ),
                ));
            }
            if links.iter().any(|k: &Link| k.name == l.name) {
                return Err(Error::input(
                    file,
                    format!("field links[{i}].name"),
                    format!("link names must be unique, {:?} appears twice", l.name),
                ));
            }
            if l.name == "base" {
                // `base.*` names the base placement; a link called "base" would be ambiguous.
                // (A link called "tool" is fine: its fields d/theta/a/alpha differ from x/y/z.)
                return Err(Error::input(
                    file,
                    format!("field links[{i}].name"),
                    "\"base\" is reserved for the base placement parameters",
                ));
            }
            let f = |v: f64, what: &str| finite(v, file, &format!("links[{i}].{what}"));
            let limits = link_limits(l, i, file)?;
            if let Some(m) = l.mass_kg {
                if !(m.is_finite() && m >= 0.0) {
                    return Err(Error::input(
                        file,
                        format!("field links[{i}].mass_kg"),
                        format!("expected a finite mass >= 0, got {m}"),
                    ));
                }
            }
            if let Some(c) = l.com_m {
                for (k, v) in c.iter().enumerate() {
                    f(*v, &format!("com_m[{k}]"))?;
                }
            }
            if l.mass_kg.is_some() != l.com_m.is_some() {
                return Err(Error::input(
                    file,
                    format!("field links[{i}] ({:?})", l.name),
                    if l.mass_kg.is_some() {
                        "a link with mass_kg needs com_m, its centre of mass in the link's frame (m)"
                    } else {
                        "a link with com_m needs mass_kg, the mass at that centre (kg)"
                    },
                ));
            }
            let backlash = joint_error(l, i, file, "backlash_deg", l.backlash_deg)?;
            let compliance = joint_error(l, i, file, "compliance_deg_per_nm", l.compliance_deg_per_nm)?;
            links.push(Link {
                name: l.name.clone(),
                joint: l.joint,
                d: f(l.d_m, "d_m")?,
                theta: f(l.theta_deg, "theta_deg")?.to_radians(),
                a: f(l.a_m, "a_m")?,
                alpha: f(l.alpha_deg, "alpha_deg")?.to_radians(),
                limits,
                mass: l.mass_kg,
                com: l.com_m.map(Vector3::from),
                backlash,
                compliance,
                extra: l.extra.clone(),
            });
        }
        // Compliance deflects a joint under the gravity torque of the masses outboard of it:
        // without any, the field would silently do nothing.
        for (i, l) in links.iter().enumerate() {
            if l.compliance.is_some_and(|c| c != 0.0)
                && links[i..].iter().all(|k| k.mass.is_none_or(|m| m == 0.0))
            {
                return Err(Error::input(
                    file,
                    format!("field links[{i}].compliance_deg_per_nm ({:?})", l.name),
                    "a compliance needs masses outboard of the joint to act on it: give mass_kg and \
                     com_m on this link or a later one",
                ));
            }
        }
        let (base_xyz, base_rpy) = match &doc.base {
            Some(b) => {
                for (k, v) in b.xyz_m.iter().chain(b.rpy_deg.iter()).enumerate() {
                    finite(*v, file, &format!("base[{k}]"))?;
                }
                (
                    Vector3::from(b.xyz_m),
                    Vector3::from(b.rpy_deg).map(f64::to_radians),
                )
            }
            None => (Vector3::zeros(), Vector3::zeros()),
        };
        let tool = match &doc.tool {
            Some(t) => {
                for (k, v) in t.xyz_m.iter().enumerate() {
                    finite(*v, file, &format!("tool.xyz_m[{k}]"))?;
                }
                Vector3::from(t.xyz_m)
            }
            None => Vector3::zeros(),
        };
        Ok(Robot {
            name: doc.name,
            convention: doc.convention,
            links,
            base_xyz,
            base_rpy,
            tool,
            has_base: doc.base.is_some(),
            has_tool: doc.tool.is_some(),
            extra: doc.extra,
        })
    }

    /// The document form of this model (degrees in the angle fields, each as [`degrees_of`]
    /// writes it: a model read and written again keeps the angles it was given).
    pub fn to_doc(&self) -> RobotDoc {
        RobotDoc {
            schema: SCHEMA.to_string(),
            name: self.name.clone(),
            convention: self.convention,
            links: self
                .links
                .iter()
                .map(|l| LinkDoc {
                    name: l.name.clone(),
                    joint: l.joint,
                    d_m: l.d,
                    theta_deg: degrees_of(l.theta),
                    a_m: l.a,
                    alpha_deg: degrees_of(l.alpha),
                    limits_deg: l
                        .limits
                        .filter(|_| l.joint == JointKind::Revolute)
                        .map(|[lo, hi]| [degrees_of(lo), degrees_of(hi)]),
                    limits_m: l.limits.filter(|_| l.joint == JointKind::Prismatic),
                    mass_kg: l.mass,
                    com_m: l.com.map(Into::into),
                    backlash_deg: l.backlash.map(degrees_of),
                    compliance_deg_per_nm: l.compliance.map(degrees_of),
                    extra: l.extra.clone(),
                })
                .collect(),
            base: (self.has_base || self.base_xyz != Vector3::zeros() || self.base_rpy != Vector3::zeros())
                .then(|| BaseDoc {
                    xyz_m: self.base_xyz.into(),
                    rpy_deg: self.base_rpy.map(degrees_of).into(),
                }),
            tool: (self.has_tool || self.tool != Vector3::zeros()).then(|| ToolDoc {
                xyz_m: self.tool.into(),
            }),
            extra: self.extra.clone(),
        }
    }

    /// Number of movable (non-fixed) links, i.e. the length of a joint vector.
    pub fn dof(&self) -> usize {
        self.links.iter().filter(|l| l.joint != JointKind::Fixed).count()
    }

    /// Rotation of link 0 in the measurement frame: `Rz(yaw) Ry(pitch) Rx(roll)`.
    pub fn base_rotation(&self) -> Matrix3<f64> {
        rpy_matrix(self.base_rpy)
    }
}

/// A link's backlash or compliance field (deg or deg/(N m)) in radians, checked: finite,
/// `>= 0`, and on a revolute link only (both act on a joint angle).
fn joint_error(l: &LinkDoc, i: usize, file: &str, field: &str, value: Option<f64>) -> Result<Option<f64>> {
    let Some(v) = value else { return Ok(None) };
    if l.joint != JointKind::Revolute {
        return Err(Error::input(
            file,
            format!("field links[{i}].{field} ({:?})", l.name),
            "only a revolute link has a joint play or compliance (both are angles)",
        ));
    }
    if !(v.is_finite() && v >= 0.0) {
        return Err(Error::input(
            file,
            format!("field links[{i}].{field} ({:?})", l.name),
            format!("expected a finite number >= 0, got {v}"),
        ));
    }
    Ok(Some(v.to_radians()))
}

/// The typed limits of link `i` (rad or m), checked: the unit must match the joint kind and
/// `lower <= upper`, both finite.
fn link_limits(l: &LinkDoc, i: usize, file: &str) -> Result<Option<[f64; 2]>> {
    let (field, value, scale) = match (l.joint, l.limits_deg, l.limits_m) {
        (_, None, None) => return Ok(None),
        (JointKind::Revolute, Some(v), None) => ("limits_deg", v, std::f64::consts::PI / 180.0),
        (JointKind::Prismatic, None, Some(v)) => ("limits_m", v, 1.0),
        (kind, _, _) => {
            let expected = match kind {
                JointKind::Revolute => "a revolute link takes limits_deg only",
                JointKind::Prismatic => "a prismatic link takes limits_m only",
                JointKind::Fixed => "a fixed link has no joint limits",
            };
            return Err(Error::input(
                file,
                format!("field links[{i}] ({:?})", l.name),
                expected,
            ));
        }
    };
    let [lo, hi] = value;
    if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
        return Err(Error::input(
            file,
            format!("field links[{i}].{field}"),
            format!("expected [lower, upper] with finite lower <= upper, got [{lo}, {hi}]"),
        ));
    }
    Ok(Some([lo * scale, hi * scale]))
}

/// `Rz(yaw) Ry(pitch) Rx(roll)` for `rpy = [roll, pitch, yaw]` in radians.
pub fn rpy_matrix(rpy: Vector3<f64>) -> Matrix3<f64> {
    *Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]).matrix()
}

/// An angle in degrees as dhcal writes it: the shortest decimal number of degrees that reads
/// back (`to_radians`, as [`Robot::from_doc`] reads it) as exactly `rad`, so that a model's
/// `30` degrees is written as `30` again and not as the `29.999999999999996` that `to_degrees`
/// gives, and a model read from a document is written back to read bit for bit the same.
/// (Not every float of radians is a float of degrees times pi / 180: for a computed angle that
/// is not, `to_degrees` itself, which reads back within an ulp.)
pub fn degrees_of(rad: f64) -> f64 {
    let d = rad.to_degrees();
    if !d.is_finite() {
        return d;
    }
    (1..=17)
        .map(|digits| {
            format!("{:.*e}", digits - 1, d)
                .parse::<f64>()
                .expect("a formatted number parses")
        })
        .find(|c| c.to_radians() == rad)
        .unwrap_or(d)
}

#[cfg(test)]
mod joint_field_tests {
    use super::*;

    fn read(link2: &str) -> Result<Robot> {
        let text = format!(
            r#"{{"schema": "dhcal.robot/1", "name": "t", "convention": "dh", "links": [
                {{"name": "j1", "joint": "revolute", "d_m": 0.1, "theta_deg": 0, "a_m": 0, "alpha_deg": 90}},
                {{"name": "j2", "joint": "revolute", "d_m": 0, "theta_deg": 0, "a_m": 0.4, "alpha_deg": 0{link2}}}]}}"#
        );
        Robot::from_doc(serde_json::from_str(&text).expect("json"), "m.json")
    }

    #[test]
    fn play_and_compliance_read_in_radians_and_write_back_as_given() {
        let r = read(
            r#", "backlash_deg": 0.5, "compliance_deg_per_nm": 0.02, "mass_kg": 2, "com_m": [-0.2, 0, 0]"#,
        )
        .expect("a model");
        assert_eq!(r.links[1].backlash, Some(0.5f64.to_radians()));
        assert_eq!(r.links[1].compliance, Some(0.02f64.to_radians()));
        let doc = r.to_doc();
        assert_eq!(
            (doc.links[1].backlash_deg, doc.links[1].compliance_deg_per_nm),
            (Some(0.5), Some(0.02))
        );
        assert_eq!(doc.links[0].backlash_deg, None);
    }

    #[test]
    fn bad_joint_fields_name_the_link_and_what_is_expected() {
        for (fields, wanted) in [
            (r#", "backlash_deg": -0.1"#, "links[1].backlash_deg (\"j2\")"),
            (r#", "compliance_deg_per_nm": 0.01"#, "needs masses outboard"),
            (r#", "mass_kg": 2"#, "needs com_m"),
            (r#", "com_m": [0, 0, 0]"#, "needs mass_kg"),
        ] {
            let e = read(fields).expect_err(fields).to_string();
            assert!(e.contains("m.json") && e.contains(wanted), "{fields}: {e}");
            assert_eq!(read(fields).unwrap_err().exit_code(), 2);
        }
    }
}
