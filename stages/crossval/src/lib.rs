//! dhcal-crossval: judge a calibration on real data, which has no separate verification
//! recording, by K-fold cross-validation. `split` deals the points of one observations file into
//! K folds (deterministically from a seed: the same file and seed give the same folds on every
//! machine) and writes, per fold, the points to fit on (the other K-1 folds) and the points held
//! out; make fits each fold with `dhcal-fit` (any stage may stand in); `pool` then predicts every
//! held-out point with the model fitted without it and reports, per model, the pooled held-out
//! mean, RMS, 95 % confidence interval of the mean, percentiles and maximum, and per fold.
//!
//! The fold of a point: the points are ordered by a SplitMix64 hash of `seed` and their index,
//! and the k-th of that order goes to fold `k mod K` (fold sizes differ by at most one).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dhcal_core::artefact::{self, Provenance};
use dhcal_core::stats::{summarize_m, DistanceSummary};
use dhcal_core::{Error, Kinematics, Observations, Result};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Schema tag of the folds manifest.
pub const FOLDS_SCHEMA: &str = "dhcal.folds/1";
/// Schema tag of the pooled result.
pub const CROSSVAL_SCHEMA: &str = "dhcal.crossval/1";

/// One fold of the manifest: its files, relative to the manifest's folder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FoldFiles {
    pub fold: usize,
    pub train: String,
    pub test: String,
    pub train_points: usize,
    pub test_points: usize,
}

/// `dhcal.folds/1`: how a set of observations was dealt into folds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Folds {
    pub schema: String,
    pub folds: usize,
    pub seed: u64,
    pub points: usize,
    pub rule: String,
    pub files: Vec<FoldFiles>,
    /// Point id -> fold (1-based).
    pub assignment: BTreeMap<String, usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<Provenance>,
}

/// SplitMix64 of `x`: a fixed, well-mixed hash.
fn splitmix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// The fold (0-based) of each of `n` points, `k` folds, from `seed` (see the module doc).
pub fn assign(n: usize, k: usize, seed: u64) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&i| (splitmix64(seed ^ splitmix64(i as u64)), i));
    let mut fold = vec![0; n];
    for (rank, &i) in order.iter().enumerate() {
        fold[i] = rank % k;
    }
    fold
}

/// `split`: deal `observations` into `k` folds and write `fold-<k>.train.observations.json`,
/// `fold-<k>.test.observations.json` and `folds.json` into `dir`.
pub fn split(observations: &Path, k: usize, seed: u64, dir: &Path) -> Result<()> {
    if k < 2 {
        return Err(Error::usage(format!("--folds {k}: expected at least 2 folds")));
    }
    let bytes = artefact::read_input(observations)?;
    let name = observations.display().to_string();
    let doc: Observations = artefact::decode_json(&name, &bytes, dhcal_core::observations::SCHEMA)?;
    doc.validate(&name, None)?;
    if doc.points.len() < k {
        return Err(Error::input(
            observations,
            "field points",
            format!(
                "{} points cannot make {k} folds: expected at least one point per fold",
                doc.points.len()
            ),
        ));
    }
    if !dir.is_dir() {
        return Err(Error::usage(format!(
            "--output-dir {}: not a directory (make it first)",
            dir.display()
        )));
    }
    let fold = assign(doc.points.len(), k, seed);
    let mut prov = Provenance::new("dhcal-crossval");
    prov.input_bytes("observations", observations, &bytes);
    prov.parameters = serde_json::json!({"command": "split", "folds": k, "seed": seed});
    let mut files = Vec::new();
    // Every document first, then the writes: a refusal leaves nothing behind.
    let mut docs = Vec::new();
    for f in 0..k {
        let part = |test: bool| {
            let mut d = doc.clone();
            d.points = doc
                .points
                .iter()
                .zip(&fold)
                .filter(|(_, &g)| (g == f) == test)
                .map(|(p, _)| p.clone())
                .collect();
            let mut p = prov.clone();
            p.parameters["fold"] = serde_json::json!(f + 1);
            p.parameters["part"] = serde_json::json!(if test { "test" } else { "train" });
            d.extra
                .insert("provenance".into(), serde_json::to_value(p).expect("provenance"));
            d
        };
        let (train, test) = (part(false), part(true));
        let names = (
            format!("fold-{}.train.observations.json", f + 1),
            format!("fold-{}.test.observations.json", f + 1),
        );
        files.push(FoldFiles {
            fold: f + 1,
            train: names.0.clone(),
            test: names.1.clone(),
            train_points: train.points.len(),
            test_points: test.points.len(),
        });
        docs.push((names.0, train));
        docs.push((names.1, test));
    }
    let manifest = Folds {
        schema: FOLDS_SCHEMA.into(),
        folds: k,
        seed,
        points: doc.points.len(),
        rule: "points ordered by SplitMix64(seed ^ SplitMix64(index)); the r-th of that order is in fold (r mod K) + 1".into(),
        files,
        assignment: doc
            .points
            .iter()
            .zip(&fold)
            .map(|(p, &g)| (p.id.clone(), g + 1))
            .collect(),
        provenance: Some(prov),
    };
    // Every file staged first, then all renamed: the set is written whole or not at all. The
    // manifest first, so that every fold file is newer than it (make's rule for the fold files
    // names the manifest as their prerequisite).
    let mut staged = Vec::with_capacity(docs.len() + 1);
    staged.push(artefact::stage_json(&dir.join("folds.json"), &manifest)?);
    for (name, d) in &docs {
        staged.push(artefact::stage_json(&dir.join(name), d)?);
    }
    artefact::Staged::commit_all(staged)
}

