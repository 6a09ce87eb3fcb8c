//! GroupNorm with a per-sequence, per-channel affine and an optional SiLU, fused, on channels-last
//! tensors: `x [B, F, C]`, `scale`/`shift` `[B, C]` →
//! `y = act(n · scale[b,c] + shift[b,c])`, `n = (x − μ_{b,g}) / √(σ²_{b,g} + eps)`,
//! where group g holds channels `g·C/G .. (g+1)·C/G` of all frames (PyTorch's GroupNorm) and
//! σ² is the biased variance.
//!
//! A plain GroupNorm(γ, β) is `scale = γ`, `shift = β` for every sequence; the ResBlock's
//! `GN(h)·(1 + s) + b` folds into `scale = γ·(1 + s)`, `shift = β·(1 + s) + b`.
//!
//! Flex path: statistics in f64 (two passes over a sequence, which stays in cache), one pass to
//! write y. Backward: one pass for ∂scale, ∂shift and the group sums, one for ∂x; SiLU and the
//! normalised input are recomputed rather than stored.

use burn::prelude::*;
use burn::tensor::activation;

/// The activation applied after the affine.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    /// None (identity).
    Identity,
    /// SiLU, `z·σ(z)`.
    Silu,
}

/// Normalisation settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroupNormSpec {
    /// Number of groups G (must divide C).
    pub groups: usize,
    /// Added to the variance.
    pub eps: f64,
    /// Applied after the affine.
    pub activation: Activation,
}

/// `act(GN(x)·scale + shift)` for `x [B, F, C]`, `scale`, `shift` `[B, C]` → `[B, F, C]`.
///
/// # Panics
/// If the shapes do not fit or G does not divide C (a caller bug).
pub fn group_norm_act(
    x: Tensor<3>,
    scale: Tensor<2>,
    shift: Tensor<2>,
    spec: GroupNormSpec,
) -> Tensor<3> {
    let [b, _, c] = x.dims();
    assert!(
        spec.groups > 0 && c.is_multiple_of(spec.groups),
        "group_norm_act: {c} channels in {} groups",
        spec.groups
    );
    assert_eq!(scale.dims(), [b, c], "group_norm_act: scale shape");
    assert_eq!(shift.dims(), [b, c], "group_norm_act: shift shape");
    #[cfg(feature = "flex")]
    if let Some(y) = fast::group_norm_act(&x, &scale, &shift, spec) {
        return y;
    }
    group_norm_act_reference(x, scale, shift, spec)
}

/// The same operation in generic Burn ops (fallback and test oracle).
pub fn group_norm_act_reference(
    x: Tensor<3>,
    scale: Tensor<2>,
    shift: Tensor<2>,
    spec: GroupNormSpec,
) -> Tensor<3> {
    let [b, f, c] = x.dims();
    let g = spec.groups;
    let xg = x.reshape([b, f, g, c / g]);
    let mean = xg.clone().mean_dim(1).mean_dim(3);
    let centered = xg - mean;
    let var = centered.clone().square().mean_dim(1).mean_dim(3);
    let n = (centered / (var + spec.eps).sqrt()).reshape([b, f, c]);
    let z = n * scale.reshape([b, 1, c]) + shift.reshape([b, 1, c]);
    match spec.activation {
        Activation::Identity => z,
        Activation::Silu => activation::silu(z),
    }
}

/// The Flex fast path: forward kernel, backward kernel and the autodiff op tying them.
#[cfg(feature = "flex")]
mod fast {
    use super::*;
    use burn_autodiff::checkpoint::base::Checkpointer;
    use burn_autodiff::checkpoint::strategy::NoCheckpointing;
    use burn_autodiff::grads::Gradients;
    use burn_autodiff::ops::{Backward, Ops, OpsKind};
    use burn_flex::{Flex, FlexTensor};
    use multiversion::multiversion;
    use rayon::prelude::*;

    use crate::kernels::bridge::{self, Placement};
    use crate::kernels::fast_math::{silu, silu_grad};
    use crate::kernels::flex_buf::{contiguous, tensor, values};
    use crate::kernels::unwritten::{Unwritten, assume_written_mut};
    use std::mem::MaybeUninit;

