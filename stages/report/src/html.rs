//! `report.html`: the same report as `report.md` as one self-contained page — inline CSS,
//! inline SVG plots (see [`crate::plots`]), no script, no network, opens from disk. It holds
//! Table 4 (verification error per point with its 95% confidence half-width, the average and the
//! improvement), the error-bar plot of every model at every point, Table 5 (DH parameters of
//! every model), and per fit the identifiability summary in plain words with a histogram of its
//! residuals after the fit; with closed-loop runs, Table 6, the ISO 9283 figures and the
//! trajectory plots (path error, and the yz, xy, xz planes before and after: the paper's Figs. 6,
//! 7 and 10). Every value taken from an input is HTML-escaped; the provenance is
//! an HTML comment at the end, as in report.md.

use std::fmt::Write as _;

use dhcal_core::verification::RunResult;

use crate::{
    closed, combination, convention_formula, dash, extras_cells, has_extras, o1_text, param_cells, plots,
    point_label, FitFacts, Report, SCHEMA,
};

/// `s` with `&`, `<`, `>`, `"` and `'` replaced by entities: safe as text and in attributes.
pub fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            _ => out.push(c),
        }
    }
    out
}

/// Text safe inside an HTML comment: no `--` (which would end or break it).
fn comment_safe(s: &str) -> String {
    // In the provenance JSON `-` only occurs inside strings, where `\u002d` is the same text.
    s.replace("--", "-\\u002d")
}

pub const STYLE: &str = "\
body{font-family:system-ui,-apple-system,'Segoe UI',Roboto,Helvetica,Arial,sans-serif;\
max-width:72rem;margin:2rem auto;padding:0 1rem;color:#1b1f24;line-height:1.45}\
h1{font-size:1.6rem}h2{font-size:1.3rem;margin-top:2.2rem;border-bottom:1px solid #d0d7de}\
h3{font-size:1.1rem;margin-top:1.6rem}\
table{border-collapse:collapse;margin:0.8rem 0;font-size:0.92rem}\
th,td{border:1px solid #d0d7de;padding:0.25rem 0.6rem}th{background:#f6f8fa}\
td.num{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}\
tr.sum td{font-weight:600;background:#f6f8fa}tr.group td{border-top:2px solid #8c959f}\
code{background:#f6f8fa;padding:0 0.2rem;border-radius:3px}\
figure{margin:1rem 0}figure svg{max-width:100%;height:auto}figcaption{font-size:0.88rem;color:#57606a}\
p.note{color:#57606a;font-size:0.9rem}\
div.planes{display:flex;flex-wrap:wrap;gap:0.5rem}div.planes svg{width:23rem;max-width:100%;height:auto}\
";

fn table4(out: &mut String, r: &Report) {
    let v = &r.verification;
    let _ = writeln!(out, "<h2>Verification error (the paper&#39;s Table 4)</h2>");
    let _ = writeln!(
        out,
        "<p>Error of each model at each verification point, mm: mean ± 95% confidence \
         half-width over the Vicon frames of the dwell. <code>nominal</code> is the initial \
         error; <code>truth</code> (simulation only) is the noise floor.</p>"
    );
    let _ = writeln!(
        out,
        "<table class=\"t4\">\n<thead><tr><th>Verification point</th>"
    );
    for m in &v.models {
        let _ = write!(out, "<th>{}</th>", esc(&m.name));
    }
    let _ = writeln!(out, "</tr></thead>\n<tbody>");
    for (i, p) in v.points.iter().enumerate() {
        let _ = write!(out, "<tr><td>{}</td>", esc(&point_label(i, p)));
        for e in &p.errors {
            let _ = write!(
                out,
                "<td class=\"num\">{:.3} ± {}</td>",
                e.mean_mm,
                dash(e.ci95_mm, 3)
            );
        }
        let _ = writeln!(out, "</tr>");
    }
    let _ = write!(out, "<tr class=\"sum\"><td>Average error</td>");
    for s in &v.summary {
        let _ = write!(out, "<td class=\"num\">{:.3}</td>", s.average_mm);
    }
    let _ = write!(out, "</tr>\n<tr class=\"sum\"><td>Improvement</td>");
    for s in &v.summary {
        if s.model == v.models[0].name {
            out.push_str("<td class=\"num\">—</td>");
        } else {
            let _ = write!(out, "<td class=\"num\">{:.3} %</td>", s.improvement_percent);
        }
    }
    let _ = writeln!(out, "</tr>\n</tbody>\n</table>");
    match plots::error_bars(v) {
        Ok(svg) => {
            let _ = writeln!(
                out,
                "<figure>\n{svg}\n<figcaption>Error at every verification point, mm, before \
                 (<code>nominal</code>) and after calibration (every fitted model), mean with its \
                 95% confidence interval.</figcaption>\n</figure>"
            );
        }
        Err(e) => {
            let _ = writeln!(
                out,
                "<p class=\"note\">No error-bar plot: {}</p>",
                esc(&e.to_string())
            );
        }
    }
}

