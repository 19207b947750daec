//! `glass bench pnp` (being written).
use anyhow::{bail, Result};
pub fn run(_opts: &super::BenchOptions) -> Result<()> {
    bail!("glass bench pnp is being written")
}
