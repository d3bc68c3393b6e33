# The paper's settings ("Non-Prehensile Throwing: A Reinforcement Learning Perspective").
# They are the defaults of the config dataclasses (np_throw.envs.config, np_throw.train_config),
# so this file changes nothing; the other configs list only what they change.
env: {}
train: {}
