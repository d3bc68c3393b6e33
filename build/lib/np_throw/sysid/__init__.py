"""System identification and sim-to-real diagnosis: ``python -m np_throw.sysid``.

- ``excite``: minimum-jerk cyclic excitation trajectories (500 Hz command streams), and with
  ``--simulate`` synthetic "measured" logs in the hardware layout;
- ``fit``: the paper's actuator identification (stiffness and damping per joint);
- ``diagnose``: where simulation and measured data disagree, which effect of the library
  (``np_throw.envs.effects``) is missing, the augmented model and the gap before and after;
- ``diagnose-throws``: the same for the object (friction, restitution, air drag).

See docs/sysid.md.
"""
