"""Reward models from numpy arrays, and the learned reward as an env wrapper."""
import os

import numpy as np

from . import _compat
from . import _erlvlm
from ._settings import overrides
from .envs import ErlvlmEnv, ErlvlmVectorEnv, gymnasium

_WrapperBase = gymnasium.Wrapper if gymnasium is not None else _compat.Wrapper
_VectorWrapperBase = gymnasium.vector.VectorWrapper if gymnasium is not None else object


def _images(images, what):
    images = np.asarray(images)
    if images.dtype != np.uint8:
        raise ValueError(f"{what}: the CNN reward net takes uint8 images [N, H, W, 3], got {images.dtype}")
    return images


class RewardModel:
    """An ensemble of reward nets fitted to ratings: ERL-VLM's image CNN (uint8 frames) or a
    state-action MLP (``reward_net="mlp"``, float inputs). Its folder format is
    `erlvlm reward fit`'s: either reads the other's."""

    def __init__(self, core):
        self._core = core

    @classmethod
    def fit(cls, images, ratings, num_ratings=3, *, rating_labels=None, progress=False, **settings):
        """Fits to ``images`` uint8 [N, H, W, 3] (one frame a segment) or [N, T, H, W, 3]
        (segments of T frames), or float inputs [N, D] / [N, T, D] with reward_net="mlp", and
        ``ratings`` int [N] in 0..num_ratings-1. Settings are `erlvlm reward fit`'s keys
        (image_size, ensemble_size, reward_loss, epochs, reward_train_batch, seed, threads, ...);
        frames are resized to image_size."""
        ratings = np.asarray(ratings)
        if ratings.ndim != 1 or not (np.issubdtype(ratings.dtype, np.integer) or ratings.size == 0):
            raise ValueError(f"fit: ratings must be a 1-d integer array, got {ratings.dtype} of shape {ratings.shape}")
        settings_list = overrides(settings)
        if settings.get("reward_net", "cnn") == "cnn":
            frames = _images(images, "fit(images)")
        else:
            frames = np.asarray(images, dtype=np.float32)
        core = _erlvlm.RewardModel.fit(frames, ratings.astype(np.int64).tolist(), int(num_ratings),
                                       list(rating_labels or []), settings_list, bool(progress))
        return cls(core)

    @classmethod
    def load(cls, model_dir):
        return cls(_erlvlm.RewardModel.load(os.fspath(model_dir)))

    def save(self, model_dir, overwrite=False):
        """Writes model.yaml + member_<i>.pt (+ config.yaml, fit_summary.json) into a new or
        empty folder, or with overwrite=True into one that holds a model."""
        self._core.save(os.fspath(model_dir), bool(overwrite))

    def predict(self, images, members=False, batch=256):
        """float32 [N] rewards (the members' mean; [E, N] with members=True) of uint8 images
        [N, H, W, 3], resized to image_size, or of float inputs [N, D] for an MLP model."""
        frames = _images(images, "predict(images)") if self.net == "cnn" else np.asarray(images, dtype=np.float32)
        return self._core.predict(frames, bool(members), int(batch))

    net = property(lambda self: self._core.net)
    image_size = property(lambda self: self._core.image_size)
    input_dim = property(lambda self: self._core.input_dim)
    ensemble_size = property(lambda self: self._core.ensemble_size)
    summary = property(lambda self: self._core.summary, doc="fit_summary.json as a dict (None if absent)")

    def __repr__(self):
        return f"RewardModel(net={self.net!r}, image_size={self.image_size}, ensemble_size={self.ensemble_size})"


def _model(model):
    model = model if isinstance(model, RewardModel) else RewardModel.load(model)
    if model.net != "cnn":
        raise ValueError("LearnedReward: the model is a state-action MLP; the wrapper rewards rendered frames (a CNN model)")
    return model


class LearnedReward(_WrapperBase):
    """Replaces an erlvlm env's reward by the ensemble's mean reward of the frame rendered after
    each step; the env's own reward stays in ``info["env_reward"]``. Given a vector env it
    returns a LearnedRewardVector, which rates the N frames of a step in one batch."""

    def __new__(cls, env, model):
        if isinstance(getattr(env, "unwrapped", env), ErlvlmVectorEnv):
            return LearnedRewardVector(env, model)
        return super().__new__(cls)

    def __init__(self, env, model):
        if not isinstance(env.unwrapped, ErlvlmEnv):
            raise ValueError(f"LearnedReward wraps an erlvlm env (erlvlm.make), not {type(env.unwrapped).__name__}")
        super().__init__(env)
        self.model = _model(model)

    def step(self, action):
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        frame = self.env.unwrapped.render_frame()
        reward = float(self.model.predict(frame[None])[0])
        info["env_reward"] = env_reward
        return obs, reward, terminated, truncated, info


class LearnedRewardVector(_VectorWrapperBase):
    """LearnedReward for an ErlvlmVectorEnv: the rewards of a step's N frames in one batch. An
    autoreset step keeps reward 0, as the vector env gives it."""

    def __init__(self, env, model):
        if not isinstance(env.unwrapped, ErlvlmVectorEnv):
            raise ValueError(f"LearnedRewardVector wraps erlvlm.make_vec's env, not {type(env.unwrapped).__name__}")
        if gymnasium is not None:
            super().__init__(env)
        self.env = env
        self.model = _model(model)

    def __getattr__(self, name):
        if name.startswith("_") or name == "env":
            raise AttributeError(name)
        return getattr(self.env, name)

    def reset(self, *, seed=None, options=None):
        return self.env.reset(seed=seed, options=options)

    def step(self, actions):
        obs, env_rewards, terminated, truncated, info = self.env.step(actions)
        rewards = self.model.predict(self.env.unwrapped.render_frames()).astype(np.float64)
        rewards[~info["_success"]] = 0.0  # autoreset steps
        info["env_reward"] = env_rewards
        info["_env_reward"] = np.ones(len(env_rewards), dtype=bool)
        return obs, rewards, terminated, truncated, info

    def close(self, **kwargs):
        return self.env.close(**kwargs)
