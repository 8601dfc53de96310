//! Readers of measured-pose tables: one static pose per row or entry, its joint readings and the
//! measured position (and, when the table has one, orientation) of a marker or target in the
//! measuring instrument's frame. Two layouts: a CSV table with a header row ([`read_csv`], the
//! layout of FIGAROH's tables: one column per joint and per coordinate, any other columns
//! ignored), and the `measurements.yaml` of ROS-Industrial's industrial_calibration
//! ([`read_ical_yaml`]: a mapping from an id to `camera_joints`, `pose` and `target_joints`).
//!
//! Both take the whole file's bytes (tables of static poses are small) and return a
//! [`PoseTable`] in file order, or an [`Error::Input`] naming the file, the line (CSV, 1-based,
//! the header is line 1) or the key and field (YAML), and what was expected. They accept a UTF-8
//! byte-order mark and refuse: bytes that are not UTF-8 (with the line), a missing column (named,
//! with the header), a cell or field that is not a finite number, a row with another number of
//! cells than the header, an empty table, a repeated id (naming both rows), a quaternion whose
//! norm is off 1 by more than [`QUATERNION_TOLERANCE`] (the others are normalised), and, in the
//! YAML, a non-empty `camera_joints` (a sensor moved by joints of its own is not supported).
//! Values are returned as read: units, plausibility and the joint count against a model are the
//! caller's. No input makes a reader panic.

use crate::error::{Error, Result};

/// How far from 1 a quaternion's norm may be before it is refused rather than normalised.
pub const QUATERNION_TOLERANCE: f64 = 1e-3;

/// One static pose as the table gives it.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseRow {
    /// The pose's id: the id column's cell, the YAML key, or `row<N>` (N the 1-based data-row
    /// number, zero-padded to the width of the row count so that ids sort).
    pub id: String,
    /// The joint values, in the order of [`PoseTable::joint_fields`], as read.
    pub joints: Vec<f64>,
    /// The measured position, as read (the file's unit).
    pub position: [f64; 3],
    /// The measured orientation as a unit quaternion `[w, x, y, z]` (normalised).
    pub orientation_wxyz: Option<[f64; 4]>,
    /// Where the pose is in the file: `line 5` or `key "1593701755"`.
    pub location: String,
}

/// A pose table in file order.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseTable {
    pub rows: Vec<PoseRow>,
    /// The name of each joint value's column (CSV) or field (YAML: `target_joints[0]`, ...).
    pub joint_fields: Vec<String>,
    /// The position's columns or fields.
    pub position_fields: [String; 3],
    /// The orientation's columns or fields, when the table has one.
    pub orientation_fields: Option<[String; 4]>,
    /// `column` (CSV) or `field` (YAML): how a location names a field.
    pub field_word: &'static str,
}

impl PoseTable {
    /// The location of field `field` of `row`, for messages: `line 5, column x1` or
    /// `key "1593701755", field pose.x`.
    pub fn at(&self, row: &PoseRow, field: &str) -> String {
        format!("{}, {} {field}", row.location, self.field_word)
    }
}

/// The columns [`read_csv`] takes.
#[derive(Debug, Clone)]
pub struct CsvColumns<'a> {
    /// The joint columns, in link order.
    pub joints: &'a [String],
    /// Where the joint names came from, for messages (`--joints`, `the movable links of robot.json`).
    pub joints_from: &'a str,
    /// The position columns x, y, z.
    pub position: &'a [String; 3],
    /// The orientation columns w, x, y, z.
    pub orientation: Option<&'a [String; 4]>,
    /// The id column; `None`: ids are `row<N>`.
    pub id: Option<&'a str>,
}

/// The bytes as text without a leading byte-order mark, or the error naming the line of the
/// first byte that is not UTF-8.
fn text<'b>(file: &str, bytes: &'b [u8]) -> Result<&'b str> {
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    std::str::from_utf8(bytes).map_err(|e| {
        let at = e.valid_up_to();
        let line = 1 + bytes[..at].iter().filter(|&&b| b == b'\n').count();
        Error::input(
            file,
            format!("line {line}"),
            format!("byte {} is not UTF-8: expected a UTF-8 text table", at + 1),
        )
    })
}

