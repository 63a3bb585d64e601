# Synthetic teacher for MetaWorld Soccer, standing in for Gemini as the paper measured it
# (appendix F: binary accuracy 0.668 on the expert trajectory, Bad and Good against success,
# n = 2 as in the authors' run). teacher.noise is calibrated so that
#   erlvlm consistency --task soccer --teacher synthetic --config configs/teachers/synthetic_soccer.yaml --trials 10
# reports it (`--calibrate 0.668` prints the value; docs/TEACHERS.md lists the figures).
teacher:
  kind: synthetic
  label_from: progress
  thresholds: []              # n = 2: Bad unless success
  noise: 1.18                   # sd of the image-seeded perception error (progress units)
  success_margin: 0.5
  consistency: 0.5            # half the error variance fixed per image, half drawn per call
  seed: 0
num_ratings: 2
rating_labels: [Bad, Good]
task_description: "place the soccer ball so that it lies inside the goal"
