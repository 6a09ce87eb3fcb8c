//! Parity of the diffusion arithmetic and the augmentation resize with the reference vectors
//! (`<vectors>/diffusion/`, `<vectors>/resize/`, see the vectors README): the f64 schedule, the
//! forward process, one posterior step (with and without the inpainting blend), the training loss
//! and the bicubic temporal resize. Vectors come from `$SINMDM_VECTORS`, else
//! `$SINMDM_SHARED/vectors`, else `<workspace>/../shared/vectors`; absent, every test is skipped.

use std::collections::HashMap;
use std::path::PathBuf;

use burn::prelude::*;
use safetensors::SafeTensors;
use safetensors::tensor::Dtype;
use sinmdm_model::features::FeatureBatch;
use sinmdm_model::resize::resize_bicubic;
use sinmdm_model::sampler::KeepMask;
use sinmdm_model::sampler::ddpm;
use sinmdm_model::schedule::{Schedule, cosine_betas};
use sinmdm_model::train::loss_per_item;

/// The workspace root: the nearest ancestor whose Cargo.toml has `[workspace]`.
fn workspace_root() -> Option<PathBuf> {
    let mut dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    loop {
        if std::fs::read_to_string(dir.join("Cargo.toml")).is_ok_and(|t| t.contains("[workspace]"))
        {
            return Some(dir);
        }
        if !dir.pop() {
            return None;
        }
    }
}

fn vectors_dir() -> Option<PathBuf> {
    if let Ok(v) = std::env::var("SINMDM_VECTORS") {
        return Some(PathBuf::from(v)).filter(|p| p.is_dir());
    }
    let shared = match std::env::var("SINMDM_SHARED") {
        Ok(s) => PathBuf::from(s),
        Err(_) => workspace_root()?.join("..").join("shared"),
    };
    Some(shared.join("vectors")).filter(|p| p.is_dir())
}

/// Every tensor of a vector file, widened to f64, with its shape.
struct Vectors(HashMap<String, (Vec<usize>, Vec<f64>)>);

impl Vectors {
    /// Loads `<vectors>/<rel>`, or `None` (after printing the skip notice) if absent.
    fn load(rel: &str) -> Option<Self> {
        let Some(dir) = vectors_dir() else {
            println!("skipping: ../shared not found");
            return None;
        };
        let path = dir.join(rel);
        let Ok(bytes) = std::fs::read(&path) else {
            println!("skipping: {} not found", path.display());
            return None;
        };
        let st = SafeTensors::deserialize(&bytes).expect("vector file parses");
        let mut map = HashMap::new();
        for (name, view) in st.iter() {
            let data = view.data();
            let vals: Vec<f64> = match view.dtype() {
                Dtype::F32 => data
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes(c.try_into().unwrap()) as f64)
                    .collect(),
                Dtype::F64 => data
                    .chunks_exact(8)
                    .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
                    .collect(),
                Dtype::I64 => data
                    .chunks_exact(8)
                    .map(|c| i64::from_le_bytes(c.try_into().unwrap()) as f64)
                    .collect(),
                other => panic!("unexpected dtype {other:?} for {name}"),
            };
            map.insert(name.to_string(), (view.shape().to_vec(), vals));
        }
        Some(Self(map))
    }

    fn f64(&self, key: &str) -> &[f64] {
        &self
            .0
            .get(key)
            .unwrap_or_else(|| panic!("missing key {key}"))
            .1
    }

    fn shape(&self, key: &str) -> &[usize] {
        &self.0[key].0
    }

    fn f32(&self, key: &str) -> Vec<f32> {
        self.f64(key).iter().map(|&v| v as f32).collect()
    }

    fn steps(&self, key: &str) -> Vec<usize> {
        self.f64(key).iter().map(|&v| v as usize).collect()
    }

    /// A `[B, C, 1, F]` motion tensor as a `[B, C, F]` batch.
    fn batch(&self, key: &str) -> FeatureBatch {
        let s = self.shape(key);
        assert_eq!(s.len(), 4, "{key}");
        assert_eq!(s[2], 1, "{key}");
        FeatureBatch::new(s[0], s[1], s[3], self.f32(key)).unwrap()
    }
}

fn max_abs(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (*x as f64 - *y as f64).abs())
        .fold(0.0, f64::max)
}

fn tensor_vec(t: Tensor<3>) -> Vec<f32> {
    FeatureBatch::from_tensor(t).unwrap().into_data()
}

