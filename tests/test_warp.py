"""The MuJoCo Warp backend (``env.sim.backend=warp``) against ``mujoco.batch``, on Warp's CPU device.

Skipped without the ``[gpu]`` extra. The first test in a fresh kernel cache compiles for about
a minute (``WARP_CACHE_PATH``; ``.ci/run`` warms it); afterwards the file runs in well under
three minutes on two cores.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("mujoco_warp")

from torchrl.envs.utils import check_env_specs  # noqa: E402

from np_throw.checkpoint import SHIPPED_POLICY  # noqa: E402
from np_throw.envs import make_env  # noqa: E402
from np_throw.envs.config import EnvConfig, load_env_config  # noqa: E402
from np_throw.envs.physics import BatchSim  # noqa: E402
from np_throw.envs.scripted import THROW_SEGMENTS, run_profile  # noqa: E402
from np_throw.envs.warp_physics import WarpSim  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
WARP = ["env.sim.backend=warp"]
# four objects of Table I's range: light to heavy, slippery to grippy
OBJECTS = {"mass": np.array([0.5, 1.0, 0.2, 0.8]), "width": np.array([0.1, 0.15, 0.06, 0.12]),
           "height": np.array([0.1, 0.08, 0.05, 0.12]), "mu_s": np.array([0.6, 0.4, 0.9, 0.3]),
           "mu_k": np.array([0.6, 0.3, 0.7, 0.25])}
# servo gains, viscous friction (as diagnose names them on the real logs), a payload (model
# effects) and a torque-speed limit (a state effect)
EFFECTS = ["env.robot.effects=[{name: servo_gains, params: {stiffness_scale: [0.5, 0.8, 1.2], "
           "damping_scale: [0.8, 1.0, 1.1]}}, {name: viscous_friction, params: {viscous: [12.0, 27.0, 9.0]}}, "
           "{name: payload_mass, params: {payload: 0.3}}, {name: torque_speed_limit, params: {drop: 0.3}}]"]


def sims(overrides: list[str]) -> tuple[BatchSim, WarpSim]:
    """The two backends of one config, objects set, reset at home."""
    out = []
    for backend in ("batch", "warp"):
        cfg = load_env_config(None, [*overrides, f"env.sim.backend={backend}"])
        sim = (BatchSim if backend == "batch" else WarpSim)(cfg, 4)
        ids = np.arange(4)
        sim.set_objects(ids, OBJECTS)
        sim.reset(ids, np.tile(cfg.robot.home, (4, 1)))
        out.append(sim)
    return out[0], out[1]


def swing(k: int, home: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A one-substep command of a smooth swing at substep k: q [4, 1, 3], qd [4, 1, 3]."""
    t = k * 1e-3
    amp = np.array([0.6, -0.5, 0.4]) * np.linspace(0.5, 1.0, 4)[:, None]
    q = home + amp * (1 - np.cos(4 * t))
    qd = amp * 4 * np.sin(4 * t)
    return q[:, None], qd[:, None]


@pytest.mark.parametrize("overrides", [[], EFFECTS], ids=["nominal", "model_effects"])
def test_one_physics_step_from_the_same_state_matches_mujoco_batch(overrides: list[str]) -> None:
    """Every 60th substep of a swing that carries the objects, the Warp state is set to the
    float64 state and both take one step: qpos within 1e-5, qvel within 1e-2 of the world's
    largest speed (a sticking object's own speed is the solver's tolerance in float32)."""
    batch, warp = sims(overrides)
    home = np.asarray(batch.cfg.robot.home)
    worst_q, worst_v = 0.0, 0.0
    for k in range(600):
        q, qd = swing(k, home)
        if k % 60 == 59:
            warp.set_state(batch.qpos, batch.qvel)
            warp._slipping[:] = torch.as_tensor(batch._slipping)
            warp.step(q, qd)
            batch.step(q, qd)
            worst_q = max(worst_q, float(np.abs(warp.qpos - batch.qpos).max()))
            scale = np.maximum(np.abs(batch.qvel).max(1), 1e-2)  # each world's largest speed
            worst_v = max(worst_v, float((np.abs(warp.qvel - batch.qvel).max(1) / scale).max()))
        else:
            batch.step(q, qd)
    assert np.isfinite(batch.qpos).all()
    assert worst_q < 1e-5, worst_q
    assert worst_v < 1e-2, worst_v


