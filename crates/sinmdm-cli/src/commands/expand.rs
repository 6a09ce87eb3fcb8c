//! `sinmdm expand`: synthesize motion before and/or after a reference clip (MODEL.md §5.3).
//! Lengths are seconds (`2s`) or model frames (`60`); without either, 15% of the reference's
//! length on each side.

use crate::args::ExpandArgs;
use crate::commands::reference::{finish, load_reference, open, progress_bar};
use anyhow::{Result, bail};
use sinmdm::apps::Sampling;
use sinmdm::apps::expand::{Expansion, expand};
use sinmdm_motion::mask::Length;
use std::time::Instant;

/// Runs `sinmdm expand`.
pub fn run(args: ExpandArgs) -> Result<()> {
    if args.count == 0 {
        bail!("--count: expected at least 1");
    }
    let before = args
        .before
        .as_deref()
        .map(str::parse::<Length>)
        .transpose()?;
    let after = args
        .after
        .as_deref()
        .map(str::parse::<Length>)
        .transpose()?;
    let session = open(&args.model, &args.output, &args.sample)?;
    let fps = session.generator.fps();
    let reference = load_reference(&session.generator, &args.reference, &args.clip_args)?;
    let exp = match (before, after) {
        (None, None) => Expansion::paper(reference.frames()),
        (b, a) => Expansion {
            before: b.map_or(0, |l| l.frames(fps)),
            after: a.map_or(0, |l| l.frames(fps)),
        },
    };
    let sampling = Sampling {
        count: args.count,
        ..session.sampling
    };
    let bar = progress_bar();
    let started = Instant::now();
    let out = expand(
        &session.generator,
        &reference,
        &exp,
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
        "expand",
        &args.model,
        &out.clips,
        &args.output,
        serde_json::json!({
            "reference": args.reference.display().to_string(),
            "before_frames": exp.before,
            "after_frames": exp.after,
            "reference_model_frames": [exp.before, exp.before + reference.frames()],
        }),
        seconds,
    )?;
    Ok(())
}
