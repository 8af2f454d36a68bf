//! `zm-data`: make, curate and inspect wrist-trajectory datasets.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;

use zm_core::action::ActionRepr;
use zm_datasets::curate::{CurateOptions, curate};
use zm_datasets::epic::read_epic_fields;
use zm_datasets::format::DatasetReader;
use zm_datasets::hands::read_hands;
use zm_datasets::hands::wrist::{WristConvention, wrist_pose};
use zm_datasets::synth::{SynthConfig, SynthProgress, SynthSkill, generate};
use zm_datasets::taxonomy::{Skill, Taxonomy};

#[path = "zm-data/lerobot_cmd.rs"]
mod lerobot_cmd;

#[derive(Parser)]
#[command(
    name = "zm-data",
    version,
    about = "Make, curate and inspect 6-D wrist-trajectory datasets from egocentric human video"
)]
struct Cli {
    /// Print machine-readable JSON instead of text.
    #[arg(long, global = true)]
    json: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Generate synthetic egocentric "human video" in the raw EPIC layout (CSV, EPIC-Fields, hands, frames).
    Synth(SynthArgs),
    /// Curate raw EPIC-style inputs into a training dataset for one skill (or every skill found).
    Curate(CurateArgs),
    /// Summarize a curated dataset: counts, stats, scale estimates; optionally verify checksums.
    Inspect {
        /// The dataset directory (made by `zm-data curate`, or a LeRobot v3.0 dataset).
        dir: PathBuf,
        /// Recompute every file's SHA-256 against the manifest.
        #[arg(long)]
        verify: bool,
    },
    /// Write a curated dataset as a LeRobot v3.0 dataset (lerobot 0.4's format).
    ExportLerobot(lerobot_cmd::ExportArgs),
    /// Read a LeRobot v3.0 dataset written by `export-lerobot` back into a curated dataset.
    ImportLerobot(lerobot_cmd::ImportArgs),
    /// Summarize an EPIC-Fields per-video JSON file.
    Cameras {
        /// The EPIC-Fields JSON file.
        file: PathBuf,
    },
    /// Print the 6-D wrist pose (x, y, z in camera metres; extrinsic-xyz Euler angles) of a hands file.
    Wrist {
        /// A hands file: the fixture JSON schema or a HaMeR .npz.
        #[arg(long)]
        hands: PathBuf,
        /// `zeromimic` reproduces the official code (left hands not mirrored); `fixed` mirrors them.
        #[arg(long, default_value = "fixed")]
        convention: WristConvention,
    },
}

#[derive(Args)]
struct SynthArgs {
    /// Output directory (the raw EPIC root); written atomically.
    #[arg(long)]
    out: PathBuf,
    /// Skills to perform, comma-separated: slide_opening, slide_closing, hinge_opening,
    /// hinge_closing, pouring, picking, placing, cutting, stirring.
    #[arg(long, default_value = "slide_opening", value_delimiter = ',')]
    skill: Vec<SynthSkill>,
    /// Number of clips (one video each).
    #[arg(long, default_value_t = 8)]
    clips: usize,
    /// Random seed; the same seed gives byte-identical output.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Sparse SfM points per video (the real EPIC-Fields files hold about 10 000).
    #[arg(long, default_value_t = SynthConfig::default().points_per_video)]
    points: usize,
    /// Rendered frame size, WIDTHxHEIGHT (EPIC's 456x256 by default).
    #[arg(long, default_value = "456x256", value_parser = parse_size)]
    size: (u32, u32),
}

/// `WIDTHxHEIGHT`, both positive.
fn parse_size(text: &str) -> Result<(u32, u32), String> {
    let (w, h) = text
        .split_once('x')
        .ok_or_else(|| format!("'{text}' is not WIDTHxHEIGHT"))?;
    let w: u32 = w.parse().map_err(|_| format!("bad width in '{text}'"))?;
    let h: u32 = h.parse().map_err(|_| format!("bad height in '{text}'"))?;
    if w == 0 || h == 0 {
        return Err(format!("'{text}': sizes must be positive"));
    }
    Ok((w, h))
}

