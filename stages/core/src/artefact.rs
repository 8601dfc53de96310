//! Artefact plumbing shared by every stage: reading inputs (`-` is stdin), checking the
//! `schema` tag before anything else, decoding JSON with the path of the offending field in the
//! error, provenance (stage, version, sha256 of every input, parameters; never a clock or an
//! absolute path), and atomic output (temporary file in the target's directory, then rename),
//! which also refuses to overwrite any input.

use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::path::Path;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use sha2::{Digest, Sha256};

use crate::error::{Error, Result};

/// The error for a document whose `schema` is not the one a reader understands.
pub fn schema_mismatch(file: &str, got: &str, expected: &str) -> Error {
    let (exp_kind, exp_major) = expected.split_once('/').unwrap_or((expected, ""));
    let message = match got.split_once('/') {
        Some((kind, major)) if kind == exp_kind => format!(
            "{kind} major version {major} is not supported (this dhcal reads {exp_kind}/{exp_major}); \
             convert the file or use a dhcal that reads it"
        ),
        _ => format!("unknown artefact kind {got:?}: expected {expected:?}"),
    };
    Error::input(file, "field schema", message)
}

/// Read a whole input file (`-` = stdin).
pub fn read_input(path: &Path) -> Result<Vec<u8>> {
    let mut buf = Vec::new();
    if path.as_os_str() == "-" {
        std::io::stdin()
            .read_to_end(&mut buf)
            .map_err(|e| Error::io("<stdin>", e))?;
    } else {
        buf = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    }
    Ok(buf)
}

/// A whole input file in memory: a large one in an anonymous mapping advised for huge pages
/// (see [`read_input_large`]), a small one (or stdin) in a vector.
pub enum InputBytes {
    Small(Vec<u8>),
    Large { map: memmap2::MmapMut, len: usize },
}

impl std::ops::Deref for InputBytes {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        match self {
            InputBytes::Small(v) => v,
            InputBytes::Large { map, len } => &map[..*len],
        }
    }
}

/// Files from this size on are read into a huge-page mapping.
const LARGE_INPUT: u64 = 4 << 20;

/// [`read_input`] for inputs that may be large (a big observations file): from `LARGE_INPUT`
/// bytes on, the file is read into an anonymous mapping advised for transparent huge pages,
/// where the kernel can back it with 2 MiB pages: the read then faults a few times instead of
/// once per 4 KiB, a third of its time on a 17 MB file. The advice is only a hint (ignored
/// where unsupported); a file that changes size while it is read is read again whole.
pub fn read_input_large(path: &Path) -> Result<InputBytes> {
    read_large(path, false).map(|(bytes, _)| bytes)
}

/// [`read_input_large`], with the input's sha256 begun on a second core while the file is read
/// (the read copies on one core only): a large file is read in `READ_PIECE` pieces, each handed
/// to a hashing thread as soon as it is in, which stops where the read ends. The caller finishes
/// the digest when it likes with [`PartialDigest::finish`] on the same bytes; a small input, or
/// one read again because it changed, has nothing hashed yet.
pub fn read_input_large_hashing(path: &Path) -> Result<(InputBytes, PartialDigest)> {
    read_large(path, true)
}

/// Bytes per read of [`read_input_large_hashing`], and what its hashing thread takes at a time.
const READ_PIECE: usize = 1 << 20;

/// A sha256 over a prefix of an input's bytes: what [`read_input_large_hashing`] hashed while it
/// read.
#[derive(Clone)]
pub struct PartialDigest {
    state: Sha256,
    done: usize,
}

impl Default for PartialDigest {
    fn default() -> Self {
        PartialDigest {
            state: Sha256::new(),
            done: 0,
        }
    }
}

impl PartialDigest {
    /// Bytes hashed so far (a prefix of the input).
    pub fn hashed(&self) -> usize {
        self.done
    }

    /// The sha256 (lowercase hex, as [`sha256_hex`]) of `bytes`, which must be the bytes this
    /// digest was begun on: the prefix already hashed is skipped.
    pub fn finish(mut self, bytes: &[u8]) -> String {
        self.state.update(&bytes[self.done..]);
        self.state.finalize().iter().map(|b| format!("{b:02x}")).collect()
    }
}

