//! Matrix products of Flex f32 tensors (strided views welcome) straight through the `gemm`
//! crate, the GEMM that Flex itself runs, into an output buffer allocated here.
//!
//! Why not `Flex::float_matmul`: it allocates every output twice, a zeroed `Vec<u8>` and then a
//! 16-byte-aligned copy of it (`FlexTensor::empty` → cubecl's `Bytes::from_bytes_vec`), and
//! both the zeroing and the copy run on the calling thread, the one that runs the autodiff
//! graph. At the paper's training shape that was 11 % of a step's CPU samples, page faults
//! included (`perf record` of `profile_step`), all of it serial. Here the output is written
//! once, by the tasks that compute it (one per block of rows or columns), which also take its
//! first-touch page faults.
//!
//! `gemm::gemm` takes raw pointers and strides, hence the `unsafe` blocks of this
//! file: every element either operand view addresses is checked to lie inside its storage first,
//! the tasks of a split product write disjoint rows or columns of the output, and the output
//! is only marked initialised after the GEMM has written all of it (`read_dst = false`, K ≥ 1).

#![allow(unsafe_code)]

use burn_flex::FlexTensor;
use gemm::Parallelism;
use rayon::prelude::*;

use crate::kernels::flex_buf::tensor;

/// Below this many multiply-adds one product runs on one thread (Flex's threshold).
const PARALLEL_MACS: usize = 192 * 192 * 192;
/// A product of more than [`BLOCK_SPLIT_ROWS`] rows is split into blocks of about this many
/// rows (at least one block per thread), each its own single-threaded product, rather than
/// left to the `gemm` crate's threads. Measured with 2 threads (one product in a loop, median
/// of 15): [8192 × 768] · [768 × 256], a k=3 convolution of the paper's training step, from 120
/// to 167 GFLOP/s; a weight gradient [768 × 8192] · [8192 × 256] from 146 to 178 (2 blocks);
/// [2048 × 512] · [512 × 256] from 146 to 184; [8192 × 256] · [256 × 260] from 104 to 140.
/// Each task packs all of `b` itself (a small share of its work at these shapes) and no thread
/// waits on another between slices of K, as the crate's own threads do.
const ROW_BLOCK: usize = 1024;
/// A product of at most [`BLOCK_SPLIT_ROWS`] rows whose K is at least this many times its
/// larger output side (a weight gradient: [256 × 8192] · [8192 × 256] at the paper's training
/// shape) is split along K, one part per thread, and the parts added: split by columns, each
/// thread packed the whole of the long left operand. Measured with 2 threads in isolation:
/// 116 → 148 GFLOP/s at [256 × 8192] · [8192 × 256], 114 → 143 with 260 columns.
const LONG_K: usize = 8;
/// The least depth of a K split's parts but the last (which may be shallower).
const MIN_PART_K: usize = 256;
/// From this many multiply-adds in all, a batch of products runs in parallel: one product per
/// task, or (products of more than [`BLOCK_SPLIT_ROWS`] rows and [`PARALLEL_MACS`] each) product
/// after product in row blocks.
const BATCH_PARALLEL_MACS: usize = 128 * 128 * 128;
/// Products of at most this many rows are split by columns between the threads in blocks of
/// [`SPLIT_COLUMNS`] from [`SPLIT_MACS`] multiply-adds on. The `gemm` crate runs a one-row
/// product as a matrix-vector product on one thread whatever its size, and products of a few
/// rows below [`PARALLEL_MACS`] on one thread too (the timestep MLP of a sampling step,
/// 1 × 1024 × 1024, reads 4 MiB of weights for 1 M multiply-adds: one core's memory bandwidth).
const VECTOR_ROWS: usize = 4;
/// See [`VECTOR_ROWS`].
const SPLIT_MACS: usize = 64 * 1024;
/// See [`VECTOR_ROWS`] (a multiple of the micro-kernel's width).
const SPLIT_COLUMNS: usize = 64;
/// Products of at most this many rows (one or two 128-frame sequences: a sampling step) are
/// split by columns into one block per thread rather than by rows (long-K ones along K, see
/// [`LONG_K`]). Each thread then packs only its half of the weights. Measured on the paper's
/// sampling step (`profile_sample`, 16 alternating runs) against the `gemm` crate's own
/// threads, which packed a weight whose output width is not a multiple of 8 on the calling
/// thread first and waited for the others after each slice of K: 0.95× the time at B = 1
/// (every pair faster), 0.97× at B = 2.
const BLOCK_SPLIT_ROWS: usize = 256;

