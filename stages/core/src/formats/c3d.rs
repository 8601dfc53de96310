//! A small streaming reader of the 3D points of a C3D file (the biomechanics motion-capture
//! format Vicon, Qualisys and others write): the header and parameter section are parsed when
//! the reader is made, then each frame is read from the data section one at a time, its analog
//! samples skipped, so memory stays flat in the file length.
//!
//! Why our own reader and not the `c3dio` crate (0.8.0): `c3dio` reads the residual word's low
//! byte as signed, so every valid sample whose residual exceeds 127 x |POINT:SCALE| comes out
//! invalid (2664 samples of c3d.org's `vicon_zerowire.c3d`); it fails with
//! `InvalidParameterData` on the Vicon Nexus 2.4 file of the pyomeca trial (which holds many
//! zero-length parameters); and it loads the whole file into memory. What dhcal needs of C3D is
//! small (point labels, rate, units, scale, first frame, the point samples and their validity),
//! so a reader of a few hundred lines that streams is simpler than working around all three.
//!
//! Supported: processor types Intel (84), DEC (85: VAX F floats, little-endian integers) and
//! MIPS/SGI (86: big-endian); floating-point data (negative `POINT:SCALE`) and integer data
//! (16-bit words multiplied by `POINT:SCALE`); `POINT:LABELS` continued by `LABELS2`,
//! `LABELS3`, ...; `POINT:RATE`, `POINT:UNITS` (mm, cm, m); the header's first frame, and
//! `TRIAL:ACTUAL_START_FIELD`/`ACTUAL_END_FIELD` or `POINT:LONG_FRAMES` when a recording has
//! more than 65535 frames; zero-length parameters. A sample is missing when its residual word is negative,
//! a coordinate is non-finite, or all three coordinates are exactly zero.
//!
//! Model outputs: Vicon Nexus and pyCGM2 store joint angles (degrees), forces, moments and
//! powers as 3D "points" beside the markers, and name them in the POINT group's lists
//! ([`MODEL_OUTPUT_LISTS`]: `ANGLES`, `FORCES`, `MOMENTS`, `POWERS`, `SCALARS`, `REACTIONS`,
//! each continued by `ANGLES2`, ... like `LABELS`). The reader reads every point, as the file
//! holds them; [`C3dReader::without_model_outputs`] leaves out the points those lists name, so
//! that an angle in degrees is never taken for a position in metres (modelled markers such as
//! joint centres, `POINT:MODELED_MARKERS`, are positions and stay).
//!
//! Errors name the byte offset (`byte N`) in the file where the header, a parameter or a frame
//! is malformed or cut short.

use std::collections::HashMap;
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::Path;

use super::{is_missing, MarkerFrame, MarkerHeader};
use crate::error::{Error, Result};

const BLOCK: usize = 512;

/// The POINT group parameters that list points holding model outputs which are not positions
/// (angles in degrees, forces, moments, powers, scalars, reaction forces), as Vicon Nexus,
/// pyCGM2 and other modelling software write them.
pub const MODEL_OUTPUT_LISTS: &[&str] = &["ANGLES", "FORCES", "MOMENTS", "POWERS", "SCALARS", "REACTIONS"];
/// Largest parameter section read (the format allows 255 blocks; some writers exceed it).
const MAX_PARAM_BYTES: usize = 16 << 20;

/// How the file's numbers are stored, from the parameter section's processor type byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Processor {
    /// 84: little-endian integers, IEEE floats.
    Intel,
    /// 85: little-endian integers, VAX F floats.
    Dec,
    /// 86: big-endian integers and IEEE floats (MIPS, SGI).
    Mips,
}

