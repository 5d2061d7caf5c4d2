//! The library's error types. Bad input (a scenario, a CSV, a command-line value) is an
//! [`InputError`] and maps to exit code 2; a numerical failure or a failed check is an
//! [`Error::Numerical`] or [`Error::CheckFailed`] and maps to exit code 1.

use std::fmt;
use std::path::{Path, PathBuf};

/// Where in an input a problem sits: a file with line and column (1-based), or a command-line argument.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Location {
    /// A position in a file.
    File {
        /// The file as the user named it.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column, in characters.
        column: usize,
    },
    /// A whole file (no position applies, e.g. it is empty).
    WholeFile(PathBuf),
    /// A command-line argument, such as `--set filter.alpha=x`.
    Argument(String),
}

impl Location {
    /// The position of byte `offset` of `source`, the text of `path`.
    pub fn in_text(path: &Path, source: &str, offset: usize) -> Self {
        let offset = offset.min(source.len());
        let before = &source[..source.floor_char_boundary(offset)];
        let line = before.matches('\n').count() + 1;
        let line_start = before.rfind('\n').map_or(0, |i| i + 1);
        let column = before[line_start..].chars().count() + 1;
        Self::File {
            path: path.to_path_buf(),
            line,
            column,
        }
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::File { path, line, column } => write!(f, "{}:{line}:{column}", path.display()),
            Self::WholeFile(path) => write!(f, "{}", path.display()),
            Self::Argument(arg) => write!(f, "argument `{arg}`"),
        }
    }
}

/// Bad input: one clear message with its location and the rule broken. Exit code 2.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// A file could not be read.
    #[error("{}: cannot read: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A rule broken at a known place.
    #[error("{location}: {message}")]
    Invalid {
        /// Where.
        location: Location,
        /// The rule broken.
        message: String,
    },
}

impl InputError {
    /// An [`InputError::Invalid`].
    pub fn at(location: Location, message: impl Into<String>) -> Self {
        Self::Invalid {
            location,
            message: message.into(),
        }
    }
}

/// Any failure of an elocate operation.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Bad input (exit 2).
    #[error(transparent)]
    Input(#[from] InputError),
    /// The filter could not continue (exit 1).
    #[error("numerical failure at row {row} (t = {time} s): {message}")]
    Numerical {
        /// 1-based data row of the CSV.
        row: usize,
        /// Its time.
        time: f64,
        /// What failed.
        message: String,
    },
    /// A check did not pass, such as `compare` finding drift (exit 1).
    #[error("{0}")]
    CheckFailed(String),
    /// An output could not be written (exit 1).
    #[error("{}: cannot write: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// An output (recording, figure, summary) could not be made (exit 1).
    #[error("{0}")]
    Output(String),
}

impl Error {
    /// The process exit code for this error: 2 for bad input, 1 otherwise.
    pub fn exit_code(&self) -> i32 {
        match self {
            Self::Input(_) => 2,
            _ => 1,
        }
    }
}
