# Fig. 5's ablations of the design choices, each trained from scratch with configs/cpu.yaml's
# recipe for the same wall-clock budget and evaluated on 4096 fresh configurations at 1 kHz:
#   python -m np_throw.sweep --grid configs/sweeps/ablation.yaml --out runs/ablation [--ray ADDRESS]
# 11 cells x 3 seeds x 2 h = 66 cell-hours of 2 cores: a cluster's job (docs/studies.md); on one
# machine, a reduced budget: append a smaller train.max_wall_time_s to overrides.
# The planar arm has 3 joints (2 / 3 of the paper's 2 / 3 / 6); the acceleration and velocity
# actions cannot brake at the clearance (the braking integrates jerk), so they train without it.
config: cpu
seeds: [0, 1, 2]
overrides: [train.max_wall_time_s=7200]
cells:
  baseline: []
  history_3: [env.task.obs_history=3]
  history_5: [env.task.obs_history=5]
  rate_10hz: [env.sim.policy_rate=10]
  rate_25hz: [env.sim.policy_rate=25]
  rate_40hz: [env.sim.policy_rate=40, env.sim.timestep=0.001]   # 500 Hz has no whole 40 Hz period
  jerk_75: [env.robot.jerk_limit=75]
  jerk_300: [env.robot.jerk_limit=300]
  dof_2: ["env.robot.active_joints=[shoulder_lift, elbow]"]
  action_acceleration: [env.task.action_type=acceleration, env.task.end_when_clear=false,
                        env.task.brake_when_clear=false]
  action_velocity: [env.task.action_type=velocity, env.task.end_when_clear=false, env.task.brake_when_clear=false]
eval: {num_configs: 4096, seed: 0, overrides: []}
resources: {num_cpus: 2, num_gpus: 0}
