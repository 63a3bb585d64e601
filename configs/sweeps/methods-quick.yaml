# erlvlm sweep --grid configs/sweeps/methods-quick.yaml --out runs/methods-quick --jobs 2
# ERL-VLM against RBRL and the task's own reward on sweep-into, three seeds: 9 runs, named like
# sweep-into-quick__method=rbrl__seed=2. Then: erlvlm sweep status runs/methods-quick;
# erlvlm report runs/methods-quick (one curve and band per method). docs/SWEEPS.md.
preset: configs/sweep-into-quick.yaml    # or a list: [configs/sweep-into-quick.yaml, configs/drawer-open-quick.yaml]
grid:                                    # crossed; the last key varies fastest
  method: [erl-vlm, rbrl, env-reward]
  seed: [1, 2, 3]
set:                                     # every run
  num_train_steps: 30000