/// The output buffer, shared by the tasks of a split product (each writes its own rows or
/// columns; the parts of a K split write buffers of their own).
struct SharedOutput(*mut f32);

// SAFETY: the tasks that share it write disjoint elements, and `matmul` waits for all of them
// before it reads or frees the buffer.
unsafe impl Send for SharedOutput {}
// SAFETY: as for Send.
unsafe impl Sync for SharedOutput {}

impl SharedOutput {
    /// Pointer to element `offset` (inside the buffer, which the caller guarantees).
    fn at(&self, offset: usize) -> *mut f32 {
        self.0.wrapping_add(offset)
    }
}

/// One operand: a batch of `[rows, cols]` matrices at element strides, inside `data`.
struct Operand<'a> {
    data: &'a [f32],
    offset: usize,
    /// Batch stride (0: the same matrix for every product).
    batch: usize,
    rows: usize,
    cols: usize,
    row_stride: usize,
    col_stride: usize,
}

impl<'a> Operand<'a> {
    /// `t` as a batch of matrices: rank 2 is one matrix (batch stride 0), rank 3 a batch. None
    /// for other ranks or negative strides (left to Flex).
    fn of(t: &'a FlexTensor) -> Option<(Operand<'a>, usize)> {
        let layout = t.layout();
        let shape = layout.shape();
        let strides: Vec<usize> = layout
            .strides()
            .iter()
            .map(|&s| usize::try_from(s).ok())
            .collect::<Option<_>>()?;
        let (count, batch, dims) = match shape.num_dims() {
            2 => (1, 0, [0, 1]),
            3 => (shape[0], strides[0], [1, 2]),
            _ => return None,
        };
        let op = Operand {
            data: t.storage::<f32>(),
            offset: layout.start_offset(),
            batch,
            rows: shape[dims[0]],
            cols: shape[dims[1]],
            row_stride: strides[dims[0]],
            col_stride: strides[dims[1]],
        };
        Some((op, count))
    }

    /// Whether every element of `count` matrices lies inside the storage.
    fn fits(&self, count: usize) -> bool {
        if count == 0 || self.rows == 0 || self.cols == 0 {
            return true;
        }
        // Checked throughout: a view may carry any strides, and a wrapped sum would pass.
        let span = |n: usize, stride: usize| (n - 1).checked_mul(stride);
        let last = [
            span(count, self.batch),
            span(self.rows, self.row_stride),
            span(self.cols, self.col_stride),
        ]
        .into_iter()
        .try_fold(self.offset, |acc, s| acc.checked_add(s?));
        last.is_some_and(|end| end < self.data.len())
    }

    /// Pointer to element (`row`, `col`) of matrix `i` (inside the storage, which
    /// [`Self::fits`] has checked).
    fn at(&self, i: usize, row: usize, col: usize) -> *const f32 {
        self.data[self.offset + i * self.batch + row * self.row_stride + col * self.col_stride..]
            .as_ptr()
    }
}