/// What the C3D header and parameters say beyond the [`MarkerHeader`].
#[derive(Debug, Clone, PartialEq)]
pub struct C3dInfo {
    /// Number representation.
    pub processor: Processor,
    /// `true` for floating-point point data, `false` for scaled 16-bit integers.
    pub float_data: bool,
    /// `POINT:SCALE` (integer data: file units per count; residuals: units per residual count).
    pub point_scale: f64,
    /// Number of frames the file declares.
    pub frames: u64,
    /// Analog values stored after the points of each frame (channels x samples per frame).
    pub analog_values_per_frame: usize,
    /// `ANALOG:USED` when present.
    pub analog_channels: Option<usize>,
    /// `ANALOG:RATE` in Hz when present.
    pub analog_rate_hz: Option<f64>,
    /// The `POINT:UNITS` string as written (trimmed).
    pub units: String,
    /// `MANUFACTURER:COMPANY` and `MANUFACTURER:SOFTWARE` when present.
    pub manufacturer: Option<String>,
    /// Byte offset of the first frame.
    pub data_offset: u64,
    /// The model-output lists of the POINT group that the file has ([`MODEL_OUTPUT_LISTS`]
    /// order): the list's name and the labels it names (trimmed, blanks dropped).
    pub model_outputs: Vec<(String, Vec<String>)>,
}

/// One parameter of the parameter section: its type, dimensions and raw bytes.
#[derive(Debug, Clone)]
struct Param {
    /// -1 char, 1 byte, 2 16-bit integer, 4 float.
    kind: i8,
    dims: Vec<usize>,
    data: Vec<u8>,
    /// Byte offset of the parameter record, for messages.
    offset: usize,
}

/// Streaming reader of a C3D file's 3D points; iterate it for the frames.
///
/// After the first error the iterator ends.
pub struct C3dReader<R: Read> {
    file: String,
    reader: R,
    header: MarkerHeader,
    info: C3dInfo,
    /// File units per metre.
    per_m: f64,
    /// Bytes of one frame (points and analog).
    frame_bytes: usize,
    buf: Vec<u8>,
    /// Byte offset of the next frame.
    pos: u64,
    index: u64,
    /// The points read, by their place in the file's frames (all of them unless some were left
    /// out), in file order; `header.markers` holds their labels.
    kept: Vec<usize>,
    /// Points left out, per model-output list ([`C3dReader::without_model_outputs`]).
    left_out: Vec<(String, usize)>,
    residuals: Vec<Option<f64>>,
    done: bool,
}

impl C3dReader<BufReader<File>> {
    /// Open the C3D file at `path` and parse its header and parameters.
    pub fn open(path: &Path) -> Result<C3dReader<BufReader<File>>> {
        let f = File::open(path).map_err(|e| Error::io(path, e))?;
        C3dReader::from_reader(&path.display().to_string(), BufReader::with_capacity(1 << 18, f))
    }
}

/// Number decoding for one processor type.
#[derive(Clone, Copy)]
struct Num(Processor);

impl Num {
    fn u16(self, b: &[u8]) -> u16 {
        match self.0 {
            Processor::Mips => u16::from_be_bytes([b[0], b[1]]),
            _ => u16::from_le_bytes([b[0], b[1]]),
        }
    }
    fn i16(self, b: &[u8]) -> i16 {
        self.u16(b) as i16
    }
    fn f32(self, b: &[u8]) -> f32 {
        match self.0 {
            Processor::Intel => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            Processor::Mips => f32::from_be_bytes([b[0], b[1], b[2], b[3]]),
            Processor::Dec => {
                // VAX F: the two 16-bit words swapped relative to IEEE, and an exponent bias
                // two higher (0.1m x 2^(e-128) against 1.m x 2^(e-127)): swap, then divide by 4.
                let u = u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                let ieee = u.rotate_left(16);
                if ieee & 0x7f80_0000 == 0 {
                    0.0
                } else {
                    f32::from_bits(ieee) / 4.0
                }
            }
        }
    }
}

