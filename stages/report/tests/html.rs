//! report.html from small hand-made inputs: two fits (one with a name that needs escaping), a
//! truth model and three verification points. The page must hold Table 4, Table 5, the
//! identifiability of every fit and an SVG plot of the verification error and of each fit's
//! residuals; its `<table>` and `<svg>` tags must balance; every value taken from an input must
//! come out escaped; and two runs on the same inputs must give the same bytes. The binary writes
//! both pages or neither: a failure on one leaves no new file and an old one untouched.

use std::path::{Path, PathBuf};

use dhcal_report::{fit_dir, run, Inputs};
use dhcal_testkit::{assert_exit, Scratch};
use serde_json::{json, Value};

fn write(path: &Path, v: &Value) {
    std::fs::write(path, serde_json::to_vec_pretty(v).unwrap()).unwrap();
}

fn robot(name: &str, d1: f64, theta3: f64) -> Value {
    json!({
        "schema": "dhcal.robot/1",
        "name": name,
        "convention": "dh",
        "links": [
            {"name": "j1", "joint": "revolute", "d_m": d1, "theta_deg": 0, "a_m": 0, "alpha_deg": 90},
            {"name": "j2", "joint": "revolute", "d_m": 0, "theta_deg": 90, "a_m": 0.4, "alpha_deg": 0},
            {"name": "j3", "joint": "revolute", "d_m": -0.012, "theta_deg": theta3, "a_m": 0, "alpha_deg": 90},
            {"name": "tool", "joint": "fixed", "d_m": 0.3543, "theta_deg": 0, "a_m": 0, "alpha_deg": 90}
        ]
    })
}

fn session() -> Value {
    let enc = |j: &str| {
        json!({"joint": j, "column": format!("{j}_counts"), "counts_per_rev": 16384.0,
               "gear_ratio": 50.0, "zero_counts": 0.0, "sign": 1})
    };
    json!({
        "schema": "dhcal.session/1",
        "name": "bench <A&B>",
        "robot": "robot.json",
        "board": "board.json",
        "markers": {
            "base": [
                {"name": "B1", "position_m": [0.1, 0.1, 0.0]},
                {"name": "B2", "position_m": [-0.1, 0.1, 0.0]},
                {"name": "B3", "position_m": [0.0, -0.1, 0.0]}
            ],
            "end_effector": "TCP"
        },
        "encoders": {"joints": [enc("j1"), enc("j2"), enc("j3")]},
        "recordings": [
            {"name": "normal", "use": "calibration", "vicon": "n.csv", "encoders": "n-enc.csv",
             "visits": ["c01", "c02"]},
            {"name": "verify", "use": "verification", "vicon": "v.csv", "encoders": "v-enc.csv",
             "targets": [{"name": "p1", "position_m": [0.3, -0.2, 0.05]}]}
        ],
        "fits": [{"name": "normal", "recordings": ["normal"]}]
    })
}

fn fit(points: usize, held_reason: &str) -> Value {
    let residuals: Vec<Value> = (0..points)
        .map(|i| {
            json!({"id": format!("normal/c{i:02}"), "residual_before_mm": 10.0 + i as f64,
                   "residual_after_mm": 0.1 * i as f64})
        })
        .collect();
    json!({
        "schema": "dhcal.fit/1",
        "status": "converged",
        "message": "a KKT point",
        "objective": "sum-norm",
        "points": points,
        "iterations": [{}, {}, {}],
        "error_before": {"mean_mm": 12.5, "max_mm": 15.0},
        "error_after": {"mean_mm": 0.75, "max_mm": 1.5},
        "identifiability": {
            "parameters": 12, "rank": 11, "observability_o1": 0.0123,
            "held": [{"name": "tool.alpha_deg", "reason": held_reason}],
            "null_space": [{"tool.alpha_deg": 1.0}],
            "correlations": [{"a": "j1.d_m", "b": "j3.d_m", "r": -0.995}]
        },
        "parameters": [{"name": "j1.d_m", "at_bound": true}],
        "residuals": residuals
    })
}

