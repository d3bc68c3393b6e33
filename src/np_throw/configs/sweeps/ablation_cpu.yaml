# Fig. 5's ablations at the reduced budget one 2-core machine can give: one seed, one alternative
# per design choice, each trained for 5,242,880 frames (80 PPO iterations of the recipe: 20-35
# minutes on 2 cores, the 10 Hz cell twice that since each of its frames is twice the physics;
# about 40 % of what the recipe needs to pass 95 %, so this compares how fast each variant
# learns, not where it ends), evaluated on 4096 fresh configurations at 1 kHz:
#   python -m np_throw.sweep --grid configs/sweeps/ablation_cpu.yaml --out runs/ablation_cpu
# The budget is in frames, not minutes, so cells run on different machines or sessions compare;
# a killed sweep resumes (docs/studies.md). The full grid is configs/sweeps/ablation.yaml
# (11 cells x 3 seeds x 2 h).
config: cpu
seeds: [0]
overrides: [train.total_frames=5242880, train.max_wall_time_s=null]  # frames only, no wall-clock limit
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
