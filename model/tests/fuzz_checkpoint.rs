//! `fuzz_checkpoint`, `fuzz_checkpoint_weights`, `fuzz_lerobot_checkpoint`: damaged copies of the
//! files a policy is loaded from, fed to the real readers. A project checkpoint's `config.json`
//! goes through [`checkpoint::read_meta`] (cheap: no network is built), its `model.bpk` through
//! [`checkpoint::load`] for a fiftieth of the cases (each builds the ResNet-18 backbone), and a
//! LeRobot ACT or Diffusion Policy `config.json` through its parser. Each reader must refuse with
//! an error that names the file (or, for a check past parsing, the field), or return a config
//! that passes the same validation as a clean one — above all, a declared size too large to
//! allocate (`dim_model` = 2³², a chunk of 10¹², a 10⁹-pixel image) is refused before any
//! network is built. The seeds are files the project's own writers produced
//! ([`checkpoint::save_act`], the meta serializer) and the LeRobot parity fixtures. This binary
//! installs no counting allocator, so memory reads as not measured.

use std::cell::Cell;
use std::path::Path;

use burn::tensor::Device;
use zm_core::action::ActionRepr;
use zm_model::act::{Act, ActConfig};
use zm_model::checkpoint::{
    self, CONFIG_FILE, CheckpointMeta, FeatureStats, ImageSize, NetworkConfig, Normalization,
    WEIGHTS_FILE,
};
use zm_model::diffusion::DiffusionConfig;
use zm_model::lerobot::act::parse_act_config;
use zm_model::lerobot::diffusion::parse_diffusion_config;
use zm_test_support::fuzz::{self, Verdict, verdict};

/// The largest size a fuzzed config may come back with: far above the seeds, far below what
/// would not allocate.
const SANE: usize = 1 << 16;

/// A tiny ACT: small transformer dims, one camera (the ResNet-18 backbone is fixed).
fn tiny_act() -> ActConfig {
    ActConfig {
        dim_model: 16,
        n_heads: 2,
        dim_feedforward: 32,
        n_encoder_layers: 1,
        n_decoder_layers: 1,
        n_vae_encoder_layers: 1,
        latent_dim: 4,
        chunk_size: 4,
        state_dim: 3,
        action_dim: 3,
        n_cameras: 1,
        ..ActConfig::default()
    }
}

fn meta(
    network: NetworkConfig,
    state: Option<FeatureStats>,
    action: FeatureStats,
) -> CheckpointMeta {
    CheckpointMeta {
        format_version: checkpoint::FORMAT_VERSION,
        network,
        action_representation: ActionRepr::RelTRelO,
        normalization: Normalization {
            state,
            action: Some(action),
        },
        image_size: ImageSize {
            height: 96,
            width: 128,
        },
        metadata: [("skill".to_owned(), serde_json::json!("hinge_opening"))].into(),
    }
}

fn act_meta(c: &ActConfig) -> CheckpointMeta {
    let n = c.chunk_size * c.action_dim;
    meta(
        NetworkConfig::Act(c.clone()),
        Some(FeatureStats::MeanStd {
            shape: vec![c.state_dim],
            mean: vec![0.1; c.state_dim],
            std: vec![2.0; c.state_dim],
        }),
        FeatureStats::MeanStd {
            shape: vec![c.chunk_size, c.action_dim],
            mean: vec![0.0; n],
            std: vec![0.5; n],
        },
    )
}

fn diffusion_meta() -> CheckpointMeta {
    let c = DiffusionConfig::small();
    meta(
        NetworkConfig::Diffusion(c.clone()),
        None,
        FeatureStats::MinMax {
            shape: vec![c.action_dim],
            min: vec![-1.5; c.action_dim],
            max: vec![2.5; c.action_dim],
        },
    )
}

