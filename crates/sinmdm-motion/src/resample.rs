//! Frame-rate conversion of a [`Clip`] (MOTION.md §5.1, project rule).
//!
//! * The source rate is the **nominal** fps: `round(1/ft)` when `|ft·round(1/ft) − 1| < 1e-3`
//!   (so 0.0083333 s reads as 120), else `1/ft`.
//! * An integer ratio `k = source/target` **decimates** exactly: frames 0, k, 2k, … are kept and
//!   the frame time becomes `k·ft` (the source's own frame time, times k).
//! * Any other ratio **interpolates** in time: output frame m samples source time
//!   `m·ft_dst`, i.e. fractional source frame `u = m·fps_src/fps_dst`; rotations are slerped
//!   (shortest arc) and made hemisphere-continuous, translations are lerped.
//! * Frame counts come from the sample times, never from a rounded duration: the output keeps
//!   every sample time that lies inside the source, `M = ⌊(n−1)·fps_dst/fps_src⌋ + 1`
//!   (with a 1e-9 tolerance for the floor), so the first frame is always kept and no sample is
//!   extrapolated.

use crate::error::{Error, Result};
use crate::motion::{Clip, Pose};
use glam::DQuat;
use serde::{Deserialize, Serialize};

/// How a clip was resampled.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum ResampleMethod {
    /// Every `factor`-th frame was kept (`factor` 1 is the identity).
    Decimate {
        /// frames per kept frame
        factor: usize,
    },
    /// Time resampling: slerp for rotations, lerp for translations.
    Interpolate,
}

/// What [`resample`] did, to log and store with a model (MOTION.md §7.5).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResampleReport {
    /// Nominal source rate (frames per second).
    pub source_fps: f64,
    /// Target rate (frames per second).
    pub target_fps: f64,
    /// The method used.
    pub method: ResampleMethod,
    /// Frames before.
    pub source_frames: usize,
    /// Frames after.
    pub target_frames: usize,
}

/// The nominal frame rate of a frame time: `round(1/ft)` when that is within 1e-3 relative,
/// otherwise `1/ft`.
pub fn nominal_fps(frame_time: f64) -> f64 {
    let fps = 1.0 / frame_time;
    let rounded = fps.round();
    if rounded >= 1.0 && (frame_time * rounded - 1.0).abs() < 1e-3 {
        rounded
    } else {
        fps
    }
}

/// Most frames [`resample`] makes: 9¼ hours at 30 fps. More means a wrong frame time (a clip
/// whose `Frame Time` reads 1e9 s would become billions of frames) or a wrong target rate.
pub const MAX_FRAMES: usize = 1_000_000;

/// Resamples `clip` to `target_fps` (see the module header for the rules).
pub fn resample(clip: &Clip, target_fps: f64) -> Result<(Clip, ResampleReport)> {
    if !(target_fps.is_finite() && target_fps > 0.0) {
        return Err(Error::Invalid {
            field: "fps".into(),
            message: format!("target frame rate must be a positive number, got {target_fps}"),
        });
    }
    if !(clip.frame_time.is_finite() && clip.frame_time > 0.0) {
        return Err(Error::Invalid {
            field: "frame time".into(),
            message: format!("must be positive, got {}", clip.frame_time),
        });
    }
    let source_fps = nominal_fps(clip.frame_time);
    let n = clip.frame_count();
    let ratio = source_fps / target_fps;
    let k = ratio.round();
    let decimates = k >= 1.0 && (ratio - k).abs() < 1e-6;
    // The interpolated length, before anything is allocated (decimation only shortens).
    let count = if n == 0 {
        0.0
    } else {
        ((n - 1) as f64 / ratio + 1e-9).floor() + 1.0
    };
    if !decimates && count > MAX_FRAMES as f64 {
        return Err(Error::Invalid {
            field: "fps".into(),
            message: format!(
                "resampling {n} frames from {source_fps} fps (frame time {} s) to {target_fps} fps \
                 would make {count:.0} frames, more than {MAX_FRAMES}; check the frame time or \
                 the target rate",
                clip.frame_time
            ),
        });
    }
    let (out, method) = if decimates {
        let factor = k as usize;
        (decimate(clip, factor), ResampleMethod::Decimate { factor })
    } else {
        (
            interpolate(clip, source_fps, target_fps),
            ResampleMethod::Interpolate,
        )
    };
    let report = ResampleReport {
        source_fps,
        target_fps,
        method,
        source_frames: n,
        target_frames: out.frame_count(),
    };
    Ok((out, report))
}