fn err(model: &str, mean: f64) -> Value {
    json!({"model": model, "mean_mm": mean, "ci95_mm": 0.05, "sd_mm": 0.2, "max_mm": mean + 0.5,
           "error_of_mean_mm": mean})
}

fn verification(models: &[&str]) -> Value {
    let roles = |m: &str| match m {
        "nominal" => "nominal",
        "truth" => "truth",
        _ => "calibrated",
    };
    let points: Vec<Value> = (0..3)
        .map(|i| {
            let errors: Vec<Value> = models
                .iter()
                .enumerate()
                .map(|(k, m)| err(m, 12.0 / (k as f64 + 1.0) + i as f64 * 0.25))
                .collect();
            json!({"id": format!("verify/p{}", i + 1), "target_m": [0.3, -0.2 + 0.1 * i as f64, 0.05],
                   "measured_m": [0.3, -0.2, 0.05], "frames": 50, "errors": errors})
        })
        .collect();
    let summary: Vec<Value> = models
        .iter()
        .enumerate()
        .map(|(k, m)| {
            json!({"model": m, "average_mm": 12.0 / (k as f64 + 1.0), "worst_mm": 13.0,
                   "improvement_percent": if k == 0 { 0.0 } else { 50.0 }})
        })
        .collect();
    json!({
        "schema": "dhcal.verification/1",
        "models": models.iter().map(|m| json!({"name": m, "role": roles(m), "file": "x.json"}))
            .collect::<Vec<_>>(),
        "points": points,
        "summary": summary,
        "provenance": {"stage": "dhcal-verify", "version": "0.1.0", "inputs": {}, "parameters": {}}
    })
}

/// Hand-made inputs in a fresh scratch folder; returns the folder and the fit folders.
fn inputs(name: &str) -> (Scratch, Vec<PathBuf>) {
    let dir = Scratch::new(&format!("report-html-{name}"));
    write(&dir.join("session.json"), &session());
    write(
        &dir.join("robot.json"),
        &robot("arm <script>alert(1)</script>", 0.076, 0.0),
    );
    write(&dir.join("truth.json"), &robot("truth", 0.071, 0.3));
    let fits = vec![dir.join("fit-normal"), dir.join("fit-x<y&z")];
    for (i, f) in fits.iter().enumerate() {
        std::fs::create_dir_all(f).unwrap();
        write(
            &f.join("calibrated.robot.json"),
            &robot("calibrated", 0.072 + 0.001 * i as f64, 0.2),
        );
        write(
            &f.join("fit.json"),
            &fit(20 + 10 * i, "does not move the <measured> point & more"),
        );
    }
    write(
        &dir.join("verification.json"),
        &verification(&["nominal", "normal", "x<y&z", "truth"]),
    );
    (dir, fits)
}

fn render(dir: &Path, fits: &[PathBuf]) -> (String, String) {
    let fits: Vec<_> = fits.iter().map(|d| fit_dir(d)).collect();
    let (session, nominal, verif, truth) = (
        dir.join("session.json"),
        dir.join("robot.json"),
        dir.join("verification.json"),
        dir.join("truth.json"),
    );
    let inp = Inputs {
        session: &session,
        nominal: &nominal,
        verification: &verif,
        fits: &fits,
        truth: Some(&truth),
    };
    let (md, html) = (dir.join("report.md"), dir.join("report.html"));
    run(&inp, &md, Some(&html)).expect("report renders");
    (
        std::fs::read_to_string(md).unwrap(),
        std::fs::read_to_string(html).unwrap(),
    )
}

