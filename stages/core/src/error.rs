//! The one error type of dhcal. Every variant knows its process exit code (2 for bad usage or
//! bad input, 1 when the work itself fails, which includes an output that cannot be written:
//! a missing folder, a directory, no space left), and input errors always carry the file, the
//! location inside it (line, record, field or byte offset) and what was expected there.

use std::path::Path;

/// Result alias used across dhcal.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in a stage.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Bad command-line usage (exit 2).
    #[error("{0}")]
    Usage(String),
    /// Malformed or inconsistent input (exit 2).
    #[error("{file}: {location}: {message}")]
    Input {
        /// The input file, as the user named it.
        file: String,
        /// Where in the file: `line 12`, `record 3`, `field points[4].joints_rad`, `byte 1024`.
        location: String,
        /// What was wrong and what was expected.
        message: String,
    },
    /// An input file could not be opened or read (exit 2).
    #[error("{file}: {source}")]
    Io {
        /// The file concerned.
        file: String,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// An output could not be created or written (exit 1: the work could not be delivered).
    #[error("{file}: {source}")]
    Output {
        /// The output, as the user named it.
        file: String,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The work itself failed: a solver that did not converge, a target out of reach (exit 1).
    #[error("{0}")]
    Failed(String),
}

impl Error {
    /// Exit code for this error, as DESIGN.md fixes it.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Failed(_) | Error::Output { .. } => 1,
            _ => 2,
        }
    }

    /// A bad-input error at `location` of `file`.
    pub fn input(file: impl AsRef<Path>, location: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Input {
            file: file.as_ref().display().to_string(),
            location: location.into(),
            message: message.into(),
        }
    }

    /// An I/O error on `file`.
    pub fn io(file: impl AsRef<Path>, source: std::io::Error) -> Self {
        Error::Io {
            file: file.as_ref().display().to_string(),
            source,
        }
    }

    /// An I/O failure creating or writing the output `file`.
    pub fn output(file: impl AsRef<Path>, source: std::io::Error) -> Self {
        Error::Output {
            file: file.as_ref().display().to_string(),
            source,
        }
    }

    /// A usage error.
    pub fn usage(message: impl Into<String>) -> Self {
        Error::Usage(message.into())
    }

    /// An input error raised by code that works on decoded data and does not know the file it
    /// came from (an `Input` whose `file` is empty) placed in `file`; any other error unchanged.
    pub fn in_file(self, file: impl AsRef<Path>) -> Self {
        match self {
            Error::Input {
                file: f,
                location,
                message,
            } if f.is_empty() => Error::input(file, location, message),
            e => e,
        }
    }
}
