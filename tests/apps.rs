//! The applications end to end (MODEL.md §5, issue 4) on ONE tiny model of the shipped
//! Quaternius walk loop (`data/quaternius_human-Walk_Loop.bvh`, 33 frames at 24 fps → 41 model
//! frames at 30 fps), trained once per test binary with `sinmdm train --preset tiny --steps 150`.
//!
//! The references are a clip the model never saw on the same skeleton ("novel": the walk played
//! backwards with both upper arms turned by 35°) and the training clip itself. Properties:
//! * kept frames / channels come back exactly (library: bit for bit on K = 1; through BVH: to the
//!   file's 6 decimals), synthesized parts differ between seeds, a seed reproduces the bytes;
//! * harmonization ends closer to the content in low-passed features than a free sample;
//! * crowd members differ pairwise; every BVH output re-parses, every glTF output validates;
//! * bad input fails with a clear message and without a panic.

use crate::util::{
    data, read_clip, read_motion, reference, scratch, sinmdm, sinmdm_bin, sinmdm_fails, sinmdm_ok,
    stderr, validate_gltf,
};
use sinmdm::apps::compose::{Composition, compose};
use sinmdm::apps::crowd::crowd;
use sinmdm::apps::expand::{Expansion, expand};
use sinmdm::apps::harmonize::harmonize;
use sinmdm::apps::inbetween::{inbetween, inbetween_mask};
use sinmdm::apps::{Reference, Sampling};
use sinmdm::model::device::{DeviceKind, device};
use sinmdm::model::features::Features as ModelFeatures;
use sinmdm::model::sampler::hooks::low_pass;
use sinmdm::motion::mask::{FrameRanges, JointSelection};
use sinmdm::motion::representation::{SlotKind, channels_for_joints};
use sinmdm::motion::units::TrimStart;
use sinmdm::motion::{Channel, bvh, fk};
use sinmdm::{GenerateOptions, Generator};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Instant;

/// The shared model and reference files.
struct Fixture {
    model: PathBuf,
    walk: PathBuf,
    novel: PathBuf,
    shifted: PathBuf,
}

fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let dir = scratch("fixture");
        let walk = data("quaternius_human-Walk_Loop.bvh");
        let model = dir.join("walk.model");
        let started = Instant::now();
        sinmdm_ok([
            "train".as_ref(),
            walk.as_os_str(),
            "-o".as_ref(),
            model.as_os_str(),
            "--preset".as_ref(),
            "tiny".as_ref(),
            "--steps".as_ref(),
            "150".as_ref(),
        ]);
        println!(
            "trained the tiny model in {:.1} s",
            started.elapsed().as_secs_f64()
        );
        let novel = dir.join("novel.bvh");
        write_novel(&walk, &novel);
        let shifted = dir.join("shifted.bvh");
        write_shifted(&walk, &shifted);
        Fixture {
            model,
            walk,
            novel,
            shifted,
        }
    })
}

/// The walk backwards with both upper arms turned by 35° about their Z channel.
fn write_novel(walk: &Path, out: &Path) {
    let mut m = read_motion(walk);
    let n = m.frame_count();
    let rows: Vec<Vec<f64>> = (0..n).map(|f| m.frames.row(n - 1 - f).to_vec()).collect();
    for (f, row) in rows.iter().enumerate() {
        m.frames.row_mut(f).copy_from_slice(row);
    }
    for name in ["DEF-upper_arm.L", "DEF-upper_arm.R"] {
        let j = m.skeleton.find(name).expect("the walk has upper arms");
        let k = m
            .skeleton
            .joint(j)
            .channels
            .iter()
            .position(|&c| c == Channel::Zrotation);
        let c = m.skeleton.channel_start(j) + k.expect("a Z rotation channel");
        for f in 0..n {
            m.frames.row_mut(f)[c] += 35.0;
        }
    }
    bvh::write_file(&m, out).expect("write the novel clip");
}

/// The walk loop (in place, frame 32 = frame 0) started half a cycle later: the same motion in
/// another phase, which a free sample of the model does not follow.
fn write_shifted(walk: &Path, out: &Path) {
    let mut m = read_motion(walk);
    let n = m.frame_count();
    let rows: Vec<Vec<f64>> = (0..n)
        .map(|f| m.frames.row((f + 16) % (n - 1)).to_vec())
        .collect();
    for (f, row) in rows.iter().enumerate() {
        m.frames.row_mut(f).copy_from_slice(row);
    }
    bvh::write_file(&m, out).expect("write the shifted clip");
}

