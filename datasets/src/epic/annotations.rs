//! EPIC-KITCHENS-100 action annotations (`EPIC_100_train.csv` and its siblings).
//!
//! Timestamps `HH:MM:SS.ff` become seconds. A timestamp is kept as the f64 nearest to its
//! decimal value, and the writer prints the fewest decimals (at least two, as EPIC does) that
//! read back to the same f64, so write → read gives identical rows.
//!
//! Frames follow EPIC's own convention: the published `start_frame`/`stop_frame` are
//! `floor(seconds · fps)` of the timestamps (e.g. `00:00:06.98` at 60 fps is frame 418, not 419),
//! and frame files are numbered from 1. [`timestamp_to_frame`] reproduces that, clamped to 1.

use std::io;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::csv_table::{Row, read_rows, write_rows};
use super::pylist::{format_int_list, format_str_list, parse_int_list, parse_str_list};
use crate::error::ReadError;

/// The header of `EPIC_100_train.csv`, in order.
pub const NARRATION_COLUMNS: [&str; 15] = [
    "narration_id",
    "participant_id",
    "video_id",
    "narration_timestamp",
    "start_timestamp",
    "stop_timestamp",
    "start_frame",
    "stop_frame",
    "narration",
    "verb",
    "verb_class",
    "noun",
    "noun_class",
    "all_nouns",
    "all_noun_classes",
];

/// One row of `EPIC_100_train.csv`: one narrated action segment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Narration {
    /// `P01_01_0`: video id and the action's index in it.
    pub narration_id: String,
    pub participant_id: String,
    pub video_id: String,
    /// When the narrator spoke, in seconds from the video start.
    pub narration_timestamp: f64,
    /// The segment's start, in seconds.
    pub start_timestamp: f64,
    /// The segment's end, in seconds.
    pub stop_timestamp: f64,
    /// First frame of the segment (1-based frame file number).
    pub start_frame: u64,
    /// Last frame of the segment (1-based frame file number).
    pub stop_frame: u64,
    /// The free-text narration, e.g. `open drawer`.
    pub narration: String,
    pub verb: String,
    pub verb_class: u32,
    pub noun: String,
    pub noun_class: u32,
    /// Every noun the narration mentions, the main one first.
    pub all_nouns: Vec<String>,
    /// The classes of `all_nouns`, in the same order.
    pub all_noun_classes: Vec<u32>,
}

/// Reads an EPIC-100 annotation CSV. The header must hold every column of
/// [`NARRATION_COLUMNS`] (extra columns are ignored); errors name the file, the column and the
/// line.
pub fn read_annotations(path: impl AsRef<Path>) -> Result<Vec<Narration>, ReadError> {
    read_rows(path.as_ref(), &NARRATION_COLUMNS, parse_narration)
}

/// Writes annotations with the exact EPIC-100 header and formats, atomically.
/// Fails with `InvalidInput` for a row the reader would refuse (negative or non-finite
/// timestamp, stop before start, empty id, noun lists of different lengths).
pub fn write_annotations(path: impl AsRef<Path>, narrations: &[Narration]) -> io::Result<()> {
    let rows: Vec<Vec<String>> = narrations
        .iter()
        .map(narration_record)
        .collect::<io::Result<_>>()?;
    write_rows(path.as_ref(), &NARRATION_COLUMNS, rows)
}

fn parse_narration(row: &Row<'_>) -> Result<Narration, ReadError> {
    let narration = Narration {
        narration_id: non_empty(row, "narration_id")?,
        participant_id: non_empty(row, "participant_id")?,
        video_id: non_empty(row, "video_id")?,
        narration_timestamp: row.convert("narration_timestamp", parse_timestamp)?,
        start_timestamp: row.convert("start_timestamp", parse_timestamp)?,
        stop_timestamp: row.convert("stop_timestamp", parse_timestamp)?,
        start_frame: row.parse("start_frame", "a frame number")?,
        stop_frame: row.parse("stop_frame", "a frame number")?,
        narration: row.text("narration")?.to_owned(),
        verb: row.text("verb")?.to_owned(),
        verb_class: row.parse("verb_class", "a class id")?,
        noun: row.text("noun")?.to_owned(),
        noun_class: row.parse("noun_class", "a class id")?,
        all_nouns: row.convert("all_nouns", parse_str_list)?,
        all_noun_classes: row.convert("all_noun_classes", parse_int_list)?,
    };
    check_consistency(row, &narration)?;
    Ok(narration)
}

