# The RoboCLIP baseline on drawer-open (paper section 5, its text-conditioned version): each episode's
# frames, subsampled to the video model's clip length, embedded by S3D (HowTo100M); the dot product
# with the description's embedding is the reward of the episode's last step, 0 elsewhere. On
# drawer-open.yaml's schedule, scene and SAC; no teacher, no queries. The model folder, once:
#   scripts/export_roboclip.py --s3d-dir S3D_HowTo100M --description "robot opening green drawer" \
#       --out models/roboclip-drawer-open
extends: ../drawer-open.yaml
method: roboclip
task_description: "robot opening green drawer"   # the paper's table "Task descriptions for RoboCLIP"
roboclip:
  model_dir: models/roboclip-drawer-open