#[test]
fn parity_schedule() {
    let Some(v) = Vectors::load("diffusion/schedule_f64.safetensors") else {
        return;
    };
    let s = Schedule::paper();
    let arrays: [(&str, &[f64]); 13] = [
        ("betas", &s.betas),
        ("alphas_cumprod", &s.alphas_cumprod),
        ("alphas_cumprod_prev", &s.alphas_cumprod_prev),
        ("alphas_cumprod_next", &s.alphas_cumprod_next),
        ("sqrt_alphas_cumprod", &s.sqrt_alphas_cumprod),
        (
            "sqrt_one_minus_alphas_cumprod",
            &s.sqrt_one_minus_alphas_cumprod,
        ),
        (
            "log_one_minus_alphas_cumprod",
            &s.log_one_minus_alphas_cumprod,
        ),
        ("sqrt_recip_alphas_cumprod", &s.sqrt_recip_alphas_cumprod),
        (
            "sqrt_recipm1_alphas_cumprod",
            &s.sqrt_recipm1_alphas_cumprod,
        ),
        ("posterior_variance", &s.posterior_variance),
        (
            "posterior_log_variance_clipped",
            &s.posterior_log_variance_clipped,
        ),
        ("posterior_mean_coef1", &s.posterior_mean_coef1),
        ("posterior_mean_coef2", &s.posterior_mean_coef2),
    ];
    let raw = cosine_betas(1000);
    let all = arrays
        .iter()
        .copied()
        .chain(std::iter::once(("raw_cosine_betas", raw.as_slice())));
    for (name, ours) in all {
        let want = v.f64(name);
        assert_eq!(ours.len(), want.len(), "{name}");
        let is_log = name.starts_with("log") || name.contains("log_variance");
        let (mut worst_rel, mut worst_abs) = (0f64, 0f64);
        for (i, (&a, &b)) in ours.iter().zip(want).enumerate() {
            let abs = (a - b).abs();
            let rel = if b == 0.0 { abs } else { abs / b.abs() };
            worst_abs = worst_abs.max(abs);
            worst_rel = worst_rel.max(rel);
            if is_log {
                assert!(abs <= 1e-12, "{name}[{i}]: {a} vs {b}");
            } else {
                assert!(rel <= 1e-12, "{name}[{i}]: {a} vs {b} (rel {rel:e})");
            }
        }
        println!("{name:32} max abs {worst_abs:.3e}  max rel {worst_rel:.3e}");
    }
}

#[test]
fn parity_q_sample() {
    let Some(v) = Vectors::load("diffusion/q_sample.safetensors") else {
        return;
    };
    let dev = Device::flex();
    let s = Schedule::paper();
    let steps = v.steps("t");
    let x0 = v.batch("x0").to_tensor(&dev);
    let noise = v.batch("noise").to_tensor(&dev);
    let x_t = tensor_vec(s.q_sample(x0, &steps, noise).unwrap());
    let err = max_abs(&x_t, &v.f32("x_t"));
    println!("q_sample max abs err {err:.3e} (t = {steps:?})");
    assert!(err <= 1e-6);
}

