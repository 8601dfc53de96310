//! ROS 2 bags in MCAP, read in pure Rust (no ROS install): a listing of what a file holds (for
//! `--list`), a stream of rigid-body poses from `tf2_msgs/msg/TFMessage` (`/tf`, `/tf_static`),
//! `geometry_msgs/msg/TransformStamped` and `geometry_msgs/msg/PoseStamped` topics (a
//! vicon_bridge-style tracker publishes one of these per tracked object; also
//! `PoseWithCovarianceStamped` and `nav_msgs/msg/Odometry`, whose covariances and twist are
//! dropped), and a stream of
//! `sensor_msgs/msg/JointState` samples.
//!
//! The file is read front to back with the `mcap` crate's sans-I/O linear reader (its `zstd` and
//! `lz4` features decompress chunks), so memory is bounded by the largest chunk, never by the
//! file length, and a pipe works as well as a file. Messages are decoded from CDR (the ROS 2
//! wire format: a 4-byte encapsulation header, little- or big-endian, then the fields aligned to
//! their size) with the `cdr-encoding` crate into the serde structs of [`msg`], which are public
//! so tests and the simulator can write bags of their own ([`encode_cdr`]).
//!
//! Errors name the file and the record (`record N`, counting the MCAP records read, those inside
//! chunks included), with the topic and log time when a message fails to decode.

use std::collections::{HashMap, VecDeque};
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::Path;

use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Largest MCAP record (or chunk) accepted: a bound on memory for a corrupt length field.
const MAX_RECORD_BYTES: usize = 512 << 20;

/// ROS 2 message types as CDR-encoded structs (field order is the wire order).
pub mod msg {
    use serde::{Deserialize, Serialize};

    /// `builtin_interfaces/msg/Time`.
    #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
    pub struct Time {
        pub sec: i32,
        pub nanosec: u32,
    }

    impl Time {
        /// Nanoseconds since the clock's epoch.
        pub fn ns(&self) -> i64 {
            self.sec as i64 * 1_000_000_000 + self.nanosec as i64
        }
    }

    /// `std_msgs/msg/Header`.
    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    pub struct Header {
        pub stamp: Time,
        pub frame_id: String,
    }

    /// `geometry_msgs/msg/Vector3` (also `Point`: the same wire layout).
    #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
    pub struct Vector3 {
        pub x: f64,
        pub y: f64,
        pub z: f64,
    }

    /// `geometry_msgs/msg/Quaternion`.
    #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
    pub struct Quaternion {
        pub x: f64,
        pub y: f64,
        pub z: f64,
        pub w: f64,
    }

    /// `geometry_msgs/msg/Transform`.
    #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
    pub struct Transform {
        pub translation: Vector3,
        pub rotation: Quaternion,
    }

    /// `geometry_msgs/msg/TransformStamped`.
    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    pub struct TransformStamped {
        pub header: Header,
        pub child_frame_id: String,
        pub transform: Transform,
    }

    /// `tf2_msgs/msg/TFMessage`.
    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    pub struct TFMessage {
        pub transforms: Vec<TransformStamped>,
    }

    /// `geometry_msgs/msg/Pose`.
    #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
    pub struct Pose {
        pub position: Vector3,
        pub orientation: Quaternion,
    }

    /// `geometry_msgs/msg/PoseStamped`.
    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    pub struct PoseStamped {
        pub header: Header,
        pub pose: Pose,
    }

    /// A row-major 6x6 covariance (`float64[36]`: a fixed array, no length on the wire; serde
    /// arrays stop at 32 elements, so it is two halves).
    pub type Covariance = ([f64; 18], [f64; 18]);

    /// `geometry_msgs/msg/PoseWithCovariance`.
    #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
    pub struct PoseWithCovariance {
        pub pose: Pose,
        pub covariance: Covariance,
    }

    /// `geometry_msgs/msg/PoseWithCovarianceStamped`.
    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    pub struct PoseWithCovarianceStamped {
        pub header: Header,
        pub pose: PoseWithCovariance,
    }