/// `lhs · rhs`: `[M, K] × [K, N]`, `[B, M, K] × [B, K, N]`, or one side rank 2 and shared by
/// the batch; any non-negative strides. Returns a contiguous `[M, N]` or `[B, M, N]`.
///
/// # Panics
/// If the inner or batch dimensions differ (caller bugs).
pub(crate) fn matmul(lhs: FlexTensor, rhs: FlexTensor) -> FlexTensor {
    let (Some((a, na)), Some((b, nb))) = (Operand::of(&lhs), Operand::of(&rhs)) else {
        return crate::kernels::flex_buf::flex_matmul(lhs, rhs);
    };
    let ranks = (
        lhs.layout().shape().num_dims(),
        rhs.layout().shape().num_dims(),
    );
    // A shared (single) matrix broadcasts over the other side's batch, which may be empty.
    let batch = if na == 1 { nb } else { na };
    assert!(
        a.cols == b.rows && (na == nb || na == 1 || nb == 1),
        "matmul: {:?} × {:?}",
        lhs.layout().shape(),
        rhs.layout().shape()
    );
    let (m, k, n) = (a.rows, a.cols, b.cols);
    let shape: Vec<usize> = if ranks == (2, 2) {
        vec![m, n]
    } else {
        vec![batch, m, n]
    };
    if k == 0 || m * n * batch == 0 {
        return tensor(vec![0.0; batch * m * n], &shape);
    }
    assert!(
        a.fits(na) && b.fits(nb),
        "matmul: a view reaches past its storage"
    );
    let macs = m * n * k;
    let threads = rayon::current_num_threads();
    if batch == 1
        && (VECTOR_ROWS + 1..=BLOCK_SPLIT_ROWS).contains(&m)
        && macs >= PARALLEL_MACS
        && k >= LONG_K * m.max(n)
        && threads > 1
    {
        return tensor(k_split(&a, &b, [m, k, n], threads), &shape);
    }
    let mut out: Vec<f32> = Vec::with_capacity(batch * m * n);
    let dst = SharedOutput(out.spare_capacity_mut().as_mut_ptr().cast::<f32>());
    // Block (r0, rows, c0, cols) of product i, on the calling thread.
    let block = |i: usize, [r0, rows, c0, cols]: [usize; 4]| {
        let (ia, ib) = (if na == 1 { 0 } else { i }, if nb == 1 { 0 } else { i });
        // SAFETY: both views were checked to address only elements inside their storage, the
        // block's first elements are inside them, and the block lies inside the capacity of
        // `out` (batch × m × n); the blocks that run at the same time cover disjoint elements.
        unsafe {
            gemm_raw(
                dst.at(i * m * n + r0 * n + c0),
                n,
                [rows, cols, k],
                (a.at(ia, r0, 0), &a),
                (b.at(ib, 0, c0), &b),
            );
        }
    };
    let whole = [0, m, 0, n];
    if (macs >= PARALLEL_MACS && (batch == 1 || m > BLOCK_SPLIT_ROWS))
        || (batch == 1 && m <= VECTOR_ROWS && macs >= SPLIT_MACS)
    {
        // Large products one after the other, each split between the threads, which then
        // share the product's right-hand matrix in the caches. The six Winograd products of a
        // paper training step ([2048 × 256] · [256 × 256], planes still strided views of a
        // [T, 6, C] buffer then): 157 against 145 GFLOP/s for one product per task in
        // isolation, and the step 0.98–0.99× (12 alternating pairs). A batch of products of
        // at most 256 rows (the Winograd weight gradients) stays one product per task: split
        // by columns, the step took 1.02×.
        let blocks: Vec<[usize; 4]> = if m <= VECTOR_ROWS {
            column_blocks(m, n, SPLIT_COLUMNS)
        } else if m <= BLOCK_SPLIT_ROWS {
            column_blocks(m, n, n.div_ceil(threads).next_multiple_of(16))
        } else {
            let rows = m.div_ceil(threads.max(m.div_ceil(ROW_BLOCK)));
            (0..m.div_ceil(rows))
                .map(|j| [j * rows, rows.min(m - j * rows), 0, n])
                .collect()
        };
        for i in 0..batch {
            blocks.par_iter().for_each(|&bl| block(i, bl));
        }
    } else if batch > 1 && macs * batch >= BATCH_PARALLEL_MACS {
        (0..batch).into_par_iter().for_each(|i| block(i, whole));
    } else {
        // Below the parallel thresholds: each product on this thread.
        (0..batch).for_each(|i| block(i, whole));
    }
    // SAFETY: every product wrote its whole m × n block (K ≥ 1, `read_dst = false`).
    unsafe { out.set_len(batch * m * n) };
    tensor(out, &shape)
}

