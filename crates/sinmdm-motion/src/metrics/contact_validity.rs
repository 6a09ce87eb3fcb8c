//! Contact validity (`METRICS.md` §14): the fraction of contact-channel values outside [0, 1].
//! Contact labels are 0/1 training targets; a sample that leaves that interval (the official
//! code produced −0.22 … 1.21) generates values no foot can have.
//!
//! Conventions: `channels` index the columns of the given features (e.g. the label slot of
//! each contact 6-vector); values within [`TOLERANCE`] of [0, 1] are valid, because a regressed
//! label always carries a little noise and only a clear overshoot is a physical error.
//! No channels → 0.

use super::{Features, MetricsError, Result};

/// How far outside [0, 1] a contact value may lie and still count as valid.
pub const TOLERANCE: f32 = 0.05;

/// Fraction of `sample[t, c]`, `c ∈ channels`, outside [−TOLERANCE, 1 + TOLERANCE].
pub fn contact_invalid_fraction(sample: &Features, channels: &[usize]) -> Result<f64> {
    if let Some(&c) = channels.iter().find(|&&c| c >= sample.dim()) {
        return Err(MetricsError::IndexOutOfRange {
            what: "channel",
            index: c,
            len: sample.dim(),
        });
    }
    if channels.is_empty() {
        return Ok(0.0);
    }
    let invalid = sample
        .rows()
        .map(|row| {
            channels
                .iter()
                .filter(|&&c| !(-TOLERANCE..=1.0 + TOLERANCE).contains(&row[c]))
                .count()
        })
        .sum::<usize>();
    Ok(invalid as f64 / (sample.frames() * channels.len()) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_values_outside_unit_interval() {
        let s = Features::new(vec![0.0, 5.0, 1.0, -5.0, -0.2, 0.5, 1.21, 9.0], 4, 2).unwrap();
        assert_eq!(contact_invalid_fraction(&s, &[0]).unwrap(), 0.5);
        assert_eq!(contact_invalid_fraction(&s, &[0, 1]).unwrap(), 5.0 / 8.0);
        assert_eq!(contact_invalid_fraction(&s, &[]).unwrap(), 0.0);
        assert!(contact_invalid_fraction(&s, &[2]).is_err());
    }
}
