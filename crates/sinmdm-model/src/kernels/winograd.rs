//! Winograd's minimal filtering F(m, 3) for the kernel-3 temporal convolution of
//! [`super::conv_k3`], in two variants: F(4, 3), four outputs of a 3-tap filter from six inputs
//! with six multiplies instead of twelve, and F(6, 3), six outputs from eight inputs with eight
//! instead of eighteen. The convolution's GEMMs then do half (F(4, 3)) or four ninths (F(6, 3))
//! of im2col's work where the tile's span divides the length, a little more elsewhere
//! (`conv_k3::winograd_work`); a convolution large enough to run fused takes the variant that
//! multiplies less for its length and dilation (`conv_k3::winograd_tile`: F(6, 3) at the
//! paper's 64 × 128 frames, d = 1, 0.458 of im2col against 0.5), a smaller one F(4, 3).
//!
//! Channels last, `x [B, F, Cin]`, dilation `d`, `d` zero frames of padding each side:
//! `y[t] = Σ_k W_kᵀ x[t + (k − 1)·d]` with `W_k [Cin, Cout]` (`W_k[i, o] = w[o, i, k]`).
//!
//! ```text
//! F(m, 3), n = m + 2:
//! tile (q, r):  outputs t0 + i·d, i = 0..m;   inputs t0 + (l − 1)·d, l = 0..n;   t0 = m·d·q + r
//! V_l = Σ_j Bᵀ[l, j] x_j          (input transform, per tile,  [n, T, Cin])
//! U_l = Σ_k G[l, k] W_k           (weight transform,            [n, Cin, Cout])
//! M_l = V_l U_l                   (n GEMMs, one batched call,   [n, T, Cout])
//! y_i = Σ_l Aᵀ[i, l] M_l          (output transform, per tile)
//! ```
//!
//! Block q holds frames `[m·d·q, m·d·(q+1))` and its `d` tiles (one per residue r of t mod d), so
//! the tiles of a block write a contiguous run of output rows and blocks run in parallel. Frames
//! past the clip's end read and write nothing; a block's missing tiles are not made.
//!
//! From [`FUSED_FROM_FRAMES`] frames, on a CPU with AVX2 and FMA, a convolution (a forward or
//! a ∂x) runs fused: a task per run of a few panels of tiles (`Variant::fused_tiles`) transforms
//! its tiles, packs each plane for [`panel_gemm`]'s micro-kernel, multiplies it by the weight plane
//! (packed once per convolution) and applies the output transform, while the run's data is in
//! the core's L2 cache; the whole-batch products `M` are never made. At the paper's training
//! shape a convolution's forward and backward took 0.88× the time of the three whole-batch
//! passes (input transform, `gemm`-crate products, output transform), which remain the path
//! below the threshold and elsewhere.
//!
//! The backward pass reuses the forward algebra: `∂x` is the same convolution of `∂y` with the
//! flipped, transposed weight (`W'_k = W_{2−k}ᵀ`); `∂W_k = Σ_l G[l, k] · Σ_tiles V_lᵀ ∂M_l` with
//! `∂M_l = Σ_i Aᵀ[i, l] ∂y_i`, the n GEMMs again over the saved `V`. Interpolation points 0, ±1,
//! ±2, ∞ (F(4, 3)) and 0, ±1, ±2, ±½, ∞ (F(6, 3), Lavin's matrices): in f32 the outputs stay
//! within ~2.4e-6 (F(4, 3)) and ~4e-6 (F(6, 3)) of Burn's `conv1d` relative to the largest at
//! width 256 (im2col: ~2e-7), well inside the parity tolerances (tests in `conv_k3.rs`).

use burn_flex::FlexTensor;
use multiversion::multiversion;
use rayon::prelude::*;
use std::mem::MaybeUninit;

use crate::kernels::flex_buf::{tensor, values, view, zeros};
use crate::kernels::gemm::matmul;
use crate::kernels::panel_gemm;
use crate::kernels::unwritten::{Unwritten, assume_written_mut};

/// Tiles per task of the input and output-gradient transforms (64 KiB of each plane at C = 256).
const TILES_PER_TASK: usize = 64;

/// F(4, 3)'s `G`, the 6 × 3 filter transform.
const G4: [[f64; 3]; 6] = [
    [1.0 / 4.0, 0.0, 0.0],
    [-1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0],
    [-1.0 / 6.0, 1.0 / 6.0, -1.0 / 6.0],
    [1.0 / 24.0, 1.0 / 12.0, 1.0 / 6.0],
    [1.0 / 24.0, -1.0 / 12.0, 1.0 / 6.0],
    [0.0, 0.0, 1.0],
];

/// F(6, 3)'s `G`, the 8 × 3 filter transform.
const G6: [[f64; 3]; 8] = [
    [1.0, 0.0, 0.0],
    [-2.0 / 9.0, -2.0 / 9.0, -2.0 / 9.0],
    [-2.0 / 9.0, 2.0 / 9.0, -2.0 / 9.0],
    [1.0 / 90.0, 1.0 / 45.0, 2.0 / 45.0],
    [1.0 / 90.0, -1.0 / 45.0, 2.0 / 45.0],
    [32.0 / 45.0, 16.0 / 45.0, 8.0 / 45.0],
    [32.0 / 45.0, -16.0 / 45.0, 8.0 / 45.0],
    [0.0, 0.0, 1.0],
];

/// A tile's rows read: N input rows, M output-gradient rows or N product rows.
type Rows<'a, const K: usize> = [&'a [f32]; K];
/// A tile's rows written: one row of each of the N planes.
type PlaneRows<'a, const K: usize> = [&'a mut [MaybeUninit<f32>]; K];
/// A tile's output rows, `None` past the clip's end.
type OutputRows<'a, const K: usize> = [Option<&'a mut [MaybeUninit<f32>]>; K];

/// One variant F(M, 3), `N = M + 2` inputs per tile (and GEMMs per convolution): its filter
/// transform and its three per-tile transforms.
pub(crate) struct Variant<const M: usize, const N: usize> {
    /// `G [N, 3]`.
    g: [[f64; 3]; N],
    /// `Bᵀ` of one tile's N input rows into its row of each of `V`'s N planes.
    input: fn(Rows<N>, PlaneRows<N>),
    /// `Aᵀ` of one tile's N product rows into its (up to) M output rows, plus the bias.
    output: fn(&Rows<N>, OutputRows<M>, &[f32]),
    /// `A` of one tile's M output-gradient rows into its row of each of `∂M`'s N planes.
    gradient: fn(Rows<M>, PlaneRows<N>),
    /// Tiles per task of the fused convolution (at least; a task takes whole blocks): a
    /// multiple of `panel_gemm::MR` (6 rows), so that no packed panel is part empty, with the
    /// task's scratch (the tiles' N transformed rows and N product rows, and one plane packed)
    /// within a core's 512 KiB L2 at C = 256: about 400 KiB.
    fused_tiles: usize,
}

