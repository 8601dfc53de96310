//! dhcal-verify: how well each model predicts where the arm really is, on verification points
//! it was not fitted to — the paper's Table 4.
//!
//! For every verification point (its mean joints `q` and, when `dhcal-extract` kept them, every
//! Vicon frame `x_f` of its dwell) and every model `M`, the error of frame `f` is
//! `|FK_M(q) - x_f|` (for a model with joint play or compliance, `FK_M` at the link angles the
//! point's `approach` gives: see `Kinematics::link_angles`). A point's entry is the mean over its frames with the 95% confidence
//! half-width of that mean (Student t), the standard deviation and the largest frame error; a
//! model's summary is the average of its point means and its improvement over the nominal model
//! in percent. A truth model (known in simulation) gives the noise floor.
//!
//! Closed-loop runs (`dhcal.run/1`, `--run`) are judged by what the arm did when commanded:
//! ISO 9283 and the paper's Table 6, see [`runs`].

pub mod runs;

use std::path::{Path, PathBuf};

use dhcal_core::artefact::{self, Provenance};
use dhcal_core::closed_loop::{RunDoc, RUN_SCHEMA};
use dhcal_core::verification::{ModelRef, ModelSummary, PointError, PointResult, Verification, SCHEMA};
use dhcal_core::{Error, Kinematics, Result};
use nalgebra::Vector3;

/// A model to judge.
#[derive(Debug, Clone)]
pub struct ModelInput {
    /// Name in the tables (`nominal`, a fit's name, `truth`).
    pub name: String,
    /// `nominal`, `calibrated` or `truth`.
    pub role: String,
    pub path: PathBuf,
}

