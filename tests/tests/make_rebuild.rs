//! End-to-end: make keeps every promise about what it remakes. On the demo session, every
//! deleted artefact (a verification, a fit report, a recording's cavities, the simulated raw
//! session itself) is remade byte for byte, after which make has nothing to do; a changed
//! `FIT_FLAGS` re-makes the fits, the same flags again make nothing, and going back remakes the
//! original bytes; a session path with a space is refused in one line.

use std::path::Path;

use dhcal_e2e::*;

fn ok(o: &std::process::Output, what: &str) -> String {
    assert!(
        o.status.success(),
        "{what} failed:\n{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn up_to_date(out: &Path, extra: &[&str]) -> bool {
    let mut args = vec!["-q", "calibrate"];
    args.extend_from_slice(extra);
    make_with(&args, "demo", out).status.success()
}

#[test]
fn deleted_artefacts_are_remade_and_fit_flags_are_prerequisites() {
    let dir = scratch("make-rebuild");
    let out = dir.join("out");
    ok(&make("calibrate", "demo", &out), "make calibrate");
    assert!(up_to_date(&out, &[]), "make -q calibrate after a run is not 0");
    let o = out.join("demo");

    for f in [
        "verification.json",
        "fit-all/fit.json",
        "fit-roll/calibrated.robot.json",
        "normal/cavities.json",
        "cl-all/run.json",
        "raw/session.json",
        "raw/closed-loop/cl-all/vicon.csv",
    ] {
        let p = o.join(f);
        let before = std::fs::read(&p).unwrap_or_else(|e| panic!("{f}: {e}"));
        std::fs::remove_file(&p).expect("remove");
        assert!(!up_to_date(&out, &[]), "make -q calibrate is 0 with {f} deleted");
        let text = ok(&make("calibrate", "demo", &out), "make calibrate");
        assert!(
            !text.contains("Nothing to be done"),
            "{f} deleted and make did nothing"
        );
        let after = std::fs::read(&p).unwrap_or_else(|e| panic!("{f} not remade: {e}"));
        assert!(before == after, "{f} remade with other bytes");
        assert!(
            up_to_date(&out, &[]),
            "make -q calibrate is not 0 after remaking {f}"
        );
    }

    // FIT_FLAGS shape the fits: a change re-makes them, the same flags again do nothing.
    let fit = o.join("fit-all/fit.json");
    let nominal_flags = std::fs::read(&fit).expect("fit.json");
    let huber = "FIT_FLAGS=--objective huber";
    assert!(!up_to_date(&out, &[huber]), "make -q is 0 with new FIT_FLAGS");
    let text = ok(
        &make_with(&["calibrate", huber], "demo", &out),
        "make calibrate FIT_FLAGS=huber",
    );
    assert!(
        text.contains("--objective huber"),
        "no fit re-run with the new flags:\n{text}"
    );
    let with_huber = std::fs::read(&fit).expect("fit.json");
    assert!(
        with_huber != nominal_flags,
        "fit.json unchanged by --objective huber"
    );
    assert!(String::from_utf8_lossy(&with_huber).contains("\"huber\""));
    let text = ok(
        &make_with(&["calibrate", huber], "demo", &out),
        "make calibrate again",
    );
    assert!(
        text.contains("Nothing to be done"),
        "the same FIT_FLAGS again did work:\n{text}"
    );
    ok(&make("calibrate", "demo", &out), "make calibrate without flags");
    assert!(
        std::fs::read(&fit).expect("fit.json") == nominal_flags,
        "fit.json without FIT_FLAGS differs from the first run's"
    );
    assert!(up_to_date(&out, &[]));
}

#[test]
fn a_session_path_with_a_space_is_refused_in_one_line() {
    let dir = scratch("make-space");
    let o = make(
        "calibrate",
        &format!("{}/my session", dir.display()),
        &dir.join("out"),
    );
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.trim().lines().count(), 1, "not one line:\n{err}");
    assert!(err.contains("space") && err.contains("my session"), "{err}");
    assert!(!dir.join("out").exists(), "make wrote something");
}
