//! Raw feature arrays for `sinmdm eval --features`: `.npy` (see [`super::npy`]) or
//! `.safetensors` (F32/F64; the named tensor, else the first one in the file), shaped `[T, D]`
//! (one motion) or `[S, T, D]` (S motions of T frames), row-major, one row per frame.

use super::npy;
use anyhow::{Context, Result, bail};
use safetensors::{Dtype, SafeTensors};
use sinmdm_motion::metrics::Features;
use std::path::Path;

/// An array with its shape, from either format.
struct Array {
    shape: Vec<usize>,
    data: Vec<f32>,
    /// Where it came from, for messages (`file` or `file:tensor`).
    source: String,
}

fn read_safetensors(path: &Path, key: Option<&str>) -> Result<Array> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let st = SafeTensors::deserialize(&bytes)
        .map_err(|e| anyhow::anyhow!("{}: not a safetensors file ({e})", path.display()))?;
    let name = match key {
        Some(k) => k.to_string(),
        None => {
            let (_, meta) = SafeTensors::read_metadata(&bytes)
                .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
            meta.offset_keys()
                .into_iter()
                .next()
                .with_context(|| format!("{}: holds no tensor", path.display()))?
        }
    };
    let view = st.tensor(&name).map_err(|_| {
        anyhow::anyhow!(
            "{}: no tensor named '{name}' (it has: {})",
            path.display(),
            st.names().join(", ")
        )
    })?;
    let raw = view.data();
    let data = match view.dtype() {
        Dtype::F32 => raw
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect(),
        Dtype::F64 => raw
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(std::array::from_fn(|i| b[i])) as f32)
            .collect(),
        d => bail!(
            "{}:{name}: dtype {d:?} is not supported (expected F32 or F64)",
            path.display()
        ),
    };
    Ok(Array {
        shape: view.shape().to_vec(),
        data,
        source: format!("{}:{name}", path.display()),
    })
}

fn read_array(path: &Path, key: Option<&str>) -> Result<Array> {
    if !path.exists() {
        bail!("{}: no such file", path.display());
    }
    match path.extension().and_then(|e| e.to_str()) {
        Some("npy") => {
            let a = npy::read(path)?;
            Ok(Array {
                shape: a.shape,
                data: a.data,
                source: path.display().to_string(),
            })
        }
        Some("safetensors") => read_safetensors(path, key),
        _ => bail!(
            "{}: expected a .npy or .safetensors feature file",
            path.display()
        ),
    }
}

/// The motions of a feature file: `[T, D]` gives one, `[S, T, D]` gives S. `drop_last` trailing
/// channels are removed (6 for a raw sinmdm representation).
pub fn read_motions(path: &Path, key: Option<&str>, drop_last: usize) -> Result<Vec<Features>> {
    let a = read_array(path, key)?;
    let (s, t, d) = match a.shape[..] {
        [t, d] => (1, t, d),
        [s, t, d] => (s, t, d),
        _ => bail!(
            "{}: shape {:?}; expected [frames, channels] or [samples, frames, channels]",
            a.source,
            a.shape
        ),
    };
    if s == 0 || t == 0 || d == 0 {
        bail!("{}: shape {:?} is empty", a.source, a.shape);
    }
    if drop_last >= d {
        bail!(
            "{}: --drop-last {drop_last} leaves no channel of {d}",
            a.source
        );
    }
    a.data
        .chunks_exact(t * d)
        .map(|m| {
            let f = Features::new(m.to_vec(), t, d)?;
            Ok(if drop_last > 0 {
                f.without_last_channels(drop_last)?
            } else {
                f
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_and_safetensors_shapes() {
        let dir = std::env::temp_dir().join(format!("sinmdm_ff_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let data: Vec<f32> = (0..2 * 5 * 4).map(|i| i as f32).collect();
        let p = dir.join("s.npy");
        std::fs::write(&p, npy::to_bytes(&[2, 5, 4], &data)).unwrap();
        let m = read_motions(&p, None, 1).unwrap();
        assert_eq!(m.len(), 2);
        assert_eq!((m[1].frames(), m[1].dim()), (5, 3));
        assert_eq!(m[1].get(0, 0), 20.0);

        let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        let b = dir.join("s.safetensors");
        let views = [
            (
                "b_second",
                safetensors::tensor::TensorView::new(Dtype::F32, vec![10, 4], &bytes[..160])
                    .unwrap(),
            ),
            (
                "a_first",
                safetensors::tensor::TensorView::new(Dtype::F32, vec![2, 5, 4], &bytes).unwrap(),
            ),
        ];
        safetensors::serialize_to_file(views, None, &b).unwrap();
        let all = read_motions(&b, None, 0).unwrap();
        let named = read_motions(&b, Some("b_second"), 0).unwrap();
        // serialize orders equal dtypes by name, so "a_first" is first in the file.
        assert_eq!(all.len(), 2);
        assert_eq!((named[0].frames(), named[0].dim()), (10, 4));
        let err = format!("{:#}", read_motions(&b, Some("nope"), 0).unwrap_err());
        assert!(err.contains("no tensor named 'nope'"), "{err}");
        let err = format!(
            "{:#}",
            read_motions(&dir.join("x.npy"), None, 0).unwrap_err()
        );
        assert!(err.contains("no such file"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
