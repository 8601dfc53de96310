//! End-to-end: `make calibrate` on simulated sessions. The geometric-only variant must
//! calibrate to the noise floor on held-out verification points; the demo with backlash must
//! show the paper's pattern (calibration helps, clearly less than on geometric-only data); every
//! artefact validates against its schema; a second run does nothing; outputs are byte-identical
//! between runs.

use dhcal_e2e::*;

#[test]
fn geometric_only_reaches_the_noise_floor() {
    let dir = scratch("geometric");
    let session = simulate(&dir, &small_geometric());
    let out = dir.join("out");
    let o = make("calibrate", &session.display().to_string(), &out);
    assert!(
        o.status.success(),
        "make calibrate failed:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let art = out.join("session");
    let kinds = validate_artefacts(&art);
    for k in ["cavities", "joints", "mocap", "observations", "verification"] {
        assert!(kinds.contains(&k.to_string()), "no {k} artefact among {kinds:?}");
    }
    let s = summary(&art.join("verification.json"));
    let (nominal, truth, all) = (model(&s, "nominal"), model(&s, "truth"), model(&s, "all"));
    assert!(
        nominal.1 > 5.0,
        "nominal error {} mm is implausibly small",
        nominal.1
    );
    // The truth model's error is the Vicon noise alone (|noise| of 0.28 mm per axis ~ 0.45 mm).
    assert!(truth.1 < 0.6, "truth error {} mm above the noise floor", truth.1);
    assert!(
        all.1 < truth.1 + 0.05,
        "the fit on all orientations ({:.3} mm) does not reach the noise floor ({:.3} mm)",
        all.1,
        truth.1
    );
    let report = std::fs::read_to_string(art.join("report.md")).expect("report");
    assert!(report.starts_with("<!-- schema: dhcal.report/1 -->"));
    assert!(report.contains("| **Average error** |"));

    // Nothing to do the second time.
    let q = make("calibrate", &session.display().to_string(), &out);
    let text = String::from_utf8_lossy(&q.stdout);
    assert!(
        text.contains("Nothing to be done"),
        "second make calibrate did work:\n{text}"
    );

    // Byte-identical artefacts from a fresh run.
    let out2 = dir.join("out2");
    let o = make("calibrate", &session.display().to_string(), &out2);
    assert!(o.status.success());
    let a = files(&art);
    let b = files(&out2.join("session"));
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(
            std::fs::read(x).unwrap(),
            std::fs::read(y).unwrap(),
            "{} differs between runs",
            x.display()
        );
    }
}

#[test]
fn demo_with_backlash_shows_the_papers_pattern() {
    let dir = scratch("demo");
    let out = dir.join("out");
    let o = make("calibrate", "demo", &out);
    assert!(
        o.status.success(),
        "make calibrate failed:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    validate_artefacts(&out.join("demo"));
    let demo = summary(&out.join("demo/verification.json"));

    let geo_dir = scratch("demo-geometric");
    let mut sc = demo_scenario();
    sc["effects"] = serde_json::json!({});
    let session = simulate(&geo_dir, &sc);
    let o = make("calibrate", &session.display().to_string(), &geo_dir.join("out"));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let geo = summary(&geo_dir.join("out/session/verification.json"));

    for fit in ["normal", "roll", "pitch", "all"] {
        let (d, g) = (model(&demo, fit), model(&geo, fit));
        assert!(
            d.2 > 30.0,
            "fit {fit}: calibration should help with backlash too, improvement {:.1} %",
            d.2
        );
        assert!(
            d.2 < g.2 - 10.0,
            "fit {fit}: with backlash the improvement ({:.1} %) should be clearly below the geometric-only one ({:.1} %)",
            d.2,
            g.2
        );
    }
    // Backlash is not geometry: even the true geometry leaves an error well above the noise.
    assert!(model(&demo, "truth").1 > 1.0);
}

#[test]
fn calibration_recordings_need_no_end_effector_marker() {
    let dir = scratch("no-tcp-in-calibration");
    let session = simulate(&dir, &small_geometric());
    for rec in ["normal", "roll", "pitch"] {
        let p = session.join(rec).join("vicon.csv");
        let text = std::fs::read_to_string(&p)
            .unwrap()
            .replacen("Robot:TCP", "Robot:Other", 1);
        std::fs::write(&p, text).unwrap();
    }
    let out = dir.join("out");
    let o = make("calibrate", &session.display().to_string(), &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let obs: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("session/normal/observations.json")).unwrap())
            .unwrap();
    assert!(obs["points"][0].get("marker_m").is_none());
    let s = summary(&out.join("session/verification.json"));
    assert!(model(&s, "all").1 < model(&s, "truth").1 + 0.05);
}
