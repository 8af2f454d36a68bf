//! The training data: a curated dataset opened through the dataset crate's lazy reader, checked
//! against the config, scanned for unreadable frames, split by clip, with normalization fitted
//! on the training side; and the batches made from it.

pub mod batch;
pub mod image;
pub mod loader;
pub mod normalize;
pub mod split;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use zm_core::action::ActionRepr;
use zm_datasets::format::{DatasetReader, Manifest, SampleRow};
use zm_datasets::taxonomy::Skill;

pub use batch::{BatchShape, HostBatch};
pub use image::FrameStore;
pub use normalize::Normalizer;
pub use split::ClipSplit;

use crate::config::{Arch, TrainConfig};

#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("{}: no dataset there (expected a curated dataset made by `zm-data curate`)", .0.display())]
    Missing(PathBuf),
    #[error(transparent)]
    Dataset(#[from] zm_datasets::format::DatasetError),
    #[error("{}: the dataset has no samples", .0.display())]
    Empty(PathBuf),
    #[error("{}: actions are {found}, but the config trains on {expected} (set action_repr in --config to train on it)", path.display())]
    ActionRepr {
        path: PathBuf,
        found: ActionRepr,
        expected: ActionRepr,
    },
    #[error("{}: {message}", path.display())]
    Chunk { path: PathBuf, message: String },
    #[error("{}: the dataset is skill {found}, but --skill says {expected}", path.display())]
    Skill {
        path: PathBuf,
        found: Skill,
        expected: Skill,
    },
    #[error("{}: sample {index} (clip {clip}, frame {frame}) has a non-finite {what}", path.display())]
    NonFinite {
        path: PathBuf,
        index: usize,
        clip: u32,
        frame: u64,
        what: &'static str,
    },
    #[error("{}: {source}", path.display())]
    Split {
        path: PathBuf,
        source: split::TooFewClips,
    },
    #[error("{}: every frame is unreadable ({count} corrupt), e.g. {example}", path.display())]
    AllCorrupt {
        path: PathBuf,
        count: usize,
        example: String,
    },
    #[error("{}: normalization: {source}", path.display())]
    Stats {
        path: PathBuf,
        source: normalize::StatsError,
    },
}

/// A frame that could not be read, found before training.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CorruptFrame {
    pub path: PathBuf,
    pub reason: String,
}

/// The opened, checked and split dataset.
pub struct TrainData {
    pub root: PathBuf,
    pub manifest: Manifest,
    /// Every usable sample, in dataset order.
    pub rows: Vec<SampleRow>,
    /// Indices into `rows`.
    pub train: Vec<usize>,
    pub validation: Vec<usize>,
    pub split: ClipSplit,
    /// Goal image of each clip, by clip index.
    pub goals: BTreeMap<u32, PathBuf>,
    /// Frames found unreadable before training; their samples were dropped.
    pub corrupt: Vec<CorruptFrame>,
    /// Samples dropped with them.
    pub dropped_samples: usize,
    pub normalizer: Normalizer,
}

/// Opens and checks `dir` for `config`; `frames` receives the decoded frames that fit its cache.
pub fn open(
    dir: &Path,
    config: &TrainConfig,
    skill: Option<Skill>,
    frames: &FrameStore,
) -> Result<TrainData, DataError> {
    if !dir.join(zm_datasets::format::MANIFEST_FILE).is_file() {
        return Err(DataError::Missing(dir.to_path_buf()));
    }
    let reader = DatasetReader::open(dir)?;
    let manifest = reader.manifest().clone();
    if reader.is_empty() {
        return Err(DataError::Empty(dir.to_path_buf()));
    }
    check_manifest(dir, &manifest, config, skill)?;
    let rows = reader.iter().collect::<Result<Vec<_>, _>>()?;
    check_finite(dir, &rows)?;
    let goals: BTreeMap<u32, PathBuf> = manifest
        .clips
        .iter()
        .map(|c| (c.clip_index, dir.join(&c.goal_image)))
        .collect();
    let (rows, corrupt, dropped_samples) = drop_corrupt(dir, rows, &goals, frames)?;
    let clips: Vec<u32> = rows
        .iter()
        .map(|r| r.clip)
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    let v = &config.validation;
    let split =
        split::split_clips(&clips, v.fraction, v.min_clips, config.seed).map_err(|source| {
            DataError::Split {
                path: dir.to_path_buf(),
                source,
            }
        })?;
    let val_clips: BTreeSet<u32> = split.validation.iter().copied().collect();
    let (validation, train): (Vec<usize>, Vec<usize>) =
        (0..rows.len()).partition(|&i| val_clips.contains(&rows[i].clip));
    let normalizer = Normalizer::fit(train.iter().map(|&i| &rows[i]), config.arch, manifest.chunk)
        .map_err(|source| DataError::Stats {
            path: dir.to_path_buf(),
            source,
        })?;
    Ok(TrainData {
        root: dir.to_path_buf(),
        manifest,
        rows,
        train,
        validation,
        split,
        goals,
        corrupt,
        dropped_samples,
        normalizer,
    })
}

