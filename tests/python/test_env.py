"""erlvlm.make's environments against Gymnasium's contract (what gymnasium's check_env checks,
written here because Debian has no gymnasium), on all three tasks; errors; memory."""
import inspect
import os

import numpy as np
import pytest

import erlvlm

TASKS = ["sweep-into-v2", "drawer-open-v2", "soccer-v2"]
SIZE = 48  # small frames keep software rendering fast


def make(task, **kw):
    kw.setdefault("image_size", SIZE)
    kw.setdefault("render_mode", "rgb_array")
    return erlvlm.make(task, **kw)


@pytest.fixture(params=TASKS)
def env(request):
    e = make(request.param, init="random", max_episode_steps=30)
    yield e
    e.close()


def test_spaces_have_shape_dtype_and_bounds(env):
    obs_space, act_space = env.observation_space, env.action_space
    assert obs_space.shape == (39,) and obs_space.dtype == np.float64
    assert act_space.shape == (4,) and act_space.dtype == np.float32
    assert np.all(act_space.low == -1) and np.all(act_space.high == 1)
    assert np.all(obs_space.low <= obs_space.high)
    assert env.metadata["render_modes"] == ["rgb_array"] and env.metadata["render_fps"] > 0


def test_reset_and_step_follow_the_signatures(env):
    params = inspect.signature(env.reset).parameters
    assert "seed" in params and "options" in params
    obs, info = env.reset(seed=1)
    assert isinstance(obs, np.ndarray) and obs.dtype == np.float64 and isinstance(info, dict)
    assert env.observation_space.contains(obs)
    for _ in range(5):
        result = env.step(env.action_space.sample())
        assert len(result) == 5
        obs, reward, terminated, truncated, info = result
        assert env.observation_space.contains(obs), obs
        assert isinstance(reward, float) and np.isfinite(reward)
        assert isinstance(terminated, bool) and isinstance(truncated, bool)
        for key in ("success", "progress", "near_object", "grasp_reward", "in_place_reward", "obj_to_target"):
            assert key in info
        assert isinstance(info["success"], bool)


def test_episode_truncates_at_max_episode_steps_and_reset_starts_again(env):
    env.reset(seed=2)
    for step in range(30):
        _, _, terminated, truncated, _ = env.step(np.zeros(4, np.float32))
        assert not terminated and truncated == (step == 29)
    with pytest.raises(ValueError):
        env.step(np.zeros(4, np.float32))  # past the end: reset first
    env.reset()
    env.step(np.zeros(4, np.float32))


def trajectory(env, seed, steps=10):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [obs]
    for _ in range(steps):
        obs, reward, *_ = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
        out.append(np.append(obs, reward))
    return out


def test_seeding_gives_identical_trajectories(env):
    first = trajectory(env, 7)
    again = trajectory(env, 7)
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a, b)
    other = make(env.task, init="random", max_episode_steps=30)
    for a, b in zip(first, trajectory(other, 7)):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(first[0], trajectory(env, 8)[0])  # init=random: the seed picks the start


def test_np_random_semantics(env):
    env.reset(seed=3)
    a = env.np_random.integers(1 << 30)
    env.reset(seed=3)
    assert env.np_random.integers(1 << 30) == a
    unseeded = [make(env.task, init="random").reset()[0] for _ in range(2)]
    assert not np.array_equal(*unseeded)  # never seeded: starts from entropy
    env.reset(seed=4)
    start = env.reset()[0]  # without a seed the generator continues
    assert not np.array_equal(start, env.reset(seed=4)[0])


def test_render_gives_a_frame_owned_by_python(env):
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (SIZE, SIZE, 3) and frame.dtype == np.uint8
    assert frame.flags.owndata and frame.flags.writeable
    assert frame.std() > 0  # a scene, not a blank
    np.testing.assert_array_equal(frame, env.render())  # rendering does not change the state
    obs = env.step(np.ones(4, np.float32))[0]
    obs_copy = obs.copy()
    env.step(-np.ones(4, np.float32))
    np.testing.assert_array_equal(obs, obs_copy)  # no view into the simulator


def test_render_without_render_mode_warns_and_returns_none():
    env = make("drawer-open", render_mode=None)
    env.reset(seed=0)
    with pytest.warns(UserWarning):
        assert env.render() is None
    assert env.render_frame().shape == (SIZE, SIZE, 3)


def test_state_round_trip_reproduces_the_frame():
    env = make("soccer")
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.full(4, 0.5, np.float32))
    state, frame = env.state(), env.render()
    env.step(-np.ones(4, np.float32))
    env.set_state(state)
    np.testing.assert_array_equal(env.render(), frame)


def test_expert_action_is_in_the_action_space(env):
    obs, _ = env.reset(seed=0)
    assert env.action_space.contains(np.clip(env.expert_action(obs), -1, 1))


def test_close_is_idempotent_and_a_closed_env_refuses_to_step(env):
    env.reset(seed=0)
    env.close()
    env.close()
    with pytest.raises(RuntimeError):
        env.step(np.zeros(4, np.float32))


def test_context_manager_closes():
    with make("drawer-open") as env:
        env.reset(seed=0)
    with pytest.raises(RuntimeError):
        env.reset()


