//! `pomona demo` (not yet implemented).

/// Arguments of `pomona demo`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `pomona demo`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`pomona demo` is not implemented yet")
}
