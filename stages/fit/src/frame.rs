//! The tracker frame and the checks that keep a fit honest about its data.
//!
//! Observations in the `measurement` frame hold positions in the measuring instrument's own
//! frame (a mocap system metres away from the robot, turned any way); where the robot's base
//! sits in it is unknown. [`register`] finds it in closed form before any iteration
//! ([`dhcal_core::registration::register_chain`]: global over rotations, so no starting guess),
//! together with the measured point on the last link, and expresses the points in the model's
//! own frame; the fit then runs there as on base-frame data, with the base pose and the tool
//! point free about the registration ([`measurement_options`]), and [`to_measurement_frame`]
//! puts the calibrated model back into the instrument's frame. Fitting about the registration
//! rather than about the model's own base keeps the base angles far from the roll/pitch/yaw
//! singularity whatever the instrument's orientation, and makes a rotated or translated copy of
//! a data set give the same calibrated chain.
//!
//! [`plausibility`] refuses data that cannot be what the model describes (positions in mm read
//! as metres, a chain that cannot reach the points), and [`outliers`] names the points whose
//! residual is far beyond the data's robust scale.

use dhcal_core::observations::Frame;
use dhcal_core::point_table::PointTable;
use dhcal_core::registration::{register_chain, ChainRegistration};
use dhcal_core::robot::rpy_matrix;
use dhcal_core::{Error, Kinematics, Result, Robot};
use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::Serialize;

use crate::fit_report::ErrorStats;

/// The registration as `fit.json` reports it.
#[derive(Debug, Clone, Serialize)]
pub struct RegistrationReport {
    /// How it was found.
    pub method: &'static str,
    /// The nominal model's base placement in the instrument's frame, as registered.
    pub base_xyz_m: [f64; 3],
    pub base_rpy_deg: [f64; 3],
    /// The measured point on the last link, as registered (m).
    pub tool_xyz_m: [f64; 3],
    pub iterations: usize,
    /// Distances of the measured points from the registered nominal model: what registration
    /// alone achieves, before any DH parameter moves.
    pub error: ErrorStats,
}

/// Observations taken into the model's frame by a registration.
pub struct Registered {
    /// The nominal model with the registered tool point (its base as it was).
    pub robot: Robot,
    /// The points in the model's frame (`frame` base).
    pub points: PointTable,
    pub registration: ChainRegistration,
    pub report: RegistrationReport,
}

/// Points at most this many are used to judge plausibility (evenly spread).
const PLAUSIBILITY_POINTS: usize = 4096;

/// Refuse data the model cannot describe: revolute joint values that look like degrees, and
/// measured positions whose spread is orders of magnitude from the model's over the same poses
/// (millimetres read as metres, or the other way). `model` are the nominal model's points for
/// the same poses (in any frame: only spreads are compared).
pub fn plausibility(
    nominal: &Robot,
    points: &PointTable,
    model: &[Vector3<f64>],
    measured: &[Vector3<f64>],
) -> Result<()> {
    let revolute: Vec<usize> = nominal
        .links
        .iter()
        .filter(|l| l.joint != dhcal_core::JointKind::Fixed)
        .enumerate()
        .filter(|(_, l)| {
            l.joint == dhcal_core::JointKind::Revolute
                && l.limits
                    .is_none_or(|[lo, hi]| hi - lo < 4.0 * std::f64::consts::PI)
        })
        .map(|(k, _)| k)
        .collect();
    let dof = points.dof();
    for &k in &revolute {
        let (i, q) =
            (0..points.len())
                .map(|i| (i, points.joints()[i * dof + k]))
                .fold(
                    (0, 0.0f64),
                    |best, (i, q)| if q.abs() > best.1.abs() { (i, q) } else { best },
                );
        if q.abs() > 3.0 * std::f64::consts::PI {
            return Err(Error::input(
                "",
                format!("field points[{i}].joints_rad[{k}] (id {:?})", points.id(i)),
                format!(
                    "{q} rad is {:.0} turns of a revolute joint: the joint values look like degrees; \
                     expected radians (joints_rad)",
                    q.abs() / std::f64::consts::TAU
                ),
            ));
        }
    }
    if let Some(why) = dhcal_core::stats::scale_mismatch(model, measured) {
        return Err(Error::input("", "field points[*].position_m", why));
    }
    Ok(())
}

