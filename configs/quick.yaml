# The quick schedule shared by the *-quick presets (not a preset by itself: it names no task).
method: erl-vlm
num_train_steps: 30000
num_seed_steps: 1000
num_unsup_steps: 2000
num_interact: 2000
reward_batch: 30
max_feedback: 400
segment: 1
reset_update: 50
eval_frequency: 2000
num_eval_episodes: 1          # from the fixed start the deterministic policy repeats one episode: 5 gave the
                              # same metrics in 5x the evaluation time; with random starts give more
save_interval: 2000
image_size: 71                # 47 + 24k: the reward CNN reads every pixel (docs/REWARD.md)
max_episode_steps: 200
store_frames: true            # 71x71x3 = 15 KB a step
# Not in the paper: the learned reward's range collapsed to ~0.003 along an expert episode in a
# 30k-step run (the rating model sees min-max normalised returns only), too little signal for SAC
# next to its entropy bonus; standardising it over the buffer made drawer-open succeed by 4k steps.
reward_normalize: buffer
sac:
  hidden: 128
  layers: 2
  batch_size: 256
ensemble_size: 3
reward_train_batch: 128
epochs: 10
num_ratings: 3
rating_labels: [Bad, Average, Good]
teacher:
  kind: synthetic
  label_from: progress
  thresholds: [0.1]           # a low cut point: early, small progress already earns Average; Good = success
  accuracy: 1.0
seed: 1
threads: 1                    # measured: 2 threads made batch-1 reward inference 3.5x slower on a busy 2-core VM
