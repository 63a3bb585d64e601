# soccer, quick: shows learning in about 15 minutes on a 2-core machine (synthetic teacher,
# 64x64 frames kept in memory, smaller SAC, shorter episodes, a small budget).
# The task keys repeat configs/soccer.yaml (a file extends one base: the quick schedule).
extends: quick.yaml
task: soccer
task_description: "The soccer ball is in the goal."
progress_goal: 0.0            # progress is -(ball-to-goal distance)
