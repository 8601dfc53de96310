//! MCAP artefacts, as DESIGN.md fixes them: JSON messages described by a `jsonschema` schema
//! taken from `schemas/`, one channel per stream (`/mocap/markers`, `/joints`, and
//! `dhcal-compensate`'s `/setpoints`), `log_time` = the sample time in ns, zstd-compressed chunks,
//! and a metadata record `dhcal` holding the artefact's schema tag (the channel's schema name)
//! and provenance. Both directions stream: the writer holds one chunk at a time, the reader one
//! chunk plus one message, so memory does not grow with the recording.
//!
//! Stream-level facts (marker names, joint names, rates) live in the channel metadata, so a
//! message is just one sample; [`StreamReader::metadata`] gives them back before the first one.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, Read, Seek, Write};
use std::path::Path;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::artefact::{AtomicFile, Provenance};
use crate::error::{Error, Result};

/// One of the MCAP streams dhcal writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// `/mocap/markers`, schema `dhcal.mocap/1`, in `mocap.mcap`.
    Markers,
    /// `/joints`, schema `dhcal.joints/1`, in `joints.mcap`.
    Joints,
    /// `/setpoints`, schema `dhcal.setpoint/1` (one trajectory sample's joint command), in
    /// `dhcal-compensate`'s `--output-mcap`.
    Setpoints,
}

impl Stream {
    /// The channel topic.
    pub fn topic(self) -> &'static str {
        match self {
            Stream::Markers => "/mocap/markers",
            Stream::Joints => "/joints",
            Stream::Setpoints => "/setpoints",
        }
    }

    /// The artefact kind and schema name.
    pub fn schema_name(self) -> &'static str {
        match self {
            Stream::Markers => "dhcal.mocap/1",
            Stream::Joints => "dhcal.joints/1",
            Stream::Setpoints => "dhcal.setpoint/1",
        }
    }

    /// The JSON Schema of one message, as shipped in `schemas/`.
    pub fn json_schema(self) -> &'static [u8] {
        match self {
            Stream::Markers => include_bytes!("../../../schemas/mocap.v1.schema.json"),
            Stream::Joints => include_bytes!("../../../schemas/joints.v1.schema.json"),
            Stream::Setpoints => include_bytes!("../../../schemas/setpoint.v1.schema.json"),
        }
    }
}

/// One `/mocap/markers` message: a frame with every marker, `None` where it was not seen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MarkerMsg {
    /// Frame number as the capture system counts it.
    pub frame: i64,
    /// Sub-frame number (0 for trajectories).
    #[serde(default)]
    pub sub_frame: i64,
    /// Frame time on the capture clock, s.
    pub time_s: f64,
    /// Marker positions in the capture frame, m, in the order of the `markers` metadata.
    pub positions_m: Vec<Option<[f64; 3]>>,
}

/// One `/joints` message: an encoder sample converted to joint values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointMsg {
    /// Sample time on the encoder clock, s.
    pub time_s: f64,
    /// One value per movable link, rad (m for a prismatic joint).
    pub joints_rad: Vec<f64>,
    /// Raw counts the values came from, when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub counts: Option<Vec<i64>>,
}

/// Seconds to the `log_time` nanoseconds of a sample; negative times are refused by callers.
pub fn time_ns(time_s: f64) -> u64 {
    (time_s * 1e9).round().max(0.0) as u64
}

/// A message as [`StreamWriter::write`] encodes it, appended to `out`.
pub fn encode<T: Serialize>(msg: &T, out: &mut Vec<u8>) -> Result<()> {
    serde_json::to_writer(out, msg).map_err(|e| Error::Failed(format!("cannot encode message: {e}")))
}

/// Writes one stream into an MCAP file.
pub struct StreamWriter<W: Write + Seek> {
    mcap: mcap::Writer<W>,
    channel: u16,
    sequence: u32,
    buf: Vec<u8>,
    target: String,
}