/// F(4, 3).
const F4: Variant<4, 6> = Variant {
    g: G4,
    input: input_tile,
    output: write_tile,
    gradient: gradient_tile,
    fused_tiles: 30,
};

/// F(6, 3).
const F6: Variant<6, 8> = Variant {
    g: G6,
    input: input_tile6,
    output: write_tile6,
    gradient: gradient_tile6,
    fused_tiles: 24,
};

/// The tiles of one convolution's `B` sequences of `F` frames at dilation `d`, `m` outputs per
/// tile (4 or 6: the variant F(m, 3)).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Tiling {
    pub(crate) b: usize,
    pub(crate) f: usize,
    pub(crate) d: usize,
    pub(crate) m: usize,
}

impl Tiling {
    /// The tiling of the variant that multiplies less for this length and dilation
    /// ([`super::conv_k3::winograd_tile`]).
    pub(crate) fn new(b: usize, f: usize, d: usize) -> Self {
        let m = super::conv_k3::winograd_tile(b, f, d);
        Self { b, f, d, m }
    }

    /// Frames per block (`m·d`).
    fn block(&self) -> usize {
        self.m * self.d
    }

    /// Tiles per sequence: `d` per full block, one per frame of a short last block.
    fn per_sequence(&self) -> usize {
        super::conv_k3::winograd_tiles(self.f, self.d, self.m)
    }

    /// All tiles, `B ·` [`Self::per_sequence`].
    pub(crate) fn tiles(&self) -> usize {
        self.b * self.per_sequence()
    }

    /// The index of tile `r` of block `q` of sequence `seq` (the inverse of [`Self::locate`]).
    fn index(&self, seq: usize, q: usize, r: usize) -> usize {
        seq * self.per_sequence() + q * self.d + r
    }

    /// Sequence and first output frame `t0` of tile `n`.
    fn locate(&self, n: usize) -> (usize, usize) {
        let per = self.per_sequence();
        let (seq, within) = (n / per, n % per);
        let (q, r) = (within / self.d, within % self.d);
        (seq, q * self.block() + r)
    }
}

/// `U [N, Cin, Cout]` of a forward convolution with `w [Cout, Cin, 3]` (PyTorch layout) and
/// the filter transform `g [N, 3]`: `U[l, i, o] = Σ_k g[l, k] · w[o, i, k]`, a strided view of
/// [`transform_rows`]'s buffer (the GEMM packs its operands either way). `w` may be any strided
/// view, e.g. the k-major `conv_k3::inference_layout` of a sampling network, which is read in
/// place.
fn weight_transform<const N: usize>(w: &FlexTensor, g: &[[f64; 3]; N]) -> FlexTensor {
    let [cout, cin] = weight_dims(w);
    let u = transform_rows(w, false, g);
    view(
        &u,
        &[N, cin, cout],
        &[cin as isize, 1, (N * cin) as isize],
        0,
    )
}

/// `U' [N, Cout, Cin]` of the transposed convolution (`Cout → Cin`, the ∂x of a convolution with
/// `w [Cout, Cin, 3]`), whose taps are `W'_k = W_{2−k}ᵀ`: `U'[l, o, i] = Σ_k g[l, k] · w[o, i, 2 − k]`
/// (a strided view of [`transform_rows`]'s buffer).
fn weight_transform_transposed<const N: usize>(w: &FlexTensor, g: &[[f64; 3]; N]) -> FlexTensor {
    let [cout, cin] = weight_dims(w);
    let u = transform_rows(w, true, g);
    view(
        &u,
        &[N, cout, cin],
        &[cin as isize, (N * cin) as isize, 1],
        0,
    )
}

/// `[Cout, Cin]` of a `[Cout, Cin, 3]` weight.
fn weight_dims(w: &FlexTensor) -> [usize; 2] {
    let s = w.layout().shape();
    [s[0], s[1]]
}

/// `[Cout, N, Cin]`: `Σ_k g[l, k] · w[o, i, k]` (taps reversed if `flip`) at `[o, l, i]`, `w`
/// read through its strides (all non-negative: the stored layout or a transposed view of a
/// k-major buffer). One task per output channel, which reads its taps once for all N rows.
fn transform_rows<const N: usize>(w: &FlexTensor, flip: bool, g: &[[f64; 3]; N]) -> FlexTensor {
    let [cout, cin] = weight_dims(w);
    let layout = w.layout();
    let stride = |axis: usize| layout.strides()[axis] as usize;
    let (so, si, sk, at) = (stride(0), stride(1), stride(2), layout.start_offset());
    let data = w.storage::<f32>();
    let mut u = zeros(cout * N * cin);
    u.par_chunks_mut(N * cin).enumerate().for_each(|(o, out)| {
        let base = at + o * so;
        if si == 3 && sk == 1 {
            // The stored layout: the channel's taps are one contiguous run.
            transform_row(out, &data[base..base + 3 * cin], flip, g);
        } else {
            let taps: Vec<f32> = (0..cin)
                .flat_map(|i| (0..3).map(move |k| data[base + i * si + k * sk]))
                .collect();
            transform_row(out, &taps, flip, g);
        }
    });
    tensor(u, &[cout, N, cin])
}

/// One output channel's N transformed rows (`out`, `N · Cin`) from its taps `[Cin, 3]`, in
/// f64.
#[multiversion(targets("x86_64+avx2+fma"))]
fn transform_row<const N: usize>(out: &mut [f32], taps: &[f32], flip: bool, g: &[[f64; 3]; N]) {
    let cin = taps.len() / 3;
    let (first, last) = if flip { (2, 0) } else { (0, 2) };
    let out = &mut out[..N * cin];
    for (i, t) in taps.chunks_exact(3).enumerate() {
        let [a, b, c] = [t[first], t[1], t[last]].map(f64::from);
        for (l, g) in g.iter().enumerate() {
            out[l * cin + i] = (g[0] * a + g[1] * b + g[2] * c) as f32;
        }
    }
}

/// `V [N, T, C]`: the input transform `Bᵀ x` of every tile of `x [B, F, C]`.
fn input_transform<const M: usize, const N: usize>(
    x: &[f32],
    tiling: Tiling,
    c: usize,
    variant: &Variant<M, N>,
) -> FlexTensor {
    let d = tiling.d;
    let input = variant.input;
    per_tile::<N, _>(x, tiling, c, |row, t0, out| {
        input(
            std::array::from_fn(|l| row((t0 + l * d).checked_sub(d))),
            out,
        );
    })
}