def test_model_effects_reach_the_warp_model() -> None:
    """Servo gains, viscous friction and payload are written per world into the Warp model,
    the torque-speed limit into its per-world force ranges once it steps."""
    _, warp = sims(EFFECTS)
    biasprm = warp._fields["actuator_biasprm"].cpu().numpy()
    assert np.allclose(-biasprm[:, :, 1], warp.kp) and np.allclose(-biasprm[:, :, 2], warp.kd)
    assert np.allclose(warp._fields["dof_damping"].cpu().numpy()[:, warp.idx.arm_dof], [12.0, 27.0, 9.0])
    tray = int(warp.model.body("tray").id)
    assert np.allclose(warp._fields["body_mass"].cpu().numpy()[:, tray], warp.model.body_mass[tray] + 0.3)
    home = np.asarray(warp.cfg.robot.home)
    for k in range(200):
        warp.step(*swing(k, home))
    limit = warp._fields["actuator_forcerange"].cpu().numpy()[:, :, 1]
    assert (limit < warp._torque_limit - 1e-3).any()  # the moving joints lost torque


def test_the_scripted_throw_lands_within_a_centimetre_of_mujoco_batch() -> None:
    """THROW_SEGMENTS from home, 0.5 kg box (mu 0.6): the same release and a crossing within 1 cm."""
    out = {}
    for backend in ("batch", "warp"):
        env = make_env(num_envs=1, normalize=False, overrides=[f"env.sim.backend={backend}"])
        out[backend] = run_profile(env, THROW_SEGMENTS, 40, q0=torch.tensor(EnvConfig().robot.home),
                                   target=torch.tensor([2.26, 0.0]),
                                   object=torch.tensor([0.5, 0.1, 0.1, 0.6, 0.6]))["outcome"]
    b, w = out["batch"], out["warp"]
    assert w["success"].item() == b["success"].item() == 1
    assert w["num_releases"].item() == b["num_releases"].item() == 1
    assert abs(w["cross_x"].item() - b["cross_x"].item()) < 0.01
    assert abs(w["release_time"].item() - b["release_time"].item()) <= 0.002


def test_specs_hold_and_a_64_step_rollout_runs_on_warp() -> None:
    """check_env_specs on the warp env, then 64 random steps with resets: finite and in spec."""
    env = make_env(num_envs=4, overrides=WARP)
    check_env_specs(env, seed=0)
    torch.manual_seed(0)
    rollout = env.rollout(64, break_when_any_done=False)
    assert rollout.shape == (4, 64)
    assert torch.isfinite(rollout["next", "reward"]).all()
    spec = env.full_observation_spec
    for k in range(64):
        assert spec.is_in(rollout["next"][:, k].select(*spec.keys(True, True))), f"step {k} out of spec"
    assert rollout["next", "done"].any()  # episodes ended and were reset on the way
    assert env.base_env.num_failures == 0


