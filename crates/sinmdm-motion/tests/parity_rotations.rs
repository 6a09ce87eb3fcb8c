//! Parity of the rotation conventions with the reference vectors
//! (`<vectors>/rotations/rotations.safetensors`, see the vectors README, `rotations/`):
//! Euler (degrees, BVH column order, intrinsic in printed order) → quaternion → matrix → row-6D,
//! the Gram–Schmidt inverse of row-6D, and Euler decomposition round trips, for all six orders.
//!
//! Matrices in the file are `[200, 3, 3]` row-major (`m[i][r][c]`); glam is column-major, so
//! entry (r, c) of a [`DMat3`] is `m.col(c)[r]`. The vectors folder is `$SINMDM_VECTORS`, else
//! `$SINMDM_SHARED/vectors`, else `<workspace>/../shared/vectors`; absent, the tests are skipped.

use glam::{DMat3, DQuat};
use safetensors::{Dtype, SafeTensors};
use sinmdm_motion::Axis;
use sinmdm_motion::rotation::{Rot6, euler_to_quat, mat_to_euler, quat_to_euler};
use sinmdm_motion::units::euler_near;
use std::path::PathBuf;

const ORDERS: [&str; 6] = ["xyz", "xzy", "yxz", "yzx", "zxy", "zyx"];

fn workspace_root() -> Option<PathBuf> {
    let mut dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    loop {
        if std::fs::read_to_string(dir.join("Cargo.toml")).is_ok_and(|t| t.contains("[workspace]"))
        {
            return Some(dir);
        }
        if !dir.pop() {
            return None;
        }
    }
}

fn vectors_file() -> Option<Vec<u8>> {
    let dir = if let Ok(v) = std::env::var("SINMDM_VECTORS") {
        PathBuf::from(v)
    } else if let Ok(s) = std::env::var("SINMDM_SHARED") {
        PathBuf::from(s).join("vectors")
    } else {
        workspace_root()?.join("..").join("shared").join("vectors")
    };
    std::fs::read(dir.join("rotations").join("rotations.safetensors")).ok()
}

/// Loads the vectors or prints the skip message.
fn load() -> Option<Vec<u8>> {
    let v = vectors_file();
    if v.is_none() {
        println!("skipping: ../shared not found");
    }
    v
}

/// An F64 tensor as a flat vector plus its shape.
fn f64s(st: &SafeTensors<'_>, key: &str) -> (Vec<f64>, Vec<usize>) {
    let t = st.tensor(key).unwrap_or_else(|e| panic!("{key}: {e}"));
    assert_eq!(t.dtype(), Dtype::F64, "{key}");
    let v = t
        .data()
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")))
        .collect();
    (v, t.shape().to_vec())
}

/// An F32 tensor widened to f64.
fn f32s(st: &SafeTensors<'_>, key: &str) -> Vec<f64> {
    let t = st.tensor(key).unwrap_or_else(|e| panic!("{key}: {e}"));
    assert_eq!(t.dtype(), Dtype::F32, "{key}");
    t.data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes(b.try_into().expect("4 bytes")) as f64)
        .collect()
}

fn axes_of(order: &str) -> [Axis; 3] {
    let mut out = [Axis::X; 3];
    for (k, c) in order.chars().enumerate() {
        out[k] = match c {
            'x' => Axis::X,
            'y' => Axis::Y,
            _ => Axis::Z,
        };
    }
    out
}

/// Row-major 3×3 at sample i of a `[n, 3, 3]` tensor.
fn mat_at(v: &[f64], i: usize) -> DMat3 {
    let m = &v[9 * i..9 * i + 9];
    DMat3::from_cols_array(&[m[0], m[3], m[6], m[1], m[4], m[7], m[2], m[5], m[8]])
}

fn mat_diff(a: &DMat3, b: &DMat3) -> f64 {
    (*a - *b)
        .to_cols_array()
        .iter()
        .fold(0.0f64, |m, v| m.max(v.abs()))
}

/// Our rotation of sample i of `order` (degrees in file column order).
fn our_quat(euler: &[f64], i: usize, axes: &[Axis; 3]) -> DQuat {
    let e = &euler[3 * i..3 * i + 3];
    euler_to_quat(
        axes,
        &[e[0].to_radians(), e[1].to_radians(), e[2].to_radians()],
    )
}

/// Angle difference modulo 360°, in degrees.
fn deg_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(360.0);
    d.min(360.0 - d)
}

#[test]
fn parity_rotations_euler_to_matrix_and_quaternion() {
    let Some(bytes) = load() else { return };
    let st = SafeTensors::deserialize(&bytes).expect("safetensors");
    for o in ORDERS {
        let axes = axes_of(o);
        let (euler, shape) = f64s(&st, &format!("{o}/euler_deg"));
        assert_eq!(shape, vec![200, 3]);
        let (mat, _) = f64s(&st, &format!("{o}/mixamo_mat_f64"));
        let (qf, _) = f64s(&st, &format!("{o}/mixamo_q_file_order"));
        let (mut e_mat, mut e_q) = (0.0f64, 0.0f64);
        for i in 0..200 {
            let q = our_quat(&euler, i, &axes);
            e_mat = e_mat.max(mat_diff(&DMat3::from_quat(q), &mat_at(&mat, i)));
            // (w, x, y, z) in the file; equal up to sign.
            let r = DQuat::from_xyzw(qf[4 * i + 1], qf[4 * i + 2], qf[4 * i + 3], qf[4 * i]);
            let d = (q - r).length().min((q + r).length());
            e_q = e_q.max(d);
        }
        println!("{o}: euler → matrix max error {e_mat:.2e}, quaternion (up to sign) {e_q:.2e}");
        assert!(e_mat < 1e-8, "{o}: matrix error {e_mat}");
        assert!(e_q < 1e-8, "{o}: quaternion error {e_q}");
    }
}

