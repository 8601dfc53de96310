//! Closed-loop verification: what the arm did when commanded, run by run, in the terms of
//! ISO 9283 and of the paper's Table 6 (`dhcal_core::iso9283` does the arithmetic).
//!
//! - Poses: the visits to each point target over the cycles give AP and RP (§7.2); consecutive
//!   targets in visiting order, paired cycle by cycle, give AD and RD (§7.5).
//! - Trajectories: the traverses give AT and RT (§8.2, §8.3) at up to `path_points` commanded
//!   points spread evenly along the commanded path (the middles of equal stretches, so never
//!   its ends); when the commanded path is a circle (its
//!   least-squares circle leaves under 1 mm RMS), Table 6: the circle fitted to every executed
//!   frame, its centre offset from the commanded circle's centre, and the mean distance of the
//!   executed frames to the commanded circle with its 95 % half-width.
//! - Improvements are against the run commanded with the nominal model, when there is one.
//!
//! Lengths come in metres and go out in millimetres.

use std::collections::BTreeMap;

use dhcal_core::closed_loop::{PathRun, RunDoc};
use dhcal_core::iso9283::{self, Circle, IsoError};
use dhcal_core::verification::{
    CircleResult, DistanceResult, PathPlot, PathResult, PoseResult, RunResult, RunSummary,
};
use dhcal_core::{Error, Result};
use nalgebra::Vector3;

/// A commanded path whose fitted circle leaves more than this RMS (m) is not a circle.
pub const CIRCLE_RMS_M: f64 = 1e-3;
/// Points kept per curve of the plot data.
pub const PLOT_POINTS: usize = 400;

fn v3(p: &[f64; 3]) -> Vector3<f64> {
    Vector3::from(*p)
}

fn mm(p: Vector3<f64>) -> [f64; 3] {
    (p * 1e3).into()
}

/// Every `ceil(n / max)`-th index of `0..n`, plus the last.
fn thin(n: usize, max: usize) -> Vec<usize> {
    if n == 0 {
        return Vec::new();
    }
    let step = n.div_ceil(max.max(1));
    let mut idx: Vec<usize> = (0..n).step_by(step).collect();
    if idx.last() != Some(&(n - 1)) {
        idx.push(n - 1);
    }
    idx
}

/// The indices of the `m` (at most `n`) commanded samples at which the normal planes are set
/// up: the middles of `m` equal stretches of the `n` samples, so that neither end is used
/// (where an executed traverse starts and stops its first and last planes may lie just
/// outside it, and a closed path's ends are the same point).
pub fn plane_points(n: usize, m: usize) -> Vec<usize> {
    let m = m.min(n);
    (0..m).map(|k| ((2 * k + 1) * n) / (2 * m)).collect()
}