/// A table: header cells, then rows of cells; the first column is text, the others numbers.
pub(crate) fn table(out: &mut String, class: &str, head: &[&str], rows: &[Vec<String>]) {
    let _ = write!(out, "<table class=\"{class}\">\n<thead><tr>");
    for h in head {
        let _ = write!(out, "<th>{}</th>", esc(h));
    }
    let _ = writeln!(out, "</tr></thead>\n<tbody>");
    for row in rows {
        out.push_str("<tr>");
        for (k, c) in row.iter().enumerate() {
            let class = if k == 0 { "" } else { " class=\"num\"" };
            let _ = write!(out, "<td{class}>{}</td>", esc(c));
        }
        let _ = writeln!(out, "</tr>");
    }
    let _ = writeln!(out, "</tbody>\n</table>");
}

fn figure(out: &mut String, svg: Result<String, plots::PlotError>, caption: &str) {
    match svg {
        Ok(svg) => {
            let _ = writeln!(
                out,
                "<figure>\n{svg}\n<figcaption>{caption}</figcaption>\n</figure>"
            );
        }
        Err(e) => {
            let _ = writeln!(out, "<p class=\"note\">No plot: {}</p>", esc(&e));
        }
    }
}

/// The three plane views of trajectory `id` for the runs `which` picks, ideal against actual.
fn planes(out: &mut String, runs: &[RunResult], id: &str, which: &dyn Fn(&RunResult) -> bool, caption: &str) {
    let Some(ideal) = runs
        .iter()
        .find_map(|r| r.paths.iter().find(|p| p.id == id))
        .map(|p| p.plot.commanded_m.as_slice())
    else {
        return;
    };
    let curves: Vec<plots::Curve> = runs
        .iter()
        .enumerate()
        .filter(|(_, r)| which(r))
        .filter_map(|(k, r)| {
            let p = r.paths.iter().find(|p| p.id == id)?;
            Some((
                closed::label(runs, r),
                plots::run_colour(runs, k),
                p.plot.executed_m.as_slice(),
            ))
        })
        .collect();
    if curves.is_empty() {
        return;
    }
    let _ = writeln!(out, "<figure>\n<div class=\"planes\">");
    for (name, h, v) in plots::PLANES {
        match plots::plane(ideal, &curves, h, v) {
            Ok(svg) => {
                let _ = writeln!(out, "<div><!-- {name} -->\n{svg}\n</div>");
            }
            Err(e) => {
                let _ = writeln!(out, "<p class=\"note\">No {name} plot: {}</p>", esc(&e));
            }
        }
    }
    let _ = writeln!(out, "</div>\n<figcaption>{caption}</figcaption>\n</figure>");
}

