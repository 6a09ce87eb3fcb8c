//! Fast K-step sampling over a respaced schedule ([X], MODEL.md §3 allows it as an explicit
//! option): the schedule keeps K evenly spaced timesteps (the reference's `space_timesteps` /
//! `SpacedDiffusion`), and each step is either the ancestral DDPM step on the respaced
//! coefficients (see [`super::ddpm`]) or the deterministic DDIM step with η = 0 below, as the
//! reference's `ddim_sample` computes it in f32:
//! `ε̂ = (√(1/ᾱ)·x − x̂0)/√(1/ᾱ − 1)`, `x ← x̂0·√ᾱ_prev + √(1 − ᾱ_prev)·ε̂`.

use crate::error::Result;
use crate::schedule::{Schedule, StepCoefficients};

/// The schedule of `k` evenly spaced steps of `base` (steps indexed 0..k, each mapped to its
/// original timestep).
pub fn respaced_schedule(base: &Schedule, k: usize) -> Result<Schedule> {
    base.respaced_evenly(k)
}

/// One DDIM (η = 0) step, in place. At the last step (ᾱ_prev = 1) the result is exactly x̂0.
pub fn ddim_step(coef: &StepCoefficients, x0_hat: &[f32], x: &mut [f32]) {
    let a = coef.sqrt_recip_alphas_cumprod;
    let b = coef.sqrt_recipm1_alphas_cumprod;
    let sqrt_prev = coef.alphas_cumprod_prev.sqrt();
    let sqrt_rest = (1.0 - coef.alphas_cumprod_prev).max(0.0).sqrt();
    for (v, &p) in x.iter_mut().zip(x0_hat) {
        let eps = (a * *v - p) / b;
        *v = p * sqrt_prev + sqrt_rest * eps;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ddim_last_step_is_x0_hat() {
        let r = respaced_schedule(&Schedule::paper(), 25).unwrap();
        let coef = r.coefficients(0);
        assert_eq!(coef.alphas_cumprod_prev, 1.0);
        let x0: Vec<f32> = (0..30).map(|i| (i as f32).sin()).collect();
        let mut x: Vec<f32> = (0..30).map(|i| (i as f32 * 1.7).cos() * 2.0).collect();
        ddim_step(&coef, &x0, &mut x);
        assert_eq!(x, x0);
    }

    #[test]
    fn ddim_is_consistent_with_the_forward_process() {
        // If x_t = √ᾱ x0 + √(1−ᾱ) ε exactly, DDIM moves to √ᾱ_prev x0 + √(1−ᾱ_prev) ε.
        let s = Schedule::paper();
        let r = respaced_schedule(&s, 10).unwrap();
        let i = 5;
        let c = r.coefficients(i);
        let (x0, eps) = (0.7f32, -1.3f32);
        let mut x = [c.sqrt_alphas_cumprod * x0 + c.sqrt_one_minus_alphas_cumprod * eps];
        ddim_step(&c, &[x0], &mut x);
        let prev = r.alphas_cumprod[i - 1] as f32;
        let want = prev.sqrt() * x0 + (1.0 - prev).sqrt() * eps;
        assert!((x[0] - want).abs() < 1e-4, "{} vs {want}", x[0]);
    }
}
