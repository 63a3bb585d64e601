# Synthetic teacher for MetaWorld Drawer Open, standing in for Gemini as the paper measured it
# (appendix F: binary accuracy 0.65 on the expert trajectory, Bad and Good against success,
# n = 3 as in the authors' run). teacher.noise is calibrated so that
#   erlvlm consistency --task drawer-open --teacher synthetic --config configs/teachers/synthetic_drawer_open.yaml --trials 10
# reports it (`--calibrate 0.65` prints the value; docs/TEACHERS.md lists the figures).
teacher:
  kind: synthetic
  label_from: progress
  thresholds: [0.5]           # unsolved frames from progress 0.5 on are Average; Good = success
  noise: 2.07                   # sd of the image-seeded perception error (progress units)
  success_margin: 0.5
  consistency: 0.5            # half the error variance fixed per image, half drawn per call
  seed: 0
num_ratings: 3
rating_labels: [Bad, Average, Good]
task_description: "open the drawer"
