//! Known-truth tests of dhcal-design on the paper's arm (`pipelines/demo/nominal.robot.json` as
//! nominal, `pipelines/demo/truth.robot.json` as truth): 1000 candidates from the stage's own
//! generator within a working range of the joints, K = 20; and on a PUMA 560 (the fixtures' DH
//! table and a perturbed truth), K = 30 of 2000 within its joint limits. Observations are simulated from the
//! truth with Gaussian noise of 0.28 mm per coordinate (seeded) and fitted with the real
//! `dhcal-fit` binary (least squares: the objective whose covariance the design predicts); the
//! models are judged on 200 other poses against the truth. The numbers are printed (run with
//! `--nocapture`) and quoted in the README.

use std::path::{Path, PathBuf};
use std::process::Command;

use dhcal_core::{Kinematics, Robot};
use dhcal_testkit::{paper_arm_path, Scratch};
use serde_json::{json, Value};

const SIGMA: f64 = 0.00028;

fn design_bin() -> &'static str {
    env!("CARGO_BIN_EXE_dhcal-design")
}

/// dhcal-fit next to this test binary (target/release/deps/.. -> target/release).
fn fit_bin() -> PathBuf {
    let exe = std::env::current_exe().expect("test binary path");
    let dir = exe.parent().and_then(Path::parent).expect("target dir");
    let fit = dir.join("dhcal-fit");
    assert!(
        fit.exists(),
        "{} is missing: build it first with `cargo build --release -p dhcal-fit`",
        fit.display()
    );
    fit
}