def test_a_tiny_training_run_on_warp(tmp_path: Path) -> None:
    """configs/tiny.yaml with env.sim.backend=warp trains its two iterations and checkpoints."""
    run_dir = tmp_path / "tiny_warp"
    res = subprocess.run([sys.executable, "-m", "np_throw.train", "--config", "configs/tiny.yaml", "--run-dir",
                          str(run_dir), *WARP], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    assert (run_dir / "latest.pt").exists()
    assert "iter    2" in res.stdout


def test_the_shipped_policy_scores_within_a_point_on_warp(tmp_path: Path) -> None:
    """``evaluate`` of the shipped policy (``SHIPPED_POLICY``) on 256 configurations (seed 0, 1 kHz) with each
    backend: the success rates within 1 point, the mean errors within 1 cm."""
    out = {}
    for backend in ("batch", "warp"):
        res = subprocess.run([sys.executable, "-m", "np_throw.evaluate", "--checkpoint", SHIPPED_POLICY,
                              "--num-configs", "256", "--seed", "0", "--out", str(tmp_path / backend),
                              f"env.sim.backend={backend}"], cwd=ROOT, capture_output=True, text=True, timeout=900)
        assert res.returncode == 0, res.stderr[-2000:]
        out[backend] = json.loads((tmp_path / backend / "summary.json").read_text())
    assert out["batch"]["success_rate"] > 0.9  # the policy throws: the comparison means something
    assert abs(out["warp"]["success_rate"] - out["batch"]["success_rate"]) <= 0.01
    assert abs(out["warp"]["mean_error_m"] - out["batch"]["mean_error_m"]) <= 0.01


def test_warp_settings_it_cannot_run_are_refused_by_name() -> None:
    """PGS, the noslip solver and rendering are not on the Warp backend: one error naming the key."""
    from np_throw.config import ConfigError
    from np_throw.envs.gym_api import ThrowVectorEnv

    with pytest.raises(ConfigError, match="env.sim.solver"):
        load_env_config(None, [*WARP, "env.sim.solver=pgs"])
    with pytest.raises(ConfigError, match="env.sim.noslip_iterations"):
        load_env_config(None, [*WARP, "env.sim.noslip_iterations=2"])
    with pytest.raises(ConfigError, match="env.sim.backend"):
        load_env_config(None, ["env.sim.backend=mjx"])
    with pytest.raises(ValueError, match="env.sim.backend=batch"):
        ThrowVectorEnv(load_env_config(None, WARP), num_envs=2, render_mode="rgb_array")


def test_a_diagnosed_model_yaml_runs_on_warp(tmp_path: Path) -> None:
    """What ``sysid diagnose`` writes (model effects and a learned actuator model) drives the
    arm the same on both backends: joints within 1e-4 rad after four policy steps."""
    from np_throw.envs.actuator_net import LearnedActuator

    rng = np.random.default_rng(0)
    weights = [(rng.normal(size=(8, 8)), rng.normal(size=8)), (rng.normal(size=(8, 1)), np.zeros(1))]
    net = LearnedActuator(weights, np.ones((5, 3)), np.full(3, 5.0), 0.01).save(tmp_path / "actuator_model.npz")
    def arm_after_four_steps(overrides: list[str]) -> np.ndarray:
        env = make_env(load_env_config(None, overrides), num_envs=2, seed=0, normalize=False)
        td = env.reset()
        for _ in range(4):
            td["action"] = torch.full((2, 3), 0.5)
            td = env.step(td)["next"]
        return env.base_env.sim.arm_q.copy()

    model = [*EFFECTS, f"env.robot.actuator_model={net}"]
    arm = {b: arm_after_four_steps([*model, f"env.sim.backend={b}"]) for b in ("batch", "warp")}
    assert np.abs(arm["warp"] - arm["batch"]).max() < 1e-4
    assert np.abs(arm_after_four_steps(WARP) - arm["warp"]).max() > 1e-3  # the model changed the motion


@pytest.mark.slow
def test_the_captured_physics_step_is_the_eager_one() -> None:
    """WarpSim.capture (what CUDA runs with env.sim.warp_graph) on the CPU device: five policy
    steps with the graph give the eager steps' state bit for bit (slow: a cold cache compiles ~2 min)."""
    cfg = load_env_config(None, WARP)
    eager, graph = WarpSim(cfg, 4), WarpSim(cfg, 4)
    graph.capture()
    home = np.asarray(cfg.robot.home)
    for sim in (eager, graph):
        sim.set_objects(np.arange(4), OBJECTS)
        sim.reset(np.arange(4), np.tile(home, (4, 1)))
    for k in range(5):
        q = np.tile(home + 0.05 * k, (4, cfg.sim.substeps, 1))
        for sim in (eager, graph):
            sim.step(q, np.zeros_like(q))
    assert np.abs(eager.arm_q - home).max() > 0.1  # the arm followed the commands away from home
    np.testing.assert_array_equal(graph.qpos, eager.qpos)
    np.testing.assert_array_equal(graph.qvel, eager.qvel)