/// Shortest distance from `p` to the polyline `path`.
pub fn distance_to_polyline(p: &Vector3<f64>, path: &[Vector3<f64>]) -> f64 {
    if path.len() == 1 {
        return (p - path[0]).norm();
    }
    path.windows(2)
        .map(|w| {
            let d = w[1] - w[0];
            let len2 = d.norm_squared();
            let s = if len2 > 0.0 {
                ((p - w[0]).dot(&d) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            (p - (w[0] + d * s)).norm()
        })
        .fold(f64::INFINITY, f64::min)
}

fn iso_err(file: &str, what: String, e: IsoError) -> Error {
    Error::input(file, what, e.to_string())
}

/// ISO 9283 pose figures, per point target in order of first visit.
pub fn poses(doc: &RunDoc, file: &str) -> Result<Vec<PoseResult>> {
    let mut order: Vec<&str> = Vec::new();
    let mut by_id: BTreeMap<&str, Vec<Vector3<f64>>> = BTreeMap::new();
    for p in &doc.poses {
        if !by_id.contains_key(p.id.as_str()) {
            order.push(&p.id);
        }
        by_id.entry(&p.id).or_default().push(v3(&p.attained_m));
    }
    order
        .iter()
        .map(|id| {
            let first = doc.poses.iter().find(|p| p.id == *id).expect("seen");
            let c = iso9283::pose_characteristics(v3(&first.commanded_m), &by_id[id])
                .map_err(|e| iso_err(file, format!("field poses (pose {id:?})"), e))?;
            Ok(PoseResult {
                id: id.to_string(),
                commanded_m: first.commanded_m,
                barycentre_m: c.barycentre.into(),
                cycles: c.cycles,
                ap_mm: c.ap * 1e3,
                ap_xyz_mm: mm(c.ap_xyz),
                rp_mm: c.rp * 1e3,
            })
        })
        .collect()
}

/// ISO 9283 distance figures between consecutive point targets (in the order of `poses`),
/// the two attained positions of each cycle paired.
pub fn distances(doc: &RunDoc, poses: &[PoseResult], file: &str) -> Result<Vec<DistanceResult>> {
    poses
        .windows(2)
        .map(|w| {
            let (a, b) = (&w[0], &w[1]);
            let at = |id: &str, cycle: usize| {
                doc.poses
                    .iter()
                    .find(|p| p.id == id && p.cycle == cycle)
                    .map(|p| v3(&p.attained_m))
            };
            let cycles: Vec<usize> = doc
                .poses
                .iter()
                .filter(|p| p.id == a.id)
                .map(|p| p.cycle)
                .collect();
            let (mut p1, mut p2) = (Vec::new(), Vec::new());
            for c in cycles {
                if let (Some(x), Some(y)) = (at(&a.id, c), at(&b.id, c)) {
                    p1.push(x);
                    p2.push(y);
                }
            }
            let d = iso9283::distance_characteristics(v3(&a.commanded_m), v3(&b.commanded_m), &p1, &p2)
                .map_err(|e| iso_err(file, format!("field poses (poses {:?} and {:?})", a.id, b.id), e))?;
            Ok(DistanceResult {
                from: a.id.clone(),
                to: b.id.clone(),
                commanded_mm: d.commanded * 1e3,
                mean_mm: d.mean * 1e3,
                ad_mm: d.ad * 1e3,
                rd_mm: d.rd * 1e3,
                cycles: d.cycles,
            })
        })
        .collect()
}

/// ISO 9283 path figures and Table 6 of one trajectory (`improvement_percent` left empty).
pub fn path(p: &PathRun, path_points: usize, file: &str) -> Result<PathResult> {
    let at = |f: &str| format!("field paths[{:?}].{f}", p.id);
    let commanded: Vec<Vector3<f64>> = p.commanded_m.iter().map(v3).collect();
    if commanded.len() < 2 {
        return Err(Error::input(
            file,
            at("commanded_m"),
            "expected at least two points",
        ));
    }
    let runs: Vec<Vec<Vector3<f64>>> = p
        .traverses
        .iter()
        .map(|t| t.executed_m.iter().map(v3).collect())
        .collect();
    // ISO 9283 §8: the normal planes at points spread evenly along the commanded path.
    let planes: Vec<Vector3<f64>> = plane_points(commanded.len(), path_points)
        .iter()
        .map(|&i| commanded[i])
        .collect();
    let iso = iso9283::path_characteristics(&planes, &runs).map_err(|e| iso_err(file, at("traverses"), e))?;

    let circle = match commanded_circle(&commanded) {
        Some(ideal) => {
            let all: Vec<Vector3<f64>> = runs.iter().flatten().copied().collect();
            let fit = iso9283::fit_circle(&all).map_err(|e| iso_err(file, at("traverses"), e))?;
            let err = iso9283::mean_path_error(&all, &ideal);
            Some(CircleResult {
                commanded_centre_m: ideal.centre.into(),
                commanded_radius_mm: ideal.radius * 1e3,
                centre_m: fit.circle.centre.into(),
                radius_mm: fit.circle.radius * 1e3,
                normal: fit.circle.normal.into_inner().into(),
                rms_out_of_plane_mm: fit.rms_out_of_plane * 1e3,
                centre_offset_mm: iso9283::centre_offset(&fit.circle, &ideal.centre) * 1e3,
                mean_path_error_mm: err.mean * 1e3,
                ci95_mm: err.ci95 * 1e3,
                frames: err.n,
                improvement_percent: None,
            })
        }
        None => None,
    };

    let first = &p.traverses[0];
    let keep = thin(first.executed_m.len(), PLOT_POINTS);
    let plot = PathPlot {
        commanded_m: thin(p.commanded_m.len(), PLOT_POINTS)
            .iter()
            .map(|&i| p.commanded_m[i])
            .collect(),
        time_s: keep.iter().map(|&i| first.time_s[i]).collect(),
        executed_m: keep.iter().map(|&i| first.executed_m[i]).collect(),
        error_mm: keep
            .iter()
            .map(|&i| distance_to_polyline(&v3(&first.executed_m[i]), &commanded) * 1e3)
            .collect(),
    };
    Ok(PathResult {
        id: p.id.clone(),
        cycles: iso.cycles,
        points: planes.len(),
        at_mm: iso.at * 1e3,
        rt_mm: iso.rt * 1e3,
        circle,
        plot,
    })
}

/// Judge one run.
pub fn judge(doc: &RunDoc, file: &str, path_points: usize) -> Result<RunResult> {
    let poses = poses(doc, file)?;
    let distances = distances(doc, &poses, file)?;
    let paths = doc
        .paths
        .iter()
        .map(|p| path(p, path_points, file))
        .collect::<Result<Vec<_>>>()?;
    let max = |v: Vec<f64>| v.into_iter().reduce(f64::max);
    let summary = RunSummary {
        mean_ap_mm: (!poses.is_empty())
            .then(|| poses.iter().map(|p| p.ap_mm).sum::<f64>() / poses.len() as f64),
        max_rp_mm: max(poses.iter().map(|p| p.rp_mm).collect()),
        max_abs_ad_mm: max(distances.iter().map(|d| d.ad_mm.abs()).collect()),
        max_at_mm: max(paths.iter().map(|p| p.at_mm).collect()),
        max_rt_mm: max(paths.iter().map(|p| p.rt_mm).collect()),
        ap_improvement_percent: None,
    };
    Ok(RunResult {
        run: doc.run.clone(),
        model: doc.model.clone(),
        file: String::new(),
        poses,
        distances,
        paths,
        summary,
    })
}

/// Fill in the improvements against the first run commanded with the nominal model.
pub fn improvements(runs: &mut [RunResult]) {
    let Some(base) = runs.iter().find(|r| r.model == "nominal").cloned() else {
        return;
    };
    for r in runs.iter_mut() {
        if r.run == base.run {
            continue;
        }
        if let (Some(b), Some(a)) = (base.summary.mean_ap_mm, r.summary.mean_ap_mm) {
            r.summary.ap_improvement_percent = Some(iso9283::improvement_percent(b, a));
        }
        for p in &mut r.paths {
            let before = base
                .paths
                .iter()
                .find(|q| q.id == p.id)
                .and_then(|q| q.circle.as_ref());
            if let (Some(b), Some(c)) = (before, p.circle.as_mut()) {
                c.improvement_percent = Some(iso9283::improvement_percent(
                    b.mean_path_error_mm,
                    c.mean_path_error_mm,
                ));
            }
        }
    }
}

/// The ideal circle of a commanded path, when it is one.
pub fn commanded_circle(commanded: &[Vector3<f64>]) -> Option<Circle> {
    iso9283::fit_circle(commanded)
        .ok()
        .filter(|f| f.rms_radial.max(f.rms_out_of_plane) < CIRCLE_RMS_M)
        .map(|f| f.circle)
}

#[cfg(test)]
mod tests {
    use super::*;
    use dhcal_core::artefact::Provenance;
    use dhcal_core::closed_loop::{PoseVisit, Traverse, RUN_SCHEMA};

    fn close(a: f64, b: f64, tol: f64) {
        assert!((a - b).abs() < tol, "{a} != {b}");
    }

    fn visit(id: &str, cycle: usize, commanded: [f64; 3], attained: [f64; 3]) -> PoseVisit {
        PoseVisit {
            id: id.into(),
            cycle,
            commanded_m: commanded,
            attained_m: attained,
            frames: 10,
            joints_rad: vec![0.0; 3],
            dwell_s: [0.0, 1.0],
        }
    }

    /// A circle of radius `r` m about (0.3, 0, 0.2) in a horizontal plane, `n` points, closed.
    fn circle(r: f64, n: usize) -> Vec<[f64; 3]> {
        (0..=n)
            .map(|k| {
                let a = std::f64::consts::TAU * k as f64 / n as f64;
                [0.3 + r * a.cos(), r * a.sin(), 0.2]
            })
            .collect()
    }

    fn doc(model: &str, poses: Vec<PoseVisit>, radii: &[f64]) -> RunDoc {
        let commanded = circle(0.05, 360);
        RunDoc {
            schema: RUN_SCHEMA.into(),
            run: format!("cl-{model}"),
            model: model.into(),
            poses,
            paths: vec![PathRun {
                id: "circle".into(),
                commanded_time_s: (0..commanded.len()).map(|k| k as f64 / 30.0).collect(),
                commanded_m: commanded,
                traverses: radii
                    .iter()
                    .enumerate()
                    .map(|(c, r)| Traverse {
                        cycle: c + 1,
                        start_s: 0.0,
                        time_s: (0..=720).map(|k| k as f64 / 60.0).collect(),
                        executed_m: circle(*r, 720),
                    })
                    .collect(),
            }],
            provenance: Provenance::new("test"),
        }
    }

    #[test]
    fn pose_and_distance_figures_by_hand() {
        // P1 commanded (0,0,0), attained (0.001,0,0) and (0.003,0,0): barycentre (0.002,0,0),
        // AP = 2 mm; l = 1, 1 mm -> RP = 1 mm. P2 commanded (0.1,0,0), attained (0.1,0.002,0)
        // twice: AP = 2 mm, RP = 0. Distances P1->P2: |(0.099, 0.002, 0)| and |(0.097, 0.002, 0)|,
        // D_c = 100 mm: AD = mean - 100 = (99.0202 + 97.0206) / 2 - 100 = -1.9796 mm.
        let poses = vec![
            visit("P1", 1, [0.0; 3], [0.001, 0.0, 0.0]),
            visit("P2", 1, [0.1, 0.0, 0.0], [0.1, 0.002, 0.0]),
            visit("P1", 2, [0.0; 3], [0.003, 0.0, 0.0]),
            visit("P2", 2, [0.1, 0.0, 0.0], [0.1, 0.002, 0.0]),
        ];
        let d = doc("all", poses, &[0.053, 0.051]);
        let p = super::poses(&d, "run.json").unwrap();
        assert_eq!(p.len(), 2);
        assert_eq!(p[0].id, "P1");
        close(p[0].ap_mm, 2.0, 1e-9);
        close(p[0].ap_xyz_mm[0], 2.0, 1e-9);
        close(p[0].rp_mm, 1.0, 1e-9);
        close(p[1].ap_mm, 2.0, 1e-9);
        close(p[1].rp_mm, 0.0, 1e-9);
        let dist = distances(&d, &p, "run.json").unwrap();
        assert_eq!((dist[0].from.as_str(), dist[0].to.as_str()), ("P1", "P2"));
        close(dist[0].commanded_mm, 100.0, 1e-9);
        let d1 = (0.099f64.powi(2) + 0.002f64.powi(2)).sqrt() * 1e3;
        let d2 = (0.097f64.powi(2) + 0.002f64.powi(2)).sqrt() * 1e3;
        close(dist[0].ad_mm, (d1 + d2) / 2.0 - 100.0, 1e-9);
        // S_D of two values is |d1 - d2| / sqrt 2; RD = 3 S_D.
        close(dist[0].rd_mm, 3.0 * (d1 - d2).abs() / 2f64.sqrt(), 1e-9);
    }

    #[test]
    fn path_and_table6_by_hand() {
        // Commanded: r = 50 mm. Traverses at r = 53 and 51 mm, concentric and in plane. At every
        // normal (radial) plane the crossings are at 53 and 51 mm: barycentre 52 mm -> AT = 2 mm;
        // l = 1, 1 mm, S = 0 -> RT = 1 mm (up to the 1-degree chords of the polylines).
        // Table 6: fitted centre = commanded centre (offset 0), radius 52 mm; every frame is 3 or
        // 1 mm from the ideal circle: mean 2 mm, sample sd sqrt(n / (n - 1)) with n = 1442,
        // CI = 1.96 sd / sqrt n.
        let d = doc("all", vec![], &[0.053, 0.051]);
        let r = path(&d.paths[0], 50, "run.json").unwrap();
        assert_eq!(r.points, 50);
        close(r.at_mm, 2.0, 1e-2);
        close(r.rt_mm, 1.0, 1e-2);
        let c = r.circle.as_ref().expect("a circle");
        close(c.centre_offset_mm, 0.0, 1e-6);
        close(c.radius_mm, 52.0, 1e-3);
        close(c.commanded_radius_mm, 50.0, 1e-6);
        assert!(c.normal[2] > 0.999, "counter-clockwise about +z");
        let n: f64 = 1442.0;
        close(c.mean_path_error_mm, 2.0, 1e-6);
        close(c.ci95_mm, 1.96 * (n / (n - 1.0)).sqrt() / n.sqrt(), 1e-6);
        // The plot's error is the distance to the commanded polyline: 3 mm on the first lap (the
        // chords of the 360-gon sit up to 50 (1 - cos 0.5°) = 0.0019 mm inside the circle).
        assert!(r.plot.error_mm.iter().all(|e| (e - 3.0).abs() < 3e-3));
        assert!(r.plot.executed_m.len() <= PLOT_POINTS + 1);

        // Against a nominal run at 54 mm (error 4 mm): improvement 50 %, AP improvement from the
        // poses: nominal AP 4 mm, this run 2 mm -> 50 %.
        let p = |x: f64| {
            vec![
                visit("P1", 1, [0.0; 3], [x, 0.0, 0.0]),
                visit("P1", 2, [0.0; 3], [x, 0.0, 0.0]),
            ]
        };
        let mut runs = vec![
            judge(&doc("nominal", p(0.004), &[0.054, 0.054]), "a", 50).unwrap(),
            judge(&doc("all", p(0.002), &[0.053, 0.051]), "b", 50).unwrap(),
        ];
        improvements(&mut runs);
        assert_eq!(runs[0].summary.ap_improvement_percent, None);
        close(runs[1].summary.ap_improvement_percent.unwrap(), 50.0, 1e-9);
        let imp = runs[1].paths[0]
            .circle
            .as_ref()
            .unwrap()
            .improvement_percent
            .unwrap();
        close(imp, 50.0, 1e-6);
        assert_eq!(
            runs[0].paths[0].circle.as_ref().unwrap().improvement_percent,
            None
        );
    }

    #[test]
    fn a_single_cycle_is_an_input_error_naming_the_pose() {
        let d = doc("all", vec![visit("P7", 1, [0.0; 3], [0.0; 3])], &[0.05, 0.05]);
        let e = judge(&d, "cl.run.json", 50).unwrap_err().to_string();
        assert!(
            e.contains("cl.run.json") && e.contains("P7") && e.contains("at least 2"),
            "{e}"
        );
        assert_eq!(dhcal_core::Error::input("f", "x", "y").exit_code(), 2);
    }

    #[test]
    fn planes_avoid_the_ends_and_polyline_distance() {
        assert_eq!(plane_points(10, 5), vec![1, 3, 5, 7, 9]);
        assert_eq!(plane_points(3, 50), vec![0, 1, 2]);
        assert_eq!(plane_points(100, 4), vec![12, 37, 62, 87]);
        let path = [Vector3::new(0.0, 0.0, 0.0), Vector3::new(1.0, 0.0, 0.0)];
        close(
            distance_to_polyline(&Vector3::new(0.5, 2.0, 0.0), &path),
            2.0,
            1e-15,
        );
        close(
            distance_to_polyline(&Vector3::new(4.0, 4.0, 0.0), &path),
            5.0,
            1e-15,
        );
    }
}
