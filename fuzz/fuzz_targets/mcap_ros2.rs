//! Fuzz target: the ROS 2 MCAP readers (topic listing, poses, joint states) must turn any bytes
//! into results or an input error, never a panic.
#![no_main]

use std::io::Cursor;

use dhcal_core::formats::ros2::{list_topics_from, JointStateReader, PoseReader};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = list_topics_from("fuzz.mcap", Cursor::new(data));
    for p in PoseReader::from_reader("fuzz.mcap", Cursor::new(data), &[]) {
        if p.is_err() {
            break;
        }
    }
    for j in JointStateReader::from_reader("fuzz.mcap", Cursor::new(data), &[]) {
        if let Ok(j) = j {
            assert_eq!(j.names.len(), j.positions.len());
        } else {
            break;
        }
    }
});
