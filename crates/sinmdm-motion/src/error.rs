//! The crate's error type. Every variant names the file, line or field and what was expected.

use std::path::PathBuf;

/// Errors of sinmdm-motion.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A file could not be read or written.
    #[error("{path}")]
    Io {
        /// the file
        path: PathBuf,
        /// the cause (shown by error chains: `path: No such file or directory`)
        source: std::io::Error,
    },
    /// A BVH file is malformed.
    #[error("{path}:{line}: expected {expected}, found {found}")]
    Bvh {
        /// the file (or `<string>`)
        path: PathBuf,
        /// 1-based line number
        line: usize,
        /// what the grammar expected
        expected: String,
        /// what was there
        found: String,
    },
    /// The hierarchy is not a valid skeleton.
    #[error("{path}: {source}")]
    Skeleton {
        /// the file (or `<string>`)
        path: PathBuf,
        /// the cause
        source: crate::skeleton::SkeletonError,
    },
    /// An invalid argument or option value.
    #[error("{field}: {message}")]
    Invalid {
        /// the option or field
        field: String,
        /// what is wrong and what was expected
        message: String,
    },
}

/// Result alias of sinmdm-motion.
pub type Result<T> = std::result::Result<T, Error>;
