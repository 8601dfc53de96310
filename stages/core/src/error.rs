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

/// Input text quoted for a message: in double quotes, at most `max` characters (then `...`),
/// control characters, quotes and backslashes escaped as Rust writes them, and bytes that are
/// not UTF-8 as `\xNN`, so that a binary or damaged file never writes raw bytes to the terminal.
pub fn quote(text: &[u8], max: usize) -> String {
    format!("\"{}\"", escape(text, max))
}

/// [`quote`] without the quotes: input text (a name) placed in a message as it reads.
pub fn escape(text: &[u8], max: usize) -> String {
    let mut out = String::new();
    let mut n = 0;
    for chunk in text.utf8_chunks() {
        for c in chunk.valid().chars() {
            if n == max {
                out.push_str("...");
                return out;
            }
            if c.is_control() || c == '"' || c == '\\' {
                out.extend(c.escape_debug());
            } else {
                out.push(c);
            }
            n += 1;
        }
        for b in chunk.invalid() {
            if n == max {
                out.push_str("...");
                return out;
            }
            out.push_str(&format!("\\x{b:02x}"));
            n += 1;
        }
    }
    out
}

/// A UTF-8 byte order mark at the start of `bytes` taken off (an editor's or Excel's export
/// writes one; it says nothing about the content).
pub fn strip_bom(bytes: &[u8]) -> &[u8] {
    bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quoted_input_escapes_control_characters_and_bytes_that_are_not_utf8() {
        assert_eq!(quote(b"Robot:TCP", 60), "\"Robot:TCP\"");
        assert_eq!(
            quote(b"a\x1b[2Jb\r\x00\"\\", 60),
            "\"a\\u{1b}[2Jb\\r\\0\\\"\\\\\""
        );
        assert_eq!(quote(b"M\xe4rker", 60), "\"M\\xe4rker\"");
        assert_eq!(quote("Märker".as_bytes(), 60), "\"Märker\"");
        assert_eq!(quote(b"abcdef", 3), "\"abc...\"");
        assert_eq!(escape(b"S:B\x07", 60), "S:B\\u{7}");
        assert_eq!(strip_bom(b"\xEF\xBB\xBF{}"), b"{}");
        assert_eq!(strip_bom(b"{}"), b"{}");
    }
}
