//! The one way every stage binary ends: run the worker, print an error as
//! `<stage>: error: <file>: <where>: <what>` on stderr, and exit with the error's code (2 for bad
//! usage or input, 1 when the work failed). Usage errors add a hint to `--help`.

use std::process::ExitCode;

use crate::error::Error;

/// Run `work` as the body of stage `stage` and turn its outcome into the process exit code.
pub fn run(stage: &str, work: impl FnOnce() -> Result<(), Error>) -> ExitCode {
    match work() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{stage}: error: {e}");
            if matches!(e, Error::Usage(_)) {
                eprintln!("try '{stage} --help' for the flags and their units");
            }
            ExitCode::from(e.exit_code() as u8)
        }
    }
}

/// Free `value` on a thread of its own, not joined: a stage's inputs are freed while it writes
/// its outputs, and whatever is not freed when the process exits is taken back by the system
/// with the rest. (Unmapping the tens of MB of a large input and its point table takes
/// milliseconds the user would otherwise wait for.)
pub fn free_in_background<T: Send + 'static>(value: T) {
    std::thread::spawn(move || drop(value));
}

/// Parse a comma-separated list of numbers from a flag value.
pub fn parse_list(flag: &str, s: &str) -> Result<Vec<f64>, Error> {
    s.split(',')
        .map(|t| {
            t.trim()
                .parse::<f64>()
                .map_err(|_| Error::usage(format!("{flag}: expected comma-separated numbers, got {t:?}")))
        })
        .collect()
}
