//! Import of reference (PyTorch) SinMDM weights from safetensors. This is the ONLY file that
//! knows the reference key names (MODEL.md §2.9) and PyTorch layouts:
//!
//! * `Linear` weights are `[out, in]` (Burn stores `[in, out]`: transposed here);
//! * `Conv1d` weights are `[out, in, k]` (same as Burn);
//! * QnA `to_v` / `to_out` weights are `[C, C, 1, 1]` (Burn conv1d `[C, C, 1]`);
//! * QnA `rpe` is `[H, 1, 1, 3]` (stored here as `[H, 3]`);
//! * GroupNorm `weight`/`bias` are Burn's `gamma`/`beta`.
//!
//! Values may be F32 or BF16 (widened exactly to f32). Errors name the key and the shapes.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use burn::module::Param;
use burn::nn::conv::Conv1d;
use burn::nn::{GroupNorm, Linear};
use burn::prelude::*;
use safetensors::{Dtype, SafeTensors};

use crate::embedding::TimestepEmbedding;
use crate::error::{Error, Result};
use crate::qna::QnaBlock;
use crate::resblock::ResBlock;
use crate::unet::UNet;

/// One safetensors file (or buffer) of reference-named weights, kept in memory.
#[derive(Debug, Clone)]
pub struct ReferenceWeights {
    bytes: Vec<u8>,
    origin: PathBuf,
}

impl ReferenceWeights {
    /// Reads a file into memory (the header is parsed at load time).
    pub fn read(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(Self {
            bytes,
            origin: path.to_path_buf(),
        })
    }

    /// Wraps an in-memory safetensors buffer; errors name it `<bytes>`.
    pub fn from_bytes(bytes: Vec<u8>) -> Self {
        Self {
            bytes,
            origin: PathBuf::from("<bytes>"),
        }
    }
}

/// Loads every parameter of `model` from a reference checkpoint file. All keys are required and
/// no unknown key is allowed.
pub fn load_reference_safetensors(model: UNet, path: &Path) -> Result<UNet> {
    load_reference_layers(model, &[ReferenceWeights::read(path)?])
}

/// [`load_reference_safetensors`] from an in-memory buffer.
pub fn load_reference_bytes(model: UNet, bytes: &[u8]) -> Result<UNet> {
    load_reference_layers(model, &[ReferenceWeights::from_bytes(bytes.to_vec())])
}

/// Loads every parameter from a stack of files where a later layer's tensor replaces an earlier
/// one of the same key (e.g. `unet_c174/weights` then `unet_c189/weights_delta`). Shapes are
/// checked on the tensor that wins; every key must be found in some layer and every key of every
/// layer must belong to the network.
pub fn load_reference_layers(model: UNet, layers: &[ReferenceWeights]) -> Result<UNet> {
    apply(model, layers, true)
}

/// Replaces only the parameters whose keys appear in `path`, leaving the others untouched.
/// Unknown keys and wrong shapes are errors.
pub fn overwrite_from_safetensors(model: UNet, path: &Path) -> Result<UNet> {
    apply(model, &[ReferenceWeights::read(path)?], false)
}

/// [`overwrite_from_safetensors`] from an in-memory buffer.
pub fn overwrite_from_bytes(model: UNet, bytes: &[u8]) -> Result<UNet> {
    apply(
        model,
        &[ReferenceWeights::from_bytes(bytes.to_vec())],
        false,
    )
}

fn apply(mut model: UNet, layers: &[ReferenceWeights], require_all: bool) -> Result<UNet> {
    let parsed = layers
        .iter()
        .map(|w| {
            SafeTensors::deserialize(&w.bytes)
                .map(|st| (st, w.origin.as_path()))
                .map_err(|e| Error::Checkpoint {
                    path: w.origin.clone(),
                    reason: format!("not a safetensors file: {e}"),
                })
        })
        .collect::<Result<Vec<_>>>()?;
    let mut loader = Loader {
        layers: parsed,
        require_all,
        known: BTreeSet::new(),
    };
    loader.unet(&mut model)?;
    for (st, origin) in &loader.layers {
        if let Some(unknown) = st.names().into_iter().find(|k| !loader.known.contains(*k)) {
            return Err(Error::Checkpoint {
                path: origin.to_path_buf(),
                reason: format!(
                    "unexpected tensor `{unknown}`: not a parameter of this network \
                     (wrong architecture?)"
                ),
            });
        }
    }
    Ok(model)
}

