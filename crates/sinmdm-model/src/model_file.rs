//! The sinmdm model file: ONE safetensors file holding the network weights (tensors named by
//! their Burn module path, e.g. `in1_res.conv1.weight`, f32, Burn layouts) and, in the
//! safetensors `__metadata__`, the key `format = "sinmdm-model"` plus the key `sinmdm` whose
//! value is a JSON [`Header`]: magic, `format_version`, kind (model or checkpoint), the
//! [`ModelFile`] description (network config, training recipe, steps trained, source hash, fps
//! and the caller's opaque `motion` metadata, which this crate never interprets).
//!
//! A training checkpoint is the same format with kind `checkpoint`: its header also carries the
//! trainer state (step, RNG, parameter ids) and it holds one extra tensor
//! [`OPTIMIZER_TENSOR`] (U8, the AdamW state of `crate::adamw`). [`ModelFile::load`] reads both kinds, so
//! a checkpoint can be sampled from directly.
//!
//! Writes are atomic: the file is written to `<path>.tmp`, synced, then renamed over `path`.

use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::{Path, PathBuf};

use burn::prelude::*;
use burn::store::ModuleSnapshot;
use burn::store::burn_pack::Tensor as PackTensor;
use burn::tensor::{Bytes, DType};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};

use crate::config::UNetConfig;
use crate::error::{Error, Result};
use crate::train::TrainConfig;
use crate::unet::UNet;

/// The `format` metadata value (and header magic) of every sinmdm model file.
pub const FORMAT_MAGIC: &str = "sinmdm-model";
/// The format version this build reads and writes.
pub const FORMAT_VERSION: u32 = 1;
/// Conventional file extension.
pub const EXTENSION: &str = "sinmdm";
/// Name of the U8 tensor that holds a checkpoint's optimizer state.
pub const OPTIMIZER_TENSOR: &str = "__optimizer__";

/// The checkpoint blob holding the weight average, when the recipe keeps one (U8, see
/// [`crate::ema::Ema::to_bytes`]).
pub const EMA_TENSOR: &str = "__ema__";

const META_FORMAT: &str = "format";
const META_HEADER: &str = "sinmdm";

/// What the model was trained on, as given by the caller. `motion` is opaque here (the skeleton
/// and representation description of `sinmdm-motion`); it is stored and returned verbatim.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ModelSource {
    /// A hash of the training clip, to recognise it later (e.g. SHA-256 hex).
    pub hash: Option<String>,
    /// Frames per second of the training clip.
    pub fps: Option<f64>,
    /// Caller-defined motion metadata (skeleton, channel layout, units).
    #[serde(default)]
    pub motion: serde_json::Value,
}

/// The description stored with a model's weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelFile {
    /// The network's shape.
    pub unet: UNetConfig,
    /// The training recipe, if the model was trained by this crate.
    pub train: Option<TrainConfig>,
    /// Optimizer steps the weights have seen.
    pub steps_trained: usize,
    /// The training data's description.
    pub source: ModelSource,
}

/// Whether a file holds a finished model or a resumable training checkpoint.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FileKind {
    /// Weights and description only.
    Model,
    /// Also the optimizer and trainer state.
    Checkpoint,
}

/// The JSON header stored in the safetensors metadata.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Always [`FORMAT_MAGIC`].
    pub format: String,
    /// [`FORMAT_VERSION`] of the writer.
    pub format_version: u32,
    /// Model or checkpoint.
    pub kind: FileKind,
    /// The model description.
    pub model: ModelFile,
    /// Trainer state of a checkpoint (owned by [`crate::train`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checkpoint: Option<serde_json::Value>,
    /// Burn parameter id of each weight tensor (checkpoints only: the optimizer state is keyed
    /// by these ids).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub param_ids: Option<BTreeMap<String, u64>>,
}

impl Header {
    /// A header of this build's format.
    pub fn new(kind: FileKind, model: ModelFile) -> Self {
        Self {
            format: FORMAT_MAGIC.into(),
            format_version: FORMAT_VERSION,
            kind,
            model,
            checkpoint: None,
            param_ids: None,
        }
    }
}

/// A file read into memory with its header checked; its tensors are parsed on demand.
pub(crate) struct RawFile {
    path: PathBuf,
    bytes: Vec<u8>,
    pub(crate) header: Header,
}

