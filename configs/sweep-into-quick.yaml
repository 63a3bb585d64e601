# sweep-into, quick: shows learning in about 15 minutes on a 2-core machine (synthetic teacher,
# 64x64 frames kept in memory, smaller SAC, shorter episodes, a small budget).
# The task keys repeat configs/sweep-into.yaml (a file extends one base: the quick schedule).
extends: quick.yaml
task: sweep-into
task_description: "The green cube is in the hole."
progress_goal: 0.0            # progress is -(cube-to-hole distance): 0 when done