fn generator() -> Generator {
    let dev = device(DeviceKind::Flex).unwrap();
    Generator::load(&fixture().model, &dev).unwrap()
}

fn quiet() -> impl FnMut(usize, usize) {
    |_, _| {}
}

/// Largest |a − b| over the positions where `select(channel, frame)` holds, and how many
/// positions were compared; prints where the largest one lies.
fn max_diff(
    a: &ModelFeatures,
    b: &ModelFeatures,
    select: impl Fn(usize, usize) -> bool,
) -> (f32, usize) {
    assert_eq!((a.channels(), a.frames()), (b.channels(), b.frames()));
    let (mut worst, mut n, mut at) = (0f32, 0, (0, 0));
    for c in 0..a.channels() {
        for f in 0..a.frames() {
            if select(c, f) {
                let d = (a.channel(c)[f] - b.channel(c)[f]).abs();
                if d > worst {
                    (worst, at) = (d, (c, f));
                }
                n += 1;
            }
        }
    }
    if worst > 0.0 {
        println!(
            "  largest difference {worst:.3e} at channel {}, frame {}",
            at.0, at.1
        );
    }
    (worst, n)
}

/// Which values of a re-read BVH output can be compared with the model's: not the contact
/// slots (recomputed from FK) and not the root velocity of frame 0 (`v[0] := v[1]` on encoding,
/// ignored on decoding).
fn comparable(g: &Generator) -> impl Fn(usize, usize) -> bool {
    let rep = &g.meta().representation;
    let mut contacts = vec![false; rep.channels()];
    let mut root = 0;
    for s in &rep.layout.slots {
        match s.kind {
            SlotKind::Contact { .. } => contacts[s.offset..s.offset + 6].fill(true),
            SlotKind::Root => root = s.offset,
            _ => {}
        }
    }
    move |c, f| !contacts[c] && !(f == 0 && (c == root || c == root + 2))
}

/// Mean per-frame L2 distance of the factor-2 low-passed features (MODEL.md §5.5 φ) over the
/// first `frames` (even) frames.
fn low_pass_distance(a: &ModelFeatures, b: &ModelFeatures) -> f64 {
    let frames = a.frames().min(b.frames()) & !1;
    let mut per_frame = vec![0f64; frames];
    let (mut la, mut lb) = (vec![0f32; frames], vec![0f32; frames]);
    for c in 0..a.channels() {
        low_pass(&a.channel(c)[..frames], &mut la);
        low_pass(&b.channel(c)[..frames], &mut lb);
        for f in 0..frames {
            per_frame[f] += f64::from(la[f] - lb[f]).powi(2);
        }
    }
    per_frame.iter().map(|v| v.sqrt()).sum::<f64>() / frames as f64
}

/// A BVH output re-read as model features (no trim), with its frame count and frame time.
fn output_features(path: &Path, g: &Generator) -> (ModelFeatures, usize, f64) {
    let motion = read_motion(path);
    let clip = read_clip(path, g.meta(), TrimStart::None);
    let r = Reference::new(g.meta(), &clip).expect("the output is on the model's skeleton");
    (r.features, motion.frame_count(), motion.frame_time)
}

fn path_args(parts: &[&dyn AsRef<std::ffi::OsStr>]) -> Vec<std::ffi::OsString> {
    parts.iter().map(|p| p.as_ref().to_os_string()).collect()
}

// ---------------------------------------------------------------------------------------------
// Library properties.

