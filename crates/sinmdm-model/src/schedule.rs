//! The diffusion schedule (MODEL.md §3): the cosine β schedule with T = 1000 and every derived
//! array, kept in **f64** exactly as the reference's `GaussianDiffusion` builds them. Each
//! coefficient is cast to f32 only when it multiplies a tensor, per batch item, as the reference's
//! `_extract_into_tensor` does.
//!
//! Indices: a schedule has `len()` steps `i = 0..len`; step `i` is the original diffusion
//! timestep `timestep(i)` (identity for the full schedule). The network is always called with
//! the original timestep. A respaced schedule ([`Schedule::respaced`]) keeps a subset of steps
//! and recomputes `β_i = 1 − ᾱ_{t_i}/ᾱ_{t_{i−1}}` like the reference's `SpacedDiffusion`.

use burn::prelude::*;

use crate::error::{Error, Result};

/// Number of diffusion steps of the paper's model.
pub const DIFFUSION_STEPS: usize = 1000;

/// Largest β of the cosine schedule (the reference's `max_beta`).
const MAX_BETA: f64 = 0.999;

/// A diffusion schedule: the 13 per-step arrays of the reference (all f64, length `len()`) plus the
/// map from step index to original timestep.
#[derive(Clone, Debug, PartialEq)]
pub struct Schedule {
    /// Original timestep of each step (`0..1000` for the full schedule, increasing).
    timesteps: Vec<usize>,
    /// β_i.
    pub betas: Vec<f64>,
    /// ᾱ_i = Π_{k≤i} (1 − β_k).
    pub alphas_cumprod: Vec<f64>,
    /// ᾱ_{i−1}, with ᾱ_{−1} = 1.
    pub alphas_cumprod_prev: Vec<f64>,
    /// ᾱ_{i+1}, with ᾱ_{len} = 0.
    pub alphas_cumprod_next: Vec<f64>,
    /// √ᾱ_i.
    pub sqrt_alphas_cumprod: Vec<f64>,
    /// √(1 − ᾱ_i).
    pub sqrt_one_minus_alphas_cumprod: Vec<f64>,
    /// ln(1 − ᾱ_i).
    pub log_one_minus_alphas_cumprod: Vec<f64>,
    /// √(1/ᾱ_i).
    pub sqrt_recip_alphas_cumprod: Vec<f64>,
    /// √(1/ᾱ_i − 1).
    pub sqrt_recipm1_alphas_cumprod: Vec<f64>,
    /// β̃_i = β_i (1 − ᾱ_{i−1}) / (1 − ᾱ_i); β̃_0 = 0.
    pub posterior_variance: Vec<f64>,
    /// ln β̃_i, with ln β̃_0 replaced by ln β̃_1 (FIXED_SMALL with log clipping).
    pub posterior_log_variance_clipped: Vec<f64>,
    /// c1_i = β_i √ᾱ_{i−1} / (1 − ᾱ_i), the weight of x̂0 in the posterior mean.
    pub posterior_mean_coef1: Vec<f64>,
    /// c2_i = (1 − ᾱ_{i−1}) √(1 − β_i) / (1 − ᾱ_i), the weight of x_t in the posterior mean.
    pub posterior_mean_coef2: Vec<f64>,
}

/// The f32 coefficients of one step, each cast from its f64 array entry (never recomputed in
/// f32), which is what the reference multiplies tensors with.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepCoefficients {
    /// Step index within the schedule.
    pub index: usize,
    /// Original diffusion timestep (what the network sees).
    pub timestep: usize,
    /// √ᾱ_i.
    pub sqrt_alphas_cumprod: f32,
    /// √(1 − ᾱ_i).
    pub sqrt_one_minus_alphas_cumprod: f32,
    /// ᾱ_i.
    pub alphas_cumprod: f32,
    /// ᾱ_{i−1}.
    pub alphas_cumprod_prev: f32,
    /// √(1/ᾱ_i).
    pub sqrt_recip_alphas_cumprod: f32,
    /// √(1/ᾱ_i − 1).
    pub sqrt_recipm1_alphas_cumprod: f32,
    /// Posterior mean weight of x̂0.
    pub posterior_mean_coef1: f32,
    /// Posterior mean weight of x_t.
    pub posterior_mean_coef2: f32,
    /// Posterior variance β̃_i.
    pub posterior_variance: f32,
    /// Clipped posterior log-variance.
    pub posterior_log_variance: f32,
}

