//! dhcal-ingest-vicon: a Vicon marker recording (a Nexus CSV Trajectories export or a C3D file,
//! read by `dhcal_core::formats`) becomes `mocap.mcap`: one `/mocap/markers` message per frame with
//! every marker in it (`null` for a gap), positions in metres in the Vicon frame, `log_time` =
//! frame time in ns counted from the first frame. The marker names, rate and first frame go into
//! the channel metadata. Frame by frame in, frame by frame out: memory stays flat.
//!
//! A ROS 2 bag (`.mcap`: `tf2_msgs/msg/TFMessage` on `/tf`, `geometry_msgs/msg/TransformStamped`
//! or `PoseStamped` topics, as vicon_bridge-style drivers publish tracked objects) ingests the
//! same way with [`run_ros2`]: each tracked body's origin is a "marker" named after the body
//! (its `child_frame_id`, or the topic of a `PoseStamped`), and poses sharing a header stamp form
//! one frame. The bag is read twice, once for the body names and rate, once to write.

use std::collections::BTreeMap;
use std::path::Path;

use dhcal_core::artefact::{self, Provenance};
use dhcal_core::formats;
use dhcal_core::mcap_io::{self, MarkerMsg, Stream};
use dhcal_core::Result;

/// Whether `input` is a ROS 2 bag (by extension).
pub fn is_mcap(input: &Path) -> bool {
    input
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
}

/// `--list`: the topics of a bag, one line each (topic, type, encoding, messages).
pub fn list(input: &Path) -> Result<String> {
    let mut out = String::new();
    for t in formats::ros2::list_topics(input)? {
        out.push_str(&format!(
            "{}\t{}\t{}\t{} messages\n",
            t.topic,
            if t.schema_name.is_empty() {
                "-"
            } else {
                &t.schema_name
            },
            t.message_encoding,
            t.messages
        ));
    }
    Ok(out)
}

/// Ingest the rigid-body poses of a ROS 2 bag (topics `topics`, or every pose-like topic when
/// empty; bodies matching `bodies` globs, or all) into `output`; returns the frames written.
pub fn run_ros2(
    input: &Path,
    output: &Path,
    topics: &[String],
    bodies: &[String],
    quiet: bool,
) -> Result<usize> {
    artefact::check_output_not_input(output, &[input])?;
    let topics: Vec<&str> = topics.iter().map(String::as_str).collect();
    let keep = |b: &str| bodies.is_empty() || bodies.iter().any(|p| dhcal_core::params::glob_match(p, b));
    // Pass 1: body names, first/last stamp and the number of distinct stamps (for the rate).
    let mut names = std::collections::BTreeSet::new();
    let (mut first, mut last, mut stamps) = (None::<i64>, 0i64, 0u64);
    let mut prev = None;
    for pose in formats::ros2::PoseReader::open(input, &topics)? {
        let pose = pose?;
        if !keep(&pose.body) {
            continue;
        }
        names.insert(pose.body.clone());
        first.get_or_insert(pose.time_ns);
        last = pose.time_ns;
        if prev != Some(pose.time_ns) {
            stamps += 1;
            prev = Some(pose.time_ns);
        }
    }
    let Some(first) = first else {
        return Err(dhcal_core::Error::input(
            input,
            "topics",
            format!(
                "no rigid-body pose on {} (see --list for what the bag holds)",
                if topics.is_empty() {
                    "any pose topic".to_string()
                } else {
                    topics.join(", ")
                }
            ),
        ));
    };
    let markers: Vec<String> = names.into_iter().collect();
    let span_s = (last - first) as f64 * 1e-9;
    let rate_hz = if stamps > 1 && span_s > 0.0 {
        (stamps - 1) as f64 / span_s
    } else {
        0.0
    };
    let mut prov = Provenance::new("dhcal-ingest-vicon");
    prov.input_file("vicon", input)?;
    prov.parameters = serde_json::json!({"topics": topics, "bodies": bodies});
    let meta = BTreeMap::from([
        (
            "markers".to_string(),
            serde_json::to_string(&markers).expect("names"),
        ),
        ("rate_hz".to_string(), rate_hz.to_string()),
        ("first_frame".to_string(), "0".to_string()),
        ("source_format".to_string(), "ros2-mcap".to_string()),
    ]);
    let mut w = mcap_io::create_file(output, Stream::Markers, &meta, &prov)?;
    // Pass 2: poses sharing a stamp form one frame; a body absent from a frame is a gap.
    let mut msg = MarkerMsg {
        frame: 0,
        sub_frame: 0,
        time_s: 0.0,
        positions_m: vec![None; markers.len()],
    };
    let mut current: Option<i64> = None;
    let mut n = 0usize;
    let mut gaps = vec![0u64; markers.len()];
    let mut progress = dhcal_core::progress::Progress::with_quiet("dhcal-ingest-vicon", "frames", quiet);
    for pose in formats::ros2::PoseReader::open(input, &topics)? {
        let pose = pose?;
        let Ok(k) = markers.binary_search(&pose.body) else {
            continue;
        };
        if current.is_some_and(|t| t != pose.time_ns) {
            for (g, p) in gaps.iter_mut().zip(&msg.positions_m) {
                *g += u64::from(p.is_none());
            }
            w.write(mcap_io::time_ns(msg.time_s), &msg)?;
            n += 1;
            progress.tick();
            msg.frame += 1;
            msg.positions_m.iter_mut().for_each(|p| *p = None);
        }
        current = Some(pose.time_ns);
        msg.time_s = (pose.time_ns - first) as f64 * 1e-9;
        msg.positions_m[k] = Some(pose.translation_m);
    }
    if current.is_some() {
        for (g, p) in gaps.iter_mut().zip(&msg.positions_m) {
            *g += u64::from(p.is_none());
        }
        w.write(mcap_io::time_ns(msg.time_s), &msg)?;
        n += 1;
    }
    progress.finish();
    w.write_metadata("dhcal.gaps", gap_record(&markers, &gaps, n))?;
    w.finish()?.commit()?;
    Ok(n)
}

