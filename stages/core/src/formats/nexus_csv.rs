//! A streaming reader of the `Trajectories` section of a Vicon Nexus CSV export (and of the
//! tab-delimited `.txt` export): the header is parsed when the reader is made, then every data
//! row becomes one [`MarkerFrame`] with positions in metres, reading one line at a time so
//! memory stays flat however long the recording is.
//!
//! The layout Nexus writes, one section after another, each ended by a blank line:
//!
//! ```text
//! Trajectories
//! 100
//! ,,Subject:Marker1,,,Subject:Marker2,,,...
//! Frame,Sub Frame,X,Y,Z,X,Y,Z,...
//! ,,mm,mm,mm,mm,mm,mm,...
//! 1,0,12.5,-3.25,800.0,,,,...
//! ```
//!
//! What it accepts besides: CRLF or LF line endings, a UTF-8 byte-order mark, comma-only (or
//! empty) rows before the first section (Nexus 2.16), header rows padded with delimiters to the
//! full width, other sections (`Devices`, `Model Outputs`, `Joints`, ...) before or after
//! `Trajectories` (skipped), tab instead of comma as the delimiter (found from the first row that
//! holds either), units `mm`, `cm` or `m`, and the velocity and acceleration columns
//! (`X',Y',Z',X'',Y'',Z''`) Nexus adds under each marker when asked to (skipped: a marker's
//! columns run from its name to the next name, X,Y,Z first). An empty cell is a gap, and a
//! sample is missing when any of its three cells is empty or non-finite or all three are
//! exactly zero ([`super::is_missing`]).
//!
//! What it refuses, with the line number: no `Trajectories` section, a missing rate, names,
//! `Frame,Sub Frame,X,Y,Z` or units row, a marker name that appears twice in the names row
//! (which of the two would a reader of the name get?), a cell that is neither a number nor empty, a row with
//! fewer columns than the header promises, a value beyond the last marker's columns, frame
//! numbers that do not increase, and a last data row without a line ending (a truncated file).
//! The file is never read past the end of the `Trajectories` section.
//!
//! Cells are split by hand on the delimiter rather than with the `csv` crate: Nexus writes no
//! quoted cells, and reading line by line keeps the exact line number of every row (blank and
//! comma-only lines included) for the error messages. About 330 MB/s of CPU time in release.

use std::fs::File;
use std::io::{BufRead, BufReader, Read};
use std::path::Path;

use super::{is_missing, MarkerFrame, MarkerHeader};
use crate::error::{escape, quote, Error, Result};

/// Longest line accepted (a guard against a file that is not text: memory stays bounded).
const MAX_LINE_BYTES: usize = 64 << 20;

/// Streaming reader of a Nexus CSV `Trajectories` section; iterate it for the frames.
///
/// After the first error the iterator ends (it returns `None`), so a caller may `collect` or
/// `?` through it without looping on a broken file.
pub struct NexusReader<R: BufRead> {
    file: String,
    reader: R,
    /// Number (1-based) of the line now in `buf`.
    line_no: u64,
    buf: Vec<u8>,
    /// Whether the line in `buf` ended with a line feed.
    terminated: bool,
    /// Bytes consumed from the reader so far.
    bytes: u64,
    delim: Option<u8>,
    header: MarkerHeader,
    /// File units per metre (division is exact where `units_to_m` multiplication is not:
    /// 7 mm is 0.007 m, not 0.007000000000000001).
    per_m: f64,
    /// Per column: 0 to skip (Frame, Sub Frame, derivatives), else 1 + 3 x marker + axis.
    role: Vec<u32>,
    /// Columns the header defines.
    used_cols: usize,
    /// Coordinates of the row being parsed, and which samples have an empty cell.
    vals: Vec<f64>,
    gaps: Vec<bool>,
    pending: Option<MarkerFrame>,
    last: Option<(i64, i64)>,
    done: bool,
}

impl NexusReader<BufReader<File>> {
    /// Open the file at `path` and parse its header (up to the first data row).
    pub fn open(path: &Path) -> Result<NexusReader<BufReader<File>>> {
        let f = File::open(path).map_err(|e| Error::io(path, e))?;
        NexusReader::from_reader(&path.display().to_string(), BufReader::with_capacity(1 << 18, f))
    }
}