/// F(4, 3)'s `Bᵀ` of one tile's six input rows into its row of each of `V`'s six planes (`C`
/// each).
#[multiversion(targets("x86_64+avx2+fma"))]
fn input_tile(x: [&[f32]; 6], out: [&mut [MaybeUninit<f32>]; 6]) {
    let [x0, x1, x2, x3, x4, x5] = x;
    let c = x0.len();
    // Every slice at length c, so that the loop runs without bounds checks (and vectorises).
    let [v0, v1, v2, v3, v4, v5] = out.map(|plane| &mut plane[..c]);
    let (x1, x2, x3, x4, x5) = (&x1[..c], &x2[..c], &x3[..c], &x4[..c], &x5[..c]);
    for j in 0..c {
        let (a0, a1, a2, a3, a4, a5) = (x0[j], x1[j], x2[j], x3[j], x4[j], x5[j]);
        v0[j].write(4.0 * a0 - 5.0 * a2 + a4);
        v1[j].write(-4.0 * (a1 + a2) + a3 + a4);
        v2[j].write(4.0 * (a1 - a2) - a3 + a4);
        v3[j].write(2.0 * (a3 - a1) + a4 - a2);
        v4[j].write(2.0 * (a1 - a3) + a4 - a2);
        v5[j].write(4.0 * a1 - 5.0 * a3 + a5);
    }
}

/// F(6, 3)'s `Bᵀ` of one tile's eight input rows into its row of each of `V`'s eight planes,
/// the rows paired as in Lavin's factorisation (rows 1/2, 3/4 and 5/6 share their even and odd
/// halves).
#[multiversion(targets("x86_64+avx2+fma"))]
fn input_tile6(x: [&[f32]; 8], out: [&mut [MaybeUninit<f32>]; 8]) {
    let [x0, x1, x2, x3, x4, x5, x6, x7] = x;
    let c = x0.len();
    let [v0, v1, v2, v3, v4, v5, v6, v7] = out.map(|plane| &mut plane[..c]);
    let (x1, x2, x3) = (&x1[..c], &x2[..c], &x3[..c]);
    let (x4, x5, x6, x7) = (&x4[..c], &x5[..c], &x6[..c], &x7[..c]);
    for j in 0..c {
        let (a0, a1, a2, a3) = (x0[j], x1[j], x2[j], x3[j]);
        let (a4, a5, a6, a7) = (x4[j], x5[j], x6[j], x7[j]);
        v0[j].write(a0 - a6 + 5.25 * (a4 - a2));
        v7[j].write(a7 - a1 + 5.25 * (a3 - a5));
        let (even, odd) = (a2 + a6 - 4.25 * a4, a1 + a5 - 4.25 * a3);
        v1[j].write(even + odd);
        v2[j].write(even - odd);
        let (even, odd) = (a6 + 0.25 * a2 - 1.25 * a4, 0.5 * a1 - 2.5 * a3 + 2.0 * a5);
        v3[j].write(even + odd);
        v4[j].write(even - odd);
        let (even, odd) = (a6 + 4.0 * a2 - 5.0 * a4, 2.0 * a1 - 2.5 * a3 + 0.5 * a5);
        v5[j].write(even + odd);
        v6[j].write(even - odd);
    }
}

/// A `[N, T, C]` buffer (N planes, one row per tile in each) filled tile by tile, in
/// parallel, from `src [B, F, C]`: `fill` gets a reader of the tile's sequence (`row(Some(t))`
/// is frame t, zeros past the clip or for `None`), the tile's first output frame `t0` and the
/// tile's row of each plane to write. Planes rather than a `[T, N, C]` buffer: the GEMMs then
/// read contiguous matrices (measured on F(4, 3): the six products of a paper training step, one
/// per task, at 143–147 against 133–135 GFLOP/s in isolation; the step 0.97×).
#[allow(unsafe_code)] // The buffer's slots are all written: see the SAFETY note.
fn per_tile<const N: usize, F>(src: &[f32], tiling: Tiling, c: usize, fill: F) -> FlexTensor
where
    F: for<'r> Fn(&'r dyn Fn(Option<usize>) -> &'r [f32], usize, [&mut [MaybeUninit<f32>]; N])
        + Sync,
{
    let (f, tiles) = (tiling.f, tiling.tiles());
    if tiles * c == 0 {
        return tensor(Vec::new(), &[N, tiles, c]);
    }
    let zero = vec![0.0f32; c];
    let mut buf = Unwritten::new(N * tiles * c);
    // One task per run of TILES_PER_TASK tiles, holding its rows of all N planes.
    let tasks = per_task::<N, _, _>(
        buf.slots()
            .chunks_mut(tiles * c)
            .map(|plane| plane.chunks_mut(TILES_PER_TASK * c))
            .collect(),
    );
    tasks.into_par_iter().enumerate().for_each(|(j, mut rows)| {
        for i in 0..rows[0].len() / c {
            let (seq, t0) = tiling.locate(j * TILES_PER_TASK + i);
            let row = |t: Option<usize>| -> &[f32] {
                match t.filter(|&t| t < f) {
                    Some(t) => &src[(seq * f + t) * c..(seq * f + t + 1) * c],
                    None => &zero,
                }
            };
            fill(
                &row,
                t0,
                rows.each_mut().map(|p| &mut p[i * c..(i + 1) * c]),
            );
        }
    });
    // SAFETY: the tasks cover every tile (each plane has `tiles` rows, cut into the same runs),
    // and `fill` (the variant's input or gradient transform) writes all C values of the tile's
    // row in each plane.
    tensor(unsafe { buf.assume_written() }, &[N, tiles, c])
}

/// The i-th pieces of the N planes' piece iterators together, one array per task, until a
/// plane runs out.
fn per_task<'a, const N: usize, T, I: Iterator<Item = &'a mut [T]>>(
    mut planes: Vec<I>,
) -> Vec<[&'a mut [T]; N]> {
    std::iter::from_fn(|| {
        let pieces: Option<Vec<_>> = planes.iter_mut().map(Iterator::next).collect();
        <[_; N]>::try_from(pieces?).ok()
    })
    .collect()
}

/// `y [B, F, Cout]` (plus `bias` if given) from the products `M [N, T, Cout]`: `Aᵀ M` per tile.
#[allow(unsafe_code)] // The buffer's slots are all written: see the SAFETY note.
fn output_transform<const M: usize, const N: usize>(
    m: &[f32],
    tiling: Tiling,
    cout: usize,
    bias: Option<&[f32]>,
    variant: &Variant<M, N>,
) -> Vec<f32> {
    let f = tiling.f;
    let tiles = tiling.tiles();
    let zero = vec![0.0f32; cout];
    let bias = bias.unwrap_or(&zero);
    let mut y = Unwritten::new(tiling.b * f * cout);
    y.slots()
        .par_chunks_mut(f * cout)
        .enumerate()
        .for_each(|(seq, ys)| {
            ys.par_chunks_mut(tiling.block() * cout)
                .enumerate()
                .for_each(|(q, block)| {
                    write_block(block, tiling, cout, bias, variant, |r| {
                        let n = tiling.index(seq, q, r);
                        std::array::from_fn(|l| {
                            &m[(l * tiles + n) * cout..(l * tiles + n + 1) * cout]
                        })
                    });
                });
        });
    // SAFETY: the blocks cover every frame of every sequence, and in each block the tiles
    // r = 0..d write rows r, r + d, r + 2d, … up to the block's end: every row, all Cout values.
    unsafe { y.assume_written() }
}

