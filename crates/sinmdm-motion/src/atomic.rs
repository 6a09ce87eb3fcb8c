//! Writing a file so that it is never seen half-written: the bytes go to `<path>.tmp` beside
//! it, which is then renamed over `path`. Errors name `path` (the file the user asked for),
//! not the temporary one, and the temporary file is removed when anything fails.

use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// Writes `bytes` to `path` atomically.
///
/// ```
/// let dir = std::env::temp_dir().join(format!("sinmdm-atomic-doc-{}", std::process::id()));
/// std::fs::create_dir_all(&dir).unwrap();
/// let path = dir.join("out.txt");
/// sinmdm_motion::atomic::write_atomic(&path, b"hello").unwrap();
/// assert_eq!(std::fs::read(&path).unwrap(), b"hello");
/// assert!(!dir.join("out.txt.tmp").exists());
/// std::fs::remove_dir_all(&dir).unwrap();
/// ```
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let result = std::fs::write(&tmp, bytes).and_then(|()| std::fs::rename(&tmp, path));
    result.map_err(|source| {
        let _ = std::fs::remove_file(&tmp);
        Error::Io {
            path: path.to_path_buf(),
            source,
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_directory_names_the_requested_file() {
        let path = std::env::temp_dir()
            .join(format!("sinmdm-atomic-missing-{}", std::process::id()))
            .join("x.bvh");
        let err = write_atomic(&path, b"x").unwrap_err();
        let Error::Io { path: named, .. } = &err else {
            panic!("{err}")
        };
        assert_eq!(named, &path);
        assert!(!err.to_string().contains(".tmp"), "{err}");
    }
}
