"""JerkIntegrator: the closed-form A, B update, limits, rates, and its place in the env."""

from __future__ import annotations

import pytest
import torch

from np_throw.envs import make_env, make_integrator
from np_throw.envs.transforms import integrate, transition_matrices


def matrix_step(x: torch.Tensor, u: torch.Tensor, dt: float, n_sub: int) -> torch.Tensor:
    """Reference: x_{k+1} = A x_k + B u with the paper's matrices, on [3J] vectors."""
    j = u.shape[-1]
    a, b = transition_matrices(dt, j)
    v = x.reshape(-1)
    out = []
    for _ in range(n_sub):
        v = a @ v + b @ u
        out.append(v.reshape(3, j))
    return torch.stack(out)


def test_equals_closed_form_update() -> None:
    g = torch.Generator().manual_seed(1)
    x = torch.randn(3, 3, generator=g, dtype=torch.float64) * 0.1
    u = torch.randn(3, generator=g, dtype=torch.float64) * 5
    dt, n_sub = 1 / 120, 6
    got = integrate(x, u, dt, n_sub, qd_limit=1e9, qdd_limit=1e9)
    ref = matrix_step(x, u, dt, n_sub)
    torch.testing.assert_close(got[:, :3], ref, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(got[:, 3], u.expand(n_sub, 3), rtol=1e-9, atol=1e-9)


def test_respects_limits() -> None:
    x = torch.zeros(2, 3, 3, dtype=torch.float64)
    u = torch.full((2, 3), 150.0, dtype=torch.float64)
    u[1] *= -1
    traj = integrate(x, u, 1 / 500, 25 * 20, qd_limit=3.0, qdd_limit=40.0)
    assert traj[..., 1, :].abs().max() <= 3.0 + 1e-12
    assert traj[..., 2, :].abs().max() <= 40.0 + 1e-12
    assert traj[0, -1, 1].min() == pytest.approx(3.0)  # saturated, not stuck below
    assert traj[1, -1, 1].max() == pytest.approx(-3.0)


@pytest.mark.parametrize("rate", [20, 120, 500])
def test_rates_agree_at_policy_steps_without_clipping(rate: int) -> None:
    """Constant jerk is integrated exactly, so every rate meets at the policy-step boundaries."""
    g = torch.Generator().manual_seed(2)
    x0 = torch.zeros(3, 3, dtype=torch.float64)
    jerks = torch.randn(8, 3, generator=g, dtype=torch.float64) * 2.0
    ref = x0.clone()
    x = x0.clone()
    for u in jerks:
        ref = integrate(ref, u, 1 / 20, 1, 1e9, 1e9)[-1, :3]
        x = integrate(x, u, 1 / rate, rate // 20, 1e9, 1e9)[-1, :3]
    torch.testing.assert_close(x, ref, rtol=1e-9, atol=1e-9)


def test_rates_differ_little_when_clipping() -> None:
    """With clipping the rates differ, but by less than one coarse step's worth."""
    x0 = torch.zeros(3, dtype=torch.float64)
    u = torch.tensor([150.0, -150.0, 80.0], dtype=torch.float64)
    states = {}
    for rate in (120, 500):
        x = torch.stack([x0, x0, x0])
        for _ in range(10):
            x = integrate(x, u, 1 / rate, rate // 20, 3.0, 40.0)[-1, :3]
        states[rate] = x
    assert (states[120][0] - states[500][0]).abs().max() < 3.0 * (1 / 120)


def test_robot_rate_integrator_from_config() -> None:
    integ = make_integrator(make_env(num_envs=1, normalize=False).base_env.cfg, [0, 1, 2], dt=1 / 500)
    assert integ.n_sub == 25 and integ.dt == pytest.approx(0.002)


def test_integrated_state_is_the_policy_observation() -> None:
    env = make_env(num_envs=3, normalize=False)
    td = env.reset()
    q0 = td["policy", "q"].clone()
    torch.testing.assert_close(q0, td["critic", "joint_pos"])
    assert td["policy", "qd"].abs().max() == 0 and td["policy", "qdd"].abs().max() == 0
    td["action"] = torch.tensor([[1.0, -1.0, 0.5]]).expand(3, 3).clone()
    out = env.step(td)["next"]
    integ = env.transform[0]
    x = torch.stack([q0, torch.zeros_like(q0), torch.zeros_like(q0)], 1).double()
    expect = integrate(x, td["action"].double() * integ.jerk_limit, integ.dt, integ.n_sub, integ.qd_limit,
                       integ.qdd_limit)[:, -1]
    torch.testing.assert_close(out["policy", "q"].double(), expect[:, 0], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(out["policy", "qdd"].double(), expect[:, 2], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(out["policy", "last_action"], td["action"])


@pytest.mark.parametrize("action_type", ["acceleration", "velocity"])
def test_other_action_types(action_type: str) -> None:
    env = make_env(num_envs=2, normalize=False, overrides=[f"env.task.action_type={action_type}"])
    td = env.reset()
    td["action"] = torch.full((2, 3), 0.5)
    out = env.step(td)["next"]
    if action_type == "velocity":
        torch.testing.assert_close(out["policy", "qd"], torch.full((2, 3), 1.5))
    else:
        torch.testing.assert_close(out["policy", "qdd"], torch.full((2, 3), 20.0))


def test_braking_rows_follow_the_brake_law_at_every_substep() -> None:
    from np_throw.envs.transforms import brake

    x = torch.zeros(2, 3, 3, dtype=torch.float64)
    x[:, 1] = torch.tensor([2.0, -1.0, 0.5])  # moving
    u = torch.full((2, 3), 50.0, dtype=torch.float64)
    cmd = integrate(x, u, 0.002, 25, 3.0, 40.0, "jerk", torch.tensor([False, True]), 20.0, 150.0)
    assert torch.equal(cmd[0, :, 3], u[0].expand(25, 3))  # the held action
    prev = torch.cat([x[1:, None, :3], cmd[1:, :-1, :3]], 1)[0]  # the state before each substep
    law = brake(prev[:, 1], prev[:, 2], 150.0, 20.0) * 150.0
    assert torch.allclose(cmd[1, :, 3], law)
    assert bool((cmd[1, -1, 1].abs() < x[1, 1].abs()).all())  # every joint slower by the step's end
