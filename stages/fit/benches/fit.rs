//! Criterion benchmarks of the identification: sum-norm and least-squares fits of the paper's
//! arm. With `DHCAL_BENCH_DATA=DIR` (what `make bench` sets) the data are the scipy peer's own
//! `cal_{board,box}_{N}.observations.json`, so the times compare with the peer's on identical
//! points; without it, a seeded synthetic board of the same sizes is used.
//!
//! Beyond the peer's two sets (so that speed is not tuned to two problems), `fit_more` times
//! fits the peer has no counterpart for, on seeded synthetic data: a Puma-560-like 6-joint
//! modified-DH arm and a 7-joint standard-DH arm (joint boxes, 0.28 mm noise, the default free
//! set), and the paper's arm with its joint model free (play and compliance of every joint,
//! poses approached from random sides).

use std::path::PathBuf;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use dhcal_core::point_table::PointTable;
use dhcal_core::{Kinematics, Observation};
use dhcal_fit::{fit, FitOptions, Objective};
use nalgebra::Vector3;

fn paper() -> dhcal_core::Robot {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../core/tests/fixtures/paper.robot.json");
    dhcal_core::artefact::read_robot(&path).unwrap()
}

fn synthetic(n: usize) -> Vec<Observation> {
    let mut truth = paper();
    truth.links[1].alpha = (-1.025f64).to_radians();
    truth.links[0].theta = (-0.6f64).to_radians();
    truth.links[2].d = -0.0124;
    let k = Kinematics::new(&truth);
    let mut s = 12345u64;
    let mut u = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    };
    (0..n)
        .map(|i| {
            let q = vec![-1.2 + 1.4 * u(), -1.4 + 1.2 * u(), 0.3 + 1.3 * u()];
            let noise = Vector3::new(u() - 0.5, u() - 0.5, u() - 0.5) * 0.001;
            Observation {
                id: format!("{i}"),
                position_m: (k.position(&q) + noise).into(),
                joints_rad: q,
                sigma_m: None,
                extra: Default::default(),
            }
        })
        .collect()
}

/// The peer's points when `DHCAL_BENCH_DATA` names their folder (an absolute path: cargo runs
/// benches from the package folder), else a seeded synthetic board. A folder that lacks the
/// file is an error, never a silent switch to other data.
fn data(sampling: &str, n: usize) -> PointTable {
    if let Some(dir) = std::env::var_os("DHCAL_BENCH_DATA") {
        let path = PathBuf::from(dir).join(format!("cal_{sampling}_{n}.observations.json"));
        assert!(
            path.exists(),
            "DHCAL_BENCH_DATA is set but {} does not exist (give an absolute path)",
            path.display()
        );
        let points = dhcal_core::artefact::read_observations(&path, Some(3))
            .unwrap()
            .points;
        return PointTable::from_points(&points, 3).unwrap();
    }
    PointTable::from_points(&synthetic(n), 3).unwrap()
}

fn bench_fits(c: &mut Criterion) {
    let robot = paper();
    let sizes: Vec<usize> = std::env::var("DHCAL_BENCH_SIZES")
        .ok()
        .map(|s| s.split(',').filter_map(|t| t.parse().ok()).collect())
        .unwrap_or_else(|| vec![33, 1000, 100_000]);
    for sampling in ["board", "box"] {
        let mut group = c.benchmark_group(format!("fit_{sampling}"));
        group.sample_size(10);
        for &n in &sizes {
            let pts = data(sampling, n);
            for (name, objective) in [
                ("sum-norm", Objective::SumNorm),
                ("least-squares", Objective::LeastSquares),
            ] {
                let opts = FitOptions {
                    objective,
                    ..FitOptions::default()
                };
                group.bench_with_input(BenchmarkId::new(name, n), &pts, |b, pts| {
                    b.iter(|| fit(&robot, pts, &opts).unwrap())
                });
            }
        }
        group.finish();
    }
}

/// A seeded (0, 1) draw (the tests' generator).
fn lcg(seed: u64) -> impl FnMut() -> f64 {
    let mut s = seed;
    move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
}

/// A revolute link from d (m), theta, a (m), alpha (deg), with an optional mass at `com`.
fn link(name: &str, d: f64, th: f64, a: f64, al: f64, mass: Option<(f64, [f64; 3])>) -> dhcal_core::Link {
    dhcal_core::Link {
        name: name.into(),
        joint: dhcal_core::JointKind::Revolute,
        d,
        theta: th.to_radians(),
        a,
        alpha: al.to_radians(),
        limits: None,
        mass: mass.map(|m| m.0),
        com: mass.map(|m| Vector3::from(m.1)),
        backlash: None,
        compliance: None,
        extra: Default::default(),
    }
}

fn arm(
    name: &str,
    convention: dhcal_core::Convention,
    links: Vec<dhcal_core::Link>,
    tool: [f64; 3],
) -> dhcal_core::Robot {
    dhcal_core::Robot {
        name: name.into(),
        convention,
        links,
        base_xyz: Vector3::zeros(),
        base_rpy: Vector3::zeros(),
        tool: Vector3::from(tool),
        has_base: false,
        has_tool: true,
        extra: Default::default(),
    }
}