/// The output transform of one block (`block`: its frames' rows, `Cout` each): each of its
/// tiles r = 0..min(d, frames) writes rows r, r + d, …, r + (M − 1)·d (fewer at the clip's end)
/// from its N product rows `planes(r)`.
fn write_block<'m, const M: usize, const N: usize>(
    block: &mut [MaybeUninit<f32>],
    tiling: Tiling,
    cout: usize,
    bias: &[f32],
    variant: &Variant<M, N>,
    planes: impl Fn(usize) -> [&'m [f32]; N],
) {
    let d = tiling.d;
    for r in 0..d.min(block.len() / cout) {
        let mut rows = block.chunks_exact_mut(cout).skip(r).step_by(d);
        let outs: [Option<&mut [MaybeUninit<f32>]>; M] = std::array::from_fn(|_| rows.next());
        (variant.output)(&planes(r), outs, bias);
    }
}

/// F(4, 3)'s `Aᵀ` of one tile's six product rows into its (up to) four output rows, plus the
/// bias.
#[multiversion(targets("x86_64+avx2+fma"))]
fn write_tile(m: &[&[f32]; 6], outs: [Option<&mut [MaybeUninit<f32>]>; 4], bias: &[f32]) {
    let c = bias.len();
    // Every slice at length c, so that the loops run without bounds checks (and vectorise).
    let [m0, m1, m2, m3, m4, m5] = m.map(|plane| &plane[..c]);
    match outs {
        [Some(y0), Some(y1), Some(y2), Some(y3)] => {
            let (y0, y1, y2, y3) = (&mut y0[..c], &mut y1[..c], &mut y2[..c], &mut y3[..c]);
            for j in 0..c {
                let (p, s) = (m1[j] + m2[j], m1[j] - m2[j]);
                let (p2, s2) = (m3[j] + m4[j], m3[j] - m4[j]);
                y0[j].write(m0[j] + p + p2 + bias[j]);
                y1[j].write(s + 2.0 * s2 + bias[j]);
                y2[j].write(p + 4.0 * p2 + bias[j]);
                y3[j].write(s + 8.0 * s2 + m5[j] + bias[j]);
            }
        }
        partial => {
            for (i, out) in partial.into_iter().enumerate() {
                let Some(out) = out else { continue };
                for (j, v) in out.iter_mut().enumerate() {
                    let (p, s) = (m1[j] + m2[j], m1[j] - m2[j]);
                    let (p2, s2) = (m3[j] + m4[j], m3[j] - m4[j]);
                    v.write(
                        bias[j]
                            + match i {
                                0 => m0[j] + p + p2,
                                1 => s + 2.0 * s2,
                                2 => p + 4.0 * p2,
                                _ => s + 8.0 * s2 + m5[j],
                            },
                    );
                }
            }
        }
    }
}

/// F(6, 3)'s `Aᵀ` of one tile's eight product rows into its (up to) six output rows, plus the
/// bias: output i is `Σ (±1)^i (p or s)·2^(±i)` over the three pairs of planes (1, 2), (3, 4)
/// and (5, 6), plus plane 0 for i = 0 and plane 7 for i = 5.
#[multiversion(targets("x86_64+avx2+fma"))]
fn write_tile6(m: &[&[f32]; 8], outs: [Option<&mut [MaybeUninit<f32>]>; 6], bias: &[f32]) {
    let c = bias.len();
    let [m0, m1, m2, m3, m4, m5, m6, m7] = m.map(|plane| &plane[..c]);
    match outs {
        [Some(y0), Some(y1), Some(y2), Some(y3), Some(y4), Some(y5)] => {
            let (y0, y1, y2) = (&mut y0[..c], &mut y1[..c], &mut y2[..c]);
            let (y3, y4, y5) = (&mut y3[..c], &mut y4[..c], &mut y5[..c]);
            // Written out rather than through `outputs6`, so that the loop vectorises in this
            // version of the function (a closure call is not inlined into it).
            for j in 0..c {
                let (p1, s1) = (m1[j] + m2[j], m1[j] - m2[j]);
                let (p2, s2) = (m3[j] + m4[j], m3[j] - m4[j]);
                let (p3, s3) = (m5[j] + m6[j], m5[j] - m6[j]);
                y0[j].write(m0[j] + p1 + p2 + p3 + bias[j]);
                y1[j].write(s1 + 2.0 * s2 + 0.5 * s3 + bias[j]);
                y2[j].write(p1 + 4.0 * p2 + 0.25 * p3 + bias[j]);
                y3[j].write(s1 + 8.0 * s2 + 0.125 * s3 + bias[j]);
                y4[j].write(p1 + 16.0 * p2 + 0.0625 * p3 + bias[j]);
                y5[j].write(s1 + 32.0 * s2 + 0.03125 * s3 + m7[j] + bias[j]);
            }
        }
        partial => {
            for (i, out) in partial.into_iter().enumerate() {
                let Some(out) = out else { continue };
                for (j, v) in out[..c].iter_mut().enumerate() {
                    let planes = [m0[j], m1[j], m2[j], m3[j], m4[j], m5[j], m6[j], m7[j]];
                    v.write(outputs6(planes)[i] + bias[j]);
                }
            }
        }
    }
}

/// F(6, 3)'s six outputs of one channel from its eight products, before the bias (the sums of
/// [`write_tile6`]'s full path).
#[inline(always)]
fn outputs6([m0, m1, m2, m3, m4, m5, m6, m7]: [f32; 8]) -> [f32; 6] {
    let (p1, s1) = (m1 + m2, m1 - m2);
    let (p2, s2) = (m3 + m4, m3 - m4);
    let (p3, s3) = (m5 + m6, m5 - m6);
    [
        m0 + p1 + p2 + p3,
        s1 + 2.0 * s2 + 0.5 * s3,
        p1 + 4.0 * p2 + 0.25 * p3,
        s1 + 8.0 * s2 + 0.125 * s3,
        p1 + 16.0 * p2 + 0.0625 * p3,
        s1 + 32.0 * s2 + 0.03125 * s3 + m7,
    ]
}

/// `∂M [N, T, Cout]`: `A ∂y` per tile of `gy [B, F, Cout]` (frames past the end read as zero).
fn output_gradient_transform<const M: usize, const N: usize>(
    gy: &[f32],
    tiling: Tiling,
    c: usize,
    variant: &Variant<M, N>,
) -> FlexTensor {
    let d = tiling.d;
    let gradient = variant.gradient;
    per_tile::<N, _>(gy, tiling, c, |row, t0, out| {
        gradient(std::array::from_fn(|i| row(Some(t0 + i * d))), out);
    })
}