#[test]
fn parity_posterior_step() {
    let Some(v) = Vectors::load("diffusion/p_mean_variance.safetensors") else {
        return;
    };
    let dev = Device::flex();
    let s = Schedule::paper();
    let steps = v.steps("t");
    let x_t = v.batch("x_t");
    let out = v.batch("model_output_x0");
    let z = v.batch("noise_z");
    let (b, c, f) = (x_t.len(), x_t.channels(), x_t.frames());
    let per_item = c * f;

    // pred_xstart is the model output itself (START_X, no clipping).
    let err_pred = max_abs(out.data(), &v.f32("pred_xstart"));

    // Posterior mean, on tensors (Schedule) and on the host (the sampler's path).
    let mean_t = tensor_vec(
        s.posterior_mean(out.to_tensor(&dev), x_t.to_tensor(&dev), &steps)
            .unwrap(),
    );
    let want_mean = v.f32("mean");
    let err_mean_t = max_abs(&mean_t, &want_mean);
    let mut mean_h = vec![0f32; b * per_item];
    let mut sample = x_t.data().to_vec();
    let mut variance = Vec::new();
    let mut log_variance = Vec::new();
    for (i, &t) in steps.iter().enumerate() {
        let coef = s.coefficients(t);
        let r = i * per_item..(i + 1) * per_item;
        ddpm::posterior_mean(
            &coef,
            out.item_data(i),
            x_t.item_data(i),
            &mut mean_h[r.clone()],
        );
        ddpm::step(&coef, out.item_data(i), &mut sample[r], z.item_data(i));
        variance.extend(std::iter::repeat_n(coef.posterior_variance, per_item));
        log_variance.extend(std::iter::repeat_n(coef.posterior_log_variance, per_item));
    }
    assert_eq!(s.posterior_variance_f32(&steps)[0], variance[0]);
    let err_mean_h = max_abs(&mean_h, &want_mean);
    let err_var = max_abs(&variance, &v.f32("variance"));
    let err_logvar = max_abs(&log_variance, &v.f32("log_variance"));
    let err_sample = max_abs(&sample, &v.f32("sample"));

    // The inpainting blend, then the mean of the blended x̂0.
    let mask = v.batch("inpaint_mask");
    let reference = v.batch("inpaint_ref");
    let mut blended = out.data().to_vec();
    let mut inpaint_mean = vec![0f32; b * per_item];
    for (i, &t) in steps.iter().enumerate() {
        let keep = KeepMask::new(mask.item(i), reference.item(i)).unwrap();
        let r = i * per_item..(i + 1) * per_item;
        keep.apply(&mut blended[r.clone()]);
        let coef = s.coefficients(t);
        ddpm::posterior_mean(
            &coef,
            &blended[r.clone()],
            x_t.item_data(i),
            &mut inpaint_mean[r],
        );
    }
    let err_blend = max_abs(&blended, &v.f32("inpaint_pred_xstart"));
    let err_imean = max_abs(&inpaint_mean, &v.f32("inpaint_mean"));

    println!(
        "posterior step max abs errs: pred_xstart {err_pred:.3e}, mean (tensor) {err_mean_t:.3e}, \
         mean (host) {err_mean_h:.3e}, variance {err_var:.3e}, log_variance {err_logvar:.3e}, \
         sample {err_sample:.3e}, inpaint blend {err_blend:.3e}, inpaint mean {err_imean:.3e}"
    );
    for (name, e) in [
        ("pred_xstart", err_pred),
        ("mean (tensor)", err_mean_t),
        ("mean (host)", err_mean_h),
        ("variance", err_var),
        ("log_variance", err_logvar),
        ("sample", err_sample),
        ("inpaint blend", err_blend),
        ("inpaint mean", err_imean),
    ] {
        assert!(e <= 1e-6, "{name}: {e:e}");
    }
    // The t = 0 item is the edge case: coef1 = 1, coef2 = 0, no noise.
    let t0 = steps
        .iter()
        .position(|&t| t == 0)
        .expect("vectors include t = 0");
    let r = t0 * per_item..(t0 + 1) * per_item;
    assert_eq!(&sample[r], out.item_data(t0));
}

#[test]
fn parity_training_loss() {
    let (Some(q), Some(p), Some(l)) = (
        Vectors::load("diffusion/q_sample.safetensors"),
        Vectors::load("diffusion/p_mean_variance.safetensors"),
        Vectors::load("diffusion/training_loss.safetensors"),
    ) else {
        return;
    };
    let dev = Device::flex();
    let x0 = q.batch("x0").to_tensor(&dev);
    let pred = p.batch("model_output_x0").to_tensor(&dev);
    let loss = loss_per_item(x0, pred)
        .into_data()
        .try_into_vec_as::<f32>()
        .unwrap();
    let want = l.f32("loss");
    let err = max_abs(&loss, &want);
    println!("training loss {loss:?} vs {want:?}: max abs err {err:.3e}");
    assert!(err <= 1e-6);
}

#[test]
fn parity_resize() {
    let Some(v) = Vectors::load("resize/resize.safetensors") else {
        return;
    };
    let x = v.batch("x").item(0);
    for key in ["y_76", "y_124"] {
        let want = v.batch(key).item(0);
        let got = resize_bicubic(&x, want.frames()).unwrap();
        assert_eq!(got.channels(), want.channels());
        let err = max_abs(got.data(), want.data());
        println!(
            "resize {} -> {}: max abs err {err:.3e}",
            x.frames(),
            want.frames()
        );
        assert!(err <= 5e-6, "{key}: {err:e}");
    }
    // w = F is the identity.
    assert_eq!(resize_bicubic(&x, x.frames()).unwrap(), x);
}