/// ᾱ(s) of the cosine schedule, s ∈ [0, 1].
fn cosine_alpha_bar(s: f64) -> f64 {
    let c = ((s + 0.008) / 1.008 * std::f64::consts::PI / 2.0).cos();
    c * c
}

/// The raw cosine betas `β_i = min(1 − ᾱ((i+1)/T)/ᾱ(i/T), 0.999)` (the reference's
/// `betas_for_alpha_bar`), before respacing.
pub fn cosine_betas(steps: usize) -> Vec<f64> {
    (0..steps)
        .map(|i| {
            let t1 = i as f64 / steps as f64;
            let t2 = (i + 1) as f64 / steps as f64;
            (1.0 - cosine_alpha_bar(t2) / cosine_alpha_bar(t1)).min(MAX_BETA)
        })
        .collect()
}

/// Evenly spaced timesteps as the reference's `space_timesteps(T, [k])` (one section): the
/// indices `round(j·(T−1)/(k−1))`, j = 0..k, with Python's round-half-to-even and the stride
/// accumulated by repeated addition. Returns them sorted ascending.
pub fn timesteps_evenly(num_timesteps: usize, k: usize) -> Result<Vec<usize>> {
    if k == 0 || k > num_timesteps {
        return Err(Error::Invalid(format!(
            "cannot take {k} evenly spaced steps out of {num_timesteps}"
        )));
    }
    let stride = if k <= 1 {
        1.0
    } else {
        (num_timesteps - 1) as f64 / (k - 1) as f64
    };
    let mut cur = 0.0f64;
    let mut steps = Vec::with_capacity(k);
    for _ in 0..k {
        steps.push(cur.round_ties_even() as usize);
        cur += stride;
    }
    steps.sort_unstable();
    steps.dedup();
    Ok(steps)
}

/// `k` timesteps out of `T` packed toward t = 0 by the power `ρ ≥ 1`: `j + round((T − k)·(j/(k−1))^ρ)`,
/// j = 0..k, sorted ascending. Always strictly increasing, from 0 to T − 1; ρ = 1 is an even
/// spacing (rounded differently from [`timesteps_evenly`]), ρ = 2 the "quadratic" spacing of the
/// DDIM paper. Low-noise steps are where fine detail forms, so a short chain spends its steps
/// there.
pub fn timesteps_power(num_timesteps: usize, k: usize, rho: f64) -> Result<Vec<usize>> {
    if k == 0 || k > num_timesteps {
        return Err(Error::Invalid(format!(
            "cannot take {k} steps out of {num_timesteps}"
        )));
    }
    if !(rho.is_finite() && rho >= 1.0) {
        return Err(Error::Invalid(format!(
            "the spacing power must be a number ≥ 1, got {rho}"
        )));
    }
    if k == 1 {
        return Ok(vec![num_timesteps - 1]);
    }
    let spare = (num_timesteps - k) as f64;
    Ok((0..k)
        .map(|j| j + (spare * (j as f64 / (k - 1) as f64).powf(rho)).round() as usize)
        .collect())
}

impl Schedule {
    /// The paper's schedule: cosine, T = 1000, built as the reference does (a `SpacedDiffusion`
    /// over all 1000 steps of the raw cosine betas, so β is recomputed as `1 − ᾱ_t/ᾱ_{t−1}`).
    pub fn paper() -> Self {
        Self::cosine(DIFFUSION_STEPS)
    }

    /// The cosine schedule with `steps` steps, respaced over all of them as the reference does.
    pub fn cosine(steps: usize) -> Self {
        let base = Self::from_betas(cosine_betas(steps));
        let all: Vec<usize> = (0..steps).collect();
        // Respacing over all steps only re-derives β from ᾱ (changes ≤ 1.1e-16); it is done so
        // the arrays equal the reference's bit for bit.
        base.respaced(&all)
            .expect("respacing over all steps of a valid schedule cannot fail")
    }

