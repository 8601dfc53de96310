//! URDF import: read a robot description (roxmltree), extract the serial chain from one link to
//! another, and turn it into a standard-DH `dhcal.robot/1` model whose forward kinematics equals
//! the URDF's; and the way back, [`calibrated_onto`]: the original URDF text with the chain's
//! joint origins replaced so that its forward kinematics equals a calibrated model's.
//! (`crate::urdf` is something else: a fresh URDF written from a dhcal model alone.)
//!
//! **The conversion.** At the zero configuration every movable joint of the chain is a line in
//! the base link's frame (the joint frame's origin and its unit `axis`). Frame 0 sits on the first
//! axis: `z0` along it, the origin its point nearest the base link's origin, `x0` the base link's
//! `x` projected onto the plane normal to `z0` (so the base rotation is the identity when the
//! first axis is the base link's `z`), or horizontal when that projection would tilt the base by
//! more than 30 deg (then the base pitch is 0 and roll/pitch/yaw stay far from their singularity).
//! Each further frame follows from the common normal of two consecutive axes (DH:
//! `Tz(d) Rz(theta) Tx(a) Rx(alpha)`, `z_{i-1}` along joint `i`'s axis): skew axes give their
//! unique common normal; intersecting ones `a = 0`; parallel ones `d = 0` (the normal through the
//! previous origin). `x_i` is taken with `|theta| <= 90 deg` where the sign is free. Axes so
//! nearly parallel that their common normal's foot lies more than [`FAR_FOOT_M`] away (where
//! DH's `d` is ill-conditioned, and at rounding-error angles would lose the precision the model
//! must keep) get, instead, the parallel-axis link followed by a fixed link
//! `<joint>_to_<next joint>` that tilts `z` onto the next axis exactly, about a line through the
//! point where that axis crosses the previous frame's `xy` plane.
//! The last link is `d = theta = a = alpha = 0` (the last frame turns with the last joint), and
//! the tool point is the measured point in it. The DH `z` of every joint points along the URDF
//! `+axis`, so a joint value is the URDF joint position: revolute and continuous joints add to
//! `theta`, prismatic ones to `d`. Fixed URDF joints anywhere in the chain disappear into the
//! common normals, the base and the tool point.
//!
//! Each moving link carries `mass_kg` and `com_m`: the mass and centre of mass of every URDF link
//! rigidly attached to the joint's child link (through fixed joints, in or off the chain),
//! expressed in that model link's own frame (the frame after its DH transform).
//!
//! **The way back** ([`calibrated_onto`]): the calibrated model, placed by the nominal base, gives
//! every joint's axis line at the zero configuration. Each URDF child link keeps the pose it had
//! relative to its model link in the nominal import, turned minimally so that its joint's `axis`
//! lies on the calibrated line; the joint's `<origin>` is recomputed from that, while the fixed
//! joints between movable joints are left as written. Since both chains have the same axis lines
//! at zero and the same measured point, their forward kinematics agree at every configuration.
//! The measured point becomes a fixed frame `<tip>_measured_point` under the tip link and, when
//! the calibrated base differs from the nominal one, a fixed frame `dhcal_measurement_frame` under
//! the base link is the measurement frame in which the calibrated model's FK holds.

use std::collections::{HashMap, HashSet};
use std::ops::Range;

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3};

use crate::error::{Error, Result};
use crate::kinematics::Kinematics;
use crate::robot::{Convention, JointKind, Link, Robot};

/// The common normal of two nearly parallel axes (`|z_{i-1} x z_i|` below
/// [`NEARLY_PARALLEL_SIN`]) whose foot lies farther than this (m) from the previous frame's
/// origin is replaced by the parallel-axis link and a fixed tilt link (see the module
/// documentation): DH's `d` would be large and ill-conditioned there, and lose precision.
pub const FAR_FOOT_M: f64 = 2.0;

/// `|z_{i-1} x z_i|` below which two axes count as nearly parallel (about 5.7 deg).
pub const NEARLY_PARALLEL_SIN: f64 = 0.1;

/// Below this `|z_{i-1} x z_i|` two consecutive axes are taken as exactly parallel.
const PARALLEL_SIN: f64 = 1e-12;

/// The name of the fixed frame `calibrated_onto` adds under the base link when the calibrated
/// base differs from the nominal one.
pub const MEASUREMENT_FRAME: &str = "dhcal_measurement_frame";

/// A URDF joint type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UrdfJointType {
    Revolute,
    Continuous,
    Prismatic,
    Fixed,
    Planar,
    Floating,
}

impl UrdfJointType {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "revolute" => Self::Revolute,
            "continuous" => Self::Continuous,
            "prismatic" => Self::Prismatic,
            "fixed" => Self::Fixed,
            "planar" => Self::Planar,
            "floating" => Self::Floating,
            _ => return None,
        })
    }

    /// Whether the joint has one joint value dhcal can model (revolute, continuous, prismatic).
    pub fn is_movable(self) -> bool {
        matches!(self, Self::Revolute | Self::Continuous | Self::Prismatic)
    }
}

