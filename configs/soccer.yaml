# Soccer, paper-faithful (1M steps, budget 10,000, K 5,000, N 50, 224x224).
extends: paper.yaml
task: soccer
init: fixed
camera: ""
task_description: "place the soccer ball so that it lies inside the goal"   # ERL-VLM's (vlm_query_metaworld.py)
progress_goal: 0.0            # progress is -(ball-to-goal distance)
# The authors rate this task on 2 classes (scripts/<task>/run_ERLVLM.sh; the paper's section 5.4:
# n = 2 did best on Sweep Into); Good is a finished task.
num_ratings: 2
rating_labels: [Bad, Good]
teacher:
  thresholds: []              # n = 2: Bad unless success
  accuracy: 0.668
