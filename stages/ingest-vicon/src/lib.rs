//! dhcal-ingest-vicon: a Vicon marker recording (a Nexus CSV Trajectories export or a C3D file,
//! read by `dhcal_core::formats`) becomes `mocap.mcap`: one `/mocap/markers` message per frame with
//! every marker in it (`null` for a gap), positions in metres in the Vicon frame, `log_time` =
//! frame time in ns counted from the first frame. The marker names, rate and first frame go into
//! the channel metadata. Frame by frame in, frame by frame out: memory stays flat.

use std::collections::BTreeMap;
use std::path::Path;

use dhcal_core::artefact::{self, Provenance};
use dhcal_core::formats;
use dhcal_core::mcap_io::{self, MarkerMsg, Stream};
use dhcal_core::Result;

/// Ingest `input` into `output`; returns the number of frames written.
pub fn run(input: &Path, output: &Path) -> Result<usize> {
    artefact::check_output_not_input(output, &[input])?;
    if input.as_os_str() == "-" {
        return Err(dhcal_core::Error::usage(
            "--input must be a file: its sha256 goes into the provenance before the frames are read",
        ));
    }
    let mut src = formats::open_markers(input)?;
    let format = match input
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        Some("c3d") => "c3d",
        _ => "nexus-csv",
    };
    let header = src.header().clone();
    let mut prov = Provenance::new("dhcal-ingest-vicon");
    prov.input_file("vicon", input)?;
    prov.parameters = serde_json::json!({});
    let meta = BTreeMap::from([
        (
            "markers".to_string(),
            serde_json::to_string(&header.markers).expect("names"),
        ),
        ("rate_hz".to_string(), header.rate_hz.to_string()),
        ("first_frame".to_string(), header.first_frame.to_string()),
        ("source_format".to_string(), format.to_string()),
    ]);
    let mut w = mcap_io::create_file(output, Stream::Markers, &meta, &prov)?;
    let mut n = 0;
    let mut progress = dhcal_core::progress::Progress::new("dhcal-ingest-vicon", "frames");
    let mut msg = MarkerMsg {
        frame: 0,
        sub_frame: 0,
        time_s: 0.0,
        positions_m: Vec::with_capacity(header.markers.len()),
    };
    for frame in src.by_ref() {
        let frame = frame?;
        msg.time_s = frame.time_s(&header);
        msg.frame = frame.frame;
        msg.sub_frame = frame.sub_frame;
        msg.positions_m = frame.positions_m;
        w.write(mcap_io::time_ns(msg.time_s), &msg)?;
        n += 1;
        progress.tick();
    }
    progress.finish();
    w.finish()?.commit()?;
    Ok(n)
}
