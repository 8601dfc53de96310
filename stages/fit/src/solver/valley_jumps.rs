//! Valley jumps and the pattern move: a steady crawl along a curved weak valley (such as the
//! paper's d2 / alpha3 pair) is cut short by sending its leading variable to where the valley
//! bottoms out or to the bound ahead (`valley_jump`, after a crawl; `valley_step`, after a
//! rejected long step; `floor_vertex`, after three such sub-solves) and re-solving the rest with
//! it pinned there (`State::valley_jumps`), kept only when lower; two accepted steps the same
//! way are doubled while the objective falls (`State::pattern_move`).

use std::collections::VecDeque;

use super::engine::solve_pinned;
use super::state::State;
use super::{Settings, Subproblem};
use crate::problem::AtSolution;

/// Valley jumps are tried only when the model's predicted decrease is below this fraction of
/// the objective.
pub(super) const VALLEY_PHASE: f64 = 1e-4;

/// The unpinned variable with the largest move in `v`.
pub(super) fn leading(v: &[f64], pinned: &[bool]) -> Option<usize> {
    (0..v.len())
        .filter(|&i| !pinned[i])
        .max_by(|&a, &b| v[a].abs().total_cmp(&v[b].abs()))
}

/// Euclidean norm.
pub(super) fn norm(v: &[f64]) -> f64 {
    v.iter().map(|a| a * a).sum::<f64>().sqrt()
}

/// Cosine of the angle between `a` and `b`; `None` when either is zero.
pub(super) fn cosine(a: &[f64], b: &[f64]) -> Option<f64> {
    let dot: f64 = a.iter().zip(b).map(|(u, v)| u * v).sum();
    let (na, nb) = (norm(a), norm(b));
    (na > 0.0 && nb > 0.0).then(|| dot / (na * nb))
}

/// A crawl along a valley: the last four accepted points (`trail`, with their objective; the
/// last is the current iterate) make three displacements that point the same way (pairwise
/// cosine above 0.9) at a steady pace (within a factor of two). The leading variable is sent
/// to where the objective along the crawl says the valley bottoms out: the vertex of the
/// parabola through the objective at the last three points (as a function of that variable)
/// when it is convex and lies ahead inside the box, else the bound ahead — unless a jump to
/// that bound already failed (`failed`). Only a target more than four such steps away counts.
/// Returns the straight-line extrapolation that puts the leading variable there (clamped into
/// the box) and its index.
pub(super) fn valley_jump(
    trail: &[(Vec<f64>, f64)],
    pinned: &[bool],
    failed: &[(usize, f64)],
) -> Option<(Vec<f64>, usize)> {
    if trail.len() < 4 {
        return None;
    }
    let crawl: Vec<Vec<f64>> = trail
        .windows(2)
        .map(|w| w[1].0.iter().zip(&w[0].0).map(|(a, b)| a - b).collect())
        .collect();
    let x = &trail[trail.len() - 1].0;
    for a in 0..crawl.len() {
        for b in a + 1..crawl.len() {
            if !cosine(&crawl[a], &crawl[b]).is_some_and(|c| c > 0.9) {
                return None;
            }
        }
    }
    // A crawl keeps its pace; steps that shrink geometrically are Newton converging.
    let sizes: Vec<f64> = crawl.iter().map(|c| norm(c)).collect();
    let (smin, smax) = sizes
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &v| (a.min(v), b.max(v)));
    if smax > 2.0 * smin {
        return None;
    }
    let n = crawl.len() as f64;
    let mean: Vec<f64> = (0..x.len())
        .map(|i| crawl.iter().map(|c| c[i]).sum::<f64>() / n)
        .collect();
    let lead = leading(&mean, pinned)?;
    let ahead = mean[lead].signum();
    let mut target = ahead;
    if let [.., (x1, f1), (x2, f2), (x3, f3)] = trail {
        let (t1, t2, t3) = (x1[lead], x2[lead], x3[lead]);
        if (t2 - t1) * ahead > 0.0 && (t3 - t2) * ahead > 0.0 {
            if let Some(vertex) = parabola_vertex([(t1, *f1), (t2, *f2), (t3, *f3)]) {
                if (vertex - x[lead]) * ahead > 0.0 && vertex.abs() < 1.0 {
                    target = vertex;
                }
            }
        }
    }
    if target.abs() == 1.0 && failed.contains(&(lead, target)) {
        return None;
    }
    let t = (target - x[lead]) / mean[lead];
    if !(t.is_finite() && t > 4.0) {
        return None;
    }
    let mut xj: Vec<f64> = x
        .iter()
        .zip(&mean)
        .map(|(xi, di)| (xi + t * di).clamp(-1.0, 1.0))
        .collect();
    xj[lead] = target;
    Some((xj, lead))
}

