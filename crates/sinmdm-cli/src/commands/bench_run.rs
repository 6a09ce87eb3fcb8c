//! `sinmdm bench run` (stub while being written).

use crate::args::BenchRunArgs;
use anyhow::Result;

/// Runs `sinmdm bench run`.
pub fn run(_args: BenchRunArgs) -> Result<()> {
    anyhow::bail!("not yet")
}