impl Param {
    /// The first value as a number (integer or float parameters).
    fn number(&self, num: Num) -> Option<f64> {
        match self.kind {
            1 if !self.data.is_empty() => Some(self.data[0] as f64),
            2 if self.data.len() >= 2 => Some(num.i16(&self.data) as f64),
            4 if self.data.len() >= 4 => Some(num.f32(&self.data) as f64),
            _ => None,
        }
    }
    /// The first value as an unsigned 16-bit count (C3D stores counts up to 65535 in i16).
    fn count_u16(&self, num: Num) -> Option<u64> {
        match self.kind {
            2 if self.data.len() >= 2 => Some(num.u16(&self.data) as u64),
            _ => self.number(num).filter(|v| *v >= 0.0).map(|v| v as u64),
        }
    }
    /// All values as unsigned 16-bit words.
    fn words(&self, num: Num) -> Vec<u16> {
        if self.kind != 2 {
            return Vec::new();
        }
        self.data.chunks_exact(2).map(|c| num.u16(c)).collect()
    }
    /// A character parameter as its strings (the first dimension is the string length), trimmed.
    fn strings(&self) -> Vec<String> {
        if self.kind != -1 || self.data.is_empty() {
            return Vec::new();
        }
        let len = self.dims.first().copied().unwrap_or(self.data.len()).max(1);
        self.data
            .chunks(len)
            .map(|c| {
                String::from_utf8_lossy(c)
                    .trim_matches(|ch: char| ch == ' ' || ch == '\0')
                    .to_string()
            })
            .collect()
    }
}

