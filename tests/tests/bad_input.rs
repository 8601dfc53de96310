//! Bad input through make: a truncated CSV, a missing marker column, a missing dwell and an
//! unknown schema version each fail with exit code 2 from the stage, a message naming the file
//! and the line or field, and no artefact (nor temporary file) left behind.

use std::path::{Path, PathBuf};

use dhcal_e2e::*;

/// A fresh small session in its own scratch folder.
fn session(name: &str) -> (PathBuf, PathBuf) {
    let dir = scratch(name);
    let s = simulate(&dir, &small_geometric());
    (dir, s)
}

/// Run make, expect the stage to fail with exit 2 and a message containing every `needle`,
/// and `artefact` (relative to the output folder) not to exist.
fn expect_exit2(dir: &Path, session: &Path, needles: &[&str], artefact: &str) {
    let out = dir.join("out");
    let o = make("calibrate", &session.display().to_string(), &out);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "make succeeded on bad input");
    assert!(err.contains("Error 2"), "the stage did not exit with 2:\n{err}");
    for n in needles {
        assert!(err.contains(n), "the message does not name {n:?}:\n{err}");
    }
    let a = out.join("session").join(artefact);
    assert!(!a.exists(), "{} was left behind", a.display());
    if out.exists() {
        for f in files(&out) {
            assert!(
                !f.display().to_string().ends_with(".tmp"),
                "temporary file {} left behind",
                f.display()
            );
        }
    }
}

fn truncate(path: &Path) {
    let bytes = std::fs::read(path).unwrap();
    let cut = bytes.len() * 3 / 5;
    // Cut inside a row: step back to a byte that is not a line end.
    let cut = (1..cut)
        .rev()
        .find(|&i| bytes[i] != b'\n' && bytes[i - 1] != b'\n')
        .unwrap();
    std::fs::write(path, &bytes[..cut]).unwrap();
}

#[test]
fn truncated_vicon_csv() {
    let (dir, s) = session("bad-truncated-vicon");
    truncate(&s.join("normal/vicon.csv"));
    expect_exit2(&dir, &s, &["normal/vicon.csv", "line "], "normal/mocap.mcap");
}

#[test]
fn truncated_encoder_csv() {
    let (dir, s) = session("bad-truncated-encoders");
    truncate(&s.join("roll/encoders.csv"));
    expect_exit2(
        &dir,
        &s,
        &["roll/encoders.csv", "line ", "truncated"],
        "roll/joints.mcap",
    );
}

#[test]
fn missing_marker_column() {
    let (dir, s) = session("bad-missing-marker");
    let p = s.join("pitch/vicon.csv");
    let text = std::fs::read_to_string(&p)
        .unwrap()
        .replacen("Robot:B3", "Robot:Bx", 1);
    std::fs::write(&p, text).unwrap();
    expect_exit2(
        &dir,
        &s,
        &["pitch/mocap.mcap", "marker Robot:B3", "missing"],
        "pitch/cavities.json",
    );
}

#[test]
fn missing_dwell() {
    let (dir, s) = session("bad-missing-dwell");
    let p = s.join("session.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    // The session promises one more cavity visit than the recording holds.
    v["recordings"][0]["visits"]
        .as_array_mut()
        .unwrap()
        .push("c03".into());
    std::fs::write(&p, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
    expect_exit2(
        &dir,
        &s,
        &["normal/joints.mcap", "dwells", "missing"],
        "normal/observations.json",
    );
}

#[test]
fn unknown_session_schema_version() {
    let (dir, s) = session("bad-schema-session");
    let p = s.join("session.json");
    let text = std::fs::read_to_string(&p)
        .unwrap()
        .replacen("dhcal.session/1", "dhcal.session/2", 1);
    std::fs::write(&p, text).unwrap();
    expect_exit2(
        &dir,
        &s,
        &["session.json", "field schema", "major version 2"],
        "plan.mk",
    );
}

#[test]
fn unknown_board_schema_version() {
    let (dir, s) = session("bad-schema-board");
    let p = s.join("board.json");
    let text = std::fs::read_to_string(&p)
        .unwrap()
        .replacen("dhcal.board/1", "dhcal.board/7", 1);
    std::fs::write(&p, text).unwrap();
    expect_exit2(
        &dir,
        &s,
        &["board.json", "field schema", "major version 7"],
        "normal/cavities.json",
    );
}

#[test]
fn registration_residual_above_tolerance() {
    let (dir, s) = session("bad-registration");
    let p = s.join("session.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    // A base marker 5 mm from where the session says it is.
    let x = v["markers"]["base"][1]["position_m"][0].as_f64().unwrap();
    v["markers"]["base"][1]["position_m"][0] = (x + 0.005).into();
    std::fs::write(&p, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
    expect_exit2(
        &dir,
        &s,
        &["mocap.mcap", "marker Robot:B", "registration residual"],
        "normal/cavities.json",
    );
}

#[test]
fn dwell_far_from_its_cavity() {
    let (dir, s) = session("bad-visiting-order");
    let p = s.join("session.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    // Swap two distant cavities in the visiting order.
    let visits = v["recordings"][0]["visits"].as_array_mut().unwrap();
    visits.swap(0, 10);
    std::fs::write(&p, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
    expect_exit2(
        &dir,
        &s,
        &["normal/joints.mcap", "dwell 1 at", "cavity \"c11\""],
        "normal/observations.json",
    );
}

#[test]
fn verification_without_end_effector_marker() {
    let (dir, s) = session("bad-no-tcp");
    let p = s.join("verify/vicon.csv");
    let text = std::fs::read_to_string(&p)
        .unwrap()
        .replacen("Robot:TCP", "Robot:Other", 1);
    std::fs::write(&p, text).unwrap();
    expect_exit2(
        &dir,
        &s,
        &["verify/mocap.mcap", "marker Robot:TCP", "missing"],
        "verify/observations.json",
    );
}

#[test]
fn misspelt_encoder_field() {
    let (dir, s) = session("bad-encoder-field");
    let p = s.join("session.json");
    let text = std::fs::read_to_string(&p)
        .unwrap()
        .replacen("\"zero_counts\"", "\"zero_count\"", 1);
    std::fs::write(&p, text).unwrap();
    expect_exit2(
        &dir,
        &s,
        &[
            "session.json",
            "field encoders.joints[0].zero_count",
            "unknown field",
        ],
        "plan.mk",
    );
}
