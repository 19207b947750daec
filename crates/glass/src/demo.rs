//! `glass demo` (being written).
use anyhow::{bail, Result};
#[derive(Debug, clap::Args)]
pub struct DemoArgs {}
pub fn run(_args: &DemoArgs) -> Result<()> {
    bail!("being written")
}