/// Every element closed in order: a stack over the tags outside comments, skipping the
/// doctype, `<meta>` and self-closing SVG elements. Returns the first mismatch.
fn unbalanced(html: &str) -> Option<String> {
    let mut stack: Vec<String> = Vec::new();
    let mut rest = html;
    while let Some(i) = rest.find('<') {
        rest = &rest[i..];
        if rest.starts_with("<!--") {
            rest = &rest[rest.find("-->")? + 3..];
            continue;
        }
        let end = rest.find('>')?;
        let tag = &rest[1..end];
        rest = &rest[end + 1..];
        if tag.starts_with('!') || tag.ends_with('/') {
            continue;
        }
        let name: String = tag
            .trim_start_matches('/')
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric())
            .collect();
        if name == "meta" {
            continue;
        }
        if tag.starts_with('/') {
            if stack.pop().as_deref() != Some(name.as_str()) {
                return Some(format!("</{name}> closes nothing open"));
            }
        } else {
            stack.push(name);
        }
    }
    stack.pop().map(|t| format!("<{t}> never closed"))
}

fn count(hay: &str, needle: &str) -> usize {
    hay.matches(needle).count()
}

#[test]
fn html_holds_the_tables_and_plots_and_escapes_values() {
    let (dir, fits) = inputs("full");
    let (md, html) = render(&dir, &fits);

    assert!(html.starts_with("<!DOCTYPE html>\n<!-- schema: dhcal.report/1 -->"));
    assert!(html.trim_end().ends_with("</html>"));
    assert!(md.starts_with("<!-- schema: dhcal.report/1 -->"));
    assert_eq!(unbalanced(&html), None);
    assert!(unbalanced("<table><tr></table>").is_some());
    assert!(unbalanced("<svg><g></g>").is_some());

    // Tables: Table 4, Table 5 (no base/tool offsets here, so no extras table).
    assert_eq!(count(&html, "<table"), 2, "{html}");
    assert_eq!(count(&html, "<table"), count(&html, "</table>"));
    assert!(html.contains("Table 4"));
    assert!(html.contains("Table 5"));
    assert!(html.contains("<td class=\"num\">12.000 ± 0.050</td>"));
    assert!(html.contains("<td>Average error</td>"));
    assert!(html.contains("<td class=\"num\">50.000 %</td>"));
    assert!(html.contains("<td>Point 2 (300, -100, 50)</td>"));
    // Table 5 has every link of every model: 4 links x (nominal, 2 fits, truth).
    let t5 = &html[html.find("class=\"t5\"").unwrap()..];
    let t5 = &t5[..t5.find("</table>").unwrap()];
    assert_eq!(count(t5, "<tr"), 1 + 4 * 4);
    assert!(t5.contains("<td class=\"num\">0.0760</td>"));

    // Plots: one error-bar plot and one histogram per fit, balanced and inline.
    assert_eq!(count(&html, "<svg"), 1 + fits.len());
    assert_eq!(count(&html, "<svg"), count(&html, "</svg>"));
    assert!(!html.contains("<?xml"));
    assert!(!html.contains("<script"));
    assert!(!html.replace("http://www.w3.org/2000/svg", "").contains("http"));

    // Identifiability in words, for both fits.
    assert_eq!(count(&html, "<h3>Fit "), 2);
    assert!(html.contains("These poses identify 11 independent combinations of the 12 parameters"));
    assert!(html.contains("Held at their nominal value"));
    assert!(html.contains("<code>j1.d_m</code> and <code>j3.d_m</code> (-0.9950)"));
    assert!(html.contains("Ended at their bound"));

    // Escaping: a robot name with markup, a fit name and a model name with & and <, a reason.
    assert!(html.contains("arm &lt;script&gt;alert(1)&lt;/script&gt;"));
    assert!(html.contains("<code>x&lt;y&amp;z</code>"));
    assert!(html.contains("<th>x&lt;y&amp;z</th>"));
    assert!(html.contains("does not move the &lt;measured&gt; point &amp; more"));
    assert!(html.contains("session <code>bench &lt;A&amp;B&gt;</code>"));
    // Outside the provenance comment (where `<` is plain text) no raw value is left.
    let page = &html[..html.find("<!-- provenance: ").unwrap()];
    assert!(!page.contains("x<y"));
    assert!(!page.contains("<measured>"));
    assert!(!page.contains("<A&B>"));

    // Provenance as a comment that cannot close early.
    let p = html.find("<!-- provenance: ").expect("provenance comment");
    let end = html[p + 4..].find("-->").unwrap() + p + 4;
    let prov: Value =
        serde_json::from_str(&html[p + 17..end].replace("-\\u002d", "--")).expect("provenance JSON");
    assert_eq!(prov["stage"], "dhcal-report");
    assert!(prov["inputs"]["fit:x<y&z"]["sha256"].is_string());
    assert!(!html[p + 4..end].contains("--"));
}

