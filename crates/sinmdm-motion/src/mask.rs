//! User-facing selections for the applications (MODEL.md §5): which **frames** of a clip to keep
//! ([`FrameRanges`], e.g. `0-30,60-end` or `0-1.0s,3.0s-end`), which **joints** ([`JointSelection`],
//! names, globs and the presets `upper-body` / `lower-body`), and how long an extension is
//! ([`Length`], `2s` or `60`).
//!
//! Conventions:
//! * A range `A-B` is **half-open**, like a slice: frames `A ≤ f < B`; `end` is the number of
//!   frames, so `60-end` runs to the last frame and `0-30,30-end` covers every frame once.
//! * A range is in frames unless one of its bounds ends in `s`; then both bounds are seconds
//!   (`0-1.0s` is `0s-1.0s`). A time `s` becomes the first frame at or after it,
//!   `⌈s·fps⌉` (1e-9 tolerance), in the clip's **own** frame rate ([`FrameRanges::resolve`]);
//!   [`map_ranges`] then carries frame ranges to another rate by time.
//! * Ranges are checked against the clip ([`FrameRanges::resolve`]): empty, inverted and
//!   out-of-range ranges are errors; overlapping ranges are merged.
//! * Joint patterns without `*`/`?` are exact names (verbatim, or with one `namespace:` stripped);
//!   patterns with wildcards match case-insensitively, against the verbatim and the
//!   namespace-stripped name. A name or glob that selects nothing is an error listing close
//!   matches.
//! * The presets split the skeleton by topology, for bipeds: see [`body_parts`].

use crate::contacts::close_matches_message;
use crate::error::{Error, Result};
use crate::skeleton::Skeleton;
use std::fmt;
use std::ops::Range;
use std::str::FromStr;

/// Tolerance when a time in seconds is turned into a frame index.
const FRAME_EPS: f64 = 1e-9;

fn invalid(field: &str, message: impl Into<String>) -> Error {
    Error::Invalid {
        field: field.into(),
        message: message.into(),
    }
}

/// One bound of a [`RangeSpec`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RangeBound {
    /// A frame index of the clip.
    Frame(usize),
    /// A time from the clip's first frame, seconds.
    Seconds(f64),
    /// The end of the clip (its number of frames).
    End,
}

impl RangeBound {
    /// The frame index this bound denotes in a clip of `frames` frames at `fps`.
    fn frame(self, fps: f64, frames: usize) -> usize {
        match self {
            RangeBound::Frame(f) => f,
            RangeBound::Seconds(s) => (s * fps - FRAME_EPS).ceil().max(0.0) as usize,
            RangeBound::End => frames,
        }
    }
}

/// One parsed range `START-END` (see the module header), with its text for messages.
#[derive(Clone, Debug, PartialEq)]
pub struct RangeSpec {
    /// The first frame (inclusive).
    pub start: RangeBound,
    /// The end (exclusive).
    pub end: RangeBound,
    /// The range as written.
    pub text: String,
}

/// A list of frame ranges, parsed from `0-30,60-end` or `0-1.0s,3.0s-end`.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameRanges {
    specs: Vec<RangeSpec>,
}

const RANGES_FIELD: &str = "ranges";
const RANGES_HELP: &str = "expected START-END ranges separated by commas, in frames (0-30,60-end) or seconds \
     (0-1.0s,3.0s-end)";

