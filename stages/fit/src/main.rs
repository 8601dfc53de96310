//! `dhcal-fit`: flags and files only; the identification itself is in the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, ValueEnum};
use dhcal_core::artefact::{self, Provenance};
use dhcal_core::cli;
use dhcal_core::observations::Frame;
use dhcal_core::{Error, Result};
use dhcal_fit::{FitOptions, Objective, Settings, Status, Subproblem};

#[derive(Clone, Copy, ValueEnum)]
enum ObjectiveArg {
    /// E = sum_j |r_j| (m), the paper's Eq. 4.
    SumNorm,
    /// sum_j |r_j|^2 (m^2).
    LeastSquares,
    /// Huber loss of |r_j| with threshold --huber-delta-m.
    Huber,
}

#[derive(Clone, Copy, ValueEnum)]
enum SubproblemArg {
    /// Box QP steps on the quadratic model, as `quadratic` (Gauss-Newton for least squares,
    /// Newton on the loss for sum-norm and Huber); with sum-norm, once a point sits at (or next
    /// to) its kink |r| = 0, those points are treated exactly, as small cones. The N-cone
    /// program is never used here (its fallback is off in dhcal-fit; see `cone`).
    Auto,
    /// Box QP on the quadratic model: P variables whatever N (fast); no exact kink points.
    Quadratic,
    /// Exact linearised objective as a second-order cone program (N cones).
    Cone,
}

/// Identify DH deviations from static poses under box bounds (the paper's Eq. 4).
///
/// Observations in the "measurement" frame (positions in a tracker's own frame) are first
/// registered in closed form (the robot's base pose in that frame and the tool point, global over
/// rotations); the base pose and the tool point are then fitted about that registration with the
/// DH set, and the calibrated model's base is the robot's pose in the tracker's frame.
#[derive(Parser)]
#[command(name = "dhcal-fit", version, about, long_about = None)]
struct Args {
    /// Nominal model, dhcal.robot/1 JSON.
    #[arg(long, value_name = "FILE")]
    robot: PathBuf,
    /// Calibration points, dhcal.observations/1 JSON (`-` = stdin).
    #[arg(long, value_name = "FILE")]
    observations: PathBuf,
    /// Calibrated model to write, dhcal.robot/1 JSON (`-` = stdout).
    #[arg(long, value_name = "FILE")]
    output: PathBuf,
    /// Fit report to write, dhcal.fit/1 JSON.
    #[arg(long, value_name = "FILE")]
    report: Option<PathBuf>,
    /// Objective to minimise.
    #[arg(long, value_enum, default_value = "sum-norm")]
    objective: ObjectiveArg,
    /// Huber threshold in metres (with --objective huber).
    #[arg(long, value_name = "M", default_value_t = 0.001, value_parser = cli::finite_positive)]
    huber_delta_m: f64,
    /// Also fit these parameters (names or globs: j2.d_m, j1.*, base.*, tool.*, and the joint
    /// model's '*.backlash_deg', '*.compliance_deg_per_nm'). Default free set: d, a, alpha of
    /// every link and theta of every moving link.
    #[arg(long, value_name = "PATTERN", value_delimiter = ',')]
    free: Vec<String>,
    /// Hold these parameters at nominal (names or globs). Where both match, --free beats a glob
    /// here (`--fix '*' --free 'base.*'` fits the base alone) and an exact name here beats a
    /// glob in --free.
    #[arg(long, value_name = "PATTERN", value_delimiter = ',')]
    fix: Vec<String>,
    /// Box bound KEY=VALUE, in the key's unit: a field (d_m=0.005, theta_deg=2, a_m=0.005,
    /// alpha_deg=2 are the defaults; x_m, y_m, z_m default 0.05; roll/pitch/yaw_deg 5;
    /// backlash_deg 1 and compliance_deg_per_nm 0.1, both from 0 up) or a parameter name or
    /// glob (j1.d_m=0.001). Repeatable.
    #[arg(long, value_name = "KEY=VALUE")]
    bound: Vec<String>,
    /// Report whether the mean error after the fit is at most this (m): the paper's E <= k a.
    #[arg(long, value_name = "M", value_parser = cli::finite_positive)]
    target_mean_error_m: Option<f64>,
    /// Fit once, then again without the points the first fit names as outliers (residual above
    /// 5 robust sigmas); fit.json records the ids left out (`rejected`).
    #[arg(long)]
    reject_outliers: bool,
    /// Let unidentifiable parameters move instead of holding them at nominal (not advised).
    #[arg(long)]
    keep_unidentifiable: bool,
    /// Convex subproblem of each SCP iteration (auto: quadratic box-QP steps, kink points of
    /// sum-norm as exact small cones; it never switches to the N-cone program).
    #[arg(long, value_enum, default_value = "auto")]
    subproblem: SubproblemArg,
    /// Maximum SCP iterations (per identifiability round).
    #[arg(long, default_value_t = 1000, value_parser = cli::at_least(0))]
    max_iterations: usize,
    /// Stop when the predicted decrease is below this fraction of the objective.
    #[arg(long, default_value_t = 1e-13, value_parser = cli::finite_nonneg)]
    ftol: f64,
    /// No notes on stderr.
    #[arg(long, short)]
    quiet: bool,
}

