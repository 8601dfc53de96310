//! Helpers of the end-to-end tests: simulate a small session with `dhcal-simulate` (a variant of
//! the embedded demo scenario), run `make calibrate` on it with the already built binaries, and
//! validate every artefact of an output folder against its JSON Schema in `schemas/` — JSON
//! artefacts whole, MCAP artefacts message by message. [`browser`] loads a page in headless
//! Chromium and decodes its screenshot. The tests themselves are in `tests/`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

pub mod browser;

/// The workspace root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace")
        .to_path_buf()
}

/// The folder holding the stage binaries of the profile the tests were built with.
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test binary path");
    // target/<profile>/deps/<test> -> target/<profile>
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target dir")
        .to_path_buf();
    let probe = dir.join("dhcal-simulate");
    assert!(
        probe.exists(),
        "{} is missing: build the stage binaries first (`make build`, or `cargo test --workspace`)",
        probe.display()
    );
    dir
}

/// A fresh scratch folder for one test.
pub fn scratch(name: &str) -> PathBuf {
    let d = repo_root().join("target").join("e2e").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch dir");
    d
}

/// The demo scenario as JSON, with its nominal model path made absolute so a copy works
/// anywhere.
pub fn demo_scenario() -> Value {
    let p = repo_root().join("pipelines/demo/scenario.json");
    let mut v: Value = serde_json::from_slice(&std::fs::read(p).expect("demo scenario")).expect("json");
    v["nominal"] = Value::String(
        repo_root()
            .join("pipelines/demo/nominal.robot.json")
            .display()
            .to_string(),
    );
    v
}

