//! `pomona info` (not yet implemented).

/// Arguments of `pomona info`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `pomona info`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`pomona info` is not implemented yet")
}