/// One `[m, k] × [k, n]` product (matrix 0 of each operand) split along K into at most one part
/// per thread (all but the last [`MIN_PART_K`] deep or more), each into a buffer of its own;
/// the others are then added to the first, which is returned: the m × n product.
fn k_split(a: &Operand<'_>, b: &Operand<'_>, [m, k, n]: [usize; 3], threads: usize) -> Vec<f32> {
    let depth = k.div_ceil(threads.min(k / MIN_PART_K).max(1));
    // Recounted from the depth, so that every part starts inside K (k0 < k, kn ≥ 1).
    let parts = k.div_ceil(depth);
    let mut buffers: Vec<Vec<f32>> = (0..parts).map(|_| Vec::with_capacity(m * n)).collect();
    let targets: Vec<SharedOutput> = buffers
        .iter_mut()
        .map(|v| SharedOutput(v.spare_capacity_mut().as_mut_ptr().cast::<f32>()))
        .collect();
    (0..parts).into_par_iter().for_each(|p| {
        let k0 = p * depth;
        let kn = depth.min(k - k0);
        // SAFETY: both views were checked to address only elements inside their storage, row
        // 0 / column k0 < k of `a` and row k0 of `b` are inside them, and each part writes the
        // whole m × n capacity of its own buffer (kn ≥ 1, as k0 < k).
        unsafe {
            gemm_raw(
                targets[p].at(0),
                n,
                [m, n, kn],
                (a.at(0, 0, k0), a),
                (b.at(0, k0, 0), b),
            );
        }
    });
    for v in &mut buffers {
        // SAFETY: every part wrote all m × n elements of its buffer.
        unsafe { v.set_len(m * n) };
    }
    let mut out = buffers.remove(0);
    let rest = buffers;
    out.par_chunks_mut(n).enumerate().for_each(|(row, dst)| {
        for r in &rest {
            for (d, v) in dst.iter_mut().zip(&r[row * n..(row + 1) * n]) {
                *d += v;
            }
        }
    });
    out
}

/// Column blocks `[0, m, first, cols]` of `width` columns (the last one shorter) covering an
/// `m × n` output.
fn column_blocks(m: usize, n: usize, width: usize) -> Vec<[usize; 4]> {
    (0..n.div_ceil(width))
        .map(|j| [0, m, j * width, width.min(n - j * width)])
        .collect()
}

/// The `gemm` crate's single-thread threshold for packing its left operand (ours is the right
/// one, the weight, as it transposes a row-major product), in units of its micro-kernel's width:
/// it packs the weight at every call unless the product has at most this many micro-kernel
/// widths of rows (8 by default: 48 rows with its x86 kernels, 6 columns wide). At 32 (192 rows) a
/// sampling step's products (128 frames, every level) read the weight in place instead of
/// repacking it each step, and a paper training step's large products (1,024-row blocks, weight
/// gradients of 256 or more columns) still pack as before (only its 64-row timestep
/// projections no longer do). Measured on Zen 5 with 2 threads,
/// alternating runs: a paper-width sampling step 0.91–0.99× the time (four sets, each the
/// median ratio of 10 pairs; 0.94 in two), 300 frames at the fast preset's width 0.96×; training steps
/// unchanged (paper 0.99×, fast preset 1.00×; in one process, alternating the setting at every
/// step, 0.9905 and 0.998). Larger values (64, 171, 256: the paper's 1,024-row blocks unpacked
/// too) read 0.995–0.997 against 32 in one process, with a null of 1.002: neutral, so the
/// smallest value that covers a sampling step is kept.
const LHS_PACKING_WIDTHS: usize = 32;

/// Sets [`LHS_PACKING_WIDTHS`] once for the process (the setting is the `gemm` crate's global;
/// only products with few rows see it).
fn configure_gemm() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| gemm::set_lhs_packing_threshold_single_thread(LHS_PACKING_WIDTHS));
}

