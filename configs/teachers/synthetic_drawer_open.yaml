# Synthetic teacher for MetaWorld Drawer Open: ratings from ground-truth progress and success, with
# the accuracy the paper measured for Gemini on this task (appendix F: 0.65). Note that
# teacher.accuracy is P(answer = true class) over all classes, while the paper's figure counts
# only Bad and Good answers against success; see docs/TEACHERS.md.
teacher:
  kind: synthetic
  label_from: progress
  thresholds: [0.5, 0.9]      # progress cut points of Average and Good; success is always Good
  accuracy: 0.65
  seed: 0
num_ratings: 3
rating_labels: [Bad, Average, Good]
task_description: "open the drawer"
