//! Temporal convolution, kernel 3, stride 1, dilation `d`, `d` zero frames of padding on each
//! side, on channels-last tensors: `x [B, F, Cin]` → `y [B, F, Cout]`, with the weight in
//! PyTorch/Burn layout `[Cout, Cin, 3]` (tap k reads frame t + (k − 1)·d) and bias `[Cout]`:
//! `y[t,o] = bias[o] + Σ_{k,i} w[o,i,k] · x[t+(k−1)·d,i]`.
//!
//! The Flex path has two [`Algorithm`]s, picked by shape ([`Algorithm::for_shape`]):
//!
//! **im2col.** The input is copied once into a zero-padded `[B, F+2d, Cin]` buffer. With d = 1,
//! row t of the im2col matrix `[x[t−1] | x[t] | x[t+1]]` is then the contiguous slice starting at
//! padded row t, so a strided view with row stride Cin (rows overlap) *is* the im2col matrix and
//! goes straight into the GEMM with the weight as `[3·Cin, Cout]`. The backward pass reuses the
//! trick: the padded output gradient viewed the same way gives ∂x with the flipped, transposed
//! weight, and the padded input viewed as one `[B·(F+2)−2, 3·Cin]` matrix gives ∂w in a single
//! GEMM (the rows that straddle two sequences meet zero gradient rows, so they add nothing).
//! With d > 1 the three taps of a row are not adjacent, so the im2col matrix `[B·F, 3·Cin]` is
//! copied out (in parallel, once, and kept for ∂w) and the same single GEMMs run on it: one
//! GEMM with K = 3·Cin instead of three with K = Cin and the adds between them.
//!
//! **Winograd F(4, 3) or F(6, 3)** (`kernels/winograd.rs`): the same products with half (or four
//! ninths of) the multiplies, in all three passes, for the large shapes where the GEMMs dominate.

use burn::prelude::*;
use burn::tensor::module::conv1d;
use burn::tensor::ops::ConvOptions;

/// `y = conv1d(x, weight, bias)` with kernel 3 and "same" zero padding, channels last.
/// `x [B, F, Cin]`, `weight [Cout, Cin, 3]`, `bias [Cout]` → `[B, F, Cout]` (contiguous).
///
/// # Panics
/// If the shapes do not fit together (a caller bug).
pub fn conv_k3(x: Tensor<3>, weight: Tensor<3>, bias: Tensor<1>) -> Tensor<3> {
    conv_k3_dilated(x, weight, bias, 1)
}

/// [`conv_k3`] with dilation `d ≥ 1` (`d` zero frames of padding each side, so the length is
/// kept): `y[t] = bias + Σ_k W_k · x[t + (k − 1)·d]`, by the faster [`Algorithm`] for the shape.
///
/// # Panics
/// If the shapes do not fit together or `d` is 0 (caller bugs).
pub fn conv_k3_dilated(x: Tensor<3>, weight: Tensor<3>, bias: Tensor<1>, d: usize) -> Tensor<3> {
    let [b, f, _] = x.dims();
    let algorithm = Algorithm::for_shape(b, f, d);
    conv_k3_dilated_with(x, weight, bias, d, algorithm)
}

/// How the Flex path computes the convolution (other backends run [`conv_k3_dilated_reference`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Algorithm {
    /// im2col: one GEMM with K = 3·Cin over all B·F rows.
    Im2col,
    /// Winograd F(4, 3) or F(6, 3), whichever multiplies less ([`winograd_tile`];
    /// `kernels/winograd.rs`): six GEMMs with K = Cin over a quarter of the rows each, or eight
    /// over a sixth (more where the dilation leaves tiles part empty, [`winograd_work`]), plus
    /// transforms that read and write the input and output once more.
    Winograd,
}

impl Algorithm {
    /// The faster algorithm for `batch` sequences of `frames` frames at dilation `d`: Winograd
    /// from 512 rows (B·F) when its tiles do at most 0.75× im2col's multiplies. Measured with
    /// criterion (`cargo bench --bench main -- conv_k3`, glibc told to keep freed memory, see
    /// `benches/benchmarks/conv_k3.rs`): at the paper's training shape (8,192 rows, 256 → 256)
    /// Winograd's forward takes 0.73× im2col's and forward + backward 0.78×; at the fast
    /// preset's (1,056 rows, 128 → 128, d = 2) forward + backward 0.56–0.79×; on one 128-frame
    /// sampling sequence (128 rows) its forward is 1.3× slower (six GEMMs of 32 rows). The
    /// 512 sits between the measured sizes.
    pub fn for_shape(batch: usize, frames: usize, d: usize) -> Self {
        if batch * frames >= 512 && winograd_work(batch, frames, d) <= 0.75 {
            Self::Winograd
        } else {
            Self::Im2col
        }
    }
}

