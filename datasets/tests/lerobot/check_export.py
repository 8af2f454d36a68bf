"""LeRobot's own check of a `zm-data export-lerobot` dataset, offline.

usage: python check_export.py DATASET_DIR EXPECTED_JSON

EXPECTED_JSON (written by the Rust test from the curated dataset) holds the frame and episode
counts, the chunk, the first sample's state, action and padding, the pixels of a few frames
with the tolerance they must meet, and the script:
  1. loads the dataset with `LeRobotDataset(repo_id, root=DIR)`;
  2. compares its length, episode count and first frame with EXPECTED_JSON;
  3. runs one LeRobot ACT training step (LeRobot's normalizer from the exported stats.json) on a
     batch of it.
It prints one JSON line with what it found and exits non-zero on any mismatch.
"""
import json
import os
import sys

os.environ["HF_HUB_OFFLINE"] = "1"
os.environ.setdefault("HF_DATASETS_CACHE", os.path.join(sys.argv[1], "..", ".hf-cache"))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from lerobot.configs.types import FeatureType, PolicyFeature  # noqa: E402
from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402
from lerobot.policies.act.configuration_act import ACTConfig  # noqa: E402
from lerobot.policies.act.modeling_act import ACTPolicy  # noqa: E402
from lerobot.policies.act.processor_act import make_act_pre_post_processors  # noqa: E402

root, expected_path = sys.argv[1], sys.argv[2]
expected = json.load(open(expected_path))
ds = LeRobotDataset("zeromimic/export", root=root)
item = ds[0]
chunk = expected["chunk"]

failures = []
if len(ds) != expected["frames"]:
    failures.append(f"length {len(ds)}, expected {expected['frames']}")
if ds.num_episodes != expected["episodes"]:
    failures.append(f"episodes {ds.num_episodes}, expected {expected['episodes']}")
state_err = float(np.abs(item["observation.state"].numpy() - np.array(expected["state"])).max())
action = item["action"].numpy()
if action.shape != (chunk, 6):
    failures.append(f"action shape {action.shape}, expected {(chunk, 6)}")
action_err = float(np.abs(action.reshape(-1) - np.array(expected["action"])).max())
pad = item["action_is_pad"].numpy().astype(bool).tolist()
if pad != expected["action_is_pad"]:
    failures.append(f"action_is_pad {pad}, expected {expected['action_is_pad']}")
# The Rust test states the tolerance: two JPEG decoders (PIL's and the image crate's) round a
# pixel differently, and a video adds its codec's loss and FFmpeg's chroma upsampling.
# Mean and 99th-percentile error bounds: a lossy codec may miss a lone pixel on a sharp edge by
# far more than it misses the frame.
mean_tol, p99_tol = expected["image_tolerance"]
image_mean_err, image_p99_err, image_max_err = 0.0, 0.0, 0.0
for check in expected["images"]:
    image = ds[check["index"]]["observation.images.current"].numpy()  # [3, H, W] in [0, 1]
    ours = np.array(check["pixels"], dtype=np.float64).reshape(image.shape[1], image.shape[2], 3)
    err = np.abs(image.transpose(1, 2, 0) - ours / 255.0)
    p99 = float(np.quantile(err, 0.99))
    if err.mean() > mean_tol or p99 > p99_tol:
        failures.append(f"frame {check['index']}: image error mean {err.mean():.4f} p99 {p99:.4f}")
    image_mean_err = max(image_mean_err, float(err.mean()))
    image_p99_err = max(image_p99_err, p99)
    image_max_err = max(image_max_err, float(err.max()))
if state_err > 0 or action_err > 0:
    failures.append(f"state error {state_err}, action error {action_err}: values must be bit-equal")
ts_err = max(abs(float(ds[i]["timestamp"]) - float(ds[i]["frame_index"]) / ds.fps) for i in range(min(len(ds), 50)))
if ts_err > 1e-4:
    failures.append(f"timestamp off frame_index / fps by {ts_err}")

# One ACT training step. The action feature is the chunk already ([chunk, 6]), so the policy's
# action is 6-D and no delta_timestamps are needed.
h, w = image.shape[1], image.shape[2]
config = ACTConfig(
    input_features={
        "observation.state": PolicyFeature(type=FeatureType.STATE, shape=(6,)),
        "observation.images.current": PolicyFeature(type=FeatureType.VISUAL, shape=(3, h, w)),
        "observation.images.goal": PolicyFeature(type=FeatureType.VISUAL, shape=(3, h, w)),
    },
    output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(6,))},
    chunk_size=chunk,
    n_action_steps=chunk,
    dim_model=64,
    n_heads=2,
    dim_feedforward=128,
    n_encoder_layers=1,
    latent_dim=8,
    pretrained_backbone_weights=None,
    device="cpu",
)
torch.manual_seed(0)
policy = ACTPolicy(config)
preprocess, _ = make_act_pre_post_processors(config, dataset_stats=ds.meta.stats)
loader = torch.utils.data.DataLoader(ds, batch_size=4, shuffle=False)
batch = preprocess(next(iter(loader)))
policy.train()
optimizer = torch.optim.AdamW(policy.parameters(), lr=1e-4)
loss, parts = policy.forward(batch)
loss.backward()
optimizer.step()
if not torch.isfinite(loss):
    failures.append(f"training loss {loss.item()}")

print(json.dumps({
    "length": len(ds),
    "episodes": ds.num_episodes,
    "fps": ds.fps,
    "keys": sorted(k for k in item.keys()),
    "state_max_abs_error": state_err,
    "action_max_abs_error": action_err,
    "images_checked": [c["index"] for c in expected["images"]],
    "image_mean_abs_error": image_mean_err,
    "image_p99_abs_error": image_p99_err,
    "image_max_abs_error": image_max_err,
    "video_keys": list(ds.meta.video_keys),
    "timestamp_max_error": ts_err,
    "act_train_step_loss": float(loss.item()),
    "act_loss_parts": {k: float(v) for k, v in parts.items()},
    "failures": failures,
}))
sys.exit(1 if failures else 0)
