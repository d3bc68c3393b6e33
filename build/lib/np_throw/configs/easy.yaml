# An easy sub-distribution that trains in minutes: one object (a 10 cm, 0.5 kg box with mu 0.6 / 0.5),
# near low targets, a small start range, 500 Hz physics, small networks, 256 envs, the basket bonus.
# The learning test (tests/test_learning.py) and the start of train.curriculum.
env:
  sim:
    timestep: 0.002
  object:
    width: [0.10, 0.10]
    height: [0.10, 0.10]
    mass: [0.5, 0.5]
    mu_s: [0.6, 0.6]
    mu_k: [0.5, 0.5]
  target:
    r: [1.6, 2.0]
    z: [0.0, 0.4]
  init:
    half_range: [0.2, 0.2]
  reward:
    crossing: 300.0
train:
  num_envs: 256
  total_frames: 1048576
  actor_hidden: [64, 64]
  critic_hidden: [64, 64]
  minibatch_size: 4096
  lr_max: 0.003
