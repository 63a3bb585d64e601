"""RewardModel from numpy against `erlvlm reward fit / predict` (the same folder format, the
same keys, the same model from the same data), and the LearnedReward wrappers."""
import json
import os
import signal
import threading

import numpy as np
import pytest

import erlvlm
from conftest import rated_images, run_cli, write_png

SIZE = 48
# Enough steps (90 images, up to 10 passes of 6 batches) that every seed tried learns the order.
SETTINGS = dict(image_size=SIZE, ensemble_size=2, epochs=10, reward_train_batch=16, threads=1, seed=4)


@pytest.fixture(scope="module")
def data():
    return rated_images(90, SIZE)


@pytest.fixture(scope="module")
def model(data):
    images, ratings = data
    return erlvlm.RewardModel.fit(images, ratings, num_ratings=3, rating_labels=["Bad", "Average", "Good"], **SETTINGS)


def cli_means(model_dir, paths):
    lines = run_cli("reward", "predict", "--model", model_dir, *paths).strip().splitlines()
    assert lines[0].split(",")[-1] == "mean"
    return np.array([float(line.split(",")[-1]) for line in lines[1:]])


def write_dataset(folder, images, ratings):
    os.makedirs(os.path.join(folder, "images"))
    paths = []
    with open(os.path.join(folder, "ratings.jsonl"), "w") as f:
        for i, (image, rating) in enumerate(zip(images, ratings)):
            rel = f"images/{i:04d}.png"
            write_png(os.path.join(folder, rel), image)
            paths.append(os.path.join(folder, rel))
            f.write(json.dumps({"frames": [rel], "rating": int(rating)}) + "\n")
    with open(os.path.join(folder, "dataset.yaml"), "w") as f:
        f.write("num_ratings: 3\nrating_labels: [Bad, Average, Good]\n")
    return paths


def test_fit_learns_the_ratings_and_predict_gives_float32(model, data):
    images, ratings = data
    rewards = model.predict(images)
    assert rewards.dtype == np.float32 and rewards.shape == (len(images),)
    means = [rewards[ratings == r].mean() for r in range(3)]
    assert means[0] < means[1] < means[2]  # brighter images were rated higher
    assert model.summary["accuracy"] > 0.9
    members = model.predict(images, members=True)
    assert members.shape == (2, len(images))
    np.testing.assert_allclose(members.mean(0), rewards, atol=1e-6)
    assert model.summary["num_ratings"] == 3 and model.summary["rating_labels"] == ["Bad", "Average", "Good"]


def test_round_trip_with_the_cli_model_folder(model, data, tmp_path):
    images, ratings = data
    paths = write_dataset(str(tmp_path / "dataset"), images, ratings)
    ours = str(tmp_path / "python-model")
    model.save(ours)
    assert sorted(os.listdir(ours)) == ["config.yaml", "fit_summary.json", "member_0.pt", "member_1.pt", "model.yaml"]
    # The CLI reads the Python model and rewards the PNGs as Python rewards the arrays.
    np.testing.assert_allclose(cli_means(ours, paths), model.predict(images), atol=2e-6)
    np.testing.assert_array_equal(erlvlm.RewardModel.load(ours).predict(images), model.predict(images))

    # The CLI's fit of the same data with the same keys is the same model.
    theirs = str(tmp_path / "cli-model")
    run_cli("reward", "fit", "--quiet", "--data", tmp_path / "dataset", "--out", theirs,
            *[f"{k}={v}" for k, v in SETTINGS.items()])
    loaded = erlvlm.RewardModel.load(theirs)
    assert (loaded.image_size, loaded.ensemble_size, loaded.net) == (SIZE, 2, "cnn")
    np.testing.assert_allclose(loaded.predict(images), model.predict(images), atol=1e-6)
    assert loaded.summary["passes"] == model.summary["passes"]


def test_save_never_overwrites_what_it_did_not_write(model, tmp_path):
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "mine.txt").write_text("keep")
    with pytest.raises(ValueError, match="not empty"):
        model.save(tmp_path / "notes")
    model.save(tmp_path / "m")
    with pytest.raises(ValueError, match="overwrite"):
        model.save(tmp_path / "m")
    model.save(tmp_path / "m", overwrite=True)