/// The sizes a config came back with must be ones a network can be built from.
fn sane_network(network: &NetworkConfig) -> Result<(), String> {
    let sizes: Vec<(&str, usize)> = match network {
        NetworkConfig::Act(c) => vec![
            ("dim_model", c.dim_model),
            ("dim_feedforward", c.dim_feedforward),
            ("chunk_size", c.chunk_size),
            ("state_dim", c.state_dim),
            ("action_dim", c.action_dim),
            ("latent_dim", c.latent_dim),
            ("n_encoder_layers", c.n_encoder_layers),
            ("n_decoder_layers", c.n_decoder_layers),
            ("n_cameras", c.n_cameras),
        ],
        NetworkConfig::Diffusion(c) => {
            let mut v = vec![
                ("state_dim", c.state_dim),
                ("action_dim", c.action_dim),
                ("horizon", c.horizon),
                ("image_shape", c.image_shape.into_iter().max().unwrap_or(0)),
                ("num_train_timesteps", c.num_train_timesteps),
                ("down_dims.len", c.down_dims.len()),
            ];
            v.extend(c.down_dims.iter().map(|&d| ("down_dims", d)));
            v
        }
    };
    if let Some((field, v)) = sizes.iter().find(|(_, v)| *v > SANE) {
        return Err(format!("accepted {field} = {v}"));
    }
    let valid = match network {
        NetworkConfig::Act(c) => c.validate().map_err(|e| e.to_string()),
        NetworkConfig::Diffusion(c) => c.validate().map_err(|e| e.to_string()),
    };
    valid.map_err(|e| format!("accepted a config its network refuses: {e}"))
}

/// What a clean `config.json` passes: the meta's own checks, sane sizes, finite statistics,
/// and a round trip through the writer's format.
fn valid_meta(m: &CheckpointMeta) -> Result<(), String> {
    m.validate().map_err(|e| format!("validate: {e}"))?;
    sane_network(&m.network)?;
    let ImageSize { height, width } = m.image_size;
    if height > SANE || width > SANE {
        return Err(format!("image size {height}×{width}"));
    }
    let text = serde_json::to_string_pretty(m).map_err(|e| e.to_string())?;
    // Accepted again, though not always bit-equal: a number spelled with more digits than an f64
    // holds may parse one ulp apart.
    checkpoint::parse_meta(&text, "rewritten")
        .map(|_| ())
        .map_err(|e| format!("rewritten, it is refused: {e}"))
}

/// An edit of a seed's JSON.
type Edit = fn(&mut serde_json::Value);

fn edited(seed: &[u8], edit: Edit) -> String {
    let mut json: serde_json::Value = serde_json::from_slice(seed).unwrap();
    edit(&mut json);
    serde_json::to_string(&json).unwrap()
}

#[test]
fn fuzz_checkpoint() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("ckpt");
    let device = Device::flex();
    let config = tiny_act();
    let model = Act::new(&config, &device).unwrap();
    checkpoint::save_act(&dir, &act_meta(&config), &model).unwrap();
    let written = std::fs::read(dir.join(CONFIG_FILE)).unwrap();
    let no_state = {
        let mut m = act_meta(&config);
        m.normalization.state = None;
        m.normalization.action = Some(FeatureStats::MinMax {
            shape: vec![config.action_dim],
            min: vec![-1.0; config.action_dim],
            max: vec![1.0; config.action_dim],
        });
        serde_json::to_string_pretty(&m).unwrap().into_bytes()
    };
    let diffusion = serde_json::to_string_pretty(&diffusion_meta())
        .unwrap()
        .into_bytes();
    let seeds = [written, no_state, diffusion];
    let case_dir = root.path().join("case");
    std::fs::create_dir_all(&case_dir).unwrap();
    let case = case_dir.join(CONFIG_FILE);
    let read = |bytes: &[u8]| {
        if let Err(e) = std::fs::write(&case, bytes) {
            return Verdict::Breach(format!("cannot write the case: {e}"));
        }
        // Every refusal names the file it read.
        verdict(checkpoint::read_meta(&case_dir), &[CONFIG_FILE], valid_meta)
    };
    for (i, seed) in seeds.iter().enumerate() {
        assert_eq!(read(seed), Verdict::Accepted, "seed {i}");
    }
    // Sizes no network can be allocated with are refused by validation, before any is built.
    let huge: [(&str, Edit); 4] = [
        ("dim_model", |j| {
            j["model"]["dim_model"] = 4_294_967_296u64.into()
        }),
        ("chunk_size", |j| {
            j["model"]["chunk_size"] = 1_000_000_000_000u64.into()
        }),
        ("image_size", |j| {
            j["image_size"]["height"] = 1_000_000_000u64.into()
        }),
        ("dim_feedforward", |j| {
            j["model"]["dim_feedforward"] = u64::MAX.into()
        }),
    ];
    for (what, edit) in huge {
        std::fs::write(&case, edited(&seeds[0], edit)).unwrap();
        let err = checkpoint::read_meta(&case_dir).expect_err(what);
        assert!(err.to_string().contains(what), "{what}: {err}");
    }
    fuzz::run("fuzz_checkpoint", &seeds, read);
}

