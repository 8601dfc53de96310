//! `dhcal.observations/1`: static poses, each a joint vector paired with a measured position of
//! the tool point in the robot base frame. The document type is exactly the contract; optional
//! per-point fields beyond it (spread, samples, commanded target, approach) are typed where
//! dhcal writes them and carried through where it does not know them.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::error::{Error, Result};
use crate::point_table::{Columns, PointTable};

/// Schema tag of an observations document.
pub const SCHEMA: &str = "dhcal.observations/1";

/// The frame the positions of a document are in (its `frame` field).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Frame {
    /// `"base"`: the robot base frame, the frame the model's `base` places link 0 in.
    #[default]
    Base,
    /// `"measurement"`: the measuring instrument's own frame (a tracker, a camera); where the
    /// robot's base sits in it is unknown, and the fit finds it (see dhcal-fit's registration).
    Measurement,
}

impl Frame {
    /// The frame named by a document's `frame` field, `None` for any other value.
    pub fn parse(s: &str) -> Option<Frame> {
        match s {
            "base" => Some(Frame::Base),
            "measurement" => Some(Frame::Measurement),
            _ => None,
        }
    }

    /// The field's value.
    pub fn as_str(self) -> &'static str {
        match self {
            Frame::Base => "base",
            Frame::Measurement => "measurement",
        }
    }
}

/// One static pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    pub id: String,
    /// One value per movable link, in link order (rad, or m for prismatic joints).
    pub joints_rad: Vec<f64>,
    /// Measured tool point in the base frame, m.
    pub position_m: [f64; 3],
    /// 1-sigma isotropic uncertainty of `position_m`, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_m: Option<f64>,
    /// Optional further fields, kept sorted.
    #[serde(flatten)]
    pub extra: BTreeMap<String, Value>,
}

impl Observation {
    /// The point's approach signs (`approach`: per movable joint the sign of its last motion
    /// into the pose, -1, 0 or +1), if it has them and they are signs.
    pub fn approach(&self) -> Option<Vec<i8>> {
        let v = self.extra.get("approach")?.as_array()?;
        v.iter()
            .map(|s| s.as_i64().filter(|s| (-1..=1).contains(s)).map(|s| s as i8))
            .collect()
    }
}

/// The document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Observations {
    pub schema: String,
    pub frame: String,
    pub points: Vec<Observation>,
    /// Optional further top-level fields (provenance, ...).
    #[serde(flatten)]
    pub extra: BTreeMap<String, Value>,
}

/// The contract's fields of one pose only, for readers that need nothing else: decoding it skips
/// unknown fields instead of buffering them (serde's `flatten` does), several times faster on
/// large files.
#[derive(Debug, Clone, Deserialize)]
pub struct CorePoint {
    pub id: String,
    pub joints_rad: Vec<f64>,
    pub position_m: [f64; 3],
    #[serde(default)]
    pub sigma_m: Option<f64>,
    /// The approach signs, which the joint model needs (see [`Observation::approach`]).
    #[serde(default)]
    pub approach: Option<Vec<i8>>,
}

/// [`Observations`] with [`CorePoint`]s.
#[derive(Debug, Clone, Deserialize)]
pub struct CoreObservations {
    pub schema: String,
    pub frame: String,
    pub points: Vec<CorePoint>,
}

impl From<CorePoint> for Observation {
    fn from(p: CorePoint) -> Self {
        let mut extra = BTreeMap::new();
        if let Some(a) = p.approach {
            extra.insert("approach".to_string(), Value::from(a));
        }
        Observation {
            id: p.id,
            joints_rad: p.joints_rad,
            position_m: p.position_m,
            sigma_m: p.sigma_m,
            extra,
        }
    }
}

impl From<CoreObservations> for Observations {
    fn from(c: CoreObservations) -> Self {
        Observations {
            schema: c.schema,
            frame: c.frame,
            points: c.points.into_iter().map(Into::into).collect(),
            extra: BTreeMap::new(),
        }
    }
}

