//! A progress line on stderr for long streaming work (ingest of a large recording), shown only
//! when stderr is a terminal, so pipelines, make and tests stay quiet, as DESIGN.md asks.

use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

/// Counts work items and redraws `\r<stage>: <n> <unit>` at most five times a second.
pub struct Progress {
    stage: String,
    unit: &'static str,
    count: u64,
    last: Option<Instant>,
    shown: bool,
}

impl Progress {
    /// A counter for `stage`, counting `unit`s; inert unless stderr is a terminal.
    pub fn new(stage: &str, unit: &'static str) -> Self {
        Self::with_quiet(stage, unit, false)
    }

    /// [`Progress::new`], silenced altogether by `quiet` (a stage's `--quiet`).
    pub fn with_quiet(stage: &str, unit: &'static str, quiet: bool) -> Self {
        Progress {
            stage: stage.to_string(),
            unit,
            count: 0,
            last: (!quiet && std::io::stderr().is_terminal()).then(Instant::now),
            shown: false,
        }
    }

    /// One more item done.
    #[inline]
    pub fn tick(&mut self) {
        self.count += 1;
        if self.count % 1024 != 0 {
            return;
        }
        if let Some(t) = self.last {
            if t.elapsed() >= Duration::from_millis(200) {
                let _ = write!(
                    std::io::stderr(),
                    "\r{}: {} {}",
                    self.stage,
                    self.count,
                    self.unit
                );
                self.last = Some(Instant::now());
                self.shown = true;
            }
        }
    }

    /// Clear the line.
    pub fn finish(self) {
        if self.shown {
            let _ = writeln!(
                std::io::stderr(),
                "\r{}: {} {}",
                self.stage,
                self.count,
                self.unit
            );
        }
    }
}