    /// `geometry_msgs/msg/Twist`.
    #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
    pub struct Twist {
        pub linear: Vector3,
        pub angular: Vector3,
    }

    /// `geometry_msgs/msg/TwistWithCovariance`.
    #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
    pub struct TwistWithCovariance {
        pub twist: Twist,
        pub covariance: Covariance,
    }

    /// `nav_msgs/msg/Odometry`.
    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    pub struct Odometry {
        pub header: Header,
        pub child_frame_id: String,
        pub pose: PoseWithCovariance,
        pub twist: TwistWithCovariance,
    }

    /// `sensor_msgs/msg/JointState`.
    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    pub struct JointState {
        pub header: Header,
        pub name: Vec<String>,
        pub position: Vec<f64>,
        pub velocity: Vec<f64>,
        pub effort: Vec<f64>,
    }
}

/// ROS 2 type names of the pose-bearing messages.
pub const TF_MESSAGE: &str = "tf2_msgs/msg/TFMessage";
/// See [`TF_MESSAGE`].
pub const TRANSFORM_STAMPED: &str = "geometry_msgs/msg/TransformStamped";
/// See [`TF_MESSAGE`].
pub const POSE_STAMPED: &str = "geometry_msgs/msg/PoseStamped";
/// See [`TF_MESSAGE`].
pub const POSE_WITH_COVARIANCE_STAMPED: &str = "geometry_msgs/msg/PoseWithCovarianceStamped";
/// See [`TF_MESSAGE`].
pub const ODOMETRY: &str = "nav_msgs/msg/Odometry";
/// The types [`PoseReader`] takes when no topic is named: the rigid-body pose streams of a
/// tracker and tf (odometry and localisation estimates are left out unless named).
pub const DEFAULT_POSE_TYPES: &[&str] = &[TF_MESSAGE, TRANSFORM_STAMPED, POSE_STAMPED];
/// Every type [`PoseReader`] reads.
pub const POSE_TYPES: &[&str] = &[
    TF_MESSAGE,
    TRANSFORM_STAMPED,
    POSE_STAMPED,
    POSE_WITH_COVARIANCE_STAMPED,
    ODOMETRY,
];
/// ROS 2 type name of joint states.
pub const JOINT_STATE: &str = "sensor_msgs/msg/JointState";

/// Whether `topic` is a static-transform topic: `/tf_static`, or `tf_static` under a namespace
/// (`/robot1/tf_static`). tf2 publishes there once, latched, the transforms that never change
/// (often stamped 0), so they are not samples of a moving body.
pub fn is_static_tf_topic(topic: &str) -> bool {
    topic.rsplit('/').next() == Some("tf_static")
}

/// Encode a message as ROS 2 CDR (little-endian encapsulation header, then the fields).
pub fn encode_cdr<T: Serialize>(value: &T) -> Result<Vec<u8>> {
    let body = cdr_encoding::to_vec::<T, byteorder::LittleEndian>(value)
        .map_err(|e| Error::Failed(format!("CDR encoding failed: {e}")))?;
    let mut out = vec![0, 1, 0, 0];
    out.extend(body);
    Ok(out)
}

/// Decode a ROS 2 CDR message (encapsulation header first).
pub fn decode_cdr<'de, T: Deserialize<'de>>(bytes: &'de [u8]) -> std::result::Result<T, String> {
    if bytes.len() < 4 {
        return Err(format!(
            "{} bytes: expected a CDR message (4-byte encapsulation header, then the fields)",
            bytes.len()
        ));
    }
    let body = &bytes[4..];
    let decoded = match (bytes[0], bytes[1]) {
        (0, 1) => cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body),
        (0, 0) => cdr_encoding::from_bytes::<T, byteorder::BigEndian>(body),
        (a, b) => {
            return Err(format!(
            "CDR encapsulation 0x{a:02x}{b:02x}: expected 0x0001 (CDR little-endian) or 0x0000 (big-endian)"
        ))
        }
    };
    decoded
        .map(|(v, _)| v)
        .map_err(|e| format!("CDR decoding failed: {e}"))
}