    /// A schedule from explicit betas, with the identity timestep map. All derived arrays follow
    /// the reference's `GaussianDiffusion.__init__` formula by formula.
    pub fn from_betas(betas: Vec<f64>) -> Self {
        let timesteps = (0..betas.len()).collect();
        Self::from_betas_and_timesteps(betas, timesteps)
    }

    fn from_betas_and_timesteps(betas: Vec<f64>, timesteps: Vec<usize>) -> Self {
        let n = betas.len();
        let alphas: Vec<f64> = betas.iter().map(|b| 1.0 - b).collect();
        let mut alphas_cumprod = Vec::with_capacity(n);
        let mut acc = 1.0f64;
        for a in &alphas {
            acc *= a;
            alphas_cumprod.push(acc);
        }
        let mut alphas_cumprod_prev = Vec::with_capacity(n);
        alphas_cumprod_prev.push(1.0);
        alphas_cumprod_prev.extend_from_slice(&alphas_cumprod[..n.saturating_sub(1)]);
        let mut alphas_cumprod_next: Vec<f64> = alphas_cumprod.iter().skip(1).copied().collect();
        alphas_cumprod_next.push(0.0);

        let map = |f: &dyn Fn(usize) -> f64| (0..n).map(f).collect::<Vec<f64>>();
        let ac = &alphas_cumprod;
        let acp = &alphas_cumprod_prev;
        let sqrt_alphas_cumprod = map(&|i| ac[i].sqrt());
        let sqrt_one_minus_alphas_cumprod = map(&|i| (1.0 - ac[i]).sqrt());
        let log_one_minus_alphas_cumprod = map(&|i| (1.0 - ac[i]).ln());
        let sqrt_recip_alphas_cumprod = map(&|i| (1.0 / ac[i]).sqrt());
        let sqrt_recipm1_alphas_cumprod = map(&|i| (1.0 / ac[i] - 1.0).sqrt());
        let posterior_variance = map(&|i| betas[i] * (1.0 - acp[i]) / (1.0 - ac[i]));
        let posterior_log_variance_clipped = map(&|i| {
            // β̃_0 = 0: the reference substitutes β̃_1 before taking the log.
            let v = if i == 0 && n > 1 {
                posterior_variance[1]
            } else {
                posterior_variance[i]
            };
            v.ln()
        });
        let posterior_mean_coef1 = map(&|i| betas[i] * acp[i].sqrt() / (1.0 - ac[i]));
        let posterior_mean_coef2 = map(&|i| (1.0 - acp[i]) * alphas[i].sqrt() / (1.0 - ac[i]));

        Self {
            timesteps,
            betas,
            alphas_cumprod,
            alphas_cumprod_prev,
            alphas_cumprod_next,
            sqrt_alphas_cumprod,
            sqrt_one_minus_alphas_cumprod,
            log_one_minus_alphas_cumprod,
            sqrt_recip_alphas_cumprod,
            sqrt_recipm1_alphas_cumprod,
            posterior_variance,
            posterior_log_variance_clipped,
            posterior_mean_coef1,
            posterior_mean_coef2,
        }
    }

    /// Keeps the steps `keep` (indices into this schedule, any order, duplicates ignored) and
    /// recomputes `β_new = 1 − ᾱ_t/ᾱ_{t_prev}` over them, as the reference's `SpacedDiffusion`.
    /// The new schedule's timestep map points at the original timesteps.
    pub fn respaced(&self, keep: &[usize]) -> Result<Self> {
        let mut keep: Vec<usize> = keep.to_vec();
        keep.sort_unstable();
        keep.dedup();
        if keep.is_empty() {
            return Err(Error::Invalid(
                "a respaced schedule needs at least one step".into(),
            ));
        }
        if let Some(&bad) = keep.iter().find(|&&i| i >= self.len()) {
            return Err(Error::Invalid(format!(
                "respaced step {bad} is outside the schedule's {} steps",
                self.len()
            )));
        }
        let mut last = 1.0f64;
        let mut betas = Vec::with_capacity(keep.len());
        let mut timesteps = Vec::with_capacity(keep.len());
        for &i in &keep {
            let ac = self.alphas_cumprod[i];
            betas.push(1.0 - ac / last);
            last = ac;
            timesteps.push(self.timesteps[i]);
        }
        Ok(Self::from_betas_and_timesteps(betas, timesteps))
    }

