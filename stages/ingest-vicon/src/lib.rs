//! dhcal-ingest-vicon: a Vicon marker recording (a Nexus CSV Trajectories export or a C3D file,
//! read by `dhcal_core::formats`) becomes `mocap.mcap`: one `/mocap/markers` message per frame with
//! every marker in it (`null` for a gap), positions in metres in the Vicon frame, `log_time` =
//! frame time in ns counted from the first frame. The marker names, rate and first frame go into
//! the channel metadata. Frame by frame in, frame by frame out: memory stays flat.
//!
//! A ROS 2 bag (`.mcap`: `tf2_msgs/msg/TFMessage` on `/tf`, `geometry_msgs/msg/TransformStamped`
//! or `PoseStamped` topics, as vicon_bridge-style drivers publish tracked objects) ingests the
//! same way with [`run_ros2`]: each tracked body's origin is a "marker" named after the body
//! (its `child_frame_id`, or the topic of a `PoseStamped`), every marker in the one parent frame
//! (`header.frame_id`) the poses have or `--tf-parent` picks, static transforms (`/tf_static`)
//! left out, poses sharing a header stamp in one frame and the frames in stamp order. The bag is
//! read twice, once for the body names, parents and rate, once to write.
//!
//! A C3D file's model outputs (angles, forces, moments, powers its POINT group lists) are left
//! out unless asked for. What was left out comes back as notes ([`Ingested::notes`]) for stderr.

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

/// What an ingest did besides writing its output.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ingested {
    /// Frames written.
    pub frames: usize,
    /// Notes for stderr, one line each: what was left out of the recording, and why.
    pub notes: Vec<String>,
}

/// What [`run_ros2`] takes from a bag.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Ros2Options {
    /// Pose topics to read; every `TFMessage`, `TransformStamped` and `PoseStamped` topic when
    /// empty.
    pub topics: Vec<String>,
    /// Globs on the body names (child frames); every body when empty.
    pub bodies: Vec<String>,
    /// The parent frame (`header.frame_id`) whose transforms are ingested; required when the
    /// poses to ingest have more than one.
    pub tf_parent: Option<String>,
}

/// The poses of one parent frame seen in the first pass.
#[derive(Debug, Default)]
struct Parent {
    poses: u64,
    bodies: std::collections::BTreeSet<String>,
    topics: std::collections::BTreeSet<String>,
    first: i64,
    last: i64,
    prev: Option<i64>,
    /// Stamp changes from one pose to the next: the number of distinct stamps when in order.
    changes: u64,
    /// Whether the stamps never go backwards in file order.
    ordered: bool,
}

/// One pose as the second pass takes it: stamp (ns), MCAP record, marker index, translation.
type Sample = (i64, u64, usize, [f64; 3]);

