//! Outputs that are not plain files, and outputs that cannot be written: an existing FIFO,
//! `/dev/null` or a link to either is written in place and stays what it was (never replaced by
//! a regular file); a link to a regular file keeps the link and replaces the file it points to;
//! a directory or a dangling link is refused; `/dev/full` and a full file system (a small tmpfs,
//! where this process may mount one) fail with exit 1 — for the JSON and the MCAP writers alike —
//! and leave no temporary file behind. Only `/dev/null` and `/dev/full` of `/dev` are touched,
//! and only opened for writing; FIFOs and links live in a temporary directory.

use std::collections::BTreeMap;
use std::io::Read;
use std::os::unix::fs::FileTypeExt;
use std::path::Path;
use std::process::Command;

use dhcal_core::artefact::{write_atomic, write_json_atomic, AtomicFile, Provenance};
use dhcal_core::mcap_io::{self, JointMsg, Stream};
use dhcal_testkit::Scratch;

fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

fn mkfifo(p: &Path) {
    let st = Command::new("mkfifo").arg(p).status().expect("mkfifo");
    assert!(st.success());
}

/// The FIFO `p` opened for reading without waiting for a writer (`O_NONBLOCK`, Linux's
/// 0o4000), before the write: the writer's own open then finds its reader at once, and what it
/// wrote (far less than the pipe's buffer) is read once it has closed. No reader thread: one
/// that opened after a writer had come and gone (or while a forked child of another test held
/// a copy of an end) could wait for a partner forever, and the test hung.
fn drain(p: &Path) -> Fifo {
    use std::os::unix::fs::OpenOptionsExt;
    Fifo(
        std::fs::OpenOptions::new()
            .read(true)
            .custom_flags(0o4000)
            .open(p)
            .unwrap(),
    )
}

/// The read end of a FIFO held open across a write.
struct Fifo(std::fs::File);

impl Fifo {
    /// Everything written to it, up to the end of file (every writer closed). A child that
    /// another test forks in this process holds a copy of the write end until it execs, so
    /// "nothing yet" (`WouldBlock`) is waited out, for up to 10 s.
    fn read_all(mut self) -> Vec<u8> {
        let mut v = Vec::new();
        let mut buf = [0u8; 4096];
        let start = std::time::Instant::now();
        loop {
            match self.0.read(&mut buf) {
                Ok(0) => return v,
                Ok(n) => v.extend_from_slice(&buf[..n]),
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    assert!(start.elapsed().as_secs() < 10, "the FIFO's writer never closed");
                    std::thread::sleep(std::time::Duration::from_millis(1));
                }
                Err(e) => panic!("reading the FIFO: {e}"),
            }
        }
    }
}

fn is_fifo(p: &Path) -> bool {
    std::fs::symlink_metadata(p).unwrap().file_type().is_fifo()
}

#[test]
fn a_fifo_and_a_link_to_one_are_written_in_place_and_stay_fifos() {
    let dir = Scratch::new("special-fifo");
    let fifo = dir.join("out.json");
    mkfifo(&fifo);
    let reader = drain(&fifo);
    write_atomic(&fifo, b"{\"schema\": \"x\"}\n").unwrap();
    // (Checked before reading it, which a replaced FIFO would leave waiting.)
    assert!(is_fifo(&fifo), "the FIFO was replaced");
    assert_eq!(reader.read_all(), b"{\"schema\": \"x\"}\n");

    // The streamed JSON writer, through a link.
    let link = dir.join("link.json");
    std::os::unix::fs::symlink(&fifo, &link).unwrap();
    let reader = drain(&fifo);
    write_json_atomic(&link, &serde_json::json!({"schema": "dhcal.test/1"})).unwrap();
    assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
    assert!(is_fifo(&fifo));
    assert!(reader.read_all().starts_with(b"{"));
    assert_eq!(listing(&dir), ["link.json", "out.json"]);
}

#[test]
fn dev_null_is_written_and_dev_full_fails_with_exit_1_both_left_as_devices() {
    for p in ["/dev/null", "/dev/full"] {
        let m = std::fs::metadata(p).unwrap();
        assert!(m.file_type().is_char_device(), "{p} is not a device here");
    }
    write_atomic(Path::new("/dev/null"), b"abc").unwrap();
    write_json_atomic(Path::new("/dev/null"), &vec![1.0; 300_000]).unwrap();
    let e = write_atomic(Path::new("/dev/full"), b"abc").unwrap_err();
    assert_eq!(e.exit_code(), 1, "{e}");
    assert!(e.to_string().starts_with("/dev/full: "), "{e}");
    let e = write_json_atomic(Path::new("/dev/full"), &vec![1.0; 300_000]).unwrap_err();
    assert_eq!(e.exit_code(), 1, "{e}");
    for p in ["/dev/null", "/dev/full"] {
        assert!(std::fs::metadata(p).unwrap().file_type().is_char_device());
    }
}