    /// The schedule respaced to `k` evenly spaced steps ([`timesteps_evenly`]).
    pub fn respaced_evenly(&self, k: usize) -> Result<Self> {
        self.respaced(&timesteps_evenly(self.len(), k)?)
    }

    /// The schedule respaced to `k` steps packed toward t = 0 ([`timesteps_power`]).
    pub fn respaced_power(&self, k: usize, rho: f64) -> Result<Self> {
        self.respaced(&timesteps_power(self.len(), k, rho)?)
    }

    /// Number of steps.
    pub fn len(&self) -> usize {
        self.betas.len()
    }

    /// `true` for a schedule without steps (never produced by the constructors).
    pub fn is_empty(&self) -> bool {
        self.betas.is_empty()
    }

    /// The original diffusion timestep of step `i` (what the network is called with).
    pub fn timestep(&self, i: usize) -> usize {
        self.timesteps[i]
    }

    /// All original timesteps, ascending.
    pub fn timesteps(&self) -> &[usize] {
        &self.timesteps
    }

    /// The f32 coefficients of step `i`. Panics if `i >= len()` (an internal invariant).
    pub fn coefficients(&self, i: usize) -> StepCoefficients {
        StepCoefficients {
            index: i,
            timestep: self.timesteps[i],
            sqrt_alphas_cumprod: self.sqrt_alphas_cumprod[i] as f32,
            sqrt_one_minus_alphas_cumprod: self.sqrt_one_minus_alphas_cumprod[i] as f32,
            alphas_cumprod: self.alphas_cumprod[i] as f32,
            alphas_cumprod_prev: self.alphas_cumprod_prev[i] as f32,
            sqrt_recip_alphas_cumprod: self.sqrt_recip_alphas_cumprod[i] as f32,
            sqrt_recipm1_alphas_cumprod: self.sqrt_recipm1_alphas_cumprod[i] as f32,
            posterior_mean_coef1: self.posterior_mean_coef1[i] as f32,
            posterior_mean_coef2: self.posterior_mean_coef2[i] as f32,
            posterior_variance: self.posterior_variance[i] as f32,
            posterior_log_variance: self.posterior_log_variance_clipped[i] as f32,
        }
    }

    fn check_steps(&self, steps: &[usize], batch: usize) -> Result<()> {
        if steps.len() != batch {
            return Err(Error::Invalid(format!(
                "{} step indices for a batch of {batch}",
                steps.len()
            )));
        }
        if let Some(&bad) = steps.iter().find(|&&i| i >= self.len()) {
            return Err(Error::Invalid(format!(
                "step {bad} is outside the schedule's {} steps",
                self.len()
            )));
        }
        Ok(())
    }

    /// Per-item coefficients `arr[steps[b]]` cast to f32, as a `[B, 1, 1]` tensor.
    fn gather(arr: &[f64], steps: &[usize], device: &Device) -> Tensor<3> {
        let vals: Vec<f32> = steps.iter().map(|&i| arr[i] as f32).collect();
        Tensor::<1>::from_data(TensorData::new(vals, [steps.len()]), device).reshape([
            steps.len(),
            1,
            1,
        ])
    }

