//! Structure-aware fuzzing for the project's readers: damaged copies of valid files, fed to a
//! reader one by one, with every panic, slow case, contract breach and memory blow-up counted.
//!
//! A fuzz target is a test named `fuzz_<reader>`. It hands [`run`] one or more valid files (the
//! seeds) and a check that reads one input and says whether the reader kept its contract:
//! either it refused the input with an error that names the file and a field, or it returned a
//! value that passes the same validation as a clean file. Each case's input is a seed with one
//! to three damages stacked ([`Mutator`]): a cut, flipped bits, a random overwrite, a splice of
//! two seeds, a repeated or deleted range, a number replaced by an extreme one (`1e309`,
//! `18446744073709551616`, `NaN`…), or a binary length field set huge.
//!
//! [`cases`] reads the count from `ZM_FUZZ_CASES` (1000 when unset): CI runs the default, and
//! `ZM_FUZZ_CASES=100000 cargo test … fuzz_` runs the full count. The run prints one line per
//! target and appends it to `ZM_TEST_LOG`, so CI's closing line lists the figures.
//!
//! Memory: a test binary that installs [`CountingAllocator`] as its global allocator gets each
//! case's peak allocation checked against [`memory_budget`] of the input's size; without it the
//! peak reads as 0 and that check is off (the report says which).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::time::{Duration, Instant};

/// The environment variable that sets the number of cases per target.
pub const CASES_VAR: &str = "ZM_FUZZ_CASES";
/// A case slower than this counts as a hang.
pub const HANG: Duration = Duration::from_secs(1);

/// The number of cases per target: `ZM_FUZZ_CASES`, or 1000.
pub fn cases() -> usize {
    std::env::var(CASES_VAR)
        .ok()
        .and_then(|v| v.trim().parse().ok())
        .filter(|&n| n > 0)
        .unwrap_or(1000)
}

/// The most a reader may allocate at once for an input of `len` bytes: 64 MiB of working room
/// plus 64 bytes per input byte. A reader that trusts a declared length (a 2⁶⁰-element array in
/// a 100-byte file) blows through it.
pub fn memory_budget(len: usize) -> usize {
    (64 << 20) + 64 * len
}

/// A small, seeded generator (SplitMix64): the same seed gives the same cases on every machine.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (0 when `n` is 0).
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next_u64() % n as u64) as usize
        }
    }
}

/// Values that break readers which trust numbers: overflow, infinities, NaN, negatives.
const EXTREME_NUMBERS: [&str; 12] = [
    "0",
    "-1",
    "-0",
    "4294967296",
    "18446744073709551616",
    "999999999999999999999",
    "1e309",
    "-1e309",
    "NaN",
    "inf",
    "1e-320",
    "2147483648",
];

/// Bytes that end or confuse structures: quotes, brackets, NUL, invalid UTF-8.
const STRUCTURAL_BYTES: [&[u8]; 10] = [
    b"\"",
    b"{",
    b"}",
    b"[",
    b"]",
    b",",
    b"\0",
    b"\xff\xfe",
    b"\n",
    b"\\",
];

/// Makes damaged copies of valid seed files.
#[derive(Debug, Clone)]
pub struct Mutator {
    rng: Rng,
}

impl Mutator {
    pub fn new(seed: u64) -> Self {
        Self {
            rng: Rng::new(seed),
        }
    }

    pub fn rng(&mut self) -> &mut Rng {
        &mut self.rng
    }

    /// One damaged input: a random seed with one to three damages stacked.
    pub fn mutate(&mut self, seeds: &[Vec<u8>]) -> Vec<u8> {
        assert!(!seeds.is_empty(), "fuzzing needs at least one valid seed");
        let mut data = seeds[self.rng.below(seeds.len())].clone();
        for _ in 0..1 + self.rng.below(3) {
            self.damage(&mut data, seeds);
        }
        data
    }