/// Winograd F(m, 3)'s tiles for one sequence of `frames` frames at dilation `d`: blocks of
/// m·d frames hold d tiles each (one per residue of t mod d), a short last block one per frame
/// it has (up to d).
pub fn winograd_tiles(frames: usize, d: usize, m: usize) -> usize {
    let block = m * d;
    let full = frames / block;
    full * d + d.min(frames % block)
}

/// F(m, 3)'s multiplies over im2col's for one sequence: `(m + 2)·tiles / (3·frames)`.
fn work_of(frames: usize, d: usize, m: usize) -> f64 {
    ((m + 2) * winograd_tiles(frames, d, m)) as f64 / (3 * frames.max(1)) as f64
}

/// From this many frames (B·F) a Winograd convolution runs fused on a CPU with AVX2 and FMA
/// (`winograd::convolve_fused`), and may take F(6, 3) ([`winograd_tile`]: by the shape alone, so
/// a CPU without AVX2 runs such a shape's F(6, 3) unfused, a case not measured).
pub(crate) const WINOGRAD_FUSED_FROM_FRAMES: usize = 2048;

/// The outputs per tile of the Winograd variant for `batch` sequences of `frames` frames at
/// dilation `d`: 6 (F(6, 3), 8 products per 6 outputs) from [`WINOGRAD_FUSED_FROM_FRAMES`]
/// frames where it multiplies less, otherwise 4 (F(4, 3), 6 per 4; its rounding is a little
/// smaller). At the paper's 64 × 128 frames, d = 1, F(6, 3)'s 22 tiles a sequence (the last
/// holds 2 frames) do 0.458 of im2col's multiplies against F(4, 3)'s 0.5, and its training
/// step took 0.988–0.991× F(4, 3)'s (`profile_step` alternating the two every step, runs of 24
/// tiles, 29 and 39 pairs).
/// Below the threshold the whole-batch passes' smaller GEMMs lose it: at the fast preset's
/// 11 × 96 frames (d = 2, 5, 10) F(6, 3) where it multiplies less took 1.043× (299 pairs). The
/// choice depends on the shape alone, not on the CPU.
pub fn winograd_tile(batch: usize, frames: usize, d: usize) -> usize {
    let large = batch * frames >= WINOGRAD_FUSED_FROM_FRAMES;
    if large && work_of(frames, d, 6) < work_of(frames, d, 4) {
        6
    } else {
        4
    }
}

/// Winograd's multiplies over im2col's for one sequence, by the variant [`winograd_tile`]
/// picks: 0.5 where F(4, 3)'s 4d divides the length, 4/9 where F(6, 3)'s 6d does, more when the
/// last block's tiles are part empty (0.625 at 96 frames with d = 10 on F(4, 3)), above 1 for a
/// clip shorter than 2d.
pub fn winograd_work(batch: usize, frames: usize, d: usize) -> f64 {
    work_of(frames, d, winograd_tile(batch, frames, d))
}

/// [`conv_k3_dilated`] by the given algorithm (the choice changes rounding, not the result).
///
/// # Panics
/// If the shapes do not fit together or `d` is 0 (caller bugs).
pub fn conv_k3_dilated_with(
    x: Tensor<3>,
    weight: Tensor<3>,
    bias: Tensor<1>,
    d: usize,
    algorithm: Algorithm,
) -> Tensor<3> {
    let [_, _, cin] = x.dims();
    let [_, w_cin, k] = weight.dims();
    assert!(
        w_cin == cin && k == 3 && d >= 1,
        "conv_k3: weight {:?} for {cin} input channels, dilation {d}",
        weight.dims()
    );
    #[cfg(feature = "flex")]
    if let Some(y) = fast::conv_k3(&x, &weight, &bias, d, algorithm) {
        return y;
    }
    #[cfg(not(feature = "flex"))]
    let _ = algorithm;
    conv_k3_dilated_reference(x, weight, bias, d)
}

