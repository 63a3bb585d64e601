# Drawer Open, paper-faithful (1M steps, budget 10,000, K 5,000, N 50, 224x224).
extends: paper.yaml
task: drawer-open
init: fixed
camera: ""
task_description: "open the drawer"   # ERL-VLM's (vlm_query_metaworld.py)
progress_goal: 0.16           # progress is the drawer opening in m; success ~0.13 and beyond
teacher:
  accuracy: 0.65