/// One topic of a bag, for `--list`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicInfo {
    /// Topic name, e.g. `/tf`.
    pub topic: String,
    /// Message type, e.g. `tf2_msgs/msg/TFMessage` (empty for a channel without schema).
    pub schema_name: String,
    /// Schema encoding, e.g. `ros2msg`.
    pub schema_encoding: String,
    /// Message encoding, e.g. `cdr`.
    pub message_encoding: String,
    /// Messages on the topic.
    pub messages: u64,
    /// First and last log time in ns, when there are messages.
    pub log_time_range_ns: Option<(u64, u64)>,
}

/// One rigid-body pose from a bag.
#[derive(Debug, Clone, PartialEq)]
pub struct RigidPose {
    /// The message's header stamp in ns (the sample time; sim time in simulated bags).
    pub time_ns: i64,
    /// The MCAP log time in ns (when the recorder received it).
    pub log_time_ns: u64,
    /// The MCAP record the message came in (`record N` as in this reader's errors: the records
    /// read so far, those inside chunks included). The transforms of one `TFMessage` share it.
    pub record: u64,
    /// The topic it came on.
    pub topic: String,
    /// The parent frame (`header.frame_id`).
    pub frame_id: String,
    /// The body: `child_frame_id` of a transform or an odometry message, the topic name for a
    /// `PoseStamped` or `PoseWithCovarianceStamped`.
    pub body: String,
    /// Translation of the body in the parent frame, metres.
    pub translation_m: [f64; 3],
    /// Rotation of the body in the parent frame as a quaternion `[x, y, z, w]` (ROS order).
    pub rotation_xyzw: [f64; 4],
}

/// One joint-state sample from a bag.
#[derive(Debug, Clone, PartialEq)]
pub struct JointSample {
    /// The header stamp in ns.
    pub time_ns: i64,
    /// The MCAP log time in ns.
    pub log_time_ns: u64,
    /// The MCAP record the message came in (as [`RigidPose::record`]).
    pub record: u64,
    /// The topic it came on.
    pub topic: String,
    /// Joint names, as published.
    pub names: Vec<String>,
    /// Joint positions (rad for revolute, m for prismatic joints), one per name.
    pub positions: Vec<f64>,
}

#[derive(Debug, Clone)]
struct ChannelInfo {
    topic: String,
    schema_name: String,
    schema_encoding: String,
    message_encoding: String,
    /// Whether the caller takes this channel's messages.
    taken: bool,
}

/// What the records read so far have defined, and how many there were.
struct Records {
    file: String,
    records: u64,
    schemas: HashMap<u16, (String, String)>,
    channels: HashMap<u16, ChannelInfo>,
}

impl Records {
    fn err(&self, message: impl Into<String>) -> Error {
        Error::input(&self.file, format!("record {}", self.records), message)
    }

    /// Take in one (non-chunk) record; a message of a taken channel goes to `on_message`.
    fn handle<T>(
        &mut self,
        opcode: u8,
        data: &[u8],
        on_channel: &mut impl FnMut(&ChannelInfo) -> std::result::Result<bool, String>,
        on_message: &mut impl FnMut(&ChannelInfo, u64, &[u8]) -> std::result::Result<Step<T>, String>,
    ) -> std::result::Result<Option<T>, String> {
        self.records += 1;
        match opcode {
            OP_SCHEMA => {
                let mut f = Fields::new(data, "schema");
                let id = f.u16()?;
                let name = f.string()?;
                let encoding = f.string()?;
                self.schemas.insert(id, (name, encoding));
            }
            OP_CHANNEL => {
                let mut f = Fields::new(data, "channel");
                let id = f.u16()?;
                let schema_id = f.u16()?;
                let topic = f.string()?;
                let message_encoding = f.string()?;
                let (schema_name, schema_encoding) = match self.schemas.get(&schema_id) {
                    Some(s) => s.clone(),
                    None if schema_id == 0 => Default::default(),
                    None => {
                        return Err(format!(
                            "channel {id} ({topic}) names schema {schema_id}, which no earlier record defines"
                        ))
                    }
                };
                let mut info = ChannelInfo {
                    topic,
                    schema_name,
                    schema_encoding,
                    message_encoding,
                    taken: false,
                };
                info.taken = on_channel(&info)?;
                self.channels.insert(id, info);
            }
            OP_MESSAGE => {
                let mut f = Fields::new(data, "message");
                let channel_id = f.u16()?;
                let _sequence = f.u32()?;
                let log_time = f.u64()?;
                let _publish_time = f.u64()?;
                let body = f.rest();
                let Some(info) = self.channels.get(&channel_id) else {
                    return Err(format!(
                        "message on channel {channel_id}, which no earlier record defines"
                    ));
                };
                if info.taken {
                    return match on_message(info, log_time, body) {
                        Ok(Step::Item(t)) => Ok(Some(t)),
                        Ok(Step::Skip) => Ok(None),
                        Err(m) => Err(format!("{} at log time {log_time} ns: {m}", info.topic)),
                    };
                }
            }
            // Header, footer, indexes, statistics, metadata, attachments: not needed here.
            _ => {}
        }
        Ok(None)
    }
}