fn read_large(path: &Path, hash: bool) -> Result<(InputBytes, PartialDigest)> {
    let none = PartialDigest::default;
    if path.as_os_str() == "-" {
        return Ok((InputBytes::Small(read_input(path)?), none()));
    }
    let mut file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let len = file.metadata().map_err(|e| Error::io(path, e))?.len();
    if len < LARGE_INPUT || usize::try_from(len).is_err() {
        let mut buf = Vec::new();
        file.read_to_end(&mut buf).map_err(|e| Error::io(path, e))?;
        return Ok((InputBytes::Small(buf), none()));
    }
    let len = len as usize;
    let mut map = memmap2::MmapOptions::new()
        .len(len)
        .map_anon()
        .map_err(|e| Error::io(path, e))?;
    let _ = map.advise(memmap2::Advice::HugePage);
    // Exactly `len` bytes, or the file changed under us: read it again the plain way.
    let (read, digest) = if hash {
        read_hashing(&mut file, &mut map[..len])
    } else {
        (file.read_exact(&mut map[..len]), none())
    };
    match read {
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
            return Ok((InputBytes::Small(read_input(path)?), none()))
        }
        r => r.map_err(|e| Error::io(path, e))?,
    }
    let mut more = [0u8; 1];
    if file.read(&mut more).map_err(|e| Error::io(path, e))? != 0 {
        return Ok((InputBytes::Small(read_input(path)?), none()));
    }
    Ok((InputBytes::Large { map, len }, digest))
}

/// Fill `buf` from `file` piece by piece while a scoped thread hashes the pieces already in; the
/// hashing stops (after the piece it is on) once the read is done, so the read never waits for it.
fn read_hashing(file: &mut std::fs::File, buf: &mut [u8]) -> (std::io::Result<()>, PartialDigest) {
    use std::sync::atomic::{AtomicBool, Ordering};
    let read_done = AtomicBool::new(false);
    let (tx, rx) = std::sync::mpsc::channel::<&[u8]>();
    std::thread::scope(|s| {
        let hasher = s.spawn(|| {
            let mut d = PartialDigest::default();
            for piece in rx {
                if read_done.load(Ordering::Relaxed) {
                    break;
                }
                d.state.update(piece);
                d.done += piece.len();
            }
            d
        });
        let mut result = Ok(());
        for piece in buf.chunks_mut(READ_PIECE) {
            if let Err(e) = file.read_exact(piece) {
                result = Err(e);
                break;
            }
            // (Filled: from here on only read, by the hasher. The pieces go in order, so what it
            // hashed is always a prefix.)
            let piece: &[u8] = piece;
            if tx.send(piece).is_err() {
                break;
            }
        }
        read_done.store(true, Ordering::Relaxed);
        drop(tx);
        let digest = hasher.join().expect("the hashing thread does not panic");
        (result, digest)
    })
}

/// The `schema` member of a document, read without scanning the rest of it: members before it
/// are skipped, and the parse stops as soon as it is found (it is the first member of every
/// artefact dhcal writes), so checking it costs nothing however large the document is.
/// `Ok(None)`: a whole object without `schema`.
fn peek_schema(bytes: &[u8]) -> std::result::Result<Option<Value>, serde_json::Error> {
    use serde::de::{Error as _, IgnoredAny, MapAccess, Visitor};
    struct V<'a>(&'a std::cell::RefCell<Option<Value>>);
    impl<'de> Visitor<'de> for V<'_> {
        type Value = ();
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a JSON object")
        }
        fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> std::result::Result<(), A::Error> {
            while let Some(key) = map.next_key::<std::borrow::Cow<'de, str>>()? {
                if key == "schema" {
                    *self.0.borrow_mut() = Some(map.next_value()?);
                    // Stop here: the rest of the document is the real decoder's business.
                    return Err(A::Error::custom("schema found"));
                }
                map.next_value::<IgnoredAny>()?;
            }
            Ok(())
        }
    }
    let found = std::cell::RefCell::new(None);
    let mut de = serde_json::Deserializer::from_slice(bytes);
    match serde::Deserializer::deserialize_map(&mut de, V(&found)) {
        Ok(()) => Ok(None),
        Err(e) => match found.into_inner() {
            Some(v) => Ok(Some(v)),
            None => Err(e),
        },
    }
}

/// A serde_json position as `line L column C`.
fn line_col(line: usize, column: usize) -> String {
    format!("line {line} column {column}")
}