fn closed_loop(out: &mut String, runs: &[RunResult]) {
    let _ = writeln!(out, "<h2>Closed loop: ISO 9283 and the paper&#39;s Table 6</h2>");
    let _ = writeln!(out, "<p>{}</p>", esc(&closed::intro(runs)));
    for id in closed::trajectories(runs) {
        let rows = closed::table6(runs, &id);
        let _ = writeln!(out, "<h3>Trajectory <code>{}</code></h3>", esc(&id));
        if !rows.is_empty() {
            let _ = writeln!(
                out,
                "<p>The paper&#39;s Table 6: a least-squares circle fitted to every executed frame (centre, \
                 radius), the offset of its centre from the ideal one, and the error — the mean distance of the \
                 executed frames to the ideal circle ± its 95% half-width; mm.</p>"
            );
            let rows: Vec<Vec<String>> = rows.into_iter().map(Vec::from).collect();
            table(
                out,
                "t6",
                &[
                    "Model",
                    "Centre position",
                    "Radius",
                    "Offset of centre",
                    "Error",
                    "Improvement",
                ],
                &rows,
            );
        }
        let idq = esc(&id);
        figure(
            out,
            plots::path_error(runs, &id),
            &format!(
                "Path error along the first traverse of <code>{idq}</code> for every run: distance of the \
                 executed point to the commanded path, mm (the paper&#39;s Figs. 6a, 7a, 10a)."
            ),
        );
        planes(
            out,
            runs,
            &id,
            &|r| r.model == "nominal",
            &format!(
                "Before: <code>{idq}</code> commanded with the nominal model, ideal versus actual in the yz, xy \
                 and xz planes, mm (the paper&#39;s Figs. 6 and 7 b–d)."
            ),
        );
        planes(
            out,
            runs,
            &id,
            &|r| r.model != "nominal",
            &format!(
                "After: <code>{idq}</code> commanded with the calibrated models (and the truth, in simulation), \
                 ideal versus actual in the yz, xy and xz planes, mm (the paper&#39;s Fig. 10 b–d)."
            ),
        );
    }
    let _ = writeln!(out, "<h3>ISO 9283 figures</h3>");
    let rows: Vec<Vec<String>> = closed::summary(runs).into_iter().map(Vec::from).collect();
    table(out, "iso", &closed::SUMMARY_HEAD, &rows);
    let labels: Vec<String> = runs.iter().map(|r| closed::label(runs, r)).collect();
    let head = |first: &'static str| -> Vec<&str> {
        std::iter::once(first)
            .chain(labels.iter().map(String::as_str))
            .collect()
    };
    let _ = writeln!(
        out,
        "<p>Pose accuracy / repeatability per pose, AP / RP (mm):</p>"
    );
    table(
        out,
        "iso-poses",
        &head("Pose (commanded, mm)"),
        &closed::poses(runs),
    );
    let _ = writeln!(out, "<p>Distance accuracy / repeatability, AD / RD (mm):</p>");
    table(
        out,
        "iso-distances",
        &head("Poses (commanded distance)"),
        &closed::distances(runs),
    );
}

