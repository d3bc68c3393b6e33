"""Demonstrations: open-loop throws searched per configuration, recorded as the policy sees them,
and the imitation loss that pulls the actor's mean towards them.

The search is a batched cross-entropy search over piecewise-constant jerk profiles
(``np_throw.envs.scripted``): each configuration gets ``pop`` candidate profiles per
generation, all simulated in one ``mujoco.batch`` env, scored by the crossing error (a throw
that never crosses scores ``MISS_ERROR``) and a penalty on end-effector speed above
``SPEED_LIMIT``. ``np_throw.tools.find_throw`` is its command line; ``np_throw.train`` runs it
at the start of a run with ``train.demos`` (docs/training.md).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import pandas as pd
import torch
from tensordict import TensorDictBase
from torchrl.envs import TransformedEnv
from torchrl.envs.transforms import VecNormV2

from np_throw.envs import CRITIC_OBS_KEYS, POLICY_KEYS, make_env
from np_throw.envs.config import EnvConfig
from np_throw.envs.scripted import BRAKE_STEPS, SEGMENT_STEPS, run_profile
from np_throw.rollout import CONFIG_COLUMNS, config_init, read_configs, sample_table

SPEED_LIMIT = 5.0  # m/s, end-effector speed above which a throw is penalized
SPEED_PENALTY = 2.0  # m per m/s above SPEED_LIMIT
MISS_ERROR = 5.0  # m, the per-configuration error of a throw that never crosses
INIT_STD = 0.7  # initial CEM std of the normalized jerk per segment
MIN_STD = 0.05  # added to the elite std so that the search does not collapse

# score_fn: [N, S, J] profiles -> (score [N], extras {name: [N]})
ScoreFn = Callable[[torch.Tensor], tuple[torch.Tensor, dict[str, torch.Tensor]]]


def cem(score_fn: ScoreFn, blocks: int, pop: int, segments: int, iters: int, gen: torch.Generator,
        joints: int = 3, label: Callable[[torch.Tensor, dict[str, torch.Tensor]], str] | None = None,
        init: torch.Tensor | None = None, init_std: float = INIT_STD,
        ) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
    """``blocks`` independent cross-entropy searches of ``pop`` profiles each, scored together;
    the best profile so far is kept in every generation. They start from the mean ``init``
    ([S, J], shared; None: zeros) with std ``init_std``.

    Returns the best profile [B, S, J], its score [B] and its extras {name: [B]}; ``label``
    formats a progress line from the best scores and extras after each generation."""
    mean = torch.zeros(blocks, segments, joints) if init is None else init.expand(blocks, segments, joints).clone()
    std = torch.full((blocks, segments, joints), init_std)
    n_elite = max(2, pop // 8)
    best = torch.zeros(blocks, segments, joints)
    best_score = torch.full((blocks,), -float("inf"))
    best_extra: dict[str, torch.Tensor] = {}
    rows = torch.arange(blocks)
    for it in range(iters):
        cand = (mean[:, None] + std[:, None] * torch.randn(blocks, pop, segments, joints, generator=gen)).clamp(-1, 1)
        if it > 0:
            cand[:, 0] = best
        score, extra = score_fn(cand.reshape(blocks * pop, segments, joints))
        score = score.view(blocks, pop)
        elite = score.topk(n_elite, dim=1).indices
        chosen = cand[rows[:, None], elite]
        mean, std = chosen.mean(1), chosen.std(1) + MIN_STD
        i = score.argmax(1)
        top = score[rows, i]
        better = top > best_score
        best[better] = cand[rows, i][better]
        best_score = torch.where(better, top, best_score)
        for k, v in extra.items():
            v = v.view(blocks, pop)[rows, i]
            best_extra[k] = torch.where(better, v, best_extra[k]) if k in best_extra else v
        if label is not None:
            print(f"iter {it}: {label(best_score, best_extra)}", flush=True)
    return best, best_score, best_extra


def sample_configs(cfg: EnvConfig, n: int, seed: int) -> pd.DataFrame:
    """N configurations (the evaluate CSV columns, true objects) from ``cfg``'s sampling ranges."""
    return sample_table(cfg, n, seed)[CONFIG_COLUMNS]


