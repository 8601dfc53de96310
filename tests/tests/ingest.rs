//! The ingest stages on a real recording: the pyomeca Nexus CSV export (51 markers, 580 frames
//! at 100 Hz, with gaps) becomes a mocap.mcap whose every sampled message validates against
//! `schemas/mocap.v1.schema.json`, with one message per frame and a gap as `null`.

use std::process::Command;

use dhcal_core::mcap_io::{MarkerMsg, Stream, StreamReader};
use dhcal_e2e::*;

#[test]
fn real_nexus_export_ingests_and_validates() {
    let dir = scratch("ingest-real");
    let input = repo_root().join("stages/core/tests/fixtures/pyomeca-nexus/markers.csv");
    let out = dir.join("mocap.mcap");
    let o = Command::new(bin_dir().join("dhcal-ingest-vicon"))
        .arg("--input")
        .arg(&input)
        .arg("--output")
        .arg(&out)
        .output()
        .expect("run dhcal-ingest-vicon");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(validate_artefacts(&dir), vec!["mocap".to_string()]);
    let r: StreamReader<_, MarkerMsg> = StreamReader::open(&out, Stream::Markers).unwrap();
    assert_eq!(r.names("markers").unwrap().len(), 51);
    assert_eq!(r.metadata()["rate_hz"], "100");
    let frames: Vec<(u64, MarkerMsg)> = r.collect::<dhcal_core::Result<_>>().unwrap();
    assert_eq!(frames.len(), 580);
    assert_eq!(frames[1].0, 10_000_000, "log_time is the frame time in ns");
    let gaps: usize = frames
        .iter()
        .map(|(_, m)| m.positions_m.iter().filter(|p| p.is_none()).count())
        .sum();
    assert_eq!(gaps, 305, "the export's 305 missing marker-frames are nulls");
}
