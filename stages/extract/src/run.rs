//! `dhcal-extract --run`: one closed-loop run as `dhcal.run/1`. The run's recording follows the
//! protocol of `dhcal_core::session::ClosedLoop`, so its joint dwells are, in order, the
//! `pose_cycles x points` pose visits and then, per trajectory, the dwell before the first
//! traverse and one after each (two per cycle when the trajectory is not closed: one at its
//! end, one back at its start). Every pose dwell is checked against the setpoint it executed
//! (the nominal model's position of the dwell's mean joints against that of the commanded
//! joints, within the session's pair tolerance); a dwell too many or too few is an error naming
//! the counts, except that the rest at either end of the recording (a dwell touching its first
//! or last sample) is dropped when that makes the counts agree. The end-effector marker gives
//! the attained position of each visit (averaged over the trimmed dwell) and the executed path
//! of each traverse (every frame between the dwells).

use std::path::Path;

use dhcal_core::artefact;
use dhcal_core::cavities::{self, Cavities};
use dhcal_core::closed_loop::{is_closed, PathRun, PoseVisit, RunDoc, Traverse, RUN_SCHEMA};
use dhcal_core::session::{Session, Use};
use dhcal_core::setpoints::{SetpointsDoc, SETPOINTS_SCHEMA};
use dhcal_core::{Error, Kinematics, Result};
use serde_json::json;

use crate::{provenance, read_marker, round_nano, say_dropped, visits, DwellSource, JointLog};

/// The files of one run's extraction.
pub struct RunInputs<'a> {
    pub session: &'a Path,
    pub run: &'a str,
    pub robot: &'a Path,
    pub setpoints: &'a Path,
    pub joints: &'a Path,
    pub cavities: &'a Path,
    pub mocap: &'a Path,
}

