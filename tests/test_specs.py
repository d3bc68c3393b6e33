"""Specs that hold in every state: ``check_env_specs`` and the gymnasium spaces checked on states
where objects have been thrown (a scripted throw from the home pose gets them there)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
from tensordict import TensorDictBase
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from np_throw.envs import make_env
from np_throw.envs.config import EnvConfig
from np_throw.envs.scripted import THROW_SEGMENTS, segment_action

THROWN_BY = 16  # policy steps of the scripted profile: the 10 cm box leaves the tray at ~13
HOME = torch.tensor(EnvConfig().robot.home)


def scripted_steps(env: TransformedEnv, steps: int) -> list[TensorDictBase]:
    """The scripted throw from the home pose (targets and objects drawn from Table I) for
    ``steps`` steps with TorchRL's auto-reset: every root tensordict it passes through."""
    env.base_env.stage_reset(q0=HOME)
    td = env.reset()
    roots = [td]
    jerk = env.base_env.cfg.robot.jerk_limit
    for k in range(steps):
        x = td["integrator", "x"]
        td["action"] = segment_action(k, THROW_SEGMENTS, x[:, 1], x[:, 2], jerk).float()
        _, td = env.step_and_maybe_reset(td)
        roots.append(td)
    return roots


@pytest.mark.parametrize("n", [1, 7, 64, 256])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_check_env_specs_passes_after_objects_are_thrown(n: int, seed: int) -> None:
    """The normalized stack's specs hold in every state of a throw (the critic's ``thrown``
    flag, normalized, is no longer 0 or 1), and ``check_env_specs`` passes from a state in
    which objects are off the tray."""
    env = make_env(num_envs=n, seed=seed)
    torch.manual_seed(seed)
    roots = scripted_steps(env, THROWN_BY)
    spec = env.full_observation_spec
    for k, td in enumerate(roots):
        obs = td.select(*spec.keys(True, True))
        assert spec.is_in(obs), f"step {k}: an observation is outside its spec"
    assert not bool(env.base_env.sim.on_tray().all()), "no object was thrown: the check would prove nothing"
    assert not torch.isin(roots[-1]["critic", "thrown"], torch.tensor([0.0, 1.0])).all()  # normalized
    check_env_specs(env, tensordict=roots[-1])  # its random-action rollout goes on from there
    check_env_specs(env, seed=seed)  # and from a fresh reset


def test_a_normalized_key_has_an_unbounded_continuous_spec() -> None:
    """RunningNorm's output spec says what it emits, for every key it normalizes."""
    from torchrl.data import Binary, Unbounded

    from np_throw.envs import vecnorm_of

    env = make_env(num_envs=2)
    spec = env.observation_spec
    for key in vecnorm_of(env).in_keys:
        assert isinstance(spec[key], Unbounded) and spec[key].dtype == torch.float32, key
    assert spec["critic", "thrown"].shape == env.base_env.observation_spec["critic", "thrown"].shape == (2, 1)
    assert isinstance(env.base_env.observation_spec["critic", "thrown"], Binary)  # the base env's stays a flag


@pytest.mark.parametrize("n", [1, 7, 64])
def test_gym_vector_env_observations_stay_in_their_spaces(n: int) -> None:
    """The vector env's observations and critic infos lie in their spaces through a throw."""
    gym = pytest.importorskip("gymnasium")
    from np_throw.envs import make_gym_vector_env

    venv = make_gym_vector_env(num_envs=n, seed=n)
    obs, info = venv.reset(seed=n, options={"q0": HOME.numpy()})
    jerk = venv.cfg.robot.jerk_limit
    thrown = False
    for k in range(THROWN_BY + 8):
        assert obs in venv.observation_space, f"step {k}"
        crit = gym.vector.utils.batch_space(venv.single_critic_space, n)
        assert info["critic"] in crit, f"step {k}"
        state = venv._root["integrator", "x"]
        act = segment_action(k, THROW_SEGMENTS, state[:, 1], state[:, 2], jerk).numpy()
        obs, _, _, _, info = venv.step(act)
        thrown |= bool(~venv.base.sim.on_tray().all())
    assert thrown


def test_gym_env_passes_the_checker_and_its_spaces_hold_through_a_throw() -> None:
    """gymnasium's env checker passes, and every observation of a scripted throw lies in the
    observation space."""
    pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    from np_throw.envs import make_gym_env

    env = make_gym_env(seed=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # unbounded observation entries
        check_env(env)
    obs, info = env.reset(seed=1, options={"q0": HOME.numpy(), "object": np.array([0.5, 0.1, 0.1, 0.6, 0.6])})
    jerk = env.cfg.robot.jerk_limit
    thrown = False
    for k in range(THROWN_BY + 8):
        assert obs in env.observation_space, f"step {k}"
        assert info["critic"] in env.vec.single_critic_space, f"step {k}"
        state = env.vec._root["integrator", "x"]
        obs, _, term, trunc, info = env.step(segment_action(k, THROW_SEGMENTS, state[:, 1], state[:, 2],
                                                            jerk).numpy()[0])
        thrown |= not bool(env.vec.base.sim.on_tray().all())
        if term or trunc:
            break
    assert thrown
