//! End-to-end: what a stage leaves when its outputs cannot be written or it is stopped.
//! `dhcal-fit` with an `--output` it cannot create exits 1 (an output that cannot be written)
//! and leaves the old `--report` as it was (both outputs are staged before either is renamed);
//! a later run removes the temporary files a dead process left of its own output; a stage
//! stopped by SIGTERM or SIGINT while writing removes its temporary files.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use dhcal_e2e::*;

fn observations(dir: &Path) -> PathBuf {
    let mut pts = Vec::new();
    for i in 0..8 {
        let q = [0.1 * i as f64, -0.3 + 0.05 * i as f64, 0.2 - 0.04 * i as f64];
        pts.push(serde_json::json!({"id": format!("c{i:02}"), "joints_rad": q,
            "position_m": [0.35 + 0.01 * i as f64, -0.27, 0.05], "sigma_m": 0.00028}));
    }
    let doc = serde_json::json!({"schema": "dhcal.observations/1", "frame": "base", "points": pts});
    let path = dir.join("obs.json");
    std::fs::write(&path, serde_json::to_vec_pretty(&doc).unwrap()).unwrap();
    path
}

/// The `.*.tmp` files anywhere below `dir`.
fn temporaries(dir: &Path) -> Vec<PathBuf> {
    files(dir)
        .into_iter()
        .filter(|p| {
            let n = p.file_name().unwrap().to_string_lossy();
            n.starts_with('.') && n.ends_with(".tmp")
        })
        .collect()
}

#[test]
fn fit_writes_neither_output_when_one_cannot_be_written_and_clears_stale_temporaries() {
    let dir = scratch("fit-outputs");
    let obs = observations(&dir);
    let report = dir.join("fit.json");
    std::fs::write(&report, b"old report\n").unwrap();
    let fit = |output: &Path| {
        Command::new(bin_dir().join("dhcal-fit"))
            .arg("--robot")
            .arg(repo_root().join("pipelines/demo/nominal.robot.json"))
            .arg("--observations")
            .arg(&obs)
            .arg("--output")
            .arg(output)
            .arg("--report")
            .arg(&report)
            .arg("--quiet")
            .output()
            .unwrap()
    };
    let o = fit(&dir.join("no-such-folder/cal.json"));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("no-such-folder/cal.json: cannot create this output here"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(&report).unwrap(),
        b"old report\n",
        "fit.json was replaced"
    );
    assert!(temporaries(&dir).is_empty(), "{:?}", temporaries(&dir));

    // A dead process's temporary files of these outputs go; a live one's (pid 1) stay.
    let stale = [
        dir.join(".fit.json.4194400.tmp"),
        dir.join(".cal.json.4194401.tmp"),
    ];
    let live = dir.join(".cal.json.1.tmp");
    for p in stale.iter().chain([&live]) {
        std::fs::write(p, b"partial").unwrap();
    }
    let o = fit(&dir.join("cal.json"));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_ne!(std::fs::read(&report).unwrap(), b"old report\n");
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    assert_eq!(doc["status"], "converged", "{}", doc["message"]);
    assert_eq!(temporaries(&dir), [live]);
}

/// Start `dhcal-simulate` on a long demo session, wait for its first temporary file, send
/// `signal`, and check the process ends by it and leaves no temporary file.
fn stopped_while_writing(signal: &str) {
    let dir = scratch(&format!("stopped-{signal}"));
    let mut sc = demo_scenario();
    sc["motion"]["dwell_s"] = 40.0.into();
    let scenario = dir.join("scenario.json");
    std::fs::write(&scenario, serde_json::to_vec_pretty(&sc).unwrap()).unwrap();
    let out = dir.join("session");
    let mut child = Command::new(bin_dir().join("dhcal-simulate"))
        .arg("--truth")
        .arg(repo_root().join("pipelines/demo/truth.robot.json"))
        .arg("--scenario")
        .arg(&scenario)
        .arg("--output-dir")
        .arg(&out)
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !out.exists() || temporaries(&out).is_empty() {
        assert!(
            child.try_wait().unwrap().is_none(),
            "dhcal-simulate ended before a temporary file was seen"
        );
        assert!(start.elapsed() < Duration::from_secs(60), "no temporary file");
        std::thread::sleep(Duration::from_millis(2));
    }
    let seen = temporaries(&out);
    let st = Command::new("kill")
        .arg(format!("-{signal}"))
        .arg(child.id().to_string())
        .status()
        .unwrap();
    assert!(st.success());
    let status = child.wait().unwrap();
    assert!(!status.success(), "dhcal-simulate finished before the signal");
    assert!(
        temporaries(&out).is_empty(),
        "{signal} left {:?} (seen {seen:?})",
        temporaries(&out)
    );
}

#[test]
fn a_stage_stopped_by_sigterm_removes_its_temporary_files() {
    stopped_while_writing("TERM");
}

#[test]
fn a_stage_stopped_by_sigint_removes_its_temporary_files() {
    stopped_while_writing("INT");
}