/// Parses one bound; `seconds` says whether the range is in seconds.
fn parse_bound(text: &str, seconds: bool, range: &str) -> Result<RangeBound> {
    let t = text.trim();
    if t.eq_ignore_ascii_case("end") {
        return Ok(RangeBound::End);
    }
    if seconds {
        let num = t.strip_suffix('s').unwrap_or(t);
        let v: f64 = num.parse().map_err(|_| {
            invalid(
                RANGES_FIELD,
                format!("'{range}': '{t}' is not a time in seconds; {RANGES_HELP}"),
            )
        })?;
        if !(v.is_finite() && v >= 0.0) {
            return Err(invalid(
                RANGES_FIELD,
                format!("'{range}': times must be finite and not negative, found '{t}'"),
            ));
        }
        return Ok(RangeBound::Seconds(v));
    }
    t.parse::<usize>().map(RangeBound::Frame).map_err(|_| {
        let hint = if t.parse::<f64>().is_ok() {
            " (frame numbers are whole numbers; write e.g. 1.5s for seconds)"
        } else {
            ""
        };
        invalid(
            RANGES_FIELD,
            format!("'{range}': '{t}' is not a frame number{hint}; {RANGES_HELP}"),
        )
    })
}

impl FromStr for FrameRanges {
    type Err = Error;

    fn from_str(s: &str) -> Result<FrameRanges> {
        if s.trim().is_empty() {
            return Err(invalid(
                RANGES_FIELD,
                format!("no ranges given; {RANGES_HELP}"),
            ));
        }
        let mut specs = Vec::new();
        for part in s.split(',') {
            let text = part.trim();
            if text.is_empty() {
                return Err(invalid(
                    RANGES_FIELD,
                    format!("'{s}' has an empty range between commas; {RANGES_HELP}"),
                ));
            }
            let Some((a, b)) = text.split_once('-') else {
                return Err(invalid(
                    RANGES_FIELD,
                    format!("'{text}' is not a range; {RANGES_HELP}"),
                ));
            };
            if b.contains('-') || a.trim().is_empty() || b.trim().is_empty() {
                return Err(invalid(
                    RANGES_FIELD,
                    format!("'{text}' is not a range; {RANGES_HELP}"),
                ));
            }
            let is_seconds = |x: &str| {
                let x = x.trim();
                x.len() > 1 && x.ends_with('s') && !x.eq_ignore_ascii_case("end")
            };
            let seconds = is_seconds(a) || is_seconds(b);
            specs.push(RangeSpec {
                start: parse_bound(a, seconds, text)?,
                end: parse_bound(b, seconds, text)?,
                text: text.to_string(),
            });
        }
        Ok(FrameRanges { specs })
    }
}

impl fmt::Display for FrameRanges {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let texts: Vec<&str> = self.specs.iter().map(|s| s.text.as_str()).collect();
        f.write_str(&texts.join(","))
    }
}

impl FrameRanges {
    /// The parsed ranges, as written.
    pub fn specs(&self) -> &[RangeSpec] {
        &self.specs
    }

    /// The ranges as half-open frame ranges of a clip of `frames` frames at `fps` (its own
    /// rate), sorted and merged. Errors on empty, inverted or out-of-range ranges.
    pub fn resolve(&self, fps: f64, frames: usize) -> Result<Vec<Range<usize>>> {
        if !(fps.is_finite() && fps > 0.0) {
            return Err(invalid(
                RANGES_FIELD,
                format!("the clip's frame rate must be positive, found {fps}"),
            ));
        }
        let clip = format!(
            "the clip has {frames} frames (0-{}, {:.3} s at {} fps)",
            frames.saturating_sub(1),
            frames as f64 / fps,
            fmt_fps(fps)
        );
        let mut out: Vec<Range<usize>> = Vec::with_capacity(self.specs.len());
        for spec in &self.specs {
            let a = spec.start.frame(fps, frames);
            let b = spec.end.frame(fps, frames);
            if a > b {
                return Err(invalid(
                    RANGES_FIELD,
                    format!(
                        "'{}' is inverted: it ends (frame {b}) before it starts (frame {a})",
                        spec.text
                    ),
                ));
            }
            if a >= frames || b > frames {
                return Err(invalid(
                    RANGES_FIELD,
                    format!(
                        "'{}' (frames {a}-{b}) lies outside the clip: {clip}; use 'end' for the \
                         last frame",
                        spec.text
                    ),
                ));
            }
            if a == b {
                return Err(invalid(
                    RANGES_FIELD,
                    format!(
                        "'{}' is empty: it starts and ends at frame {a} (ranges are START-END with \
                         END excluded)",
                        spec.text
                    ),
                ));
            }
            out.push(a..b);
        }
        Ok(merge(out))
    }
}

