# drawer-open offline: IQL on demonstrations of drawer-open (erlvlm env collect --task drawer-open), evaluated in the
# simulator. algo=bc or reward=sparse|env give the paper's baselines (scripts/offline_results.sh).
extends: paper.yaml
task: drawer-open
