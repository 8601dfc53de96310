//! Fuzz target: CDR decoding of every supported ROS 2 message type must give a message or an
//! error, never a panic.
#![no_main]

use dhcal_core::formats::ros2::{decode_cdr, msg};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = decode_cdr::<msg::TFMessage>(data);
    let _ = decode_cdr::<msg::TransformStamped>(data);
    let _ = decode_cdr::<msg::PoseStamped>(data);
    let _ = decode_cdr::<msg::JointState>(data);
});