/// F(4, 3)'s `A` of one tile's four output-gradient rows into its row of each of `∂M`'s six
/// planes.
#[multiversion(targets("x86_64+avx2+fma"))]
fn gradient_tile(g: [&[f32]; 4], out: [&mut [MaybeUninit<f32>]; 6]) {
    let [g0, g1, g2, g3] = g;
    let c = g0.len();
    let (g1, g2, g3) = (&g1[..c], &g2[..c], &g3[..c]);
    let [o0, o1, o2, o3, o4, o5] = out.map(|plane| &mut plane[..c]);
    for j in 0..c {
        let (a0, a1, a2, a3) = (g0[j], g1[j], g2[j], g3[j]);
        let (even, odd) = (a0 + a2, a1 + a3);
        let (even4, odd2) = (a0 + 4.0 * a2, 2.0 * a1 + 8.0 * a3);
        o0[j].write(a0);
        o1[j].write(even + odd);
        o2[j].write(even - odd);
        o3[j].write(even4 + odd2);
        o4[j].write(even4 - odd2);
        o5[j].write(a3);
    }
}

/// F(6, 3)'s `A` of one tile's six output-gradient rows into its row of each of `∂M`'s eight
/// planes (the transpose of [`write_tile6`]'s sums).
#[multiversion(targets("x86_64+avx2+fma"))]
fn gradient_tile6(g: [&[f32]; 6], out: [&mut [MaybeUninit<f32>]; 8]) {
    let [g0, g1, g2, g3, g4, g5] = g;
    let c = g0.len();
    let (g1, g2, g3, g4, g5) = (&g1[..c], &g2[..c], &g3[..c], &g4[..c], &g5[..c]);
    let [o0, o1, o2, o3, o4, o5, o6, o7] = out.map(|plane| &mut plane[..c]);
    for j in 0..c {
        let (a0, a1, a2, a3, a4, a5) = (g0[j], g1[j], g2[j], g3[j], g4[j], g5[j]);
        let (even, odd) = (a0 + a2 + a4, a1 + a3 + a5);
        let (even2, odd2) = (a0 + 4.0 * a2 + 16.0 * a4, 2.0 * a1 + 8.0 * a3 + 32.0 * a5);
        let (even_half, odd_half) = (
            a0 + 0.25 * a2 + 0.0625 * a4,
            0.5 * a1 + 0.125 * a3 + 0.03125 * a5,
        );
        o0[j].write(a0);
        o1[j].write(even + odd);
        o2[j].write(even - odd);
        o3[j].write(even2 + odd2);
        o4[j].write(even2 - odd2);
        o5[j].write(even_half + odd_half);
        o6[j].write(even_half - odd_half);
        o7[j].write(a5);
    }
}

/// A convolution's output `[B, F, Cout]` and, if asked for, its input transform `V [N, T, Cin]`
/// (kept for ∂w).
pub(crate) struct Convolved {
    pub(crate) y: Vec<f32>,
    pub(crate) v: FlexTensor,
}

/// `y = conv(x) + bias` for `x [B, F, Cin]` and the weight `w [Cout, Cin, 3]` (any
/// non-negative strides), or with `transposed` the ∂x of such a convolution (`Cout → Cin`, taps
/// `W_{2−k}ᵀ`; `x` is then `∂y`, and `channels` are the pass's own `[Cout, Cin]`). `keep_v`: also
/// return the input transform `V` (a training forward's, for ∂w); otherwise `v` is empty.
///
/// Where the CPU has AVX2 and FMA, the convolution runs fused, a few blocks at a time
/// ([`convolve_fused`]); elsewhere as three passes over the whole batch ([`convolve_unfused`]).
/// The variant is the tiling's (`tiling.m`).
pub(crate) fn convolve(
    x: &[f32],
    w: &FlexTensor,
    transposed: bool,
    bias: Option<&[f32]>,
    tiling: Tiling,
    channels: [usize; 2],
    keep_v: bool,
) -> Convolved {
    match tiling.m {
        4 => convolve_as(&F4, x, w, transposed, bias, tiling, channels, keep_v),
        6 => convolve_as(&F6, x, w, transposed, bias, tiling, channels, keep_v),
        m => unreachable!("winograd: no variant F({m}, 3)"),
    }
}

/// [`convolve`] by the variant F(M, 3).
#[allow(clippy::too_many_arguments)] // `convolve`'s arguments and the variant.
fn convolve_as<const M: usize, const N: usize>(
    variant: &Variant<M, N>,
    x: &[f32],
    w: &FlexTensor,
    transposed: bool,
    bias: Option<&[f32]>,
    tiling: Tiling,
    channels: [usize; 2],
    keep_v: bool,
) -> Convolved {
    let [cin, cout] = channels;
    let frames = tiling.b * tiling.f;
    if panel_gemm::available() && frames >= FUSED_FROM_FRAMES && cin > 0 && cout > 0 {
        let planes = packed_weight(w, transposed, &variant.g);
        let target = variant.fused_tiles;
        return convolve_fused(x, &planes, bias, tiling, channels, keep_v, target, variant);
    }
    let u = if transposed {
        weight_transform_transposed(w, &variant.g)
    } else {
        weight_transform(w, &variant.g)
    };
    convolve_unfused(x, u, bias, tiling, channels, keep_v, variant)
}

/// The three passes over the whole batch: input transform, the N GEMMs, output transform.
fn convolve_unfused<const M: usize, const N: usize>(
    x: &[f32],
    u: FlexTensor,
    bias: Option<&[f32]>,
    tiling: Tiling,
    [cin, cout]: [usize; 2],
    keep_v: bool,
    variant: &Variant<M, N>,
) -> Convolved {
    assert_eq!(
        tiling.m, M,
        "convolve_unfused: the tiling of another variant"
    );
    let v = input_transform(x, tiling, cin, variant);
    // The N GEMMs `M_l = V_l U_l`, `[N, T, Cout]` (`matmul` returns it contiguous).
    let m = matmul(v.clone(), u);
    let y = output_transform(values(&m), tiling, cout, bias, variant);
    Convolved {
        y,
        v: if keep_v {
            v
        } else {
            tensor(Vec::new(), &[N, 0, cin])
        },
    }
}

/// From this many frames (B·F) a convolution runs fused
/// (`conv_k3::WINOGRAD_FUSED_FROM_FRAMES`, where F(6, 3) may be picked too; it was 512 F(4, 3)
/// tiles, the same at d = 1 and 128 frames, a little earlier at large dilations, whose part-empty
/// tiles count more). Below, the fixed costs of the fused path (the packed weight planes, the
/// runs' uneven split between the threads) outweigh what it saves. Measured on F(4, 3) (`conv_k3` forward and backward in a loop, medians of 30–300): at
/// 8 × 128 frames of width 256 a convolution's forward and ∂x took 1.12× the unfused time, at
/// the fast preset's 11 × 96 frames of width 128 (d = 2) 1.05×; at 16 × 128 frames (width 256)
/// 0.96×, at 32 × 96 (width 128) 0.95×, at the paper's 64 × 128 0.88×.
const FUSED_FROM_FRAMES: usize = super::conv_k3::WINOGRAD_FUSED_FROM_FRAMES;

