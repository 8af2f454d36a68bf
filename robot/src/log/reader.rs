//! Reading episode logs back: a finished log strictly ([`read_back`]), an unfinished one — a
//! killed run's hidden temporary file, or a log whose writing failed — up to its last complete
//! chunk ([`read_partial`]).
//!
//! Both read the file front to back with the mcap crate's sans-I/O linear reader, not through
//! the summary section, so a file with no summary and no footer still reads. Every chunk is
//! decompressed whole and its CRC checked before any of its messages count: a chunk cut short
//! by a kill, or damaged, contributes nothing, and the chunks before it count in full.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mcap::McapError;
use mcap::read::ChannelAccumulator;
use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::episode_log::{EPISODE_METADATA, LogError};
use super::record_check;

/// What a log holds: messages per topic, each topic's schema, the `episode` metadata, and the
/// span of the messages' log times.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LogSummary {
    pub counts: BTreeMap<String, usize>,
    pub schemas: BTreeMap<String, String>,
    pub metadata: BTreeMap<String, String>,
    /// The earliest and latest log time, nanoseconds (`None` without messages).
    pub time_range: Option<(u64, u64)>,
}

impl LogSummary {
    pub fn messages(&self) -> usize {
        self.counts.values().sum()
    }
}

/// What [`read_partial`] recovered from a log, finished or not.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PartialLog {
    pub summary: LogSummary,
    /// Whether the file is a finished log: it reads to its footer and end magic without a fault.
    pub finished: bool,
    /// Why reading stopped before the end of a finished log (the cut a kill left, or damage):
    /// what `summary` holds is everything before it.
    pub stopped: Option<String>,
}

/// Reads a finished log: every record must be sound, and the file must end with its summary,
/// footer and end magic. Any fault is an error that names the file.
pub fn read_back(path: &Path) -> Result<LogSummary, LogError> {
    let bytes = read_file(path)?;
    let scan = scan(&bytes, Mode::Finished);
    match scan.stopped {
        Some(reason) => Err(fail(path, reason)),
        None if !scan.finished => Err(fail(path, "the log ends before its footer".into())),
        None => Ok(scan.summary),
    }
}

/// Reads what a log holds up to its last complete chunk, whether or not it was finished: a
/// killed run's file (no summary, no footer, a chunk cut short at the end) reads as far as its
/// writer had flushed. Errors only when the file cannot be read or is no MCAP file at all.
pub fn read_partial(path: &Path) -> Result<PartialLog, LogError> {
    let bytes = read_file(path)?;
    let scan = scan(&bytes, Mode::Partial);
    if !scan.started {
        let reason = scan.stopped.unwrap_or_else(|| "no MCAP header".into());
        return Err(fail(path, format!("not an MCAP log: {reason}")));
    }
    Ok(PartialLog {
        summary: scan.summary,
        finished: scan.finished,
        stopped: scan.stopped,
    })
}

/// The hidden temporary files that runs writing the log `path` left behind: a killed run's
/// unfinished log (see [`super::EpisodeLog`]), newest first.
pub fn unfinished_logs(path: &Path) -> Vec<PathBuf> {
    let Some(name) = path.file_name().map(|n| n.to_string_lossy().into_owned()) else {
        return Vec::new();
    };
    let prefix = format!(".{name}.tmp-");
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut found: Vec<(std::time::SystemTime, PathBuf)> = entries
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .map(|e| {
            let modified = e
                .metadata()
                .and_then(|m| m.modified())
                .unwrap_or(std::time::UNIX_EPOCH);
            (modified, e.path())
        })
        .collect();
    found.sort_by(|a, b| b.cmp(a));
    found.into_iter().map(|(_, p)| p).collect()
}

fn fail(path: &Path, message: String) -> LogError {
    LogError::File {
        file: path.display().to_string(),
        message,
    }
}

fn read_file(path: &Path) -> Result<Vec<u8>, LogError> {
    std::fs::read(path).map_err(|e| fail(path, format!("cannot read: {e}")))
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    /// The file must end with its end magic.
    Finished,
    /// The file may end anywhere.
    Partial,
}

struct Scan {
    summary: LogSummary,
    /// The magic and the header record were read: this is an MCAP file.
    started: bool,
    finished: bool,
    stopped: Option<String>,
}