/// `weight [Cout, Cin, K]` with the same values, stored as a contiguous `[K, Cin, Cout]` buffer
/// seen through a transposed view: for the Flex path without autodiff (sampling), that buffer
/// is im2col's GEMM operand as it lies (for K = 1 the 1×1 convolution's matrix `[Cin, Cout]`,
/// see `channels_last::conv1_matrix`), so a network prepared once this way
/// (`UNet::prepared_for_inference`) skips a re-layout per convolution and step. Every other
/// consumer sees an ordinary `[Cout, Cin, 3]` tensor (Winograd's weight transforms read it
/// through its strides; im2col with autodiff copies it back).
pub fn inference_layout(weight: Tensor<3>) -> Tensor<3> {
    let device = weight.device();
    let k_major = Tensor::<3>::from_data(weight.permute([2, 1, 0]).into_data(), &device);
    k_major.permute([2, 1, 0])
}

/// The same convolution with Burn's generic `conv1d` (channels first inside); the fallback for
/// other backends and the oracle of the tests.
pub fn conv_k3_reference(x: Tensor<3>, weight: Tensor<3>, bias: Tensor<1>) -> Tensor<3> {
    conv_k3_dilated_reference(x, weight, bias, 1)
}

/// [`conv_k3_reference`] with dilation `d`.
pub fn conv_k3_dilated_reference(
    x: Tensor<3>,
    weight: Tensor<3>,
    bias: Tensor<1>,
    d: usize,
) -> Tensor<3> {
    let options = ConvOptions::new([1], [d], [d], 1);
    conv1d(x.swap_dims(1, 2), weight, Some(bias), options).swap_dims(1, 2)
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

    use crate::kernels::bridge::{self, Placement};
    use crate::kernels::flex_buf::{
        add_rows, column_sums, contiguous, im2col_k3, pad_time, reshape, tensor, values, view,
    };
    use crate::kernels::gemm::matmul;
    use crate::kernels::winograd::{self, Tiling};

    /// The fast path, or None if the tensors are not all on Flex.
    pub(super) fn conv_k3(
        x: &Tensor<3>,
        weight: &Tensor<3>,
        bias: &Tensor<1>,
        d: usize,
        algorithm: Algorithm,
    ) -> Option<Tensor<3>> {
        let inputs = [bridge::peek(x), bridge::peek(weight), bridge::peek(bias)];
        match bridge::placement(&inputs) {
            Placement::Flex => {
                let [x, w, b] = inputs.map(bridge::into_flex);
                Some(bridge::from_flex(match algorithm {
                    Algorithm::Im2col => infer_im2col(x, w, b, d),
                    Algorithm::Winograd => forward(x, w, b, d, algorithm, false).y,
                }))
            }
            Placement::FlexAutodiff => {
                let [x, w, b] = inputs.map(bridge::into_ad);
                Some(bridge::from_ad(autodiff(x, w, b, d, algorithm)))
            }
            Placement::Other => None,
        }
    }

    /// Sizes of one convolution.
    #[derive(Clone, Copy, Debug)]
    struct Dims {
        b: usize,
        f: usize,
        cin: usize,
        cout: usize,
        /// Dilation (and padding each side).
        d: usize,
    }

    /// What the backward pass needs.
    #[derive(Clone, Debug)]
    enum Saved {
        Im2col(Im2colSaved),
        Winograd(WinogradSaved),
    }

    /// What im2col's backward pass needs.
    #[derive(Clone, Debug)]
    struct Im2colSaved {
        dims: Dims,
        /// d = 1: the zero-padded input `[B, F+2, Cin]`; d > 1: the im2col matrix
        /// `[B·F, 3·Cin]` (row `b·F + t` = padded rows t, t+d, t+2d).
        cols: FlexTensor,
        /// The weight as a GEMM operand `[3·Cin, Cout]`, row `k·Cin + i`.
        wcat: FlexTensor,
    }

    /// What Winograd's backward pass needs.
    #[derive(Clone, Debug)]
    struct WinogradSaved {
        dims: Dims,
        /// The forward's tiling, whose variant the backward's ∂x and ∂w must use too.
        tiling: Tiling,
        /// The input's transform `[m + 2, T, Cin]` of the tiling's variant F(m, 3) (for ∂w;
        /// empty where no backward follows).
        v: FlexTensor,
        /// The weight `[Cout, Cin, 3]` (for ∂x).
        w: FlexTensor,
    }

    struct Forward {
        y: FlexTensor,
        saved: Saved,
    }

    /// `keep`: whether a backward pass will follow (Winograd then keeps its input transform).
    fn forward(
        x: FlexTensor,
        w: FlexTensor,
        bias: FlexTensor,
        d: usize,
        algorithm: Algorithm,
        keep: bool,
    ) -> Forward {
        let x = contiguous(x);
        let bias = contiguous(bias);
        let [b, f, cin] = dims3(&x);
        let cout = w.layout().shape()[0];
        let dims = Dims { b, f, cin, cout, d };
        match algorithm {
            Algorithm::Im2col => forward_im2col(x, contiguous(w), bias, dims),
            // Its weight transforms read `w` through its strides (the sampler's k-major layout
            // stays as it is).
            Algorithm::Winograd => forward_winograd(x, w, bias, dims, keep),
        }
    }

    /// `x` and `bias` are contiguous, `w` any layout (see [`forward`]).
    fn forward_winograd(
        x: FlexTensor,
        w: FlexTensor,
        bias: FlexTensor,
        dims: Dims,
        keep: bool,
    ) -> Forward {
        let Dims { b, f, cin, cout, d } = dims;
        let tiling = Tiling::new(b, f, d);
        let out = winograd::convolve(
            values(&x),
            &w,
            false,
            Some(values(&bias)),
            tiling,
            [cin, cout],
            keep,
        );
        Forward {
            y: tensor(out.y, &[b, f, cout]),
            saved: Saved::Winograd(WinogradSaved {
                dims,
                tiling,
                v: out.v,
                w,
            }),
        }
    }

    /// Whether `w [Cout, Cin, 3]` is a view of a contiguous `[3, Cin, Cout]` buffer (what
    /// [`super::inference_layout`] makes): then it *is* im2col's GEMM operand `[3·Cin, Cout]`.
    fn is_k_major(w: &FlexTensor) -> bool {
        let [cout, cin, _] = dims3(w);
        w.layout().strides() == [1, cout as isize, (cin * cout) as isize]
    }

    /// im2col without autodiff (sampling): nothing is kept for a backward pass, and a weight in
    /// [`super::inference_layout`] is the GEMM operand as it lies (any other is re-laid out as
    /// [`forward_im2col`] does; that re-layout had cost a sixth of a 128-frame sampling step).
    fn infer_im2col(x: FlexTensor, w: FlexTensor, bias: FlexTensor, d: usize) -> FlexTensor {
        let (x, bias) = (contiguous(x), contiguous(bias));
        let [b, f, cin] = dims3(&x);
        let cout = w.layout().shape()[0];
        let wcat = if is_k_major(&w) {
            let offset = w.layout().start_offset();
            view(&w, &[3 * cin, cout], &[cout as isize, 1], offset)
        } else {
            tensor(
                weight_as_gemm(values(&contiguous(w)), cin, cout),
                &[3 * cin, cout],
            )
        };
        let (_, mut y) = im2col_product(&x, &wcat, Dims { b, f, cin, cout, d });
        add_rows(y.storage_mut::<f32>(), values(&bias), None);
        y
    }

    /// The inputs are contiguous (see [`forward`]).
    fn forward_im2col(x: FlexTensor, w: FlexTensor, bias: FlexTensor, dims: Dims) -> Forward {
        let Dims { cin, cout, .. } = dims;
        let wcat = tensor(weight_as_gemm(values(&w), cin, cout), &[3 * cin, cout]);
        let (cols, mut y) = im2col_product(&x, &wcat, dims);
        add_rows(y.storage_mut::<f32>(), values(&bias), None);
        Forward {
            y,
            saved: Saved::Im2col(Im2colSaved { dims, cols, wcat }),
        }
    }

    /// `(cols, y)`: im2col's matrix of contiguous `x` (d = 1: the zero-padded input
    /// `[B, F+2, Cin]`, whose overlapping-row view it is; d > 1: `[B·F, 3·Cin]` copied out) and
    /// `y = cols · wcat` `[B, F, Cout]` without the bias, for `wcat [3·Cin, Cout]` (row `k·Cin + i`).
    fn im2col_product(x: &FlexTensor, wcat: &FlexTensor, dims: Dims) -> (FlexTensor, FlexTensor) {
        let Dims { b, f, cin, cout, d } = dims;
        if d == 1 {
            let xp = tensor(pad_time(values(x), b, f, cin, 1), &[b, f + 2, cin]);
            // The im2col matrix of sequence b: row t = padded rows t, t+1, t+2.
            let view = view(
                &xp,
                &[b, f, 3 * cin],
                &[((f + 2) * cin) as isize, cin as isize, 1],
                0,
            );
            let y = matmul(view, wcat.clone());
            (xp, y)
        } else {
            let cols = tensor(im2col_k3(values(x), b, f, cin, d), &[b * f, 3 * cin]);
            let y = reshape(matmul(cols.clone(), wcat.clone()), &[b, f, cout]);
            (cols, y)
        }
    }

    // The three weight re-layouts below run every step on the training thread: each fills its
    // output rows in parallel (a row is contiguous in the output, strided in the input).

    /// `[Cout, Cin, 3]` → `[3·Cin, Cout]` with row `k·Cin + i`.
    fn weight_as_gemm(w: &[f32], cin: usize, cout: usize) -> Vec<f32> {
        use rayon::prelude::*;
        let mut out = vec![0.0f32; 3 * cin * cout];
        out.par_chunks_mut(cout).enumerate().for_each(|(r, row)| {
            let (k, i) = (r / cin, r % cin);
            for (o, v) in row.iter_mut().enumerate() {
                *v = w[(o * cin + i) * 3 + k];
            }
        });
        out
    }

    /// The backward GEMM operand for ∂x: `[3·Cout, Cin]` with row `k'·Cout + o` = `w[o, :, 2 − k']`.
    fn weight_flipped_t(wcat: &[f32], cin: usize, cout: usize) -> Vec<f32> {
        use rayon::prelude::*;
        let mut out = vec![0.0f32; 3 * cout * cin];
        out.par_chunks_mut(cin).enumerate().for_each(|(r, row)| {
            let (kf, o) = (r / cout, r % cout);
            let k = 2 - kf;
            for (i, v) in row.iter_mut().enumerate() {
                *v = wcat[(k * cin + i) * cout + o];
            }
        });
        out
    }

    /// `[3·Cin, Cout]` gradient → `[Cout, Cin, 3]`.
    fn gemm_grad_as_weight(g: &[f32], cin: usize, cout: usize) -> Vec<f32> {
        use rayon::prelude::*;
        let mut out = vec![0.0f32; cout * cin * 3];
        out.par_chunks_mut(cin * 3)
            .enumerate()
            .for_each(|(o, row)| {
                for (j, v) in row.iter_mut().enumerate() {
                    let (i, k) = (j / 3, j % 3);
                    *v = g[(k * cin + i) * cout + o];
                }
            });
        out
    }

    fn dims3(t: &FlexTensor) -> [usize; 3] {
        let s = t.layout().shape();
        [s[0], s[1], s[2]]
    }

    #[test]
    fn the_inference_layout_is_read_in_place() {
        let w = Tensor::<3>::random(
            [5, 4, 3],
            burn::tensor::Distribution::Default,
            &Device::flex(),
        );
        assert!(!is_k_major(&bridge::into_flex(bridge::peek(&w))));
        let laid = super::inference_layout(w);
        assert!(is_k_major(&bridge::into_flex(bridge::peek(&laid))));
    }

    /// Gradients of the three inputs (None where not wanted).
    struct Grads {
        x: Option<FlexTensor>,
        w: Option<FlexTensor>,
        bias: Option<FlexTensor>,
    }

    fn backward(saved: &Saved, gy: FlexTensor, want: [bool; 3]) -> Grads {
        let gy = contiguous(gy);
        let (x, w, cout) = match saved {
            Saved::Im2col(saved) => backward_im2col(saved, &gy, want),
            Saved::Winograd(saved) => backward_winograd(saved, &gy, want),
        };
        let bias = want[2].then(|| tensor(column_sums(values(&gy), cout), &[cout]));
        Grads { x, w, bias }
    }

    /// ∂x and ∂w (None where not wanted), and Cout.
    type DataGrads = (Option<FlexTensor>, Option<FlexTensor>, usize);

    fn backward_winograd(saved: &WinogradSaved, gy: &FlexTensor, want: [bool; 3]) -> DataGrads {
        let Dims {
            b, f, cin, cout, ..
        } = saved.dims;
        let tiling = saved.tiling;
        // ∂x[s] = Σ_k W_{2−k}ᵀ · ∂y[s + (k − 1)·d]: the same convolution of ∂y, transposed weight.
        let x = want[0].then(|| {
            let dx =
                winograd::convolve(values(gy), &saved.w, true, None, tiling, [cout, cin], false);
            let dx = dx.y;
            tensor(dx, &[b, f, cin])
        });
        let w = want[1].then(|| {
            let gw = winograd::weight_gradient(&saved.v, values(gy), tiling, [cin, cout]);
            tensor(gw, &[cout, cin, 3])
        });
        (x, w, cout)
    }

    fn backward_im2col(saved: &Im2colSaved, gy: &FlexTensor, want: [bool; 3]) -> DataGrads {
        let Dims { b, f, cin, cout, d } = saved.dims;
        let wflip = || {
            tensor(
                weight_flipped_t(values(&saved.wcat), cin, cout),
                &[3 * cout, cin],
            )
        };
        let (x, w) = if d == 1 {
            let gyp = tensor(pad_time(values(gy), b, f, cout, 1), &[b, f + 2, cout]);
            let x = want[0].then(|| {
                let cols = view(
                    &gyp,
                    &[b, f, 3 * cout],
                    &[((f + 2) * cout) as isize, cout as isize, 1],
                    0,
                );
                matmul(cols, wflip())
            });
            let w = want[1].then(|| {
                // All padded rows as one im2col matrix; row r pairs with output row r of the
                // flat sequence, i.e. padded gradient row r + 1 (zero for the rows straddling
                // sequences).
                let rows = b * (f + 2) - 2;
                let cols_t = view(&saved.cols, &[3 * cin, rows], &[1, cin as isize], 0);
                let g = view(&gyp, &[rows, cout], &[cout as isize, 1], cout);
                matmul(cols_t, g)
            });
            (x, w)
        } else {
            // ∂x[s] = Σ_k' W_{2−k'}ᵀ · gy_padded[s + k'·d]: the same dilated im2col, of ∂y.
            let x = want[0].then(|| {
                let gcols = tensor(im2col_k3(values(gy), b, f, cout, d), &[b * f, 3 * cout]);
                reshape(matmul(gcols, wflip()), &[b, f, cin])
            });
            let w = want[1].then(|| {
                let cols_t = view(&saved.cols, &[3 * cin, b * f], &[1, (3 * cin) as isize], 0);
                matmul(cols_t, reshape(gy.clone(), &[b * f, cout]))
            });
            (x, w)
        };
        let w = w.map(|gcat| {
            tensor(
                gemm_grad_as_weight(values(&contiguous(gcat)), cin, cout),
                &[cout, cin, 3],
            )
        });
        (x, w, cout)
    }

    #[derive(Debug)]
    struct ConvK3Backward;

    impl Backward<Flex, 3> for ConvK3Backward {
        type State = Saved;

        fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
            let [px, pw, pb] = ops.parents;
            let gy = grads.consume::<Flex>(&ops.node);
            let g = backward(&ops.state, gy, [px.is_some(), pw.is_some(), pb.is_some()]);
            for (parent, grad) in [(px, g.x), (pw, g.w), (pb, g.bias)] {
                if let (Some(node), Some(grad)) = (parent, grad) {
                    grads.register::<Flex>(node.id, grad);
                }
            }
        }
    }

    fn autodiff(
        x: bridge::AdTensor,
        w: bridge::AdTensor,
        b: bridge::AdTensor,
        d: usize,
        algorithm: Algorithm,
    ) -> bridge::AdTensor {
        let (x, gx) = x.into_parts();
        let (w, gw) = w.into_parts();
        let (b, gb) = b.into_parts();
        match ConvK3Backward
            .prepare::<NoCheckpointing>([gx, gw, gb])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let out = forward(x, w, b, d, algorithm, true);
                prep.finish(out.saved, out.y)
            }
            OpsKind::UnTracked(prep) => prep.finish(forward(x, w, b, d, algorithm, false).y),
        }
    }
}

