//! A matrix product over operands already laid out as the micro-kernel reads them ("packed"),
//! for Winograd's fused convolution (`winograd.rs`): its input transform packs each small
//! chunk of tiles while the chunk is still in the L2 cache, the transformed weights are packed
//! once per convolution, and the products land in a buffer the output transform reads at once.
//! The `gemm` crate cannot take packed operands: every call packs both of its operands again,
//! from wherever they lie (in a paper training step, 12 MB planes that come from memory), and
//! every block of rows packs the whole weight plane.
//!
//! Layouts (f32):
//! - left `A [m, k]`: panels of [`MR`] rows, each `k`-major (`[k][MR]`, row r of the panel at
//!   offset r), rows past `m` zero;
//! - right `B [k, n]`: panels of [`NR`] columns, each `k`-major (`[k][NR]`), columns past `n`
//!   zero ([`PackedB`]);
//! - output `C`: row-major with a row stride of at least `NR ·` panels, every element of every
//!   panel written (the padding rows and columns too).
//!
//! Two micro-kernels, picked per call by the CPU's features ([`Kernel::detect`]):
//! - AVX2 + FMA: an MR × NR block of C in twelve AVX registers (6 rows × 2 × 8 floats); per k,
//!   two vectors of B loaded and six values of A broadcast: 12 FMAs for 8 loads. On one core of
//!   a Zen 3 it runs at 100–102 GFLOP/s over packed operands (its FMA peak is 104), against
//!   98–100 for the `gemm` crate's whole call on warm operands.
//! - AVX-512F: two right panels at once, an MR × 2·NR block in twelve 16-float registers; per k,
//!   one vector from each panel and six broadcasts: the same 12 FMAs for 8 loads at twice the
//!   width (an odd last panel alone, MR × NR). Where the CPU has 512-bit FMA units (Zen 5), the
//!   AVX2 kernel reached half the `gemm` crate's AVX-512 speed.
//!
//! Only x86-64 with AVX2 and FMA runs either ([`available`]); elsewhere the caller takes the
//! unfused path.

#![allow(unsafe_code)]

/// Rows of a left panel (and of the micro-kernel's block of C).
pub(crate) const MR: usize = 6;
/// Columns of a right panel (and of the micro-kernel's block of C).
pub(crate) const NR: usize = 16;

/// Whether this CPU runs a micro-kernel (checked once, then cached by std).
pub(crate) fn available() -> bool {
    Kernel::detect().is_some()
}

/// A micro-kernel (see the module's notes). Every kernel reads the same packed layouts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Kernel {
    /// MR × NR blocks in 256-bit registers.
    Avx2,
    /// MR × 2·NR blocks in 512-bit registers.
    Avx512,
}

impl Kernel {
    /// The widest kernel this CPU runs, `None` without AVX2 and FMA.
    pub(crate) fn detect() -> Option<Kernel> {
        Kernel::all().into_iter().find(|k| k.runs_here())
    }

    /// Every kernel, widest first.
    pub(crate) fn all() -> [Kernel; 2] {
        [Kernel::Avx512, Kernel::Avx2]
    }

    /// Whether this CPU has the kernel's instructions.
    pub(crate) fn runs_here(self) -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::is_x86_feature_detected as has;
            match self {
                Kernel::Avx2 => has!("avx2") && has!("fma"),
                Kernel::Avx512 => has!("avx512f") && has!("avx2") && has!("fma"),
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = self;
            false
        }
    }
}

/// A right operand `B [k, n]` in panels of [`NR`] columns (see the module's layouts).
#[derive(Clone, Debug)]
pub(crate) struct PackedB {
    k: usize,
    n: usize,
    panels: usize,
    data: Vec<f32>,
}

impl PackedB {
    /// A right operand `[k, n]` already in panels (`data.len() == ⌈n / NR⌉ · k · NR`).
    pub(crate) fn from_panels(k: usize, n: usize, data: Vec<f32>) -> Self {
        let panels = n.div_ceil(NR);
        let len = panels.checked_mul(k).and_then(|v| v.checked_mul(NR));
        assert_eq!(Some(data.len()), len, "PackedB::from_panels: length");
        PackedB { k, n, panels, data }
    }

