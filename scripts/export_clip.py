#!/usr/bin/env python3
"""Writes a CLIP model folder for erlvlm's method=clip-score (docs/SIMILARITY.md).

The folder: model.yaml (name, input_size, mean, std, embed_dim, text), image_encoder.pt (TorchScript:
float N x 3 x S x S, normalised -> N x embed_dim) and text_embedding.pt (the description's embedding,
torch.save). Needs PyTorch and OpenAI's `clip` package (the paper's CLIP score is RL-VLM-F's, with
ViT-L/14@336px) or `open_clip` for its checkpoints.

  scripts/export_clip.py --description "The drawer is opened." --out models/clip-drawer-open
  build/apps/erlvlm train --config configs/clip-score/drawer-open.yaml --run-dir runs/clip-drawer-open
"""
import argparse
import json
import os
import shutil
import sys


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--description", required=True, help="the task description to embed (the presets' task_description)")
    p.add_argument("--out", required=True, help="the folder to write (new or empty; --force replaces a model folder)")
    p.add_argument("--model", default="ViT-L/14@336px", help="the CLIP model (default: RL-VLM-F's ViT-L/14@336px)")
    p.add_argument("--library", choices=["clip", "open_clip"], default="clip",
                   help="clip: OpenAI's package (clip.load); open_clip: open_clip.create_model_and_transforms")
    p.add_argument("--pretrained", default="openai", help="open_clip's pretrained tag (with --library open_clip)")
    p.add_argument("--device", default="cpu", help="where to run the export (the files are saved for the CPU)")
    p.add_argument("--force", action="store_true", help="replace a folder that holds a model.yaml")
    return p.parse_args(argv)


def check_out(out, force):
    """The folder may be absent, empty, or (with --force) a model folder; nothing else is touched."""
    if os.path.exists(out):
        if not os.path.isdir(out):
            sys.exit("%s exists and is not a folder" % out)
        if os.listdir(out) and not (force and os.path.exists(os.path.join(out, "model.yaml"))):
            sys.exit("%s is not empty%s" % (out, "" if force else " (pass --force to replace a model folder)"))


def normalisation_of(preprocess):
    """The mean and std of the preprocessing's Normalize, and whether it resizes bicubically as erlvlm does."""
    mean = std = None
    bicubic = False
    for t in getattr(preprocess, "transforms", []):
        if hasattr(t, "mean") and hasattr(t, "std"):
            mean, std = [float(v) for v in t.mean], [float(v) for v in t.std]
        if type(t).__name__ == "Resize":
            bicubic = "BICUBIC" in str(getattr(t, "interpolation", "")).upper()
    if mean is None:
        sys.exit("the model's preprocessing has no Normalize: cannot record mean and std")
    if not bicubic:
        sys.stderr.write("warning: the model's preprocessing does not resize bicubically; erlvlm resizes as PIL's BICUBIC\n")
    return mean, std


def write_folder(torch, out, force, encoder, example, text_embedding, info):
    """Traces `encoder` on `example`, checks it on a batch of 2, and writes the folder through a scratch copy."""
    with torch.no_grad():
        traced = torch.jit.trace(encoder, example, check_trace=False)
        batch = torch.cat([example, example.flip(-1)])
        err = (traced(batch) - encoder(batch)).abs().max().item()
        if err > 1e-3:
            sys.exit("the traced encoder differs from the model by %g on a batch of 2" % err)
    info = dict(info, embed_dim=int(text_embedding.numel()))
    check_out(out, force)
    scratch = out.rstrip("/") + ".partial-%d" % os.getpid()
    os.makedirs(scratch)
    try:
        traced.save(os.path.join(scratch, "image_encoder.pt"))
        torch.save(text_embedding.detach().float().cpu().contiguous(), os.path.join(scratch, "text_embedding.pt"))
        with open(os.path.join(scratch, "model.yaml"), "w") as f:
            for key, value in info.items():
                f.write("%s: %s\n" % (key, json.dumps(value)))
        if os.path.exists(out):
            shutil.rmtree(out)
        os.rename(scratch, out)
    except BaseException:
        shutil.rmtree(scratch, ignore_errors=True)
        raise
    print("wrote %s (%s, input %d, embedding %d)" % (out, info["name"], info["input_size"], info["embed_dim"]))


def main(argv=None):
    args = parse_args(argv)
    check_out(args.out, args.force)
    import torch  # only here: --help works without PyTorch

    if args.library == "clip":
        import clip

        model, preprocess = clip.load(args.model, device=args.device, jit=False)
        size = int(model.visual.input_resolution)
        tokens = clip.tokenize([args.description]).to(args.device)
    else:
        import open_clip

        model, _, preprocess = open_clip.create_model_and_transforms(args.model, pretrained=args.pretrained, device=args.device)
        size = model.visual.image_size
        size = int(size[0] if isinstance(size, (tuple, list)) else size)
        tokens = open_clip.get_tokenizer(args.model)([args.description]).to(args.device)
    model = model.float().eval()
    mean, std = normalisation_of(preprocess)
    with torch.no_grad():
        text = model.encode_text(tokens)[0]

    class ImageEncoder(torch.nn.Module):
        def __init__(self, m):
            super().__init__()
            self.m = m

        def forward(self, x):
            return self.m.encode_image(x).float()

    name = args.model if args.library == "clip" else "%s/%s" % (args.model, args.pretrained)
    info = {"name": name, "input_size": size, "mean": mean, "std": std, "text": args.description,
            "exporter": "scripts/export_clip.py (%s)" % args.library}
    write_folder(torch, args.out, args.force, ImageEncoder(model).cpu().eval(), torch.zeros(1, 3, size, size), text, info)


if __name__ == "__main__":
    main()