/// One `<joint>` of a URDF.
#[derive(Debug, Clone)]
pub struct UrdfJoint {
    pub name: String,
    pub kind: UrdfJointType,
    pub parent: String,
    pub child: String,
    /// `<origin>`: the joint frame in the parent link's frame (`rpy` as `Rz(y) Ry(p) Rx(r)`).
    pub origin: Isometry3<f64>,
    /// `<axis xyz>` as written (default `1 0 0`), in the joint frame; not normalised.
    pub axis: Vector3<f64>,
    /// `<limit lower upper>` (rad or m; a missing attribute is 0 as in URDF), if there is a
    /// `<limit>` element.
    pub limits: Option<[f64; 2]>,
    /// Whether the joint has a `<mimic>` element.
    pub mimic: bool,
    /// `line:column` of the element in the file.
    pub at: String,
    /// Byte range of the `<joint>` element in the text.
    pub range: Range<usize>,
    /// Byte range of its `<origin>` element, if written.
    pub origin_range: Option<Range<usize>>,
}

/// One `<link>` of a URDF: its name and, if any, its `<inertial>` mass (kg) and centre of mass
/// (m, in the link frame).
#[derive(Debug, Clone)]
pub struct UrdfLink {
    pub name: String,
    pub inertial: Option<(f64, Vector3<f64>)>,
}

/// A parsed URDF: the links and joints of its `<robot>` element, checked to form a forest
/// (every link declared, no link with two parents).
#[derive(Debug, Clone)]
pub struct Urdf {
    /// The file, as named in messages.
    pub file: String,
    /// `<robot name>`.
    pub name: String,
    pub links: Vec<UrdfLink>,
    pub joints: Vec<UrdfJoint>,
    /// Byte offset of the `</robot>` closing tag.
    robot_close: usize,
    parent_of: HashMap<String, usize>,
}

fn pos_of(doc: &roxmltree::Document, node: roxmltree::Node) -> String {
    let p = doc.text_pos_at(node.range().start);
    format!("line {}:{}", p.row, p.col)
}

/// Three finite numbers separated by white space.
fn triple(s: &str) -> Option<Vector3<f64>> {
    let v: Vec<f64> = s
        .split_whitespace()
        .map(|t| t.parse::<f64>().ok().filter(|x| x.is_finite()))
        .collect::<Option<_>>()?;
    (v.len() == 3).then(|| Vector3::new(v[0], v[1], v[2]))
}

/// `Rz(yaw) Ry(pitch) Rx(roll)`, URDF's and dhcal's rotation from `[roll, pitch, yaw]`.
pub fn rpy_rotation(rpy: Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rpy.z)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), rpy.y)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), rpy.x)
}

/// `[roll, pitch, yaw]` (rad) of a rotation, `R = Rz(yaw) Ry(pitch) Rx(roll)`, accurate near
/// pitch = +-90 deg too: pitch from the first column, yaw from its horizontal part, and roll from
/// what remains (`Ry(pitch)^T Rz(yaw)^T R`), so the three always compose back to `R` within
/// rounding even where roll and yaw are individually ill-defined.
pub fn rpy_of(r: &Matrix3<f64>) -> Vector3<f64> {
    let h = r[(0, 0)].hypot(r[(1, 0)]);
    let pitch = (-r[(2, 0)]).atan2(h);
    let yaw = r[(1, 0)].atan2(r[(0, 0)]);
    let rest = Rotation3::from_axis_angle(&Vector3::y_axis(), -pitch).matrix()
        * Rotation3::from_axis_angle(&Vector3::z_axis(), -yaw).matrix()
        * r;
    let roll = rest[(2, 1)].atan2(rest[(1, 1)]);
    Vector3::new(roll, pitch, yaw)
}

fn iso(t: Vector3<f64>, r: UnitQuaternion<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(t), r)
}