/// MCAP opcodes this reader looks inside.
const OP_SCHEMA: u8 = 0x03;
const OP_CHANNEL: u8 = 0x04;
const OP_MESSAGE: u8 = 0x05;
const OP_CHUNK: u8 = 0x06;

/// Little-endian fields of one MCAP record, every length checked against the record (the
/// `mcap` crate's record parser reserves a string's declared length before reading it, so a
/// corrupt length of 4 GB in a 100-byte record would abort the process).
struct Fields<'a> {
    data: &'a [u8],
    pos: usize,
    what: &'static str,
}

impl<'a> Fields<'a> {
    fn new(data: &'a [u8], what: &'static str) -> Self {
        Fields { data, pos: 0, what }
    }

    fn take(&mut self, n: u64) -> std::result::Result<&'a [u8], String> {
        let left = (self.data.len() - self.pos) as u64;
        if n > left {
            return Err(format!(
                "{} record: a field of {n} bytes at byte {} runs past the record's {} bytes",
                self.what,
                self.pos,
                self.data.len()
            ));
        }
        let out = &self.data[self.pos..self.pos + n as usize];
        self.pos += n as usize;
        Ok(out)
    }

    fn u16(&mut self) -> std::result::Result<u16, String> {
        let b = self.take(2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }

    fn u32(&mut self) -> std::result::Result<u32, String> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    fn u64(&mut self) -> std::result::Result<u64, String> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }

    fn string(&mut self) -> std::result::Result<String, String> {
        let n = self.u32()?;
        let b = self.take(n as u64)?;
        String::from_utf8(b.to_vec()).map_err(|_| format!("{} record: a string that is not UTF-8", self.what))
    }

    fn rest(&mut self) -> &'a [u8] {
        let out = &self.data[self.pos..];
        self.pos = self.data.len();
        out
    }
}

/// A chunk record's header fields and its (compressed) records.
struct ChunkFields<'a> {
    uncompressed_size: u64,
    uncompressed_crc: u32,
    compression: String,
    records: &'a [u8],
}

fn chunk_fields(data: &[u8]) -> std::result::Result<ChunkFields<'_>, String> {
    let mut f = Fields::new(data, "chunk");
    let _start = f.u64()?;
    let _end = f.u64()?;
    let uncompressed_size = f.u64()?;
    let uncompressed_crc = f.u32()?;
    let compression = f.string()?;
    let len = f.u64()?;
    let records = f.take(len)?;
    Ok(ChunkFields {
        uncompressed_size,
        uncompressed_crc,
        compression,
        records,
    })
}

