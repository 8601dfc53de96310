//! dhcal-report, first version: `report.md`, the page a person reads after `make calibrate`.
//! It holds the paper's Table 4 (verification error of every model at every verification
//! point, mean ± 95% half-width, the average and the improvement), its Table 5 (the DH
//! parameters of the nominal model, of every fit — one per table orientation and one on all —
//! and of the truth when known), and each fit's identifiability summary (rank, parameters held
//! at nominal and why, the null-space combinations, the strongest correlations).
//!
//! `fit.json` is read loosely (as JSON, by field name) so the report survives optional fields
//! being added to `dhcal.fit/1`; a field it does not find prints as `—`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use dhcal_core::artefact::{self, Provenance};
use dhcal_core::session::Session;
use dhcal_core::verification::{self, Verification};
use dhcal_core::{Error, JointKind, Result, Robot};
use serde_json::Value;

/// Schema tag written in the report's first line.
pub const SCHEMA: &str = "dhcal.report/1";

/// One fit's files.
pub struct FitInput {
    pub name: String,
    pub fit: PathBuf,
    pub calibrated: PathBuf,
}

/// A fit folder `.../fit-NAME/` holding `fit.json` and `calibrated.robot.json`.
pub fn fit_dir(dir: &Path) -> FitInput {
    let base = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    FitInput {
        name: base.strip_prefix("fit-").unwrap_or(&base).to_string(),
        fit: dir.join("fit.json"),
        calibrated: dir.join("calibrated.robot.json"),
    }
}

/// All the report's inputs.
pub struct Inputs<'a> {
    pub session: &'a Path,
    pub nominal: &'a Path,
    pub verification: &'a Path,
    pub fits: &'a [FitInput],
    pub truth: Option<&'a Path>,
}

fn dash(v: Option<f64>, digits: usize) -> String {
    v.map(|x| format!("{x:.digits$}")).unwrap_or_else(|| "—".into())
}

fn table4(out: &mut String, v: &Verification) {
    let _ = writeln!(out, "## Verification error (the paper's Table 4)\n");
    let _ = writeln!(
        out,
        "Error of each model at each verification point, mm: mean ± 95% confidence half-width over \
         the Vicon frames of the dwell. `nominal` is the initial error; `truth` (simulation only) is \
         the noise floor.\n"
    );
    let mut head = "| Verification point |".to_string();
    let mut rule = "|---|".to_string();
    for m in &v.models {
        let _ = write!(head, " {} |", m.name);
        rule.push_str("---:|");
    }
    let _ = writeln!(out, "{head}\n{rule}");
    for (i, p) in v.points.iter().enumerate() {
        let label = match p.target_m {
            Some(t) => format!(
                "Point {} ({:.0}, {:.0}, {:.0})",
                i + 1,
                t[0] * 1e3,
                t[1] * 1e3,
                t[2] * 1e3
            ),
            None => p.id.clone(),
        };
        let mut row = format!("| {label} |");
        for e in &p.errors {
            let _ = write!(row, " {:.3} ± {} |", e.mean_mm, dash(e.ci95_mm, 3));
        }
        let _ = writeln!(out, "{row}");
    }
    let mut avg = "| **Average error** |".to_string();
    let mut imp = "| **Improvement** |".to_string();
    for s in &v.summary {
        let _ = write!(avg, " **{:.3}** |", s.average_mm);
        if s.model == v.models[0].name {
            imp.push_str(" — |");
        } else {
            let _ = write!(imp, " {:.3} % |", s.improvement_percent);
        }
    }
    let _ = writeln!(out, "{avg}\n{imp}\n");
}

