#!/usr/bin/python3
"""Writes a model folder (docs/SIMILARITY.md's layout) with a ViT-B/32-sized image encoder of random weights,
for bench_similarity: 224 px, 32 px patches, width 768, 12 layers of 12 heads, MLP 3072, projection to 512.

Usage: make_vit_b32.py DIR     Exit status 3: python3-torch is missing.
"""
import json
import os
import sys

try:
    import torch
except ImportError as e:
    sys.stderr.write("make_vit_b32.py: %s (install Debian's python3-torch)\n" % e)
    sys.exit(3)

SIZE, PATCH, WIDTH, LAYERS, HEADS, EMBED = 224, 32, 768, 12, 12, 512


class VisionTransformer(torch.nn.Module):
    def __init__(self):
        super().__init__()
        tokens = (SIZE // PATCH) ** 2 + 1
        self.patches = torch.nn.Conv2d(3, WIDTH, PATCH, PATCH, bias=False)
        self.cls = torch.nn.Parameter(torch.randn(1, 1, WIDTH) * 0.02)
        self.pos = torch.nn.Parameter(torch.randn(1, tokens, WIDTH) * 0.01)
        self.ln_pre = torch.nn.LayerNorm(WIDTH)
        layer = torch.nn.TransformerEncoderLayer(WIDTH, HEADS, 4 * WIDTH, dropout=0.0, activation="gelu",
                                                 batch_first=True, norm_first=True)
        self.blocks = torch.nn.TransformerEncoder(layer, LAYERS)
        self.ln_post = torch.nn.LayerNorm(WIDTH)
        self.proj = torch.nn.Linear(WIDTH, EMBED, bias=False)

    def forward(self, x):
        x = self.patches(x).flatten(2).transpose(1, 2)
        x = torch.cat([self.cls.expand(x.shape[0], -1, -1), x], 1) + self.pos
        x = self.blocks(self.ln_pre(x))
        return self.proj(self.ln_post(x[:, 0]))


def main():
    out = sys.argv[1]
    os.makedirs(out, exist_ok=True)
    torch.manual_seed(0)
    model = VisionTransformer().eval()
    with torch.no_grad():
        traced = torch.jit.trace(model, torch.zeros(2, 3, SIZE, SIZE))
    traced.save(os.path.join(out, "image_encoder.pt"))
    torch.save(torch.randn(EMBED), os.path.join(out, "text_embedding.pt"))
    info = {"name": "vit-b32-random", "input_size": SIZE, "mean": [0.48145466, 0.4578275, 0.40821073],
            "std": [0.26862954, 0.26130258, 0.27577711], "embed_dim": EMBED}
    with open(os.path.join(out, "model.yaml"), "w") as f:
        for k, v in info.items():
            f.write("%s: %s\n" % (k, json.dumps(v)))
    print("%d parameters" % sum(p.numel() for p in model.parameters()))


if __name__ == "__main__":
    main()