/// The largest violation of the representation's valid values over a batch: rows of each 6D
/// group off unit length or off orthogonal, channels outside their bounds (contacts, pads).
fn invalidity(g: &Generator, batch: &[ModelFeatures]) -> f32 {
    let layout = &g.meta().representation.layout;
    let bounds = layout.value_bounds();
    let mut worst = 0f32;
    for f in batch {
        for t in 0..f.frames() {
            let v = |c: usize| f.channel(c)[t];
            for (c, &(lo, hi)) in bounds.iter().enumerate() {
                worst = worst.max(lo - v(c)).max(v(c) - hi);
            }
            for slot in &layout.slots {
                if let SlotKind::Rotation { .. } = slot.kind {
                    let r: Vec<f32> = (0..6).map(|k| v(slot.offset + k)).collect();
                    let dot =
                        |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f32>();
                    worst = worst
                        .max((dot(&r[..3], &r[..3]) - 1.0).abs())
                        .max((dot(&r[3..], &r[3..]) - 1.0).abs())
                        .max(dot(&r[..3], &r[3..]).abs());
                }
            }
        }
    }
    worst
}

#[test]
fn sampling_projects_onto_valid_values_unless_told_not_to() {
    let mut g = generator();
    let opts = GenerateOptions {
        sampler: sinmdm::model::sampler::SamplerKind::RespacedDdpm { steps: 10 },
        ..GenerateOptions::new(40, 3, 5)
    };
    assert!(g.projects());
    let projected = g.sample_features(&opts, &mut quiet()).unwrap().into_items();
    let bad = invalidity(&g, &projected);
    assert!(bad < 1e-5, "projected samples off the valid set by {bad}");
    g.set_project(false);
    let raw = g.sample_features(&opts, &mut quiet()).unwrap().into_items();
    let bad = invalidity(&g, &raw);
    // A 150-step model's raw prediction is visibly off: the projection is doing the work.
    assert!(bad > 1e-2, "raw samples off the valid set by only {bad}");
}

#[test]
fn inbetween_keeps_the_reference_exactly_and_varies_the_gap() {
    let g = generator();
    let r = reference(&fixture().novel, g.meta());
    assert_eq!(r.frames(), 41);
    let a = inbetween(&g, &r, None, &Sampling::new(2, 1), &mut quiet()).unwrap();
    let b = inbetween(&g, &r, None, &Sampling::new(1, 2), &mut quiet()).unwrap();
    let k = a.keep.clone().unwrap();
    assert_eq!(a.features.len(), 2);
    assert_eq!(a.features[0].frames(), 41);
    let kept = |c: usize, f: usize| k.channel(c)[f] >= 1.0;
    let gap = |c: usize, f: usize| k.channel(c)[f] <= 0.0;
    let (err, n) = max_diff(&a.features[0], &r.features, kept);
    println!("in-betweening: kept values {n}, max error {err:e}");
    assert_eq!(err, 0.0);
    let (d_items, _) = max_diff(&a.features[0], &a.features[1], gap);
    let (d_seeds, _) = max_diff(&a.features[0], &b.features[0], gap);
    let (d_ref, _) = max_diff(&a.features[0], &r.features, gap);
    println!("gap: item vs item {d_items:.3}, seed vs seed {d_seeds:.3}, vs reference {d_ref:.3}");
    assert!(d_items > 1e-2 && d_seeds > 1e-2 && d_ref > 1e-2);
    // FK on the fully kept frames: frame 0 in world space (the output is anchored at the
    // reference's start), frame 40 relative to the root (the gap moved the root).
    let pa = fk::world_positions(&a.clips[0]);
    let pr = fk::world_positions(&r.clip);
    let mut worst = 0f64;
    for (f, relative) in [(0, false), (40, true)] {
        assert!((0..k.channels()).all(|c| k.channel(c)[f] >= 1.0));
        let (ra, rr) = if relative {
            (pa[f][0], pr[f][0])
        } else {
            Default::default()
        };
        for (x, y) in pa[f].iter().zip(&pr[f]) {
            worst = worst.max(((*x - ra) - (*y - rr)).length());
        }
    }
    println!("in-betweening: FK error on the kept frames {worst:.2e} m");
    assert!(worst < 1e-4, "{worst}");
}

