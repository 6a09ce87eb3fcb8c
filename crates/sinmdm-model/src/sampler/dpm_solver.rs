//! SDE-DPM-Solver++(2M) (Lu et al. 2022, "DPM-Solver++", §4 and its SDE variant): a stochastic
//! second-order multistep sampler for an x0-predicting network, over a respaced schedule.
//!
//! Why: the ancestral DDPM step is the first-order solver of the reverse SDE — it treats x̂0 as
//! constant over the step. With 100 respaced steps instead of 1000 that costs fidelity
//! (`bench/results/sampling_curve.md`). This sampler reuses the previous step's x̂0 to model how
//! x̂0 moves along the step, at the same cost of one network call per step.
//!
//! In the VP variables of the schedule (α = √ᾱ, σ = √(1 − ᾱ), λ = ln(α/σ), one step from
//! index `i` at λ_s to its predecessor at λ_t, h = λ_t − λ_s > 0), the reverse SDE integrates to
//!
//! `x_t = (σ_t/σ_s)·e^{−h}·x_s + α_t·∫ 2·e^{−2(λ_t−λ)}·x̂0(λ) dλ + σ_t·√(1 − e^{−2h})·z`.
//!
//! * x̂0 constant over the step: the integral is `(1 − e^{−2h})·x̂0`, and the whole step is exactly
//!   the DDPM posterior `q(x_t | x_s, x̂0)` (mean weights and FIXED_SMALL variance; tested).
//! * x̂0 linear in λ through the previous prediction (`D′ = (x̂0 − x̂0_prev)/h_prev`): the integral
//!   gains `(h − (1 − e^{−2h})/2)·D′` — exact for a linear trajectory (tested). This is the
//!   "2M" correction; the first step, which has no predecessor, is the first-order one.
//!
//! The final step (ᾱ_prev = 1) returns x̂0 itself, as every sampler here does.
//!
//! Its K timesteps are packed toward t = 0 ([`SPACING_POWER`]): fine detail forms at low noise,
//! and the nearest-frame distance of a short chain is what suffers first.

use crate::schedule::Schedule;

/// The power ρ of the sampler's timestep spacing ([`crate::schedule::timesteps_power`]): 2, the
/// DDIM paper's "quadratic" spacing. Measured on the bench's walk and horse models at 50 steps
/// (`bench/results/sampling_curve.md`): ρ = 1.5, 2 and 3 all beat even spacing on the horse and
/// are level with it on the walk, within the seed noise of one another.
pub const SPACING_POWER: f64 = 2.0;

/// The previous step's prediction, kept between steps.
#[derive(Clone, Debug, Default)]
pub struct History {
    prev: Option<(Vec<f32>, f64)>,
}

/// The step's weights (f64, computed from the schedule's ᾱ).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Weights {
    /// Weight of x_s: (σ_t/σ_s)·e^{−h}.
    pub x: f64,
    /// Weight of x̂0: α_t·(1 − e^{−2h}).
    pub x0: f64,
    /// Standard deviation of the added noise: σ_t·√(1 − e^{−2h}).
    pub noise: f64,
    /// Weight of the slope D′ (per unit λ): α_t·(h − (1 − e^{−2h})/2).
    pub slope: f64,
    /// Step length in λ.
    pub h: f64,
}

/// The weights of the step from index `i` to `i − 1` (or to the clean end at `i = 0`), or `None`
/// for the final step, which returns x̂0.
pub fn weights(schedule: &Schedule, i: usize) -> Option<Weights> {
    let a_s = schedule.alphas_cumprod[i];
    let a_t = schedule.alphas_cumprod_prev[i];
    if a_t >= 1.0 {
        return None;
    }
    // e^{−2h} = SNR_s / SNR_t, with SNR = ᾱ/(1 − ᾱ).
    let snr_s = a_s / (1.0 - a_s);
    let snr_t = a_t / (1.0 - a_t);
    let e2 = snr_s / snr_t;
    let one_minus_e2 = (snr_t - snr_s) / snr_t;
    let h = -0.5 * e2.ln();
    Some(Weights {
        x: ((1.0 - a_t) / (1.0 - a_s)).sqrt() * e2.sqrt(),
        x0: a_t.sqrt() * one_minus_e2,
        noise: (1.0 - a_t).sqrt() * one_minus_e2.sqrt(),
        slope: a_t.sqrt() * (h - 0.5 * one_minus_e2),
        h,
    })
}