impl Urdf {
    /// Parse URDF `text`; `file` names it in messages. Refuses text that is not XML, a root that
    /// is not `<robot>`, links and joints without names, repeated names, unknown joint types,
    /// numbers that are not finite, joints whose links are not declared, and a link with two
    /// parent joints (a kinematic loop).
    pub fn parse(file: &str, text: &str) -> Result<Self> {
        let doc = roxmltree::Document::parse(text).map_err(|e| {
            let p = e.pos();
            Error::input(
                file,
                format!("line {}:{}", p.row, p.col),
                format!("not well-formed XML ({e}); expected a URDF document"),
            )
        })?;
        let root = doc.root_element();
        if root.tag_name().name() != "robot" {
            return Err(Error::input(
                file,
                format!("{} <{}>", pos_of(&doc, root), root.tag_name().name()),
                "expected a URDF whose root element is <robot>",
            ));
        }
        if let Some(x) = root
            .descendants()
            .find(|n| n.is_element() && n.tag_name().namespace() == Some("http://www.ros.org/wiki/xacro"))
        {
            return Err(Error::input(
                file,
                format!("{} <xacro:{}>", pos_of(&doc, x), x.tag_name().name()),
                "a xacro macro file: expected a URDF (expand it first: `xacro FILE > robot.urdf`)",
            ));
        }
        let name = root.attribute("name").unwrap_or("").to_string();
        let mut links = Vec::new();
        let mut link_names = HashSet::new();
        for n in root.children().filter(|n| n.has_tag_name("link")) {
            let at = pos_of(&doc, n);
            let Some(lname) = n.attribute("name") else {
                return Err(Error::input(
                    file,
                    format!("<link> ({at})"),
                    "expected a name attribute",
                ));
            };
            let here = format!("link {lname:?} ({at})");
            if !link_names.insert(lname.to_string()) {
                return Err(Error::input(file, here, "a link of this name is declared twice"));
            }
            let inertial = match n.children().find(|c| c.has_tag_name("inertial")) {
                None => None,
                Some(inr) => {
                    let mass = inr
                        .children()
                        .find(|c| c.has_tag_name("mass"))
                        .and_then(|m| m.attribute("value"));
                    let mass = match mass.map(|m| m.trim().parse::<f64>()) {
                        Some(Ok(m)) if m.is_finite() && m >= 0.0 => m,
                        other => {
                            return Err(Error::input(
                                file,
                                format!("{here} <inertial><mass>"),
                                format!(
                                    "expected value=\"M\" with a finite mass >= 0 kg, got {:?}",
                                    other.map(|_| mass.unwrap_or(""))
                                ),
                            ))
                        }
                    };
                    let com = match inr.children().find(|c| c.has_tag_name("origin")) {
                        None => Vector3::zeros(),
                        Some(o) => {
                            let xyz = o.attribute("xyz").unwrap_or("0 0 0");
                            triple(xyz).ok_or_else(|| {
                                Error::input(
                                    file,
                                    format!("{here} <inertial><origin xyz>"),
                                    format!("expected three finite numbers (m), got {xyz:?}"),
                                )
                            })?
                        }
                    };
                    Some((mass, com))
                }
            };
            links.push(UrdfLink {
                name: lname.to_string(),
                inertial,
            });
        }
        let mut joints = Vec::new();
        let mut joint_names = HashSet::new();
        let mut parent_of: HashMap<String, usize> = HashMap::new();
        for n in root.children().filter(|n| n.has_tag_name("joint")) {
            let at = pos_of(&doc, n);
            let Some(jname) = n.attribute("name") else {
                return Err(Error::input(
                    file,
                    format!("<joint> ({at})"),
                    "expected a name attribute",
                ));
            };
            let here = format!("joint {jname:?} ({at})");
            if !joint_names.insert(jname.to_string()) {
                return Err(Error::input(file, here, "a joint of this name is declared twice"));
            }
            let ty = n.attribute("type").unwrap_or("");
            let kind = UrdfJointType::parse(ty).ok_or_else(|| {
                Error::input(
                    file,
                    here.clone(),
                    format!(
                        "unknown joint type {ty:?}: expected revolute, continuous, prismatic, fixed, \
                         planar or floating"
                    ),
                )
            })?;
            let child_el = |tag: &str| n.children().find(|c| c.has_tag_name(tag));
            let link_of = |tag: &str| -> Result<String> {
                let l = child_el(tag).and_then(|c| c.attribute("link")).ok_or_else(|| {
                    Error::input(
                        file,
                        format!("{here} <{tag}>"),
                        format!("expected <{tag} link=\"...\"/>"),
                    )
                })?;
                if !link_names.contains(l) {
                    return Err(Error::input(
                        file,
                        format!("{here} <{tag}>"),
                        format!("link {l:?} is not declared as a <link> of the robot"),
                    ));
                }
                Ok(l.to_string())
            };
            let parent = link_of("parent")?;
            let child = link_of("child")?;
            let origin_el = child_el("origin");
            let attr3 = |el: Option<roxmltree::Node>, tag: &str, attr: &str, default: &str, unit: &str| {
                let s = el.and_then(|e| e.attribute(attr)).unwrap_or(default);
                triple(s).ok_or_else(|| {
                    Error::input(
                        file,
                        format!("{here} <{tag} {attr}>"),
                        format!("expected three finite numbers ({unit}), got {s:?}"),
                    )
                })
            };
            let xyz = attr3(origin_el, "origin", "xyz", "0 0 0", "m")?;
            let rpy = attr3(origin_el, "origin", "rpy", "0 0 0", "rad")?;
            let axis = attr3(child_el("axis"), "axis", "xyz", "1 0 0", "a direction")?;
            let limits = match child_el("limit") {
                None => None,
                Some(l) => {
                    let mut v = [0.0; 2];
                    for (k, attr) in ["lower", "upper"].iter().enumerate() {
                        if let Some(s) = l.attribute(*attr) {
                            v[k] = s
                                .trim()
                                .parse::<f64>()
                                .ok()
                                .filter(|x| x.is_finite())
                                .ok_or_else(|| {
                                    Error::input(
                                        file,
                                        format!("{here} <limit {attr}>"),
                                        format!("expected a finite number, got {s:?}"),
                                    )
                                })?;
                        }
                    }
                    if v[0] > v[1] {
                        return Err(Error::input(
                            file,
                            format!("{here} <limit>"),
                            format!("expected lower <= upper, got lower {} > upper {}", v[0], v[1]),
                        ));
                    }
                    Some(v)
                }
            };
            if let Some(&other) = parent_of.get(&child) {
                let o: &UrdfJoint = &joints[other];
                return Err(Error::input(
                    file,
                    here,
                    format!(
                        "kinematic loop: link {child:?} is already the child of joint {:?} ({}); a \
                         URDF is a tree, expected one parent joint per link",
                        o.name, o.at
                    ),
                ));
            }
            parent_of.insert(child.clone(), joints.len());
            joints.push(UrdfJoint {
                name: jname.to_string(),
                kind,
                parent,
                child,
                origin: iso(xyz, rpy_rotation(rpy)),
                axis,
                limits,
                mimic: child_el("mimic").is_some(),
                at,
                range: n.range(),
                origin_range: origin_el.map(|o| o.range()),
            });
        }
        let r = root.range();
        let robot_close = text[r.clone()].rfind("</").map(|k| r.start + k).unwrap_or(r.end);
        Ok(Urdf {
            file: file.to_string(),
            name,
            links,
            joints,
            robot_close,
            parent_of,
        })
    }

