//! Where an output file goes, and how it is cleaned up. A regular file (or a name not yet
//! taken) is written atomically: a temporary file `.<name>.<pid>.tmp` beside it, renamed over
//! it once complete; through a symbolic link, beside the file the link points to, so the link
//! stays a link. An existing file that is not regular (a device such as `/dev/null`, a FIFO, a
//! terminal, what `/proc/self/fd/1` points to) is written directly and never replaced; a
//! directory, or a link to nothing, is refused. Every temporary file is removed on every error
//! path (the guard's `Drop`), on SIGINT, SIGTERM and SIGHUP (a thread of `signal-hook` removes
//! the pending ones, then the signal takes its default course), and a later run writing the same
//! output removes the temporary files of it that processes no longer alive left behind.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, Once};

use crate::error::{Error, Result};

/// An open output: the guard that commits it (rename into place) or, dropped, removes its
/// temporary file.
pub(crate) struct Target {
    /// The path as the user named it (what errors say).
    shown: PathBuf,
    /// `Some((temporary, final path))` when written atomically; `None` when written directly.
    atomic: Option<(PathBuf, PathBuf)>,
}

impl Target {
    /// Open the output `target` for writing (not `-`).
    pub(crate) fn open(target: &Path) -> Result<(Target, File)> {
        let name = target
            .file_name()
            .ok_or_else(|| Error::usage(format!("output {} is not a file name", target.display())))?;
        let shown = target.to_path_buf();
        let refuse = |why: String| Error::output(target, std::io::Error::other(why));
        let link = std::fs::symlink_metadata(target).is_ok_and(|m| m.file_type().is_symlink());
        let real = match std::fs::metadata(target) {
            Ok(m) if m.is_dir() => return Err(refuse("is a directory: name a file".into())),
            Ok(m) if !m.is_file() => {
                // A device, FIFO or socket: written in place, never replaced by a file.
                let file = std::fs::OpenOptions::new()
                    .write(true)
                    .open(target)
                    .map_err(|e| Error::output(target, e))?;
                return Ok((Target { shown, atomic: None }, file));
            }
            Ok(_) if link => std::fs::canonicalize(target).map_err(|e| Error::output(target, e))?,
            Err(_) if link => {
                return Err(refuse(
                    "is a symbolic link to nothing: name the file itself".into(),
                ))
            }
            _ => target.to_path_buf(),
        };
        let dir = match real.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let name = real.file_name().unwrap_or(name).to_string_lossy().into_owned();
        remove_stale(&dir, &name);
        let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
        watch_signals();
        // Registered and created under the lock the signal thread holds while it cleans up and
        // ends the process: a temporary file is either created before the cleanup (and removed
        // by it) or never created at all.
        let created = {
            let mut p = pending();
            p.push(tmp.clone());
            File::create(&tmp)
        };
        // (The error names the file the user asked for, not the temporary one, and says it is an
        // output: "No such file or directory" alone reads as if an input were missing.)
        let file = match created {
            Ok(f) => f,
            Err(e) => {
                forget(&tmp);
                let why = format!("cannot create this output here: {e}");
                return Err(Error::output(target, std::io::Error::new(e.kind(), why)));
            }
        };
        Ok((
            Target {
                shown,
                atomic: Some((tmp, real)),
            },
            file,
        ))
    }

    /// Whether the output goes through a temporary file (then it is synced before the rename;
    /// a device or FIFO is not synced).
    pub(crate) fn is_atomic(&self) -> bool {
        self.atomic.is_some()
    }

    /// An I/O failure writing this output.
    pub(crate) fn error(&self, e: std::io::Error) -> Error {
        Error::output(&self.shown, e)
    }

    /// Sync the complete `file` to disk (an atomic output; a device or FIFO is not synced).
    pub(crate) fn sync(&self, file: &File) -> Result<()> {
        if self.is_atomic() {
            file.sync_all().map_err(|e| self.error(e))?;
        }
        Ok(())
    }

    /// Close the complete and [synced](Target::sync) `file` and rename it into place.
    pub(crate) fn commit(mut self, file: File) -> Result<()> {
        drop(file);
        if let Some((tmp, real)) = &self.atomic {
            std::fs::rename(tmp, real).map_err(|e| self.error(e))?;
            forget(tmp);
            // Committed: nothing for Drop to remove.
            self.atomic = None;
        }
        Ok(())
    }
}

impl Drop for Target {
    fn drop(&mut self) {
        if let Some((tmp, _)) = self.atomic.take() {
            let _ = std::fs::remove_file(&tmp);
            forget(&tmp);
        }
    }
}

/// The temporary files of this process not yet renamed or removed.
static PENDING: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

fn pending() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    PENDING.lock().unwrap_or_else(|p| p.into_inner())
}

fn forget(tmp: &Path) {
    pending().retain(|p| p != tmp);
}

/// Once per process: a thread that, on SIGINT, SIGTERM or SIGHUP, removes every pending
/// temporary file and then lets the signal end the process as it would have.
fn watch_signals() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
        let Ok(mut signals) = signal_hook::iterator::Signals::new([SIGINT, SIGTERM, SIGHUP]) else {
            return;
        };
        std::thread::spawn(move || {
            if let Some(sig) = signals.forever().next() {
                // The lock is held until the process ends, so that no temporary file is
                // registered (and created) after this cleanup.
                let mut p = pending();
                for tmp in p.drain(..) {
                    let _ = std::fs::remove_file(tmp);
                }
                let _ = signal_hook::low_level::emulate_default_handler(sig);
                std::process::exit(128 + sig);
            }
        });
    });
}

/// Remove the temporary files `.<name>.<pid>.tmp` in `dir` that a process no longer running
/// left behind (killed, or the machine stopped). Only where `/proc` tells which processes
/// live; never this process's own, nor a live one's.
fn remove_stale(dir: &Path, name: &str) {
    if !Path::new("/proc/self").exists() {
        return;
    }
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let prefix = format!(".{name}.");
    for e in entries.flatten() {
        let file = e.file_name();
        let Some(pid) = file
            .to_str()
            .and_then(|f| f.strip_prefix(&prefix))
            .and_then(|f| f.strip_suffix(".tmp"))
            .and_then(|p| p.parse::<u32>().ok())
        else {
            continue;
        };
        if pid != std::process::id() && !Path::new("/proc").join(pid.to_string()).exists() {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("dhcal-output-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn stale_temporaries_of_dead_processes_go_live_ones_stay() {
        let dir = scratch("stale");
        // pid_max is at most 2^22: this process cannot exist. pid 1 always does.
        let dead = dir.join(".fit.json.4194400.tmp");
        let live = dir.join(".fit.json.1.tmp");
        let other = dir.join(".model.json.4194400.tmp");
        for p in [&dead, &live, &other] {
            std::fs::write(p, b"partial").unwrap();
        }
        let (t, f) = Target::open(&dir.join("fit.json")).unwrap();
        assert_eq!(pending().iter().filter(|p| p.starts_with(&dir)).count(), 1);
        t.sync(&f).unwrap();
        t.commit(f).unwrap();
        assert!(!dead.exists(), "a dead process's temporary file is left");
        assert!(live.exists(), "a live process's temporary file was removed");
        assert!(other.exists(), "another output's temporary file was removed");
        assert!(dir.join("fit.json").exists());
        assert!(!pending().iter().any(|p| p.starts_with(&dir)));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_dropped_target_leaves_nothing() {
        let dir = scratch("drop");
        let (t, f) = Target::open(&dir.join("x.json")).unwrap();
        drop(f);
        drop(t);
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0);
        assert!(!pending().iter().any(|p| p.starts_with(&dir)));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
