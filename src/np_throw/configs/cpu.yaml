# The 2-core CPU recipe: up to two hours of training on a laptop-class CPU (98-99 % after one).
# Results: docs/results.md.
# What it changes from the paper's settings (the defaults), and why:
env:
  sim:
    timestep: 0.002        # s, 500 Hz physics: half the cost of 1 kHz (evaluate at 1 kHz)
  reward:
    crossing: 300.0        # one-time bonus for entering the basket (not in the paper)
    outcome: 200.0         # one-time grade of every throw by its error, 2 K(error; 2/m) (not in the paper)
    throw_progress: 100.0  # per m the ballistic landing point comes nearer the target, until decided
    live_thrown: 0.0       # no pay for flight time: long lobs are not the task
    after_release_only: [velocity_to_target, position_error]   # the wind-up costs nothing
    scale_penalties_by_success: false   # instead of the paper's batch mean of the success kernel,
    scale_penalties_by_success_rate: true   # the smoothness penalties x the recent success rate:
    joint_vel: -3.0        # per rad/s of arm speed after the release (full weight once it throws)
    joint_acc: -0.01
    jerk: -0.001
  task:
    end_at_rest: true      # after the outcome, the episode runs until the arm is at rest
    brake_when_clear: true # once the object is clear of the tray the arm brakes to rest (not the policy)
    end_when_clear: true   # and the training episode ends there, graded by the ballistic flight
train:
  num_envs: 1024           # what two cores step at a useful rate
  total_frames: 37486592   # 572 iterations of 1024 x 64 frames
  max_wall_time_s: 7200    # or two hours of training, whichever comes first
  lr_schedule: fixed       # Adam at train.lr throughout (the default's KL-adaptive rule ends at 1-2e-4, lower)
  eval_every: 40           # deterministic evaluation on 1024 fixed configurations; best.pt is the best
  eval_timestep: 0.001     # at the evaluation's 1 kHz
  init_log_std: -1.0       # initial policy std 0.37 (the paper's 1.0 buries the throw in noise)
  actor_hidden: [256, 256, 128]   # smaller networks: on a CPU the learner, not the physics, bounds speed
  critic_hidden: [256, 256, 128]
