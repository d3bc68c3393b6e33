"""Throughput benchmark: the TorchRL env, our gymnasium vector env, raw ``mujoco.batch`` and
a gymnasium SyncVectorEnv of single simulations.

    python -m np_throw.bench [--num-envs 1024] [--steps 16] [--config configs/paper.yaml]
    python -m np_throw.bench --backend warp --device cuda --num-envs 4096   # MuJoCo Warp

All do the same work per env step: ``n_sub`` physics steps of the throwing model for
N simulations with PD control, from the same reset states (sampled objects resting on the
trays), under random normalized jerk: the env through its transforms (with auto-reset),
the same through ``np_throw.envs.gym_api.ThrowVectorEnv`` (numpy in and out, gymnasium's
autoreset), the baselines replaying PD controls of random jerk integrated the same way (one
``Batch.rollout`` call per env step; a Python ``mj_step`` loop per gymnasium env). Raw
physics is measured before and after the env and averaged (the machine's speed drifts).
Prints one line per measurement and, last, one JSON object:
``env_steps_per_s``, ``gym_vector_steps_per_s``, ``raw_physics_steps_per_s`` (in env steps),
``gym_steps_per_s`` (null with ``--gym-steps 0``), ``ratio_vs_raw``, ``ratio_gym_vector_vs_env``, ``ratio_vs_gym``,
``num_envs``, ``timestep``, ``substeps``, ``backend``, ``device``, ``env_physics_steps_per_s``
(env steps x substeps).

With ``--backend warp`` the raw baseline is bare MuJoCo Warp on the same model and states (the
controls copied in and one ``mujoco_warp.step``, or its captured graph, per physics step) and
the two CPU baselines (gymnasium vector env, SyncVectorEnv) are skipped.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import mujoco
import mujoco.batch
import numpy as np
import torch

from np_throw.cli import MAX_ENVS, bounded_int, run_main
from np_throw.envs import ThrowEnv, make_env
from np_throw.envs.config import EnvConfig, load_env_config
from np_throw.envs.physics import CTRL_SPEC
from np_throw.envs.transforms import integrate

RESET_SEED = 1  # every measurement starts from the same sampled reset states
MAX_STEPS = 100_000  # env steps per measurement; more is a typo


def bench_env(cfg: EnvConfig, n: int, steps: int) -> float:
    """Env steps/s of the full transformed env under random actions (with auto-reset)."""
    env = make_env(cfg, num_envs=n, seed=RESET_SEED)
    td = env.reset()
    gen = torch.Generator().manual_seed(0)

    def act(t: torch.Tensor) -> torch.Tensor:
        return t.set("action", 2 * torch.rand(n, env.action_spec.shape[-1], generator=gen) - 1)

    for _ in range(2):  # warm-up
        _, td = env.step_and_maybe_reset(act(td))
    t0 = time.perf_counter()
    for _ in range(steps):
        _, td = env.step_and_maybe_reset(act(td))
    return n * steps / (time.perf_counter() - t0)


def bench_gym_vector(cfg: EnvConfig, n: int, steps: int) -> float | None:
    """Env steps/s of ``ThrowVectorEnv`` (the same batched env, gymnasium's API) under random
    actions; None without gymnasium."""
    try:
        from np_throw.envs.gym_api import ThrowVectorEnv
    except ImportError:
        return None
    venv = ThrowVectorEnv(cfg, num_envs=n, seed=RESET_SEED)
    venv.reset()
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (steps + 2, n, venv.single_action_space.shape[0])).astype(np.float32)
    for a in acts[:2]:  # warm-up
        venv.step(a)
    t0 = time.perf_counter()
    for a in acts[2:]:
        venv.step(a)
    return n * steps / (time.perf_counter() - t0)


def reset_states(cfg: EnvConfig, n: int) -> ThrowEnv:
    """A ThrowEnv after one reset: N sampled objects resting on the trays at sampled joints."""
    env = ThrowEnv(cfg, num_envs=n, seed=RESET_SEED)
    env.reset()
    return env


def random_controls(cfg: EnvConfig, q0: np.ndarray, steps: int, seed: int = 0) -> np.ndarray:
    """PD controls [steps, N, n_sub, 3] of random normalized jerk integrated from q0."""
    g = torch.Generator().manual_seed(seed)
    r = cfg.robot
    q = torch.as_tensor(q0, dtype=torch.float64)
    x = torch.stack([q, torch.zeros_like(q), torch.zeros_like(q)], dim=-2)
    out = []
    for _ in range(steps):
        u = (2 * torch.rand(q.shape, generator=g, dtype=torch.float64) - 1) * r.jerk_limit
        cmd = integrate(x, u, cfg.sim.timestep, cfg.sim.substeps, r.qd_limit, r.qdd_limit)
        x = cmd[:, -1, :3]
        kp, kd = torch.tensor(r.stiffness, dtype=torch.float64), torch.tensor(r.damping, dtype=torch.float64)
        out.append((kp * cmd[:, :, 0] + kd * cmd[:, :, 1]).numpy())
    return np.stack(out)


def bench_raw(cfg: EnvConfig, n: int, steps: int) -> float:
    """Env steps/s of bare ``Batch.rollout`` (one call per env step) on the same model and
    reset states, replaying random-jerk PD controls."""
    sim = reset_states(cfg, n).sim
    ctrl = random_controls(cfg, sim.arm_q.copy(), steps + 1)
    n_sub = cfg.sim.substeps
    sim.batch.rollout(n_sub, control=ctrl[0], control_spec=CTRL_SPEC, record=("qpos",))
    t0 = time.perf_counter()
    for k in range(steps):
        sim.batch.rollout(n_sub, control=ctrl[k + 1], control_spec=CTRL_SPEC, record=("qpos",))
    return n * steps / (time.perf_counter() - t0)


def bench_raw_warp(cfg: EnvConfig, n: int, steps: int) -> float:
    """Env steps/s of bare MuJoCo Warp (``WarpSim.run_controls``) on the same model, reset
    states and random-jerk PD controls."""
    sim = reset_states(cfg, n).sim
    ctrl = torch.as_tensor(random_controls(cfg, sim.arm_q.copy(), steps + 1), dtype=torch.float32,
                           device=sim.device)
    sim.run_controls(ctrl[0])
    t0 = time.perf_counter()
    for k in range(steps):
        sim.run_controls(ctrl[k + 1])
    return n * steps / (time.perf_counter() - t0)


def bench_gym(cfg: EnvConfig, n: int, steps: int) -> float | None:
    """Env steps/s of a gymnasium SyncVectorEnv of single-MjData envs on the same states and
    controls; None without gymnasium (``pip install -e ".[bench]"``)."""
    try:
        import gymnasium as gym
    except ImportError:
        return None

    class SingleThrowEnv(gym.Env):
        """One MjData of the throwing model as a gymnasium env (the baseline only): applies one
        PD control per physics step, n_sub physics steps per env step, as the batched runs do."""

        def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, cfg: EnvConfig):
            self.model, self.data, self.init = model, data, mujoco.MjData(model)
            mujoco.mj_copyData(self.init, model, data)
            self.n_sub = cfg.sim.substeps
            self.observation_space = gym.spaces.Box(-np.inf, np.inf, (model.nq + model.nv,), np.float64)
            self.action_space = gym.spaces.Box(-np.inf, np.inf, (self.n_sub, model.nu), np.float64)

        def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
            super().reset(seed=seed)
            mujoco.mj_copyData(self.data, self.model, self.init)
            return np.concatenate([self.data.qpos, self.data.qvel]), {}

        def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
            d = self.data
            for k in range(self.n_sub):
                d.ctrl[:] = action[k]
                mujoco.mj_step(self.model, d)
            return np.concatenate([d.qpos, d.qvel]), 0.0, False, False, {}

    sim = reset_states(cfg, n).sim
    batch = sim.batch
    ctrl = random_controls(cfg, sim.arm_q.copy(), steps + 1)
    pairs = [(batch.get_model(i), batch.get_data(i)) for i in range(n)]
    venv = gym.vector.SyncVectorEnv([lambda p=p: SingleThrowEnv(p[0], p[1], cfg) for p in pairs])
    venv.reset(seed=0)
    venv.step(ctrl[0])
    t0 = time.perf_counter()
    for k in range(steps):
        venv.step(ctrl[k + 1])
    return n * steps / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> dict:
    """Run the measurements (env, gym vector env, raw physics before and after, gym baseline);
    print them and the JSON summary."""
    p = argparse.ArgumentParser(prog="python -m np_throw.bench",
                                description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--num-envs", type=bounded_int(1, MAX_ENVS), default=1024)
    p.add_argument("--steps", type=bounded_int(1, MAX_STEPS), default=16, help="env steps per measurement")
    p.add_argument("--gym-steps", type=bounded_int(0, MAX_STEPS), default=3,
                   help="env steps for the (slow) gymnasium baseline; 0 skips it")
    p.add_argument("--config", type=Path, default=None)
    p.add_argument("--backend", choices=("batch", "warp"), default=None, help="env.sim.backend (default: the config's)")
    p.add_argument("--device", default=None, help="env.sim.device, e.g. cuda (default: the config's)")
    p.add_argument("overrides", nargs="*", help="env.key=value config overrides")
    args = p.parse_intermixed_args(argv)
    extra = [f"env.sim.{k}={v}" for k, v in (("backend", args.backend), ("device", args.device)) if v is not None]
    cfg = load_env_config(args.config, [*args.overrides, *extra])
    n, warp = args.num_envs, cfg.sim.backend == "warp"
    print(f"N={n}, timestep {cfg.sim.timestep} s, {cfg.sim.substeps} substeps per env step, "
          f"backend {cfg.sim.backend} on {cfg.sim.device}, {torch.get_num_threads()} torch threads")
    raw_of = bench_raw_warp if warp else bench_raw
    raw_before = raw_of(cfg, n, args.steps)
    env = bench_env(cfg, n, args.steps)
    print(f"transformed ThrowEnv  {env:10.0f} env steps/s ({env * cfg.sim.substeps:.0f} physics steps/s)")
    gym_vec = None if warp else bench_gym_vector(cfg, n, args.steps)
    if gym_vec is not None:
        print(f"gymnasium ThrowVectorEnv {gym_vec:7.0f} env steps/s ({gym_vec / env:.2f}x the TorchRL env)")
    raw = 0.5 * (raw_before + raw_of(cfg, n, args.steps))
    print(f"raw {'MuJoCo Warp' if warp else 'mujoco.batch'}      {raw:10.0f} env steps/s "
          f"({raw * cfg.sim.substeps:.0f} physics steps/s; the env is {env / raw:.2f}x of it)")
    gym_rate = bench_gym(cfg, n, args.gym_steps) if args.gym_steps and not warp else None
    if warp:
        print("gymnasium baselines  (skipped with --backend warp: they are CPU baselines)")
    elif not args.gym_steps:
        print("gymnasium SyncVectorEnv  (skipped: --gym-steps 0)")
    elif gym_rate is None:
        print("gymnasium SyncVectorEnv  (not installed: pip install -e \".[bench]\")")
    else:
        print(f"gymnasium SyncVectorEnv {gym_rate:8.0f} env steps/s")
    result = {
        "env_steps_per_s": round(env, 1),
        "gym_vector_steps_per_s": None if gym_vec is None else round(gym_vec, 1),
        "raw_physics_steps_per_s": round(raw, 1),
        "gym_steps_per_s": None if gym_rate is None else round(gym_rate, 1),
        "ratio_vs_raw": round(env / raw, 3),
        "ratio_gym_vector_vs_env": None if gym_vec is None else round(gym_vec / env, 3),
        "ratio_vs_gym": None if gym_rate is None else round(env / gym_rate, 2),
        "num_envs": n,
        "timestep": cfg.sim.timestep,
        "substeps": cfg.sim.substeps,
        "backend": cfg.sim.backend,
        "device": cfg.sim.device,
        "env_physics_steps_per_s": round(env * cfg.sim.substeps, 1),
    }
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    run_main(main)
