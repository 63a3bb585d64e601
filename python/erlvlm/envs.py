"""The MetaWorld v2 tasks as Gymnasium environments, single and vectorised.

``make("drawer-open-v2", init="random", image_size=224, render_mode="rgb_array")`` takes the
keys of `erlvlm env` (task, init, assets, image_size, render_quality, max_episode_steps,
camera). The classes subclass ``gymnasium.Env`` / ``gymnasium.vector.VectorEnv`` and use
``gymnasium.spaces.Box`` when gymnasium is importable; otherwise erlvlm._compat's equivalents.
"""
import warnings

import numpy as np

from . import _compat
from . import _erlvlm
from ._settings import overrides

try:
    import gymnasium
except ImportError:  # the same API without it
    gymnasium = None

if gymnasium is not None:
    import gymnasium.vector
    from gymnasium.spaces import Box
    from gymnasium.utils.seeding import np_random as _np_random
    _EnvBase = gymnasium.Env
    _VectorBase = gymnasium.vector.VectorEnv
else:
    Box = _compat.Box
    _EnvBase = _compat.Env
    _VectorBase = _compat.VectorEnv
    _np_random = _compat.np_random

# Gymnasium ids (erlvlm/DrawerOpen-v2) of the canonical task names.
GYM_IDS = {"sweep-into": "erlvlm/SweepInto-v2", "drawer-open": "erlvlm/DrawerOpen-v2", "soccer": "erlvlm/Soccer-v2"}
_TASK_OF_ID = {gym_id.split("/")[1].lower(): task for task, gym_id in GYM_IDS.items()}

# MetaWorld's: 5 physics steps of 2.5 ms a step.
RENDER_FPS = 80


def task_of(env_id):
    """The canonical task of ``drawer-open``, ``drawer-open-v2``, ``erlvlm/DrawerOpen-v2`` or
    ``DrawerOpen-v2``; ValueError for anything else."""
    name = str(env_id)
    if name.startswith("erlvlm/"):
        name = name[len("erlvlm/"):]
    if name.lower() in _TASK_OF_ID:
        return _TASK_OF_ID[name.lower()]
    return _erlvlm.canonical_task_name(name)


def _spaces(core):
    low, high = core.observation_bounds
    observation_space = Box(low, high, dtype=np.float64)
    low, high = core.action_bounds
    action_space = Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
    return observation_space, action_space


def _check_render_mode(render_mode):
    if render_mode not in (None, "rgb_array"):
        raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")


class _OwnsCore:
    """What both env classes do with their C++ env: refuse to use it once closed."""

    _core = None
    task = ""

    def _live(self):
        if self._core is None:
            raise RuntimeError(f"{self.task}: the environment is closed")
        return self._core


class ErlvlmEnv(_OwnsCore, _EnvBase):
    """One MetaWorld v2 task. Observations are float64 [39] (MetaWorld's layout), actions
    float32 [4] in [-1, 1]; ``info`` holds success, progress (the paper's ground truth) and the
    reward's components. ``render()`` with ``render_mode="rgb_array"`` gives uint8
    [image_size, image_size, 3]. Every array returned is a new one owned by Python."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": RENDER_FPS}

    def __init__(self, task="drawer-open", render_mode=None, **settings):
        _check_render_mode(render_mode)
        self._core = _erlvlm.Env(overrides(dict(settings, task=task_of(task))))
        self.render_mode = render_mode
        self.task = self._core.task
        self.max_episode_steps = self._core.max_episode_steps
        self.image_size = self._core.image_size
        self.observation_space, self.action_space = _spaces(self._core)
        self._started = False

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if options:
            raise ValueError(f"reset: unknown options {sorted(options)} (erlvlm's envs take none)")
        core = self._live()
        if seed is None and not self._started:
            # Never seeded: the start-state generator starts from entropy, as Gymnasium's do.
            seed = int(self.np_random.integers(2**63))
        obs = core.reset(seed)
        self._started = True
        return obs, {}

    def step(self, action):
        obs, reward, terminated, truncated, info = self._live().step(action)
        return obs, reward, terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            warnings.warn("render() without render_mode: make the env with render_mode='rgb_array'", stacklevel=2)
            return None
        return self._live().render()

    def render_frame(self):
        """The current frame whatever the render_mode (what the learned reward sees)."""
        return self._live().render()

    def state(self):
        """The complete simulator and episode state (set_state + render gives the same frame)."""
        return self._live().state()

    def set_state(self, state):
        self._live().set_state(np.asarray(state, dtype=np.float64))

    def expert_action(self, observation):
        """MetaWorld's scripted policy for this task."""
        return self._live().expert_action(observation).astype(np.float32)

    @property
    def elapsed_steps(self):
        return self._live().elapsed_steps

    def close(self):
        self._core = None

    def __repr__(self):
        return f"ErlvlmEnv({self.task!r}, render_mode={self.render_mode!r})"


