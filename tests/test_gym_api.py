"""The gymnasium API: env checker, equality with the TorchRL env, autoreset, options, errors."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest
import torch

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402
from gymnasium.vector import AutoresetMode  # noqa: E402

from np_throw.envs import POLICY_KEYS, make_env, make_gym_env, make_gym_vector_env  # noqa: E402
from np_throw.envs.gym_api import ENV_ID, ThrowVectorEnv, flat  # noqa: E402
from np_throw.envs.throw_env import CRITIC_KEYS  # noqa: E402

N, HORIZON = 4, 3  # every episode ends at the horizon: steps 3, 6, ... of the TorchRL env


def actions(steps: int, n: int = N, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, (steps, n, 3)).astype(np.float32)


def torchrl_run(acts: np.ndarray, seed: int = 3) -> list[dict[str, np.ndarray]]:
    """The TorchRL env (unnormalized) under ``acts`` with its own auto-reset: per step the
    next observation, reward, termination and the following root observation."""
    env = make_env(None, num_envs=N, seed=seed, normalize=False, overrides=[f"env.task.horizon={HORIZON}"])
    root = env.reset()
    out = []
    for a in acts:
        td, root = env.step_and_maybe_reset(root.set("action", torch.as_tensor(a)))
        nxt = td.get("next")
        out.append({"obs": flat(nxt, POLICY_KEYS), "reward": nxt.get("reward")[:, 0].numpy(),
                    "terminated": nxt.get("terminated")[:, 0].numpy(), "root": flat(root, POLICY_KEYS),
                    "success": nxt.get(("outcome", "success"))[:, 0].numpy().astype(bool)})
    return out


def test_check_env_passes():
    env = make_gym_env(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the unbounded observation entries (positions, object, target)
        check_env(env)
    obs, info = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape and obs.dtype == np.float32
    assert info["critic"].shape == env.unwrapped.vec.single_critic_space.shape == (sum(CRITIC_KEYS.values()),)
    assert isinstance(info["success"], bool)


def test_import_np_throw_registers_the_id_without_loading_torchrl_or_mujoco():
    """In a fresh interpreter, ``import np_throw`` alone makes ``gym.make`` / ``make_vec`` work
    with the id; TorchRL and MuJoCo load only when the env is made."""
    code = (
        "import sys, np_throw, gymnasium as gym\n"
        "heavy = [m for m in ('torchrl', 'mujoco', 'torch') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
        f"env = gym.make({ENV_ID!r}, task__horizon=5)\n"
        "assert env.unwrapped.cfg.task.horizon == 5 and env.reset(seed=0)[0].shape == (19,)\n"
        f"venv = gym.make_vec({ENV_ID!r}, num_envs=3)\n"
        "assert type(venv).__name__ == 'ThrowVectorEnv' and venv.reset(seed=0)[0].shape == (3, 19)\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]


@pytest.mark.parametrize(("options", "match"), [
    ({"q0": [0.1, 0.2]}, r"q0: expected 3 values .* got shape \(2,\)"),
    ({"target": np.ones((5, 2))}, r"target: expected 2 values .* shape \(4, 2\) for 4 envs, got shape \(5, 2\)"),
    ({"q0": [50.0, 0.0, 0.0]}, r"q0.q1 = 50 .* outside its physical range"),
    ({"target": [-1.0, -0.5]}, r"target.r_t = -1 .* outside"),
    ({"target": [2.0, -0.5]}, r"target.z_t = -0.5 .* outside"),
    ({"object_obs": [-0.5, 0.1, 0.1, 0.5, 0.5]}, r"object_obs.mass = -0.5"),
    ({"object": [0.5, 0.5, 0.1, 0.5, 0.5]}, r"object.width = 0.5"),
    ({"q0": "home"}, r"q0: not an array of numbers"),
])
def test_bad_reset_options_name_the_option(options, match):
    """Reset options of the wrong shape or beyond their physical range are refused before the
    reset, naming the option and field; the envs keep their episodes."""
    venv = make_gym_vector_env(num_envs=N, seed=0)
    obs, _ = venv.reset(seed=0)
    with pytest.raises(ValueError, match="reset options: " + match):
        venv.reset(options=options)
    assert np.array_equal(flat(venv._root, POLICY_KEYS), obs)


@pytest.mark.parametrize("num_envs", [2.5, 0, True, "4"])
def test_num_envs_must_be_a_positive_integer(num_envs):
    with pytest.raises(ValueError, match="num_envs must be an integer >= 1"):
        make_gym_vector_env(num_envs=num_envs)


def test_registered_single_and_vector():
    env = gym.make(f"np_throw.envs.gym_api:{ENV_ID}", task__horizon=5)
    assert env.unwrapped.cfg.task.horizon == 5
    venv = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(venv, ThrowVectorEnv) and venv.num_envs == 3
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (3, 19)


def test_next_step_autoreset_matches_torchrl():
    """NEXT_STEP: the step after an end returns the reset (reward 0, not terminated, the action
    ignored); every other step equals the TorchRL env's for the same seed and actions."""
    acts = actions(2 * HORIZON)
    ref = torchrl_run(acts)
    venv = make_gym_vector_env(num_envs=N, seed=3, task__horizon=HORIZON)
    obs0, _ = venv.reset()
    gym_acts = np.concatenate([acts[:HORIZON], np.full((1, N, 3), 0.7, np.float32), acts[HORIZON:]])
    rows = [venv.step(a) for a in gym_acts]
    for k in range(HORIZON):
        obs, rew, term, trunc, info = rows[k]
        np.testing.assert_allclose(obs, ref[k]["obs"], atol=1e-6)
        np.testing.assert_allclose(rew, ref[k]["reward"], atol=1e-6)
        assert (term == ref[k]["terminated"]).all() and not trunc.any()
        assert (info["success"] == ref[k]["success"]).all()
    assert rows[HORIZON - 1][2].all()  # the horizon ends every episode
    obs, rew, term, trunc, _ = rows[HORIZON]  # the autoreset step
    assert (rew == 0).all() and not term.any() and not trunc.any()
    np.testing.assert_allclose(obs, ref[HORIZON - 1]["root"], atol=1e-6)  # TorchRL's reset, same draw
    assert not np.allclose(obs[:, :3], obs0[:, :3])  # new initial joints
    np.testing.assert_allclose(obs[:, -3:], 0.0)  # the 0.7 action was not applied
    for k in range(HORIZON, 2 * HORIZON):
        np.testing.assert_allclose(rows[k + 1][0], ref[k]["obs"], atol=1e-6)
        np.testing.assert_allclose(rows[k + 1][1], ref[k]["reward"], atol=1e-6)


