//! `artefact::read_input_large` (the fit's reader of a possibly large observations file) against
//! `std::fs::read`: the same bytes for a small file (read into a vector) and for one above the
//! huge-page threshold (read into an advised anonymous mapping), and a missing file is an I/O
//! error naming the path. `read_input_large_hashing` reads the same bytes, and its digest,
//! however much of it was hashed during the read, finishes to their sha256.

use dhcal_core::artefact::{read_input_large, read_input_large_hashing, sha256_hex, InputBytes};
use dhcal_testkit::Scratch;

#[test]
fn small_and_large_inputs_read_to_the_same_bytes() {
    let dir = Scratch::new("read-input");
    // 5 MiB + 3 bytes of a pattern that is not periodic in pages.
    let large: Vec<u8> = (0..(5usize << 20) + 3)
        .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
        .collect();
    for (name, bytes) in [("small.json", &large[..1000]), ("large.json", &large[..])] {
        let path = dir.join(name);
        std::fs::write(&path, bytes).unwrap();
        let read = read_input_large(&path).unwrap();
        assert!(
            matches!(
                (&read, bytes.len() > 4 << 20),
                (InputBytes::Large { .. }, true) | (InputBytes::Small(_), false)
            ),
            "{name}: read into the wrong kind of buffer"
        );
        assert_eq!(&read[..], bytes, "{name}");
        let (read, digest) = read_input_large_hashing(&path).unwrap();
        assert_eq!(&read[..], bytes, "{name}: hashing read");
        let hashed = digest.hashed();
        assert!(
            hashed == bytes.len() || hashed % (1 << 20) == 0,
            "{name}: hashed {hashed}, not a prefix of whole pieces"
        );
        assert_eq!(digest.finish(&read), sha256_hex(bytes), "{name}: digest");
    }
    let missing = dir.join("missing.json");
    let err = match read_input_large(&missing) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("a missing file reads"),
    };
    assert!(err.contains("missing.json"), "{err}");
}