/// The records of a chunk, decompressed and checked against the chunk header.
fn decode_chunk(header: &ChunkFields<'_>) -> std::result::Result<Vec<u8>, String> {
    let data = header.records;
    let want = header.uncompressed_size;
    if want > MAX_RECORD_BYTES as u64 {
        return Err(format!(
            "chunk of {want} bytes uncompressed: expected at most {MAX_RECORD_BYTES}"
        ));
    }
    let mut out = Vec::new();
    let read = match header.compression.as_str() {
        "" => {
            out.extend_from_slice(data);
            Ok(())
        }
        "zstd" => zstd::stream::read::Decoder::new(data)
            .and_then(|d| d.take(want + 1).read_to_end(&mut out).map(|_| ())),
        "lz4" => lz4::Decoder::new(data).and_then(|d| d.take(want + 1).read_to_end(&mut out).map(|_| ())),
        other => return Err(format!("chunk compression {other:?}: expected zstd, lz4 or none")),
    };
    read.map_err(|e| format!("{} chunk does not decompress: {e}", header.compression))?;
    if out.len() as u64 != want {
        return Err(format!(
            "chunk holds {} bytes uncompressed, its header says {want}",
            out.len()
        ));
    }
    if header.uncompressed_crc != 0 {
        let crc = crc32fast::hash(&out);
        if crc != header.uncompressed_crc {
            return Err(format!(
                "chunk CRC 0x{crc:08x}, its header says 0x{:08x}: the chunk is corrupt",
                header.uncompressed_crc
            ));
        }
    }
    Ok(out)
}

/// The records of an MCAP file in order, from any reader. The `mcap` crate's linear reader
/// splits the file into records (magic, opcode, length); the records and chunks are opened
/// here, every length checked (the crate's chunk walker subtracts past zero on a record longer
/// than its chunk, and its record parser allocates a string's declared length up front).
struct McapStream<R: Read> {
    reader: R,
    lr: LinearReader,
    st: Records,
    /// The decompressed records of the current chunk, and the offset of the next one.
    chunk: Vec<u8>,
    chunk_pos: usize,
    /// Bytes read from the input so far.
    bytes: u64,
    done: bool,
}

/// What a record gave the caller.
enum Step<T> {
    Item(T),
    Skip,
}

impl<R: Read> McapStream<R> {
    fn new(file: &str, reader: R) -> Self {
        McapStream {
            reader,
            lr: LinearReader::new_with_options(
                LinearReaderOptions::default()
                    .with_record_length_limit(MAX_RECORD_BYTES)
                    .with_emit_chunks(true),
            ),
            st: Records {
                file: file.to_string(),
                records: 0,
                schemas: HashMap::new(),
                channels: HashMap::new(),
            },
            chunk: Vec::new(),
            chunk_pos: 0,
            bytes: 0,
            done: false,
        }
    }

    fn err(&self, message: impl Into<String>) -> Error {
        self.st.err(message)
    }

    fn fail<T>(&mut self, message: String) -> Result<T> {
        self.done = true;
        Err(self.st.err(message))
    }