/// A finite number from a cell or field's text, or what to say about it.
fn number(cell: &str) -> std::result::Result<f64, String> {
    if cell.is_empty() {
        return Err("expected a finite number, got an empty cell".to_string());
    }
    match cell.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(format!("expected a finite number, got {cell:?}")),
        Err(_) => Err(format!("expected a number, got {cell:?}")),
    }
}

/// `q` normalised (as read when its norm is 1 within rounding), or the message refusing it: a quaternion whose norm is off 1 by more than
/// [`QUATERNION_TOLERANCE`] is not a rotation read with rounding, but some other quantity.
pub fn unit_quaternion(q: [f64; 4]) -> std::result::Result<[f64; 4], String> {
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if norm.is_nan() || (norm - 1.0).abs() > QUATERNION_TOLERANCE {
        return Err(format!(
            "quaternion [{}, {}, {}, {}] has norm {norm}: expected a unit quaternion [w, x, y, z] \
             (norm within {QUATERNION_TOLERANCE} of 1)",
            q[0], q[1], q[2], q[3]
        ));
    }
    // (A quaternion unit to the last bits is kept as read, so that its values are the file's.)
    if (norm - 1.0).abs() <= 4.0 * f64::EPSILON {
        return Ok(q);
    }
    Ok(q.map(|v| v / norm))
}

/// `row<N>` ids for `n` rows, N zero-padded to the width of `n`.
fn row_id(k: usize, n: usize) -> String {
    let width = n.to_string().len();
    format!("row{k:0width$}")
}

/// The error for row `again` repeating the id of row `first`, if any.
fn check_ids(file: &str, rows: &[PoseRow], what: &str) -> Result<()> {
    if let Some((i, j)) = crate::names::first_repeat(rows.iter().map(|r| r.id.as_str())) {
        return Err(Error::input(
            file,
            rows[j].location.clone(),
            format!(
                "{what} {:?} is already that of {}: expected every id once (every later artefact \
                 names a point by its id)",
                rows[j].id, rows[i].location
            ),
        ));
    }
    Ok(())
}

