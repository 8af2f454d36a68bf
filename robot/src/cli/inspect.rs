//! `zm-robot inspect`: a log's topics, message counts and metadata — of a finished log, or of
//! an unfinished one (a killed run's temporary file, a run whose log could not be finished) as
//! far as its last complete chunk, with a note saying it was not finished.

use std::path::PathBuf;

use anyhow::Result;
use zm_robot::log::episode_log::{DROPPED_KEY, DROPPED_NOTE};
use zm_robot::log::{read_partial, unfinished_logs};

use super::out;

#[derive(clap::Args)]
pub struct InspectArgs {
    /// The MCAP episode log. Where it is missing, the newest unfinished log a killed run left
    /// beside it (`.NAME.tmp-…`) is read instead.
    file: PathBuf,
}

pub fn run(args: InspectArgs) -> Result<()> {
    let mut file = args.file;
    if !file.exists()
        && let Some(unfinished) = unfinished_logs(&file).into_iter().next()
    {
        eprintln!(
            "zm-robot: note: {} does not exist; reading {}, the unfinished log of a run that was killed",
            file.display(),
            unfinished.display()
        );
        file = unfinished;
    }
    let log = read_partial(&file)?;
    if !log.finished {
        let why = log
            .stopped
            .as_deref()
            .map(|s| format!(" (reading stopped: {s})"))
            .unwrap_or_default();
        out(&format!(
            "note: {} was not finished (the run was killed, its log could not be closed, or \
             the file is damaged): read up to its last complete chunk{why}",
            file.display()
        ))?;
    } else if log.summary.metadata.get(DROPPED_KEY).map(String::as_str) == Some(DROPPED_NOTE) {
        out(&format!(
            "note: {} was closed without the episode's outcome: the run ended on an error",
            file.display()
        ))?;
    }
    let summary = &log.summary;
    for (topic, count) in &summary.counts {
        let schema = summary.schemas.get(topic).map(String::as_str).unwrap_or("");
        out(&format!("{topic:24} {schema:28} {count}"))?;
    }
    if let Some((first, last)) = summary.time_range {
        out(&format!(
            "time {:.3} s .. {:.3} s",
            first as f64 * 1e-9,
            last as f64 * 1e-9
        ))?;
    }
    for (key, value) in &summary.metadata {
        out(&format!("metadata {key} = {value}"))?;
    }
    Ok(())
}
