//! Small helpers on Flex f32 buffers: contiguous access, building tensors and strided views,
//! zero-padded copies along time, and Flex's GEMM. All buffers are row-major f32.

use burn::tensor::{Bytes, DType, Shape};
use burn_backend::ops::FloatTensorOps;
use burn_flex::{Flex, FlexTensor, Layout};
use rayon::prelude::*;

/// `t` itself if it is a contiguous f32 buffer starting at offset 0, else a contiguous copy.
pub(crate) fn contiguous(t: FlexTensor) -> FlexTensor {
    let dense = t.layout().is_contiguous() && t.layout().start_offset() == 0;
    if dense { t } else { t.to_contiguous() }
}

/// The values of a contiguous tensor (see [`contiguous`]).
pub(crate) fn values(t: &FlexTensor) -> &[f32] {
    let n = t.layout().num_elements();
    let offset = t.layout().start_offset();
    &t.storage::<f32>()[offset..offset + n]
}

/// A contiguous f32 tensor of `shape` owning `data`.
pub(crate) fn tensor(data: Vec<f32>, shape: &[usize]) -> FlexTensor {
    debug_assert_eq!(data.len(), shape.iter().product::<usize>());
    FlexTensor::new(
        Bytes::from_elems(data),
        Layout::contiguous(Shape::from(shape.to_vec())),
        DType::F32,
    )
}

/// A view of `base`'s storage with an explicit shape, strides (elements) and offset. Rows may
/// overlap (that is the point: a padded sequence viewed as its im2col matrix). The caller
/// guarantees every addressed element lies inside the storage.
pub(crate) fn view(
    base: &FlexTensor,
    shape: &[usize],
    strides: &[isize],
    offset: usize,
) -> FlexTensor {
    base.clone().with_layout(Layout::new(
        Shape::from(shape.to_vec()),
        strides.to_vec(),
        offset,
    ))
}

/// Flex's own matmul (`gemm` crate, strided operands, batched with broadcasting): the fallback
/// and the oracle of [`super::gemm::matmul`], which the kernels call instead (it allocates the
/// output once, see there).
pub(crate) fn flex_matmul(lhs: FlexTensor, rhs: FlexTensor) -> FlexTensor {
    Flex::float_matmul(lhs, rhs)
}

/// A contiguous tensor with a new shape of the same number of elements (no copy when `t` is
/// already dense).
pub(crate) fn reshape(t: FlexTensor, shape: &[usize]) -> FlexTensor {
    let t = contiguous(t);
    debug_assert_eq!(t.layout().num_elements(), shape.iter().product::<usize>());
    t.with_layout(Layout::contiguous(Shape::from(shape.to_vec())))
}

/// `n` zeros, written by the rayon pool when `n` is large. `vec![0.0; n]` is one serial memset
/// on the autodiff graph's thread while the other cores wait: once glibc keeps freed memory
/// (`allocator.rs`), calloc clears every reused block itself, 4 % of a paper step's CPU.
pub(crate) fn zeros(n: usize) -> Vec<f32> {
    // Below 1 MiB the pool's wake-up costs more than the memset.
    const PARALLEL_FROM: usize = 1 << 18;
    if n < PARALLEL_FROM {
        return vec![0.0; n];
    }
    let mut v = Vec::with_capacity(n);
    v.par_extend(rayon::iter::repeat_n(0.0f32, n));
    v
}

/// Copies `x [B, F, C]` (contiguous values) into `[B, F + 2·pad, C]` with `pad` zero rows before
/// and after every sequence.
pub(crate) fn pad_time(x: &[f32], b: usize, f: usize, c: usize, pad: usize) -> Vec<f32> {
    let mut out = zeros(b * (f + 2 * pad) * c);
    out.par_chunks_mut((f + 2 * pad) * c)
        .zip(x.par_chunks(f * c))
        .for_each(|(dst, src)| dst[pad * c..(f + pad) * c].copy_from_slice(src));
    out
}

