//! dhcal-core: the library every dhcal stage links. It holds the kinematic model
//! (`dhcal.robot/1`), the observation type (`dhcal.observations/1`), forward kinematics with the
//! analytic parameter Jacobian, the parameter naming scheme shared by flags, bounds and reports,
//! and the artefact plumbing (schema checks, atomic writes, provenance) and error type with
//! which every stage reports bad input the same way.
//!
//! It also holds what the later stages share: inverse kinematics (`ik`), the paper's Cartesian
//! cubic trajectory (`trajectory`), encoder scales (`encoder`), the targets and setpoints
//! documents (`setpoints`), URDF export (`urdf`) and the ISO 9283 and Table 6 figures
//! (`iso9283`).
//!
//! And the session side of the pipeline: the raw-recording and URDF readers (`formats`), the MCAP
//! artefacts (`mcap_io`), the session and board documents (`session`), the artefact types that
//! pass between the session stages (`cavities`, `closed_loop`, `verification`), and a terminal-only progress
//! line (`progress`).
//!
//! The maths modules (`kinematics`, `params`, `ik`, `trajectory`, `iso9283`, `registration`,
//! `stats`, `urdf`) do no I/O; `artefact`, `output`, `mcap_io`, `formats`, `session` and `cli`
//! are the only places that touch files,
//! and `cli` alone process exit codes.

pub mod artefact;
pub mod cavities;
pub mod cli;
pub mod closed_loop;
pub mod encoder;
pub mod error;
pub mod formats;
pub mod identifiability;
pub mod ik;
pub mod iso9283;
pub mod joint_errors;
pub mod json_layout;
pub mod kinematics;
pub mod mcap_io;
pub mod names;
pub mod observations;
pub mod output;
pub mod par;
pub mod params;
pub mod point_table;
pub mod points_scan;
pub mod pose_session;
pub mod progress;
pub mod registration;
pub mod robot;
pub mod session;
pub mod setpoints;
pub mod stats;
pub mod trajectory;
pub mod urdf;
pub mod verification;

pub use error::{Error, Result};
pub use kinematics::{Kinematics, PointJacobian};
pub use observations::{Observation, Observations};
pub use params::{ParamField, ParamId};
pub use robot::{Convention, JointKind, Link, Robot};

/// Version of the dhcal stages, recorded in every artefact's provenance.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
