# The RoboCLIP baseline on soccer (paper section 5, its text-conditioned version): each episode's
# frames, subsampled to the video model's clip length, embedded by S3D (HowTo100M); the dot product
# with the description's embedding is the reward of the episode's last step, 0 elsewhere. On
# soccer.yaml's schedule, scene and SAC; no teacher, no queries. The model folder, once:
#   scripts/export_roboclip.py --s3d-dir S3D_HowTo100M --description "robot pushing the soccer ball into the goal" \
#       --out models/roboclip-soccer
extends: ../soccer.yaml
method: roboclip
task_description: "robot pushing the soccer ball into the goal"   # the paper's table "Task descriptions for RoboCLIP"
roboclip:
  model_dir: models/roboclip-soccer
