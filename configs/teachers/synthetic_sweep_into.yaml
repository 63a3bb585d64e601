# Synthetic teacher for MetaWorld Sweep Into, standing in for Gemini as the paper measured it
# (appendix F: binary accuracy 0.90 on the expert trajectory, Bad and Good against success,
# n = 2 as in the authors' run). teacher.noise is calibrated so that
#   erlvlm consistency --task sweep-into --teacher synthetic --config configs/teachers/synthetic_sweep_into.yaml --trials 10
# reports it (`--calibrate 0.90` prints the value; docs/TEACHERS.md lists the figures).
teacher:
  kind: synthetic
  label_from: progress
  thresholds: []              # n = 2: Bad unless success
  noise: 0.43                   # sd of the image-seeded perception error (progress units)
  success_margin: 0.5
  consistency: 0.5            # half the error variance fixed per image, half drawn per call
  seed: 0
num_ratings: 2
rating_labels: [Bad, Good]
task_description: "place the green cube so that it lies on the square hole"