def make(env_id="drawer-open-v2", **settings):
    """An ErlvlmEnv: ``make("drawer-open-v2", init="random", image_size=224, render_mode="rgb_array")``."""
    return ErlvlmEnv(task=task_of(env_id), **settings)


def _autoreset_next_step():
    mode = getattr(getattr(gymnasium, "vector", None), "AutoresetMode", None)
    return mode.NEXT_STEP if mode is not None else "next_step"


class ErlvlmVectorEnv(_OwnsCore, _VectorBase):
    """``num_envs`` copies of one task stepped by C++ threads, in Gymnasium 1.x's vector API:
    batched arrays, info entries with their ``_name`` masks, and autoreset on the next step (the
    step after an episode ends returns that env's first observation, reward 0, and masked info;
    its action is ignored). ``reset(seed=s)`` seeds env i with s + i, as Gymnasium does."""

    def __init__(self, task="drawer-open", num_envs=1, render_mode=None, threads=0, **settings):
        _check_render_mode(render_mode)
        self.closed = False
        self._core = _erlvlm.VecEnv(overrides(dict(settings, task=task_of(task))), int(num_envs), int(threads))
        self.num_envs = int(num_envs)
        self.task = task_of(task)
        self.render_mode = render_mode
        self.metadata = {"render_modes": ["rgb_array"], "render_fps": RENDER_FPS,
                         "autoreset_mode": _autoreset_next_step()}
        self.single_observation_space, self.single_action_space = _spaces(self._core)
        n = self.num_envs
        obs, act = self.single_observation_space, self.single_action_space
        self.observation_space = Box(np.tile(obs.low, (n, 1)), np.tile(obs.high, (n, 1)), dtype=obs.dtype)
        self.action_space = Box(np.tile(act.low, (n, 1)), np.tile(act.high, (n, 1)), dtype=act.dtype)
        self.max_episode_steps = self._core.max_episode_steps
        self._started = False

    def reset(self, *, seed=None, options=None):
        if options:
            raise ValueError(f"reset: unknown options {sorted(options)}")
        n = self.num_envs
        if seed is None:
            seeds = [None] * n
            if not self._started:
                seeds = [int(s) for s in self.np_random.integers(2**63, size=n)]
        elif isinstance(seed, (int, np.integer)):
            self._np_random, self._np_random_seed = _np_random(int(seed))
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = [None if s is None else int(s) for s in seed]
            if len(seeds) != n:
                raise ValueError(f"reset: {len(seeds)} seeds for {n} envs")
        if any(s is not None and s < 0 for s in seeds):
            raise ValueError(f"reset: seeds must be non-negative, got {seed!r}")
        obs = self._live().reset(seeds)
        self._started = True
        return obs, {}

    def step(self, actions):
        return self._live().step(actions)

    def render(self):
        if self.render_mode is None:
            warnings.warn("render() without render_mode: make the env with render_mode='rgb_array'", stacklevel=2)
            return None
        return tuple(self._live().render())

    def render_frames(self):
        """Every env's current frame, uint8 [N, H, W, 3], whatever the render_mode."""
        return self._live().render()

    def expert_actions(self, observations):
        return self._live().expert_actions(observations).astype(np.float32)

    def close_extras(self, **kwargs):
        self._core = None

    def close(self, **kwargs):
        if not self.closed:
            self.close_extras(**kwargs)
        self.closed = True

    def __repr__(self):
        return f"ErlvlmVectorEnv({self.task!r}, num_envs={self.num_envs})"


def make_vec(env_id="drawer-open-v2", num_envs=1, **settings):
    """An ErlvlmVectorEnv; ``threads`` (default: one per env, at most the cores) steps them."""
    return ErlvlmVectorEnv(task=task_of(env_id), num_envs=num_envs, **settings)


def _vector_entry_point(task="drawer-open", num_envs=1, **settings):
    return ErlvlmVectorEnv(task=task, num_envs=num_envs, **settings)


def register_gymnasium_ids():
    """Registers erlvlm/SweepInto-v2, erlvlm/DrawerOpen-v2 and erlvlm/Soccer-v2 (done on import
    when gymnasium is installed). The envs truncate by themselves (max_episode_steps)."""
    if gymnasium is None:
        return
    for task, gym_id in GYM_IDS.items():
        if gym_id in gymnasium.registry:
            continue
        kwargs = dict(id=gym_id, entry_point="erlvlm.envs:ErlvlmEnv", kwargs={"task": task})
        try:
            gymnasium.register(vector_entry_point="erlvlm.envs:_vector_entry_point", **kwargs)
        except TypeError:  # a gymnasium without vector entry points
            gymnasium.register(**kwargs)