#[test]
fn expansion_keeps_the_middle_and_synthesizes_both_ends() {
    let g = generator();
    let r = reference(&fixture().novel, g.meta());
    let exp = Expansion {
        before: 9,
        after: 6,
    };
    let a = expand(&g, &r, &exp, &Sampling::new(1, 4), &mut quiet()).unwrap();
    let b = expand(&g, &r, &exp, &Sampling::new(1, 5), &mut quiet()).unwrap();
    assert_eq!(a.features[0].frames(), 9 + 41 + 6);
    assert_eq!(a.clips[0].frame_count(), 56);
    let k = a.keep.clone().unwrap();
    let (err, n) = max_diff(&a.features[0], &a.reference, |c, f| k.channel(c)[f] >= 1.0);
    assert!(n > 0);
    assert_eq!(err, 0.0);
    // The kept part is the reference itself, shifted by the prefix.
    for c in 0..r.features.channels() {
        assert_eq!(&a.reference.channel(c)[9..50], r.features.channel(c));
    }
    let (d_pre, _) = max_diff(&a.features[0], &b.features[0], |_, f| f < 9);
    let (d_suf, _) = max_diff(&a.features[0], &b.features[0], |_, f| f >= 50);
    println!(
        "expansion: kept max error {err:e}; seeds differ by {d_pre:.3} (prefix), {d_suf:.3} (suffix)"
    );
    // Constrained by the kept middle, the tiny fixture's ends vary less than free samples do,
    // and by how much depends on the trained model: over three training seeds and four pairs
    // of sampling seeds each, 0.0008 to 0.067 (the default seed's model: 0.0008 to 0.002).
    // Ignored seeds, or ends copied from anywhere, give 0; f32 noise is about 1e-6.
    assert!(d_pre > 2e-4 && d_suf > 2e-4, "{d_pre} {d_suf}");
}

#[test]
fn composition_keeps_the_selected_joints() {
    let g = generator();
    let rep = &g.meta().representation;
    let r = reference(&fixture().novel, g.meta());
    let upper: JointSelection = "upper-body".parse().unwrap();
    let joints = upper.resolve(&rep.skeleton, &rep.contacts.joints).unwrap();
    let names: Vec<&str> = joints
        .iter()
        .map(|&j| rep.skeleton.joint(j).name.as_str())
        .collect();
    assert!(
        names.contains(&"DEF-head") && names.contains(&"DEF-hand.L"),
        "{names:?}"
    );
    assert!(
        !names.contains(&"DEF-hips") && !names.contains(&"DEF-shin.R"),
        "{names:?}"
    );
    let comp = Composition {
        joints: joints.clone(),
        ..Composition::default()
    };
    let a = compose(&g, &r, &comp, &Sampling::new(1, 6), &mut quiet()).unwrap();
    let b = compose(&g, &r, &comp, &Sampling::new(1, 7), &mut quiet()).unwrap();
    let chans = channels_for_joints(rep, &joints);
    let (err, n) = max_diff(&a.features[0], &r.features, |c, _| chans.contains(&c));
    assert_eq!(n, chans.len() * 41);
    assert_eq!(err, 0.0);
    let (d, _) = max_diff(&a.features[0], &b.features[0], |c, _| !chans.contains(&c));
    println!(
        "composition: {} kept channels exact; the rest differs by {d:.3} between seeds",
        chans.len()
    );
    // With the upper body fixed the rest varies less than a free sample (0.006 with the default
    // sampler on the tiny fixture), still far above f32 noise.
    assert!(d > 2e-3);
    // Without the constraint the upper body would be the model's own.
    let free = g
        .sample_features(&GenerateOptions::new(41, 1, 6), &mut quiet())
        .unwrap()
        .item(0);
    let (d_free, _) = max_diff(&free, &r.features, |c, _| chans.contains(&c));
    assert!(d_free > 0.1, "{d_free}");
}