fn table5(out: &mut String, r: &Report) {
    let models = &r.models;
    let _ = writeln!(out, "<h2>DH parameters (the paper&#39;s Table 5)</h2>");
    let (name, formula) = convention_formula(models);
    let _ = writeln!(
        out,
        "<p>{name} <code>{formula}</code>; a revolute joint adds its \
         angle to theta. One fitted model per table orientation and one on all of them.</p>"
    );
    let _ = writeln!(
        out,
        "<table class=\"t5\">\n<thead><tr><th>i</th><th>Model</th><th>d (m)</th><th>θ</th>\
         <th>a (m)</th><th>α</th></tr></thead>\n<tbody>"
    );
    let n = models.first().map(|(_, m)| m.links.len()).unwrap_or(0);
    for i in 0..n {
        let mut first = true;
        for (name, m) in models {
            let Some(l) = m.links.get(i) else { continue };
            let [link, d, theta, a, alpha] = param_cells(i, l);
            let class = if first && i > 0 { " class=\"group\"" } else { "" };
            first = false;
            let _ = writeln!(
                out,
                "<tr{class}><td>{}</td><td>{}</td><td class=\"num\">{}</td>\
                 <td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td></tr>",
                esc(&link),
                esc(name),
                esc(&d),
                esc(&theta),
                esc(&a),
                esc(&alpha)
            );
        }
    }
    let _ = writeln!(out, "</tbody>\n</table>");
    if has_extras(models) {
        let _ = writeln!(
            out,
            "<table class=\"t5x\">\n<thead><tr><th>Model</th><th>base xyz (m)</th>\
             <th>base rpy (°)</th><th>tool xyz (m)</th></tr></thead>\n<tbody>"
        );
        for (name, m) in models {
            let [b, rpy, t] = extras_cells(m);
            let _ = writeln!(
                out,
                "<tr><td>{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td>\
                 <td class=\"num\">{}</td></tr>",
                esc(name),
                esc(&b),
                esc(&rpy),
                esc(&t)
            );
        }
        let _ = writeln!(out, "</tbody>\n</table>");
    }
}

fn count(n: Option<f64>) -> String {
    dash(n, 0)
}

/// A fit's identifiability, in sentences a person reads.
fn fit_words(out: &mut String, name: &str, f: &FitFacts) {
    let _ = writeln!(out, "<h3>Fit <code>{}</code></h3>", esc(name));
    let _ = writeln!(
        out,
        "<p>The fit used {} calibration points and ended with status <strong>{}</strong> after \
         {} iterations ({}); objective {}. Its mean error on its own calibration points went \
         from {} mm to {} mm, its largest from {} mm to {} mm.</p>",
        esc(&count(f.points)),
        esc(f.status.as_deref().unwrap_or("—")),
        f.iterations,
        esc(f.message.as_deref().unwrap_or("—")),
        esc(f.objective.as_deref().unwrap_or("—")),
        dash(f.mean_before_mm, 3),
        dash(f.mean_after_mm, 3),
        dash(f.max_before_mm, 3),
        dash(f.max_after_mm, 3),
    );
    let full = matches!((f.rank, f.parameters), (Some(r), Some(p)) if r >= p);
    if full {
        let _ = writeln!(
            out,
            "<p>All {} parameters can be told apart from these poses (the Jacobian has full \
             rank); observability index O1 {}.</p>",
            esc(&count(f.parameters)),
            esc(&o1_text(f.o1))
        );
    } else {
        let _ = writeln!(
            out,
            "<p>These poses identify {} independent combinations of the {} parameters (the \
             rank of the Jacobian), not all of them; observability index O1 {}.</p>",
            esc(&count(f.rank)),
            esc(&count(f.parameters)),
            esc(&o1_text(f.o1))
        );
    }
    if !f.held.is_empty() {
        let _ = writeln!(
            out,
            "<p>Held at their nominal value, because the data cannot decide them:</p>\n<ul>"
        );
        for (h, reason) in &f.held {
            let _ = writeln!(out, "<li><code>{}</code>: {}</li>", esc(h), esc(reason));
        }
        let _ = writeln!(out, "</ul>");
    }
    if !f.null_space.is_empty() {
        let _ = writeln!(
            out,
            "<p>Changing the parameters together along these combinations moves no measured \
             point, so the measurements cannot see them:</p>\n<ul>"
        );
        for c in &f.null_space {
            let _ = writeln!(out, "<li><code>{}</code></li>", esc(&combination(c)));
        }
        let _ = writeln!(out, "</ul>");
    }
    if !f.strong.is_empty() {
        let _ = writeln!(
            out,
            "<p>These pairs move almost as one (correlation above 0.99), so each one&#39;s own \
             value is uncertain even where their combined effect is well fitted:</p>\n<ul>"
        );
        for (a, b, r) in &f.strong {
            let _ = writeln!(
                out,
                "<li><code>{}</code> and <code>{}</code> ({r:+.4})</li>",
                esc(a),
                esc(b)
            );
        }
        let _ = writeln!(out, "</ul>");
    }
    if !f.at_bound.is_empty() {
        let names: Vec<String> = f
            .at_bound
            .iter()
            .map(|n| format!("<code>{}</code>", esc(n)))
            .collect();
        let _ = writeln!(
            out,
            "<p>Ended at their bound, so the bound rather than the data set their value: {}.</p>",
            names.join(", ")
        );
    }
    if !f.outliers.is_empty() {
        let _ = writeln!(
            out,
            "<p>Outliers (residual after the fit above 5 robust sigmas): {}.</p>",
            esc(&f.outliers.join(", "))
        );
    }
    if f.residuals_after_mm.is_empty() {
        let _ = writeln!(
            out,
            "<p class=\"note\">fit.json lists no per-point residuals; no histogram.</p>"
        );
    } else {
        match plots::histogram(&f.residuals_after_mm) {
            Ok(svg) => {
                let _ = writeln!(
                    out,
                    "<figure>\n{svg}\n<figcaption>Residuals of fit <code>{}</code> on its {} \
                     calibration points after the fit, mm.</figcaption>\n</figure>",
                    esc(name),
                    f.residuals_after_mm.len()
                );
            }
            Err(e) => {
                let _ = writeln!(out, "<p class=\"note\">No histogram: {}</p>", esc(&e.to_string()));
            }
        }
    }
}