#[cfg(all(test, feature = "flex"))]
mod tests {
    use super::*;
    use crate::kernels::test_util::{assert_close, grad_of, random};

    const BOTH: [Algorithm; 2] = [Algorithm::Im2col, Algorithm::Winograd];

    /// Output and all three gradients of one shape, by `algorithm`, against Burn's `conv1d`.
    fn check(algorithm: Algorithm, [b, f, cin, cout, d]: [usize; 5], tol: f32) {
        let name = |what: &str| format!("{algorithm:?} {what} (B{b} F{f} {cin}→{cout} d{d})");
        let dev = Device::flex().autodiff();
        let x = random([b, f, cin], &dev).require_grad();
        let w = random([cout, cin, 3], &dev).require_grad();
        let bias = random([cout], &dev).require_grad();
        let r = random([b, f, cout], &dev);
        let y = conv_k3_dilated_with(x.clone(), w.clone(), bias.clone(), d, algorithm);
        let y_ref = conv_k3_dilated_reference(x.clone(), w.clone(), bias.clone(), d);
        assert_close(&name("y"), y.clone(), y_ref.clone(), tol);
        let grads = (y * r.clone()).sum().backward();
        let want = (y_ref * r).sum().backward();
        assert_close(&name("dx"), grad_of(&x, &grads), grad_of(&x, &want), tol);
        assert_close(&name("dw"), grad_of(&w, &grads), grad_of(&w, &want), tol);
        assert_close(
            &name("db"),
            grad_of(&bias, &grads),
            grad_of(&bias, &want),
            tol,
        );
        // Without autodiff (the sampler's path, `infer_im2col` for im2col).
        let plain = Device::flex();
        let (xp, wp, bp) = (
            random([b, f, cin], &plain),
            random([cout, cin, 3], &plain),
            random([cout], &plain),
        );
        let got = conv_k3_dilated_with(xp.clone(), wp.clone(), bp.clone(), d, algorithm);
        assert_close(
            &name("plain y"),
            got,
            conv_k3_dilated_reference(xp, wp, bp, d),
            tol,
        );
    }

