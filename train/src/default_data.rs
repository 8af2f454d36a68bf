//! The embedded default dataset: synthetic egocentric clips of one skill made by the dataset
//! crate's generator and curated by its real pipeline, deterministic in the seed, cached under
//! the run's output folder so a resumed or repeated run reuses it.

use std::path::{Path, PathBuf};

use indicatif::ProgressBar;
use zm_datasets::curate::{CurateOptions, curate};
use zm_datasets::format::DatasetReader;
use zm_datasets::synth::{SynthConfig, SynthProgress, SynthSkill, generate};
use zm_datasets::taxonomy::{Skill, Taxonomy};

/// What the default dataset is made of.
#[derive(Debug, Clone, PartialEq)]
pub struct DefaultData {
    pub skill: Skill,
    pub clips: usize,
    pub seed: u64,
    /// `(width, height)` the frames are rendered and stored at.
    pub image_size: (u32, u32),
}

impl DefaultData {
    /// The folder (under `out`) this dataset is cached in; its name carries every input, so a
    /// different seed or size never reuses a stale cache.
    pub fn cache_dir(&self, out: &Path) -> PathBuf {
        let (w, h) = self.image_size;
        out.join("default-data").join(format!(
            "{}-{}clips-seed{}-{w}x{h}",
            self.skill, self.clips, self.seed
        ))
    }
}

#[derive(Debug, thiserror::Error)]
pub enum DefaultDataError {
    #[error(
        "--skill {0}: the synthetic generator films the nine skills (slide_opening, slide_closing, hinge_opening, hinge_closing, pouring, picking, placing, cutting, stirring), not this one"
    )]
    Unsupported(Skill),
    #[error("synthetic data: {0}")]
    Synth(#[from] zm_datasets::synth::SynthError),
    #[error("curating the synthetic data: {0}")]
    Curate(#[from] zm_datasets::curate::CurateError),
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// The curated dataset of `spec`, generating and curating it on the first call.
pub fn ensure(
    out: &Path,
    spec: &DefaultData,
    progress: &ProgressBar,
) -> Result<PathBuf, DefaultDataError> {
    let root = spec.cache_dir(out);
    let dataset = root.join("dataset");
    if DatasetReader::open(&dataset).is_ok() {
        return Ok(dataset);
    }
    let skill: SynthSkill = spec
        .skill
        .name()
        .parse()
        .map_err(|_| DefaultDataError::Unsupported(spec.skill))?;
    let raw = root.join("raw");
    let (w, h) = spec.image_size;
    let config = SynthConfig {
        skills: vec![skill],
        clips: spec.clips,
        seed: spec.seed,
        image_size: [w, h],
        overwrite: true,
        ..SynthConfig::default()
    };
    progress.set_message("synthesizing clips");
    let report = |p: SynthProgress| {
        progress.set_length(p.frames_total as u64);
        progress.set_position(p.frames_done as u64);
    };
    generate(&raw, &config, &report)?;
    progress.set_message("curating");
    progress.set_position(0);
    let options = CurateOptions {
        image_size: spec.image_size,
        overwrite: true,
        ..CurateOptions::default()
    };
    curate(
        &raw,
        &dataset,
        Some(spec.skill),
        &Taxonomy::default_mapping(),
        &options,
        progress,
    )?;
    // The raw video is only an intermediate; the curated dataset holds what training reads.
    std::fs::remove_dir_all(&raw).map_err(|source| DefaultDataError::Io {
        path: raw.clone(),
        source,
    })?;
    Ok(dataset)
}