/// The im2col matrix `[B·F, 3·C]` of a kernel-3 convolution with dilation `d` and `d` zero
/// frames of padding, for `x [B, F, C]` (contiguous values): row `b·F + t` is
/// `[x[b, t−d] | x[b, t] | x[b, t+d]]`, zero where the frame falls outside the sequence.
pub(crate) fn im2col_k3(x: &[f32], b: usize, f: usize, c: usize, d: usize) -> Vec<f32> {
    let mut out = zeros(b * f * 3 * c);
    out.par_chunks_mut(f * 3 * c)
        .zip(x.par_chunks(f * c))
        .for_each(|(dst, src)| {
            for (t, row) in dst.chunks_exact_mut(3 * c).enumerate() {
                for (k, tap) in row.chunks_exact_mut(c).enumerate() {
                    // Source frame t + (k − 1)·d, if inside [0, F).
                    let s = (t + k * d).checked_sub(d).filter(|&s| s < f);
                    if let Some(s) = s {
                        tap.copy_from_slice(&src[s * c..(s + 1) * c]);
                    }
                }
            }
        });
    out
}

/// `y[r] += bias (+ residual[r])` for every row `r` of a row-major `[rows, C]` buffer, `C` =
/// `bias.len()`, in parallel (the kernels' bias and residual adds; Flex's own adds are serial).
pub(crate) fn add_rows(y: &mut [f32], bias: &[f32], residual: Option<&[f32]>) {
    const ROWS_PER_TASK: usize = 64;
    let c = bias.len();
    y.par_chunks_mut(ROWS_PER_TASK * c)
        .enumerate()
        .for_each(|(task, rows)| {
            let start = task * ROWS_PER_TASK * c;
            add_to_rows(rows, bias, residual.map(|r| &r[start..start + rows.len()]));
        });
}

/// [`add_rows`] over one block of rows.
#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
fn add_to_rows(rows: &mut [f32], bias: &[f32], residual: Option<&[f32]>) {
    let c = bias.len();
    match residual {
        Some(res) => {
            for (row, r) in rows.chunks_exact_mut(c).zip(res.chunks_exact(c)) {
                for ((v, &b), &rv) in row.iter_mut().zip(bias).zip(r) {
                    *v += b + rv;
                }
            }
        }
        None => {
            for row in rows.chunks_exact_mut(c) {
                for (v, &b) in row.iter_mut().zip(bias) {
                    *v += b;
                }
            }
        }
    }
}

/// Column sums of a row-major `[rows, cols]` matrix, in f64 partial sums per chunk of rows.
pub(crate) fn column_sums(x: &[f32], cols: usize) -> Vec<f32> {
    const ROWS_PER_TASK: usize = 256;
    let partial: Vec<Vec<f64>> = x
        .par_chunks(ROWS_PER_TASK * cols)
        .map(|chunk| {
            let mut acc = vec![0.0f32; cols];
            sum_rows_into(&mut acc, chunk);
            acc.into_iter().map(f64::from).collect()
        })
        .collect();
    let mut total = vec![0.0f64; cols];
    for p in partial {
        for (t, v) in total.iter_mut().zip(p) {
            *t += v;
        }
    }
    total.into_iter().map(|v| v as f32).collect()
}

/// `acc[j] += Σ_rows x[row, j]` in f32, rows in order.
#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
fn sum_rows_into(acc: &mut [f32], x: &[f32]) {
    for row in x.chunks_exact(acc.len()) {
        for (a, &v) in acc.iter_mut().zip(row) {
            *a += v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zeros_are_zero_on_both_paths() {
        // Fill, free and ask again so the parallel path gets a reused (dirty) block.
        drop(vec![7.0f32; 3 << 18]);
        for n in [0, 5, (1 << 18) - 1, 1 << 18, (3 << 18) + 11] {
            let z = zeros(n);
            assert_eq!(z.len(), n);
            assert!(z.iter().all(|&v| v == 0.0), "n = {n}");
        }
    }

    #[test]
    fn pad_time_pads_with_zeros() {
        // Two sequences of 3 frames, 2 channels, 1 frame of padding each side.
        let x: Vec<f32> = (1..=12).map(|v| v as f32).collect();
        let p = pad_time(&x, 2, 3, 2, 1);
        let want = [
            0., 0., 1., 2., 3., 4., 5., 6., 0., 0., //
            0., 0., 7., 8., 9., 10., 11., 12., 0., 0.,
        ];
        assert_eq!(p, want);
    }
}
