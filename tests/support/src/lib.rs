//! What the project's tests share: a record of the tests that skipped and of the ISA paths the
//! kernel tests ran, so a run can end with one line that says both.
//!
//! A test that cannot run here (a CPU without the ISA, no `../shared`) calls [`skip`] and
//! returns; a kernel test calls [`ran_isa`] for each ISA path it exercised. Both print to the
//! test's output, and when `ZM_TEST_LOG` names a file they append one line to it. `.ci/run`
//! sets it, and after the tests prints the closing line ([`summary`], via the `zm-test-log` bin).
//!
//! With the `parity` feature, [`parity`] reads the PyTorch peer's parity fixtures back into
//! LeRobot checkpoints.

use std::collections::BTreeSet;
use std::fs::OpenOptions;
use std::io::Write;
use std::path::Path;

pub mod fuzz;
#[cfg(feature = "parity")]
pub mod parity;
pub mod ref_venv;

/// The environment variable naming the log file.
pub const LOG_VAR: &str = "ZM_TEST_LOG";

/// Records that `test` skipped, and why. Prints `skipped: TEST: REASON`.
pub fn skip(test: &str, reason: &str) {
    eprintln!("skipped: {test}: {reason}");
    append(&format!("skip\t{test}\t{reason}"));
}

/// Records that the ISA path `isa` (`avx512`, `avx2`, `neon`, `scalar`) ran in `test`.
pub fn ran_isa(test: &str, isa: &str) {
    append(&format!("isa\t{test}\t{isa}"));
}

/// Records a figure a test measured (`lerobot_check: {...}`), so CI's closing lines repeat it.
pub fn figure(line: &str) {
    println!("{line}");
    append(&format!("figure\t{line}"));
}

fn append(line: &str) {
    let Some(path) = std::env::var_os(LOG_VAR) else {
        return;
    };
    // Tests run in parallel threads and processes: one `write` of a whole line to a file opened
    // for appending lands intact.
    let written = OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .and_then(|mut f| f.write_all(format!("{line}\n").as_bytes()));
    if let Err(e) = written {
        eprintln!(
            "{}: cannot record '{line}': {e}",
            Path::new(&path).display()
        );
    }
}

/// The closing line of a log's contents: `skipped: N (TEST: REASON; ...); ISA paths run: ...`.
pub fn summary(log: &str) -> String {
    let mut skips = BTreeSet::new();
    let mut isas = BTreeSet::new();
    for line in log.lines() {
        let mut fields = line.splitn(3, '\t');
        match (fields.next(), fields.next(), fields.next()) {
            (Some("skip"), Some(test), Some(reason)) => {
                skips.insert(format!("{test}: {reason}"));
            }
            (Some("isa"), Some(_), Some(isa)) => {
                isas.insert(isa.to_string());
            }
            _ => {}
        }
    }
    let skipped = if skips.is_empty() {
        "skipped: 0".to_string()
    } else {
        format!(
            "skipped: {} ({})",
            skips.len(),
            skips.into_iter().collect::<Vec<_>>().join("; ")
        )
    };
    let ran = if isas.is_empty() {
        "none recorded".to_string()
    } else {
        isas.into_iter().collect::<Vec<_>>().join(", ")
    };
    format!("{skipped}; ISA paths run: {ran}")
}

/// The fuzz targets' report lines in a log ([`fuzz::run`] writes them), in the order they ran.
pub fn fuzz_lines(log: &str) -> Vec<&str> {
    log.lines()
        .filter_map(|line| line.strip_prefix("fuzz\t"))
        .collect()
}

/// The figure lines in a log ([`figure`] writes them), in the order they were recorded.
pub fn figure_lines(log: &str) -> Vec<&str> {
    log.lines()
        .filter_map(|line| line.strip_prefix("figure\t"))
        .collect()
}

/// The mean absolute difference of two equal-length byte buffers (two images' pixels, in levels
/// of 255): the error measure of the lossy round trips.
pub fn mean_abs_difference(a: &[u8], b: &[u8]) -> f64 {
    assert_eq!(a.len(), b.len(), "buffers of different lengths");
    let sum: u64 = a
        .iter()
        .zip(b)
        .map(|(p, q)| u64::from(p.abs_diff(*q)))
        .sum();
    sum as f64 / a.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_summary_lists_each_skip_once_and_every_isa() {
        let log = "skip\ta\tno AVX-512\nisa\tb\tavx512\nisa\tc\tscalar\nskip\ta\tno AVX-512\nisa\tb\tavx512\n";
        assert_eq!(
            summary(log),
            "skipped: 1 (a: no AVX-512); ISA paths run: avx512, scalar"
        );
        assert_eq!(summary(""), "skipped: 0; ISA paths run: none recorded");
    }
}