    fn damage(&mut self, data: &mut Vec<u8>, seeds: &[Vec<u8>]) {
        let len = data.len();
        match self.rng.below(9) {
            // A file cut short.
            0 => data.truncate(self.rng.below(len + 1)),
            // A few flipped bits.
            1 => {
                for _ in 0..1 + self.rng.below(8) {
                    if len > 0 {
                        let i = self.rng.below(len);
                        data[i] ^= 1 << self.rng.below(8);
                    }
                }
            }
            // A range overwritten with noise.
            2 => {
                let (a, b) = self.range(len, 64);
                for byte in &mut data[a..b] {
                    *byte = self.rng.next_u64() as u8;
                }
            }
            // The head of one seed joined to the tail of another.
            3 => {
                let other = &seeds[self.rng.below(seeds.len())];
                let cut = self.rng.below(len + 1);
                let from = self.rng.below(other.len() + 1);
                data.truncate(cut);
                data.extend_from_slice(&other[from..]);
            }
            // A range repeated.
            4 => {
                let (a, b) = self.range(len, 256);
                let chunk = data[a..b].to_vec();
                let at = self.rng.below(len + 1);
                for _ in 0..1 + self.rng.below(4) {
                    data.splice(at..at, chunk.iter().copied());
                }
            }
            // A range deleted.
            5 => {
                let (a, b) = self.range(len, 256);
                data.drain(a..b);
            }
            // A number replaced by an extreme one.
            6 => self.replace_number(data),
            // A binary length or count field set huge.
            7 => {
                if len >= 8 {
                    let at = self.rng.below(len - 7) & !3;
                    let huge: u64 = match self.rng.below(4) {
                        0 => u32::MAX as u64,
                        1 => 1 << 31,
                        2 => u64::MAX >> 1,
                        _ => u64::MAX,
                    };
                    let width = if self.rng.below(2) == 0 { 4 } else { 8 };
                    data[at..at + width].copy_from_slice(&huge.to_le_bytes()[..width]);
                }
            }
            // A structural byte inserted.
            _ => {
                let at = self.rng.below(len + 1);
                let bytes = STRUCTURAL_BYTES[self.rng.below(STRUCTURAL_BYTES.len())];
                data.splice(at..at, bytes.iter().copied());
            }
        }
    }

    /// A random non-empty range of at most `max` bytes (empty when `len` is 0).
    fn range(&mut self, len: usize, max: usize) -> (usize, usize) {
        if len == 0 {
            return (0, 0);
        }
        let a = self.rng.below(len);
        let b = (a + 1 + self.rng.below(max)).min(len);
        (a, b)
    }

    /// Replaces one run of ASCII digits (with its sign, point and exponent) by an extreme value.
    fn replace_number(&mut self, data: &mut Vec<u8>) {
        let starts: Vec<usize> = (0..data.len())
            .filter(|&i| data[i].is_ascii_digit() && (i == 0 || !data[i - 1].is_ascii_digit()))
            .collect();
        if starts.is_empty() {
            return;
        }
        let mut a = starts[self.rng.below(starts.len())];
        if a > 0 && data[a - 1] == b'-' {
            a -= 1;
        }
        let mut b = a + 1;
        while b < data.len() && (data[b].is_ascii_digit() || b".eE+-".contains(&data[b])) {
            b += 1;
        }
        let value = EXTREME_NUMBERS[self.rng.below(EXTREME_NUMBERS.len())];
        data.splice(a..b, value.bytes());
    }
}

/// What one case's check says about the reader.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Verdict {
    /// The reader refused the input with a good error.
    Refused,
    /// The reader returned a value that passed validation.
    Accepted,
    /// The reader broke its contract: a bad error, or a value that fails validation.
    Breach(String),
}

/// The figures of one target's run.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Report {
    pub target: String,
    pub cases: usize,
    pub refused: usize,
    pub accepted: usize,
    pub panics: usize,
    pub hangs: usize,
    pub breaches: usize,
    pub over_memory: usize,
    /// The largest allocation peak of one case, in bytes (0 without [`CountingAllocator`]).
    pub peak_bytes: usize,
    /// The first few failures, for the message.
    pub examples: Vec<String>,
}

