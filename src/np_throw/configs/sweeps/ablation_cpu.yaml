# Fig. 5's ablations at the reduced budget one 2-core machine can give: one seed, one alternative
# per design choice, 30 minutes of training each (the recipe needs ~60-120 min to pass 95 %, so
# this compares how fast each variant learns, not where it ends), evaluated on 4096 fresh
# configurations at 1 kHz:
#   python -m np_throw.sweep --grid configs/sweeps/ablation_cpu.yaml --out runs/ablation_cpu
# 7 cells x ~32 min ~ 3 h 45 min; a killed sweep resumes (docs/studies.md). The full grid is
# configs/sweeps/ablation.yaml (11 cells x 3 seeds x 2 h).
config: cpu
seeds: [0]
overrides: [train.max_wall_time_s=1800]
cells:
  baseline: []
  history_5: [env.task.obs_history=5]
  rate_10hz: [env.sim.policy_rate=10]
  jerk_75: [env.robot.jerk_limit=75]
  dof_2: ["env.robot.active_joints=[shoulder_lift, elbow]"]
  action_acceleration: [env.task.action_type=acceleration, env.task.end_when_clear=false,
                        env.task.brake_when_clear=false]
  action_velocity: [env.task.action_type=velocity, env.task.end_when_clear=false, env.task.brake_when_clear=false]
eval: {num_configs: 4096, seed: 0, overrides: []}
resources: {num_cpus: 2, num_gpus: 0}