    /// Advance to the next message `on_message` turns into an item; channels and schemas are
    /// recorded on the way. `on_channel` sees each channel first and says whether its messages
    /// are taken (or refuses it); `on_message` sees only the taken ones.
    fn next_with<T>(
        &mut self,
        mut on_channel: impl FnMut(&ChannelInfo) -> std::result::Result<bool, String>,
        mut on_message: impl FnMut(&ChannelInfo, u64, &[u8]) -> std::result::Result<Step<T>, String>,
    ) -> Result<Option<T>> {
        if self.done {
            return Ok(None);
        }
        loop {
            // First the rest of the current chunk.
            if self.chunk_pos < self.chunk.len() {
                let rest = &self.chunk[self.chunk_pos..];
                if rest.len() < 9 {
                    let m = format!(
                        "a chunk ends {} bytes into a record header: expected 9",
                        rest.len()
                    );
                    return self.fail(m);
                }
                let opcode = rest[0];
                let len = u64::from_le_bytes(rest[1..9].try_into().unwrap_or([0; 8]));
                if len > (rest.len() - 9) as u64 {
                    let m = format!(
                        "a record of {len} bytes runs past the end of its chunk ({} bytes left)",
                        rest.len() - 9
                    );
                    return self.fail(m);
                }
                let data = &rest[9..9 + len as usize];
                self.chunk_pos += 9 + len as usize;
                match self.st.handle(opcode, data, &mut on_channel, &mut on_message) {
                    Ok(Some(t)) => return Ok(Some(t)),
                    Ok(None) => continue,
                    Err(m) => return self.fail(m),
                }
            }
            self.chunk.clear();
            self.chunk_pos = 0;
            let event = match self.lr.next_event() {
                None => {
                    self.done = true;
                    return Ok(None);
                }
                Some(Err(e)) => {
                    self.done = true;
                    let records = self.st.records + 1;
                    return Err(Error::input(
                        &self.st.file,
                        format!("record {records}"),
                        format!("{e}: expected a complete MCAP file (is it truncated?)"),
                    ));
                }
                Some(Ok(ev)) => ev,
            };
            match event {
                LinearReadEvent::ReadRequest(need) => {
                    // At most 1 MiB at a time: the buffer grows with the bytes that really
                    // arrive, not with a (perhaps corrupt) record length.
                    let buf = self.lr.insert(need.min(1 << 20));
                    let n = loop {
                        match self.reader.read(buf) {
                            Ok(n) => break n,
                            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                            Err(e) => {
                                self.done = true;
                                return Err(Error::io(&self.st.file, e));
                            }
                        }
                    };
                    self.bytes += n as u64;
                    self.lr.notify_read(n);
                }
                LinearReadEvent::Record { opcode, data } if opcode == OP_CHUNK => {
                    self.st.records += 1;
                    let decoded = chunk_fields(data).and_then(|c| decode_chunk(&c));
                    match decoded {
                        Ok(bytes) => self.chunk = bytes,
                        Err(m) => return self.fail(m),
                    }
                }
                LinearReadEvent::Record { opcode, data } => {
                    match self.st.handle(opcode, data, &mut on_channel, &mut on_message) {
                        Ok(Some(t)) => return Ok(Some(t)),
                        Ok(None) => {}
                        Err(m) => return self.fail(m),
                    }
                }
            }
        }
    }
}

fn open_file(path: &Path) -> Result<BufReader<File>> {
    let f = File::open(path).map_err(|e| Error::io(path, e))?;
    Ok(BufReader::with_capacity(1 << 18, f))
}

/// List the topics of a bag with their types and message counts, in channel order (reads the
/// whole file; memory stays bounded).
pub fn list_topics(path: &Path) -> Result<Vec<TopicInfo>> {
    list_topics_from(&path.display().to_string(), open_file(path)?)
}

/// [`list_topics`] on any reader; `file_label` names it in messages.
pub fn list_topics_from<R: Read>(file_label: &str, r: R) -> Result<Vec<TopicInfo>> {
    let mut s = McapStream::new(file_label, r);
    let mut order: Vec<String> = Vec::new();
    let mut topics: HashMap<String, TopicInfo> = HashMap::new();
    let mut on_channel = |c: &ChannelInfo| {
        if !topics.contains_key(&c.topic) {
            order.push(c.topic.clone());
            topics.insert(
                c.topic.clone(),
                TopicInfo {
                    topic: c.topic.clone(),
                    schema_name: c.schema_name.clone(),
                    schema_encoding: c.schema_encoding.clone(),
                    message_encoding: c.message_encoding.clone(),
                    messages: 0,
                    log_time_range_ns: None,
                },
            );
        }
        Ok(true)
    };
    let mut counts: HashMap<String, (u64, u64, u64)> = HashMap::new();
    s.next_with::<()>(&mut on_channel, |c, t, _| {
        let e = counts.entry(c.topic.clone()).or_insert((0, u64::MAX, 0));
        e.0 += 1;
        e.1 = e.1.min(t);
        e.2 = e.2.max(t);
        Ok(Step::Skip)
    })?;
    Ok(order
        .into_iter()
        .filter_map(|t| {
            let mut info = topics.remove(&t)?;
            if let Some(&(n, lo, hi)) = counts.get(&t) {
                info.messages = n;
                info.log_time_range_ns = Some((lo, hi));
            }
            Some(info)
        })
        .collect())
}

/// Which topics a reader takes: the given ones (an error at the end if one never appears), or
/// every topic of a supported type.
struct Selection {
    topics: Vec<String>,
    /// Types a named topic may have.
    types: &'static [&'static str],
    /// Types taken when no topic is named.
    default_types: &'static [&'static str],
    seen: Vec<bool>,
}