def config_errors(env: TransformedEnv, segments: torch.Tensor, table: pd.DataFrame,
                  pop: int) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """(score, extras) of [M * pop, S, J] profiles, block m thrown in configuration m."""
    rep = {k: v.repeat_interleave(pop, 0) for k, v in config_init(table).items()}
    out = run_profile(env, segments, segments.shape[1] * SEGMENT_STEPS + BRAKE_STEPS, **rep)
    o = out["outcome"]
    crossed = (o["crossed"].squeeze(-1) > 0) & ~out["ended_early"]
    err = torch.where(crossed, o["error"].squeeze(-1), torch.full_like(o["error"].squeeze(-1), MISS_ERROR))
    speed = o["max_ee_speed"].squeeze(-1)
    score = -err - SPEED_PENALTY * (speed - SPEED_LIMIT).clamp_min(0)
    success = (o["success"].squeeze(-1) > 0) & crossed
    return score, {"error": err, "success": success.float(), "cross_x": o["cross_x"].squeeze(-1),
                   "max_ee_speed": speed}


def search(cfg: EnvConfig, table: pd.DataFrame, pop: int, segments: int, iters: int, gen: torch.Generator,
           verbose: bool = True, init: torch.Tensor | None = None, init_std: float = INIT_STD) -> pd.DataFrame:
    """``table`` with the search's results (``search_error``, ``search_success``,
    ``search_cross_x``, ``search_max_ee_speed``) and best profile (``seg<k>_j<j>``: segment k's
    normalized jerk of joint j) for each of its configurations, all searched in one env
    (from ``init`` and ``init_std``, as ``cem``)."""
    m = len(table)
    env = make_env(cfg, num_envs=m * pop, normalize=False)

    def label(score: torch.Tensor, extra: dict[str, torch.Tensor]) -> str:
        return (f"solved {int(extra['success'].sum())}/{m}, median best error "
                f"{float(extra['error'].median()):.2f} m")

    best, _, extra = cem(lambda s: config_errors(env, s, table, pop), m, pop, segments, iters, gen,
                         label=label if verbose else None, init=init, init_std=init_std)
    table = table.copy()
    for k, v in extra.items():
        table[f"search_{k}"] = v.numpy()
    for k in range(segments):
        for j in range(best.shape[2]):
            table[f"seg{k}_j{j}"] = best[:, k, j].numpy()
    table["search_success"] = table["search_success"] > 0
    return table


def far_throw(cfg: EnvConfig, pop: int, segments: int, iters: int, gen: torch.Generator) -> torch.Tensor:
    """A profile [S, J] that throws from the centre of the start range towards the farthest
    target at mid elevation (one search of ``pop`` profiles x ``iters`` generations): the shared
    start of per-configuration searches, so that their throws are variations of one swing."""
    table = sample_configs(cfg, 1, int(torch.randint(2**31, (1,), generator=gen)))
    q1, q3 = cfg.init.center
    table[["q1", "q2", "q3"]] = [q1, -(q1 + q3), q3]
    table["r_t"], table["z_t"] = max(cfg.target.r), sum(cfg.target.z) / 2
    return search(cfg, table, pop, segments, iters, gen, verbose=False).pipe(demo_profiles)[0]


def demo_profiles(table: pd.DataFrame) -> torch.Tensor:
    """The profiles [M, S, J] of a searched table (``seg<k>_j<j>`` columns)."""
    cols = [c for c in table.columns if c.startswith("seg")]
    if not cols:
        raise ValueError("the demos table has no seg<k>_j<j> columns (write it with find_throw --configs)")
    segs = sorted({int(c[3:].split("_")[0]) for c in cols})
    joints = sorted({int(c.split("_j")[1]) for c in cols})
    return torch.tensor(table[[f"seg{k}_j{j}" for k in segs for j in joints]].to_numpy(),
                        dtype=torch.float32).view(len(table), len(segs), len(joints))


