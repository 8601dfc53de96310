//! dhcal-table on a small synthetic recording (board and base markers standing still, board
//! frame = base frame = Vicon frame): a good layout registers with the board's machining sigma
//! carried into every cavity, and a layout that would give wrong or misleading numbers — a
//! negative or missing-the-point `cavity_sigma_m`, a marker name or cavity id used twice, a base
//! marker named twice in session.json or a board marker sharing a base marker's name — is
//! refused with exit 2, naming the file, the field and both entries, and nothing is written.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use dhcal_core::artefact::Provenance;
use dhcal_core::mcap_io::{self, MarkerMsg, Stream};
use dhcal_testkit::{assert_exit, Scratch};
use serde_json::{json, Value};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

const BOARD_MARKERS: [(&str, [f64; 3]); 4] = [
    ("Table:T1", [0.2, -0.3, 0.0]),
    ("Table:T2", [0.5, -0.3, 0.0]),
    ("Table:T3", [0.5, 0.1, 0.0]),
    ("Table:T4", [0.2, 0.1, 0.01]),
];
const BASE_MARKERS: [(&str, [f64; 3]); 3] = [
    ("Base:B1", [0.1, 0.1, 0.0]),
    ("Base:B2", [-0.1, 0.1, 0.0]),
    ("Base:B3", [0.0, -0.1, 0.02]),
];

fn points(list: &[(&str, [f64; 3])]) -> Vec<Value> {
    list.iter()
        .map(|(n, p)| json!({"name": n, "position_m": p}))
        .collect()
}

fn board(sigma: Value, markers: Vec<Value>, cavities: Value) -> Value {
    let mut b = json!({
        "schema": "dhcal.board/1",
        "name": "test board",
        "markers": markers,
        "cavities": cavities,
    });
    if !sigma.is_null() {
        b["cavity_sigma_m"] = sigma;
    }
    b
}

fn cavities() -> Value {
    json!([
        {"id": "c01", "position_m": [0.3, -0.2, 0.0]},
        {"id": "c02", "position_m": [0.4, 0.0, 0.0]}
    ])
}

fn session(base: Vec<Value>) -> Value {
    let enc = |j: &str| {
        json!({"joint": j, "column": format!("{j}_counts"), "counts_per_rev": 16384.0,
               "gear_ratio": 50.0, "zero_counts": 0.0, "sign": 1})
    };
    json!({
        "schema": "dhcal.session/1",
        "name": "bench",
        "robot": "robot.json",
        "board": "board.json",
        "markers": {"base": base, "end_effector": "TCP"},
        "encoders": {"joints": [enc("j1"), enc("j2"), enc("j3")]},
        "recordings": [
            {"name": "normal", "use": "calibration", "vicon": "n.csv", "encoders": "n-enc.csv",
             "visits": ["c01"]}
        ],
        "fits": [{"name": "normal", "recordings": ["normal"]}]
    })
}

/// A recording of every board and base marker standing still where the layouts put them.
fn mocap(path: &Path) {
    let all: Vec<(&str, [f64; 3])> = BOARD_MARKERS.iter().chain(&BASE_MARKERS).copied().collect();
    let names: Vec<&str> = all.iter().map(|(n, _)| *n).collect();
    let meta = BTreeMap::from([("markers".to_string(), serde_json::to_string(&names).unwrap())]);
    let mut w = mcap_io::create_file(path, Stream::Markers, &meta, &Provenance::new("test")).unwrap();
    for k in 0..20i64 {
        let msg = MarkerMsg {
            frame: k,
            sub_frame: 0,
            time_s: k as f64 * 0.01,
            positions_m: all.iter().map(|(_, p)| Some(*p)).collect(),
        };
        w.write(mcap_io::time_ns(msg.time_s), &msg).unwrap();
    }
    w.finish().unwrap().commit().unwrap();
}

/// Run dhcal-table on `board` and `session` (written under `name` in `dir`), returning its
/// output and the cavities file it was asked to write.
fn table(dir: &Path, name: &str, board: &Value, session: &Value) -> (Output, PathBuf) {
    let (b, se, m, out) = (
        dir.join(format!("{name}.board.json")),
        dir.join(format!("{name}.session.json")),
        dir.join(format!("{name}.mocap.mcap")),
        dir.join(format!("{name}.cavities.json")),
    );
    std::fs::write(&b, serde_json::to_vec_pretty(board).unwrap()).unwrap();
    std::fs::write(&se, serde_json::to_vec_pretty(session).unwrap()).unwrap();
    mocap(&m);
    let _ = std::fs::remove_file(&out);
    let o = Command::new(env!("CARGO_BIN_EXE_dhcal-table"))
        .args([
            "--board",
            s(&b),
            "--mocap",
            s(&m),
            "--session",
            s(&se),
            "--output",
            s(&out),
        ])
        .output()
        .unwrap();
    (o, out)
}

