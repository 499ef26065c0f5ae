//! One module per subcommand. Each holds its clap `Args` and a `run` that calls the library.

pub mod convert;
pub mod demo;
pub mod features;
pub mod fruits;
pub mod info;
pub mod predict;
pub mod preprocess;
pub mod reconstruct;
pub mod report;
pub mod segment;
pub mod synth;
pub mod train;

/// True when the error is a closed stdout (`pomona info x | head`), which is not a failure.
pub fn is_broken_pipe(e: &anyhow::Error) -> bool {
    let broken = |io: &std::io::Error| io.kind() == std::io::ErrorKind::BrokenPipe;
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>().is_some_and(broken)
            || matches!(c.downcast_ref::<pomona::Error>(), Some(pomona::Error::Io { cause, .. }) if broken(cause))
    })
}
