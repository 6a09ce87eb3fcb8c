//! Peak resident memory of this process (Linux): `VmHWM` of `/proc/self/status`, reset between
//! benchmark runs by writing `5` to `/proc/self/clear_refs`. Elsewhere both are no-ops (`None`).

/// A `/proc/self/status` field in MiB.
fn status_mib(field: &str) -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with(field))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// Peak resident set size so far, MiB; `None` where `/proc` is unavailable.
pub fn peak_rss_mib() -> Option<f64> {
    status_mib("VmHWM:")
}

/// Current resident set size, MiB; `None` where `/proc` is unavailable.
pub fn rss_mib() -> Option<f64> {
    status_mib("VmRSS:")
}

/// Resets the peak to the current resident size; returns whether that worked.
pub fn reset_peak() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peak_grows_with_a_touched_allocation() {
        reset_peak();
        let Some(before) = peak_rss_mib() else {
            println!("skipping: no /proc/self/status");
            return;
        };
        let block = vec![1u8; 64 << 20];
        let after = peak_rss_mib().unwrap();
        println!(
            "peak {before:.1} MiB → {after:.1} MiB (block sum {})",
            block.iter().map(|&b| b as usize).sum::<usize>()
        );
        assert!(after >= before + 60.0, "{before} → {after}");
    }
}
