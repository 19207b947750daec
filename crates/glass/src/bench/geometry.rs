//! `glass bench geometry` (being written).
use anyhow::{bail, Result};
pub fn run(_opts: &super::BenchOptions) -> Result<()> {
    bail!("glass bench geometry is being written")
}