#[derive(Args)]
struct CurateArgs {
    /// The raw EPIC root (annotations/, fields/, hands/, frames/).
    #[arg(long)]
    epic_root: PathBuf,
    /// Output dataset directory (with no --skill: one sub-directory per skill found).
    #[arg(long)]
    out: PathBuf,
    /// Curate only this skill.
    #[arg(long)]
    skill: Option<Skill>,
    /// Skill → verbs/nouns mapping (TOML); the shipped default otherwise.
    #[arg(long)]
    taxonomy: Option<PathBuf>,
    /// Ignore camera motion (the "w/o SfM" ablation).
    #[arg(long)]
    no_sfm: bool,
    /// Action representation: relT+relO, absT+absO, absT+relO, relT+absO, zeromimic-euler.
    #[arg(long, default_value = "relT+relO")]
    action: ActionRepr,
    /// Future steps per sample.
    #[arg(long, default_value_t = 10)]
    chunk: usize,
    /// Source frames between chunk steps (default: 0.1 s at the video's frame rate).
    #[arg(long)]
    stride: Option<usize>,
    /// Wrist convention: fixed (left hands mirrored back) or zeromimic (the official code's).
    #[arg(long, default_value = "fixed")]
    convention: WristConvention,
    /// Half-width (pixels) of the window around the fingers whose sparse points give the scene depth for the scale estimate.
    #[arg(long, default_value_t = CurateOptions::default().scale_window_px)]
    scale_window: f64,
    /// Seconds after each contact onset that feed the scale estimate.
    #[arg(long, default_value_t = CurateOptions::default().scale_onset_seconds)]
    scale_onset: f64,
    /// Half-width, in log space, of the depth-ratio cluster taken as the touched surface.
    #[arg(long, default_value_t = CurateOptions::default().scale_bandwidth)]
    scale_bandwidth: f64,
    /// Keep frames before the first hand–object contact too.
    #[arg(long)]
    include_pre_contact: bool,
    /// Stored frame size, WIDTHxHEIGHT.
    #[arg(long, default_value = "456x256", value_parser = parse_size)]
    size: (u32, u32),
    /// Replace an existing dataset at --out.
    #[arg(long)]
    force: bool,
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = run(&cli) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: &Cli) -> Result<()> {
    match &cli.command {
        Command::Synth(a) => synth(a, cli.json),
        Command::Curate(a) => run_curate(a, cli.json),
        Command::Inspect { dir, .. } if zm_datasets::lerobot::is_lerobot_dataset(dir) => {
            lerobot_cmd::inspect(dir, cli.json)
        }
        Command::Inspect { dir, verify } => inspect(dir, *verify, cli.json),
        Command::ExportLerobot(a) => lerobot_cmd::export(a, cli.json),
        Command::ImportLerobot(a) => lerobot_cmd::import(a, cli.json),
        Command::Cameras { file } => cameras(file, cli.json),
        Command::Wrist { hands, convention } => wrist(hands, *convention, cli.json),
    }
}

