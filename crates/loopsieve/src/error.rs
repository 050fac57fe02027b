//! The error type of the engine. Every failure a user can cause is an [`Error`] with a
//! message that names what to fix; nothing the user supplies makes the engine panic.

use std::fmt;

#[derive(Clone, Debug, PartialEq)]
pub enum Error {
    /// A file could not be read or parsed: `path:line: message` (line 0: the file as a whole).
    Parse {
        path: String,
        line: usize,
        message: String,
    },
    /// An I/O failure (file missing, permission, …), with the operating system's kind and error
    /// number where there is one.
    Io {
        path: String,
        message: String,
        kind: std::io::ErrorKind,
        errno: Option<i32>,
    },
    /// The graph is not usable as given (e.g. a vertex no edge reaches).
    Graph(String),
    /// The linear system is singular or not positive definite.
    Singular(String),
    /// A parameter value is out of its documented range.
    Parameter(String),
}

pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// An I/O error on `path`: `what` (e.g. "cannot write the file") and the system's reason.
    pub fn io(path: &std::path::Path, what: &str, e: &std::io::Error) -> Error {
        Error::Io {
            path: path.display().to_string(),
            message: format!("{what}: {e}"),
            kind: e.kind(),
            errno: e.raw_os_error(),
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Parse { path, line, message } if *line > 0 => write!(f, "{path}:{line}: {message}"),
            Error::Parse { path, message, .. } => write!(f, "{path}: {message}"),
            Error::Io { path, message, .. } => write!(f, "{path}: {message}"),
            Error::Graph(m) | Error::Singular(m) | Error::Parameter(m) => write!(f, "{m}"),
        }
    }
}

impl std::error::Error for Error {}
