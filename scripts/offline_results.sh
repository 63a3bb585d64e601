#!/usr/bin/env bash
# The paper's offline experiment (section 5.3, table 2) on MetaWorld stand-ins of its robot tasks.
# Per task: collect imperfect demonstrations in the simulator, rate their frames with the synthetic
# teacher calibrated as the paper measured Gemini (configs/teachers/synthetic_<task>.yaml), fit
# ERL-VLM's reward model, relabel the demonstrations, then train ERL-VLM-IQL (learned reward),
# sparse-reward IQL and BC over SEEDS seeds, JOBS runs at a time, and print the success table.
# Resumable: a finished stage is skipped, a killed run resumes from its checkpoint.
#   TASKS="drawer-open" SEEDS="1 2 3" STEPS=100000 scripts/offline_results.sh
set -euo pipefail
cd "$(dirname "$0")/.."
ERLVLM=${ERLVLM:-build/apps/erlvlm}
OUT=${OUT:-runs/offline}
TASKS=${TASKS:-"drawer-open sweep-into soccer"}
SEEDS=${SEEDS:-"1 2 3"}
EPISODES=${EPISODES:-50}         # the paper's 50 teleoperated demonstrations per task
STEPS=${STEPS:-100000}           # the paper's IQL steps
IMAGE_SIZE=${IMAGE_SIZE:-71}     # 47 + 24k: the reward CNN reads every pixel
MAX_EPISODE_STEPS=${MAX_EPISODE_STEPS:-200}
RATE_EVERY=${RATE_EVERY:-2}
JOBS=${JOBS:-2}
METHODS="iql-learned iql-sparse bc"

method_args() {
  case $1 in
    iql-learned) echo "algo=iql reward=learned" ;;
    iql-sparse) echo "algo=iql reward=sparse" ;;
    bc) echo "algo=bc" ;;
  esac
}

for task in $TASKS; do
  dir=$OUT/$task
  mkdir -p "$dir"
  [ -f "$dir/demos.hdf5" ] || "$ERLVLM" env collect --task "$task" --episodes "$EPISODES" --seed 0 \
    --out "$dir/demos.hdf5" image_size="$IMAGE_SIZE" max_episode_steps="$MAX_EPISODE_STEPS"
  [ -f "$dir/ratings/ratings.jsonl" ] || "$ERLVLM" offline rate --data "$dir/demos.hdf5" --out "$dir/ratings" --force \
    --teacher synthetic --config "configs/teachers/synthetic_${task//-/_}.yaml" --every "$RATE_EVERY"
  # The paper's robot reward model: the MetaWorld CNN, an ensemble of 3, batch 512, Adam lr 1e-4.
  [ -d "$dir/model" ] || "$ERLVLM" reward fit --data "$dir/ratings" --out "$dir/model" image_size="$IMAGE_SIZE" \
    ensemble_size=3 reward_train_batch=512 reward_lr=1e-4 epochs=30 threads=2
  [ -f "$dir/relabelled.hdf5" ] || "$ERLVLM" offline relabel --data "$dir/demos.hdf5" --model "$dir/model" \
    --out "$dir/relabelled.hdf5" --threads 2
done

# One line per run: a new run, a resume, or nothing when it is finished.
run_lines() {
  for task in $TASKS; do
    for method in $METHODS; do
      for seed in $SEEDS; do
        run=$OUT/$task/runs/$method-seed$seed
        last=$( [ -f "$run/metrics.csv" ] && tail -n 1 "$run/metrics.csv" | cut -d, -f1 || echo 0)
        [ "$last" = "$STEPS" ] && continue
        if [ -f "$run/config.yaml" ]; then
          echo "offline train --quiet --resume $run num_train_steps=$STEPS"
        else
          echo "offline train --quiet --config configs/offline/$task.yaml --data $OUT/$task/relabelled.hdf5 --run-dir $run" \
            "num_train_steps=$STEPS seed=$seed threads=1 $(method_args "$method")"
        fi
      done
    done
  done
}
mkdir -p "$OUT"
run_lines | xargs -d '\n' -P "$JOBS" -I{} sh -c "\"$ERLVLM\" {}"

for task in $TASKS; do
  "$ERLVLM" report "$OUT/$task"/runs/* --out "$OUT/$task/report" >/dev/null
  echo "== $task (final success over seeds; the paper's table 2 is of its real robot tasks)"
  cat "$OUT/$task/report/summary.csv"
done