#[test]
fn harmonization_follows_the_content_more_than_a_free_sample() {
    let g = generator();
    // Style transfer of the walk in another phase: the output follows the content's phase.
    let r = reference(&fixture().shifted, g.meta());
    for seed in [11u64, 12, 13] {
        let out = harmonize(&g, &r, None, &Sampling::new(1, seed), &mut quiet()).unwrap();
        assert_eq!(
            out.features[0].frames(),
            40,
            "ILVR truncates to an even length"
        );
        let free = g
            .sample_features(&GenerateOptions::new(40, 1, seed), &mut quiet())
            .unwrap()
            .item(0);
        let d_out = low_pass_distance(&out.features[0], &r.features);
        let d_free = low_pass_distance(&free, &r.features);
        println!(
            "harmonization seed {seed}: low-pass distance to the content {d_out:.3} vs free sample {d_free:.3}"
        );
        assert!(d_out < d_free);
    }

    // Partial: the shifted walk's legs over the second half, pasted onto a base motion of the
    // model; compared where it was pasted.
    let rep = &g.meta().representation;
    let r = reference(&fixture().shifted, g.meta());
    let legs: JointSelection = "lower-body".parse().unwrap();
    let region = Composition {
        joints: legs.resolve(&rep.skeleton, &rep.contacts.joints).unwrap(),
        trajectory: false,
        frames: vec![],
    };
    let chans = channels_for_joints(rep, &region.joints);
    let pick = |f: &ModelFeatures| {
        let data = chans
            .iter()
            .flat_map(|&c| f.channel(c)[..40].to_vec())
            .collect();
        ModelFeatures::new(chans.len(), 40, data).unwrap()
    };
    for seed in [13u64, 14] {
        let out = harmonize(&g, &r, Some(&region), &Sampling::new(1, seed), &mut quiet()).unwrap();
        let free = g
            .sample_features(&GenerateOptions::new(40, 1, seed + 10), &mut quiet())
            .unwrap()
            .item(0);
        let d_out = low_pass_distance(&pick(&out.features[0]), &pick(&out.reference));
        let d_free = low_pass_distance(&pick(&free), &pick(&out.reference));
        println!(
            "partial harmonization seed {seed}: distance to y0 on the legs {d_out:.3} vs free sample {d_free:.3}"
        );
        assert!(d_out < d_free);
    }
}

#[test]
fn crowd_members_differ_pairwise() {
    let g = generator();
    let members = crowd(&g, 41, 2.0, &Sampling::new(4, 21), &mut quiet()).unwrap();
    assert_eq!(members.len(), 4);
    let feats: Vec<ModelFeatures> = members
        .iter()
        .map(|m| Reference::new(g.meta(), &m.clip).unwrap().features)
        .collect();
    let rotation = |c: usize| c < 6 * g.meta().representation.skeleton.len();
    for i in 0..4 {
        assert_eq!(members[i].clip.frame_count(), 41);
        for j in 0..i {
            let (d, _) = max_diff(&feats[i], &feats[j], |c, _| rotation(c));
            assert!(d > 1e-2, "members {i} and {j} differ by only {d}");
            assert!((members[i].offset - members[j].offset).length() >= 2.0 - 1e-9);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The commands, end to end.

#[test]
fn cli_inbetween_keeps_ranges_and_reproduces_bytes() {
    let fx = fixture();
    let g = generator();
    let dir = scratch("inbetween");
    let out = dir.join("inb.bvh");
    let run = |out: &Path, seed: &str| {
        sinmdm_ok(path_args(&[
            &"inbetween",
            &fx.model,
            &"--ref",
            &fx.novel,
            &"-o",
            &out,
            &"--keep",
            &"0-0.3s,1.0s-end",
            &"--seed",
            &seed,
        ]))
    };
    let log = run(&out, "3");
    println!("{log}");
    let (o, frames, ft) = output_features(&out, &g);
    assert_eq!(frames, 41);
    assert!((ft - 1.0 / 30.0).abs() < 1e-8, "{ft}");
    let r = reference(&fx.novel, g.meta());
    let ranges = r
        .model_ranges(&"0-0.3s,1.0s-end".parse::<FrameRanges>().unwrap())
        .unwrap();
    assert_eq!(ranges, vec![0..10, 30..41]);
    let k = inbetween_mask(o.channels(), 41, &ranges).unwrap();
    let ok = comparable(&g);
    let (err, n) = max_diff(&o, &r.features, |c, f| k.channel(c)[f] >= 1.0 && ok(c, f));
    println!("inbetween via BVH: {n} kept values, max error {err:.2e}");
    assert!(err < 1e-4, "{err}");
    // Same seed, same bytes; another seed, another gap.
    let again = dir.join("again.bvh");
    run(&again, "3");
    assert_eq!(std::fs::read(&out).unwrap(), std::fs::read(&again).unwrap());
    let other = dir.join("other.bvh");
    run(&other, "4");
    let (o2, _, _) = output_features(&other, &g);
    let (d, _) = max_diff(&o, &o2, |c, f| k.channel(c)[f] <= 0.0 && ok(c, f));
    assert!(d > 1e-2, "{d}");
    let sidecar: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("inb.bvh.json")).unwrap()).unwrap();
    assert_eq!(sidecar["command"], "inbetween");
    assert_eq!(sidecar["seed"], 3);
    assert_eq!(
        sidecar["parameters"]["keep_model_frames"],
        serde_json::json!([[0, 10], [30, 41]])
    );

    // Default keep, two results, glTF.
    let glb = dir.join("inb.glb");
    sinmdm_ok(path_args(&[
        &"inbetween",
        &fx.model,
        &"--ref",
        &fx.walk,
        &"-o",
        &glb,
        &"--count",
        &"2",
    ]));
    validate_gltf(&glb);
}

#[test]
fn cli_expand_adds_frames_around_the_reference() {
    let fx = fixture();
    let g = generator();
    let dir = scratch("expand");
    let out = dir.join("exp.bvh");
    let log = sinmdm_ok(path_args(&[
        &"expand",
        &fx.model,
        &"--ref",
        &fx.novel,
        &"-o",
        &out,
        &"--before",
        &"0.5s",
        &"--after",
        &"10",
    ]));
    println!("{log}");
    let (o, frames, _) = output_features(&out, &g);
    assert_eq!(frames, 15 + 41 + 10);
    let r = reference(&fx.novel, g.meta());
    let ok = comparable(&g);
    // Fully kept frames: 15+6 … 15+41−6.
    let mut worst = 0f32;
    for c in (0..o.channels()).filter(|&c| ok(c, 1)) {
        for f in 21..=50 {
            worst = worst.max((o.channel(c)[f] - r.features.channel(c)[f - 15]).abs());
        }
    }
    println!("expand via BVH: kept max error {worst:.2e}");
    assert!(worst < 1e-4, "{worst}");
    let glb = dir.join("exp.glb");
    sinmdm_ok(path_args(&[
        &"expand", &fx.model, &"--ref", &fx.walk, &"-o", &glb,
    ]));
    validate_gltf(&glb);
    let sidecar: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("exp.glb.json")).unwrap()).unwrap();
    // Default: ⌊0.15·41⌋ = 6 on each side.
    assert_eq!(sidecar["frames"], 53);
}