/// Keeps frames 0, k, 2k, ….
fn decimate(clip: &Clip, factor: usize) -> Clip {
    Clip {
        skeleton: clip.skeleton.clone(),
        poses: clip.poses.iter().step_by(factor).cloned().collect(),
        frame_time: clip.frame_time * factor as f64,
    }
}

/// Samples the clip at `m/target_fps` seconds for every m inside the source's time span.
fn interpolate(clip: &Clip, source_fps: f64, target_fps: f64) -> Clip {
    let n = clip.frame_count();
    let step = source_fps / target_fps; // source frames per output frame
    let count = if n == 0 {
        0
    } else {
        ((n - 1) as f64 / step + 1e-9).floor() as usize + 1
    };
    let mut poses: Vec<Pose> = Vec::with_capacity(count);
    for m in 0..count {
        let u = m as f64 * step;
        let mut i = u.floor() as usize;
        let mut a = u - i as f64;
        if a < 1e-9 {
            a = 0.0;
        } else if a > 1.0 - 1e-9 {
            i += 1;
            a = 0.0;
        }
        let pose = if a == 0.0 || i + 1 >= n {
            clip.poses[i.min(n - 1)].clone()
        } else {
            blend(&clip.poses[i], &clip.poses[i + 1], a)
        };
        poses.push(pose);
    }
    make_hemisphere_continuous(&mut poses);
    Clip {
        skeleton: clip.skeleton.clone(),
        poses,
        frame_time: 1.0 / target_fps,
    }
}

/// Slerp (shortest arc) of rotations and lerp of translations, `a` in [0, 1].
fn blend(p: &Pose, q: &Pose, a: f64) -> Pose {
    Pose {
        rotations: p
            .rotations
            .iter()
            .zip(&q.rotations)
            .map(|(r0, r1)| r0.normalize().slerp(r1.normalize(), a).normalize())
            .collect(),
        translations: p
            .translations
            .iter()
            .zip(&q.translations)
            .map(|(t0, t1)| t0.lerp(*t1, a))
            .collect(),
    }
}

