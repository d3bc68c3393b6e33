"""Command-line tools for studying the simulator and training, each ``python -m np_throw.tools.NAME``:

- ``find_throw``: open-loop search of throws (how far the simulated robot can throw at all);
  with ``--configs N`` per sampled configuration, as a CSV that ``evaluate --configs`` reads;
- ``clone_throws``: behaviour cloning of searched throws into a policy checkpoint;
- ``snapshot_study``: success and release time per distance band over a run's snapshots;
- ``kl_sources``: one batch's KL before and after an update, saturated against unsaturated actions;
- ``bench_update``: the PPO update in float32 against bfloat16 inner layers;
- ``profile_train``: where one PPO iteration's time goes;
- ``timestep_study``: the physics step against a fine reference (docs/timestep_study.md);
- ``trace_throw``: one throw of a checkpoint, step by step;
- ``solver_speed``: env steps/s under MuJoCo solver settings, as ratios to the config's own;
- ``ship_checkpoint``: make a trained checkpoint the shipped policy (checkpoints/README.md);
- ``peer_sb3``: Stable-Baselines3's PPO on the same task, budget and evaluation;
- ``bench_sysid``: the wall time of ``sysid diagnose``, with calibrations of the machine's speed.
"""
