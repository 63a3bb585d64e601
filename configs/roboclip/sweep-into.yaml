# The RoboCLIP baseline on sweep-into (paper section 5, its text-conditioned version): each episode's
# frames, subsampled to the video model's clip length, embedded by S3D (HowTo100M); the dot product
# with the description's embedding is the reward of the episode's last step, 0 elsewhere. On
# sweep-into.yaml's schedule, scene and SAC; no teacher, no queries. The model folder, once:
#   scripts/export_roboclip.py --s3d-dir S3D_HowTo100M --description "robot sweeping the green cube into the hole on the table" \
#       --out models/roboclip-sweep-into
extends: ../sweep-into.yaml
method: roboclip
task_description: "robot sweeping the green cube into the hole on the table"   # the paper's table "Task descriptions for RoboCLIP"
roboclip:
  model_dir: models/roboclip-sweep-into
