# Sweep Into, paper-faithful (1M steps, budget 10,000, K 5,000, N 50, 224x224).
# A task variant is a YAML file like this one: env task, init, camera, description, labels.
extends: paper.yaml
task: sweep-into
init: fixed                   # ERL-VLM's fixed start (init: random = MetaWorld's ranges, seeded)
camera: ""                    # "" = the task's ERL-VLM camera (sweep-into-v2)
task_description: "place the green cube so that it lies on the square hole"   # ERL-VLM's (vlm_query_metaworld.py)
progress_goal: 0.0            # progress is -(cube-to-hole distance): 0 when done
# The authors rate this task on 2 classes (scripts/<task>/run_ERLVLM.sh; the paper's section 5.4:
# n = 2 did best on Sweep Into); Good is a finished task.
num_ratings: 2
rating_labels: [Bad, Good]
teacher:
  thresholds: []              # n = 2: Bad unless success
  accuracy: 0.9               # synthetic stand-in: Gemini's measured accuracy (appendix F)