impl ModelFile {
    /// A description for `unet` with no training history.
    pub fn new(unet: UNetConfig, source: ModelSource) -> Self {
        Self {
            unet,
            train: None,
            steps_trained: 0,
            source,
        }
    }

    /// Writes `model`'s weights with this description to `path` (atomically).
    pub fn save(&self, model: &UNet, path: &Path) -> Result<()> {
        if model.config() != &self.unet {
            return Err(Error::Invalid(
                "the model's configuration differs from the model file's `unet`".into(),
            ));
        }
        write_file(
            path,
            &Header::new(FileKind::Model, self.clone()),
            model,
            Vec::new(),
        )
    }

    /// Reads a model file (or a checkpoint) and builds its network on `device`.
    pub fn load(path: &Path, device: &Device) -> Result<(ModelFile, UNet)> {
        let raw = RawFile::read(path)?;
        let mut model = raw.load_model(device, false)?;
        // A checkpoint holds the raw weights; sample it the way its finished model would be.
        if raw.header.kind == FileKind::Checkpoint
            && let Some(ema) = raw.weight_average(&model)?
        {
            model = ema.apply(model);
        }
        Ok((raw.header.model, model))
    }

    /// Reads only the header of a model file or checkpoint (no weights are parsed).
    pub fn read_header(path: &Path) -> Result<Header> {
        Ok(RawFile::read(path)?.header)
    }
}