fn table5(out: &mut String, models: &[(String, Robot)]) {
    let _ = writeln!(out, "## DH parameters (the paper's Table 5)\n");
    let _ = writeln!(
        out,
        "Standard DH `Tz(d) Rz(theta) Tx(a) Rx(alpha)`; a revolute joint adds its angle to theta.\n"
    );
    let _ = writeln!(
        out,
        "| i | Model | d (m) | θ | a (m) | α |\n|---|---|---:|---:|---:|---:|"
    );
    let n = models.first().map(|(_, r)| r.links.len()).unwrap_or(0);
    for i in 0..n {
        for (name, r) in models {
            let Some(l) = r.links.get(i) else { continue };
            let q = match l.joint {
                JointKind::Revolute => format!(" + θ{}", i + 1),
                JointKind::Prismatic => format!(" (d + d{})", i + 1),
                JointKind::Fixed => String::new(),
            };
            let _ = writeln!(
                out,
                "| {} {} | {name} | {:.4} | {:.4}°{q} | {:.4} | {:.4}° |",
                i + 1,
                l.name,
                l.d,
                l.theta.to_degrees(),
                l.a,
                l.alpha.to_degrees()
            );
        }
    }
    let extras = models
        .iter()
        .any(|(_, r)| r.base_xyz.norm() > 0.0 || r.base_rpy.norm() > 0.0 || r.tool.norm() > 0.0);
    if extras {
        let _ = writeln!(
            out,
            "\n| Model | base xyz (m) | base rpy (°) | tool xyz (m) |\n|---|---|---|---|"
        );
        for (name, r) in models {
            let v = |x: &nalgebra::Vector3<f64>, s: f64| {
                format!("{:.4}, {:.4}, {:.4}", x[0] * s, x[1] * s, x[2] * s)
            };
            let _ = writeln!(
                out,
                "| {name} | {} | {} | {} |",
                v(&r.base_xyz, 1.0),
                v(&r.base_rpy, 180.0 / std::f64::consts::PI),
                v(&r.tool, 1.0)
            );
        }
    }
    let _ = writeln!(out);
}

fn num(v: &Value, path: &[&str]) -> Option<f64> {
    let mut x = v;
    for p in path {
        x = x.get(p)?;
    }
    x.as_f64()
}

fn text<'a>(v: &'a Value, path: &[&str]) -> Option<&'a str> {
    let mut x = v;
    for p in path {
        x = x.get(p)?;
    }
    x.as_str()
}

fn fit_summary(out: &mut String, name: &str, fit: &Value) {
    let _ = writeln!(out, "### Fit `{name}`\n");
    let _ = writeln!(
        out,
        "- status: **{}** after {} iterations ({}), objective {}, {} points",
        text(fit, &["status"]).unwrap_or("—"),
        fit.get("iterations")
            .and_then(Value::as_array)
            .map(|a| a.len())
            .unwrap_or(0),
        text(fit, &["message"]).unwrap_or("—"),
        text(fit, &["objective"]).unwrap_or("—"),
        dash(num(fit, &["points"]), 0),
    );
    let _ = writeln!(
        out,
        "- error on its own calibration points: mean {} → {} mm, max {} → {} mm",
        dash(num(fit, &["error_before", "mean_mm"]), 3),
        dash(num(fit, &["error_after", "mean_mm"]), 3),
        dash(num(fit, &["error_before", "max_mm"]), 3),
        dash(num(fit, &["error_after", "max_mm"]), 3),
    );
    let id = fit.get("identifiability").cloned().unwrap_or(Value::Null);
    let _ = writeln!(
        out,
        "- identifiability: rank {} of {} parameters, observability index O1 {}",
        dash(num(&id, &["rank"]), 0),
        dash(num(&id, &["parameters"]), 0),
        num(&id, &["observability_o1"])
            .map(|v| format!("{v:.3e}"))
            .unwrap_or_else(|| "—".into()),
    );
    if let Some(held) = id.get("held").and_then(Value::as_array) {
        for h in held {
            let _ = writeln!(
                out,
                "  - held at nominal: `{}` — {}",
                text(h, &["name"]).unwrap_or("?"),
                text(h, &["reason"]).unwrap_or("")
            );
        }
    }
    if let Some(ns) = id.get("null_space").and_then(Value::as_array) {
        for d in ns {
            if let Some(obj) = d.as_object() {
                let combo: Vec<String> = obj
                    .iter()
                    .filter_map(|(k, v)| v.as_f64().map(|c| format!("{c:+.4} {k}")))
                    .collect();
                let _ = writeln!(out, "  - invisible combination: {}", combo.join(" "));
            }
        }
    }
    if let Some(cs) = id.get("correlations").and_then(Value::as_array) {
        let strong: Vec<String> = cs
            .iter()
            .filter(|c| c.get("r").and_then(Value::as_f64).is_some_and(|r| r.abs() > 0.99))
            .take(5)
            .map(|c| {
                format!(
                    "`{}`~`{}` ({:+.4})",
                    text(c, &["a"]).unwrap_or("?"),
                    text(c, &["b"]).unwrap_or("?"),
                    num(c, &["r"]).unwrap_or(0.0)
                )
            })
            .collect();
        if !strong.is_empty() {
            let _ = writeln!(out, "  - correlations above 0.99: {}", strong.join(", "));
        }
    }
    if let Some(ps) = fit.get("parameters").and_then(Value::as_array) {
        let at_bound: Vec<&str> = ps
            .iter()
            .filter(|p| p.get("at_bound").and_then(Value::as_bool) == Some(true))
            .filter_map(|p| text(p, &["name"]))
            .collect();
        if !at_bound.is_empty() {
            let _ = writeln!(out, "  - at their bound: {}", at_bound.join(", "));
        }
    }
    let _ = writeln!(out);
}

