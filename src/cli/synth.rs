//! `pomona synth` (not yet implemented).

/// Arguments of `pomona synth`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `pomona synth`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`pomona synth` is not implemented yet")
}