    /// The forward process `x_t = √ᾱ_t·x0 + √(1−ᾱ_t)·ε` for a batch `[B, C, F]` with one step
    /// index per item (`steps.len() == B`).
    pub fn q_sample(&self, x0: Tensor<3>, steps: &[usize], noise: Tensor<3>) -> Result<Tensor<3>> {
        let [b, _, _] = x0.dims();
        self.check_steps(steps, b)?;
        if x0.dims() != noise.dims() {
            return Err(Error::Invalid(format!(
                "q_sample: x0 {:?} and noise {:?} differ in shape",
                x0.dims(),
                noise.dims()
            )));
        }
        let device = x0.device();
        let a = Self::gather(&self.sqrt_alphas_cumprod, steps, &device);
        let s = Self::gather(&self.sqrt_one_minus_alphas_cumprod, steps, &device);
        Ok(a * x0 + s * noise)
    }

    /// [`Self::q_sample`] on host buffers `x0` and `noise` of `steps.len()` items each (any
    /// item layout, the same in both), in parallel over items. The arithmetic is the tensor
    /// version's on Flex (f32 coefficients, two products and a sum, no fused multiply-add), so
    /// the result is the same to the bit there; the trainer uses it because Flex runs those three
    /// element-wise ops of a training batch on one thread.
    pub fn q_sample_host(&self, x0: &[f32], steps: &[usize], noise: &[f32]) -> Result<Vec<f32>> {
        use rayon::prelude::*;
        let b = steps.len();
        if b == 0 || x0.is_empty() || x0.len() != noise.len() || !x0.len().is_multiple_of(b) {
            return Err(Error::Invalid(format!(
                "q_sample_host: {} and {} values for {b} items",
                x0.len(),
                noise.len()
            )));
        }
        self.check_steps(steps, b)?;
        let item = x0.len() / b;
        let mut out = vec![0.0f32; x0.len()];
        out.par_chunks_mut(item)
            .zip(x0.par_chunks(item).zip(noise.par_chunks(item)))
            .zip(steps.par_iter())
            .for_each(|((dst, (x, e)), &i)| {
                let (a, s) = (
                    self.sqrt_alphas_cumprod[i] as f32,
                    self.sqrt_one_minus_alphas_cumprod[i] as f32,
                );
                for ((d, &x), &e) in dst.iter_mut().zip(x).zip(e) {
                    *d = a * x + s * e;
                }
            });
        Ok(out)
    }

    /// The posterior mean `c1·x̂0 + c2·x_t` of q(x_{t−1} | x_t, x̂0), per item.
    pub fn posterior_mean(
        &self,
        x0_hat: Tensor<3>,
        x_t: Tensor<3>,
        steps: &[usize],
    ) -> Result<Tensor<3>> {
        let [b, _, _] = x_t.dims();
        self.check_steps(steps, b)?;
        let device = x_t.device();
        let c1 = Self::gather(&self.posterior_mean_coef1, steps, &device);
        let c2 = Self::gather(&self.posterior_mean_coef2, steps, &device);
        Ok(c1 * x0_hat + c2 * x_t)
    }

    /// The posterior variance β̃ of each item's step, f32.
    pub fn posterior_variance_f32(&self, steps: &[usize]) -> Vec<f32> {
        steps
            .iter()
            .map(|&i| self.posterior_variance[i] as f32)
            .collect()
    }

    /// The clipped posterior log-variance of each item's step, f32.
    pub fn posterior_log_variance_f32(&self, steps: &[usize]) -> Vec<f32> {
        steps
            .iter()
            .map(|&i| self.posterior_log_variance_clipped[i] as f32)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs().max(1e-300)
    }