/// Decode a JSON artefact of kind `expected` (e.g. `dhcal.robot/1`). The `schema` field is
/// checked first, so a file of another kind or major version gets that message rather than a
/// confusing field error; field errors name the field path and line. A leading UTF-8 byte order
/// mark is skipped.
pub fn decode_json<T: DeserializeOwned>(file: &str, bytes: &[u8], expected: &str) -> Result<T> {
    // A UTF-8 byte order mark (editors on Windows write one) is no part of the JSON.
    let bytes = crate::error::strip_bom(bytes);
    let not_json = |e: serde_json::Error| {
        Error::input(
            file,
            line_col(e.line(), e.column()),
            format!("not valid JSON: {e}"),
        )
    };
    let schema = peek_schema(bytes).map_err(|e| {
        if e.is_data() {
            Error::input(file, "document", "expected a JSON object with a \"schema\" field")
        } else {
            not_json(e)
        }
    })?;
    match schema {
        Some(Value::String(s)) if s == expected => {}
        Some(Value::String(s)) => return Err(schema_mismatch(file, &s, expected)),
        Some(_) => {
            return Err(Error::input(
                file,
                "field schema",
                format!("expected the string {expected:?}"),
            ))
        }
        None => {
            return Err(Error::input(
                file,
                "field schema",
                format!("missing; expected \"schema\": {expected:?} as the document's first field"),
            ))
        }
    }
    // The fast path: plain serde_json. Only a document that fails is decoded again with path
    // tracking, for a message that names the offending field.
    match serde_json::from_slice::<T>(bytes) {
        Ok(v) => return Ok(v),
        Err(e) if e.is_syntax() || e.is_eof() => return Err(not_json(e)),
        Err(_) => {}
    }
    let mut de = serde_json::Deserializer::from_slice(bytes);
    serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        let msg = inner.to_string();
        // serde_json appends " at line L column C"; keep the message, put the location first.
        let msg = msg.split(" at line ").next().unwrap_or(&msg).to_string();
        Error::input(
            file,
            format!("field {path} ({})", line_col(inner.line(), inner.column())),
            msg,
        )
    })
}

/// Read and decode a JSON artefact file.
pub fn read_json<T: DeserializeOwned>(path: &Path, expected: &str) -> Result<T> {
    let bytes = read_input(path)?;
    decode_json(&path.display().to_string(), &bytes, expected)
}

/// JSON in dhcal's artefact layout ([`crate::json_layout`]: indented, one record per line) with a
/// trailing newline. Field order is the struct's; maps are `BTreeMap`s; floats are printed
/// shortest-round-trip, so equal values give equal bytes on every machine.
pub fn to_json_bytes<T: Serialize>(value: &T) -> Result<Vec<u8>> {
    let mut out = Vec::with_capacity(4096);
    encode(&mut out, value).map_err(|e| Error::Failed(format!("cannot encode JSON: {e}")))?;
    Ok(out)
}

/// `value` in the artefact layout and a trailing newline, into `w`: the one encoder behind
/// [`to_json_bytes`] and [`write_json_atomic`].
fn encode<W: Write, T: Serialize>(w: &mut W, value: &T) -> serde_json::Result<()> {
    let mut ser = serde_json::Serializer::with_formatter(&mut *w, crate::json_layout::Layout::default());
    value.serialize(&mut ser)?;
    w.write_all(b"\n").map_err(serde_json::Error::io)
}

/// sha256 of bytes, lowercase hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    let digest = Sha256::digest(bytes);
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// sha256 of a file, streamed.
pub fn sha256_file(path: &Path) -> Result<String> {
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = f.read(&mut buf).map_err(|e| Error::io(path, e))?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

/// One input of an artefact.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InputRef {
    /// The path as given if relative, else the file name: never an absolute path.
    pub file: String,
    pub sha256: String,
}

/// Where an artefact came from. No wall-clock time, by design.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// Producing stage binary, e.g. `dhcal-fit`.
    pub stage: String,
    /// Its version.
    pub version: String,
    /// Inputs by role (`robot`, `observations`, ...).
    pub inputs: BTreeMap<String, InputRef>,
    /// Every parameter that shaped the output.
    pub parameters: Value,
}

/// A portable name for `path`: as given when relative, else its file name.
pub fn portable_name(path: &Path) -> String {
    if path.is_absolute() {
        path.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    } else {
        path.display().to_string()
    }
}

