# sweep-into offline: IQL on demonstrations of sweep-into (erlvlm env collect --task sweep-into), evaluated in the
# simulator. algo=bc or reward=sparse|env give the paper's baselines (scripts/offline_results.sh).
extends: paper.yaml
task: sweep-into
