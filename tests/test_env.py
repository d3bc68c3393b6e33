"""ThrowEnv: specs, resets, seeding, flags, rewards, termination, success, bad input."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import pytest
import torch
import yaml
from tensordict import TensorDict, TensorDictBase
from torchrl.envs.utils import check_env_specs

from np_throw.config import ConfigError, config_file, to_dict
from np_throw.deploy.config import DeployConfig
from np_throw.envs import ThrowEnv, make_env, task, vecnorm_of
from np_throw.envs.config import (
    PENALTY_TERMS,
    REWARD_SETTINGS,
    REWARD_TERMS,
    EnvConfig,
    RewardConfig,
    load_env_config,
)
from np_throw.planning.config import PlanConfig
from np_throw.train_config import Config, TrainConfig, load_config

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@pytest.mark.parametrize("n", [1, 3, 8])
def test_specs_base_env(n: int) -> None:
    check_env_specs(ThrowEnv(num_envs=n), seed=0)


@pytest.mark.parametrize("n", [1, 4])
def test_specs_transformed_env(n: int) -> None:
    check_env_specs(make_env(num_envs=n), seed=0)


def test_specs_with_history_and_two_joints() -> None:
    env = make_env(num_envs=2, overrides=["env.task.obs_history=3", "env.robot.active_joints=[shoulder_lift, elbow]"])
    check_env_specs(env, seed=0)
    assert env.action_spec.shape == (2, 2)
    assert env.observation_spec["policy", "q"].shape == (2, 6)


def test_actor_and_critic_keys() -> None:
    env = make_env(num_envs=2)
    obs = env.observation_spec
    assert {"q", "qd", "qdd", "object", "target", "last_action"} <= set(obs["policy"].keys())
    assert {"ee_pose", "ee_vel", "object_pose_rel", "object_vel_rel", "thrown", "progress"} <= set(obs["critic"].keys())
    assert env.action_spec.shape == (2, 3)
    assert float(env.action_spec.space.low.min()) == -1.0 and float(env.action_spec.space.high.max()) == 1.0


def test_reset_mask_resamples_only_masked() -> None:
    env = ThrowEnv(num_envs=4, seed=3)
    td = env.reset()
    before = td["policy", "target"].clone()
    mask = torch.tensor([True, False, True, False]).reshape(4, 1)
    td2 = env.reset(td.set("_reset", mask))
    after = td2["policy", "target"]
    assert torch.equal(after[1], before[1]) and torch.equal(after[3], before[3])
    assert not torch.equal(after[0], before[0]) and not torch.equal(after[2], before[2])


def test_partial_reset_reseeds_integrator_only_there() -> None:
    env = make_env(num_envs=2, normalize=False)
    td = env.reset()
    td["action"] = torch.ones(2, 3)
    td = env.step(td)["next"]
    moved_qd = td["integrator", "x"][:, 1].clone()
    assert moved_qd.abs().min() > 0
    td.set("_reset", torch.tensor([[True], [False]]))
    td = env.reset(td)
    assert td["integrator", "x"][0, 1].abs().max() == 0
    torch.testing.assert_close(td["integrator", "x"][1, 1], moved_qd[1])


def rollout(seed: int) -> torch.Tensor:
    env = make_env(num_envs=3, normalize=False, seed=seed)
    env.set_seed(seed)
    torch.manual_seed(seed)
    td = env.rollout(10, break_when_any_done=False)
    return torch.cat([td["next", "critic", "ee_pose"].flatten(), td["next", "reward"].flatten()])


def test_seeding_determinism() -> None:
    a, b, c = rollout(5), rollout(5), rollout(6)
    assert torch.equal(a, b)
    assert not torch.equal(a, c)


def test_reset_distribution_table_one() -> None:
    env = ThrowEnv(num_envs=256, seed=0)
    td = env.reset()
    obj = td["critic", "object_true"]
    lo = torch.tensor([0.1, 0.05, 0.05, 0.2, 0.2])
    hi = torch.tensor([1.0, 0.20, 0.25, 1.0, 1.0])
    assert (obj >= lo - 1e-6).all() and (obj <= hi + 1e-6).all()
    tgt = td["policy", "target"]
    assert tgt[:, 0].min() >= 1.5 and tgt[:, 0].max() <= 3.5 and tgt[:, 1].min() >= 0 and tgt[:, 1].max() <= 2
    q = td["critic", "joint_pos"]
    assert q.sum(-1).abs().max() < 1e-5  # level tray
    assert q[:, 0].min() >= -math.pi / 2 - 1e-6 and q[:, 0].max() <= 1e-6
    assert td["critic", "thrown"].sum() == 0  # object starts on the tray
    rel = td["critic", "object_pose_rel"]
    torch.testing.assert_close(rel[:, 0], torch.zeros(256), atol=1e-5, rtol=0)  # centred
    torch.testing.assert_close(rel[:, 1], obj[:, 2] / 2, atol=1e-5, rtol=0)  # resting on the surface


def test_observed_object_is_an_estimate() -> None:
    env = ThrowEnv(num_envs=64, cfg=load_env_config(None, ["env.object.estimate_noise.mu_k=0.1"]))
    td = env.reset()
    true, seen = td["critic", "object_true"], td["policy", "object"]
    diff = seen - true
    assert diff[:, 4].abs().max() <= 0.1 + 1e-6 and diff[:, 4].abs().max() > 0.01
    assert diff[:, :4].abs().max() == 0


def test_thrown_flag_and_release() -> None:
    """Stand still: not thrown. Yank the tray down faster than gravity: thrown."""
    env = make_env(num_envs=2, normalize=False)
    home = torch.tensor(env.base_env.cfg.robot.home)
    env.base_env.stage_reset(q0=home, target=torch.tensor([2.0, 0.5]), object=torch.tensor([0.5, 0.1, 0.1, 0.6, 0.6]))
    td = env.reset()
    for _ in range(3):
        td["action"] = torch.zeros(2, 3)
        td = env.step(td)["next"]
    assert td["critic", "thrown"].sum() == 0
    # shoulder down (positive), fast: the tray falls away from the object
    for _ in range(4):
        td["action"] = torch.tensor([[1.0, 0.0, 0.0]]).expand(2, 3).clone()
        td = env.step(td)["next"]
    assert td["critic", "thrown"].min() == 1
    assert td["outcome", "released"].min() == 1
    assert td["outcome", "release_time"].min() > 0.15


def record(n: int = 2, **given: torch.Tensor) -> task.StepRecord:
    """A StepRecord of n envs: nothing happened (at rest, on the tray at the origin) but what is given."""
    zeros, no = torch.zeros(n, 2), torch.zeros(n, dtype=torch.bool)
    base = {"live": ~no, "thrown": no, "released": no, "p_obj": zeros, "v_obj": zeros, "p_target": torch.ones(n, 2),
            "qd": torch.zeros(n, 3), "qdd": torch.zeros(n, 3), "jerk": torch.zeros(n, 3), "entered": no,
            "crossed_now": no, "cross_err": torch.zeros(n), "decided_now": no, "decided_before": no,
            "progress": torch.zeros(n)}
    return task.StepRecord(**{**base, **given})


def test_reward_terms_match_definitions() -> None:
    p = torch.tensor([[1.0, 1.0], [2.0, 0.5]])
    tgt = torch.tensor([[1.0, 1.1], [3.0, 0.5]])
    v = torch.tensor([[0.0, 2.0], [-1.0, 0.0]])
    qd = torch.tensor([[3.0, 4.0, 0.0], [1.0, 0.0, 0.0]])
    rec = record(live=torch.tensor([True, False]), thrown=torch.tensor([True, True]), p_obj=p, v_obj=v,
                 p_target=tgt, qd=qd, qdd=2 * qd, jerk=10 * qd)
    terms = task.reward_terms(rec, EnvConfig().reward, radius=0.25)
    assert set(terms) == set(REWARD_TERMS) == set(task.reward_terms(record(), EnvConfig().reward, 0.25))
    torch.testing.assert_close(terms["live_thrown"], torch.tensor([1.0, 0.0]))
    torch.testing.assert_close(terms["position_error"], torch.tensor([0.1, 1.0]))
    torch.testing.assert_close(terms["velocity_to_target"], torch.tensor([1.0, -1.0]))
    torch.testing.assert_close(terms["success"], torch.tensor([1 / (math.exp(0.4) + math.exp(-0.4)), 0.0]))
    torch.testing.assert_close(terms["joint_vel"], torch.tensor([5.0, 1.0]))
    torch.testing.assert_close(terms["joint_acc"], torch.tensor([10.0, 2.0]))
    torch.testing.assert_close(terms["jerk"], torch.tensor([50.0, 10.0]))
    cfg = EnvConfig().reward
    total = task.total_reward(terms, cfg)
    scale = terms["success"].mean()
    expect = (10 * terms["live_thrown"] - terms["position_error"] + 10 * terms["velocity_to_target"]
              + 100 * terms["success"] - scale * (100 * terms["joint_vel"] + 0.1 * terms["joint_acc"]
                                                  + 0.01 * terms["jerk"]))
    torch.testing.assert_close(total, expect)
    cfg.scale_penalties_by_success = False
    assert task.total_reward(terms, cfg)[0] < total[0] - 100
    cfg.after_decision_only = ["joint_vel", "joint_acc", "jerk"]
    with pytest.raises(ValueError, match="decided"):
        task.total_reward(terms, cfg)
    rate = task.total_reward(terms, cfg, decided=torch.ones(2, dtype=torch.bool), success_rate=0.25)
    cfg.scale_penalties_by_success_rate = True
    full = task.total_reward(terms, cfg, decided=torch.ones(2, dtype=torch.bool), success_rate=1.0)
    quarter = task.total_reward(terms, cfg, decided=torch.ones(2, dtype=torch.bool), success_rate=0.25)
    torch.testing.assert_close(rate, full)  # without the option the rate is ignored
    cfg.scale_penalties_by_success_rate = False
    gated = task.total_reward(terms, cfg, decided=torch.tensor([False, True]))
    penalties = -(100 * terms["joint_vel"] + 0.1 * terms["joint_acc"] + 0.01 * terms["jerk"])
    torch.testing.assert_close(gated, task.total_reward(terms, cfg, decided=torch.ones(2, dtype=torch.bool))
                               - torch.tensor([1.0, 0.0]) * penalties)
    torch.testing.assert_close(quarter, full - 0.75 * penalties)  # penalties x the success rate


def test_the_outcome_term_grades_every_throw_once_and_the_flight_terms_stop_after_it() -> None:
    err = torch.tensor([0.0, 0.3, 1.0, 0.3])
    rec = record(n=4, decided_now=torch.tensor([True, True, True, False]), cross_err=err,
                 thrown=torch.ones(4, dtype=torch.bool), p_obj=torch.zeros(4, 2),
                 decided_before=torch.tensor([False, False, False, True]))
    terms = task.reward_terms(rec, EnvConfig().reward, 0.25)
    a = EnvConfig().reward.outcome_kernel_a
    torch.testing.assert_close(terms["outcome"], torch.tensor([1.0, 1 / math.cosh(0.3 * a), 1 / math.cosh(a), 0.0]))
    assert terms["outcome"][1] > 3 * terms["outcome"][2]  # a 0.3 m miss is worth three times a 1 m one
    assert terms["position_error"][3] == 0 and terms["live_thrown"][3] == 0  # decided before: no flight terms
    assert terms["position_error"][:3].gt(0).all() and terms["live_thrown"][:3].eq(1).all()


def test_env_reward_is_weighted_sum_of_logged_terms() -> None:
    env = make_env(num_envs=4, normalize=False)
    td = env.rollout(5, break_when_any_done=False)
    nxt = td["next"][:, -1]
    terms = {k: nxt["reward_terms", k].squeeze(-1) for k in env.base_env.observation_spec["reward_terms"].keys()}
    torch.testing.assert_close(task.total_reward(terms, env.base_env.cfg.reward), nxt["reward"].squeeze(-1),
                               rtol=1e-4, atol=1e-4)


def test_success_crossing_geometry() -> None:
    out = task.Outcome.zeros(3, torch.float64)
    # three objects descending through z_c = 0.5 between two substeps, off the tray
    prev = torch.tensor([[2.0, 0.6], [2.9, 0.6], [2.0, 0.6]], dtype=torch.float64)
    xz = torch.tensor([[[2.1, 0.4]], [[3.1, 0.4]], [[2.1, 0.4]]], dtype=torch.float64)
    contact = torch.tensor([[False], [False], [True]])
    task.update_outcome(out, obj_xz=xz, obj_vxz=torch.zeros_like(xz), contact=contact, prev_xz=prev,
                        prev_contact=torch.tensor([False, False, True]), ee_speed=torch.zeros(3, 1),
                        target=torch.tensor([[2.3, 0.5], [2.6, 0.5], [2.05, 0.5]], dtype=torch.float64),
                        z_cross=torch.full((3,), 0.5, dtype=torch.float64), t0=torch.zeros(3, dtype=torch.float64),
                        dt=0.002, radius=0.25)
    torch.testing.assert_close(out.cross_x[:2], torch.tensor([2.05, 3.0], dtype=torch.float64))
    assert out.success.tolist() == [True, False, False]  # 0.25 m from the target counts; 0.4 m does not
    assert out.crossed.tolist() == [True, True, False]  # still on the tray: no crossing
    torch.testing.assert_close(out.error[:2], torch.tensor([0.25, 0.4], dtype=torch.float64))


def test_ground_contact_terminates() -> None:
    """Tip the tray: the object slides off and hits the floor, which ends the episode."""
    env = make_env(num_envs=1, normalize=False)
    env.base_env.stage_reset(q0=torch.tensor([-0.3, 0.6, -0.3]), target=torch.tensor([2.0, 0.5]),
                             object=torch.tensor([0.3, 0.1, 0.1, 0.3, 0.3]))
    td = env.reset()
    terminated_at = None
    for k in range(60):
        td["action"] = torch.tensor([[0.0, 0.0, 0.6 if k < 4 else -0.6 if k < 8 else 0.0]])
        out = env.step(td)
        if out["next", "terminated"].item():
            terminated_at = k
            break
        td = out["next"]
    assert terminated_at is not None
    assert out["next", "outcome", "success"].item() == 0


@pytest.mark.parametrize("end_at_rest", [False, True])
def test_the_horizon_is_the_tasks_end_a_termination_that_decides_the_outcome(end_at_rest: bool) -> None:
    """At task.horizon the episode terminates (GAE bootstraps nothing beyond it) and the outcome
    term pays the closest approach once; an arm at rest with the object on the tray does not end it."""
    env = make_env(num_envs=2, normalize=False,
                   overrides=["env.task.horizon=5", f"env.task.end_at_rest={str(end_at_rest).lower()}",
                              "env.reward.outcome=1.0"])
    td = env.reset()
    ends, outcome = [], []
    for _ in range(5):
        td["action"] = torch.zeros(2, 3)
        out = env.step(td)
        ends.append(out["next", "terminated"].squeeze(-1) & ~out["next", "truncated"].squeeze(-1))
        outcome.append(out["next", "reward_terms", "outcome"].squeeze(-1))
        td = out["next"]
    assert ends[-1].all() and not torch.stack(ends[:-1]).any()
    assert (outcome[-1] > 0).all() and not torch.stack(outcome[:-1]).any()
    err = out["next", "outcome", "error"].squeeze(-1)
    torch.testing.assert_close(outcome[-1], 1 / torch.cosh(env.base_env.cfg.reward.outcome_kernel_a * err))


def test_end_at_rest_goes_on_after_the_landing_until_the_arm_rests() -> None:
    """With task.end_at_rest an episode does not end when the object lands but once the arm is at
    rest (here the scripted profile slowed down, so the object falls off early while the arm
    still moves); the outcome is decided once and stays as decided."""
    from np_throw.envs.scripted import THROW_SEGMENTS, run_profile

    kw = dict(q0=torch.tensor(EnvConfig().robot.home), target=torch.tensor([3.0, 0.0]),
              object=torch.tensor([0.5, 0.1, 0.1, 0.6, 0.6]))
    runs = {}
    for end_at_rest in (False, True):
        env = make_env(num_envs=1, normalize=False, overrides=[f"env.task.end_at_rest={str(end_at_rest).lower()}"])
        steps: list = []
        out = run_profile(env, THROW_SEGMENTS, 64, segment_steps=6, record=steps, record_keys=(("integrator", "x"),),
                          **kw)
        alive = [s for s in steps if s["alive"].item()]
        runs[end_at_rest] = (out["outcome", "cross_x"].item(), len(alive), steps[len(alive)]["integrator", "x"])
    (x_land, n_land, _), (x_rest, n_rest, state) = runs[False], runs[True]
    assert x_rest == pytest.approx(x_land) and n_land < n_rest < 64
    assert (state[0, 1].abs() < EnvConfig().task.rest_speed).all()  # the arm's state when its episode ended
    assert (state[0, 2].abs() < EnvConfig().task.rest_acc).all()


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("override", "field"),
    [
        ("env.object.mass=[-0.1, 1.0]", "object.mass"),
        ("env.object.width=[0.0, 0.1]", "object.width"),
        ("env.object.height=[0.05, 0.01]", "object.height"),
        ("env.object.width=[0.05, 0.3]", "object.width"),
        ("env.object.mu_s=[0.2, 3.0]", "object.mu_s"),
        ("env.object.mu_k=[-1, 0.5]", "object.mu_k"),
        ("env.target.r=[1.5, 30.0]", "target.r"),
        ("env.target.z=[-1.0, 1.0]", "target.z"),
        ("env.sim.timestep=0.0007", "sim.timestep"),
        ("env.sim.policy_rate=100", "sim.policy_rate"),
        ("env.task.action_type=torque", "task.action_type"),
        ("env.robot.active_joints=[elbow, base]", "robot.active_joints"),
    ],
)
def test_bad_config_names_field(override: str, field: str) -> None:
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load_env_config(None, [override])


def test_unknown_config_key() -> None:
    with pytest.raises(ConfigError, match="unknown keys"):
        load_env_config(None, ["env.object.colour=red"])


def test_bad_staged_object_names_field() -> None:
    """A staged object is refused when it is staged, before the reset draws anything."""
    env = ThrowEnv(num_envs=2)
    with pytest.raises(ValueError, match="object.width"):
        env.stage_reset(object=torch.tensor([0.5, 0.3, 0.1, 0.5, 0.5]))
    with pytest.raises(ValueError, match="object.mass"):
        env.stage_reset(object=torch.tensor([-0.5, 0.1, 0.1, 0.5, 0.5]))
    with pytest.raises(ValueError, match="init.object.mu_s"):
        env.reset(env.reset().set("init", TensorDict({"object": torch.tensor([[0.5, 0.1, 0.1, 9.0, 0.5]] * 2)},
                                                     batch_size=[2])))


def test_bad_actions() -> None:
    env = make_env(num_envs=2)
    td = env.reset()
    td["action"] = torch.zeros(2, 2)
    with pytest.raises(ValueError, match="action"):
        env.step(td)
    td["action"] = torch.full((2, 3), float("nan"))
    with pytest.raises(ValueError, match="NaN"):
        env.step(td)


def test_blow_up_is_contained() -> None:
    """A NaN state in one simulation is flagged, truncated, reset and counted; others go on."""
    env = make_env(num_envs=3, normalize=False)
    td = env.reset()
    env.base_env.sim.qvel[1, :] = float("nan")
    td["action"] = torch.zeros(3, 3)
    out = env.step(td)["next"]
    assert out["truncated"].squeeze(-1).tolist() == [False, True, False]
    assert env.base_env.num_failures == 1
    for key in ("policy", "critic"):
        for v in out[key].values(True, True):
            assert torch.isfinite(v).all()
    td = env.reset(out.set("_reset", out["done"]))
    td["action"] = torch.zeros(3, 3)
    assert not env.step(td)["next", "done"].any()


def test_cylinder_objects_rest_on_the_tray() -> None:
    env = make_env(num_envs=3, normalize=False, overrides=["env.object.shape=cylinder"])
    td = env.reset()
    for _ in range(3):
        td["action"] = torch.zeros(3, 3)
        td = env.step(td)["next"]
    rel = td["critic", "object_pose_rel"]
    torch.testing.assert_close(rel[:, 1], td["critic", "object_true"][:, 2] / 2, atol=3e-3, rtol=0)
    assert td["critic", "thrown"].sum() == 0


@pytest.mark.parametrize("rate", [10, 40])
def test_policy_rate_sets_substeps(rate: int) -> None:
    env = make_env(num_envs=2, overrides=[f"env.sim.policy_rate={rate}"])
    assert env.base_env.n_sub == round(1000 / rate)
    check_env_specs(env, seed=0)


def test_config_from_yaml_path(tmp_path) -> None:
    path = tmp_path / "small.yaml"
    path.write_text("env:\n  target:\n    r: [2.0, 2.0]\n    z: [0.5, 0.5]\n")
    td = make_env(path, num_envs=2).base_env.reset()
    torch.testing.assert_close(td["policy", "target"], torch.tensor([[2.0, 0.5], [2.0, 0.5]]))


def test_paper_yaml_is_the_defaults_and_every_config_holds_only_changes() -> None:
    """The dataclass defaults are the paper's settings: configs/paper.yaml adds nothing to them, and
    no shipped config restates a default (each default is written once)."""
    assert load_config(CONFIGS / "paper.yaml") == load_config(None) == Config()
    assert load_env_config(None) == EnvConfig()
    defaults = {"env": to_dict(EnvConfig()), "train": to_dict(TrainConfig()), "plan": to_dict(PlanConfig()),
                "deploy": to_dict(DeployConfig())}

    def restated(data: dict, ref: dict, path: str) -> list[str]:
        out = []
        for k, v in data.items():
            if isinstance(v, dict) and isinstance(ref.get(k), dict):
                out += restated(v, ref[k], f"{path}{k}.")
            elif ref.get(k, object()) == v:
                out.append(f"{path}{k}")
        return out

    for path in sorted(CONFIGS.glob("*.yaml")):
        data = yaml.safe_load(path.read_text()) or {}
        same = restated({k: v for k, v in data.items() if k in defaults}, defaults, "")
        assert not same, f"{path.name} restates defaults: {same}"


def test_reward_terms_are_named_once_and_match_the_weights() -> None:
    weights = [f.name for f in dataclasses.fields(RewardConfig) if f.name not in REWARD_SETTINGS]
    assert tuple(weights) == REWARD_TERMS
    assert set(PENALTY_TERMS) <= set(REWARD_TERMS)
    with pytest.raises(KeyError):
        task.total_reward({"live_thrown": torch.zeros(1)}, RewardConfig())


def test_configs_are_found_by_name_from_any_directory(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert config_file("cpu") == config_file("configs/cpu.yaml") == config_file("cpu.yaml")
    assert load_config("configs/cpu.yaml").train.num_envs == 1024
    with pytest.raises(ConfigError, match="shipped"):
        config_file("nonexistent")
    (tmp_path / "bad.yaml").write_text("trian: {}\n")
    with pytest.raises(ConfigError, match="unknown sections"):
        load_config(tmp_path / "bad.yaml")


def test_one_override_grammar_everywhere() -> None:
    assert make_env(num_envs=1, overrides=["env.sim.timestep=0.002"]).base_env.cfg.sim.timestep == 0.002
    assert load_config(None, ["env.sim.timestep=0.002"]).env.sim.timestep == 0.002
    with pytest.raises(ConfigError, match="section"):
        load_env_config(None, ["sim.timestep=0.002"])


def test_env_hooks_change_reward_ranges_and_record_substeps() -> None:
    env = make_env(num_envs=2, normalize=False)
    base = env.base_env
    base.set_reward(dataclasses.replace(base.cfg.reward, live_thrown=0.0))
    assert base.cfg.reward.live_thrown == 0.0
    with pytest.raises(ValueError, match="unknown sampling ranges"):
        base.set_ranges({"target.x": [1.0, 2.0]})
    base.set_ranges({"target.r": [2.0, 2.0]})
    base.record_substeps()
    td = env.reset()
    assert td["policy", "target"][:, 0].tolist() == [2.0, 2.0]
    env.rollout(3, break_when_any_done=False, auto_reset=False, tensordict=td)
    log = base.substep_log()
    assert log.obj_pos.shape == (2, 3 * base.n_sub, 3) and log.failed.shape == (2, 3)


def test_yaml_scalars_are_coerced_and_checked() -> None:
    cfg = load_config(None, ["train.lr=3e-4", "train.num_envs=64", "env.sim.timestep=1e-3"])
    assert cfg.train.lr == pytest.approx(3e-4) and isinstance(cfg.train.lr, float)
    assert cfg.env.sim.timestep == pytest.approx(1e-3)
    with pytest.raises(ConfigError, match="train.num_envs"):
        load_config(None, ["train.num_envs=1.5"])
    with pytest.raises(ConfigError, match="train.lr"):
        load_config(None, ["train.lr=fast"])


def test_crossing_bonus_is_paid_once_on_entering_the_basket() -> None:
    entered = torch.tensor([True, False])
    terms = task.reward_terms(record(thrown=torch.tensor([True, True]), entered=entered,
                                     cross_err=torch.tensor([0.0, 0.1])), EnvConfig().reward, radius=0.25)
    torch.testing.assert_close(terms["crossing"], torch.tensor([1.0, 0.0]))
    cfg = EnvConfig().reward
    assert cfg.crossing == 0.0  # the paper's reward by default
    base = task.total_reward(terms, cfg)
    cfg.crossing = 50.0
    torch.testing.assert_close(task.total_reward(terms, cfg) - base, torch.tensor([50.0, 0.0]))


def test_after_release_only_terms_count_once_the_object_has_left_the_tray() -> None:
    """A wind-up that moves the object away from the target costs nothing with the option on."""
    terms = task.reward_terms(record(thrown=torch.tensor([False, True]), v_obj=torch.tensor([[-1.0, 0.0], [-1.0, 0.0]]),
                                     p_target=torch.tensor([[3.0, 0.0], [3.0, 0.0]])), EnvConfig().reward, radius=0.25)
    released = torch.tensor([False, True])
    cfg = EnvConfig().reward
    paper = task.total_reward(terms, cfg, released=released)
    cfg.after_release_only = ["velocity_to_target"]
    gated = task.total_reward(terms, cfg, released=released)
    torch.testing.assert_close(gated - paper, torch.tensor([10.0, 0.0]))  # -10 x cosine -1, held only
    with pytest.raises(ValueError, match="released"):
        task.total_reward(terms, cfg)
    with pytest.raises(ConfigError, match="reward.after_release_only"):
        load_config(None, ["env.reward.after_release_only=[speed]"])


@pytest.mark.parametrize(("end", "thrown_on_arm"), [(True, True), (False, True), (False, False)])
def test_object_on_the_arm_ends_the_episode(end: bool, thrown_on_arm: bool) -> None:
    """An object dropped onto the forearm is a failed throw, not a flight that earns the live
    term (unless task.end_on_arm_contact is off, the paper's termination); with
    task.thrown_on_arm off it stays in play but earns no live term while on the arm."""
    import mujoco

    from np_throw.envs.model import build_model

    env = make_env(num_envs=1, normalize=False, overrides=[
        f"env.task.end_on_arm_contact={str(end).lower()}", f"env.task.thrown_on_arm={str(thrown_on_arm).lower()}"])
    base = env.base_env
    q0 = torch.tensor([-0.3, 0.6, -0.3])
    base.stage_reset(q0=q0, target=torch.tensor([2.0, 0.5]), object=torch.tensor([0.3, 0.1, 0.1, 0.3, 0.3]))
    td = env.reset()
    m = build_model(base.cfg)
    d = mujoco.MjData(m)
    d.qpos[:3] = q0.numpy()
    mujoco.mj_forward(m, d)
    mid = 0.5 * (d.body("forearm").xpos + d.body("wrist").xpos)
    sim = base.sim
    sim.qpos[0, sim.idx.obj_qpos] = [mid[0], mid[2] + 0.2, 0.0]
    sim.qvel[0, sim.idx.obj_dof] = 0.0
    hit_at = None
    for k in range(10):
        td["action"] = torch.zeros(1, 3)
        out = env.step(td)
        nxt = out["next"]
        if nxt["outcome", "arm_hit"].item():
            hit_at = k
            break
        assert not nxt["terminated"].item()
        td = nxt
    assert hit_at is not None and hit_at >= 1  # it fell for a while first
    assert nxt["terminated"].item() == end
    assert nxt["outcome", "success"].item() == 0
    if not end:  # the exploit: resting on the arm counts as thrown and alive, unless thrown_on_arm is off
        for _ in range(3):
            td = nxt.clone()
            td["action"] = torch.zeros(1, 3)
            nxt = env.step(td)["next"]
            assert not nxt["terminated"].item()
        assert nxt["reward_terms", "live_thrown"].item() == float(thrown_on_arm)
        assert nxt["outcome", "arm_hit"].item()


@pytest.mark.parametrize("decay", [1.0, 0.9999])
def test_observation_statistics_follow_obs_norm_decay(decay: float) -> None:
    """task.obs_norm_decay reaches the normalization: at 1.0 (the default) its mean and
    variance are those of every observation so far; torchrl's 0.9999 weighs each step by
    1 - decay**(envs x width) and forgets (at 1024 envs within a few steps)."""
    n, steps = 512, 12  # 1 - 0.9999**(512 x 3) = 0.14 per step
    raw = make_env(num_envs=n, seed=3, normalize=False)
    normed = make_env(num_envs=n, seed=3, overrides=[f"env.task.obs_norm_decay={decay}"])
    key = ("policy", "qd")
    gen = torch.Generator().manual_seed(0)
    td_raw, td_n = raw.reset(), normed.reset()
    seen = [td_raw[key]]
    for _ in range(steps):
        action = 2 * torch.rand(n, 3, generator=gen) - 1
        td_raw["action"], td_n["action"] = action, action.clone()
        td_raw = raw.step(td_raw)["next"]
        td_n = normed.step(td_n)["next"]
        seen.append(td_raw[key])
    vn = vecnorm_of(normed)
    seen = torch.cat(seen)
    mean, std = seen.mean(0), seen.std(0, correction=0)
    assert vn.decay == decay and mean.abs().max() > 0.05
    assert torch.allclose(vn.loc[key], mean, atol=2e-3) == (decay == 1.0)
    assert torch.allclose(vn.scale[key], std, rtol=2e-3) == (decay == 1.0)
    for bad in ("0.0", "1.5"):
        with pytest.raises(ConfigError, match="task.obs_norm_decay"):
            load_env_config(None, [f"env.task.obs_norm_decay={bad}"])


def test_whole_run_normalization_of_a_constant_feature_is_finite() -> None:
    """At decay 1.0 torchrl's E[x^2] - E[x]^2 rounds below 0 for a feature that never varies (the
    easy config's single object): RunningNorm keeps it at 0, and the observations finite."""
    env = make_env(str(CONFIGS / "easy.yaml"), num_envs=64, seed=0)
    gen = torch.Generator().manual_seed(0)
    td = env.reset()
    for _ in range(10):
        td["action"] = 2 * torch.rand(64, 3, generator=gen) - 1
        td = env.step(td)["next"]
        for key, value in td.items(True, True):
            if value.is_floating_point():
                assert torch.isfinite(value).all(), key
    assert vecnorm_of(env).decay == 1.0 and td["policy", "object"].abs().max() < 1.0


def test_a_partial_reset_counts_only_the_envs_that_reset() -> None:
    """The whole-run statistics after a partial reset are those of every observation once: the
    envs that did not reset are not counted again."""
    n = 8
    raw, normed = make_env(num_envs=n, seed=5, normalize=False), make_env(num_envs=n, seed=5)
    key = ("policy", "object")
    td_raw, td_n = raw.reset(), normed.reset()
    seen = [td_raw[key]]
    mask = torch.zeros(n, 1, dtype=torch.bool)
    mask[:3] = True  # three envs reset, five go on
    for td, _env in ((td_raw, raw), (td_n, normed)):
        td.set("_reset", mask.clone())
    td_raw, td_n = raw.reset(td_raw), normed.reset(td_n)
    seen.append(td_raw[key][:3])
    seen = torch.cat(seen)
    vn = vecnorm_of(normed)
    torch.testing.assert_close(vn.loc[key], seen.mean(0), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(vn.scale[key], seen.std(0, correction=0), atol=1e-4, rtol=1e-4)
    assert int(vn._count[key].max()) == n + 3  # rows counted


def test_throw_progress_adds_up_to_the_start_prediction_minus_the_final_error() -> None:
    """The per-step progress of the ballistic landing prediction telescopes: over an episode it
    is the predicted error at the start (an object at rest drops straight down: |x - r_t|) minus
    the outcome's error."""
    from np_throw.envs.scripted import THROW_SEGMENTS, segment_action

    env = make_env(num_envs=1, normalize=False, overrides=["env.task.end_at_rest=true"])
    env.base_env.stage_reset(q0=torch.tensor(EnvConfig().robot.home), target=torch.tensor([3.0, 0.0]),
                             object=torch.tensor([0.5, 0.1, 0.1, 0.6, 0.6]))
    td = env.reset()
    start = abs(float(env.base_env.sim.obj_pos[0, 0]) - 3.0)
    total = 0.0
    for k in range(64):
        x = td["integrator", "x"]
        td["action"] = segment_action(k, THROW_SEGMENTS, x[:, 1], x[:, 2], EnvConfig().robot.jerk_limit).float()
        nxt = env.step(td)["next"]
        total += float(nxt["reward_terms", "throw_progress"])
        if nxt["done"].item():
            break
        td = nxt
    assert nxt["outcome", "crossed"].item() == 1
    assert total == pytest.approx(start - float(nxt["outcome", "error"]), abs=1e-4)
    assert total > 0  # the throw brought the object nearer the target than dropping it


def test_the_env_keeps_the_success_rate_of_its_recent_episodes() -> None:
    """reward.scale_penalties_by_success_rate reads it: each ended episode moves it by 1 / (4 N)."""
    from np_throw.envs.scripted import THROW_SEGMENTS, run_profile

    env = make_env(num_envs=1, normalize=False)
    assert env.base_env.success_rate == 0.0
    out = run_profile(env, THROW_SEGMENTS, 40, q0=torch.tensor(EnvConfig().robot.home),
                      target=torch.tensor([2.26, 0.0]), object=torch.tensor([0.5, 0.1, 0.1, 0.6, 0.6]))
    assert out["outcome", "success"].item() == 1
    assert env.base_env.success_rate == pytest.approx(0.25)  # one success, weighed 1 / (4 x 1 env)


def first_outcomes(env: Any, steps: int, **init: torch.Tensor) -> tuple[TensorDictBase, torch.Tensor]:
    """The scripted throw in ``env``: each episode's outcome when it first ends, and that step."""
    from np_throw.envs.scripted import THROW_SEGMENTS, segment_action

    base = env.base_env
    base.stage_reset(**init)
    td = env.reset()
    n = base.num_envs
    final = td["outcome"].clone()
    at = torch.full((n,), -1)
    for k in range(steps):
        x = td["integrator", "x"]
        td["action"] = segment_action(k, THROW_SEGMENTS, x[:, 1], x[:, 2], base.cfg.robot.jerk_limit).float()
        nxt = env.step(td)["next"]
        new = nxt["done"].squeeze(-1) & (at < 0)
        final[new] = nxt["outcome"][new]
        at[new] = k
        td = nxt
    return final, at


def test_end_when_clear_grades_the_flight_as_the_simulation_ends_it() -> None:
    """The ballistic grade at the clearance gives the simulated crossing, steps earlier."""
    init = dict(q0=torch.tensor(EnvConfig().robot.home), target=torch.tensor([[2.26, 0.0], [3.0, 0.0], [2.2, 0.6]]),
                object=torch.tensor([0.5, 0.1, 0.1, 0.6, 0.6]))
    sim, sim_at = first_outcomes(make_env(num_envs=3, normalize=False,
                                          overrides=["env.task.brake_when_clear=true"]), 64, **init)
    graded, graded_at = first_outcomes(make_env(num_envs=3, normalize=False, overrides=[
        "env.task.brake_when_clear=true", "env.task.end_when_clear=true"]), 64, **init)
    assert sim["success"].squeeze(-1).tolist() == graded["success"].squeeze(-1).tolist() == [1.0, 0.0, 1.0]
    assert bool((graded["clear"] == 1).all()) and bool((graded_at + 5 <= sim_at).all())  # ends >= 5 steps sooner
    crossed = sim["crossed"].squeeze(-1) > 0
    assert graded["crossed"].squeeze(-1).bool().tolist() == crossed.tolist()
    assert torch.allclose(graded["cross_x"][crossed], sim["cross_x"][crossed], atol=0.005)
    with pytest.raises(ConfigError, match="brake_when_clear"):
        make_env(num_envs=1, overrides=["env.task.end_when_clear=true"])