impl<W: Write + Seek> StreamWriter<W> {
    /// Start an MCAP file on `w` with one channel for `stream`. `metadata` goes into the
    /// channel record (stream-level facts); `provenance` into a `dhcal` metadata record.
    pub fn new(
        w: W,
        target: &str,
        stream: Stream,
        metadata: &BTreeMap<String, String>,
        provenance: &Provenance,
    ) -> Result<Self> {
        let fail = |e: mcap::McapError| mcap_failure(target, "write", e);
        // Single-threaded zstd: its output does not depend on the machine's core count.
        let mut mcap = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0)
            .compression_level(1)
            .profile("")
            .create(w)
            .map_err(fail)?;
        let prov = serde_json::to_string(provenance)
            .map_err(|e| Error::Failed(format!("cannot encode provenance: {e}")))?;
        let meta = BTreeMap::from([
            ("schema".to_string(), stream.schema_name().to_string()),
            ("provenance".to_string(), prov),
        ]);
        mcap.write_metadata(&mcap::records::Metadata {
            name: "dhcal".to_string(),
            metadata: meta,
        })
        .map_err(fail)?;
        let schema = mcap
            .add_schema(stream.schema_name(), "jsonschema", stream.json_schema())
            .map_err(fail)?;
        let channel = mcap
            .add_channel(schema, stream.topic(), "json", metadata)
            .map_err(fail)?;
        Ok(StreamWriter {
            mcap,
            channel,
            sequence: 0,
            buf: Vec::with_capacity(4096),
            target: target.to_string(),
        })
    }

    /// Append one message with `log_time` = `log_time_ns`.
    pub fn write<T: Serialize>(&mut self, log_time_ns: u64, msg: &T) -> Result<()> {
        self.buf.clear();
        encode(msg, &mut self.buf)?;
        let buf = std::mem::take(&mut self.buf);
        let out = self.write_encoded(log_time_ns, &buf);
        self.buf = buf;
        out
    }

    /// Write one message already encoded as JSON (by [`encode`], e.g. on another thread).
    pub fn write_encoded(&mut self, log_time_ns: u64, json: &[u8]) -> Result<()> {
        let header = mcap::records::MessageHeader {
            channel_id: self.channel,
            sequence: self.sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.mcap
            .write_to_known_channel(&header, json)
            .map_err(|e| mcap_failure(&self.target, "write", e))
    }

    /// Add a metadata record `name` (e.g. `dhcal.gaps`, written after the messages, when the
    /// counts are known).
    pub fn write_metadata(&mut self, name: &str, metadata: BTreeMap<String, String>) -> Result<()> {
        self.mcap
            .write_metadata(&mcap::records::Metadata {
                name: name.to_string(),
                metadata,
            })
            .map_err(|e| mcap_failure(&self.target, "write", e))
    }

    /// Write the summary and return the sink.
    pub fn finish(mut self) -> Result<W> {
        self.mcap
            .finish()
            .map_err(|e| mcap_failure(&self.target, "finish", e))?;
        Ok(self.mcap.into_inner())
    }
}

/// Create `path` atomically and start a stream in it; call [`StreamWriter::finish`] then
/// [`AtomicFile::commit`].
pub fn create_file(
    path: &Path,
    stream: Stream,
    metadata: &BTreeMap<String, String>,
    provenance: &Provenance,
) -> Result<StreamWriter<AtomicFile>> {
    if path.as_os_str() == "-" {
        return Err(Error::usage(
            "an MCAP output must be a file (the format needs to seek back to its summary)",
        ));
    }
    let f = AtomicFile::create(path)?;
    StreamWriter::new(f, &path.display().to_string(), stream, metadata, provenance)
}

/// A byte source that counts what the MCAP reader has taken from it, so that an error can say
/// where in the file it was found.
pub struct Counting<R> {
    inner: R,
    taken: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

impl<R: Read> Read for Counting<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.taken
            .fetch_add(n as u64, std::sync::atomic::Ordering::Relaxed);
        Ok(n)
    }
}

/// Reads one stream out of an MCAP file, message by message. Every chunk's CRC is checked
/// before any of its messages is given out (and the data and summary sections' CRCs), so a
/// damaged artefact is refused naming the chunk's place in the file instead of read as data.
pub struct StreamReader<R: Read, T> {
    inner: mcap::io::MessageReader<Counting<R>>,
    taken: std::sync::Arc<std::sync::atomic::AtomicU64>,
    file: String,
    stream: Stream,
    metadata: BTreeMap<String, String>,
    pending: Option<(u64, T)>,
}

