//! The contract's fields of every point of a `dhcal.observations/1` document as columns: ids in
//! one string, joint values in one row-major table, measured positions and sigmas in one vector
//! each. This is what the fit walks, decoded straight from the document's bytes (see
//! [`crate::observations::decode_table`]): a large set then costs a few flat allocations rather
//! than two heap blocks per point, and the fit shares the columns instead of copying them.

use std::sync::Arc;

use nalgebra::Vector3;

use crate::observations::{Frame, Observation};

/// Points as columns, every point with the same number of joint values (`dof`). Built through
/// [`Columns`]; read-only once built (the joint and position columns are shared, not copied, by
/// whoever walks them).
#[derive(Debug, Clone, PartialEq)]
pub struct PointTable {
    dof: usize,
    ids: String,
    /// Where each id ends in `ids` (it starts where the one before ends).
    id_ends: Vec<usize>,
    joints: Arc<Vec<f64>>,
    positions: Arc<Vec<Vector3<f64>>>,
    sigma_m: Vec<Option<f64>>,
    /// Approach signs (`dof` per point, -1, 0 or +1), when any point has them.
    approach: Option<Arc<Vec<i8>>>,
    /// The document's frame.
    frame: Frame,
}

impl PointTable {
    /// The frame the positions are in (the document's `frame`).
    pub fn frame(&self) -> Frame {
        self.frame
    }

    /// The same points, their positions said to be in `frame`.
    pub fn in_frame(mut self, frame: Frame) -> PointTable {
        self.frame = frame;
        self
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.id_ends.len()
    }

    pub fn is_empty(&self) -> bool {
        self.id_ends.is_empty()
    }

    /// Joint values per point.
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// The first point whose id an earlier point already has, as `(earlier, later)`; `None`
    /// when every id is unique. Ids in strictly increasing order (as dhcal and most tools
    /// write them) are seen to be unique in one pass; others are hashed.
    pub fn first_repeated_id(&self) -> Option<(usize, usize)> {
        let n = self.len();
        if (1..n).all(|i| self.id(i - 1) < self.id(i)) {
            return None;
        }
        crate::names::first_repeat((0..n).map(|i| self.id(i)))
    }

    /// Point `i`'s id.
    pub fn id(&self, i: usize) -> &str {
        let start = if i == 0 { 0 } else { self.id_ends[i - 1] };
        &self.ids[start..self.id_ends[i]]
    }

    /// Every point's joint values in a row (`dof` per point), shared.
    pub fn joints(&self) -> &Arc<Vec<f64>> {
        &self.joints
    }

    /// Point `i`'s joint values.
    pub fn joints_of(&self, i: usize) -> &[f64] {
        &self.joints[i * self.dof..(i + 1) * self.dof]
    }

    /// Every point's measured position (m, base frame), shared.
    pub fn positions(&self) -> &Arc<Vec<Vector3<f64>>> {
        &self.positions
    }

    /// Every point's 1-sigma uncertainty, where it has one (m).
    pub fn sigma_m(&self) -> &[Option<f64>] {
        &self.sigma_m
    }

    /// The approach signs of every point (`dof` per point, row-major; 0 for a point without
    /// them), or `None` when no point has any.
    pub fn approach(&self) -> Option<&Arc<Vec<i8>>> {
        self.approach.as_ref()
    }

    /// The approach signs of point `i`, if the table has any.
    pub fn approach_of(&self, i: usize) -> Option<&[i8]> {
        self.approach
            .as_ref()
            .map(|a| &a[i * self.dof..(i + 1) * self.dof])
    }

    /// Every `stride`-th point (from the first), as a table of its own.
    pub fn every(&self, stride: usize) -> PointTable {
        let stride = stride.max(1);
        let picked: Vec<usize> = (0..self.len()).step_by(stride).collect();
        self.subset(&picked)
    }

    /// The points at `indices` (in that order), as a table of its own in the same frame.
    pub fn subset(&self, indices: &[usize]) -> PointTable {
        let mut c = Columns::new(self.dof, indices.len());
        for &i in indices {
            c.push_with(
                self.id(i),
                self.joints_of(i),
                self.positions[i].into(),
                self.sigma_m[i],
                self.approach_of(i),
            )
            .expect("a table's points are valid");
        }
        c.finish().in_frame(self.frame)
    }

    /// The same points with every position replaced by `f` of it (a change of frame): the ids,
    /// joints and sigmas are shared or copied, the frame is `frame`.
    pub fn map_positions(&self, frame: Frame, f: impl Fn(&Vector3<f64>) -> Vector3<f64>) -> PointTable {
        PointTable {
            dof: self.dof,
            ids: self.ids.clone(),
            id_ends: self.id_ends.clone(),
            joints: self.joints.clone(),
            positions: Arc::new(self.positions.iter().map(f).collect()),
            sigma_m: self.sigma_m.clone(),
            approach: self.approach.clone(),
            frame,
        }
    }

    /// The table of `points`, which have `dof` joint values each; `None` if one has not, or has
    /// a value that a validated document cannot have (see [`Columns::push`]).
    pub fn from_points(points: &[Observation], dof: usize) -> Option<PointTable> {
        let mut c = Columns::new(dof, points.len());
        for o in points {
            c.push_with(
                &o.id,
                &o.joints_rad,
                o.position_m,
                o.sigma_m,
                o.approach().as_deref(),
            )?;
        }
        Some(c.finish())
    }
}

