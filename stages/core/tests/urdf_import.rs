//! URDF import and calibrated write-back (`formats::urdf`), checked against forward kinematics
//! computed from the URDF directly: this file's own reader walks the joints from base to tip and
//! multiplies each `<origin>` (`Rz(yaw) Ry(pitch) Rx(roll)`) by the joint's motion about or
//! along its axis, independently of the DH conversion. On the two shipped robots (TALOS torso +
//! left arm, 9 revolute joints; TIAGo prismatic torso + 7-joint arm) and on small synthetic chains
//! (parallel, intersecting, skew, nearly parallel axes, prismatic, continuous, fixed joints in the
//! middle, random chains), the imported model's FK equals it to 1e-9 m; every kind of bad input is
//! refused with exit code 2 and a message naming the element. The write-back is checked by
//! perturbing an imported model as a calibration would, writing it onto the original URDF, and
//! reading the result both with the independent FK and by importing it again.

use std::collections::HashMap;
use std::path::PathBuf;

use dhcal_core::formats::urdf::{calibrated_onto, import, OntoInputs, Urdf, MEASUREMENT_FRAME};
use dhcal_core::{JointKind, Kinematics, Robot};
use dhcal_testkit::Rng;
use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};

fn data(rel: &str) -> (String, String) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..").join(rel);
    (rel.to_string(), std::fs::read_to_string(&path).unwrap())
}

// ---------- the independent URDF forward kinematics ----------

fn three(s: Option<&str>, default: [f64; 3]) -> Vector3<f64> {
    match s {
        None => Vector3::from(default),
        Some(s) => {
            let v: Vec<f64> = s.split_whitespace().map(|t| t.parse().unwrap()).collect();
            Vector3::new(v[0], v[1], v[2])
        }
    }
}

#[derive(Clone)]
struct J {
    name: String,
    kind: String,
    parent: String,
    origin: Isometry3<f64>,
    axis: Vector3<f64>,
    limits: Option<[f64; 2]>,
}

/// Joints by child link name.
fn joints_by_child(text: &str) -> HashMap<String, J> {
    let doc = roxmltree::Document::parse(text).unwrap();
    let mut out = HashMap::new();
    for j in doc.root_element().children().filter(|n| n.has_tag_name("joint")) {
        let el = |t: &str| j.children().find(|n| n.has_tag_name(t));
        let o = el("origin");
        let xyz = three(o.and_then(|o| o.attribute("xyz")), [0.0; 3]);
        let rpy = three(o.and_then(|o| o.attribute("rpy")), [0.0; 3]);
        let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rpy.z)
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), rpy.y)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), rpy.x);
        let limits = el("limit").map(|l| {
            let f = |a: &str| l.attribute(a).map(|v| v.parse().unwrap()).unwrap_or(0.0);
            [f("lower"), f("upper")]
        });
        out.insert(
            el("child").unwrap().attribute("link").unwrap().to_string(),
            J {
                name: j.attribute("name").unwrap().into(),
                kind: j.attribute("type").unwrap().into(),
                parent: el("parent").unwrap().attribute("link").unwrap().into(),
                origin: Isometry3::from_parts(Translation3::from(xyz), r),
                axis: three(el("axis").and_then(|a| a.attribute("xyz")), [1.0, 0.0, 0.0]),
                limits,
            },
        );
    }
    out
}

/// The joints from `base` to `tip`, in order.
fn path(joints: &HashMap<String, J>, base: &str, tip: &str) -> Vec<J> {
    let mut chain = Vec::new();
    let mut l = tip.to_string();
    while l != base {
        let j = joints[&l].clone();
        l = j.parent.clone();
        chain.push(j);
    }
    chain.reverse();
    chain
}

/// Pose of `tip` in `base` for joint positions by name.
fn urdf_fk(chain: &[J], q: &HashMap<String, f64>) -> Isometry3<f64> {
    let mut t = Isometry3::identity();
    for j in chain {
        let v = q.get(&j.name).copied().unwrap_or(0.0);
        let motion = match j.kind.as_str() {
            "revolute" | "continuous" => Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&Unit::new_normalize(j.axis), v),
            ),
            "prismatic" => Isometry3::from_parts(
                Translation3::from(j.axis.normalize() * v),
                UnitQuaternion::identity(),
            ),
            _ => Isometry3::identity(),
        };
        t = t * j.origin * motion;
    }
    t
}

fn movable(chain: &[J]) -> Vec<&J> {
    chain.iter().filter(|j| j.kind != "fixed").collect()
}