impl<T: DeserializeOwned> StreamReader<BufReader<File>, T> {
    /// Open `path` (`-` is not supported for MCAP) and read up to its first message of `stream`,
    /// checking the channel's schema name, so the stream metadata is known at once.
    pub fn open(path: &Path, stream: Stream) -> Result<Self> {
        let f = File::open(path).map_err(|e| Error::io(path, e))?;
        Self::new(
            BufReader::with_capacity(1 << 16, f),
            &path.display().to_string(),
            stream,
        )
    }
}

impl<R: Read, T: DeserializeOwned> StreamReader<R, T> {
    /// Read from any byte source; `file` names it in errors.
    pub fn new(source: R, file: &str, stream: Stream) -> Result<Self> {
        let taken = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let options = mcap::sans_io::LinearReaderOptions::default()
            .with_prevalidate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true);
        let source = Counting {
            inner: source,
            taken: taken.clone(),
        };
        let mut r = StreamReader {
            inner: mcap::io::MessageReader::new_with_options(source, options),
            taken,
            file: file.to_string(),
            stream,
            metadata: BTreeMap::new(),
            pending: None,
        };
        r.pending = r.next_message()?;
        if r.pending.is_none() {
            return Err(Error::input(
                file,
                format!("channel {}", stream.topic()),
                "no message on this channel; expected at least one sample",
            ));
        }
        Ok(r)
    }

    /// The channel metadata (stream-level facts such as `markers`, `joints`, `rate_hz`).
    pub fn metadata(&self) -> &BTreeMap<String, String> {
        &self.metadata
    }

    /// A JSON-array metadata field decoded as a list of names.
    pub fn names(&self, key: &str) -> Result<Vec<String>> {
        let raw = self.metadata.get(key).ok_or_else(|| {
            Error::input(
                &self.file,
                format!("channel {} metadata", self.stream.topic()),
                format!("missing field {key:?}; expected a JSON array of names"),
            )
        })?;
        serde_json::from_str(raw).map_err(|e| {
            Error::input(
                &self.file,
                format!("channel {} metadata field {key}", self.stream.topic()),
                format!("expected a JSON array of names: {e}"),
            )
        })
    }

    fn next_message(&mut self) -> Result<Option<(u64, T)>> {
        for m in self.inner.by_ref() {
            let m = m.map_err(|e| {
                let at = self.taken.load(std::sync::atomic::Ordering::Relaxed);
                match e {
                    mcap::McapError::BadChunkCrc { saved, calculated } => Error::input(
                        &self.file,
                        format!("the chunk ending at byte {at}"),
                        format!(
                            "chunk CRC 0x{calculated:08x}, its header says 0x{saved:08x}: the chunk is corrupt"
                        ),
                    ),
                    mcap::McapError::DecompressionError(why) => Error::input(
                        &self.file,
                        format!("the chunk ending at byte {at}"),
                        format!("the chunk does not decompress ({why}): the chunk is corrupt"),
                    ),
                    e => Error::input(
                        &self.file,
                        format!("the record ending at byte {at}"),
                        format!("not a readable MCAP file: {e}"),
                    ),
                }
            })?;
            if m.channel.topic != self.stream.topic() {
                continue;
            }
            if self.metadata.is_empty() {
                let schema = m
                    .channel
                    .schema
                    .as_ref()
                    .map(|s| s.name.clone())
                    .unwrap_or_default();
                if schema != self.stream.schema_name() {
                    return Err(crate::artefact::schema_mismatch(
                        &self.file,
                        &schema,
                        self.stream.schema_name(),
                    ));
                }
                self.metadata = m.channel.metadata.clone();
                // Never empty after this, so the check above runs once.
                self.metadata
                    .entry("topic".into())
                    .or_insert_with(|| m.channel.topic.clone());
            }
            let msg: T = serde_json::from_slice(&m.data).map_err(|e| {
                Error::input(
                    &self.file,
                    format!(
                        "message {} on {} (log_time {} ns)",
                        m.sequence,
                        self.stream.topic(),
                        m.log_time
                    ),
                    format!("expected a {} message: {e}", self.stream.schema_name()),
                )
            })?;
            return Ok(Some((m.log_time, msg)));
        }
        Ok(None)
    }
}

impl<R: Read, T: DeserializeOwned> Iterator for StreamReader<R, T> {
    type Item = Result<(u64, T)>;