impl<R: BufRead> NexusReader<R> {
    /// Parse the header of a Nexus export read from `r` (up to and including the first data
    /// row); `file_label` names the input in error messages.
    pub fn from_reader(file_label: &str, r: R) -> Result<Self> {
        let mut me = NexusReader {
            file: file_label.to_string(),
            reader: r,
            line_no: 0,
            buf: Vec::with_capacity(4096),
            terminated: true,
            bytes: 0,
            delim: None,
            header: MarkerHeader {
                rate_hz: 0.0,
                markers: Vec::new(),
                first_frame: 1,
                units_to_m: 0.001,
            },
            per_m: 1000.0,
            role: Vec::new(),
            used_cols: 0,
            vals: Vec::new(),
            gaps: Vec::new(),
            pending: None,
            last: None,
            done: false,
        };
        me.find_trajectories()?;
        me.parse_header()?;
        // The first data row, for `first_frame`.
        if me.next_line()? && !me.is_blank() {
            let frame = me.parse_row()?;
            me.header.first_frame = frame.frame;
            me.pending = Some(frame);
        } else {
            return Err(me.err(
                "the Trajectories section has no frames: expected at least one data row after the units row",
            ));
        }
        Ok(me)
    }

    /// The header: rate, marker names, first frame, units.
    pub fn header(&self) -> &MarkerHeader {
        &self.header
    }

    /// Bytes read from the input so far (for a progress bar against the file size).
    pub fn bytes_read(&self) -> u64 {
        self.bytes
    }

    /// The input's name as given to the reader.
    pub fn file_label(&self) -> &str {
        &self.file
    }

    fn err(&self, message: impl Into<String>) -> Error {
        Error::input(&self.file, format!("line {}", self.line_no), message)
    }

    /// Read the next line into `buf` without its line ending. `false` at the end of the input.
    fn next_line(&mut self) -> Result<bool> {
        self.buf.clear();
        let n = (&mut self.reader)
            .take(MAX_LINE_BYTES as u64 + 1)
            .read_until(b'\n', &mut self.buf)
            .map_err(|e| Error::io(&self.file, e))?;
        if n == 0 {
            return Ok(false);
        }
        self.bytes += n as u64;
        self.line_no += 1;
        self.terminated = self.buf.last() == Some(&b'\n');
        if self.terminated {
            self.buf.pop();
            if self.buf.last() == Some(&b'\r') {
                self.buf.pop();
            }
        } else if self.buf.len() > MAX_LINE_BYTES {
            return Err(self.err(format!(
                "line longer than {MAX_LINE_BYTES} bytes: expected a text export of Nexus"
            )));
        }
        if self.line_no == 1 && self.buf.starts_with(b"\xEF\xBB\xBF") {
            self.buf.drain(..3);
        }
        if self.delim.is_none() {
            if self.buf.contains(&b'\t') {
                self.delim = Some(b'\t');
            } else if self.buf.contains(&b',') {
                self.delim = Some(b',');
            }
        }
        Ok(true)
    }

    /// The cells of the current line (header use: trimmed). A line that is not UTF-8 is refused
    /// (a Latin-1 export would otherwise turn marker names into U+FFFD silently).
    fn header_cells(&self) -> Result<Vec<String>> {
        let text = std::str::from_utf8(&self.buf).map_err(|e| self.not_utf8(e))?;
        Ok(match self.delim {
            Some(d) => text
                .split(d as char)
                .map(|c| c.trim().trim_matches('"').trim().to_string())
                .collect(),
            None => vec![text.trim().trim_matches('"').trim().to_string()],
        })
    }

    fn not_utf8(&self, e: std::str::Utf8Error) -> Error {
        let at = e.valid_up_to();
        self.err(format!(
            "byte {} of the line ({}) is not UTF-8: the file is not UTF-8 text; expected a \
             UTF-8 export (re-save a Latin-1 or Windows-1252 file as UTF-8)",
            at + 1,
            quote(&self.buf[at..(at + 4).min(self.buf.len())], 4)
        ))
    }