/// The representation, chunk and skill the config expects, against the manifest.
fn check_manifest(
    dir: &Path,
    m: &Manifest,
    config: &TrainConfig,
    skill: Option<Skill>,
) -> Result<(), DataError> {
    if m.action_repr != config.action_repr {
        return Err(DataError::ActionRepr {
            path: dir.to_path_buf(),
            found: m.action_repr,
            expected: config.action_repr,
        });
    }
    let chunk_err = |message: String| {
        Err(DataError::Chunk {
            path: dir.to_path_buf(),
            message,
        })
    };
    match config.arch {
        Arch::Act if config.act.chunk_size != m.chunk => {
            return chunk_err(format!(
                "the dataset has chunks of {}, but act.chunk_size is {} (they must agree)",
                m.chunk, config.act.chunk_size
            ));
        }
        Arch::Diffusion if config.diffusion.n_action_steps > m.chunk => {
            return chunk_err(format!(
                "the dataset has chunks of {}, fewer than diffusion.n_action_steps = {}",
                m.chunk, config.diffusion.n_action_steps
            ));
        }
        _ => {}
    }
    if config.act.state_dim != 6 && config.arch == Arch::Act
        || config.diffusion.state_dim != 6 && config.arch == Arch::Diffusion
    {
        return chunk_err("the dataset's state is 6-D; the network's state_dim must be 6".into());
    }
    if let Some(expected) = skill
        && expected != m.skill
    {
        return Err(DataError::Skill {
            path: dir.to_path_buf(),
            found: m.skill,
            expected,
        });
    }
    Ok(())
}

fn check_finite(dir: &Path, rows: &[SampleRow]) -> Result<(), DataError> {
    for (index, r) in rows.iter().enumerate() {
        let what = if !r.state.iter().all(|v| v.is_finite()) {
            "state"
        } else if !r.action.iter().all(|v| v.is_finite()) {
            "action"
        } else {
            continue;
        };
        return Err(DataError::NonFinite {
            path: dir.to_path_buf(),
            index,
            clip: r.clip,
            frame: r.frame,
            what,
        });
    }
    Ok(())
}

/// Decodes every frame that fits the cache (checking the rest by header), and drops the
/// samples whose current or goal frame cannot be read.
fn drop_corrupt(
    dir: &Path,
    rows: Vec<SampleRow>,
    goals: &BTreeMap<u32, PathBuf>,
    frames: &FrameStore,
) -> Result<(Vec<SampleRow>, Vec<CorruptFrame>, usize), DataError> {
    let mut paths: Vec<PathBuf> = goals.values().cloned().collect();
    paths.extend(rows.iter().map(|r| dir.join(&r.image)));
    paths.sort();
    paths.dedup();
    let bad: Vec<CorruptFrame> = paths
        .par_iter()
        .filter_map(|path| {
            let checked = if frames.has_room() {
                frames.load(path).map(|_| ())
            } else {
                image::check_header(path)
            };
            checked.err().map(|reason| CorruptFrame {
                path: path.clone(),
                reason,
            })
        })
        .collect();
    let bad_paths: BTreeSet<&Path> = bad.iter().map(|c| c.path.as_path()).collect();
    let total = rows.len();
    let kept: Vec<SampleRow> = rows
        .into_iter()
        .filter(|r| {
            let goal_ok = goals
                .get(&r.clip)
                .is_some_and(|g| !bad_paths.contains(g.as_path()));
            goal_ok && !bad_paths.contains(dir.join(&r.image).as_path())
        })
        .collect();
    if kept.is_empty() {
        let example = bad
            .first()
            .map(|c| format!("{}: {}", c.path.display(), c.reason))
            .unwrap_or_default();
        return Err(DataError::AllCorrupt {
            path: dir.to_path_buf(),
            count: bad.len(),
            example,
        });
    }
    let dropped = total - kept.len();
    Ok((kept, bad, dropped))
}
