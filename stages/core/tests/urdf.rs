//! URDF export: parse the URDF that `to_urdf` writes (roxmltree), walk its chain independently
//! (origin `rpy` → `Rz(yaw) Ry(pitch) Rx(roll)`, then the joint's motion about or along its
//! axis) and match the DH forward kinematics — tool point to 1e-9 m, last frame's axes to 1e-9 —
//! at random configurations of random DH and MDH arms (revolute, prismatic and fixed links, base
//! and tool), the paper's arm and a PUMA-560.

use std::collections::HashMap;
use std::path::Path;

use dhcal_core::robot::{Convention, JointKind, Link, Robot};
use dhcal_core::Kinematics;
use dhcal_testkit::Rng;
use nalgebra::{Matrix3, Matrix4, Rotation3, Unit, Vector3};

mod common;

fn random_robot(rng: &mut Rng, n: usize, convention: Convention) -> Robot {
    let mut links = Vec::new();
    for i in 0..n {
        let joint = match i % 4 {
            2 => JointKind::Prismatic,
            3 if i == 3 => JointKind::Fixed,
            _ => JointKind::Revolute,
        };
        let limits = (i % 2 == 0 && joint != JointKind::Fixed).then_some([-2.0, 2.5]);
        links.push(Link {
            name: format!("l{}", i + 1),
            joint,
            d: rng.unit_range(-0.3, 0.3),
            theta: rng.unit_range(-3.0, 3.0),
            a: rng.unit_range(-0.4, 0.4),
            alpha: rng.unit_range(-3.0, 3.0),
            limits,
            mass: None,
            com: None,
            backlash: None,
            compliance: None,
            extra: Default::default(),
        });
    }
    // Right angles, the common case, where rpy extraction meets gimbal lock in MDH.
    links[0].alpha = std::f64::consts::FRAC_PI_2;
    links[0].theta = std::f64::consts::FRAC_PI_2;
    common::random_placed("random", convention, links)
}

fn three(s: &str) -> Vector3<f64> {
    let v: Vec<f64> = s.split_whitespace().map(|t| t.parse().unwrap()).collect();
    assert_eq!(v.len(), 3, "{s:?}");
    Vector3::new(v[0], v[1], v[2])
}

struct UrdfJoint {
    name: String,
    kind: String,
    parent: String,
    origin: Matrix4<f64>,
    axis: Vector3<f64>,
}

/// Parse joints by child link.
fn parse(urdf: &str) -> HashMap<String, UrdfJoint> {
    let doc = roxmltree::Document::parse(urdf).expect("well-formed XML");
    let robot = doc.root_element();
    assert_eq!(robot.tag_name().name(), "robot");
    let mut joints = HashMap::new();
    for j in robot.children().filter(|n| n.has_tag_name("joint")) {
        let child = |tag: &str| j.children().find(|n| n.has_tag_name(tag));
        let o = child("origin").unwrap();
        let xyz = three(o.attribute("xyz").unwrap());
        let rpy = three(o.attribute("rpy").unwrap());
        // URDF: rotation = Rz(yaw) Ry(pitch) Rx(roll), composed here from elementary rotations.
        let r = Rotation3::from_axis_angle(&Vector3::z_axis(), rpy.z)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), rpy.y)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), rpy.x);
        let mut origin = Matrix4::identity();
        origin.fixed_view_mut::<3, 3>(0, 0).copy_from(r.matrix());
        origin.fixed_view_mut::<3, 1>(0, 3).copy_from(&xyz);
        let axis = child("axis")
            .map(|a| three(a.attribute("xyz").unwrap()))
            .unwrap_or(Vector3::x());
        joints.insert(
            child("child").unwrap().attribute("link").unwrap().to_string(),
            UrdfJoint {
                name: j.attribute("name").unwrap().to_string(),
                kind: j.attribute("type").unwrap().to_string(),
                parent: child("parent").unwrap().attribute("link").unwrap().to_string(),
                origin,
                axis,
            },
        );
    }
    joints
}