def test_ids_in_every_spelling_name_the_same_task():
    for spelling in ("drawer-open", "drawer-open-v2", "erlvlm/DrawerOpen-v2", "DrawerOpen-v2"):
        assert erlvlm.make(spelling).task == "drawer-open"
    assert sorted(erlvlm.GYM_IDS) == sorted(erlvlm.task_names())


@pytest.mark.parametrize("call, message", [
    (lambda: erlvlm.make("door-open-v2"), "door-open"),
    (lambda: erlvlm.make("soccer", image_size="big"), "image_size"),
    (lambda: erlvlm.make("soccer", no_such_key=1), "no_such_key"),
    (lambda: erlvlm.make("soccer", init="sideways"), "init"),
    (lambda: make("soccer").step(np.zeros(3)), "4"),
    (lambda: make("soccer").reset(options={"x": 1}), "options"),
])
def test_bad_input_is_a_value_error_naming_it(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_nan_action_is_a_value_error_and_erlvlm_error_is_one():
    env = make("soccer")
    env.reset(seed=0)
    with pytest.raises(erlvlm.Error):
        env.step(np.array([np.nan, 0, 0, 0]))
    assert issubclass(erlvlm.Error, ValueError)
    with pytest.raises(TypeError):
        erlvlm.make("soccer", image_size={"a": 1})
    with pytest.raises(ValueError):
        erlvlm.make("soccer", render_mode="human")


def rss_bytes():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096


def run_steps(env, steps):
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, 4)).astype(np.float32)
    env.reset(seed=0)
    for i in range(steps):
        _, _, terminated, truncated, _ = env.step(actions[i])
        if i % 50 == 0:
            env.render()
        if terminated or truncated:
            env.reset()


def test_no_memory_growth_over_10000_steps():
    env = make("sweep-into")
    run_steps(env, 1000)  # caches, allocator pools and the renderer reach their size
    before = rss_bytes()
    run_steps(env, 10000)
    growth = rss_bytes() - before
    # A leak of one observation (312 bytes) a step would be 3 MB.
    assert growth < 1 << 20, f"resident memory grew by {growth} bytes over 10,000 steps"


GYMNASIUM_STUB = {
    # Only the names erlvlm takes from gymnasium, so that its gymnasium branch is exercised
    # where Debian has no gymnasium package.
    "gymnasium/__init__.py": """
import importlib
from . import spaces, utils, vector
registry = {}
class Env:
    metadata = {}
    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self._np_random, _ = utils.seeding.np_random(seed)
    @property
    def np_random(self):
        if getattr(self, "_np_random", None) is None:
            self._np_random, _ = utils.seeding.np_random(None)
        return self._np_random
    @property
    def unwrapped(self):
        return self
class Wrapper(Env):
    def __init__(self, env):
        self.env = env
    @property
    def unwrapped(self):
        return self.env.unwrapped
    def step(self, action):
        return self.env.step(action)
def register(id, entry_point, kwargs, vector_entry_point=None):
    registry[id] = (entry_point, kwargs)
def make(id, **kw):
    entry, kwargs = registry[id]
    module, name = entry.split(":")
    return getattr(importlib.import_module(module), name)(**dict(kwargs, **kw))
""",
    "gymnasium/spaces.py": """
import numpy as np
class Box:
    def __init__(self, low, high, shape=None, dtype=np.float32):
        self.dtype = np.dtype(dtype)
        self.low, self.high = np.asarray(low, self.dtype), np.asarray(high, self.dtype)
        self.shape = self.low.shape
""",
    "gymnasium/utils/__init__.py": "from . import seeding\n",
    "gymnasium/utils/seeding.py": """
import numpy as np
def np_random(seed=None):
    seq = np.random.SeedSequence(seed)
    return np.random.Generator(np.random.PCG64(seq)), seq.entropy
""",
    "gymnasium/vector/__init__.py": """
class VectorEnv:
    closed = False
class VectorWrapper:
    def __init__(self, env):
        self.env = env
class AutoresetMode:
    NEXT_STEP = "NextStep"
""",
}


def test_with_gymnasium_the_classes_are_gymnasiums_and_the_ids_are_registered(tmp_path):
    import subprocess
    import sys
    for name, text in GYMNASIUM_STUB.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    script = """
import gymnasium, numpy as np, erlvlm
env = gymnasium.make("erlvlm/DrawerOpen-v2", image_size=48)
assert isinstance(env, gymnasium.Env) and env.task == "drawer-open"
assert type(env.observation_space) is gymnasium.spaces.Box and env.action_space.dtype == np.float32
obs, _ = env.reset(seed=1)
assert np.array_equal(obs, erlvlm.make("drawer-open", image_size=48).reset(seed=1)[0])
vec = erlvlm.make_vec("soccer", num_envs=2)
assert isinstance(vec, gymnasium.vector.VectorEnv) and vec.metadata["autoreset_mode"] == "NextStep"
assert sorted(gymnasium.registry) == sorted(erlvlm.GYM_IDS.values())
print("ok")
"""
    env = dict(os.environ, PYTHONPATH=f"{tmp_path}:{os.environ.get('PYTHONPATH', '')}")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr
