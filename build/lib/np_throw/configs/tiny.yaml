# A few-second run for smoke tests: 8 envs, 2 iterations, small networks, 500 Hz physics.
env:
  sim:
    timestep: 0.002
train:
  num_envs: 8
  horizon: 16
  total_frames: 256
  actor_hidden: [32, 32]
  critic_hidden: [32, 32]
  minibatch_size: 64
  epochs: 2
