# soccer, quick: 30,000 steps in about 10-18 minutes on a busy 2-core machine (synthetic teacher,
# 71x71 frames kept in memory, smaller SAC, shorter episodes, a small budget). It shows the
# reward being learned (erlvlm report: expert_reward.png); measured policy success: docs/TRAIN.md.
# The task keys repeat configs/soccer.yaml (a file extends one base: the quick schedule).
extends: quick.yaml
task: soccer
task_description: "place the soccer ball so that it lies inside the goal"   # ERL-VLM's (vlm_query_metaworld.py)
progress_goal: 0.0            # progress is -(ball-to-goal distance)