fn non_empty(row: &Row<'_>, column: &str) -> Result<String, ReadError> {
    let text = row.text(column)?;
    if text.trim().is_empty() {
        return Err(row.error(column, "empty"));
    }
    Ok(text.to_owned())
}

/// Checks that hold for every row EPIC publishes; a row breaking them is a damaged file.
fn check_consistency(row: &Row<'_>, n: &Narration) -> Result<(), ReadError> {
    if n.stop_frame < n.start_frame {
        return Err(row.error(
            "stop_frame",
            format!("{} is before start_frame {}", n.stop_frame, n.start_frame),
        ));
    }
    if n.stop_timestamp < n.start_timestamp {
        return Err(row.error("stop_timestamp", "before start_timestamp"));
    }
    if n.all_nouns.len() != n.all_noun_classes.len() {
        return Err(row.error(
            "all_noun_classes",
            format!(
                "{} classes for {} nouns in all_nouns",
                n.all_noun_classes.len(),
                n.all_nouns.len()
            ),
        ));
    }
    Ok(())
}

/// Refuses rows the reader would refuse, so that a generator bug shows up when the file is
/// written rather than when someone reads it.
fn check_writable(n: &Narration) -> io::Result<()> {
    let problem = if [&n.narration_id, &n.participant_id, &n.video_id]
        .iter()
        .any(|id| id.trim().is_empty())
    {
        Some("empty narration, participant or video id")
    } else if n.stop_frame < n.start_frame {
        Some("stop_frame before start_frame")
    } else if n.stop_timestamp < n.start_timestamp {
        Some("stop_timestamp before start_timestamp")
    } else if n.all_nouns.len() != n.all_noun_classes.len() {
        Some("all_nouns and all_noun_classes differ in length")
    } else {
        None
    };
    match problem {
        Some(problem) => Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("narration {:?}: {problem}", n.narration_id),
        )),
        None => Ok(()),
    }
}

fn narration_record(n: &Narration) -> io::Result<Vec<String>> {
    check_writable(n)?;
    Ok(vec![
        n.narration_id.clone(),
        n.participant_id.clone(),
        n.video_id.clone(),
        timestamp_field(n.narration_timestamp)?,
        timestamp_field(n.start_timestamp)?,
        timestamp_field(n.stop_timestamp)?,
        n.start_frame.to_string(),
        n.stop_frame.to_string(),
        n.narration.clone(),
        n.verb.clone(),
        n.verb_class.to_string(),
        n.noun.clone(),
        n.noun_class.to_string(),
        format_str_list(&n.all_nouns),
        format_int_list(&n.all_noun_classes),
    ])
}

fn timestamp_field(seconds: f64) -> io::Result<String> {
    format_timestamp(seconds).ok_or_else(|| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("timestamp {seconds} s cannot be written as HH:MM:SS.ff"),
        )
    })
}

/// The most fraction digits a timestamp may have (nanoseconds).
const MAX_FRACTION_DIGITS: u32 = 9;

/// Why a timestamp does not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("expected a timestamp HH:MM:SS.ff, found {text:?}: {reason}")]
pub struct TimestampError {
    pub text: String,
    pub reason: &'static str,
}

