# Offline IQL as the paper trained its real-robot policies (appendix E.3, table of IQL settings):
# batch 256, 100,000 steps, lr 1e-4, discount 0.99, Polyak 0.005, advantage weights clipped at 100,
# beta 3, expectile 0.7. Not a preset by itself: the task presets extend it. Differences from the
# paper (state MLPs instead of its transformer policy, no discrete gripper head): docs/RESULTS.md.
algo: iql
reward: learned
num_train_steps: 100000
eval_frequency: 5000
num_eval_episodes: 10
save_interval: 5000
iql:
  batch_size: 256
  lr: 1.0e-4
  discount: 0.99
  target_tau: 0.005
  max_weight: 100
  beta: 3
  expectile: 0.7
  hidden: 256
  layers: 2
