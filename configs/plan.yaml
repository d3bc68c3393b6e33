# Planning, the safety gate and deployment (python -m np_throw.plan / np_throw.deploy).
# Every field is documented in np_throw.config (PlanConfig, SafetyConfig, DeployConfig).
plan:
  candidates: 64            # random level-tray initial configurations (the paper evaluates 64)
  seed: 0
  rate: 500.0               # Hz, exported command stream (UR5e RTDE maximum)
  sim_timestep: 0.001       # s, physics step of the predicted throw (null: the checkpoint's)
  motion_threshold: 0.001   # rad/s, throw time starts at the first joint speed above this
  brake_omega: 8.0          # 1/s, braking law after the policy's 64 steps
  brake_time: 2.0           # s, longest braking tail
  rest_speed: 0.001         # rad/s, the tail ends below this
  ur_offset: [0.0, 0.0, 3.141592653589793]        # UR angle - sim angle: shoulder, elbow, wrist_1
  ur_held: [0.0, -1.5707963267948966, 3.141592653589793]  # base pan, wrist_2, wrist_3 (rad)
  clearance_pairs: [tray, object, upper_arm_geom, forearm_geom, wrist_1_geom, wrist_2_geom]
  safety:
    q_limit: [6.283185307179586, 6.283185307179586, 6.283185307179586,
              6.283185307179586, 6.283185307179586, 6.283185307179586]   # rad, UR5e +-360 deg
    qd_limit: 3.0           # rad/s
    qdd_limit: 40.0         # rad/s^2
    ee_speed_limit: 5.0     # m/s (the paper's hardware limit)
    min_clearance: 0.0      # m, to the stand and the floor
    require_success: true   # plan --force lifts this one
    tolerance: 1.0e-6
    end_speed: 0.01         # rad/s, the stream must end at rest
deploy:
  rate: 500.0               # Hz
  speedj_acceleration: 40.0 # rad/s^2
  start_speed: 0.3          # rad/s, moveJ to the start pose
  start_acceleration: 0.5   # rad/s^2
  start_tolerance: 0.01     # rad
  stop_deceleration: 10.0   # rad/s^2, speedStop
  max_tracking_error: 0.2   # rad
  max_late: 0.01            # s
  derived_accel_slack: 0.01 # relative, acceleration check of a CSV trajectory (finite differences)
