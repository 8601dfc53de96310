//! Bounds hold exactly in what the fit writes, for whoever checks them in floating point from
//! the artefacts, and what it did not move is written as it was given. The paper's arm with the
//! base turned (rpy 1, 2, 30 deg) is fitted under bounds far tighter than the truth's
//! deviations, so that most parameters end on a bound; then, on the written documents:
//! `|calibrated - nominal| <= bound` in each field's own unit (m or deg), the report's
//! deviation is that difference and within its bound, and every value the fit held (fixed
//! fields, the base angles) is bit for bit the nominal document's. (Before, `0.076 - 0.005`
//! was written as 0.071, whose difference from 0.076 is 0.0050000000000000044, and 30 deg came
//! back as 29.999999999999996.)

mod common;

use common::assert_converged;
use dhcal_core::point_table::PointTable;
use dhcal_core::{Kinematics, Observation, Robot};
use dhcal_fit::{fit, FitOptions};
use dhcal_testkit::Rng;
use nalgebra::Vector3;
use serde_json::{json, Value};

fn nominal_doc() -> Value {
    json!({
        "schema": "dhcal.robot/1",
        "name": "paper-turned",
        "convention": "dh",
        "links": [
            {"name": "j1", "joint": "revolute", "d_m": 0.076, "theta_deg": 0, "a_m": 0, "alpha_deg": 90},
            {"name": "j2", "joint": "revolute", "d_m": 0, "theta_deg": 90, "a_m": 0.4, "alpha_deg": 0},
            {"name": "j3", "joint": "revolute", "d_m": -0.012, "theta_deg": 0, "a_m": 0, "alpha_deg": 90},
            {"name": "tool", "joint": "fixed", "d_m": 0.3543, "theta_deg": 0, "a_m": 0, "alpha_deg": 90}
        ],
        "base": {"xyz_m": [0.1, -0.2, 0.3], "rpy_deg": [1, 2, 30]}
    })
}

fn robot(doc: &Value) -> Robot {
    let doc = serde_json::from_value(doc.clone()).expect("a robot document");
    Robot::from_doc(doc, "test").expect("a valid model")
}

/// The bound of a link field in its own unit, as the test sets them.
fn bound(field: &str) -> f64 {
    match field {
        "d_m" | "a_m" => 1e-4,
        _ => 0.01,
    }
}

#[test]
fn bounds_hold_in_the_written_units_and_held_values_are_written_as_given() {
    let nominal_doc = nominal_doc();
    let nominal = robot(&nominal_doc);
    // A truth 2-4 mm and 0.5-1 deg off in every field: far beyond the bounds below.
    let mut truth = nominal.clone();
    for (i, l) in truth.links.iter_mut().enumerate() {
        let s = if i % 2 == 0 { 1.0 } else { -1.0 };
        l.d += s * 0.003;
        l.a -= s * 0.002;
        l.alpha += (s * 0.7f64).to_radians();
        if i < 3 {
            l.theta -= (s * 0.6f64).to_radians();
        }
    }
    let k = Kinematics::new(&truth);
    let mut rng = Rng(11);
    let points: Vec<Observation> = (0..300)
        .map(|i| {
            let q = vec![rng.range(-1.5, 1.5), rng.range(-1.2, 0.6), rng.range(-0.8, 1.8)];
            let p = k.position(&q) + Vector3::new(rng.gauss(), rng.gauss(), rng.gauss()) * 0.28e-3;
            Observation {
                id: format!("p{i:03}"),
                joints_rad: q,
                position_m: p.into(),
                sigma_m: None,
                extra: Default::default(),
            }
        })
        .collect();
    let table = PointTable::from_points(&points, 3).expect("a table");
    let opts = FitOptions {
        bounds: ["d_m=0.0001", "a_m=0.0001", "theta_deg=0.01", "alpha_deg=0.01"]
            .map(String::from)
            .to_vec(),
        ..FitOptions::default()
    };
    let result = fit(&nominal, &table, &opts).expect("fit");
    assert_converged(&result, "tight bounds");
    let written = serde_json::to_value(result.calibrated.to_doc()).expect("JSON");

    let free: Vec<&str> = result
        .report
        .parameters
        .iter()
        .filter(|p| p.status == "fitted")
        .map(|p| p.name.as_str())
        .collect();
    let mut on_bound = 0;
    for (n, w) in nominal_doc["links"]
        .as_array()
        .unwrap()
        .iter()
        .zip(written["links"].as_array().unwrap())
    {
        let link = n["name"].as_str().unwrap();
        for field in ["d_m", "theta_deg", "a_m", "alpha_deg"] {
            let (nv, wv) = (n[field].as_f64().unwrap(), w[field].as_f64().unwrap());
            let name = format!("{link}.{field}");
            assert!(
                (wv - nv).abs() <= bound(field),
                "{name}: {wv} - {nv} beyond {}",
                bound(field)
            );
            if !free.contains(&name.as_str())
                && !result.report.identifiability.pinned_at_bound.contains(&name)
            {
                assert_eq!(
                    wv.to_bits(),
                    nv.to_bits(),
                    "{name} held, yet written {wv} for {nv}"
                );
            }
        }
    }
    // The base was not free: written exactly as given.
    let numbers = |v: &Value| -> Vec<u64> {
        ["xyz_m", "rpy_deg"]
            .iter()
            .flat_map(|k| v["base"][k].as_array().expect("three numbers").clone())
            .map(|x| x.as_f64().expect("a number").to_bits())
            .collect()
    };
    assert_eq!(numbers(&written), numbers(&nominal_doc), "{}", written["base"]);

    for p in &result.report.parameters {
        assert!(
            p.deviation.abs() <= p.bound,
            "{}: deviation {} beyond {}",
            p.name,
            p.deviation,
            p.bound
        );
        assert!(
            (p.fitted - p.nominal).abs() <= p.bound,
            "{}: {} - {}",
            p.name,
            p.fitted,
            p.nominal
        );
        assert!(
            p.deviation == p.fitted - p.nominal || p.deviation == 0.0,
            "{}",
            p.name
        );
        let field = p.name.split_once('.').unwrap().1;
        assert_eq!(p.bound, bound(field), "{}: the bound as given", p.name);
        on_bound += usize::from(p.at_bound);
    }
    assert!(
        on_bound >= 5,
        "only {on_bound} parameters on a bound: the test would not test much"
    );

    // And the written model reads back as the very model the fit made.
    let back = robot(&written);
    for (a, b) in back.links.iter().zip(&result.calibrated.links) {
        assert_eq!((a.d, a.a), (b.d, b.a));
        assert!((a.theta - b.theta).abs() <= f64::EPSILON && (a.alpha - b.alpha).abs() <= f64::EPSILON);
    }
}