    /// The fast path, or None if the tensors are not all on Flex.
    pub(super) fn group_norm_act(
        x: &Tensor<3>,
        scale: &Tensor<2>,
        shift: &Tensor<2>,
        spec: GroupNormSpec,
    ) -> Option<Tensor<3>> {
        let inputs = [bridge::peek(x), bridge::peek(scale), bridge::peek(shift)];
        match bridge::placement(&inputs) {
            Placement::Flex => {
                let [x, s, t] = inputs.map(bridge::into_flex);
                Some(bridge::from_flex(forward(x, s, t, spec).0))
            }
            Placement::FlexAutodiff => {
                let [x, s, t] = inputs.map(bridge::into_ad);
                Some(bridge::from_ad(autodiff(x, s, t, spec)))
            }
            Placement::Other => None,
        }
    }

    /// Sizes of one call.
    #[derive(Clone, Copy, Debug)]
    struct Dims {
        b: usize,
        f: usize,
        c: usize,
    }

    /// What the backward pass needs.
    #[derive(Clone, Debug)]
    struct Saved {
        dims: Dims,
        spec: GroupNormSpec,
        x: FlexTensor,
        scale: FlexTensor,
        shift: FlexTensor,
        /// Per (b, g) mean and 1/σ, `[B·G]`.
        mean: Vec<f32>,
        rstd: Vec<f32>,
        /// The input as the autodiff graph knows it (training only), so that the backward pass
        /// can take the gradient its other consumers already registered for it.
        input: Option<bridge::AdTensor>,
    }

    /// Rows summed in f32 before being added to the f64 totals (bounds the f32 rounding error
    /// while keeping the inner loops vectorisable).
    const BLOCK: usize = 16;

    /// Adds f32 partial sums into f64 totals and clears them.
    fn flush(total: &mut [f64], partial: &mut [f32]) {
        for (t, p) in total.iter_mut().zip(partial.iter_mut()) {
            *t += f64::from(*p);
            *p = 0.0;
        }
    }

    /// Frames per task of the output pass: one sequence (a sampling batch of one) is
    /// still spread over several threads (a 128-frame sequence makes 4 tasks).
    const ROWS_PER_TASK: usize = 32;

    /// From this many sequences per thread the forward runs a task per sequence, its
    /// statistics and its output in one go (the sequence, 128 KiB at the paper's 128 frames ×
    /// 256 channels, still in L2 for the second pass) instead of all the statistics first and
    /// then the output pass over the whole batch from L3. `profile_step` alternating the two
    /// every step, median of the adjacent-step ratios: paper shape 0.990 and 0.995 (79 pairs),
    /// the fast preset's 0.997 (999 pairs). The same arithmetic either way.
    pub(super) const PER_SEQUENCE_FROM: usize = 2;

    // The loops below have an AVX-512 version besides the AVX2 one: on Zen 5 (`bench_ops`, four
    // alternating runs of two builds, the medians of each run's minimum) the forward ran 0.69×
    // and forward + backward 0.87× the AVX2 build's time, while ops left unchanged in the same
    // runs read 0.91–0.96. The other kernels' loops measured no gain from it (in one such set with
    // every kernel so built: window attention 1.23×, the Winograd convolutions 1.12–1.17×), so
    // they stay AVX2.

    /// Per-group mean and 1/√(var + eps) of one sequence `xb [F, C]` (two-pass variance).
    #[multiversion(targets("x86_64+avx512f+avx512bw+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
    fn sequence_stats(xb: &[f32], c: usize, groups: usize, eps: f64) -> (Vec<f32>, Vec<f32>) {
        let cg = c / groups;
        let count = (xb.len() / c * cg) as f64;
        let mut s1 = vec![0f64; c];
        let mut p = vec![0f32; c];
        for block in xb.chunks(BLOCK * c) {
            for row in block.chunks_exact(c) {
                for (a, &v) in p.iter_mut().zip(row) {
                    *a += v;
                }
            }
            flush(&mut s1, &mut p);
        }
        let mean: Vec<f64> = s1
            .chunks_exact(cg)
            .map(|s| s.iter().sum::<f64>() / count)
            .collect();
        let mean_c: Vec<f32> = (0..c).map(|ch| mean[ch / cg] as f32).collect();
        let mut s2 = vec![0f64; c];
        for block in xb.chunks(BLOCK * c) {
            for row in block.chunks_exact(c) {
                for ((a, &v), &m) in p.iter_mut().zip(row).zip(&mean_c) {
                    let d = v - m;
                    *a += d * d;
                }
            }
            flush(&mut s2, &mut p);
        }
        let rstd = s2
            .chunks_exact(cg)
            .map(|s| (1.0 / (s.iter().sum::<f64>() / count + eps).sqrt()) as f32)
            .collect();
        (mean.into_iter().map(|m| m as f32).collect(), rstd)
    }