impl Provenance {
    /// Start a provenance record for `stage`.
    pub fn new(stage: &str) -> Self {
        Provenance {
            stage: stage.to_string(),
            version: crate::VERSION.to_string(),
            inputs: BTreeMap::new(),
            parameters: Value::Object(Default::default()),
        }
    }

    /// Record an input by role, hashing its bytes.
    pub fn input_bytes(&mut self, role: &str, path: &Path, bytes: &[u8]) {
        self.input_hashed(role, path, sha256_hex(bytes));
    }

    /// Record an input by role whose bytes' sha256 (lowercase hex, [`sha256_hex`]) the caller
    /// computed, e.g. on another thread while it decoded them.
    pub fn input_hashed(&mut self, role: &str, path: &Path, sha256: String) {
        self.inputs.insert(
            role.to_string(),
            InputRef {
                file: portable_name(path),
                sha256,
            },
        );
    }

    /// Record an input by role, hashing the file.
    pub fn input_file(&mut self, role: &str, path: &Path) -> Result<()> {
        self.input_hashed(role, path, sha256_file(path)?);
        Ok(())
    }
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    }
}

/// Refuse an output path that names one of the inputs.
pub fn check_output_not_input(output: &Path, inputs: &[&Path]) -> Result<()> {
    if output.as_os_str() == "-" {
        return Ok(());
    }
    for i in inputs {
        if i.as_os_str() != "-" && (output == *i || same_file(output, i)) {
            return Err(Error::usage(format!(
                "output {} is also an input; dhcal never overwrites an input",
                output.display()
            )));
        }
    }
    Ok(())
}

/// Write `bytes` to `path` atomically (`-` = stdout): a temporary file next to it, flushed and
/// synced, then renamed over the target, so a reader never sees a half-written artefact and a
/// failure leaves nothing behind. An existing device or FIFO is written in place, never
/// replaced (see [`crate::output`]).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if path.as_os_str() == "-" {
        return write_stdout(bytes);
    }
    let mut w = AtomicFile::create(path)?;
    w.write_all(bytes).map_err(|e| w.error(e))?;
    w.commit()
}

fn write_stdout(bytes: &[u8]) -> Result<()> {
    let mut out = std::io::stdout().lock();
    out.write_all(bytes).map_err(|e| Error::output("<stdout>", e))?;
    out.flush().map_err(|e| Error::output("<stdout>", e))
}

/// Write `value` as JSON in the artefact layout (the bytes of [`to_json_bytes`]) to `path`
/// atomically (`-` = stdout), streamed: the text is encoded into a few recycled 1 MiB buffers
/// and a large document is written and synced to disk piece by piece on a thread of its own
/// while the rest is still being encoded, so the final sync waits for one piece rather than the
/// whole file, and no document-sized buffer is ever allocated. Same guarantees as
/// [`write_atomic`]: a reader sees the old file or the whole new one, a failure leaves nothing.
pub fn write_json_atomic<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    stage_json(path, value)?.commit()
}

/// [`write_json_atomic`] up to the rename: the document written whole and synced to its
/// temporary file (`-`: held in memory), renamed into place by [`Staged::commit`], removed if
/// the [`Staged`] is dropped. A stage with several outputs stages them all, then commits them
/// all, so that an output that cannot be written stops the run before any other is replaced.
pub fn stage_json<T: Serialize>(path: &Path, value: &T) -> Result<Staged> {
    if path.as_os_str() == "-" {
        return Ok(Staged(StagedKind::Stdout(to_json_bytes(value)?)));
    }
    let mut w = SyncedFile::create(path)?;
    // An I/O failure of the worker shows as a write error here; it is named as such.
    if let Err(e) = encode(&mut w, value) {
        return Err(match w.failure() {
            Some(io) => w.target().error(io),
            None => Error::Failed(format!("cannot encode JSON: {e}")),
        });
    }
    w.finish()
}

/// An output written whole, not yet in place: [`Staged::commit`] renames it (or, for `-`,
/// prints it); dropped, its temporary file is removed.
pub struct Staged(StagedKind);

enum StagedKind {
    File(crate::output::Target, std::fs::File),
    Stdout(Vec<u8>),
}

impl Staged {
    /// Rename the output into place (or print it).
    pub fn commit(self) -> Result<()> {
        match self.0 {
            StagedKind::File(t, f) => t.commit(f),
            StagedKind::Stdout(bytes) => write_stdout(&bytes),
        }
    }

