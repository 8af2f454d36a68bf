//! Command-line front end: argument parsing and one runner per subcommand.

mod args;
mod bench;
mod options;
mod overlay;
mod predict;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Run, time and visualize ZeroMimic policies (project or LeRobot checkpoints).
#[derive(Debug, Parser)]
#[command(name = "zm-infer", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Predict one chunk: a normalized batch file, or images + a pose.
    Predict(predict::PredictArgs),
    /// Batch-1 latency (median, p90), peak RSS and backend of a checkpoint or a random network.
    Bench(bench::BenchArgs),
    /// Draw the predicted wrist trajectory on the current frame (paper Fig. 4).
    Overlay(overlay::OverlayArgs),
}

/// Parse the command line, run the command, report an error on stderr.
pub fn run() -> ExitCode {
    let cli = Cli::parse();
    // A forced ISA the CPU lacks (`ZM_ISA`) is refused here, before any kernel runs.
    if let Err(e) = zm_sgemm::init_isa() {
        eprintln!("zm-infer: {e}");
        return ExitCode::FAILURE;
    }
    let result = match cli.command {
        Command::Predict(args) => predict::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Overlay(args) => overlay::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("zm-infer: {e}");
            ExitCode::FAILURE
        }
    }
}
