//! End-to-end: `make calibrate` on simulated sessions. The geometric-only variant must
//! calibrate to the noise floor on held-out verification points, and its closed-loop runs
//! commanded with the calibrated model must do as well as those commanded with the truth; the
//! demo with backlash and gravity compliance must show the paper's pattern (calibration helps,
//! clearly less than on geometric-only data), its non-geometric fit must reach the truth's floor
//! (<= 1.3 x), and closed loop its calibrated-command runs must beat the nominal ones in ISO 9283
//! pose accuracy and in Table 6 path error; every artefact validates against its
//! schema; a second run does nothing; outputs are byte-identical between runs.

use dhcal_e2e::*;
use std::path::{Path, PathBuf};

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
    assert_fits_converged(&art);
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
    assert!(kinds.contains(&"run".to_string()) && kinds.contains(&"setpoints".to_string()));

    // Closed loop on a geometry-only arm: commands from the calibrated model land where the
    // truth's do (the noise floor), commands from the nominal model millimetres off.
    let v = art.join("verification.json");
    let (nominal, all, truth) = (
        closed_figures(&closed_run(&v, "nominal")),
        closed_figures(&closed_run(&v, "all")),
        closed_figures(&closed_run(&v, "truth")),
    );
    assert!(
        nominal.0 > 5.0 && nominal.1 > 2.0,
        "nominal closed loop {nominal:?}"
    );
    assert!(
        truth.0 < 0.2 && truth.1 < 0.5,
        "truth closed loop {truth:?} above the noise"
    );
    assert!(
        all.0 < truth.0 + 0.2 && all.1 < truth.1 + 0.2 && all.2 < truth.2 + 0.5,
        "calibrated closed loop {all:?} does not reach the truth's {truth:?}"
    );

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
    assert_fits_converged(&out.join("demo"));
    golden_summary(&out.join("demo"));
    let demo = summary(&out.join("demo/verification.json"));

    // Closed loop with backlash: commanding with the calibrated model beats commanding with the
    // nominal one in ISO 9283 pose accuracy and in every Table 6 figure, and the truth's
    // commands (geometry exactly known) leave only what backlash does.
    let v = out.join("demo/verification.json");
    let nominal = closed_figures(&closed_run(&v, "nominal"));
    let truth = closed_figures(&closed_run(&v, "truth"));
    for fit in ["normal", "roll", "pitch", "all"] {
        let c = closed_figures(&closed_run(&v, fit));
        assert!(
            c.0 < 0.5 * nominal.0,
            "fit {fit}: AP {:.2} mm vs nominal {:.2} mm",
            c.0,
            nominal.0
        );
        assert!(
            c.1 < 0.8 * nominal.1 && c.2 < nominal.2,
            "fit {fit}: path error {:.2} mm / centre offset {:.2} mm vs nominal {:.2} / {:.2} mm",
            c.1,
            c.2,
            nominal.1,
            nominal.2
        );
    }
    // dhcal-compensate takes the play and the gravity sag out of the commands of a model that
    // has them (every target approached from one side, the sag added): the truth's run is the
    // floor, and the run commanded with the fit that frees play and compliance comes within
    // the figures (mean AP <= 0.5 mm, a Table 6 circle error below the 0.91 mm the
    // truth's run had when commanded with geometry alone), far below every geometric fit's.
    assert!(
        truth.0 < 0.1 && truth.1 < 0.5,
        "the truth's compensated run {truth:?}"
    );
    let nongeom = closed_figures(&closed_run(&v, "all-nongeom"));
    assert!(
        nongeom.0 <= 0.5 && nongeom.1 < 0.91,
        "all-nongeom closed loop: AP {:.2} mm, circle error {:.2} mm",
        nongeom.0,
        nongeom.1
    );
    for fit in ["normal", "roll", "pitch", "all"] {
        let c = closed_figures(&closed_run(&v, fit));
        assert!(
            c.0 > 2.0 * nongeom.0 && c.1 > 2.0 * nongeom.1,
            "fit {fit}: {c:?} vs all-nongeom {nongeom:?}"
        );
    }
    let html = std::fs::read_to_string(out.join("demo/report.html")).expect("html");
    assert!(html.contains("Table 6") && html.contains("<!-- yz -->") && html.contains("<!-- xz -->"));
    // Before and after, three planes each, plus the path error.
    assert_eq!(html.matches("<!-- xy -->").count(), 2);
    let md = std::fs::read_to_string(out.join("demo/report.md")).expect("md");
    assert!(md.contains("| Ideal | (300.00, 0.00, 200.00) |") && md.contains("### ISO 9283 figures"));

    let geo_dir = scratch("demo-geometric");
    let mut sc = demo_scenario();
    sc["effects"] = serde_json::json!({});
    // Table 4 is all this comparison needs.
    sc.as_object_mut().expect("object").remove("closed_loop");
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
        // The both-sided protocol centres each joint's play in the fitted offset, so the gap is
        // smaller than with one-sided approaches (normal 84.8 against 89.2 %, the others about
        // 86-88 against 96 %).
        assert!(
            d.2 < g.2 - 3.0,
            "fit {fit}: with backlash the improvement ({:.1} %) should be clearly below the geometric-only one ({:.1} %)",
            d.2,
            g.2
        );
    }
    // On geometric-only data freeing play and compliance costs nothing (no overfitting).
    let (geo_all, geo_nongeom) = (model(&geo, "all").1, model(&geo, "all-nongeom").1);
    assert!(
        geo_nongeom < geo_all + 0.02,
        "geometric-only: all-nongeom {geo_nongeom:.3} mm vs all {geo_all:.3} mm"
    );
    // Backlash and sag are not geometry: every geometric fit stays well above the truth (whose
    // model carries the play and compliance, the floor), and the fit that frees them reaches it
    // (the issue's <= 1.3 x).
    let truth = model(&demo, "truth").1;
    for fit in ["normal", "roll", "pitch", "all"] {
        assert!(
            model(&demo, fit).1 > 1.5 * truth,
            "fit {fit}: {:?} vs truth {truth}",
            model(&demo, fit)
        );
    }
    let nongeom = model(&demo, "all-nongeom").1;
    assert!(
        nongeom <= 1.3 * truth,
        "all-nongeom {nongeom:.3} mm vs truth {truth:.3} mm"
    );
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