/// The N transformed weight planes of `w [Cout, Cin, 3]` (filter transform `g`) packed for
/// [`panel_gemm`]: the forward's `B_l [Cin, Cout]` (the planes of [`weight_transform`]) or,
/// `transposed`, the ∂x's `B'_l [Cout, Cin]` ([`weight_transform_transposed`]), copied panel by
/// panel (one task per panel of 16 columns, writing it in all N planes) from
/// [`transform_rows`]'s `[Cout, N, Cin]`.
fn packed_weight<const N: usize>(
    w: &FlexTensor,
    transposed: bool,
    g: &[[f64; 3]; N],
) -> Vec<panel_gemm::PackedB> {
    use panel_gemm::NR;
    let [cout, cin] = weight_dims(w);
    let rows = transform_rows(w, transposed, g);
    let rows = values(&rows);
    let (k, n) = if transposed { (cout, cin) } else { (cin, cout) };
    let panels = n.div_ceil(NR);
    let mut planes: Vec<Vec<f32>> = (0..N).map(|_| vec![0.0; panels * k * NR]).collect();
    let tasks = per_task::<N, _, _>(
        planes
            .iter_mut()
            .map(|p| p.chunks_mut((k * NR).max(1)))
            .collect(),
    );
    // Row l of output channel o: `[Cin]` values.
    let row = |o: usize, l: usize| &rows[(o * N + l) * cin..(o * N + l + 1) * cin];
    tasks.into_par_iter().enumerate().for_each(|(p, mut outs)| {
        let c0 = p * NR;
        let width = NR.min(n - c0);
        for (l, out) in outs.iter_mut().enumerate() {
            if transposed {
                // Panel row o holds columns c0.. of plane row (o, l): a contiguous copy.
                for (o, dst) in out.chunks_exact_mut(NR).enumerate() {
                    dst[..width].copy_from_slice(&row(o, l)[c0..c0 + width]);
                }
            } else {
                // Column j is output channel c0 + j: plane row (c0 + j, l) read down the panel.
                for j in 0..width {
                    for (dst, &v) in out.chunks_exact_mut(NR).zip(row(c0 + j, l)) {
                        dst[j] = v;
                    }
                }
            }
        }
    });
    planes
        .into_iter()
        .map(|d| panel_gemm::PackedB::from_panels(k, n, d))
        .collect()
}

/// A task of the fused convolution: `blocks` whole blocks from block `q` of sequence `seq`,
/// holding tiles `first..first + tiles` and `rows` consecutive output rows (frames).
#[derive(Clone, Copy, Debug)]
struct Run {
    seq: usize,
    q: usize,
    blocks: usize,
    first: usize,
    tiles: usize,
    rows: usize,
}

impl Run {
    /// The run's blocks in order: `(seq, q, frames in the block, tiles in the block)`.
    fn blocks(self, tiling: Tiling) -> impl Iterator<Item = (usize, usize, usize, usize)> {
        let (f, block, d) = (tiling.f, tiling.block(), tiling.d);
        let (mut seq, mut q) = (self.seq, self.q);
        (0..self.blocks).map(move |_| {
            let frames = block.min(f - q * block);
            let here = (seq, q, frames, d.min(frames));
            q += 1;
            if q * block >= f {
                (seq, q) = (seq + 1, 0);
            }
            here
        })
    }
}

/// The convolution's blocks, in order, cut into runs of at least `target` tiles (the last may
/// hold fewer).
fn runs(tiling: Tiling, target: usize) -> Vec<Run> {
    let (f, block, d) = (tiling.f, tiling.block(), tiling.d);
    let mut out = Vec::new();
    let mut current: Option<Run> = None;
    for seq in 0..tiling.b {
        for q in 0..f.div_ceil(block) {
            let frames = block.min(f - q * block);
            let tiles = d.min(frames);
            let run = current.get_or_insert(Run {
                seq,
                q,
                blocks: 0,
                first: tiling.index(seq, q, 0),
                tiles: 0,
                rows: 0,
            });
            run.blocks += 1;
            run.tiles += tiles;
            run.rows += frames;
            if run.tiles >= target {
                out.extend(current.take());
            }
        }
    }
    out.extend(current);
    out
}

/// `v` at least `len` long (new values zero).
fn grow(v: &mut Vec<f32>, len: usize) {
    if v.len() < len {
        v.resize(len, 0.0);
    }
}

/// Cuts `slots` into consecutive pieces of the given lengths (which must sum to its length).
fn cut<T>(mut slots: &mut [T], lengths: impl Iterator<Item = usize>) -> Vec<&mut [T]> {
    let mut pieces = Vec::new();
    for len in lengths {
        let (piece, rest) = std::mem::take(&mut slots).split_at_mut(len);
        pieces.push(piece);
        slots = rest;
    }
    debug_assert!(slots.is_empty());
    pieces
}

/// A thread's scratch for the fused convolution's runs, kept from run to run and call to call
/// (it only grows), so that steady training allocates and zeroes nothing here.
#[derive(Default)]
struct Scratch {
    /// Room for the run's transformed rows, `[N][tiles][Cin]` in its spare capacity (unless
    /// they go to the kept `V`); its length stays 0.
    plain: Vec<f32>,
    /// One plane of them packed, `[panels][Cin][MR]`.
    packed: Vec<f32>,
    /// The products, `[N][panels · MR][ldc]`.
    m: Vec<f32>,
}

