//! Fuzz target: the C3D reader must turn any bytes into frames or an input error, never a
//! panic or a hang, and every frame must hold one entry per point label.
#![no_main]

use dhcal_core::formats::C3dReader;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(r) = C3dReader::from_reader("fuzz.c3d", std::io::Cursor::new(data)) {
        let n = r.header().markers.len();
        for f in r {
            match f {
                Ok(f) => assert_eq!(f.positions_m.len(), n),
                Err(_) => break,
            }
        }
    }
});
