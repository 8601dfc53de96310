//! dhcal-report: `report.md` and `report.html`, the pages a person reads after `make
//! calibrate`. Both hold the paper's Table 4 (verification error of every model at every verification
//! point, mean ± 95% half-width, the average and the improvement), its Table 5 (the DH
//! parameters of the nominal model, of every fit — one per table orientation and one on all —
//! and of the truth when known), and each fit's identifiability summary (rank, parameters held
//! at nominal and why, the null-space combinations, the strongest correlations). With
//! closed-loop runs in verification.json, also the paper's Table 6 (circle fitted to the
//! executed trajectory, centre offset, mean path error, improvement) and the ISO 9283 figures
//! (AP/RP per pose, AD/RD per pose pair, AT/RT), and in report.html the trajectory plots of
//! the paper's Figs. 6, 7 and 10.
//!
//! `fit.json` is read loosely (as JSON, by field name) so the report survives optional fields
//! being added to `dhcal.fit/1`; a field it does not find prints as `—`.
//!
//! The inputs are read once into a [`Report`]; [`markdown`] and [`html::page`] render it. The
//! facts both pages show (point labels, parameter cells, a fit's identifiability) are computed
//! here once, so the two pages cannot disagree. Output is a pure function of the inputs: no
//! clock, fixed float formatting, inputs in the order given.

pub mod html;
pub mod plots;
pub mod poses;

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use dhcal_core::artefact::{self, AtomicFile, Provenance};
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

/// Every input, read and checked, ready to render.
pub struct Report {
    /// The session's name.
    pub session: String,
    /// Calibration recordings: name and number of cavities visited.
    pub calibration: Vec<(String, usize)>,
    /// verification.json.
    pub verification: Verification,
    /// `nominal`, every fit in order, then `truth` when known.
    pub models: Vec<(String, Robot)>,
    /// Every fit's fit.json, read loosely.
    pub fits: Vec<(String, Value)>,
    /// The provenance of the report, as one line of JSON.
    pub provenance: String,
}

/// `x` with `digits` decimals, or `—` when absent.
pub fn dash(v: Option<f64>, digits: usize) -> String {
    v.map(|x| format!("{x:.digits$}")).unwrap_or_else(|| "—".into())
}

/// The row label of verification point `i` (0-based): its commanded target in mm when known.
pub fn point_label(i: usize, p: &verification::PointResult) -> String {
    match p.target_m {
        Some(t) => format!(
            "Point {} ({:.0}, {:.0}, {:.0})",
            i + 1,
            t[0] * 1e3,
            t[1] * 1e3,
            t[2] * 1e3
        ),
        None => p.id.clone(),
    }
}

/// One row of Table 5: link label, d (m), θ (° and the joint variable), a (m), α (°).
pub fn param_cells(i: usize, l: &dhcal_core::Link) -> [String; 5] {
    let q = match l.joint {
        JointKind::Revolute => format!(" + θ{}", i + 1),
        JointKind::Prismatic => format!(" (d + d{})", i + 1),
        JointKind::Fixed => String::new(),
    };
    [
        format!("{} {}", i + 1, l.name),
        format!("{:.4}", l.d),
        format!("{:.4}°{q}", l.theta.to_degrees()),
        format!("{:.4}", l.a),
        format!("{:.4}°", l.alpha.to_degrees()),
    ]
}

/// The name and link transform of the models' DH convention, as Table 5 states it: standard DH
/// (the paper's) or modified DH (Craig), from the nominal model (every model of a report shares
/// its convention).
pub fn convention_formula(models: &[(String, Robot)]) -> (&'static str, &'static str) {
    match models.first().map(|(_, r)| r.convention) {
        Some(dhcal_core::Convention::Mdh) => ("Modified DH (Craig)", "Rx(alpha) Tx(a) Rz(theta) Tz(d)"),
        _ => ("Standard DH", "Tz(d) Rz(theta) Tx(a) Rx(alpha)"),
    }
}

/// Whether any model has a base or tool offset worth a table.
pub fn has_extras(models: &[(String, Robot)]) -> bool {
    models
        .iter()
        .any(|(_, r)| r.base_xyz.norm() > 0.0 || r.base_rpy.norm() > 0.0 || r.tool.norm() > 0.0)
}