    fn link(&self, name: &str) -> Option<&UrdfLink> {
        self.links.iter().find(|l| l.name == name)
    }

    /// The joints from link `base` down to link `tip`, in order (indices into `joints`). Refuses
    /// an undeclared link, a tip that is not a descendant of the base, and a loop.
    pub fn chain(&self, base: &str, tip: &str) -> Result<Vec<usize>> {
        for (flag, l) in [("--base", base), ("--tip", tip)] {
            if self.link(l).is_none() {
                return Err(Error::input(
                    &self.file,
                    format!("link {l:?}"),
                    format!("no such <link> in the URDF (named by {flag})"),
                ));
            }
        }
        let mut chain = Vec::new();
        let mut cur = tip;
        let mut seen = HashSet::new();
        while cur != base {
            if !seen.insert(cur) {
                return Err(Error::input(
                    &self.file,
                    format!("link {cur:?}"),
                    "kinematic loop: the joints above this link lead back to it; expected a tree",
                ));
            }
            let Some(&j) = self.parent_of.get(cur) else {
                return Err(Error::input(
                    &self.file,
                    format!("link {tip:?}"),
                    format!(
                        "not on a serial path from base link {base:?}: going up from it ends at the \
                         root link {cur:?}; expected the tip to be a descendant of the base"
                    ),
                ));
            };
            chain.push(j);
            cur = &self.joints[j].parent;
        }
        chain.reverse();
        Ok(chain)
    }

    /// Mass (kg) and mass-weighted centre (kg m, in `frame`'s coordinates, `frame` the pose of
    /// `link`) of `link` and everything attached below it through fixed joints; `None` when no
    /// such link has an `<inertial>`.
    fn rigid_mass(&self, link: &str, frame: Isometry3<f64>) -> Option<(f64, Vector3<f64>)> {
        let mut total: Option<(f64, Vector3<f64>)> = None;
        let mut stack = vec![(link.to_string(), frame)];
        while let Some((l, pose)) = stack.pop() {
            if let Some((m, c)) = self.link(&l).and_then(|u| u.inertial) {
                let (tm, tc) = total.get_or_insert((0.0, Vector3::zeros()));
                *tm += m;
                *tc += (pose * Point3::from(c)).coords * m;
            }
            for j in self
                .joints
                .iter()
                .filter(|j| j.parent == l && j.kind == UrdfJointType::Fixed)
            {
                stack.push((j.child.clone(), pose * j.origin));
            }
        }
        total
    }
}

/// A movable joint of the chain at the zero configuration.
struct Axis {
    /// Index into `Urdf::joints`.
    joint: usize,
    /// The joint frame (= its child link's frame at zero) in the base link's frame.
    frame: Isometry3<f64>,
    /// Unit axis in the base link's frame.
    dir: Unit<Vector3<f64>>,
}