impl<R: Read> C3dReader<R> {
    /// Parse the header and parameters of a C3D file read from `r`; `file_label` names it in
    /// error messages.
    pub fn from_reader(file_label: &str, mut r: R) -> Result<Self> {
        let file = file_label.to_string();
        let at = |byte: usize, msg: String| Error::input(&file, format!("byte {byte}"), msg);
        let mut head = vec![0u8; BLOCK];
        read_exact_or(&mut r, &mut head, &file, 0, "the 512-byte C3D header")?;
        if head[1] != 0x50 {
            return Err(at(
                1,
                format!(
                    "expected the C3D key byte 0x50, found 0x{:02x}: not a C3D file",
                    head[1]
                ),
            ));
        }
        let param_block = head[0] as usize;
        if param_block < 2 {
            return Err(at(
                0,
                format!("parameter section at block {param_block}: expected 2 or more"),
            ));
        }
        // Skip to the parameter section, read its 4-byte header.
        let mut pos = BLOCK;
        skip(&mut r, (param_block - 1) * BLOCK - pos, &file, pos)?;
        pos = (param_block - 1) * BLOCK;
        let param_start = pos;
        let mut first = vec![0u8; BLOCK];
        read_exact_or(&mut r, &mut first, &file, pos, "the first parameter block")?;
        let processor = match first[3] {
            84 => Processor::Intel,
            85 => Processor::Dec,
            86 => Processor::Mips,
            other => {
                return Err(at(
                    param_start + 3,
                    format!("processor type {other}: expected 84 (Intel), 85 (DEC) or 86 (MIPS)"),
                ))
            }
        };
        let num = Num(processor);
        let header_data_block = num.u16(&head[16..18]) as usize;
        // The parameter section runs to the data section (or its declared block count).
        let declared = (first[2] as usize).max(1);
        let to_data = header_data_block.saturating_sub(param_block);
        let blocks = if to_data > 0 { to_data } else { declared };
        if blocks * BLOCK > MAX_PARAM_BYTES {
            return Err(at(
                16,
                format!("data section at block {header_data_block}: the parameter section would exceed {MAX_PARAM_BYTES} bytes"),
            ));
        }
        let mut params_bytes = first;
        params_bytes.resize(blocks * BLOCK, 0);
        if blocks > 1 {
            read_exact_or(
                &mut r,
                &mut params_bytes[BLOCK..],
                &file,
                pos + BLOCK,
                "the parameter section",
            )?;
        }
        pos += blocks * BLOCK;
        let params = parse_params(&params_bytes, param_start, num, &file)?;
        let get = |g: &str, p: &str| params.get(&(g.to_string(), p.to_string()));

        // Points, scale, rate.
        let n_points = match get("POINT", "USED").and_then(|p| p.count_u16(num)) {
            Some(n) => n as usize,
            None => num.u16(&head[2..4]) as usize,
        };
        if n_points > 65535 {
            let off = get("POINT", "USED").map_or(2, |p| p.offset);
            return Err(at(
                off,
                format!("POINT:USED is {n_points}: expected at most 65535 points"),
            ));
        }
        let scale = get("POINT", "SCALE")
            .and_then(|p| p.number(num))
            .unwrap_or(num.f32(&head[12..16]) as f64);
        if !scale.is_finite() || scale == 0.0 {
            let off = get("POINT", "SCALE").map_or(12, |p| p.offset);
            return Err(at(
                off,
                format!("POINT:SCALE is {scale}: expected a finite non-zero scale"),
            ));
        }
        let float_data = scale < 0.0;
        let rate = get("POINT", "RATE")
            .and_then(|p| p.number(num))
            .unwrap_or(num.f32(&head[20..24]) as f64);
        if !(rate.is_finite() && rate > 0.0) {
            let off = get("POINT", "RATE").map_or(20, |p| p.offset);
            return Err(at(
                off,
                format!("POINT:RATE is {rate}: expected a positive frame rate in Hz"),
            ));
        }
        let units = get("POINT", "UNITS")
            .and_then(|p| p.strings().into_iter().next())
            .unwrap_or_else(|| "mm".to_string());
        let per_m = match units.as_str() {
            "mm" | "" => 1000.0,
            "cm" => 100.0,
            "m" => 1.0,
            other => {
                let off = get("POINT", "UNITS").map_or(0, |p| p.offset);
                return Err(at(off, format!("POINT:UNITS {other:?}: expected mm, cm or m")));
            }
        };

        // Labels: LABELS, then LABELS2, LABELS3, ...
        let mut labels = get("POINT", "LABELS").map(|p| p.strings()).unwrap_or_default();
        let mut k = 2;
        while labels.len() < n_points {
            match get("POINT", &format!("LABELS{k}")) {
                Some(p) => labels.extend(p.strings()),
                None => break,
            }
            k += 1;
        }
        labels.truncate(n_points);
        // Unlabelled points get a name of their place, as other readers do.
        for i in labels.len()..n_points {
            labels.push(format!("point{}", i + 1));
        }
        // Model-output lists (ANGLES, ANGLES2, ...), kept aside for `without_model_outputs`.
        let model_outputs: Vec<(String, Vec<String>)> = MODEL_OUTPUT_LISTS
            .iter()
            .filter_map(|list| {
                let mut names: Vec<String> = Vec::new();
                let mut found = false;
                for k in 1.. {
                    let name = if k == 1 {
                        list.to_string()
                    } else {
                        format!("{list}{k}")
                    };
                    let Some(p) = get("POINT", &name) else { break };
                    found = true;
                    names.extend(p.strings().into_iter().filter(|s| !s.is_empty()));
                }
                found.then(|| (list.to_string(), names))
            })
            .collect();

        // Frames.
        let first_frame = num.u16(&head[6..8]) as u64;
        let last_frame = num.u16(&head[8..10]) as u64;
        let trial = |name: &str| {
            get("TRIAL", name).and_then(|p| {
                let w = p.words(num);
                (w.len() >= 2).then(|| w[0] as u64 | (w[1] as u64) << 16)
            })
        };
        // The header's 16-bit frame numbers saturate at 65535; longer recordings say their
        // length in TRIAL:ACTUAL_START_FIELD/END_FIELD (Vicon: two 16-bit words each, low
        // first) or POINT:LONG_FRAMES (a float).
        let header_count = (last_frame >= first_frame).then(|| last_frame - first_frame + 1);
        let long_frames = get("POINT", "LONG_FRAMES")
            .and_then(|p| p.number(num))
            .filter(|v| v.is_finite() && *v >= 0.0 && *v < 1e12)
            .map(|v| v as u64);
        let (first_frame, frames) = match (trial("ACTUAL_START_FIELD"), trial("ACTUAL_END_FIELD")) {
            (Some(s), Some(e)) if e >= s && (header_count.is_none() || e > 65535) => (s, e - s + 1),
            _ => match (header_count, long_frames) {
                (Some(n), Some(l)) if l > n => (first_frame, l),
                (Some(n), _) => (first_frame, n),
                (None, Some(l)) => (first_frame, l),
                (None, None) => match get("POINT", "FRAMES").and_then(|p| p.count_u16(num)) {
                    Some(n) => (first_frame, n),
                    None => {
                        return Err(at(
                            8,
                            format!("last frame {last_frame} before first frame {first_frame}: expected first <= last"),
                        ))
                    }
                },
            },
        };

        // Data section.
        let analog_values = num.u16(&head[4..6]) as usize;
        let data_block = if header_data_block > 0 {
            header_data_block
        } else {
            get("POINT", "DATA_START")
                .and_then(|p| p.count_u16(num))
                .unwrap_or(0) as usize
        };
        if data_block < param_block + 1 {
            return Err(at(
                16,
                format!("data section at block {data_block}: expected a block after the parameters (block {param_block})"),
            ));
        }
        let data_offset = (data_block - 1) * BLOCK;
        if data_offset < pos {
            return Err(at(
                16,
                format!("data section at block {data_block} overlaps the parameter section (blocks {param_block}..{})", param_block + blocks),
            ));
        }
        skip(&mut r, data_offset.saturating_sub(pos), &file, pos)?;
        let word = if float_data { 4 } else { 2 };
        let frame_bytes = (4 * n_points + analog_values) * word;
        if frame_bytes == 0 && frames > 0 {
            return Err(at(
                2,
                format!(
                    "{frames} frames of no points and no analog values: expected points (POINT:USED > 0)"
                ),
            ));
        }
        let manufacturer = {
            let s: Vec<String> = ["COMPANY", "SOFTWARE"]
                .iter()
                .filter_map(|p| get("MANUFACTURER", p).and_then(|p| p.strings().into_iter().next()))
                .filter(|s| !s.is_empty())
                .collect();
            (!s.is_empty()).then(|| s.join(" / "))
        };
        let info = C3dInfo {
            processor,
            float_data,
            point_scale: scale,
            frames,
            analog_values_per_frame: analog_values,
            analog_channels: get("ANALOG", "USED")
                .and_then(|p| p.count_u16(num))
                .map(|n| n as usize),
            analog_rate_hz: get("ANALOG", "RATE").and_then(|p| p.number(num)),
            units: units.clone(),
            manufacturer,
            data_offset: data_offset as u64,
            model_outputs,
        };
        Ok(C3dReader {
            file,
            reader: r,
            header: MarkerHeader {
                rate_hz: rate,
                markers: labels,
                first_frame: first_frame as i64,
                units_to_m: 1.0 / per_m,
            },
            info,
            per_m,
            frame_bytes,
            buf: vec![0; frame_bytes],
            pos: data_offset as u64,
            index: 0,
            kept: (0..n_points).collect(),
            left_out: Vec::new(),
            residuals: vec![None; n_points],
            done: frames == 0,
        })
    }

