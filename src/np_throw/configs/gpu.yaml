# The GPU recipe: configs/cpu.yaml's task and rewards at the paper's scale, physics on MuJoCo
# Warp (pip install -e ".[gpu]"). Figures and the machine they came from: docs/benchmark.md.
# The paper's scale is the defaults (4096 envs x 64 steps, 1000 iterations = 2.62e8 frames, its
# networks and minibatch); what it changes from them, and why:
env:
  sim:
    timestep: 0.002        # s, 500 Hz physics as cpu.yaml (evaluate at 1 kHz)
    backend: warp          # MuJoCo Warp
    device: cuda           # physics on the GPU
  reward:
    crossing: 300.0
    outcome: 200.0
    throw_progress: 100.0
    live_thrown: 0.0
    after_release_only: [velocity_to_target, position_error]
    scale_penalties_by_success: false
    scale_penalties_by_success_rate: true
    joint_vel: -3.0
    joint_acc: -0.01
    jerk: -0.001
  task:
    end_at_rest: true
    brake_when_clear: true
    end_when_clear: true
train:
  device: cuda             # networks, GAE and the PPO update on the GPU
  max_wall_time_s: 1800    # or half an hour, whichever comes first (the paper's budget in frames)
  eval_every: 20
  eval_timestep: 0.001
  init_log_std: -1.0       # as cpu.yaml: initial policy std 0.37