    /// Commit every staged output in order (each one is complete already, so only a rename can
    /// still fail); the ones not yet committed when one fails are removed.
    pub fn commit_all(staged: impl IntoIterator<Item = Staged>) -> Result<()> {
        staged.into_iter().try_for_each(Staged::commit)
    }
}

/// Bytes per buffer of a [`SyncedFile`], and how many the encoder and the writer share.
const PIECE: usize = 1 << 20;
const PIECES: usize = 3;

/// Bytes written between two syncs of a [`SyncedFile`]: the disk works on them while the
/// encoder fills the next pieces.
const SYNC_EVERY: usize = 2 * PIECE;

/// The writer thread of a [`SyncedFile`]: full buffers in, empty ones back.
struct Worker {
    full: std::sync::mpsc::SyncSender<Vec<u8>>,
    empty: std::sync::mpsc::Receiver<Vec<u8>>,
    done: std::thread::JoinHandle<std::io::Result<std::fs::File>>,
}

/// An atomic file whose content is handed over in [`PIECE`]-sized buffers to a thread that
/// writes them and syncs every [`SYNC_EVERY`] bytes. The thread starts with the first full
/// buffer, so a small document is written on the calling thread at commit, like
/// [`write_atomic`]. Dropped without [`SyncedFile::finish`], the temporary file is removed.
struct SyncedFile {
    /// `None` once finished (handed over to the [`Staged`]).
    target: Option<crate::output::Target>,
    /// `None` once the worker has started (it owns the file) or the file is committed.
    file: Option<std::fs::File>,
    buf: Vec<u8>,
    worker: Option<Worker>,
    /// The worker's error, once it has been collected.
    error: Option<std::io::Error>,
}

impl SyncedFile {
    fn create(target: &Path) -> Result<Self> {
        let (target, file) = crate::output::Target::open(target)?;
        Ok(SyncedFile {
            target: Some(target),
            file: Some(file),
            buf: Vec::with_capacity(PIECE),
            worker: None,
            error: None,
        })
    }

    /// Hand the current buffer to the worker (started now if need be) and take an empty one.
    fn ship(&mut self) -> std::io::Result<()> {
        if self.worker.is_none() {
            let file = self
                .file
                .take()
                .expect("the file is open until the worker starts");
            // (A device or FIFO written in place is not synced.)
            let sync = self.target().is_atomic();
            let (full, full_rx) = std::sync::mpsc::sync_channel::<Vec<u8>>(PIECES - 1);
            let (empty_tx, empty) = std::sync::mpsc::sync_channel::<Vec<u8>>(PIECES);
            let done = std::thread::spawn(move || -> std::io::Result<std::fs::File> {
                let mut file = file;
                let mut unsynced = 0;
                for mut piece in full_rx {
                    file.write_all(&piece)?;
                    unsynced += piece.len();
                    piece.clear();
                    // The encoder may have finished and stopped taking buffers back.
                    let _ = empty_tx.try_send(piece);
                    if sync && unsynced >= SYNC_EVERY {
                        file.sync_data()?;
                        unsynced = 0;
                    }
                }
                Ok(file)
            });
            self.worker = Some(Worker { full, empty, done });
        }
        let w = self.worker.as_ref().expect("started");
        let next = w.empty.try_recv().unwrap_or_else(|_| Vec::with_capacity(PIECE));
        let piece = std::mem::replace(&mut self.buf, next);
        if w.full.send(piece).is_err() {
            return Err(self.collect());
        }
        Ok(())
    }

    /// The worker's error after it stopped early (it dropped its end of the channel).
    fn collect(&mut self) -> std::io::Error {
        let e = match self.worker.take().map(|w| w.done.join()) {
            Some(Ok(Err(e))) => e,
            _ => std::io::Error::other("the writer thread stopped"),
        };
        let copy = std::io::Error::new(e.kind(), e.to_string());
        self.error = Some(e);
        copy
    }

    /// The I/O error that made a write fail, if it was the worker's.
    fn failure(&mut self) -> Option<std::io::Error> {
        self.error.take()
    }

    fn target(&self) -> &crate::output::Target {
        self.target.as_ref().expect("not finished")
    }