/// The chain's fixed geometry at zero: the movable joints, and the measured point's frame (the
/// tip link) in the base link's frame.
fn chain_axes(urdf: &Urdf, chain: &[usize]) -> Result<(Vec<Axis>, Isometry3<f64>)> {
    let mut t = Isometry3::identity();
    let mut axes = Vec::new();
    for &j in chain {
        let u = &urdf.joints[j];
        let here = format!("joint {:?} ({})", u.name, u.at);
        match u.kind {
            UrdfJointType::Planar | UrdfJointType::Floating => {
                return Err(Error::input(
                    &urdf.file,
                    here,
                    format!(
                        "a {} joint has more than one joint value; expected revolute, continuous, \
                         prismatic or fixed joints between base and tip",
                        if u.kind == UrdfJointType::Planar {
                            "planar"
                        } else {
                            "floating"
                        }
                    ),
                ))
            }
            _ if u.mimic && u.kind.is_movable() => {
                return Err(Error::input(
                    &urdf.file,
                    format!("{here} <mimic>"),
                    "mimic joints are not supported on the chain: expected independent joints",
                ))
            }
            _ => {}
        }
        t *= u.origin;
        if u.kind.is_movable() {
            let n = u.axis.norm();
            if n <= 1e-12 || n.is_nan() {
                return Err(Error::input(
                    &urdf.file,
                    format!("{here} <axis xyz>"),
                    "zero axis: expected a non-zero direction for a movable joint",
                ));
            }
            axes.push(Axis {
                joint: j,
                frame: t,
                dir: Unit::new_normalize(t.rotation * u.axis),
            });
        }
    }
    Ok((axes, t))
}

fn dh(d: f64, theta: f64, a: f64, alpha: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.0, 0.0, d),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta),
    ) * Isometry3::from_parts(
        Translation3::new(a, 0.0, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), alpha),
    )
}

/// Frame 0: on the first axis (see the module documentation).
fn frame_zero(first: &Axis) -> Isometry3<f64> {
    let z = first.dir.into_inner();
    let p = first.frame.translation.vector;
    let origin = p - z * p.dot(&z);
    let proj = Vector3::x() - z * z.x;
    let x = if proj.norm() > 0.1 && (proj.normalize().z).abs() <= 0.5 {
        proj.normalize()
    } else {
        let h = Vector3::z().cross(&z);
        let h = if h.norm() > 1e-9 {
            h.normalize()
        } else {
            proj.normalize()
        };
        if h.x < -1e-12 || (h.x.abs() <= 1e-12 && h.y < 0.0) {
            -h
        } else {
            h
        }
    };
    let y = z.cross(&x);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    iso(origin, UnitQuaternion::from_rotation_matrix(&r))
}

/// `v` with rounding noise below 1e-15 (and `-0`) written as 0: the model reads as the URDF does.
fn clean(v: f64) -> f64 {
    if v.abs() < 1e-15 {
        0.0
    } else {
        v
    }
}

/// The result of [`import`].
#[derive(Debug, Clone)]
pub struct Imported {
    /// The model (standard DH), named after the URDF's robot.
    pub robot: Robot,
    /// The chain's joints from base to tip (indices into `Urdf::joints`).
    pub chain: Vec<usize>,
    /// Per movable joint, in order: the index of its model link.
    pub moving_links: Vec<usize>,
}

/// A name as the model needs it: non-empty, without `.`, `*`, `?`, `,`, `=`, not `base`.
fn model_name_ok(n: &str) -> bool {
    !n.is_empty() && !n.contains(['.', '*', '?', ',', '=']) && n != "base"
}