fn main() -> ExitCode {
    dhcal_core::cli::run("dhcal-fit", || {
        let args = Args::parse();
        run(args)
    })
}

/// A length flag's value must be a positive finite number of metres.
fn check_positive_m(flag: &str, v: f64, what: &str) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::usage(format!(
            "{flag} {v}: expected a positive finite number of metres ({what})"
        )))
    }
}

/// `v` (mm) to 4 significant digits in fixed notation: 165.9, 0.5000, 0.000001000.
fn mm_4_significant(v: f64) -> String {
    let digits = if v.is_finite() && v != 0.0 {
        (3 - v.abs().log10().floor() as i32).clamp(0, 15) as usize
    } else {
        4
    };
    format!("{v:.digits$}")
}

fn run(args: Args) -> Result<()> {
    // The one place the trace switch is read: it reaches the library as `Settings::trace`.
    let trace = std::env::var_os("DHCAL_DEBUG").is_some();
    check_positive_m(
        "--huber-delta-m",
        args.huber_delta_m,
        "the Huber threshold, e.g. 0.001",
    )?;
    if let Some(t) = args.target_mean_error_m {
        check_positive_m("--target-mean-error-m", t, "the mean error to reach, e.g. 0.0005")?;
    }
    let mut inputs = vec![args.robot.as_path(), args.observations.as_path()];
    artefact::check_output_not_input(&args.output, &inputs)?;
    if let Some(r) = &args.report {
        artefact::check_output_not_input(r, &inputs)?;
        if r == &args.output {
            return Err(Error::usage("--report and --output must be different files"));
        }
    }
    inputs.clear();
    let robot_bytes = artefact::read_input(&args.robot)?;
    let robot_doc = artefact::decode_json(
        &args.robot.display().to_string(),
        &robot_bytes,
        dhcal_core::robot::SCHEMA,
    )?;
    let robot = dhcal_core::Robot::from_doc(robot_doc, &args.robot.display().to_string())?;
    // (Its sha256 is begun on the other core while it is read, finished while fit.json is
    // written: the decode and the fit have both cores to themselves.)
    let (obs_bytes, obs_digest) = artefact::read_input_large_hashing(&args.observations)?;
    let obs_bytes = std::sync::Arc::new(obs_bytes);
    if trace {
        eprintln!(
            "observations hashed while read: {} of {} bytes",
            obs_digest.hashed(),
            obs_bytes.len()
        );
    }
    // The fit needs only the contract's fields of each point, as columns.
    let obs = dhcal_core::observations::decode_table(
        &args.observations.display().to_string(),
        &obs_bytes,
        robot.dof(),
    )?;
    // (The library refuses this too, but without the file: it does not know it.)
    if obs.is_empty() {
        return Err(Error::input(
            &args.observations,
            "field points",
            "no observation points to fit (expected at least one)",
        ));
    }
    if !args.quiet {
        // (A bound's key is a field, a name or a glob: the part before `=`.)
        let bound_keys: Vec<String> = args
            .bound
            .iter()
            .map(|b| b.split_once('=').map_or(b.as_str(), |(k, _)| k).to_string())
            .collect();
        for (flag, patterns) in [
            ("--free", &args.free),
            ("--fix", &args.fix),
            ("--bound", &bound_keys),
        ] {
            for n in dhcal_fit::problem::glob_clashes(&robot, patterns) {
                eprintln!("dhcal-fit: note: {flag} {n}");
            }
        }
    }
    let opts = FitOptions {
        objective: match args.objective {
            ObjectiveArg::SumNorm => Objective::SumNorm,
            ObjectiveArg::LeastSquares => Objective::LeastSquares,
            ObjectiveArg::Huber => Objective::Huber,
        },
        huber_delta_m: args.huber_delta_m,
        free: args.free.clone(),
        fix: args.fix.clone(),
        bounds: args.bound.clone(),
        hold_unidentifiable: !args.keep_unidentifiable,
        target_mean_error_m: args.target_mean_error_m,
        settings: Settings {
            subproblem: match args.subproblem {
                SubproblemArg::Auto => Subproblem::Auto,
                SubproblemArg::Quadratic => Subproblem::Quadratic,
                SubproblemArg::Cone => Subproblem::Cone,
            },
            max_iterations: args.max_iterations,
            ftol: args.ftol,
            trace,
            ..Settings::default()
        },
        ..FitOptions::default()
    };
    let in_file = |e: Error| e.in_file(&args.observations);
    // Tracker-frame points are registered first and fitted in the model's frame (see
    // dhcal_fit::frame); base-frame points are checked for plausibility as they are.
    let registered = match obs.frame() {
        Frame::Measurement => Some(dhcal_fit::frame::register(&robot, &obs).map_err(in_file)?),
        Frame::Base => {
            let (model, measured) = dhcal_fit::frame::sample_points(&robot, &obs);
            dhcal_fit::frame::plausibility(&robot, &obs, &model, &measured).map_err(in_file)?;
            None
        }
    };
    let opts = match &registered {
        Some(_) => dhcal_fit::frame::measurement_options(&opts),
        None => opts,
    };
    let (start, points) = match &registered {
        Some(r) => (&r.robot, &r.points),
        None => (&robot, &obs),
    };
    let mut fit = dhcal_fit::fit(start, points, &opts).map_err(in_file)?;
    // --reject-outliers: once more without the first fit's outliers.
    let kept;
    if args.reject_outliers && !fit.report.outliers.is_empty() {
        let rejected: Vec<String> = fit.report.outliers.iter().map(|s| s.to_string()).collect();
        let out: std::collections::BTreeSet<&str> = fit.report.outliers.iter().copied().collect();
        let keep: Vec<usize> = (0..points.len())
            .filter(|&i| !out.contains(points.id(i)))
            .collect();
        kept = points.subset(&keep);
        let first_notes = std::mem::take(&mut fit.notes);
        fit = dhcal_fit::fit(start, &kept, &opts).map_err(in_file)?;
        fit.notes.splice(0..0, first_notes);
        fit.notes.push(format!(
            "--reject-outliers: refitted on {} of {} points, without {}",
            keep.len(),
            points.len(),
            rejected.join(", ")
        ));
        fit.report.rejected = Some(rejected);
    }
    if let Some(r) = &registered {
        fit.calibrated = dhcal_fit::frame::to_measurement_frame(&fit.calibrated, &r.registration);
        fit.report.registration = Some(r.report.clone());
        fit.report.frame = Frame::Measurement.as_str();
        if !args.quiet {
            let e = &r.report.error;
            eprintln!(
                "dhcal-fit: registered the robot in the measurement frame: base at {:?} m, rpy {:?} deg, \
                 tool point {:?} m; registration alone leaves {} mm mean, {} mm RMS",
                r.report.base_xyz_m.map(|v| (v * 1e6).round() / 1e6),
                r.report.base_rpy_deg.map(|v| (v * 1e4).round() / 1e4),
                r.report.tool_xyz_m.map(|v| (v * 1e6).round() / 1e6),
                mm_4_significant(e.mean_mm),
                mm_4_significant(e.rms_mm)
            );
        }
    }

    // The rest of the observations' hash runs while the report's records are encoded; the
    // provenance (the report's last field) waits for it only when the encoder gets there.
    let hasher = {
        let bytes = obs_bytes.clone();
        std::thread::spawn(move || obs_digest.finish(&bytes))
    };
    let provenance = LazyProvenance::new(|| {
        let mut prov = Provenance::new("dhcal-fit");
        prov.input_bytes("robot", &args.robot, &robot_bytes);
        let obs_sha = hasher.join().expect("the hashing thread does not panic");
        prov.input_hashed("observations", &args.observations, obs_sha);
        prov.parameters = serde_json::json!({
            "objective": opts.objective,
            "huber_delta_m": opts.huber_delta_m,
            "free": opts.free,
            "fix": opts.fix,
            "bound": opts.bounds,
            "hold_unidentifiable": opts.hold_unidentifiable,
            "reject_outliers": args.reject_outliers,
            "target_mean_error_m": opts.target_mean_error_m,
            "settings": opts.settings,
        });
        prov
    });

    let report = fit.report;
    if !args.quiet {
        for n in &fit.notes {
            eprintln!("dhcal-fit: {n}");
        }
        if let (Some(target), Some(met)) = (report.target_mean_error_m, report.target_met) {
            eprintln!(
                "dhcal-fit: target mean error {}: {} mm {} {} mm (--target-mean-error-m)",
                if met { "met" } else { "not met" },
                mm_4_significant(report.error_after.mean_mm),
                if met { "<=" } else { ">" },
                mm_4_significant(target * 1e3)
            );
        }
    }
    // Both outputs staged (written whole and synced) before either is renamed into place, so an
    // output that cannot be written leaves the other one's old file as it was.
    let mut staged = Vec::with_capacity(2);
    if let Some(path) = &args.report {
        #[derive(serde::Serialize)]
        #[serde(bound = "")]
        struct WithProvenance<'r, 'a, F: FnOnce() -> Provenance> {
            #[serde(flatten)]
            report: &'r dhcal_fit::FitReport<'a>,
            provenance: &'r LazyProvenance<F>,
        }
        let out = WithProvenance {
            report: &report,
            provenance: &provenance,
        };
        staged.push(artefact::stage_json(path, &out)?);
    }
    let mut doc = fit.calibrated.to_doc();
    doc.extra.insert(
        "provenance".into(),
        serde_json::to_value(provenance.get()).expect("provenance is JSON"),
    );
    staged.push(artefact::stage_json(&args.output, &doc)?);
    artefact::Staged::commit_all(staged)?;
    let outcome = match fit.status {
        _ if fit.failure.is_some() => Err(Error::Failed(format!(
            "{}; the outputs were written for inspection",
            fit.failure.as_deref().unwrap_or_default()
        ))),
        Status::Converged | Status::Settled | Status::TrustRegionCollapsed => Ok(()),
        s => Err(Error::Failed(format!(
            "the fit did not converge ({s:?}: {}); the outputs were written for inspection",
            report.message
        ))),
    };
    // (The report borrows the points' ids; its own vectors are freed at once.)
    drop(report);
    dhcal_core::cli::free_in_background((obs, obs_bytes));
    outcome
}

/// A value made the first time it is needed, by a closure run once: the provenance, whose input
/// hash may still be running when the report starts to be written. Serialised as the value.
struct LazyProvenance<F: FnOnce() -> Provenance> {
    make: std::sync::Mutex<Option<F>>,
    value: std::sync::OnceLock<Provenance>,
}

impl<F: FnOnce() -> Provenance> LazyProvenance<F> {
    fn new(make: F) -> Self {
        LazyProvenance {
            make: std::sync::Mutex::new(Some(make)),
            value: std::sync::OnceLock::new(),
        }
    }

    fn get(&self) -> &Provenance {
        self.value.get_or_init(|| {
            let make = self
                .make
                .lock()
                .expect("nothing panics while holding it")
                .take()
                .expect("made once");
            make()
        })
    }
}

impl<F: FnOnce() -> Provenance> serde::Serialize for LazyProvenance<F> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        self.get().serialize(s)
    }
}