/// Decode a `dhcal.observations/1` document's contract fields into a [`PointTable`] of points
/// with `dof` joint values each, a large document on several threads (see [`split_decode`]).
/// Any document that does not decode that way, including every bad one, goes through
/// [`crate::artefact::decode_json`] and [`Observations::validate`], whose errors name the file,
/// line and field: the table holds exactly what a validated document holds.
pub fn decode_table(file: &str, bytes: &[u8], dof: usize) -> Result<PointTable> {
    let pieces = crate::par::threads().min(bytes.len() / SPLIT_MIN_BYTES).max(1);
    if let Some(table) = split_decode(bytes, pieces, dof) {
        if let Some((first, again)) = table.first_repeated_id() {
            return Err(repeated_id(file, table.id(again), first, again));
        }
        return Ok(table);
    }
    let doc: Observations = crate::artefact::decode_json::<CoreObservations>(file, bytes, SCHEMA)?.into();
    doc.validate(file, Some(dof))?;
    let frame = Frame::parse(&doc.frame).expect("a validated document's frame is known");
    Ok(PointTable::from_points(&doc.points, dof)
        .expect("a validated document's points make a table")
        .in_frame(frame))
}

/// The error for point `again` repeating the id of point `first`.
fn repeated_id(file: &str, id: &str, first: usize, again: usize) -> Error {
    Error::input(
        file,
        format!("field points[{again}].id"),
        format!(
            "id {id:?} is already that of points[{first}]: ids must be unique (every later artefact \
             names a point by its id)"
        ),
    )
}

/// Bytes of document per thread below which splitting does not pay.
const SPLIT_MIN_BYTES: usize = 1 << 19;

/// Decode a document in pieces: the top-level `points` array is cut at element boundaries
/// (`,` then `{"id"`, found near evenly spaced offsets) and every piece is read on its own
/// thread, by the strict scanner of [`crate::points_scan`] when its points are plain and
/// otherwise by serde_json as an array of its own; the rest of the document is parsed with the
/// array emptied. Sound without a full scan: if `[A]`, `[B]` and `[C` + `]...` each parse, then
/// the original `[A,B,C]...` is exactly their elements in order (a cut that fell inside a string
/// or a nested value leaves a piece that does not parse). Up to `pieces` pieces (one reads the
/// array whole); `None` when anything fails or the document is not one [`decode_table`] accepts
/// (schema, frame, `dof` joint values per point, finite values, positive sigmas), and the caller
/// then decodes the document whole.
pub fn split_decode(bytes: &[u8], pieces: usize, dof: usize) -> Option<PointTable> {
    let open = top_level_array(bytes, b"points")?;
    let body = bytes.len() - open;
    if pieces < 1 {
        return None;
    }
    // Cut points: commas just before an element's `{"id"`, searched forward from even offsets.
    // (Each search starts past the cut before, so the cuts ascend.)
    let mut cuts = vec![open];
    for i in 1..pieces {
        let from = (open + body * i / pieces).max(cuts[cuts.len() - 1] + 1);
        cuts.push(next_cut(bytes, from)?);
    }
    let spans: Vec<(usize, Option<usize>)> = (0..cuts.len())
        .map(|k| (cuts[k], cuts.get(k + 1).copied()))
        .collect();
    // Each piece: its points, and for the last one where the array ends (just past its `]`).
    let parsed = crate::par::par_map(&spans, |&(from, to)| -> Option<(Columns, usize)> {
        // Plain points are read by the strict scanner; anything else by serde_json.
        if let Some(fast) = crate::points_scan::scan_points(bytes, from, to, dof) {
            return Some(fast);
        }
        let mut buf = Vec::with_capacity(to.unwrap_or(bytes.len()) - from + 1);
        buf.push(b'[');
        let (points, close) = match to {
            Some(to) => {
                buf.extend_from_slice(&bytes[from + 1..to]);
                buf.push(b']');
                (serde_json::from_slice::<Vec<CorePoint>>(&buf).ok()?, 0)
            }
            None => {
                buf.extend_from_slice(&bytes[from + 1..]);
                let mut stream = serde_json::Deserializer::from_slice(&buf).into_iter::<Vec<CorePoint>>();
                let v: Vec<CorePoint> = stream.next()?.ok()?;
                // buf[b] is bytes[from + b] past the first byte.
                (v, from + stream.byte_offset())
            }
        };
        let mut c = Columns::new(dof, points.len());
        for p in &points {
            c.push_with(
                &p.id,
                &p.joints_rad,
                p.position_m,
                p.sigma_m,
                p.approach.as_deref(),
            )?;
        }
        Some((c, close))
    });
    let parsed: Vec<(Columns, usize)> = parsed.into_iter().collect::<Option<_>>()?;
    let close = parsed.iter().map(|p| p.1).max().unwrap_or(0);
    // Into the first piece's columns, whose capacity (sized from its bytes) usually holds all.
    let mut pieces = parsed.into_iter().map(|p| p.0);
    let mut points = pieces.next().unwrap_or_default();
    for c in pieces {
        points.append(c);
    }
    // The rest of the document, with the array emptied: `..."points": [` + `]...`.
    if close < open + 2 || bytes[close - 1] != b']' {
        return None;
    }
    let mut head = Vec::with_capacity(open + 1 + bytes.len() - close + 1);
    head.extend_from_slice(&bytes[..open + 1]);
    head.extend_from_slice(&bytes[close - 1..]);
    let doc: CoreObservations = serde_json::from_slice(&head).ok()?;
    let frame = Frame::parse(&doc.frame)?;
    if !doc.points.is_empty() || doc.schema != SCHEMA {
        return None;
    }
    Some(points.finish().in_frame(frame))
}

