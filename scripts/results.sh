#!/usr/bin/env bash
# The evidence behind docs/RESULTS.md (issue 25 §6), as `erlvlm report` summaries per part:
#   methods    the quick presets of sweep-into, drawer-open and soccer x erl-vlm, rbrl, rl-vlm-f,
#              env-reward and the no-feedback control (method=none)
#   ablations  the paper's on sweep-into-quick: no MAE (ce), no stratified batches, label
#              smoothing (ce-ls), n = 2, 3, 4 rating classes
#   noise      erl-vlm against rbrl on drawer-open-quick with the synthetic teacher right 100%,
#              90% and 70% of the time (the claim: MAE makes the reward robust to noisy labels)
#   paper      one paper-preset run per task, PAPER_STEPS steps at 224 px
#   similarity clip-score and roboclip on the quick presets, for each task whose model folder
#              MODELS/clip-<task> or MODELS/roboclip-<task> exists (docs/SIMILARITY.md)
# Each part is an `erlvlm sweep` (docs/SWEEPS.md) of SEEDS seeds (paper: seed 1), JOBS runs at a
# time; methods and similarity run on TASKS (default all three). Resumable: a finished run is
# skipped, a killed one resumes from its checkpoint. EXTRA (key=value ...) is added to every run
# (a smoke test: EXTRA="num_train_steps=4000" SEEDS=1 PARTS=methods). DRY_RUN=1 prints the
# runs' command lines only.
#   PARTS="methods noise" SEEDS="1 2 3 4 5" scripts/results.sh
#   PARTS=methods TASKS=drawer-open SEEDS="1 2 3" scripts/results.sh
set -euo pipefail
cd "$(dirname "$0")/.."
ERLVLM=${ERLVLM:-build/apps/erlvlm}
OUT=${OUT:-runs/results}
PARTS=${PARTS:-"methods ablations noise paper similarity"}
TASKS=${TASKS:-"sweep-into drawer-open soccer"}
MODELS=${MODELS:-models}
SEEDS=${SEEDS:-"1 2 3 4 5"}
JOBS=${JOBS:-2}
PAPER_STEPS=${PAPER_STEPS:-100000}
EXTRA=${EXTRA:-}
DRY_RUN=${DRY_RUN:-}

read -ra seed_list <<< "$SEEDS"
read -ra extra <<< "$EXTRA"  # key=value words
seeds="[$(IFS=,; echo "${seed_list[*]}")]"
grids=$OUT/grids
[ -n "$DRY_RUN" ] && grids=$(mktemp -d)  # a dry run writes nothing under OUT
mkdir -p "$grids"
failed=0

# Runs a grid (read from stdin) as the sweep OUT/NAME, then reports it. Argument: NAME.
sweep() {
  local name=$1 grid=$grids/${1//\//-}.yaml
  cat > "$grid"
  if [ -n "$DRY_RUN" ]; then
    "$ERLVLM" sweep --grid "$grid" --out "$OUT/$name" --jobs "$JOBS" --dry-run "${extra[@]}"
    return 0
  fi
  "$ERLVLM" sweep --grid "$grid" --out "$OUT/$name" --jobs "$JOBS" "${extra[@]}" || failed=1
  "$ERLVLM" report "$OUT/$name" --out "$OUT/$name-report" >/dev/null || return 0
  echo "== $OUT/$name"
  cat "$OUT/$name-report/summary.csv"
}

part_methods() {
  for task in $TASKS; do
    sweep "methods/$task" <<EOF
preset: configs/$task-quick.yaml
grid:
  method: [erl-vlm, rbrl, rl-vlm-f, env-reward, none]
  seed: $seeds
EOF
  done
}

part_ablations() {
  sweep ablations/sweep-into <<EOF
preset: configs/sweep-into-quick.yaml
grid:
  variant:
    - {name: erl-vlm, report_group: "erl-vlm (n=3)"}
    - {name: no-mae, reward_loss: ce, report_group: "no MAE (ce)"}
    - {name: no-stratify, batch_stratify: false, report_group: "no stratified batches"}
    - {name: label-smoothing, reward_loss: ce-ls, report_group: "label smoothing (ce-ls)"}
    - {name: n2, num_ratings: 2, rating_labels: [Bad, Good], teacher.thresholds: [], report_group: "n=2"}
    - {name: n4, num_ratings: 4, rating_labels: ['Very Bad', Bad, Average, Good], teacher.thresholds: [0.1, 0.5],
       report_group: "n=4"}
  seed: $seeds
EOF
}

part_noise() {
  local variants=""
  for acc in 1.0 0.9 0.7; do
    for method in erl-vlm rbrl; do
      variants+="    - {name: $method-acc$acc, method: $method, teacher.accuracy: $acc, report_group: \"$method, teacher $acc\"}
"
    done
  done
  sweep noise/drawer-open <<EOF
preset: configs/drawer-open-quick.yaml
grid:
  variant:
$variants  seed: $seeds
EOF
}

part_paper() {
  sweep paper <<EOF
preset: [configs/sweep-into.yaml, configs/drawer-open.yaml, configs/soccer.yaml]
set: {num_train_steps: $PAPER_STEPS, seed: 1}
EOF
}

# The paper's descriptions from the method's preset; the score as defined (reward_normalize=none).
part_similarity() {
  for task in $TASKS; do
    for method in clip-score roboclip; do
      local key=${method%-score} dir description
      dir=$MODELS/${method%-score}-$task
      if [ ! -f "$dir/model.yaml" ]; then
        echo "results.sh: no $dir/model.yaml: $method on $task skipped (docs/SIMILARITY.md)" >&2
        continue
      fi
      description=$(sed -n 's/^task_description: *\("[^"]*"\).*/\1/p' "configs/$method/$task.yaml")
      sweep "similarity/$task-$method" <<EOF
preset: configs/$task-quick.yaml
grid:
  seed: $seeds
set: {method: $method, $key.model_dir: $(realpath "$dir"), task_description: $description, reward_normalize: none}
EOF
    done
  done
}

for part in $PARTS; do "part_$part"; done
[ -n "$DRY_RUN" ] && rm -rf "$grids"
exit $failed
