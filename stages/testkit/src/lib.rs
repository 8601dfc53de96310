//! What dhcal's tests share, so that each test says only what it checks: data kept outside
//! the repository found through one variable ([`external`]: `DHCAL_SHARED`, a skip locally
//! and a failure where `DHCAL_REQUIRE_EXTERNAL=1`, as in CI), scratch folders removed on drop
//! ([`Scratch`]), the paper's arm as `pipelines/demo` holds it ([`paper_arm`]), one seeded
//! generator ([`Rng`]) and the stage runner with its exit-code assertion ([`run_stage`],
//! [`assert_exit`]). A dev-dependency only.

mod arm;
mod external;
mod rng;
mod scratch;
mod stage;

pub use arm::{paper_arm, paper_arm_doc, paper_arm_path, Arm};
pub use external::{absent, external, require_external, shared_root, REQUIRE_VAR, SHARED_VAR};
pub use rng::Rng;
pub use scratch::Scratch;
pub use stage::{assert_exit, run_stage};

use std::path::{Path, PathBuf};

/// The workspace root (the folder holding the top `Cargo.toml`), from where this crate sits.
pub fn workspace_root() -> PathBuf {
    let kit = Path::new(env!("CARGO_MANIFEST_DIR"));
    // stages/testkit -> the root.
    kit.parent()
        .and_then(Path::parent)
        .expect("stages/testkit sits two levels below the workspace root")
        .to_path_buf()
}

/// `rel` below the workspace root: `repo("pipelines/demo/scenario.json")`.
pub fn repo(rel: &str) -> PathBuf {
    workspace_root().join(rel)
}
