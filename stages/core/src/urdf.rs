//! URDF export of a `dhcal.robot/1` model, so a calibrated arm can be loaded into ROS tools
//! (robot_state_publisher, RViz, MoveIt). Every URDF joint turns (or slides) about its own z
//! axis, and the joint origins carry the DH geometry, so the URDF chain reproduces the model's
//! forward kinematics exactly (up to the 12 decimals written).
//!
//! The tree is `world` → fixed `base_joint` (the model's `base`: `xyz`, `rpy` = roll, pitch,
//! yaw applied as `Rz(yaw) Ry(pitch) Rx(roll)`, which is URDF's own convention) → `base_link`
//! (DH frame 0) → per model link a joint named after it (so `joint_states` use the model's
//! names; a `fixed` model link becomes a fixed joint) and a link `<name>_link` → fixed
//! `tool0_joint` → `tool0`, whose origin is the measured tool point and whose axes are those of
//! the last DH frame.
//!
//! Where the frames sit differs by convention, because URDF applies a joint's motion *after* its
//! origin:
//! - **Modified DH** (`Rx(α) Tx(a) Rz(θ + q) Tz(d)`): the motion comes last, so joint `i` has
//!   origin `Rx(α_i) Tx(a_i) Rz(θ_i) Tz(d_i)` and URDF link `<name>_link` *is* DH frame `i`.
//! - **Standard DH** (`Tz(d) Rz(θ + q) Tx(a) Rx(α)` = `Rz(q) · Tz(d) Rz(θ) Tx(a) Rx(α)`): the
//!   motion comes first, about `z_{i-1}`, so joint `i` has as origin the previous link's fixed
//!   part `Tz(d_{i-1}) Rz(θ_{i-1}) Tx(a_{i-1}) Rx(α_{i-1})` (identity for the first link), and
//!   URDF link `<name>_link` is DH frame `i - 1` turned by `q_i`: the frame on joint axis `i` that
//!   moves with link `i`. The last link's fixed part goes into `tool0_joint`.
//!
//! A model link called `base_joint` or `tool0_joint` gets a `_` suffix on its joint, since those
//! names are taken. A joint with limits in the model gets them as `<limit>` (effort and velocity
//! 0: unknown to dhcal); a revolute joint without limits is `continuous`; a prismatic one
//! without limits gets a placeholder `[-1, 1]` m, marked by a comment, because URDF requires one.

use std::fmt::Write as _;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::robot::{Convention, JointKind, Link, Robot};

/// `Tz(d) Rz(θ) Tx(a) Rx(α)` (DH) or `Rx(α) Tx(a) Rz(θ) Tz(d)` (MDH) at zero joint value.
fn link_fixed_part(convention: Convention, l: &Link) -> Isometry3<f64> {
    let tz = Isometry3::from_parts(Translation3::new(0.0, 0.0, l.d), UnitQuaternion::identity());
    let rz = Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), l.theta),
    );
    let tx = Isometry3::from_parts(Translation3::new(l.a, 0.0, 0.0), UnitQuaternion::identity());
    let rx = Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), l.alpha),
    );
    match convention {
        Convention::Dh => tz * rz * tx * rx,
        Convention::Mdh => rx * tx * rz * tz,
    }
}

/// A number with at most 12 decimals, trailing zeros dropped, never `-0`.
fn num(v: f64) -> String {
    let s = format!("{v:.12}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    match s {
        "-0" | "" => "0".to_string(),
        _ => s.to_string(),
    }
}

/// The URDF joint name of a model link.
fn joint_name(name: &str) -> String {
    match name {
        "base_joint" | "tool0_joint" => format!("{name}_"),
        _ => name.to_string(),
    }
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
        .replace('\'', "&apos;")
}

/// `<origin xyz=".." rpy=".."/>` of `iso`.
fn origin(iso: &Isometry3<f64>) -> String {
    let t = iso.translation.vector;
    let (r, p, y) = iso.rotation.euler_angles();
    format!(
        "<origin xyz=\"{} {} {}\" rpy=\"{} {} {}\"/>",
        num(t.x),
        num(t.y),
        num(t.z),
        num(r),
        num(p),
        num(y)
    )
}

