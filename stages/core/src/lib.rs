//! dhcal-core: the library every dhcal stage links. It holds the kinematic model
//! (`dhcal.robot/1`), the observation type (`dhcal.observations/1`), forward kinematics with the
//! analytic parameter Jacobian, the parameter naming scheme shared by flags, bounds and reports,
//! and the artefact plumbing (schema checks, atomic writes, provenance) and error type with
//! which every stage reports bad input the same way.
//!
//! The maths modules (`kinematics`, `params`) do no I/O; `artefact` and `cli` are the only
//! places that touch files and process exit codes.

pub mod artefact;
pub mod cavities;
pub mod cli;
pub mod error;
pub mod formats;
pub mod identifiability;
pub mod kinematics;
pub mod mcap_io;
pub mod observations;
pub mod params;
pub mod progress;
pub mod robot;
pub mod session;
pub mod verification;

pub use error::{Error, Result};
pub use kinematics::{Kinematics, PointJacobian};
pub use observations::{Observation, Observations};
pub use params::{ParamField, ParamId};
pub use robot::{Convention, JointKind, Link, Robot};

/// Version of the dhcal stages, recorded in every artefact's provenance.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
