//! `pomona preprocess` (not yet implemented).

/// Arguments of `pomona preprocess`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `pomona preprocess`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`pomona preprocess` is not implemented yet")
}