/// Write `scenario` into `dir` and simulate it into `dir/session`; returns that folder.
pub fn simulate(dir: &Path, scenario: &Value) -> PathBuf {
    let sc = dir.join("scenario.json");
    std::fs::write(&sc, serde_json::to_vec_pretty(scenario).expect("json")).expect("write scenario");
    let out = dir.join("session");
    let o = Command::new(bin_dir().join("dhcal-simulate"))
        .arg("--truth")
        .arg(repo_root().join("pipelines/demo/truth.robot.json"))
        .arg("--scenario")
        .arg(&sc)
        .arg("--output-dir")
        .arg(&out)
        .output()
        .expect("run dhcal-simulate");
    assert!(
        o.status.success(),
        "dhcal-simulate failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    out
}

/// A geometric-only variant of the demo (no backlash) with shorter dwells and a small closed
/// loop (runs commanded with the nominal, the `all` and the truth model; 3 pose cycles, 2 laps
/// of the circle; the board taken away for the runs, whose registration is the base's alone),
/// for fast tests.
pub fn small_geometric() -> Value {
    let mut s = demo_scenario();
    s["effects"] = serde_json::json!({});
    s["motion"]["dwell_s"] = 1.3.into();
    s["closed_loop"]["fits"] = serde_json::json!(["all"]);
    s["closed_loop"]["pose_cycles"] = 3.into();
    s["closed_loop"]["path_cycles"] = 2.into();
    s["closed_loop"]["board_in_view"] = false.into();
    s
}

/// The closed-loop run commanded with `model` in a verification.json.
pub fn closed_run(verification: &Path, model: &str) -> Value {
    let v: Value = serde_json::from_slice(&std::fs::read(verification).expect("verification")).expect("json");
    v["closed_loop"]
        .as_array()
        .expect("closed_loop runs")
        .iter()
        .find(|r| r["model"] == model)
        .unwrap_or_else(|| panic!("no closed-loop run commanded with {model}"))
        .clone()
}

/// A closed-loop run's (mean AP, Table 6 mean path error, centre offset), mm.
pub fn closed_figures(run: &Value) -> (f64, f64, f64) {
    let c = &run["paths"][0]["circle"];
    (
        run["summary"]["mean_ap_mm"].as_f64().expect("mean AP"),
        c["mean_path_error_mm"].as_f64().expect("path error"),
        c["centre_offset_mm"].as_f64().expect("centre offset"),
    )
}

/// `make <goal> SESSION=... OUT=...` at the repository root with the built binaries.
pub fn make(goal: &str, session: &str, out: &Path) -> Output {
    make_with(&[goal], session, out)
}

/// `make <args...> SESSION=... OUT=...`: [`make`] with further flags, goals or variables.
pub fn make_with(args: &[&str], session: &str, out: &Path) -> Output {
    let mut c = Command::new("make");
    c.arg("-C")
        .arg(repo_root())
        .arg("--no-print-directory")
        .args(args)
        .arg(format!("SESSION={session}"))
        .arg(format!("OUT={}", out.display()))
        .arg(format!("BIN={}", bin_dir().display()))
        .arg("PREBUILT=1");
    // A parent make (`make test`) must not hand its jobserver or flags to this one.
    for v in ["MAKEFLAGS", "MFLAGS", "MAKELEVEL", "MAKEOVERRIDES"] {
        c.env_remove(v);
    }
    c.output().expect("run make")
}

/// Every file below `dir`, sorted.
pub fn files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("read_dir") {
            let p = e.expect("entry").path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

fn read_schema(p: &Path) -> Value {
    let bytes = std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_slice(&bytes).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The validator of `kind`, with every schema of `schemas/` registered under its `$id` so that
/// references between them (`provenance.v1.schema.json`) resolve offline.
fn validator(kind: &str) -> Option<jsonschema::Validator> {
    let dir = repo_root().join("schemas");
    let p = dir.join(format!("{kind}.v1.schema.json"));
    if !p.exists() {
        return None;
    }
    let mut opts = jsonschema::options();
    for f in files(&dir) {
        let s = read_schema(&f);
        if let Some(id) = s["$id"].as_str() {
            opts = opts.with_resource(id.to_string(), jsonschema::Resource::from_contents(s.clone()));
        }
    }
    Some(
        opts.build(&read_schema(&p))
            .unwrap_or_else(|e| panic!("{}: {e}", p.display())),
    )
}

fn check(v: &jsonschema::Validator, doc: &Value, what: &str) {
    let errs: Vec<String> = v
        .iter_errors(doc)
        .map(|e| format!("{} at {}", e, e.instance_path()))
        .take(5)
        .collect();
    assert!(errs.is_empty(), "{what} does not match its schema: {errs:#?}");
}

/// Kinds whose schema another crate owns; validated when the schema exists.
const BORROWED: [&str; 2] = ["robot", "fit"];

/// Validate every `*.json` and `*.mcap` artefact below `dir`; returns the kinds seen.
pub fn validate_artefacts(dir: &Path) -> Vec<String> {
    let mut kinds = Vec::new();
    for f in files(dir) {
        let name = f.display().to_string();
        let ext = f.extension().and_then(|e| e.to_str()).unwrap_or("");
        match ext {
            "json" => {
                let text = std::fs::read_to_string(&f).expect("read");
                assert!(
                    text.trim_start()
                        .trim_start_matches('{')
                        .trim_start()
                        .starts_with("\"schema\""),
                    "{name}: \"schema\" is not the first field"
                );
                let doc: Value = serde_json::from_str(&text).expect("json");
                let tag = doc["schema"].as_str().expect("schema tag").to_string();
                let kind = tag
                    .strip_prefix("dhcal.")
                    .and_then(|k| k.strip_suffix("/1"))
                    .expect("dhcal.<kind>/1");
                match validator(kind) {
                    Some(v) => check(&v, &doc, &name),
                    None => assert!(
                        BORROWED.contains(&kind),
                        "{name}: no schemas/{kind}.v1.schema.json"
                    ),
                }
                if !["robot", "session", "board", "scenario"].contains(&kind) {
                    let prov = &doc["provenance"];
                    assert!(
                        prov["stage"].as_str().is_some_and(|s| s.starts_with("dhcal-")),
                        "{name}: no provenance"
                    );
                    for (_, i) in prov["inputs"].as_object().expect("inputs") {
                        assert!(
                            !i["file"].as_str().unwrap_or("/").starts_with('/'),
                            "{name}: absolute path in provenance"
                        );
                    }
                }
                kinds.push(kind.to_string());
            }
            "mcap" => {
                let meta = dhcal_core::mcap_io::read_dhcal_metadata(&f).expect("dhcal metadata");
                let tag = &meta["schema"];
                let kind = tag
                    .strip_prefix("dhcal.")
                    .and_then(|k| k.strip_suffix("/1"))
                    .expect("kind");
                let prov: Value = serde_json::from_str(&meta["provenance"]).expect("provenance json");
                assert!(prov["stage"].as_str().is_some(), "{name}: no provenance");
                let v = validator(kind).unwrap_or_else(|| panic!("no schema for {kind}"));
                let bytes = std::fs::read(&f).expect("read");
                let mut n = 0;
                for m in mcap::MessageStream::new(&bytes).expect("mcap") {
                    let m = m.expect("message");
                    assert_eq!(m.channel.message_encoding, "json", "{name}");
                    let s = m.channel.schema.as_ref().expect("schema");
                    assert_eq!(s.encoding, "jsonschema", "{name}");
                    assert_eq!(&s.name, tag, "{name}");
                    let doc: Value = serde_json::from_slice(&m.data).expect("json message");
                    // Every message would be slow to validate and adds nothing: sample them.
                    if n % 97 == 0 {
                        check(&v, &doc, &format!("{name} message {n}"));
                    }
                    n += 1;
                }
                assert!(n > 0, "{name}: no messages");
                kinds.push(kind.to_string());
            }
            _ => {}
        }
    }
    kinds.sort();
    kinds.dedup();
    kinds
}

/// The solver status of every fit of an artefact folder (`fit-<name>/fit.json`), by name;
/// panics when there is none.
pub fn fit_statuses(art: &Path) -> Vec<(String, String)> {
    let mut out: Vec<(String, String)> = std::fs::read_dir(art)
        .unwrap_or_else(|e| panic!("{}: {e}", art.display()))
        .map(|e| e.expect("entry").path())
        .filter(|d| d.is_dir())
        .filter_map(|d| {
            let name = d.file_name()?.to_str()?.strip_prefix("fit-")?.to_string();
            let f = d.join("fit.json");
            let bytes = std::fs::read(&f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
            let doc: Value =
                serde_json::from_slice(&bytes).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
            Some((name, doc["status"].as_str().expect("status").to_string()))
        })
        .collect();
    assert!(!out.is_empty(), "no fit-*/fit.json in {}", art.display());
    out.sort();
    out
}

/// Every fit of `art` ended at a KKT point (`"converged"`).
#[track_caller]
pub fn assert_fits_converged(art: &Path) {
    for (name, status) in fit_statuses(art) {
        assert_eq!(status, "converged", "fit {name} in {}", art.display());
    }
}

/// The `summary` of a verification.json as (model, average mm, improvement %).
pub fn summary(verification: &Path) -> Vec<(String, f64, f64)> {
    let v: Value = serde_json::from_slice(&std::fs::read(verification).expect("verification")).expect("json");
    v["summary"]
        .as_array()
        .expect("summary")
        .iter()
        .map(|s| {
            (
                s["model"].as_str().expect("model").to_string(),
                s["average_mm"].as_f64().expect("average"),
                s["improvement_percent"].as_f64().expect("improvement"),
            )
        })
        .collect()
}

/// The summary entry of `model`.
pub fn model<'a>(s: &'a [(String, f64, f64)], model: &str) -> &'a (String, f64, f64) {
    s.iter()
        .find(|m| m.0 == model)
        .unwrap_or_else(|| panic!("no model {model} in {s:?}"))
}
