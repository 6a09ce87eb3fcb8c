//! Local diversity (`METRICS.md` §5; GANimator `perwindow_nn`): the mean, over the sample's
//! 15-frame windows, of the per-frame cost of the nearest GT window.
//!
//! ```text
//! LD = (1/(L−15)) · Σ_{i=0}^{L−16} window_min(i, 15) / 15
//! ```
//!
//! Conventions: the source is the **sample**, the target the GT. The window starts are
//! half-open (`i = L − 15` is not evaluated, as in the reference), so L ≥ 16 and M ≥ 15 are
//! required. Windows are summed directly from their first frame.

use super::{CostMatrix, Features, MetricsError, Result};

/// Window length of local diversity (tmin = 15).
pub const LOCAL_WINDOW: usize = 15;

/// Local diversity of one sample.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalDiversity {
    /// LD: the mean of [`LocalDiversity::window_costs`].
    pub value: f64,
    /// Per sample window `i = 0 … L−16`: the per-frame cost of its nearest GT window.
    pub window_costs: Vec<f64>,
}

/// Local diversity of `sample` against `gt`.
pub fn local_diversity(sample: &Features, gt: &Features) -> Result<LocalDiversity> {
    local_diversity_from_costs(&CostMatrix::new(sample, gt)?)
}

/// Local diversity from a sample→GT cost matrix.
pub fn local_diversity_from_costs(sample_to_gt: &CostMatrix) -> Result<LocalDiversity> {
    let (l, m) = (sample_to_gt.src_len(), sample_to_gt.tgt_len());
    if l <= LOCAL_WINDOW {
        return Err(MetricsError::TooShort {
            what: "sample",
            frames: l,
            needed: LOCAL_WINDOW + 1,
        });
    }
    if m < LOCAL_WINDOW {
        return Err(MetricsError::TooShort {
            what: "GT",
            frames: m,
            needed: LOCAL_WINDOW,
        });
    }
    let mut window_costs = sample_to_gt.window_mins_direct(LOCAL_WINDOW, l - LOCAL_WINDOW)?;
    window_costs
        .iter_mut()
        .for_each(|c| *c /= LOCAL_WINDOW as f64);
    let value = window_costs.iter().sum::<f64>() / window_costs.len() as f64;
    Ok(LocalDiversity {
        value,
        window_costs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::tests_support::{shifted, wavy_motion};

    /// §13.2/§13.3. Windows of GT‖GT that cross the seam exist in the GT only if the GT
    /// loops, so LD = 0 exactly for a looping GT; for any GT the other windows cost 0.
    #[test]
    fn identity_shift_and_half_open_range() {
        let gt = wavy_motion(40, 5, 0.0);
        let twice = Features::concat(&[&gt, &gt]).unwrap();
        let ld = local_diversity(&twice, &gt).unwrap();
        assert_eq!(ld.window_costs.len(), 80 - 15);
        for (i, &c) in ld.window_costs.iter().enumerate() {
            let crosses_seam = i > 40 - 15 && i < 40;
            assert!(crosses_seam || c == 0.0, "window {i} costs {c}");
        }
        // A looping GT (two periods of 20 frames): GT‖GT has LD = 0 exactly.
        let cycle = Features::from_fn(20, 5, |t, c| {
            let w = std::f32::consts::TAU * t as f32 / 20.0;
            (w * (1 + c % 2) as f32 + c as f32).sin()
        })
        .unwrap();
        let looping = Features::concat(&[&cycle, &cycle]).unwrap();
        let twice_loop = Features::concat(&[&looping, &looping]).unwrap();
        assert_eq!(local_diversity(&twice_loop, &looping).unwrap().value, 0.0);
        let delta = 0.02f32;
        let ld = local_diversity(&shifted(&twice_loop, delta), &looping).unwrap();
        let bound = f64::from(delta) * 5.0f64.sqrt();
        println!("shifted LD {:.8} bound {bound:.8}", ld.value);
        assert!(ld.value <= bound + 1e-6 && ld.value > 0.5 * bound);
        // §13.4: L = 16 averages exactly one window, which is the direct window minimum.
        let sample = wavy_motion(16, 5, 1.3);
        let ld = local_diversity(&sample, &gt).unwrap();
        assert_eq!(ld.window_costs.len(), 1);
        let costs = CostMatrix::new(&sample, &gt).unwrap();
        assert_eq!(ld.value, costs.window_min_direct(0, 15) / 15.0);
        assert!(ld.value > 0.0);
    }

    #[test]
    fn too_short_is_an_error() {
        let gt = wavy_motion(40, 5, 0.0);
        assert_eq!(
            local_diversity(&wavy_motion(15, 5, 0.0), &gt),
            Err(MetricsError::TooShort {
                what: "sample",
                frames: 15,
                needed: 16
            })
        );
        assert_eq!(
            local_diversity(&gt, &wavy_motion(14, 5, 0.0)),
            Err(MetricsError::TooShort {
                what: "GT",
                frames: 14,
                needed: 15
            })
        );
    }
}
