"""erlvlm.train: the CLI's loop in-process on tiny settings (those of tests/train's `tiny`),
its metrics as numpy arrays, resume, Ctrl-C, bad input."""
import os
import signal
import threading

import numpy as np
import pytest

import erlvlm

TINY = dict(task="sweep-into", task_description="push the green cube into the hole", image_size=48,
            max_episode_steps=50, num_train_steps=300, num_seed_steps=60, num_unsup_steps=60, num_interact=60,
            reward_batch=10, max_feedback=24, eval_frequency=100, num_eval_episodes=1, save_interval=100,
            reset_update=5, sac__hidden=32, sac__layers=2, sac__batch_size=32, ensemble_size=2,
            reward_train_batch=16, epochs=2, teacher__thresholds=[0.2, 0.6], seed=3, threads=1)
PRESET = os.path.join(os.environ.get("ERLVLM_SOURCE_DIR", "."), "configs", "quick.yaml")


def test_train_returns_the_runs_metrics_and_resumes(tmp_path):
    run = tmp_path / "run"
    metrics = erlvlm.train(PRESET, run_dir=run, progress=False, **TINY)
    np.testing.assert_array_equal(metrics["step"], [100, 200, 300])
    assert metrics["queries_spent"][-1] == 24 and metrics["step"].dtype == np.float64
    for name in ("config.yaml", "metrics.csv", "ratings.jsonl", "checkpoints/latest/state.json"):
        assert (run / name).exists(), name
    assert erlvlm.read_metrics(run).keys() == metrics.keys()
    longer = erlvlm.train(run_dir=run, resume=True, progress=False, num_train_steps=400)
    np.testing.assert_array_equal(longer["step"], [100, 200, 300, 400])
    with pytest.raises(ValueError, match="run"):  # a fresh run refuses a folder that holds one
        erlvlm.train(PRESET, run_dir=run, progress=False, **TINY)


@pytest.mark.parametrize("kwargs, message", [
    (dict(method="dpo"), "method"),
    (dict(num_train_steps="many"), "num_train_steps"),
    (dict(no_such_key=1), "no_such_key"),
])
def test_bad_settings_are_value_errors_before_any_work(tmp_path, kwargs, message):
    with pytest.raises(ValueError, match=message):
        erlvlm.train(PRESET, run_dir=tmp_path / "run", progress=False, **dict(TINY, **kwargs))
    assert not (tmp_path / "run" / "metrics.csv").exists()


def test_missing_config_and_resume_without_run_are_value_errors(tmp_path):
    with pytest.raises(ValueError, match="config"):
        erlvlm.train(run_dir=tmp_path / "a")
    with pytest.raises(ValueError):
        erlvlm.train(run_dir=tmp_path / "absent", resume=True)


def test_ctrl_c_stops_with_a_checkpoint_that_resumes(tmp_path):
    run = tmp_path / "run"
    # SIGINT once the first checkpoint (step 100) is written.
    def interrupt():
        while not (run / "checkpoints" / "latest" / "state.json").exists():
            threading.Event().wait(0.05)
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=interrupt, daemon=True).start()
    with pytest.raises(KeyboardInterrupt):
        erlvlm.train(PRESET, run_dir=run, progress=False, **dict(TINY, num_train_steps=5000))
    metrics = erlvlm.train(run_dir=run, resume=True, progress=False, num_train_steps=400)
    assert metrics["step"][-1] == 400
