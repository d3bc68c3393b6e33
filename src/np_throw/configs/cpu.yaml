# The 2-core CPU recipe: two hours of training on a laptop-class CPU. Results: docs/results.md.
# What it changes from the paper's settings (the defaults), and why:
env:
  sim:
    timestep: 0.002        # s, 500 Hz physics: half the cost of 1 kHz (evaluate at 1 kHz)
  reward:
    crossing: 300.0        # one-time bonus for entering the basket (not in the paper)
train:
  num_envs: 1024           # what two cores step at a useful rate
  total_frames: 37486592   # 572 iterations of 1024 x 64 frames
  max_wall_time_s: 7200    # or two hours of training, whichever comes first
  eval_every: 40           # deterministic evaluation on 1024 fixed configurations; best.pt is the best
  actor_hidden: [256, 256, 128]   # smaller networks: on a CPU the learner, not the physics, bounds speed
  critic_hidden: [256, 256, 128]
  reward_schedule:         # once the policy throws: no live term, velocity-to-target only after release
    - frames: 8388608      # iteration 128
      set:
        live_thrown: 0.0
        after_release_only: [velocity_to_target]
