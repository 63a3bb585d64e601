# The CLIP score baseline on soccer (paper section 5; RL-VLM-F's implementation, which the paper reused):
# each frame's reward is 2 cos(CLIP(frame), CLIP(description)) - 1, on soccer.yaml's schedule, scene and
# SAC; no teacher, no queries. The model folder (docs/SIMILARITY.md), once:
#   scripts/export_clip.py --description "The soccer ball is in the goal." --out models/clip-soccer
extends: ../soccer.yaml
method: clip-score
# The frames RL-VLM-F scored (its train_PEBBLE.py): a 480 px render resized to 300 px.
render_size: 480
image_size: 300
task_description: "The soccer ball is in the goal."   # the paper's table "Task descriptions for CLIP Score"
clip:
  model_dir: models/clip-soccer
