//! The crate's single error type. Every fallible public function of `sinmdm-model` returns
//! [`Result`]; variants name the offending file, tensor key or setting so a user can act on them.

use std::path::PathBuf;

/// Everything that can go wrong in `sinmdm-model`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A checkpoint / weight file could not be parsed as a whole.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint {
        /// The file (or `<bytes>` for in-memory data).
        path: PathBuf,
        /// What was wrong with it.
        reason: String,
    },
    /// A tensor the network needs is absent from a weight file.
    #[error("missing tensor `{key}`")]
    MissingTensor {
        /// The reference (PyTorch) key name.
        key: String,
    },
    /// A tensor has the wrong shape.
    #[error("tensor `{key}`: expected shape {expected:?}, found {found:?}")]
    Shape {
        /// The reference (PyTorch) key name.
        key: String,
        /// The shape the network needs.
        expected: Vec<usize>,
        /// The shape found in the file.
        found: Vec<usize>,
    },
    /// A tensor has a dtype we cannot widen to f32.
    #[error("tensor `{key}`: unsupported dtype {found} (expected F32 or BF16)")]
    Dtype {
        /// The reference (PyTorch) key name.
        key: String,
        /// The dtype found in the file, as safetensors spells it.
        found: String,
    },
    /// An invalid network configuration or device choice.
    #[error("invalid configuration: {0}")]
    Config(String),
    /// An I/O error on a named file (the cause follows in error chains).
    #[error("{path}")]
    Io {
        /// The file being read or written.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// An invalid argument to a sampling, resizing or training function (shapes, counts).
    #[error("invalid argument: {0}")]
    Invalid(String),
    /// A requested feature that this version does not implement.
    #[error("not supported yet: {0}")]
    Unsupported(String),
    /// A file that is not a sinmdm model or checkpoint at all.
    #[error("{path} is not a sinmdm model file{}", if reason.is_empty() { String::new() } else { format!(" ({reason})") })]
    NotAModel {
        /// The file.
        path: PathBuf,
        /// What was found instead, if known.
        reason: String,
    },
    /// A sinmdm model file written by another format version.
    #[error("{path}: model file format version {found} is not supported (this build reads version {supported}){}", if *found > *supported { "; upgrade sinmdm" } else { "; re-export it with the version that wrote it" })]
    FormatVersion {
        /// The file.
        path: PathBuf,
        /// The version in the file.
        found: u32,
        /// The version this build reads and writes.
        supported: u32,
    },
    /// A sinmdm model file or checkpoint that is damaged (truncated, bad header, missing or
    /// malformed tensors).
    #[error("model file {path} is corrupted: {reason}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
}

/// `Result` with the crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
