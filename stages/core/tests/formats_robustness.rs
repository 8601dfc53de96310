//! The no-panic guarantee of the format readers, checked deterministically (the fallback for
//! cargo-fuzz, and a regression net for what fuzzing finds): thousands of mutated and truncated
//! versions of small valid inputs (a Nexus CSV with several sections, C3D files of every
//! processor type and data format, a ROS 2 bag, CDR messages) go through each reader to the
//! end. Errors are expected; a panic or a hang fails the test. Every error must be an input or
//! I/O error that names the file.

mod formats_support;

use std::io::Cursor;

use dhcal_core::formats::c3d::Processor;
use dhcal_core::formats::ros2::{decode_cdr, list_topics_from, msg, JointStateReader, PoseReader};
use dhcal_core::formats::{C3dReader, MarkerSource, NexusReader};
use dhcal_core::Error;
use formats_support::{small_spec, write_bag, write_c3d};

/// xorshift64*: a small deterministic generator, so a failure replays.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next() % n as u64) as usize
        }
    }
}

/// One mutation of `input`: truncation, byte flips, interesting bytes, insertion, deletion,
/// duplication of a range, or (for text) a delimiter or line ending in a random place.
fn mutate(rng: &mut Rng, input: &[u8]) -> Vec<u8> {
    let mut v = input.to_vec();
    let rounds = 1 + rng.below(4);
    for _ in 0..rounds {
        let len = v.len();
        match rng.below(8) {
            0 => v.truncate(rng.below(len + 1)),
            1 => {
                if len > 0 {
                    let i = rng.below(len);
                    v[i] ^= 1 << rng.below(8);
                }
            }
            2 => {
                if len > 0 {
                    let i = rng.below(len);
                    v[i] = [0u8, 0xff, 0x7f, 0x80, 0x01, b',', b'\n', b'-'][rng.below(8)];
                }
            }
            3 => {
                let i = rng.below(len + 1);
                let n = 1 + rng.below(16);
                let bytes: Vec<u8> = (0..n).map(|_| rng.next() as u8).collect();
                v.splice(i..i, bytes);
            }
            4 => {
                if len > 0 {
                    let i = rng.below(len);
                    let j = (i + 1 + rng.below(64)).min(len);
                    v.drain(i..j);
                }
            }
            5 => {
                if len > 0 {
                    let i = rng.below(len);
                    let j = (i + 1 + rng.below(128)).min(len);
                    let piece = v[i..j].to_vec();
                    let at = rng.below(v.len() + 1);
                    v.splice(at..at, piece);
                }
            }
            6 => {
                if len >= 4 {
                    // A 16- or 32-bit field set to an extreme value.
                    let i = rng.below(len - 3);
                    let val = [0u32, u32::MAX, 0x7fff_ffff, 0x8000, 0xffff][rng.below(5)];
                    v[i..i + 4].copy_from_slice(&val.to_le_bytes());
                }
            }
            _ => {
                let i = rng.below(len + 1);
                let s: &[u8] =
                    [&b","[..], b"\t", b"\r\n", b"\n", b"\n\n", b"nan", b"1e999", b"-0"][rng.below(8)];
                v.splice(i..i, s.iter().copied());
            }
        }
    }
    v
}

fn check_error(e: &Error, file: &str) {
    match e {
        Error::Input {
            file: f,
            location,
            message,
        } => {
            assert_eq!(f, file);
            assert!(!location.is_empty() && !message.is_empty(), "{e}");
        }
        Error::Io { file: f, .. } => assert_eq!(f, file),
        other => panic!("unexpected error kind: {other}"),
    }
}

/// Run `read` on `iterations` mutations of each seed input, panicking (so failing) only if the
/// reader does.
fn hammer(
    seeds: &[Vec<u8>],
    iterations: usize,
    mut read: impl FnMut(Vec<u8>) -> Result<usize, Error>,
    file: &str,
) {
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let (mut ok, mut err) = (0usize, 0usize);
    for seed in seeds {
        assert!(read(seed.clone()).is_ok(), "the unmutated seed must read");
        for n in 0..seed.len() {
            // Every truncation of small seeds, a sample of the larger ones.
            if seed.len() < 2048 || n % 7 == 0 {
                match read(seed[..n].to_vec()) {
                    Ok(_) => ok += 1,
                    Err(e) => {
                        check_error(&e, file);
                        err += 1
                    }
                }
            }
        }
        for _ in 0..iterations {
            match read(mutate(&mut rng, seed)) {
                Ok(_) => ok += 1,
                Err(e) => {
                    check_error(&e, file);
                    err += 1
                }
            }
        }
    }
    eprintln!("{file}: {ok} inputs read, {err} refused with an error, no panic");
}