/// Base xyz (m), base rpy (°) and tool xyz (m) of a model.
pub fn extras_cells(r: &Robot) -> [String; 3] {
    let v = |x: &nalgebra::Vector3<f64>, s: f64| format!("{:.4}, {:.4}, {:.4}", x[0] * s, x[1] * s, x[2] * s);
    [
        v(&r.base_xyz, 1.0),
        v(&r.base_rpy, 180.0 / std::f64::consts::PI),
        v(&r.tool, 1.0),
    ]
}

/// Heading of the joint-model table.
pub const JOINT_HEAD: [&str; 4] = ["Joint", "Model", "play (°)", "compliance (°/(N m))"];

/// The joint model of every model that has one (play or compliance on some link), one row per
/// revolute link and model: the value, and for a fit the standard error its fit.json gives
/// (`±`), so a fitted play can be read against the truth's. Empty when no model has any.
pub fn joint_rows(r: &Report) -> Vec<Vec<String>> {
    let with: Vec<&(String, Robot)> = r
        .models
        .iter()
        .filter(|(_, m)| {
            m.links
                .iter()
                .any(|l| l.backlash.is_some() || l.compliance.is_some())
        })
        .collect();
    if with.is_empty() {
        return Vec::new();
    }
    let se = |model: &str, name: &str| -> Option<f64> {
        let (_, doc) = r.fits.iter().find(|(n, _)| n == model)?;
        doc.get("parameters")?
            .as_array()?
            .iter()
            .find(|p| p.get("name").and_then(Value::as_str) == Some(name))?
            .get("standard_error")?
            .as_f64()
    };
    let cell = |model: &str, name: &str, v: Option<f64>, digits: usize| match (v, se(model, name)) {
        (None, _) => "—".to_string(),
        (Some(v), Some(e)) => format!("{:.*} ± {:.*}", digits, v.to_degrees(), digits, e),
        (Some(v), None) => format!("{:.*}", digits, v.to_degrees()),
    };
    let mut rows = Vec::new();
    let n = r.models[0].1.links.len();
    for i in 0..n {
        for (model, m) in &with {
            let Some(l) = m
                .links
                .get(i)
                .filter(|l| l.joint == dhcal_core::JointKind::Revolute)
            else {
                continue;
            };
            rows.push(vec![
                l.name.clone(),
                model.clone(),
                cell(model, &format!("{}.backlash_deg", l.name), l.backlash, 4),
                cell(
                    model,
                    &format!("{}.compliance_deg_per_nm", l.name),
                    l.compliance,
                    5,
                ),
            ]);
        }
    }
    rows
}

/// The words above the joint-model table.
pub const JOINT_TEXT: &str = "Gear play and gravity compliance per joint (dhcal's joint model: the link \
     lags its encoder by half the play against the direction of its last motion, and deflects by the \
     compliance times the static gravity torque of the masses outboard). A fitted value carries its \
     1-sigma standard error; `—` where a model has none.";

/// What a fit's fit.json says, by field name; absent fields are `None` or empty.
pub struct FitFacts {
    pub status: Option<String>,
    pub iterations: usize,
    pub message: Option<String>,
    pub objective: Option<String>,
    pub points: Option<f64>,
    pub mean_before_mm: Option<f64>,
    pub mean_after_mm: Option<f64>,
    pub max_before_mm: Option<f64>,
    pub max_after_mm: Option<f64>,
    pub rank: Option<f64>,
    pub parameters: Option<f64>,
    pub o1: Option<f64>,
    /// Parameters held at nominal, with the reason.
    pub held: Vec<(String, String)>,
    /// Null-space combinations, each as (coefficient, parameter) in the file's order.
    pub null_space: Vec<Vec<(f64, String)>>,
    /// Up to five correlations above 0.99 in magnitude: (a, b, r).
    pub strong: Vec<(String, String, f64)>,
    /// Parameters that ended at their bound.
    pub at_bound: Vec<String>,
    /// Per calibration point residual after the fit, mm.
    pub residuals_after_mm: Vec<f64>,
    /// The points fit.json names as outliers, each with its residual after the fit.
    pub outliers: Vec<String>,
}