/// Read a CSV pose table: a header row naming the columns, then one static pose per row; the
/// columns of `cols` are read, any others ignored. Cells may be quoted and are trimmed.
pub fn read_csv(file: &str, bytes: &[u8], cols: &CsvColumns) -> Result<PoseTable> {
    let text = text(file, bytes)?;
    let mut rd = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    // The line of a record, from its byte offset: (the csv crate's own line count goes astray
    // after a skipped blank line and with CRLF line ends). A record's offset may point at the
    // blank lines skipped before it.
    let bytes = text.as_bytes();
    let line_at = |pos: Option<&csv::Position>| -> usize {
        let Some(p) = pos else { return 1 };
        let mut b = (p.byte() as usize).min(bytes.len());
        while b < bytes.len() && (bytes[b] == b'\n' || bytes[b] == b'\r') {
            b += 1;
        }
        1 + bytes[..b].iter().filter(|&&c| c == b'\n').count()
    };
    let csv_err = |e: csv::Error| {
        let line = line_at(e.position());
        Error::input(file, format!("line {line}"), format!("not a CSV table: {e}"))
    };
    let mut records = rd.records();
    let header = match records.next() {
        None => {
            return Err(Error::input(
                file,
                "line 1",
                "empty file: expected a header row naming the columns",
            ))
        }
        Some(r) => r.map_err(csv_err)?,
    };
    let header: Vec<&str> = header.iter().collect();
    let header_line = "line 1 (header)";
    let find = |name: &str, what: String| -> Result<usize> {
        let mut at = header
            .iter()
            .enumerate()
            .filter(|(_, h)| **h == name)
            .map(|(c, _)| c);
        match (at.next(), at.next()) {
            (Some(c), None) => Ok(c),
            (Some(c), Some(d)) => Err(Error::input(
                file,
                header_line,
                format!(
                    "column {name:?} ({what}) appears twice (columns {} and {}): expected it once",
                    c + 1,
                    d + 1
                ),
            )),
            (None, _) => Err(Error::input(
                file,
                header_line,
                format!(
                    "missing column {name:?} ({what}); the header has {}",
                    header.join(",")
                ),
            )),
        }
    };
    if cols.joints.is_empty() {
        return Err(Error::usage(format!("no joint columns ({})", cols.joints_from)));
    }
    let joint_cols: Vec<usize> = cols
        .joints
        .iter()
        .enumerate()
        .map(|(k, n)| find(n, format!("joint {}, from {}", k + 1, cols.joints_from)))
        .collect::<Result<_>>()?;
    let pos_cols: Vec<usize> = cols
        .position
        .iter()
        .zip(["x", "y", "z"])
        .map(|(n, a)| find(n, format!("position {a}, from --position")))
        .collect::<Result<_>>()?;
    let ori_cols: Option<Vec<usize>> = cols
        .orientation
        .map(|o| {
            o.iter()
                .zip(["w", "x", "y", "z"])
                .map(|(n, a)| find(n, format!("orientation q{a}, from --orientation")))
                .collect::<Result<_>>()
        })
        .transpose()?;
    let id_col = cols
        .id
        .map(|n| find(n, "id, from --id".to_string()))
        .transpose()?;
    let width = header.len();

    let mut rows = Vec::new();
    for rec in records {
        let rec = rec.map_err(csv_err)?;
        let line = line_at(rec.position());
        let location = format!("line {line}");
        // A line of white space only is no pose (as a blank line, which the csv crate skips).
        if rec.len() == 1 && rec[0].is_empty() && width > 1 {
            continue;
        }
        if rec.len() != width {
            return Err(Error::input(
                file,
                location,
                format!(
                    "expected {width} cells like the header (line 1), got {}",
                    rec.len()
                ),
            ));
        }
        let cell = |c: usize| -> Result<f64> {
            number(&rec[c]).map_err(|m| Error::input(file, format!("line {line}, column {}", header[c]), m))
        };
        let joints = joint_cols.iter().map(|&c| cell(c)).collect::<Result<Vec<_>>>()?;
        let position = [cell(pos_cols[0])?, cell(pos_cols[1])?, cell(pos_cols[2])?];
        let orientation_wxyz = match &ori_cols {
            None => None,
            Some(o) => {
                let q = [cell(o[0])?, cell(o[1])?, cell(o[2])?, cell(o[3])?];
                let names: Vec<&str> = o.iter().map(|&c| header[c]).collect();
                Some(unit_quaternion(q).map_err(|m| {
                    Error::input(file, format!("line {line}, columns {}", names.join(",")), m)
                })?)
            }
        };
        let id = match id_col {
            None => String::new(),
            Some(c) if rec[c].is_empty() => {
                return Err(Error::input(
                    file,
                    format!("line {line}, column {}", header[c]),
                    "empty id: expected a non-empty id in every row",
                ))
            }
            Some(c) => rec[c].to_string(),
        };
        rows.push(PoseRow {
            id,
            joints,
            position,
            orientation_wxyz,
            location,
        });
    }
    if rows.is_empty() {
        return Err(Error::input(
            file,
            "line 2",
            "no data rows after the header: expected one row per static pose",
        ));
    }
    if id_col.is_none() {
        let n = rows.len();
        for (k, r) in rows.iter_mut().enumerate() {
            r.id = row_id(k + 1, n);
        }
    }
    check_ids(file, &rows, "id")?;
    let name = |c: usize| header[c].to_string();
    Ok(PoseTable {
        rows,
        joint_fields: joint_cols.iter().map(|&c| name(c)).collect(),
        position_fields: [name(pos_cols[0]), name(pos_cols[1]), name(pos_cols[2])],
        orientation_fields: ori_cols.map(|o| [name(o[0]), name(o[1]), name(o[2]), name(o[3])]),
        field_word: "column",
    })
}

/// The top-level mapping of a YAML document, its entries in file order, repeats kept (a plain
/// mapping would refuse or merge them before they could be named).
struct Entries(Vec<(serde_yaml_ng::Value, serde_yaml_ng::Value)>);

