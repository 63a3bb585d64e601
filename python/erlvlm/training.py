"""``erlvlm.train``: the CLI's training loop in-process."""
import csv
import os
import time

import numpy as np

from . import _erlvlm
from ._settings import overrides


def read_metrics(run_dir):
    """metrics.csv of a run as {column: numpy array} (float where every cell is a number)."""
    path = os.path.join(os.fspath(run_dir), "metrics.csv")
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        return {}
    header, body = rows[0], rows[1:]
    out = {}
    for c, name in enumerate(header):
        cells = [r[c] if c < len(r) else "" for r in body]
        try:
            out[name] = np.array([float(x) if x != "" else np.nan for x in cells], dtype=np.float64)
        except ValueError:
            out[name] = np.array(cells, dtype=object)
    return out


def train(config=None, run_dir=None, *, resume=False, progress=True, **settings):
    """Runs (or with resume=True continues) ERL-VLM's loop as `erlvlm train` does and returns
    the run's metrics.csv as {column: numpy array}.

    ``config``: a preset YAML file or a list of them (later ones win), e.g.
    "configs/drawer-open-quick.yaml"; ``settings``: the CLI's key=value overrides
    (num_train_steps=2000, teacher="synthetic", teacher__model="...").
    Progress goes to stderr. Ctrl-C stops the run cleanly: the loop finishes its episode, saves
    a checkpoint (resume with resume=True) and KeyboardInterrupt is raised.
    """
    configs = [] if config is None else [os.fspath(config)] if isinstance(config, (str, os.PathLike)) else [os.fspath(c) for c in config]
    if run_dir is None:
        if resume:
            raise ValueError("train: resume=True needs the run_dir to continue")
        stem = os.path.splitext(os.path.basename(configs[-1]))[0] if configs else "run"
        run_dir = os.path.join("runs", f"{stem}-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}")
    _erlvlm.train(configs, overrides(settings), os.fspath(run_dir), bool(resume), bool(progress))
    return read_metrics(run_dir)
