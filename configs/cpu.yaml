# The 2-core CPU recipe, stage 1 of 3 (run 3 of docs/training.md; far from the issue's 95 % goal).
# The shipped policy (run 15, 40.6 %) resumes this run at 12.6 M frames with
# env.reward.live_thrown=0 (to 22.0 M), then also with env.reward.after_release_only=[velocity_to_target]
# (to 34.6 M, two hours in all); docs/training.md has the commands.
# Differences from paper.yaml: 500 Hz physics (half the cost of 1 kHz; evaluate at 1 kHz),
# a one-time basket bonus (reward.crossing, not in the paper: without it success collapsed
# while episodes grew, runs 1-2), 1024 envs, [256, 256, 128] networks (the learner, not the
# physics, bounds CPU training at the paper's size), otherwise the paper's PPO settings.
env:
  sim:
    timestep: 0.002
  reward:
    crossing: 300.0
train:
  num_envs: 1024
  horizon: 64
  total_frames: 30000000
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
