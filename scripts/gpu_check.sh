#!/usr/bin/env bash
# The GPU check (issue "GPU physics: MuJoCo Warp"): on a machine with one CUDA GPU, in <= 8 min:
#   1. np_throw.bench --backend warp --device cuda at 4,096 and 16,384 envs (env and raw MuJoCo Warp);
#   2. configs/gpu.yaml training with a wall-clock cap (GPU_TRAIN_S, default 240 s);
#   3. evaluation of its policy on 4,096 fresh configurations.
# Writes everything under OUT (default runs/gpu_check) and prints one JSON summary line last.
# Set up first: pip install torch (a CUDA build) && pip install -e ".[gpu]"
set -euo pipefail
cd "$(dirname "$0")/.."
out="${OUT:-runs/gpu_check}"
train_s="${GPU_TRAIN_S:-240}"
mkdir -p "$out"
export WARP_CACHE_PATH="${WARP_CACHE_PATH:-$PWD/.cache/warp}"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$out/gpu.txt"
python -c "import torch, mujoco, warp, mujoco_warp; print('torch', torch.__version__, 'mujoco', mujoco.__version__, \
'warp', warp.__version__, 'cuda', torch.cuda.is_available())" | tee "$out/versions.txt"
for n in 4096 16384; do
  python -m np_throw.bench --backend warp --device cuda --num-envs "$n" --steps 16 --gym-steps 0 \
    | tee "$out/bench_$n.log"
done
python -m np_throw.train --config configs/gpu.yaml --run-dir "$out/train" train.max_wall_time_s="$train_s" \
  | tee "$out/train.log"
python -m np_throw.evaluate --checkpoint "$out/train/best.pt" --num-configs 4096 --seed 0 --out "$out/eval" \
  | tee "$out/eval.log"
python - "$out" <<'PY'
import json, sys
from pathlib import Path
out = Path(sys.argv[1])
bench = {n: json.loads((out / f"bench_{n}.log").read_text().strip().splitlines()[-1]) for n in (4096, 16384)}
progress = (out / "train" / "progress.csv").read_text().strip().splitlines()
header, last = progress[0].split(","), progress[-1].split(",")
row = dict(zip(header, last))
summary = json.loads((out / "eval" / "summary.json").read_text())
print(json.dumps({"env_frames_per_s": {n: b["env_steps_per_s"] for n, b in bench.items()},
                  "env_vs_raw": {n: b["ratio_vs_raw"] for n, b in bench.items()},
                  "train_frames": row.get("frames"), "train_wall_time_s": row.get("wall_time_s"),
                  "eval_success_4096": summary["success_rate"]}))
PY