/// A [`PointTable`] being built: plain vectors, appended to point by point or piece by piece.
#[derive(Debug, Clone, Default)]
pub struct Columns {
    dof: usize,
    ids: String,
    id_ends: Vec<usize>,
    joints: Vec<f64>,
    positions: Vec<Vector3<f64>>,
    sigma_m: Vec<Option<f64>>,
    /// Approach signs, from the first point that has any on (zeros before it).
    approach: Option<Vec<i8>>,
}

impl Columns {
    /// Empty, with room for about `points` points of `dof` joint values.
    pub fn new(dof: usize, points: usize) -> Self {
        Columns {
            dof,
            ids: String::with_capacity(points * 8),
            id_ends: Vec::with_capacity(points),
            joints: Vec::with_capacity(points * dof),
            positions: Vec::with_capacity(points),
            sigma_m: Vec::with_capacity(points),
            approach: None,
        }
    }

    pub fn len(&self) -> usize {
        self.id_ends.len()
    }

    pub fn is_empty(&self) -> bool {
        self.id_ends.is_empty()
    }

    /// Append one point; `None` (and nothing appended) unless it has `dof` joint values, all
    /// values are finite and a sigma is positive: what [`crate::observations::Observations::validate`]
    /// requires, so that a table only ever holds points a validated document holds.
    pub fn push(&mut self, id: &str, joints: &[f64], position: [f64; 3], sigma: Option<f64>) -> Option<()> {
        self.push_with(id, joints, position, sigma, None)
    }

    /// [`Columns::push`] with the point's approach signs (`dof` of -1, 0, +1), if it has any.
    pub fn push_with(
        &mut self,
        id: &str,
        joints: &[f64],
        position: [f64; 3],
        sigma: Option<f64>,
        approach: Option<&[i8]>,
    ) -> Option<()> {
        let finite = joints.iter().chain(&position).all(|v| v.is_finite());
        let sigma_ok = sigma.is_none_or(|s| s.is_finite() && s > 0.0);
        let approach_ok =
            approach.is_none_or(|a| a.len() == self.dof && a.iter().all(|s| (-1..=1).contains(s)));
        if joints.len() != self.dof || !finite || !sigma_ok || !approach_ok {
            return None;
        }
        match (approach, self.approach.as_mut()) {
            (Some(a), Some(v)) => v.extend_from_slice(a),
            (Some(a), None) => {
                let mut v = vec![0; self.len() * self.dof];
                v.extend_from_slice(a);
                self.approach = Some(v);
            }
            (None, Some(v)) => v.extend(std::iter::repeat_n(0, self.dof)),
            (None, None) => {}
        }
        self.ids.push_str(id);
        self.id_ends.push(self.ids.len());
        self.joints.extend_from_slice(joints);
        self.positions.push(Vector3::from(position));
        self.sigma_m.push(sigma);
        Some(())
    }

    /// Append every point of `other` (built for the same `dof`) after these.
    pub fn append(&mut self, other: Columns) {
        debug_assert_eq!(self.dof, other.dof);
        let base = self.ids.len();
        self.ids.push_str(&other.ids);
        self.id_ends.extend(other.id_ends.iter().map(|e| e + base));
        self.joints.extend_from_slice(&other.joints);
        let (before, added) = (self.len() - other.len(), other.len());
        match (self.approach.as_mut(), other.approach) {
            (Some(v), Some(o)) => v.extend(o),
            (Some(v), None) => v.extend(std::iter::repeat_n(0, added * self.dof)),
            (None, Some(o)) => {
                let mut v = vec![0; before * self.dof];
                v.extend(o);
                self.approach = Some(v);
            }
            (None, None) => {}
        }
        self.positions.extend_from_slice(&other.positions);
        self.sigma_m.extend_from_slice(&other.sigma_m);
    }

    pub fn finish(self) -> PointTable {
        PointTable {
            dof: self.dof,
            ids: self.ids,
            id_ends: self.id_ends,
            joints: Arc::new(self.joints),
            positions: Arc::new(self.positions),
            sigma_m: self.sigma_m,
            approach: self.approach.map(Arc::new),
            frame: Frame::Base,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(ids: &[&str]) -> PointTable {
        let points: Vec<Observation> = ids
            .iter()
            .map(|id| Observation {
                id: id.to_string(),
                joints_rad: vec![0.0],
                position_m: [0.0; 3],
                sigma_m: None,
                extra: Default::default(),
            })
            .collect();
        PointTable::from_points(&points, 1).expect("a table")
    }

    #[test]
    fn a_repeated_id_is_found_sorted_or_not() {
        assert_eq!(table(&["a", "b", "c"]).first_repeated_id(), None);
        assert_eq!(table(&["c", "a", "b"]).first_repeated_id(), None);
        assert_eq!(table(&["a", "b", "b"]).first_repeated_id(), Some((1, 2)));
        assert_eq!(
            table(&["b", "a", "c", "a", "b"]).first_repeated_id(),
            Some((1, 3))
        );
        // Prefixes are other ids ("p1" < "p10"), not repeats.
        assert_eq!(table(&["p1", "p10", "p2"]).first_repeated_id(), None);
        assert_eq!(table(&[]).first_repeated_id(), None);
    }
}