/// Nominal model points (base frame) and measured positions of an even subsample of at most
/// `PLAUSIBILITY_POINTS` points.
pub fn sample_points(nominal: &Robot, points: &PointTable) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
    let stride = points.len().div_ceil(PLAUSIBILITY_POINTS).max(1);
    let kin = Kinematics::new(nominal);
    (0..points.len())
        .step_by(stride)
        .map(|i| (kin.position(points.joints_of(i)), points.positions()[i]))
        .unzip()
}

/// Register the nominal chain onto measurement-frame points (see the module doc).
pub fn register(nominal: &Robot, points: &PointTable) -> Result<Registered> {
    debug_assert_eq!(points.frame(), Frame::Measurement);
    let mut bare = nominal.clone();
    bare.tool = Vector3::zeros();
    let kin = Kinematics::new(&bare);
    let frames: Vec<(Matrix3<f64>, Vector3<f64>)> = (0..points.len())
        .map(|i| {
            let m = kin.transform(points.joints_of(i));
            (
                m.fixed_view::<3, 3>(0, 0).into_owned(),
                m.fixed_view::<3, 1>(0, 3).into_owned(),
            )
        })
        .collect();
    let measured: &[Vector3<f64>] = points.positions();
    if let Some(i) = measured.iter().position(|x| !x.norm_squared().is_finite()) {
        return Err(Error::input(
            "",
            format!("field points[{i}].position_m (id {:?})", points.id(i)),
            format!(
                "its distance from the instrument's origin is not a finite number (position {:?} m): \
                 expected a position in metres",
                measured[i].as_slice()
            ),
        ));
    }
    let model: Vec<Vector3<f64>> = frames.iter().map(|(r, o)| o + r * nominal.tool).collect();
    plausibility(nominal, points, &model, measured)?;
    let reg = register_chain(&frames, measured, nominal.tool).ok_or_else(|| {
        Error::input(
            "",
            "field points",
            "the measured positions are fewer than three or lie on one line: the robot's pose in \
             the measurement frame cannot be found; expected poses spread over the workspace",
        )
    })?;
    let mut robot = nominal.clone();
    robot.tool = reg.tool;
    robot.has_tool = true;
    let local = points.map_positions(Frame::Base, |x| reg.to_model(x));
    let kin = Kinematics::new(&robot);
    let d: Vec<f64> = (0..local.len())
        .map(|i| (kin.position(local.joints_of(i)) - local.positions()[i]).norm())
        .collect();
    let placed = to_measurement_frame(&robot, &reg);
    let report = RegistrationReport {
        method: "closed-form: Kabsch of the nominal chain's points onto the measured ones, \
                 alternated with the least-squares tool point",
        base_xyz_m: placed.base_xyz.into(),
        base_rpy_deg: placed.base_rpy.map(dhcal_core::robot::degrees_of).into(),
        tool_xyz_m: reg.tool.into(),
        iterations: reg.iterations,
        error: crate::fit_report::stats(&d),
    };
    Ok(Registered {
        robot,
        points: local,
        registration: reg,
        report,
    })
}

/// Bounds of the base pose about the registration (`--bound` flags, before the user's own): so
/// wide that they never bind after a closed-form registration, which is within millimetres.
pub const BASE_BOUNDS: [&str; 2] = ["base.*_m=1", "base.*_deg=45"];

/// Bound of the tool point about the registration's.
pub const TOOL_BOUND: &str = "tool.*_m=0.25";

/// The options of a measurement-frame fit: the base pose and the tool point free (unless a
/// `--fix` says otherwise; see [`dhcal_core::params::resolve_free`]) with wide bounds, the
/// user's bounds applied after these.
pub fn measurement_options(opts: &crate::FitOptions) -> crate::FitOptions {
    let mut o = opts.clone();
    o.free.splice(0..0, ["base.*".to_string(), "tool.*".to_string()]);
    o.bounds.splice(
        0..0,
        BASE_BOUNDS.iter().chain([&TOOL_BOUND]).map(|s| s.to_string()),
    );
    o
}

