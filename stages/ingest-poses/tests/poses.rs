//! End-to-end tests of `dhcal-ingest-poses`: the binary on the three shipped data sets (TALOS
//! CSV, TIAGo CSV, the industrial_calibration positioner YAML) checked for counts, exact values
//! against the files and byte-identical reruns, and on every kind of bad input, which must exit
//! 2 with a message naming the file, the line (or key) and the field, and leave no output and no
//! temporary file behind.

use std::path::{Path, PathBuf};
use std::process::Output;

use dhcal_testkit::{assert_exit, run_stage, Scratch};
use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_dhcal-ingest-poses");

const TALOS_JOINTS: &str = "torso_1_joint,torso_2_joint,arm_left_1_joint,arm_left_2_joint,arm_left_3_joint,\
                            arm_left_4_joint,arm_left_5_joint,arm_left_6_joint,arm_left_7_joint";
const TIAGO_JOINTS: [&str; 8] = [
    "torso_lift_joint",
    "arm_1_joint",
    "arm_2_joint",
    "arm_3_joint",
    "arm_4_joint",
    "arm_5_joint",
    "arm_6_joint",
    "arm_7_joint",
];

fn example(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../pipelines/examples")
        .join(rel)
}

fn run(args: &[&str]) -> Output {
    run_stage(BIN, args)
}

fn ok(args: &[&str]) -> Value {
    let out = run(args);
    assert_exit(&out, 0);
    let at = args.iter().position(|a| *a == "--output").unwrap();
    serde_json::from_slice(&std::fs::read(args[at + 1]).unwrap()).unwrap()
}

/// Run `args` (whose output is `dir/out.json`) and check it fails with exit 2, its message holds
/// every one of `needles`, and `dir` holds nothing but `keep`.
fn fails(dir: &Path, args: &[&str], needles: &[&str], keep: &[&str]) -> String {
    let out = run(args);
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    for n in needles {
        assert!(err.contains(n), "expected {n:?} in: {err}");
    }
    let left: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| !keep.contains(&n.as_str()))
        .collect();
    assert!(left.is_empty(), "{args:?} left {left:?}");
    err
}

/// The `dhcal.observations/1` schema of `schemas/` (with the provenance schema it references).
fn validator() -> jsonschema::Validator {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../schemas");
    let load = |f: &str| -> Value { serde_json::from_slice(&std::fs::read(dir.join(f)).unwrap()).unwrap() };
    jsonschema::options()
        .with_resource(
            "https://dhcal.invalid/schemas/provenance.v1.schema.json",
            jsonschema::Resource::from_contents(load("provenance.v1.schema.json")),
        )
        .build(&load("observations.v1.schema.json"))
        .unwrap()
}

/// `doc` is valid against the observations schema.
fn valid(doc: &Value) {
    let v = validator();
    let errors: Vec<String> = v
        .iter_errors(doc)
        .map(|e| format!("{e} at {}", e.instance_path()))
        .collect();
    assert!(errors.is_empty(), "{errors:?}");
}

fn points(doc: &Value) -> &Vec<Value> {
    doc["points"].as_array().unwrap()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// The cells of line `line` (1-based) of a CSV file, by header name.
fn csv_row(path: &Path, line: usize) -> std::collections::HashMap<String, f64> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let row: Vec<f64> = text
        .lines()
        .nth(line - 1)
        .unwrap()
        .split(',')
        .map(|c| c.parse().unwrap())
        .collect();
    header.iter().map(|h| h.to_string()).zip(row).collect()
}

/// A dhcal.robot/1 whose movable links are named `names`, the first `prismatic` prismatic.
fn robot(dir: &Path, names: &[&str], prismatic: usize) -> PathBuf {
    let links: Vec<Value> = names
        .iter()
        .enumerate()
        .map(|(k, n)| {
            serde_json::json!({
                "name": n,
                "joint": if k < prismatic { "prismatic" } else { "revolute" },
                "d_m": 0.1, "theta_deg": 0, "a_m": 0.2, "alpha_deg": 90
            })
        })
        .collect();
    let doc = serde_json::json!({
        "schema": "dhcal.robot/1", "name": "test", "convention": "dh", "links": links
    });
    let p = dir.join("robot.json");
    std::fs::write(&p, serde_json::to_string_pretty(&doc).unwrap()).unwrap();
    p
}