/// A random configuration within the URDF limits (continuous: a full turn and more).
fn random_q(rng: &mut Rng, chain: &[J]) -> (Vec<f64>, HashMap<String, f64>) {
    let q: Vec<f64> = movable(chain)
        .iter()
        .map(|j| match (j.kind.as_str(), j.limits) {
            ("continuous", _) | (_, None) => rng.unit_range(-4.0, 4.0),
            (_, Some([lo, hi])) => rng.unit_range(lo, hi),
        })
        .collect();
    let by_name = movable(chain)
        .iter()
        .zip(&q)
        .map(|(j, v)| (j.name.clone(), *v))
        .collect();
    (q, by_name)
}

/// Largest distance between the URDF's measured point and the model's over `n` configurations.
fn max_fk_error(
    text: &str,
    base: &str,
    tip: &str,
    point: Vector3<f64>,
    robot: &Robot,
    n: usize,
    seed: u64,
) -> f64 {
    let chain = path(&joints_by_child(text), base, tip);
    let names: Vec<&str> = robot
        .links
        .iter()
        .filter(|l| l.joint != JointKind::Fixed)
        .map(|l| l.name.as_str())
        .collect();
    let urdf_names: Vec<&str> = movable(&chain).iter().map(|j| j.name.as_str()).collect();
    assert_eq!(names, urdf_names, "model links are the URDF's movable joints");
    let kin = Kinematics::new(robot);
    let mut rng = Rng(seed);
    let mut worst: f64 = 0.0;
    for _ in 0..n {
        let (q, by_name) = random_q(&mut rng, &chain);
        let p = urdf_fk(&chain, &by_name) * Point3::from(point);
        worst = worst.max((kin.position(&q) - p.coords).norm());
    }
    worst
}

fn import_text(
    file: &str,
    text: &str,
    base: &str,
    tip: &str,
    point: Vector3<f64>,
) -> dhcal_core::Result<Robot> {
    let urdf = Urdf::parse(file, text)?;
    Ok(import(&urdf, base, tip, point)?.robot)
}

// ---------- the shipped robots ----------

const TALOS: (&str, &str, &str) = (
    "pipelines/examples/talos/talos_full_v2.urdf",
    "base_link",
    "gripper_left_base_link",
);
const TIAGO: (&str, &str, &str) = (
    "pipelines/examples/tiago/tiago_48_schunk.urdf",
    "base_footprint",
    "wrist_ft_tool_link",
);

#[test]
fn talos_and_tiago_import_matches_the_urdf_forward_kinematics() {
    let point = Vector3::new(0.03, -0.02, 0.11);
    for (rel, base, tip) in [TALOS, TIAGO] {
        let (file, text) = data(rel);
        let robot = import_text(&file, &text, base, tip, point).unwrap();
        // Model document round trip: the written model reads back to the same thing.
        let doc = serde_json::to_string(&robot.to_doc()).unwrap();
        let back = Robot::from_doc(serde_json::from_str(&doc).unwrap(), "doc").unwrap();
        assert_eq!(back.links.len(), robot.links.len());
        let err = max_fk_error(&text, base, tip, point, &back, 300, 11);
        println!(
            "{rel}: {} links, base rpy {:?} rad, max FK error {err:e} m",
            robot.links.len(),
            robot.base_rpy
        );
        assert!(err <= 1e-9, "{rel}: FK differs by {err} m");
        assert!(robot.base_rpy[1].abs() < 1e-12, "base pitch kept at 0");
        for l in &robot.links {
            assert!(
                l.mass.unwrap() > 0.0 && l.com.is_some(),
                "{}: inertial carried",
                l.name
            );
        }
    }
}

#[test]
fn talos_structure_names_limits_and_inertia() {
    let (file, text) = data(TALOS.0);
    let robot = import_text(&file, &text, TALOS.1, TALOS.2, Vector3::zeros()).unwrap();
    let names: Vec<&str> = robot.links.iter().map(|l| l.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "torso_1_joint",
            "torso_2_joint",
            "arm_left_1_joint",
            "arm_left_2_joint",
            "arm_left_3_joint",
            "arm_left_4_joint",
            "arm_left_5_joint",
            "arm_left_6_joint",
            "arm_left_7_joint"
        ]
    );
    // The first axis is the base link's z: identity base rotation.
    assert_eq!(robot.base_rpy, Vector3::zeros());
    // torso_1_joint: -1.25663706144 .. 1.25663706144 rad.
    let [lo, hi] = robot.links[0].limits.unwrap();
    assert_eq!((lo, hi), (-1.25663706144, 1.25663706144));
    // torso_1_link alone (2.294658 kg) turns with torso_1_joint; its COM is expressed in DH
    // frame 1.
    assert_eq!(robot.links[0].mass, Some(2.294658));
    // arm_left_7_joint carries arm_left_7_link and the fixed wrist, F/T sensor and gripper base.
    let m7 = robot.links[8].mass.unwrap();
    assert!(m7 > 0.9, "{m7}");
    // COM check against the URDF directly: the world COM of the torso_1 body at q = 0.
    let frames = Kinematics::new(&robot).frames(&vec![0.0; robot.dof()]);
    let (r, o) = &frames[0];
    let world = o + r * robot.links[0].com.unwrap();
    // torso_1_link's inertial origin, from the URDF text.
    let doc = roxmltree::Document::parse(&text).unwrap();
    let torso1 = doc
        .descendants()
        .find(|n| n.has_tag_name("link") && n.attribute("name") == Some("torso_1_link"))
        .unwrap();
    let c = three(
        torso1
            .descendants()
            .find(|n| n.has_tag_name("inertial"))
            .unwrap()
            .children()
            .find(|n| n.has_tag_name("origin"))
            .unwrap()
            .attribute("xyz"),
        [0.0; 3],
    );
    let expected_world = Vector3::new(0.0, 0.0, 0.0722) + c;
    assert!(
        (world - expected_world).norm() < 1e-12,
        "{world} vs {expected_world}"
    );
}

