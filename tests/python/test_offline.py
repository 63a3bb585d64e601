"""The offline chain end to end on a tiny dataset, through the Python API and the CLI as a user
mixes them: collect -> rate -> fit -> relabel -> train IQL and BC -> kill and resume."""
import os

import h5py
import numpy as np
import pytest

import erlvlm
from conftest import run_cli

PRESET = os.path.join(os.environ.get("ERLVLM_SOURCE_DIR", "."), "configs", "offline", "drawer-open.yaml")
TINY = dict(num_train_steps=200, eval_frequency=100, save_interval=100, num_eval_episodes=1,
            iql__hidden=32, iql__batch_size=64, threads=1)


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    d = tmp_path_factory.mktemp("offline")
    summary = erlvlm.offline.collect("drawer-open", d / "demos.hdf5", episodes=4, seed=1, image_size=48,
                                     max_episode_steps=150)
    assert "4 demos" in summary
    run_cli("offline", "rate", "--data", d / "demos.hdf5", "--out", d / "ratings", "--teacher", "synthetic",
            "--task", "open the drawer", "--every", "2")
    run_cli("reward", "fit", "--data", d / "ratings", "--out", d / "model", "image_size=48", "ensemble_size=2",
            "reward_train_batch=32", "epochs=2", "threads=1", "--quiet")
    relabelled = erlvlm.offline.relabel(d / "demos.hdf5", d / "model", d / "relabelled.hdf5")
    assert relabelled["frames"] > 0
    return d


def test_relabelled_file_holds_the_rewards_in_the_robomimic_layout(chain):
    with h5py.File(chain / "relabelled.hdf5", "r") as f, h5py.File(chain / "demos.hdf5", "r") as original:
        demos = sorted(f["data"].keys(), key=lambda k: int(k.split("_")[1]))
        assert len(demos) == 4
        for name in demos:
            demo = f["data"][name]
            steps = demo.attrs["num_samples"]
            assert demo["rewards_learned"].shape == (steps,) and demo["rewards_sparse"].shape == (steps,)
            assert demo["obs/image"].shape == (steps, 48, 48, 3) and demo["obs/image"].dtype == np.uint8
            np.testing.assert_array_equal(demo["rewards"][()], original["data"][name]["rewards"][()])
            assert "rewards_learned" not in original["data"][name]  # the input is never touched
            # Sparse: 1 at the last step of a successful demo only.
            assert demo["rewards_sparse"][()].sum() == (1.0 if demo.attrs["success"] else 0.0)


def test_iql_and_bc_train_resume_and_evaluate_in_the_simulator(chain):
    iql = erlvlm.offline.train(chain / "relabelled.hdf5", chain / "iql", config=PRESET, progress=False, **TINY)
    assert list(iql["step"]) == [100, 200]
    assert np.all((iql["eval_success"] >= 0) & (iql["eval_success"] <= 1))  # evaluated in drawer-open
    assert np.all(np.isfinite(iql["critic_loss"]))
    bc = erlvlm.offline.train(chain / "relabelled.hdf5", chain / "bc", progress=False, algo="bc", **TINY)
    assert np.all(np.isnan(bc["critic_loss"]))
    # A longer schedule continues the run from its checkpoint, from the CLI.
    run_cli("offline", "train", "--quiet", "--resume", chain / "iql", "num_train_steps=300")
    assert list(erlvlm.read_metrics(chain / "iql")["step"]) == [100, 200, 300]
    with pytest.raises(erlvlm.Error, match="cannot resume"):
        erlvlm.offline.train(chain / "demos.hdf5", chain / "iql", resume=True, progress=False, num_train_steps=400)


def test_bad_input_is_one_clear_error(chain, tmp_path):
    with pytest.raises(erlvlm.Error, match="no such file"):
        erlvlm.offline.train(tmp_path / "absent.hdf5", tmp_path / "run", progress=False)
    with pytest.raises(erlvlm.Error, match="rewards_learned: missing"):
        erlvlm.offline.train(chain / "demos.hdf5", tmp_path / "run", progress=False, **TINY)
    with pytest.raises(erlvlm.Error, match="never touches its input"):
        erlvlm.offline.relabel(chain / "demos.hdf5", chain / "model", chain / "demos.hdf5")