    /// MODEL.md §3 table (6–7 significant digits; the 1e-12 check is against the vectors).
    #[test]
    fn values_match_the_spec_table() {
        let s = Schedule::paper();
        assert_eq!(s.len(), 1000);
        assert!(rel(s.betas[0], 4.128422e-5) < 1e-6);
        assert!(rel(s.betas[1], 4.614175e-5) < 1e-6);
        assert!(rel(s.betas[499], 3.145886e-3) < 1e-6);
        assert!((s.betas[999] - 0.999).abs() < 1e-12);
        assert!(rel(s.alphas_cumprod[499], 0.49384359) < 1e-7);
        assert!(rel(s.alphas_cumprod[999], 2.428767e-9) < 1e-6);
        assert_eq!(s.posterior_variance[0], 0.0);
        assert!((s.posterior_log_variance_clipped[0] - (-10.734083)).abs() < 1e-6);
        assert_eq!(
            s.posterior_log_variance_clipped[0],
            s.posterior_log_variance_clipped[1]
        );
        assert!((s.posterior_mean_coef1[0] - 1.0).abs() < 1e-15);
        assert_eq!(s.posterior_mean_coef2[0], 0.0);
        assert!(rel(s.posterior_mean_coef1[1], 0.527781) < 1e-5);
        assert!(rel(s.posterior_mean_coef2[999], 3.162270e-2) < 1e-5);
        // Only β_999 is clipped.
        let clipped = cosine_betas(1000)
            .iter()
            .filter(|&&b| b == MAX_BETA)
            .count();
        assert_eq!(clipped, 1);
    }