#[test]
fn tiago_structure() {
    let (file, text) = data(TIAGO.0);
    let robot = import_text(&file, &text, TIAGO.1, TIAGO.2, Vector3::zeros()).unwrap();
    assert_eq!(robot.links.len(), 8);
    assert_eq!(robot.links[0].name, "torso_lift_joint");
    assert_eq!(robot.links[0].joint, JointKind::Prismatic);
    assert_eq!(robot.links[0].limits, Some([0.0, 0.35]));
    // Torso lift and arm_1 are parallel: d = 0, alpha = 0, the offset in a.
    assert_eq!(robot.links[0].d, 0.0);
    assert_eq!(robot.links[0].alpha, 0.0);
    assert!((robot.links[0].a.abs() - 0.15505f64.hypot(0.014)).abs() < 1e-12);
    assert_eq!(robot.base_rpy, Vector3::zeros());
}

// ---------- synthetic chains ----------

struct JointSpec<'a> {
    kind: &'a str,
    xyz: [f64; 3],
    rpy: [f64; 3],
    axis: [f64; 3],
    limits: Option<[f64; 2]>,
}

fn js<'a>(kind: &'a str, xyz: [f64; 3], rpy: [f64; 3], axis: [f64; 3]) -> JointSpec<'a> {
    let limits = match kind {
        "revolute" => Some([-2.5, 2.0]),
        "prismatic" => Some([-0.2, 0.3]),
        _ => None,
    };
    JointSpec {
        kind,
        xyz,
        rpy,
        axis,
        limits,
    }
}

/// A chain `l0 -> l1 -> ...` with joint `jK` between `l{K-1}` and `lK`, an inertial on every link.
fn chain_urdf(joints: &[JointSpec]) -> String {
    let mut s = String::from("<?xml version=\"1.0\"?>\n<robot name=\"synthetic\">\n");
    for k in 0..=joints.len() {
        s += &format!(
            "  <link name=\"l{k}\">\n    <inertial>\n      <mass value=\"{}\"/>\n      <origin xyz=\"0.01 {} -0.02\"/>\n    </inertial>\n  </link>\n",
            1.0 + k as f64,
            0.005 * k as f64
        );
    }
    for (k, j) in joints.iter().enumerate() {
        let f = |v: [f64; 3]| format!("{} {} {}", v[0], v[1], v[2]);
        s += &format!(
            "  <joint name=\"j{}\" type=\"{}\">\n    <parent link=\"l{k}\"/>\n    <child link=\"l{}\"/>\n    <origin xyz=\"{}\" rpy=\"{}\"/>\n    <axis xyz=\"{}\"/>\n",
            k + 1,
            j.kind,
            k + 1,
            f(j.xyz),
            f(j.rpy),
            f(j.axis)
        );
        if let Some([lo, hi]) = j.limits {
            s += &format!("    <limit lower=\"{lo}\" upper=\"{hi}\" effort=\"1\" velocity=\"1\"/>\n");
        }
        s += "  </joint>\n";
    }
    s + "</robot>\n"
}

fn check_chain(what: &str, joints: &[JointSpec]) -> Robot {
    let text = chain_urdf(joints);
    let tip = format!("l{}", joints.len());
    let point = Vector3::new(0.05, 0.02, -0.07);
    let robot = import_text(what, &text, "l0", &tip, point).unwrap_or_else(|e| panic!("{what}: {e}\n{text}"));
    let err = max_fk_error(&text, "l0", &tip, point, &robot, 200, 3);
    assert!(err <= 1e-9, "{what}: FK differs by {err} m\n{text}");
    robot
}

