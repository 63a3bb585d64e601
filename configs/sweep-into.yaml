# Sweep Into, paper-faithful (1M steps, budget 10,000, K 5,000, N 50, 224x224).
# A task variant is a YAML file like this one: env task, init, camera, description, labels.
extends: paper.yaml
task: sweep-into
init: fixed                   # ERL-VLM's fixed start (init: random = MetaWorld's ranges, seeded)
camera: ""                    # "" = the task's ERL-VLM camera (sweep-into-v2)
task_description: "The green cube is in the hole."
progress_goal: 0.0            # progress is -(cube-to-hole distance): 0 when done
teacher:
  accuracy: 0.9               # synthetic stand-in: Gemini's measured accuracy (appendix F)
