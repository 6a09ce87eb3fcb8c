//! The ancestral DDPM step (MODEL.md §3, [R] `p_sample` with START_X, FIXED_SMALL,
//! `clip_denoised = False`): `x ← c1·x̂0 + c2·x + [i > 0]·exp(½·logσ²)·z`, in host f32 with the
//! schedule's f32-cast coefficients and the reference's order of operations. Used over all 1000
//! steps (the default sampler) and over a respaced schedule (`RespacedDdpm`).

use crate::schedule::StepCoefficients;

/// The posterior mean `c1·x̂0 + c2·x_t`, element-wise, written into `out`.
pub fn posterior_mean(coef: &StepCoefficients, x0_hat: &[f32], x_t: &[f32], out: &mut [f32]) {
    let (c1, c2) = (coef.posterior_mean_coef1, coef.posterior_mean_coef2);
    for ((o, &p), &x) in out.iter_mut().zip(x0_hat).zip(x_t) {
        *o = c1 * p + c2 * x;
    }
}

/// The standard deviation `exp(½·logσ²)` the step adds noise with, 0 at step index 0.
pub fn noise_scale(coef: &StepCoefficients) -> f32 {
    if coef.index == 0 {
        0.0
    } else {
        (0.5 * coef.posterior_log_variance).exp()
    }
}

/// One ancestral step, in place: `x ← mean(x̂0, x) + σ·z`. `z` is ignored (and may be empty) at
/// step index 0, where the result is exactly the mean.
pub fn step(coef: &StepCoefficients, x0_hat: &[f32], x: &mut [f32], z: &[f32]) {
    let (c1, c2) = (coef.posterior_mean_coef1, coef.posterior_mean_coef2);
    if coef.index == 0 {
        for (v, &p) in x.iter_mut().zip(x0_hat) {
            *v = c1 * p + c2 * *v;
        }
        return;
    }
    let sigma = noise_scale(coef);
    for ((v, &p), &z) in x.iter_mut().zip(x0_hat).zip(z) {
        let mean = c1 * p + c2 * *v;
        *v = mean + sigma * z;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schedule::Schedule;

    #[test]
    fn step_zero_returns_x0_hat_exactly() {
        let s = Schedule::paper();
        let coef = s.coefficients(0);
        assert_eq!(coef.posterior_mean_coef1, 1.0);
        assert_eq!(coef.posterior_mean_coef2, 0.0);
        let x0: Vec<f32> = (0..50).map(|i| (i as f32 * 0.31).sin() * 3.0).collect();
        let mut x: Vec<f32> = (0..50).map(|i| (i as f32 * 0.77).cos() * 5.0).collect();
        step(&coef, &x0, &mut x, &[]);
        assert_eq!(x, x0);
    }

    #[test]
    fn step_adds_scaled_noise_elsewhere() {
        let s = Schedule::paper();
        let coef = s.coefficients(500);
        let x0 = vec![1.0f32; 4];
        let x_t = vec![-1.0f32; 4];
        let z = vec![0.0f32, 1.0, -1.0, 2.0];
        let mut mean = vec![0f32; 4];
        posterior_mean(&coef, &x0, &x_t, &mut mean);
        let mut x = x_t.clone();
        step(&coef, &x0, &mut x, &z);
        let sigma = (s.posterior_variance[500] as f32).sqrt();
        assert!((noise_scale(&coef) - sigma).abs() < 1e-6 * sigma);
        for k in 0..4 {
            assert!((x[k] - (mean[k] + sigma * z[k])).abs() < 1e-6);
        }
        assert!((mean[0] - (coef.posterior_mean_coef1 - coef.posterior_mean_coef2)).abs() < 1e-7);
    }
}