/// `dst = lhs · rhs` for an `[m, cols]` output at row stride `dst_rs`, the operands at the
/// strides of their [`Operand`]s, by the `gemm` crate on the calling thread (`read_dst =
/// false`: only written; `matmul` splits a large product into tasks).
///
/// # Safety
/// `dst` must be valid for writes of `m` rows of `cols` elements at row stride `dst_rs`, and
/// every element the operands address from the given pointers must lie inside their storage.
unsafe fn gemm_raw(
    dst: *mut f32,
    dst_rs: usize,
    [m, cols, k]: [usize; 3],
    (lhs, a): (*const f32, &Operand<'_>),
    (rhs, b): (*const f32, &Operand<'_>),
) {
    configure_gemm();
    // SAFETY: the caller's guarantees are the GEMM's requirements.
    unsafe {
        gemm::gemm(
            m,
            cols,
            k,
            dst,
            1,
            dst_rs as isize,
            false,
            lhs,
            a.col_stride as isize,
            a.row_stride as isize,
            rhs,
            b.col_stride as isize,
            b.row_stride as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            Parallelism::None,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::flex_buf::{flex_matmul, values, view};

    fn dense(rows: usize, cols: usize, seed: f32) -> FlexTensor {
        let v: Vec<f32> = (0..rows * cols)
            .map(|i| ((i as f32 + seed) * 0.37).sin())
            .collect();
        tensor(v, &[rows, cols])
    }

    fn close(got: &FlexTensor, want: &FlexTensor) {
        assert_eq!(got.layout().shape(), want.layout().shape());
        let want = crate::kernels::flex_buf::contiguous(want.clone());
        let (g, w) = (values(got), values(&want));
        assert!(g.iter().all(|v| v.is_finite()), "a non-finite output");
        let worst = g
            .iter()
            .zip(w)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        // Relative to the largest entry: long dot products round differently in either GEMM.
        let scale = w.iter().map(|v| v.abs()).fold(1.0, f32::max);
        assert!(
            worst < 1e-5 * scale,
            "max error {worst} (largest entry {scale})"
        );
    }

    /// Against Flex's own matmul: dense, transposed and overlapping views, batched and
    /// broadcast, large enough to take every parallel path, and a K of 0.
    #[test]
    fn matches_flex_matmul_on_strided_batched_and_broadcast_operands() {
        let a = dense(37, 19, 0.0);
        let b = dense(19, 23, 1.0);
        close(
            &matmul(a.clone(), b.clone()),
            &flex_matmul(a.clone(), b.clone()),
        );
        // Transposed views of both.
        let at = view(&dense(19, 37, 2.0), &[37, 19], &[1, 37], 0);
        let bt = view(&dense(23, 19, 3.0), &[19, 23], &[1, 19], 0);
        close(&matmul(at.clone(), bt.clone()), &flex_matmul(at, bt));
        // Overlapping rows (the im2col trick): [10, 12] rows 4 apart in a 48-element buffer.
        let buf = dense(1, 48, 4.0);
        let im2col = view(&buf, &[10, 12], &[4, 1], 0);
        let w = dense(12, 5, 5.0);
        close(&matmul(im2col.clone(), w.clone()), &flex_matmul(im2col, w));
        // Batched [6, T, C] planes of a [T, 6, C] buffer, times [6, C, N].
        let (t, c, n) = (300, 64, 48);
        let planes = view(
            &dense(t, 6 * c, 6.0),
            &[6, t, c],
            &[c as isize, (6 * c) as isize, 1],
            0,
        );
        let u = tensor(values(&dense(6 * c, n, 7.0)).to_vec(), &[6, c, n]);
        close(&matmul(planes.clone(), u.clone()), &flex_matmul(planes, u));
        // A rank-3 batch times one shared matrix, large enough for a multi-threaded product.
        let x = tensor(values(&dense(2 * 256, 256, 8.0)).to_vec(), &[2, 256, 256]);
        let w = dense(256, 200, 9.0);
        close(&matmul(x.clone(), w.clone()), &flex_matmul(x, w));
        // One-row and three-row products large enough to be split by columns (1000 columns:
        // 15 full blocks and a short one), the right side also as a transposed view.
        // 100 rows: split into one block per thread instead.
        for rows in [1, 3, 100] {
            let x = dense(rows, 300, 11.0);
            let w = dense(300, 1000, 12.0);
            close(&matmul(x.clone(), w.clone()), &flex_matmul(x.clone(), w));
            let wt = view(&dense(1000, 300, 13.0), &[300, 1000], &[1, 300], 0);
            close(&matmul(x.clone(), wt.clone()), &flex_matmul(x, wt));
        }
        // An empty batch against a shared matrix: an empty result, nothing read.
        let e = matmul(tensor(vec![], &[0, 3, 4]), dense(4, 5, 10.0));
        assert_eq!(e.layout().shape().to_vec(), vec![0, 3, 5]);
        // K = 0: zeros.
        let e = matmul(tensor(vec![], &[3, 0]), tensor(vec![], &[0, 4]));
        assert_eq!(values(&e), &[0.0; 12]);
    }

    /// The weight of a product with few rows is read in place (no packing): still the product
    /// (against a plain triple loop in f64, as Flex's own matmul runs the same crate) at the
    /// rows either side of the threshold, the weight row-major and transposed.
    #[test]
    fn the_packing_threshold_is_set_and_products_either_side_of_it_agree() {
        let (k, n) = (300, 70);
        let w = dense(k, n, 15.0);
        let wt = view(&dense(n, k, 15.0), &[k, n], &[1, k as isize], 0);
        for rows in [1, 6, 191, 192, 193, 250] {
            let x = dense(rows, k, 16.0);
            for w in [&w, &wt] {
                let wc = crate::kernels::flex_buf::contiguous(w.clone());
                let (xv, wv) = (values(&x), values(&wc));
                let want: Vec<f32> = (0..rows * n)
                    .map(|i| {
                        let (r, c) = (i / n, i % n);
                        (0..k)
                            .map(|j| f64::from(xv[r * k + j]) * f64::from(wv[j * n + c]))
                            .sum::<f64>() as f32
                    })
                    .collect();
                close(&matmul(x.clone(), w.clone()), &tensor(want, &[rows, n]));
            }
        }
        assert_eq!(
            gemm::get_lhs_packing_threshold_single_thread(),
            LHS_PACKING_WIDTHS
        );
    }

    /// The split plans (row blocks, batched row blocks, a K split) at 2 and 3 threads, which
    /// decide how many blocks and parts there are (one thread runs no K split).
    #[test]
    fn split_products_match_flex_matmul_at_two_and_three_threads() {
        for threads in [2, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("a thread pool");
            pool.install(|| {
                // 2500 rows: split into row blocks (three, of 834, 834 and 832 rows, at 2 or
                // 3 threads), the left side also as a transposed view and as a view at an
                // offset, the right side transposed.
                let (rows, k, n) = (2500, 60, 50);
                let x = dense(rows, k, 14.0);
                let w = dense(k, n, 15.0);
                close(&matmul(x.clone(), w.clone()), &flex_matmul(x, w.clone()));
                let xt = view(&dense(k, rows, 16.0), &[rows, k], &[1, rows as isize], 0);
                let wt = view(&dense(n, k, 17.0), &[k, n], &[1, k as isize], 0);
                close(&matmul(xt.clone(), wt.clone()), &flex_matmul(xt, wt));
                let shifted = view(&dense(rows + 1, k, 18.0), &[rows, k], &[k as isize, 1], k);
                close(
                    &matmul(shifted.clone(), w.clone()),
                    &flex_matmul(shifted, w),
                );
                // A weight gradient's shape, [64 × 4099] · [4099 × 48]: split along K into
                // one part a thread (2050 and 2049 deep at 2 threads, 1367, 1367 and 1365 at
                // 3), the left side also as a transposed view.
                let (m, k, n) = (64, 4099, 48);
                let x = dense(m, k, 19.0);
                let g = dense(k, n, 20.0);
                close(&matmul(x.clone(), g.clone()), &flex_matmul(x, g.clone()));
                let xt = view(&dense(k, m, 21.0), &[m, k], &[1, m as isize], 0);
                close(&matmul(xt.clone(), g.clone()), &flex_matmul(xt, g));
                // Batched products large enough to run one after the other, in row blocks:
                // planes of a [T, 6, C] buffer, and six dense planes (Winograd's layout).
                let (t, c, n) = (1100, 80, 96);
                let planes = view(
                    &dense(t, 6 * c, 6.5),
                    &[6, t, c],
                    &[c as isize, (6 * c) as isize, 1],
                    0,
                );
                let u = tensor(values(&dense(6 * c, n, 7.5)).to_vec(), &[6, c, n]);
                close(
                    &matmul(planes.clone(), u.clone()),
                    &flex_matmul(planes, u.clone()),
                );
                let planes = tensor(values(&dense(6 * t, c, 8.5)).to_vec(), &[6, t, c]);
                close(&matmul(planes.clone(), u.clone()), &flex_matmul(planes, u));
            });
        }
    }
}