def test_segments_resizing_and_the_mlp_net():
    images, ratings = rated_images(24, 60, seed=1)
    segments = np.stack([images, images[::-1]], axis=1)  # [N, 2, 60, 60, 3]: resized to 48
    model = erlvlm.RewardModel.fit(segments, ratings, **dict(SETTINGS, epochs=1))
    assert model.predict(images).shape == (24,)
    inputs = np.random.default_rng(0).normal(size=(30, 6)).astype(np.float32)
    mlp = erlvlm.RewardModel.fit(inputs, np.arange(30) % 2, num_ratings=2, reward_net="mlp", reward_hidden=16,
                                 reward_layers=1, ensemble_size=1, epochs=1, reward_train_batch=8, threads=1)
    assert mlp.net == "mlp" and mlp.input_dim == 6 and mlp.predict(inputs).shape == (30,)


@pytest.mark.parametrize("call, message", [
    (lambda m, im: erlvlm.RewardModel.fit(im, np.zeros(len(im), int), **SETTINGS), "single class"),
    (lambda m, im: erlvlm.RewardModel.fit(im, np.arange(len(im)) % 4, **SETTINGS), "outside 0..2"),
    (lambda m, im: erlvlm.RewardModel.fit(im[:5], np.arange(6) % 3, **SETTINGS), "ratings"),
    (lambda m, im: erlvlm.RewardModel.fit(im, np.arange(len(im)) % 3, reward_loss="l7"), "reward_loss"),
    (lambda m, im: m.predict(im.astype(np.float32)), "uint8"),
    (lambda m, im: m.predict(im[..., :2]), r"\[N, \.\.\., H, W, 3\]"),
    (lambda m, im: erlvlm.RewardModel.load("/nonexistent/model"), "/nonexistent/model"),
])
def test_bad_input_is_a_value_error(model, data, call, message):
    with pytest.raises(ValueError, match=message):
        call(model, data[0][:12])


def test_learned_reward_is_predict_of_the_rendered_frame(model):
    env = erlvlm.LearnedReward(erlvlm.make("drawer-open", image_size=SIZE), model)
    env.reset(seed=0)
    frames, rewards = [], []
    for _ in range(6):
        _, reward, _, _, info = env.step(env.action_space.sample())
        frame = env.unwrapped.render_frame()
        assert reward == float(model.predict(frame[None])[0])
        assert "env_reward" in info and info["env_reward"] != reward
        frames.append(frame)
        rewards.append(reward)
    np.testing.assert_allclose(model.predict(np.stack(frames)), rewards, atol=1e-5)


def test_learned_reward_of_a_vector_env_rates_the_batch(model, tmp_path):
    model.save(tmp_path / "m")
    vec = erlvlm.LearnedReward(erlvlm.make_vec("drawer-open", num_envs=2, image_size=SIZE, max_episode_steps=3),
                               str(tmp_path / "m"))
    assert isinstance(vec, erlvlm.LearnedRewardVector)
    vec.reset(seed=0)
    for step in range(5):
        _, rewards, _, _, info = vec.step(np.zeros((2, 4)))
        if step == 3:  # the autoreset step after 3-step episodes
            np.testing.assert_array_equal(rewards, 0)
        else:
            np.testing.assert_allclose(rewards, model.predict(vec.unwrapped.render_frames()), atol=1e-5)
        assert info["env_reward"].shape == (2,)
    with pytest.raises(ValueError, match="erlvlm"):
        erlvlm.LearnedReward(_Other(), model)


class _Other:
    unwrapped = None


def test_ctrl_c_stops_a_fit_with_keyboard_interrupt(data):
    images, ratings = data
    threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
    with pytest.raises(KeyboardInterrupt):  # acc_stop 1.0: the 500 passes would all run
        erlvlm.RewardModel.fit(images, ratings, **dict(SETTINGS, epochs=500, reward_acc_stop=1.0))