#[test]
fn parity_rotations_row_6d() {
    let Some(bytes) = load() else { return };
    let st = SafeTensors::deserialize(&bytes).expect("safetensors");
    for o in ORDERS {
        let axes = axes_of(o);
        let (euler, _) = f64s(&st, &format!("{o}/euler_deg"));
        let (r6, shape) = f64s(&st, &format!("{o}/mixamo_6d_f64"));
        assert_eq!(shape, vec![200, 6]);
        let (from6, _) = f64s(&st, &format!("{o}/mixamo_mat_from_6d_f64"));
        let r6_32 = f32s(&st, &format!("{o}/mixamo_6d_f32"));
        let from6_32 = f32s(&st, &format!("{o}/mixamo_mat_from_6d_f32"));
        let (mut e6, mut einv, mut einv32) = (0.0f64, 0.0f64, 0.0f64);
        for i in 0..200 {
            let ours = Rot6::from_quat(our_quat(&euler, i, &axes));
            for k in 0..6 {
                e6 = e6.max((ours.0[k] - r6[6 * i + k]).abs());
            }
            let mut rin = [0.0; 6];
            rin.copy_from_slice(&r6[6 * i..6 * i + 6]);
            let m = Rot6(rin).try_to_mat3().expect("non-degenerate");
            einv = einv.max(mat_diff(&m, &mat_at(&from6, i)));
            rin.copy_from_slice(&r6_32[6 * i..6 * i + 6]);
            let m = Rot6(rin).try_to_mat3().expect("non-degenerate");
            einv32 = einv32.max(mat_diff(&m, &mat_at(&from6_32, i)));
        }
        println!(
            "{o}: row-6D max error {e6:.2e}; 6D → matrix f64 {einv:.2e}, from the f32 6D {einv32:.2e}"
        );
        assert!(e6 < 1e-8, "{o}: 6D error {e6}");
        assert!(einv < 1e-8, "{o}: 6D inverse error {einv}");
        assert!(einv32 < 1e-6, "{o}: 6D inverse (f32 input) error {einv32}");
    }
}

#[test]
fn parity_rotations_euler_decomposition() {
    let Some(bytes) = load() else { return };
    let st = SafeTensors::deserialize(&bytes).expect("safetensors");
    let xyz = axes_of("xyz");
    for o in ORDERS {
        let axes = axes_of(o);
        let (euler, _) = f64s(&st, &format!("{o}/euler_deg"));
        let (canon, _) = f64s(&st, &format!("{o}/mixamo_euler_xyz_deg"));
        let (writer, _) = f64s(&st, &format!("{o}/mixamo_writer_euler_xyz_deg_f64"));
        let (mut e_rt, mut e_near, mut e_canon, mut e_writer) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for i in 0..200 {
            let q = our_quat(&euler, i, &axes);
            let m = DMat3::from_quat(q);
            // Own order: decomposition reproduces the matrix.
            let e = mat_to_euler(&m, axes);
            e_rt = e_rt.max(mat_diff(&DMat3::from_quat(euler_to_quat(&axes, &e)), &m));
            // Continuity: the solution nearest the source angles is the source angles.
            let src: Vec<f64> = euler[3 * i..3 * i + 3]
                .iter()
                .map(|d| d.to_radians())
                .collect();
            let near = euler_near(q, &axes, &src);
            for k in 0..3 {
                e_near = e_near.max((near[k] - src[k]).abs().to_degrees());
            }
            // XYZ decomposition vs the reference loader's canonicalisation (for o = xyz the
            // loader keeps the input angles, checked above) and its writer formula.
            let ex = quat_to_euler(q, xyz);
            for k in 0..3 {
                if o != "xyz" {
                    e_canon = e_canon.max(deg_diff(ex[k].to_degrees(), canon[3 * i + k]));
                }
                e_writer = e_writer.max(deg_diff(ex[k].to_degrees(), writer[3 * i + k]));
            }
        }
        println!(
            "{o}: decomposition matrix error {e_rt:.2e}; nearest-solution angle error {e_near:.2e}°; \
             XYZ vs reference canonicalisation {e_canon:.2e}°, vs reference writer {e_writer:.2e}°"
        );
        assert!(e_rt < 1e-9, "{o}: {e_rt}");
        assert!(e_near < 1e-6, "{o}: {e_near}");
        assert!(e_canon < 1e-6, "{o}: {e_canon}");
        assert!(e_writer < 1e-6, "{o}: {e_writer}");
    }
}
