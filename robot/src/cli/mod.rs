//! Command-line front end: argument parsing and one runner per subcommand.

mod bridge_serve;
mod common;
mod eval;
mod inspect;
mod run;

use std::io::Write;

use anyhow::Result;
use clap::{Parser, Subcommand};

/// ZeroMimic robot executor: sim, bridge, eval.
#[derive(Parser)]
#[command(name = "zm-robot", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// One episode: grasp phase, then the post-grasp policy loop.
    Run(run::RunArgs),
    /// Seeded simulated trials of one skill.
    Eval(eval::EvalArgs),
    /// Print a log's topics, message counts and metadata.
    Inspect(inspect::InspectArgs),
    /// Serve a simulated robot over the bridge protocol, one client at a time.
    BridgeServe(bridge_serve::BridgeServeArgs),
}

/// Parse the command line, run the command, report an error on stderr.
pub fn main() -> std::process::ExitCode {
    let command = Cli::parse().command;
    // A forced ISA the CPU lacks (`ZM_ISA`) is refused here, before any kernel runs.
    if let Err(e) = zm_sgemm::init_isa() {
        eprintln!("zm-robot: {e}");
        return std::process::ExitCode::FAILURE;
    }
    let result = match command {
        Command::Run(args) => run::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Inspect(args) => inspect::run(args),
        Command::BridgeServe(args) => bridge_serve::run(args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        // A closed pipe (`zm-robot eval | head`) is the reader's choice, not a failure.
        Err(e)
            if e.downcast_ref::<std::io::Error>()
                .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe) =>
        {
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("zm-robot: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// Writes to stdout, returning an error instead of panicking when the pipe is closed.
fn out(text: &str) -> Result<()> {
    let mut stdout = std::io::stdout().lock();
    stdout.write_all(text.as_bytes())?;
    stdout.write_all(b"\n")?;
    Ok(())
}