    /// Per-channel constants of one sequence in the backward pass.
    struct ChannelCoefs<'a> {
        mean: &'a [f32],
        rstd: &'a [f32],
        /// z = x·a + d.
        a: &'a [f32],
        d: &'a [f32],
    }

    /// Backward pass A over one sequence: writes gz = ∂y/∂z·gy into `gz` and returns the
    /// per-channel Σ_t gz·n and Σ_t gz.
    #[multiversion(targets("x86_64+avx512f+avx512bw+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
    fn grad_pass_a<'k, const SILU: bool>(
        gz: &mut [MaybeUninit<f32>],
        xb: &[f32],
        gyb: &[f32],
        k: &ChannelCoefs<'k>,
    ) -> (Vec<f64>, Vec<f64>) {
        let c = k.mean.len();
        let (m, r, a, d) = (&k.mean[..c], &k.rstd[..c], &k.a[..c], &k.d[..c]);
        let mut g_scale = vec![0f64; c];
        let mut g_shift = vec![0f64; c];
        let mut ps = vec![0f32; c];
        let mut pt = vec![0f32; c];
        let (ps_c, pt_c) = (&mut ps[..c], &mut pt[..c]);
        for ((gblock, xblock), gyblock) in gz
            .chunks_mut(BLOCK * c)
            .zip(xb.chunks(BLOCK * c))
            .zip(gyb.chunks(BLOCK * c))
        {
            for ((gr, xr), gyr) in gblock
                .chunks_exact_mut(c)
                .zip(xblock.chunks_exact(c))
                .zip(gyblock.chunks_exact(c))
            {
                let (gr, xr, gyr) = (&mut gr[..c], &xr[..c], &gyr[..c]);
                for ch in 0..c {
                    let v = xr[ch];
                    let g = if SILU {
                        gyr[ch] * silu_grad(v * a[ch] + d[ch])
                    } else {
                        gyr[ch]
                    };
                    gr[ch].write(g);
                    ps_c[ch] += g * ((v - m[ch]) * r[ch]);
                    pt_c[ch] += g;
                }
            }
            flush(&mut g_scale, ps_c);
            flush(&mut g_shift, pt_c);
        }
        (g_scale, g_shift)
    }

    /// Backward pass B: gx = rstd·(gz·scale − k1 − n·k2), in place over `gz`, plus `acc` (the
    /// gradient the input's other consumers registered) where given: the sum Burn's
    /// `Gradients::register` would form afterwards (`gx + acc`, the same f32 add), in this pass
    /// instead of a serial one of its own.
    #[multiversion(targets("x86_64+avx512f+avx512bw+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
    fn grad_pass_b<'k>(
        g: &mut [f32],
        xb: &[f32],
        acc: Option<&[f32]>,
        k: &ChannelCoefs<'k>,
        scale: &[f32],
        k1: &[f32],
        k2: &[f32],
    ) {
        let c = k.mean.len();
        let (m, r, s, k1, k2) = (&k.mean[..c], &k.rstd[..c], &scale[..c], &k1[..c], &k2[..c]);
        match acc {
            Some(acc) => {
                let rows = g.chunks_exact_mut(c).zip(xb.chunks_exact(c));
                for ((gr, xr), ar) in rows.zip(acc.chunks_exact(c)) {
                    let (gr, xr, ar) = (&mut gr[..c], &xr[..c], &ar[..c]);
                    for ch in 0..c {
                        let n = (xr[ch] - m[ch]) * r[ch];
                        gr[ch] = r[ch] * (gr[ch] * s[ch] - k1[ch] - n * k2[ch]) + ar[ch];
                    }
                }
            }
            None => {
                for (gr, xr) in g.chunks_exact_mut(c).zip(xb.chunks_exact(c)) {
                    let (gr, xr) = (&mut gr[..c], &xr[..c]);
                    for ch in 0..c {
                        let n = (xr[ch] - m[ch]) * r[ch];
                        gr[ch] = r[ch] * (gr[ch] * s[ch] - k1[ch] - n * k2[ch]);
                    }
                }
            }
        }
    }

    /// Per-channel `(mean, rstd)` of sequence `bi` from the per-group statistics.
    fn per_channel(
        saved_mean: &[f32],
        saved_rstd: &[f32],
        bi: usize,
        c: usize,
        g: usize,
    ) -> (Vec<f32>, Vec<f32>) {
        let cg = c / g;
        let m = (0..c).map(|ch| saved_mean[bi * g + ch / cg]).collect();
        let r = (0..c).map(|ch| saved_rstd[bi * g + ch / cg]).collect();
        (m, r)
    }

    /// `y = act(x·a + d)` over whole rows of `c = a.len()` channels.
    #[multiversion(targets("x86_64+avx512f+avx512bw+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
    fn normalise_rows(
        y: &mut [MaybeUninit<f32>],
        x: &[f32],
        a: &[f32],
        d: &[f32],
        act: Activation,
    ) {
        let c = a.len();
        let d = &d[..c];
        for (yr, xr) in y.chunks_exact_mut(c).zip(x.chunks_exact(c)) {
            let (yr, xr) = (&mut yr[..c], &xr[..c]);
            match act {
                Activation::Identity => {
                    for ch in 0..c {
                        yr[ch].write(xr[ch] * a[ch] + d[ch]);
                    }
                }
                Activation::Silu => {
                    for ch in 0..c {
                        yr[ch].write(silu(xr[ch] * a[ch] + d[ch]));
                    }
                }
            }
        }
    }

    #[allow(unsafe_code)] // The output's slots are all written: see the SAFETY note.
    fn forward(
        x: FlexTensor,
        scale: FlexTensor,
        shift: FlexTensor,
        spec: GroupNormSpec,
    ) -> (FlexTensor, Saved) {
        let x = contiguous(x);
        let scale = contiguous(scale);
        let shift = contiguous(shift);
        let s = x.layout().shape();
        let dims = Dims {
            b: s[0],
            f: s[1],
            c: s[2],
        };
        let Dims { b, f, c } = dims;
        let g = spec.groups;
        let xv = values(&x);
        let (sv, tv) = (values(&scale), values(&shift));
        let mut y = Unwritten::new(b * f * c);
        // z = x·a + d for sequence bi, with a = rstd·scale, d = shift − mean·a.
        let coefs = |bi: usize, mean: &[f32], rstd: &[f32]| -> (Vec<f32>, Vec<f32>) {
            let (m, r) = per_channel(mean, rstd, 0, c, g);
            let a: Vec<f32> = (0..c).map(|ch| r[ch] * sv[bi * c + ch]).collect();
            let d: Vec<f32> = (0..c).map(|ch| tv[bi * c + ch] - m[ch] * a[ch]).collect();
            (a, d)
        };
        let stats: Vec<(Vec<f32>, Vec<f32>)> =
            if b >= PER_SEQUENCE_FROM * rayon::current_num_threads() {
                // A task per sequence, normalised right after its statistics, while it is in L2.
                y.slots()
                    .par_chunks_mut(f * c)
                    .zip(xv.par_chunks(f * c))
                    .enumerate()
                    .map(|(bi, (yb, xb))| {
                        let (mean, rstd) = sequence_stats(xb, c, g, spec.eps);
                        let (a, d) = coefs(bi, &mean, &rstd);
                        normalise_rows(yb, xb, &a, &d, spec.activation);
                        (mean, rstd)
                    })
                    .collect()
            } else {
                // Few sequences: all statistics first, then each sequence's rows in several tasks.
                let stats: Vec<(Vec<f32>, Vec<f32>)> = xv
                    .par_chunks(f * c)
                    .map(|xb| sequence_stats(xb, c, g, spec.eps))
                    .collect();
                y.slots()
                    .par_chunks_mut(f * c)
                    .zip(xv.par_chunks(f * c))
                    .zip(&stats)
                    .enumerate()
                    .for_each(|(bi, ((yb, xb), (mean, rstd)))| {
                        let (a, d) = coefs(bi, mean, rstd);
                        yb.par_chunks_mut(ROWS_PER_TASK * c)
                            .zip(xb.par_chunks(ROWS_PER_TASK * c))
                            .for_each(|(yr, xr)| normalise_rows(yr, xr, &a, &d, spec.activation));
                    });
                stats
            };
        let mean: Vec<f32> = stats.iter().flat_map(|(m, _)| m.iter().copied()).collect();
        let rstd: Vec<f32> = stats.iter().flat_map(|(_, r)| r.iter().copied()).collect();
        let saved = Saved {
            dims,
            spec,
            x,
            scale,
            shift,
            mean,
            rstd,
            input: None,
        };
        // SAFETY: the sequences' rows cover the buffer, and `normalise_rows` writes every
        // channel of every row.
        (tensor(unsafe { y.assume_written() }, &[b, f, c]), saved)
    }

    /// Gradients of (x, scale, shift); `acc`, a gradient of x's shape, is added to ∂x.
    #[allow(unsafe_code)] // The gradient's slots are all written: see the SAFETY notes.
    fn backward(
        saved: &Saved,
        gy: FlexTensor,
        acc: Option<&[f32]>,
    ) -> (FlexTensor, FlexTensor, FlexTensor) {
        let Dims { b, f, c } = saved.dims;
        let g = saved.spec.groups;
        let cg = c / g;
        let count = (f * cg) as f64;
        let gy = contiguous(gy);
        let (gyv, xv) = (values(&gy), values(&saved.x));
        // The zips below stop at the shorter input; every slot of `gx` is written only if both
        // cover the whole batch.
        assert!(
            gyv.len() == b * f * c && xv.len() == b * f * c,
            "group_norm_act backward: gradient of {} values for [{b}, {f}, {c}]",
            gyv.len()
        );
        if let Some(acc) = acc {
            assert_eq!(
                acc.len(),
                b * f * c,
                "group_norm_act backward: accumulated gradient"
            );
        }
        let (sv, tv) = (values(&saved.scale), values(&saved.shift));
        let act = saved.spec.activation;
        let mut gx = Unwritten::new(b * f * c);
        let per_seq: Vec<(Vec<f32>, Vec<f32>)> = gx
            .slots()
            .par_chunks_mut(f * c)
            .zip(xv.par_chunks(f * c).zip(gyv.par_chunks(f * c)))
            .enumerate()
            .map(|(bi, (gxb, (xb, gyb)))| {
                let (m, r) = per_channel(&saved.mean, &saved.rstd, bi, c, g);
                let s = &sv[bi * c..(bi + 1) * c];
                let a: Vec<f32> = (0..c).map(|ch| r[ch] * s[ch]).collect();
                let d: Vec<f32> = (0..c).map(|ch| tv[bi * c + ch] - m[ch] * a[ch]).collect();
                let coefs = ChannelCoefs {
                    mean: &m,
                    rstd: &r,
                    a: &a,
                    d: &d,
                };
                // Pass A: gz (stored in gx), Σ_t gz·n and Σ_t gz per channel.
                let (g_scale, g_shift) = match act {
                    Activation::Identity => grad_pass_a::<false>(gxb, xb, gyb, &coefs),
                    Activation::Silu => grad_pass_a::<true>(gxb, xb, gyb, &coefs),
                };
                // SAFETY: pass A wrote gz into every channel of every row of the sequence.
                let gxb = unsafe { assume_written_mut(gxb) };
                // Group sums of gn = gz·scale and gn·n, as per-channel constants.
                let mut k1 = vec![0f32; c];
                let mut k2 = vec![0f32; c];
                for gi in 0..g {
                    let chans = gi * cg..(gi + 1) * cg;
                    let s1: f64 = chans.clone().map(|ch| f64::from(s[ch]) * g_shift[ch]).sum();
                    let s2: f64 = chans.clone().map(|ch| f64::from(s[ch]) * g_scale[ch]).sum();
                    for ch in chans {
                        k1[ch] = (s1 / count) as f32;
                        k2[ch] = (s2 / count) as f32;
                    }
                }
                // Pass B: gx = rstd·(gz·scale − mean(gn) − n·mean(gn·n)).
                let acc = acc.map(|a| &a[bi * f * c..(bi + 1) * f * c]);
                grad_pass_b(gxb, xb, acc, &coefs, s, &k1, &k2);
                (
                    g_scale.into_iter().map(|v| v as f32).collect(),
                    g_shift.into_iter().map(|v| v as f32).collect(),
                )
            })
            .collect();
        let g_scale: Vec<f32> = per_seq
            .iter()
            .flat_map(|(s, _)| s.iter().copied())
            .collect();
        let g_shift: Vec<f32> = per_seq
            .iter()
            .flat_map(|(_, t)| t.iter().copied())
            .collect();
        (
            // SAFETY: every sequence's slots were written by pass A (and updated by pass B).
            tensor(unsafe { gx.assume_written() }, &[b, f, c]),
            tensor(g_scale, &[b, c]),
            tensor(g_shift, &[b, c]),
        )
    }

    #[cfg(test)]
    thread_local! {
        /// How many backward passes on this thread added an earlier gradient of x inside
        /// pass B (tests only; per thread, so that tests running beside it do not count).
        pub(super) static FUSED_ADDS: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
    }

    #[derive(Debug)]
    struct GroupNormActBackward;

    impl Backward<Flex, 3> for GroupNormActBackward {
        type State = Saved;

        fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
            let [px, ps, pt] = ops.parents;
            let gy = grads.consume::<Flex>(&ops.node);
            // x's gradient so far (from its consumers later in the graph, whose backward ran
            // first), if it has x's dense shape: added inside pass B rather than by `register`.
            let dense =
                |t: &FlexTensor| t.layout().is_contiguous() && t.layout().start_offset() == 0;
            let mut acc = match (&px, &ops.state.input) {
                (Some(_), Some(input)) => grads.remove::<Flex>(input),
                _ => None,
            };
            let fused = acc.take_if(|t| {
                dense(t) && t.layout().num_elements() == ops.state.x.layout().num_elements()
            });
            let (gx, gs, gt) = backward(&ops.state, gy, fused.as_ref().map(values));
            #[cfg(test)]
            FUSED_ADDS.with(|n| n.set(n.get() + usize::from(fused.is_some())));
            // A gradient that could not be fused goes back, to be added as usual.
            if let (Some(node), Some(old)) = (&px, acc) {
                grads.register::<Flex>(node.id, old);
            }
            for (parent, grad) in [(px, gx), (ps, gs), (pt, gt)] {
                if let Some(node) = parent {
                    grads.register::<Flex>(node.id, grad);
                }
            }
        }
    }

    fn autodiff(
        x: bridge::AdTensor,
        scale: bridge::AdTensor,
        shift: bridge::AdTensor,
        spec: GroupNormSpec,
    ) -> bridge::AdTensor {
        let input = x.clone();
        let (x, gx) = x.into_parts();
        let (s, gs) = scale.into_parts();
        let (t, gt) = shift.into_parts();
        match GroupNormActBackward
            .prepare::<NoCheckpointing>([gx, gs, gt])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let (y, mut saved) = forward(x, s, t, spec);
                saved.input = Some(input);
                prep.finish(saved, y)
            }
            OpsKind::UnTracked(prep) => prep.finish(forward(x, s, t, spec).0),
        }
    }
}