/// `n` poses of `truth` drawn from `[-range, range]` per joint, each approached from a random
/// side, measured with 0.28 mm noise at the link angles of the truth's joint model.
fn sampled(truth: &dhcal_core::Robot, range: f64, n: usize, seed: u64) -> PointTable {
    let k = Kinematics::new(truth);
    let mut u = lcg(seed);
    let dof = truth.dof();
    let points: Vec<Observation> = (0..n)
        .map(|i| {
            let q: Vec<f64> = (0..dof).map(|_| range * (2.0 * u() - 1.0)).collect();
            let s: Vec<i8> = (0..dof).map(|_| if u() < 0.5 { -1 } else { 1 }).collect();
            let noise = Vector3::new(u() - 0.5, u() - 0.5, u() - 0.5) * (0.28e-3 * 12f64.sqrt());
            let mut extra = std::collections::BTreeMap::new();
            extra.insert("approach".to_string(), serde_json::json!(s));
            Observation {
                id: format!("{i}"),
                position_m: (k.position_measured(&q, Some(&s)) + noise).into(),
                joints_rad: q,
                sigma_m: None,
                extra,
            }
        })
        .collect();
    PointTable::from_points(&points, dof).unwrap()
}

/// The same arm with every length and angle moved by a small seeded amount.
fn perturbed(r: &dhcal_core::Robot, seed: u64) -> dhcal_core::Robot {
    let mut t = r.clone();
    let mut u = lcg(seed);
    for l in &mut t.links {
        l.d += 2e-3 * (u() - 0.5);
        l.a += 2e-3 * (u() - 0.5);
        l.theta += (0.5 * (u() - 0.5)).to_radians();
        l.alpha += (0.5 * (u() - 0.5)).to_radians();
    }
    t
}

fn bench_more(c: &mut Criterion) {
    use dhcal_core::Convention::{Dh, Mdh};
    let puma = arm(
        "puma560",
        Mdh,
        vec![
            link("j1", 0.0, 0.0, 0.0, 0.0, None),
            link("j2", 0.0, 0.0, 0.0, -90.0, None),
            link("j3", 0.15, 0.0, 0.4318, 0.0, None),
            link("j4", 0.4318, 0.0, 0.0203, -90.0, None),
            link("j5", 0.0, 0.0, 0.0, 90.0, None),
            link("j6", 0.0, 0.0, 0.0, -90.0, None),
        ],
        [0.0, 0.0, 0.12],
    );
    let iiwa = arm(
        "iiwa-like",
        Dh,
        vec![
            link("j1", 0.34, 0.0, 0.0, -90.0, None),
            link("j2", 0.0, 0.0, 0.0, 90.0, None),
            link("j3", 0.4, 0.0, 0.0, 90.0, None),
            link("j4", 0.0, 0.0, 0.0, -90.0, None),
            link("j5", 0.4, 0.0, 0.0, -90.0, None),
            link("j6", 0.0, 0.0, 0.0, 90.0, None),
            link("j7", 0.126, 0.0, 0.0, 0.0, None),
        ],
        [0.0, 0.05, 0.1],
    );
    let mut paper_masses = paper();
    for (i, (m, c)) in [
        (3.0, [-0.2, 0.0, 0.0]),
        (0.8, [0.0, 0.0, 0.05]),
        (1.5, [0.0, 0.0, 0.0]),
    ]
    .iter()
    .enumerate()
    {
        paper_masses.links[i + 1].mass = Some(*m);
        paper_masses.links[i + 1].com = Some(Vector3::from(*c));
    }
    let mut paper_truth = perturbed(&paper_masses, 3);
    for (l, (b, c)) in paper_truth
        .links
        .iter_mut()
        .zip([(0.003, 0.0), (0.008, 3e-4), (0.008, 5e-4)])
    {
        l.backlash = Some(b);
        l.compliance = Some(c);
    }
    let joint_free: Vec<String> = vec![
        "*.backlash_deg".into(),
        "j2.compliance_deg_per_nm".into(),
        "j3.compliance_deg_per_nm".into(),
    ];
    let cases: Vec<(&str, dhcal_core::Robot, PointTable, Vec<String>)> = vec![
        (
            "puma560-mdh",
            puma.clone(),
            sampled(&perturbed(&puma, 1), 1.5, 1000, 11),
            vec![],
        ),
        (
            "puma560-mdh",
            puma.clone(),
            sampled(&perturbed(&puma, 1), 1.5, 10_000, 12),
            vec![],
        ),
        (
            "7dof-dh",
            iiwa.clone(),
            sampled(&perturbed(&iiwa, 2), 1.5, 1000, 13),
            vec![],
        ),
        (
            "paper-joint-model",
            paper_masses.clone(),
            sampled(&paper_truth, 1.0, 1000, 14),
            joint_free,
        ),
    ];
    let mut group = c.benchmark_group("fit_more");
    group.sample_size(10);
    for (name, nominal, pts, free) in &cases {
        let opts = FitOptions {
            free: free.clone(),
            ..FitOptions::default()
        };
        group.bench_with_input(BenchmarkId::new(*name, pts.len()), pts, |b, pts| {
            b.iter(|| fit(nominal, pts, &opts).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, bench_fits, bench_more);
criterion_main!(benches);