/// Parse `NAME=FILE` (or `FILE`, named by its folder without a `fit-` prefix, else its stem).
pub fn parse_model(arg: &str, role: &str) -> ModelInput {
    if let Some((n, p)) = arg.split_once('=') {
        return ModelInput {
            name: n.to_string(),
            role: role.to_string(),
            path: PathBuf::from(p),
        };
    }
    let path = PathBuf::from(arg);
    let dir = path
        .parent()
        .and_then(|d| d.file_name())
        .map(|d| d.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = match dir.strip_prefix("fit-") {
        Some(n) => n.to_string(),
        None => path
            .file_stem()
            .map(|s| s.to_string_lossy().trim_end_matches(".robot").to_string())
            .unwrap_or_else(|| arg.to_string()),
    };
    ModelInput {
        name,
        role: role.to_string(),
        path,
    }
}

pub use dhcal_core::stats::t975;

/// Run the stage: `models` on the held-out `observations`, and the closed-loop `runs` judged
/// with `path_points` normal planes per trajectory (ISO 9283 §8).
pub fn run(
    models: &[ModelInput],
    observations: &Path,
    runs: &[PathBuf],
    path_points: usize,
    output: &Path,
) -> Result<Verification> {
    let mut ins: Vec<&Path> = models.iter().map(|m| m.path.as_path()).collect();
    ins.push(observations);
    ins.extend(runs.iter().map(PathBuf::as_path));
    if path_points < 2 {
        return Err(Error::usage(format!(
            "--path-points: expected at least 2, got {path_points}"
        )));
    }
    artefact::check_output_not_input(output, &ins)?;
    if models.first().map(|m| m.role.as_str()) != Some("nominal") {
        return Err(Error::usage("--nominal is required"));
    }
    let mut robots = Vec::new();
    for (i, m) in models.iter().enumerate() {
        if models[..i].iter().any(|o| o.name == m.name) {
            return Err(Error::usage(format!(
                "model name {:?} given twice; use NAME=FILE",
                m.name
            )));
        }
        robots.push(artefact::read_robot(&m.path)?);
    }
    let dof = robots[0].dof();
    let ofile = observations.display().to_string();
    let obs = artefact::read_observations(observations, Some(dof))?;
    if obs.points.is_empty() {
        return Err(Error::input(
            &ofile,
            "field points",
            "expected at least one verification point",
        ));
    }
    let kins: Vec<Kinematics> = robots.iter().map(Kinematics::new).collect();
    // Positions in mm (or a model in mm) judged by the nominal model's spread over the same poses.
    let model: Vec<Vector3<f64>> = obs
        .points
        .iter()
        .map(|p| kins[0].position_measured(&p.joints_rad, p.approach().as_deref()))
        .collect();
    let measured: Vec<Vector3<f64>> = obs.points.iter().map(|p| Vector3::from(p.position_m)).collect();
    if let Some(why) = dhcal_core::stats::scale_mismatch(&model, &measured) {
        return Err(Error::input(&ofile, "field points[*].position_m", why));
    }
    let mut points = Vec::new();
    for (i, p) in obs.points.iter().enumerate() {
        let frames: Vec<Vector3<f64>> = match p.extra.get("frames_m") {
            Some(v) => serde_json::from_value::<Vec<[f64; 3]>>(v.clone())
                .map_err(|e| {
                    Error::input(
                        &ofile,
                        format!("field points[{i}].frames_m"),
                        format!("expected [[x, y, z], ...] in m: {e}"),
                    )
                })?
                .into_iter()
                .map(Vector3::from)
                .collect(),
            None => vec![Vector3::from(p.position_m)],
        };
        let measured = Vector3::from(p.position_m);
        let approach = p.approach();
        let n = frames.len();
        let errors = models
            .iter()
            .zip(&kins)
            .map(|(m, k)| {
                // A model with play or compliance is judged at the link angles of the approach
                // the point was measured with.
                let fk = k.position_measured(&p.joints_rad, approach.as_deref());
                let e: Vec<f64> = frames.iter().map(|x| (fk - x).norm() * 1e3).collect();
                let mean = e.iter().sum::<f64>() / n as f64;
                let sd = if n > 1 {
                    (e.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
                } else {
                    0.0
                };
                PointError {
                    model: m.name.clone(),
                    mean_mm: mean,
                    ci95_mm: (n > 1).then(|| t975(n - 1) * sd / (n as f64).sqrt()),
                    sd_mm: sd,
                    max_mm: e.iter().copied().fold(0.0, f64::max),
                    error_of_mean_mm: (fk - measured).norm() * 1e3,
                }
            })
            .collect();
        let target_m = p
            .extra
            .get("target_m")
            .and_then(|v| serde_json::from_value(v.clone()).ok());
        points.push(PointResult {
            id: p.id.clone(),
            target_m,
            measured_m: p.position_m,
            frames: n,
            errors,
        });
    }
    let avg = |k: usize| points.iter().map(|p| p.errors[k].mean_mm).sum::<f64>() / points.len() as f64;
    let nominal_avg = avg(0);
    let summary = models
        .iter()
        .enumerate()
        .map(|(k, m)| ModelSummary {
            model: m.name.clone(),
            average_mm: avg(k),
            worst_mm: points.iter().map(|p| p.errors[k].mean_mm).fold(0.0, f64::max),
            improvement_percent: 100.0 * (nominal_avg - avg(k)) / nominal_avg,
        })
        .collect();
    let mut prov = Provenance::new("dhcal-verify");
    for m in models {
        let role = if m.role == "calibrated" {
            format!("calibrated:{}", m.name)
        } else {
            m.role.clone()
        };
        prov.input_file(&role, &m.path)?;
    }
    prov.input_file("observations", observations)?;
    let mut closed = Vec::new();
    for path in runs {
        let file = path.display().to_string();
        let doc: RunDoc = artefact::read_json(path, RUN_SCHEMA)?;
        if closed
            .iter()
            .any(|r: &dhcal_core::verification::RunResult| r.run == doc.run)
        {
            return Err(Error::input(
                &file,
                "field run",
                format!("run {:?} is given twice", doc.run),
            ));
        }
        let mut r = runs::judge(&doc, &file, path_points)?;
        r.file = artefact::portable_name(path);
        prov.input_file(&format!("run:{}", doc.run), path)?;
        closed.push(r);
    }
    runs::improvements(&mut closed);
    prov.parameters = serde_json::json!({
        "confidence": 0.95,
        "frame_error": "|FK(q) - x_f|",
        "path_points": path_points,
    });
    let doc = Verification {
        schema: SCHEMA.to_string(),
        models: models
            .iter()
            .map(|m| ModelRef {
                name: m.name.clone(),
                role: m.role.clone(),
                file: artefact::portable_name(&m.path),
            })
            .collect(),
        points,
        summary,
        closed_loop: (!closed.is_empty()).then_some(closed),
        provenance: prov,
    };
    artefact::write_json_atomic(output, &doc)?;
    Ok(doc)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn student_t() {
        assert!((t975(10) - 2.2281).abs() < 2e-3);
        assert!((t975(30) - 2.0423).abs() < 1e-3);
        assert!((t975(1000) - 1.9623).abs() < 1e-3);
    }

    #[test]
    fn model_names() {
        assert_eq!(
            parse_model("out/demo/fit-roll/calibrated.robot.json", "calibrated").name,
            "roll"
        );
        assert_eq!(parse_model("x=a.json", "calibrated").name, "x");
        assert_eq!(parse_model("truth.robot.json", "truth").name, "truth");
    }
}