    #[test]
    fn both_algorithms_match_burn_conv1d() {
        for shape in [
            [2, 5, 3, 4, 1],
            [3, 1, 8, 2, 1],
            [1, 16, 33, 17, 1],
            [2, 9, 16, 24, 1],
        ] {
            for algorithm in BOTH {
                check(algorithm, shape, 1e-5);
            }
        }
    }

    #[test]
    fn both_algorithms_match_burn_conv1d_dilated() {
        // The last: a dilation longer than the clip (every tap but the centre reads padding).
        for shape in [
            [2, 9, 3, 4, 2],
            [1, 16, 8, 5, 3],
            [3, 5, 4, 6, 4],
            [2, 7, 5, 3, 10],
        ] {
            for algorithm in BOTH {
                check(algorithm, shape, 1e-5);
            }
        }
    }

    /// Lengths that leave a Winograd block short (37 = 9 F(4, 3) tiles and a frame; 130 frames
    /// of F(6, 3), 21 tiles and one of 4 frames), a dilation longer than the clip (every tile
    /// holds one frame), one frame, and the paper's width on both variants (2 × 128 frames:
    /// F(4, 3), 16 × 128: F(6, 3); the rounding grows with the sum's length: about 2.4e-6 and
    /// 4e-6 of the largest output).
    #[test]
    fn winograd_handles_short_blocks_long_dilations_and_wide_layers() {
        for shape in [
            [1, 37, 64, 48, 1],
            [2, 7, 5, 3, 10],
            [1, 1, 4, 4, 1],
            [3, 23, 16, 8, 5],
            [2, 128, 256, 256, 4],
            // The paper's width on F(6, 3), fused (2,048 frames).
            [16, 128, 256, 256, 1],
            // F(6, 3) with a 5-frame last tile (131 frames), and at d = 10 (3,072 frames: blocks
            // of 60 frames, the last of 36 with part-empty tiles).
            [16, 131, 9, 20, 1],
            [32, 96, 7, 9, 10],
            // 76 tiles: two transform tasks of 64 tiles, the second short.
            [2, 150, 8, 8, 1],
            // From 2,048 frames the fused path (`winograd::convolve_fused`): F(6, 3) at 130
            // frames (a 4-frame last block per sequence), and F(4, 3) at d = 5 (part-empty last
            // blocks).
            [16, 130, 9, 20, 1],
            [24, 96, 7, 18, 5],
        ] {
            check(Algorithm::Winograd, shape, 1e-5);
        }
    }

