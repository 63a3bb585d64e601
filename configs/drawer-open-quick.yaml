# drawer-open, quick: 30,000 steps in about 8 minutes on a busy 2-core machine (synthetic teacher,
# 71x71 frames kept in memory, smaller SAC, shorter episodes, a small budget). The README's first
# command runs it beside its no-feedback control (method=none); measured: docs/RESULTS.md.
# The hand starts where ERL-VLM's fixed start puts it, the drawer anywhere in MetaWorld's range
# (x in [-0.1, 0.1]), so the 5 evaluation episodes are 5 different drawers. From MetaWorld's hand
# start (init=random: 15 cm further back, 5 cm higher) 30,000 steps rated all 400 segments Bad and
# never succeeded (2 seeds, docs/RESULTS.md).
# The task keys repeat configs/drawer-open.yaml (a file extends one base: the quick schedule).
extends: quick.yaml
task: drawer-open
init: random-objects
num_eval_episodes: 5
task_description: "open the drawer"   # ERL-VLM's (vlm_query_metaworld.py)
progress_goal: 0.16           # progress is the drawer opening in m; success ~0.13 and beyond
