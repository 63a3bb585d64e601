# The CLIP score baseline on drawer-open (paper section 5; RL-VLM-F's implementation, which the paper reused):
# each frame's reward is 2 cos(CLIP(frame), CLIP(description)) - 1, on drawer-open.yaml's schedule, scene and
# SAC; no teacher, no queries. The model folder (docs/SIMILARITY.md), once:
#   scripts/export_clip.py --description "The drawer is opened." --out models/clip-drawer-open
extends: ../drawer-open.yaml
method: clip-score
# The frames RL-VLM-F scored (its train_PEBBLE.py): a 480 px render, the central 300 px.
render_size: 480
render_crop: [100, 100, 300]
image_size: 300
task_description: "The drawer is opened."   # the paper's table "Task descriptions for CLIP Score"
clip:
  model_dir: models/clip-drawer-open
