//! `zm-robot inspect`: a log's topics, message counts and metadata.

use std::path::PathBuf;

use anyhow::Result;
use zm_robot::log::read_back;

use super::out;

#[derive(clap::Args)]
pub struct InspectArgs {
    /// The MCAP episode log.
    file: PathBuf,
}

pub fn run(args: InspectArgs) -> Result<()> {
    let file = args.file;
    let summary = read_back(&file)?;
    for (topic, count) in &summary.counts {
        let schema = summary.schemas.get(topic).map(String::as_str).unwrap_or("");
        out(&format!("{topic:24} {schema:28} {count}"))?;
    }
    for (key, value) in &summary.metadata {
        out(&format!("metadata {key} = {value}"))?;
    }
    Ok(())
}
