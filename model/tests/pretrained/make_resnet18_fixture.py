#!/usr/bin/env python3
"""A randomly initialised torchvision ResNet-18, saved the two ways people download one, and
its layer4 output on a fixed image: the reference for the trunk-weights import test.

usage: make_resnet18_fixture.py OUT_DIR     (run with ../shared/ref's venv: torch, torchvision,
                                             safetensors)

Writes OUT_DIR/resnet18.pth (torch.save of the state_dict, as torchvision's
resnet18-f37072fd.pth), OUT_DIR/model.safetensors (the same tensors, as timm / Hugging Face
publish them) and OUT_DIR/expected.json (the image's shape, the trunk's layer4 output, and the
two files' SHA-256).

BatchNorm's affine and running statistics are drawn at random too: torchvision initialises
them to the identity, which would let an import that drops them pass.
"""

import hashlib
import json
import sys
from pathlib import Path

import torch
import torchvision
from safetensors.torch import save_file

IMAGE_SHAPE = (1, 3, 64, 96)


def fixed_image():
    """((31c + 17y + 7x) mod 23 − 11) / 8: exact in f32, so the Rust test rebuilds it bit for bit."""
    _, c, h, w = IMAGE_SHAPE
    cc = torch.arange(c).view(c, 1, 1)
    yy = torch.arange(h).view(1, h, 1)
    xx = torch.arange(w).view(1, 1, w)
    return (((31 * cc + 17 * yy + 7 * xx) % 23 - 11).float() / 8.0).unsqueeze(0)


def main():
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(0)
    model = torchvision.models.resnet18()
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.weight.uniform_(0.5, 1.5)
                m.bias.normal_(0.0, 0.1)
                m.running_mean.normal_(0.0, 0.1)
                m.running_var.uniform_(0.5, 2.0)
    model.eval()
    state = model.state_dict()
    torch.save(state, out / "resnet18.pth")
    save_file({k: v.contiguous() for k, v in state.items()}, str(out / "model.safetensors"))
    trunk = torch.nn.Sequential(*list(model.children())[:-2])
    with torch.no_grad():
        layer4 = trunk(fixed_image())
    sha = lambda name: hashlib.sha256((out / name).read_bytes()).hexdigest()
    expected = {
        "torch": torch.__version__,
        "torchvision": torchvision.__version__,
        "image_shape": list(IMAGE_SHAPE),
        "layer4_shape": list(layer4.shape),
        "layer4": layer4.flatten().tolist(),
        "sha256": {"resnet18.pth": sha("resnet18.pth"), "model.safetensors": sha("model.safetensors")},
    }
    (out / "expected.json").write_text(json.dumps(expected))


if __name__ == "__main__":
    main()
