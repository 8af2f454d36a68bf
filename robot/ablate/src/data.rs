//! The training data of the table: one synthetic video set per skill (seeded), curated once per
//! [`DataVariant`]. Every dataset is cached in the run folder and reused on a rerun.

use std::path::{Path, PathBuf};

use indicatif::ProgressBar;
use zm_datasets::curate::{CurateOptions, curate};
use zm_datasets::format::DatasetReader;
use zm_datasets::synth::{SynthConfig, generate};
use zm_datasets::taxonomy::{Skill, Taxonomy};
use zm_world::skill::SynthSkill;

use super::AblateError;
use super::cells::DataVariant;

/// How the synthetic video of a skill is made.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoSpec {
    pub skill: SynthSkill,
    pub clips: usize,
    pub seed: u64,
    /// `(width, height)` of the rendered and stored frames.
    pub image_size: (u32, u32),
}

impl VideoSpec {
    fn dir(&self, root: &Path) -> PathBuf {
        root.join("data").join(self.skill.name())
    }

    /// The raw EPIC-layout video.
    pub fn raw_dir(&self, root: &Path) -> PathBuf {
        self.dir(root).join("raw")
    }

    /// The curated dataset of `variant`.
    pub fn dataset_dir(&self, root: &Path, variant: &DataVariant) -> PathBuf {
        self.dir(root).join(variant.name)
    }

    /// The `zm-data` commands that make the dataset of `variant` by hand.
    pub fn commands(&self, root: &Path, variant: &DataVariant) -> Vec<String> {
        let (w, h) = self.image_size;
        let mut curate = format!(
            "zm-data curate --epic-root {} --out {} --skill {} --action {} --size {w}x{h}",
            self.raw_dir(root).display(),
            self.dataset_dir(root, variant).display(),
            self.skill.name(),
            variant.repr.name(),
        );
        if !variant.sfm {
            curate.push_str(" --no-sfm");
        }
        vec![
            format!(
                "zm-data synth --out {} --skill {} --clips {} --seed {} --size {w}x{h}",
                self.raw_dir(root).display(),
                self.skill.name(),
                self.clips,
                self.seed
            ),
            curate,
        ]
    }
}

/// Makes (or finds) the dataset of every variant of `spec`'s skill; returns them in order.
pub fn ensure_datasets(
    root: &Path,
    spec: &VideoSpec,
    variants: &[DataVariant],
    progress: &ProgressBar,
) -> Result<Vec<PathBuf>, AblateError> {
    let done = |v: &DataVariant| DatasetReader::open(&spec.dataset_dir(root, v)).is_ok();
    if variants.iter().all(done) {
        return Ok(variants.iter().map(|v| spec.dataset_dir(root, v)).collect());
    }
    let raw = spec.raw_dir(root);
    let (w, h) = spec.image_size;
    let synth = SynthConfig {
        skills: vec![spec.skill],
        clips: spec.clips,
        seed: spec.seed,
        image_size: [w, h],
        overwrite: true,
        ..SynthConfig::default()
    };
    if !raw.join("synth_truth.json").is_file() {
        progress.set_message(format!("{}: synthesizing {} clips", spec.skill, spec.clips));
        generate(&raw, &synth, &|_| {}).map_err(|e| AblateError::Data(e.to_string()))?;
    }
    let skill: Skill = spec
        .skill
        .name()
        .parse()
        .map_err(|_| AblateError::Data(format!("no taxonomy skill {}", spec.skill)))?;
    let mut dirs = Vec::with_capacity(variants.len());
    for variant in variants {
        let dir = spec.dataset_dir(root, variant);
        if !done(variant) {
            progress.set_message(format!("{}: curating {}", spec.skill, variant.name));
            let options = CurateOptions {
                action_repr: variant.repr,
                sfm: variant.sfm,
                image_size: spec.image_size,
                overwrite: true,
                ..CurateOptions::default()
            };
            curate(
                &raw,
                &dir,
                Some(skill),
                &Taxonomy::default_mapping(),
                &options,
                &ProgressBar::hidden(),
            )
            .map_err(|e| AblateError::Data(format!("{} {}: {e}", spec.skill, variant.name)))?;
        }
        dirs.push(dir);
    }
    // The raw video is an intermediate; every curation of it now exists.
    std::fs::remove_dir_all(&raw).map_err(|e| AblateError::Io {
        path: raw.clone(),
        source: e,
    })?;
    Ok(dirs)
}