/// The number at `path` in a loosely read document.
pub(crate) fn num(v: &Value, path: &[&str]) -> Option<f64> {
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

impl FitFacts {
    /// Read the facts from a fit.json document.
    pub fn of(fit: &Value) -> FitFacts {
        let id = fit.get("identifiability").cloned().unwrap_or(Value::Null);
        let arr = |v: &Value, k: &str| v.get(k).and_then(Value::as_array).cloned();
        let held = arr(&id, "held")
            .unwrap_or_default()
            .iter()
            .map(|h| {
                (
                    text(h, &["name"]).unwrap_or("?").to_string(),
                    text(h, &["reason"]).unwrap_or("").to_string(),
                )
            })
            .collect();
        let null_space = arr(&id, "null_space")
            .unwrap_or_default()
            .iter()
            .filter_map(|d| d.as_object())
            .map(|obj| {
                obj.iter()
                    .filter_map(|(k, v)| v.as_f64().map(|c| (c, k.clone())))
                    .collect()
            })
            .collect();
        let strong = arr(&id, "correlations")
            .unwrap_or_default()
            .iter()
            .filter(|c| c.get("r").and_then(Value::as_f64).is_some_and(|r| r.abs() > 0.99))
            .take(5)
            .map(|c| {
                (
                    text(c, &["a"]).unwrap_or("?").to_string(),
                    text(c, &["b"]).unwrap_or("?").to_string(),
                    num(c, &["r"]).unwrap_or(0.0),
                )
            })
            .collect();
        let at_bound = arr(fit, "parameters")
            .unwrap_or_default()
            .iter()
            .filter(|p| p.get("at_bound").and_then(Value::as_bool) == Some(true))
            .filter_map(|p| text(p, &["name"]).map(str::to_string))
            .collect();
        let residuals_after_mm = arr(fit, "residuals")
            .unwrap_or_default()
            .iter()
            .filter_map(|r| num(r, &["residual_after_mm"]))
            .filter(|x| x.is_finite())
            .collect();
        let residual_of = |id: &str| {
            arr(fit, "residuals")
                .unwrap_or_default()
                .iter()
                .find(|r| text(r, &["id"]) == Some(id))
                .and_then(|r| num(r, &["residual_after_mm"]))
        };
        let outliers = arr(fit, "outliers")
            .unwrap_or_default()
            .iter()
            .filter_map(Value::as_str)
            .map(|id| match residual_of(id) {
                Some(r) => format!("{id} ({r:.3} mm)"),
                None => id.to_string(),
            })
            .collect();
        FitFacts {
            outliers,
            status: text(fit, &["status"]).map(str::to_string),
            iterations: fit
                .get("iterations")
                .and_then(Value::as_array)
                .map(|a| a.len())
                .unwrap_or(0),
            message: text(fit, &["message"]).map(str::to_string),
            objective: text(fit, &["objective"]).map(str::to_string),
            points: num(fit, &["points"]),
            mean_before_mm: num(fit, &["error_before", "mean_mm"]),
            mean_after_mm: num(fit, &["error_after", "mean_mm"]),
            max_before_mm: num(fit, &["error_before", "max_mm"]),
            max_after_mm: num(fit, &["error_after", "max_mm"]),
            rank: num(&id, &["rank"]),
            parameters: num(&id, &["parameters"]),
            o1: num(&id, &["observability_o1"]),
            held,
            null_space,
            strong,
            at_bound,
            residuals_after_mm,
        }
    }
}

/// A null-space combination as text: `+1.0000 j3.d_m -0.0169 tool.d_m`.
pub fn combination(c: &[(f64, String)]) -> String {
    c.iter()
        .map(|(x, k)| format!("{x:+.4} {k}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// O1 in scientific notation, or `—`.
pub fn o1_text(o1: Option<f64>) -> String {
    o1.map(|v| format!("{v:.3e}")).unwrap_or_else(|| "—".into())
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
        let mut row = format!("| {} |", point_label(i, p));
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
    let (name, formula) = convention_formula(models);
    let _ = writeln!(
        out,
        "{name} `{formula}`; a revolute joint adds its angle to theta.\n"
    );
    let _ = writeln!(
        out,
        "| i | Model | d (m) | θ | a (m) | α |\n|---|---|---:|---:|---:|---:|"
    );
    let n = models.first().map(|(_, r)| r.links.len()).unwrap_or(0);
    for i in 0..n {
        for (name, r) in models {
            let Some(l) = r.links.get(i) else { continue };
            let [link, d, theta, a, alpha] = param_cells(i, l);
            let _ = writeln!(out, "| {link} | {name} | {d} | {theta} | {a} | {alpha} |");
        }
    }
    if has_extras(models) {
        let _ = writeln!(
            out,
            "\n| Model | base xyz (m) | base rpy (°) | tool xyz (m) |\n|---|---|---|---|"
        );
        for (name, r) in models {
            let [b, rpy, t] = extras_cells(r);
            let _ = writeln!(out, "| {name} | {b} | {rpy} | {t} |");
        }
    }
    let _ = writeln!(out);
}

fn fit_summary(out: &mut String, name: &str, f: &FitFacts) {
    let _ = writeln!(out, "### Fit `{name}`\n");
    let _ = writeln!(
        out,
        "- status: **{}** after {} iterations ({}), objective {}, {} points",
        f.status.as_deref().unwrap_or("—"),
        f.iterations,
        f.message.as_deref().unwrap_or("—"),
        f.objective.as_deref().unwrap_or("—"),
        dash(f.points, 0),
    );
    let _ = writeln!(
        out,
        "- error on its own calibration points: mean {} → {} mm, max {} → {} mm",
        dash(f.mean_before_mm, 3),
        dash(f.mean_after_mm, 3),
        dash(f.max_before_mm, 3),
        dash(f.max_after_mm, 3),
    );
    let _ = writeln!(
        out,
        "- identifiability: rank {} of {} parameters, observability index O1 {}",
        dash(f.rank, 0),
        dash(f.parameters, 0),
        o1_text(f.o1),
    );
    for (h, reason) in &f.held {
        let _ = writeln!(out, "  - held at nominal: `{h}` — {reason}");
    }
    for c in &f.null_space {
        let _ = writeln!(out, "  - invisible combination: {}", combination(c));
    }
    if !f.strong.is_empty() {
        let strong: Vec<String> = f
            .strong
            .iter()
            .map(|(a, b, r)| format!("`{a}`~`{b}` ({r:+.4})"))
            .collect();
        let _ = writeln!(out, "  - correlations above 0.99: {}", strong.join(", "));
    }
    if !f.at_bound.is_empty() {
        let _ = writeln!(out, "  - at their bound: {}", f.at_bound.join(", "));
    }
    if !f.outliers.is_empty() {
        let _ = writeln!(
            out,
            "  - outliers (above 5 robust sigmas): {}",
            f.outliers.join(", ")
        );
    }
    let _ = writeln!(out);
}

/// Read and check every input, and compute the provenance.
pub fn load(inp: &Inputs) -> Result<Report> {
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
    if v.models.is_empty() {
        return Err(Error::input(
            inp.verification,
            "field models",
            "at least one model (the nominal one first)",
        ));
    }
    let calibration = session
        .recordings
        .iter()
        .filter(|r| r.use_ == dhcal_core::session::Use::Calibration)
        .map(|r| (r.name.clone(), r.visits.len()))
        .collect();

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
    let provenance = serde_json::to_string(&prov).map_err(|e| Error::Failed(e.to_string()))?;
    Ok(Report {
        session: session.name,
        calibration,
        verification: v,
        models,
        fits,
        provenance,
    })
}

/// report.md.
pub fn markdown(r: &Report) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "<!-- schema: {SCHEMA} -->");
    let _ = writeln!(out, "# Calibration report: session `{}`\n", r.session);
    let calib: Vec<String> = r
        .calibration
        .iter()
        .map(|(n, c)| format!("`{n}` ({c} cavities)"))
        .collect();
    let _ =
        writeln!(
        out,
        "Nominal model `{}`; calibration recordings {}; fits {}. Held-out verification points judge every \
         model; no model is judged on the points it was fitted to.\n",
        r.models[0].1.name,
        calib.join(", "),
        r.fits.iter().map(|(n, _)| format!("`{n}`")).collect::<Vec<_>>().join(", ")
    );
    table4(&mut out, &r.verification);
    if let Some(runs) = r.verification.closed_loop.as_deref().filter(|c| !c.is_empty()) {
        closed_loop_md(&mut out, runs);
    }
    table5(&mut out, &r.models);
    let joints = joint_rows(r);
    if !joints.is_empty() {
        let _ = writeln!(out, "## Joint play and compliance\n\n{JOINT_TEXT}\n");
        let _ = writeln!(out, "| {} |\n|---|---|---:|---:|", JOINT_HEAD.join(" | "));
        for row in &joints {
            let _ = writeln!(out, "| {} |", row.join(" | "));
        }
        let _ = writeln!(out);
    }
    let _ = writeln!(out, "## Identifiability\n");
    for (name, doc) in &r.fits {
        fit_summary(&mut out, name, &FitFacts::of(doc));
    }
    let _ = writeln!(out, "<!-- provenance: {} -->", r.provenance);
    out
}

/// Write `report.md` to `output` and, when asked, `report.html` to `html`: both or neither.
/// Both pages are rendered in memory and written whole to temporary files beside their targets
/// (a missing folder or a full disk on either stops the run there, and the temporary files are
/// removed); only then is each renamed into place, so a failure leaves any earlier report.md
/// and report.html as they were. (What can still fail after the first rename is the second
/// file's sync or rename, with its bytes already written beside it.) `-` (stdout) is written
/// after the files are staged and before they are renamed.
pub fn run(inp: &Inputs, output: &Path, html: Option<&Path>) -> Result<()> {
    let mut all: Vec<&Path> = vec![inp.session, inp.nominal, inp.verification];
    for f in inp.fits {
        all.push(&f.fit);
        all.push(&f.calibrated);
    }
    all.extend(inp.truth);
    artefact::check_output_not_input(output, &all)?;
    if let Some(h) = html {
        artefact::check_output_not_input(h, &all)?;
        if h == output || (h.as_os_str() == "-" && output.as_os_str() == "-") {
            return Err(Error::usage("--html and --output name the same file"));
        }
    }
    let report = load(inp)?;
    let md = markdown(&report);
    let page = html.map(|h| (h, html::page(&report)));
    write_pages(output, &md, page.as_ref().map(|(h, p)| (*h, p.as_str())))
}

/// Write report.md (and report.html): both staged beside their targets, renamed only once
/// both are written, so the two are written both or neither.
fn write_pages(output: &Path, md: &str, page: Option<(&Path, &str)>) -> Result<()> {
    let outputs = std::iter::once((output, md)).chain(page);
    let mut staged = Vec::new();
    let mut stdout = None;
    for (path, text) in outputs {
        if path.as_os_str() == "-" {
            stdout = Some(text);
            continue;
        }
        let mut f = AtomicFile::create(path)?;
        f.write_all(text.as_bytes())
            .and_then(|()| f.flush())
            .map_err(|e| f.error(e))?;
        staged.push(f);
    }
    if let Some(text) = stdout {
        artefact::write_atomic(Path::new("-"), text.as_bytes())?;
    }
    staged.into_iter().try_for_each(AtomicFile::commit)
}

/// The report of a static-pose session (see [`poses`]).
pub fn run_poses(inp: &poses::PoseInputs, output: &Path, html: Option<&Path>) -> Result<()> {
    let mut all: Vec<&Path> = vec![inp.session, inp.nominal, inp.crossval, inp.urdf];
    for f in inp.fits {
        all.push(&f.fit);
    }
    artefact::check_output_not_input(output, &all)?;
    if let Some(h) = html {
        artefact::check_output_not_input(h, &all)?;
        if h == output {
            return Err(Error::usage("--html and --output name the same file"));
        }
    }
    let report = poses::load(inp)?;
    let md = poses::markdown(&report);
    let page = html.map(|h| (h, poses::page(&report)));
    write_pages(output, &md, page.as_ref().map(|(h, p)| (*h, p.as_str())))
}

/// The closed-loop part of the report, computed once for both pages from
/// `verification.json`'s `closed_loop` runs: the paper's Table 6 per trajectory and the ISO 9283
/// figures (run summary, AP/RP per pose, AD/RD per pose pair). Lengths in mm.
pub mod closed {
    use dhcal_core::verification::RunResult;

    use crate::dash;

    /// A run's name in tables: its commanding model, or the run's name when two runs share one.
    pub fn label(runs: &[RunResult], r: &RunResult) -> String {
        if runs.iter().filter(|o| o.model == r.model).count() > 1 {
            r.run.clone()
        } else {
            r.model.clone()
        }
    }

    /// `p` in mm to 0.01 mm, without a `-0.00`.
    fn xyz_mm(p: &[f64; 3]) -> String {
        let c = |x: f64| (x * 1e5).round() / 100.0 + 0.0;
        format!("({:.2}, {:.2}, {:.2})", c(p[0]), c(p[1]), c(p[2]))
    }

    /// Table 6 of trajectory `id`: rows of model, centre (mm), centre offset (mm), mean path
    /// error ± 95 % (mm), improvement (%); the first row is the ideal (commanded) circle.
    pub fn table6(runs: &[RunResult], id: &str) -> Vec<[String; 6]> {
        let mut rows = Vec::new();
        for r in runs {
            let Some(c) = r
                .paths
                .iter()
                .find(|p| p.id == id)
                .and_then(|p| p.circle.as_ref())
            else {
                continue;
            };
            if rows.is_empty() {
                rows.push([
                    "Ideal".to_string(),
                    xyz_mm(&c.commanded_centre_m),
                    format!("{:.2}", c.commanded_radius_mm),
                    String::new(),
                    String::new(),
                    String::new(),
                ]);
            }
            rows.push([
                label(runs, r),
                xyz_mm(&c.centre_m),
                format!("{:.2}", c.radius_mm),
                format!("{:.2}", c.centre_offset_mm),
                format!("{:.2} ± {:.3}", c.mean_path_error_mm, c.ci95_mm),
                c.improvement_percent
                    .map(|v| format!("{v:.1} %"))
                    .unwrap_or_else(|| "—".into()),
            ]);
        }
        rows
    }

    /// Ids of the trajectories, in the first run's order.
    pub fn trajectories(runs: &[RunResult]) -> Vec<String> {
        runs.first()
            .map(|r| r.paths.iter().map(|p| p.id.clone()).collect())
            .unwrap_or_default()
    }

    /// Header of [`summary`].
    pub const SUMMARY_HEAD: [&str; 8] = [
        "Model",
        "Run",
        "mean AP (mm)",
        "max RP (mm)",
        "max abs AD (mm)",
        "AT (mm)",
        "RT (mm)",
        "AP improvement",
    ];

    /// One row per run: its ISO 9283 summary.
    pub fn summary(runs: &[RunResult]) -> Vec<[String; 8]> {
        runs.iter()
            .map(|r| {
                let s = &r.summary;
                [
                    label(runs, r),
                    r.run.clone(),
                    dash(s.mean_ap_mm, 2),
                    dash(s.max_rp_mm, 3),
                    dash(s.max_abs_ad_mm, 2),
                    dash(s.max_at_mm, 2),
                    dash(s.max_rt_mm, 3),
                    s.ap_improvement_percent
                        .map(|v| format!("{v:.1} %"))
                        .unwrap_or_else(|| "—".into()),
                ]
            })
            .collect()
    }

    /// Per pose (rows, labelled with the commanded position in mm) and run (columns):
    /// `AP / RP` in mm.
    pub fn poses(runs: &[RunResult]) -> Vec<Vec<String>> {
        let Some(first) = runs.first() else {
            return Vec::new();
        };
        first
            .poses
            .iter()
            .map(|p| {
                let mut row = vec![format!("{} {}", p.id, xyz_mm(&p.commanded_m))];
                for r in runs {
                    row.push(match r.poses.iter().find(|q| q.id == p.id) {
                        Some(q) => format!("{:.2} / {:.3}", q.ap_mm, q.rp_mm),
                        None => "—".into(),
                    });
                }
                row
            })
            .collect()
    }

    /// Per consecutive pose pair (rows) and run (columns): `AD / RD` in mm, the commanded
    /// distance in the row label.
    pub fn distances(runs: &[RunResult]) -> Vec<Vec<String>> {
        let Some(first) = runs.first() else {
            return Vec::new();
        };
        first
            .distances
            .iter()
            .map(|d| {
                let mut row = vec![format!("{} → {} ({:.1} mm)", d.from, d.to, d.commanded_mm)];
                for r in runs {
                    row.push(
                        match r.distances.iter().find(|e| e.from == d.from && e.to == d.to) {
                            Some(e) => format!("{:+.2} / {:.3}", e.ad_mm, e.rd_mm),
                            None => "—".into(),
                        },
                    );
                }
                row
            })
            .collect()
    }

    /// The closed-loop intro sentence shared by both pages (plain text).
    pub fn intro(runs: &[RunResult]) -> String {
        let cycles = runs
            .first()
            .and_then(|r| r.poses.first())
            .map(|p| p.cycles)
            .unwrap_or(0);
        format!(
            "The same targets were commanded through dhcal-compensate with each model and executed on the \
             arm ({} runs): the ISO 9283 pose test ({} cycles through the poses, every visit from the same \
             direction) and the trajectories. Positions are the end-effector marker in the robot base frame; \
             AP and RP are ISO 9283's pose accuracy and repeatability, AD and RD its distance accuracy and \
             repeatability between consecutive poses, AT and RT its path accuracy and repeatability. \
             Improvements are against the run commanded with the nominal model.",
            runs.len(),
            cycles
        )
    }
}

fn closed_loop_md(out: &mut String, runs: &[verification::RunResult]) {
    let _ = writeln!(out, "## Closed loop: ISO 9283 and the paper's Table 6\n");
    let _ = writeln!(out, "{}\n", closed::intro(runs));
    for id in closed::trajectories(runs) {
        let rows = closed::table6(runs, &id);
        if rows.is_empty() {
            continue;
        }
        let _ = writeln!(
            out,
            "### Trajectory `{id}` (the paper's Table 6)\n\nCircle fitted to every executed frame; error = mean \
             distance of the executed frames to the ideal circle ± 95 % half-width; mm.\n"
        );
        let _ = writeln!(
            out,
            "| Model | Centre position | Radius | Offset of centre | Error | Improvement |\n|---|---|---:|---:|---:|---:|"
        );
        for row in rows {
            let _ = writeln!(out, "| {} |", row.join(" | "));
        }
        let _ = writeln!(
            out,
            "\nThe trajectory in the yz, xy and xz planes, ideal versus actual, before (nominal commands) and \
             after (calibrated commands), and the path error along it (the paper's Figs. 6, 7 and 10) are \
             plotted in report.html.\n"
        );
    }
    let _ = writeln!(out, "### ISO 9283 figures\n");
    let _ = writeln!(out, "| {} |", closed::SUMMARY_HEAD.join(" | "));
    let _ = writeln!(out, "|---|---|---:|---:|---:|---:|---:|---:|");
    for row in closed::summary(runs) {
        let _ = writeln!(out, "| {} |", row.join(" | "));
    }
    let labels: Vec<String> = runs.iter().map(|r| closed::label(runs, r)).collect();
    let head = |first: &str| {
        format!(
            "| {first} | {} |\n|---|{}",
            labels.join(" | "),
            "---:|".repeat(labels.len())
        )
    };
    let _ = writeln!(out, "\nPose accuracy / repeatability per pose, AP / RP (mm):\n");
    let _ = writeln!(out, "{}", head("Pose (commanded, mm)"));
    for row in closed::poses(runs) {
        let _ = writeln!(out, "| {} |", row.join(" | "));
    }
    let _ = writeln!(out, "\nDistance accuracy / repeatability, AD / RD (mm):\n");
    let _ = writeln!(out, "{}", head("Poses (commanded distance)"));
    for row in closed::distances(runs) {
        let _ = writeln!(out, "| {} |", row.join(" | "));
    }
    let _ = writeln!(out);
}