impl Selection {
    fn new(topics: &[&str], types: &'static [&'static str], default_types: &'static [&'static str]) -> Self {
        Selection {
            topics: topics.iter().map(|s| s.to_string()).collect(),
            types,
            default_types,
            seen: vec![false; topics.len()],
        }
    }

    /// Whether `c` is taken; an error if it was asked for and has the wrong type or encoding.
    fn check(&mut self, c: &ChannelInfo) -> std::result::Result<bool, String> {
        let asked = self.topics.iter().position(|t| *t == c.topic);
        let typed = self.types.contains(&c.schema_name.as_str());
        if let Some(i) = asked {
            self.seen[i] = true;
            if !typed {
                return Err(format!(
                    "topic {} has type {:?}: expected one of {}",
                    c.topic,
                    c.schema_name,
                    self.types.join(", ")
                ));
            }
        }
        let take = if self.topics.is_empty() {
            self.default_types.contains(&c.schema_name.as_str())
        } else {
            typed && asked.is_some()
        };
        if take && c.message_encoding != "cdr" {
            return Err(format!(
                "topic {} has message encoding {:?}: expected cdr (a ROS 2 bag)",
                c.topic, c.message_encoding
            ));
        }
        Ok(take)
    }

    fn missing(&self) -> Option<String> {
        let missing: Vec<&str> = self
            .topics
            .iter()
            .zip(&self.seen)
            .filter(|(_, s)| !**s)
            .map(|(t, _)| t.as_str())
            .collect();
        (!missing.is_empty()).then(|| format!("topic(s) {} not in the file", missing.join(", ")))
    }
}

/// Streaming reader of rigid-body poses; iterate it. After the first error it ends.
pub struct PoseReader<R: Read> {
    stream: McapStream<R>,
    selection: Selection,
    queue: VecDeque<RigidPose>,
    finished: bool,
}

impl PoseReader<BufReader<File>> {
    /// Open a bag and read the poses of `topics` (every `TFMessage`, `TransformStamped` and
    /// `PoseStamped` topic when `topics` is empty; name `PoseWithCovarianceStamped` and
    /// `Odometry` topics to read those too).
    pub fn open(path: &Path, topics: &[&str]) -> Result<Self> {
        Ok(PoseReader::from_reader(
            &path.display().to_string(),
            open_file(path)?,
            topics,
        ))
    }
}

impl<R: Read> PoseReader<R> {
    /// [`PoseReader::open`] on any reader; `file_label` names it in messages.
    pub fn from_reader(file_label: &str, r: R, topics: &[&str]) -> Self {
        PoseReader {
            stream: McapStream::new(file_label, r),
            selection: Selection::new(topics, POSE_TYPES, DEFAULT_POSE_TYPES),
            queue: VecDeque::new(),
            finished: false,
        }
    }

    /// Bytes read from the input so far (for a progress bar against the file size).
    pub fn bytes_read(&self) -> u64 {
        self.stream.bytes
    }