#[cfg(all(test, feature = "flex"))]
mod tests {
    use super::*;
    use crate::kernels::test_util::{assert_close, grad_of, random};

    fn spec(groups: usize, activation: Activation) -> GroupNormSpec {
        GroupNormSpec {
            groups,
            eps: 1e-5,
            activation,
        }
    }

    #[test]
    fn forward_matches_reference() {
        let dev = Device::flex();
        for (b, f, c, g, act) in [
            (2, 5, 8, 4, Activation::Silu),
            (3, 7, 64, 32, Activation::Identity),
            (1, 1, 6, 2, Activation::Silu),
            // One sequence of 3 output tasks, the last one short (ROWS_PER_TASK = 32).
            (1, 75, 16, 4, Activation::Silu),
        ] {
            // An offset mean and a large scale exercise the variance computation.
            let x = random([b, f, c], &dev) * 3.0 + 5.0;
            let s = random([b, c], &dev);
            let t = random([b, c], &dev);
            let got = group_norm_act(x.clone(), s.clone(), t.clone(), spec(g, act));
            let want = group_norm_act_reference(x, s, t, spec(g, act));
            assert_close("group_norm_act y", got, want, 1e-5);
        }
    }

    /// The forward's two schedules (a task per sequence, or the statistics first and then
    /// the rows in several tasks a sequence), picked by sequences per thread, give the same
    /// bits: `PER_SEQUENCE_FROM` sequences on one thread take the first, on two threads the
    /// second.
    #[test]
    fn both_forward_schedules_agree_bit_for_bit() {
        let dev = Device::flex();
        let b = fast::PER_SEQUENCE_FROM.max(1);
        assert!((fast::PER_SEQUENCE_FROM..2 * fast::PER_SEQUENCE_FROM).contains(&b));
        let x = random([b, 70, 16], &dev) * 3.0 + 5.0;
        let (s, t) = (random([b, 16], &dev), random([b, 16], &dev));
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                group_norm_act(x.clone(), s.clone(), t.clone(), spec(4, Activation::Silu))
                    .into_data()
                    .try_to_vec::<f32>()
                    .unwrap()
            })
        };
        let (per_sequence, two_pass) = (run(1), run(2));
        assert_eq!(per_sequence.len(), b * 70 * 16);
        assert!(
            per_sequence
                .iter()
                .zip(&two_pass)
                .all(|(a, b)| a.to_bits() == b.to_bits()),
            "the two schedules differ"
        );
    }

    #[test]
    fn gradients_match_reference() {
        let dev = Device::flex().autodiff();
        for (b, f, c, g, act) in [
            (2, 5, 8, 4, Activation::Silu),
            (3, 6, 32, 8, Activation::Identity),
            (2, 3, 16, 16, Activation::Silu),
        ] {
            let x = (random([b, f, c], &dev) * 2.0 + 1.0)
                .detach()
                .require_grad();
            let s = random([b, c], &dev).require_grad();
            let t = random([b, c], &dev).require_grad();
            let r = random([b, f, c], &dev);
            let got = (group_norm_act(x.clone(), s.clone(), t.clone(), spec(g, act)) * r.clone())
                .sum()
                .backward();
            let want = (group_norm_act_reference(x.clone(), s.clone(), t.clone(), spec(g, act))
                * r)
                .sum()
                .backward();
            assert_close(
                "group_norm_act dx",
                grad_of(&x, &got),
                grad_of(&x, &want),
                2e-5,
            );
            assert_close(
                "group_norm_act dscale",
                grad_of(&s, &got),
                grad_of(&s, &want),
                2e-5,
            );
            assert_close(
                "group_norm_act dshift",
                grad_of(&t, &got),
                grad_of(&t, &want),
                2e-5,
            );
        }
    }

    /// When x also feeds ops later in the graph, their gradient (registered first) is added
    /// inside the backward pass: the result is the separately formed sum to the bit, and the
    /// fused path is taken (a strided earlier gradient is left to `register` instead).
    #[test]
    fn an_earlier_gradient_of_x_is_added_in_the_pass_to_the_bit() {
        let dev = Device::flex().autodiff();
        let (b, f, c, g) = (2, 40, 16, 4);
        let spec = spec(g, Activation::Silu);
        let s = random([b, c], &dev);
        let t = random([b, c], &dev);
        let (r, q) = (random([b, f, c], &dev), random([b, f, c], &dev));
        let x0 = random([b, f, c], &dev);
        let bits = |t: Tensor<3>| -> Vec<u32> {
            let v = t.into_data().try_into_vec::<f32>().unwrap();
            v.into_iter().map(f32::to_bits).collect()
        };
        // x's gradient from GN alone, and from the second consumer alone (q).
        let x = x0.clone().require_grad();
        let alone = (group_norm_act(x.clone(), s.clone(), t.clone(), spec) * r.clone())
            .sum()
            .backward();
        let gn_only = grad_of(&x, &alone);
        for name in ["dense", "strided"] {
            let x = x0.clone().require_grad();
            let before = fast::FUSED_ADDS.with(std::cell::Cell::get);
            let y = group_norm_act(x.clone(), s.clone(), t.clone(), spec);
            // Created after the GroupNorm, so its backward runs first. Through a transposed
            // view, x's gradient arrives as a strided view: not fused, added by `register`.
            let second = if name == "dense" {
                (x.clone() * q.clone()).sum()
            } else {
                (x.clone().swap_dims(1, 2) * q.clone().swap_dims(1, 2)).sum()
            };
            let grads = ((y * r.clone()).sum() + second).backward();
            let after = fast::FUSED_ADDS.with(std::cell::Cell::get);
            let want = gn_only.clone() + q.clone();
            assert_eq!(bits(grad_of(&x, &grads)), bits(want), "{name}");
            if name == "dense" {
                assert!(after > before, "the fused path was not taken");
            }
        }
    }
}