/// Parses `HH:MM:SS`, `HH:MM:SS.f…` (up to nine decimals) into seconds. Hours may have any
/// number of digits; minutes and seconds must be below 60. The result is the f64 nearest to the
/// decimal value, so `00:01:23.45` and `00:01:23.450` give the same number.
pub fn parse_timestamp(text: &str) -> Result<f64, TimestampError> {
    let fail = |reason| TimestampError {
        text: text.to_owned(),
        reason,
    };
    let mut parts = text.trim().split(':');
    let (Some(hours), Some(minutes), Some(seconds), None) =
        (parts.next(), parts.next(), parts.next(), parts.next())
    else {
        return Err(fail("needs three ':'-separated parts"));
    };
    let (whole_seconds, fraction) = seconds.split_once('.').unwrap_or((seconds, ""));
    if seconds.contains('.') && fraction.is_empty() {
        return Err(fail("no digits after '.'"));
    }
    let hours = digits(hours, 20).ok_or(fail("hours are not a number"))?;
    let minutes = digits(minutes, 2).ok_or(fail("minutes are not two digits"))?;
    let whole_seconds = digits(whole_seconds, 2).ok_or(fail("seconds are not two digits"))?;
    if minutes >= 60 || whole_seconds >= 60 {
        return Err(fail("minutes and seconds must be below 60"));
    }
    let fraction_digits = fraction.len() as u32;
    if fraction_digits > MAX_FRACTION_DIGITS {
        return Err(fail("more than nine decimals"));
    }
    let fraction = if fraction.is_empty() {
        0
    } else {
        digits(fraction, MAX_FRACTION_DIGITS as usize).ok_or(fail("decimals are not digits"))?
    };
    let scale = 10u64.pow(fraction_digits);
    let units = hours
        .checked_mul(3600)
        .and_then(|s| s.checked_add(minutes * 60 + whole_seconds))
        .and_then(|s| s.checked_mul(scale))
        .and_then(|u| u.checked_add(fraction))
        .ok_or(fail("too large"))?;
    // Both integers are exact in f64 for any real video length, and IEEE division rounds
    // correctly, so this is the f64 nearest to the decimal value.
    Ok(units as f64 / scale as f64)
}

/// `1..=max_len` ASCII digits as a number.
fn digits(text: &str, max_len: usize) -> Option<u64> {
    let valid =
        !text.is_empty() && text.len() <= max_len && text.bytes().all(|b| b.is_ascii_digit());
    if valid { text.parse().ok() } else { None }
}

/// Writes seconds as `HH:MM:SS.ff` with the fewest decimals (two to nine) that parse back to the
/// same f64. `None` for negative or non-finite values, which no timestamp can hold.
pub fn format_timestamp(seconds: f64) -> Option<String> {
    if !(0.0..=1e9).contains(&seconds) {
        return None;
    }
    let mut text = String::new();
    for fraction_digits in 2..=MAX_FRACTION_DIGITS {
        text = format_with_decimals(seconds, fraction_digits);
        if parse_timestamp(&text).ok() == Some(seconds) {
            break;
        }
    }
    Some(text)
}

fn format_with_decimals(seconds: f64, fraction_digits: u32) -> String {
    let scale = 10u64.pow(fraction_digits);
    let units = (seconds * scale as f64).round() as u64;
    let (whole, fraction) = (units / scale, units % scale);
    let (hours, minutes, secs) = (whole / 3600, whole / 60 % 60, whole % 60);
    format!(
        "{hours:02}:{minutes:02}:{secs:02}.{fraction:0width$}",
        width = fraction_digits as usize
    )
}

/// The margin that keeps `floor` from dropping a frame when `seconds · fps` lands a rounding
/// error below a whole number (4.35 s · 60 = 260.99999999999997).
const FRAME_EPSILON: f64 = 1e-6;

/// EPIC's frame number for a time: `floor(seconds · fps)`, which is how the published
/// `start_frame`/`stop_frame` relate to their timestamps, clamped to 1 because frame files start
/// at 1. Negative, NaN or absurd inputs give 1 rather than panicking.
pub fn timestamp_to_frame(seconds: f64, fps: f64) -> u64 {
    let frame = (seconds * fps + FRAME_EPSILON).floor();
    if frame.is_nan() {
        1
    } else {
        (frame as u64).max(1)
    }
}

