#!/usr/bin/env python3
"""Export the two branches of a trained WAG-style siamese model to the ONNX contract that
`loci wag embed` (satellite branch) and `loci wag embed-panoramas` / `--wag-panorama-model`
(panorama branch) read: one ONNX file per branch plus its sidecar `<model>.onnx.json`.

The contract (docs/image-expert.md):
- input: float32 [N, 3, H, W], RGB, values (v/255 - mean[c]) / std[c];
- output: [N, D] (token_pooling "none") or [N, T, D] ("cls" / "mean"); LOCI L2-normalises it;
- the sidecar names the input and output tensors, H, W, mean, std and token_pooling.

Usage, with your own model (replace `build_model` by your code that loads the checkpoint):

    python3 export_wag.py --checkpoint wag.pt --out-dir models/my-wag
    loci wag embed --imagery city/ --map city.lmap --model models/my-wag/satellite.onnx -o city.wag
    loci wag embed-panoramas --panoramas panos/ --model models/my-wag/panorama.onnx -o panos.npy

Without --checkpoint it exports a small randomly initialised network of the same shape, which
is how this script is tested (the numbers it gives mean nothing).
"""
import argparse
import json
import os

import torch
from torch import nn


class Branch(nn.Module):
    """Stand-in for one WAG branch: a small CNN, global average pooling, a projection."""

    def __init__(self, dim: int = 128):
        super().__init__()
        self.features = nn.Sequential(
            nn.Conv2d(3, 16, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(16, 32, 3, stride=2, padding=1), nn.ReLU(),
            nn.AdaptiveAvgPool2d(1), nn.Flatten(),
        )
        self.project = nn.Linear(32, dim)

    def forward(self, x):
        return self.project(self.features(x))


def build_model(checkpoint):
    """Returns (satellite_branch, panorama_branch) in eval mode. Replace with your loading code,
    e.g. `m = MyWag(); m.load_state_dict(torch.load(checkpoint)); return m.sat, m.pano`."""
    sat, pano = Branch(), Branch()
    if checkpoint:
        state = torch.load(checkpoint, map_location="cpu")
        sat.load_state_dict(state["satellite"])
        pano.load_state_dict(state["panorama"])
    return sat.eval(), pano.eval()


def export(branch, path, height, width, mean, std):
    dummy = torch.zeros(1, 3, height, width)
    torch.onnx.export(
        branch, dummy, path,
        input_names=["image"], output_names=["embedding"],
        dynamic_axes={"image": {0: "batch"}, "embedding": {0: "batch"}},
        opset_version=17,
        dynamo=False,
    )
    sidecar = {
        "input_name": "image", "output_name": "embedding",
        "height_px": height, "width_px": width,
        "mean": list(mean), "std": list(std),
        "token_pooling": "none",
    }
    with open(path + ".json", "w") as f:
        json.dump(sidecar, f, indent=2)
        f.write("\n")
    print("wrote", path, "and", path + ".json")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", help="your trained model (see build_model)")
    ap.add_argument("--out-dir", required=True)
    # The paper's WAG input sizes (§Baselines): satellite 320×320, panorama 640×320.
    ap.add_argument("--satellite-px", type=int, default=320)
    ap.add_argument("--panorama-px", type=int, nargs=2, default=[640, 320], metavar=("W", "H"))
    args = ap.parse_args()
    os.makedirs(args.out_dir, exist_ok=True)
    sat, pano = build_model(args.checkpoint)
    imagenet = ((0.485, 0.456, 0.406), (0.229, 0.224, 0.225))
    with torch.no_grad():
        export(sat, os.path.join(args.out_dir, "satellite.onnx"), args.satellite_px, args.satellite_px, *imagenet)
        w, h = args.panorama_px
        export(pano, os.path.join(args.out_dir, "panorama.onnx"), h, w, *imagenet)


if __name__ == "__main__":
    main()