/// The demo's figures that a change of behaviour would move, as one small document: Table 4
/// (each model's average held-out error), Table 5 (every fitted model's parameters, play and
/// compliance included) and the closed-loop AP and circle error per run.
fn demo_figures(demo: &Path) -> serde_json::Value {
    let read = |p: &Path| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))).unwrap()
    };
    let v = read(&demo.join("verification.json"));
    let table4: serde_json::Map<String, serde_json::Value> = v["summary"]
        .as_array()
        .expect("summary")
        .iter()
        .map(|s| (s["model"].as_str().unwrap().to_string(), s["average_mm"].clone()))
        .collect();
    let mut table5 = serde_json::Map::new();
    let mut fits: Vec<PathBuf> = std::fs::read_dir(demo)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with("fit-"))
        .collect();
    fits.sort();
    for f in fits {
        let r = read(&f.join("calibrated.robot.json"));
        let mut fields = serde_json::Map::new();
        for l in r["links"].as_array().unwrap() {
            for k in [
                "d_m",
                "theta_deg",
                "a_m",
                "alpha_deg",
                "backlash_deg",
                "compliance_deg_per_nm",
            ] {
                if let Some(x) = l.get(k) {
                    fields.insert(format!("{}.{k}", l["name"].as_str().unwrap()), x.clone());
                }
            }
        }
        table5.insert(
            f.file_name().unwrap().to_string_lossy().to_string(),
            fields.into(),
        );
    }
    let closed: serde_json::Map<String, serde_json::Value> = v["closed_loop"]
        .as_array()
        .map(|runs| {
            runs.iter()
                .map(|r| {
                    let (ap, path, centre) = closed_figures(r);
                    (
                        r["model"].as_str().unwrap_or("?").to_string(),
                        serde_json::json!({"mean_ap_mm": ap, "circle_error_mm": path, "centre_offset_mm": centre}),
                    )
                })
                .collect()
        })
        .unwrap_or_default();
    serde_json::json!({"table4_average_mm": table4, "table5": table5, "closed_loop": closed})
}

