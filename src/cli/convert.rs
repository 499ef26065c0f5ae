//! `pomona convert` (not yet implemented).

/// Arguments of `pomona convert`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `pomona convert`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`pomona convert` is not implemented yet")
}