/// Write `report.md`.
pub fn run(inp: &Inputs, output: &Path) -> Result<()> {
    let mut all: Vec<&Path> = vec![inp.session, inp.nominal, inp.verification];
    for f in inp.fits {
        all.push(&f.fit);
        all.push(&f.calibrated);
    }
    all.extend(inp.truth);
    artefact::check_output_not_input(output, &all)?;
    let session = Session::read(inp.session)?;
    let v: Verification = artefact::read_json(inp.verification, verification::SCHEMA)?;
    let mut models = vec![("nominal".to_string(), artefact::read_robot(inp.nominal)?)];
    let mut fits = Vec::new();
    for f in inp.fits {
        models.push((f.name.clone(), artefact::read_robot(&f.calibrated)?));
        let bytes = artefact::read_input(&f.fit)?;
        let doc: Value = serde_json::from_slice(&bytes).map_err(|e| {
            Error::input(
                &f.fit,
                format!("line {}", e.line()),
                format!("not valid JSON: {e}"),
            )
        })?;
        match doc.get("schema").and_then(Value::as_str) {
            Some("dhcal.fit/1") => {}
            Some(s) => {
                return Err(artefact::schema_mismatch(
                    &f.fit.display().to_string(),
                    s,
                    "dhcal.fit/1",
                ))
            }
            None => {
                return Err(Error::input(
                    &f.fit,
                    "field schema",
                    "missing; expected \"dhcal.fit/1\"",
                ))
            }
        }
        fits.push((f.name.clone(), doc));
    }
    if let Some(t) = inp.truth {
        models.push(("truth".to_string(), artefact::read_robot(t)?));
    }

    let mut out = String::new();
    let _ = writeln!(out, "<!-- schema: {SCHEMA} -->");
    let _ = writeln!(out, "# Calibration report: session `{}`\n", session.name);
    let calib: Vec<String> = session
        .recordings
        .iter()
        .filter(|r| r.use_ == dhcal_core::session::Use::Calibration)
        .map(|r| format!("`{}` ({} cavities)", r.name, r.visits.len()))
        .collect();
    let _ =
        writeln!(
        out,
        "Nominal model `{}`; calibration recordings {}; fits {}. Held-out verification points judge every \
         model; no model is judged on the points it was fitted to.\n",
        models[0].1.name,
        calib.join(", "),
        fits.iter().map(|(n, _)| format!("`{n}`")).collect::<Vec<_>>().join(", ")
    );
    table4(&mut out, &v);
    table5(&mut out, &models);
    let _ = writeln!(out, "## Identifiability\n");
    for (name, doc) in &fits {
        fit_summary(&mut out, name, doc);
    }
    let mut prov = Provenance::new("dhcal-report");
    prov.input_file("session", inp.session)?;
    prov.input_file("nominal", inp.nominal)?;
    prov.input_file("verification", inp.verification)?;
    for f in inp.fits {
        prov.input_file(&format!("fit:{}", f.name), &f.fit)?;
        prov.input_file(&format!("calibrated:{}", f.name), &f.calibrated)?;
    }
    if let Some(t) = inp.truth {
        prov.input_file("truth", t)?;
    }
    prov.parameters = serde_json::json!({});
    let prov_json = serde_json::to_string(&prov).map_err(|e| Error::Failed(e.to_string()))?;
    let _ = writeln!(out, "<!-- provenance: {prov_json} -->");
    artefact::write_atomic(output, out.as_bytes())
}
