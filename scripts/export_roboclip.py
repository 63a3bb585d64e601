#!/usr/bin/env python3
"""Writes a RoboCLIP model folder for erlvlm's method=roboclip (docs/SIMILARITY.md).

RoboCLIP scores an episode with S3D trained on HowTo100M (github.com/antoine77340/S3D_HowTo100M: s3dg.py,
s3d_howto100m.pth, s3d_dict.npy in one folder). The folder written: model.yaml (name, input_size, mean, std,
embed_dim, clip_frames, text), image_encoder.pt (TorchScript: float N x 3 x T x S x S -> N x 512) and
text_embedding.pt (S3D's embedding of the description). With --demo, also demo_video.pt, a demonstration's
frames for roboclip.demo_video= (RoboCLIP's video-conditioned variant).

  scripts/export_roboclip.py --s3d-dir S3D_HowTo100M --description "robot opening green drawer" \\
      --out models/roboclip-drawer-open
  build/apps/erlvlm train --config configs/roboclip/drawer-open.yaml --run-dir runs/roboclip-drawer-open
"""
import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from export_clip import check_out, write_folder  # noqa: E402  (no torch at import)


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--s3d-dir", required=True, help="folder with S3D_HowTo100M's s3dg.py, s3d_howto100m.pth, s3d_dict.npy")
    p.add_argument("--description", required=True, help="the task description to embed (the presets' task_description)")
    p.add_argument("--out", required=True, help="the folder to write (new or empty; --force replaces a model folder)")
    p.add_argument("--input-size", type=int, default=250,
                   help="frame size S the episode's frames are resized and cropped to (RoboCLIP crops 250 x 250)")
    p.add_argument("--clip-frames", type=int, default=32,
                   help="frames per episode clip (RoboCLIP: every 4th of a 128-step episode, 32)")
    p.add_argument("--pixel-scale", type=float, default=255.0,
                   help="the value of a white pixel S3D sees: 255 as RoboCLIP feeds it (its /255 is commented "
                        "out), 1 for values in [0, 1]")
    p.add_argument("--demo", help="a demonstration video (GIF, read with PIL) to write as demo_video.pt")
    p.add_argument("--force", action="store_true", help="replace a folder that holds a model.yaml")
    return p.parse_args(argv)


def demo_frames(torch, path):
    """A GIF's frames as a uint8 T x H x W x 3 tensor."""
    import numpy as np
    from PIL import Image, ImageSequence

    with Image.open(path) as gif:
        frames = [np.asarray(f.convert("RGB"), dtype=np.uint8) for f in ImageSequence.Iterator(gif)]
    return torch.from_numpy(np.stack(frames))


def main(argv=None):
    args = parse_args(argv)
    check_out(args.out, args.force)
    import torch  # only here: --help works without PyTorch

    sys.path.insert(0, args.s3d_dir)
    from s3dg import S3D

    net = S3D(os.path.join(args.s3d_dir, "s3d_dict.npy"), 512)
    net.load_state_dict(torch.load(os.path.join(args.s3d_dir, "s3d_howto100m.pth"), map_location="cpu"))
    net = net.eval()
    with torch.no_grad():
        text = net.text_module([args.description])["text_embedding"][0]

    class VideoEncoder(torch.nn.Module):
        def __init__(self, m):
            super().__init__()
            self.m = m

        def forward(self, x):
            return self.m(x)["video_embedding"]

    S, T = args.input_size, args.clip_frames
    info = {"name": "s3d-howto100m", "input_size": S, "mean": [0.0, 0.0, 0.0], "std": [1.0 / args.pixel_scale] * 3,
            "clip_frames": T, "text": args.description, "exporter": "scripts/export_roboclip.py"}
    write_folder(torch, args.out, args.force, VideoEncoder(net), torch.zeros(1, 3, T, S, S), text, info)
    if args.demo:
        torch.save(demo_frames(torch, args.demo), os.path.join(args.out, "demo_video.pt"))
        print("wrote %s" % os.path.join(args.out, "demo_video.pt"))


if __name__ == "__main__":
    main()
