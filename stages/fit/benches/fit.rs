//! Criterion benchmarks of the identification: sum-norm and least-squares fits of the paper's
//! arm. With `DHCAL_BENCH_DATA=DIR` (what `make bench` sets) the data are the scipy peer's own
//! `cal_{board,box}_{N}.observations.json`, so the times compare with the peer's on identical
//! points; without it, a seeded synthetic board of the same sizes is used.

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

criterion_group!(benches, bench_fits);
criterion_main!(benches);