    /// `[k, n]`, the operand's shape without the padding.
    pub(crate) fn shape(&self) -> [usize; 2] {
        [self.k, self.n]
    }

    /// Columns including the padding (`NR ·` panels): the least row stride of an output.
    pub(crate) fn padded_cols(&self) -> usize {
        self.panels * NR
    }
}

/// Packs `MR` rows of `k` values (fewer rows: the rest read as zero) into one left panel
/// `[k][MR]` (`out.len() == k · MR`).
pub(crate) fn pack_rows(rows: &[&[f32]], k: usize, out: &mut [f32]) {
    assert!(rows.len() <= MR && out.len() == k * MR, "pack_rows: shapes");
    assert!(
        rows.iter().all(|r| r.len() >= k),
        "pack_rows: a row shorter than k"
    );
    #[cfg(target_arch = "x86_64")]
    if available() && rows.len() == MR {
        // SAFETY: AVX2 is present (checked above); the lengths were checked.
        unsafe { avx2::pack_rows(rows, k, out) };
        return;
    }
    for (kk, group) in out.chunks_exact_mut(MR).enumerate() {
        for (r, v) in group.iter_mut().enumerate() {
            *v = rows.get(r).map_or(0.0, |row| row[kk]);
        }
    }
}

/// `C = A · B` for one left operand of `a_panels` panels (`a.len() == a_panels · k · MR`) and
/// a packed right operand: C's rows `a_panels · MR`, its row stride `ldc ≥ b.padded_cols()`.
///
/// # Panics
/// If the lengths do not match or this CPU lacks AVX2/FMA ([`available`]): caller bugs.
pub(crate) fn multiply(a: &[f32], a_panels: usize, b: &PackedB, c: &mut [f32], ldc: usize) {
    let kernel = Kernel::detect().expect("panel_gemm::multiply needs AVX2 and FMA");
    multiply_with(kernel, a, a_panels, b, c, ldc);
}

