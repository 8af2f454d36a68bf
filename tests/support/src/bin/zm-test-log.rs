//! `zm-test-log FILE`: prints the closing line of a test run's skip and ISA log, then each fuzz
//! target's figures and the other figures tests recorded.

fn main() -> std::process::ExitCode {
    let Some(path) = std::env::args_os().nth(1) else {
        eprintln!("usage: zm-test-log FILE (the file ZM_TEST_LOG named during `cargo test`)");
        return std::process::ExitCode::FAILURE;
    };
    // No file means nothing was recorded: no test skipped and none reported an ISA.
    let log = std::fs::read_to_string(&path).unwrap_or_default();
    println!("{}", zm_test_support::summary(&log));
    for line in zm_test_support::fuzz_lines(&log) {
        println!("{line}");
    }
    for line in zm_test_support::figure_lines(&log) {
        println!("{line}");
    }
    std::process::ExitCode::SUCCESS
}
