"""Parity fixtures for zm-model: fill the PyTorch peer (LeRobot 0.4.4) from the deterministic
formula of /work/notes/parity.md, run it, and write the tiny files the Rust tests need.

usage (peer venv, built by /work/shared/ref/setup.sh):
    /root/.cache/zm-ref-venv/bin/python model/tests/parity/make_fixtures.py act small
    /root/.cache/zm-ref-venv/bin/python model/tests/parity/make_fixtures.py act full
    /root/.cache/zm-ref-venv/bin/python model/tests/parity/make_fixtures.py diffusion small

writes model/tests/fixtures/<arch>_<size>/ (or --out DIR):
    config.json    LeRobot's own config of the peer policy
    keys.json      [{key, shape, dtype, filled, checksum?}] for every state-dict entry
    expected.json  {"outputs": {name: {shape, values}}, "scalars": {...}, "meta": {...}}
                   ACT outputs: action (eval, z = 0), train_action, mu, log_sigma_x2 (training
                   path), backbone_current_slice, encoder_out_slice (intermediates);
                   scalars: loss, l1_loss, kld_loss; meta.checksums: full intermediates.

The formula (bit-exact with zm_model::fill) for element i of the tensor named `key`:
    h = fnv1a64(key); x = splitmix64(h ^ i); u = (x >> 40) / 2^24 (f32); s = 2u - 1 (f32)
    running_var -> 0.5 + u; running_mean -> 0.1 s; 1-D "...weight" -> 1 + 0.1 s;
    other 1-D -> 0.1 s; >= 2-D -> s / sqrt(fan_in) with fan_in = N / shape[0]; 0-d, int: left alone.
Buffers the peer computes itself (ACT vae_encoder_pos_enc, DP pos_grid, ...) keep the peer's
values; keys.json carries a checksum of them so the Rust recomputation can be checked.

Inputs use pseudo-keys (B = --batch, default 2):
    input.observation.state            s   [B, 6]
    input.observation.images.current   u   [B, 3, H, W]  (already "normalized": fed as is)
    input.observation.images.goal      u   [B, 3, H, W]
ACT training path (dropout off, the CVAE's Gaussian noise injected):
    input.action                       s   [B, chunk, 6]
    action_is_pad                      the last 3 steps of the last batch element are padding
    input.latent_noise                 s * sqrt(3)   [B, latent]
DP (outputs: action = DDIM sample, global_cond, train_pred; scalars: train_loss):
    input.noise                        s * sqrt(3)   [B, horizon, 6]
    input.action                       s             [B, horizon, 6]  (training path)
    input.train_noise                  s * sqrt(3)   [B, horizon, 6]  timesteps (37 + 44 i) mod T
"""
import argparse
import json
import math
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch
from torch import nn

ROOT = Path(__file__).resolve().parents[3]  # the workspace root (model/tests/parity/..)
sys.path.insert(0, str(ROOT.parent / "shared" / "ref"))
import torch_ref  # noqa: E402  (build(), features(), H, W)

MASK64 = (1 << 64) - 1
SQRT3 = np.float32(1.7320508)
PAD_TAIL = 3  # padded steps at the end of the last batch element (ACT training path)


def fnv1a64(key: str) -> int:
    h = 0xCBF29CE484222325
    for b in key.encode("utf-8"):
        h = ((h ^ b) * 0x100000001B3) & MASK64
    return h


def unit(key: str, n: int) -> np.ndarray:
    """u in [0, 1) for elements 0..n of `key`, float32, exact."""
    with np.errstate(over="ignore"):
        z = np.uint64(fnv1a64(key)) ^ np.arange(n, dtype=np.uint64)
        z = z + np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(40)).astype(np.float32) / np.float32(16777216.0)


def signed(key: str, n: int) -> np.ndarray:
    return np.float32(2.0) * unit(key, n) - np.float32(1.0)