/// Import the chain from link `base` to link `tip` of `urdf` as a standard-DH model whose tool
/// point is `point` (m, in the tip link's frame). See the module documentation.
pub fn import(urdf: &Urdf, base: &str, tip: &str, point: Vector3<f64>) -> Result<Imported> {
    let chain = urdf.chain(base, tip)?;
    let (axes, tip_pose) = chain_axes(urdf, &chain)?;
    if axes.is_empty() {
        return Err(Error::input(
            &urdf.file,
            format!("chain {base:?} -> {tip:?}"),
            "no revolute, continuous or prismatic joint between base and tip; expected at least one",
        ));
    }
    let mut names = HashSet::new();
    for a in &axes {
        let u = &urdf.joints[a.joint];
        if !model_name_ok(&u.name) {
            return Err(Error::input(
                &urdf.file,
                format!("joint {:?} ({})", u.name, u.at),
                "a model link takes this joint's name, which must be non-empty, without '.', '*', \
                 '?', ',' or '=' and not \"base\"",
            ));
        }
        names.insert(u.name.clone());
    }
    let f0 = frame_zero(&axes[0]);
    let mut frame = f0;
    let mut links = Vec::new();
    let mut moving_links = Vec::new();
    for (k, ax) in axes.iter().enumerate() {
        let u = &urdf.joints[ax.joint];
        let joint = match u.kind {
            UrdfJointType::Prismatic => JointKind::Prismatic,
            _ => JointKind::Revolute,
        };
        let limits = match u.kind {
            UrdfJointType::Continuous => None,
            _ => u.limits,
        };
        let link = |name: String, joint, d, theta, a, alpha| Link {
            name,
            joint,
            d,
            theta,
            a,
            alpha,
            limits: if joint == JointKind::Fixed { None } else { limits },
            mass: None,
            com: None,
            backlash: None,
            compliance: None,
            extra: Default::default(),
        };
        let mut tilt = None;
        let (d, theta, a, alpha) = match axes.get(k + 1) {
            None => (0.0, 0.0, 0.0, 0.0),
            Some(next) => {
                let inv = frame.inverse();
                let p = (inv * Point3::from(next.frame.translation.vector)).coords;
                let w = inv.rotation * next.dir.into_inner();
                let c = Vector3::z().cross(&w);
                let s = c.norm();
                // The common normal's feet: t on z_{k-1}, p + s2 w on the next axis.
                let (t, foot) = if s >= PARALLEL_SIN {
                    let b = w.z;
                    let e = -p.dot(&w);
                    let t = (b * e + p.z) / (s * s);
                    let s2 = (e + b * p.z) / (s * s);
                    (t, p + w * s2)
                } else {
                    (0.0, Vector3::zeros())
                };
                // (Only nearly parallel axes, within ~6 deg, can have a far foot that the tilt
                // link should replace; any other far foot is the robot's real size.)
                if s >= PARALLEL_SIN && (t.abs() <= FAR_FOOT_M || s > NEARLY_PARALLEL_SIN) {
                    let mut x = c / s;
                    if x.x < 0.0 {
                        x = -x;
                    }
                    let a = (foot - Vector3::z() * t).dot(&x);
                    let theta = x.y.atan2(x.x);
                    let y = Vector3::z().cross(&x);
                    (t, theta, a, (-w.dot(&y)).atan2(w.z))
                } else {
                    // Parallel (or so nearly that the foot is far): d = 0, the normal through
                    // the previous origin, to where the next axis crosses z = 0.
                    let cross = p - w * (p.z / w.z);
                    let r = cross.xy().norm();
                    let (theta, a) = if r > 1e-12 {
                        let x = cross.xy() / r;
                        if x.x < 0.0 {
                            ((-x.y).atan2(-x.x), -r)
                        } else {
                            (x.y.atan2(x.x), r)
                        }
                    } else {
                        (0.0, 0.0)
                    };
                    let g = Isometry3::from_parts(
                        Translation3::identity(),
                        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta),
                    );
                    let wg = g.rotation.inverse() * w;
                    if s >= PARALLEL_SIN {
                        let h = wg.xy().norm();
                        let th2 = if h > 0.0 { wg.x.atan2(-wg.y) } else { 0.0 };
                        tilt = Some((th2, h.atan2(wg.z)));
                        (0.0, theta, a, 0.0)
                    } else {
                        (0.0, theta, a, (-wg.y).atan2(wg.z))
                    }
                }
            }
        };
        let (d, theta, a, alpha) = (clean(d), clean(theta), clean(a), clean(alpha));
        let body = frame * dh(d, theta, a, alpha);
        let inertial = urdf.rigid_mass(&u.child, ax.frame);
        let mut l = link(u.name.clone(), joint, d, theta, a, alpha);
        if let Some((m, mc)) = inertial {
            l.mass = Some(m);
            l.com = (m > 0.0).then(|| (body.inverse() * Point3::from(mc / m)).coords.map(clean));
        }
        moving_links.push(links.len());
        links.push(l);
        frame = body;
        if let Some((th2, al2)) = tilt {
            let next = &urdf.joints[axes[k + 1].joint].name;
            let mut name = format!("{}_to_{}", u.name, next);
            while names.contains(&name) || !model_name_ok(&name) {
                name.push('_');
            }
            names.insert(name.clone());
            let (th2, al2) = (clean(th2), clean(al2));
            links.push(link(name, JointKind::Fixed, 0.0, th2, 0.0, al2));
            frame *= dh(0.0, th2, 0.0, al2);
        }
    }
    let tool = (frame.inverse() * (tip_pose * Point3::from(point)))
        .coords
        .map(clean);
    let r = f0.rotation.to_rotation_matrix();
    let robot = Robot {
        name: if urdf.name.is_empty() {
            tip.to_string()
        } else {
            urdf.name.clone()
        },
        convention: Convention::Dh,
        links,
        base_xyz: f0.translation.vector.map(clean),
        base_rpy: rpy_of(r.matrix()).map(clean),
        tool,
        has_base: true,
        has_tool: true,
        extra: Default::default(),
    };
    Ok(Imported {
        robot,
        chain,
        moving_links,
    })
}

/// Pose of frame 0 of `robot` (its base) as an isometry.
fn base_iso(robot: &Robot) -> Isometry3<f64> {
    iso(robot.base_xyz, rpy_rotation(robot.base_rpy))
}

/// A number for the URDF text: the shortest decimal that reads back as the same float, `0` for
/// magnitudes below 1e-13 (rounding noise: 1e-13 m, or 1e-13 rad at a 1 m lever; never `-0`).
fn num(v: f64) -> String {
    if v.abs() < 1e-13 {
        "0".to_string()
    } else {
        format!("{v}")
    }
}