/// Offset of the `[` opening the value of `key` in the top-level object, by a structural scan
/// of the document up to it (strings with escapes, nesting depth). `None` if the document is not
/// an object or the key is missing or its value is not an array.
fn top_level_array(bytes: &[u8], key: &[u8]) -> Option<usize> {
    let mut i = 0;
    let mut depth = 0usize;
    let mut expect_key = false;
    let mut matched = false;
    while i < bytes.len() {
        match bytes[i] {
            b'"' => {
                let start = i + 1;
                i += 1;
                while i < bytes.len() && bytes[i] != b'"' {
                    i += if bytes[i] == b'\\' { 2 } else { 1 };
                }
                if depth == 1 && expect_key {
                    matched = bytes.get(start..i) == Some(key);
                    expect_key = false;
                }
            }
            b'{' | b'[' => {
                if depth == 1 && matched {
                    return (bytes[i] == b'[').then_some(i);
                }
                depth += 1;
                expect_key = depth == 1 && bytes[i] == b'{';
            }
            b'}' | b']' => depth = depth.checked_sub(1)?,
            b',' if depth == 1 => {
                expect_key = true;
                matched = false;
            }
            c if depth == 1 && matched && !c.is_ascii_whitespace() && c != b':' => return None,
            _ => {}
        }
        i += 1;
    }
    None
}

/// The first `,` at or after `from` that is followed (after whitespace) by `{` and `"id"`.
fn next_cut(bytes: &[u8], from: usize) -> Option<usize> {
    let skip_ws = |mut j: usize| {
        while j < bytes.len() && bytes[j].is_ascii_whitespace() {
            j += 1;
        }
        j
    };
    let mut i = from;
    while i < bytes.len() {
        if bytes[i] == b',' {
            let j = skip_ws(i + 1);
            if bytes.get(j) == Some(&b'{') {
                let k = skip_ws(j + 1);
                if bytes.get(k..k + 4) == Some(b"\"id\"") {
                    return Some(i);
                }
            }
        }
        i += 1;
    }
    None
}

/// Every point's joint values in a row and their `[sin q, cos q]` (see
/// [`crate::kinematics::joint_trig`]): the tables the identifiability analysis walks.
pub fn joint_tables(points: &[Observation]) -> (Vec<f64>, Vec<[f64; 2]>) {
    let joints: Vec<f64> = points.iter().flat_map(|o| o.joints_rad.iter().copied()).collect();
    let trig = trig_table(&joints);
    (joints, trig)
}