fn push_joint(
    out: &mut String,
    name: &str,
    kind: &str,
    parent: &str,
    child: &str,
    iso: &Isometry3<f64>,
    extra: &str,
) {
    let _ = writeln!(out, "  <joint name=\"{}\" type=\"{kind}\">", escape(name));
    let _ = writeln!(out, "    <parent link=\"{}\"/>", escape(parent));
    let _ = writeln!(out, "    <child link=\"{}\"/>", escape(child));
    let _ = writeln!(out, "    {}", origin(iso));
    out.push_str(extra);
    out.push_str("  </joint>\n");
}

/// The URDF document of `robot` (see the module documentation for the frames). Deterministic:
/// the same model gives the same bytes.
pub fn to_urdf(robot: &Robot) -> String {
    let mut out = String::new();
    out.push_str("<?xml version=\"1.0\"?>\n");
    let _ = writeln!(
        out,
        "<!-- dhcal: model \"{}\", {} convention; joint origins carry the DH geometry -->",
        escape(&robot.name).replace("--", "- -"),
        match robot.convention {
            Convention::Dh => "standard DH",
            Convention::Mdh => "modified DH",
        }
    );
    let _ = writeln!(out, "<robot name=\"{}\">", escape(&robot.name));
    out.push_str("  <link name=\"world\"/>\n  <link name=\"base_link\"/>\n");
    let base = Isometry3::from_parts(
        Translation3::from(robot.base_xyz),
        UnitQuaternion::from_euler_angles(robot.base_rpy[0], robot.base_rpy[1], robot.base_rpy[2]),
    );
    push_joint(&mut out, "base_joint", "fixed", "world", "base_link", &base, "");

    let mut parent = "base_link".to_string();
    // DH: the fixed part of the previous link, still to be placed.
    let mut pending = Isometry3::identity();
    for l in &robot.links {
        let fixed = link_fixed_part(robot.convention, l);
        let origin_iso = match robot.convention {
            Convention::Dh => pending,
            Convention::Mdh => fixed,
        };
        let (kind, extra) = match (l.joint, l.limits) {
            (JointKind::Fixed, _) => ("fixed", String::new()),
            (JointKind::Revolute, None) => ("continuous", "    <axis xyz=\"0 0 1\"/>\n".to_string()),
            (joint, limits) => {
                let kind = if joint == JointKind::Revolute {
                    "revolute"
                } else {
                    "prismatic"
                };
                let (note, [lo, hi]) = match limits {
                    Some(lim) => ("", lim),
                    None => ("    <!-- no limits in the model: placeholder -->\n", [-1.0, 1.0]),
                };
                let extra = format!(
                    "    <axis xyz=\"0 0 1\"/>\n{note}    <limit lower=\"{}\" upper=\"{}\" effort=\"0\" velocity=\"0\"/>\n",
                    num(lo),
                    num(hi)
                );
                (kind, extra)
            }
        };
        let link = format!("{}_link", l.name);
        let _ = writeln!(out, "  <link name=\"{}\"/>", escape(&link));
        push_joint(
            &mut out,
            &joint_name(&l.name),
            kind,
            &parent,
            &link,
            &origin_iso,
            &extra,
        );
        parent = link;
        pending = match robot.convention {
            Convention::Dh => fixed,
            Convention::Mdh => Isometry3::identity(),
        };
    }
    let tool = pending * Isometry3::from_parts(Translation3::from(robot.tool), UnitQuaternion::identity());
    out.push_str("  <link name=\"tool0\"/>\n");
    push_joint(&mut out, "tool0_joint", "fixed", &parent, "tool0", &tool, "");
    out.push_str("</robot>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_short_and_stable() {
        assert_eq!(num(0.0755), "0.0755");
        assert_eq!(num(-1e-17), "0");
        assert_eq!(num(2.0), "2");
        assert_eq!(num(std::f64::consts::FRAC_PI_2), "1.570796326795");
        assert_eq!(escape("a<b&\"c\""), "a&lt;b&amp;&quot;c&quot;");
    }
}