#[test]
fn cli_compose_keeps_the_listed_joints() {
    let fx = fixture();
    let g = generator();
    let rep = &g.meta().representation;
    let dir = scratch("compose");
    let out = dir.join("comp.bvh");
    sinmdm_ok(path_args(&[
        &"compose",
        &fx.model,
        &"--ref",
        &fx.novel,
        &"-o",
        &out,
        &"--joints",
        &"DEF-spine*,DEF-neck,DEF-head,*arm*,*hand*",
        &"--seed",
        &"2",
    ]));
    let (o, frames, _) = output_features(&out, &g);
    assert_eq!(frames, 41);
    let sel: JointSelection = "DEF-spine*,DEF-neck,DEF-head,*arm*,*hand*".parse().unwrap();
    let joints = sel.resolve(&rep.skeleton, &rep.contacts.joints).unwrap();
    // 3 spine joints, neck, head, 2 upper arms, 2 forearms, 2 hands.
    assert_eq!(joints.len(), 11);
    let chans = channels_for_joints(rep, &joints);
    let r = reference(&fx.novel, g.meta());
    let ok = comparable(&g);
    let (err, _) = max_diff(&o, &r.features, |c, f| chans.contains(&c) && ok(c, f));
    println!(
        "compose via BVH: {} joints, kept max error {err:.2e}",
        joints.len()
    );
    assert!(err < 1e-4, "{err}");

    let gltf = dir.join("comp.gltf");
    sinmdm_ok(path_args(&[
        &"compose",
        &fx.model,
        &"--ref",
        &fx.novel,
        &"-o",
        &gltf,
        &"--joints",
        &"upper-body",
        &"--keep",
        &"0-0.2s",
        &"--trajectory",
    ]));
    validate_gltf(&gltf);
}

