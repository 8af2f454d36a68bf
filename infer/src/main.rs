//! `zm-infer`: run, time and visualize ZeroMimic policies.

mod cli;

fn main() -> std::process::ExitCode {
    cli::run()
}
