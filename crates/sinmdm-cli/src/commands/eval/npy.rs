//! A minimal reader (and, for tests and tools, writer) of NumPy `.npy` files: format versions 1–3,
//! little-endian `<f4` / `<f8` (and `|`/`=` on little-endian hosts), C order. Values come back as
//! f32 with their shape; anything else is a clear error.
//!
//! Written here instead of pulling in `npyz`/`ndarray-npy`: the format needed is one header dict
//! and a raw buffer, about a hundred lines, and those crates bring an `ndarray`/`zip` stack this
//! CLI has no other use for.

use anyhow::{Context, Result, bail};
use std::path::Path;

/// An array read from a `.npy` file.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyArray {
    /// The shape, outermost first.
    pub shape: Vec<usize>,
    /// The values in C (row-major) order.
    pub data: Vec<f32>,
}

const MAGIC: &[u8] = b"\x93NUMPY";

/// Reads a `.npy` file.
pub fn read(path: &Path) -> Result<NpyArray> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    parse(&bytes).with_context(|| format!("{}: not a readable .npy array", path.display()))
}

/// Parses the bytes of a `.npy` file.
pub fn parse(bytes: &[u8]) -> Result<NpyArray> {
    if bytes.len() < 10 || &bytes[..6] != MAGIC {
        bail!("missing the \\x93NUMPY magic");
    }
    let major = bytes[6];
    let (header_len, start) = match major {
        1 => (usize::from(u16::from_le_bytes([bytes[8], bytes[9]])), 10),
        2 | 3 => {
            if bytes.len() < 12 {
                bail!("truncated header");
            }
            let n = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
            (n as usize, 12)
        }
        v => bail!("unsupported .npy format version {v}"),
    };
    let end = start + header_len;
    if bytes.len() < end {
        bail!("truncated header");
    }
    let header = std::str::from_utf8(&bytes[start..end]).context("header is not text")?;
    let descr = dict_value(header, "descr").context("header has no 'descr'")?;
    let descr = descr.trim_matches(|c| c == '\'' || c == '"');
    let width = match descr {
        "<f4" | "|f4" | "=f4" | "f4" => 4,
        "<f8" | "|f8" | "=f8" | "f8" => 8,
        d => bail!(
            "dtype '{d}' is not supported (expected little-endian float32 '<f4' or float64 '<f8')"
        ),
    };
    if cfg!(target_endian = "big") && !descr.starts_with('<') {
        bail!("native-endian dtype '{descr}' on a big-endian host");
    }
    let fortran = dict_value(header, "fortran_order").context("header has no 'fortran_order'")?;
    if fortran.trim() != "False" {
        bail!("Fortran-order arrays are not supported (save with np.ascontiguousarray)");
    }
    let shape = parse_shape(dict_value(header, "shape").context("header has no 'shape'")?)?;
    let count = shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .context("shape overflows")?;
    let body = &bytes[end..];
    if body.len() != count * width {
        bail!(
            "shape {shape:?} needs {} bytes of data, the file has {}",
            count * width,
            body.len()
        );
    }
    let data = if width == 4 {
        body.chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect()
    } else {
        body.chunks_exact(8)
            .map(|b| f64::from_le_bytes(std::array::from_fn(|i| b[i])) as f32)
            .collect()
    };
    Ok(NpyArray { shape, data })
}

/// The raw text of `key`'s value in a Python dict literal (up to the next top-level comma).
fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let pos = header
        .find(&format!("'{key}'"))
        .or_else(|| header.find(&format!("\"{key}\"")))?;
    let rest = &header[pos + key.len() + 2..];
    let rest = rest.trim_start().strip_prefix(':')?.trim_start();
    let mut depth = 0usize;
    for (i, ch) in rest.char_indices() {
        match ch {
            '(' | '[' => depth += 1,
            ')' | ']' => depth = depth.saturating_sub(1),
            ',' | '}' if depth == 0 => return Some(rest[..i].trim()),
            _ => {}
        }
    }
    Some(rest.trim())
}

/// `(3, 4)`, `(5,)` or `()` → dims.
fn parse_shape(text: &str) -> Result<Vec<usize>> {
    let inner = text
        .trim()
        .strip_prefix('(')
        .and_then(|t| t.strip_suffix(')'))
        .with_context(|| format!("shape '{text}' is not a tuple"))?;
    inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.trim_end_matches('L')
                .parse::<usize>()
                .with_context(|| format!("shape entry '{s}' is not a number"))
        })
        .collect()
}

/// Serializes a C-order float32 array as `.npy` version 1.
#[cfg(test)]
pub fn to_bytes(shape: &[usize], data: &[f32]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(usize::to_string).collect();
    let shape_text = match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.join(", ")),
    };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape_text}, }}");
    // Pad so that the data starts on a 64-byte boundary, ending with a newline.
    let unpadded = MAGIC.len() + 4 + header.len() + 1;
    header.push_str(&" ".repeat((64 - unpadded % 64) % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + 4 * data.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_numpy_headers() {
        let data: Vec<f32> = (0..24).map(|i| i as f32 * 0.5 - 3.0).collect();
        let bytes = to_bytes(&[2, 3, 4], &data);
        assert_eq!((bytes.len() - 4 * 24) % 64, 0);
        let a = parse(&bytes).unwrap();
        assert_eq!(a.shape, vec![2, 3, 4]);
        assert_eq!(a.data, data);
        // A header as numpy writes it for float64 (version 1, shape (2,)).
        let mut f8 = b"\x93NUMPY\x01\x00".to_vec();
        let h = "{'descr': '<f8', 'fortran_order': False, 'shape': (2,), }          \n";
        f8.extend_from_slice(&(h.len() as u16).to_le_bytes());
        f8.extend_from_slice(h.as_bytes());
        f8.extend_from_slice(&1.25f64.to_le_bytes());
        f8.extend_from_slice(&(-2.5f64).to_le_bytes());
        let a = parse(&f8).unwrap();
        assert_eq!((a.shape, a.data), (vec![2], vec![1.25, -2.5]));
    }

    #[test]
    fn bad_files_are_clear_errors() {
        let good = to_bytes(&[2, 2], &[1.0, 2.0, 3.0, 4.0]);
        let msg = |b: &[u8]| format!("{:#}", parse(b).unwrap_err());
        assert!(msg(b"hello world!").contains("magic"));
        let replace = |from: &[u8], to: &[u8]| {
            let mut b = good.clone();
            let at = b.windows(from.len()).position(|w| w == from).unwrap();
            b[at..at + to.len()].copy_from_slice(to);
            b
        };
        assert!(msg(&replace(b"<f4", b"<i4")).contains("'<i4' is not supported"));
        assert!(msg(&replace(b"False", b"True ")).contains("Fortran"));
        assert!(msg(&good[..good.len() - 2]).contains("needs 16 bytes"));
    }
}