fn corrupt(path: &Path, reason: impl Into<String>) -> Error {
    Error::Corrupt {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

fn io_err(path: &Path, source: std::io::Error) -> Error {
    Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn to_safetensors_dtype(d: DType) -> Option<Dtype> {
    Some(match d {
        DType::F64 => Dtype::F64,
        DType::F32 | DType::Flex32 => Dtype::F32,
        DType::F16 => Dtype::F16,
        DType::BF16 => Dtype::BF16,
        DType::I64 => Dtype::I64,
        DType::I32 => Dtype::I32,
        DType::U8 => Dtype::U8,
        _ => return None,
    })
}

fn to_burn_dtype(d: Dtype) -> Option<DType> {
    Some(match d {
        Dtype::F64 => DType::F64,
        Dtype::F32 => DType::F32,
        Dtype::F16 => DType::F16,
        Dtype::BF16 => DType::BF16,
        Dtype::I64 => DType::I64,
        Dtype::I32 => DType::I32,
        Dtype::U8 => DType::U8,
        _ => return None,
    })
}

/// `<path>.tmp`, next to `path`.
fn tmp_path(path: &Path) -> PathBuf {
    let mut name = path
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    name.push(".tmp");
    path.with_file_name(name)
}

/// Writes `bytes` to `path` atomically (tmp file, fsync, rename).
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = tmp_path(path);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(io_err(path, e));
    }
    Ok(())
}

/// Serializes `model`'s weights (plus `extra` U8 blobs) with `header` into `path`. For a
/// checkpoint header, the parameter ids are filled in.
pub(crate) fn write_file(
    path: &Path,
    header: &Header,
    model: &UNet,
    extra: Vec<(String, Vec<u8>)>,
) -> Result<()> {
    let mut header = header.clone();
    let snapshots = model.collect(None, None, false);
    let mut owned: Vec<(String, Dtype, Vec<usize>, Bytes)> = Vec::with_capacity(snapshots.len());
    let mut ids = BTreeMap::new();
    for t in snapshots {
        let (name, dtype, shape, id, bytes) = t
            .into_parts()
            .map_err(|e| corrupt(path, format!("cannot read weight back: {e:?}")))?;
        let st = to_safetensors_dtype(dtype).ok_or_else(|| {
            Error::Invalid(format!("tensor `{name}` has dtype {dtype:?}, not storable"))
        })?;
        if let Some(id) = id {
            ids.insert(name.clone(), id);
        }
        owned.push((name, st, shape.to_vec(), bytes));
    }
    if header.kind == FileKind::Checkpoint {
        header.param_ids = Some(ids);
    }
    let extra: Vec<(String, Vec<usize>, Vec<u8>)> = extra
        .into_iter()
        .map(|(n, b)| {
            let len = b.len();
            (n, vec![len], b)
        })
        .collect();

    let mut views = Vec::with_capacity(owned.len() + extra.len());
    for (name, dtype, shape, bytes) in &owned {
        let view = TensorView::new(*dtype, shape.clone(), bytes)
            .map_err(|e| corrupt(path, format!("tensor `{name}`: {e}")))?;
        views.push((name.clone(), view));
    }
    for (name, shape, bytes) in &extra {
        let view = TensorView::new(Dtype::U8, shape.clone(), bytes)
            .map_err(|e| corrupt(path, format!("tensor `{name}`: {e}")))?;
        views.push((name.clone(), view));
    }
    let json = serde_json::to_string(&header)
        .map_err(|e| Error::Invalid(format!("cannot serialize the model header: {e}")))?;
    let meta = HashMap::from([
        (META_FORMAT.to_string(), FORMAT_MAGIC.to_string()),
        (META_HEADER.to_string(), json),
    ]);
    let bytes = safetensors::serialize(views, Some(meta))
        .map_err(|e| corrupt(path, format!("cannot serialize: {e}")))?;
    write_atomic(path, &bytes)
}

impl RawFile {
    /// Reads `path` and validates its header (magic, version) without parsing the tensors.
    pub(crate) fn read(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| io_err(path, e))?;
        let header = Self::parse_header(path, &bytes)?;
        Ok(Self {
            path: path.to_path_buf(),
            bytes,
            header,
        })
    }

    fn parse_header(path: &Path, bytes: &[u8]) -> Result<Header> {
        let meta = match SafeTensors::read_metadata(bytes) {
            Ok((_, meta)) => meta,
            Err(e) => {
                // A cut-off header still names the format near the start of the file.
                let head = &bytes[..bytes.len().min(4096)];
                let ours = head
                    .windows(FORMAT_MAGIC.len())
                    .any(|w| w == FORMAT_MAGIC.as_bytes());
                return Err(if ours {
                    corrupt(path, format!("unreadable header ({e})"))
                } else {
                    Error::NotAModel {
                        path: path.to_path_buf(),
                        reason: "not a safetensors file".into(),
                    }
                });
            }
        };
        let not_ours = |reason: &str| Error::NotAModel {
            path: path.to_path_buf(),
            reason: reason.into(),
        };
        let map = meta
            .metadata()
            .as_ref()
            .ok_or_else(|| not_ours("a safetensors file without sinmdm metadata"))?;
        match map.get(META_FORMAT) {
            Some(f) if f == FORMAT_MAGIC => {}
            Some(f) => return Err(not_ours(&format!("its format is `{f}`"))),
            None => return Err(not_ours("a safetensors file without sinmdm metadata")),
        }
        let json = map
            .get(META_HEADER)
            .ok_or_else(|| corrupt(path, "the `sinmdm` header is missing"))?;
        let value: serde_json::Value = serde_json::from_str(json)
            .map_err(|e| corrupt(path, format!("the header is not JSON: {e}")))?;
        let version = value
            .get("format_version")
            .and_then(|v| v.as_u64())
            .ok_or_else(|| corrupt(path, "the header has no format_version"))?;
        if version != u64::from(FORMAT_VERSION) {
            return Err(Error::FormatVersion {
                path: path.to_path_buf(),
                found: u32::try_from(version).unwrap_or(u32::MAX),
                supported: FORMAT_VERSION,
            });
        }
        let header: Header = serde_json::from_value(value)
            .map_err(|e| corrupt(path, format!("malformed header: {e}")))?;
        if header.format != FORMAT_MAGIC {
            return Err(not_ours(&format!(
                "its header magic is `{}`",
                header.format
            )));
        }
        Ok(header)
    }

    fn tensors(&self) -> Result<SafeTensors<'_>> {
        SafeTensors::deserialize(&self.bytes)
            .map_err(|e| corrupt(&self.path, format!("truncated or damaged data ({e})")))
    }

    /// The bytes of the U8 blob `name`, if present.
    /// A checkpoint's weight average for `model`, when its recipe keeps one.
    pub(crate) fn weight_average(&self, model: &UNet) -> Result<Option<crate::ema::Ema>> {
        let Some(decay) = self.header.model.train.as_ref().and_then(|t| t.ema) else {
            return Ok(None);
        };
        let blob = self
            .blob(EMA_TENSOR)?
            .ok_or_else(|| corrupt(&self.path, "the weight average is missing"))?;
        crate::ema::Ema::from_bytes(decay, &blob, model)
            .map(Some)
            .map_err(|e| corrupt(&self.path, e.to_string()))
    }

    pub(crate) fn blob(&self, name: &str) -> Result<Option<Vec<u8>>> {
        let st = self.tensors()?;
        match st.tensor(name) {
            Ok(view) if view.dtype() == Dtype::U8 => Ok(Some(view.data().to_vec())),
            Ok(_) => Err(corrupt(&self.path, format!("`{name}` is not a U8 tensor"))),
            Err(_) => Ok(None),
        }
    }

    /// Builds the network of the header's config on `device` and loads the weights. With
    /// `restore_ids`, each parameter gets the Burn parameter id it was saved with (needed for the
    /// optimizer state of a checkpoint).
    pub(crate) fn load_model(&self, device: &Device, restore_ids: bool) -> Result<UNet> {
        let path = &self.path;
        let st = self.tensors()?;
        let ids = if restore_ids {
            self.header.param_ids.as_ref()
        } else {
            None
        };
        let mut model = self.header.model.unet.init(device)?;
        let expected: HashMap<String, Vec<usize>> = model
            .collect(None, None, false)
            .into_iter()
            .map(|t| (t.name.clone(), t.shape.to_vec()))
            .collect();
        let mut packs = Vec::new();
        for (name, view) in st.iter() {
            if name.starts_with("__") {
                continue;
            }
            let Some(want) = expected.get(name) else {
                return Err(corrupt(path, format!("unexpected tensor `{name}`")));
            };
            if want.as_slice() != view.shape() {
                return Err(Error::Shape {
                    key: name.to_string(),
                    expected: want.clone(),
                    found: view.shape().to_vec(),
                });
            }
            let dtype = to_burn_dtype(view.dtype()).ok_or_else(|| Error::Dtype {
                key: name.to_string(),
                found: format!("{:?}", view.dtype()),
            })?;
            packs.push(PackTensor::new(
                name.to_string(),
                dtype,
                view.shape().to_vec(),
                ids.and_then(|m| m.get(name).copied()),
                Bytes::from_bytes_vec(view.data().to_vec()),
            ));
        }
        let mut names: Vec<&String> = expected.keys().collect();
        names.sort();
        for name in names {
            if st.tensor(name).is_err() {
                return Err(Error::MissingTensor { key: name.clone() });
            }
        }
        let result = model.apply(packs, None, None, false);
        if let Some(e) = result.errors.first() {
            return Err(corrupt(path, e.to_string()));
        }
        if let Some((key, _)) = result.missing.first() {
            return Err(Error::MissingTensor { key: key.clone() });
        }
        Ok(model)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp_dir(tag: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("sinmdm-model-file-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn tiny() -> UNetConfig {
        UNetConfig::paper(5).with_width(32)
    }

    fn source() -> ModelSource {
        ModelSource {
            hash: Some("abc123".into()),
            fps: Some(30.0),
            motion: serde_json::json!({"skeleton": {"joints": ["Hips", "Spine"]}, "layout": 7}),
        }
    }

    /// A network with non-zero weights everywhere (a fresh one has zero output convs).
    fn random_model(cfg: &UNetConfig, dev: &Device) -> UNet {
        struct Fill(u32);
        impl burn::module::ModuleMapper for Fill {
            fn map_float<const D: usize>(
                &mut self,
                param: burn::module::Param<Tensor<D>>,
            ) -> burn::module::Param<Tensor<D>> {
                self.0 += 1;
                let k = self.0 as f32;
                param.map(|t| t.ones_like().mul_scalar(0.01 * k))
            }
        }
        cfg.init(dev).unwrap().map(&mut Fill(0))
    }

    fn flat(model: &UNet) -> Vec<(String, Vec<f32>)> {
        model
            .collect(None, None, false)
            .into_iter()
            .map(|t| {
                let name = t.name.clone();
                let bytes = t.into_bytes().unwrap();
                (name, bytemuck_f32(&bytes))
            })
            .collect()
    }

    fn bytemuck_f32(b: &[u8]) -> Vec<f32> {
        b.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    }

    #[test]
    fn round_trip_keeps_weights_and_description() {
        let dev = Device::flex();
        let dir = tmp_dir("rt");
        let path = dir.join("m.sinmdm");
        let cfg = tiny();
        let model = random_model(&cfg, &dev);
        let mut mf = ModelFile::new(cfg.clone(), source());
        mf.steps_trained = 42;
        mf.train = Some(TrainConfig::tiny(5));
        mf.save(&model, &path).unwrap();
        assert!(!tmp_path(&path).exists());
        let (back, loaded) = ModelFile::load(&path, &dev).unwrap();
        assert_eq!(back, mf);
        assert_eq!(flat(&loaded), flat(&model));
        let h = ModelFile::read_header(&path).unwrap();
        assert_eq!(h.kind, FileKind::Model);
        assert_eq!(h.format_version, FORMAT_VERSION);
        // Same outputs.
        let x = Tensor::<3>::ones([1, 5, 6], &dev);
        let t = Tensor::<1, Int>::from_data(TensorData::new(vec![3i64], [1]), &dev);
        let a = model.forward(x.clone(), t.clone()).into_data();
        let b = loaded.forward(x, t).into_data();
        assert_eq!(a, b);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn clear_errors_for_bad_files() {
        let dev = Device::flex();
        let dir = tmp_dir("bad");
        let cfg = tiny();
        let model = random_model(&cfg, &dev);
        let good = dir.join("good.sinmdm");
        ModelFile::new(cfg.clone(), source())
            .save(&model, &good)
            .unwrap();
        let bytes = std::fs::read(&good).unwrap();

        // Not a model at all.
        let bvh = dir.join("clip.bvh");
        std::fs::write(&bvh, b"HIERARCHY\nROOT Hips\n{\n").unwrap();
        let e = ModelFile::load(&bvh, &dev).unwrap_err();
        assert!(matches!(e, Error::NotAModel { .. }), "{e}");

        // A safetensors file of someone else.
        let other = dir.join("other.safetensors");
        let data = [0u8; 4];
        let view = TensorView::new(Dtype::F32, vec![1], &data).unwrap();
        std::fs::write(&other, safetensors::serialize([("w", view)], None).unwrap()).unwrap();
        let e = ModelFile::load(&other, &dev).unwrap_err();
        assert!(matches!(e, Error::NotAModel { .. }), "{e}");

        // Truncated data.
        let cut = dir.join("cut.sinmdm");
        std::fs::write(&cut, &bytes[..bytes.len() - 100]).unwrap();
        let e = ModelFile::load(&cut, &dev).unwrap_err();
        assert!(matches!(e, Error::Corrupt { .. }), "{e}");
        // Truncated inside the header.
        std::fs::write(&cut, &bytes[..200]).unwrap();
        let e = ModelFile::load(&cut, &dev).unwrap_err();
        assert!(matches!(e, Error::Corrupt { .. }), "{e}");

        // A newer format version.
        let mut header = Header::new(FileKind::Model, ModelFile::new(cfg.clone(), source()));
        header.format_version = FORMAT_VERSION + 1;
        let newer = dir.join("newer.sinmdm");
        write_file(&newer, &header, &model, Vec::new()).unwrap();
        let e = ModelFile::load(&newer, &dev).unwrap_err();
        assert!(
            matches!(e, Error::FormatVersion { found, supported, .. } if found == FORMAT_VERSION + 1 && supported == FORMAT_VERSION),
            "{e}"
        );
        assert!(e.to_string().contains("upgrade"), "{e}");

        // A missing tensor is named.
        let st = SafeTensors::deserialize(&bytes).unwrap();
        let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
        let drop_name = "out_conv.weight";
        let kept: Vec<(String, TensorView<'_>)> = st
            .tensors()
            .into_iter()
            .filter(|(n, _)| n != drop_name)
            .collect();
        assert_eq!(kept.len() + 1, st.len());
        let missing = dir.join("missing.sinmdm");
        std::fs::write(
            &missing,
            safetensors::serialize(kept, meta.metadata().clone()).unwrap(),
        )
        .unwrap();
        let e = ModelFile::load(&missing, &dev).unwrap_err();
        assert!(
            matches!(&e, Error::MissingTensor { key } if key == drop_name),
            "{e}"
        );

        std::fs::remove_dir_all(&dir).ok();
    }
}
