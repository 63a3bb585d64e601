# Soccer, paper-faithful (1M steps, budget 10,000, K 5,000, N 50, 224x224).
extends: paper.yaml
task: soccer
init: fixed
camera: ""
task_description: "The soccer ball is in the goal."
progress_goal: 0.0            # progress is -(ball-to-goal distance)
teacher:
  accuracy: 0.668