#[test]
fn parallel_axes() {
    let r = check_chain(
        "parallel",
        &[
            js("revolute", [0.1, 0.2, 0.3], [0.0; 3], [0.0, 0.0, 1.0]),
            js("revolute", [0.4, 0.0, 0.1], [0.0; 3], [0.0, 0.0, 1.0]),
            js("revolute", [0.3, 0.1, -0.2], [0.0; 3], [0.0, 0.0, -1.0]),
        ],
    );
    assert_eq!((r.links[0].d, r.links[0].alpha), (0.0, 0.0));
    assert!((r.links[0].a.abs() - 0.4).abs() < 1e-12);
    assert!(
        (r.links[1].alpha.abs() - std::f64::consts::PI).abs() < 1e-12,
        "antiparallel: alpha 180"
    );
    // Frame 0 on the first axis at the base origin's height, unrotated.
    assert_eq!(r.base_rpy, Vector3::zeros());
    assert!((r.base_xyz - Vector3::new(0.1, 0.2, 0.0)).norm() < 1e-12);
}

#[test]
fn intersecting_axes() {
    let r = check_chain(
        "intersecting",
        &[
            js("revolute", [0.0, 0.0, 0.2], [0.0; 3], [0.0, 0.0, 1.0]),
            js("revolute", [0.0, 0.0, 0.1], [0.0; 3], [0.0, 1.0, 0.0]),
            js("revolute", [0.0, 0.0, 0.0], [0.0; 3], [1.0, 0.0, 0.0]),
        ],
    );
    assert_eq!(r.links[0].a, 0.0);
    assert!(
        (r.links[0].d - 0.3).abs() < 1e-12,
        "frame 0 at the base origin, the next axis 0.3 m up"
    );
    assert_eq!(r.links[1].a, 0.0);
    assert!(r.links[1].d.abs() < 1e-12);
}

#[test]
fn skew_axes_and_a_tilted_first_axis() {
    let r = check_chain(
        "skew",
        &[
            js("revolute", [0.1, -0.1, 0.2], [0.3, -0.2, 0.5], [0.0, 0.0, 1.0]),
            js("revolute", [0.2, 0.15, 0.1], [0.4, 0.3, -0.2], [0.3, 1.0, 0.2]),
            js("revolute", [0.0, 0.25, -0.1], [-0.2, 0.1, 0.0], [1.0, 0.0, 0.1]),
        ],
    );
    assert!(r.links[0].a.abs() > 1e-3 && r.links[0].d.abs() > 1e-3);
    assert!(r.base_rpy[1].abs() < 0.6, "base pitch {}", r.base_rpy[1]);
}

#[test]
fn first_axis_along_the_base_x_keeps_the_base_pitch_at_zero() {
    let r = check_chain(
        "first axis x",
        &[
            js("revolute", [0.0, 0.0, 0.2], [0.0; 3], [1.0, 0.0, 0.0]),
            js("revolute", [0.0, 0.0, 0.3], [0.0; 3], [0.0, 1.0, 0.0]),
        ],
    );
    assert!(r.base_rpy[1].abs() < 1e-12, "pitch {}", r.base_rpy[1]);
}

#[test]
fn prismatic_continuous_and_fixed_in_the_middle() {
    let r = check_chain(
        "mixed",
        &[
            js("prismatic", [0.0, 0.0, 0.5], [0.0; 3], [0.0, 0.0, 2.0]),
            js("fixed", [0.1, 0.0, 0.05], [0.3, 0.2, -0.4], [0.0, 0.0, 0.0]),
            js("continuous", [0.0, 0.1, 0.0], [0.0, 0.5, 0.0], [0.0, 1.0, 0.0]),
            js("fixed", [0.0, 0.0, 0.1], [1.2, 0.0, 0.3], [1.0, 0.0, 0.0]),
            js("fixed", [0.05, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]),
            js("revolute", [0.0, 0.0, 0.2], [0.0; 3], [0.0, 0.0, 1.0]),
            js("prismatic", [0.0, 0.05, 0.0], [0.0; 3], [1.0, 0.0, 0.0]),
            js("fixed", [0.0, 0.0, 0.3], [0.1, 0.2, 0.3], [1.0, 0.0, 0.0]),
        ],
    );
    let kinds: Vec<JointKind> = r.links.iter().map(|l| l.joint).collect();
    assert_eq!(
        kinds,
        [
            JointKind::Prismatic,
            JointKind::Revolute,
            JointKind::Revolute,
            JointKind::Prismatic
        ]
    );
    let names: Vec<&str> = r.links.iter().map(|l| l.name.as_str()).collect();
    assert_eq!(names, ["j1", "j3", "j6", "j7"]);
    assert_eq!(r.links[0].limits, Some([-0.2, 0.3]));
    assert_eq!(r.links[1].limits, None, "continuous: no limits");
    // j3's body holds l3, l4 and l5 (masses 4 + 5 + 6 through the fixed joints j4, j5).
    assert_eq!(r.links[1].mass, Some(15.0));
    // j7's body: l7 and the fixed l8.
    assert_eq!(r.links[3].mass, Some(17.0));
}

