//! The report of a static-pose session (`dhcal.pose-session/1`: a real robot's URDF and a table
//! of measured poses): what registration alone achieves and what each fit achieves on points it
//! never saw (the pooled K-fold cross-validation of `crossval.json`), the fit on every point
//! (status, fitted parameters with standard errors, the registered base pose, identifiability,
//! outliers named by id), and where the calibrated URDF is. Markdown and HTML from one
//! [`PoseReport`], so the two pages cannot disagree. `crossval.json` and `fit.json` are read
//! loosely (by field name), as the recorded-session report reads `fit.json`.

use std::fmt::Write as _;
use std::path::Path;

use dhcal_core::artefact::{self, Provenance};
use dhcal_core::pose_session::PoseSession;
use dhcal_core::{Error, Result};
use serde_json::Value;

use crate::html::esc;
use crate::{dash, num, FitFacts, FitInput};

/// Every input, read.
pub struct PoseReport {
    pub session: PoseSession,
    pub nominal_name: String,
    pub crossval: Value,
    /// Each fit's name and fit.json.
    pub fits: Vec<(String, Value)>,
    /// The calibrated URDF's file name.
    pub urdf: String,
    pub provenance: String,
}

/// The inputs of a pose-session report.
pub struct PoseInputs<'a> {
    pub session: &'a Path,
    pub nominal: &'a Path,
    pub crossval: &'a Path,
    pub fits: &'a [FitInput],
    pub urdf: &'a Path,
}

/// Read every input.
pub fn load(inp: &PoseInputs) -> Result<PoseReport> {
    let session = PoseSession::read(inp.session)?;
    let nominal = artefact::read_robot(inp.nominal)?;
    let crossval: Value = artefact::read_json(inp.crossval, "dhcal.crossval/1")?;
    let mut prov = Provenance::new("dhcal-report");
    prov.input_file("session", inp.session)?;
    prov.input_file("nominal", inp.nominal)?;
    prov.input_file("crossval", inp.crossval)?;
    prov.input_file("urdf", inp.urdf)?;
    let mut fits = Vec::new();
    for f in inp.fits {
        let doc: Value = artefact::read_json(&f.fit, "dhcal.fit/1")?;
        prov.input_file(&format!("fit[{}]", f.name), &f.fit)?;
        fits.push((f.name.clone(), doc));
    }
    prov.parameters = serde_json::json!({"kind": "poses"});
    Ok(PoseReport {
        session,
        nominal_name: nominal.name,
        crossval,
        fits,
        urdf: artefact::portable_name(inp.urdf),
        provenance: serde_json::to_string(&prov).map_err(|e| Error::Failed(e.to_string()))?,
    })
}

fn arr<'a>(v: &'a Value, k: &str) -> &'a [Value] {
    v.get(k)
        .and_then(Value::as_array)
        .map(Vec::as_slice)
        .unwrap_or_default()
}

fn strs(v: &Value, k: &str) -> Vec<String> {
    arr(v, k)
        .iter()
        .filter_map(Value::as_str)
        .map(str::to_string)
        .collect()
}

/// Rows of the cross-validation table: model, points, mean ± CI, RMS, median, p95, max (mm),
/// and the change of RMS against registration alone.
pub fn crossval_rows(r: &PoseReport) -> Vec<Vec<String>> {
    let models = arr(&r.crossval, "models");
    let reg_rms = models
        .iter()
        .find(|m| m.get("name").and_then(Value::as_str) == Some("registration"))
        .and_then(|m| num(m, &["pooled", "rms_mm"]));
    models
        .iter()
        .map(|m| {
            let p = |k: &str| num(m, &["pooled", k]);
            let change = match (reg_rms, p("rms_mm")) {
                (Some(a), Some(b))
                    if a > 0.0 && m.get("name").and_then(Value::as_str) != Some("registration") =>
                {
                    format!("{:+.1} %", 100.0 * (b - a) / a)
                }
                _ => "—".into(),
            };
            vec![
                m.get("name").and_then(Value::as_str).unwrap_or("?").to_string(),
                dash(p("n"), 0),
                format!("{} ± {}", dash(p("mean_mm"), 3), dash(p("ci95_mm"), 3)),
                dash(p("rms_mm"), 3),
                dash(p("median_mm"), 3),
                dash(p("p95_mm"), 3),
                dash(p("max_mm"), 3),
                change,
            ]
        })
        .collect()
}

