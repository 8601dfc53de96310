//! The split (multi-threaded) decode of `dhcal.observations/1` into a point table against the
//! plain serde decode: the same points whatever the number of pieces, even when a cut candidate
//! sits inside a string or a nested value, and every bad document (bad syntax, another schema or
//! frame, a point with the wrong number of joints or a sigma that is not positive) left to the
//! plain decoder and its error message. Plain points (the shape dhcal writes) go through the
//! strict scanner, with the same result.

use dhcal_core::observations::{decode_table, split_decode, CoreObservations, SCHEMA};
use dhcal_core::point_table::PointTable;
use dhcal_core::points_scan::scan_points;

/// A document of `n` points with the awkward things a cut can meet: ids with `,{"id"` and
/// escaped quotes inside, extra fields holding arrays of objects, `sigma_m` on some points,
/// and fields after the array.
fn document(n: usize) -> String {
    let mut s = format!("{{\n \"schema\": \"{SCHEMA}\",\n \"frame\": \"base\",\n \"note\": \"a [tricky] {{header}}\",\n \"points\": [\n");
    for i in 0..n {
        if i > 0 {
            s.push_str(",\n");
        }
        let id = match i % 7 {
            0 => format!("p{i}"),
            1 => format!("p{i}, {{\\\"id\\\": \\\"x\\\"}}"),
            2 => format!("q\\\\{i}\\\""),
            _ => format!("cavity-{i}"),
        };
        let q = [
            0.1 * (i % 13) as f64 - 0.6,
            -0.3 + 1e-3 * i as f64,
            1.0 / (1.0 + i as f64),
        ];
        let p = [0.4 + 1e-6 * i as f64, -0.2, 0.5 + (i as f64).sin() * 0.1];
        s.push_str(&format!(
            "  {{\"id\": \"{id}\", \"joints_rad\": [{:?}, {:?}, {:?}], \"position_m\": [{:?}, {:?}, {:?}]",
            q[0], q[1], q[2], p[0], p[1], p[2]
        ));
        if i % 3 == 0 {
            s.push_str(&format!(", \"sigma_m\": {:?}", 2.8e-4 + 1e-9 * i as f64));
        }
        if i % 5 == 0 {
            s.push_str(", \"samples\": [{\"id\": \"s1\", \"x\": [1, 2]}, {\"id\": \"s2\", \"x\": []}]");
        }
        s.push('}');
    }
    s.push_str("\n ],\n \"provenance\": {\"stage\": \"test\", \"points\": [1, 2, 3]}\n}\n");
    s
}

fn same(a: &PointTable, b: &CoreObservations) {
    assert_eq!(a.len(), b.points.len());
    for (i, y) in b.points.iter().enumerate() {
        assert_eq!(a.id(i), y.id);
        assert_eq!(a.joints_of(i), y.joints_rad.as_slice());
        assert_eq!(<[f64; 3]>::from(a.positions()[i]), y.position_m);
        assert_eq!(a.sigma_m()[i], y.sigma_m);
    }
}

#[test]
fn split_decode_equals_the_plain_decode() {
    let doc = document(5000);
    let plain: CoreObservations = serde_json::from_str(&doc).unwrap();
    assert_eq!(plain.points.len(), 5000);
    let mut split_any = false;
    for pieces in 2..=9 {
        if let Some(split) = split_decode(doc.as_bytes(), pieces, 3) {
            same(&split, &plain);
            split_any = true;
        }
    }
    assert!(split_any, "the document was never decoded in pieces");
    // And through the public entry point, whatever the machine's core count.
    same(&decode_table("t.json", doc.as_bytes(), 3).unwrap(), &plain);
}

#[test]
fn a_cut_inside_a_string_or_a_nested_value_is_never_taken() {
    // Every point's id holds `, {"id"`, every point has nested records: whichever candidates
    // the cuts land on, the answer is either the plain decode or None.
    let mut doc = String::from("{\"schema\": \"dhcal.observations/1\", \"frame\": \"base\", \"points\": [");
    for i in 0..3000 {
        if i > 0 {
            doc.push(',');
        }
        doc.push_str(&format!(
            "{{\"samples\": [{{\"id\": 1}},{{\"id\": 2}}], \"id\": \"a,{{\\\"id\\\": {i}\", \"joints_rad\": [0.1, 0.2], \"position_m\": [1.0, 2.0, {i}.5]}}"
        ));
    }
    doc.push_str("]}");
    let plain: CoreObservations = serde_json::from_str(&doc).unwrap();
    for pieces in 2..=9 {
        if let Some(split) = split_decode(doc.as_bytes(), pieces, 2) {
            same(&split, &plain);
        }
    }
}

