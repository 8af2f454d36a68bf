//! `fuzz_mcap`: damaged episode logs fed to both log readers, the strict [`read_back`] and the
//! partial [`read_partial`] that `zm-robot inspect` uses. Each must refuse with an error that
//! names the file, or return a sane summary; neither may panic, hang or allocate without bound
//! (this binary counts allocations). The seeds are logs the writer itself produced: a finished
//! one, a killed run's unfinished one and one closed by a drop.

use std::cell::Cell;
use std::collections::BTreeMap;
use std::path::Path;

use image::RgbImage;
use zm_core::camera::Intrinsics;
use zm_core::pose::Pose;
use zm_robot::log::{EpisodeLog, LogSummary, PartialLog, read_back, read_partial};
use zm_robot::robot::{CameraFrame, DepthImage};
use zm_test_support::fuzz::{self, CountingAllocator, Verdict, verdict};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

/// The name every case is written under: errors must carry it.
const CASE: &str = "case.mcap";

/// A few policy queries as the executor logs them, on a tiny camera.
fn log_queries(log: &mut EpisodeLog, queries: u64) {
    for q in 0..queries {
        let t = q * 1_000_000_000;
        let tcp = Pose::translation(0.4, 0.0, 0.3 + 0.01 * q as f64);
        log.transforms(t, &Pose::translation(0.6, 0.1, 0.5), &tcp);
        log.camera(&CameraFrame {
            rgb: RgbImage::from_fn(4, 3, |x, y| image::Rgb([x as u8 * 60, y as u8 * 80, 7])),
            depth: DepthImage {
                width: 4,
                height: 3,
                data: vec![
                    0.5,
                    0.6,
                    f32::NAN,
                    0.8,
                    0.9,
                    1.0,
                    1.1,
                    1.2,
                    1.3,
                    1.4,
                    1.5,
                    1.6,
                ],
            },
            intrinsics: Intrinsics::pinhole(4, 3, 3.0, 3.0, 2.0, 1.5),
            labels: None,
            time_ns: t,
        });
        log.predicted(t, &[tcp, tcp]);
        log.executed(t + 100_000_000, &tcp);
        log.event(
            t + 200_000_000,
            zm_robot::log::foxglove::Level::Info,
            "step",
        );
    }
}

/// The three seeds, written by [`EpisodeLog`] into `dir`.
fn seeds(dir: &Path) -> Vec<Vec<u8>> {
    let finished = dir.join("finished.mcap");
    let mut log = EpisodeLog::create(&finished).unwrap();
    log_queries(&mut log, 3);
    let meta = BTreeMap::from([
        ("task".to_string(), "open drawer".to_string()),
        ("outcome".to_string(), "success".to_string()),
    ]);
    log.finish(meta).unwrap();

    let mut log = EpisodeLog::create(&dir.join("killed.mcap")).unwrap();
    log_queries(&mut log, 2);
    log.executed(9, &Pose::identity());
    let killed = log.unfinished_path().unwrap().to_path_buf();
    std::mem::forget(log);

    let dropped = dir.join("dropped.mcap");
    let mut log = EpisodeLog::create(&dropped).unwrap();
    log_queries(&mut log, 1);
    drop(log);

    [finished, killed, dropped]
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect()
}

/// A summary no log can hold: an empty topic entry, a schema for a topic without messages, or
/// a time span that ends before it starts.
fn sane(summary: &LogSummary) -> Result<(), String> {
    if let Some((topic, _)) = summary.counts.iter().find(|(_, n)| **n == 0) {
        return Err(format!("topic {topic} counted with 0 messages"));
    }
    if let Some(topic) = summary
        .schemas
        .keys()
        .find(|t| !summary.counts.contains_key(*t))
    {
        return Err(format!("a schema for {topic}, which has no messages"));
    }
    match (summary.time_range, summary.messages()) {
        (None, 0) => Ok(()),
        (Some((first, last)), n) if n > 0 && first <= last => Ok(()),
        (range, n) => Err(format!("time range {range:?} for {n} messages")),
    }
}

fn sane_partial(log: &PartialLog) -> Result<(), String> {
    if log.finished && log.stopped.is_some() {
        return Err(format!("finished, yet stopped: {:?}", log.stopped));
    }
    sane(&log.summary)
}

#[test]
fn fuzz_mcap() {
    let dir = tempfile::tempdir().unwrap();
    let seeds = seeds(dir.path());
    let case = dir.path().join(CASE);
    // The seeds read as written: the finished and the dropped log strictly, the killed one up
    // to its last flush.
    for (i, seed) in seeds.iter().enumerate() {
        std::fs::write(&case, seed).unwrap();
        let partial = read_partial(&case).unwrap();
        assert_eq!(partial.finished, i != 1, "seed {i}: {partial:?}");
        assert!(partial.summary.messages() > 0, "seed {i}: {partial:?}");
        assert_eq!(read_back(&case).is_ok(), i != 1, "seed {i}");
    }
    // How many cases each reader accepted (the harness counts a case accepted when either did).
    let (strict_ok, partial_ok, unfinished) = (Cell::new(0), Cell::new(0), Cell::new(0));
    let report = fuzz::run("fuzz_mcap", &seeds, |bytes| {
        if let Err(e) = std::fs::write(&case, bytes) {
            return Verdict::Breach(format!("cannot write the case: {e}"));
        }
        let strict = read_back(&case);
        let partial = read_partial(&case);
        strict_ok.set(strict_ok.get() + usize::from(strict.is_ok()));
        partial_ok.set(partial_ok.get() + usize::from(partial.is_ok()));
        unfinished.set(unfinished.get() + usize::from(partial.as_ref().is_ok_and(|p| !p.finished)));
        // What the strict reader accepts, the partial reader reads the same, as finished.
        if let Ok(summary) = &strict {
            match &partial {
                Ok(p) if p.finished && p.summary == *summary => {}
                other => {
                    return Verdict::Breach(format!(
                        "read_back accepts what read_partial reads as {other:?}"
                    ));
                }
            }
        }
        let verdicts = [
            verdict(strict, &[CASE], sane),
            verdict(partial, &[CASE], sane_partial),
        ];
        if let Some(breach) = verdicts.iter().find(|v| matches!(v, Verdict::Breach(_))) {
            return breach.clone();
        }
        if verdicts.iter().all(|v| *v == Verdict::Refused) {
            Verdict::Refused
        } else {
            Verdict::Accepted
        }
    });
    println!(
        "fuzz_mcap: read_back accepted {} of {} cases, read_partial {} ({} of them unfinished)",
        strict_ok.get(),
        report.cases,
        partial_ok.get(),
        unfinished.get()
    );
}