const CV_HEAD: [&str; 8] = [
    "model",
    "held-out points",
    "mean ± 95 % CI (mm)",
    "RMS (mm)",
    "median (mm)",
    "p95 (mm)",
    "max (mm)",
    "RMS vs registration",
];

/// Rows of a fit's fitted parameters: name, nominal, fitted, deviation, standard error.
pub fn parameter_rows(fit: &Value) -> Vec<Vec<String>> {
    arr(fit, "parameters")
        .iter()
        .filter(|p| p.get("status").and_then(Value::as_str) != Some("held"))
        .map(|p| {
            let name = p.get("name").and_then(Value::as_str).unwrap_or("?");
            let digits = if name.ends_with("_deg") { 4 } else { 6 };
            vec![
                name.to_string(),
                dash(num(p, &["nominal"]), digits),
                dash(num(p, &["fitted"]), digits),
                dash(num(p, &["deviation"]), digits),
                dash(num(p, &["standard_error"]), digits),
                if p.get("at_bound").and_then(Value::as_bool) == Some(true) {
                    "yes"
                } else {
                    ""
                }
                .to_string(),
            ]
        })
        .collect()
}

const PARAM_HEAD: [&str; 6] = [
    "parameter",
    "nominal",
    "fitted",
    "deviation",
    "standard error",
    "at bound",
];

fn intro(r: &PoseReport) -> String {
    let s = &r.session;
    let k = num(&r.crossval, &["folds"]).unwrap_or(0.0);
    format!(
        "Robot `{}` from `{}` (chain `{}` → `{}`), poses from `{}` in the {} frame{}. \
         No separate verification recording: every model is judged by {k:.0}-fold \
         cross-validation (seed {}), each held-out point predicted by the model fitted without \
         it. `registration` fits the robot's base pose and the tool point alone, every DH \
         parameter at its URDF value: the baseline a calibration must beat.",
        r.nominal_name,
        s.robot.urdf,
        s.robot.base,
        s.robot.tip,
        s.poses.file,
        s.poses.frame,
        s.description
            .as_deref()
            .map(|d| format!(" ({d})"))
            .unwrap_or_default(),
        num(&r.crossval, &["seed"]).unwrap_or(0.0),
    )
}

fn md_table(out: &mut String, head: &[&str], rows: &[Vec<String>]) {
    let _ = writeln!(out, "| {} |", head.join(" | "));
    let _ = writeln!(out, "|{}", "---|".repeat(head.len()));
    for row in rows {
        let _ = writeln!(out, "| {} |", row.join(" | "));
    }
    let _ = writeln!(out);
}

/// What one fit says, as lines of plain text (shared by both pages).
fn fit_lines(fit: &Value) -> Vec<String> {
    let f = FitFacts::of(fit);
    let mut lines = vec![format!(
        "status {} after {} iterations ({}), objective {}, {} points; on its own points mean {} → {} mm",
        f.status.as_deref().unwrap_or("—"),
        f.iterations,
        f.message.as_deref().unwrap_or("—"),
        f.objective.as_deref().unwrap_or("—"),
        dash(f.points, 0),
        dash(f.mean_before_mm, 3),
        dash(f.mean_after_mm, 3),
    )];
    if let Some(reg) = fit.get("registration") {
        let v3 = |k: &str| {
            arr(reg, k)
                .iter()
                .map(|x| x.as_f64().map_or("?".into(), |v| format!("{v:.6}")))
                .collect::<Vec<_>>()
                .join(", ")
        };
        lines.push(format!(
            "registered in closed form: base at ({}) m, rpy ({}) deg, tool point ({}) m; registration alone leaves {} mm mean, {} mm RMS",
            v3("base_xyz_m"),
            v3("base_rpy_deg"),
            v3("tool_xyz_m"),
            dash(num(reg, &["error", "mean_mm"]), 3),
            dash(num(reg, &["error", "rms_mm"]), 3),
        ));
    }
    lines.push(format!(
        "identifiability: rank {} of {} parameters, {} held at their nominal value (not identifiable from these poses)",
        dash(f.rank, 0),
        dash(f.parameters, 0),
        f.held.len()
    ));
    let outliers = strs(fit, "outliers");
    lines.push(if outliers.is_empty() {
        format!(
            "outliers: none (threshold {} mm)",
            dash(num(fit, &["outlier_rule", "threshold_mm"]), 3)
        )
    } else {
        format!(
            "outliers: {} (residual above {} mm, 5 robust sigmas)",
            outliers.join(", "),
            dash(num(fit, &["outlier_rule", "threshold_mm"]), 3)
        )
    });
    let rejected = strs(fit, "rejected");
    if !rejected.is_empty() {
        lines.push(format!(
            "left out of this fit (--reject-outliers): {}",
            rejected.join(", ")
        ));
    }
    for w in strs(fit, "warnings") {
        lines.push(format!("warning: {w}"));
    }
    lines
}