    /// The header: labels, rate, first frame, units.
    pub fn header(&self) -> &MarkerHeader {
        &self.header
    }

    /// Processor type, data format, scale, frame and analog counts.
    pub fn info(&self) -> &C3dInfo {
        &self.info
    }

    /// Leave out the points that the file's model-output lists name ([`MODEL_OUTPUT_LISTS`]:
    /// angles, forces, moments, powers, ... are not positions); the header's markers and every
    /// frame then hold the other points only, in file order. A point two lists name counts
    /// under the first. Call it before reading frames. [`C3dReader::left_out`] says how many.
    pub fn without_model_outputs(mut self) -> Self {
        let mut left_out: Vec<(String, usize)> = Vec::new();
        let mut kept = Vec::with_capacity(self.kept.len());
        let mut markers = Vec::with_capacity(self.kept.len());
        for (&i, label) in self.kept.iter().zip(&self.header.markers) {
            match self
                .info
                .model_outputs
                .iter()
                .find(|(_, names)| names.contains(label))
            {
                Some((list, _)) => match left_out.iter_mut().find(|(l, _)| l == list) {
                    Some(entry) => entry.1 += 1,
                    None => left_out.push((list.clone(), 1)),
                },
                None => {
                    kept.push(i);
                    markers.push(label.clone());
                }
            }
        }
        // In the order of MODEL_OUTPUT_LISTS, whatever order the points come in.
        left_out.sort_by_key(|(l, _)| MODEL_OUTPUT_LISTS.iter().position(|m| m == l));
        self.residuals = vec![None; kept.len()];
        self.kept = kept;
        self.header.markers = markers;
        self.left_out = left_out;
        self
    }

