//! Criterion benchmark of the design: K = 30 of 2000 candidate poses (the stage's own uniform
//! joint-space generator, seed 3) on a 6-joint arm (the PUMA 560 DH table of the tests'
//! fixtures), D- and A-optimal, the whole library path of one run (model, selection, figures).

use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion};
use dhcal_core::artefact::Provenance;
use dhcal_design::{design, generate_candidates, Objective, Options, DEFAULT_SIGMA_M};

fn bench(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/puma560.robot.json");
    let (robot, _) = dhcal_design::read_robot(&path).unwrap();
    let cands = generate_candidates(&robot, "puma560", 2000, 3).unwrap();
    let mut g = c.benchmark_group("design_puma560_2000");
    g.sample_size(20);
    for objective in [Objective::DOptimal, Objective::AOptimal] {
        let opts = Options {
            count: 30,
            objective,
            free: vec![],
            fix: vec![],
            bounds: vec![],
            sigma_m: DEFAULT_SIGMA_M,
            seed: 1,
        };
        g.bench_function(format!("k30_{}", objective.name()), |b| {
            b.iter(|| {
                design(
                    &robot,
                    &cands,
                    "candidates",
                    &opts,
                    Provenance::new("dhcal-design"),
                )
                .unwrap()
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