fn fmt_fps(fps: f64) -> String {
    if (fps - fps.round()).abs() < 1e-9 {
        format!("{}", fps.round())
    } else {
        format!("{fps:.3}")
    }
}

/// Sorts ranges and merges overlapping or touching ones.
fn merge(mut ranges: Vec<Range<usize>>) -> Vec<Range<usize>> {
    ranges.sort_by_key(|r| (r.start, r.end));
    let mut out: Vec<Range<usize>> = Vec::with_capacity(ranges.len());
    for r in ranges {
        match out.last_mut() {
            Some(last) if r.start <= last.end => last.end = last.end.max(r.end),
            _ => out.push(r),
        }
    }
    out
}

/// Carries frame ranges of a clip at `from_fps` to a clip of `to_frames` frames at `to_fps` by
/// time: frame `k` (time `k/from_fps`) becomes the first target frame at or after that time,
/// `⌈k·to_fps/from_fps⌉`, clamped to `to_frames`. The end of the source clip maps to `to_frames`.
/// Ranges that cover no target frame are an error (too short for the target rate).
pub fn map_ranges(
    ranges: &[Range<usize>],
    from_fps: f64,
    from_frames: usize,
    to_fps: f64,
    to_frames: usize,
) -> Result<Vec<Range<usize>>> {
    let map = |k: usize| -> usize {
        if k >= from_frames {
            return to_frames;
        }
        ((k as f64 * to_fps / from_fps - FRAME_EPS).ceil().max(0.0) as usize).min(to_frames)
    };
    let mut out = Vec::with_capacity(ranges.len());
    for r in ranges {
        let m = map(r.start)..map(r.end);
        if m.is_empty() {
            return Err(invalid(
                RANGES_FIELD,
                format!(
                    "frames {}-{} at {} fps cover no frame at the model's {} fps; widen the range",
                    r.start,
                    r.end,
                    fmt_fps(from_fps),
                    fmt_fps(to_fps)
                ),
            ));
        }
        out.push(m);
    }
    Ok(merge(out))
}

/// A length in frames or seconds: `60` or `2s` / `2.5s`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Length {
    /// A number of frames.
    Frames(usize),
    /// A duration in seconds.
    Seconds(f64),
}

impl FromStr for Length {
    type Err = Error;

    fn from_str(s: &str) -> Result<Length> {
        let t = s.trim();
        if let Some(num) = t.strip_suffix('s') {
            let v: f64 = num.trim().parse().map_err(|_| {
                invalid(
                    "length",
                    format!("'{s}': expected frames (60) or seconds (2s)"),
                )
            })?;
            if !(v.is_finite() && v >= 0.0) {
                return Err(invalid(
                    "length",
                    format!("'{s}': a duration must be finite and not negative"),
                ));
            }
            return Ok(Length::Seconds(v));
        }
        t.parse().map(Length::Frames).map_err(|_| {
            invalid(
                "length",
                format!("'{s}': expected a whole number of frames (60) or seconds (2s)"),
            )
        })
    }
}

impl Length {
    /// Frames at `fps`: a duration becomes `⌊s·fps⌋` (1e-9 tolerance), as `--seconds` does.
    pub fn frames(self, fps: f64) -> usize {
        match self {
            Length::Frames(f) => f,
            Length::Seconds(s) => (s * fps + FRAME_EPS).floor().max(0.0) as usize,
        }
    }
}

/// A preset joint set derived from the topology ([`body_parts`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BodyPart {
    /// `upper-body`: the branches of the hip joint that hold no contact joint (spine, arms,
    /// head).
    Upper,
    /// `lower-body`: the root, the chain down to the hip branch, and the branches holding contact
    /// joints (legs, feet).
    Lower,
}

