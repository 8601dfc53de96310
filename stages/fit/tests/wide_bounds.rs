//! Wide-bound convergence on a real robot (issue 16, item 9): TALOS's five cross-validation
//! training folds (fixtures in `tests/fixtures/talos/`, see its README) fitted by the binary with
//! DH bounds of 1 m / 180 deg, base and tool registered in the tracker frame first. Sum-norm must
//! reach a KKT point (status `converged`) within the default 1000 iterations per round on every
//! fold; least squares must either converge or say plainly, in its message, why it is not at a
//! KKT point.

use std::path::PathBuf;
use std::process::Command;

use dhcal_testkit::Scratch;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/talos")
        .join(name)
}

/// Fit fold `k` with the wide bounds; the report as JSON.
fn fit_wide(k: usize, objective: &str) -> serde_json::Value {
    let dir = Scratch::new(&format!("fit-wide-{k}-{objective}"));
    let report = dir.join("fit.json");
    let out = Command::new(env!("CARGO_BIN_EXE_dhcal-fit"))
        .arg("--robot")
        .arg(fixture("robot.json"))
        .arg("--observations")
        .arg(fixture(&format!("fold-{k}.train.observations.json")))
        .arg("--output")
        .arg(dir.join("calibrated.robot.json"))
        .arg("--report")
        .arg(&report)
        .args(["--objective", objective, "--quiet"])
        .args([
            "--bound",
            "d_m=1",
            "--bound",
            "a_m=1",
            "--bound",
            "theta_deg=180",
            "--bound",
            "alpha_deg=180",
        ])
        .output()
        .expect("dhcal-fit runs");
    let text = std::fs::read_to_string(&report).unwrap_or_else(|e| {
        panic!(
            "fold {k} {objective}: no report ({e}); stderr: {}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    let _ = std::fs::remove_dir_all(&dir);
    let doc: serde_json::Value = serde_json::from_str(&text).unwrap();
    let converged = doc["status"] == "converged";
    assert_eq!(
        out.status.success(),
        converged,
        "fold {k} {objective}: exit status vs {}",
        doc["status"]
    );
    doc
}

/// The most iterations any one identifiability round took (the limit is per round).
fn most_per_round(doc: &serde_json::Value) -> usize {
    let mut per = std::collections::BTreeMap::new();
    for it in doc["iterations"].as_array().unwrap() {
        *per.entry(it["round"].as_u64().unwrap()).or_insert(0usize) += 1;
    }
    per.into_values().max().unwrap_or(0)
}

#[test]
fn talos_sum_norm_converges_on_every_fold_with_wide_bounds() {
    for k in 1..=5 {
        let doc = fit_wide(k, "sum-norm");
        assert_eq!(doc["settings"]["max_iterations"], 1000);
        assert_eq!(doc["status"], "converged", "fold {k}: {}", doc["message"]);
        assert!(
            doc["message"].as_str().unwrap().contains("KKT point"),
            "fold {k}: {}",
            doc["message"]
        );
        let e = doc["objective_after"].as_f64().unwrap();
        assert!(
            e < doc["objective_before"].as_f64().unwrap() && e < 0.03,
            "fold {k}: E {e}"
        );
        // (Sub-solves of the valley jumps add their own iterations to a round's record.)
        assert!(
            most_per_round(&doc) > 100,
            "fold {k}: a wide-bound fit that is not a crawl"
        );
    }
}

#[test]
fn talos_least_squares_converges_or_says_why_not() {
    for k in 1..=5 {
        let doc = fit_wide(k, "least-squares");
        let message = doc["message"].as_str().unwrap();
        match doc["status"].as_str().unwrap() {
            "converged" => assert!(message.contains("KKT point"), "fold {k}: {message}"),
            "max-iterations" => {
                assert!(
                    message.contains("not at a KKT point")
                        && message.contains("still fell by")
                        && message.contains("weak direction"),
                    "fold {k}: a silent max-iterations: {message}"
                );
            }
            other => panic!("fold {k}: status {other}: {message}"),
        }
    }
}