#[test]
fn bad_documents_are_left_to_the_plain_decoder() {
    let good = document(3000);
    let cut = good.len() * 3 / 4;
    let at = cut + good[cut..].find("\"position_m\": [").unwrap() + 15;
    // A bad number late in the array, a duplicate points key, a wrong schema, a missing
    // closing bracket.
    let bad_number = format!(
        "{}0.1.2{}",
        &good[..at],
        &good[at + good[at..].find(',').unwrap()..]
    );
    let duplicate = good.replacen("\"provenance\"", "\"points\": [], \"provenance\"", 1);
    let wrong_schema = good.replacen("dhcal.observations/1", "dhcal.observations/2", 1);
    let truncated = &good[..good.len() - 20];
    // Well-formed JSON that the contract refuses: the validation's message names the field.
    let wrong_frame = good.replacen("\"frame\": \"base\"", "\"frame\": \"tool\"", 1);
    let late = good.rfind("\"joints_rad\": [").unwrap() + 15;
    let four_joints = format!("{}0.5, {}", &good[..late], &good[late..]);
    let late_sigma = good.rfind("\"sigma_m\": ").unwrap() + 11;
    let zero_sigma = format!(
        "{}0{}",
        &good[..late_sigma],
        &good[late_sigma + good[late_sigma..].find([',', '}']).unwrap()..]
    );
    for (what, doc, field) in [
        ("bad number", bad_number.as_str(), ""),
        ("duplicate", duplicate.as_str(), ""),
        ("schema", wrong_schema.as_str(), "schema"),
        ("truncated", truncated, ""),
        ("frame", wrong_frame.as_str(), "field frame"),
        ("joints", four_joints.as_str(), "].joints_rad"),
        ("sigma", zero_sigma.as_str(), "].sigma_m"),
    ] {
        for pieces in 1..=4 {
            assert!(
                split_decode(doc.as_bytes(), pieces, 3).is_none(),
                "{what}: {pieces} pieces"
            );
        }
        let err = decode_table("bad.json", doc.as_bytes(), 3)
            .unwrap_err()
            .to_string();
        assert!(err.contains("bad.json") && err.contains(field), "{what}: {err}");
    }
    let err = decode_table("bad.json", bad_number.as_bytes(), 3)
        .unwrap_err()
        .to_string();
    let line = bad_number[..at].lines().count();
    assert!(err.contains(&format!("line {line}")), "{err}");
}

#[test]
fn plain_points_are_scanned_to_the_same_values() {
    // The shape the stages and the converters write: id, joints, position, sometimes sigma.
    let mut doc = format!("{{\"schema\": \"{SCHEMA}\", \"frame\": \"base\", \"points\": [\n");
    for i in 0..4000 {
        let t = i as f64;
        doc.push_str(&format!(
            "{}  {{\"id\": \"p{i:06}\", \"joints_rad\": [{:?}, {:?}, {}], \"position_m\": [{:?}, {:e}, {:?}]{}}}",
            if i > 0 { ",\n" } else { "" },
            (t * 0.37).sin(),
            -(t * 1e-4).exp(),
            i % 3,
            0.4 + t.cos() * 1e-3,
            -0.2 - t * 1e-7,
            1.0 / (3.0 + t),
            match i % 4 {
                0 => ", \"sigma_m\": 2.8e-4".to_string(),
                1 => ", \"sigma_m\": null".to_string(),
                _ => String::new(),
            }
        ));
    }
    doc.push_str("\n]}\n");
    let plain: CoreObservations = serde_json::from_str(&doc).unwrap();
    let open = doc.find('[').unwrap();
    let (scanned, end) = scan_points(doc.as_bytes(), open, None, 3).expect("plain points are scanned");
    assert_eq!(&doc[end..], "}\n");
    same(&scanned.finish(), &plain);
    for pieces in 1..=9 {
        same(&split_decode(doc.as_bytes(), pieces, 3).expect("decodes"), &plain);
    }
    // The same document read as one of 2 joints per point is refused (and left to the plain
    // decoder, which names the point).
    assert!(split_decode(doc.as_bytes(), 2, 2).is_none());
    let err = decode_table("t.json", doc.as_bytes(), 2).unwrap_err().to_string();
    assert!(
        err.contains("points[0].joints_rad") && err.contains("expected 2 joint values"),
        "{err}"
    );
}

#[test]
fn joint_tables_are_the_points_joints_in_a_row_and_their_sines() {
    use dhcal_core::kinematics::joint_trig;
    use dhcal_core::observations::joint_tables;
    use dhcal_core::Observation;
    let point = |i: usize, dof: usize| Observation {
        id: format!("p{i}"),
        joints_rad: (0..dof).map(|k| (i * 7 + k) as f64 * 0.013 - 2.0).collect(),
        position_m: [0.0; 3],
        sigma_m: None,
        extra: Default::default(),
    };
    // 12 001 points of 3 joints: filled on threads (an odd count, so the runs are uneven);
    // 5 points: on this thread; mixed joint counts: the plain path.
    let big: Vec<Observation> = (0..12_001).map(|i| point(i, 3)).collect();
    let small: Vec<Observation> = (0..5).map(|i| point(i, 6)).collect();
    let mixed: Vec<Observation> = (0..5).map(|i| point(i, 2 + i % 2)).collect();
    for pts in [big, small, mixed] {
        let (joints, trig) = joint_tables(&pts);
        let flat: Vec<f64> = pts.iter().flat_map(|o| o.joints_rad.clone()).collect();
        assert_eq!(joints, flat);
        let bits = |t: &[[f64; 2]]| t.iter().map(|v| v.map(f64::to_bits)).collect::<Vec<_>>();
        assert_eq!(bits(&trig), bits(&joint_trig(&flat)));
    }
}
