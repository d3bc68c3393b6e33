# Fig. 7's uncertainty-aware policies, fine-tuned from the shipped policy (trained with exact
# friction) for 20 minutes each with the friction estimates off by U(-nu, nu):
#   python -m np_throw.sweep --grid configs/sweeps/uncertainty.yaml --out runs/uncertainty
# then compare them with the shipped policy (docs/studies.md):
#   python -m np_throw.study uncertainty --checkpoint checkpoints/cpu_seed2.pt
#     --checkpoint runs/uncertainty/runs/nu03_s0/best.pt --checkpoint runs/uncertainty/runs/full_s0/best.pt
#     --out runs/uncertainty/study
# "full": nu = 0.8, the width of Table I's friction range.
config: checkpoints/cpu_seed2_config.yaml
seeds: [0]
overrides: [train.init_from=checkpoints/cpu_seed2.pt, train.max_wall_time_s=1200, train.eval_every=16]
cells:
  nu03: [env.object.estimate_noise.mu_s=0.3, env.object.estimate_noise.mu_k=0.3]
  full: [env.object.estimate_noise.mu_s=0.8, env.object.estimate_noise.mu_k=0.8]
eval: {num_configs: 1024, seed: 0, overrides: []}
resources: {num_cpus: 2, num_gpus: 0}
