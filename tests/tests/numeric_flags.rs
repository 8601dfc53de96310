//! End-to-end: every numeric flag of every stage refuses NaN, the infinities and values out of
//! its range with exit 2, naming the flag and the expected range, before reading any file (the
//! shared value parsers of `dhcal_core::cli`). `--ftol NaN` used to run a fit of one iteration
//! that "converged" with nothing fitted.

use std::process::Command;

use dhcal_e2e::*;

/// A numeric flag: (binary, leading arguments, flag, values it must refuse, the range the
/// message must state).
type Flag = (
    &'static str,
    &'static [&'static str],
    &'static str,
    &'static [&'static str],
    &'static str,
);

const FLAGS: &[Flag] = &[
    ("dhcal-fit", &[], "--ftol", &["NaN", "inf", "-1e-13"], ">= 0"),
    ("dhcal-fit", &[], "--huber-delta-m", &["NaN", "-inf", "0"], "> 0"),
    (
        "dhcal-fit",
        &[],
        "--target-mean-error-m",
        &["NaN", "inf", "-0.001"],
        "> 0",
    ),
    (
        "dhcal-fit",
        &[],
        "--max-iterations",
        &["NaN", "-1", "1.5"],
        ">= 0",
    ),
    ("dhcal-compensate", &[], "--rate-hz", &["NaN", "inf", "0"], "> 0"),
    (
        "dhcal-compensate",
        &[],
        "--tolerance-m",
        &["NaN", "inf", "-1e-6"],
        "> 0",
    ),
    ("dhcal-compensate", &[], "--max-iterations", &["NaN", "0"], ">= 1"),
    ("dhcal-compensate", &[], "--seeds", &["NaN", "-1"], ">= 0"),
    ("dhcal-verify", &[], "--path-points", &["NaN", "1"], ">= 2"),
    (
        "dhcal-model",
        &["check"],
        "--configurations",
        &["NaN", "0"],
        ">= 1",
    ),
];

fn refused(bin: &str, lead: &[&str], flag: &str, value: &str) -> String {
    let o = Command::new(bin_dir().join(bin))
        .args(lead)
        .arg(format!("{flag}={value}"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(2), "{bin} {flag}={value}: {err}");
    assert!(
        err.contains(flag),
        "{bin} {flag}={value} does not name the flag: {err}"
    );
    err
}

#[test]
fn every_numeric_flag_refuses_nan_infinities_and_out_of_range_values() {
    for (bin, lead, flag, values, range) in FLAGS {
        for v in *values {
            let err = refused(bin, lead, flag, v);
            assert!(
                err.contains(range),
                "{bin} {flag}={v}: no range {range:?} in {err}"
            );
        }
    }
    // A box bound and a joint vector are numbers inside a flag's text.
    let robot = repo_root().join("pipelines/demo/nominal.robot.json");
    let r = format!("--robot={}", robot.display());
    let dir = scratch("numeric-flags");
    let obs = dir.join("obs.json");
    std::fs::write(
        &obs,
        r#"{"schema": "dhcal.observations/1", "frame": "base", "points": [{"id": "p", "joints_rad": [0.1, -0.5, 0.2], "position_m": [0.3, 0.0, 0.2]}]}"#,
    )
    .unwrap();
    let o = format!("--observations={}", obs.display());
    let out = format!("--output={}", dir.join("cal.json").display());
    for v in ["NaN", "inf"] {
        let err = refused("dhcal-fit", &[&r, &o, &out], "--bound", &format!("d_m={v}"));
        assert!(err.contains("positive"), "{err}");
        for flag in ["--joints-deg", "--joints-rad"] {
            let err = refused("dhcal-model", &["fk", &r], flag, &format!("10,{v},45"));
            assert!(err.contains("expected finite joint values"), "{err}");
        }
    }
    assert!(!dir.join("cal.json").exists());
}