def param_values(key: str, shape) -> np.ndarray:
    n = int(np.prod(shape))
    if key.endswith("running_var"):
        v = np.float32(0.5) + unit(key, n)
    elif key.endswith("running_mean"):
        v = np.float32(0.1) * signed(key, n)
    elif len(shape) == 1 and key.endswith("weight"):
        v = np.float32(1.0) + np.float32(0.1) * signed(key, n)
    elif len(shape) == 1:
        v = np.float32(0.1) * signed(key, n)
    else:
        scale = np.float32(1.0) / np.sqrt(np.float32(n // shape[0]))
        v = signed(key, n) * scale
    assert v.dtype == np.float32
    return v.reshape(shape)


NORM_TYPES = (nn.modules.batchnorm._BatchNorm, nn.GroupNorm, nn.LayerNorm)


def is_filled(policy: nn.Module, key: str, tensor: torch.Tensor, params: set) -> bool:
    """Trainable parameters and norm statistics are filled; other buffers are the peer's own."""
    if tensor.dim() == 0 or not tensor.is_floating_point():
        return False
    if key in params:
        return True
    owner = policy.get_submodule(key.rsplit(".", 1)[0]) if "." in key else policy
    from torchvision.ops.misc import FrozenBatchNorm2d
    return isinstance(owner, NORM_TYPES + (FrozenBatchNorm2d,))


def checksum(t: torch.Tensor) -> dict:
    flat = t.detach().reshape(-1).to(torch.float32).numpy()
    return {
        "sum": float(flat.astype(np.float64).sum()),
        "abs_sum": float(np.abs(flat.astype(np.float64)).sum()),
        "head": [float(x) for x in flat[:64]],
    }


def fill(policy: nn.Module) -> list:
    params = {n for n, _ in policy.named_parameters()}
    entries = []
    with torch.no_grad():
        for key, t in policy.state_dict().items():
            filled = is_filled(policy, key, t, params)
            entry = {"key": key, "shape": list(t.shape),
                     "dtype": str(t.dtype).removeprefix("torch."), "filled": filled}
            if filled:
                t.copy_(torch.from_numpy(param_values(key, tuple(t.shape))))
            elif t.is_floating_point() and t.dim() > 0:
                entry["checksum"] = checksum(t)
            entries.append(entry)
    return entries


def tensor_json(t: torch.Tensor) -> dict:
    flat = t.detach().reshape(-1).to(torch.float32).numpy()
    return {"shape": list(t.shape), "values": [float(x) for x in flat]}


def obs_inputs(b: int, n_obs: tuple) -> dict:
    h, w = torch_ref.H, torch_ref.W
    t = lambda v, shape: torch.from_numpy(v.reshape(shape))  # noqa: E731
    return {
        "observation.state": t(signed("input.observation.state", b * 6), (b, *n_obs, 6)),
        "observation.images.current":
            t(unit("input.observation.images.current", b * 3 * h * w), (b, *n_obs, 3, h, w)),
        "observation.images.goal":
            t(unit("input.observation.images.goal", b * 3 * h * w), (b, *n_obs, 3, h, w)),
    }


def no_dropout(policy: nn.Module) -> None:
    for m in policy.modules():
        if isinstance(m, nn.Dropout):
            m.p = 0.0
        if isinstance(m, nn.MultiheadAttention):
            m.dropout = 0.0


def run_act(policy, b: int) -> tuple:
    cfg = policy.config
    d = obs_inputs(b, ())
    d["observation.images"] = [d["observation.images.current"], d["observation.images.goal"]]
    outputs, scalars = {}, {}
    policy.eval()
    captured = {}
    hook = policy.model.encoder.register_forward_hook(
        lambda _m, _i, out: captured.__setitem__("memory", out.transpose(0, 1)))
    with torch.no_grad():
        outputs["action"] = tensor_json(policy.model(d)[0])
        feats = policy.model.backbone(d["observation.images.current"])["feature_map"]
    hook.remove()
    # Intermediates, to tell a backbone bug from a transformer bug: a slice of the layer4 map of
    # the current image (all of it as a checksum), and the first encoder outputs.
    outputs["backbone_current_slice"] = tensor_json(feats[:, :4])
    outputs["encoder_out_slice"] = tensor_json(captured["memory"][:, :4, :64])
    checks = {"backbone_current": checksum(feats), "encoder_out": checksum(captured["memory"])}

    chunk, latent = cfg.chunk_size, cfg.latent_dim
    d["action"] = torch.from_numpy(signed("input.action", b * chunk * 6).reshape(b, chunk, 6))
    pad = torch.zeros(b, chunk, dtype=torch.bool)
    pad[b - 1, chunk - PAD_TAIL:] = True
    d["action_is_pad"] = pad
    eps = torch.from_numpy((signed("input.latent_noise", b * latent) * SQRT3).reshape(b, latent))
    policy.train()
    no_dropout(policy)
    real_randn_like = torch.randn_like
    torch.randn_like = lambda t, *a, **k: eps.clone()
    try:
        with torch.no_grad():
            actions_hat, (mu, log_sigma_x2) = policy.model(d)
            loss, parts = policy.forward(d)
    finally:
        torch.randn_like = real_randn_like
    outputs["train_action"] = tensor_json(actions_hat)
    outputs["mu"] = tensor_json(mu)
    outputs["log_sigma_x2"] = tensor_json(log_sigma_x2)
    scalars = {"loss": float(loss), "l1_loss": parts["l1_loss"], "kld_loss": parts["kld_loss"]}
    return outputs, scalars, checks


# ------------------------------------------------------------------ Diffusion Policy branch
DP_TRAIN_T0, DP_TRAIN_DT = 37, 44  # training-path timesteps: (37 + 44 i) mod T for batch item i


def run_diffusion(policy, b: int) -> tuple:
    """DP: LeRobot's DDIM `conditional_sample` on the formula inputs with the injected noise (as
    torch_ref.py's `infer`), the global conditioning it used, and the training objective through
    `noise_scheduler.add_noise` + the U-Net at fixed timesteps (compute_loss draws its own noise
    and timesteps, so its body is replayed here with injected ones; do_mask_loss_for_padding is
    off, LeRobot's default)."""
    policy.eval()
    d = obs_inputs(b, (1,))
    d["observation.images"] = torch.stack(
        [d["observation.images.current"], d["observation.images.goal"]], dim=-4)
    dm, cfg = policy.diffusion, policy.config
    horizon, adim = cfg.horizon, cfg.action_feature.shape[0]
    shape = (b, horizon, adim)
    n = b * horizon * adim
    noise = torch.from_numpy((signed("input.noise", n) * SQRT3).reshape(shape))
    action = torch.from_numpy(signed("input.action", n).reshape(shape))
    train_noise = torch.from_numpy((signed("input.train_noise", n) * SQRT3).reshape(shape))
    steps = dm.noise_scheduler.config.num_train_timesteps
    timesteps = [(DP_TRAIN_T0 + DP_TRAIN_DT * i) % steps for i in range(b)]
    t = torch.tensor(timesteps, dtype=torch.long)
    # Intermediates that isolate the image path: SpatialSoftmax keypoints of every image (before
    # the Linear + ReLU that can hide differences) and a checksum of the layer4 feature maps.
    encoders = list(dm.rgb_encoder) if isinstance(dm.rgb_encoder, nn.ModuleList) else [dm.rgb_encoder]
    captured = {"keypoints": [], "features": []}
    hooks = [h for e in encoders for h in (
        e.pool.register_forward_hook(lambda _m, _i, out: captured["keypoints"].append(out)),
        e.backbone.register_forward_hook(lambda _m, _i, out: captured["features"].append(out)))]
    with torch.no_grad():
        gc = dm._prepare_global_conditioning(d)
    for h in hooks:
        h.remove()
    with torch.no_grad():
        sampled = dm.conditional_sample(b, global_cond=gc, noise=noise)
        noisy = dm.noise_scheduler.add_noise(action, train_noise, t)
        pred = dm.unet(noisy, t, global_cond=gc)
        loss = nn.functional.mse_loss(pred, train_noise)
    outputs = {"action": tensor_json(sampled), "global_cond": tensor_json(gc),
               "train_pred": tensor_json(pred),
               # (encoder, image) order: one entry per encoder call, images (b s n) within it.
               "keypoints": tensor_json(torch.cat(captured["keypoints"]))}
    scalars = {"train_loss": float(loss)}
    checks = {"train_timesteps": timesteps, "noisy_action": checksum(noisy),
              "backbone_features": checksum(torch.cat(captured["features"]))}
    return outputs, scalars, checks


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("arch", choices=["act", "diffusion"])
    ap.add_argument("size", choices=["small", "full"])
    ap.add_argument("--batch", type=int, default=2)
    ap.add_argument("--out")
    a = ap.parse_args()
    torch.manual_seed(0)
    torch.set_num_threads(2)
    out = Path(a.out) if a.out else ROOT / "model" / "tests" / "fixtures" / f"{a.arch}_{a.size}"
    out.mkdir(parents=True, exist_ok=True)

    policy = torch_ref.build(a.arch, a.size == "small")
    entries = fill(policy)
    with tempfile.TemporaryDirectory() as tmp:
        policy.config._save_pretrained(Path(tmp))
        (out / "config.json").write_text((Path(tmp) / "config.json").read_text())
    outputs, scalars, checks = (run_act if a.arch == "act" else run_diffusion)(policy, a.batch)

    import lerobot
    meta = {"arch": a.arch, "size": a.size, "batch": a.batch, "torch": torch.__version__,
            "lerobot": getattr(lerobot, "__version__", "unknown"),
            "image_hw": [torch_ref.H, torch_ref.W], "pad_tail": PAD_TAIL,
            "params": sum(p.numel() for p in policy.parameters()), "checksums": checks}
    (out / "keys.json").write_text(json.dumps(entries, indent=0))
    (out / "expected.json").write_text(
        json.dumps({"outputs": outputs, "scalars": scalars, "meta": meta}, indent=0))
    for name, t in outputs.items():
        v = np.asarray(t["values"])
        print(f"{name}: shape {t['shape']}  mean|x| {np.abs(v).mean():.4g}  max|x| {np.abs(v).max():.4g}")
    print("scalars:", scalars)
    print("wrote", out)


if __name__ == "__main__":
    main()