/// How a reference tensor maps onto a Burn parameter.
#[derive(Clone, Copy)]
enum Layout {
    /// Same shape and memory order.
    Same,
    /// Torch `[out, in]` → Burn `[in, out]`.
    LinearWeight,
    /// Torch has extra singleton axes; same memory order. The torch shape is given.
    Reshape(&'static [Axis]),
}

/// An axis of a [`Layout::Reshape`] torch shape: one of the Burn axes, or a singleton.
#[derive(Clone, Copy)]
enum Axis {
    Burn(usize),
    One,
}

struct Loader<'a> {
    layers: Vec<(SafeTensors<'a>, &'a Path)>,
    require_all: bool,
    known: BTreeSet<String>,
}

impl Loader<'_> {
    fn unet(&mut self, m: &mut UNet) -> Result<()> {
        self.time_embed("time_embed", &mut m.time_embed)?;
        self.conv("input_blocks.0.0", &mut m.input_conv)?;
        self.resblock("input_blocks.1.0", &mut m.in1_res)?;
        self.qna_block("input_blocks.1.1", &mut m.in1_attn)?;
        self.resblock("output_blocks.0.0", &mut m.out0_res)?;
        self.qna_block("output_blocks.0.1", &mut m.out0_attn)?;
        self.resblock("output_blocks.1.0", &mut m.out1_res)?;
        self.qna_block("output_blocks.1.1", &mut m.out1_attn)?;
        self.group_norm("out.0", &mut m.out_norm)?;
        self.conv("out.2", &mut m.out_conv)
    }

    fn time_embed(&mut self, p: &str, m: &mut TimestepEmbedding) -> Result<()> {
        self.linear(&format!("{p}.0"), &mut m.linear1)?;
        self.linear(&format!("{p}.2"), &mut m.linear2)
    }

    fn resblock(&mut self, p: &str, m: &mut ResBlock) -> Result<()> {
        self.group_norm(&format!("{p}.in_layers.0"), &mut m.in_norm)?;
        self.conv(&format!("{p}.in_layers.2"), &mut m.in_conv)?;
        self.linear(&format!("{p}.emb_layers.1"), &mut m.emb_linear)?;
        self.group_norm(&format!("{p}.out_layers.0"), &mut m.out_norm)?;
        self.conv(&format!("{p}.out_layers.3"), &mut m.out_conv)?;
        if let Some(skip) = &mut m.skip {
            self.conv(&format!("{p}.skip_connection"), skip)?;
        }
        Ok(())
    }

    fn qna_block(&mut self, p: &str, m: &mut QnaBlock) -> Result<()> {
        const CONV_1X1: &[Axis] = &[Axis::Burn(0), Axis::Burn(1), Axis::One, Axis::One];
        const RPE: &[Axis] = &[Axis::Burn(0), Axis::One, Axis::One, Axis::Burn(1)];
        self.group_norm(&format!("{p}.norm"), &mut m.norm)?;
        let a = &mut m.attention;
        let p = format!("{p}.attention");
        self.param(&format!("{p}.query"), Layout::Same, &mut a.query)?;
        self.param(&format!("{p}.Wk"), Layout::Same, &mut a.wk)?;
        self.param(&format!("{p}.Wk_bias"), Layout::Same, &mut a.wk_bias)?;
        self.param(&format!("{p}.rpe"), Layout::Reshape(RPE), &mut a.rpe)?;
        for (name, conv) in [("to_v", &mut a.to_v), ("to_out", &mut a.to_out)] {
            self.param(
                &format!("{p}.{name}.weight"),
                Layout::Reshape(CONV_1X1),
                &mut conv.weight,
            )?;
            self.bias(&format!("{p}.{name}.bias"), &mut conv.bias)?;
        }
        Ok(())
    }

    fn linear(&mut self, p: &str, m: &mut Linear) -> Result<()> {
        self.param(&format!("{p}.weight"), Layout::LinearWeight, &mut m.weight)?;
        self.bias(&format!("{p}.bias"), &mut m.bias)
    }

    fn conv(&mut self, p: &str, m: &mut Conv1d) -> Result<()> {
        self.param(&format!("{p}.weight"), Layout::Same, &mut m.weight)?;
        self.bias(&format!("{p}.bias"), &mut m.bias)
    }

    fn group_norm(&mut self, p: &str, m: &mut GroupNorm) -> Result<()> {
        self.bias(&format!("{p}.weight"), &mut m.gamma)?;
        self.bias(&format!("{p}.bias"), &mut m.beta)
    }

    /// An optional 1-D parameter (biases, GroupNorm affine); our modules always have them.
    fn bias(&mut self, key: &str, p: &mut Option<Param<Tensor<1>>>) -> Result<()> {
        match p {
            Some(p) => self.param(key, Layout::Same, p),
            None => Ok(()),
        }
    }

    fn param<const D: usize>(
        &mut self,
        key: &str,
        layout: Layout,
        p: &mut Param<Tensor<D>>,
    ) -> Result<()> {
        self.known.insert(key.to_string());
        let burn_shape: Vec<usize> = p.lazy_shape().iter().copied().collect();
        let torch_shape: Vec<usize> = match layout {
            Layout::Same => burn_shape.clone(),
            Layout::LinearWeight => vec![burn_shape[1], burn_shape[0]],
            Layout::Reshape(axes) => axes
                .iter()
                .map(|a| match a {
                    Axis::Burn(i) => burn_shape[*i],
                    Axis::One => 1,
                })
                .collect(),
        };
        let Some(view) = self
            .layers
            .iter()
            .rev()
            .find_map(|(st, _)| st.tensor(key).ok())
        else {
            return if self.require_all {
                Err(Error::MissingTensor {
                    key: key.to_string(),
                })
            } else {
                Ok(())
            };
        };
        if view.shape() != torch_shape.as_slice() {
            return Err(Error::Shape {
                key: key.to_string(),
                expected: torch_shape,
                found: view.shape().to_vec(),
            });
        }
        let mut values = widen(key, view.dtype(), view.data())?;
        if let Layout::LinearWeight = layout {
            values = transpose(&values, torch_shape[0], torch_shape[1]);
        }
        let device = p.lazy_device();
        let tensor = Tensor::<D>::from_data(TensorData::new(values, burn_shape), &device);
        let id = p.id;
        let mut fresh = Param::from_tensor(tensor);
        // Keep the identity so an optimizer state keyed by ParamId stays attached.
        fresh.id = id;
        *p = fresh;
        Ok(())
    }
}