    /// A line with no content but delimiters and white space: the end of a section, or one of
    /// the comma-only rows Nexus 2.16 writes before the first section.
    fn is_blank(&self) -> bool {
        self.buf
            .iter()
            .all(|&b| b == b',' || b == b'\t' || b == b' ' || b == b'\r')
    }

    /// Skip to the line after the `Trajectories` section name.
    fn find_trajectories(&mut self) -> Result<()> {
        let mut seen: Vec<String> = Vec::new();
        loop {
            if !self.next_line()? {
                let found = if seen.is_empty() {
                    "no section at all".to_string()
                } else {
                    let seen: Vec<String> = seen.iter().map(|n| quote(n.as_bytes(), 40)).collect();
                    format!("only {}", seen.join(", "))
                };
                return Err(self.err(format!(
                    "the file ends without a Trajectories section (found {found}): \
                     expected a Vicon Nexus CSV export with trajectories"
                )));
            }
            if self.is_blank() {
                continue;
            }
            let cells = self.header_cells()?;
            let name = cells[0].as_str();
            if name.eq_ignore_ascii_case("Trajectories") {
                return Ok(());
            }
            let looks_like_section =
                !name.is_empty() && name.parse::<f64>().is_err() && cells[1..].iter().all(|c| c.is_empty());
            if !looks_like_section {
                return Err(self.err(format!(
                    "expected a section name (Trajectories, Devices, Model Outputs, ...), found {}",
                    quote(&self.buf, 60)
                )));
            }
            seen.push(name.to_string());
            // Skip the section: it ends at a blank line.
            while self.next_line()? {
                if self.is_blank() {
                    break;
                }
            }
        }
    }