#[test]
fn cli_harmonize_transfers_and_harmonizes_partially() {
    let fx = fixture();
    let g = generator();
    let dir = scratch("harmonize");
    let out = dir.join("harm.bvh");
    sinmdm_ok(path_args(&[
        &"harmonize",
        &"--style",
        &fx.model,
        &"--content",
        &fx.shifted,
        &"-o",
        &out,
        &"--seed",
        &"8",
    ]));
    let free = dir.join("free.bvh");
    sinmdm_ok(path_args(&[
        &"generate",
        &fx.model,
        &"-o",
        &free,
        &"--frames",
        &"40",
        &"--seed",
        &"8",
    ]));
    let (o, frames, _) = output_features(&out, &g);
    assert_eq!(frames, 40);
    let (f, _, _) = output_features(&free, &g);
    let r = reference(&fx.shifted, g.meta());
    let (d_out, d_free) = (
        low_pass_distance(&o, &r.features),
        low_pass_distance(&f, &r.features),
    );
    println!(
        "harmonize via BVH: low-pass distance to the content {d_out:.3} vs generate {d_free:.3}"
    );
    assert!(d_out < d_free);

    let glb = dir.join("harm.glb");
    sinmdm_ok(path_args(&[
        &"harmonize",
        &"--style",
        &fx.model,
        &"--content",
        &fx.novel,
        &"-o",
        &glb,
        &"--joints",
        &"*arm*",
        &"--keep",
        &"0.5s-end",
    ]));
    validate_gltf(&glb);
    let sidecar: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("harm.glb.json")).unwrap()).unwrap();
    assert_eq!(sidecar["parameters"]["mode"], "partial harmonization");
}

#[test]
fn cli_crowd_writes_one_scene_or_a_folder() {
    let fx = fixture();
    let g = generator();
    let dir = scratch("crowd");
    let glb = dir.join("crowd.glb");
    let log = sinmdm_ok(path_args(&[
        &"crowd",
        &fx.model,
        &"-o",
        &glb,
        &"--count",
        &"4",
        &"--seconds",
        &"1",
    ]));
    println!("{log}");
    validate_gltf(&glb);
    let doc = gltf::Gltf::open(&glb).expect("the crowd reads back");
    assert_eq!(
        doc.animations().count(),
        1,
        "one animation drives the crowd"
    );
    let skins = doc.skins().count();
    assert_eq!(skins, 4, "one skeleton instance per member");

    let folder = dir.join("crowd");
    sinmdm_ok(path_args(&[
        &"crowd",
        &fx.model,
        &"-o",
        &folder,
        &"--count",
        &"3",
        &"--spacing",
        &"3",
    ]));
    let files: Vec<PathBuf> = (0..3)
        .map(|i| folder.join(format!("crowd_{i:02}.bvh")))
        .collect();
    let motions: Vec<_> = files.iter().map(|p| read_motion(p)).collect();
    let mut rotations = vec![false; g.meta().representation.channels()];
    for s in &g.meta().representation.layout.slots {
        if matches!(s.kind, SlotKind::Rotation { .. }) {
            rotations[s.offset..s.offset + 6].fill(true);
        }
    }
    for (i, m) in motions.iter().enumerate() {
        assert_eq!(m.frame_count(), 41);
        for (j, n) in motions.iter().enumerate().take(i) {
            // Root Xposition, Zposition of frame 0: 3 m apart on the grid.
            let (a, b) = (m.frames.row(0), n.frames.row(0));
            let gap = (a[0] - b[0]).hypot(a[2] - b[2]);
            assert!(gap > 3.0 - 1e-3, "members {i} and {j} are {gap} m apart");
            let (a, b) = (
                output_features(&files[i], &g).0,
                output_features(&files[j], &g).0,
            );
            let (d, _) = max_diff(&a, &b, |c, _| rotations[c]);
            assert!(d > 1e-2, "members {i} and {j} differ by {d}");
        }
    }
}