    /// A weight in `inference_layout` gives the same convolution on every path (plain Flex
    /// reads it in place on im2col, Winograd through its strides, im2col with autodiff copies it
    /// back), and its values read back unchanged.
    #[test]
    fn the_inference_layout_changes_storage_not_values() {
        for (dev, shape) in [
            (Device::flex(), [2, 9, 6, 5, 1]),
            (Device::flex(), [1, 16, 8, 5, 3]),
            (Device::flex().autodiff(), [2, 9, 6, 5, 1]),
            // 2,080 frames: Winograd's fused path (F(6, 3)) reads the k-major weight through its
            // strides.
            (Device::flex(), [16, 130, 9, 20, 1]),
        ] {
            let [b, f, cin, cout, d] = shape;
            let x = random([b, f, cin], &dev);
            let w = random([cout, cin, 3], &dev);
            let bias = random([cout], &dev);
            let laid = inference_layout(w.clone());
            assert_eq!(laid.dims(), [cout, cin, 3]);
            assert_close("values", laid.clone(), w.clone(), 0.0);
            for algorithm in BOTH {
                let want = conv_k3_dilated_reference(x.clone(), w.clone(), bias.clone(), d);
                let got = conv_k3_dilated_with(x.clone(), laid.clone(), bias.clone(), d, algorithm);
                assert_close(&format!("{algorithm:?} {shape:?}"), got, want, 1e-5);
            }
        }
    }