#[test]
fn talos_table_gives_61_points_of_9_joints_with_the_files_values_and_the_same_bytes_twice() {
    let dir = Scratch::new("ingest-poses-talos");
    let input = example("talos/talos_left_arm_02_10_contact.csv");
    let out = dir.join("out.json");
    let args = [
        "--input",
        input.to_str().unwrap(),
        "--joints",
        TALOS_JOINTS,
        "--position",
        "x1,y1,z1",
        "--output",
        out.to_str().unwrap(),
    ];
    let doc = ok(&args);
    assert_eq!(doc["schema"], "dhcal.observations/1");
    assert_eq!(doc["frame"], "measurement");
    valid(&doc);
    let mut other = doc.clone();
    other["frame"] = "tracker".into();
    assert!(!validator().is_valid(&other), "the schema knows its frames");
    let keys: Vec<&String> = doc.as_object().unwrap().keys().collect();
    assert_eq!(keys, ["frame", "points", "provenance", "schema"]); // (serde_json sorts keys)
    let text = std::fs::read_to_string(&out).unwrap();
    let order: Vec<usize> = ["\"schema\"", "\"frame\"", "\"points\"", "\"provenance\""]
        .iter()
        .map(|k| text.find(k).unwrap())
        .collect();
    assert!(order.windows(2).all(|w| w[0] < w[1]), "key order {order:?}");
    let pts = points(&doc);
    assert_eq!(pts.len(), 61);
    assert!(pts.iter().all(|p| p["joints_rad"].as_array().unwrap().len() == 9));
    assert_eq!(pts[0]["id"], "row01");
    assert_eq!(pts[60]["id"], "row61");
    // Row 17 (line 18) exactly as the file has it.
    let row = csv_row(&input, 18);
    let p = &pts[16];
    assert_eq!(p["id"], "row17");
    let joints: Vec<f64> = TALOS_JOINTS.split(',').map(|j| row[j]).collect();
    assert_eq!(floats(&p["joints_rad"]), joints);
    assert_eq!(floats(&p["position_m"]), vec![row["x1"], row["y1"], row["z1"]]);
    assert!(p.get("sigma_m").is_none() && p.get("orientation_wxyz").is_none() && p.get("marker").is_none());
    let prov = &doc["provenance"];
    assert_eq!(prov["stage"], "dhcal-ingest-poses");
    assert_eq!(prov["parameters"]["units"], "m");
    assert_eq!(prov["inputs"]["poses"]["sha256"].as_str().unwrap().len(), 64);

    let first = std::fs::read(&out).unwrap();
    let again = run(&args);
    assert_exit(&again, 0);
    assert_eq!(
        std::fs::read(&out).unwrap(),
        first,
        "a second run writes the same bytes"
    );
    let names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 1, "no temporary file left: {names:?}");
}