fn origin_xml(t: &Isometry3<f64>) -> String {
    let v = t.translation.vector;
    let r = rpy_of(t.rotation.to_rotation_matrix().matrix());
    format!(
        "<origin xyz=\"{} {} {}\" rpy=\"{} {} {}\"/>",
        num(v.x),
        num(v.y),
        num(v.z),
        num(r.x),
        num(r.y),
        num(r.z)
    )
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A movable link's joint axis at zero: the link's index, a point on the axis and its unit
/// direction.
type ModelAxis = (usize, Vector3<f64>, Vector3<f64>);

/// The world (= base link) frames of `robot` at zero: per link, the frame after it, and per
/// movable link, its joint axis, with `robot`'s own base.
fn model_geometry(robot: &Robot) -> (Vec<Isometry3<f64>>, Vec<ModelAxis>) {
    let frames: Vec<Isometry3<f64>> = Kinematics::new(robot)
        .frames(&vec![0.0; robot.dof()])
        .into_iter()
        .map(|(r, o)| {
            iso(
                o,
                UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
            )
        })
        .collect();
    let base = base_iso(robot);
    let mut axes = Vec::new();
    for (i, l) in robot.links.iter().enumerate() {
        if l.joint == JointKind::Fixed {
            continue;
        }
        let at = match robot.convention {
            Convention::Dh if i == 0 => base,
            Convention::Dh => frames[i - 1],
            Convention::Mdh => frames[i],
        };
        axes.push((i, at.translation.vector, at.rotation * Vector3::z()));
    }
    (frames, axes)
}

/// What [`calibrated_onto`] needs besides the two models.
pub struct OntoInputs<'a> {
    /// The original URDF's text and its parse.
    pub text: &'a str,
    pub urdf: &'a Urdf,
    pub base: &'a str,
    pub tip: &'a str,
    /// The measured point in the tip link's frame, as at import (m).
    pub point: Vector3<f64>,
    /// The calibrated model and its file (named in messages).
    pub calibrated: &'a Robot,
    pub calibrated_file: &'a str,
    /// A line recorded in the comment before the added frames (provenance).
    pub note: &'a str,
}

