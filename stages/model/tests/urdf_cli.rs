//! `dhcal-model import-urdf` and `dhcal-model urdf --onto` end to end, as a user runs them: the
//! imported TALOS model validates against `schemas/robot.v1.schema.json`, records the URDF's
//! sha256 and is byte-identical on a re-run; a calibrated model written back onto the original
//! URDF imports again to the calibrated model's forward kinematics; bad input and a model of
//! another chain exit 2 with the element named and write nothing; `urdf` without `--onto` still
//! exports a fresh URDF.

use std::path::PathBuf;
use std::process::{Command, Output};

use dhcal_core::{artefact, Kinematics};
use dhcal_testkit::{assert_exit, workspace_root, Scratch};
use serde_json::Value;

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_dhcal-model")
}

const TALOS: &str = "pipelines/examples/talos/talos_full_v2.urdf";
const TIAGO: &str = "pipelines/examples/tiago/tiago_48_schunk.urdf";

/// A scratch directory of this test (the test kit's, removed when dropped).
struct Dir(Scratch);

impl Dir {
    fn new(name: &str) -> Self {
        Dir(Scratch::new(&format!("model-{name}")))
    }
    fn path(&self, f: &str) -> PathBuf {
        self.0.join(f)
    }
}

fn run(args: &[&str]) -> Output {
    Command::new(bin())
        .current_dir(workspace_root())
        .args(args)
        .output()
        .unwrap()
}

fn validator() -> jsonschema::Validator {
    let dir = workspace_root().join("schemas");
    let load = |f: &str| -> Value { serde_json::from_slice(&std::fs::read(dir.join(f)).unwrap()).unwrap() };
    jsonschema::options()
        .with_resource(
            "https://dhcal.invalid/schemas/provenance.v1.schema.json",
            jsonschema::Resource::from_contents(load("provenance.v1.schema.json")),
        )
        .build(&load("robot.v1.schema.json"))
        .unwrap()
}

fn import(dir: &Dir, urdf: &str, base: &str, tip: &str, point: &str, out: &str) -> Output {
    let out = dir.path(out);
    run(&[
        "import-urdf",
        "--urdf",
        urdf,
        "--base",
        base,
        "--tip",
        tip,
        "--point",
        point,
        "--output",
        out.to_str().unwrap(),
    ])
}

#[test]
fn import_validates_records_its_input_and_is_deterministic() {
    let dir = Dir::new("import");
    let out = import(
        &dir,
        TALOS,
        "base_link",
        "gripper_left_base_link",
        "0.01,-0.02,0.05",
        "a.json",
    );
    assert_exit(&out, 0);
    let bytes = std::fs::read(dir.path("a.json")).unwrap();
    let doc: Value = serde_json::from_slice(&bytes).unwrap();
    let v = validator();
    let errors: Vec<String> = v.iter_errors(&doc).map(|e| e.to_string()).collect();
    assert!(errors.is_empty(), "{errors:?}");
    let sha = artefact::sha256_hex(&std::fs::read(workspace_root().join(TALOS)).unwrap());
    assert_eq!(doc["provenance"]["inputs"]["urdf"]["sha256"], Value::from(sha));
    assert_eq!(doc["provenance"]["inputs"]["urdf"]["file"], Value::from(TALOS));
    assert_eq!(doc["links"].as_array().unwrap().len(), 9);
    assert_eq!(doc["links"][0]["name"], "torso_1_joint");
    assert!(doc["links"][0]["mass_kg"].as_f64().unwrap() > 0.0);
    assert_eq!(doc["links"][0]["com_m"].as_array().unwrap().len(), 3);
    // A field the schema types is checked by it too.
    let mut bad = doc.clone();
    bad["links"][0]["mass_kg"] = Value::from(-1.0);
    assert!(!v.is_valid(&bad));
    let again = import(
        &dir,
        TALOS,
        "base_link",
        "gripper_left_base_link",
        "0.01,-0.02,0.05",
        "b.json",
    );
    assert!(again.status.success());
    assert_eq!(
        bytes,
        std::fs::read(dir.path("b.json")).unwrap(),
        "byte-identical on a re-run"
    );
    // The model is accepted by the other subcommands.
    let fk = run(&[
        "fk",
        "--robot",
        dir.path("a.json").to_str().unwrap(),
        "--joints-deg",
        "0,0,0,10,0,-30,0,0,0",
    ]);
    assert_exit(&fk, 0);
}

