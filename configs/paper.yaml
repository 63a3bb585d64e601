# ERL-VLM's MetaWorld schedule and hyper-parameters (paper appendix B, table 3; DESIGN.md).
# The task presets (sweep-into.yaml, drawer-open.yaml, soccer.yaml) extend this file.
method: erl-vlm               # MAE + stratified batches + class weights
num_train_steps: 1000000
num_seed_steps: 1000
num_unsup_steps: 9000         # PEBBLE state-entropy pre-training (k-NN, k = 5)
knn_k: 5
num_interact: 5000            # K: a rating session every K steps
reward_batch: 50              # N: segments rated per session
max_feedback: 10000           # query budget
segment: 1                    # one frame per rated segment
reset_update: 100             # gradient steps after the critic reset
eval_frequency: 10000
num_eval_episodes: 10
save_interval: 10000
image_size: 224
max_episode_steps: 500
# 224x224 frames would take 150 GB per 1M steps: keep the simulator state (~0.6 KB a step)
# and re-render a frame when a session or a relabelling needs it (docs/TRAIN.md).
store_frames: false
sac:
  hidden: 256
  layers: 3
  batch_size: 512
  lr: 0.0003
  init_temperature: 0.1
ensemble_size: 3
reward_lr: 0.0003
reward_train_batch: 512
epochs: 10
reward_acc_stop: 0.97
num_ratings: 3
rating_labels: [Bad, Average, Good]
teacher:
  kind: synthetic             # teacher=gemini / teacher=openai for a VLM
  label_from: progress
  thresholds: [0.5, 0.9]
seed: 1
threads: 2
