"""Shared helpers of the Python API's tests: the CLI to compare with, PNG files, rated images
whose rating is visible (so a fit has something to learn)."""
import os
import struct
import subprocess
import zlib

import numpy as np
import pytest

SOURCE_DIR = os.environ.get("ERLVLM_SOURCE_DIR", os.path.join(os.path.dirname(__file__), "..", ".."))


def cli():
    path = os.environ.get("ERLVLM_CLI", "")
    if not path or not os.access(path, os.X_OK):
        pytest.skip("the erlvlm CLI is not built (ERLVLM_CLI)")
    return path


def run_cli(*args):
    """Runs the CLI; its stdout, or a failure that shows its stderr."""
    done = subprocess.run([cli(), *map(str, args)], capture_output=True, text=True)
    assert done.returncode == 0, f"erlvlm {' '.join(map(str, args))}: {done.stderr}"
    return done.stdout


def write_png(path, image):
    """uint8 [H, W, 3] as an 8-bit RGB PNG (stdlib only: no imaging package is assumed)."""
    h, w, _ = image.shape
    raw = b"".join(b"\x00" + image[y].tobytes() for y in range(h))

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
                + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def rated_images(count, size, seed=0):
    """Noisy images whose mean brightness rises with their rating (0, 1 or 2)."""
    rng = np.random.default_rng(seed)
    ratings = np.arange(count) % 3
    base = (40 + 80 * ratings).astype(np.float64)[:, None, None, None]
    images = np.clip(base + rng.normal(0, 20, (count, size, size, 3)), 0, 255).astype(np.uint8)
    return images, ratings