    fn next(&mut self) -> Option<Self::Item> {
        if let Some(p) = self.pending.take() {
            return Some(Ok(p));
        }
        self.next_message().transpose()
    }
}

/// The `dhcal` metadata record of an MCAP file (schema tag and provenance), read from the whole
/// file. Meant for tests and reports, not for streaming.
pub fn read_dhcal_metadata(path: &Path) -> Result<BTreeMap<String, String>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let mut r = mcap::read::LinearReader::new(&bytes)
        .map_err(|e| Error::input(path, "byte 0", format!("not an MCAP file: {e}")))?;
    for rec in r.by_ref() {
        let rec = rec.map_err(|e| Error::input(path, "record", format!("not a readable MCAP file: {e}")))?;
        if let mcap::records::Record::Metadata(m) = rec {
            if m.name == "dhcal" {
                return Ok(m.metadata);
            }
        }
    }
    Err(Error::input(path, "metadata", "no `dhcal` metadata record"))
}

/// An MCAP writer's failure on `target`, with the operating system's reason when it is one
/// (`McapError::Io` alone prints only "I/O error from writing, or reading a compression
/// stream", losing e.g. "No space left on device").
fn mcap_failure(target: &str, what: &str, e: mcap::McapError) -> Error {
    match e {
        mcap::McapError::Io(io) => {
            let why = format!("cannot {what} MCAP: {io}");
            Error::output(target, std::io::Error::new(io.kind(), why))
        }
        other => Error::Failed(format!("{target}: cannot {what} MCAP: {other}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_write_failure_keeps_the_operating_systems_reason() {
        let io = std::io::Error::other("No space left on device (os error 28)");
        let e = mcap_failure("full/x.mcap", "write", mcap::McapError::Io(io)).to_string();
        assert_eq!(
            e,
            "full/x.mcap: cannot write MCAP: No space left on device (os error 28)"
        );
    }

    #[test]
    fn round_trip_streams() {
        let dir = std::env::temp_dir().join(format!("dhcal-mcap-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("j.mcap");
        let meta = BTreeMap::from([("joints".to_string(), "[\"j1\",\"j2\"]".to_string())]);
        let prov = Provenance::new("test");
        let write = || {
            let mut w = create_file(&path, Stream::Joints, &meta, &prov).unwrap();
            for k in 0..1000u64 {
                let m = JointMsg {
                    time_s: k as f64 * 0.01,
                    joints_rad: vec![k as f64, -(k as f64)],
                    counts: None,
                };
                w.write(time_ns(m.time_s), &m).unwrap();
            }
            w.finish().unwrap().commit().unwrap();
        };
        write();
        let bytes1 = std::fs::read(&path).unwrap();
        let r: StreamReader<_, JointMsg> = StreamReader::open(&path, Stream::Joints).unwrap();
        assert_eq!(r.names("joints").unwrap(), vec!["j1", "j2"]);
        let all: Vec<_> = r.collect::<Result<Vec<_>>>().unwrap();
        assert_eq!(all.len(), 1000);
        assert_eq!(all[10].0, 100_000_000);
        assert_eq!(all[10].1.joints_rad, vec![10.0, -10.0]);
        // The wrong stream is refused with the schema message.
        let e = StreamReader::<_, MarkerMsg>::open(&path, Stream::Markers)
            .err()
            .unwrap();
        assert_eq!(e.exit_code(), 2);
        let md = read_dhcal_metadata(&path).unwrap();
        assert_eq!(md["schema"], "dhcal.joints/1");
        let back: Provenance = serde_json::from_str(&md["provenance"]).unwrap();
        assert_eq!(back, prov);
        // Deterministic bytes.
        write();
        assert_eq!(bytes1, std::fs::read(&path).unwrap());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn setpoints_stream_names_its_schema() {
        // The third stream follows the same convention: its topic, the schema name that the
        // `dhcal` metadata record repeats, and the shipped JSON Schema of one message.
        let st = Stream::Setpoints;
        assert_eq!(st.topic(), "/setpoints");
        assert_eq!(st.schema_name(), "dhcal.setpoint/1");
        let schema: serde_json::Value = serde_json::from_slice(st.json_schema()).unwrap();
        assert_eq!(schema["$id"], "dhcal.setpoint/1");
    }
}