/// Frames handed from the reader thread to the writer at a time.
const BATCH: usize = 256;

/// A batch of encoded messages: their log times and byte ranges in one buffer.
#[derive(Default)]
struct Encoded {
    bytes: Vec<u8>,
    messages: Vec<(u64, std::ops::Range<usize>)>,
}

/// Ingest `input` into `output`; returns the number of frames written.
pub fn run(input: &Path, output: &Path, quiet: bool) -> Result<usize> {
    artefact::check_output_not_input(output, &[input])?;
    if input.as_os_str() == "-" {
        return Err(dhcal_core::Error::usage(
            "--input must be a file: its sha256 goes into the provenance before the frames are read",
        ));
    }
    let src = formats::open_markers(input)?;
    let format = match input
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        Some("c3d") => "c3d",
        _ => "nexus-csv",
    };
    let header = src.header().clone();
    let mut prov = Provenance::new("dhcal-ingest-vicon");
    prov.input_file("vicon", input)?;
    prov.parameters = serde_json::json!({});
    let meta = BTreeMap::from([
        (
            "markers".to_string(),
            serde_json::to_string(&header.markers).expect("names"),
        ),
        ("rate_hz".to_string(), header.rate_hz.to_string()),
        ("first_frame".to_string(), header.first_frame.to_string()),
        ("source_format".to_string(), format.to_string()),
    ]);
    let mut w = mcap_io::create_file(output, Stream::Markers, &meta, &prov)?;
    let mut n = 0;
    let mut progress = dhcal_core::progress::Progress::with_quiet("dhcal-ingest-vicon", "frames", quiet);
    let mut msg = MarkerMsg {
        frame: 0,
        sub_frame: 0,
        time_s: 0.0,
        positions_m: Vec::with_capacity(header.markers.len()),
    };
    // Two stages on two threads: parsing the recording and encoding its messages, then
    // compressing and writing them (each about half the work). Messages pass in order, in
    // batches; the bytes are those of a single-threaded run. A read error ends the reader and
    // comes out here in its place.
    let (tx, rx) = std::sync::mpsc::sync_channel::<Result<Encoded>>(8);
    let reader_header = &header;
    let gaps = std::thread::scope(|s| -> Result<Vec<u64>> {
        let reader = s.spawn(move || {
            let mut gaps = vec![0u64; reader_header.markers.len()];
            let mut batch = Encoded::default();
            for frame in src {
                let frame = match frame {
                    Ok(f) => f,
                    Err(e) => {
                        let _ = tx.send(Err(e));
                        return gaps;
                    }
                };
                for (g, p) in gaps.iter_mut().zip(&frame.positions_m) {
                    *g += u64::from(p.is_none());
                }
                msg.time_s = frame.time_s(reader_header);
                msg.frame = frame.frame;
                msg.sub_frame = frame.sub_frame;
                msg.positions_m = frame.positions_m;
                let start = batch.bytes.len();
                if let Err(e) = mcap_io::encode(&msg, &mut batch.bytes) {
                    let _ = tx.send(Err(e));
                    return gaps;
                }
                batch
                    .messages
                    .push((mcap_io::time_ns(msg.time_s), start..batch.bytes.len()));
                if batch.messages.len() == BATCH && tx.send(Ok(std::mem::take(&mut batch))).is_err() {
                    return gaps;
                }
            }
            if !batch.messages.is_empty() {
                let _ = tx.send(Ok(batch));
            }
            gaps
        });
        for batch in rx {
            let batch = batch?;
            for (t, range) in &batch.messages {
                w.write_encoded(*t, &batch.bytes[range.clone()])?;
                n += 1;
                progress.tick();
            }
        }
        Ok(reader.join().expect("the reader thread does not panic"))
    })?;
    progress.finish();
    w.write_metadata("dhcal.gaps", gap_record(&header.markers, &gaps, n))?;
    w.finish()?.commit()?;
    Ok(n)
}

/// The `dhcal.gaps` metadata record: frames written and missing samples per marker (a sample is
/// missing when a coordinate is non-finite, all three are exactly 0, or the C3D residual is
/// negative), so a reader sees how complete each marker is without decoding every frame.
pub fn gap_record(markers: &[String], gaps: &[u64], frames: usize) -> BTreeMap<String, String> {
    let per: BTreeMap<&str, u64> = markers
        .iter()
        .map(String::as_str)
        .zip(gaps.iter().copied())
        .collect();
    BTreeMap::from([
        ("frames".to_string(), frames.to_string()),
        (
            "missing_samples".to_string(),
            serde_json::to_string(&per).expect("counts"),
        ),
    ])
}
