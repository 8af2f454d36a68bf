//! Checkpoint directories on disk: saved atomically, loaded all or nothing.

use std::path::Path;

use burn::module::Module;
use burn::store::ModuleRecord;
use burn::tensor::Device;
use zm_core::action::ActionRepr;
use zm_core::atomic;

use super::{
    CONFIG_FILE, Checkpoint, CheckpointError, CheckpointMeta, Network, NetworkConfig, WEIGHTS_FILE,
    parse_meta,
};
use crate::act::Act;
use crate::diffusion::DiffusionPolicy;

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Save `policy` with `meta` into `dir`, replacing an existing checkpoint there. The statistics
/// are validated and the arch must agree; [`save_act`] / [`save_diffusion`] also check that
/// `meta.network` is the network's own config.
pub fn save(dir: &Path, meta: &CheckpointMeta, policy: &Network) -> Result<(), CheckpointError> {
    meta.validate()?;
    let found = match policy {
        Network::Act(_) => "act",
        Network::Diffusion(_) => "diffusion",
    };
    if found != meta.network.arch() {
        return Err(CheckpointError::WrongArch {
            expected: meta.network.arch(),
            found,
        });
    }
    let tmp = atomic::sibling(dir, "tmp");
    std::fs::create_dir_all(&tmp).map_err(io_err(&tmp))?;
    // Flushed before the rename: a checkpoint that is published is on disk, not only named.
    let written = write_files(&tmp, meta, policy)
        .and_then(|()| atomic::sync_tree(&tmp).map_err(io_err(&tmp)))
        .and_then(|()| atomic::replace_dir(&tmp, dir).map_err(io_err(dir)));
    if written.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    written
}

/// Save an ACT network (see [`save`]).
pub fn save_act(dir: &Path, meta: &CheckpointMeta, model: &Act) -> Result<(), CheckpointError> {
    if meta.network != NetworkConfig::Act(model.config().clone()) {
        return Err(CheckpointError::Model(
            "meta.network is not this ACT network's config".into(),
        ));
    }
    save(dir, meta, &Network::Act(Box::new(model.clone())))
}

/// Save a Diffusion Policy network (see [`save`]).
pub fn save_diffusion(
    dir: &Path,
    meta: &CheckpointMeta,
    model: &DiffusionPolicy,
) -> Result<(), CheckpointError> {
    if meta.network != NetworkConfig::Diffusion(model.config().clone()) {
        return Err(CheckpointError::Model(
            "meta.network is not this Diffusion Policy network's config".into(),
        ));
    }
    save(dir, meta, &Network::Diffusion(Box::new(model.clone())))
}

fn write_files(tmp: &Path, meta: &CheckpointMeta, policy: &Network) -> Result<(), CheckpointError> {
    let config_path = tmp.join(CONFIG_FILE);
    let json = serde_json::to_string_pretty(meta).map_err(|source| CheckpointError::Json {
        path: config_path.display().to_string(),
        source,
    })?;
    std::fs::write(&config_path, json).map_err(io_err(&config_path))?;
    let weights = tmp.join(WEIGHTS_FILE);
    let record = match policy {
        Network::Act(m) => m.clone().into_record(),
        Network::Diffusion(m) => m.clone().into_record(),
    };
    record.save(&weights).map_err(|e| CheckpointError::Weights {
        path: weights.display().to_string(),
        message: e.to_string(),
    })
}

/// Read and check `<dir>/config.json` only.
pub fn read_meta(dir: &Path) -> Result<CheckpointMeta, CheckpointError> {
    let path = dir.join(CONFIG_FILE);
    let text = std::fs::read_to_string(&path).map_err(io_err(&path))?;
    parse_meta(&text, &path.display().to_string())
}

/// Load a checkpoint onto `device`.
pub fn load(dir: &Path, device: &Device) -> Result<Checkpoint, CheckpointError> {
    let meta = read_meta(dir)?;
    let weights = dir.join(WEIGHTS_FILE);
    let weights_err = |e: burn::store::RecordError| CheckpointError::Weights {
        path: weights.display().to_string(),
        message: e.to_string(),
    };
    let record = ModuleRecord::load(&weights).map_err(weights_err)?;
    let config_file = dir.join(CONFIG_FILE).display().to_string();
    let model_err =
        |e: &dyn std::fmt::Display| CheckpointError::Model(e.to_string()).in_file(&config_file);
    let network = match &meta.network {
        NetworkConfig::Act(config) => {
            let model = Act::new(config, device).map_err(|e| model_err(&e))?;
            let model = model.try_load_record(record).map_err(weights_err)?;
            all_finite(&model, &weights)?;
            Network::Act(Box::new(model))
        }
        NetworkConfig::Diffusion(config) => {
            let model = DiffusionPolicy::new(config.clone(), device).map_err(|e| model_err(&e))?;
            let model = model.try_load_record(record).map_err(weights_err)?;
            all_finite(&model, &weights)?;
            Network::Diffusion(Box::new(model))
        }
    };
    Ok(Checkpoint { meta, network })
}

/// Refuse weights holding NaN or an infinity: such a network loads, then predicts NaN
/// actions, which a robot must never be handed. One tensor is read at a time.
fn all_finite<M: burn_store::ModuleSnapshot>(
    model: &M,
    weights: &Path,
) -> Result<(), CheckpointError> {
    let bad: Vec<String> = model
        .collect(None, None, true)
        .into_iter()
        .filter(|t| {
            burn_store::bridge::to_data(t)
                .ok()
                .and_then(|d| d.try_to_vec::<f32>().ok())
                .is_some_and(|v| v.iter().any(|x| !x.is_finite()))
        })
        .map(|t| t.name.clone())
        .collect();
    if bad.is_empty() {
        return Ok(());
    }
    Err(CheckpointError::Weights {
        path: weights.display().to_string(),
        message: format!(
            "{} tensors hold NaN or infinite values: {}",
            bad.len(),
            bad.join(", ")
        ),
    })
}

/// Load an ACT checkpoint, refusing another arch or (when given) another representation.
pub fn load_act(
    dir: &Path,
    device: &Device,
    representation: Option<ActionRepr>,
) -> Result<(Act, CheckpointMeta), CheckpointError> {
    let meta = read_meta(dir)?;
    if let NetworkConfig::Diffusion(_) = meta.network {
        return Err(CheckpointError::WrongArch {
            expected: "act",
            found: "diffusion",
        });
    }
    if let Some(expected) = representation.filter(|r| *r != meta.action_representation) {
        return Err(CheckpointError::WrongRepresentation {
            expected,
            found: meta.action_representation,
        });
    }
    load(dir, device)?.into_act()
}
