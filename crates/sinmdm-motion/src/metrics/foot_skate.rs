//! Foot skate: the horizontal speed of contact joints while they are labelled in contact.
//!
//! Conventions: positions `[N, J, 3]` Y-up in metres ([`JointPositions`]); contact labels
//! `[N, K]` row-major, one column per entry of `contact_joints` (joint indices into the
//! positions); a joint is in contact when its label is `> CONTACT_LABEL_THRESHOLD`. A step
//! `n → n+1` counts when the joint is in contact at **both** frames (lift-off and touch-down
//! steps move legitimately). Speed = `‖(P[n+1] − P[n])_{xz}‖ · fps` in m/s; the metric is the
//! mean over all counted (step, joint) pairs, 0 when none is in contact.

use super::{JointPositions, MetricsError, Result};

/// Labels above this value mean "in contact" (labels are 0/1 targets, samples are raw).
pub const CONTACT_LABEL_THRESHOLD: f32 = 0.5;

/// Foot-skate statistics of one motion.
#[derive(Debug, Clone, PartialEq)]
pub struct FootSkate {
    /// Mean horizontal speed over the counted contact steps, m/s (0 if there are none).
    pub mean_speed: f64,
    /// Largest horizontal speed of a counted contact step, m/s.
    pub max_speed: f64,
    /// Number of (step, joint) pairs counted.
    pub contact_steps: usize,
}

/// Foot skate of one motion; see the module doc for the definition.
pub fn foot_skate(
    positions: &JointPositions,
    contacts: &[f32],
    contact_joints: &[usize],
    fps: f64,
) -> Result<FootSkate> {
    if !(fps > 0.0 && fps.is_finite()) {
        return Err(MetricsError::InvalidOption(format!(
            "fps must be positive, got {fps}"
        )));
    }
    let (n, k) = (positions.frames(), contact_joints.len());
    if contacts.len() != n * k {
        return Err(MetricsError::LengthMismatch {
            what: "contact labels [frames, contact joints]",
            expected: n * k,
            found: contacts.len(),
        });
    }
    if let Some(&j) = contact_joints.iter().find(|&&j| j >= positions.joints()) {
        return Err(MetricsError::IndexOutOfRange {
            what: "joint",
            index: j,
            len: positions.joints(),
        });
    }
    let (mut sum, mut max, mut count) = (0.0f64, 0.0f64, 0usize);
    for t in 0..n.saturating_sub(1) {
        for (c, &j) in contact_joints.iter().enumerate() {
            let in_contact = contacts[t * k + c] > CONTACT_LABEL_THRESHOLD
                && contacts[(t + 1) * k + c] > CONTACT_LABEL_THRESHOLD;
            if !in_contact {
                continue;
            }
            let (a, b) = (positions.get(t, j), positions.get(t + 1, j));
            let speed = (b[0] - a[0]).hypot(b[2] - a[2]) * fps;
            sum += speed;
            max = max.max(speed);
            count += 1;
        }
    }
    let mean_speed = if count == 0 { 0.0 } else { sum / count as f64 };
    Ok(FootSkate {
        mean_speed,
        max_speed: max,
        contact_steps: count,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sliding_planted_foot_is_measured() {
        // Joint 0 slides 1 cm per frame in x and bobs in y; joint 1 is static.
        let n = 5;
        let mut pts = Vec::new();
        for t in 0..n {
            pts.push([0.01 * t as f64, 0.1 * t as f64, 0.0]);
            pts.push([1.0, 0.0, 2.0]);
        }
        let p = JointPositions::new(pts, n, 2).unwrap();
        // Joint 0 in contact on frames 0..=2, joint 1 always.
        let contacts = [1.0, 1.0, 0.9, 1.0, 0.8, 1.0, 0.2, 1.0, 0.0, 1.0];
        let s = foot_skate(&p, &contacts, &[0, 1], 30.0).unwrap();
        // Steps 0→1, 1→2 for joint 0 at 0.3 m/s; steps 0..4 for joint 1 at 0.
        assert_eq!(s.contact_steps, 2 + 4);
        assert!((s.mean_speed - 2.0 * 0.3 / 6.0).abs() < 1e-12);
        assert!((s.max_speed - 0.3).abs() < 1e-12);
        let none = foot_skate(&p, &[0.0; 10], &[0, 1], 30.0).unwrap();
        assert_eq!((none.mean_speed, none.contact_steps), (0.0, 0));
        assert!(foot_skate(&p, &contacts, &[0, 2], 30.0).is_err());
        assert!(foot_skate(&p, &contacts[..9], &[0, 1], 30.0).is_err());
    }
}
