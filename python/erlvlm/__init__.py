"""erlvlm: reinforcement learning from vision-language-model ratings (ERL-VLM, ICML 2025).

    env = erlvlm.make("drawer-open-v2", init="random", image_size=64, render_mode="rgb_array")
    model = erlvlm.RewardModel.fit(frames, ratings, image_size=64)
    env = erlvlm.LearnedReward(env, model)           # any Gymnasium agent trains on it
    metrics = erlvlm.train("configs/drawer-open-quick.yaml", run_dir="runs/quick")

Errors from bad settings or input are ValueError (erlvlm.Error), others RuntimeError. See
docs/PYTHON.md.
"""
from . import _erlvlm
from ._erlvlm import Error

Error.__module__ = "erlvlm"  # tracebacks say erlvlm.Error
from .envs import ErlvlmEnv, ErlvlmVectorEnv, GYM_IDS, make, make_vec, register_gymnasium_ids
from .reward import LearnedReward, LearnedRewardVector, RewardModel
from .teacher import Answer, Teacher
from .training import read_metrics, train
from . import offline

task_names = _erlvlm.task_names

register_gymnasium_ids()

__all__ = ["Answer", "Error", "ErlvlmEnv", "ErlvlmVectorEnv", "GYM_IDS", "LearnedReward", "LearnedRewardVector",
           "RewardModel", "Teacher", "make", "make_vec", "offline", "read_metrics", "task_names", "train"]