#[test]
fn cli_bad_input_fails_cleanly() {
    let fx = fixture();
    let dir = scratch("errors");
    let out = dir.join("x.bvh");
    let cmu = data("cmu_12_01_walk.bvh");
    let missing = dir.join("missing.bvh");

    let e = sinmdm_fails(path_args(&[
        &"inbetween",
        &fx.model,
        &"--ref",
        &missing,
        &"-o",
        &out,
    ]));
    assert!(e.contains("missing.bvh"), "{e}");
    let e = sinmdm_fails(path_args(&[
        &"inbetween",
        &missing,
        &"--ref",
        &fx.walk,
        &"-o",
        &out,
    ]));
    assert!(e.contains("missing.bvh"), "{e}");

    let e = sinmdm_fails(path_args(&[
        &"compose",
        &fx.model,
        &"--ref",
        &cmu,
        &"-o",
        &out,
        &"--joints",
        &"upper-body",
    ]));
    assert!(
        e.contains("not on the model's skeleton")
            && e.contains("'Hips'")
            && e.contains("'DEF-hips'"),
        "{e}"
    );
    let e = sinmdm_fails(path_args(&[
        &"harmonize",
        &"--style",
        &fx.model,
        &"--content",
        &cmu,
        &"-o",
        &out,
    ]));
    assert!(e.contains("not on the model's skeleton"), "{e}");

    for (keep, want) in [
        ("", "no ranges given"),
        ("20-10", "inverted"),
        ("5-5", "empty"),
        ("0-2s", "outside the clip"),
        ("0-abc", "not a frame number"),
    ] {
        let e = sinmdm_fails(path_args(&[
            &"inbetween",
            &fx.model,
            &"--ref",
            &fx.walk,
            &"-o",
            &out,
            &"--keep",
            &keep,
        ]));
        assert!(e.contains(want), "--keep '{keep}': {e}");
    }
    let e = sinmdm_fails(path_args(&[
        &"inbetween",
        &fx.model,
        &"--ref",
        &fx.walk,
        &"-o",
        &out,
        &"--keep",
        &"0-end",
    ]));
    assert!(e.contains("nothing is left to synthesize"), "{e}");

    let e = sinmdm_fails(path_args(&[
        &"compose",
        &fx.model,
        &"--ref",
        &fx.walk,
        &"-o",
        &out,
        &"--joints",
        &"DEF-hed,DEF-neck",
    ]));
    assert!(
        e.contains("no joint named 'DEF-hed'") && e.contains("DEF-head"),
        "{e}"
    );
    let e = sinmdm_fails(path_args(&[
        &"compose",
        &fx.model,
        &"--ref",
        &fx.walk,
        &"-o",
        &out,
        &"--joints",
        &"Tail*",
    ]));
    assert!(e.contains("no joint matches 'Tail*'"), "{e}");

    let e = sinmdm_fails(path_args(&[
        &"expand",
        &fx.model,
        &"--ref",
        &fx.walk,
        &"-o",
        &out,
        &"--before",
        &"2 m",
    ]));
    assert!(e.contains("'2 m'"), "{e}");
    let e = sinmdm_fails(path_args(&[
        &"crowd", &fx.model, &"-o", &out, &"--count", &"0",
    ]));
    assert!(e.contains("--count"), "{e}");

    // A truncated copy of the model.
    let bytes = std::fs::read(&fx.model).unwrap();
    let broken = dir.join("broken.model");
    std::fs::write(&broken, &bytes[..bytes.len() / 2]).unwrap();
    for cmd in ["inbetween", "expand", "compose"] {
        let mut args = path_args(&[&cmd, &broken, &"--ref", &fx.walk, &"-o", &out]);
        if cmd == "compose" {
            args.push("--trajectory".into());
        }
        let e = sinmdm_fails(args);
        assert!(e.contains("broken.model"), "{cmd}: {e}");
    }
    let e = sinmdm_fails(path_args(&[
        &"crowd", &broken, &"-o", &out, &"--count", &"2",
    ]));
    assert!(e.contains("broken.model"), "{e}");
    let e = sinmdm_fails(path_args(&[
        &"harmonize",
        &"--style",
        &broken,
        &"--content",
        &fx.walk,
        &"-o",
        &out,
    ]));
    assert!(e.contains("broken.model"), "{e}");
    println!("corrupted model: {}", e.trim());
}

#[test]
fn cli_help_shows_an_example_for_every_application() {
    for cmd in ["crowd", "inbetween", "expand", "compose", "harmonize"] {
        let out = sinmdm([cmd, "--help"]);
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{}", stderr(&out));
        assert!(
            text.contains("Example") && text.contains(&format!("sinmdm {cmd} ")),
            "{cmd}: {text}"
        );
    }
    assert!(sinmdm_bin().exists());
}