    #[test]
    fn the_shape_picks_the_algorithm() {
        assert_eq!(Algorithm::for_shape(64, 128, 1), Algorithm::Winograd);
        assert_eq!(Algorithm::for_shape(11, 96, 10), Algorithm::Winograd);
        assert_eq!(Algorithm::for_shape(8, 128, 20), Algorithm::Winograd);
        assert_eq!(Algorithm::for_shape(4, 128, 1), Algorithm::Winograd);
        assert_eq!(Algorithm::for_shape(1, 511, 1), Algorithm::Im2col);
        assert_eq!(Algorithm::for_shape(1, 128, 1), Algorithm::Im2col);
        // 64 sequences of 30 frames at d = 20: 20 tiles each, 1.33× im2col's multiplies.
        assert_eq!(Algorithm::for_shape(64, 30, 20), Algorithm::Im2col);
    }

    /// No sequence in, none out, on either algorithm and with autodiff.
    #[test]
    fn an_empty_batch_gives_an_empty_output() {
        for dev in [Device::flex(), Device::flex().autodiff()] {
            for algorithm in BOTH {
                let x = Tensor::<3>::zeros([0, 16, 4], &dev);
                let w = Tensor::<3>::zeros([5, 4, 3], &dev);
                let b = Tensor::<1>::zeros([5], &dev);
                let y = conv_k3_dilated_with(x, w, b, 1, algorithm);
                assert_eq!(y.dims(), [0, 16, 5], "{algorithm:?}");
            }
        }
    }

