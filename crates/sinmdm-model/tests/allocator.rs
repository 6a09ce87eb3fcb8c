//! `allocator::keep_freed_memory` in a process of its own, called first thing as the `sinmdm`
//! binary does: glibc accepts the settings, and a freed 16 MiB block (the size of the paper
//! step's activations) is reused without faulting its pages in again.

use std::io::Read;

use sinmdm_model::allocator::{AllocatorPolicy, keep_freed_memory};

/// This thread's minor page faults so far (`/proc/thread-self/stat`, field 10); None where
/// there is no /proc. Read into a stack buffer: a heap allocation here would be carved out of
/// the freed block and keep it from being reused whole.
fn minor_faults() -> Option<u64> {
    let mut buf = [0u8; 1024];
    let n = std::fs::File::open("/proc/thread-self/stat")
        .and_then(|mut f| f.read(&mut buf))
        .ok()?;
    let stat = std::str::from_utf8(&buf[..n]).ok()?;
    // The fields after the command name in parentheses start at field 3 (the state).
    stat.rsplit(')')
        .next()?
        .split_whitespace()
        .nth(10 - 3)?
        .parse()
        .ok()
}

/// Faults taken while a 16 MiB block is allocated and written (malloc, then a fill).
fn faults_to_fill_16_mib() -> Option<u64> {
    let before = minor_faults()?;
    let block = std::hint::black_box(vec![1u8; 16 << 20]);
    let after = minor_faults()?;
    drop(block);
    Some(after - before)
}

fn main() {
    let policy = keep_freed_memory();
    let user = std::env::var("GLIBC_TUNABLES").is_ok_and(|t| t.contains("malloc"));
    let opted_out = std::env::var("SINMDM_KEEP_FREED").is_ok_and(|v| v.trim() == "0");
    let glibc = cfg!(all(target_os = "linux", target_env = "gnu"));
    let want = match (user, opted_out, glibc) {
        (true, _, _) => AllocatorPolicy::UserTunables,
        (false, true, _) => AllocatorPolicy::OptedOut,
        (false, false, true) => AllocatorPolicy::KeepFreed,
        (false, false, false) => AllocatorPolicy::Unchanged,
    };
    assert_eq!(policy, want);
    let (Some(first), Some(again)) = (faults_to_fill_16_mib(), faults_to_fill_16_mib()) else {
        println!("allocator: {policy:?}; fault count skipped: no /proc/thread-self/stat");
        return;
    };
    println!("allocator: {policy:?}; 16 MiB fill faulted {first} pages, the same again {again}");
    if policy == AllocatorPolicy::KeepFreed {
        // The first fill faults the block's 4,096 pages in. With glibc's defaults the block is
        // an mmap, unmapped on free, and the next one faults its 4,096 pages in afresh (measured:
        // 4,097 then 4,096); with this policy it is the same heap block again (4,096 then 0).
        assert!(
            first >= 1024 && again * 4 < first,
            "a freed 16 MiB block faulted {again} pages in again (first fill: {first})"
        );
    }
}