/// A model to judge: a name and a path template in which `{k}` stands for the fold number.
#[derive(Debug, Clone)]
pub struct ModelTemplate {
    pub name: String,
    pub template: String,
}

/// Parse `NAME=TEMPLATE`.
pub fn parse_model(arg: &str) -> Result<ModelTemplate> {
    let (name, template) = arg.split_once('=').ok_or_else(|| {
        Error::usage(format!(
            "--model {arg:?}: expected NAME=PATH with {{k}} for the fold number"
        ))
    })?;
    if name.is_empty() || !template.contains("{k}") {
        return Err(Error::usage(format!(
            "--model {arg:?}: expected NAME=PATH with {{k}} for the fold number, e.g. \
             fit=folds/fold-{{k}}/fit/calibrated.robot.json"
        )));
    }
    Ok(ModelTemplate {
        name: name.into(),
        template: template.into(),
    })
}

/// One held-out point's error under one model.
#[derive(Debug, Clone, Serialize)]
pub struct HeldOut {
    pub id: String,
    pub fold: usize,
    pub error_mm: f64,
}

/// One fold's held-out figures for one model.
#[derive(Debug, Clone, Serialize)]
pub struct FoldResult {
    pub fold: usize,
    pub model: String,
    pub summary: DistanceSummary,
}

/// One model over all folds.
#[derive(Debug, Clone, Serialize)]
pub struct ModelResult {
    pub name: String,
    /// Every point predicted by the model fitted without it.
    pub pooled: DistanceSummary,
    pub folds: Vec<FoldResult>,
    pub points: Vec<HeldOut>,
}

/// `dhcal.crossval/1`.
#[derive(Debug, Clone, Serialize)]
pub struct CrossVal {
    pub schema: &'static str,
    pub folds: usize,
    pub seed: u64,
    pub points: usize,
    pub models: Vec<ModelResult>,
    pub provenance: Provenance,
}

/// `pool`: every model of `models`, fold by fold, on the fold's held-out points.
pub fn pool(manifest: &Path, models: &[ModelTemplate], output: &Path) -> Result<CrossVal> {
    if models.is_empty() {
        return Err(Error::usage("expected at least one --model NAME=TEMPLATE"));
    }
    let bytes = artefact::read_input(manifest)?;
    let folds: Folds = artefact::decode_json(&manifest.display().to_string(), &bytes, FOLDS_SCHEMA)?;
    let dir = manifest.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut prov = Provenance::new("dhcal-crossval");
    prov.input_bytes("folds", manifest, &bytes);
    let mut inputs: Vec<PathBuf> = vec![manifest.to_path_buf()];
    let mut tests = Vec::new();
    for f in &folds.files {
        let path = dir.join(&f.test);
        prov.input_file(&format!("test[{}]", f.fold), &path)?;
        tests.push(artefact::read_observations(&path, None)?);
        inputs.push(path);
    }
    let mut results = Vec::new();
    for m in models {
        let mut points = Vec::new();
        let mut per_fold = Vec::new();
        let mut all = Vec::new();
        for (f, test) in folds.files.iter().zip(&tests) {
            let path = PathBuf::from(m.template.replace("{k}", &f.fold.to_string()));
            let robot = artefact::read_robot(&path)?;
            prov.input_file(&format!("{}[{}]", m.name, f.fold), &path)?;
            inputs.push(path.clone());
            let kin = Kinematics::new(&robot);
            let mut d = Vec::with_capacity(test.points.len());
            for (i, p) in test.points.iter().enumerate() {
                if p.joints_rad.len() != robot.dof() {
                    return Err(Error::input(
                        dir.join(&f.test),
                        format!("field points[{i}].joints_rad"),
                        format!(
                            "expected {} joint values for model {}, got {}",
                            robot.dof(),
                            path.display(),
                            p.joints_rad.len()
                        ),
                    ));
                }
                let e = (kin.position(&p.joints_rad) - Vector3::from(p.position_m)).norm();
                d.push(e);
                points.push(HeldOut {
                    id: p.id.clone(),
                    fold: f.fold,
                    error_mm: e * 1e3,
                });
            }
            per_fold.push(FoldResult {
                fold: f.fold,
                model: path.display().to_string(),
                summary: summarize_m(&d),
            });
            all.extend(d);
        }
        results.push(ModelResult {
            name: m.name.clone(),
            pooled: summarize_m(&all),
            folds: per_fold,
            points,
        });
    }
    let input_refs: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
    artefact::check_output_not_input(output, &input_refs)?;
    prov.parameters = serde_json::json!({
        "command": "pool",
        "models": models.iter().map(|m| format!("{}={}", m.name, m.template)).collect::<Vec<_>>(),
    });
    let out = CrossVal {
        schema: CROSSVAL_SCHEMA,
        folds: folds.folds,
        seed: folds.seed,
        points: folds.points,
        models: results,
        provenance: prov,
    };
    artefact::write_json_atomic(output, &out)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn folds_are_balanced_deterministic_and_seeded() {
        let a = assign(61, 5, 1);
        assert_eq!(a, assign(61, 5, 1));
        assert_ne!(a, assign(61, 5, 2));
        let mut sizes = [0; 5];
        for &f in &a {
            sizes[f] += 1;
        }
        assert_eq!(sizes.iter().sum::<usize>(), 61);
        assert!(sizes.iter().all(|&s| s == 12 || s == 13), "{sizes:?}");
        // Not simply round-robin by index.
        assert_ne!(a, (0..61).map(|i| i % 5).collect::<Vec<_>>());
    }
}
