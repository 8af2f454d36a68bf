//! `zm-robot`: run one episode on the simulator or a bridged robot, inspect its log, or evaluate
//! a skill over seeded simulated trials.

mod cli;

fn main() -> std::process::ExitCode {
    cli::main()
}
