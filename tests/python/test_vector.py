"""erlvlm.make_vec against N single envs: same seeds, same actions, same results, with
Gymnasium 1.x's autoreset (the step after an episode ends resets that env)."""
import numpy as np
import pytest

import erlvlm

N, STEPS, EPISODE = 3, 25, 10


def test_vector_env_matches_single_envs_with_next_step_autoreset():
    vec = erlvlm.make_vec("soccer-v2", num_envs=N, init="random", max_episode_steps=EPISODE, image_size=48)
    singles = [erlvlm.make("soccer-v2", init="random", max_episode_steps=EPISODE, image_size=48) for _ in range(N)]
    assert vec.single_observation_space == singles[0].observation_space
    assert vec.observation_space.shape == (N, 39) and vec.action_space.shape == (N, 4)

    obs, info = vec.reset(seed=5)
    assert obs.shape == (N, 39) and info == {}
    for i, env in enumerate(singles):
        np.testing.assert_array_equal(obs[i], env.reset(seed=5 + i)[0])  # env i gets seed + i

    rng = np.random.default_rng(0)
    ended = np.zeros(N, bool)
    for _ in range(STEPS):
        actions = rng.uniform(-1, 1, (N, 4)).astype(np.float32)
        obs, rewards, terminated, truncated, info = vec.step(actions)
        assert obs.dtype == np.float64 and rewards.dtype == np.float64 and terminated.dtype == bool
        for i, env in enumerate(singles):
            if ended[i]:  # autoreset step: a new episode, reward 0, info masked out
                np.testing.assert_array_equal(obs[i], env.reset()[0])
                assert rewards[i] == 0 and not terminated[i] and not truncated[i]
                assert not info["_success"][i] and not info["_progress"][i]
            else:
                o, r, te, tr, inf = env.step(actions[i])
                np.testing.assert_array_equal(obs[i], o)
                assert (rewards[i], terminated[i], truncated[i]) == (r, te, tr)
                assert info["_progress"][i] and info["progress"][i] == inf["progress"]
                assert info["success"][i] == inf["success"]
        ended = terminated | truncated
    assert STEPS > EPISODE  # the loop crossed an autoreset


def test_vector_render_and_expert_actions():
    vec = erlvlm.make_vec("drawer-open", num_envs=2, image_size=48, render_mode="rgb_array")
    obs, _ = vec.reset(seed=0)
    frames = vec.render()
    assert len(frames) == 2 and frames[0].shape == (48, 48, 3) and frames[0].dtype == np.uint8
    single = erlvlm.make("drawer-open", image_size=48)
    single.reset(seed=0)
    np.testing.assert_array_equal(frames[0], single.render_frame())
    actions = vec.expert_actions(obs)
    assert actions.shape == (2, 4) and actions.dtype == np.float32
    np.testing.assert_array_equal(actions[0], single.expert_action(obs[0]))


def test_vector_env_errors_and_close():
    with pytest.raises(ValueError, match="num_envs"):
        erlvlm.make_vec("soccer", num_envs=0)
    vec = erlvlm.make_vec("soccer", num_envs=2)
    vec.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="seeds"):
        vec.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError):  # one env's NaN action
        vec.step(np.array([[0, 0, 0, 0], [np.nan, 0, 0, 0]]))
    vec.close()
    vec.close()
    assert vec.closed
    with pytest.raises(RuntimeError):
        vec.step(np.zeros((2, 4)))
