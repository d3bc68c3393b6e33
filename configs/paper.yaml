# The paper's settings ("Non-Prehensile Throwing: A Reinforcement Learning Perspective").
# Units: m, kg, s, rad. Every field is documented in src/np_throw/config.py.
env:
  sim:
    timestep: 0.001          # s; see docs/timestep_study.md (no step coarser than the 2 kHz
                             # reference meets the 2 %/2 cm goal; 1 kHz: median 3.9 %/3.0 cm)
    policy_rate: 20.0        # Hz (64 steps = 3.2 s)
    integrator: implicitfast
    nthread: 0               # 0: all cores
    slip_speed: 0.01         # m/s; mu_s below, mu_k above
    switch_period: 0.01      # s; the mu_s / mu_k switch updates this often
    cone: elliptic
    solref: [0.01, 1.5]      # object contacts: time constant (s), damping ratio (study)
    solimp: [0.9, 0.95, 0.001]
    contact_gap: 0.003       # m; within this above the tray the object counts as on it
    impratio: 1.0
    device: cpu
  robot:
    active_joints: [shoulder_lift, elbow, wrist_1]
    stand_height: 0.88
    stiffness: [21136.47, 18552.5, 17674.29]   # identified PD gains (authors' release)
    damping: [3653.27, 962.81, 602.18]
    torque_limit: [150.0, 150.0, 28.0]        # N m (UR5e)
    armature: 0.1
    qd_limit: 3.0            # rad/s
    qdd_limit: 40.0          # rad/s^2
    jerk_limit: 150.0        # rad/s^3 (training; 100 for the deployed policy)
    home: [-0.7853981633974483, 1.5707963267948966, -0.7853981633974483]
  tray:
    size: [0.21, 0.20, 0.01]
    mass: 0.4
    offset: [0.105, 0.05]
  object:                    # Table I
    shape: box
    width: [0.05, 0.20]      # full width (m)
    height: [0.05, 0.25]     # full height (m)
    mass: [0.1, 1.0]
    mu_s: [0.2, 1.0]
    mu_k: [0.2, 1.0]
    mu_s_scale: 1.0          # model corrections found by sysid diagnose-throws (1, 1, 0, 0: none)
    mu_k_scale: 1.0
    restitution: 0.0
    drag: 0.0
    estimate_noise: {mass: 0.0, width: 0.0, height: 0.0, mu_s: 0.0, mu_k: 0.0}
  target:
    r: [1.5, 3.5]
    z: [0.0, 2.0]
  init:                      # q1, q3 = -pi/4 +- U(-pi/4, pi/4); q2 = -(q1 + q3)
    center: [-0.7853981633974483, -0.7853981633974483]
    half_range: [0.7853981633974483, 0.7853981633974483]
  reward:
    live_thrown: 10.0
    position_error: -1.0
    velocity_to_target: 10.0
    success: 100.0
    joint_vel: -100.0
    joint_acc: -0.1
    jerk: -0.01
    crossing: 0.0            # not in the paper: one-time basket bonus (0: off)
    landing: 0.0             # not in the paper: one-time bonus at any crossing, wide kernel (0: off)
    landing_kernel_a: 1.0
    kernel_a: 4.0
    scale_penalties_by_success: true
    after_release_only: []   # not in the paper: terms counted only after the release
  task:
    horizon: 64
    success_radius: 0.25
    action_type: jerk
    obs_history: 1
train:                       # the paper's PPO (rl-games) settings
  num_envs: 4096
  horizon: 64
  total_frames: 262144000    # 1000 epochs x 4096 envs x 64 steps
  actor_hidden: [1024, 512, 256, 128, 64]
  critic_hidden: [1024, 512, 256, 128, 64]
  init_log_std: 0.0
  lr: 0.001
  lr_schedule: adaptive
  kl_target: 0.008
  epochs: 5
  minibatch_size: 16384
  clip: 0.2
  critic_coef: 2.0
  reward_scale: 1.0
  entropy_coef: 0.0
  gamma: 0.995
  lmbda: 0.95
  max_grad_norm: 1.0
  normalize_advantage: true
  seed: 0
  device: cpu
