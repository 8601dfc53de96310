//! The architecture, enforced (as rust-analyzer's tidy tests do): rules that the layout of the
//! workspace promises and that a change could quietly break. Each reads the source tree, not
//! the build, and names the file and line that breaks a rule.
//! - Core's maths modules do no I/O and know no artefact format: outside their `#[cfg(test)]`
//!   modules they never name `serde_json`, `std::fs` or `mcap`.
//! - Only `dhcal-fit` links clarabel (the one convex solver, behind the fit's own glue).
//! - No stage depends on another stage: every stage links `dhcal-core` (and tests the test kit);
//!   what several stages do together is tested here, in the end-to-end crate.
//! - Every Rust file opens with a `//!` paragraph saying what it is for.

use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Every `.rs` file under `dir`, sorted.
fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).unwrap_or_else(|e| panic!("{}: {e}", d.display())) {
            let p = e.expect("a directory entry").path();
            if p.is_dir() {
                if !p.ends_with("target")
                    && !p
                        .file_name()
                        .is_some_and(|n| n.to_string_lossy().starts_with('.'))
                {
                    todo.push(p);
                }
            } else if p.extension().is_some_and(|x| x == "rs") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// The lines of `text` outside its `#[cfg(test)]` module (everything from that attribute on,
/// as dhcal writes its unit tests last), with their line numbers.
fn non_test_lines(text: &str) -> Vec<(usize, &str)> {
    text.lines()
        .enumerate()
        .take_while(|(_, l)| l.trim() != "#[cfg(test)]")
        .filter(|(_, l)| !l.trim_start().starts_with("//"))
        .map(|(i, l)| (i + 1, l))
        .collect()
}

/// The maths modules of dhcal-core: geometry, parameters, FK/Jacobian, identifiability, IK,
/// trajectories, ISO 9283, registration, statistics, the joint model and the parallel helpers.
const MATHS: [&str; 10] = [
    "kinematics.rs",
    "params.rs",
    "identifiability.rs",
    "ik.rs",
    "trajectory.rs",
    "iso9283.rs",
    "registration.rs",
    "stats.rs",
    "joint_errors.rs",
    "par.rs",
];

#[test]
fn core_maths_does_no_io_and_knows_no_format() {
    let mut broken = Vec::new();
    for m in MATHS {
        let p = root().join("stages/core/src").join(m);
        let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        for (n, line) in non_test_lines(&text) {
            for word in ["serde_json", "std::fs", "mcap"] {
                if line.contains(word) {
                    broken.push(format!("stages/core/src/{m}:{n} names {word}: {}", line.trim()));
                }
            }
        }
    }
    assert!(
        broken.is_empty(),
        "maths modules doing I/O:\n{}",
        broken.join("\n")
    );
}

/// `(section, dependency)` of a Cargo.toml, for the dependency sections.
fn dependencies(toml: &str) -> Vec<(String, String)> {
    let mut section = String::new();
    let mut out = Vec::new();
    for line in toml.lines() {
        let line = line.trim();
        if line.starts_with('[') {
            section = line.trim_matches(['[', ']']).to_string();
        } else if section.ends_with("dependencies") && !line.starts_with('#') {
            if let Some((name, _)) = line.split_once('=') {
                let name = name.trim().trim_end_matches(".workspace").to_string();
                if !name.is_empty() {
                    out.push((section.clone(), name));
                }
            }
        }
    }
    out
}

fn stage_manifests() -> Vec<(String, String)> {
    let mut out: Vec<(String, String)> = std::fs::read_dir(root().join("stages"))
        .expect("stages/")
        .map(|e| e.expect("an entry").path().join("Cargo.toml"))
        .filter(|p| p.exists())
        .map(|p| {
            let text = std::fs::read_to_string(&p).expect("a manifest");
            let name = p
                .parent()
                .unwrap()
                .file_name()
                .unwrap()
                .to_string_lossy()
                .to_string();
            (name, text)
        })
        .collect();
    out.sort();
    out
}

#[test]
fn only_the_fit_links_clarabel() {
    let users: Vec<String> = stage_manifests()
        .into_iter()
        .filter(|(_, t)| dependencies(t).iter().any(|(_, d)| d == "clarabel"))
        .map(|(n, _)| n)
        .collect();
    assert_eq!(users, ["fit"], "crates linking clarabel");
}

#[test]
fn no_stage_depends_on_another() {
    let mut broken = Vec::new();
    for (stage, text) in stage_manifests() {
        for (section, dep) in dependencies(&text) {
            let allowed = match stage.as_str() {
                "core" => dep == "dhcal-testkit" && section == "dev-dependencies",
                "testkit" => dep == "dhcal-core",
                _ => dep == "dhcal-core" || (dep == "dhcal-testkit" && section == "dev-dependencies"),
            };
            if dep.starts_with("dhcal-") && !allowed {
                broken.push(format!("stages/{stage}/Cargo.toml [{section}] {dep}"));
            }
        }
    }
    assert!(
        broken.is_empty(),
        "stages depending on other stages (test what they do together in tests/):\n{}",
        broken.join("\n")
    );
}

#[test]
fn every_rust_file_says_what_it_is_for() {
    let mut files = rust_files(&root().join("stages"));
    files.extend(rust_files(&root().join("tests")));
    files.extend(
        rust_files(&root().join("fuzz"))
            .into_iter()
            .filter(|p| !p.starts_with(root().join("fuzz/target"))),
    );
    let missing: Vec<String> = files
        .iter()
        .filter(|p| {
            let text = std::fs::read_to_string(p).unwrap_or_default();
            !text.lines().next().is_some_and(|l| l.starts_with("//!"))
        })
        .map(|p| p.strip_prefix(root()).unwrap_or(p).display().to_string())
        .collect();
    assert!(
        missing.is_empty(),
        "files without a //! opening paragraph:\n{}",
        missing.join("\n")
    );
}

#[test]
fn the_rules_see_what_they_check() {
    // A check that cannot fail is no check: each reader finds what it is meant to find.
    assert!(
        dependencies("[dependencies]\nclarabel.workspace = true\n[dev-dependencies]\nx = \"1\"\n")
            .contains(&("dependencies".into(), "clarabel".into()))
    );
    assert_eq!(
        non_test_lines("a\n// serde_json\nb\n#[cfg(test)]\nserde_json").len(),
        2
    );
    assert!(stage_manifests().len() >= 10);
    assert!(rust_files(&root().join("stages/core/src")).len() >= 20);
}