/// Every number of `got` within `tol` of `want`'s (same keys), naming the first that is not.
fn compare_figures(
    want: &serde_json::Value,
    got: &serde_json::Value,
    at: &str,
    tol: f64,
    out: &mut Vec<String>,
) {
    match (want, got) {
        (serde_json::Value::Object(a), serde_json::Value::Object(b)) => {
            let (ka, kb): (Vec<&String>, Vec<&String>) = (a.keys().collect(), b.keys().collect());
            if ka != kb {
                out.push(format!("{at}: keys {ka:?} became {kb:?}"));
                return;
            }
            for (k, v) in a {
                compare_figures(v, &b[k], &format!("{at}.{k}"), tol, out);
            }
        }
        (serde_json::Value::Number(x), serde_json::Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            if (x - y).abs() > tol * x.abs().max(1.0) {
                out.push(format!("{at}: {x} became {y}"));
            }
        }
        (a, b) if a != b => out.push(format!("{at}: {a} became {b}")),
        _ => {}
    }
}

/// The demo's figures against the committed golden summary (`tests/golden/demo.json`), to 1e-6
/// relative (the demo is bit-reproducible; the tolerance only forgives a platform's last digit).
/// `DHCAL_REGENERATE_GOLDEN=1` writes the file from this run instead: a deliberate change of the
/// demo's numbers is then one reviewed diff.
fn golden_summary(demo: &Path) {
    let path = dhcal_e2e::repo_root().join("tests/golden/demo.json");
    let got = demo_figures(demo);
    if std::env::var_os("DHCAL_REGENERATE_GOLDEN").is_some() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, serde_json::to_string_pretty(&got).unwrap() + "\n").unwrap();
        eprintln!("wrote {}", path.display());
        return;
    }
    let want: serde_json::Value = serde_json::from_slice(
        &std::fs::read(&path)
            .unwrap_or_else(|e| panic!("{}: {e} (DHCAL_REGENERATE_GOLDEN=1 writes it)", path.display())),
    )
    .expect("golden json");
    let mut diffs = Vec::new();
    compare_figures(&want, &got, "demo", 1e-6, &mut diffs);
    assert!(
        diffs.is_empty(),
        "the demo's figures moved (if deliberately, rerun with DHCAL_REGENERATE_GOLDEN=1 and review the diff of {}):\n{}",
        path.display(),
        diffs.join("\n")
    );
}

#[test]
fn the_golden_comparison_sees_a_moved_figure() {
    let want = serde_json::json!({"t": {"a": 1.0, "b": 2.0}});
    let mut out = Vec::new();
    compare_figures(
        &want,
        &serde_json::json!({"t": {"a": 1.0, "b": 2.0000001}}),
        "x",
        1e-6,
        &mut out,
    );
    assert!(out.is_empty(), "{out:?}");
    compare_figures(
        &want,
        &serde_json::json!({"t": {"a": 1.0, "b": 2.1}}),
        "x",
        1e-6,
        &mut out,
    );
    assert_eq!(out, ["x.t.b: 2 became 2.1"]);
    out.clear();
    compare_figures(&want, &serde_json::json!({"t": {"a": 1.0}}), "x", 1e-6, &mut out);
    assert_eq!(out.len(), 1);
}
