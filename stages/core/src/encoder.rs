//! Joint encoders: the scale from a joint value to encoder counts and back, per joint, as a robot
//! document (`"encoder": {...}` on a link) or a `dhcal.encoders/1` file gives it. The field names
//! are shared with the session description: `counts_per_rev`, `gear_ratio`, `zero_counts`, `sign`.
//!
//! For a revolute joint, `counts = zero_counts + sign · gear_ratio · counts_per_rev · q / 2π`
//! (`q` in rad, the encoder on the motor side of a `gear_ratio`:1 reduction). For a prismatic
//! joint `gear_ratio` is motor revolutions per metre, so `counts = zero_counts + sign ·
//! gear_ratio · counts_per_rev · q` (`q` in m).

use std::f64::consts::TAU;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::robot::{JointKind, Robot};

/// Schema tag of an encoder configuration file.
pub const SCHEMA: &str = "dhcal.encoders/1";

fn one() -> f64 {
    1.0
}

fn plus_one() -> i32 {
    1
}

/// The scale of one joint's encoder.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Encoder {
    /// Counts per revolution of the encoder shaft.
    pub counts_per_rev: f64,
    /// Encoder shaft revolutions per joint revolution (revolute) or per metre (prismatic); 1 by default.
    #[serde(default = "one")]
    pub gear_ratio: f64,
    /// The count at joint value 0; 0 by default.
    #[serde(default)]
    pub zero_counts: f64,
    /// +1 when counts increase with the joint value, -1 otherwise; +1 by default.
    #[serde(default = "plus_one")]
    pub sign: i32,
}

impl Encoder {
    /// Counts per joint unit (per rad, or per m for a prismatic joint), signed.
    fn scale(&self, kind: JointKind) -> f64 {
        let per_unit = match kind {
            JointKind::Prismatic => self.counts_per_rev * self.gear_ratio,
            _ => self.counts_per_rev * self.gear_ratio / TAU,
        };
        self.sign as f64 * per_unit
    }

    /// Encoder reading (not rounded) for joint value `q`.
    pub fn counts(&self, q: f64, kind: JointKind) -> f64 {
        self.zero_counts + self.scale(kind) * q
    }

    /// Joint value for encoder reading `counts`.
    pub fn joint_value(&self, counts: f64, kind: JointKind) -> f64 {
        (counts - self.zero_counts) / self.scale(kind)
    }

    /// Check the fields; `location` names the entry in error messages.
    pub fn validate(&self, file: &str, location: &str) -> Result<()> {
        let bad = |field: &str, what: &str| Error::input(file, format!("field {location}.{field}"), what);
        if !(self.counts_per_rev.is_finite() && self.counts_per_rev > 0.0) {
            return Err(bad("counts_per_rev", "expected a positive number of counts"));
        }
        if !(self.gear_ratio.is_finite() && self.gear_ratio != 0.0) {
            return Err(bad("gear_ratio", "expected a finite non-zero ratio"));
        }
        if !self.zero_counts.is_finite() {
            return Err(bad("zero_counts", "expected a finite number of counts"));
        }
        if self.sign != 1 && self.sign != -1 {
            return Err(bad("sign", "expected 1 or -1"));
        }
        Ok(())
    }
}

/// One joint of a `dhcal.encoders/1` file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EncoderEntry {
    /// Link name in the robot model.
    pub name: String,
    #[serde(flatten)]
    pub encoder: Encoder,
}

/// A `dhcal.encoders/1` file: an encoder per movable joint, by link name.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EncoderConfig {
    pub schema: String,
    pub joints: Vec<EncoderEntry>,
}

impl EncoderConfig {
    /// The encoder of every movable joint of `robot`, in joint order. Every movable joint must
    /// have exactly one entry, and every entry must name a movable joint.
    pub fn for_robot(&self, robot: &Robot, file: &str) -> Result<Vec<Encoder>> {
        for (i, e) in self.joints.iter().enumerate() {
            e.encoder.validate(file, &format!("joints[{i}]"))?;
        }
        let entries: Vec<(&str, Encoder)> =
            self.joints.iter().map(|e| (e.name.as_str(), e.encoder)).collect();
        by_joint(&entries, robot, file, "joints", "name")
    }
}

