#!/usr/bin/env bash
# The recipe's measurement (issue "The paper's 99 % in the paper's hour"): for each training seed,
# one run of CONFIG from scratch capped at one hour (train.max_wall_time_s=3600), then its best.pt
# on 4,096 fresh configurations with evaluation seeds 0, 1 and 2 (success per distance and
# elevation band in each summary.json). One process at a time: nothing else should run beside it.
#   bash scripts/recipe_check.sh [CONFIG] [SEEDS...]      (default: cpu 0 1 2)
# Writes OUT/s<seed>/ (the run) and OUT/s<seed>/eval_<e>/ (default OUT=runs/recipe); extra train
# overrides in TRAIN_OVERRIDES (e.g. "train.lr_schedule=fixed"), NUM_CONFIGS for a smaller check.
set -euo pipefail
cd "$(dirname "$0")/.."
config="${1:-cpu}"
shift || true
seeds=("$@")
[ ${#seeds[@]} -gt 0 ] || seeds=(0 1 2)
out="${OUT:-runs/recipe}"
py="${PYTHON:-python}"
mkdir -p "$out"
for s in "${seeds[@]}"; do
  run="$out/s$s"
  # shellcheck disable=SC2086  # TRAIN_OVERRIDES is a list of overrides
  "$py" -m np_throw.train --config "$config" --run-dir "$run" train.seed="$s" train.max_wall_time_s=3600 \
    ${TRAIN_OVERRIDES:-} > "$out/s$s.log" 2>&1
  for e in 0 1 2; do
    "$py" -m np_throw.evaluate --checkpoint "$run/best.pt" --num-configs "${NUM_CONFIGS:-4096}" --seed "$e" --out "$run/eval_$e" \
      >> "$out/s$s.eval.log" 2>&1
  done
  grep -E "^done|^success rate|^by distance" "$out/s$s.log" "$out/s$s.eval.log"
done
