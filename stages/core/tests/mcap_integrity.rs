//! A damaged MCAP artefact is refused, never read as data: every chunk's CRC is checked before
//! any of its messages is given out. A byte flipped in a chunk's records — where zstd still
//! decompresses it (a literal byte: the CRC catches it) or where it no longer does — and a
//! damaged CRC in the chunk header each fail with exit 2, naming the file and the chunk's place.

use std::collections::BTreeMap;
use std::path::Path;

use dhcal_core::artefact::Provenance;
use dhcal_core::mcap_io::{self, JointMsg, Stream, StreamReader};
use dhcal_testkit::Scratch;

/// The byte ranges (start, end) of the compressed records of every chunk record in `bytes`.
fn chunk_records(bytes: &[u8]) -> Vec<(usize, usize)> {
    let u64_at = |i: usize| u64::from_le_bytes(bytes[i..i + 8].try_into().unwrap()) as usize;
    let u32_at = |i: usize| u32::from_le_bytes(bytes[i..i + 4].try_into().unwrap()) as usize;
    let mut out = Vec::new();
    let mut i = 8; // magic
    while i + 9 <= bytes.len() {
        let (op, len) = (bytes[i], u64_at(i + 1));
        let body = i + 9;
        if op == 0x06 {
            // start, end, uncompressed size (u64 each), uncompressed CRC (u32), compression, records.
            let comp_len = u32_at(body + 28);
            let rec_len_at = body + 32 + comp_len;
            let start = rec_len_at + 8;
            out.push((start, start + u64_at(rec_len_at)));
        }
        if op == 0x0F {
            break; // footer
        }
        i = body + len;
    }
    out
}

fn write_joints(path: &Path) {
    let meta = BTreeMap::from([("joints".to_string(), "[\"j1\",\"j2\"]".to_string())]);
    let mut w = mcap_io::create_file(path, Stream::Joints, &meta, &Provenance::new("t")).unwrap();
    for k in 0..20_000u64 {
        let m = JointMsg {
            time_s: k as f64 * 0.01,
            joints_rad: vec![(k as f64 * 1e-3).sin(), (k as f64 * 7e-4).cos()],
            counts: None,
        };
        w.write(mcap_io::time_ns(m.time_s), &m).unwrap();
    }
    w.finish().unwrap().commit().unwrap();
}

fn read_all(path: &Path) -> dhcal_core::Result<usize> {
    let r: StreamReader<_, JointMsg> = StreamReader::open(path, Stream::Joints)?;
    let mut n = 0;
    for m in r {
        m?;
        n += 1;
    }
    Ok(n)
}

#[test]
fn a_flipped_byte_in_a_chunk_is_refused_naming_the_file_and_the_chunk() {
    let dir = Scratch::new("mcap-crc");
    let good = dir.join("joints.mcap");
    write_joints(&good);
    assert_eq!(read_all(&good).unwrap(), 20_000);
    let bytes = std::fs::read(&good).unwrap();
    let chunks = chunk_records(&bytes);
    assert!(!chunks.is_empty(), "no chunk found");
    let bad = dir.join("bad.mcap");
    let (mut crc_caught, mut flips) = (0, 0);
    // Every 1999th byte of the first chunk's records, and its header's CRC field.
    let (start, end) = chunks[0];
    let crc_field = start - 8 - 4 - 4 - "zstd".len();
    for at in (start..end).step_by(1999).chain([crc_field]) {
        let mut b = bytes.clone();
        b[at] ^= 0x10;
        std::fs::write(&bad, &b).unwrap();
        let e = read_all(&bad).expect_err(&format!("a flipped byte at {at} was read as data"));
        let msg = e.to_string();
        assert_eq!(e.exit_code(), 2, "{msg}");
        assert!(msg.contains("bad.mcap: the chunk ending at byte "), "{msg}");
        assert!(msg.contains("the chunk is corrupt"), "{msg}");
        crc_caught += msg.contains("chunk CRC") as usize;
        flips += 1;
    }
    assert!(
        flips > 10 && crc_caught > 0,
        "{crc_caught} of {flips} caught by the CRC"
    );
}