/// The original URDF text with the chain's movable joints' `<origin>` replaced so that the chain
/// reproduces the calibrated model, plus the measured point's frame and, if the calibrated base
/// differs from the nominal one, the measurement frame (see the module documentation). Refuses a
/// calibrated model whose movable links do not match the chain's movable joints by name and kind.
pub fn calibrated_onto(inp: &OntoInputs) -> Result<String> {
    let urdf = inp.urdf;
    let cal = inp.calibrated;
    let nominal = import(urdf, inp.base, inp.tip, inp.point)?;
    let (axes, _) = chain_axes(urdf, &nominal.chain)?;
    let movable: Vec<&Link> = cal.links.iter().filter(|l| l.joint != JointKind::Fixed).collect();
    let expected: Vec<&str> = axes.iter().map(|a| urdf.joints[a.joint].name.as_str()).collect();
    let got: Vec<&str> = movable.iter().map(|l| l.name.as_str()).collect();
    if got != expected {
        return Err(Error::input(
            inp.calibrated_file,
            "field links",
            format!(
                "the movable links {got:?} ({} joints) do not match the URDF chain {:?} -> {:?} of \
                 {}, whose movable joints are {expected:?} ({} joints)",
                got.len(),
                inp.base,
                inp.tip,
                urdf.file,
                expected.len()
            ),
        ));
    }
    for (l, a) in movable.iter().zip(&axes) {
        let prismatic = urdf.joints[a.joint].kind == UrdfJointType::Prismatic;
        if prismatic != (l.joint == JointKind::Prismatic) {
            return Err(Error::input(
                inp.calibrated_file,
                format!("link {:?}", l.name),
                format!(
                    "is {:?} but URDF joint {:?} is {}",
                    l.joint,
                    l.name,
                    if prismatic { "prismatic" } else { "revolute" }
                ),
            ));
        }
    }
    let (nom_frames, _) = model_geometry(&nominal.robot);
    let b_nom = base_iso(&nominal.robot);
    let b_cal = base_iso(cal);
    // The calibrated chain placed by the nominal base: everything in base-link coordinates.
    let mut placed = cal.clone();
    placed.base_xyz = nominal.robot.base_xyz;
    placed.base_rpy = nominal.robot.base_rpy;
    let (cal_frames, cal_axes) = model_geometry(&placed);
    let cal_point = Kinematics::new(&placed).position(&vec![0.0; placed.dof()]);

    let mut edits: Vec<(Range<usize>, String)> = Vec::new();
    let mut prev = Isometry3::identity(); // pose of the last movable joint's child link, new chain
    let mut k = 0;
    for &j in &nominal.chain {
        let u = &urdf.joints[j];
        if !u.kind.is_movable() {
            prev *= u.origin;
            continue;
        }
        let parent = prev; // prev already carries the fixed joints since the last movable one
        let nominal_body = nom_frames[nominal.moving_links[k]];
        let (ci, ca, cw) = cal_axes[k];
        let rel = nominal_body.inverse() * axes[k].frame;
        let guess = cal_frames[ci] * rel;
        let g_dir = guess.rotation * u.axis.normalize();
        let turn = UnitQuaternion::rotation_between(&g_dir, &cw).unwrap_or_else(|| {
            // Opposite directions (not a calibration's small change): half a turn about any
            // normal.
            let n = g_dir.cross(&Vector3::x());
            let n = if n.norm() > 1e-6 {
                n
            } else {
                g_dir.cross(&Vector3::y())
            };
            UnitQuaternion::from_axis_angle(&Unit::new_normalize(n), std::f64::consts::PI)
        });
        let o = guess.translation.vector;
        let on_line = ca + cw * (o - ca).dot(&cw);
        let joint_frame = iso(on_line, turn * guess.rotation);
        let new_origin = parent.inverse() * joint_frame;
        let xml = origin_xml(&new_origin);
        match &u.origin_range {
            Some(r) => edits.push((r.clone(), xml)),
            None => {
                let close = inp.text[u.range.clone()]
                    .rfind("</")
                    .map(|p| u.range.start + p)
                    .unwrap_or(u.range.end);
                edits.push((close..close, format!("  {xml}\n  ")));
            }
        }
        prev = joint_frame;
        k += 1;
    }
    let tip_pose = prev;
    let point_in_tip = (tip_pose.inverse() * Point3::from(cal_point)).coords;

    let taken = |n: &str| urdf.links.iter().any(|l| l.name == n) || urdf.joints.iter().any(|j| j.name == n);
    let mut added = String::new();
    let mut frame = |name: &str, parent: &str, pose: &Isometry3<f64>, what: &str| -> Result<()> {
        let joint = format!("{name}_joint");
        for n in [name, joint.as_str()] {
            if taken(n) {
                return Err(Error::input(
                    &urdf.file,
                    format!("{n:?}"),
                    "a link or joint of this name exists already (a URDF written by `urdf --onto`?); \
                     expected the original URDF",
                ));
            }
        }
        added.push_str(&format!(
            "  <!-- {what} -->\n  <link name=\"{n}\"/>\n  <joint name=\"{j}\" type=\"fixed\">\n    \
             <parent link=\"{p}\"/>\n    <child link=\"{n}\"/>\n    {o}\n  </joint>\n",
            n = xml_escape(name),
            j = xml_escape(&joint),
            p = xml_escape(parent),
            o = origin_xml(pose)
        ));
        Ok(())
    };
    frame(
        &format!("{}_measured_point", inp.tip),
        inp.tip,
        &iso(point_in_tip, UnitQuaternion::identity()),
        "dhcal: the calibrated model's measured point",
    )?;
    let moved = (cal.base_xyz - nominal.robot.base_xyz).norm() > 1e-12
        || b_cal.rotation.angle_to(&b_nom.rotation) > 1e-12;
    if moved {
        frame(
            MEASUREMENT_FRAME,
            inp.base,
            &(b_nom * b_cal.inverse()),
            "dhcal: the calibrated model's measurement frame (its base is the arm's pose in it)",
        )?;
    }
    let header = format!(
        "  <!-- dhcal: chain {} -> {} calibrated ({}); the movable joints' origins are replaced, \
         the measured point was ({}, {}, {}) m in {} at import -->\n",
        xml_escape(inp.base).replace("--", "- -"),
        xml_escape(inp.tip).replace("--", "- -"),
        xml_escape(inp.note).replace("--", "- -"),
        num(inp.point.x),
        num(inp.point.y),
        num(inp.point.z),
        xml_escape(inp.tip).replace("--", "- -"),
    );
    edits.push((urdf.robot_close..urdf.robot_close, format!("{header}{added}")));
    edits.sort_by_key(|(r, _)| r.start);
    let mut out = String::with_capacity(inp.text.len() + 2048);
    let mut at = 0;
    for (r, s) in edits {
        out.push_str(&inp.text[at..r.start]);
        out.push_str(&s);
        at = r.end;
    }
    out.push_str(&inp.text[at..]);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rpy_of_composes_back_even_at_gimbal_lock() {
        let h = std::f64::consts::FRAC_PI_2;
        // TIAGo's URDF writes right angles as 1.57079632679, 4.9e-12 short of pi / 2.
        let t = h - 4.9e-12;
        for rpy in [
            [0.3, -0.2, 1.1],
            [t, -t, -t],
            [-t, -t, 0.0],
            [0.2, h, -0.4],
            [0.2, -h, 2.9],
            [3.0, h - 3e-8, -3.0],
        ] {
            let q = rpy_rotation(Vector3::from(rpy));
            let back = rpy_rotation(rpy_of(q.to_rotation_matrix().matrix()));
            let err = (q.to_rotation_matrix().matrix() - back.to_rotation_matrix().matrix())
                .abs()
                .max();
            assert!(err < 1e-15, "{rpy:?}: {err}");
        }
    }

    #[test]
    fn numbers_round_trip() {
        assert_eq!(num(-1e-17), "0");
        assert_eq!(num(1.2e-14), "0");
        assert_eq!(num(0.15505), "0.15505");
        assert_eq!(num(-2.0), "-2");
        let v = 0.1 + 0.2;
        assert_eq!(num(v).parse::<f64>().unwrap(), v);
    }
}