    /// The points left out by [`C3dReader::without_model_outputs`]: how many per list (only
    /// lists that named a point), in [`MODEL_OUTPUT_LISTS`] order; empty when none were.
    pub fn left_out(&self) -> &[(String, usize)] {
        &self.left_out
    }

    /// Bytes read from the input so far (for a progress bar against the file size).
    pub fn bytes_read(&self) -> u64 {
        self.pos
    }

    /// The residual of each marker in the frame last returned, in metres (`None` where the
    /// residual word is negative: an invalid sample).
    pub fn residuals_m(&self) -> &[Option<f64>] {
        &self.residuals
    }

    fn read_frame(&mut self) -> Result<MarkerFrame> {
        let start = self.pos;
        let frame_no = self.header.first_frame + self.index as i64;
        if let Err(e) = self.reader.read_exact(&mut self.buf) {
            return Err(if e.kind() == std::io::ErrorKind::UnexpectedEof {
                Error::input(
                    &self.file,
                    format!("byte {start}"),
                    format!(
                        "the file ends inside frame {frame_no} ({} of {} declared frames read; {} bytes a frame): is it truncated?",
                        self.index, self.info.frames, self.frame_bytes
                    ),
                )
            } else {
                Error::io(&self.file, e)
            });
        }
        self.pos += self.frame_bytes as u64;
        self.index += 1;
        let num = Num(self.info.processor);
        let per_m = self.per_m;
        let res_scale = self.info.point_scale.abs() / per_m;
        let mut positions = Vec::with_capacity(self.kept.len());
        for (j, &i) in self.kept.iter().enumerate() {
            let (xyz, word) = if self.info.float_data {
                let b = &self.buf[16 * i..16 * i + 16];
                let v = [
                    num.f32(&b[0..4]) as f64,
                    num.f32(&b[4..8]) as f64,
                    num.f32(&b[8..12]) as f64,
                ];
                // The fourth float holds the 16-bit residual word as a number.
                let w = num.f32(&b[12..16]);
                let word = if w.is_finite() { w as i32 } else { -1 };
                (v, word)
            } else {
                let b = &self.buf[8 * i..8 * i + 8];
                let s = self.info.point_scale;
                let v = [
                    num.i16(&b[0..2]) as f64 * s,
                    num.i16(&b[2..4]) as f64 * s,
                    num.i16(&b[4..6]) as f64 * s,
                ];
                (v, num.i16(&b[6..8]) as i32)
            };
            if word < 0 {
                self.residuals[j] = None;
                positions.push(None);
                continue;
            }
            // Low byte: the residual in units of |scale|, unsigned.
            self.residuals[j] = Some((word & 0xff) as f64 * res_scale);
            positions.push(if is_missing(xyz) {
                None
            } else {
                Some([xyz[0] / per_m, xyz[1] / per_m, xyz[2] / per_m])
            });
        }
        Ok(MarkerFrame {
            frame: frame_no,
            sub_frame: 0,
            positions_m: positions,
        })
    }
}

impl<R: Read> Iterator for C3dReader<R> {
    type Item = Result<MarkerFrame>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done || self.index >= self.info.frames {
            return None;
        }
        let f = self.read_frame();
        if f.is_err() {
            self.done = true;
        }
        Some(f)
    }
}

/// Read exactly `buf.len()` bytes, or say what was being read when the file ended.
fn read_exact_or<R: Read>(r: &mut R, buf: &mut [u8], file: &str, pos: usize, what: &str) -> Result<()> {
    r.read_exact(buf).map_err(|e| {
        if e.kind() == std::io::ErrorKind::UnexpectedEof {
            Error::input(
                file,
                format!("byte {pos}"),
                format!(
                    "the file ends inside {what} ({} bytes expected): is it truncated?",
                    buf.len()
                ),
            )
        } else {
            Error::io(file, e)
        }
    })
}

