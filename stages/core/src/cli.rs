//! The one way every stage binary ends: run the worker, print an error as
//! `<stage>: error: <file>: <where>: <what>` on stderr, and exit with the error's code (2 for bad
//! usage or input, 1 when the work failed). Usage errors add a hint to `--help`.
//!
//! And the value parsers of every numeric flag of every stage (`value_parser = cli::...` in the
//! stages' clap `Args`): [`finite_positive`], [`finite_nonneg`] and [`at_least`]. Each refuses
//! NaN, the infinities and values out of its range; clap then exits 2 with a message naming the
//! flag, the value and the expected range.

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

/// Parse a comma-separated list of numbers from a flag value (NaN and the infinities parse:
/// the caller refuses them naming their place in the list, as `dhcal-model fk` does).
pub fn parse_list(flag: &str, s: &str) -> Result<Vec<f64>, Error> {
    s.split(',')
        .map(|t| {
            t.trim()
                .parse::<f64>()
                .map_err(|_| Error::usage(format!("{flag}: expected comma-separated numbers, got {t:?}")))
        })
        .collect()
}

fn finite(s: &str, range: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(format!("expected a finite number {range}")),
    }
}

/// A flag's value: a finite number > 0 (a length, a rate, a threshold).
pub fn finite_positive(s: &str) -> Result<f64, String> {
    const RANGE: &str = "> 0";
    match finite(s, RANGE)? {
        v if v > 0.0 => Ok(v),
        _ => Err(format!("expected a finite number {RANGE}")),
    }
}

/// A flag's value: a finite number >= 0 (a tolerance that may be zero).
pub fn finite_nonneg(s: &str) -> Result<f64, String> {
    const RANGE: &str = ">= 0";
    match finite(s, RANGE)? {
        v if v >= 0.0 => Ok(v),
        _ => Err(format!("expected a finite number {RANGE}")),
    }
}

/// A flag's value parser: a whole number >= `min` (a count).
pub fn at_least(min: usize) -> impl Fn(&str) -> Result<usize, String> + Clone + Send + Sync + 'static {
    move |s: &str| match s.trim().parse::<usize>() {
        Ok(v) if v >= min => Ok(v),
        _ => Err(format!("expected a whole number >= {min}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numeric_flags_refuse_nan_infinities_and_values_out_of_range() {
        for bad in ["NaN", "nan", "inf", "-inf", "infinity", "", "x", "1e400"] {
            assert!(finite_positive(bad).is_err(), "{bad}");
            assert!(finite_nonneg(bad).is_err(), "{bad}");
            assert!(at_least(0)(bad).is_err(), "{bad}");
        }
        assert_eq!(finite_positive("0").unwrap_err(), "expected a finite number > 0");
        assert!(finite_positive("-1e-3").is_err());
        assert_eq!(finite_positive("1e-13"), Ok(1e-13));
        assert_eq!(finite_nonneg("0"), Ok(0.0));
        assert_eq!(
            finite_nonneg("-0.5").unwrap_err(),
            "expected a finite number >= 0"
        );
        assert_eq!(at_least(2)("1").unwrap_err(), "expected a whole number >= 2");
        assert_eq!(at_least(2)("50"), Ok(50));
        assert!(at_least(0)("-1").is_err() && at_least(0)("1.5").is_err());
        assert_eq!(parse_list("--q", "1, -2.5").unwrap(), vec![1.0, -2.5]);
    }
}