/// The longest record (or decompressed chunk) accepted in a file of `len` bytes: far above what
/// the log writes (a chunk closes after 1 MiB, a depth image is a few MiB of JSON), but small
/// enough that a damaged length field cannot make the reader allocate more than a few times
/// the file.
fn record_limit(len: usize) -> usize {
    (32usize << 20).max(len.saturating_mul(16))
}

/// Reads `bytes` front to back, stopping at the first fault.
fn scan(bytes: &[u8], mode: Mode) -> Scan {
    let mut scan = Scan {
        summary: LogSummary::default(),
        started: false,
        finished: false,
        stopped: None,
    };
    let options = LinearReaderOptions::default()
        .with_skip_end_magic(mode == Mode::Partial)
        .with_validate_chunk_crcs(true)
        .with_prevalidate_chunk_crcs(true)
        .with_record_length_limit(record_limit(bytes.len()));
    let mut reader = LinearReader::new_with_options(options);
    let mut channels = ChannelAccumulator::default();
    let mut rest = bytes;
    let mut past_data_end = false;
    let mut footer = false;
    while let Some(event) = reader.next_event() {
        let record = match event {
            Ok(LinearReadEvent::ReadRequest(need)) => {
                let n = need.min(rest.len());
                reader.insert(n).copy_from_slice(&rest[..n]);
                reader.notify_read(n);
                rest = &rest[n..];
                continue;
            }
            Ok(LinearReadEvent::Record { data, opcode }) if record_check::is_read(opcode) => {
                record_check::check(opcode, data)
                    .and_then(|()| mcap::parse_record(opcode, data).map_err(|e| e.to_string()))
            }
            Ok(LinearReadEvent::Record { .. }) => continue,
            Err(e) => Err(describe(&e)),
        };
        let step = record.and_then(|record| {
            scan.started |= matches!(record, Record::Header(_));
            take(
                record,
                &mut scan.summary,
                &mut channels,
                &mut past_data_end,
                &mut footer,
            )
        });
        if let Err(reason) = step {
            scan.stopped = Some(reason);
            return scan;
        }
    }
    scan.finished = footer && bytes.ends_with(mcap::MAGIC);
    scan
}

fn describe(e: &McapError) -> String {
    match e {
        McapError::UnexpectedEof => "the file ends inside a record (cut short)".into(),
        other => other.to_string(),
    }
}

/// Takes one record into `summary`.
fn take(
    record: Record<'_>,
    summary: &mut LogSummary,
    channels: &mut ChannelAccumulator<'static>,
    past_data_end: &mut bool,
    footer: &mut bool,
) -> Result<(), String> {
    // The summary section repeats schemas and channels; the footer closes the file.
    if *past_data_end {
        if matches!(record, Record::Footer(_)) {
            *footer = true;
        }
        return Ok(());
    }
    match record {
        Record::Schema { header, data } => channels
            .add_schema(header, Cow::Owned(data.into_owned()))
            .map_err(|e| e.to_string()),
        Record::Channel(channel) => channels.add_channel(channel).map_err(|e| e.to_string()),
        Record::Message { header, data } => {
            let channel = channels.get(header.channel_id).ok_or_else(|| {
                format!(
                    "message {} on unknown channel {}",
                    header.sequence, header.channel_id
                )
            })?;
            let topic = &channel.topic;
            serde_json::from_slice::<serde::de::IgnoredAny>(&data)
                .map_err(|e| format!("{topic}: message is not JSON: {e}"))?;
            if let Some(schema) = &channel.schema {
                summary.schemas.insert(topic.clone(), schema.name.clone());
            }
            *summary.counts.entry(topic.clone()).or_default() += 1;
            let t = header.log_time;
            summary.time_range = Some(match summary.time_range {
                None => (t, t),
                Some((a, b)) => (a.min(t), b.max(t)),
            });
            Ok(())
        }
        Record::Metadata(record) if record.name == EPISODE_METADATA => {
            summary.metadata.extend(record.metadata);
            Ok(())
        }
        Record::DataEnd(_) => {
            *past_data_end = true;
            Ok(())
        }
        Record::Footer(_) => {
            *footer = true;
            Ok(())
        }
        _ => Ok(()),
    }
}