/// Negates any rotation whose dot product with the same joint's previous-frame rotation is
/// negative, so consecutive quaternions lie in one hemisphere.
pub(crate) fn make_hemisphere_continuous(poses: &mut [Pose]) {
    for f in 1..poses.len() {
        let (done, rest) = poses.split_at_mut(f);
        let prev = &done[f - 1];
        for (q, p) in rest[0].rotations.iter_mut().zip(&prev.rotations) {
            if q.dot(*p) < 0.0 {
                *q = DQuat::from_xyzw(-q.x, -q.y, -q.z, -q.w);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::{Channel, Joint, Skeleton};
    use glam::DVec3;

    /// Root with translation x = frame index, rotation about Y by 0.1 rad per frame; one child.
    fn ramp(n: usize, frame_time: f64) -> Clip {
        let joint = |name: &str, parent| Joint {
            name: name.into(),
            parent,
            offset: DVec3::new(0.0, 0.5, 0.0),
            channels: vec![Channel::Yrotation],
            end_sites: vec![],
        };
        let skeleton = Skeleton::new(vec![joint("root", None), joint("child", Some(0))]).unwrap();
        let poses = (0..n)
            .map(|f| Pose {
                rotations: vec![
                    DQuat::from_rotation_y(0.1 * f as f64),
                    DQuat::from_rotation_x(-0.05 * f as f64),
                ],
                translations: vec![DVec3::new(f as f64, 1.0, 0.0), DVec3::new(0.0, 0.5, 0.0)],
            })
            .collect();
        Clip {
            skeleton,
            poses,
            frame_time,
        }
    }

    #[test]
    fn nominal_rates() {
        assert_eq!(nominal_fps(0.0083333), 120.0);
        assert_eq!(nominal_fps(0.008333), 120.0);
        assert_eq!(nominal_fps(1.0 / 30.0), 30.0);
        assert_eq!(nominal_fps(0.04), 25.0);
        assert!((nominal_fps(0.0123) - 1.0 / 0.0123).abs() < 1e-9);
    }

    #[test]
    fn decimates_120_to_30_every_fourth_frame() {
        let clip = ramp(10, 0.0083333);
        let (out, report) = resample(&clip, 30.0).unwrap();
        assert_eq!(report.method, ResampleMethod::Decimate { factor: 4 });
        assert_eq!(report.source_fps, 120.0);
        assert_eq!((report.source_frames, report.target_frames), (10, 3));
        let xs: Vec<f64> = out.poses.iter().map(|p| p.translations[0].x).collect();
        assert_eq!(xs, vec![0.0, 4.0, 8.0]);
        assert!((out.frame_time - 4.0 * 0.0083333).abs() < 1e-15);
    }

    #[test]
    fn a_huge_frame_time_is_refused_before_allocating() {
        // 30 frames of 1e9 s at 30 fps would be 8.7e11 frames.
        let err = resample(&ramp(30, 1e9), 30.0).unwrap_err().to_string();
        assert!(err.contains("more than 1000000"), "{err}");
        assert!(err.contains("frame time 1000000000 s"), "{err}");
        // 100 s frames: 87,001 frames, inside the limit.
        let (out, _) = resample(&ramp(30, 100.0), 30.0).unwrap();
        assert_eq!(out.frame_count(), 87_001);
    }

    #[test]
    fn same_rate_is_identity() {
        let clip = ramp(5, 1.0 / 30.0);
        let (out, report) = resample(&clip, 30.0).unwrap();
        assert_eq!(report.method, ResampleMethod::Decimate { factor: 1 });
        assert_eq!(out, clip);
    }

    #[test]
    fn interpolates_24_to_30() {
        // 9 frames at 24 fps span 8/24 s; at 30 fps the samples inside are m = 0..=10.
        let clip = ramp(9, 1.0 / 24.0);
        let (out, report) = resample(&clip, 30.0).unwrap();
        assert_eq!(report.method, ResampleMethod::Interpolate);
        assert_eq!(report.target_frames, 11);
        assert!((out.frame_time - 1.0 / 30.0).abs() < 1e-15);
        // Frame 0 kept exactly.
        assert_eq!(out.poses[0], clip.poses[0]);
        // Output m samples source frame u = 0.8·m.
        for m in 0..11 {
            let u = 0.8 * m as f64;
            let p = &out.poses[m];
            assert!((p.translations[0].x - u).abs() < 1e-12, "frame {m}");
            let want = DQuat::from_rotation_y(0.1 * u);
            assert!(p.rotations[0].dot(want).abs() > 1.0 - 1e-12, "frame {m}");
            let want = DQuat::from_rotation_x(-0.05 * u);
            assert!(p.rotations[1].dot(want).abs() > 1.0 - 1e-12, "frame {m}");
        }
        // m = 10 lands exactly on the last source frame.
        assert_eq!(out.poses[10], clip.poses[8]);
    }

    #[test]
    fn interpolation_takes_the_short_arc_and_stays_continuous() {
        let mut clip = ramp(3, 1.0 / 24.0);
        // Same rotations, opposite signs on frame 1: slerp must not take the long way.
        let q = clip.poses[1].rotations[0];
        clip.poses[1].rotations[0] = DQuat::from_xyzw(-q.x, -q.y, -q.z, -q.w);
        let (out, _) = resample(&clip, 30.0).unwrap();
        assert_eq!(out.frame_count(), 3);
        let want = DQuat::from_rotation_y(0.1 * 0.8);
        assert!(out.poses[1].rotations[0].dot(want).abs() > 1.0 - 1e-12);
        for f in 1..out.frame_count() {
            assert!(out.poses[f].rotations[0].dot(out.poses[f - 1].rotations[0]) > 0.0);
        }
    }

    #[test]
    fn rejects_bad_rates() {
        let clip = ramp(3, 1.0 / 24.0);
        assert!(resample(&clip, 0.0).is_err());
        assert!(resample(&clip, f64::NAN).is_err());
    }
}