#[test]
fn tiago_table_takes_its_columns_from_the_robot_prismatic_first() {
    let dir = Scratch::new("ingest-poses-tiago");
    let input = example("tiago/qualysis_base_hand_calibration.csv");
    let robot = robot(&dir, &TIAGO_JOINTS, 1);
    let out = dir.join("out.json");
    let doc = ok(&[
        "--input",
        input.to_str().unwrap(),
        "--robot",
        robot.to_str().unwrap(),
        "--position",
        "x3,y3,z3",
        "--marker",
        "marker3",
        "--sigma-m",
        "0.0005",
        "--frame",
        "base",
        "--output",
        out.to_str().unwrap(),
    ]);
    assert_eq!(doc["frame"], "base");
    valid(&doc);
    let pts = points(&doc);
    assert_eq!(pts.len(), 35);
    assert!(pts.iter().all(|p| p["joints_rad"].as_array().unwrap().len() == 8));
    let row = csv_row(&input, 2);
    let p = &pts[0];
    assert_eq!(p["id"], "row01");
    let q = floats(&p["joints_rad"]);
    assert_eq!(q[0], row["torso_lift_joint"], "the prismatic torso first, in m");
    assert!(q[0] > 0.0 && q[0] < 0.5);
    assert_eq!(q, TIAGO_JOINTS.iter().map(|j| row[*j]).collect::<Vec<_>>());
    assert_eq!(floats(&p["position_m"]), vec![row["x3"], row["y3"], row["z3"]]);
    assert_eq!(p["marker"], "marker3");
    assert_eq!(p["sigma_m"].as_f64(), Some(0.0005));
    assert!(doc["provenance"]["inputs"]["robot"].is_object());
    // Point keys in the writers' order: the contract's, then the further fields by name.
    let text = std::fs::read_to_string(&out).unwrap();
    let line = text.lines().find(|l| l.contains("\"row01\"")).unwrap();
    let at: Vec<usize> = [
        "\"id\"",
        "\"joints_rad\"",
        "\"position_m\"",
        "\"sigma_m\"",
        "\"marker\"",
    ]
    .iter()
    .map(|k| line.find(k).unwrap())
    .collect();
    assert!(at.windows(2).all(|w| w[0] < w[1]), "{line}");
}

#[test]
fn positioner_yaml_gives_205_points_of_2_joints_with_unit_orientations_in_file_order() {
    let dir = Scratch::new("ingest-poses-positioner");
    let input = example("positioner/measurements.yaml");
    let out = dir.join("out.json");
    let doc = ok(&[
        "--input",
        input.to_str().unwrap(),
        "--output",
        out.to_str().unwrap(),
    ]);
    assert_eq!(doc["frame"], "measurement");
    valid(&doc);
    let pts = points(&doc);
    assert_eq!(pts.len(), 205);
    for p in pts {
        assert_eq!(p["joints_rad"].as_array().unwrap().len(), 2);
        let q = floats(&p["orientation_wxyz"]);
        assert_eq!(q.len(), 4);
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!((n - 1.0).abs() < 1e-12, "{p}");
    }
    // The first entry exactly as the file has it.
    let p = &pts[0];
    assert_eq!(p["id"], "1593701755");
    assert_eq!(
        floats(&p["joints_rad"]),
        vec![-0.5229825973510742, 0.0002200359886046499]
    );
    assert_eq!(
        floats(&p["position_m"]),
        vec![-0.5325496958762886, -0.7712137113402057, 0.935626211340206]
    );
    assert_eq!(
        floats(&p["orientation_wxyz"]),
        vec![
            0.31366235539812415,
            -0.18054033537540953,
            -0.6483467308194604,
            -0.6698265676608786
        ]
    );
    // File order, not sorted: the ids are the keys as they come.
    let text = std::fs::read_to_string(&input).unwrap();
    let keys: Vec<&str> = text
        .lines()
        .filter(|l| l.starts_with('\''))
        .map(|l| l.trim_end_matches(':').trim_matches('\''))
        .collect();
    let ids: Vec<&str> = pts.iter().map(|p| p["id"].as_str().unwrap()).collect();
    assert_eq!(ids, keys);
    assert_eq!(doc["provenance"]["parameters"]["format"], "ical-yaml");
    let first = std::fs::read(&out).unwrap();
    assert!(run(&[
        "--input",
        input.to_str().unwrap(),
        "--output",
        out.to_str().unwrap()
    ])
    .status
    .success());
    assert_eq!(std::fs::read(&out).unwrap(), first);
}