    /// Write the rest and hand over the complete file, to be synced and renamed into place.
    fn finish(mut self) -> Result<Staged> {
        let buf = std::mem::take(&mut self.buf);
        let file = match self.worker.take() {
            None => {
                let mut f = self.file.take().expect("open");
                f.write_all(&buf).map_err(|e| self.target().error(e))?;
                f
            }
            Some(Worker { full, empty, done }) => {
                // A failed send means the worker stopped on an error, which join reports.
                let _ = full.send(buf);
                drop(full);
                drop(empty);
                done.join()
                    .unwrap_or_else(|_| Err(std::io::Error::other("the writer thread panicked")))
                    .map_err(|e| self.target().error(e))?
            }
        };
        self.target().sync(&file)?;
        let target = self.target.take().expect("not finished");
        Ok(Staged(StagedKind::File(target, file)))
    }
}

impl Write for SyncedFile {
    // (Inlined into the encoder: it calls these once per token.)
    #[inline]
    fn write(&mut self, data: &[u8]) -> std::io::Result<usize> {
        self.write_all(data)?;
        Ok(data.len())
    }
    #[inline]
    fn write_all(&mut self, data: &[u8]) -> std::io::Result<()> {
        self.buf.extend_from_slice(data);
        if self.buf.len() >= PIECE {
            self.ship()?;
        }
        Ok(())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Drop for SyncedFile {
    fn drop(&mut self) {
        // The worker is stopped before the target's Drop removes the temporary file.
        if let Some(Worker { full, empty, done }) = self.worker.take() {
            drop(full);
            drop(empty);
            let _ = done.join();
        }
        self.file = None;
    }
}

/// A file being written atomically (an existing device or FIFO: in place); dropped without
/// [`AtomicFile::commit`], or when the commit fails, its temporary file is removed.
pub struct AtomicFile {
    /// `None` once committed.
    target: Option<crate::output::Target>,
    file: Option<std::io::BufWriter<std::fs::File>>,
}

impl AtomicFile {
    /// Open a temporary file beside `target`.
    pub fn create(target: &Path) -> Result<Self> {
        let (target, file) = crate::output::Target::open(target)?;
        Ok(AtomicFile {
            target: Some(target),
            file: Some(std::io::BufWriter::with_capacity(1 << 20, file)),
        })
    }

    /// An I/O failure writing this output, as an error naming it (exit 1).
    pub fn error(&self, e: std::io::Error) -> Error {
        self.target.as_ref().expect("open").error(e)
    }

    /// Flush, sync and rename into place.
    pub fn commit(mut self) -> Result<()> {
        let w = self.file.take().expect("commit once");
        let f = w.into_inner().map_err(|e| self.error(e.into_error()))?;
        let target = self.target.take().expect("commit once");
        target.sync(&f)?;
        target.commit(f)
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        // What is still buffered is dropped, not written (into a device or FIFO it would be
        // half an artefact); the target's Drop removes the temporary file.
        if let Some(w) = self.file.take() {
            drop(w.into_parts());
        }
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.file.as_mut().expect("open").write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.file.as_mut().expect("open").flush()
    }
}

impl std::io::Seek for AtomicFile {
    fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
        self.file.as_mut().expect("open").seek(pos)
    }
}

/// Read a `dhcal.robot/1` file into the typed model.
pub fn read_robot(path: &Path) -> Result<crate::Robot> {
    let doc: crate::robot::RobotDoc = read_json(path, crate::robot::SCHEMA)?;
    crate::Robot::from_doc(doc, &path.display().to_string())
}

/// Read and validate a `dhcal.observations/1` file; `dof` checks the joint count.
pub fn read_observations(path: &Path, dof: Option<usize>) -> Result<crate::Observations> {
    let obs: crate::Observations = read_json(path, crate::observations::SCHEMA)?;
    obs.validate(&path.display().to_string(), dof)?;
    Ok(obs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_digest_begun_on_any_prefix_finishes_to_the_whole_sha256() {
        let bytes: Vec<u8> = (0..3000u32).map(|i| (i * 7 + i / 13) as u8).collect();
        for k in [0, 1, 63, 64, 65, 1000, 2999, 3000] {
            let mut d = PartialDigest::default();
            d.state.update(&bytes[..k]);
            d.done = k;
            assert_eq!(d.hashed(), k);
            assert_eq!(d.finish(&bytes), sha256_hex(&bytes), "prefix {k}");
        }
    }
}