    #[test]
    fn winograd_work_counts_part_empty_tiles() {
        assert_eq!(winograd_tiles(128, 1, 4), 32);
        assert_eq!(winograd_tiles(128, 1, 6), 22);
        assert_eq!(winograd_tiles(37, 1, 4), 10);
        assert_eq!(winograd_tiles(96, 10, 4), 30);
        assert_eq!(winograd_tiles(96, 10, 6), 20);
        assert_eq!(winograd_tiles(7, 10, 4), 7);
        assert_eq!(winograd_tiles(96, 5, 6), 20);
        // From 2,048 frames F(6, 3) where it multiplies less, F(4, 3) where it does not (ties
        // included); below, F(4, 3).
        assert_eq!(winograd_tile(64, 128, 1), 6);
        assert_eq!(winograd_tile(16, 128, 1), 6);
        assert_eq!(winograd_tile(15, 128, 1), 4);
        assert_eq!(winograd_tile(32, 96, 2), 6);
        assert_eq!(winograd_tile(11, 96, 2), 4);
        assert_eq!(winograd_tile(32, 96, 5), 4);
        assert_eq!(winograd_tile(32, 128, 4), 4);
        assert_eq!(winograd_tile(32, 96, 3), 4);
        assert_eq!(winograd_work(64, 128, 1), 176.0 / 384.0);
        assert_eq!(winograd_work(8, 128, 1), 0.5);
        assert_eq!(winograd_work(32, 96, 2), 4.0 / 9.0);
        assert_eq!(winograd_work(32, 96, 5), 150.0 / 288.0);
        assert_eq!(winograd_work(32, 96, 10), 160.0 / 288.0);
        assert_eq!(winograd_work(11, 96, 10), 0.625);
        assert_eq!(winograd_work(32, 128, 4), 0.5);
        assert_eq!(winograd_work(32, 128, 20), 224.0 / 384.0);
        assert!(winograd_work(64, 30, 20) > 1.0);
    }

    #[test]
    fn input_without_grad_still_trains_the_weight() {
        let dev = Device::flex().autodiff();
        for algorithm in BOTH {
            let x = random([2, 4, 3], &dev);
            let w = random([5, 3, 3], &dev).require_grad();
            let bias = random([5], &dev);
            let y = conv_k3_dilated_with(x.clone(), w.clone(), bias.clone(), 1, algorithm);
            let grads = y.sum().backward();
            let want = conv_k3_reference(x, w.clone(), bias).sum().backward();
            assert_close("conv_k3 dw", grad_of(&w, &grads), grad_of(&w, &want), 1e-5);
        }
    }
}
