//! The two raw formats a lab hands over, written as the devices write them: a Vicon Nexus CSV
//! export's Trajectories section (section name, rate, `Subject:Marker` row, `Frame,Sub Frame,X,Y,Z`
//! row, units row, mm with six decimals, CRLF, header rows padded with commas to the full width,
//! empty cells for a gap), and an encoder log (`time_s` plus one integer counts column per joint).

use std::io::Write;
use std::path::Path;

use dhcal_core::artefact::AtomicFile;
use dhcal_core::{Error, Result};
use nalgebra::Vector3;

/// A Nexus Trajectories export being written.
pub struct NexusWriter {
    out: AtomicFile,
    path: String,
    line: String,
}

impl NexusWriter {
    /// Write the five header rows for `markers` at `rate_hz`.
    pub fn create(path: &Path, rate_hz: u32, markers: &[String]) -> Result<Self> {
        let mut out = AtomicFile::create(path)?;
        let width = 2 + 3 * markers.len();
        let pad = |first: &str| format!("{first}{}\r\n", ",".repeat(width - 1));
        let mut head = pad("Trajectories");
        head.push_str(&pad(&rate_hz.to_string()));
        head.push_str(",,");
        let names: Vec<String> = markers.iter().map(|m| format!("{m},,")).collect();
        head.push_str(names.join(",").trim_end_matches(','));
        head.push_str(&",".repeat(2));
        head.push_str("\r\nFrame,Sub Frame");
        for _ in markers {
            head.push_str(",X,Y,Z");
        }
        head.push_str("\r\n,");
        for _ in markers {
            head.push_str(",mm,mm,mm");
        }
        head.push_str("\r\n");
        out.write_all(head.as_bytes())
            .map_err(|e| Error::output(path, e))?;
        Ok(NexusWriter {
            out,
            path: path.display().to_string(),
            line: String::with_capacity(64 * width),
        })
    }

    /// One frame; positions in m, `None` for a gap.
    pub fn frame(&mut self, frame: i64, positions_m: &[Option<Vector3<f64>>]) -> Result<()> {
        use std::fmt::Write as _;
        self.line.clear();
        let _ = write!(self.line, "{frame},0");
        for p in positions_m {
            match p {
                Some(p) => {
                    let _ = write!(
                        self.line,
                        ",{:.6},{:.6},{:.6}",
                        p[0] * 1e3,
                        p[1] * 1e3,
                        p[2] * 1e3
                    );
                }
                None => self.line.push_str(",,,"),
            }
        }
        self.line.push_str("\r\n");
        self.out
            .write_all(self.line.as_bytes())
            .map_err(|e| Error::output(&self.path, e))
    }

    /// Rename into place.
    pub fn commit(self) -> Result<()> {
        self.out.commit()
    }
}

/// An encoder log being written.
pub struct EncoderWriter {
    out: AtomicFile,
    path: String,
}

impl EncoderWriter {
    /// Header `time_column,<columns...>`.
    pub fn create(path: &Path, time_column: &str, columns: &[String]) -> Result<Self> {
        let mut out = AtomicFile::create(path)?;
        writeln!(out, "{time_column},{}", columns.join(",")).map_err(|e| Error::output(path, e))?;
        Ok(EncoderWriter {
            out,
            path: path.display().to_string(),
        })
    }

    /// One sample: time on the encoder clock (s) and counts.
    pub fn sample(&mut self, time_s: f64, counts: &[i64]) -> Result<()> {
        let c: Vec<String> = counts.iter().map(|c| c.to_string()).collect();
        writeln!(self.out, "{time_s:.6},{}", c.join(",")).map_err(|e| Error::output(&self.path, e))
    }

    /// Rename into place.
    pub fn commit(self) -> Result<()> {
        self.out.commit()
    }
}
