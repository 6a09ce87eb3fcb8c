//! One file per subcommand; `run` dispatches.

mod bench;
mod bench_baseline;
mod bench_run;
mod bench_spread;
mod compose;
mod convert;
mod crowd;
mod eval;
mod expand;
mod fk_json;
mod generate;
mod harmonize;
mod inbetween;
mod inspect;
mod reference;
pub mod render;
mod train;

use crate::args::Command;

/// Runs one subcommand.
pub fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Inspect(a) => inspect::run(a),
        Command::Convert(a) => convert::run(a),
        Command::Train(a) => train::run(a),
        Command::Generate(a) => generate::run(a),
        Command::Crowd(a) => crowd::run(a),
        Command::Inbetween(a) => inbetween::run(a),
        Command::Expand(a) => expand::run(a),
        Command::Compose(a) => compose::run(a),
        Command::Harmonize(a) => harmonize::run(a),
        Command::Render(a) => render::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Eval(a) => eval::run(a),
    }
}

/// The Burn device the `--device` flag names.
pub fn device_of(arg: crate::args::DeviceArg) -> anyhow::Result<burn::prelude::Device> {
    use sinmdm::model::device::{DeviceKind, device};
    let kind = match arg {
        crate::args::DeviceArg::Cpu => DeviceKind::Flex,
        crate::args::DeviceArg::Wgpu => DeviceKind::Wgpu,
        crate::args::DeviceArg::Cuda => DeviceKind::Cuda,
    };
    Ok(device(kind)?)
}