/// `"a" (3 transforms), "b" (5 transforms)`: counts by name.
fn counted<'a>(items: impl Iterator<Item = (&'a str, u64)>) -> String {
    items
        .map(|(n, c)| format!("{n:?} ({c} transforms)"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Ingest the rigid-body poses of a ROS 2 bag into `output` (see [`Ros2Options`]).
///
/// Every marker is written in one frame: the poses' parent frame (`header.frame_id`). Poses
/// with more than one parent are refused, naming the parents and how many transforms each has,
/// unless `tf_parent` picks one (the others are skipped, with a note). Static transforms
/// (`/tf_static`, [`formats::ros2::is_static_tf_topic`]) are left out with a note: they never
/// change and are stamped whenever (often 0), so they are no samples of a tracked body. Frames
/// are the distinct header stamps in increasing order, every pose of one stamp in one frame
/// (`time_s` from the first stamp); a body with two different poses at one stamp is refused.
/// A pose with a non-finite translation is a gap. The bag is read twice (body names, parents
/// and rate first); when its poses are not in stamp order, the second pass holds them (48
/// bytes each) and sorts them, with a note, else it streams.
pub fn run_ros2(input: &Path, output: &Path, options: &Ros2Options, quiet: bool) -> Result<Ingested> {
    artefact::check_output_not_input(output, &[input])?;
    let topics: Vec<&str> = options.topics.iter().map(String::as_str).collect();
    let bodies = &options.bodies;
    let keep = |b: &str| bodies.is_empty() || bodies.iter().any(|p| dhcal_core::params::glob_match(p, b));
    let mut notes = Vec::new();
    // Pass 1: per parent frame, the bodies, stamps and order; the static transforms.
    let mut parents: BTreeMap<String, Parent> = BTreeMap::new();
    let mut statics = 0u64;
    let mut static_topics = std::collections::BTreeSet::new();
    for pose in formats::ros2::PoseReader::open(input, &topics)? {
        let pose = pose?;
        if !keep(&pose.body) {
            continue;
        }
        if formats::ros2::is_static_tf_topic(&pose.topic) {
            statics += 1;
            static_topics.insert(pose.topic);
            continue;
        }
        let t = pose.time_ns;
        let p = parents.entry(pose.frame_id).or_insert_with(|| Parent {
            first: t,
            last: t,
            ordered: true,
            ..Parent::default()
        });
        p.poses += 1;
        p.bodies.insert(pose.body);
        p.topics.insert(pose.topic);
        p.first = p.first.min(t);
        p.last = p.last.max(t);
        if p.prev.is_some_and(|q| t < q) {
            p.ordered = false;
        }
        if p.prev != Some(t) {
            p.changes += 1;
        }
        p.prev = Some(t);
    }
    let static_list = static_topics
        .iter()
        .map(String::as_str)
        .collect::<Vec<_>>()
        .join(", ");
    if statics > 0 {
        notes.push(format!(
            "left out {statics} static transform(s) of {static_list}: they never change and are no samples of a tracked body"
        ));
    }
    if parents.is_empty() {
        let what = if topics.is_empty() {
            "any pose topic".to_string()
        } else {
            topics.join(", ")
        };
        let statics_only = if statics > 0 {
            format!(" (only the {statics} static transform(s) of {static_list}, which are left out)")
        } else {
            String::new()
        };
        return Err(dhcal_core::Error::input(
            input,
            "topics",
            format!(
                "no rigid-body pose to ingest on {what}{statics_only}: see --list for what the bag holds"
            ),
        ));
    }
    let all_topics: std::collections::BTreeSet<&str> = parents
        .values()
        .flat_map(|p| p.topics.iter().map(String::as_str))
        .collect();
    let at = format!(
        "field header.frame_id of {}",
        all_topics.into_iter().collect::<Vec<_>>().join(", ")
    );
    let found = || counted(parents.iter().map(|(n, p)| (n.as_str(), p.poses)));
    let parent = match &options.tf_parent {
        Some(name) => {
            if !parents.contains_key(name) {
                return Err(dhcal_core::Error::input(
                    input,
                    at,
                    format!(
                        "no transform has the parent frame {name:?} that --tf-parent names; the parent frames are {}",
                        found()
                    ),
                ));
            }
            name.clone()
        }
        None if parents.len() > 1 => {
            return Err(dhcal_core::Error::input(
                input,
                at,
                format!(
                    "the transforms to ingest have {} parent frames: {}; expected one, the frame every marker is written in: pick it with --tf-parent NAME",
                    parents.len(),
                    found()
                ),
            ));
        }
        None => parents.keys().next().expect("one parent").clone(),
    };
    let skipped: u64 = parents
        .iter()
        .filter(|(n, _)| **n != parent)
        .map(|(_, p)| p.poses)
        .sum();
    if skipped > 0 {
        notes.push(format!(
            "--tf-parent {parent:?}: ingested the {} transform(s) with parent frame {parent:?}, skipped {skipped} with other parents: {}",
            parents[&parent].poses,
            counted(parents.iter().filter(|(n, _)| **n != parent).map(|(n, p)| (n.as_str(), p.poses)))
        ));
    }
    let chosen = &parents[&parent];
    let markers: Vec<String> = chosen.bodies.iter().cloned().collect();
    let first = chosen.first;
    // Pass 2: the chosen poses, in stamp order (sorted here when the bag has them otherwise).
    let reader = formats::ros2::PoseReader::open(input, &topics)?;
    let wanted = |pose: &formats::ros2::RigidPose| {
        pose.frame_id == parent && keep(&pose.body) && !formats::ros2::is_static_tf_topic(&pose.topic)
    };
    let to_sample = |pose: formats::ros2::RigidPose| -> Option<Sample> {
        let k = markers.binary_search(&pose.body).ok()?;
        Some((pose.time_ns, pose.record, k, pose.translation_m))
    };
    let (samples, stamps): (Box<dyn Iterator<Item = Result<Sample>> + '_>, u64) = if chosen.ordered {
        let it = reader.filter_map(move |p| match p {
            Ok(p) if wanted(&p) => to_sample(p).map(Ok),
            Ok(_) => None,
            Err(e) => Some(Err(e)),
        });
        (Box::new(it), chosen.changes)
    } else {
        let mut all: Vec<Sample> = Vec::with_capacity(chosen.poses as usize);
        for p in reader {
            let p = p?;
            if wanted(&p) {
                all.extend(to_sample(p));
            }
        }
        // Stable: the poses of one stamp stay in file order.
        all.sort_by_key(|s| s.0);
        let mut stamps = 0u64;
        let mut prev = None;
        for s in &all {
            if prev != Some(s.0) {
                stamps += 1;
                prev = Some(s.0);
            }
        }
        notes.push(format!(
            "the transforms with parent frame {parent:?} are not in stamp order in the bag: frames are written in stamp order"
        ));
        (Box::new(all.into_iter().map(Ok)), stamps)
    };
    let span_s = (chosen.last - first) as f64 * 1e-9;
    let rate_hz = if stamps > 1 && span_s > 0.0 {
        (stamps - 1) as f64 / span_s
    } else {
        0.0
    };
    let mut prov = Provenance::new("dhcal-ingest-vicon");
    prov.input_file("vicon", input)?;
    prov.parameters = serde_json::json!({"topics": topics, "bodies": bodies, "tf_parent": parent});
    let meta = BTreeMap::from([
        (
            "markers".to_string(),
            serde_json::to_string(&markers).expect("names"),
        ),
        ("rate_hz".to_string(), rate_hz.to_string()),
        ("first_frame".to_string(), "0".to_string()),
        ("source_format".to_string(), "ros2-mcap".to_string()),
        ("frame_id".to_string(), parent.clone()),
    ]);
    let mut w = mcap_io::create_file(output, Stream::Markers, &meta, &prov)?;
    // Poses sharing a stamp form one frame; a body absent from a frame is a gap.
    let mut msg = MarkerMsg {
        frame: 0,
        sub_frame: 0,
        time_s: 0.0,
        positions_m: vec![None; markers.len()],
    };
    // The record and translation of each body's pose in the current frame.
    let mut seen: Vec<Option<(u64, [f64; 3])>> = vec![None; markers.len()];
    let mut current: Option<i64> = None;
    let mut n = 0usize;
    let mut gaps = vec![0u64; markers.len()];
    let mut progress = dhcal_core::progress::Progress::with_quiet("dhcal-ingest-vicon", "frames", quiet);
    let mut flush = |msg: &MarkerMsg, w: &mut mcap_io::StreamWriter<_>| -> Result<()> {
        for (g, p) in gaps.iter_mut().zip(&msg.positions_m) {
            *g += u64::from(p.is_none());
        }
        w.write(mcap_io::time_ns(msg.time_s), msg)
    };
    for sample in samples {
        let (t, record, k, xyz) = sample?;
        if current != Some(t) {
            if current.is_some() {
                flush(&msg, &mut w)?;
                n += 1;
                progress.tick();
                msg.frame += 1;
                msg.positions_m.iter_mut().for_each(|p| *p = None);
                seen.iter_mut().for_each(|s| *s = None);
            }
            current = Some(t);
            msg.time_s = (t - first) as f64 * 1e-9;
        }
        if let Some((r0, v0)) = seen[k] {
            let same = v0.iter().zip(&xyz).all(|(a, b)| a.to_bits() == b.to_bits());
            if same {
                continue;
            }
            return Err(dhcal_core::Error::input(
                input,
                format!("record {record}"),
                format!(
                    "body {:?} (parent {parent:?}) has two different poses at stamp {t} ns, {v0:?} in record {r0} and {xyz:?} here: expected one pose per body and stamp",
                    markers[k]
                ),
            ));
        }
        seen[k] = Some((record, xyz));
        msg.positions_m[k] = xyz.iter().all(|v| v.is_finite()).then_some(xyz);
    }
    if current.is_some() {
        flush(&msg, &mut w)?;
        n += 1;
    }
    progress.finish();
    w.write_metadata("dhcal.gaps", gap_record(&markers, &gaps, n))?;
    w.finish()?.commit()?;
    Ok(Ingested { frames: n, notes })
}

/// Frames handed from the reader thread to the writer at a time.
const BATCH: usize = 256;

/// A batch of encoded messages: their log times and byte ranges in one buffer.
#[derive(Default)]
struct Encoded {
    bytes: Vec<u8>,
    messages: Vec<(u64, std::ops::Range<usize>)>,
}

/// Ingest `input` into `output`. A C3D file's model outputs (the points its POINT group lists
/// as angles, forces, moments, powers, ...: [`formats::c3d::MODEL_OUTPUT_LISTS`]) are left out,
/// with a note, unless `keep_model_outputs`; the channel metadata `model_outputs_left_out`
/// then counts them per list.
pub fn run(input: &Path, output: &Path, keep_model_outputs: bool, quiet: bool) -> Result<Ingested> {
    artefact::check_output_not_input(output, &[input])?;
    if input.as_os_str() == "-" {
        return Err(dhcal_core::Error::usage(
            "--input must be a file: its sha256 goes into the provenance before the frames are read",
        ));
    }
    let src = formats::open_markers_with(input, formats::MarkerOptions { keep_model_outputs })?;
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
    let left_out: Vec<(String, usize)> = src.left_out().to_vec();
    let mut notes = Vec::new();
    if !left_out.is_empty() {
        let total: usize = left_out.iter().map(|(_, n)| n).sum();
        notes.push(format!(
            "left out {total} of the file's {} points: model outputs its POINT group lists, not marker positions ({}); --keep-model-outputs keeps them",
            total + header.markers.len(),
            left_out
                .iter()
                .map(|(l, n)| format!("{l} {n}"))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    let mut prov = Provenance::new("dhcal-ingest-vicon");
    prov.input_file("vicon", input)?;
    // (A default run records no parameters: its bytes are those of earlier versions.)
    prov.parameters = if keep_model_outputs {
        serde_json::json!({"keep_model_outputs": true})
    } else {
        serde_json::json!({})
    };
    let mut meta = BTreeMap::from([
        (
            "markers".to_string(),
            serde_json::to_string(&header.markers).expect("names"),
        ),
        ("rate_hz".to_string(), header.rate_hz.to_string()),
        ("first_frame".to_string(), header.first_frame.to_string()),
        ("source_format".to_string(), format.to_string()),
    ]);
    if !left_out.is_empty() {
        let per: BTreeMap<&str, usize> = left_out.iter().map(|(l, n)| (l.as_str(), *n)).collect();
        meta.insert(
            "model_outputs_left_out".to_string(),
            serde_json::to_string(&per).expect("counts"),
        );
    }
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
    Ok(Ingested { frames: n, notes })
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
