# drawer-open, quick: shows learning in about 15 minutes on a 2-core machine (synthetic teacher,
# 64x64 frames kept in memory, smaller SAC, shorter episodes, a small budget).
# The task keys repeat configs/drawer-open.yaml (a file extends one base: the quick schedule).
extends: quick.yaml
task: drawer-open
task_description: "The drawer is opened."
progress_goal: 0.16           # progress is the drawer opening in m; success ~0.13 and beyond