#[test]
fn a_link_to_a_file_stays_a_link_and_its_file_is_replaced() {
    let dir = Scratch::new("special-link");
    let real = dir.join("real.json");
    std::fs::write(&real, b"old").unwrap();
    let link = dir.join("link.json");
    std::os::unix::fs::symlink("real.json", &link).unwrap();
    write_atomic(&link, b"new").unwrap();
    assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
    assert_eq!(std::fs::read(&real).unwrap(), b"new");
    assert_eq!(listing(&dir), ["link.json", "real.json"]);
}

#[test]
fn a_directory_or_a_dangling_link_is_refused_and_nothing_is_left() {
    let dir = Scratch::new("special-dir");
    let sub = dir.join("fit.json");
    std::fs::create_dir(&sub).unwrap();
    for e in [
        write_atomic(&sub, b"x").unwrap_err(),
        write_json_atomic(&sub, &1).unwrap_err(),
    ] {
        assert_eq!(e.exit_code(), 1);
        assert!(e.to_string().contains("is a directory"), "{e}");
    }
    let dangling = dir.join("gone.json");
    std::os::unix::fs::symlink("nowhere/x.json", &dangling).unwrap();
    let e = write_atomic(&dangling, b"x").unwrap_err();
    assert!(e.to_string().contains("link to nothing"), "{e}");
    assert!(std::fs::symlink_metadata(&dangling)
        .unwrap()
        .file_type()
        .is_symlink());
    assert_eq!(listing(&dir), ["fit.json", "gone.json"]);
    assert!(listing(&sub).is_empty());
}

/// A 64 KiB tmpfs mounted on a fresh directory, unmounted when dropped; `None` where this
/// process may not mount.
struct SmallDisk(Scratch);

impl SmallDisk {
    fn mount(name: &str) -> Option<SmallDisk> {
        let dir = Scratch::new(&format!("special-{name}"));
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", "size=64k", "tmpfs"])
            .arg(&dir)
            .stderr(std::process::Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        if ok {
            Some(SmallDisk(dir))
        } else {
            eprintln!("skipped: cannot mount a tmpfs here (needs root)");
            None
        }
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        // (The scratch folder goes after this.)
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_full_disk_fails_with_exit_1_for_json_and_mcap_and_leaves_no_temporary() {
    let Some(disk) = SmallDisk::mount("full") else {
        return;
    };
    let dir = &disk.0;
    let big = vec![0.5f64; 100_000];
    let e = write_json_atomic(&dir.join("fit.json"), &big).unwrap_err();
    assert_eq!(e.exit_code(), 1, "{e}");
    assert!(e.to_string().contains("fit.json: "), "{e}");
    assert!(listing(dir).is_empty(), "left {:?}", listing(dir));

    let e = write_atomic(&dir.join("plan.mk"), &vec![b'#'; 200_000]).unwrap_err();
    assert_eq!(e.exit_code(), 1, "{e}");
    assert!(listing(dir).is_empty(), "left {:?}", listing(dir));

    let path = dir.join("joints.mcap");
    let meta = BTreeMap::from([("joints".to_string(), "[\"j1\"]".to_string())]);
    let run = || -> dhcal_core::Result<()> {
        let mut w = mcap_io::create_file(&path, Stream::Joints, &meta, &Provenance::new("t"))?;
        for k in 0..200_000u64 {
            let m = JointMsg {
                time_s: k as f64 * 1e-3,
                joints_rad: vec![(k as f64).sin()],
                counts: None,
            };
            w.write(mcap_io::time_ns(m.time_s), &m)?;
        }
        let f: AtomicFile = w.finish()?;
        f.commit()
    };
    let e = run().unwrap_err();
    assert_eq!(e.exit_code(), 1, "{e}");
    assert!(e.to_string().contains("joints.mcap: "), "{e}");
    assert!(listing(dir).is_empty(), "left {:?}", listing(dir));
}