/// A small CSV table in `dir/name`.
fn table(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

const GOOD: &str = "id,x,y,z,q1,q2\na,0.1,0.2,0.3,0.5,-0.5\nb,0.2,0.3,0.4,0.6,-0.4\n";

fn csv_args<'a>(input: &'a str, out: &'a str) -> Vec<&'a str> {
    vec![
        "--input",
        input,
        "--joints",
        "q1,q2",
        "--position",
        "x,y,z",
        "--output",
        out,
    ]
}

#[test]
fn bad_csv_tables_are_refused_naming_file_line_and_column() {
    let dir = Scratch::new("ingest-poses-bad-csv");
    let out = dir.join("out.json");
    let out = out.to_str().unwrap();
    let cases: &[(&str, &[u8], &[&str])] = &[
        (
            "missing.csv",
            b"id,x,y,q1,q2\na,1,2,3,4\n",
            &["missing.csv", "line 1", "missing column \"z\"", "id,x,y,q1,q2"],
        ),
        (
            "nan.csv",
            b"id,x,y,z,q1,q2\na,0.1,0.2,0.3,0.5,0.1\nb,0.1,NaN,0.3,0.5,0.1\n",
            &["nan.csv", "line 3, column y", "finite"],
        ),
        (
            "inf.csv",
            b"id,x,y,z,q1,q2\na,0.1,0.2,0.3,inf,0.1\n",
            &["inf.csv", "line 2, column q1", "finite"],
        ),
        (
            "text.csv",
            b"id,x,y,z,q1,q2\na,0.1,0.2,0.3,0.5,abc\n",
            &["text.csv", "line 2, column q2", "expected a number", "abc"],
        ),
        (
            "blank.csv",
            b"id,x,y,z,q1,q2\na,0.1,,0.3,0.5,0.1\n",
            &["blank.csv", "line 2, column y", "empty cell"],
        ),
        (
            "short.csv",
            b"id,x,y,z,q1,q2\na,0.1,0.2,0.3,0.5\n",
            &["short.csv", "line 2", "6 cells"],
        ),
        (
            "empty.csv",
            b"id,x,y,z,q1,q2\n",
            &["empty.csv", "line 2", "no data rows"],
        ),
        ("nothing.csv", b"", &["nothing.csv", "line 1", "header"]),
        (
            "latin1.csv",
            b"id,x,y,z,q1,q2\na,0.1,0.2,0.3,0.5,0.1\n\xe9,0.1,0.2,0.3,0.5,0.1\n",
            &["latin1.csv", "line 3", "UTF-8"],
        ),
        (
            "mm.csv",
            b"id,x,y,z,q1,q2\na,115.4,-258.1,192.3,0.5,0.1\nb,98.5,-240.2,364.4,0.6,0.1\n",
            &["mm.csv", "columns x,y,z", "likely mm", "--units mm"],
        ),
    ];
    for (name, bytes, needles) in cases {
        let input = table(&dir, name, bytes);
        fails(&dir, &csv_args(input.to_str().unwrap(), out), needles, &[name]);
        std::fs::remove_file(input).unwrap();
    }
    // A repeated id names both rows.
    let input = table(
        &dir,
        "dup.csv",
        b"id,x,y,z,q1,q2\na,0.1,0.2,0.3,0.5,0.1\nb,0.1,0.2,0.3,0.5,0.1\na,0.1,0.2,0.3,0.5,0.1\n",
    );
    let mut args = csv_args(input.to_str().unwrap(), out);
    args.extend(["--id", "id"]);
    fails(
        &dir,
        &args,
        &["dup.csv", "line 4", "\"a\"", "line 2"],
        &["dup.csv"],
    );
    std::fs::remove_file(input).unwrap();
    // A quaternion off unit norm names the row and its columns.
    let input = table(
        &dir,
        "quat.csv",
        b"x,y,z,q1,q2,qw,qx,qy,qz\n0.1,0.2,0.3,0.5,0.1,1,0,0,0\n0.1,0.2,0.3,0.5,0.1,0.9,0,0,0\n",
    );
    let mut args = csv_args(input.to_str().unwrap(), out);
    args.extend(["--orientation", "qw,qx,qy,qz"]);
    fails(
        &dir,
        &args,
        &["quat.csv", "line 3, columns qw,qx,qy,qz", "unit quaternion"],
        &["quat.csv"],
    );
    std::fs::remove_file(input).unwrap();
}

#[test]
fn a_bom_is_accepted_and_millimetres_are_converted() {
    let dir = Scratch::new("ingest-poses-bom");
    let out = dir.join("out.json");
    let mut bytes = b"\xEF\xBB\xBF".to_vec();
    bytes.extend_from_slice(b"id,x,y,z,q1,q2\na,115.4,-258.1,7,0.5,0.1\nb,98.5,-240.2,364.4,0.6,0.1\n");
    let input = table(&dir, "bom.csv", &bytes);
    let mut args = csv_args(input.to_str().unwrap(), out.to_str().unwrap());
    args.extend(["--units", "mm", "--id", "id"]);
    let doc = ok(&args);
    let p = &points(&doc)[0];
    assert_eq!(p["id"], "a");
    assert_eq!(floats(&p["position_m"]), vec![0.1154, -0.2581, 0.007]);
    // The same table read as m: refused, the message saying --units mm.
    let args = csv_args(input.to_str().unwrap(), out.to_str().unwrap());
    std::fs::remove_file(&out).unwrap();
    fails(&dir, &args, &["bom.csv", "likely mm", "--units mm"], &["bom.csv"]);
}

#[test]
fn joint_count_and_degrees_are_checked_against_the_robot() {
    let dir = Scratch::new("ingest-poses-robot");
    let out = dir.join("out.json");
    let out_s = out.to_str().unwrap();
    let robot = robot(&dir, &["q1", "q2", "q3"], 0);
    let rs = robot.to_str().unwrap();
    let input = table(&dir, "t.csv", GOOD.as_bytes());
    let keep = ["t.csv", "robot.json", "deg.csv", "m.yaml"];
    // --joints against the model: usage (exit 2), naming the model and its links.
    let mut args = csv_args(input.to_str().unwrap(), out_s);
    args.extend(["--robot", rs]);
    fails(
        &dir,
        &args,
        &["--joints", "robot.json", "3 movable links", "q1, q2, q3"],
        &keep,
    );
    // The model's link names as columns: q3 is not in the header.
    let args = [
        "--input",
        input.to_str().unwrap(),
        "--robot",
        rs,
        "--position",
        "x,y,z",
        "--output",
        out_s,
    ];
    fails(
        &dir,
        &args,
        &["t.csv", "line 1", "missing column \"q3\"", "robot.json"],
        &keep,
    );
    // A YAML entry with 2 joint values against 3 links names the key and field.
    let y = b"'k1':\n  camera_joints: []\n  pose: {x: 0.1, y: 0.2, z: 0.3, qw: 1, qx: 0, qy: 0, qz: 0}\n  target_joints: [0.1, 0.2]\n";
    let yaml = table(&dir, "m.yaml", y);
    let args = [
        "--input",
        yaml.to_str().unwrap(),
        "--robot",
        rs,
        "--output",
        out_s,
    ];
    fails(
        &dir,
        &args,
        &["m.yaml", "key \"k1\"", "target_joints", "3 movable links"],
        &keep,
    );
    // Degrees in a revolute joint.
    let deg = table(
        &dir,
        "deg.csv",
        b"x,y,z,q1,q2,q3\n0.1,0.2,0.3,0.5,0.1,0.2\n0.1,0.2,0.3,0.5,95,0.2\n",
    );
    let args = [
        "--input",
        deg.to_str().unwrap(),
        "--robot",
        rs,
        "--position",
        "x,y,z",
        "--output",
        out_s,
    ];
    fails(
        &dir,
        &args,
        &["deg.csv", "line 3, column q2", "likely degrees"],
        &keep,
    );
    // The output may not be an input.
    let before = std::fs::read(&input).unwrap();
    let args = csv_args(input.to_str().unwrap(), input.to_str().unwrap());
    fails(&dir, &args, &["never overwrites an input"], &keep);
    assert_eq!(std::fs::read(&input).unwrap(), before);
}

#[test]
fn bad_yaml_files_are_refused_naming_file_key_and_field() {
    let dir = Scratch::new("ingest-poses-bad-yaml");
    let out = dir.join("out.json");
    let out = out.to_str().unwrap();
    let entry = |key: &str, cam: &str, x: &str, qw: &str, joints: &str| {
        format!(
            "'{key}':\n  camera_joints: {cam}\n  pose:\n    qw: {qw}\n    qx: 0.0\n    qy: 0.0\n    qz: 0.0\n    x: {x}\n    y: 0.2\n    z: 0.3\n  target_joints: {joints}\n"
        )
    };
    let good = entry("1", "[]", "0.1", "1.0", "[0.1, 0.2]");
    let cases: Vec<(String, Vec<&str>)> = vec![
        (
            good.clone() + &entry("2", "[0.5]", "0.1", "1.0", "[0.1, 0.2]"),
            vec!["key \"2\", field camera_joints", "not supported"],
        ),
        (
            good.clone() + &entry("2", "[]", ".nan", "1.0", "[0.1, 0.2]"),
            vec!["key \"2\", field pose.x", "finite"],
        ),
        (
            good.clone() + &entry("2", "[]", "\"0.1\"", "1.0", "[0.1, 0.2]"),
            vec!["key \"2\", field pose.x", "a string"],
        ),
        (
            good.clone() + &entry("2", "[]", "0.1", "1.0", "[0.1]"),
            vec!["key \"2\", field target_joints", "2 joint values"],
        ),
        (
            good.clone() + &entry("2", "[]", "0.1", "0.5", "[0.1, 0.2]"),
            vec!["key \"2\", field pose.qw,qx,qy,qz", "unit quaternion"],
        ),
        (
            good.clone() + &entry("1", "[]", "0.1", "1.0", "[0.1, 0.2]"),
            vec!["key \"1\"", "already"],
        ),
        (
            good.replace("    x: 0.1\n", ""),
            vec!["key \"1\", field pose.x", "missing"],
        ),
        ("{}\n".to_string(), vec!["no poses"]),
        ("".to_string(), vec!["no poses"]),
        ("'1': [1, 2\n".to_string(), vec!["line "]),
    ];
    for (k, (text, needles)) in cases.iter().enumerate() {
        let name = format!("m{k}.yaml");
        let input = table(&dir, &name, text.as_bytes());
        let mut needles = needles.clone();
        needles.push(&name);
        fails(
            &dir,
            &["--input", input.to_str().unwrap(), "--output", out],
            &needles,
            &[&name],
        );
        std::fs::remove_file(input).unwrap();
    }
    let input = table(
        &dir,
        "bad.yaml",
        b"'1':\n  camera_joints: []\n  pose: {x: \xff}\n",
    );
    fails(
        &dir,
        &["--input", input.to_str().unwrap(), "--output", out],
        &["bad.yaml", "line 3", "UTF-8"],
        &["bad.yaml"],
    );
}

#[test]
fn usage_errors_exit_2() {
    let dir = Scratch::new("ingest-poses-usage");
    let out = dir.join("out.json");
    let out = out.to_str().unwrap();
    let input = table(&dir, "t.csv", GOOD.as_bytes());
    let i = input.to_str().unwrap();
    let keep = ["t.csv"];
    fails(
        &dir,
        &["--input", i, "--joints", "q1,q2", "--output", out],
        &["--position"],
        &keep,
    );
    fails(
        &dir,
        &[
            "--input",
            i,
            "--position",
            "x,y",
            "--joints",
            "q1,q2",
            "--output",
            out,
        ],
        &["--position", "3 column names"],
        &keep,
    );
    fails(
        &dir,
        &["--input", i, "--position", "x,y,z", "--output", out],
        &["--joints"],
        &keep,
    );
    let mut args = csv_args(i, out);
    args.push("--sigma-m=-1");
    fails(&dir, &args, &["--sigma-m"], &keep);
    let txt = table(&dir, "t.txt", GOOD.as_bytes());
    let args = csv_args(txt.to_str().unwrap(), out);
    fails(&dir, &args, &["--format"], &["t.csv", "t.txt"]);
}
