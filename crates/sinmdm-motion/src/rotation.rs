//! Rotation conventions and conversions: Euler (per-joint channel order) ↔ quaternion ↔ matrix ↔
//! row-6D.
//!
//! Glossary (MOTION.md §1–3), stated once here:
//! * Right-handed frames, column vectors; a joint's local rotation maps child coordinates into the
//!   parent frame: `p_parent = R·p_child + t`.
//! * **Euler**: BVH angles are **degrees** in files and **radians** in this module's API. A joint
//!   whose rotation channels read a, b, c has `R = R_a(θ_a)·R_b(θ_b)·R_c(θ_c)` — intrinsic
//!   rotations in channel order. Angles are never wrapped.
//! * **Quaternions** are Hamilton [`DQuat`] (glam stores x, y, z, w; construct with
//!   `DQuat::from_xyzw`, never from bare arrays).
//! * **Row-6D** ([`Rot6`]) is the first two ROWS of R: `[R00 R01 R02 R10 R11 R12]`, as the
//!   reference code (not Zhou et al.'s columns).
//! * `m[r][c]` below means row r, column c; glam matrices are column-major, so it is
//!   `m.col(c)[r]`.

use crate::skeleton::Axis;
use glam::{DMat3, DQuat, DVec3};
use serde::{Deserialize, Serialize};

/// The unit rotation about one axis by `angle` radians.
pub fn axis_quat(axis: Axis, angle: f64) -> DQuat {
    match axis {
        Axis::X => DQuat::from_rotation_x(angle),
        Axis::Y => DQuat::from_rotation_y(angle),
        Axis::Z => DQuat::from_rotation_z(angle),
    }
}

/// Composes intrinsic rotations in the given (channel) order: `q = q_a·q_b·q_c`.
/// `axes` and `angles` (radians) have the same length, 0 to 3 (or more; all are composed).
pub fn euler_to_quat(axes: &[Axis], angles: &[f64]) -> DQuat {
    let mut q = DQuat::IDENTITY;
    for (a, &t) in axes.iter().zip(angles) {
        q *= axis_quat(*a, t);
    }
    q
}

#[inline]
fn at(m: &DMat3, r: usize, c: usize) -> f64 {
    m.col(c)[r]
}

/// Decomposes a rotation matrix into intrinsic Euler angles (radians) for three distinct axes in
/// channel order, so that `R = R_a(α)·R_b(β)·R_c(γ)` (MOTION.md §2, including gimbal lock, where
/// γ = 0).
pub fn mat_to_euler(m: &DMat3, order: [Axis; 3]) -> [f64; 3] {
    let (a, b, c) = (order[0].index(), order[1].index(), order[2].index());
    // Cyclic orders (xyz, yzx, zxy) have s = +1.
    let s = if (b + 3 - a) % 3 == 1 { 1.0 } else { -1.0 };
    let sin_beta = s * at(m, a, c);
    if sin_beta.abs() > 1.0 - 1e-9 {
        let beta = sin_beta.clamp(-1.0, 1.0).asin();
        let alpha = (s * at(m, c, b)).atan2(at(m, b, b));
        [alpha, beta, 0.0]
    } else {
        let beta = sin_beta.clamp(-1.0, 1.0).asin();
        let alpha = (-s * at(m, b, c)).atan2(at(m, c, c));
        let gamma = (-s * at(m, a, b)).atan2(at(m, a, a));
        [alpha, beta, gamma]
    }
}

/// Decomposes a quaternion into intrinsic Euler angles (radians) for three distinct axes.
pub fn quat_to_euler(q: DQuat, order: [Axis; 3]) -> [f64; 3] {
    mat_to_euler(&DMat3::from_quat(q.normalize()), order)
}

/// A rotation as the first two rows of its matrix: `[R00 R01 R02 R10 R11 R12]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rot6(pub [f64; 6]);

