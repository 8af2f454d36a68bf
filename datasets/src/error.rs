//! The error every reader of an input file returns: it always names the file, and the field or
//! line where the input went wrong, so a user can fix the file without a debugger.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("{}: cannot read: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: field '{field}': {message}", path.display())]
    Field {
        path: PathBuf,
        field: String,
        message: String,
    },
}

impl ReadError {
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        ReadError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    pub fn field(path: &Path, field: impl Into<String>, message: impl ToString) -> Self {
        ReadError::Field {
            path: path.to_path_buf(),
            field: field.into(),
            message: message.to_string(),
        }
    }
}

/// Reads a whole file, mapping the failure to a [`ReadError`] that names it.
pub fn read_file(path: &Path) -> Result<Vec<u8>, ReadError> {
    std::fs::read(path).map_err(|e| ReadError::io(path, e))
}