#[test]
fn fuzz_checkpoint_weights() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("ckpt");
    let device = Device::flex();
    let config = tiny_act();
    let model = Act::new(&config, &device).unwrap();
    let clean = act_meta(&config);
    checkpoint::save_act(&dir, &clean, &model).unwrap();
    let seeds = [std::fs::read(dir.join(WEIGHTS_FILE)).unwrap()];
    let weights = dir.join(WEIGHTS_FILE);
    let accepted_meta = Cell::new(0usize);
    // Each case builds the network (the ResNet-18 backbone): a fiftieth of the cases.
    let count = (fuzz::cases() / 50).max(5);
    let report = fuzz::run_cases("fuzz_checkpoint_weights", &seeds, count, |bytes| {
        if let Err(e) = std::fs::write(&weights, bytes) {
            return Verdict::Breach(format!("cannot write the case: {e}"));
        }
        verdict(checkpoint::load(&dir, &device), &[WEIGHTS_FILE], |c| {
            accepted_meta.set(accepted_meta.get() + 1);
            if c.meta == clean {
                Ok(())
            } else {
                Err("the clean config read differently".into())
            }
        })
    });
    println!("{}", report.line());
    assert!(
        !report.failed(),
        "{}\nfirst failures:\n  {}",
        report.line(),
        report.examples.join("\n  ")
    );
}

fn fixture(name: &str) -> Option<Vec<u8>> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
        .join("config.json");
    std::fs::read(path).ok()
}

#[test]
fn fuzz_lerobot_checkpoint() {
    let names = ["act_small", "act_full", "diffusion_small", "diffusion_full"];
    let found: Vec<(&str, Vec<u8>)> = names
        .iter()
        .filter_map(|n| fixture(n).map(|s| (*n, s)))
        .collect();
    if found.is_empty() {
        zm_test_support::skip("fuzz_lerobot_checkpoint", "no LeRobot fixture config.json");
        return;
    }
    let seeds: Vec<Vec<u8>> = found.iter().map(|(_, s)| s.clone()).collect();
    let root = tempfile::tempdir().unwrap();
    let case = root.path().join(CONFIG_FILE);
    let file = case.display().to_string();
    // The case's config is read from its file, as the importers read it, then parsed both ways:
    // the ACT parser refuses a DP config (and the other way round) with a typed error, which
    // names the file.
    let read = |bytes: &[u8]| {
        if let Err(e) = std::fs::write(&case, bytes) {
            return Verdict::Breach(format!("cannot write the case: {e}"));
        }
        let text = match std::fs::read(&case) {
            Ok(b) => String::from_utf8_lossy(&b).into_owned(),
            Err(e) => return Verdict::Breach(format!("cannot read the case: {e}")),
        };
        let act = verdict(parse_act_config(&text, &case), &[&file], |p| {
            sane_network(&NetworkConfig::Act(p.config.clone()))?;
            match p.image_shape[..] {
                [3, h, w] if (1..=SANE).contains(&h) && (1..=SANE).contains(&w) => Ok(()),
                _ => Err(format!("image shape {:?}", p.image_shape)),
            }
        });
        let dp = verdict(parse_diffusion_config(&text, &case), &[&file], |p| {
            sane_network(&NetworkConfig::Diffusion(p.config.clone()))
        });
        match (act, dp) {
            (b @ Verdict::Breach(_), _) | (_, b @ Verdict::Breach(_)) => b,
            (Verdict::Refused, Verdict::Refused) => Verdict::Refused,
            _ => Verdict::Accepted,
        }
    };
    for ((name, _), seed) in found.iter().zip(&seeds) {
        assert_eq!(read(seed), Verdict::Accepted, "fixture {name}");
    }
    fuzz::run("fuzz_lerobot_checkpoint", &seeds, read);
}