#[test]
fn same_inputs_same_bytes() {
    let (dir, fits) = inputs("twice");
    let (md1, html1) = render(&dir, &fits);
    let (md2, html2) = render(&dir, &fits);
    assert_eq!(md1, md2);
    assert_eq!(html1, html2);
}

#[test]
fn fit_without_residuals_says_so() {
    let (dir, fits) = inputs("no-residuals");
    let f = fits[0].join("fit.json");
    let mut doc: Value = serde_json::from_slice(&std::fs::read(&f).unwrap()).unwrap();
    doc.as_object_mut().unwrap().remove("residuals");
    write(&f, &doc);
    let (_, html) = render(&dir, &fits);
    assert_eq!(count(&html, "<svg"), fits.len());
    assert!(html.contains("lists no per-point residuals"));
}

#[test]
fn html_output_may_not_be_an_input() {
    let (dir, fits) = inputs("clobber");
    let fits: Vec<_> = fits.iter().map(|d| fit_dir(d)).collect();
    let (session, nominal, verif) = (
        dir.join("session.json"),
        dir.join("robot.json"),
        dir.join("verification.json"),
    );
    let inp = Inputs {
        session: &session,
        nominal: &nominal,
        verification: &verif,
        fits: &fits,
        truth: None,
    };
    assert!(run(&inp, &dir.join("report.md"), Some(&verif)).is_err());
    assert!(run(&inp, &dir.join("report.md"), Some(&dir.join("report.md"))).is_err());
}

/// Run the dhcal-report binary on the inputs in `dir`, writing `md` and `html`.
fn report_bin(dir: &Path, fits: &[PathBuf], md: &Path, html: &Path) -> std::process::Output {
    let mut args: Vec<std::ffi::OsString> = vec![
        "--session".into(),
        dir.join("session.json").into(),
        "--nominal".into(),
        dir.join("robot.json").into(),
        "--verification".into(),
        dir.join("verification.json").into(),
        "--truth".into(),
        dir.join("truth.json").into(),
    ];
    for f in fits {
        args.push("--fit".into());
        args.push(f.into());
    }
    args.extend(["--output".into(), md.into(), "--html".into(), html.into()]);
    std::process::Command::new(env!("CARGO_BIN_EXE_dhcal-report"))
        .args(&args)
        .output()
        .unwrap()
}

/// Names in `dir` that look like a temporary output file.
fn temporaries(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp"))
        .collect()
}

#[test]
fn a_failure_on_either_page_writes_neither() {
    let (dir, fits) = inputs("both-or-neither");
    let (md, html) = (dir.join("r.md"), dir.join("r.html"));
    let nowhere = dir.join("nodir");
    // The audit's case: --html into a missing folder. Exit 1 (an output that cannot be written) naming it, and no r.md.
    let o = report_bin(&dir, &fits, &md, &nowhere.join("r.html"));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("nodir/r.html"), "{err}");
    assert!(!md.exists(), "r.md must not be written when r.html fails");
    assert!(temporaries(&dir).is_empty(), "{:?}", temporaries(&dir));
    // An r.md from before is left as it was.
    std::fs::write(&md, "an older report\n").unwrap();
    let o = report_bin(&dir, &fits, &md, &nowhere.join("r.html"));
    assert_exit(&o, 1);
    assert_eq!(std::fs::read_to_string(&md).unwrap(), "an older report\n");
    // The other way round: --output into a missing folder leaves no r.html (nor an old one
    // changed).
    let o = report_bin(&dir, &fits, &nowhere.join("r.md"), &html);
    assert_exit(&o, 1);
    assert!(!html.exists(), "r.html must not be written when r.md fails");
    std::fs::write(&html, "<p>older</p>\n").unwrap();
    let o = report_bin(&dir, &fits, &nowhere.join("r.md"), &html);
    assert_exit(&o, 1);
    assert_eq!(std::fs::read_to_string(&html).unwrap(), "<p>older</p>\n");
    assert!(temporaries(&dir).is_empty(), "{:?}", temporaries(&dir));
    // Both folders there: both pages replace the old ones, the same bytes as the library's.
    let o = report_bin(&dir, &fits, &md, &html);
    assert_exit(&o, 0);
    let (lib_md, lib_html) = render(&dir, &fits);
    assert_eq!(std::fs::read_to_string(&md).unwrap(), lib_md);
    assert_eq!(std::fs::read_to_string(&html).unwrap(), lib_html);
}