/// Little-endian F32 or BF16 bytes → f32 (BF16 widening is exact).
fn widen(key: &str, dtype: Dtype, data: &[u8]) -> Result<Vec<f32>> {
    match dtype {
        Dtype::F32 => Ok(data
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect()),
        Dtype::BF16 => Ok(data
            .chunks_exact(2)
            .map(|b| f32::from_bits((u16::from_le_bytes([b[0], b[1]]) as u32) << 16))
            .collect()),
        other => Err(Error::Dtype {
            key: key.to_string(),
            found: format!("{other:?}"),
        }),
    }
}

/// Row-major `[rows, cols]` → `[cols, rows]`.
fn transpose(v: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut out = vec![0.0; v.len()];
    for r in 0..rows {
        for c in 0..cols {
            out[c * rows + r] = v[r * cols + c];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::UNetConfig;
    use safetensors::tensor::TensorView;

    fn tiny(dev: &Device) -> UNet {
        UNetConfig::paper(3).with_width(32).init(dev).unwrap()
    }

    /// A safetensors buffer holding `(key, dtype, shape, raw bytes)` entries.
    fn file(entries: &[(&str, Dtype, Vec<usize>, Vec<u8>)]) -> Vec<u8> {
        let views: Vec<(String, TensorView)> = entries
            .iter()
            .map(|(k, dt, shape, bytes)| {
                (
                    k.to_string(),
                    TensorView::new(*dt, shape.clone(), bytes).unwrap(),
                )
            })
            .collect();
        safetensors::serialize(views, None).unwrap()
    }

    fn f32_bytes(v: &[f32]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    #[test]
    fn wrong_shape_names_the_key() {
        let dev = Device::flex();
        let bytes = file(&[("out.2.bias", Dtype::F32, vec![4], f32_bytes(&[0.0; 4]))]);
        match overwrite_from_bytes(tiny(&dev), &bytes) {
            Err(Error::Shape {
                key,
                expected,
                found,
            }) => {
                assert_eq!(key, "out.2.bias");
                assert_eq!((expected, found), (vec![3], vec![4]));
            }
            other => panic!("expected Error::Shape, got {other:?}"),
        }
        let to_v = "input_blocks.1.1.attention.to_v.weight";
        let bytes = file(&[(to_v, Dtype::F32, vec![32, 32, 1], f32_bytes(&[0.0; 1024]))]);
        let err = overwrite_from_bytes(tiny(&dev), &bytes).unwrap_err();
        assert!(err.to_string().contains(to_v) && err.to_string().contains("[32, 32, 1, 1]"));
    }

    #[test]
    fn missing_unknown_and_dtype_errors() {
        let dev = Device::flex();
        let bytes = file(&[("out.2.bias", Dtype::F32, vec![3], f32_bytes(&[0.0; 3]))]);
        match load_reference_bytes(tiny(&dev), &bytes) {
            Err(Error::MissingTensor { key }) => assert_eq!(key, "time_embed.0.weight"),
            other => panic!("expected MissingTensor, got {other:?}"),
        }
        let bytes = file(&[("out.3.bias", Dtype::F32, vec![3], f32_bytes(&[0.0; 3]))]);
        let err = overwrite_from_bytes(tiny(&dev), &bytes).unwrap_err();
        assert!(matches!(err, Error::Checkpoint { .. }) && err.to_string().contains("out.3.bias"));
        let bytes = file(&[("out.2.bias", Dtype::F64, vec![3], vec![0u8; 24])]);
        let err = overwrite_from_bytes(tiny(&dev), &bytes).unwrap_err();
        assert!(matches!(err, Error::Dtype { ref key, .. } if key == "out.2.bias"));
        let err = load_reference_bytes(tiny(&dev), b"not safetensors").unwrap_err();
        assert!(matches!(err, Error::Checkpoint { .. }));
    }

    #[test]
    fn bf16_values_and_linear_transpose() {
        let dev = Device::flex();
        // BF16 1.5, −2.0, 0.25 (upper halves of their f32 bit patterns).
        let bf16: Vec<u8> = [1.5f32, -2.0, 0.25]
            .iter()
            .flat_map(|x| ((x.to_bits() >> 16) as u16).to_le_bytes())
            .collect();
        // time_embed.0 is Linear 32 → 128: torch weight [128, 32] with value 32·o + i.
        let w: Vec<f32> = (0..128 * 32).map(|v| v as f32).collect();
        let bytes = file(&[
            ("out.2.bias", Dtype::BF16, vec![3], bf16),
            (
                "time_embed.0.weight",
                Dtype::F32,
                vec![128, 32],
                f32_bytes(&w),
            ),
        ]);
        let net = overwrite_from_bytes(tiny(&dev), &bytes).unwrap();
        let bias = net.out_conv.bias.as_ref().unwrap().val();
        assert_eq!(
            bias.into_data().try_into_vec::<f32>().unwrap(),
            [1.5, -2.0, 0.25]
        );
        let lw = net.time_embed.linear1.weight.val();
        assert_eq!(lw.dims(), [32, 128]);
        let lw = lw.into_data().try_into_vec::<f32>().unwrap();
        assert_eq!(lw[5 * 128 + 7], (7 * 32 + 5) as f32); // burn [i, o] = torch [o, i]
        // The out conv weight is still zero, so the output is the bias on every frame.
        let x = Tensor::<3>::ones([1, 3, 4], &dev);
        let t = Tensor::<1, Int>::from_data(TensorData::new(vec![5i64], [1]), &dev);
        let y = net.forward(x, t).into_data().try_into_vec::<f32>().unwrap();
        assert_eq!(&y[..4], &[1.5; 4]);
        assert_eq!(&y[8..], &[0.25; 4]);
    }
}