/// Read every frame of a marker source, checking each has one entry per marker.
fn drain(r: impl MarkerSource) -> Result<usize, Error> {
    let n = r.header().markers.len();
    let mut frames = 0;
    for f in r {
        assert_eq!(f?.positions_m.len(), n);
        frames += 1;
    }
    Ok(frames)
}

const CSV: &str = "Devices\r\n1000\r\n,,FP,,\r\nFrame,Sub Frame,Fx,Fy,Fz\r\n,,N,N,N\r\n1,0,1,2,3\r\n\r\n\
Trajectories\r\n100\r\n,,S:A,,,S:B,,\r\nFrame,Sub Frame,X,Y,Z,X,Y,Z\r\n,,mm,mm,mm,mm,mm,mm\r\n\
1,0,1.5,2,3,4,5,6\r\n2,0,,,,7,8,9\r\n3,0,0,0,0,-1e3,11,12\r\n4,0,1,2,3,4,5,6\r\n\r\nModel Outputs\r\n100\r\n";

#[test]
fn nexus_csv_never_panics() {
    let seeds = vec![CSV.as_bytes().to_vec(), CSV.replace(',', "\t").into_bytes()];
    hammer(
        &seeds,
        3000,
        |bytes| drain(NexusReader::from_reader("fuzz.csv", Cursor::new(bytes))?),
        "fuzz.csv",
    );
}

#[test]
fn c3d_never_panics() {
    let mut seeds = Vec::new();
    for p in [Processor::Intel, Processor::Dec, Processor::Mips] {
        for float in [true, false] {
            seeds.push(write_c3d(&small_spec(p, float)));
        }
    }
    hammer(
        &seeds,
        1500,
        |bytes| drain(C3dReader::from_reader("fuzz.c3d", Cursor::new(bytes))?),
        "fuzz.c3d",
    );
}

#[test]
fn mcap_never_panics() {
    let seeds = vec![
        write_bag(Some(mcap::Compression::Zstd)),
        write_bag(Some(mcap::Compression::Lz4)),
        write_bag(None),
    ];
    hammer(
        &seeds,
        1500,
        |bytes| {
            let topics = list_topics_from("fuzz.mcap", Cursor::new(bytes.clone()))?;
            let mut n = topics.len();
            for p in PoseReader::from_reader("fuzz.mcap", Cursor::new(bytes.clone()), &[]) {
                p?;
                n += 1;
            }
            for j in JointStateReader::from_reader("fuzz.mcap", Cursor::new(bytes), &[]) {
                j?;
                n += 1;
            }
            Ok(n)
        },
        "fuzz.mcap",
    );
}

#[test]
fn cdr_never_panics() {
    let m = msg::JointState {
        header: formats_support::header(3, 4, "base"),
        name: vec!["j1".into(), "j2".into()],
        position: vec![0.5, 1.5],
        velocity: vec![0.0],
        effort: vec![],
    };
    let js = dhcal_core::formats::ros2::encode_cdr(&m).unwrap();
    let tf = dhcal_core::formats::ros2::encode_cdr(&msg::TFMessage {
        transforms: vec![formats_support::transform(
            "a",
            "b",
            1,
            [1.0, 2.0, 3.0],
            [0.0, 0.0, 0.0, 1.0],
        )],
    })
    .unwrap();
    let mut rng = Rng(7);
    for seed in [&js, &tf] {
        for _ in 0..5000 {
            let b = mutate(&mut rng, seed);
            let _ = decode_cdr::<msg::JointState>(&b);
            let _ = decode_cdr::<msg::TFMessage>(&b);
            let _ = decode_cdr::<msg::PoseStamped>(&b);
            let _ = decode_cdr::<msg::TransformStamped>(&b);
        }
    }
}

/// A C3D file whose parameter section holds exactly `records` (after the 4-byte header).
fn c3d_with_params(records: &[u8]) -> Vec<u8> {
    let mut b = write_c3d(&small_spec(Processor::Intel, true));
    let section = &mut b[512..1536];
    section[4..].fill(0);
    section[4..4 + records.len()].copy_from_slice(records);
    b
}

#[test]
fn regression_c3d_dimension_product_overflow() {
    // Found by c3d_never_panics: a parameter with 8 dimensions of 255 (255^8 > 2^64).
    let mut rec = vec![1u8, 1, b'X', 0, 0, 4, 8];
    rec.extend([255u8; 8]);
    let e = C3dReader::from_reader("r.c3d", Cursor::new(c3d_with_params(&rec)))
        .err()
        .unwrap();
    assert!(e.to_string().contains("parameter X: its dimensions"), "{e}");
}

#[test]
fn regression_c3d_group_id_minus_128() {
    // Found by c3d_never_panics: group id -128 (0x80) overflowed the negation.
    let rec = [5u8, 0x80, b'P', b'O', b'I', b'N', b'T', 0, 0, 0];
    let r = C3dReader::from_reader("r.c3d", Cursor::new(c3d_with_params(&rec)));
    // No POINT parameters are left: the header's values stand in; no panic either way.
    if let Err(e) = r {
        check_error(&e, "r.c3d");
    }
}

