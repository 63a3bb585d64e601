# The RL-VLM-F baseline on soccer as its authors ran it (RL-VLM-F's run.sh; the paper reran it so):
# preference pairs of single frames, 40 pairs every 4,000 steps up to 20,000, on soccer.yaml's
# schedule, scene and SAC. Differences that remain: docs/RESULTS.md.
extends: ../soccer.yaml
method: rl-vlm-f
# RL-VLM-F's frames (its train_PEBBLE.py): a 480 px render resized to 300 px, uncropped for
# soccer; the VLM and the reward CNN see the same image.
render_size: 480
image_size: 300
# RL-VLM-F's goal sentence: its pairwise prompt reads "The goal is to {task}."
task_description: "move the soccer ball into the goal"
reward_batch: 40
num_interact: 4000
max_feedback: 20000
reward_train_batch: 64
epochs: 5                     # reward_update=5 and reward_lr=1e-4 for soccer in run.sh
reward_lr: 0.0001
least_reward_update: 0        # early stop from the first pass
num_ratings: 3                # unused by preferences; the dataset's scale
rating_labels: [Bad, Average, Good]
teacher:
  thresholds: [0.5]