/// [`multiply`] by the given kernel (which must run on this CPU).
pub(crate) fn multiply_with(
    kernel: Kernel,
    a: &[f32],
    a_panels: usize,
    b: &PackedB,
    c: &mut [f32],
    ldc: usize,
) {
    let k = b.k;
    assert!(
        kernel.runs_here(),
        "panel_gemm: {kernel:?} does not run here"
    );
    assert_eq!(
        Some(a.len()),
        a_panels.checked_mul(k * MR),
        "multiply: left operand length"
    );
    assert!(
        ldc >= b.padded_cols(),
        "multiply: row stride below the padded width"
    );
    // Checked: with a huge ldc a wrapped product would pass.
    let needed = (a_panels * MR).checked_sub(1).map(|rows| {
        rows.checked_mul(ldc)
            .and_then(|v| v.checked_add(b.padded_cols()))
    });
    assert!(
        needed.is_none_or(|n| n.is_some_and(|n| c.len() >= n)),
        "multiply: output too short"
    );
    let panel = |p: usize| &b.data[p * k * NR..(p + 1) * k * NR];
    // Right panels taken one at a time, or two (AVX-512) with a last odd one alone.
    let mut p = 0;
    while p < b.panels {
        let pair = kernel == Kernel::Avx512 && p + 1 < b.panels;
        let b0 = panel(p);
        let b1 = if pair { panel(p + 1) } else { b0 };
        for i in 0..a_panels {
            let ap = &a[i * k * MR..(i + 1) * k * MR];
            let cp = c[i * MR * ldc + p * NR..].as_mut_ptr();
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the kernel's instructions are present (asserted); the panels hold k · MR
            // and k · NR values, and C's block (MR rows from row i · MR, NR columns from p · NR,
            // or 2·NR for a pair, which p + 1 < panels keeps inside the padded width; row
            // stride ldc) lies inside `c` (asserted above).
            unsafe {
                match (kernel, pair) {
                    (Kernel::Avx2, _) => avx2::kernel(k, ap.as_ptr(), b0.as_ptr(), cp, ldc),
                    (Kernel::Avx512, true) => {
                        avx512::kernel_pair(k, ap.as_ptr(), b0.as_ptr(), b1.as_ptr(), cp, ldc)
                    }
                    (Kernel::Avx512, false) => {
                        avx512::kernel_one(k, ap.as_ptr(), b0.as_ptr(), cp, ldc)
                    }
                }
            };
            #[cfg(not(target_arch = "x86_64"))]
            let _ = (ap, cp, b1);
        }
        p += if pair { 2 } else { 1 };
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::{MR, NR};
    use std::arch::x86_64::*;

    /// One MR × 2·NR block of C (row stride `ldc`) = the left panel times two right panels
    /// (columns `0..NR` from `b0`, `NR..2·NR` from `b1`) over `k`.
    ///
    /// # Safety
    /// AVX-512F present; `a` points at `k · MR` values, `b0` and `b1` at `k · NR` each, and C's
    /// block (MR rows of 2·NR values, row stride `ldc`) is writable.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn kernel_pair(
        k: usize,
        a: *const f32,
        b0: *const f32,
        b1: *const f32,
        c: *mut f32,
        ldc: usize,
    ) {
        let mut acc = [[_mm512_setzero_ps(); 2]; MR];
        for kk in 0..k {
            // SAFETY: kk < k, so every read stays inside the panels.
            unsafe {
                let (v0, v1) = (
                    _mm512_loadu_ps(b0.add(kk * NR)),
                    _mm512_loadu_ps(b1.add(kk * NR)),
                );
                let ap = a.add(kk * MR);
                for (r, row) in acc.iter_mut().enumerate() {
                    let x = _mm512_set1_ps(*ap.add(r));
                    row[0] = _mm512_fmadd_ps(x, v0, row[0]);
                    row[1] = _mm512_fmadd_ps(x, v1, row[1]);
                }
            }
        }
        for (r, row) in acc.iter().enumerate() {
            // SAFETY: row r of the block, 2·NR values, is writable (the caller's contract).
            unsafe {
                let p = c.add(r * ldc);
                _mm512_storeu_ps(p, row[0]);
                _mm512_storeu_ps(p.add(NR), row[1]);
            }
        }
    }

    /// One MR × NR block of C (row stride `ldc`) = the left panel times one right panel.
    ///
    /// # Safety
    /// AVX-512F present; `a` points at `k · MR` values, `b` at `k · NR`, and C's block (MR rows
    /// of NR values, row stride `ldc`) is writable.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn kernel_one(
        k: usize,
        a: *const f32,
        b: *const f32,
        c: *mut f32,
        ldc: usize,
    ) {
        let mut acc = [_mm512_setzero_ps(); MR];
        for kk in 0..k {
            // SAFETY: kk < k, so both reads stay inside the panels.
            unsafe {
                let v = _mm512_loadu_ps(b.add(kk * NR));
                let ap = a.add(kk * MR);
                for (r, row) in acc.iter_mut().enumerate() {
                    *row = _mm512_fmadd_ps(_mm512_set1_ps(*ap.add(r)), v, *row);
                }
            }
        }
        for (r, row) in acc.iter().enumerate() {
            // SAFETY: row r of the block, NR values, is writable (the caller's contract).
            unsafe { _mm512_storeu_ps(c.add(r * ldc), *row) };
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{MR, NR};
    use std::arch::x86_64::*;

    /// One MR × NR block of C (row stride `ldc`) = the panels' product over `k`.
    ///
    /// # Safety
    /// AVX2 and FMA present; `a` points at `k · MR` values, `b` at `k · NR`, and C's block (MR
    /// rows of NR values, row stride `ldc`) is writable.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn kernel(k: usize, a: *const f32, b: *const f32, c: *mut f32, ldc: usize) {
        let mut acc = [[_mm256_setzero_ps(); 2]; MR];
        for kk in 0..k {
            // SAFETY: kk < k, so both reads stay inside the panels.
            unsafe {
                let bp = b.add(kk * NR);
                let (b0, b1) = (_mm256_loadu_ps(bp), _mm256_loadu_ps(bp.add(8)));
                let ap = a.add(kk * MR);
                for (r, row) in acc.iter_mut().enumerate() {
                    let x = _mm256_broadcast_ss(&*ap.add(r));
                    row[0] = _mm256_fmadd_ps(x, b0, row[0]);
                    row[1] = _mm256_fmadd_ps(x, b1, row[1]);
                }
            }
        }
        for (r, row) in acc.iter().enumerate() {
            // SAFETY: row r of the block, NR values, is writable (the caller's contract).
            unsafe {
                let p = c.add(r * ldc);
                _mm256_storeu_ps(p, row[0]);
                _mm256_storeu_ps(p.add(8), row[1]);
            }
        }
    }

    /// [`super::pack_rows`] for exactly MR rows: per 8 values of k, the 6 × 8 block transposed
    /// (as an 8 × 8 with two zero rows) and stored as eight groups of MR.
    ///
    /// # Safety
    /// AVX2 present; `rows` holds MR slices of at least `k` values; `out.len() == k · MR`.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn pack_rows(rows: &[&[f32]], k: usize, out: &mut [f32]) {
        let full = k / 8 * 8;
        let mut kk = 0;
        while kk < full {
            // SAFETY: kk + 8 ≤ k ≤ each row's length.
            let r: [__m256; 8] = std::array::from_fn(|i| {
                if i < MR {
                    unsafe { _mm256_loadu_ps(rows[i].as_ptr().add(kk)) }
                } else {
                    _mm256_setzero_ps()
                }
            });
            let t = transpose8(r);
            // Group j (k = kk + j) is out[(kk + j) · MR..][..MR]. An 8-wide store also writes
            // two values into the next group, which the next store (or a later block, or the
            // scalar tail) overwrites; only a group within two of the end goes out lane by lane.
            for (j, v) in t.iter().enumerate() {
                let at = (kk + j) * MR;
                if at + 8 <= out.len() {
                    // SAFETY: at + 8 ≤ out.len().
                    unsafe { _mm256_storeu_ps(out.as_mut_ptr().add(at), *v) };
                } else {
                    let mut lanes = [0.0f32; 8];
                    // SAFETY: `lanes` holds 8 floats.
                    unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), *v) };
                    out[at..at + MR].copy_from_slice(&lanes[..MR]);
                }
            }
            kk += 8;
        }
        for kk in full..k {
            for (r, row) in rows.iter().enumerate() {
                out[kk * MR + r] = row[kk];
            }
        }
    }

    /// The 8 × 8 transpose of eight rows.
    #[target_feature(enable = "avx2")]
    fn transpose8(r: [__m256; 8]) -> [__m256; 8] {
        let t0 = _mm256_unpacklo_ps(r[0], r[1]);
        let t1 = _mm256_unpackhi_ps(r[0], r[1]);
        let t2 = _mm256_unpacklo_ps(r[2], r[3]);
        let t3 = _mm256_unpackhi_ps(r[2], r[3]);
        let t4 = _mm256_unpacklo_ps(r[4], r[5]);
        let t5 = _mm256_unpackhi_ps(r[4], r[5]);
        let t6 = _mm256_unpacklo_ps(r[6], r[7]);
        let t7 = _mm256_unpackhi_ps(r[6], r[7]);
        let s0 = _mm256_shuffle_ps::<0x44>(t0, t2);
        let s1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
        let s2 = _mm256_shuffle_ps::<0x44>(t1, t3);
        let s3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
        let s4 = _mm256_shuffle_ps::<0x44>(t4, t6);
        let s5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
        let s6 = _mm256_shuffle_ps::<0x44>(t5, t7);
        let s7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
        [
            _mm256_permute2f128_ps::<0x20>(s0, s4),
            _mm256_permute2f128_ps::<0x20>(s1, s5),
            _mm256_permute2f128_ps::<0x20>(s2, s6),
            _mm256_permute2f128_ps::<0x20>(s3, s7),
            _mm256_permute2f128_ps::<0x31>(s0, s4),
            _mm256_permute2f128_ps::<0x31>(s1, s5),
            _mm256_permute2f128_ps::<0x31>(s2, s6),
            _mm256_permute2f128_ps::<0x31>(s3, s7),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The packed product against a plain triple loop, with padding rows and columns and a
    /// k that is not a multiple of 8 (the packer's scalar tail).
    #[test]
    fn packed_product_matches_the_definition() {
        let kernels: Vec<Kernel> = Kernel::all()
            .into_iter()
            .filter(|k| k.runs_here())
            .collect();
        if kernels.is_empty() {
            eprintln!("skipped: this CPU has no AVX2/FMA");
            return;
        }
        if kernels.len() < Kernel::all().len() {
            eprintln!("this CPU runs only {kernels:?}: the others stay untested here");
        }
        for kernel in kernels {
            product_matches_the_definition(kernel);
        }
    }

    fn product_matches_the_definition(kernel: Kernel) {
        // k = 8 and 32 end on a full 8-wide block (the packer's last groups go out lane by lane),
        // 37 has a scalar tail, 1 only a tail, 0 nothing to multiply.
        // n = 41: three right panels (AVX-512: a pair, then one alone); 32: a pair only.
        for (k, (m, n)) in [37usize, 32, 8, 1, 0]
            .into_iter()
            .flat_map(|k| [(13usize, 41usize), (7, 32)].map(|s| (k, s)))
        {
            let a: Vec<f32> = (0..m * k)
                .map(|i| ((i * 7 % 19) as f32 - 9.0) * 0.1)
                .collect();
            let b: Vec<f32> = (0..k * n)
                .map(|i| ((i * 5 % 23) as f32 - 11.0) * 0.05)
                .collect();
            let panels_b = n.div_ceil(NR);
            let mut data = vec![0.0; panels_b * k * NR];
            for (row, col) in (0..k).flat_map(|r| (0..n).map(move |c| (r, c))) {
                data[(col / NR * k + row) * NR + col % NR] = b[row * n + col];
            }
            let packed_b = PackedB::from_panels(k, n, data);
            let panels = m.div_ceil(MR);
            let mut packed_a = vec![f32::NAN; panels * k * MR];
            for (p, out) in packed_a.chunks_exact_mut((k * MR).max(1)).enumerate() {
                let rows: Vec<&[f32]> = (p * MR..(p * MR + MR).min(m))
                    .map(|r| &a[r * k..(r + 1) * k])
                    .collect();
                pack_rows(&rows, k, out);
            }
            assert!(
                packed_a.iter().all(|v| v.is_finite()),
                "{kernel:?} k = {k} n = {n}: a slot left unpacked"
            );
            // The least output `multiply` accepts, then canaries it must leave alone.
            let ldc = packed_b.padded_cols() + 3;
            let least = (panels * MR - 1) * ldc + packed_b.padded_cols();
            let mut c = vec![f32::NAN; least + 8];
            multiply_with(kernel, &packed_a, panels, &packed_b, &mut c[..least], ldc);
            assert!(
                c[least..].iter().all(|v| v.is_nan()),
                "{kernel:?} k = {k} n = {n}: wrote past the output"
            );
            for i in 0..m {
                for j in 0..n {
                    let want: f32 = (0..k).map(|t| a[i * k + t] * b[t * n + j]).sum();
                    let got = c[i * ldc + j];
                    assert!(
                        (got - want).abs() < 1e-4,
                        "{kernel:?} k = {k} n = {n}: C[{i}, {j}] = {got}, want {want}"
                    );
                }
                // The padding columns of a real row are products with zero columns.
                for j in n..packed_b.padded_cols() {
                    assert_eq!(
                        c[i * ldc + j],
                        0.0,
                        "{kernel:?} k = {k} n = {n}: padding column {j} of row {i}"
                    );
                }
            }
            // The padding rows of the last panel are zero rows of A.
            for i in m..panels * MR {
                assert!(
                    c[i * ldc..i * ldc + n].iter().all(|&v| v == 0.0),
                    "{kernel:?} k = {k} n = {n}: padding row {i}"
                );
            }
        }
    }
}