#[test]
fn regression_mcap_record_longer_than_its_chunk() {
    // Found by mcap_never_panics: in an uncompressed chunk, a record longer than the chunk made
    // the mcap crate's chunk walker subtract past zero (a panic in debug builds).
    let mut bag = write_bag(None);
    // Walk the top-level records to the first chunk (opcode 0x06).
    let mut p = 8;
    while bag[p] != 0x06 {
        let len = u64::from_le_bytes(bag[p + 1..p + 9].try_into().unwrap()) as usize;
        p += 9 + len;
    }
    let body = p + 9;
    // start, end, uncompressed size, crc (zeroed: not checked), compression "" , records length.
    bag[body + 24..body + 28].fill(0);
    let records_len = u64::from_le_bytes(bag[body + 32..body + 40].try_into().unwrap());
    let first = body + 40;
    // The first record claims the whole chunk (plus its own header): 9 bytes too long.
    bag[first + 1..first + 9].copy_from_slice(&records_len.to_le_bytes());
    let e = list_topics_from("r.mcap", Cursor::new(bag)).unwrap_err();
    assert!(e.to_string().contains("runs past the end of its chunk"), "{e}");
}

/// Write the seed corpora of the cargo-fuzz targets (fuzz/seeds/<target>/): the valid inputs
/// this file mutates. Run with
/// `cargo test -p dhcal-core --test formats_robustness -- --ignored write_fuzz_seeds`.
#[test]
#[ignore]
fn write_fuzz_seeds() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz/seeds");
    let put = |target: &str, name: &str, bytes: &[u8]| {
        let dir = root.join(target);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join(name), bytes).unwrap();
    };
    put("nexus_csv", "sections.csv", CSV.as_bytes());
    put("nexus_csv", "sections.txt", CSV.replace(',', "\t").as_bytes());
    for p in [Processor::Intel, Processor::Dec, Processor::Mips] {
        for float in [true, false] {
            let name = format!("{p:?}-{}.c3d", if float { "float" } else { "int" }).to_lowercase();
            put("c3d", &name, &write_c3d(&small_spec(p, float)));
        }
    }
    put(
        "mcap_ros2",
        "zstd.mcap",
        &write_bag(Some(mcap::Compression::Zstd)),
    );
    put("mcap_ros2", "lz4.mcap", &write_bag(Some(mcap::Compression::Lz4)));
    put("mcap_ros2", "plain.mcap", &write_bag(None));
    let js = msg::JointState {
        header: formats_support::header(3, 4, "base"),
        name: vec!["j1".into(), "j2".into()],
        position: vec![0.5, 1.5],
        velocity: vec![0.0],
        effort: vec![],
    };
    put(
        "cdr",
        "joint_state.cdr",
        &dhcal_core::formats::ros2::encode_cdr(&js).unwrap(),
    );
    let tf = msg::TFMessage {
        transforms: vec![formats_support::transform(
            "a",
            "b",
            1,
            [1.0, 2.0, 3.0],
            [0.0, 0.0, 0.0, 1.0],
        )],
    };
    put(
        "cdr",
        "tf.cdr",
        &dhcal_core::formats::ros2::encode_cdr(&tf).unwrap(),
    );
}

fn fuzz_fixture(name: &str) -> Vec<u8> {
    std::fs::read(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/fuzz")
            .join(name),
    )
    .unwrap()
}

#[test]
fn regression_fuzz_c3d_point_used_as_huge_float() {
    // Found by cargo-fuzz (c3d target, out of memory): POINT:USED stored as a float of ~1e9
    // made the reader name a billion unlabelled points.
    let bytes = fuzz_fixture("c3d-oom-point-used-float.c3d");
    let e = C3dReader::from_reader("oom.c3d", Cursor::new(bytes))
        .err()
        .unwrap();
    check_error(&e, "oom.c3d");
    assert!(e.to_string().contains("POINT:USED"), "{e}");
}

#[test]
fn regression_fuzz_mcap_string_length_4gb() {
    // Found by cargo-fuzz (mcap_ros2 target, out of memory): a header record's string claimed
    // 4 GB, and the mcap crate's record parser reserves that before reading. Records are now
    // parsed here, lengths checked against the record, and the header record is not needed.
    let bytes = fuzz_fixture("mcap-oom-string-length.mcap");
    match list_topics_from("oom.mcap", Cursor::new(bytes.clone())) {
        Ok(_) => {}
        Err(e) => check_error(&e, "oom.mcap"),
    }
    for p in PoseReader::from_reader("oom.mcap", Cursor::new(bytes), &[]) {
        if let Err(e) = p {
            check_error(&e, "oom.mcap");
        }
    }
}
