"""``erlvlm.offline``: demonstrations in robomimic's HDF5 layout (docs/OFFLINE.md), their learned
reward, and IQL or BC trained on them, as ``erlvlm env collect`` / ``offline relabel`` /
``offline train`` do. Rate frames with :class:`erlvlm.Teacher` (read them with h5py) or
``erlvlm offline rate``; fit with :meth:`erlvlm.RewardModel.fit` or ``erlvlm reward fit``."""
import os

from . import _erlvlm
from ._settings import overrides
from .training import read_metrics


def collect(task, out, episodes=50, *, noise=0.3, partial=0.2, failed=0.2, seed=0, **env_settings):
    """Writes ``episodes`` imperfect demonstrations of ``task`` (the scripted expert with action
    noise, pauses, and partial and failed episodes in the given fractions) to ``out``; env
    settings as keywords (image_size=84, max_episode_steps=200; init defaults to "random").
    Returns the summary line `erlvlm env collect` prints."""
    env = overrides(dict(env_settings, task=task))
    return _erlvlm.collect(env, os.fspath(out), int(episodes), float(noise), float(partial), float(failed), int(seed))


def relabel(data, model, out, *, image_key="image", threads=1, force=False):
    """Writes ``out``: ``data`` with per-step ``rewards_learned`` (the model's reward of the state
    each step reached) and ``rewards_sparse``; ``data`` is never touched. Returns a summary dict
    (frames, seconds, min/mean/max reward)."""
    return _erlvlm.offline_relabel(os.fspath(data), os.fspath(model), os.fspath(out), image_key, int(threads), bool(force))


def train(data=None, run_dir=None, *, config=None, resume=False, progress=True, **settings):
    """Trains (or with resume=True continues) IQL or BC on a dataset as `erlvlm offline train`
    does, and returns the run's metrics.csv as {column: numpy array}. ``config``: a preset such
    as "configs/offline/drawer-open.yaml" (or a list); settings as keywords (algo="bc",
    reward="sparse", num_train_steps=20000, iql__beta=3)."""
    if run_dir is None:
        raise ValueError("offline.train: run_dir is required")
    configs = [] if config is None else [os.fspath(config)] if isinstance(config, (str, os.PathLike)) else [os.fspath(c) for c in config]
    if data is not None:
        settings = dict(settings, data=os.fspath(data))
    _erlvlm.offline_train(configs, overrides(settings), os.fspath(run_dir), bool(resume), bool(progress))
    return read_metrics(run_dir)