impl<'de> serde::Deserialize<'de> for Entries {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Entries;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a mapping from a pose id to {camera_joints, pose, target_joints}")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                mut map: A,
            ) -> std::result::Result<Entries, A::Error> {
                let mut out = Vec::new();
                while let Some(entry) = map.next_entry()? {
                    out.push(entry);
                }
                Ok(Entries(out))
            }
            fn visit_unit<E: serde::de::Error>(self) -> std::result::Result<Entries, E> {
                Ok(Entries(Vec::new()))
            }
        }
        d.deserialize_any(V)
    }
}

/// The fields of a pose in [`read_ical_yaml`], in the order of a quaternion `[w, x, y, z]`.
const ICAL_QUATERNION: [&str; 4] = ["qw", "qx", "qy", "qz"];

/// A YAML value's kind, for messages.
fn kind(v: &serde_yaml_ng::Value) -> &'static str {
    use serde_yaml_ng::Value as Y;
    match v {
        Y::Null => "null",
        Y::Bool(_) => "a boolean",
        Y::Number(_) => "a number",
        Y::String(_) => "a string",
        Y::Sequence(_) => "a sequence",
        Y::Mapping(_) => "a mapping",
        Y::Tagged(_) => "a tagged value",
    }
}

/// Read an industrial_calibration `measurements.yaml`: a mapping from a pose id to
/// `{camera_joints: [], pose: {x, y, z, qw, qx, qy, qz}, target_joints: [...]}` (m, unit
/// quaternion of the target in the sensor frame, joint readings). Ids are the keys, the joints
/// `target_joints`, the position `pose.x/y/z`, the orientation `pose.qw/qx/qy/qz`; entries in file
/// order. A non-empty `camera_joints` (a sensor moved by joints of its own) is refused; other
/// fields are ignored.
pub fn read_ical_yaml(file: &str, bytes: &[u8]) -> Result<PoseTable> {
    use serde_yaml_ng::Value as Y;
    let text = text(file, bytes)?;
    let doc: Entries = if text.trim().is_empty() {
        Entries(Vec::new())
    } else {
        serde_yaml_ng::from_str(text).map_err(|e| {
            let at = match e.location() {
                Some(l) => format!("line {} column {}", l.line(), l.column()),
                None => "document".to_string(),
            };
            let msg = e.to_string();
            let msg = msg.split(" at line ").next().unwrap_or(&msg).to_string();
            Error::input(
                file,
                at,
                format!("not an industrial_calibration measurements file: {msg}"),
            )
        })?
    };
    if doc.0.is_empty() {
        return Err(Error::input(
            file,
            "document",
            "no poses: expected a mapping from a pose id to {camera_joints, pose, target_joints}",
        ));
    }
    let mut rows: Vec<PoseRow> = Vec::with_capacity(doc.0.len());
    let mut dof = None;
    for (k, (key, value)) in doc.0.iter().enumerate() {
        let id = match key {
            Y::String(s) if !s.is_empty() => s.clone(),
            Y::Number(n) => n.to_string(),
            other => {
                return Err(Error::input(
                    file,
                    format!("entry {}", k + 1),
                    format!(
                        "expected a pose id (a non-empty string) as the key, got {}",
                        kind(other)
                    ),
                ))
            }
        };
        let location = format!("key {id:?}");
        let err = |field: &str, m: String| Error::input(file, format!("{location}, field {field}"), m);
        let Y::Mapping(m) = value else {
            return Err(Error::input(
                file,
                location.clone(),
                format!(
                    "expected a mapping {{camera_joints, pose, target_joints}}, got {}",
                    kind(value)
                ),
            ));
        };
        let num = |v: &Y, field: &str| -> Result<f64> {
            match v {
                Y::Number(n) => match n.as_f64() {
                    Some(f) if f.is_finite() => Ok(f),
                    _ => Err(err(field, format!("expected a finite number, got {n}"))),
                },
                other => Err(err(field, format!("expected a number, got {}", kind(other)))),
            }
        };
        match m.get("camera_joints") {
            None | Some(Y::Null) => {}
            Some(Y::Sequence(s)) if s.is_empty() => {}
            Some(Y::Sequence(s)) => {
                return Err(err(
                    "camera_joints",
                    format!(
                        "{} camera joints: a sensor moved by joints of its own is not supported \
                         (expected [], a static sensor)",
                        s.len()
                    ),
                ))
            }
            Some(other) => return Err(err("camera_joints", format!("expected [], got {}", kind(other)))),
        }
        let joints = match m.get("target_joints") {
            Some(Y::Sequence(s)) if !s.is_empty() => s
                .iter()
                .enumerate()
                .map(|(i, v)| num(v, &format!("target_joints[{i}]")))
                .collect::<Result<Vec<_>>>()?,
            Some(other) => {
                return Err(err(
                    "target_joints",
                    format!(
                        "expected a non-empty sequence of joint values, got {}",
                        kind(other)
                    ),
                ))
            }
            None => {
                return Err(err(
                    "target_joints",
                    "missing: expected the joint values".to_string(),
                ))
            }
        };
        match dof {
            None => dof = Some((joints.len(), k)),
            Some((n, first)) if n != joints.len() => {
                return Err(err(
                    "target_joints",
                    format!(
                        "expected {n} joint values like {}, got {}",
                        rows[first].location,
                        joints.len()
                    ),
                ))
            }
            Some(_) => {}
        }
        let pose = match m.get("pose") {
            Some(Y::Mapping(p)) => p,
            Some(other) => {
                return Err(err(
                    "pose",
                    format!(
                        "expected a mapping {{x, y, z, qw, qx, qy, qz}}, got {}",
                        kind(other)
                    ),
                ))
            }
            None => {
                return Err(err(
                    "pose",
                    "missing: expected {x, y, z, qw, qx, qy, qz}".to_string(),
                ))
            }
        };
        let field = |name: &str| -> Result<f64> {
            let path = format!("pose.{name}");
            match pose.get(name) {
                Some(v) => num(v, &path),
                None => Err(err(&path, "missing: expected a number".to_string())),
            }
        };
        let position = [field("x")?, field("y")?, field("z")?];
        let q = [field("qw")?, field("qx")?, field("qy")?, field("qz")?];
        let q = unit_quaternion(q).map_err(|msg| err("pose.qw,qx,qy,qz", msg))?;
        rows.push(PoseRow {
            id,
            joints,
            position,
            orientation_wxyz: Some(q),
            location,
        });
    }
    check_ids(file, &rows, "id")?;
    let dof = rows[0].joints.len();
    Ok(PoseTable {
        rows,
        joint_fields: (0..dof).map(|i| format!("target_joints[{i}]")).collect(),
        position_fields: ["pose.x", "pose.y", "pose.z"].map(String::from),
        orientation_fields: Some(ICAL_QUATERNION.map(|q| format!("pose.{q}"))),
        field_word: "field",
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cols() -> (Vec<String>, [String; 3]) {
        (
            vec!["q1".to_string(), "q2".to_string()],
            ["x".to_string(), "y".to_string(), "z".to_string()],
        )
    }

    fn csv(text: &[u8]) -> Result<PoseTable> {
        let (j, p) = cols();
        read_csv(
            "t.csv",
            text,
            &CsvColumns {
                joints: &j,
                joints_from: "--joints",
                position: &p,
                orientation: None,
                id: None,
            },
        )
    }

    #[test]
    fn a_csv_table_is_read_in_order_with_padded_row_ids() {
        let mut text = String::from("\u{feff}x,y,z,t,q1,q2\n");
        for k in 0..10 {
            text.push_str(&format!("{k},0.5,\"1e-3\",9,0.1,-{k}\n"));
        }
        let t = csv(text.as_bytes()).unwrap();
        assert_eq!(t.rows.len(), 10);
        assert_eq!(t.rows[0].id, "row01");
        assert_eq!(t.rows[9].id, "row10");
        assert_eq!(t.rows[3].position, [3.0, 0.5, 1e-3]);
        assert_eq!(t.rows[3].joints, vec![0.1, -3.0]);
        assert_eq!(t.rows[3].location, "line 5");
    }

    #[test]
    fn csv_errors_name_the_line_and_column() {
        let e = csv(b"x,y,z,q1\n1,2,3,4\n").unwrap_err().to_string();
        assert!(
            e.contains("line 1") && e.contains("missing column \"q2\"") && e.contains("x,y,z,q1"),
            "{e}"
        );
        let e = csv(b"x,y,z,q1,q2\n1,2,3,4,5\n1,2,NaN,4,5\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 3, column z") && e.contains("finite"), "{e}");
        let e = csv(b"x,y,z,q1,q2\n1,2,3,4,5\n1,2,3,4\n").unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("5 cells"), "{e}");
        let e = csv(b"x,y,z,q1,q2\n").unwrap_err().to_string();
        assert!(e.contains("no data rows"), "{e}");
        let e = csv(b"x,y,z,q1,q2\n1,2,3,4,\xff\n").unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("UTF-8"), "{e}");
        let e = csv(b"").unwrap_err().to_string();
        assert!(e.contains("header"), "{e}");
    }

    #[test]
    fn csv_line_numbers_count_blank_lines_and_crlf() {
        for text in [
            &b"x,y,z,q1,q2\n1,2,3,4,5\n\n  \n1,2,3,4,x\n"[..],
            b"x,y,z,q1,q2\r\n1,2,3,4,5\r\n\r\n  \r\n1,2,3,4,x\r\n",
            b"n,x,y,z,q1,q2\n0,1,2,3,4,5\n\"a\nb\",1,2,3,4,5\n0,1,2,3,4,x\n",
        ] {
            let e = csv(text).unwrap_err().to_string();
            assert!(e.contains("line 5, column q2"), "{e}");
        }
        let t = csv(b"x,y,z,q1,q2\r\n\r\n1,2,3,4,5\r\n  \r\n1,2,3,4,6").unwrap();
        assert_eq!(t.rows.len(), 2);
        assert_eq!(t.rows[1].location, "line 5");
    }

    #[test]
    fn quaternions_are_normalised_or_refused() {
        let q = unit_quaternion([1.0005, 0.0, 0.0, 0.0]).unwrap();
        assert_eq!(q, [1.0, 0.0, 0.0, 0.0]);
        let r = [
            0.31366235539812415,
            -0.18054033537540953,
            -0.6483467308194604,
            -0.6698265676608786,
        ];
        assert_eq!(unit_quaternion(r).unwrap(), r);
        assert!(unit_quaternion([1.01, 0.0, 0.0, 0.0]).is_err());
        assert!(unit_quaternion([f64::NAN, 0.0, 0.0, 0.0]).is_err());
    }

    #[test]
    fn an_ical_file_is_read_in_file_order() {
        let y = b"'b':\n  camera_joints: []\n  pose: {x: 1, y: 2, z: 3, qw: 1, qx: 0, qy: 0, qz: 0}\n  target_joints: [0.5, -1]\n'a':\n  camera_joints: []\n  pose: {x: 1, y: 2, z: 3, qw: 0, qx: 0, qy: 0, qz: 1}\n  target_joints: [0.25, 2]\n";
        let t = read_ical_yaml("m.yaml", y).unwrap();
        assert_eq!(t.rows.len(), 2);
        assert_eq!(t.rows[0].id, "b");
        assert_eq!(t.rows[1].joints, vec![0.25, 2.0]);
        assert_eq!(t.rows[1].orientation_wxyz, Some([0.0, 0.0, 0.0, 1.0]));
    }

    #[test]
    fn ical_errors_name_the_key_and_field() {
        let e = read_ical_yaml("m.yaml", b"'a':\n  camera_joints: [1]\n  pose: {x: 1, y: 2, z: 3, qw: 1, qx: 0, qy: 0, qz: 0}\n  target_joints: [0]\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("key \"a\", field camera_joints") && e.contains("not supported"),
            "{e}"
        );
        let e = read_ical_yaml(
            "m.yaml",
            b"'a':\n  pose: {x: .nan, y: 2, z: 3, qw: 1, qx: 0, qy: 0, qz: 0}\n  target_joints: [0]\n",
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("key \"a\", field pose.x") && e.contains("finite"),
            "{e}"
        );
        let e = read_ical_yaml("m.yaml", b"'a':\n  pose: {x: 1, y: 2, z: 3, qw: 1, qx: 0, qy: 0, qz: 0}\n  target_joints: [0]\n'a':\n  pose: {x: 1, y: 2, z: 3, qw: 1, qx: 0, qy: 0, qz: 0}\n  target_joints: [0]\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("key \"a\"") && e.contains("already"), "{e}");
        for bad in [&b""[..], b"[1, 2]", b"{}", b"a: [", b"a: 1"] {
            assert!(read_ical_yaml("m.yaml", bad).is_err());
        }
    }

    /// Every truncation and many one-byte changes of a good CSV table and a good YAML file give
    /// a table or an error, never a panic (the deterministic part of the `poses` fuzz target).
    #[test]
    fn mutated_tables_never_panic() {
        let csv_text = b"id,x,y,z,qw,qx,qy,qz,q1,q2\nr1,0.1,-0.2,0.3,1,0,0,0,0.5,-0.5\n\"r2\", 0.2 ,0.3,0.4,0.5,0.5,0.5,0.5,0.25,1e-3\n";
        let yaml = b"'1593701755':\n  camera_joints: []\n  pose:\n    qw: 0.31366235539812415\n    qx: -0.18054033537540953\n    qy: -0.6483467308194604\n    qz: -0.6698265676608786\n    x: -0.5325496958762886\n    y: -0.7712137113402057\n    z: 0.935626211340206\n  target_joints:\n  - -0.5229825973510742\n  - 0.0002200359886046499\n'b': {camera_joints: [], pose: {x: 1, y: 2, z: 3, qw: 0, qx: 1, qy: 0, qz: 0}, target_joints: [1, 2]}\n";
        let (j, p) = cols();
        let o = ["qw", "qx", "qy", "qz"].map(String::from);
        let read = |bytes: &[u8]| {
            for (ori, id) in [(None, None), (Some(&o), Some("id"))] {
                let c = CsvColumns {
                    joints: &j,
                    joints_from: "--joints",
                    position: &p,
                    orientation: ori,
                    id,
                };
                if let Ok(t) = read_csv("m.csv", bytes, &c) {
                    assert!(t.rows.iter().all(|r| r.joints.len() == 2));
                }
            }
            if let Ok(t) = read_ical_yaml("m.yaml", bytes) {
                assert!(!t.rows.is_empty());
            }
        };
        for seed in [&csv_text[..], &yaml[..]] {
            for n in 0..=seed.len() {
                read(&seed[..n]);
            }
            for i in 0..seed.len() {
                for b in [b'\n', b',', b':', b'-', b'[', b'"', b'\'', 0xff, b'&', b'*'] {
                    let mut m = seed.to_vec();
                    m[i] = b;
                    read(&m);
                }
            }
        }
        assert!(read_csv(
            "m.csv",
            csv_text,
            &CsvColumns {
                joints: &j,
                joints_from: "--joints",
                position: &p,
                orientation: Some(&o),
                id: Some("id")
            }
        )
        .is_ok());
        assert!(read_ical_yaml("m.yaml", yaml).is_ok());
    }

    /// Deep nesting and alias bombs end in an error, not a stack overflow or a hang.
    #[test]
    fn deep_and_self_multiplying_yaml_is_refused() {
        let deep = "[".repeat(100_000);
        assert!(read_ical_yaml("m.yaml", deep.as_bytes()).is_err());
        let deep = "a:\n".to_string() + &"- ".repeat(50_000) + "1\n";
        assert!(read_ical_yaml("m.yaml", deep.as_bytes()).is_err());
        let mut bomb = String::from("a: &a [x, x, x, x, x, x, x, x, x, x]\n");
        for k in 0..9 {
            let prev = if k == 0 {
                "a".to_string()
            } else {
                format!("b{}", k - 1)
            };
            bomb.push_str(&format!("b{k}: &b{k} [*{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}]\n"));
        }
        assert!(read_ical_yaml("m.yaml", bomb.as_bytes()).is_err());
    }
}
