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
num_eval_episodes: 10         # the paper's E; from the fixed start all ten repeat one episode
eval_learned_return: false    # no render per evaluation step (~0.9 h of a 1M-step run); success and true return stay
save_interval: 10000
image_size: 224
max_episode_steps: 500
# The VLM sees the scene's shadows and lighting, as the authors' renders had them (in sweep-into
# the hole's depth is hard to see without); each step and the reward net stay fast (a full render
# costs ~10x a fast one: docs/PERFORMANCE.md, BM_Render), the ~50 queried frames a session are
# re-rendered from their simulator states.
teacher_render_quality: full
# Frames for the reward model: the reference keeps 200,000 raw 224x224 frames (30 GB; its
# buffer holds 200,000 steps when it learns from images, not num_train_steps). Here the same
# 200,000-step buffer keeps them zstd-compressed against the run's first frame (lossless; the
# fixed camera sees mostly the same scene: ~1-8 KB each, well under 2 GB), so relabelling
# reads frames instead of re-rendering them (store_frames=false keeps only the simulator states,
# 0.7 KB a step, and re-renders at ~6 ms a frame).
replay_capacity: 200000
store_frames: true
compress_frames: true
# The reward CNN's inference in fp32, as the paper. bf16 (auto: where the CPU has AVX512-BF16)
# is about twice as fast but errs by up to 2.7% of the learned reward's spread along expert
# episodes (docs/REWARD.md, "bf16 inference"); reward_infer_precision=auto to take it.
reward_infer_precision: fp32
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
  thresholds: [0.5]
seed: 1
threads: 2
