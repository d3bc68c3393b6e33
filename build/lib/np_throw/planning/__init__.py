"""The robot side of a throw: planning with a trained policy (``python -m np_throw.plan``), the
safety gate, the command stream and its braking tail, the geometry for clearance and end-effector
speed, the object presets, the figure and video of a throw, and the paper's Table III in
simulation (``python -m np_throw.evaluate --table3``)."""