/// report.md.
pub fn markdown(r: &PoseReport) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "<!-- schema: {} -->", crate::SCHEMA);
    let _ = writeln!(out, "# Calibration report: session `{}`\n", r.session.name);
    let _ = writeln!(out, "{}\n", intro(r));
    let _ = writeln!(out, "## Held-out error (cross-validation)\n");
    md_table(&mut out, &CV_HEAD, &crossval_rows(r));
    for (name, fit) in &r.fits {
        let _ = writeln!(out, "## Fit `{name}` on every point\n");
        for l in fit_lines(fit) {
            let _ = writeln!(out, "- {l}");
        }
        let _ = writeln!(out);
        md_table(&mut out, &PARAM_HEAD, &parameter_rows(fit));
    }
    let _ = writeln!(
        out,
        "The calibrated URDF (`{}`) is the original with the chain's joint origins replaced by the first fit's, \
         the measured point as a fixed frame, and the tracker frame as a frame of its own.\n",
        r.urdf
    );
    let _ = writeln!(out, "<!-- provenance: {} -->", r.provenance);
    out
}

/// Markdown's inline code (`x`) as HTML, the rest escaped.
fn code_spans(text: &str) -> String {
    text.split('`')
        .enumerate()
        .map(|(i, part)| {
            if i % 2 == 1 {
                format!("<code>{}</code>", esc(part))
            } else {
                esc(part)
            }
        })
        .collect()
}

/// report.html: the same facts, one self-contained page (inline CSS, no script).
pub fn page(r: &PoseReport) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "<!DOCTYPE html>\n<!-- schema: {} -->", crate::SCHEMA);
    let _ = writeln!(
        out,
        "<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<meta name=\"viewport\" \
         content=\"width=device-width, initial-scale=1\">\n<title>Calibration report: {}</title>\n\
         <style>{}</style>\n</head>\n<body>",
        esc(&r.session.name),
        crate::html::STYLE
    );
    let _ = writeln!(
        out,
        "<h1>Calibration report: session <code>{}</code></h1>",
        esc(&r.session.name)
    );
    let _ = writeln!(out, "<p>{}</p>", code_spans(&intro(r)));
    let _ = writeln!(out, "<h2>Held-out error (cross-validation)</h2>");
    crate::html::table(&mut out, "crossval", &CV_HEAD, &crossval_rows(r));
    for m in arr(&r.crossval, "models") {
        let name = m.get("name").and_then(Value::as_str).unwrap_or("?");
        let errors: Vec<f64> = arr(m, "points")
            .iter()
            .filter_map(|p| num(p, &["error_mm"]))
            .collect();
        match crate::plots::histogram_of(&errors, "held-out error (mm)") {
            Ok(svg) => {
                let _ = writeln!(
                    out,
                    "<figure>\n{svg}\n<figcaption>Held-out error of every point, <code>{}</code>: each \
                     predicted by the model fitted on the other folds.</figcaption>\n</figure>",
                    esc(name)
                );
            }
            Err(e) => {
                let _ = writeln!(
                    out,
                    "<p class=\"note\">No histogram for {}: {}</p>",
                    esc(name),
                    esc(&e.to_string())
                );
            }
        }
    }
    for (name, fit) in &r.fits {
        let _ = writeln!(
            out,
            "<h2>Fit <code>{}</code> on every point</h2>\n<ul>",
            esc(name)
        );
        for l in fit_lines(fit) {
            let _ = writeln!(out, "<li>{}</li>", esc(&l));
        }
        let _ = writeln!(out, "</ul>");
        crate::html::table(&mut out, "params", &PARAM_HEAD, &parameter_rows(fit));
    }
    let _ = writeln!(
        out,
        "<p>The calibrated URDF (<code>{}</code>) is the original with the chain's joint origins replaced by the \
         first fit's, the measured point as a fixed frame, and the tracker frame as a frame of its own.</p>",
        esc(&r.urdf)
    );
    let _ = writeln!(
        out,
        "<!-- provenance: {} -->\n</body>\n</html>",
        r.provenance.replace("--", "- -")
    );
    out
}