def test_same_step_autoreset_matches_torchrl():
    acts = actions(HORIZON + 1, seed=1)
    ref = torchrl_run(acts)
    venv = make_gym_vector_env(num_envs=N, seed=3, autoreset_mode=AutoresetMode.SAME_STEP, task__horizon=HORIZON)
    venv.reset()
    for k, a in enumerate(acts):
        obs, rew, term, _, info = venv.step(a)
        np.testing.assert_allclose(rew, ref[k]["reward"], atol=1e-6)
        np.testing.assert_allclose(obs, ref[k]["root"], atol=1e-6)  # the reset observation where it ended
        if term.any():
            final = np.stack(info["final_obs"][term])
            np.testing.assert_allclose(final, ref[k]["obs"][term], atol=1e-6)
            assert info["_final_info"].tolist() == term.tolist()
        else:
            assert "final_obs" not in info
    assert k >= HORIZON - 1


def test_reset_seed_options_and_mask():
    venv = make_gym_vector_env(num_envs=N, seed=0)
    a, _ = venv.reset(seed=11)
    b, _ = venv.reset(seed=11)
    c, _ = venv.reset(seed=12)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    obs, info = venv.reset(options={"target": [2.25, 0.8], "q0": [0.1, -0.2, 0.3]})
    np.testing.assert_allclose(obs[:, 14:16], np.tile([2.25, 0.8], (N, 1)), atol=1e-6)  # policy target
    np.testing.assert_allclose(obs[:, :3], np.tile([0.1, -0.2, 0.3], (N, 1)), atol=1e-6)
    venv.step(np.zeros((N, 3), np.float32))
    moved = venv.step(np.ones((N, 3), np.float32))[0]
    mask = np.array([True, False, False, True])
    obs, _ = venv.reset(options={"reset_mask": mask, "target": [1.75, 0.5]})
    np.testing.assert_allclose(obs[~mask], moved[~mask], atol=1e-6)  # untouched
    np.testing.assert_allclose(obs[mask, 14:16], np.tile([1.75, 0.5], (2, 1)), atol=1e-6)
    with pytest.raises(ValueError, match="one int seeds"):
        venv.reset(seed=[1, 2, 3, 4])
    with pytest.raises(ValueError, match="unknown"):
        venv.reset(options={"goal": [1, 1]})


def test_bad_actions_raise_as_in_torchrl():
    venv = make_gym_vector_env(num_envs=N, seed=0)
    venv.reset()
    tenv = make_env(None, num_envs=N, seed=0, normalize=False)
    root = tenv.reset()
    nan = np.zeros((N, 3), np.float32)
    nan[1, 2] = np.nan
    for bad, match in ((nan, "action: contains NaN"), (np.zeros((N, 2), np.float32), "action: expected last dim")):
        with pytest.raises(ValueError, match=match):
            venv.step(bad)
        with pytest.raises(ValueError, match=match):
            tenv.step(root.clone().set("action", torch.as_tensor(bad)))
    with pytest.raises(ValueError, match=r"action: expected shape \(4, 3\)"):
        venv.step(np.zeros(3, np.float32))
    single = make_gym_env()
    single.reset()
    with pytest.raises(ValueError, match="action: contains NaN"):
        single.step(np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match=r"action: expected shape \(3,\)"):
        single.step(np.zeros((1, 3)))


def test_disabled_autoreset_refuses_to_step_past_the_end():
    env = make_gym_env(task__horizon=2)
    env.reset(seed=0)
    env.step(np.zeros(3))
    _, _, term, _, info = env.step(np.zeros(3))
    assert term and info["error"] > 0
    with pytest.raises(RuntimeError, match="have ended"):
        env.step(np.zeros(3))
    env.reset()
    env.step(np.zeros(3))  # a reset starts over


def test_render_rgb_array():
    from np_throw.planning.render import RenderError

    env = make_gym_env(render_mode="rgb_array")
    env.reset(seed=0)
    try:
        frame = env.render()
    except RenderError as err:
        pytest.skip(f"no offscreen OpenGL here: {err}")
    assert frame.shape == (360, 640, 3) and frame.dtype == np.uint8
    assert float(frame.mean()) > 10  # lit, not a black frame
    env.close()
    with pytest.raises(ValueError, match="render_mode"):
        make_gym_env(render_mode="human")
