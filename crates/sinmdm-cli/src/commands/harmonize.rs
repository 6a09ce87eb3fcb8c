//! `sinmdm harmonize`: ILVR harmonization (MODEL.md §5.5). With neither `--keep` nor `--joints`,
//! style transfer of the whole content clip; with them, that part of the content is pasted onto
//! a motion of the style model and harmonized.

use crate::args::HarmonizeArgs;
use crate::commands::reference::{
    finish, joint_names, load_reference, open, progress_bar, ranges_json,
};
use anyhow::{Result, bail};
use sinmdm::apps::Sampling;
use sinmdm::apps::compose::Composition;
use sinmdm::apps::harmonize::harmonize;
use sinmdm_motion::mask::{FrameRanges, JointSelection};
use std::time::Instant;

/// Runs `sinmdm harmonize`.
pub fn run(args: HarmonizeArgs) -> Result<()> {
    if args.count == 0 {
        bail!("--count: expected at least 1");
    }
    let joints_spec = args
        .joints
        .as_deref()
        .map(str::parse::<JointSelection>)
        .transpose()?;
    let keep_spec = args
        .keep
        .as_deref()
        .map(str::parse::<FrameRanges>)
        .transpose()?;
    let session = open(&args.style, &args.output, &args.sample)?;
    let rep = &session.generator.meta().representation;
    let joints = match &joints_spec {
        Some(sel) => sel.resolve(&rep.skeleton, &rep.contacts.joints)?,
        None => vec![],
    };
    let content = load_reference(&session.generator, &args.content, &args.clip_args)?;
    let frames = match &keep_spec {
        Some(spec) => content.model_ranges(spec)?,
        None => vec![],
    };
    let region = (joints_spec.is_some() || keep_spec.is_some()).then_some(Composition {
        joints,
        trajectory: false,
        frames,
    });
    let sampling = Sampling {
        count: args.count,
        ..session.sampling
    };
    let bar = progress_bar();
    let started = Instant::now();
    let out = harmonize(
        &session.generator,
        &content,
        region.as_ref(),
        &sampling,
        &mut |done, total| {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        },
    )?;
    bar.finish_and_clear();
    let seconds = started.elapsed().as_secs_f64();
    if content.frames() % 2 == 1 {
        note!(
            "note: the content has {} frames at the model rate; ILVR needs an even length, so the \
             last frame was dropped",
            content.frames()
        );
    }
    let (mode, names, keep_frames) = match &region {
        None => ("style transfer", vec![], vec![]),
        Some(r) => (
            "partial harmonization",
            joint_names(&session.generator, &r.joints),
            r.frames.clone(),
        ),
    };
    finish(
        &session,
        "harmonize",
        &args.style,
        &out.clips,
        &args.output,
        serde_json::json!({
            "content": args.content.display().to_string(),
            "mode": mode,
            "joints": args.joints,
            "joint_names": names,
            "keep": args.keep,
            "keep_model_frames": ranges_json(&keep_frames),
        }),
        seconds,
    )?;
    Ok(())
}
