env:
  sim:
    timestep: 0.002
    policy_rate: 20.0
    integrator: implicitfast
    nthread: 0
    slip_speed: 0.01
    switch_period: 0.01
    impratio: 1.0
    noslip_iterations: 0
    cone: elliptic
    solver: newton
    iterations: 100
    tolerance: 1.0e-08
    solref:
    - 0.01
    - 1.5
    solimp:
    - 0.9
    - 0.95
    - 0.001
    contact_gap: 0.003
    device: cpu
    backend: batch
    warp_nconmax: 16
    warp_njmax: 96
    warp_graph: true
  robot:
    active_joints:
    - shoulder_lift
    - elbow
    - wrist_1
    stand_height: 0.88
    stand_size:
    - 0.2
    - 0.2
    base_height: 0.1625
    upper_arm: 0.425
    forearm: 0.3922
    wrist_2_offset: 0.0997
    flange_offset: 0.0996
    link_masses:
    - 3.761
    - 8.058
    - 2.846
    - 1.37
    - 1.3
    - 0.365
    link_radius:
    - 0.06
    - 0.054
    - 0.04
    - 0.04
    armature: 0.1
    stiffness:
    - 21136.47
    - 18552.5
    - 17674.29
    damping:
    - 3653.27
    - 962.81
    - 602.18
    torque_limit:
    - 150.0
    - 150.0
    - 28.0
    q_limit:
    - 6.283185307179586
    - 6.283185307179586
    - 6.283185307179586
    qd_limit: 3.0
    qdd_limit: 40.0
    jerk_limit: 150.0
    home:
    - -0.7853981633974483
    - 1.5707963267948966
    - -0.7853981633974483
    wrist: paper
    effects: []
    actuator_model: null
  tray:
    size:
    - 0.21
    - 0.2
    - 0.01
    mass: 0.4
    offset:
    - 0.105
    - 0.05
    friction: 1.0
  object:
    shape: box
    width:
    - 0.05
    - 0.2
    height:
    - 0.05
    - 0.25
    mass:
    - 0.1
    - 1.0
    mu_s:
    - 0.2
    - 1.0
    mu_k:
    - 0.2
    - 1.0
    depth: null
    mu_s_scale: 1.0
    mu_k_scale: 1.0
    restitution: 0.0
    drag: 0.0
    estimate_noise:
      mass: 0.0
      width: 0.0
      height: 0.0
      mu_s: 0.0
      mu_k: 0.0
  target:
    r:
    - 1.5
    - 3.5
    z:
    - 0.0
    - 2.0
  init:
    center:
    - -0.7853981633974483
    - -0.7853981633974483
    half_range:
    - 0.7853981633974483
    - 0.7853981633974483
  reward:
    live_thrown: 0.0
    position_error: -1.0
    velocity_to_target: 10.0
    success: 100.0
    joint_vel: -3.0
    joint_acc: -0.01
    jerk: -0.001
    crossing: 300.0
    landing: 0.0
    outcome: 200.0
    throw_progress: 100.0
    landing_kernel_a: 1.0
    outcome_kernel_a: 2.0
    kernel_a: 4.0
    scale_penalties_by_success: false
    scale_penalties_by_success_rate: true
    after_release_only:
    - velocity_to_target
    - position_error
    after_decision_only: []
  task:
    horizon: 64
    success_radius: 0.25
    action_type: jerk
    obs_history: 1
    obs_norm_decay: 1.0
    end_on_arm_contact: true
    end_at_rest: true
    rest_speed: 0.05
    rest_acc: 1.0
    brake_when_clear: true
    end_when_clear: true
    clear_steps: 1
    brake_omega: 20.0
    thrown_on_arm: true
train:
  num_envs: 1024
  horizon: 64
  total_frames: 37486592
  max_wall_time_s: 3600.0
  actor_hidden:
  - 256
  - 256
  - 128
  critic_hidden:
  - 256
  - 256
  - 128
  init_log_std: -1.0
  action_dist: normal
  bounds_coef: 0.001
  bounds_soft: 1.1
  lr: 0.001
  lr_schedule: fixed
  lr_end: 0.0001
  kl_target: 0.008
  rescore_actions: false
  lr_min: 1.0e-06
  lr_max: 0.01
  epochs: 5
  minibatch_size: 16384
  clip: 0.2
  critic_coef: 2.0
  critic_lr: 0.001
  critic_max_grad_norm: 1.0
  value_norm: true
  reward_scale: 1.0
  entropy_coef: 0.0
  gamma: 0.995
  lmbda: 0.95
  max_grad_norm: 1.0
  normalize_advantage: true
  seed: 2
  device: cpu
  matmul_dtype: auto
  checkpoint_every: 1
  snapshot_every: 0
  eval_every: 40
  eval_configs: 1024
  eval_seed: 1000000
  eval_timestep: 0.001
  curriculum: null
  curriculum_threshold: 0.8
  curriculum_step: 0.1
  target_focus: 0.0
  target_focus_bins:
  - 4
  - 4
  target_focus_window: 512
  reward_schedule: []
  demos:
    configs: 0
    file: null
    segments: 12
    pop: 32
    iters: 6
    warm_pop: 512
    warm_iters: 12
    warm_std: 0.3
    max_error: 0.3
    pretrain_steps: 300
    pretrain_lr: 0.001
    coef: 1.0
    decay_frames: 5000000
    batch: 4096
  init_from: null
