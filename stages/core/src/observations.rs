//! `dhcal.observations/1`: static poses, each a joint vector paired with a measured position of
//! the tool point in the robot base frame. The document type is exactly the contract; optional
//! per-point fields beyond it (spread, samples, commanded target, approach) are typed where
//! dhcal writes them and carried through where it does not know them.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::error::{Error, Result};

/// Schema tag of an observations document.
pub const SCHEMA: &str = "dhcal.observations/1";

/// One static pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    pub id: String,
    /// One value per movable link, in link order (rad, or m for prismatic joints).
    pub joints_rad: Vec<f64>,
    /// Measured tool point in the base frame, m.
    pub position_m: [f64; 3],
    /// 1-sigma isotropic uncertainty of `position_m`, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_m: Option<f64>,
    /// Optional further fields, kept sorted.
    #[serde(flatten)]
    pub extra: BTreeMap<String, Value>,
}

/// The document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Observations {
    pub schema: String,
    pub frame: String,
    pub points: Vec<Observation>,
    /// Optional further top-level fields (provenance, ...).
    #[serde(flatten)]
    pub extra: BTreeMap<String, Value>,
}

/// The contract's fields of one pose only, for readers that need nothing else: decoding it skips
/// unknown fields instead of buffering them (serde's `flatten` does), several times faster on
/// large files.
#[derive(Debug, Clone, Deserialize)]
pub struct CorePoint {
    pub id: String,
    pub joints_rad: Vec<f64>,
    pub position_m: [f64; 3],
    #[serde(default)]
    pub sigma_m: Option<f64>,
}

/// [`Observations`] with [`CorePoint`]s.
#[derive(Debug, Clone, Deserialize)]
pub struct CoreObservations {
    pub schema: String,
    pub frame: String,
    pub points: Vec<CorePoint>,
}

impl From<CoreObservations> for Observations {
    fn from(c: CoreObservations) -> Self {
        Observations {
            schema: c.schema,
            frame: c.frame,
            points: c
                .points
                .into_iter()
                .map(|p| Observation {
                    id: p.id,
                    joints_rad: p.joints_rad,
                    position_m: p.position_m,
                    sigma_m: p.sigma_m,
                    extra: BTreeMap::new(),
                })
                .collect(),
            extra: BTreeMap::new(),
        }
    }
}

impl Observations {
    /// New empty document in the base frame.
    pub fn new(points: Vec<Observation>) -> Self {
        Observations {
            schema: SCHEMA.to_string(),
            frame: "base".to_string(),
            points,
            extra: BTreeMap::new(),
        }
    }

    /// Check the schema tag, the frame, finiteness and that every point has `dof` joint values.
    pub fn validate(&self, file: &str, dof: Option<usize>) -> Result<()> {
        if self.schema != SCHEMA {
            return Err(crate::artefact::schema_mismatch(file, &self.schema, SCHEMA));
        }
        if self.frame != "base" {
            return Err(Error::input(
                file,
                "field frame",
                format!("expected \"base\", got {:?}", self.frame),
            ));
        }
        for (i, p) in self.points.iter().enumerate() {
            if let Some(n) = dof {
                if p.joints_rad.len() != n {
                    return Err(Error::input(
                        file,
                        format!("field points[{i}].joints_rad (id {:?})", p.id),
                        format!(
                            "expected {n} joint values (one per movable link), got {}",
                            p.joints_rad.len()
                        ),
                    ));
                }
            }
            if let Some(k) = p.joints_rad.iter().position(|v| !v.is_finite()) {
                return Err(Error::input(
                    file,
                    format!("field points[{i}].joints_rad[{k}]"),
                    "expected a finite number",
                ));
            }
            if let Some(k) = p.position_m.iter().position(|v| !v.is_finite()) {
                return Err(Error::input(
                    file,
                    format!("field points[{i}].position_m[{k}]"),
                    "expected a finite number",
                ));
            }
            if let Some(s) = p.sigma_m {
                if !(s.is_finite() && s > 0.0) {
                    return Err(Error::input(
                        file,
                        format!("field points[{i}].sigma_m"),
                        format!("expected a positive number of metres, got {s}"),
                    ));
                }
            }
        }
        Ok(())
    }
}
