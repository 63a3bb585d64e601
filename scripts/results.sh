#!/usr/bin/env bash
# The evidence behind docs/RESULTS.md (issue 25 §6), as `erlvlm report` summaries per part:
#   methods    the quick presets of sweep-into, drawer-open and soccer x erl-vlm, rbrl, rl-vlm-f,
#              env-reward and the no-feedback control (method=none)
#   ablations  the paper's on sweep-into-quick: no MAE (ce), no stratified batches, label
#              smoothing (ce-ls), n = 2, 3, 4 rating classes
#   noise      erl-vlm against rbrl on drawer-open-quick with the synthetic teacher right 100%,
#              90% and 70% of the time (the claim: MAE makes the reward robust to noisy labels)
#   paper      one paper-preset run per task, PAPER_STEPS steps at 224 px
# Each run is SEEDS seeds (paper: seed 1), JOBS at a time. Resumable: a finished run is skipped,
# a killed one resumes from its checkpoint. EXTRA is added to every run (a smoke test:
# EXTRA="num_train_steps=4000" SEEDS=1 PARTS=methods). DRY_RUN=1 prints the runs' command lines only.
#   PARTS="methods noise" SEEDS="1 2 3 4 5" scripts/results.sh
set -euo pipefail
cd "$(dirname "$0")/.."
ERLVLM=${ERLVLM:-build/apps/erlvlm}
OUT=${OUT:-runs/results}
PARTS=${PARTS:-"methods ablations noise paper"}
SEEDS=${SEEDS:-"1 2 3 4 5"}
JOBS=${JOBS:-2}
PAPER_STEPS=${PAPER_STEPS:-100000}
EXTRA=${EXTRA:-}
DRY_RUN=${DRY_RUN:-}

# One command line per run: new, resumed, or nothing when its metrics reach its num_train_steps.
# Arguments: run directory, report group, config file, overrides.
run_line() {
  local dir=$1 group=$2 config=$3
  shift 3
  if [ -f "$dir/config.yaml" ]; then
    local want last
    want=$(sed -n 's/^num_train_steps: *//p' "$dir/config.yaml")
    last=$(tail -n 1 "$dir/metrics.csv" 2>/dev/null | cut -d, -f1)
    [ "$last" = "$want" ] && return 0
    echo "train --quiet --resume $dir"
  else
    echo "train --quiet --config $config --run-dir $dir report_group=\"$group\" $* $EXTRA"
  fi
}

lines_methods() {
  for task in sweep-into drawer-open soccer; do
    for method in erl-vlm rbrl rl-vlm-f env-reward none; do
      for seed in $SEEDS; do
        run_line "$OUT/methods/$task/$method-s$seed" "$task $method" "configs/$task-quick.yaml" "method=$method seed=$seed"
      done
    done
  done
}

lines_ablations() {
  local c=configs/sweep-into-quick.yaml
  for seed in $SEEDS; do
    local d=$OUT/ablations/sweep-into
    run_line "$d/erl-vlm-s$seed" "erl-vlm (n=3)" $c "seed=$seed"
    run_line "$d/no-mae-s$seed" "no MAE (ce)" $c "reward_loss=ce seed=$seed"
    run_line "$d/no-stratify-s$seed" "no stratified batches" $c "batch_stratify=false seed=$seed"
    run_line "$d/label-smoothing-s$seed" "label smoothing (ce-ls)" $c "reward_loss=ce-ls seed=$seed"
    run_line "$d/n2-s$seed" "n=2" $c "num_ratings=2 rating_labels=[Bad,Good] teacher.thresholds=[] seed=$seed"
    run_line "$d/n4-s$seed" "n=4" $c \
      "num_ratings=4 rating_labels=['Very Bad',Bad,Average,Good] teacher.thresholds=[0.1,0.5] seed=$seed"
  done
}

lines_noise() {
  for acc in 1.0 0.9 0.7; do
    for method in erl-vlm rbrl; do
      for seed in $SEEDS; do
        run_line "$OUT/noise/drawer-open/$method-acc$acc-s$seed" "$method, teacher $acc" configs/drawer-open-quick.yaml \
          "method=$method teacher.accuracy=$acc seed=$seed"
      done
    done
  done
}

lines_paper() {
  for task in sweep-into drawer-open soccer; do
    run_line "$OUT/paper/$task" "$task erl-vlm (paper preset)" "configs/$task.yaml" "num_train_steps=$PAPER_STEPS seed=1"
  done
}

if [ -n "$DRY_RUN" ]; then
  for part in $PARTS; do "lines_$part"; done
  exit 0
fi
mkdir -p "$OUT"
# -d '\n': each line is one command as written (xargs would strip its quotes otherwise).
for part in $PARTS; do "lines_$part"; done | xargs -d '\n' -P "$JOBS" -I{} sh -c "\"$ERLVLM\" {}"

report() {  # folder of runs -> its report and summary
  local dir=$1
  [ -d "$dir" ] || return 0
  "$ERLVLM" report "$dir"/*/ --out "$dir/../$(basename "$dir")-report" >/dev/null
  echo "== $dir"
  cat "$dir/../$(basename "$dir")-report/summary.csv"
}
for part in $PARTS; do
  case $part in
    methods) for task in sweep-into drawer-open soccer; do report "$OUT/methods/$task"; done ;;
    ablations) report "$OUT/ablations/sweep-into" ;;
    noise) report "$OUT/noise/drawer-open" ;;
    paper) [ -d "$OUT/paper" ] && "$ERLVLM" report "$OUT"/paper/*/ --out "$OUT/paper-report" >/dev/null &&
      echo "== $OUT/paper" && cat "$OUT/paper-report/summary.csv" ;;
  esac
done
