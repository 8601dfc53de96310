//! Marker files through the binary: the pyCGM2 C3D of c3d.org (read from ../shared, not
//! copied; skipped with a message when absent) loses its 63 model outputs (angles in degrees,
//! forces, moments, powers) with a note, or keeps them on `--keep-model-outputs`; a C3D without
//! such lists ingests the same frames either way; a Nexus CSV with two marker columns of one
//! name is refused (exit 2) naming the file, the names row and the name.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use dhcal_core::mcap_io::{MarkerMsg, Stream, StreamReader};
use dhcal_testkit::{assert_exit, Scratch};

/// A file of shared/data/external (test data kept outside the repository), or None after a
/// SKIP line when it is absent (a failure under DHCAL_REQUIRE_EXTERNAL=1).
fn shared(rel: &str) -> Option<PathBuf> {
    dhcal_testkit::external(&format!("data/external/{rel}"))
}

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../core/tests/fixtures/pyomeca-nexus")
        .join(name)
}

fn ingest(input: &Path, output: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dhcal-ingest-vicon"))
        .arg("--input")
        .arg(input)
        .arg("--output")
        .arg(output)
        .args(extra)
        .output()
        .unwrap()
}

type Read = (BTreeMap<String, String>, Vec<String>, Vec<(u64, MarkerMsg)>);

fn read(out: &Path) -> Read {
    let r: StreamReader<_, MarkerMsg> = StreamReader::open(out, Stream::Markers).unwrap();
    let meta = r.metadata().clone();
    let names = r.names("markers").unwrap();
    (meta, names, r.collect::<dhcal_core::Result<Vec<_>>>().unwrap())
}

#[test]
fn pycgm2_model_outputs_are_not_markers() {
    let Some(c3d) = shared("c3dorg-vicon/pyCGM2_lower_limb_CGM24_Walking01.c3d") else {
        return;
    };
    let d = Scratch::new("vicon-formats-pycgm2");
    let out = d.join("mocap.mcap");
    let o = ingest(&c3d, &out, &["-q"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("note: left out 63 of the file's 171 points")
            && err.contains("ANGLES 24, FORCES 14, MOMENTS 13, POWERS 12")
            && err.contains("--keep-model-outputs"),
        "{err}"
    );
    let (meta, names, frames) = read(&out);
    assert_eq!(names.len(), 108);
    assert!(
        !names.iter().any(|n| n == "LHipAngles" || n.ends_with("Power")),
        "{names:?}"
    );
    assert!(names.iter().any(|n| n == "LASI"));
    assert_eq!(
        meta["model_outputs_left_out"],
        r#"{"ANGLES":24,"FORCES":14,"MOMENTS":13,"POWERS":12}"#
    );
    assert_eq!(frames.len(), 493);
    // Kept on request: every point, no note, the same frames of the kept points.
    let all = d.join("all.mcap");
    let o = ingest(&c3d, &all, &["-q", "--keep-model-outputs"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success() && err.is_empty(), "{err}");
    let (meta_all, names_all, frames_all) = read(&all);
    assert_eq!(names_all.len(), 171);
    assert!(!meta_all.contains_key("model_outputs_left_out"));
    let idx: Vec<usize> = names
        .iter()
        .map(|n| names_all.iter().position(|a| a == n).unwrap())
        .collect();
    for ((t, m), (ta, ma)) in frames.iter().zip(&frames_all) {
        assert_eq!(t, ta);
        let want: Vec<_> = idx.iter().map(|&i| ma.positions_m[i]).collect();
        assert_eq!(m.positions_m, want);
    }
}

/// No model-output lists (the pyomeca C3D): the option changes no frame and no metadata.
#[test]
fn c3d_without_model_outputs_is_unchanged() {
    let d = Scratch::new("vicon-formats-plain");
    let (a, b) = (d.join("a.mcap"), d.join("b.mcap"));
    let c3d = fixture("markers_analogs.c3d");
    let o = ingest(&c3d, &a, &["-q"]);
    assert!(
        o.status.success() && o.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let o = ingest(&c3d, &b, &["-q", "--keep-model-outputs"]);
    assert_exit(&o, 0);
    let (ra, rb) = (read(&a), read(&b));
    assert_eq!(ra.1.len(), 51);
    assert_eq!(ra.0, rb.0);
    assert_eq!(ra.1, rb.1);
    assert_eq!(ra.2, rb.2);
}

/// The audit's case: the names row holds `Robot:B1` twice.
#[test]
fn nexus_csv_duplicate_marker_is_refused() {
    let d = Scratch::new("vicon-formats-dup");
    let text = "Trajectories\n100\n,,Table:T1,,,Robot:B1,,,Robot:B1,,\n\
Frame,Sub Frame,X,Y,Z,X,Y,Z,X,Y,Z\n,,mm,mm,mm,mm,mm,mm,mm,mm,mm\n1,0,1,2,3,4,5,6,7,8,9\n";
    let csv = d.join("vicon.csv");
    std::fs::write(&csv, text).unwrap();
    let out = d.join("mocap.mcap");
    let o = ingest(&csv, &out, &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("vicon.csv: line 3: column 9: marker name \"Robot:B1\" appears twice (columns 6 and 9)"),
        "{err}"
    );
    assert!(!out.exists());
    std::fs::write(
        &csv,
        text.replacen("Robot:B1,,,Robot:B1", "Robot:B1,,,Robot:B2", 1),
    )
    .unwrap();
    let o = ingest(&csv, &out, &[]);
    assert_exit(&o, 0);
}