/// A time inside frame `frame`: the middle of the interval [`timestamp_to_frame`] maps to it,
/// rounded to the millisecond so it is written with at most three decimals and reads back
/// exactly. `timestamp_to_frame(frame_to_timestamp(n, fps), fps) == n` for every `n ≥ 1` and
/// `fps < 1000`.
pub fn frame_to_timestamp(frame: u64, fps: f64) -> f64 {
    let middle = (frame as f64 + 0.5) / fps;
    (middle * 1000.0).round() / 1000.0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Three rows as EPIC publishes them (the first rows of P01_01 in EPIC_100_train.csv).
    const EPIC_ROWS: &str = "\
narration_id,participant_id,video_id,narration_timestamp,start_timestamp,stop_timestamp,start_frame,stop_frame,narration,verb,verb_class,noun,noun_class,all_nouns,all_noun_classes
P01_01_0,P01,P01_01,00:00:01.089,00:00:00.14,00:00:03.37,8,202,open door,open,3,door,3,['door'],[3]
P01_01_1,P01,P01_01,00:00:02.629,00:00:04.37,00:00:06.17,262,370,turn on light,turn-on,6,light,114,['light'],[114]
P01_01_2,P01,P01_01,00:00:05.349,00:00:06.98,00:00:09.49,418,569,close door,close,4,door,3,['door'],[3]
";

    fn write_temp(content: &str) -> (tempfile::TempDir, std::path::PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("EPIC_100_train.csv");
        std::fs::write(&path, content).unwrap();
        (dir, path)
    }

    fn tricky_narration() -> Narration {
        Narration {
            narration_id: "P02_103_17".into(),
            participant_id: "P02".into(),
            video_id: "P02_103".into(),
            narration_timestamp: 3601.089,
            start_timestamp: 3600.0,
            stop_timestamp: 3723.45,
            start_frame: 216_000,
            stop_frame: 223_407,
            narration: "put chef's knife, \"big\" one, in drawer\nthen close".into(),
            verb: "put".into(),
            verb_class: 1,
            noun: "knife".into(),
            noun_class: 4,
            all_nouns: vec!["chef's knife".into(), "drawer".into(), "it's \"x\"".into()],
            all_noun_classes: vec![4, 8, 299],
        }
    }

    #[test]
    fn reads_rows_as_epic_publishes_them() {
        let (_dir, path) = write_temp(EPIC_ROWS);
        let rows = read_annotations(&path).unwrap();
        assert_eq!(rows.len(), 3);
        let first = &rows[0];
        assert_eq!(first.narration_id, "P01_01_0");
        assert_eq!(first.narration_timestamp, 1.089);
        assert_eq!(first.start_timestamp, 0.14);
        assert_eq!((first.start_frame, first.stop_frame), (8, 202));
        assert_eq!(first.all_nouns, vec!["door".to_string()]);
        assert_eq!(rows[1].verb, "turn-on");
        assert_eq!(rows[1].all_noun_classes, vec![114]);
    }

    #[test]
    fn frames_follow_the_published_convention() {
        let (_dir, path) = write_temp(EPIC_ROWS);
        for row in read_annotations(&path).unwrap() {
            assert_eq!(
                timestamp_to_frame(row.start_timestamp, 60.0),
                row.start_frame
            );
            assert_eq!(timestamp_to_frame(row.stop_timestamp, 60.0), row.stop_frame);
        }
    }

    #[test]
    fn frame_to_timestamp_inverts_timestamp_to_frame() {
        for fps in [25.0, 29.97, 30.0, 50.0, 59.94, 60.0, 90.0, 240.0] {
            for frame in (1..20_000).step_by(7) {
                let t = frame_to_timestamp(frame, fps);
                assert_eq!(
                    timestamp_to_frame(t, fps),
                    frame,
                    "frame {frame} at {fps} fps"
                );
                let text = format_timestamp(t).unwrap();
                assert_eq!(parse_timestamp(&text).unwrap(), t, "{text}");
                assert!(text.len() <= "00:00:00.000".len(), "{text}");
            }
        }
        assert_eq!(timestamp_to_frame(0.0, 60.0), 1);
        assert_eq!(timestamp_to_frame(-3.0, 60.0), 1);
        assert_eq!(timestamp_to_frame(f64::NAN, 60.0), 1);
        assert_eq!(timestamp_to_frame(4.35, 60.0), 261);
    }

    #[test]
    fn round_trip_is_exact() {
        let (dir, path) = write_temp(EPIC_ROWS);
        let mut rows = read_annotations(&path).unwrap();
        rows.push(tricky_narration());
        let out = dir.path().join("out.csv");
        write_annotations(&out, &rows).unwrap();
        assert_eq!(read_annotations(&out).unwrap(), rows);
        // The published rows come out byte for byte as they went in.
        let text = std::fs::read_to_string(&out).unwrap();
        assert!(text.starts_with(EPIC_ROWS), "{text}");
    }

    #[test]
    fn timestamps_parse_at_their_edges() {
        assert_eq!(parse_timestamp("00:01:23.45").unwrap(), 83.45);
        assert_eq!(parse_timestamp("00:01:23.450").unwrap(), 83.45);
        assert_eq!(parse_timestamp("00:00:00.00").unwrap(), 0.0);
        assert_eq!(parse_timestamp("00:00:59.99").unwrap(), 59.99);
        assert_eq!(parse_timestamp("01:00:00").unwrap(), 3600.0);
        assert_eq!(
            parse_timestamp("123:59:59.5").unwrap(),
            123.0 * 3600.0 + 3599.5
        );
        assert_eq!(parse_timestamp(" 00:00:01.089 ").unwrap(), 1.089);
        assert_eq!(parse_timestamp("0:0:1.5").unwrap(), 1.5);
        for bad in [
            "",
            "1.5",
            "00:01",
            "00:00:00:01",
            "00:60:00.00",
            "00:00:60.00",
            "00:00:01.",
            "00:00:.5",
            "00:00:01.5x",
            "-1:00:00.00",
            "00:+1:00.00",
            "00:00:01.1234567890",
            "99999999999999999999:00:00",
        ] {
            assert!(parse_timestamp(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn timestamps_format_with_the_fewest_decimals() {
        assert_eq!(format_timestamp(83.45).unwrap(), "00:01:23.45");
        assert_eq!(format_timestamp(1.089).unwrap(), "00:00:01.089");
        assert_eq!(format_timestamp(3600.0).unwrap(), "01:00:00.00");
        assert_eq!(format_timestamp(59.999).unwrap(), "00:00:59.999");
        assert_eq!(format_timestamp(0.123456).unwrap(), "00:00:00.123456");
        assert_eq!(format_timestamp(-0.5), None);
        assert_eq!(format_timestamp(f64::INFINITY), None);
    }

    #[test]
    fn errors_name_file_column_and_line() {
        let broken = EPIC_ROWS.replace(",418,569,", ",418,five hundred,");
        let (_dir, path) = write_temp(&broken);
        let err = read_annotations(&path).unwrap_err();
        let ReadError::Field { field, message, .. } = &err else {
            panic!("{err}")
        };
        assert_eq!(field, "stop_frame");
        assert!(message.contains("line 4"), "{message}");
        assert!(err.to_string().contains(&path.display().to_string()));
    }

    #[test]
    fn a_missing_column_is_named() {
        let broken = EPIC_ROWS.replacen("noun_class,", "noun_klass,", 1);
        let (_dir, path) = write_temp(&broken);
        let err = read_annotations(&path).unwrap_err();
        assert!(
            matches!(&err, ReadError::Field { field, .. } if field == "noun_class"),
            "{err}"
        );
    }

    #[test]
    fn inconsistent_rows_are_refused() {
        let cases = [
            (",8,202,", ",208,202,", "stop_frame"),
            (
                "['door'],[3]\nP01_01_1",
                "['door'],\"[3, 4]\"\nP01_01_1",
                "all_noun_classes",
            ),
            ("P01_01_1,P01,", "P01_01_1,,", "participant_id"),
            ("['light']", "[light]", "all_nouns"),
            ("00:00:03.37", "00:00:03.3x", "stop_timestamp"),
            (",114,['light']", ",114,['light'],extra", "(row)"),
        ];
        for (from, to, field_name) in cases {
            let (_dir, path) = write_temp(&EPIC_ROWS.replacen(from, to, 1));
            let err = read_annotations(&path).unwrap_err();
            assert!(
                matches!(&err, ReadError::Field { field, .. } if field == field_name),
                "{from} -> {to}: {err}"
            );
        }
    }

    #[test]
    fn a_short_row_names_the_first_missing_column() {
        let (_dir, path) = write_temp(&EPIC_ROWS[..EPIC_ROWS.len() - 20]);
        let err = read_annotations(&path).unwrap_err();
        assert!(
            matches!(&err, ReadError::Field { field, message, .. }
                if field == "noun_class" && message.contains("line 4")),
            "{err}"
        );
    }

    #[test]
    fn writing_an_impossible_timestamp_fails_cleanly() {
        let dir = tempfile::tempdir().unwrap();
        let mut row = tricky_narration();
        row.start_timestamp = f64::NAN;
        let err = write_annotations(dir.path().join("x.csv"), &[row]).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
        let mut row = tricky_narration();
        row.all_noun_classes.pop();
        let err = write_annotations(dir.path().join("x.csv"), &[row]).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
        assert!(!dir.path().join("x.csv").exists());
    }
}
