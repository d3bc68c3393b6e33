# The 2-core CPU recipe (docs/training.md; short of the issue's 95 % goal).
# One command, two hours of training: the paper's reward plus a one-time basket bonus until the
# policy throws, then (train.reward_schedule, at 8.4 M frames) without the live term and with
# velocity-to-target counted only after the release; the networks' inner layers in bfloat16
# (train.matmul_dtype). Run 17 (seed 0, before eval_every and the arm-contact rule,
# env.task.end_on_arm_contact): 37.5 M frames in 120 min, 70.4 % on 4096 configs at 1 kHz, 68.9 %
# under the rule (trained longer, runs 25, 27 and 31, it is the shipped policy: 93.3 %); the
# same recipe in float32 (run 16) gave 40.2 %. Seed 1
# without the rule learned to drop the object onto the arm (run 18); with it (run 19): 22.5 M frames in 80 min,
# 39.3 % at 1 kHz, levelling off like run 16; seed 2 with it (run 20): 31.3 M frames in 120 min,
# 43.8 %, the same flick; seed 0 with the rule flicks too (run 21, 30-min screen), and counting
# position_error only after the release did not help (run 22: 42.7 %). Expect ~44 % after two
# hours; run 17's 70 % came without the rule. Runs 1-25 normalized observations with torchrl's
# VecNormV2 decay 0.9999: statistics over the last ~4 steps, which swing with the episodes' phase
# and collapsed run 25. The default is now whole-run statistics (task.obs_norm_decay 1.0,
# RunningNorm): seed 0 learned the same flick with them, more slowly, in a 30-minute screen
# (run 26), and seed 2 ended its two hours where run 20 did (run 28: 43.8 %).
# env.task.obs_norm_decay=0.9999 gives the old. The collector's log-probabilities disagree with
# the loss's at saturated actions (a KL floor of ~0.01 that pushes the adaptive lr down);
# train.rescore_actions=true makes them agree but trained worse from scratch (run 30, seed 2:
# 35.9 %, the rescored saturated samples spiking the KL), so it stays off.
# Differences from paper.yaml: 500 Hz physics (half the cost of 1 kHz; evaluate at 1 kHz),
# a one-time basket bonus (reward.crossing, not in the paper: without it success collapsed
# while episodes grew, runs 1-2), the reward schedule (the paper's live and velocity-to-target
# terms pay lobbing once the policy throws, runs 3, 10, 13-15), 1024 envs, [256, 256, 128]
# networks (the learner, not the physics, bounds CPU training at the paper's size), bfloat16
# inner layers, otherwise the paper's PPO settings. Training stops at total_frames (what run 17
# reached in two hours here) or after two hours of training, whichever comes first.
env:
  sim:
    timestep: 0.002
  reward:
    crossing: 300.0
train:
  num_envs: 1024
  horizon: 64
  total_frames: 37486592  # 572 iterations: run 17's two hours here
  max_wall_time_s: 7200
  matmul_dtype: bfloat16
  eval_every: 40  # deterministic evaluation on 1024 fixed configurations every 40 iterations
  # (~8 s each, 1.5 % of the time): best.pt is the best of those, progress.csv logs them
  actor_hidden: [256, 256, 128]
  critic_hidden: [256, 256, 128]
  lr: 0.001
  lr_schedule: adaptive
  kl_target: 0.008
  epochs: 5
  minibatch_size: 16384
  clip: 0.2
  critic_coef: 2.0
  gamma: 0.995
  lmbda: 0.95
  seed: 0
  reward_schedule:
    - frames: 8388608  # iteration 128: the policy throws (run 3: 33 % training success)
      set:
        live_thrown: 0.0
        after_release_only: [velocity_to_target]