#[test]
fn calibrated_model_written_onto_the_urdf_imports_to_the_same_kinematics() {
    let dir = Dir::new("onto");
    let (base, tip) = ("base_footprint", "wrist_ft_tool_link");
    assert!(import(&dir, TIAGO, base, tip, "0,0,0.05", "nominal.json")
        .status
        .success());
    // A calibration's changes: every link's d and alpha, the tool point.
    let mut doc: Value = serde_json::from_slice(&std::fs::read(dir.path("nominal.json")).unwrap()).unwrap();
    for (k, l) in doc["links"].as_array_mut().unwrap().iter_mut().enumerate() {
        let d = l["d_m"].as_f64().unwrap();
        l["d_m"] = Value::from(d + 0.001 * (k as f64 - 3.0));
        let al = l["alpha_deg"].as_f64().unwrap();
        l["alpha_deg"] = Value::from(al + 0.5);
    }
    doc["tool"]["xyz_m"][0] = Value::from(0.003);
    std::fs::write(dir.path("cal.json"), serde_json::to_vec(&doc).unwrap()).unwrap();
    let out_urdf = dir.path("cal.urdf");
    let out = run(&[
        "urdf",
        "--robot",
        dir.path("cal.json").to_str().unwrap(),
        "--onto",
        TIAGO,
        "--base",
        base,
        "--tip",
        tip,
        "--point",
        "0,0,0.05",
        "--output",
        out_urdf.to_str().unwrap(),
    ]);
    assert_exit(&out, 0);
    let text = std::fs::read_to_string(&out_urdf).unwrap();
    assert!(text.contains("<link name=\"wrist_ft_tool_link_measured_point\"/>"));
    assert!(!text.contains("dhcal_measurement_frame"), "the base did not move");
    // Re-import up to the measured point frame: the same FK as the calibrated model.
    let re = import(
        &dir,
        out_urdf.to_str().unwrap(),
        base,
        "wrist_ft_tool_link_measured_point",
        "0,0,0",
        "re.json",
    );
    assert_exit(&re, 0);
    let cal = artefact::read_robot(&dir.path("cal.json")).unwrap();
    let again = artefact::read_robot(&dir.path("re.json")).unwrap();
    let (k1, k2) = (Kinematics::new(&cal), Kinematics::new(&again));
    for i in 0..50 {
        let q: Vec<f64> = (0..8)
            .map(|j| {
                if j == 0 {
                    0.007 * i as f64
                } else {
                    0.13 * (i * j) as f64 % 2.0 - 1.0
                }
            })
            .collect();
        let e = (k1.position(&q) - k2.position(&q)).norm();
        assert!(e < 1e-9, "configuration {i}: {e} m");
    }
    // A model of another chain is refused, and nothing is written.
    let refused = dir.path("refused.urdf");
    let out = run(&[
        "urdf",
        "--robot",
        dir.path("cal.json").to_str().unwrap(),
        "--onto",
        TALOS,
        "--base",
        "base_link",
        "--tip",
        "gripper_left_base_link",
        "--output",
        refused.to_str().unwrap(),
    ]);
    assert_exit(&out, 2);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("cal.json: field links:") && err.contains("torso_lift_joint"),
        "{err}"
    );
    assert!(!refused.exists());
    // --onto needs --base and --tip.
    let out = run(&["urdf", "--robot", "x.json", "--onto", TALOS, "--output", "-"]);
    assert_exit(&out, 2);
}

#[test]
fn bad_urdf_exits_2_names_the_element_and_writes_nothing() {
    let dir = Dir::new("bad");
    let cases = [
        (
            "notxml.urdf",
            "<robot><link name='a'></robot>".to_string(),
            "line 1:",
        ),
        (
            "planar.urdf",
            r#"<robot name="r"><link name="a"/><link name="b"/>
<joint name="slide_xy" type="planar"><parent link="a"/><child link="b"/></joint></robot>"#
                .to_string(),
            "joint \"slide_xy\" (line 2:1)",
        ),
    ];
    for (name, text, needle) in cases {
        let f = dir.path(name);
        std::fs::write(&f, text).unwrap();
        let out = import(&dir, f.to_str().unwrap(), "a", "b", "0,0,0", "never.json");
        assert_eq!(out.status.code(), Some(2), "{name}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(name) && err.contains(needle), "{name}: {err}");
        assert!(!dir.path("never.json").exists(), "{name}: nothing written");
    }
    let out = import(
        &dir,
        TALOS,
        "base_link",
        "gripper_left_base_link",
        "1,2",
        "never.json",
    );
    assert_exit(&out, 2);
    assert!(String::from_utf8_lossy(&out.stderr).contains("--point"));
    let out = import(&dir, TALOS, "base_link", "no_such_link", "0,0,0", "never.json");
    assert_exit(&out, 2);
    assert!(String::from_utf8_lossy(&out.stderr).contains("link \"no_such_link\""));
    // The input is never the output.
    let out = run(&[
        "import-urdf",
        "--urdf",
        TALOS,
        "--base",
        "base_link",
        "--tip",
        "torso_2_link",
        "--output",
        TALOS,
    ]);
    assert_exit(&out, 2);
}

#[test]
fn help_documents_the_flags_with_units_and_plain_urdf_export_stays() {
    let h = String::from_utf8(run(&["import-urdf", "--help"]).stdout).unwrap();
    for flag in ["--urdf", "--base", "--tip", "--point", "--output"] {
        assert!(h.contains(flag), "{flag}: {h}");
    }
    assert!(h.contains("in m in the tip link's frame"), "{h}");
    let h = String::from_utf8(run(&["urdf", "--help"]).stdout).unwrap();
    for flag in ["--onto", "--base", "--tip", "--point"] {
        assert!(h.contains(flag), "{flag}: {h}");
    }
    let out = run(&["urdf", "--robot", "stages/core/tests/fixtures/paper.robot.json"]);
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("<link name=\"tool0\"/>"));
}
