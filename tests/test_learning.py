"""A learning test that can fail: PPO on an easy sub-distribution must learn to throw.

configs/easy.yaml: one object (10 cm, 0.5 kg box), targets 1.6-2.0 m away and 0-0.4 m high,
a small start range, 256 envs, [64, 64] networks. Measured on this 2-core machine: training
success 0.9 after ~590k frames, 0.99 after ~790k (about 3 minutes); the deterministic policy
after 1M frames succeeded on 512 of 512 fresh configurations. The test trains 786,432 frames
and requires 80 % deterministic success on 256 fresh configurations of the same distribution.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FRAMES = 786_432
REQUIRED = 0.8


def test_ppo_learns_the_easy_throw(tmp_path: Path) -> None:
    run = tmp_path / "easy"
    subprocess.run([sys.executable, "-m", "np_throw.train", "--config", "configs/easy.yaml", "--run-dir", str(run),
                    f"train.total_frames={FRAMES}"], check=True, capture_output=True, text=True, cwd=ROOT,
                   timeout=900)
    subprocess.run([sys.executable, "-m", "np_throw.evaluate", "--checkpoint", str(run / "latest.pt"),
                    "--num-configs", "256", "--seed", "123", "--out", str(tmp_path / "eval")],
                   check=True, capture_output=True, text=True, cwd=ROOT, timeout=300)
    summary = json.loads((tmp_path / "eval" / "summary.json").read_text())
    assert summary["num_configs"] == 256
    assert summary["success_rate"] >= REQUIRED, summary