/// One step from index `i`, in place: `x ← w.x·x + w.x0·x̂0 + w.slope·D′ + w.noise·z`, where D′
/// comes from `history` (zero on the first step). `z` is ignored (and may be empty) at the final
/// step, which sets `x = x̂0`. `history` is updated for the next step.
pub fn step(
    schedule: &Schedule,
    i: usize,
    x0_hat: &[f32],
    x: &mut [f32],
    z: &[f32],
    history: &mut History,
) {
    let Some(w) = weights(schedule, i) else {
        x.copy_from_slice(x0_hat);
        history.prev = None;
        return;
    };
    let (cx, c0, cn) = (w.x as f32, w.x0 as f32, w.noise as f32);
    match &history.prev {
        Some((prev, h_prev)) => {
            let cd = (w.slope / h_prev) as f32;
            for (((v, &p), &q), &z) in x.iter_mut().zip(x0_hat).zip(prev).zip(z) {
                *v = cx * *v + c0 * p + cd * (p - q) + cn * z;
            }
        }
        None => {
            for ((v, &p), &z) in x.iter_mut().zip(x0_hat).zip(z) {
                *v = cx * *v + c0 * p + cn * z;
            }
        }
    }
    match &mut history.prev {
        Some((prev, h_prev)) if prev.len() == x0_hat.len() => {
            prev.copy_from_slice(x0_hat);
            *h_prev = w.h;
        }
        slot => *slot = Some((x0_hat.to_vec(), w.h)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_order_step_is_the_ddpm_posterior() {
        // With x̂0 held constant the solver is exactly the ancestral DDPM step.
        let full = Schedule::paper();
        let short = full.respaced_evenly(50).unwrap();
        for (s, i) in [
            (&full, 999),
            (&full, 500),
            (&full, 3),
            (&short, 49),
            (&short, 20),
            (&short, 1),
        ] {
            let w = weights(s, i).unwrap();
            let c1 = s.posterior_mean_coef1[i];
            let c2 = s.posterior_mean_coef2[i];
            let var = s.posterior_variance[i];
            assert!(
                (w.x0 - c1).abs() < 1e-9 * c1.max(1e-3),
                "{i}: {} vs {c1}",
                w.x0
            );
            assert!((w.x - c2).abs() < 1e-9, "{i}: {} vs {c2}", w.x);
            assert!(
                (w.noise * w.noise - var).abs() < 1e-9 * var.max(1e-6),
                "{i}"
            );
            assert!(w.h > 0.0 && w.slope > 0.0);
        }
        assert!(weights(&short, 0).is_none());
    }

    #[test]
    fn second_order_step_is_exact_for_x0_linear_in_lambda() {
        // x̂0(λ) = A + B·λ: integrate the exact solution's x̂0 term numerically and compare.
        let s = Schedule::paper().respaced_evenly(20).unwrap();
        let lambda = |a: f64| 0.5 * (a / (1.0 - a)).ln();
        let (a, b) = (0.3f64, -0.8f64);
        let (i_prev, i) = (12, 11);
        let l_prev = lambda(s.alphas_cumprod[i_prev]);
        let l_s = lambda(s.alphas_cumprod[i]);
        let a_t = s.alphas_cumprod_prev[i];
        let l_t = lambda(a_t);
        let n = 20_000;
        let dl = (l_t - l_s) / n as f64;
        let integral: f64 = (0..n)
            .map(|k| {
                let l = l_s + (k as f64 + 0.5) * dl;
                2.0 * (-2.0 * (l_t - l)).exp() * (a + b * l) * dl
            })
            .sum();
        let x_s = 0.25f64;
        let w = weights(&s, i).unwrap();
        let want = w.x * x_s + a_t.sqrt() * integral;

        let mut history = History::default();
        // The history step at i_prev: only its x̂0 and h matter here.
        let mut scratch = [0.0f32];
        step(
            &s,
            i_prev,
            &[(a + b * l_prev) as f32],
            &mut scratch,
            &[0.0],
            &mut history,
        );
        let mut x = [x_s as f32];
        step(&s, i, &[(a + b * l_s) as f32], &mut x, &[0.0], &mut history);
        assert!((x[0] as f64 - want).abs() < 2e-5, "{} vs {want}", x[0]);

        // The first-order step misses the slope term by far more than that.
        let first = w.x * x_s + w.x0 * (a + b * l_s);
        assert!((first - want).abs() > 1e-3, "{first} vs {want}");
    }

    #[test]
    fn final_step_returns_x0_hat_and_clears_the_history() {
        let s = Schedule::paper().respaced_evenly(10).unwrap();
        let mut history = History::default();
        let x0: Vec<f32> = (0..12).map(|k| (k as f32 * 0.4).sin()).collect();
        let mut x = vec![2.0f32; 12];
        step(&s, 1, &x0, &mut x, &[0.1; 12], &mut history);
        assert!(history.prev.is_some());
        step(&s, 0, &x0, &mut x, &[], &mut history);
        assert_eq!(x, x0);
        assert!(history.prev.is_none());
    }
}
