//! The streamed atomic JSON writer (`artefact::write_json_atomic`) against the one-buffer path
//! (`to_json_bytes` + `write_atomic`): the same bytes for a document of a few bytes and for one of
//! many 1 MiB pieces (written and synced on the writer thread), an old file replaced whole, and a
//! failure — a value that cannot be encoded, a directory that does not exist — leaving the target
//! as it was and no temporary file behind.

use std::path::Path;

use dhcal_core::artefact::{to_json_bytes, write_json_atomic};
use dhcal_testkit::Scratch;
use serde::ser::{Error as _, SerializeSeq};
use serde::{Serialize, Serializer};

/// A fresh empty directory for one test.
/// The names in `dir`, sorted.
fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[derive(Serialize)]
struct Record {
    id: String,
    residual_before_mm: f64,
    residual_after_mm: f64,
}

#[derive(Serialize)]
struct Doc {
    schema: &'static str,
    residuals: Vec<Record>,
}

fn doc(n: usize) -> Doc {
    Doc {
        schema: "dhcal.test/1",
        residuals: (0..n)
            .map(|i| Record {
                id: format!("p{i:06}"),
                residual_before_mm: 13.0 + (i as f64).sin(),
                residual_after_mm: 1.0 / (1.0 + i as f64),
            })
            .collect(),
    }
}

#[test]
fn streamed_bytes_equal_the_one_buffer_encoding_small_and_many_pieces() {
    let dir = Scratch::new("atomic-bytes");
    // 3 points: one buffer, written at commit. 60 000 points: about 6 MiB, six pieces and more
    // than one sync on the writer thread.
    for n in [3, 60_000] {
        let d = doc(n);
        let path = dir.join(format!("doc{n}.json"));
        write_json_atomic(&path, &d).unwrap();
        let expected = to_json_bytes(&d).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), expected, "{n} points");
        if n > 3 {
            assert!(expected.len() > 5 << 20, "the big document spans several pieces");
        }
    }
    assert_eq!(listing(&dir), ["doc3.json", "doc60000.json"]);
}

#[test]
fn an_old_file_is_replaced_whole() {
    let dir = Scratch::new("atomic-replace");
    let path = dir.join("fit.json");
    std::fs::write(&path, vec![b'x'; 9 << 20]).unwrap();
    let d = doc(1000);
    write_json_atomic(&path, &d).unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), to_json_bytes(&d).unwrap());
    assert_eq!(listing(&dir), ["fit.json"]);
}

/// A sequence whose element `fail_at` refuses to be encoded, after `fail_at` good ones.
struct FailsAt {
    fail_at: usize,
}

impl Serialize for FailsAt {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut seq = s.serialize_seq(None)?;
        for i in 0..self.fail_at {
            seq.serialize_element(&format!("record {i} padded to a realistic length ........"))?;
        }
        Err(S::Error::custom(format!(
            "record {} cannot be encoded",
            self.fail_at
        )))
    }
}

#[test]
fn an_encoding_failure_leaves_the_old_file_and_no_temporary() {
    let dir = Scratch::new("atomic-fail");
    let path = dir.join("fit.json");
    std::fs::write(&path, b"old\n").unwrap();
    // Early (nothing shipped yet) and late (pieces already written and synced by the worker).
    for fail_at in [2, 200_000] {
        let e = write_json_atomic(&path, &FailsAt { fail_at }).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains(&format!("record {fail_at} cannot be encoded")),
            "{msg}"
        );
        assert_eq!(std::fs::read(&path).unwrap(), b"old\n");
        assert_eq!(listing(&dir), ["fit.json"], "no temporary file left");
    }
}

#[test]
fn a_missing_directory_is_an_io_error_naming_the_path() {
    let dir = Scratch::new("atomic-missing");
    let path = dir.join("no-such-dir").join("fit.json");
    let e = write_json_atomic(&path, &doc(3)).unwrap_err();
    // The path asked for, not the temporary file beside it.
    assert!(e.to_string().contains("no-such-dir/fit.json:"), "{e}");
    assert_eq!(listing(&dir), Vec::<String>::new());
}