/// The run must fail with exit 2, its message holding every one of `want`, and write nothing.
fn refused(dir: &Path, name: &str, board: &Value, session: &Value, want: &[&str]) {
    let (o, out) = table(dir, name, board, session);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{name}: {err}");
    for w in want {
        assert!(err.contains(w), "{name}: {err:?} lacks {w:?}");
    }
    assert!(!err.contains("registration residual"), "{name}: {err}");
    assert!(!out.exists(), "{name}: nothing is written");
}

#[test]
fn good_layout_carries_the_machining_sigma() {
    let d = Scratch::new("table-board");
    let base = session(points(&BASE_MARKERS));
    let (o, out) = table(
        &d,
        "good",
        &board(json!(0.0002), points(&BOARD_MARKERS), cavities()),
        &base,
    );
    assert_exit(&o, 0);
    let doc: Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    for c in doc["cavities"].as_array().unwrap() {
        let sigma = c["sigma_m"].as_f64().unwrap();
        assert!((sigma - 0.0002).abs() < 1e-12, "{c}");
    }
    assert!((doc["cavities"][1]["position_m"][0].as_f64().unwrap() - 0.4).abs() < 1e-12);
    // 0 m (exact machining, the default when absent) is allowed too.
    let (o, _) = table(
        &d,
        "exact",
        &board(json!(0.0), points(&BOARD_MARKERS), cavities()),
        &base,
    );
    assert_exit(&o, 0);
    let (o, _) = table(
        &d,
        "absent",
        &board(Value::Null, points(&BOARD_MARKERS), cavities()),
        &base,
    );
    assert_exit(&o, 0);
}

#[test]
fn negative_cavity_sigma_is_refused() {
    let d = Scratch::new("table-board");
    // The audit's board: cavity_sigma_m -1 came out as sigma_m = 1 m for every cavity.
    let base = session(points(&BASE_MARKERS));
    refused(
        &d,
        "negative",
        &board(json!(-1), points(&BOARD_MARKERS), cavities()),
        &base,
        &["negative.board.json: field cavity_sigma_m:", ">= 0", "got -1"],
    );
    refused(
        &d,
        "tiny-negative",
        &board(json!(-1e-9), points(&BOARD_MARKERS), cavities()),
        &base,
        &["tiny-negative.board.json: field cavity_sigma_m:"],
    );
}

#[test]
fn duplicate_names_are_refused_naming_both_entries() {
    let d = Scratch::new("table-board");
    let base = session(points(&BASE_MARKERS));
    // The audit's board: Table:T1 twice (at two places), which used to read as a 139.694 mm
    // registration residual.
    let mut markers = points(&BOARD_MARKERS);
    markers[3]["name"] = json!("Table:T1");
    refused(
        &d,
        "dup-marker",
        &board(json!(0.0), markers, cavities()),
        &base,
        &[
            "dup-marker.board.json: field markers[3].name:",
            "\"Table:T1\" appears twice",
            "markers[0] at [0.2, -0.3, 0] m",
            "markers[3] at [0.2, 0.1, 0.01] m",
        ],
    );
    let cav = json!([
        {"id": "c01", "position_m": [0.3, -0.2, 0.0]},
        {"id": "c02", "position_m": [0.4, 0.0, 0.0]},
        {"id": "c01", "position_m": [0.35, 0.0, 0.0]}
    ]);
    refused(
        &d,
        "dup-cavity",
        &board(json!(0.0), points(&BOARD_MARKERS), cav),
        &base,
        &[
            "dup-cavity.board.json: field cavities[2].id:",
            "\"c01\" appears twice",
            "cavities[0] at [0.3, -0.2, 0] m",
            "cavities[2] at [0.35, 0, 0] m",
        ],
    );
    let good_board = board(json!(0.0), points(&BOARD_MARKERS), cavities());
    let mut twice = points(&BASE_MARKERS);
    twice.push(json!({"name": "Base:B2", "position_m": [0.0, 0.2, 0.0]}));
    refused(
        &d,
        "dup-base",
        &good_board,
        &session(twice),
        &[
            "dup-base.session.json: field markers.base[3].name:",
            "markers.base[1] at [-0.1, 0.1, 0] m",
            "markers.base[3] at [0, 0.2, 0] m",
        ],
    );
    let mut shared = points(&BOARD_MARKERS);
    shared[2]["name"] = json!("Base:B3");
    refused(
        &d,
        "shared",
        &board(json!(0.0), shared, cavities()),
        &base,
        &[
            "shared.board.json: field markers[2].name:",
            "\"Base:B3\" (markers[2]",
            "markers.base[2] of",
            "shared.session.json",
        ],
    );
}