/// One item of a [`JointSelection`].
#[derive(Clone, Debug, PartialEq)]
pub enum JointPattern {
    /// A preset.
    Preset(BodyPart),
    /// An exact joint name.
    Name(String),
    /// A glob with `*` (any run of characters) and `?` (one character).
    Glob(String),
}

/// A set of joints, parsed from `Spine*,Neck,Head,*Arm*` or `upper-body`.
#[derive(Clone, Debug, PartialEq)]
pub struct JointSelection {
    patterns: Vec<JointPattern>,
    text: String,
}

const JOINTS_FIELD: &str = "joints";

impl FromStr for JointSelection {
    type Err = Error;

    fn from_str(s: &str) -> Result<JointSelection> {
        let mut patterns = Vec::new();
        for part in s.split(',') {
            let p = part.trim();
            if p.is_empty() {
                return Err(invalid(
                    JOINTS_FIELD,
                    format!(
                        "'{s}' has an empty joint name; expected names or globs separated by \
                         commas (Spine*,Neck,Head,*Arm*) or a preset (upper-body, lower-body)"
                    ),
                ));
            }
            patterns.push(match p.to_ascii_lowercase().as_str() {
                "upper-body" | "upper_body" => JointPattern::Preset(BodyPart::Upper),
                "lower-body" | "lower_body" => JointPattern::Preset(BodyPart::Lower),
                _ if p.contains(['*', '?']) => JointPattern::Glob(p.to_string()),
                _ => JointPattern::Name(p.to_string()),
            });
        }
        Ok(JointSelection {
            patterns,
            text: s.trim().to_string(),
        })
    }
}

impl fmt::Display for JointSelection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.text)
    }
}

/// The name with one `namespace:` prefix stripped.
fn stripped(name: &str) -> &str {
    name.split_once(':').map_or(name, |(_, rest)| rest)
}

/// Whether `name` matches the glob `pattern` (`*`, `?`), case-insensitively.
pub fn glob_match(pattern: &str, name: &str) -> bool {
    let p: Vec<char> = pattern.to_lowercase().chars().collect();
    let n: Vec<char> = name.to_lowercase().chars().collect();
    // Iterative matcher with backtracking to the last `*`.
    let (mut pi, mut ni) = (0, 0);
    let mut star: Option<(usize, usize)> = None;
    while ni < n.len() {
        if pi < p.len() && (p[pi] == '?' || p[pi] == n[ni]) {
            pi += 1;
            ni += 1;
        } else if pi < p.len() && p[pi] == '*' {
            star = Some((pi, ni));
            pi += 1;
        } else if let Some((sp, sn)) = star {
            pi = sp + 1;
            ni = sn + 1;
            star = Some((sp, sn + 1));
        } else {
            return false;
        }
    }
    p[pi..].iter().all(|&c| c == '*')
}

impl JointSelection {
    /// The parsed patterns.
    pub fn patterns(&self) -> &[JointPattern] {
        &self.patterns
    }