/// Extract one closed-loop run into `output`.
pub fn run_closed_loop(inp: &RunInputs, output: &Path) -> Result<()> {
    artefact::check_output_not_input(
        output,
        &[
            inp.session,
            inp.robot,
            inp.setpoints,
            inp.joints,
            inp.cavities,
            inp.mocap,
        ],
    )?;
    let session = Session::read(inp.session)?;
    let sfile = inp.session.display().to_string();
    let (cl, run) = session.closed_loop_run(&sfile, inp.run)?;
    let robot = artefact::read_robot(inp.robot)?;
    let kin = Kinematics::new(&robot);
    let spfile = inp.setpoints.display().to_string();
    let sp: SetpointsDoc = artefact::read_json(inp.setpoints, SETPOINTS_SCHEMA)?;
    let dof = robot.dof();
    for (i, p) in sp.points.iter().enumerate() {
        if p.joints_rad.len() != dof || p.id.is_none() {
            return Err(Error::input(
                &spfile,
                format!("field points[{i}]"),
                format!("expected an id and {dof} joint values in joints_rad"),
            ));
        }
    }
    for (i, t) in sp.trajectories.iter().enumerate() {
        if t.samples.len() < 2 || t.samples.iter().any(|s| s.joints_rad.len() != dof) {
            return Err(Error::input(
                &spfile,
                format!("field trajectories[{i}].samples"),
                format!("expected at least two samples of {dof} joint values"),
            ));
        }
    }
    if !sp.trajectories.is_empty() && cl.path_cycles < 2 {
        return Err(Error::input(
            &sfile,
            "field closed_loop.path_cycles",
            format!(
                "expected at least 2 cycles for the trajectories of {spfile}, got {}",
                cl.path_cycles
            ),
        ));
    }
    let cav: Cavities = artefact::read_json(inp.cavities, cavities::SCHEMA)?;
    let cfile = inp.cavities.display().to_string();
    let settings = &session.extract;
    let log = JointLog::read(inp.joints, &robot, settings)?;

    // The dwells the protocol makes, in order.
    let pose_dwells = cl.pose_cycles * sp.points.len();
    let path_dwells: Vec<usize> = sp
        .trajectories
        .iter()
        .map(|t| {
            let (a, b) = (&t.samples[0].target_m, &t.samples[t.samples.len() - 1].target_m);
            if is_closed(a, b) {
                cl.path_cycles + 1
            } else {
                2 * cl.path_cycles
            }
        })
        .collect();
    let expected = pose_dwells + path_dwells.iter().sum::<usize>();
    let (dwells, joint_note) = visits(
        &log.dwells,
        expected,
        &DwellSource {
            file: &log.file,
            place: "dwells",
            noun: "dwell",
            clock: "encoder clock",
        },
        || format!("closed-loop run {:?} makes {expected}", run.name),
        || {
            format!(
                "found {} dwells but closed-loop run {:?} makes {expected} ({} cycles x {} poses, then {} for \
                 the trajectories); thresholds: {} rad/s for at least {} s",
                log.dwells.len(),
                run.name,
                cl.pose_cycles,
                sp.points.len(),
                expected - pose_dwells,
                settings.max_joint_speed_rad_s,
                settings.min_dwell_s
            )
        },
    )?;
    let marker = read_marker(
        inp.mocap,
        &session,
        &cav,
        &cfile,
        settings,
        dwells,
        Use::Verification,
    );
    let marker_note = marker.as_ref().ok().and_then(|m| m.as_ref()?.edge_note.clone());
    say_dropped(
        &format!("closed-loop run {:?}", run.name),
        joint_note,
        marker_note,
    );
    let marker = marker?.expect("a verification-use marker track is never absent");
    let mfile = inp.mocap.display().to_string();

    let mut poses = Vec::with_capacity(pose_dwells);
    for (k, d) in dwells[..pose_dwells].iter().enumerate() {
        let target = &sp.points[k % sp.points.len()];
        let id = target.id.clone().expect("checked");
        let (q, _, _) = log.dwell_mean(k, d, settings.trim_s)?;
        let off = (kin.position(&q) - kin.position(&target.joints_rad)).norm();
        if off > settings.pair_tolerance_m {
            return Err(Error::input(
                &log.file,
                format!("dwell {} at {:.2}-{:.2} s (encoder clock)", k + 1, d.t0, d.t1),
                format!(
                    "the joints are {:.1} mm (nominal model) from the setpoint of pose {id:?}, more than the tolerance \
                     of {:.1} mm: does the recording follow the closed-loop protocol?",
                    off * 1e3,
                    settings.pair_tolerance_m * 1e3
                ),
            ));
        }
        let frames = marker.dwell_frames(d, k, settings.trim_s, &session.markers.end_effector, &mfile)?;
        let n = frames.len() as f64;
        let mean = frames.iter().fold([0.0; 3], |a, f| {
            [a[0] + f[0] / n, a[1] + f[1] / n, a[2] + f[2] / n]
        });
        poses.push(PoseVisit {
            id,
            cycle: k / sp.points.len() + 1,
            commanded_m: target.target_m,
            attained_m: mean.map(round_nano),
            frames: frames.len(),
            joints_rad: q.iter().map(|v| round_nano(*v)).collect(),
            dwell_s: [round_nano(d.t0), round_nano(d.t1)],
        });
    }

    let mut paths = Vec::new();
    let mut next = pose_dwells;
    for (t, &count) in sp.trajectories.iter().zip(&path_dwells) {
        let ds = &dwells[next..next + count];
        next += count;
        let step = if count == cl.path_cycles + 1 { 1 } else { 2 };
        let mut traverses = Vec::new();
        for c in 0..cl.path_cycles {
            let (before, after) = (&ds[c * step], &ds[c * step + 1]);
            let range = marker.range(before.t1, after.t0);
            let mut time_s = Vec::new();
            let mut executed_m = Vec::new();
            for i in range {
                if let Some(p) = marker.pos[i] {
                    time_s.push(round_nano(marker.times[i] + marker.offset_s - before.t1));
                    executed_m.push(p.map(round_nano).into());
                }
            }
            if executed_m.len() < 3 {
                return Err(Error::input(
                    &mfile,
                    format!(
                        "marker {} during traverse {} of trajectory {:?}",
                        session.markers.end_effector,
                        c + 1,
                        t.id
                    ),
                    format!("seen in {} frames; expected at least 3", executed_m.len()),
                ));
            }
            traverses.push(Traverse {
                cycle: c + 1,
                start_s: round_nano(before.t1),
                time_s,
                executed_m,
            });
        }
        paths.push(PathRun {
            id: t.id.clone(),
            commanded_time_s: t.samples.iter().map(|s| s.time_s.unwrap_or(0.0)).collect(),
            commanded_m: t.samples.iter().map(|s| s.target_m).collect(),
            traverses,
        });
    }

    let (mut prov, mut params) = provenance(
        &[
            ("session", inp.session),
            ("robot", inp.robot),
            ("setpoints", inp.setpoints),
            ("joints", inp.joints),
            ("cavities", inp.cavities),
            ("mocap", inp.mocap),
        ],
        settings,
    )?;
    params["run"] = json!(run.name);
    params["pose_cycles"] = json!(cl.pose_cycles);
    params["path_cycles"] = json!(cl.path_cycles);
    params["clock_offset_s"] = json!(round_nano(marker.offset_s));
    prov.parameters = params;
    let doc = RunDoc {
        schema: RUN_SCHEMA.into(),
        run: run.name.clone(),
        model: run.model.clone(),
        poses,
        paths,
        provenance: prov,
    };
    artefact::write_json_atomic(output, &doc)
}