fn bar(json: bool, what: &str) -> ProgressBar {
    if json {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template(
            "{msg} [{bar:40}] {pos}/{len} clips  {elapsed_precise} (eta {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar.set_message(what.to_string());
    bar.enable_steady_tick(Duration::from_millis(200));
    bar
}

fn synth(a: &SynthArgs, json: bool) -> Result<()> {
    let config = SynthConfig {
        skills: a.skill.clone(),
        clips: a.clips,
        seed: a.seed,
        points_per_video: a.points,
        image_size: [a.size.0, a.size.1],
        ..SynthConfig::default()
    };
    let progress = bar(json, "synth");
    progress.set_style(
        ProgressStyle::with_template(
            "{msg} [{bar:40}] {pos}/{len} frames  {elapsed_precise} (eta {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let report = |p: SynthProgress| {
        progress.set_length(p.frames_total as u64);
        progress.set_position(p.frames_done as u64);
    };
    let summary = generate(&a.out, &config, &report)
        .with_context(|| format!("synth into {}", a.out.display()))?;
    progress.finish_and_clear();
    if json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        println!(
            "{}: {} clips in {} videos, {} frames ({} with a hand file, {} registered), {} sparse points",
            summary.root.display(),
            summary.clips,
            summary.videos,
            summary.frames,
            summary.hand_files,
            summary.registered_frames,
            summary.sparse_points
        );
    }
    Ok(())
}

fn run_curate(a: &CurateArgs, json: bool) -> Result<()> {
    let taxonomy = match &a.taxonomy {
        Some(p) => Taxonomy::read(p)?,
        None => Taxonomy::default_mapping(),
    };
    let options = CurateOptions {
        action_repr: a.action,
        chunk: a.chunk,
        stride: a.stride,
        sfm: !a.no_sfm,
        wrist_convention: a.convention,
        from_contact: !a.include_pre_contact,
        overwrite: a.force,
        scale_window_px: a.scale_window,
        scale_onset_seconds: a.scale_onset,
        scale_bandwidth: a.scale_bandwidth,
        image_size: a.size,
        ..CurateOptions::default()
    };
    if a.chunk == 0 {
        bail!("--chunk must be at least 1");
    }
    let progress = bar(json, "curate");
    let curated = curate(
        &a.epic_root,
        &a.out,
        a.skill,
        &taxonomy,
        &options,
        &progress,
    )?;
    progress.finish_and_clear();
    if json {
        let out: Vec<_> = curated
            .iter()
            .map(|c| json!({"dir": c.dir, "samples": c.manifest.samples, "clips": c.manifest.clips.len(), "report": c.report}))
            .collect();
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        for c in &curated {
            print!("{}", c.report.human());
            println!("  → {} ({:.1} s)", c.dir.display(), c.report.seconds);
        }
    }
    Ok(())
}

fn inspect(dir: &Path, verify: bool, json: bool) -> Result<()> {
    let reader = DatasetReader::open(dir)?;
    if verify {
        reader.verify()?;
    }
    let m = reader.manifest();
    let report: Option<serde_json::Value> = std::fs::read(dir.join("report.json"))
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok());
    if json {
        let out = json!({
            "dir": dir, "skill": m.skill, "action_repr": m.action_repr, "chunk": m.chunk, "stride": m.stride,
            "sfm": m.sfm, "samples": m.samples, "clips": m.clips.len(), "image_size": [m.image_width, m.image_height],
            "stats": m.stats, "scales": m.clips.iter().map(|c| (c.video_id.clone(), c.scale)).collect::<std::collections::BTreeMap<_, _>>(),
            "verified": verify, "report": report,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    println!(
        "{}: skill {}, {} samples in {} clips",
        dir.display(),
        m.skill,
        m.samples,
        m.clips.len()
    );
    println!(
        "  action {} (chunk {}, stride {}), {}, frames {}×{}",
        m.action_repr,
        m.chunk,
        m.stride,
        if m.sfm {
            "SfM camera frames"
        } else {
            "w/o SfM"
        },
        m.image_width,
        m.image_height
    );
    let fmt = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:+.3}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    println!("  state mean [{}]", fmt(&m.stats.state.mean));
    println!("  state std  [{}]", fmt(&m.stats.state.std));
    let last = m.chunk.saturating_sub(1) * 6;
    if m.stats.action.mean.len() >= last + 6 {
        println!(
            "  action step {} mean [{}]",
            m.chunk,
            fmt(&m.stats.action.mean[last..last + 6])
        );
        println!(
            "  action step {} std  [{}]",
            m.chunk,
            fmt(&m.stats.action.std[last..last + 6])
        );
    }
    for c in &m.clips {
        println!(
            "  clip {:>3} {:<24} {:>5} samples  scale {:.4} SfM units/m",
            c.clip_index, c.narration_id, c.samples, c.scale
        );
    }
    if verify {
        println!("  checksums: all {} files match", m.files.len());
    }
    Ok(())
}

fn cameras(file: &Path, json: bool) -> Result<()> {
    let fields = read_epic_fields(file)?;
    let summary = fields.summary();
    if json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
        return Ok(());
    }
    let k = &summary.intrinsics;
    println!(
        "{}: camera {} {}×{}",
        file.display(),
        summary.camera_id,
        k.width,
        k.height
    );
    println!(
        "  fx {:.2} fy {:.2} cx {:.2} cy {:.2}  distortion {:?}",
        k.fx, k.fy, k.cx, k.cy, k.distortion
    );
    match (summary.first_frame, summary.last_frame) {
        (Some(a), Some(b)) => println!(
            "  {} registered frames in {a}..={b} ({} unregistered, longest gap {})",
            summary.frames_registered, summary.frames_missing, summary.longest_gap
        ),
        _ => println!("  no registered frame"),
    }
    println!(
        "  {} sparse points, camera path {:.3} SfM units",
        summary.points, summary.camera_path_length
    );
    if let Some(d) = summary.median_depth {
        println!(
            "  median point depth {d:.3} SfM units (over {} frames)",
            summary.depth_frames_sampled
        );
    }
    if let Some(b) = summary.points_bbox {
        println!(
            "  points box min {:?} max {:?}",
            b.min.map(|v| (v * 1e3).round() / 1e3),
            b.max.map(|v| (v * 1e3).round() / 1e3)
        );
    }
    Ok(())
}

fn wrist(path: &Path, convention: WristConvention, json: bool) -> Result<()> {
    let hands = read_hands(path)?;
    let w =
        wrist_pose(&hands, convention).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let q = w.qpos_euler();
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(
                &json!({"hand": w.side.key(), "convention": convention.name(), "qpos_xyz_euler_xyz": q, "confidence": w.confidence, "contact": w.contact})
            )?
        );
    } else {
        println!(
            "{} ({}): x {:+.4} y {:+.4} z {:+.4} m   α {:+.4} β {:+.4} γ {:+.4} rad",
            w.side.key(),
            convention.name(),
            q[0],
            q[1],
            q[2],
            q[3],
            q[4],
            q[5]
        );
    }
    Ok(())
}