    /// The selected joints of `skeleton` (indices, sorted, unique). `contact_joints` feeds the
    /// presets ([`body_parts`]). A pattern that selects nothing is an error with close matches.
    pub fn resolve(&self, skeleton: &Skeleton, contact_joints: &[usize]) -> Result<Vec<usize>> {
        let mut selected = vec![false; skeleton.len()];
        for pattern in &self.patterns {
            match pattern {
                JointPattern::Preset(part) => {
                    let parts = body_parts(skeleton, contact_joints)?;
                    let set = match part {
                        BodyPart::Upper => parts.upper,
                        BodyPart::Lower => parts.lower,
                    };
                    for j in set {
                        selected[j] = true;
                    }
                }
                JointPattern::Name(name) => {
                    let found = skeleton
                        .joints()
                        .iter()
                        .position(|j| j.name == *name)
                        .or_else(|| {
                            skeleton
                                .joints()
                                .iter()
                                .position(|j| stripped(&j.name) == name.as_str())
                        });
                    let Some(j) = found else {
                        return Err(invalid(
                            JOINTS_FIELD,
                            format!(
                                "no joint named '{name}'{}",
                                close_matches_message(skeleton, name)
                            ),
                        ));
                    };
                    selected[j] = true;
                }
                JointPattern::Glob(glob) => {
                    let mut any = false;
                    for (j, joint) in skeleton.joints().iter().enumerate() {
                        if glob_match(glob, &joint.name) || glob_match(glob, stripped(&joint.name))
                        {
                            selected[j] = true;
                            any = true;
                        }
                    }
                    if !any {
                        let literal: String = glob.chars().filter(|c| !"*?".contains(*c)).collect();
                        return Err(invalid(
                            JOINTS_FIELD,
                            format!(
                                "no joint matches '{glob}'{}",
                                close_matches_message(skeleton, &literal)
                            ),
                        ));
                    }
                }
            }
        }
        Ok((0..skeleton.len()).filter(|&j| selected[j]).collect())
    }
}

/// The upper/lower split of a skeleton (see [`body_parts`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BodyParts {
    /// The hip joint: the first joint below the root (the root included) with two or more
    /// children.
    pub hip: usize,
    /// The upper body, sorted.
    pub upper: Vec<usize>,
    /// The lower body, sorted (the root and the hip chain included).
    pub lower: Vec<usize>,
}

