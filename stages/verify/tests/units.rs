//! dhcal-verify refuses verification positions that cannot be of the model's robot — millimetres
//! read as metres — naming the file, the field and the likely unit, and writes nothing; the same
//! points in metres are judged.

use std::path::{Path, PathBuf};
use std::process::Command;

use dhcal_testkit::{assert_exit, paper_arm, paper_arm_path, Arm, Scratch};

fn observations(dir: &Path, scale: f64) -> PathBuf {
    let robot = paper_arm(Arm::Truth);
    let k = dhcal_core::Kinematics::new(&robot);
    let pts: Vec<String> = (0..8)
        .map(|i| {
            let f = i as f64;
            let q = [
                0.5 * (0.7 * f).sin(),
                -0.4 + 0.3 * f.cos(),
                0.6 + 0.2 * (1.3 * f).sin(),
            ];
            let x = k.position(&q) * scale;
            format!(
                r#"{{"id": "v{i}", "joints_rad": [{}, {}, {}], "position_m": [{}, {}, {}]}}"#,
                q[0], q[1], q[2], x[0], x[1], x[2]
            )
        })
        .collect();
    let p = dir.join(format!("v{scale}.json"));
    std::fs::write(
        &p,
        format!(
            r#"{{"schema": "dhcal.observations/1", "frame": "base", "points": [{}]}}"#,
            pts.join(",")
        ),
    )
    .expect("write");
    p
}

#[test]
fn millimetre_positions_are_refused_and_metres_judged() {
    let dir = Scratch::new("verify-units");
    let out = dir.join("verification.json");
    let run = |obs: &Path| {
        Command::new(env!("CARGO_BIN_EXE_dhcal-verify"))
            .arg("--nominal")
            .arg(paper_arm_path(Arm::Nominal))
            .arg("--observations")
            .arg(obs)
            .arg("--output")
            .arg(&out)
            .output()
            .expect("dhcal-verify")
    };
    let o = run(&observations(&dir, 1000.0));
    assert_exit(&o, 2);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("v1000.json") && err.contains("position_m") && err.contains("millimetres"),
        "{err}"
    );
    assert!(!out.exists(), "written although refused");
    let o = run(&observations(&dir, 1.0));
    assert_exit(&o, 0);
    assert!(out.exists());
}
