//! Fuzz target: the Nexus CSV reader must turn any bytes into frames or an input error, never a
//! panic, and every frame must hold one entry per marker of the header.
#![no_main]

use dhcal_core::formats::NexusReader;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(r) = NexusReader::from_reader("fuzz.csv", std::io::Cursor::new(data)) {
        let n = r.header().markers.len();
        for f in r {
            match f {
                Ok(f) => assert_eq!(f.positions_m.len(), n),
                Err(_) => break,
            }
        }
    }
});