/// World pose of `tool0` for joint values by joint name.
fn urdf_fk(joints: &HashMap<String, UrdfJoint>, q: &HashMap<String, f64>) -> Matrix4<f64> {
    let mut chain = Vec::new();
    let mut link = "tool0".to_string();
    while link != "world" {
        let j = &joints[&link];
        chain.push(j);
        link = j.parent.clone();
    }
    let mut t = Matrix4::identity();
    for j in chain.iter().rev() {
        let mut motion = Matrix4::identity();
        let v = q.get(&j.name).copied().unwrap_or(0.0);
        match j.kind.as_str() {
            "revolute" | "continuous" => {
                let r = Rotation3::from_axis_angle(&Unit::new_normalize(j.axis), v);
                motion.fixed_view_mut::<3, 3>(0, 0).copy_from(r.matrix());
            }
            "prismatic" => motion.fixed_view_mut::<3, 1>(0, 3).copy_from(&(j.axis * v)),
            "fixed" => {}
            other => panic!("unexpected joint type {other}"),
        }
        t = t * j.origin * motion;
    }
    t
}

fn check(robot: &Robot, rng: &mut Rng, configs: usize) {
    let urdf = dhcal_core::urdf::to_urdf(robot);
    assert_eq!(urdf, dhcal_core::urdf::to_urdf(robot), "deterministic");
    let joints = parse(&urdf);
    let kin = Kinematics::new(robot);
    let movable: Vec<&Link> = robot
        .links
        .iter()
        .filter(|l| l.joint != JointKind::Fixed)
        .collect();
    for _ in 0..configs {
        let q: Vec<f64> = movable.iter().map(|_| rng.unit_range(-2.0, 2.5)).collect();
        let by_name = movable
            .iter()
            .zip(&q)
            .map(|(l, v)| (l.name.clone(), *v))
            .collect();
        let t = urdf_fk(&joints, &by_name);
        let dh = kin.transform(&q);
        let dp = (t.fixed_view::<3, 1>(0, 3) - dh.fixed_view::<3, 1>(0, 3)).norm();
        assert!(
            dp < 1e-9,
            "{} ({:?}): tool point differs by {dp} m",
            robot.name,
            robot.convention
        );
        let dr: Matrix3<f64> = t.fixed_view::<3, 3>(0, 0) - dh.fixed_view::<3, 3>(0, 0);
        assert!(
            dr.abs().max() < 1e-9,
            "{}: last frame differs by {}",
            robot.name,
            dr.abs().max()
        );
    }
    // Limits come through: revolute with limits is `revolute`, without `continuous`.
    for l in &movable {
        let j = joints.values().find(|j| j.name == l.name).unwrap();
        let expected = match (l.joint, l.limits) {
            (JointKind::Revolute, Some(_)) => "revolute",
            (JointKind::Revolute, None) => "continuous",
            _ => "prismatic",
        };
        assert_eq!(j.kind, expected, "{}", l.name);
    }
}

#[test]
fn urdf_chain_reproduces_dh_and_mdh_forward_kinematics() {
    let mut rng = Rng(5);
    for convention in [Convention::Dh, Convention::Mdh] {
        for n in 3..=7 {
            let robot = random_robot(&mut rng, n, convention);
            check(&robot, &mut rng, 20);
        }
    }
}

#[test]
fn urdf_of_fixture_arms() {
    let mut rng = Rng(6);
    for name in ["paper.robot.json", "puma560.robot.json"] {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures")
            .join(name);
        let robot = dhcal_core::artefact::read_robot(&path).unwrap();
        check(&robot, &mut rng, 50);
    }
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/paper.robot.json");
    let urdf = dhcal_core::urdf::to_urdf(&dhcal_core::artefact::read_robot(&path).unwrap());
    // The paper arm: j2's origin is j1's fixed part Tz(0.076) Rx(90°).
    assert!(
        urdf.contains("<origin xyz=\"0 0 0.076\" rpy=\"1.570796326795 0 0\"/>"),
        "{urdf}"
    );
    assert!(urdf.contains("<joint name=\"tool0_joint\" type=\"fixed\">"));
}