/// A model fitted in the registered frame, placed in the instrument's frame: its base becomes
/// the registration composed with its own base. (Its FK in the instrument's frame equals its
/// FK in the model's frame carried over by the registration, to rounding.)
pub fn to_measurement_frame(fitted: &Robot, reg: &ChainRegistration) -> Robot {
    let rot = reg.rotation * rpy_matrix(fitted.base_rpy);
    let xyz = reg.rotation * fitted.base_xyz + reg.translation;
    let (roll, pitch, yaw) = Rotation3::from_matrix_unchecked(rot).euler_angles();
    let mut out = fitted.clone();
    out.base_xyz = xyz;
    out.base_rpy = Vector3::new(roll, pitch, yaw);
    out.has_base = true;
    out
}

/// How the outliers were judged.
#[derive(Debug, Clone, Serialize)]
pub struct OutlierRule {
    pub rule: &'static str,
    /// The robust noise scale: median residual / 1.5382 (mm).
    pub robust_sigma_mm: f64,
    pub threshold_mm: f64,
}

/// Median of a residual of isotropic Gaussian noise of unit sigma in 3-D (the chi distribution
/// with three degrees of freedom).
const CHI3_MEDIAN: f64 = 1.538_172;

/// Residuals beyond this many robust sigmas are outliers: under Gaussian noise a distance above
/// 5 sigma has probability 2e-5 (chi with 3 d.o.f.), so a set of a thousand points flags one
/// honest point in fifty sets.
const OUTLIER_SIGMAS: f64 = 5.0;

/// The points whose residual distance (m) after the fit is beyond `OUTLIER_SIGMAS` times the
/// robust scale of all residuals, with the rule. Indices ascending. The scale is the median
/// distance over the chi-3 median (which a few gross errors do not move), corrected for the
/// `rank` parameters the fit spent: residuals of a fit are smaller than the noise by
/// `sqrt((3N - rank) / 3N)` on average, much so on small sets (TIAGo's 35 poses, 33 parameters).
pub fn outliers(after_m: &[f64], rank: usize) -> (Vec<usize>, OutlierRule) {
    // The median by selection, O(N): a million residuals are not sorted for one number.
    let mut v: Vec<f64> = after_m.to_vec();
    let n = v.len();
    let median = if n == 0 {
        0.0
    } else {
        let (_, &mut hi, _) = v.select_nth_unstable_by(n / 2, f64::total_cmp);
        if n % 2 == 1 {
            hi
        } else {
            let lo = v[..n / 2].iter().copied().fold(f64::NEG_INFINITY, f64::max);
            0.5 * (lo + hi)
        }
    };
    let m = 3 * after_m.len();
    let dof = if m > rank {
        (m as f64 / (m - rank) as f64).sqrt()
    } else {
        1.0
    };
    let sigma = median / CHI3_MEDIAN * dof;
    let threshold = OUTLIER_SIGMAS * sigma;
    let idx = if n >= 8 && sigma > 0.0 {
        (0..after_m.len()).filter(|&i| after_m[i] > threshold).collect()
    } else {
        vec![]
    };
    (
        idx,
        OutlierRule {
            rule: "residual distance > 5 x robust sigma, robust sigma = median distance / 1.5382 \
                   (the median of a 3-D Gaussian residual of unit sigma) x sqrt(3N / (3N - rank)) \
                   (the parameters the fit spent); not judged below 8 points",
            robust_sigma_mm: sigma * 1e3,
            threshold_mm: threshold * 1e3,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_gross_error_is_an_outlier_and_noise_is_not() {
        // Distances of unit-sigma 3-D noise, deterministic: a chi-3-like spread about 1.54.
        let mut d: Vec<f64> = (0..200)
            .map(|i| 0.4 + 2.4 * ((i as f64 * 0.618_034) % 1.0))
            .collect();
        let (none, rule) = outliers(&d, 0);
        assert!(none.is_empty(), "{none:?}");
        assert!((rule.robust_sigma_mm / 1e3 - 1.6 / CHI3_MEDIAN).abs() < 0.05);
        d[17] = 40.0;
        let (one, _) = outliers(&d, 0);
        assert_eq!(one, [17]);
        // Spent parameters widen the scale: 3N = 600 equations, 450 parameters -> x2.
        let (_, wide) = outliers(&d, 450);
        assert!((wide.robust_sigma_mm / rule.robust_sigma_mm - 2.0).abs() < 1e-9);
        assert_eq!(one, [17]);
    }
}
