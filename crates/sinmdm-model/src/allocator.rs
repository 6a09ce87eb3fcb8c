//! Allocator settings for a process that trains or samples: glibc's malloc, told to keep the
//! memory the network frees so the next step reuses it.
//!
//! A training step allocates and frees the same few hundred MiB of large tensors every time
//! (activations, Winograd planes, GEMM outputs of 1–24 MiB at the paper shape). By default glibc
//! serves such blocks from fresh `mmap`s or from per-thread heaps it unmaps when they empty, and
//! hands free memory at the top of a heap back to the kernel, so every step faults its buffers in
//! again, each page zeroed by the kernel: about 40,000 page faults per paper step, 7–8 % of its
//! CPU samples (`perf`, profile_step). With the settings below the step reuses its own memory:
//! page faults over a warm-up and 4 paper steps fall from 275–368 k to 112–119 k, the median
//! step by 6 % (five alternating pairs, `SINMDM_KEEP_FREED=0` against the default: three 6–12 %
//! faster, two even), and peak RSS over 40 paper steps is 472 MiB against 720 MiB
//! (`sinmdm bench step ... --iters 40`).
//!
//! These are process-wide, so the library never sets them itself: the `sinmdm` binary, the
//! benches and the profiling examples call [`keep_freed_memory`] first thing. A game engine that
//! embeds the crates keeps its own allocator policy.

/// The largest block glibc may serve from its heap rather than `mmap` (its maximum on 64-bit:
/// half of `HEAP_MAX_SIZE`). The paper shape's largest tensor, the Winograd planes of the
/// 512-channel convolution (1,408 F(6, 3) tiles × 8 × 512 f32), is 22 MiB (F(4, 3)'s
/// 2,048 × 6 × 512: 24 MiB).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const MMAP_THRESHOLD: i32 = 32 << 20;

/// Extra memory requested on each heap growth, so growing is rare (address space only: pages
/// count towards RSS when first written).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const TOP_PAD: i32 = 256 << 20;

/// What [`keep_freed_memory`] did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AllocatorPolicy {
    /// glibc was told to keep freed memory.
    KeepFreed,
    /// `GLIBC_TUNABLES` already names malloc settings: the user's choice stands.
    UserTunables,
    /// `SINMDM_KEEP_FREED=0`: glibc's defaults, for A/B measurements.
    OptedOut,
    /// Not glibc (musl, macOS, Windows): nothing to set.
    Unchanged,
    /// glibc refused a setting (the ones before it in [`keep_freed_memory`]'s list stay set).
    Refused,
}

/// Tells glibc's malloc to keep freed memory for reuse: blocks up to 32 MiB come from the heap,
/// the heap is never trimmed, it grows 256 MiB at a time, and one arena serves every thread
/// (the per-thread heaps cannot hold the step's largest blocks without churning). Call it once,
/// before the first tensor is made; a malloc setting in `GLIBC_TUNABLES` wins over it, and
/// `SINMDM_KEEP_FREED=0` leaves glibc's defaults.
///
/// ```
/// // First thing in `main`, before any tensor or thread pool exists:
/// let policy = sinmdm_model::allocator::keep_freed_memory();
/// eprintln!("allocator: {policy:?}");
/// ```
pub fn keep_freed_memory() -> AllocatorPolicy {
    if std::env::var("GLIBC_TUNABLES").is_ok_and(|t| t.contains("malloc")) {
        return AllocatorPolicy::UserTunables;
    }
    if std::env::var("SINMDM_KEEP_FREED").is_ok_and(|v| v.trim() == "0") {
        return AllocatorPolicy::OptedOut;
    }
    glibc::keep_freed_memory()
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[allow(unsafe_code)]
mod glibc {
    use super::{AllocatorPolicy, MMAP_THRESHOLD, TOP_PAD};

    pub(super) fn keep_freed_memory() -> AllocatorPolicy {
        let settings = [
            (libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD),
            (libc::M_TRIM_THRESHOLD, i32::MAX),
            (libc::M_TOP_PAD, TOP_PAD),
            (libc::M_ARENA_MAX, 1),
        ];
        for (param, value) in settings {
            // SAFETY: mallopt takes two integers and only changes malloc's own parameters; glibc
            // serialises it with the main arena's lock and refuses values out of range (returns 0).
            if unsafe { libc::mallopt(param, value) } == 0 {
                return AllocatorPolicy::Refused;
            }
        }
        AllocatorPolicy::KeepFreed
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
mod glibc {
    use super::AllocatorPolicy;

    pub(super) fn keep_freed_memory() -> AllocatorPolicy {
        AllocatorPolicy::Unchanged
    }
}

// Tested in tests/allocator.rs: the settings act on the whole process, so the test owns one.
