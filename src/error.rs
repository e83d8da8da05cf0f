//! The library's error type: every variant names the value or file at fault.

use std::path::PathBuf;

/// Errors of the camreg library. The binary adds context with `anyhow`.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A file was read but its content is not what the format requires.
    #[error("{path}: {message}")]
    Format { path: PathBuf, message: String },
    /// A file extension or format camreg does not read or write.
    #[error("{path}: unsupported format ({message})")]
    UnsupportedFormat { path: PathBuf, message: String },
    /// Input data that cannot be processed: empty, NaN, degenerate.
    #[error("invalid input `{what}`: {message}")]
    InvalidInput { what: String, message: String },
    /// A parameter outside its valid range.
    #[error("invalid parameter `{name}` = {value}: {message}")]
    InvalidParameter {
        name: &'static str,
        value: String,
        message: String,
    },
    /// A numerical step that failed (singular system, no model found).
    #[error("{what} failed: {message}")]
    Numerical { what: &'static str, message: String },
    /// An output file exists and the caller did not ask to overwrite it.
    #[error("{path}: output exists; pass --force to overwrite")]
    OutputExists { path: PathBuf },
}

/// Shorthand result type.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// An invalid-input error about `what`.
    pub fn invalid(what: impl Into<String>, message: impl Into<String>) -> Self {
        Error::InvalidInput {
            what: what.into(),
            message: message.into(),
        }
    }

    /// A format error in `path`.
    pub fn format(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Error::Format {
            path: path.into(),
            message: message.into(),
        }
    }

    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }

    /// A parameter error.
    pub fn param(name: &'static str, value: impl ToString, message: impl Into<String>) -> Self {
        Error::InvalidParameter {
            name,
            value: value.to_string(),
            message: message.into(),
        }
    }
}