impl Report {
    pub fn failed(&self) -> bool {
        self.panics + self.hangs + self.breaches + self.over_memory > 0
    }

    /// `fuzz_X: N cases, R refused, A accepted, 0 panics, 0 hangs (> 1 s), 0 breaches, 0 over
    /// memory (peak 1.2 MiB)`.
    pub fn line(&self) -> String {
        let memory = if self.peak_bytes == 0 {
            "memory not measured".to_string()
        } else {
            format!(
                "{} over memory (peak {:.1} MiB)",
                self.over_memory,
                self.peak_bytes as f64 / (1 << 20) as f64
            )
        };
        format!(
            "{}: {} cases, {} refused, {} accepted, {} panics, {} hangs (> 1 s), {} breaches, {memory}",
            self.target,
            self.cases,
            self.refused,
            self.accepted,
            self.panics,
            self.hangs,
            self.breaches
        )
    }
}

/// Runs [`cases`] damaged copies of `seeds` through `check`, prints and logs the report, and
/// panics with the first failures if any case panicked, hung, breached or blew its memory.
/// `target` is the test's name (`fuzz_checkpoint`); it also seeds the generator, so each target
/// draws its own inputs and every run draws the same.
pub fn run(target: &str, seeds: &[Vec<u8>], check: impl Fn(&[u8]) -> Verdict) -> Report {
    let report = run_cases(target, seeds, cases(), check);
    println!("{}", report.line());
    crate::append(&format!("fuzz\t{}", report.line()));
    assert!(
        !report.failed(),
        "{}\nfirst failures:\n  {}",
        report.line(),
        report.examples.join("\n  ")
    );
    report
}

/// [`run`] without the printing and the assertion, for `count` cases.
pub fn run_cases(
    target: &str,
    seeds: &[Vec<u8>],
    count: usize,
    check: impl Fn(&[u8]) -> Verdict,
) -> Report {
    let seed = target.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
    });
    let mut mutator = Mutator::new(seed);
    let mut report = Report {
        target: target.to_string(),
        ..Report::default()
    };
    for case in 0..count {
        let input = mutator.mutate(seeds);
        let base = reset_peak();
        let started = Instant::now();
        let verdict = catch_unwind(AssertUnwindSafe(|| check(&input)));
        let elapsed = started.elapsed();
        let peak = peak_since(base);
        report.cases += 1;
        report.peak_bytes = report.peak_bytes.max(peak);
        let mut fail = |kind: &str, what: String| {
            if report.examples.len() < 5 {
                report.examples.push(format!(
                    "case {case} ({} bytes): {kind}: {what}",
                    input.len()
                ));
            }
        };
        match verdict {
            Ok(Verdict::Refused) => report.refused += 1,
            Ok(Verdict::Accepted) => report.accepted += 1,
            Ok(Verdict::Breach(why)) => {
                report.breaches += 1;
                fail("breach", why);
            }
            Err(payload) => {
                report.panics += 1;
                let message = payload
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_else(|| "a panic".into());
                fail("panic", message);
            }
        }
        if elapsed > HANG {
            report.hangs += 1;
            fail("slow", format!("{:.2} s", elapsed.as_secs_f64()));
        }
        if peak > memory_budget(input.len()) {
            report.over_memory += 1;
            fail("memory", format!("peak {} bytes", peak));
        }
    }
    report
}

/// The usual verdict for a reader's result: an error must contain every string of `names` (the
/// file, and a field where the reader knows one); an accepted value must pass `valid`.
pub fn verdict<T, E: std::fmt::Display>(
    result: Result<T, E>,
    names: &[&str],
    valid: impl FnOnce(&T) -> Result<(), String>,
) -> Verdict {
    match result {
        Ok(value) => match valid(&value) {
            Ok(()) => Verdict::Accepted,
            Err(why) => Verdict::Breach(format!("accepted an invalid value: {why}")),
        },
        Err(e) => {
            let message = e.to_string();
            match names.iter().find(|n| !message.contains(**n)) {
                None => Verdict::Refused,
                Some(missing) => {
                    Verdict::Breach(format!("the error does not name '{missing}': {message}"))
                }
            }
        }
    }
}