/// Splits a skeleton into upper and lower body by topology, for bipeds and similar bodies:
/// 1. From the root, follow single-child joints down to the **hip**, the first joint with two or
///    more children.
/// 2. The **lower body** is the root-to-hip chain plus every branch of the hip that holds a
///    contact joint (the legs, whose feet or toes touch the ground).
/// 3. The **upper body** is every other branch of the hip (spine, arms, head, tail).
///
/// For the Mixamo skeleton this is exactly [R]'s split (Hips and legs vs Spine and above). It is an
/// error when the skeleton is a single chain, or when either part comes out empty (no contact
/// joints, or contacts on every branch as in a quadruped whose front legs hang off the spine).
pub fn body_parts(skeleton: &Skeleton, contact_joints: &[usize]) -> Result<BodyParts> {
    let n = skeleton.len();
    let mut chain = vec![0usize];
    let mut hip = 0;
    loop {
        let children: Vec<usize> = skeleton.children(hip).collect();
        match children.len() {
            0 => {
                return Err(invalid(
                    JOINTS_FIELD,
                    "cannot derive upper-body/lower-body: the skeleton is a single chain with no \
                     branching joint; list the joints by name instead",
                ));
            }
            1 => {
                hip = children[0];
                chain.push(hip);
            }
            _ => break,
        }
    }
    // subtree[j]: the hip branch (child of the hip) that j lies in.
    let mut branch: Vec<Option<usize>> = vec![None; n];
    for j in 0..n {
        if let Some(p) = skeleton.joint(j).parent {
            branch[j] = if p == hip { Some(j) } else { branch[p] };
        }
    }
    let legs: Vec<usize> = skeleton
        .children(hip)
        .filter(|&c| {
            contact_joints
                .iter()
                .any(|&k| k < n && branch[k] == Some(c))
        })
        .collect();
    let mut lower: Vec<usize> = chain.clone();
    let mut upper = Vec::new();
    for (j, b) in branch.iter().enumerate() {
        match *b {
            Some(b) if legs.contains(&b) => lower.push(j),
            Some(_) => upper.push(j),
            None => {}
        }
    }
    lower.sort_unstable();
    lower.dedup();
    let hip_name = &skeleton.joint(hip).name;
    if legs.is_empty() {
        return Err(invalid(
            JOINTS_FIELD,
            format!(
                "cannot derive upper-body/lower-body: no branch of the hip joint '{hip_name}' \
                 holds a contact joint; list the joints by name instead"
            ),
        ));
    }
    if upper.is_empty() {
        return Err(invalid(
            JOINTS_FIELD,
            format!(
                "cannot derive upper-body/lower-body: every branch of the hip joint '{hip_name}' \
                 holds a contact joint; list the joints by name instead"
            ),
        ));
    }
    Ok(BodyParts { hip, upper, lower })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::{Channel, Joint};
    use glam::DVec3;

    fn skel(spec: &[(&str, Option<usize>)]) -> Skeleton {
        Skeleton::new(
            spec.iter()
                .map(|&(name, parent)| Joint {
                    name: name.into(),
                    parent,
                    offset: DVec3::Y,
                    channels: vec![Channel::Zrotation, Channel::Xrotation, Channel::Yrotation],
                    end_sites: vec![],
                })
                .collect(),
        )
        .unwrap()
    }

    /// Root → Pelvis (single child) → {LeftUpLeg → LeftFoot, RightUpLeg → RightFoot, Spine → Neck
    /// → Head, Spine → LeftArm}.
    fn biped() -> Skeleton {
        skel(&[
            ("Root", None),
            ("mixamorig:Pelvis", Some(0)),
            ("LeftUpLeg", Some(1)),
            ("LeftFoot", Some(2)),
            ("RightUpLeg", Some(1)),
            ("RightFoot", Some(4)),
            ("Spine", Some(1)),
            ("Neck", Some(6)),
            ("Head", Some(7)),
            ("LeftArm", Some(6)),
        ])
    }

    #[test]
    fn frame_and_second_ranges_resolve() {
        let r: FrameRanges = "0-30, 60-end".parse().unwrap();
        assert_eq!(r.resolve(30.0, 100).unwrap(), vec![0..30, 60..100]);
        // Seconds in the clip's own rate: 1.0 s at 24 fps is frame 24; 0.1 s rounds up to 3.
        let s: FrameRanges = "0-1.0s,3.0s-end".parse().unwrap();
        assert_eq!(s.resolve(24.0, 100).unwrap(), vec![0..24, 72..100]);
        let t: FrameRanges = "0.1s-0.5s".parse().unwrap();
        assert_eq!(t.resolve(24.0, 100).unwrap(), vec![3..12]);
        // Overlaps and touching ranges merge, order does not matter.
        let m: FrameRanges = "50-end,0-10,5-20,20-25".parse().unwrap();
        assert_eq!(m.resolve(30.0, 60).unwrap(), vec![0..25, 50..60]);
        assert_eq!(m.to_string(), "50-end,0-10,5-20,20-25");
    }

    #[test]
    fn bad_ranges_are_clear_errors() {
        let msg = |s: &str, frames: usize| -> String {
            match s.parse::<FrameRanges>() {
                Err(e) => e.to_string(),
                Ok(r) => r.resolve(30.0, frames).unwrap_err().to_string(),
            }
        };
        assert!(msg("", 10).contains("no ranges given"), "{}", msg("", 10));
        assert!(msg("5-5", 10).contains("is empty"));
        assert!(msg("8-3", 10).contains("is inverted"));
        assert!(msg("2s-1s", 100).contains("is inverted"));
        assert!(
            msg("0-11", 10).contains("outside the clip"),
            "{}",
            msg("0-11", 10)
        );
        assert!(msg("10-end", 10).contains("outside the clip"));
        assert!(msg("abc", 10).contains("not a range"));
        assert!(msg("0-x", 10).contains("not a frame number"));
        assert!(msg("0-1.5", 10).contains("whole numbers"));
        assert!(msg("0-10,", 10).contains("empty range between commas"));
        assert!(msg("-3-5", 10).contains("not a range"));
        assert!(msg("0-1-2", 10).contains("not a range"));
    }

    #[test]
    fn ranges_map_between_rates_by_time() {
        // 24 fps clip of 33 frames → 30 fps clip of 41 frames: frame 8 (0.333 s) → 10, end → 41.
        let m = map_ranges(&[0..8, 24..33], 24.0, 33, 30.0, 41).unwrap();
        assert_eq!(m, vec![0..10, 30..41]);
        // Identity at the same rate.
        assert_eq!(
            map_ranges(std::slice::from_ref(&(3..7)), 30.0, 10, 30.0, 10).unwrap(),
            vec![3..7]
        );
        // A one-frame range at 120 fps can vanish at 30 fps.
        assert!(map_ranges(std::slice::from_ref(&(1..2)), 120.0, 100, 30.0, 25).is_err());
    }

    #[test]
    fn lengths_parse() {
        assert_eq!("60".parse::<Length>().unwrap(), Length::Frames(60));
        assert_eq!("2s".parse::<Length>().unwrap().frames(30.0), 60);
        assert_eq!("0.1s".parse::<Length>().unwrap().frames(30.0), 3);
        assert!("2 m".parse::<Length>().is_err());
        assert!("-1s".parse::<Length>().is_err());
    }

    #[test]
    fn globs() {
        assert!(glob_match("Spine*", "Spine2"));
        assert!(glob_match("*arm*", "LeftForeArm"));
        assert!(glob_match("?eck", "Neck"));
        assert!(!glob_match("Spine?", "Spine"));
        assert!(glob_match("*", ""));
        assert!(glob_match("a*b*c", "axxbyyc"));
        assert!(!glob_match("a*b*c", "axxbyy"));
    }

    #[test]
    fn joint_selection_names_globs_and_errors() {
        let s = biped();
        let sel: JointSelection = "Spine*,Neck,Head,*Arm*".parse().unwrap();
        assert_eq!(sel.resolve(&s, &[3, 5]).unwrap(), vec![6, 7, 8, 9]);
        // Namespace-stripped exact names.
        let p: JointSelection = "Pelvis".parse().unwrap();
        assert_eq!(p.resolve(&s, &[]).unwrap(), vec![1]);
        let err = "Hed"
            .parse::<JointSelection>()
            .unwrap()
            .resolve(&s, &[])
            .unwrap_err();
        assert!(err.to_string().contains("close matches: Head"), "{err}");
        let err = "Tail*"
            .parse::<JointSelection>()
            .unwrap()
            .resolve(&s, &[])
            .unwrap_err();
        assert!(
            err.to_string().contains("no joint matches 'Tail*'"),
            "{err}"
        );
        assert!("Neck,,Head".parse::<JointSelection>().is_err());
    }

    #[test]
    fn presets_split_at_the_hip() {
        let s = biped();
        let parts = body_parts(&s, &[3, 5]).unwrap();
        assert_eq!(parts.hip, 1);
        assert_eq!(parts.lower, vec![0, 1, 2, 3, 4, 5]);
        assert_eq!(parts.upper, vec![6, 7, 8, 9]);
        let up: JointSelection = "upper-body".parse().unwrap();
        assert_eq!(up.resolve(&s, &[3, 5]).unwrap(), parts.upper);
        let low: JointSelection = "lower-body,Head".parse().unwrap();
        assert_eq!(low.resolve(&s, &[3, 5]).unwrap(), vec![0, 1, 2, 3, 4, 5, 8]);
        // No contacts, contacts on every branch, a chain: errors.
        assert!(
            body_parts(&s, &[])
                .unwrap_err()
                .to_string()
                .contains("no branch")
        );
        assert!(
            body_parts(&s, &[3, 5, 8])
                .unwrap_err()
                .to_string()
                .contains("every branch")
        );
        let chain = skel(&[("A", None), ("B", Some(0)), ("C", Some(1))]);
        assert!(
            body_parts(&chain, &[2])
                .unwrap_err()
                .to_string()
                .contains("single chain")
        );
    }
}
