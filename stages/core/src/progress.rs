//! A progress bar on stderr for long streaming work (ingest of a large recording), drawn with
//! indicatif only when stderr is a terminal and the work has run for more than a second, so
//! pipelines, make and tests stay quiet, as DESIGN.md asks; `--quiet` silences it altogether.

use std::io::IsTerminal;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

/// Counts work items; shows `<stage>: <n> <unit> (<rate>/s)` after the first second.
pub struct Progress {
    stage: String,
    unit: &'static str,
    count: u64,
    started: Option<Instant>,
    bar: Option<ProgressBar>,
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
            started: (!quiet && std::io::stderr().is_terminal()).then(Instant::now),
            bar: None,
        }
    }

    /// One more item done.
    #[inline]
    pub fn tick(&mut self) {
        self.count += 1;
        if self.count % 1024 != 0 {
            return;
        }
        let Some(t0) = self.started else { return };
        match &self.bar {
            Some(bar) => bar.set_position(self.count),
            None if t0.elapsed() >= Duration::from_secs(1) => {
                let bar = ProgressBar::new_spinner();
                let style = ProgressStyle::with_template("{prefix}: {pos} {msg} ({per_sec}) {spinner}")
                    .unwrap_or_else(|_| ProgressStyle::default_spinner());
                bar.set_style(style);
                bar.set_prefix(self.stage.clone());
                bar.set_message(self.unit);
                bar.set_position(self.count);
                self.bar = Some(bar);
            }
            None => {}
        }
    }

    /// Finish the bar, leaving the final count on screen.
    pub fn finish(self) {
        if let Some(bar) = self.bar {
            bar.set_position(self.count);
            bar.finish();
        }
    }
}
