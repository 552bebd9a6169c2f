//! Errors of reading and building scenes: each names the file, the key path and, where the
//! TOML parser knows it, the line, and says what to change.

use std::path::PathBuf;

/// Why a scene cannot be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SceneError {
    /// The file could not be read.
    #[error("{}: cannot read: {cause}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause (part of the message, not a `source()`, so it prints once).
        cause: std::io::Error,
    },
    /// The TOML is malformed, a key is unknown or misspelt, a value has the wrong type or a
    /// field is missing.
    #[error("{}: at `{key}`: {message}", file.display())]
    Parse {
        /// The file.
        file: PathBuf,
        /// Dotted key path, e.g. `bodies[1].shape.box.min`.
        key: String,
        /// The parser's message, with the line, column and a snippet.
        message: String,
    },
    /// A value is impossible or inconsistent.
    #[error("{}: {key}: {message}", file.display())]
    Invalid {
        /// The file.
        file: PathBuf,
        /// Where, e.g. `bodies[2] ("tank")`.
        key: String,
        /// What is wrong and what to change.
        message: String,
    },
}
