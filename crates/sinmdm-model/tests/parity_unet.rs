//! Parity of the QnA-UNet with the reference vectors (`unet_c174/`, `unet_c189/`, see
//! vectors/README.md). Vectors are found at `$SINMDM_VECTORS`, else `$SINMDM_SHARED/vectors`,
//! else `<workspace>/../shared/vectors`; if absent every test prints a skip notice and passes.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use safetensors::{Dtype, SafeTensors};
use sinmdm_model::config::UNetConfig;
use sinmdm_model::device::{DeviceKind, device};
use sinmdm_model::import::{ReferenceWeights, load_reference_layers, load_reference_safetensors};
use sinmdm_model::unet::UNet;

/// Hard limit on y (README: target 1e-5, hard 1e-4).
const Y_HARD: f32 = 1e-4;
/// Relative limit on intermediates (× max|ref|).
const ACT_REL: f32 = 1e-5;

fn vectors_dir() -> Option<PathBuf> {
    if let Ok(v) = std::env::var("SINMDM_VECTORS") {
        return Some(PathBuf::from(v)).filter(|p| p.is_dir());
    }
    let shared = match std::env::var("SINMDM_SHARED") {
        Ok(s) => PathBuf::from(s),
        Err(_) => {
            let mut dir = Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf();
            loop {
                let toml = dir.join("Cargo.toml");
                if std::fs::read_to_string(&toml).is_ok_and(|s| s.contains("[workspace]")) {
                    break dir.join("..").join("shared");
                }
                if !dir.pop() {
                    return None;
                }
            }
        }
    };
    Some(shared.join("vectors")).filter(|p| p.is_dir())
}

macro_rules! vectors_or_skip {
    () => {
        match vectors_dir() {
            Some(v) => v,
            None => {
                println!("skipping: ../shared not found");
                return;
            }
        }
    };
}

/// A host tensor read from a vector file.
struct HostTensor {
    shape: Vec<usize>,
    values: Vec<f32>,
}