/// `[sin q, cos q]` of every value of `joints` (see [`crate::kinematics::joint_trig_into`]),
/// filled in place on threads, each a contiguous run (a large set's table is tens of MB:
/// faulting its pages in on one core costs more than the sines).
pub fn trig_table(joints: &[f64]) -> Vec<[f64; 2]> {
    let n = joints.len();
    let mut trig = vec![[0.0; 2]; n];
    let parts = if n >= 1 << 15 { crate::par::threads() } else { 1 };
    let per = n.div_ceil(parts).max(1);
    std::thread::scope(|s| {
        let mut work = joints.chunks(per).zip(trig.chunks_mut(per));
        // The first run on this thread, the others on threads of their own.
        let first = work.next();
        for (q, t) in work {
            s.spawn(move || crate::kinematics::joint_trig_into(q, t));
        }
        if let Some((q, t)) = first {
            crate::kinematics::joint_trig_into(q, t);
        }
    });
    trig
}

impl Observations {
    /// New empty document in the base frame.
    pub fn new(points: Vec<Observation>) -> Self {
        Observations {
            schema: SCHEMA.to_string(),
            frame: "base".to_string(),
            points,
            extra: BTreeMap::new(),
        }
    }

    /// The document's frame (`Base` for an unknown value, which [`Self::validate`] refuses).
    pub fn frame(&self) -> Frame {
        Frame::parse(&self.frame).unwrap_or_default()
    }

    /// Check the schema tag, the frame, finiteness and that every point has `dof` joint values.
    pub fn validate(&self, file: &str, dof: Option<usize>) -> Result<()> {
        if self.schema != SCHEMA {
            return Err(crate::artefact::schema_mismatch(file, &self.schema, SCHEMA));
        }
        if Frame::parse(&self.frame).is_none() {
            return Err(Error::input(
                file,
                "field frame",
                format!(
                    "expected \"base\" (the robot base frame) or \"measurement\" (the measuring \
                     instrument's frame), got {:?}",
                    self.frame
                ),
            ));
        }
        for (i, p) in self.points.iter().enumerate() {
            if let Some(n) = dof {
                if p.joints_rad.len() != n {
                    return Err(Error::input(
                        file,
                        format!("field points[{i}].joints_rad (id {:?})", p.id),
                        format!(
                            "expected {n} joint values (one per movable link), got {}",
                            p.joints_rad.len()
                        ),
                    ));
                }
            }
            if let Some(k) = p.joints_rad.iter().position(|v| !v.is_finite()) {
                return Err(Error::input(
                    file,
                    format!("field points[{i}].joints_rad[{k}]"),
                    "expected a finite number",
                ));
            }
            if let Some(k) = p.position_m.iter().position(|v| !v.is_finite()) {
                return Err(Error::input(
                    file,
                    format!("field points[{i}].position_m[{k}]"),
                    "expected a finite number",
                ));
            }
            if let Some(a) = p.extra.get("approach") {
                let n = dof.unwrap_or(p.joints_rad.len());
                let ok = a.as_array().is_some_and(|v| {
                    v.len() == n
                        && v.iter()
                            .all(|s| s.as_i64().is_some_and(|s| (-1..=1).contains(&s)))
                });
                if !ok {
                    return Err(Error::input(
                        file,
                        format!("field points[{i}].approach (id {:?})", p.id),
                        format!(
                            "expected {n} approach signs (one per movable link: -1, 0 or 1, the sign of the \
                             joint's last motion into the pose), got {a}"
                        ),
                    ));
                }
            }
            if let Some(s) = p.sigma_m {
                if !(s.is_finite() && s > 0.0) {
                    return Err(Error::input(
                        file,
                        format!("field points[{i}].sigma_m"),
                        format!("expected a positive number of metres, got {s}"),
                    ));
                }
            }
        }
        if let Some((first, i)) = crate::names::first_repeat(self.points.iter().map(|p| p.id.as_str())) {
            return Err(repeated_id(file, &self.points[i].id, first, i));
        }
        Ok(())
    }
}