#[test]
fn nearly_parallel_axes_get_a_fixed_tilt_link() {
    let r = check_chain(
        "nearly parallel",
        &[
            js("revolute", [0.0, 0.0, 0.1], [0.0; 3], [0.0, 0.0, 1.0]),
            js("revolute", [0.3, 0.2, 0.0], [0.0, 1e-9, 0.0], [0.0, 0.0, 1.0]),
            js("revolute", [0.3, 0.0, 0.0], [0.0, 2e-5, 0.0], [0.0, 0.0, 1.0]),
        ],
    );
    let fixed: Vec<&str> = r
        .links
        .iter()
        .filter(|l| l.joint == JointKind::Fixed)
        .map(|l| l.name.as_str())
        .collect();
    assert_eq!(fixed, ["j1_to_j2", "j2_to_j3"]);
    assert!(
        r.links.iter().all(|l| l.d.abs() < 1.0),
        "no far-away common normal"
    );
}

#[test]
fn perpendicular_axes_far_apart_keep_their_common_normal() {
    // A gantry-like chain: a vertical axis, then a horizontal one 5 m up.
    let r = check_chain(
        "far apart",
        &[
            js("revolute", [0.0, 0.0, 0.0], [0.0; 3], [0.0, 0.0, 1.0]),
            js("revolute", [0.5, 0.0, 5.0], [0.0; 3], [0.0, 1.0, 0.0]),
            js("prismatic", [0.0, 0.0, -3.0], [0.0; 3], [1.0, 0.0, 0.0]),
        ],
    );
    assert!(r.links.iter().all(|l| l.joint != JointKind::Fixed));
    assert!((r.links[0].d - 5.0).abs() < 1e-12 && (r.links[0].a - 0.5).abs() < 1e-12);
}

#[test]
fn random_chains() {
    let mut rng = Rng(77);
    for n in 0..40 {
        let k = 2 + n % 6;
        let kinds = ["revolute", "continuous", "prismatic", "fixed", "revolute"];
        let specs: Vec<JointSpec> = (0..k)
            .map(|i| {
                let kind = if i == 0 {
                    "revolute"
                } else {
                    kinds[(rng.unit() * 5.0) as usize]
                };
                let mut r3 = |s: f64| {
                    [
                        rng.unit_range(-s, s),
                        rng.unit_range(-s, s),
                        rng.unit_range(-s, s),
                    ]
                };
                let xyz = r3(0.3);
                let rpy = r3(3.1);
                let axis = r3(1.0);
                js(kind, xyz, rpy, axis)
            })
            .collect();
        let what = format!("random chain {n}");
        check_chain(&what, &specs);
        let point = Vector3::new(0.01, -0.02, 0.03);
        write_back_text(
            &what,
            &chain_urdf(&specs),
            "l0",
            &format!("l{k}"),
            point,
            n % 2 == 0,
            n as u64,
        );
    }
}

// ---------- bad input ----------

fn refused(text: &str, base: &str, tip: &str, needle: &[&str]) {
    let err = import_text("bad.urdf", text, base, tip, Vector3::zeros()).expect_err("must be refused");
    assert_eq!(err.exit_code(), 2, "{err}");
    let msg = err.to_string();
    assert!(msg.starts_with("bad.urdf: "), "{msg}");
    for n in needle {
        assert!(msg.contains(n), "{msg:?} should name {n:?}");
    }
}

fn two_joint(kind2: &str, extra2: &str) -> String {
    format!(
        r#"<robot name="r">
  <link name="a"/><link name="b"/><link name="c"/>
  <joint name="ja" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/><limit lower="-1" upper="1"/></joint>
  <joint name="jb" type="{kind2}"><parent link="b"/><child link="c"/><axis xyz="0 1 0"/>{extra2}</joint>
</robot>"#
    )
}

