//! Engine errors become Python exceptions with the engine's message.

use loopsieve::Error;
use pyo3::exceptions::{
    PyFileExistsError, PyFileNotFoundError, PyIsADirectoryError, PyNotADirectoryError, PyOSError,
    PyPermissionError, PyValueError,
};
use pyo3::prelude::*;
use std::io::ErrorKind;

pyo3::create_exception!(
    _core,
    LoopsieveError,
    PyValueError,
    "Base class of loopsieve's errors."
);
pyo3::create_exception!(
    _core,
    ParseError,
    LoopsieveError,
    "A file could not be parsed; the message names file and line."
);
pyo3::create_exception!(
    _core,
    GraphError,
    LoopsieveError,
    "The pose graph is not usable as given."
);
pyo3::create_exception!(
    _core,
    SolverError,
    LoopsieveError,
    "The optimisation failed (singular or indefinite system)."
);
pyo3::create_exception!(
    _core,
    ParameterError,
    LoopsieveError,
    "A parameter is outside its documented range."
);

pub fn to_py(e: Error) -> PyErr {
    let msg = e.to_string();
    match e {
        Error::Parse { .. } => ParseError::new_err(msg),
        Error::Io {
            kind, errno, path, ..
        } => {
            // OSError(errno, message, filename) sets .errno, .strerror and .filename
            let args = (errno.unwrap_or(0), msg, path);
            match kind {
                ErrorKind::NotFound => PyFileNotFoundError::new_err(args),
                ErrorKind::PermissionDenied | ErrorKind::ReadOnlyFilesystem => {
                    PyPermissionError::new_err(args)
                }
                ErrorKind::IsADirectory => PyIsADirectoryError::new_err(args),
                ErrorKind::NotADirectory => PyNotADirectoryError::new_err(args),
                ErrorKind::AlreadyExists => PyFileExistsError::new_err(args),
                _ => PyOSError::new_err(args),
            }
        }
        Error::Graph(_) => GraphError::new_err(msg),
        Error::Singular(_) => SolverError::new_err(msg),
        Error::Parameter(_) => ParameterError::new_err(msg),
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("LoopsieveError", py.get_type::<LoopsieveError>())?;
    m.add("ParseError", py.get_type::<ParseError>())?;
    m.add("GraphError", py.get_type::<GraphError>())?;
    m.add("SolverError", py.get_type::<SolverError>())?;
    m.add("ParameterError", py.get_type::<ParameterError>())?;
    Ok(())
}