/// The vertex of the parabola `f = a (t - v)^2 + c` through three points (divided
/// differences), if it opens upwards.
pub(super) fn parabola_vertex([(t1, f1), (t2, f2), (t3, f3)]: [(f64, f64); 3]) -> Option<f64> {
    let s1 = (f2 - f1) / (t2 - t1);
    let s2 = (f3 - f2) / (t3 - t2);
    let curvature = (s2 - s1) / (t3 - t1);
    (curvature > 0.0).then(|| 0.5 * (t1 + t2) - s1 / (2.0 * curvature))
}

/// Where the valley floor bottoms out along variable `lead`, from the last three floor points
/// (answers of sub-solves with `lead` pinned) if they step the same way and keep falling: the
/// vertex of the parabola through their objectives (beyond the last, inside the box, at most
/// eight of the last spacings on), the other variables extrapolated along the last chord. A
/// weak valley's floor is nearly quadratic over such a stretch, so one more pinned sub-solve
/// there replaces a crawl of several.
pub(super) fn floor_vertex(floor: &[(usize, Vec<f64>, f64)], lead: usize) -> Option<Vec<f64>> {
    let [.., (l1, x1, f1), (l2, x2, f2), (l3, x3, f3)] = floor else {
        return None;
    };
    if *l1 != lead || *l2 != lead || *l3 != lead || !(f3 < f2 && f2 < f1) {
        return None;
    }
    let (t1, t2, t3) = (x1[lead], x2[lead], x3[lead]);
    let ahead = (t3 - t2).signum();
    if (t2 - t1) * ahead <= 0.0 || t3 == t2 {
        return None;
    }
    let vertex = parabola_vertex([(t1, *f1), (t2, *f2), (t3, *f3)])?;
    let k = (vertex - t3) / (t3 - t2);
    if !(k > 0.0 && k <= 8.0 && vertex.abs() < 1.0) {
        return None;
    }
    let mut xv: Vec<f64> = x3
        .iter()
        .zip(x2)
        .map(|(a, b)| (a + k * (a - b)).clamp(-1.0, 1.0))
        .collect();
    xv[lead] = vertex;
    Some(xv)
}

/// A rejected long step (its leading variable, the largest component, moves at least a tenth
/// of the box): along a curved valley the straight step leaves the valley floor, so its end is
/// kept only for the leading variable, which is pinned while the rest are re-solved. Two
/// places to pin it, tried in this order: the bound the step heads for (a weak valley often
/// runs all the way to it, and one sub-solve there replaces a crawl of several), then the
/// step's own end.
pub(super) fn valley_step(x: &[f64], step: &[f64], pinned: &[bool]) -> Vec<(Vec<f64>, usize)> {
    let Some(lead) = leading(step, pinned) else {
        return vec![];
    };
    if step[lead].abs() < 0.1 {
        return vec![];
    }
    let end: Vec<f64> = x
        .iter()
        .zip(step)
        .map(|(a, b)| (a + b).clamp(-1.0, 1.0))
        .collect();
    let mut out = Vec::new();
    let bound = step[lead].signum();
    if end[lead] != bound {
        // Along the step's line (the valley's tangent) to where the leading variable hits it.
        let t = (bound - x[lead]) / step[lead];
        let mut at_bound: Vec<f64> = x
            .iter()
            .zip(step)
            .map(|(a, b)| (a + t * b).clamp(-1.0, 1.0))
            .collect();
        at_bound[lead] = bound;
        out.push((at_bound, lead));
    }
    out.push((end, lead));
    out
}