/// [`convolve`] fused: per run of about `target` tiles (one task each), the input transform
/// of its tiles, each plane packed and multiplied by the packed weight plane, and the output
/// transform of the products, all while the run's data is in the core's cache. The weight
/// planes are packed once, and the products never leave the task's scratch.
#[allow(unsafe_code)] // The outputs' slots are all written: see the SAFETY notes.
#[allow(clippy::too_many_arguments)] // The convolution's operands, its shape and the variant.
fn convolve_fused<const M: usize, const N: usize>(
    x: &[f32],
    planes: &[panel_gemm::PackedB],
    bias: Option<&[f32]>,
    tiling: Tiling,
    [cin, cout]: [usize; 2],
    keep_v: bool,
    target: usize,
    variant: &Variant<M, N>,
) -> Convolved {
    use panel_gemm::MR;
    assert!(
        planes.len() == N && planes.iter().all(|p| p.shape() == [cin, cout]),
        "convolve_fused: N [Cin, Cout] weight planes"
    );
    assert_eq!(tiling.m, M, "convolve_fused: the tiling of another variant");
    let (f, d) = (tiling.f, tiling.d);
    let tiles = tiling.tiles();
    let zero = vec![0.0f32; cin.max(cout)];
    let bias = bias.unwrap_or(&zero[..cout]);
    let ldc = planes[0].padded_cols();
    let runs = runs(tiling, target);
    let cap = runs.iter().map(|r| r.tiles).max().unwrap_or(0);
    let cap_rows = cap.div_ceil(MR) * MR;
    let mut y = Unwritten::new(tiling.b * f * cout);
    let ys = cut(y.slots(), runs.iter().map(|r| r.rows * cout));
    let mut kept = Unwritten::new(if keep_v { N * tiles * cin } else { 0 });
    // Each run's rows of the N kept planes (none when V is not kept).
    let mut vs: Vec<Option<[&mut [MaybeUninit<f32>]; N]>> = if keep_v {
        let per_plane = kept
            .slots()
            .chunks_mut(tiles * cin)
            .map(|plane| cut(plane, runs.iter().map(|r| r.tiles * cin)).into_iter())
            .collect();
        per_task::<N, _, _>(per_plane)
            .into_iter()
            .map(Some)
            .collect()
    } else {
        runs.iter().map(|_| None).collect()
    };
    // Every run writes its rows of the kept planes (the SAFETY note below relies on it).
    assert_eq!(
        vs.len(),
        runs.len(),
        "convolve_fused: a run without its kept rows"
    );
    thread_local! {
        static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::default();
    }
    runs.par_iter()
        .zip(ys)
        .zip(vs.par_iter_mut())
        .for_each(|((run, ys), kept_rows)| {
            SCRATCH.with_borrow_mut(|s| {
                if !keep_v {
                    s.plain.reserve(N * cap * cin);
                }
                grow(&mut s.packed, cap_rows * cin);
                grow(&mut s.m, N * cap_rows * ldc);
                let n = run.tiles;
                // 1. The input transform of the run's tiles, into the kept planes or the scratch.
                let mut local: [&mut [MaybeUninit<f32>]; N] = match kept_rows.take() {
                    Some(rows) => rows,
                    None => {
                        let plain = &mut s.plain.spare_capacity_mut()[..N * n * cin];
                        let mut it = plain.chunks_mut(n * cin);
                        std::array::from_fn(|_| it.next().unwrap_or_default())
                    }
                };
                for (seq, q, _, here) in run.blocks(tiling) {
                    for r in 0..here {
                        let local_tile = tiling.index(seq, q, r) - run.first;
                        let t0 = q * tiling.block() + r;
                        let row = |t: Option<usize>| -> &[f32] {
                            match t.filter(|&t| t < f) {
                                Some(t) => &x[(seq * f + t) * cin..(seq * f + t + 1) * cin],
                                None => &zero[..cin],
                            }
                        };
                        let rows: [&[f32]; N] =
                            std::array::from_fn(|l| row((t0 + l * d).checked_sub(d)));
                        (variant.input)(
                            rows,
                            local
                                .each_mut()
                                .map(|p| &mut p[local_tile * cin..(local_tile + 1) * cin]),
                        );
                    }
                }
                // SAFETY: the loop above wrote every tile of the run (each block's `here` tiles,
                // local indices 0..n), all Cin values of each plane's row.
                let v: [&mut [f32]; N] = local.map(|p| unsafe { assume_written_mut(p) });
                // 2. Per plane: pack the run's rows, then the product into the scratch.
                let panels = n.div_ceil(MR);
                for (l, plane) in v.iter().enumerate() {
                    let packed = &mut s.packed[..panels * cin * MR];
                    for (p, out) in packed.chunks_exact_mut(cin * MR).enumerate() {
                        let count = MR.min(n - p * MR);
                        let rows: [&[f32]; MR] = std::array::from_fn(|i| {
                            let t = (p * MR + i).min(n - 1);
                            &plane[t * cin..(t + 1) * cin]
                        });
                        panel_gemm::pack_rows(&rows[..count], cin, out);
                    }
                    let m = &mut s.m[l * cap_rows * ldc..(l + 1) * cap_rows * ldc];
                    panel_gemm::multiply(packed, panels, &planes[l], m, ldc);
                }
                // 3. The output transform of the run's blocks.
                let m = &s.m;
                let mut rest = ys;
                for (seq, q, frames, _) in run.blocks(tiling) {
                    let (block, tail) = std::mem::take(&mut rest).split_at_mut(frames * cout);
                    rest = tail;
                    write_block(block, tiling, cout, bias, variant, |r| {
                        let local_tile = tiling.index(seq, q, r) - run.first;
                        std::array::from_fn(|l| {
                            let at = (l * cap_rows + local_tile) * ldc;
                            &m[at..at + cout]
                        })
                    });
                }
            })
        });
    // SAFETY: the runs cover every block of every sequence once; each run's output transform
    // wrote every row of its blocks (tiles r = 0..d write rows r, r + d, … of a block), all
    // Cout values; with `keep_v`, each run's input transform wrote all its tiles' rows of the
    // N planes, and the runs cover all tiles.
    let y = unsafe { y.assume_written() };
    let v = if keep_v {
        tensor(unsafe { kept.assume_written() }, &[N, tiles, cin])
    } else {
        tensor(Vec::new(), &[N, 0, cin])
    };
    Convolved { y, v }
}

/// `∂w [Cout, Cin, 3]` from the saved input transform `V [N, T, Cin]` and `gy [B, F, Cout]`,
/// by the tiling's variant (the forward's).
pub(crate) fn weight_gradient(
    v: &FlexTensor,
    gy: &[f32],
    tiling: Tiling,
    channels: [usize; 2],
) -> Vec<f32> {
    match tiling.m {
        4 => weight_gradient_as(&F4, v, gy, tiling, channels),
        6 => weight_gradient_as(&F6, v, gy, tiling, channels),
        m => unreachable!("winograd: no variant F({m}, 3)"),
    }
}

