#!/usr/bin/python3
"""Writes tiny similarity-model folders (scripts/export_clip.py's layout) for test_similarity, with the
scores CLIP's own preprocessing (PIL, numpy) and torch give, for the C++ test to compare with.

Usage: write_models.py DIR   (writes DIR/image, DIR/video, DIR/bad_<case> and DIR/expected.json)

Frames follow a formula the C++ test recomputes: frame(i, h, w)[c, y, x] = pixel(i, c, y, x).
Exit status 3: python3-torch (or PIL) is missing.
"""
import json
import os
import sys

try:
    import numpy as np
    import torch
    from PIL import Image
except ImportError as e:
    sys.stderr.write("write_models.py: %s (install Debian's python3-torch and python3-pil)\n" % e)
    sys.exit(3)

IMAGE_S, IMAGE_D = 16, 8
VIDEO_S, VIDEO_T, VIDEO_D = 8, 4, 6
MEAN = [0.48145466, 0.4578275, 0.40821073]  # CLIP's
STD = [0.26862954, 0.26130258, 0.27577711]


def pixel(i, c, y, x):
    return (37 * i + 11 * c + 7 * y + 3 * x + (x * y) % 13) % 256


def frames(n, h, w, first=0):
    i, c, y, x = np.meshgrid(np.arange(first, first + n), np.arange(3), np.arange(h), np.arange(w), indexing="ij")
    return pixel(i, c, y, x).astype(np.uint8)  # n x 3 x h x w


def clip_transform(frame_chw, size, mean, std):
    """CLIP's _transform on a PIL image: Resize(size, BICUBIC), CenterCrop(size), ToTensor, Normalize."""
    img = Image.fromarray(np.ascontiguousarray(frame_chw.transpose(1, 2, 0)), "RGB")
    w, h = img.size
    if w <= h:
        ow, oh = size, int(size * h / w)
    else:
        oh, ow = size, int(size * w / h)
    if (ow, oh) != (w, h):
        img = img.resize((ow, oh), Image.BICUBIC)
    top, left = int(round((oh - size) / 2.0)), int(round((ow - size) / 2.0))
    img = img.crop((left, top, left + size, top + size))
    t = torch.from_numpy(np.asarray(img, dtype=np.uint8).transpose(2, 0, 1).copy()).float().div(255)
    return (t - torch.tensor(mean).view(3, 1, 1)) / torch.tensor(std).view(3, 1, 1)


class ImageEncoder(torch.nn.Module):
    """A two-layer net: N x 3 x S x S -> N x D."""

    def __init__(self, s, d):
        super().__init__()
        self.fc1 = torch.nn.Linear(3 * s * s, 32)
        self.fc2 = torch.nn.Linear(32, d)

    def forward(self, x):
        return self.fc2(torch.relu(self.fc1(x.flatten(1))))


class VideoEncoder(torch.nn.Module):
    """N x 3 x T x S x S -> N x D (order-dependent over time, as a video model is)."""

    def __init__(self, t, s, d):
        super().__init__()
        self.fc1 = torch.nn.Linear(3 * t * s * s, 16)
        self.fc2 = torch.nn.Linear(16, d)

    def forward(self, x):
        return self.fc2(torch.tanh(self.fc1(x.flatten(1) / 255.0)))  # fed 0-255 values, as RoboCLIP's S3D


def write_yaml(folder, entries):
    os.makedirs(folder, exist_ok=True)
    with open(os.path.join(folder, "model.yaml"), "w") as f:
        for k, v in entries.items():
            f.write("%s: %s\n" % (k, json.dumps(v)))


def write_folder(folder, encoder, text, yaml):
    write_yaml(folder, yaml)
    torch.jit.script(encoder).save(os.path.join(folder, "image_encoder.pt"))
    torch.save(text, os.path.join(folder, "text_embedding.pt"))