def record(env: TransformedEnv, table: pd.DataFrame, keys: list) -> TensorDictBase:
    """Roll ``table``'s profiles open loop through ``env`` (one env per row) and return each live
    step's ``keys`` and ``"action"`` (the profile's normalized jerk, then the braking law), [K]."""
    segments = demo_profiles(table)
    steps: list = []
    run_profile(env, segments, segments.shape[1] * SEGMENT_STEPS + BRAKE_STEPS, record=steps,
                record_keys=[*keys, "action"], **config_init(table))
    td = torch.stack(steps, dim=1)  # [M, T]
    return td[td["alive"]].exclude("alive")


class Demonstrations:
    """The successful demonstrations of a run, as raw (unnormalized) observations and actions,
    and the imitation loss on them under the run's current observation normalization."""

    def __init__(self, cfg: EnvConfig, table: pd.DataFrame, seed: int, max_error: float | None = None):
        """Keep the rows the search solved (or, with ``max_error``, also those within it of the target)."""
        keep = table["search_success"].astype(bool)
        if max_error is not None:
            keep |= table["search_error"] <= max_error
        self.table = table[keep].reset_index(drop=True)
        if self.table.empty:
            raise ValueError("no successful demonstration to imitate (search more configurations or iterations)")
        env = make_env(cfg, num_envs=len(self.table), seed=seed, normalize=False)
        self.steps = record(env, self.table, [*POLICY_KEYS, *CRITIC_OBS_KEYS])

    def __len__(self) -> int:
        return self.steps.shape[0]

    def seed_normalization(self, vn: VecNormV2) -> None:
        """Start ``vn``'s statistics from the demonstrations' observations (before the first
        batch, whose reset states alone have no velocity spread to normalize by)."""
        obs = self.steps.select(*vn.in_keys)
        vn._maybe_stateful_init(obs)
        vn._stateful_update(obs)

    def observations(self, vn: VecNormV2 | None, rows: torch.Tensor | None = None) -> TensorDictBase:
        """The policy keys of the demonstration steps ``rows`` (all: None), normalized as now."""
        obs = self.steps.select(*POLICY_KEYS)
        obs = obs if rows is None else obs[rows]
        if vn is None:
            return obs
        return (obs - vn.loc.select(*POLICY_KEYS)) / vn.scale.select(*POLICY_KEYS)  # as the env's VecNormV2

    def error(self, mean_fn: Callable[[TensorDictBase], torch.Tensor], vn: VecNormV2 | None,
              rows: torch.Tensor | None = None) -> torch.Tensor:
        """Mean squared difference between the actor's deterministic action and the demonstrated one."""
        act = self.steps["action"] if rows is None else self.steps["action"][rows]
        return (mean_fn(self.observations(vn, rows)) - act).square().mean()


def read_demos(path: str | Path) -> pd.DataFrame:
    """A searched table from a CSV (``find_throw --configs`` or a run's ``demos.csv``)."""
    table = read_configs(Path(path))
    if "search_success" not in table.columns:
        raise ValueError(f"{path}: no search_success column (write it with find_throw --configs)")
    return table


def timed_search(cfg: EnvConfig, n: int, pop: int, segments: int, iters: int, seed: int,
                 warm_pop: int = 0, warm_iters: int = 12, warm_std: float = 0.3) -> tuple[pd.DataFrame, float]:
    """The searched table of ``n`` configurations drawn with ``seed`` from ``cfg``'s ranges, and
    the seconds the search took. With ``warm_pop`` > 0 every configuration's search starts
    from one ``far_throw`` (``warm_pop`` x ``warm_iters``) with std ``warm_std``."""
    start = time.perf_counter()
    gen = torch.Generator().manual_seed(seed)
    init = far_throw(cfg, warm_pop, segments, warm_iters, gen) if warm_pop > 0 else None
    if init is not None:
        print(f"shared start: {[[round(float(v), 2) for v in row] for row in init]}", flush=True)
    table = search(cfg, sample_configs(cfg, n, seed), pop, segments, iters, gen, init=init,
                   init_std=INIT_STD if init is None else warm_std)
    return table, time.perf_counter() - start