/// The encoder of every movable joint of `robot`, in joint order, from `(link name, encoder)`
/// entries, the list at field `list` of `file` whose entries name their link in `key`
/// (`joints[i].name` of a `dhcal.encoders/1` file, `encoders.joints[i].joint` of a session).
/// Every movable joint needs exactly one entry, and every entry must name a movable joint.
pub fn by_joint(
    entries: &[(&str, Encoder)],
    robot: &Robot,
    file: &str,
    list: &str,
    key: &str,
) -> Result<Vec<Encoder>> {
    for (i, (name, _)) in entries.iter().enumerate() {
        let at = format!("field {list}[{i}].{key}");
        let movable = robot
            .links
            .iter()
            .any(|l| l.name == *name && l.joint != JointKind::Fixed);
        if !movable {
            return Err(Error::input(
                file,
                at,
                format!("{name:?} is not a movable link of model {:?}", robot.name),
            ));
        }
        if let Some(k) = entries[..i].iter().position(|(f, _)| f == name) {
            return Err(Error::input(
                file,
                at,
                format!("joint {name:?} has two encoders: {list}[{k}] and [{i}]"),
            ));
        }
    }
    robot
        .links
        .iter()
        .filter(|l| l.joint != JointKind::Fixed)
        .map(|l| {
            entries
                .iter()
                .find(|(name, _)| *name == l.name)
                .map(|(_, e)| *e)
                .ok_or_else(|| {
                    Error::input(
                        file,
                        format!("field {list}"),
                        format!(
                            "no encoder for joint {:?} of model {:?}; every movable joint needs one",
                            l.name, robot.name
                        ),
                    )
                })
        })
        .collect()
}

/// The encoders a robot document declares (`"encoder": {...}` on every movable link), in joint
/// order; `None` when no link declares one. Some but not all is an input error.
pub fn from_robot(robot: &Robot, file: &str) -> Result<Option<Vec<Encoder>>> {
    let movable: Vec<(usize, &crate::robot::Link)> = robot
        .links
        .iter()
        .enumerate()
        .filter(|(_, l)| l.joint != JointKind::Fixed)
        .collect();
    if movable.iter().all(|(_, l)| !l.extra.contains_key("encoder")) {
        return Ok(None);
    }
    movable
        .iter()
        .map(|(i, l)| {
            let location = format!("links[{i}].encoder");
            let value = l.extra.get("encoder").ok_or_else(|| {
                Error::input(
                    file,
                    format!("field {location}"),
                    "missing: when one joint declares an encoder, every movable joint must",
                )
            })?;
            let enc: Encoder = serde_json::from_value(value.clone())
                .map_err(|e| Error::input(file, format!("field {location}"), e.to_string()))?;
            enc.validate(file, &location)?;
            Ok(enc)
        })
        .collect::<Result<Vec<_>>>()
        .map(Some)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_round_trip() {
        // 4096 counts/rev behind a 100:1 gear: a quarter turn of the joint is 102400 counts;
        // sign -1 and zero 1000 make it 1000 - 102400 = -101400.
        let e = Encoder {
            counts_per_rev: 4096.0,
            gear_ratio: 100.0,
            zero_counts: 1000.0,
            sign: -1,
        };
        let q = std::f64::consts::FRAC_PI_2;
        assert!((e.counts(q, JointKind::Revolute) + 101400.0).abs() < 1e-9);
        assert!((e.joint_value(-101400.0, JointKind::Revolute) - q).abs() < 1e-15);
        // Prismatic: 2 revs per mm of lead screw = 2000 revs/m; 0.01 m = 20 revs = 81920 counts.
        let p = Encoder {
            counts_per_rev: 4096.0,
            gear_ratio: 2000.0,
            zero_counts: 0.0,
            sign: 1,
        };
        assert!((p.counts(0.01, JointKind::Prismatic) - 81920.0).abs() < 1e-9);
        let bad = Encoder { sign: 2, ..p };
        assert!(bad.validate("e.json", "joints[0]").is_err());
    }
}