fn read(path: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn robot(path: &Path) -> Robot {
    dhcal_core::artefact::read_robot(path).unwrap()
}

/// SplitMix64 stream with Box–Muller normals.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        (((z ^ (z >> 31)) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (u, v) = (self.next(), self.next());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

/// An arm of a known-truth test: nominal and truth models, the working range (deg) the
/// candidates and the held-out poses come from, and the sizes.
struct Arm {
    nominal: PathBuf,
    truth: PathBuf,
    range_deg: Vec<[f64; 2]>,
    candidates: usize,
    count: usize,
}

/// The paper's arm in a working range of its joints: 20 of 1000.
fn paper() -> Arm {
    Arm {
        nominal: paper_arm_path(dhcal_testkit::Arm::Nominal),
        truth: paper_arm_path(dhcal_testkit::Arm::Truth),
        range_deg: vec![[-70.0, 10.0], [-80.0, -10.0], [15.0, 90.0]],
        candidates: 1000,
        count: 20,
    }
}

/// A PUMA 560 (DH table of the fixtures, its joint limits) and a truth a millimetre and a few
/// tenths of a degree off in every parameter: 30 of 2000.
fn puma() -> Arm {
    let f = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let nominal = f.join("puma560.robot.json");
    let range_deg = read(&nominal)["links"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|l| l.get("limits_deg"))
        .map(|r| [r[0].as_f64().unwrap(), r[1].as_f64().unwrap()])
        .collect();
    Arm {
        nominal,
        truth: f.join("puma560.truth.robot.json"),
        range_deg,
        candidates: 2000,
        count: 30,
    }
}

/// The nominal model with the working range as joint limits, for the candidate generator.
fn limited_nominal(arm: &Arm, dir: &Path) -> PathBuf {
    let mut doc = read(&arm.nominal);
    for (l, r) in doc["links"]
        .as_array_mut()
        .unwrap()
        .iter_mut()
        .zip(&arm.range_deg)
    {
        l["limits_deg"] = json!(r);
    }
    let p = dir.join("limited.robot.json");
    std::fs::write(&p, serde_json::to_vec(&doc).unwrap()).unwrap();
    p
}

fn run(bin: impl AsRef<std::ffi::OsStr>, args: &[&dyn AsRef<std::ffi::OsStr>]) -> std::process::Output {
    let mut c = Command::new(bin);
    for a in args {
        c.arg(a);
    }
    c.output().expect("run")
}

fn ok(o: std::process::Output, what: &str) {
    assert!(
        o.status.success(),
        "{what} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// The set up: candidates, design, and the candidates' joints by id.
struct Setup {
    arm: Arm,
    dir: Scratch,
    candidates: Vec<(String, Vec<f64>)>,
    design: Value,
}

fn setup(name: &str, arm: Arm) -> Setup {
    let dir = Scratch::new(&format!("design-{name}"));
    let limited = limited_nominal(&arm, &dir);
    let (n, k) = (arm.candidates.to_string(), arm.count.to_string());
    let cands = dir.join("candidates.json");
    ok(
        run(
            design_bin(),
            &[
                &"candidates",
                &"--robot",
                &limited,
                &"--count",
                &n,
                &"--seed",
                &"7",
                &"--output",
                &cands,
            ],
        ),
        "dhcal-design candidates",
    );
    let nominal = arm.nominal.clone();
    let out = dir.join("design.json");
    ok(
        run(
            design_bin(),
            &[
                &"--robot",
                &nominal,
                &"--candidates",
                &cands,
                &"--count",
                &k,
                &"--output",
                &out,
            ],
        ),
        "dhcal-design",
    );
    let candidates = read(&cands)["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let q = p["joints_rad"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            (p["id"].as_str().unwrap().to_string(), q)
        })
        .collect();
    Setup {
        arm,
        dir,
        candidates,
        design: read(&out),
    }
}

/// Fit `ids` observed on the truth with noise stream `seed` (each candidate its own draw, so
/// sets sharing a candidate share its noise); the calibrated model and the fit report.
fn fit(s: &Setup, ids: &[String], seed: u64, tag: &str, fix: &[String]) -> (Robot, Value) {
    let truth = Kinematics::new(&robot(&s.arm.truth));
    let points: Vec<Value> = ids
        .iter()
        .map(|id| {
            let k = s.candidates.iter().position(|(i, _)| i == id).unwrap();
            let q = &s.candidates[k].1;
            let mut rng = Rng(seed.wrapping_mul(1_000_003).wrapping_add(k as u64));
            let p = truth.position(q);
            let x: Vec<f64> = (0..3).map(|c| p[c] + SIGMA * rng.normal()).collect();
            json!({"id": id, "joints_rad": q, "position_m": x})
        })
        .collect();
    let obs = s.dir.join(format!("{tag}.observations.json"));
    let doc = json!({"schema": "dhcal.observations/1", "frame": "base", "points": points});
    std::fs::write(&obs, serde_json::to_vec(&doc).unwrap()).unwrap();
    let out = s.dir.join(format!("{tag}.robot.json"));
    let report = s.dir.join(format!("{tag}.fit.json"));
    let mut fix_flags: Vec<String> = Vec::new();
    for f in fix {
        fix_flags.push("--fix".into());
        fix_flags.push(f.clone());
    }
    let fix_args: Vec<&dyn AsRef<std::ffi::OsStr>> = fix_flags.iter().map(|f| f as _).collect();
    ok(
        run(
            fit_bin(),
            &[
                &fix_args[..],
                &[
                    &"--robot",
                    &s.arm.nominal,
                    &"--observations",
                    &obs,
                    &"--output",
                    &out,
                    &"--report",
                    &report,
                    &"--objective",
                    &"least-squares",
                    &"--quiet",
                ],
            ]
            .concat(),
        ),
        "dhcal-fit",
    );
    let report = read(&report);
    assert_eq!(report["status"], "converged", "{tag}: {}", report["message"]);
    (robot(&out), report)
}

/// Mean position error (m) of `model` against the truth on 200 poses of the working range
/// drawn apart from the candidates (their own seed).
fn held_out_mean(arm: &Arm, model: &Robot) -> f64 {
    let truth = Kinematics::new(&robot(&arm.truth));
    let k = Kinematics::new(model);
    let mut rng = Rng(0xdead_beef);
    let n = 200;
    (0..n)
        .map(|_| {
            let q: Vec<f64> = arm
                .range_deg
                .iter()
                .map(|r| (r[0] + (r[1] - r[0]) * rng.next()).to_radians())
                .collect();
            (k.position(&q) - truth.position(&q)).norm()
        })
        .sum::<f64>()
        / n as f64
}

fn ids(v: &Value) -> Vec<String> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap().to_string())
        .collect()
}

