//! Readers of the raw recordings a lab brings: Vicon Nexus CSV exports (`nexus_csv`), C3D files
//! (`c3d`), ROS 2 MCAP bags (`ros2`) and tables of measured static poses (`poses`: CSV pose
//! tables, industrial_calibration YAML); and of the robot's own description, URDF (`urdf`:
//! import of a chain as a model, and the calibrated model written back onto it). The marker
//! readers share one shape: a header
//! ([`MarkerHeader`]) parsed when the file is opened, then a streaming iterator of
//! [`MarkerFrame`]s whose memory does not grow with the length of the recording. Positions are
//! always in metres, and a missing sample is `None` under one rule for every format
//! ([`is_missing`]). Every malformed input is an [`Error::Input`] naming the
//! file and the line, record or byte where it went wrong; no reader panics on bad input.
//!
//! [`open_markers`] leaves out what is not a marker position: the model outputs (angles,
//! forces, moments, powers) a C3D file lists in its POINT group ([`c3d::MODEL_OUTPUT_LISTS`]),
//! unless [`MarkerOptions::keep_model_outputs`] asks for them; [`MarkerSource::left_out`] says
//! how many were.

pub mod c3d;
pub mod nexus_csv;
pub mod poses;
pub mod ros2;
pub mod urdf;

use std::path::Path;

use crate::error::{Error, Result};

pub use c3d::{C3dInfo, C3dReader};
pub use nexus_csv::NexusReader;

/// What a marker recording holds, known before its first frame is read.
#[derive(Debug, Clone, PartialEq)]
pub struct MarkerHeader {
    /// Frame rate in Hz.
    pub rate_hz: f64,
    /// Marker names, in file order: `Subject:Marker` as a Nexus CSV writes them, or the C3D
    /// `POINT:LABELS` entry (trimmed).
    pub markers: Vec<String>,
    /// Frame number of the first frame (as the file numbers frames; Nexus and C3D count from 1).
    pub first_frame: i64,
    /// Factor that turned the file's units into metres (0.001 for mm).
    pub units_to_m: f64,
}

/// One frame of a marker recording.
#[derive(Debug, Clone, PartialEq)]
pub struct MarkerFrame {
    /// Frame number as the file gives it (C3D: `first_frame` + index).
    pub frame: i64,
    /// Sub-frame number (0 for trajectories).
    pub sub_frame: i64,
    /// One entry per marker of the header, in metres; `None` is a missing sample.
    pub positions_m: Vec<Option<[f64; 3]>>,
}

impl MarkerFrame {
    /// Time of this frame in seconds since frame `first_frame` of `header`.
    pub fn time_s(&self, header: &MarkerHeader) -> f64 {
        (self.frame - header.first_frame) as f64 / header.rate_hz
    }
}

/// The missing-sample rule shared by every format (issue 4, item 2): a sample is missing when any
/// coordinate is non-finite or all three are exactly zero. (An empty CSV cell and a negative C3D
/// residual word also mean missing; the readers check those before calling this.)
pub fn is_missing(xyz: [f64; 3]) -> bool {
    !xyz.iter().all(|v| v.is_finite()) || xyz == [0.0, 0.0, 0.0]
}

/// A streaming source of marker frames: any of the marker readers of this module.
pub trait MarkerSource: Iterator<Item = Result<MarkerFrame>> {
    /// The recording's header.
    fn header(&self) -> &MarkerHeader;
    /// Bytes read from the input so far (for a progress bar against the file size).
    fn bytes_read(&self) -> u64;
    /// Points of the file that are not in the header's markers, by the list that named them
    /// (e.g. `("ANGLES", 24)`): model outputs a C3D file holds beside its markers. Empty when
    /// every point is read.
    fn left_out(&self) -> &[(String, usize)] {
        &[]
    }
}

/// How [`open_markers_with`] reads a recording.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MarkerOptions {
    /// C3D: keep the points the POINT group's model-output lists name (angles in degrees,
    /// forces, moments, powers; [`c3d::MODEL_OUTPUT_LISTS`]) as if they were markers. Off by
    /// default: they are left out.
    pub keep_model_outputs: bool,
}

impl<R: std::io::BufRead> MarkerSource for NexusReader<R> {
    fn header(&self) -> &MarkerHeader {
        NexusReader::header(self)
    }
    fn bytes_read(&self) -> u64 {
        NexusReader::bytes_read(self)
    }
}

impl<R: std::io::Read> MarkerSource for C3dReader<R> {
    fn header(&self) -> &MarkerHeader {
        C3dReader::header(self)
    }
    fn bytes_read(&self) -> u64 {
        C3dReader::bytes_read(self)
    }
    fn left_out(&self) -> &[(String, usize)] {
        C3dReader::left_out(self)
    }
}

/// A C3D reader as `options` ask: without its model outputs unless they are kept.
fn c3d_with<R: std::io::Read>(r: C3dReader<R>, options: MarkerOptions) -> C3dReader<R> {
    if options.keep_model_outputs {
        r
    } else {
        r.without_model_outputs()
    }
}

/// Open a marker recording by its extension: `.csv` and `.txt` are Nexus exports (comma- or
/// tab-delimited), `.c3d` is C3D. `-` reads standard input and tells the two apart by content
/// ([`markers_from_reader`]). A C3D file's model outputs are left out
/// ([`MarkerOptions::default`]).
pub fn open_markers(path: &Path) -> Result<Box<dyn MarkerSource + Send>> {
    open_markers_with(path, MarkerOptions::default())
}

/// [`open_markers`] with `options`.
pub fn open_markers_with(path: &Path, options: MarkerOptions) -> Result<Box<dyn MarkerSource + Send>> {
    if path.as_os_str() == "-" {
        return markers_from_reader_with("<stdin>", std::io::BufReader::new(std::io::stdin()), options);
    }
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .unwrap_or_default();
    match ext.as_str() {
        "csv" | "txt" => Ok(Box::new(NexusReader::open(path)?)),
        "c3d" => Ok(Box::new(c3d_with(C3dReader::open(path)?, options))),
        _ => Err(Error::input(
            path,
            "file name",
            format!("unknown marker file type {ext:?}: expected .csv or .txt (Nexus export) or .c3d"),
        )),
    }
}

/// A marker recording from any reader, C3D or Nexus export told apart by the first two bytes
/// (a C3D file starts with its parameter block number, a small binary number, and the key
/// byte 0x50); `file_label` names it in messages. A C3D file's model outputs are left out.
pub fn markers_from_reader<R: std::io::BufRead + Send + 'static>(
    file_label: &str,
    r: R,
) -> Result<Box<dyn MarkerSource + Send>> {
    markers_from_reader_with(file_label, r, MarkerOptions::default())
}

/// [`markers_from_reader`] with `options`.
pub fn markers_from_reader_with<R: std::io::BufRead + Send + 'static>(
    file_label: &str,
    mut r: R,
    options: MarkerOptions,
) -> Result<Box<dyn MarkerSource + Send>> {
    let head = r.fill_buf().map_err(|e| Error::io(file_label, e))?;
    let is_c3d = head.len() >= 2 && head[1] == 0x50 && (2..0x20).contains(&head[0]);
    if is_c3d {
        Ok(Box::new(c3d_with(
            C3dReader::from_reader(file_label, r)?,
            options,
        )))
    } else {
        Ok(Box::new(NexusReader::from_reader(file_label, r)?))
    }
}
