# soccer offline: IQL on demonstrations of soccer (erlvlm env collect --task soccer), evaluated in the
# simulator. algo=bc or reward=sparse|env give the paper's baselines (scripts/offline_results.sh).
extends: paper.yaml
task: soccer