def main():
    out = sys.argv[1]
    torch.manual_seed(0)
    image = ImageEncoder(IMAGE_S, IMAGE_D).eval()
    text = torch.randn(IMAGE_D)
    image_yaml = {"name": "tiny-clip", "input_size": IMAGE_S, "mean": MEAN, "std": STD, "embed_dim": IMAGE_D,
                  "text": "The green cube is in the hole."}
    write_folder(os.path.join(out, "image"), image, text, image_yaml)

    video = VideoEncoder(VIDEO_T, VIDEO_S, VIDEO_D).eval()
    video_text = torch.randn(1, VIDEO_D)  # S3D's text_module gives 1 x D
    video_yaml = {"name": "tiny-s3d", "input_size": VIDEO_S, "mean": [0, 0, 0], "std": [1 / 255.0] * 3,
                  "embed_dim": VIDEO_D, "clip_frames": VIDEO_T}
    write_folder(os.path.join(out, "video"), video, video_text, video_yaml)
    demo = frames(7, 10, 10, first=50)  # 7 x 3 x 10 x 10
    torch.save(torch.from_numpy(demo.transpose(0, 2, 3, 1).copy()), os.path.join(out, "video", "demo_video.pt"))

    # Bad folders, each with one thing wrong.
    bad = lambda name: os.path.join(out, "bad_" + name)
    write_folder(bad("input_size"), image, text, dict(image_yaml, input_size=12))
    write_folder(bad("embed_dim"), image, torch.randn(IMAGE_D - 1), dict(image_yaml))
    write_folder(bad("encoder_output"), ImageEncoder(IMAGE_S, IMAGE_D - 2), text, dict(image_yaml))
    write_folder(bad("no_mean"), image, text, {k: v for k, v in image_yaml.items() if k != "mean"})
    write_folder(bad("video_as_image"), video, video_text, dict(video_yaml))
    write_folder(bad("missing_encoder"), image, text, dict(image_yaml))
    os.remove(os.path.join(bad("missing_encoder"), "image_encoder.pt"))
    write_folder(bad("garbage_encoder"), image, text, dict(image_yaml))
    with open(os.path.join(bad("garbage_encoder"), "image_encoder.pt"), "wb") as f:
        f.write(b"not a zip archive at all")
    write_folder(bad("yaml"), image, text, dict(image_yaml))
    with open(os.path.join(bad("yaml"), "model.yaml"), "w") as f:
        f.write("name: [tiny\ninput_size: 16\n")
    write_folder(bad("text_not_tensor"), image, text, dict(image_yaml))
    torch.save({"embedding": text}, os.path.join(bad("text_not_tensor"), "text_embedding.pt"))

    expected = {}
    # PIL's bicubic resize, uint8, for shapes down, up and non-square.
    resizes = []
    for (h, w, oh, ow) in [(20, 28, 16, 22), (10, 10, 16, 16), (48, 48, 16, 16), (9, 13, 9, 5)]:
        f = frames(1, h, w, first=3)[0]
        img = Image.fromarray(np.ascontiguousarray(f.transpose(1, 2, 0)), "RGB").resize((ow, oh), Image.BICUBIC)
        resizes.append({"h": h, "w": w, "out_h": oh, "out_w": ow,
                        "pixels": np.asarray(img).transpose(2, 0, 1).flatten().tolist()})
    expected["resize"] = resizes

    # CLIP score of 5 frames of 20 x 24 (resize and crop): PIL + torch, and numpy's cosine.
    fr = frames(5, 20, 24)
    with torch.no_grad():
        x = torch.stack([clip_transform(f, IMAGE_S, MEAN, STD) for f in fr])
        e = image(x).numpy().astype(np.float64)
    t = text.numpy().astype(np.float64)
    cos = e @ t / (np.linalg.norm(e, axis=1) * np.linalg.norm(t))
    expected["clip_scores"] = (2 * cos - 1).tolist()

    # RoboCLIP: an episode of 10 frames of 12 x 12, every floor(i * 10 / 4)-th frame.
    ep = frames(10, 12, 12, first=20)
    idx = [i * 10 // VIDEO_T for i in range(VIDEO_T)]
    with torch.no_grad():
        def embed(clip):
            v = torch.stack([clip_transform(f, VIDEO_S, [0, 0, 0], [1 / 255.0] * 3) for f in clip])  # T x 3 x S x S
            return video(v.permute(1, 0, 2, 3).unsqueeze(0))[0]
        ee = embed(ep[idx])
        expected["episode_indices"] = idx
        expected["episode_score"] = float(torch.dot(video_text[0], ee))
        demo_idx = [i * 7 // VIDEO_T for i in range(VIDEO_T)]
        expected["demo_score"] = float(torch.dot(embed(demo[demo_idx]), ee))
    expected["exported"] = run_exporters(out)
    with open(os.path.join(out, "expected.json"), "w") as f:
        json.dump(expected, f)


# Stand-ins for OpenAI's clip package and S3D_HowTo100M's s3dg.py, with their interfaces as the
# export scripts use them, so that the scripts' folders are loaded by the C++ tests.
FAKE_CLIP = """
import torch
class Normalize:
    def __init__(self, mean, std):
        self.mean, self.std = mean, std
class Resize:
    interpolation = "InterpolationMode.BICUBIC"
class Compose:
    def __init__(self, transforms):
        self.transforms = transforms
class Visual:
    input_resolution = 16
class Model(torch.nn.Module):
    def __init__(self):
        super().__init__()
        torch.manual_seed(1)
        self.fc = torch.nn.Linear(3 * 16 * 16, 8)
        self.emb = torch.nn.Embedding(128, 8)
        self.visual = Visual()
    def encode_image(self, x):
        return self.fc(x.flatten(1))
    def encode_text(self, tokens):
        return self.emb(tokens).mean(1)
def load(name, device="cpu", jit=False):
    return Model(), Compose([Resize(), Normalize((0.1, 0.2, 0.3), (0.5, 0.6, 0.7))])
def tokenize(texts):
    return torch.tensor([[ord(c) % 128 for c in t[:12].ljust(12)] for t in texts])
"""

FAKE_S3D = """
import torch
class S3D(torch.nn.Module):
    def __init__(self, dict_path, num_classes):
        super().__init__()
        self.fc = torch.nn.Linear(3 * 4 * 8 * 8, 6)  # a small embedding whatever num_classes says
    def text_module(self, texts):
        return {"text_embedding": torch.ones(len(texts), self.fc.out_features) * 0.01}
    def forward(self, x):
        return {"video_embedding": self.fc(x.flatten(1)), "mixed_5c": x}
"""


def run_exporters(out):
    """Runs scripts/export_clip.py and export_roboclip.py on the stand-ins; the scores their folders should give."""
    fake = os.path.join(out, "fake_packages")
    os.makedirs(fake)
    with open(os.path.join(fake, "clip.py"), "w") as f:
        f.write(FAKE_CLIP)
    with open(os.path.join(fake, "s3dg.py"), "w") as f:
        f.write(FAKE_S3D)
    sys.path.insert(0, fake)
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "scripts"))
    import clip
    import export_clip
    import export_roboclip
    import s3dg

    torch.manual_seed(2)
    torch.save(s3dg.S3D("", 6).state_dict(), os.path.join(fake, "s3d_howto100m.pth"))
    export_clip.main(["--description", "The drawer is opened.", "--out", os.path.join(out, "exported_clip")])
    export_roboclip.main(["--s3d-dir", fake, "--description", "robot opening green drawer", "--input-size", "8",
                          "--clip-frames", "4", "--out", os.path.join(out, "exported_roboclip")])
    model, _ = clip.load("any")
    with torch.no_grad():
        x = torch.stack([clip_transform(f, 16, [0.1, 0.2, 0.3], [0.5, 0.6, 0.7]) for f in frames(3, 20, 20)])
        e = model.encode_image(x)
        t = model.encode_text(clip.tokenize(["The drawer is opened."]))[0]
        scores = 2 * torch.nn.functional.cosine_similarity(e, t[None], dim=1) - 1
        net = s3dg.S3D("", 6)
        net.load_state_dict(torch.load(os.path.join(fake, "s3d_howto100m.pth")))
        ep = frames(8, 12, 12, first=20)
        v = torch.stack([clip_transform(f, 8, [0, 0, 0], [1 / 255.0] * 3) for f in ep[[0, 2, 4, 6]]])
        video_score = float(torch.dot(net.text_module(["x"])["text_embedding"][0],
                                      net(v.permute(1, 0, 2, 3).unsqueeze(0))["video_embedding"][0]))
    return {"clip_scores": scores.tolist(), "episode_score": video_score}


if __name__ == "__main__":
    main()