#[test]
fn table5_states_the_models_own_convention() {
    let (dir, fits) = inputs("convention");
    let (md, page) = render(&dir, &fits);
    assert!(
        md.contains("Standard DH `Tz(d) Rz(theta) Tx(a) Rx(alpha)`"),
        "{md}"
    );
    assert!(page.contains("Standard DH <code>Tz(d) Rz(theta) Tx(a) Rx(alpha)</code>"));
    // The same models in modified DH (Craig): Table 5 gives Craig's transform, not the
    // standard one it used to print for every model.
    let mdh = |p: &Path| {
        let mut v: Value = serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap();
        v["convention"] = "mdh".into();
        write(p, &v);
    };
    for p in [dir.join("robot.json"), dir.join("truth.json")]
        .into_iter()
        .chain(fits.iter().map(|f| f.join("calibrated.robot.json")))
    {
        mdh(&p);
    }
    let (md, page) = render(&dir, &fits);
    assert!(
        md.contains("Modified DH (Craig) `Rx(alpha) Tx(a) Rz(theta) Tz(d)`"),
        "{md}"
    );
    assert!(page.contains("Modified DH (Craig) <code>Rx(alpha) Tx(a) Rz(theta) Tz(d)</code>"));
    assert!(!md.contains("Standard DH") && !page.contains("Standard DH"));
}

#[test]
fn the_joint_model_is_tabled_with_standard_errors_against_the_truth() {
    let (dir, fits) = inputs("joints");
    let (md, page) = render(&dir, &fits);
    // No model has play or compliance: no such section.
    assert!(!md.contains("Joint play and compliance") && !page.contains("Joint play and compliance"));
    let set = |p: &Path, play: f64| {
        let mut v: Value = serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap();
        v["links"][1]["backlash_deg"] = play.into();
        v["links"][1]["mass_kg"] = 2.0.into();
        v["links"][1]["com_m"] = json!([-0.2, 0, 0]);
        v["links"][1]["compliance_deg_per_nm"] = 0.02.into();
        write(p, &v);
    };
    set(&dir.join("truth.json"), 0.4584);
    set(&fits[0].join("calibrated.robot.json"), 0.45);
    let mut f: Value = serde_json::from_slice(&std::fs::read(fits[0].join("fit.json")).unwrap()).unwrap();
    f["parameters"] = json!([
        {"name": "j2.backlash_deg", "status": "fitted", "fitted": 0.45, "standard_error": 0.0123, "at_bound": false}
    ]);
    write(&fits[0].join("fit.json"), &f);
    let (md, page) = render(&dir, &fits);
    assert!(md.contains("## Joint play and compliance"), "{md}");
    assert!(md.contains("| j2 | normal | 0.4500 ± 0.0123 | 0.02000 |"), "{md}");
    assert!(md.contains("| j2 | truth | 0.4584 | 0.02000 |"), "{md}");
    // Links without the fields show a dash, the other fit (no joint model) no row.
    assert!(md.contains("| j1 | truth | — | — |"), "{md}");
    assert!(!md.contains("| j2 | x<y&z |"), "{md}");
    assert!(page.contains("<h2>Joint play and compliance</h2>") && page.contains("0.4500 ± 0.0123"));
    assert_eq!(unbalanced(&page), None);
}