    /// The host version is the tensor version to the bit (the trainer's batches rely on it),
    /// and refuses mismatched buffers and steps outside the schedule.
    #[test]
    fn q_sample_host_is_q_sample_to_the_bit() {
        let s = Schedule::paper();
        let dev = Device::flex();
        let (b, c, f) = (3, 5, 7);
        let x0: Vec<f32> = (0..b * c * f)
            .map(|i| (i as f32 * 0.37).sin() * 2.0)
            .collect();
        let noise: Vec<f32> = (0..b * c * f).map(|i| (i as f32 * 0.91).cos()).collect();
        let steps = [0, 499, 999];
        let t = |v: &[f32]| Tensor::<3>::from_data(TensorData::new(v.to_vec(), [b, c, f]), &dev);
        let want: Vec<f32> = s
            .q_sample(t(&x0), &steps, t(&noise))
            .unwrap()
            .into_data()
            .try_into_vec()
            .unwrap();
        let got = s.q_sample_host(&x0, &steps, &noise).unwrap();
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&got), bits(&want));
        // Item 0 (t = 0) is nearly x0, item 2 (t = 999) nearly the noise.
        assert!((got[0] - x0[0]).abs() < 0.02 && (got[2 * c * f] - noise[2 * c * f]).abs() < 1e-3);
        assert!(s.q_sample_host(&x0, &steps, &noise[1..]).is_err());
        assert!(s.q_sample_host(&x0, &[0, 1], &noise).is_err());
        assert!(s.q_sample_host(&x0, &[0, 1, 1000], &noise).is_err());
    }

    #[test]
    fn respacing_all_steps_reproduces_the_schedule() {
        let s = Schedule::paper();
        let all: Vec<usize> = (0..1000).collect();
        let r = s.respaced(&all).unwrap();
        assert_eq!(r.timesteps(), s.timesteps());
        let pairs: [(&[f64], &[f64]); 4] = [
            (&r.betas, &s.betas),
            (&r.alphas_cumprod, &s.alphas_cumprod),
            (&r.posterior_mean_coef1, &s.posterior_mean_coef1),
            (&r.posterior_mean_coef2, &s.posterior_mean_coef2),
        ];
        let mut worst = 0f64;
        for (a, b) in pairs {
            for (x, y) in a.iter().zip(b) {
                worst = worst.max((x - y).abs() / y.abs().max(1e-30));
            }
        }
        println!("respaced(all) vs full max rel diff {worst:e}");
        assert!(worst < 1e-12);
        let mut worst_log = 0f64;
        for (x, y) in r
            .posterior_log_variance_clipped
            .iter()
            .zip(&s.posterior_log_variance_clipped)
        {
            worst_log = worst_log.max((x - y).abs());
        }
        assert!(worst_log < 1e-12);
    }

    #[test]
    fn respaced_over_raw_betas_differs_only_by_rounding() {
        // The reference's arrays come from SpacedDiffusion over all steps of the raw betas; the
        // vectors README bounds the change: β ≤ 1.1e-16, log-variance ≤ 2.7e-13, c1 ≤ 6.5e-15.
        let raw = Schedule::from_betas(cosine_betas(1000));
        let s = Schedule::paper();
        let max_diff = |a: &[f64], b: &[f64]| {
            a.iter()
                .zip(b)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max)
        };
        let db = max_diff(&raw.betas, &s.betas);
        let dl = max_diff(
            &raw.posterior_log_variance_clipped,
            &s.posterior_log_variance_clipped,
        );
        let dc = max_diff(&raw.posterior_mean_coef1, &s.posterior_mean_coef1);
        println!("raw vs respaced: betas {db:e}, log-variance {dl:e}, coef1 {dc:e}");
        assert!(db <= 2e-16 && dl <= 5e-13 && dc <= 1e-14);
        assert_eq!(raw.alphas_cumprod, s.alphas_cumprod);
    }

    #[test]
    fn respaced_schedule_keeps_alpha_bar_and_maps_timesteps() {
        let s = Schedule::paper();
        let keep = timesteps_evenly(1000, 50).unwrap();
        assert_eq!(keep.len(), 50);
        assert_eq!(keep[0], 0);
        assert_eq!(*keep.last().unwrap(), 999);
        let r = s.respaced(&keep).unwrap();
        assert_eq!(r.len(), 50);
        for (i, &t) in keep.iter().enumerate() {
            assert_eq!(r.timestep(i), t);
            // ᾱ_new = Π(1 − β_new) with β_new = 1 − ᾱ_t/ᾱ_prev: the cancellation in 1 − β_new
            // at β ≈ 0.999 costs ~4e-12 relative at t = 999 (the reference does the same).
            assert!(rel(r.alphas_cumprod[i], s.alphas_cumprod[t]) < 1e-10);
        }
        // The last respaced step still ends at c1 = 1, c2 = 0.
        assert!((r.posterior_mean_coef1[0] - 1.0).abs() < 1e-12);
        assert_eq!(r.posterior_mean_coef2[0], 0.0);
    }

    #[test]
    fn evenly_spaced_matches_the_reference_rule() {
        // space_timesteps(1000, [4]): stride 333 → 0, 333, 666, 999.
        assert_eq!(timesteps_evenly(1000, 4).unwrap(), vec![0, 333, 666, 999]);
        // stride 999/9 = 111 exactly.
        assert_eq!(timesteps_evenly(1000, 10).unwrap()[1], 111);
        // k = 1 takes step 0 only.
        assert_eq!(timesteps_evenly(1000, 1).unwrap(), vec![0]);
        assert_eq!(timesteps_evenly(1000, 1000).unwrap().len(), 1000);
        assert!(timesteps_evenly(1000, 1001).is_err());
        assert!(timesteps_evenly(1000, 0).is_err());
    }

    #[test]
    fn power_spacing_packs_steps_toward_zero() {
        // ρ = 2, k = 4: j + round(996·(j/3)²) → 0, 112, 445, 999.
        assert_eq!(
            timesteps_power(1000, 4, 2.0).unwrap(),
            vec![0, 112, 445, 999]
        );
        for (k, rho) in [(50, 2.0), (100, 3.0), (1000, 2.0), (7, 1.0)] {
            let t = timesteps_power(1000, k, rho).unwrap();
            assert_eq!(t.len(), k);
            assert_eq!((t[0], t[k - 1]), (0, 999));
            assert!(t.windows(2).all(|w| w[0] < w[1]), "{k} {rho}");
        }
        // Almost half of a 50-step quadratic chain lies below t = 250 (a quarter of the range).
        let t = timesteps_power(1000, 50, 2.0).unwrap();
        assert_eq!(t.iter().filter(|&&x| x < 250).count(), 24);
        assert_eq!(timesteps_power(1000, 1, 2.0).unwrap(), vec![999]);
        assert!(timesteps_power(1000, 0, 2.0).is_err());
        assert!(timesteps_power(10, 11, 2.0).is_err());
        assert!(timesteps_power(1000, 10, 0.5).is_err());
        assert!(timesteps_power(1000, 10, f64::NAN).is_err());
        let r = Schedule::paper().respaced_power(50, 2.0).unwrap();
        assert_eq!(r.len(), 50);
        assert_eq!(r.timesteps(), &t[..]);
    }
}