    /// Parse the rate, names, axis and units rows of the `Trajectories` section.
    fn parse_header(&mut self) -> Result<()> {
        // Rate.
        if !self.next_line()? {
            return Err(self.err("the file ends after 'Trajectories': expected the frame rate in Hz"));
        }
        let cells = self.header_cells()?;
        let rate = cells[0].parse::<f64>().ok().filter(|r| r.is_finite() && *r > 0.0);
        let Some(rate) = rate else {
            return Err(self.err(format!(
                "expected the frame rate in Hz (e.g. 100) on the line after 'Trajectories', found {}",
                quote(cells[0].as_bytes(), 40)
            )));
        };
        self.header.rate_hz = rate;

        // Marker names.
        if !self.next_line()? || self.is_blank() {
            return Err(self.err("expected the row of marker names (,,Subject:Marker,,,...)"));
        }
        let names_line = self.line_no;
        let names = self.header_cells()?;

        // Axis row.
        if !self.next_line()? || self.is_blank() {
            return Err(self.err("expected the row Frame,Sub Frame,X,Y,Z,..."));
        }
        let axes = self.header_cells()?;
        if axes.len() < 2
            || !axes[0].eq_ignore_ascii_case("Frame")
            || !axes[1].eq_ignore_ascii_case("Sub Frame")
        {
            return Err(self.err(format!(
                "expected the row Frame,Sub Frame,X,Y,Z,..., found {}",
                quote(&self.buf, 60)
            )));
        }
        let used = axes.iter().rposition(|c| !c.is_empty()).map_or(0, |i| i + 1);
        if used <= 2 {
            return Err(self.err("expected X,Y,Z columns for the markers after Frame,Sub Frame, found none"));
        }
        let names_err = |msg: String| Error::input(&self.file, format!("line {names_line}"), msg);
        if names.first().is_some_and(|c| !c.is_empty()) || names.get(1).is_some_and(|c| !c.is_empty()) {
            return Err(names_err(
                "expected the marker names row to start with two empty cells (under Frame and Sub Frame)"
                    .into(),
            ));
        }
        if let Some(c) = names.iter().skip(used).position(|s| !s.is_empty()) {
            return Err(names_err(format!(
                "column {}: a marker name with no X,Y,Z columns under it",
                used + c + 1
            )));
        }
        // Each marker's columns run from its name to the next name: X, Y, Z, then optionally
        // derivatives (X', Y', Z', X'', ...) when Nexus exported velocities and accelerations.
        let starts: Vec<usize> = (2..used)
            .filter(|&c| names.get(c).is_some_and(|s| !s.is_empty()))
            .collect();
        if starts.first() != Some(&2) {
            return Err(names_err(
                "column 3: expected the name of the first marker (above its X column)".into(),
            ));
        }
        let axis = |c: usize| axes.get(c).map(String::as_str).unwrap_or("");
        let mut markers = Vec::with_capacity(starts.len());
        let mut role = vec![0u32; used];
        for (k, &start) in starts.iter().enumerate() {
            let end = starts.get(k + 1).copied().unwrap_or(used);
            let name = names[start].as_str();
            if let Some(prev) = markers.iter().position(|m: &String| m == name) {
                return Err(names_err(format!(
                    "column {}: marker name {name:?} appears twice (columns {} and {}): expected every marker once",
                    start + 1,
                    starts[prev] + 1,
                    start + 1
                )));
            }
            for (j, want) in ["X", "Y", "Z"].iter().enumerate() {
                let c = start + j;
                if c >= end || !axis(c).eq_ignore_ascii_case(want) {
                    let at_line = self.line_no;
                    return Err(Error::input(
                        &self.file,
                        format!("line {at_line}"),
                        format!(
                            "column {}: expected {want} under marker {name:?}, found {}",
                            c + 1,
                            quote(axis(c).as_bytes(), 20)
                        ),
                    ));
                }
                role[c] = (3 * k + j + 1) as u32;
            }
            for c in start + 3..end {
                let a = axis(c);
                let derivative = a.len() >= 2
                    && matches!(a.as_bytes()[0], b'X' | b'Y' | b'Z' | b'x' | b'y' | b'z')
                    && a[1..].bytes().all(|b| b == b'\'');
                if !derivative {
                    let message = if ["X", "Y", "Z"].iter().any(|w| a.eq_ignore_ascii_case(w)) {
                        format!(
                            "column {}: expected the name of the marker whose {a} column this is (marker {} has X,Y,Z already)",
                            c + 1,
                            k + 1
                        )
                    } else {
                        format!(
                            "column {}: expected a derivative column (X', Y'', ...) of marker {name:?} or another marker's name, found {}",
                            c + 1,
                            quote(a.as_bytes(), 20)
                        )
                    };
                    return Err(names_err(message));
                }
            }
            markers.push(name.to_string());
        }
        self.role = role;
        self.used_cols = used;
        self.header.markers = markers;

        // Units row.
        if !self.next_line()? || self.is_blank() {
            return Err(self.err("expected the units row (,,mm,mm,mm,...) after Frame,Sub Frame,X,Y,Z"));
        }
        let units = self.header_cells()?;
        if units[0].parse::<i64>().is_ok() {
            return Err(self.err(
                "expected the units row (,,mm,mm,mm,...) after Frame,Sub Frame,X,Y,Z, found a data row",
            ));
        }
        let mut unit: Option<&str> = None;
        for col in (2..used).filter(|&c| self.role[c] != 0) {
            let u = units.get(col).map(String::as_str).unwrap_or("");
            match unit {
                None => unit = Some(u),
                Some(prev) if prev != u => {
                    return Err(self.err(format!(
                        "column {}: unit {u:?} differs from {prev:?}: expected one unit for all coordinates",
                        col + 1
                    )))
                }
                Some(_) => {}
            }
        }
        let unit = unit.unwrap_or("");
        self.per_m = match unit {
            "mm" => 1000.0,
            "cm" => 100.0,
            "m" => 1.0,
            other => {
                return Err(self.err(format!(
                    "column 3: expected the unit mm, cm or m, found {}",
                    quote(other.as_bytes(), 20)
                )))
            }
        };
        self.header.units_to_m = 1.0 / self.per_m;
        Ok(())
    }

