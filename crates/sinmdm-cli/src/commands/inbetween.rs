//! `sinmdm inbetween`: keep frame ranges of a reference clip and synthesize the gaps (MODEL.md
//! §5.2); the default keeps the first and last quarter.

use crate::args::InbetweenArgs;
use crate::commands::reference::{finish, load_reference, open, progress_bar, ranges_json};
use anyhow::{Result, bail};
use sinmdm::apps::Sampling;
use sinmdm::apps::inbetween::{default_keep, inbetween};
use sinmdm_motion::mask::FrameRanges;
use std::time::Instant;

/// Runs `sinmdm inbetween`.
pub fn run(args: InbetweenArgs) -> Result<()> {
    if args.count == 0 {
        bail!("--count: expected at least 1");
    }
    let keep_spec = args
        .keep
        .as_deref()
        .map(str::parse::<FrameRanges>)
        .transpose()?;
    let session = open(&args.model, &args.output, &args.sample)?;
    let reference = load_reference(&session.generator, &args.reference, &args.clip_args)?;
    let keep = match &keep_spec {
        Some(spec) => reference.model_ranges(spec)?,
        None => default_keep(reference.frames())?,
    };
    let sampling = Sampling {
        count: args.count,
        ..session.sampling
    };
    let bar = progress_bar();
    let started = Instant::now();
    let out = inbetween(
        &session.generator,
        &reference,
        Some(&keep),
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
        "inbetween",
        &args.model,
        &out.clips,
        &args.output,
        serde_json::json!({
            "reference": args.reference.display().to_string(),
            "keep": args.keep.clone().unwrap_or_else(|| "default (first and last quarter)".into()),
            "keep_model_frames": ranges_json(&keep),
        }),
        seconds,
    )?;
    Ok(())
}
