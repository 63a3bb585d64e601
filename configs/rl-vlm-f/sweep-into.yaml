# The RL-VLM-F baseline on sweep-into as its authors ran it (RL-VLM-F's run.sh; the paper reran it so):
# preference pairs of single frames, 40 pairs every 4,000 steps up to 20,000, on sweep-into.yaml's
# schedule, scene and SAC. Differences that remain: docs/RESULTS.md.
extends: ../sweep-into.yaml
method: rl-vlm-f
# RL-VLM-F's frames (its train_PEBBLE.py): a 480 px render, the central 300 px cut out; the VLM
# and the reward CNN see the same image.
render_size: 480
render_crop: [100, 100, 300]
image_size: 300
# RL-VLM-F's goal sentence: its pairwise prompt reads "The goal is to {task}."
task_description: "minimize the distance between the green cube and the hole"
reward_batch: 40
num_interact: 4000
max_feedback: 20000
reward_train_batch: 64
epochs: 10                    # reward_update=10
least_reward_update: 0        # early stop from the first pass
num_ratings: 3                # unused by preferences; the dataset's scale
rating_labels: [Bad, Average, Good]
teacher:
  thresholds: [0.5]