thread_local! {
    static LIVE: Cell<isize> = const { Cell::new(0) };
    static PEAK: Cell<isize> = const { Cell::new(0) };
}

/// A global allocator that tracks, per thread, the bytes allocated and their peak, so a fuzz
/// case's memory can be checked. Install it in a fuzz test binary:
/// `#[global_allocator] static ALLOC: CountingAllocator = CountingAllocator;`
pub struct CountingAllocator;

// SAFETY: every call is forwarded to the system allocator unchanged; the bookkeeping touches
// only const-initialised thread-local cells, which never allocate.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            grow(layout.size() as isize);
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        grow(-(layout.size() as isize));
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            grow(new_size as isize - layout.size() as isize);
        }
        p
    }
}

fn grow(by: isize) {
    let _ = LIVE.try_with(|live| {
        let now = live.get() + by;
        live.set(now);
        let _ = PEAK.try_with(|peak| peak.set(peak.get().max(now)));
    });
}

/// Starts a new peak at the current level; returns that level.
fn reset_peak() -> isize {
    let live = LIVE.try_with(Cell::get).unwrap_or(0);
    let _ = PEAK.try_with(|p| p.set(live));
    live
}

/// The peak above `base` since [`reset_peak`].
fn peak_since(base: isize) -> usize {
    (PEAK.try_with(Cell::get).unwrap_or(base) - base).max(0) as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_target_draws_the_same_inputs() {
        let seeds = vec![b"{\"a\": [1, 2.5, -3], \"b\": \"text\"}".to_vec()];
        let mut a = Mutator::new(7);
        let mut b = Mutator::new(7);
        let mut differs = 0;
        for _ in 0..200 {
            let x = a.mutate(&seeds);
            assert_eq!(x, b.mutate(&seeds));
            differs += usize::from(x != seeds[0]);
        }
        assert!(differs > 150, "most cases are damaged: {differs}/200");
    }

    #[test]
    fn a_panicking_reader_is_counted_and_fails() {
        let seeds = vec![b"12345678".to_vec()];
        let report = run_cases("fuzz_self", &seeds, 50, |input| {
            if input.len() == 8 {
                Verdict::Accepted
            } else if input.is_empty() {
                panic!("empty")
            } else {
                Verdict::Refused
            }
        });
        assert_eq!(report.cases, 50);
        assert_eq!(report.refused + report.accepted + report.panics, 50);
        assert!(report.panics > 0 && report.failed(), "{}", report.line());
        assert!(report.examples[0].contains("panic"));
    }

    #[test]
    fn an_error_that_does_not_name_the_file_is_a_breach() {
        let bad: Result<(), String> = Err("unexpected end".into());
        assert!(matches!(
            verdict(bad, &["a.json"], |_| Ok(())),
            Verdict::Breach(_)
        ));
        let good: Result<(), String> = Err("a.json: field x: unexpected end".into());
        assert_eq!(verdict(good, &["a.json"], |_| Ok(())), Verdict::Refused);
        let invalid: Result<f64, String> = Ok(f64::NAN);
        assert!(matches!(
            verdict(invalid, &[], |v| if v.is_finite() {
                Ok(())
            } else {
                Err("NaN".into())
            }),
            Verdict::Breach(_)
        ));
    }

    #[test]
    fn numbers_are_replaced_by_extreme_ones() {
        let mut m = Mutator::new(3);
        let mut seen_extreme = false;
        for _ in 0..100 {
            let mut data = b"{\"size\": 17}".to_vec();
            m.replace_number(&mut data);
            let text = String::from_utf8_lossy(&data).to_string();
            let value = text.trim_start_matches("{\"size\": ").trim_end_matches('}');
            assert!(EXTREME_NUMBERS.contains(&value), "{text}");
            seen_extreme |= text.contains("1e309") || text.contains("18446744073709551616");
        }
        assert!(seen_extreme);
    }
}
