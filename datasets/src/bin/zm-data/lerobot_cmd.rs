//! `zm-data export-lerobot`, `import-lerobot`, and `inspect` of a LeRobot dataset.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use serde_json::json;

use zm_datasets::lerobot::{self, LerobotDataset, VideoMode};

#[derive(Args)]
pub struct ExportArgs {
    /// The curated dataset (made by `zm-data curate`).
    pub dataset: PathBuf,
    /// The LeRobot dataset directory to write; it appears only when complete.
    pub out: PathBuf,
    /// How images are stored. `none`: as `image` features, the frames' JPEG bytes inside the
    /// parquet (lossless: the curated JPEGs as they are). `h264` or `av1`: the current image as
    /// mp4 video under `videos/` (yuv420p, a keyframe every 2 frames, as LeRobot encodes;
    /// lossy), the goal image staying in the parquet since it is constant per episode.
    #[arg(long, value_enum, default_value = "none")]
    pub video: VideoMode,
    /// Replace OUT if it exists.
    #[arg(long)]
    pub force: bool,
}

#[derive(Args)]
pub struct ImportArgs {
    /// The LeRobot v3.0 dataset (with the `zeromimic` block `export-lerobot` writes). A
    /// current image stored as H.264 or AV1 video is decoded and saved as JPEG.
    pub src: PathBuf,
    /// The curated dataset directory to write; it appears only when complete.
    pub out: PathBuf,
    /// Replace OUT if it exists.
    #[arg(long)]
    pub force: bool,
}

pub fn export(a: &ExportArgs, json: bool) -> Result<()> {
    let progress = super::bar(json, "export");
    let report = |done: u64, total: u64| {
        progress.set_length(total);
        progress.set_position(done);
    };
    let summary = lerobot::export(&a.dataset, &a.out, a.video, a.force, &report)
        .with_context(|| format!("export {} to {}", a.dataset.display(), a.out.display()))?;
    progress.finish_and_clear();
    if json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
        return Ok(());
    }
    println!(
        "{}: LeRobot {} dataset, {} episodes, {} frames, {} tasks, {} fps, {} files, {:.1} MB in {:.1} s",
        summary.out.display(),
        lerobot::CODEBASE_VERSION,
        summary.episodes,
        summary.frames,
        summary.tasks,
        summary.fps,
        summary.files.len(),
        summary.bytes() as f64 / 1e6,
        summary.seconds
    );
    Ok(())
}

pub fn import(a: &ImportArgs, json: bool) -> Result<()> {
    let started = std::time::Instant::now();
    let progress = super::bar(json, "import");
    let report = |done: u64, total: u64| {
        progress.set_length(total);
        progress.set_position(done);
    };
    let manifest = lerobot::import(&a.src, &a.out, a.force, &report)
        .with_context(|| format!("import {} to {}", a.src.display(), a.out.display()))?;
    progress.finish_and_clear();
    let seconds = started.elapsed().as_secs_f64();
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&json!({
                "out": a.out, "skill": manifest.skill, "action_repr": manifest.action_repr,
                "chunk": manifest.chunk, "clips": manifest.clips.len(), "samples": manifest.samples,
                "seconds": seconds,
            }))?
        );
    } else {
        println!(
            "{}: skill {}, {} samples in {} clips ({}, chunk {}) in {:.1} s",
            a.out.display(),
            manifest.skill,
            manifest.samples,
            manifest.clips.len(),
            manifest.action_repr,
            manifest.chunk,
            seconds
        );
    }
    Ok(())
}

/// `zm-data inspect` of a LeRobot dataset: its meta files, checked.
pub fn inspect(dir: &Path, json: bool) -> Result<()> {
    let ds = LerobotDataset::open(dir)?;
    let z = ds.info.zeromimic();
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&json!({
                "dir": dir, "format": "lerobot", "codebase_version": ds.info.codebase_version,
                "episodes": ds.info.total_episodes, "frames": ds.info.total_frames, "fps": ds.info.fps,
                "tasks": ds.tasks, "features": ds.info.features, "data_files": ds.data_files.len(),
                "skill": z.skill, "action_repr": z.action_repr, "chunk": z.chunk, "stride": z.stride,
            }))?
        );
        return Ok(());
    }
    println!(
        "{}: LeRobot {} dataset, skill {}, {} frames in {} episodes at {} fps, {} data file(s)",
        dir.display(),
        ds.info.codebase_version,
        z.skill,
        ds.info.total_frames,
        ds.info.total_episodes,
        ds.info.fps,
        ds.data_files.len()
    );
    println!(
        "  action {} (chunk {}, stride {})",
        z.action_repr, z.chunk, z.stride
    );
    for (name, f) in &ds.info.features {
        let codec = f
            .info
            .as_ref()
            .and_then(|i| i.get("video.codec"))
            .and_then(|c| c.as_str())
            .map(|c| format!(" ({c})"))
            .unwrap_or_default();
        println!("  {name:<28} {:<8} {:?}{codec}", f.dtype, f.shape);
    }
    let shown: Vec<&str> = ds.tasks.iter().take(5).map(String::as_str).collect();
    println!(
        "  {} task(s): {}{}",
        ds.tasks.len(),
        shown.join("; "),
        if ds.tasks.len() > 5 { "; …" } else { "" }
    );
    Ok(())
}