/// The whole page.
pub fn page(r: &Report) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "<!DOCTYPE html>\n<!-- schema: {SCHEMA} -->");
    let _ = writeln!(
        out,
        "<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<meta name=\"viewport\" \
         content=\"width=device-width, initial-scale=1\">\n<title>Calibration report: {}</title>\n\
         <style>{STYLE}</style>\n</head>\n<body>",
        esc(&r.session)
    );
    let _ = writeln!(
        out,
        "<h1>Calibration report: session <code>{}</code></h1>",
        esc(&r.session)
    );
    let calib: Vec<String> = r
        .calibration
        .iter()
        .map(|(n, c)| format!("<code>{}</code> ({c} cavities)", esc(n)))
        .collect();
    let fits: Vec<String> = r
        .fits
        .iter()
        .map(|(n, _)| format!("<code>{}</code>", esc(n)))
        .collect();
    let _ = writeln!(
        out,
        "<p>Nominal model <code>{}</code>; calibration recordings {}; fits {}. Held-out \
         verification points judge every model; no model is judged on the points it was fitted \
         to.</p>",
        esc(&r.models[0].1.name),
        calib.join(", "),
        fits.join(", ")
    );
    table4(&mut out, r);
    if let Some(runs) = r.verification.closed_loop.as_deref().filter(|c| !c.is_empty()) {
        closed_loop(&mut out, runs);
    }
    table5(&mut out, r);
    let joints = crate::joint_rows(r);
    if !joints.is_empty() {
        let _ = writeln!(
            out,
            "<h2>Joint play and compliance</h2>\n<p>{}</p>",
            esc(crate::JOINT_TEXT)
        );
        table(&mut out, "joints", &crate::JOINT_HEAD, &joints);
    }
    let _ = writeln!(out, "<h2>Identifiability</h2>");
    for (name, doc) in &r.fits {
        fit_words(&mut out, name, &FitFacts::of(doc));
    }
    let _ = writeln!(
        out,
        "<!-- provenance: {} -->\n</body>\n</html>",
        comment_safe(&r.provenance)
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_markup_and_quotes() {
        assert_eq!(esc("a<b>&\"c'"), "a&lt;b&gt;&amp;&quot;c&#39;");
    }

    #[test]
    fn comments_cannot_be_closed_early() {
        assert!(!comment_safe("{\"file\":\"x--> <y\"}").contains("--"));
    }
}
