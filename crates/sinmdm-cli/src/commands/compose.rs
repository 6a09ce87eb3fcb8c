//! `sinmdm compose`: chosen joints (and optionally frame ranges and the root path) follow a
//! reference clip, the model synthesizes the rest (MODEL.md §5.4).

use crate::args::ComposeArgs;
use crate::commands::reference::{
    finish, joint_names, load_reference, open, progress_bar, ranges_json,
};
use anyhow::{Result, bail};
use sinmdm::apps::Sampling;
use sinmdm::apps::compose::{Composition, compose};
use sinmdm_motion::mask::{FrameRanges, JointSelection};
use std::time::Instant;

/// Runs `sinmdm compose`.
pub fn run(args: ComposeArgs) -> Result<()> {
    if args.count == 0 {
        bail!("--count: expected at least 1");
    }
    if args.joints.is_none() && args.keep.is_none() && !args.trajectory {
        bail!(
            "compose: give --joints, --keep and/or --trajectory to say what follows the reference"
        );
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
    let session = open(&args.model, &args.output, &args.sample)?;
    let rep = &session.generator.meta().representation;
    let joints = match &joints_spec {
        Some(sel) => sel.resolve(&rep.skeleton, &rep.contacts.joints)?,
        None => vec![],
    };
    let reference = load_reference(&session.generator, &args.reference, &args.clip_args)?;
    let frames = match &keep_spec {
        Some(spec) => reference.model_ranges(spec)?,
        None => vec![],
    };
    let comp = Composition {
        joints,
        trajectory: args.trajectory,
        frames,
    };
    let names = joint_names(&session.generator, &comp.joints);
    if !names.is_empty() {
        // Long selections (fingers) are summarized.
        let shown: Vec<&str> = names.iter().take(8).map(String::as_str).collect();
        let more = names.len().saturating_sub(shown.len());
        let tail = if more > 0 {
            format!(" and {more} more")
        } else {
            String::new()
        };
        note!(
            "following the reference: {} joint(s): {}{tail}",
            names.len(),
            shown.join(", ")
        );
    }
    let sampling = Sampling {
        count: args.count,
        ..session.sampling
    };
    let bar = progress_bar();
    let started = Instant::now();
    let out = compose(
        &session.generator,
        &reference,
        &comp,
        &sampling,
        &mut |done, total| {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        },
    )?;
    bar.finish_and_clear();
    let seconds = started.elapsed().as_secs_f64();
    finish(
        &session,
        "compose",
        &args.model,
        &out.clips,
        &args.output,
        serde_json::json!({
            "reference": args.reference.display().to_string(),
            "joints": args.joints,
            "joint_names": names,
            "trajectory": args.trajectory,
            "keep": args.keep,
            "keep_model_frames": ranges_json(&comp.frames),
        }),
        seconds,
    )?;
    Ok(())
}