fn read(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn f32_tensor(st: &SafeTensors, key: &str) -> HostTensor {
    let v = st.tensor(key).unwrap_or_else(|e| panic!("{key}: {e}"));
    assert_eq!(v.dtype(), Dtype::F32, "{key}");
    HostTensor {
        shape: v.shape().to_vec(),
        values: v
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect(),
    }
}

fn i64_steps(st: &SafeTensors, key: &str, dev: &Device) -> Tensor<1, Int> {
    let v = st.tensor(key).unwrap_or_else(|e| panic!("{key}: {e}"));
    assert_eq!(v.dtype(), Dtype::I64, "{key}");
    let steps: Vec<i64> = v
        .data()
        .chunks_exact(8)
        .map(|b| i64::from_le_bytes(b.try_into().unwrap()))
        .collect();
    let n = steps.len();
    Tensor::from_data(TensorData::new(steps, [n]), dev)
}

/// `[B, ..., F]` motion from a vector file as `[B, prod(middle), F]`.
fn motion(t: &HostTensor, dev: &Device) -> Tensor<3> {
    let b = t.shape[0];
    let f = *t.shape.last().unwrap();
    let c = t.values.len() / (b * f);
    Tensor::from_data(TensorData::new(t.values.clone(), [b, c, f]), dev)
}

/// (max abs error, max |ref|) of `got` against `want` (same element count, row-major).
fn compare<const D: usize>(name: &str, got: Tensor<D>, want: &HostTensor) -> (f32, f32) {
    let got = got.into_data().try_into_vec::<f32>().unwrap();
    assert_eq!(got.len(), want.values.len(), "{name}: element count");
    let err = got
        .iter()
        .zip(&want.values)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    assert!(err.is_finite(), "{name}: non-finite output");
    let scale = want.values.iter().map(|v| v.abs()).fold(0f32, f32::max);
    println!(
        "{name}: max abs err {err:.3e} (max |ref| {scale:.3e}, rel {:.3e})",
        err / scale
    );
    (err, scale)
}

fn c174_model(vectors: &Path, dev: &Device) -> UNet {
    let net = UNetConfig::paper(174).init(dev).unwrap();
    load_reference_safetensors(net, &vectors.join("unet_c174/weights.safetensors")).unwrap()
}

#[test]
fn parity_unet_c174_even() {
    let vectors = vectors_or_skip!();
    let dev = device(DeviceKind::Flex).unwrap();
    let net = c174_model(&vectors, &dev);
    assert_eq!(net.num_params(), 5_262_546);
    let io_bytes = read(&vectors.join("unet_c174/io.safetensors"));
    let io = SafeTensors::deserialize(&io_bytes).unwrap();
    let x = f32_tensor(&io, "x");
    assert_eq!(x.shape, [2, 174, 1, 64]);
    let y = net.forward(motion(&x, &dev), i64_steps(&io, "t", &dev));
    assert_eq!(y.dims(), [2, 174, 64]);
    let (err, _) = compare("y (c174, F=64)", y, &f32_tensor(&io, "y"));
    assert!(err <= Y_HARD, "y error {err:e} > {Y_HARD:e}");
}

#[test]
fn parity_unet_c174_odd() {
    let vectors = vectors_or_skip!();
    let dev = device(DeviceKind::Flex).unwrap();
    let net = c174_model(&vectors, &dev);
    let io_bytes = read(&vectors.join("unet_c174/io.safetensors"));
    let io = SafeTensors::deserialize(&io_bytes).unwrap();
    let inter_bytes = read(&vectors.join("unet_c174/intermediates.safetensors"));
    let inter = SafeTensors::deserialize(&inter_bytes).unwrap();
    let x = f32_tensor(&io, "x_odd");
    assert_eq!(x.shape, [1, 174, 1, 37]);
    let (y, acts) = net.forward_with_intermediates(motion(&x, &dev), i64_steps(&io, "t_odd", &dev));
    assert_eq!(y.dims(), [1, 174, 37]);
    assert_eq!(acts.out_padded.dims(), [1, 174, 38]);
    let (err, scale) = compare(
        "odd_out_padded",
        acts.out_padded,
        &f32_tensor(&inter, "odd_out_padded"),
    );
    assert!(err <= ACT_REL * scale.max(1.0));
    let (err, _) = compare("y_odd (c174, F=37)", y, &f32_tensor(&io, "y_odd"));
    assert!(err <= Y_HARD, "y_odd error {err:e} > {Y_HARD:e}");
}

#[test]
fn parity_unet_c174_intermediates() {
    let vectors = vectors_or_skip!();
    let dev = device(DeviceKind::Flex).unwrap();
    let net = c174_model(&vectors, &dev);
    let io_bytes = read(&vectors.join("unet_c174/io.safetensors"));
    let io = SafeTensors::deserialize(&io_bytes).unwrap();
    let inter_bytes = read(&vectors.join("unet_c174/intermediates.safetensors"));
    let inter = SafeTensors::deserialize(&inter_bytes).unwrap();
    let x = motion(&f32_tensor(&io, "x"), &dev);
    let t = i64_steps(&io, "t", &dev);
    let t_max = t.clone().max().into_scalar::<i64>() as f32;
    let (_, a) = net.forward_with_intermediates(x, t);
    // The sinusoid's argument t·f_i is as large as ~800 rad: one ulp of a frequency (torch's
    // vectorised exp is not correctly rounded) moves it by t·ε, so its bound is t_max·ε.
    let sinusoid_tol = t_max * f32::EPSILON;
    let (err, _) = compare(
        "temb_sinusoid",
        a.temb_sinusoid,
        &f32_tensor(&inter, "temb_sinusoid"),
    );
    let mut failures = Vec::new();
    if err > sinusoid_tol {
        failures.push(format!("temb_sinusoid: {err:e} > {sinusoid_tol:e}"));
    }
    let mut worst_rel = 0f32;
    let mut check = |name: &str, got: Tensor<3>| {
        let (err, scale) = compare(name, got, &f32_tensor(&inter, name));
        worst_rel = worst_rel.max(err / scale);
        if err > ACT_REL * scale {
            failures.push(format!("{name}: {err:e} > {ACT_REL:e} × {scale:e}"));
        }
    };
    check("emb", a.emb.unsqueeze_dim(2));
    check("h0", a.h0);
    check("in1_res", a.in1_res);
    check("in1_qna_core", a.in1_qna_core);
    check("h1", a.h1);
    check("h2", a.h2);
    check("h3", a.h3);
    check("out_padded", a.out_padded);
    println!("worst relative error after the sinusoid {worst_rel:.3e}");
    assert!(failures.is_empty(), "{failures:#?}");
}

#[test]
fn parity_unet_c189() {
    let vectors = vectors_or_skip!();
    let dev = device(DeviceKind::Flex).unwrap();
    let net = UNetConfig::paper(189).init(&dev).unwrap();
    let layers = [
        ReferenceWeights::read(&vectors.join("unet_c174/weights.safetensors")).unwrap(),
        ReferenceWeights::read(&vectors.join("unet_c189/weights_delta.safetensors")).unwrap(),
    ];
    let net = load_reference_layers(net, &layers).unwrap();
    assert_eq!(net.num_params(), 5_285_601);
    let io_bytes = read(&vectors.join("unet_c189/io.safetensors"));
    let io = SafeTensors::deserialize(&io_bytes).unwrap();
    let x = f32_tensor(&io, "x");
    assert_eq!(x.shape, [2, 21, 9, 64]);
    let y = net.forward(motion(&x, &dev), i64_steps(&io, "t", &dev));
    assert_eq!(y.dims(), [2, 189, 64]);
    let (err, _) = compare("y (c189, F=64)", y, &f32_tensor(&io, "y"));
    assert!(err <= Y_HARD, "y error {err:e} > {Y_HARD:e}");
}

#[test]
fn parity_c174_weights_refuse_a_c189_network() {
    let vectors = vectors_or_skip!();
    let dev = device(DeviceKind::Flex).unwrap();
    let net = UNetConfig::paper(189).init(&dev).unwrap();
    let err = load_reference_safetensors(net, &vectors.join("unet_c174/weights.safetensors"))
        .expect_err("shape mismatch must fail");
    match err {
        sinmdm_model::Error::Shape {
            key,
            expected,
            found,
        } => {
            assert_eq!(key, "input_blocks.0.0.weight");
            assert_eq!(expected, [256, 189, 3]);
            assert_eq!(found, [256, 174, 3]);
        }
        other => panic!("expected a shape error, got {other}"),
    }
}
