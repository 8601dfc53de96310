//! Criterion benchmark of forward kinematics and the full parameter Jacobian per point, for a
//! generic standard-DH revolute arm of 3 and of 6 joints (alpha alternating 90 and 0 degrees,
//! a = 0.3 m, growing d, a tool offset; not the paper's arm), at one fixed configuration.

use criterion::{criterion_group, criterion_main, Criterion};
use dhcal_core::robot::{Convention, JointKind, Link, Robot};
use dhcal_core::{Kinematics, PointJacobian};
use nalgebra::Vector3;
use std::hint::black_box;

fn arm(n: usize) -> Robot {
    let links = (0..n)
        .map(|i| Link {
            name: format!("j{i}"),
            joint: JointKind::Revolute,
            d: 0.1 * i as f64,
            theta: 0.2,
            a: 0.3,
            alpha: if i % 2 == 0 {
                std::f64::consts::FRAC_PI_2
            } else {
                0.0
            },
            limits: None,
            mass: None,
            com: None,
            backlash: None,
            compliance: None,
            extra: Default::default(),
        })
        .collect();
    Robot {
        name: "arm".into(),
        convention: Convention::Dh,
        links,
        base_xyz: Vector3::zeros(),
        base_rpy: Vector3::zeros(),
        tool: Vector3::new(0.0, 0.0, 0.1),
        has_base: false,
        has_tool: true,
        extra: Default::default(),
    }
}

fn bench(c: &mut Criterion) {
    for n in [3usize, 6] {
        let robot = arm(n);
        let k = Kinematics::new(&robot);
        let q: Vec<f64> = (0..n).map(|i| 0.1 * i as f64).collect();
        c.bench_function(&format!("fk_position_{n}dof"), |b| {
            b.iter(|| k.position(black_box(&q)))
        });
        let mut buf = PointJacobian::new(n);
        c.bench_function(&format!("fk_jacobian_{n}dof"), |b| {
            b.iter(|| {
                k.jacobian_into(black_box(&q), &mut buf);
                buf.position
            })
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