#[test]
fn bad_inputs_are_refused_with_the_element_named() {
    refused("this is not xml <", "a", "c", &["line 1:", "not well-formed XML"]);
    refused(
        "<robot name='r'><link name='a'></robot>",
        "a",
        "c",
        &["line 1:", "not well-formed XML"],
    );
    refused(
        "<model><link name='a'/></model>",
        "a",
        "c",
        &["<model>", "<robot>"],
    );
    refused(
        "<robot xmlns:xacro=\"http://www.ros.org/wiki/xacro\" name=\"r\">\n  <xacro:include filename=\"arm.xacro\"/>\n</robot>",
        "a",
        "c",
        &["line 2:3 <xacro:include>", "xacro FILE"],
    );
    refused(
        &two_joint("revolute", ""),
        "nowhere",
        "c",
        &["link \"nowhere\"", "--base"],
    );
    refused(
        &two_joint("revolute", ""),
        "a",
        "nowhere",
        &["link \"nowhere\"", "--tip"],
    );
    // c is not below b's sibling: the tip is not a descendant of the base.
    refused(
        &two_joint("revolute", ""),
        "c",
        "a",
        &["link \"a\"", "not on a serial path", "descendant"],
    );
    let loop_urdf = two_joint("revolute", "").replace(
        "</robot>",
        r#"<joint name="jc" type="fixed"><parent link="a"/><child link="c"/></joint></robot>"#,
    );
    refused(
        &loop_urdf,
        "a",
        "c",
        &["joint \"jc\"", "kinematic loop", "\"c\"", "\"jb\""],
    );
    refused(
        &two_joint("spherical", ""),
        "a",
        "c",
        &["joint \"jb\"", "unknown joint type \"spherical\""],
    );
    refused(&two_joint("planar", ""), "a", "c", &["joint \"jb\"", "planar"]);
    refused(
        &two_joint("floating", ""),
        "a",
        "c",
        &["joint \"jb\"", "floating"],
    );
    refused(
        &two_joint("continuous", r#"<mimic joint="ja"/>"#),
        "a",
        "c",
        &["joint \"jb\"", "<mimic>"],
    );
    refused(
        &two_joint("continuous", r#"<origin xyz="0 nan 0"/>"#),
        "a",
        "c",
        &["joint \"jb\"", "<origin xyz>", "finite"],
    );
    refused(
        &two_joint("continuous", r#"<origin rpy="0 0 inf"/>"#),
        "a",
        "c",
        &["joint \"jb\"", "<origin rpy>"],
    );
    refused(
        &two_joint("continuous", r#"<origin xyz="0 0"/>"#),
        "a",
        "c",
        &["joint \"jb\"", "three"],
    );
    refused(
        &two_joint("continuous", "").replace(r#"<axis xyz="0 1 0"/>"#, r#"<axis xyz="0 0 0"/>"#),
        "a",
        "c",
        &["joint \"jb\"", "zero axis"],
    );
    refused(
        &two_joint("revolute", r#"<limit lower="1" upper="-1"/>"#),
        "a",
        "c",
        &["joint \"jb\"", "<limit>"],
    );
    refused(
        &two_joint("revolute", "").replace(r#"<child link="c"/>"#, r#"<child link="d"/>"#),
        "a",
        "c",
        &["joint \"jb\"", "\"d\" is not declared"],
    );
    let fixed_only = two_joint("fixed", "").replace("type=\"revolute\"", "type=\"fixed\"");
    refused(
        &fixed_only,
        "a",
        "c",
        &["no revolute, continuous or prismatic joint"],
    );
    // Line and column of the joint element.
    refused(&two_joint("spherical", ""), "a", "c", &["(line 4:3)"]);
    // A joint whose name the model cannot take.
    refused(
        &two_joint("revolute", "").replace("name=\"jb\"", "name=\"j.b\""),
        "a",
        "c",
        &["joint \"j.b\""],
    );
    // Mimic and floating joints elsewhere in the tree are fine.
    let other_limb = two_joint("revolute", "").replace(
        "</robot>",
        r#"<link name="f"/><link name="g"/><joint name="jf" type="floating"><parent link="a"/><child link="f"/></joint>
           <joint name="jg" type="revolute"><parent link="f"/><child link="g"/><mimic joint="ja"/><limit/></joint></robot>"#,
    );
    import_text("ok.urdf", &other_limb, "a", "c", Vector3::zeros()).unwrap();
}

#[test]
fn base_equal_to_tip_has_no_joint() {
    let err = import_text("x.urdf", &two_joint("revolute", ""), "b", "b", Vector3::zeros()).unwrap_err();
    assert_eq!(err.exit_code(), 2);
    assert!(err.to_string().contains("no revolute"), "{err}");
}

// ---------- the calibrated URDF ----------

/// The model as a calibration leaves it: every DH parameter, the base and the tool moved by
/// up to the default bounds (5 mm, 2 deg).
fn perturbed(robot: &Robot, rng: &mut Rng, move_base: bool) -> Robot {
    let mut r = robot.clone();
    let deg = 2f64.to_radians();
    for l in &mut r.links {
        l.d += rng.unit_range(-0.005, 0.005);
        l.a += rng.unit_range(-0.005, 0.005);
        l.alpha += rng.unit_range(-deg, deg);
        if l.joint != JointKind::Fixed {
            l.theta += rng.unit_range(-deg, deg);
        }
    }
    if move_base {
        // A mocap registration: the arm's pose in the tracker frame.
        r.base_xyz += Vector3::new(1.2, -0.4, 0.8);
        r.base_rpy += Vector3::new(0.1, -0.3, 2.0);
    }
    r.tool += Vector3::new(0.004, -0.003, 0.002);
    r
}

fn write_back(rel: &str, base: &str, tip: &str, point: Vector3<f64>, move_base: bool, seed: u64) {
    let (file, text) = data(rel);
    write_back_text(&file, &text, base, tip, point, move_base, seed);
}

fn write_back_text(
    rel: &str,
    text: &str,
    base: &str,
    tip: &str,
    point: Vector3<f64>,
    move_base: bool,
    seed: u64,
) {
    let (file, text) = (rel.to_string(), text.to_string());
    let urdf = Urdf::parse(&file, &text).unwrap();
    let nominal = import(&urdf, base, tip, point).unwrap().robot;
    let mut rng = Rng(seed);
    let cal = perturbed(&nominal, &mut rng, move_base);
    let out = calibrated_onto(&OntoInputs {
        text: &text,
        urdf: &urdf,
        base,
        tip,
        point,
        calibrated: &cal,
        calibrated_file: "cal.json",
        note: "test",
    })
    .unwrap();
    let mp = format!("{tip}_measured_point");

    // (1) The independent FK of the written file, in the measurement frame, is the calibrated FK.
    let joints = joints_by_child(&out);
    let chain = path(&joints, base, &mp);
    let meas = if move_base {
        joints[MEASUREMENT_FRAME].origin
    } else {
        assert!(
            !joints.contains_key(MEASUREMENT_FRAME),
            "no measurement frame for an unmoved base"
        );
        Isometry3::identity()
    };
    let kin = Kinematics::new(&cal);
    let mut worst: f64 = 0.0;
    for _ in 0..250 {
        let (q, by_name) = random_q(&mut rng, &chain);
        let p = meas.inverse() * urdf_fk(&chain, &by_name) * Point3::origin();
        worst = worst.max((kin.position(&q) - p.coords).norm());
    }
    println!("{rel} (base moved: {move_base}): written URDF vs calibrated model, max {worst:e} m");
    assert!(
        worst <= 1e-9,
        "{rel}: written URDF differs from the calibrated model by {worst} m"
    );

    // (2) Importing the written file again gives the calibrated model's FK (in the base link).
    let again = import_text("out.urdf", &out, base, &mp, Vector3::zeros()).unwrap();
    let k2 = Kinematics::new(&again);
    let mut worst2: f64 = 0.0;
    for _ in 0..250 {
        let (q, _) = random_q(&mut rng, &chain);
        let p = meas * Point3::from(kin.position(&q));
        worst2 = worst2.max((k2.position(&q) - p.coords).norm());
    }
    assert!(worst2 <= 1e-9, "{rel}: re-import differs by {worst2} m");

    // (3) Everything else is kept: only the movable joints' <origin> changed, and the fixed ones
    // between them, every link, mesh and other joint are as written.
    let before = joints_by_child(&text);
    assert_eq!(joints.len(), before.len() + 1 + move_base as usize);
    let moving: Vec<String> = movable(&path(&before, base, tip))
        .iter()
        .map(|j| j.name.clone())
        .collect();
    for (child, j) in &before {
        let k = &joints[child];
        if !moving.contains(&j.name) {
            assert_eq!(k.origin, j.origin, "{} unchanged", j.name);
        }
        assert_eq!(
            (&k.name, &k.kind, &k.parent, k.axis, k.limits),
            (&j.name, &j.kind, &j.parent, j.axis, j.limits)
        );
    }
    assert_eq!(out.matches("<mesh").count(), text.matches("<mesh").count());
    assert_eq!(
        out.matches("<inertial>").count(),
        text.matches("<inertial>").count()
    );
    assert_eq!(
        out.matches("<!--").count(),
        text.matches("<!--").count() + 2 + move_base as usize
    );
    let rest: String = text.lines().filter(|l| !l.contains("<origin")).collect();
    let rest_out: String = out
        .lines()
        .filter(|l| !l.contains("<origin") && !l.contains("dhcal") && !l.contains(&mp))
        .collect();
    assert!(
        rest_out.starts_with(rest.trim_end_matches("</robot>")),
        "all other lines kept"
    );
}

#[test]
fn calibrated_synthetic_chain_with_fixed_joints_and_a_missing_origin() {
    let specs = [
        js("prismatic", [0.0, 0.0, 0.5], [0.0; 3], [0.0, 0.0, 1.0]),
        js("fixed", [0.1, 0.0, 0.05], [0.3, 0.2, -0.4], [0.0, 0.0, 0.0]),
        js("continuous", [0.0, 0.1, 0.0], [0.0, 0.5, 0.0], [0.0, 1.0, 0.0]),
        js("revolute", [0.0, 0.0, 0.0], [0.0; 3], [1.0, 0.0, 0.0]),
        js("revolute", [0.0, 0.0, 0.3], [0.0, 1e-7, 0.0], [1.0, 0.0, 0.0]),
        js("fixed", [0.0, 0.0, 0.3], [0.1, 0.2, 0.3], [1.0, 0.0, 0.0]),
    ];
    // j4 has no <origin> at all (identity): the write-back inserts one.
    let text = chain_urdf(&specs).replace("    <origin xyz=\"0 0 0\" rpy=\"0 0 0\"/>\n", "");
    assert_eq!(
        text.matches("<joint").count(),
        text.matches("<origin xyz=").count() + 1 - 7
    );
    let urdf = Urdf::parse("s.urdf", &text).unwrap();
    let point = Vector3::new(0.0, 0.1, 0.0);
    let nominal = import(&urdf, "l0", "l6", point).unwrap().robot;
    assert!(
        nominal.links.iter().any(|l| l.joint == JointKind::Fixed),
        "a tilt link"
    );
    let mut rng = Rng(8);
    let cal = perturbed(&nominal, &mut rng, true);
    let out = calibrated_onto(&OntoInputs {
        text: &text,
        urdf: &urdf,
        base: "l0",
        tip: "l6",
        point,
        calibrated: &cal,
        calibrated_file: "cal.json",
        note: "",
    })
    .unwrap();
    let joints = joints_by_child(&out);
    let chain = path(&joints, "l0", "l6_measured_point");
    let meas = joints[MEASUREMENT_FRAME].origin;
    let kin = Kinematics::new(&cal);
    for _ in 0..200 {
        let (q, by_name) = random_q(&mut rng, &chain);
        let p = meas.inverse() * urdf_fk(&chain, &by_name) * Point3::origin();
        let e = (kin.position(&q) - p.coords).norm();
        assert!(e <= 1e-9, "{e}\n{out}");
    }
    let before = joints_by_child(&text);
    for fixed in ["l2", "l6"] {
        assert_eq!(
            joints[fixed].origin, before[fixed].origin,
            "fixed joint into {fixed} unchanged"
        );
    }
}

#[test]
fn calibrated_talos_written_onto_its_urdf() {
    write_back(
        TALOS.0,
        TALOS.1,
        TALOS.2,
        Vector3::new(0.01, 0.02, -0.05),
        true,
        21,
    );
    write_back(TALOS.0, TALOS.1, TALOS.2, Vector3::zeros(), false, 22);
}

#[test]
fn calibrated_tiago_written_onto_its_urdf() {
    write_back(TIAGO.0, TIAGO.1, TIAGO.2, Vector3::new(0.0, 0.0, 0.05), true, 23);
    write_back(TIAGO.0, TIAGO.1, TIAGO.2, Vector3::new(0.02, 0.0, 0.0), false, 24);
}

#[test]
fn a_model_of_another_chain_is_refused() {
    let (file, text) = data(TALOS.0);
    let urdf = Urdf::parse(&file, &text).unwrap();
    let nominal = import(&urdf, TALOS.1, TALOS.2, Vector3::zeros()).unwrap().robot;
    let onto = |cal: &Robot| {
        calibrated_onto(&OntoInputs {
            text: &text,
            urdf: &urdf,
            base: TALOS.1,
            tip: TALOS.2,
            point: Vector3::zeros(),
            calibrated: cal,
            calibrated_file: "cal.json",
            note: "",
        })
    };
    let mut renamed = nominal.clone();
    renamed.links[3].name = "elbow".into();
    let e = onto(&renamed).unwrap_err();
    assert_eq!(e.exit_code(), 2);
    assert!(
        e.to_string().starts_with("cal.json: field links:") && e.to_string().contains("elbow"),
        "{e}"
    );
    let mut shorter = nominal.clone();
    shorter.links.pop();
    let e = onto(&shorter).unwrap_err();
    assert!(
        e.to_string().contains("8 joints") && e.to_string().contains("9 joints"),
        "{e}"
    );
    let mut kind = nominal.clone();
    kind.links[2].joint = JointKind::Prismatic;
    kind.links[2].limits = None;
    let e = onto(&kind).unwrap_err();
    assert!(e.to_string().contains("arm_left_1_joint"), "{e}");
    // The nominal model itself writes a URDF whose chain is the original's.
    let out = onto(&nominal).unwrap();
    let a = joints_by_child(&out);
    let b = joints_by_child(&text);
    for j in path(&b, TALOS.1, TALOS.2) {
        let k = a.values().find(|k| k.name == j.name).unwrap();
        let d = (k.origin.translation.vector - j.origin.translation.vector).norm()
            + k.origin.rotation.angle_to(&j.origin.rotation);
        assert!(d < 1e-12, "{}: {d}", j.name);
    }
}