impl State<'_> {
    /// Pattern move: when two accepted steps in a row point the same way, the iterate is
    /// creeping along a curved valley the local model cannot see; try doubling the step along
    /// it while the objective keeps falling (one evaluation per try).
    pub(super) fn pattern_move(&mut self, step: &[f64]) {
        let Some(prev) = &self.last_step else {
            return;
        };
        if !cosine(prev, step).is_some_and(|c| c > 0.95) {
            return;
        }
        let mut scale = 1.0;
        loop {
            scale *= 2.0;
            let probe: Vec<f64> = self
                .x
                .iter()
                .zip(step)
                .map(|(xi, si)| (xi + scale * si).clamp(-1.0, 1.0))
                .collect();
            let fp = self.problem.value(&probe);
            if fp < self.f && scale < 1e6 {
                self.x = probe;
                self.f = fp;
                self.expect_last = false;
            } else {
                break;
            }
        }
    }

    /// Valley jumps after an iteration (its `step`, whether it was `accepted`, the decrease
    /// the model `predicted`): after a steady crawl, or when a rejected step ran its leading
    /// variable onto a bound (the valley leads there but curves away from the straight step).
    /// Only once the strong directions have converged (the model promises little): earlier, a
    /// rejected long step is ordinary, and a greedy jump can change basin. Each jump is a
    /// pinned sub-solve of at most 50 iterations (its iterations join this solve's record),
    /// taken when lower; three taken along one variable lead straight to the floor's vertex.
    pub(super) fn valley_jumps(&mut self, accepted: bool, step: &[f64], predicted: f64) {
        let jumps_to: Vec<(Vec<f64>, usize)> = if !self.jumps
            || self.jumps_left == 0
            || self.mode == Subproblem::Cone
            || self.majorize
            || predicted > VALLEY_PHASE * self.f.abs()
        {
            vec![]
        } else if accepted {
            valley_jump(&self.trail, self.pinned, &self.failed)
                .into_iter()
                .collect()
        } else {
            valley_step(&self.x, step, self.pinned)
                .into_iter()
                .filter(|(xj, lead)| !self.failed.contains(&(*lead, xj[*lead])))
                .collect()
        };
        if !jumps_to.is_empty() {
            self.jumps_left -= 1;
            self.trail.clear();
        }
        let mut queue: VecDeque<(Vec<f64>, usize, bool)> =
            jumps_to.into_iter().map(|(xj, lead)| (xj, lead, false)).collect();
        while let Some((xj, lead, from_floor)) = queue.pop_front() {
            let target = (lead, xj[lead]);
            let mut pin2 = self.pinned.to_vec();
            pin2[lead] = true;
            let sub_settings = Settings {
                max_iterations: 50,
                initial_damping: 1e-6,
                ..self.settings.clone()
            };
            let (sub, sub_model, sub_kinks) = solve_pinned(self.problem, &sub_settings, xj, &pin2, false);
            self.iterations.extend(sub.iterations.iter().cloned());
            if sub.objective_final < self.f {
                self.x = sub.x;
                self.f = sub.objective_final;
                // (At the sub-solve's answer, like its last model.)
                self.end_at_x = sub
                    .r_factor
                    .zip(sub.distances)
                    .map(|(r_factor, distances)| AtSolution { r_factor, distances });
                self.expect_last = false;
                // The sub-solve's last model is at its answer and covers every variable
                // (pinning only closes the box): no need to build it again.
                self.model_cache = if sub_kinks == self.use_kinks && !self.majorize && !self.curved {
                    sub_model
                } else {
                    None
                };
                self.cone_cache = None;
                self.last_step = None;
                self.damping.after_jump();
                self.history.push(self.f);
                // Three such floor points along one variable: straight to the parabola's vertex.
                self.floor.push((lead, self.x.clone(), self.f));
                queue.clear();
                if !from_floor {
                    queue.extend(floor_vertex(&self.floor, lead).map(|xv| (xv, lead, true)));
                }
                continue;
            }
            if target.1.abs() == 1.0 && !from_floor {
                self.failed.push(target);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn three_floor_points_lead_to_the_parabolas_vertex() {
        // Floor points along variable 0 at t = -0.9, -0.7, -0.5, f = (t - 0.3)^2, variable 1
        // following as 0.1 + 0.5 t: the vertex t = 0.3, variable 1 extrapolated to 0.25.
        let point = |t: f64| (0, vec![t, 0.1 + 0.5 * t], (t - 0.3) * (t - 0.3));
        let floor = vec![point(-0.9), point(-0.7), point(-0.5)];
        let v = floor_vertex(&floor, 0).expect("a vertex ahead");
        assert!((v[0] - 0.3).abs() < 1e-12 && (v[1] - 0.25).abs() < 1e-12, "{v:?}");
        // Two points only, another variable's floor, a rise, a turn, a vertex behind, past the
        // bound, or too far ahead: no jump.
        assert!(floor_vertex(&floor[1..], 0).is_none());
        assert!(floor_vertex(&floor, 1).is_none());
        let mut rising = floor.clone();
        rising[2].2 = rising[1].2 + 1e-3;
        assert!(floor_vertex(&rising, 0).is_none());
        let turn = vec![point(-0.9), point(-0.5), point(-0.7)];
        assert!(floor_vertex(&turn, 0).is_none());
        let behind = vec![point(0.5), point(0.7), point(0.9)];
        assert!(floor_vertex(&behind, 0).is_none());
        let far = |t: f64| (0, vec![t, 0.0], (t - 1.5) * (t - 1.5));
        assert!(floor_vertex(&[far(-0.9), far(-0.7), far(-0.5)], 0).is_none());
        let slow = |t: f64| (0, vec![t, 0.0], (t - 0.9) * (t - 0.9));
        assert!(floor_vertex(&[slow(-0.9), slow(-0.85), slow(-0.8)], 0).is_none());
    }

    /// A steady crawl of variable 0 from -0.8 upwards, 0.02 a step, with variable 1 following:
    /// four accepted points with their objective.
    fn crawl_along(f: impl Fn(f64) -> f64) -> Vec<(Vec<f64>, f64)> {
        (0..4)
            .map(|k| vec![-0.8 + 0.02 * k as f64, 0.1 + 0.001 * k as f64])
            .map(|x| {
                let v = f(x[0]);
                (x, v)
            })
            .collect()
    }

    #[test]
    fn a_crawl_jumps_to_the_valley_bottom_or_the_bound() {
        let pinned = [false, false];
        // Convex along the crawl with its bottom at 0.3: jump there, the follower extrapolated.
        let trail = crawl_along(|t| (t - 0.3).powi(2));
        let (xj, lead) = valley_jump(&trail, &pinned, &[]).expect("a jump");
        assert_eq!(lead, 0);
        assert!((xj[0] - 0.3).abs() < 1e-9, "{xj:?}");
        assert!((xj[1] - (0.103 + 0.05 * (0.3 + 0.74))).abs() < 1e-9, "{xj:?}");
        // Still falling at the bound: the bound; once a jump there failed, no jump.
        let trail = crawl_along(|t| (t - 3.0).powi(2));
        let (xj, _) = valley_jump(&trail, &pinned, &[]).expect("a jump");
        assert_eq!(xj[0], 1.0);
        assert!(valley_jump(&trail, &pinned, &[(0, 1.0)]).is_none());
        // The bottom just ahead (fewer than four steps): keep stepping.
        let trail = crawl_along(|t| (t + 0.7).powi(2));
        assert!(valley_jump(&trail, &pinned, &[]).is_none());
        // A pinned leader does not lead.
        let trail = crawl_along(|t| (t - 0.3).powi(2));
        let (_, lead) = valley_jump(&trail, &[true, false], &[]).expect("a jump");
        assert_eq!(lead, 1);
    }
}
