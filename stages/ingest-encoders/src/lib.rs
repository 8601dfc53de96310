//! dhcal-ingest-encoders: an encoder log CSV (a time column in s on the encoder's own clock,
//! then one integer counts column per joint) becomes `joints.mcap`, one `/joints` message per
//! sample with the joint values in rad (m for a prismatic joint) by the session's encoder
//! configuration (counts per revolution, gear ratio, zero count, sign).
//!
//! It streams line by line, so memory does not depend on the log's length. A malformed log is
//! refused with the line and column at fault: a missing column, a column name the header has
//! twice, a row with the wrong number of cells, a cell that is not a number, time that does not
//! increase, or a last row without its line end (a truncated file). A session that maps two
//! joints to one column is refused naming both.
//!
//! A ROS 2 bag's `sensor_msgs/msg/JointState` samples ([`run_ros2`]) pass the same checks as
//! the CSV's rows ([`check_time`], [`check_value`]): finite values, strictly increasing time.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::Path;

use dhcal_core::artefact::Provenance;
use dhcal_core::mcap_io::{self, JointMsg, Stream};
use dhcal_core::session::Session;
use dhcal_core::{Error, Result};

/// Read the session and check its encoder entries against the model's movable links (one per
/// link, in link order); returns the session, the model's path and the joint kinds.
fn load(session_path: &Path) -> Result<(Session, std::path::PathBuf, Vec<dhcal_core::JointKind>)> {
    let session = Session::read(session_path)?;
    let enc = &session.encoders;
    // The joint kinds (revolute or prismatic) decide the scale; the model names them.
    let robot_path = Session::resolve(session_path, &session.robot);
    let robot = dhcal_core::artefact::read_robot(&robot_path)?;
    let movable: Vec<&dhcal_core::Link> = robot
        .links
        .iter()
        .filter(|l| l.joint != dhcal_core::JointKind::Fixed)
        .collect();
    let names_ok =
        enc.joints.len() == movable.len() && enc.joints.iter().zip(&movable).all(|(e, l)| e.joint == l.name);
    if !names_ok {
        return Err(Error::input(
            session_path,
            "field encoders.joints",
            format!(
                "expected one entry per movable link of {} in link order ({}), got {}",
                robot_path.display(),
                movable
                    .iter()
                    .map(|l| l.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
                enc.joints
                    .iter()
                    .map(|e| e.joint.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        ));
    }
    // Two joints reading one column would both get its counts.
    for (i, e) in enc.joints.iter().enumerate() {
        if let Some(j) = enc.joints[..i].iter().position(|f| f.column == e.column) {
            return Err(Error::input(
                session_path,
                format!("field encoders.joints[{i}].column"),
                format!(
                    "joints {:?} (encoders.joints[{j}]) and {:?} (encoders.joints[{i}]) both read column {:?}: expected one column per joint",
                    enc.joints[j].joint, e.joint, e.column
                ),
            ));
        }
    }
    let kinds = movable.iter().map(|l| l.joint).collect();
    Ok((session, robot_path, kinds))
}

/// The time check of every sample, CSV row or JointState message alike: `t` (s) must be finite,
/// non-negative and after `last` (the previous sample's time, `-inf` before the first).
pub fn check_time(t: f64, last: f64) -> std::result::Result<(), String> {
    if t.is_finite() && t >= 0.0 && t > last {
        Ok(())
    } else {
        Err(format!("expected a non-negative time after {last} s, got {t}"))
    }
}

/// The value check of every joint value: finite (rad, m for a prismatic joint).
pub fn check_value(v: f64) -> std::result::Result<(), String> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(format!(
            "expected a finite joint value (rad, m for a prismatic joint), got {v}"
        ))
    }
}

/// Ingest the `sensor_msgs/msg/JointState` samples of a ROS 2 bag (topics `topics`, or every
/// JointState topic when empty) into `output`. Each session joint is found among the message's
/// names by its `column` (or, failing that, its link name); the values are taken as published
/// (rad, m for prismatic joints): a ROS driver has already applied its encoder scale. `time_s`
/// counts from the first sample's header stamp. A sample that lacks one of the joints, a value
/// that is not finite, or a stamp that is not after the previous sample's is refused naming the
/// bag, the MCAP record, the topic and the field.
pub fn run_ros2(input: &Path, session_path: &Path, output: &Path, topics: &[String]) -> Result<usize> {
    dhcal_core::artefact::check_output_not_input(output, &[input, session_path])?;
    let (session, robot_path, _) = load(session_path)?;
    let enc = &session.encoders;
    let topics: Vec<&str> = topics.iter().map(String::as_str).collect();
    let mut prov = Provenance::new("dhcal-ingest-encoders");
    prov.input_file("encoders", input)?;
    prov.input_file("session", session_path)?;
    prov.input_file("robot", &robot_path)?;
    prov.parameters = serde_json::json!({ "topics": topics });
    let names: Vec<&str> = enc.joints.iter().map(|j| j.joint.as_str()).collect();
    let meta = BTreeMap::from([
        (
            "joints".to_string(),
            serde_json::to_string(&names).expect("names"),
        ),
        ("source_format".to_string(), "ros2-joint-state".to_string()),
    ]);
    let mut w = mcap_io::create_file(output, Stream::Joints, &meta, &prov)?;
    let mut msg = JointMsg {
        time_s: 0.0,
        joints_rad: vec![0.0; enc.joints.len()],
        counts: None,
    };
    let mut first = None;
    let mut last_t = f64::NEG_INFINITY;
    let mut count = 0usize;
    for sample in dhcal_core::formats::ros2::JointStateReader::open(input, &topics)? {
        let sample = sample?;
        let at = |field: String| {
            format!(
                "record {} (topic {}, JointState sample {}), field {field}",
                sample.record,
                sample.topic,
                count + 1
            )
        };
        let mut used = vec![usize::MAX; enc.joints.len()];
        for (k, j) in enc.joints.iter().enumerate() {
            let pos = sample
                .names
                .iter()
                .position(|n| *n == j.column)
                .or_else(|| sample.names.iter().position(|n| *n == j.joint));
            let Some(i) = pos.filter(|&i| i < sample.positions.len()) else {
                return Err(Error::input(
                    input,
                    at("name".to_string()),
                    format!(
                        "joint {:?} (name {:?}) is not in this JointState, which names {}",
                        j.joint,
                        j.column,
                        sample.names.join(", ")
                    ),
                ));
            };
            let name = &sample.names[i];
            if let Some(d) = sample.names[i + 1..].iter().position(|n| n == name) {
                return Err(Error::input(
                    input,
                    at(format!("name[{}]", i + 1 + d)),
                    format!("name {name:?} appears twice (name[{i}] too): expected every joint named once"),
                ));
            }
            if let Some(other) = used[..k].iter().position(|&u| u == i) {
                return Err(Error::input(
                    input,
                    at(format!("name[{i}]")),
                    format!(
                        "joints {:?} and {:?} would both read name {name:?}: expected one JointState name per joint",
                        enc.joints[other].joint, j.joint
                    ),
                ));
            }
            used[k] = i;
            let v = sample.positions[i];
            check_value(v).map_err(|m| {
                Error::input(
                    input,
                    at(format!("position[{i}]")),
                    format!("joint {:?} (name {:?}): {m}", j.joint, sample.names[i]),
                )
            })?;
            msg.joints_rad[k] = v;
        }
        let t0 = *first.get_or_insert(sample.time_ns);
        let t = (sample.time_ns - t0) as f64 * 1e-9;
        check_time(t, last_t).map_err(|m| {
            Error::input(
                input,
                at("header.stamp".to_string()),
                format!(
                    "{m} (time_s counts from the first sample's stamp, {t0} ns; this one is stamped {} ns)",
                    sample.time_ns
                ),
            )
        })?;
        last_t = t;
        msg.time_s = t;
        w.write(mcap_io::time_ns(msg.time_s), &msg)?;
        count += 1;
    }
    if count == 0 {
        return Err(Error::input(
            input,
            "topics",
            "no sensor_msgs/msg/JointState sample in this bag",
        ));
    }
    w.finish()?.commit()?;
    Ok(count)
}

/// Ingest `input` with the encoder configuration of `session` into `output`. Returns the number
/// of samples written.
pub fn run(input: &Path, session_path: &Path, output: &Path, quiet: bool) -> Result<usize> {
    dhcal_core::artefact::check_output_not_input(output, &[input, session_path])?;
    if input.as_os_str() == "-" {
        return Err(Error::usage(
            "--input must be a file: its sha256 goes into the provenance before the samples are read",
        ));
    }
    let (session, robot_path, kinds) = load(session_path)?;
    let enc = &session.encoders;
    let file = input.display().to_string();
    let f = File::open(input).map_err(|e| Error::io(input, e))?;
    let mut rd = BufReader::with_capacity(1 << 16, f);

    let mut line = String::new();
    let mut line_no = 1usize;
    let n = rd.read_line(&mut line).map_err(|e| Error::io(input, e))?;
    if n == 0 {
        return Err(Error::input(&file, "line 1", "empty file; expected a header row"));
    }
    // (A UTF-8 byte order mark, as a spreadsheet's CSV export writes, is not part of the first
    // column's name.)
    let header: Vec<&str> = line
        .strip_prefix('\u{feff}')
        .unwrap_or(&line)
        .trim_end_matches(['\r', '\n'])
        .split(',')
        .map(str::trim)
        .collect();
    // A name twice in the header: which of the two columns would a joint read?
    for (c, h) in header.iter().enumerate() {
        if let Some(d) = header[..c].iter().position(|g| g == h).filter(|_| !h.is_empty()) {
            return Err(Error::input(
                &file,
                "line 1 (header)",
                format!(
                    "column {h:?} appears twice (columns {} and {}): expected every column name once",
                    d + 1,
                    c + 1
                ),
            ));
        }
    }
    if let Some((i, j)) = enc
        .joints
        .iter()
        .enumerate()
        .find(|(_, j)| j.column == enc.time_column)
    {
        return Err(Error::input(
            session_path,
            format!("field encoders.joints[{i}].column"),
            format!(
                "joint {:?} reads column {:?}, the time column (encoders.time_column): expected a counts column",
                j.joint, j.column
            ),
        ));
    }
    let find = |name: &str| {
        header.iter().position(|h| *h == name).ok_or_else(|| {
            Error::input(
                &file,
                "line 1 (header)",
                format!("missing column {name:?}; the header has {}", header.join(",")),
            )
        })
    };
    let time_col = find(&enc.time_column)?;
    let cols: Vec<usize> = enc
        .joints
        .iter()
        .map(|j| find(&j.column))
        .collect::<Result<_>>()?;
    let width = header.len();

    let mut prov = Provenance::new("dhcal-ingest-encoders");
    prov.input_file("encoders", input)?;
    prov.input_file("session", session_path)?;
    prov.input_file("robot", &robot_path)?;
    prov.parameters = serde_json::json!({ "encoders": enc });
    let names: Vec<&str> = enc.joints.iter().map(|j| j.joint.as_str()).collect();
    let meta = BTreeMap::from([
        (
            "joints".to_string(),
            serde_json::to_string(&names).expect("names"),
        ),
        ("source_format".to_string(), "encoder-csv".to_string()),
    ]);
    let mut w = mcap_io::create_file(output, Stream::Joints, &meta, &prov)?;

    let mut last_t = f64::NEG_INFINITY;
    let mut count = 0usize;
    let mut progress = dhcal_core::progress::Progress::with_quiet("dhcal-ingest-encoders", "samples", quiet);
    let mut msg = JointMsg {
        time_s: 0.0,
        joints_rad: vec![0.0; cols.len()],
        counts: Some(vec![0; cols.len()]),
    };
    loop {
        line.clear();
        let n = rd.read_line(&mut line).map_err(|e| Error::io(input, e))?;
        if n == 0 {
            break;
        }
        line_no += 1;
        let at = || format!("line {line_no}");
        if !line.ends_with('\n') {
            return Err(Error::input(
                &file,
                at(),
                "the file ends inside a row (no line end): truncated? expected complete rows",
            ));
        }
        let row = line.trim_end_matches(['\r', '\n']);
        if row.trim().is_empty() {
            continue;
        }
        let cells: Vec<&str> = row.split(',').collect();
        if cells.len() != width {
            return Err(Error::input(
                &file,
                at(),
                format!("expected {width} cells like the header, got {}", cells.len()),
            ));
        }
        let t: f64 = cells[time_col].trim().parse().map_err(|_| {
            Error::input(
                &file,
                format!("line {line_no}, column {}", enc.time_column),
                format!("expected a time in s, got {:?}", cells[time_col]),
            )
        })?;
        check_time(t, last_t)
            .map_err(|m| Error::input(&file, format!("line {line_no}, column {}", enc.time_column), m))?;
        last_t = t;
        for (k, (&c, cfg)) in cols.iter().zip(&enc.joints).enumerate() {
            let v: i64 = cells[c].trim().parse().map_err(|_| {
                Error::input(
                    &file,
                    format!("line {line_no}, column {}", cfg.column),
                    format!("expected integer encoder counts, got {:?}", cells[c]),
                )
            })?;
            let q = cfg.encoder.joint_value(v as f64, kinds[k]);
            check_value(q).map_err(|m| {
                Error::input(
                    &file,
                    format!("line {line_no}, column {}", cfg.column),
                    format!("{v} counts: {m} (check the session's encoder scale)"),
                )
            })?;
            msg.joints_rad[k] = q;
            if let Some(cs) = msg.counts.as_mut() {
                cs[k] = v;
            }
        }
        msg.time_s = t;
        w.write(mcap_io::time_ns(t), &msg)?;
        count += 1;
        progress.tick();
    }
    progress.finish();
    if count == 0 {
        return Err(Error::input(
            &file,
            format!("line {}", line_no + 1),
            "no samples after the header",
        ));
    }
    w.finish()?.commit()?;
    Ok(count)
}
