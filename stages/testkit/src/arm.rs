//! The paper's 3-DOF arm (Table 2 nominal, Table 5 "normal" fitted values as the truth), read
//! from the demo pipeline's `pipelines/demo/{nominal,truth}.robot.json` rather than written
//! out again in each test.

use std::path::PathBuf;

use serde_json::Value;

/// Which of the demo's two models of the paper's arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arm {
    /// Table 2: `pipelines/demo/nominal.robot.json`.
    Nominal,
    /// Table 5 "normal": `pipelines/demo/truth.robot.json`.
    Truth,
}

/// The model's file.
pub fn paper_arm_path(arm: Arm) -> PathBuf {
    crate::repo(match arm {
        Arm::Nominal => "pipelines/demo/nominal.robot.json",
        Arm::Truth => "pipelines/demo/truth.robot.json",
    })
}

/// The model's `dhcal.robot/1` document.
pub fn paper_arm_doc(arm: Arm) -> Value {
    let p = paper_arm_path(arm);
    let bytes = std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_slice(&bytes).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The model, read as the stages read it.
pub fn paper_arm(arm: Arm) -> dhcal_core::Robot {
    let p = paper_arm_path(arm);
    dhcal_core::artefact::read_robot(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_models_read_with_three_joints_and_a_fixed_tool() {
        for arm in [Arm::Nominal, Arm::Truth] {
            let r = paper_arm(arm);
            assert_eq!((r.links.len(), r.dof()), (4, 3), "{arm:?}");
            assert_eq!(paper_arm_doc(arm)["schema"], "dhcal.robot/1");
        }
    }
}