    fn fill(&mut self) -> Result<bool> {
        let sel = &mut self.selection;
        let queue = &mut self.queue;
        let queued = queue.len();
        let got = self.stream.next_with(
            |c| sel.check(c),
            |c, log_time, data| {
                let pose = |h: &msg::Header, body: &str, t: &msg::Vector3, q: &msg::Quaternion| RigidPose {
                    time_ns: h.stamp.ns(),
                    log_time_ns: log_time,
                    record: 0,
                    topic: c.topic.clone(),
                    frame_id: h.frame_id.clone(),
                    body: body.to_string(),
                    translation_m: [t.x, t.y, t.z],
                    rotation_xyzw: [q.x, q.y, q.z, q.w],
                };
                match c.schema_name.as_str() {
                    TF_MESSAGE => {
                        let m: msg::TFMessage = decode_cdr(data)?;
                        for t in &m.transforms {
                            let tr = &t.transform;
                            queue.push_back(pose(
                                &t.header,
                                &t.child_frame_id,
                                &tr.translation,
                                &tr.rotation,
                            ));
                        }
                    }
                    TRANSFORM_STAMPED => {
                        let t: msg::TransformStamped = decode_cdr(data)?;
                        let tr = &t.transform;
                        queue.push_back(pose(&t.header, &t.child_frame_id, &tr.translation, &tr.rotation));
                    }
                    POSE_WITH_COVARIANCE_STAMPED => {
                        let p: msg::PoseWithCovarianceStamped = decode_cdr(data)?;
                        let q = &p.pose.pose;
                        queue.push_back(pose(&p.header, &c.topic, &q.position, &q.orientation));
                    }
                    ODOMETRY => {
                        let o: msg::Odometry = decode_cdr(data)?;
                        let q = &o.pose.pose;
                        queue.push_back(pose(&o.header, &o.child_frame_id, &q.position, &q.orientation));
                    }
                    _ => {
                        let p: msg::PoseStamped = decode_cdr(data)?;
                        queue.push_back(pose(&p.header, &c.topic, &p.pose.position, &p.pose.orientation));
                    }
                }
                Ok(Step::Item(()))
            },
        )?;
        // The message just taken is the last record read.
        let record = self.stream.st.records;
        self.queue.iter_mut().skip(queued).for_each(|p| p.record = record);
        Ok(got.is_some())
    }
}

impl<R: Read> Iterator for PoseReader<R> {
    type Item = Result<RigidPose>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(p) = self.queue.pop_front() {
                return Some(Ok(p));
            }
            if self.finished {
                return None;
            }
            match self.fill() {
                Ok(true) => {}
                Ok(false) => {
                    self.finished = true;
                    if let Some(m) = self.selection.missing() {
                        return Some(Err(self.stream.err(m)));
                    }
                }
                Err(e) => {
                    self.finished = true;
                    return Some(Err(e));
                }
            }
        }
    }
}

/// Streaming reader of `sensor_msgs/msg/JointState` samples; iterate it. After the first error
/// it ends.
pub struct JointStateReader<R: Read> {
    stream: McapStream<R>,
    selection: Selection,
    finished: bool,
}

impl JointStateReader<BufReader<File>> {
    /// Open a bag and read the joint states of `topics` (every `JointState` topic when empty).
    pub fn open(path: &Path, topics: &[&str]) -> Result<Self> {
        Ok(JointStateReader::from_reader(
            &path.display().to_string(),
            open_file(path)?,
            topics,
        ))
    }
}

impl<R: Read> JointStateReader<R> {
    /// [`JointStateReader::open`] on any reader; `file_label` names it in messages.
    pub fn from_reader(file_label: &str, r: R, topics: &[&str]) -> Self {
        JointStateReader {
            stream: McapStream::new(file_label, r),
            selection: Selection::new(topics, &[JOINT_STATE], &[JOINT_STATE]),
            finished: false,
        }
    }

    /// Bytes read from the input so far (for a progress bar against the file size).
    pub fn bytes_read(&self) -> u64 {
        self.stream.bytes
    }
}

impl<R: Read> Iterator for JointStateReader<R> {
    type Item = Result<JointSample>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.finished {
            return None;
        }
        let sel = &mut self.selection;
        let got = self.stream.next_with(
            |c| sel.check(c),
            |c, log_time, data| {
                let m: msg::JointState = decode_cdr(data)?;
                if m.position.len() != m.name.len() {
                    return Err(format!(
                        "{} joint names but {} positions: expected one position per name",
                        m.name.len(),
                        m.position.len()
                    ));
                }
                Ok(Step::Item(JointSample {
                    time_ns: m.header.stamp.ns(),
                    log_time_ns: log_time,
                    record: 0,
                    topic: c.topic.clone(),
                    names: m.name,
                    positions: m.position,
                }))
            },
        );
        match got {
            Ok(Some(mut s)) => {
                s.record = self.stream.st.records;
                Some(Ok(s))
            }
            Ok(None) => {
                self.finished = true;
                self.selection.missing().map(|m| Err(self.stream.err(m)))
            }
            Err(e) => {
                self.finished = true;
                Some(Err(e))
            }
        }
    }
}