/// Skip `n` bytes.
fn skip<R: Read>(r: &mut R, n: usize, file: &str, pos: usize) -> Result<()> {
    let got = std::io::copy(&mut r.take(n as u64), &mut std::io::sink()).map_err(|e| Error::io(file, e))?;
    if (got as usize) < n {
        return Err(Error::input(
            file,
            format!("byte {}", pos + got as usize),
            format!(
                "the file ends {} bytes before the section the header points to: is it truncated?",
                n - got as usize
            ),
        ));
    }
    Ok(())
}

/// Parse the group and parameter records of the parameter section into `(GROUP, NAME) -> Param`.
fn parse_params(bytes: &[u8], base: usize, num: Num, file: &str) -> Result<HashMap<(String, String), Param>> {
    let err = |off: usize, msg: String| Error::input(file, format!("byte {}", base + off), msg);
    let mut groups: HashMap<u8, String> = HashMap::new();
    let mut raw: Vec<(u8, String, Param)> = Vec::new();
    let mut p = 4usize;
    while p + 2 <= bytes.len() {
        let name_len = (bytes[p] as i8).unsigned_abs() as usize;
        let id = bytes[p + 1] as i8;
        if name_len == 0 || id == 0 {
            break;
        }
        let name_end = p + 2 + name_len;
        if name_end + 2 > bytes.len() {
            return Err(err(
                p,
                "a parameter record runs past the end of the parameter section".into(),
            ));
        }
        let name = String::from_utf8_lossy(&bytes[p + 2..name_end])
            .trim()
            .to_ascii_uppercase();
        let next_rel = num.i16(&bytes[name_end..name_end + 2]);
        let body = name_end + 2;
        if id < 0 {
            groups.insert(id.unsigned_abs(), name);
        } else {
            if body + 2 > bytes.len() {
                return Err(err(
                    p,
                    format!("parameter {name} runs past the end of the parameter section"),
                ));
            }
            let kind = bytes[body] as i8;
            let elem = match kind {
                -1 | 1 => 1,
                2 => 2,
                4 => 4,
                other => {
                    return Err(err(
                        body,
                        format!("parameter {name}: data type {other}, expected -1 (char), 1 (byte), 2 (int) or 4 (float)"),
                    ))
                }
            };
            let ndims = bytes[body + 1] as usize;
            let dims_end = body + 2 + ndims;
            if dims_end > bytes.len() {
                return Err(err(
                    p,
                    format!("parameter {name}: its dimensions run past the parameter section"),
                ));
            }
            let dims: Vec<usize> = bytes[body + 2..dims_end].iter().map(|&d| d as usize).collect();
            // At most 255 dimensions of up to 255 each: the product can overflow.
            let count = dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
            let data_end = count
                .and_then(|c| c.checked_mul(elem))
                .and_then(|n| n.checked_add(dims_end))
                .filter(|&e| e <= bytes.len());
            let (Some(count), Some(data_end)) = (count, data_end) else {
                return Err(err(
                    p,
                    format!("parameter {name}: its dimensions {dims:?} run past the parameter section"),
                ));
            };
            if data_end > bytes.len() {
                return Err(err(
                    p,
                    format!(
                        "parameter {name}: {count} values of {elem} bytes run past the parameter section"
                    ),
                ));
            }
            let param = Param {
                kind,
                dims: if dims.is_empty() { vec![1] } else { dims },
                data: bytes[dims_end..data_end].to_vec(),
                offset: base + p,
            };
            raw.push((id.unsigned_abs(), name, param));
        }
        if next_rel == 0 {
            break;
        }
        let next = name_end as i64 + next_rel as i64;
        if next <= p as i64 || next as usize >= bytes.len() {
            // A pointer backwards or out of the section: treat as the end, as other readers do,
            // unless it points backwards (a loop).
            if next <= p as i64 {
                return Err(err(
                    name_end,
                    format!(
                        "offset {next_rel} to the next parameter points backwards: expected a forward offset"
                    ),
                ));
            }
            break;
        }
        p = next as usize;
    }
    let mut out = HashMap::new();
    for (id, name, param) in raw {
        let group = groups.get(&id).cloned().unwrap_or_else(|| format!("#{id}"));
        out.insert((group, name), param);
    }
    Ok(out)
}