/// [`weight_gradient`] by the variant F(M, 3).
fn weight_gradient_as<const M: usize, const N: usize>(
    variant: &Variant<M, N>,
    v: &FlexTensor,
    gy: &[f32],
    tiling: Tiling,
    [cin, cout]: [usize; 2],
) -> Vec<f32> {
    assert!(
        v.layout().shape()[0] == N && tiling.m == M,
        "weight_gradient: V or tiling of another variant"
    );
    let tiles = tiling.tiles();
    let gm = output_gradient_transform(gy, tiling, cout, variant);
    // ∂Uᵀ_l = ∂M_lᵀ V_l, `[N, Cout, Cin]`, so that each ∂w row below reads it in order.
    let gm_t = view(
        &gm,
        &[N, cout, tiles],
        &[(tiles * cout) as isize, 1, cout as isize],
        0,
    );
    let du_t = matmul(gm_t, v.clone());
    let du_t = values(&du_t);
    let mut gw = vec![0.0f32; cout * cin * 3];
    gw.par_chunks_mut(cin * 3).enumerate().for_each(|(o, row)| {
        let plane = |l: usize| &du_t[(l * cout + o) * cin..(l * cout + o + 1) * cin];
        let planes: [&[f32]; N] = std::array::from_fn(plane);
        for (i, taps) in row.chunks_exact_mut(3).enumerate() {
            for (k, tap) in taps.iter_mut().enumerate() {
                let sum: f64 = (0..N)
                    .map(|l| variant.g[l][k] * f64::from(planes[l][i]))
                    .sum();
                *tap = sum as f32;
            }
        }
    });
    gw
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every output frame of every sequence belongs to exactly one tile, whatever the length,
    /// dilation and variant, and no tile is empty.
    #[test]
    fn tiles_cover_each_frame_once() {
        for m in [4, 6] {
            for (b, f, d) in [
                (1, 1, 1),
                (2, 37, 1),
                (1, 96, 10),
                (3, 7, 10),
                (2, 128, 20),
                (1, 41, 4),
                (2, 128, 1),
            ] {
                let tiling = Tiling { b, f, d, m };
                let mut hits = vec![0u32; b * f];
                for n in 0..tiling.tiles() {
                    let (seq, t0) = tiling.locate(n);
                    assert!(
                        seq < b && t0 < f,
                        "tile {n} of {tiling:?} starts past the clip"
                    );
                    for i in 0..m {
                        if t0 + i * d < f {
                            hits[seq * f + t0 + i * d] += 1;
                        }
                    }
                }
                assert!(hits.iter().all(|&h| h == 1), "{tiling:?}: {hits:?}");
            }
        }
    }

    /// The three transforms of a variant compose to the 3-tap filter on one tile:
    /// `Aᵀ[(G g) ⊙ (Bᵀ x)] = [Σ_k g_k x_{i+k}]_i`, with one channel in and out, for a clip of
    /// 1..=M frames (one tile, part empty below M: the output transform's partial path).
    fn check_one_tile<const M: usize, const N: usize>(variant: &Variant<M, N>) {
        let taps = [0.5f32, -0.25, 1.5];
        for f in 1..=M {
            let frames: Vec<f32> = (0..f)
                .map(|i| [-1.2f32, 2.0, 0.7, -0.4][i % 4] + i as f32 * 0.3)
                .collect();
            // The tile's N inputs are frames −1..=M: the ends (and frames past f) are padding.
            let tiling = Tiling {
                b: 1,
                f,
                d: 1,
                m: M,
            };
            assert_eq!(tiling.tiles(), 1);
            let v = input_transform(&frames, tiling, 1, variant);
            let u = weight_transform(&tensor(taps.to_vec(), &[1, 1, 3]), &variant.g);
            let m = matmul(v.clone(), u);
            let y = output_transform(values(&m), tiling, 1, Some(&[0.125]), variant);
            let mut padded = vec![0.0f32];
            padded.extend(&frames);
            padded.push(0.0);
            assert_eq!(y.len(), f);
            for (i, got) in y.iter().enumerate() {
                let want: f32 = 0.125 + (0..3).map(|k| taps[k] * padded[i + k]).sum::<f32>();
                assert!(
                    (got - want).abs() < 4e-6,
                    "F({M}, 3), {f} frames, output {i}: {got} vs {want}"
                );
            }
            // ∂w of the same tile: `Σ_i ∂y_i x_{i+k}` for tap k.
            let gy: Vec<f32> = (0..f).map(|i| 0.25 - 0.1 * i as f32).collect();
            let gw = weight_gradient_as(variant, &v, &gy, tiling, [1, 1]);
            for (k, got) in gw.iter().enumerate() {
                let want: f32 = (0..f).map(|i| gy[i] * padded[i + k]).sum();
                assert!(
                    (got - want).abs() < 4e-6,
                    "F({M}, 3), {f} frames, dw tap {k}: {got} vs {want}"
                );
            }
        }
    }

    #[test]
    fn transforms_compose_to_the_convolution() {
        check_one_tile(&F4);
        check_one_tile(&F6);
    }

    /// The fused convolution against the three whole-batch passes: many runs (a few tiles
    /// each), dilations whose blocks end part empty and short last blocks, channel counts that
    /// fill neither a panel's 6 rows nor its 16 columns, forward and transposed weights, with
    /// and without the kept `V` (which must be the same buffer, value for value).
    fn check_fused<const M: usize, const N: usize>(variant: &Variant<M, N>) {
        let value = |i: usize, scale: f32| ((i * 7919 % 101) as f32 / 50.0 - 1.0) * scale;
        for (b, f, d, cin, cout, target) in [
            (3, 37, 1, 13, 21, 7),
            (2, 96, 5, 8, 17, 4),
            (4, 20, 10, 5, 3, 1),
            (1, 9, 2, 16, 32, 1000),
        ] {
            let tiling = Tiling { b, f, d, m: M };
            let x: Vec<f32> = (0..b * f * cin).map(|i| value(i, 1.0)).collect();
            let gy: Vec<f32> = (0..b * f * cout).map(|i| value(i + 3, 0.5)).collect();
            let w = tensor(
                (0..cout * cin * 3).map(|i| value(i + 11, 0.3)).collect(),
                &[cout, cin, 3],
            );
            let bias: Vec<f32> = (0..cout).map(|i| value(i, 0.1)).collect();
            let case = format!("F({M}, 3) B={b} F={f} d={d} Cin={cin} Cout={cout} target={target}");
            let close = |got: &[f32], want: &[f32], what: &str| {
                assert_eq!(got.len(), want.len(), "{case} {what}: length");
                let scale = want.iter().fold(0f32, |m, v| m.max(v.abs()));
                for (j, (g, w)) in got.iter().zip(want).enumerate() {
                    assert!(
                        (g - w).abs() <= 1e-5 * scale,
                        "{case} {what}[{j}]: {g} vs {w}"
                    );
                }
            };
            let planes = packed_weight(&w, false, &variant.g);
            let fused = convolve_fused(
                &x,
                &planes,
                Some(&bias),
                tiling,
                [cin, cout],
                true,
                target,
                variant,
            );
            let plain = convolve_unfused(
                &x,
                weight_transform(&w, &variant.g),
                Some(&bias),
                tiling,
                [cin, cout],
                true,
                variant,
            );
            close(&fused.y, &plain.y, "y");
            assert_eq!(values(&fused.v), values(&plain.v), "{case}: the kept V");
            let planes = packed_weight(&w, true, &variant.g);
            let fused = convolve_fused(
                &gy,
                &planes,
                None,
                tiling,
                [cout, cin],
                false,
                target,
                variant,
            );
            let plain = convolve_unfused(
                &gy,
                weight_transform_transposed(&w, &variant.g),
                None,
                tiling,
                [cout, cin],
                false,
                variant,
            );
            close(&fused.y, &plain.y, "dx");
            assert_eq!(
                fused.v.layout().num_elements(),
                0,
                "{case}: no V kept for a dx"
            );
        }
    }

    #[test]
    fn fused_matches_the_three_passes() {
        if !panel_gemm::available() {
            eprintln!("skipped: this CPU has no AVX2/FMA, so the fused path never runs");
            return;
        }
        check_fused(&F4);
        check_fused(&F6);
    }
}
