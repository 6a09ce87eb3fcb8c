//! The `sinmdm` command-line tool: clap definitions live in `args.rs`, each subcommand in its own
//! file under `commands/`, which turns arguments into library calls.

/// `eprintln!` that never panics: progress, warnings and errors go to stderr, and a closed
/// stderr (`sinmdm … 2>&1 | head`) must not turn a run into a panic.
macro_rules! note {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

mod args;
mod clip;
mod commands;

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    // Before any tensor or thread pool: training reuses its freed memory (allocator.rs).
    sinmdm_model::allocator::keep_freed_memory();
    let cli = args::Cli::parse();
    match commands::run(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            // A closed pipe (`sinmdm inspect x.bvh | head`) is not an error.
            if let Some(io) = err.downcast_ref::<std::io::Error>()
                && io.kind() == std::io::ErrorKind::BrokenPipe
            {
                return ExitCode::SUCCESS;
            }
            note!("error: {err:#}");
            ExitCode::from(2)
        }
    }
}