impl Rot6 {
    /// The identity rotation `[1 0 0 0 1 0]`.
    pub const IDENTITY: Rot6 = Rot6([1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);

    /// Row-6D of a rotation matrix.
    pub fn from_mat3(m: &DMat3) -> Rot6 {
        Rot6([
            at(m, 0, 0),
            at(m, 0, 1),
            at(m, 0, 2),
            at(m, 1, 0),
            at(m, 1, 1),
            at(m, 1, 2),
        ])
    }

    /// Row-6D of a quaternion.
    pub fn from_quat(q: DQuat) -> Rot6 {
        Rot6::from_mat3(&DMat3::from_quat(q.normalize()))
    }

    /// The rotation matrix by Gram–Schmidt on rows: `a = r0/‖r0‖`, `c = (a×r1)/‖a×r1‖`,
    /// `b = c×a`, rows `[a; b; c]`. Network outputs are not orthonormal, so always decode through
    /// this. Returns `None` when ‖r0‖ or ‖a×r1‖ < 1e-8 (degenerate input).
    pub fn try_to_mat3(&self) -> Option<DMat3> {
        let r = &self.0;
        let r0 = DVec3::new(r[0], r[1], r[2]);
        let r1 = DVec3::new(r[3], r[4], r[5]);
        let n0 = r0.length();
        if n0.is_nan() || n0 < 1e-8 {
            return None;
        }
        let a = r0 / n0;
        let axr1 = a.cross(r1);
        let n1 = axr1.length();
        if n1.is_nan() || n1 < 1e-8 {
            return None;
        }
        let c = axr1 / n1;
        let b = c.cross(a);
        // Rows a, b, c → columns are (a.x, b.x, c.x), ...
        Some(DMat3::from_cols(
            DVec3::new(a.x, b.x, c.x),
            DVec3::new(a.y, b.y, c.y),
            DVec3::new(a.z, b.z, c.z),
        ))
    }

    /// Like [`Rot6::try_to_mat3`], falling back to the identity for degenerate input; the flag
    /// says whether the fallback was used (callers count these events).
    pub fn to_mat3(&self) -> (DMat3, bool) {
        match self.try_to_mat3() {
            Some(m) => (m, false),
            None => (DMat3::IDENTITY, true),
        }
    }

    /// The unit quaternion of [`Rot6::to_mat3`] and the fallback flag.
    pub fn to_quat(&self) -> (DQuat, bool) {
        let (m, degenerate) = self.to_mat3();
        (DQuat::from_mat3(&m).normalize(), degenerate)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use Axis::*;

    const ORDERS: [[Axis; 3]; 6] = [
        [X, Y, Z],
        [X, Z, Y],
        [Y, X, Z],
        [Y, Z, X],
        [Z, X, Y],
        [Z, Y, X],
    ];

    #[test]
    fn euler_roundtrip_all_orders_including_gimbal_lock() {
        let samples = [
            [0.3, -0.7, 1.1],
            [2.9, 1.2, -3.0],
            [0.5, std::f64::consts::FRAC_PI_2, 0.2],
            [-1.0, -std::f64::consts::FRAC_PI_2, 0.4],
        ];
        for order in ORDERS {
            for e in samples {
                let q = euler_to_quat(&order, &e);
                let back = quat_to_euler(q, order);
                let q2 = euler_to_quat(&order, &back);
                let err = (DMat3::from_quat(q) - DMat3::from_quat(q2))
                    .to_cols_array()
                    .iter()
                    .fold(0.0f64, |m, v| m.max(v.abs()));
                assert!(
                    err < 1e-9,
                    "order {order:?} angles {e:?}: matrix error {err}"
                );
            }
        }
    }

    #[test]
    fn intrinsic_order_matches_matrix_product() {
        // R = Rz(a)·Rx(b)·Ry(c) for channels "Zrotation Xrotation Yrotation".
        let (a, b, c) = (0.4, -0.2, 1.3);
        let q = euler_to_quat(&[Z, X, Y], &[a, b, c]);
        let m = DMat3::from_rotation_z(a) * DMat3::from_rotation_x(b) * DMat3::from_rotation_y(c);
        assert!((DMat3::from_quat(q) - m).abs_diff_eq(DMat3::ZERO, 1e-12));
    }

    #[test]
    fn rot6_rows_and_gram_schmidt() {
        let q = euler_to_quat(&[X, Y, Z], &[0.3, -0.7, 1.1]);
        let m = DMat3::from_quat(q);
        let r = Rot6::from_mat3(&m);
        assert_eq!(r.0[1], m.col(1)[0]); // R01
        let back = r.try_to_mat3().unwrap();
        assert!(back.abs_diff_eq(m, 1e-12));
        // Non-orthonormal input: row 0 keeps its direction.
        let skew = Rot6([2.0, 0.0, 0.0, 0.5, 3.0, 0.0]);
        let m = skew.try_to_mat3().unwrap();
        assert!(m.abs_diff_eq(DMat3::IDENTITY, 1e-12));
        assert_eq!(Rot6([0.0; 6]).to_mat3(), (DMat3::IDENTITY, true));
    }
}