/// Fit the design and 9 random K-subsets (same noise per candidate) and judge them on held-out
/// poses: the design's mean error must be below the random subsets' median.
fn designed_against_random(name: &str, arm: Arm) {
    let s = setup(name, arm);
    let k = s.arm.count;
    let chosen = ids(&s.design["chosen"]);
    assert_eq!(chosen.len(), k);
    let designed = held_out_mean(&s.arm, &fit(&s, &chosen, 1, "designed", &[]).0);
    let all: Vec<String> = s.candidates.iter().map(|(i, _)| i.clone()).collect();
    let mut random: Vec<f64> = (1..=9u64)
        .map(|seed| {
            let sub: Vec<String> = dhcal_design::random_subset(all.len(), k, seed)
                .into_iter()
                .map(|j| all[j].clone())
                .collect();
            held_out_mean(&s.arm, &fit(&s, &sub, 1, &format!("random{seed}"), &[]).0)
        })
        .collect();
    random.sort_by(f64::total_cmp);
    let median = random[4];
    let fig = |f: &Value| f["predicted_position_error_m"]["mean"].as_f64().unwrap() * 1e3;
    eprintln!(
        "{name}, {k} of {}: held-out mean error vs truth (200 poses): designed {:.4} mm; random {k}-subsets {} mm (median {:.4}); \
         predicted mean error: designed {:.4} mm, random {:.4} mm, all candidates {:.4} mm",
        s.arm.candidates,
        designed * 1e3,
        random.iter().map(|v| format!("{:.4}", v * 1e3)).collect::<Vec<_>>().join(" "),
        median * 1e3,
        fig(&s.design["design"]),
        fig(&s.design["random"]["figures"]),
        fig(&s.design["all_candidates"]),
    );
    assert!(
        designed < median,
        "designed {designed} m is not below the random subsets' median {median} m"
    );
    let _ = std::fs::remove_dir_all(&s.dir);
}

#[test]
fn designed_poses_beat_random_ones_on_held_out_error() {
    designed_against_random("paper", paper());
}

#[test]
fn designed_poses_beat_random_ones_on_a_puma_560() {
    designed_against_random("puma", puma());
}

#[test]
fn predicted_standard_errors_match_the_spread_over_noise_seeds() {
    let s = setup("se", paper());
    let chosen = ids(&s.design["chosen"]);
    let predicted: Vec<(String, f64)> = s.design["design"]["standard_errors"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), v.as_f64().unwrap()))
        .collect();
    // At the truth (j2.alpha off by -1 deg) j2.d_m is weakly visible, and dhcal-fit, which
    // decides at its solution, would fit it with a huge error; the design decides at nominal,
    // where it is a null direction. The fits hold what the design holds.
    let held = ids(&s.design["held"]);
    let seeds = 30;
    let mut values: Vec<Vec<f64>> = vec![Vec::new(); predicted.len()];
    for seed in 0..seeds {
        let (_, report) = fit(&s, &chosen, 100 + seed, "se", &held);
        let params = report["parameters"].as_array().unwrap();
        let fitted: Vec<&str> = params
            .iter()
            .filter(|p| p["status"] == "fitted")
            .map(|p| p["name"].as_str().unwrap())
            .collect();
        let mut names: Vec<&str> = predicted.iter().map(|(n, _)| n.as_str()).collect();
        names.sort_unstable();
        let mut f = fitted.clone();
        f.sort_unstable();
        assert_eq!(
            f, names,
            "dhcal-fit fits exactly the parameters the design calls identifiable"
        );
        for (k, (name, _)) in predicted.iter().enumerate() {
            let p = params.iter().find(|p| p["name"] == name.as_str()).unwrap();
            values[k].push(p["fitted"].as_f64().unwrap());
        }
    }
    // Sample standard deviation over the seeds, per parameter, against the prediction. With 30
    // seeds one parameter's ratio has a sampling spread of about 13 %, so the 20 % claim is
    // tested on the pooled variance ratio (10 parameters x 29 degrees of freedom), and each
    // parameter on its own only within its 99 % chi-square band (29 df: 0.67 to 1.34).
    let mut ratios = Vec::new();
    for (k, (name, se)) in predicted.iter().enumerate() {
        let v = &values[k];
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt();
        let ratio = sd / se;
        eprintln!("{name}: predicted SE {se:.3e}, observed spread {sd:.3e}, ratio {ratio:.3}");
        assert!(
            (0.67..=1.34).contains(&ratio),
            "{name}: observed/predicted SE {ratio:.3}"
        );
        ratios.push(ratio);
    }
    let pooled = (ratios.iter().map(|r| r * r).sum::<f64>() / ratios.len() as f64).sqrt();
    eprintln!(
        "pooled observed/predicted SE over {} parameters: {pooled:.3}",
        ratios.len()
    );
    assert!(
        (0.8..=1.2).contains(&pooled),
        "pooled observed/predicted SE {pooled:.3}"
    );
    let _ = std::fs::remove_dir_all(&s.dir);
}