    /// Parse the data row now in `buf`.
    fn parse_row(&mut self) -> Result<MarkerFrame> {
        let n = self.header.markers.len();
        let delim = self.delim.unwrap_or(b',') as char;
        let text = match std::str::from_utf8(&self.buf) {
            Ok(t) => t,
            Err(e) => return Err(self.not_utf8(e)),
        };
        let mut cells = text.split(delim);
        let mut col = 0usize;
        let mut next_cell = |col: &mut usize| {
            *col += 1;
            cells.next()
        };
        let want_cols = self.used_cols;
        let short = |found: usize| {
            format!(
                "expected {want_cols} columns (Frame, Sub Frame and the X,Y,Z columns of {n} markers), found {found}: \
                 is the file truncated?"
            )
        };
        let frame_cell = next_cell(&mut col).unwrap_or("").trim();
        let Ok(frame) = frame_cell.parse::<i64>() else {
            return Err(self.err(format!(
                "column 1 (Frame): expected an integer frame number, found {}",
                quote(frame_cell.as_bytes(), 30)
            )));
        };
        let Some(sub_cell) = next_cell(&mut col) else {
            return Err(self.err(short(1)));
        };
        let sub_cell = sub_cell.trim();
        let Ok(sub_frame) = sub_cell.parse::<i64>() else {
            return Err(self.err(format!(
                "column 2 (Sub Frame): expected an integer, found {}",
                quote(sub_cell.as_bytes(), 30)
            )));
        };
        self.vals.clear();
        self.vals.resize(3 * n, 0.0);
        self.gaps.clear();
        self.gaps.resize(n, false);
        while let Some(cell) = next_cell(&mut col) {
            let cell = cell.trim_ascii();
            if col > want_cols {
                if !cell.is_empty() {
                    return Err(self.err(format!(
                        "column {col}: unexpected value {} after the last column of the header (column {want_cols})",
                        quote(cell.as_bytes(), 30)
                    )));
                }
                continue;
            }
            let r = self.role[col - 1];
            if r == 0 {
                continue;
            }
            let i = (r - 1) as usize;
            if cell.is_empty() {
                self.gaps[i / 3] = true;
                continue;
            }
            match cell.parse::<f64>() {
                Ok(x) => self.vals[i] = x,
                Err(_) => {
                    return Err(self.err(format!(
                        "column {col} ({} {}): expected a number or an empty cell, found {}",
                        escape(self.header.markers[i / 3].as_bytes(), 60),
                        ["X", "Y", "Z"][i % 3],
                        quote(cell.as_bytes(), 30)
                    )))
                }
            }
        }
        if col - 1 < want_cols {
            return Err(self.err(short(col - 1)));
        }
        let per_m = self.per_m;
        let positions = (0..n)
            .map(|k| {
                let xyz = [self.vals[3 * k], self.vals[3 * k + 1], self.vals[3 * k + 2]];
                if self.gaps[k] || is_missing(xyz) {
                    None
                } else {
                    Some([xyz[0] / per_m, xyz[1] / per_m, xyz[2] / per_m])
                }
            })
            .collect();
        if !self.terminated {
            return Err(self.err(
                "the file ends inside this row (no line ending): expected a complete row; is the file truncated?",
            ));
        }
        if let Some((pf, ps)) = self.last {
            if (frame, sub_frame) <= (pf, ps) {
                return Err(self.err(format!(
                    "frame {frame}.{sub_frame} follows frame {pf}.{ps}: expected increasing frame numbers"
                )));
            }
        }
        self.last = Some((frame, sub_frame));
        Ok(MarkerFrame {
            frame,
            sub_frame,
            positions_m: positions,
        })
    }
}

impl<R: BufRead> Iterator for NexusReader<R> {
    type Item = Result<MarkerFrame>;

    fn next(&mut self) -> Option<Self::Item> {
        if let Some(f) = self.pending.take() {
            return Some(Ok(f));
        }
        if self.done {
            return None;
        }
        let row = match self.next_line() {
            Ok(true) if !self.is_blank() => self.parse_row(),
            Ok(_) => {
                self.done = true;
                return None;
            }
            Err(e) => Err(e),
        };
        if row.is_err() {
            self.done = true;
        }
        Some(row)
    }
}
