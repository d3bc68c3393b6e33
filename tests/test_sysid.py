"""System identification: log readers, effects, hidden-effect diagnosis, gain identification."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from np_throw.envs.config import load_env_config
from np_throw.envs.effects import EFFECTS, get_effect, parse_effects
from np_throw.planning.config import PlanConfig
from np_throw.sysid.arm import ArmSim
from np_throw.sysid.config import SysidRun, load_sysid_run
from np_throw.sysid.dataset import hermite
from np_throw.sysid.diagnose import diagnose, report
from np_throw.sysid.excite import excitation, simulate_logs
from np_throw.sysid.fitting import gap
from np_throw.sysid.gains import fit_gains
from np_throw.sysid.logs import HARDWARE_HEADER, LogError, read_log, write_hardware_log
from np_throw.train_config import load_config
from np_throw.ur5e import write_robot_log

# test settings: the env's 1 kHz physics (at 2 ms MuJoCo's dry friction chatters against the stiff
# servos), 6 trajectories (4 fit, 2 held out)
OVERRIDES = ["sysid.excite.num_trajectories=6"]

# For each effect: the range its hidden parameter is drawn from (where the excitation
# makes it visible above the measurement noise) and the recovery tolerance (relative).
HIDDEN = {
    "delay": ([0.01], [0.05], 0.10),
    "lag": ([0.01], [0.06], 0.10),
    "velocity_limit": ([1.2], [2.2], 0.05),
    "acceleration_limit": ([8.0], [16.0], 0.10),
    "velocity_tracking": ([8.0, 1.0, 1.5], [16.0, 4.0, 2.2], 0.10),  # checked: qdd_max
    "coulomb_friction": ([5.0, 5.0, 1.5], [15.0, 15.0, 4.0], 0.20),
    "viscous_friction": ([10.0, 5.0, 2.0], [40.0, 20.0, 6.0], 0.20),
    "gain_mismatch": ([0.4, 0.4, 0.4], [0.8, 0.8, 0.8], 0.20),
    "payload_mass": ([0.8], [2.0], 0.20),  # the paper's wrist holds the tray 0.2 m nearer wrist_1's axis
    # above ~0.7 the fast logs saturate most of the time; the 20 Hz logs' interpolated command moves the
    # saturation onsets, which biases the fitted drop by up to ~17 %
    "torque_speed_limit": ([0.4], [0.6], 0.20),
    "servo_gains": ([0.1, 0.1, 0.1, 0.8, 0.8, 0.8], [0.3, 0.3, 0.3, 1.2, 1.2, 1.2], 0.25),  # weak position feedback
}


@pytest.fixture(scope="module")
def setup() -> tuple[SysidRun, ArmSim, list]:
    cfg = load_sysid_run(None, OVERRIDES)
    sim = ArmSim(cfg.env)
    return cfg, sim, excitation(cfg.env, cfg.sysid.excite, sim)


def hidden(name: str, seed: int) -> np.ndarray:
    lo, hi, _ = HIDDEN[name]
    return np.random.default_rng(seed).uniform(lo, hi)


def test_library_covers_the_issue_list() -> None:
    assert set(HIDDEN) == set(EFFECTS)
    for cls in EFFECTS.values():
        assert cls.__doc__ and cls.summary and cls.kind in ("command", "model", "state")
        lo, hi = cls.bounds(3)
        assert np.all(lo < hi) and len(cls.null(3)) == cls.size(3) == len(cls.labels(["a", "b", "c"]))


def test_null_parameters_change_nothing(setup) -> None:
    cfg, sim, streams = setup
    base = simulate_logs(streams[:2], sim, cfg.sysid.synthetic)
    for cls in EFFECTS.values():
        eff = cls()
        logs = simulate_logs(streams[:2], sim, cfg.sysid.synthetic, [(eff, eff.null(3)[None])])
        np.testing.assert_allclose(logs[0].q_meas, base[0].q_meas, atol=1e-9, err_msg=cls.name)


def test_excitation_stays_within_limits_and_moves(setup) -> None:
    cfg, _, streams = setup
    r = cfg.env.robot
    for s in streams:
        assert np.all(np.abs(s.qd) <= r.qd_limit * cfg.sysid.excite.limit_fraction + 1e-9)
        assert np.all(np.abs(s.qdd) <= r.qdd_limit * cfg.sysid.excite.limit_fraction + 1e-6)
        assert np.ptp(s.q, axis=0).min() > 0.2  # every planar joint moves
        q_ur, qd_ur, _, _ = s.ur(PlanConfig())
        assert np.abs(qd_ur[:, [0, 4, 5]]).max() == 0.0  # the others hold
        np.testing.assert_allclose(q_ur[:, [0, 4, 5]], np.tile(PlanConfig().for_wrist("paper").ur_held, (len(q_ur), 1)))
    assert max(np.abs(s.qd).max() for s in streams) > 0.8 * r.qd_limit  # fast parts exist


def test_trajectories_skip_contacts_and_hits_still_see_them(setup) -> None:
    _, sim, streams = setup
    s = streams[0]
    grid = np.arange(int(s.time[-1] / sim.dt) + 1) * sim.dt
    q_ref, qd_ref = (a[None] for a in hermite(s.time, s.q, s.qd, grid))
    q, qd = sim.simulate(q_ref, qd_ref, q_ref[:, 0], qd_ref[:, 0])
    full = sim._run(q_ref, qd_ref, q_ref[:, 0], qd_ref[:, 0], (), ("qpos", "qvel"), contacts=True)
    np.testing.assert_allclose(q, full["qpos"], atol=1e-12)
    np.testing.assert_allclose(qd, full["qvel"], atol=1e-12)
    down, up = (np.tile(np.array(v), (1, 300, 1)) for v in ([1.2, 0.0, 0.0], [-1.2, 0.0, 0.0]))
    refs = np.concatenate([down, up])
    assert sim.hits_environment(refs, np.zeros_like(refs), refs[:, 0]).tolist() == [True, False]


def test_a_joint_driven_past_its_limit_stops_there(setup) -> None:
    # the trajectories run without the constraint pipeline unless a joint reaches its limit
    _, sim, _ = setup
    hi = sim.q_range[1, 1]
    q_ref = np.zeros((2, 3000, 3))
    q_ref[0, :, 1] = hi + 1.0  # the elbow commanded past its limit; the second arm stays inside
    q, _ = sim.simulate(q_ref, np.zeros_like(q_ref), np.zeros((2, 3)), np.zeros((2, 3)))
    # MuJoCo's soft limit lets it overshoot a little and settle just past; without the limit it reaches hi + 1
    assert abs(q[0, -1, 1] - hi) < 0.05 and q[0, :, 1].max() < hi + 0.5 and np.abs(q[1]).max() < 0.1


@pytest.mark.parametrize("name", list(HIDDEN))
def test_diagnose_names_hidden_effect(setup, name: str) -> None:
    cfg, sim, streams = setup
    seed = 100 + list(HIDDEN).index(name)
    value = hidden(name, seed)
    eff = get_effect(name)()
    logs = simulate_logs(streams, sim, cfg.sysid.synthetic, [(eff, value[None])])
    rep = report(diagnose(logs, cfg, progress=False))
    assert rep["effect"] == name, rep["ranking"][:3]
    found = np.atleast_1d(rep["params"]["values"][eff.params[0].name])
    value = value[:found.size]  # the first parameter (servo_gains: the stiffness scales)
    tol = HIDDEN[name][2]
    np.testing.assert_allclose(found, value, rtol=tol, err_msg=f"{name}: found {found}, hidden {value}")
    assert rep["gap_after"]["combined"] <= 0.5 * rep["gap_before"]["combined"]
    assert rep["where"]["joints"] and rep["where"]["windows"]
    folds = rep["folds"]  # the name holds on every fold, each refitted without its own logs
    assert folds["settled"] and folds["rounds"][0]["effect"] == name
    # a majority of folds (an effect of fast motion leaves a fold of slow logs alone)
    first = folds["rounds"][0]
    assert first["passes"] > folds["folds"] / 2 and first["median"] >= cfg.sysid.min_improvement
    assert sorted(i for f in folds["per_fold"] for i in f["logs"]) == sorted(log.name for log in logs)
    spans = rep["phases"]  # where the time went: the fold check and what is left run after the rounds began
    assert {"rounds", "folds", "what is left"} <= set(spans) and all(a <= b for a, b in spans.values())
    assert spans["rounds"][0] <= spans["folds"][0] <= spans["folds"][1]


def test_what_ran_beside_the_last_round_is_redone_when_it_names_an_effect(setup) -> None:
    # one round: the sparse regression and the learned actuator start on the nominal model beside
    # it, and must be redone on the model with the effect it names
    cfg, sim, streams = setup
    one = load_sysid_run(None, OVERRIDES + ["sysid.max_rounds=1"])
    eff = get_effect("delay")()
    logs = simulate_logs(streams, sim, cfg.sysid.synthetic, [(eff, hidden("delay", 100)[None])])
    d = diagnose(logs, one, progress=False)
    assert [e.name for e, _ in d.found] == ["delay"]
    assert d.gap_after.combined < 0.5 * d.gap_before.combined
    # what the report and plots show is the final model's simulation (with the learned model only if it
    # was trained on top of the delay), not what ran ahead on the nominal model
    model = d.base + d.found + ([(d.learned, np.zeros(0))] if d.learned is not None else [])
    _, q, qd = gap(d.sims["ds"], sim, model, one.sysid)
    np.testing.assert_allclose(d.sims["after"][0], q, atol=1e-12)
    np.testing.assert_allclose(d.sims["after"][1], qd, atol=1e-12)


def test_no_effect_is_named_without_one(setup) -> None:
    cfg, sim, streams = setup
    rep = report(diagnose(simulate_logs(streams, sim, cfg.sysid.synthetic), cfg, progress=False))
    assert rep["effect"] is None and rep["effects"] == []
    assert rep["gap_after"] == rep["gap_before"]
    assert not rep["learned_actuator"].get("accepted", False)  # nothing left for a network to learn


def test_two_stacked_effects_are_found_in_two_rounds(setup, monkeypatch) -> None:
    from np_throw.sysid import folds

    cfg, sim, streams = setup
    refitted: list[list[str]] = []  # the models the fold check refits
    refit = folds.refit
    monkeypatch.setattr(folds, "refit", lambda tr, s, base, found, *rest: refitted.append([e.name for e, _ in found])
                        or refit(tr, s, base, found, *rest))
    delay, visc = hidden("delay", 7), hidden("viscous_friction", 8)
    injected = [(get_effect("delay")(), delay[None]), (get_effect("viscous_friction")(), visc[None])]
    rep = report(diagnose(simulate_logs(streams, sim, cfg.sysid.synthetic, injected), cfg, progress=False))
    names = [e["effect"] for e in rep["effects"]]
    assert sorted(names) == ["delay", "viscous_friction"], names
    assert [r["effect"] for r in rep["folds"]["rounds"]] == names and rep["folds"]["settled"]
    # each fold refits the models as the rounds named them: the first effect alone, then both (the first
    # round's effect is judged as it was named, not with parameters traded against the second's); the
    # other refits are the contenders', one effect each
    k = rep["folds"]["folds"]
    assert refitted.count(names[:1]) == k and refitted.count(names) == k
    assert all(len(m) == 1 and m[0] not in names for m in refitted if m not in (names[:1], names))
    assert len(rep["rounds"]) >= 2 and rep["rounds"][0]["winner"] in names
    got = {e["effect"]: e["params"] for e in rep["effects"]}
    assert got["delay"]["delay"] == pytest.approx(delay[0], rel=0.1)
    # the wrist's small viscous torque trades off against the delay: 25 % + 1.5 N m s/rad
    np.testing.assert_allclose(got["viscous_friction"]["viscous"], visc, rtol=0.25, atol=1.5)


def test_fit_recovers_actuator_gains(setup) -> None:
    cfg, _, streams = setup
    truth = load_sysid_run(None, OVERRIDES)
    rng = np.random.default_rng(3)
    kp_scale, kd_scale = rng.uniform(0.6, 1.6, 3), rng.uniform(0.6, 1.6, 3)
    truth.env.robot.stiffness = list(np.asarray(cfg.env.robot.stiffness) * kp_scale)
    truth.env.robot.damping = list(np.asarray(cfg.env.robot.damping) * kd_scale)
    logs = simulate_logs(streams, ArmSim(truth.env), cfg.sysid.synthetic)
    fit = fit_gains(logs, cfg)
    np.testing.assert_allclose(fit.stiffness, truth.env.robot.stiffness, rtol=0.1)
    np.testing.assert_allclose(fit.damping, truth.env.robot.damping, rtol=0.25)  # damping is the weaker one
    assert fit.gap_after.combined < 0.5 * fit.gap_before.combined


def test_env_applies_identified_effects() -> None:
    from np_throw.envs import make_env

    def run(effects: list[dict]) -> np.ndarray:
        cfg = load_env_config(None, ["env.sim.timestep=0.002"])
        cfg.robot.effects = effects
        env = make_env(cfg, num_envs=2, seed=0, normalize=False)
        td = env.reset()
        for _ in range(4):
            td["action"] = torch.full((2, 3), 0.5)
            td = env.step(td)["next"]
        return env.base_env.sim.arm_q.copy()

    plain = run([])
    delayed = run([{"name": "delay", "params": {"delay": 0.05}}])
    assert np.abs(plain - delayed).max() > 1e-3  # the delayed arm lags behind
    weak = run([{"name": "torque_speed_limit", "params": {"drop": 0.95}}])  # a state effect, set every 10 ms
    assert np.abs(plain - weak).max() > 1e-4  # slower from the first steps on
    assert np.abs(plain - run([{"name": "torque_speed_limit", "params": {"drop": 0.0}}])).max() < 1e-9
    with pytest.raises(Exception, match="robot.effects"):
        load_env_config(None, ["env.robot.effects=[{name: teleport}]"])
    assert parse_effects([{"name": "lag", "params": {"tau": 0.02}}], 3)[0][1][0] == pytest.approx(0.02)


# ------------------------------------------------------------------ the learned actuator model


def random_actuator(scale: float, seed: int = 0):
    from np_throw.envs.actuator_net import LearnedActuator

    rng = np.random.default_rng(seed)
    weights = [(rng.normal(size=(8, 8)), rng.normal(size=8)), (scale * rng.normal(size=(8, 1)), np.zeros(1))]
    return LearnedActuator(weights, np.ones((5, 3)), np.full(3, 5.0), 0.01)


def test_learned_actuator_file_and_null(tmp_path: Path) -> None:
    from np_throw.envs.actuator_net import LearnedActuator

    net = random_actuator(1.0)
    back = LearnedActuator.load(net.save(tmp_path / "a.npz"))
    x = np.random.default_rng(1).normal(size=(5, 5, 3))
    np.testing.assert_allclose(back.acceleration(x), net.acceleration(x))
    q = np.cumsum(np.random.default_rng(2).normal(size=(2, 300, 3)), 1) * 1e-3
    qd = np.gradient(q, 1e-3, axis=1)
    null = random_actuator(0.0)  # zero output layer: no deficit, the command passes unchanged
    state = null.init_state(q[:, 0], qd[:, 0], np.zeros((2, 0)), 1e-3)
    out_q, out_qd = null.filter(q, qd, np.zeros((2, 0)), state, 1e-3)
    np.testing.assert_array_equal(out_q, q)
    np.testing.assert_array_equal(out_qd, qd)
    # chunked filtering (the env's steps) gives the same reference as one pass (identification)
    whole = net.filter(q, qd, np.zeros((2, 0)), net.init_state(q[:, 0], qd[:, 0], np.zeros((2, 0)), 1e-3), 1e-3)
    state = net.init_state(q[:, 0], qd[:, 0], np.zeros((2, 0)), 1e-3)
    parts = [net.filter(q[:, k:k + 50], qd[:, k:k + 50], np.zeros((2, 0)), state, 1e-3) for k in range(0, 300, 50)]
    np.testing.assert_allclose(np.concatenate([p[0] for p in parts], 1), whole[0], atol=1e-12)
    assert np.abs(whole[0] - q).max() > 1e-4
    (tmp_path / "bad.npz").write_bytes(b"not a model")
    with pytest.raises(ValueError, match="not a learned actuator"):
        LearnedActuator.load(tmp_path / "bad.npz")
    with pytest.raises(FileNotFoundError, match="diagnose writes it"):
        LearnedActuator.load(tmp_path / "none.npz")
    with pytest.raises(Exception, match="env.robot.actuator_model"):
        load_env_config(None, [f"env.robot.actuator_model={tmp_path / 'none.npz'}"])


def test_env_applies_the_learned_actuator(tmp_path: Path) -> None:
    from np_throw.envs import make_env

    def run(path: Path | None) -> np.ndarray:
        over = ["env.sim.timestep=0.002"] + ([f"env.robot.actuator_model={path}"] if path else [])
        env = make_env(load_env_config(None, over), num_envs=2, seed=0, normalize=False)
        td = env.reset()
        for _ in range(4):
            td["action"] = torch.full((2, 3), 0.5)
            td = env.step(td)["next"]
        return env.base_env.sim.arm_q.copy()

    plain = run(None)
    assert np.abs(plain - run(random_actuator(0.0).save(tmp_path / "null.npz"))).max() < 1e-9
    assert np.abs(plain - run(random_actuator(1.0).save(tmp_path / "net.npz"))).max() > 1e-4


def test_learned_actuator_learns_an_effect_it_has_no_form_for(setup) -> None:
    """Hidden speedJ-like velocity tracking that the network is given no form for: from 4 training
    trajectories it shrinks the held-out gap by at least 30 % (the issue's bar for unseen real
    logs; measured 44-46 % over network sizes, weight decays and periods)."""
    from np_throw.sysid.dataset import Dataset
    from np_throw.sysid.diagnose import split
    from np_throw.sysid.fitting import gap
    from np_throw.sysid.learned import learn_actuator

    cfg, sim, streams = setup
    eff = get_effect("velocity_tracking")()
    logs = simulate_logs(streams, sim, cfg.sysid.synthetic, [(eff, np.array([[10.0, 2.0, 1.8]]))])
    ds = Dataset.of(logs, sim.dt)
    tr, te = split(len(ds), cfg.sysid.holdout, cfg.sysid.seed)
    net, g_net, info = learn_actuator(ds.subset(tr), ds.subset(te), sim, [], cfg.sysid, progress=False)
    assert info["accepted"] and net is not None
    assert info["heldout_improvement"] >= 0.3, info
    assert gap(ds.subset(te), sim, [(net, np.zeros(0))], cfg.sysid)[0].combined == pytest.approx(
        info["heldout_gap"]["combined"])
    assert g_net.combined == pytest.approx(info["heldout_gap"]["combined"])


# ------------------------------------------------------------------ files


def write_rows(path: Path, rows: list[list[float]], header: str = ",".join(HARDWARE_HEADER)) -> Path:
    path.write_text(header + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n")
    return path


def good_rows(n: int = 5) -> list[list[float]]:
    return [[0.05 * i] + [0.1] * 30 for i in range(n)]


def test_fit_quality_flags_bounds_unidentified_and_tradeoffs() -> None:
    from np_throw.sysid.fitting import fit_quality

    x = np.array([0.2, 3.0, 0.004, 1.0])
    lo, hi = np.array([0.2, 0.0, 0.0, 0.0]), np.array([5.0, 6.0, 0.1, 2.0])
    null = np.array([1.0, 0.0, 0.0, 0.0])
    sd = np.array([0.01, 0.1, 0.003, 0.3])  # the third covers its null, the fourth is wider than half its value
    corr = np.eye(4)
    corr[0, 1] = corr[1, 0] = -0.93
    cov = corr * np.outer(sd, sd)
    q = fit_quality(x, 1.96 * sd, cov, lo, hi, null, ["gain", "viscous", "delay", "tau"])
    assert [(b["param"], b["bound"]) for b in q["at_bound"]] == [("gain", "lower")]
    assert [(u["param"], u["why"]) for u in q["unidentified"]] == [
        ("delay", "interval covers the nominal value"), ("tau", "interval wider than half the value")]
    assert q["correlated"] == [{"params": ["gain", "viscous"], "r": pytest.approx(-0.93)}]


def test_hardware_log_round_trip(setup, tmp_path: Path) -> None:
    cfg, sim, streams = setup
    (log,) = simulate_logs(streams[:1], sim, cfg.sysid.synthetic)
    write_hardware_log(tmp_path / "a.csv", log)
    text = (tmp_path / "a.csv").read_text().splitlines()
    assert text[0] == "Time,gtPos,gtVel,cmdPos,cmdVel,cmdJerk" and len(text[1].split(",")) == 31
    back = read_log(tmp_path / "a.csv")
    np.testing.assert_allclose(back.q_meas, log.q_meas, atol=1e-8)
    np.testing.assert_allclose(back.qd_cmd, log.qd_cmd, atol=1e-8)
    assert np.any(np.abs(np.diff(back.time) - 0.05) > 1e-4)  # jittered timestamps are kept as they are


def test_project_log_is_read(tmp_path: Path) -> None:
    t = np.linspace(0, 1, 11)
    a = np.tile(0.1 * np.arange(6.0), (11, 1))
    a[:, 4] = np.pi / 2 - 0.15  # wrist_2 where the default (paper) wrist holds it
    write_robot_log(tmp_path / "run.csv", t, a, a + 0.1, a + 0.2, a + 0.3)
    log = read_log(tmp_path / "run.csv")
    np.testing.assert_allclose(log.qd_meas, a + 0.3)
    from np_throw.sysid.dataset import Dataset

    ds = Dataset.of([log], 0.001)
    np.testing.assert_allclose(ds.qd_cmd[0, 0], [0.2, 0.3, 0.4])  # UR joints 1-3 are the planar ones


def test_a_log_with_the_wrist_on_the_other_side_is_refused(tmp_path: Path) -> None:
    from np_throw.planning.config import PlanConfig
    from np_throw.sysid.dataset import Dataset

    t = np.linspace(0, 1, 11)
    q = np.tile([0.0, -0.7, 1.4, -0.7, -np.pi / 2, np.pi], (11, 1))  # the flipped wrist's held joints
    write_robot_log(tmp_path / "flip.csv", t, q, 0 * q, q, 0 * q)
    log = read_log(tmp_path / "flip.csv")
    with pytest.raises(LogError, match=r"flip.csv: wrist_2 is logged at -1.571 rad .* \+1.571 .*robot.wrist=flipped"):
        Dataset.of([log], 0.001)
    flipped = PlanConfig().for_wrist("flipped")
    assert Dataset.of([log], 0.001, flipped).q0.shape == (1, 3)  # the matching map reads it
    q[:, 4] = 0.3  # no known wrist: the message gives the override
    write_robot_log(tmp_path / "odd.csv", t, q, 0 * q, q, 0 * q)
    with pytest.raises(LogError, match=r"plan.ur_held=\[0,0.3000,0\]"):
        Dataset.of([read_log(tmp_path / "odd.csv")], 0.001)


@pytest.mark.parametrize("case, pattern", [
    ("missing", r"bad.csv:4: expected 31 numbers .* got 30"),
    ("extra", r"bad.csv:3: expected 31 numbers .* got 32"),
    ("nan", r"bad.csv:5: gtVel\[2\] is nan"),
    ("text", r"bad.csv:2: cmdPos\[0\] is not a number"),
    ("time", r"bad.csv:5: time 0.1 s does not increase"),
    ("joints", r"bad.csv:2: .* 5 joints, the UR5e has 6"),
    ("header", r"bad.csv:1: unknown header"),
    ("empty", r"bad.csv:1: empty file"),
])
def test_bad_hardware_logs_name_file_and_line(tmp_path: Path, case: str, pattern: str) -> None:
    rows = good_rows()
    header = ",".join(HARDWARE_HEADER)
    if case == "missing":
        rows[2] = rows[2][:-1]
    elif case == "extra":
        rows[1] = rows[1] + [0.0]
    elif case == "nan":
        rows[3][1 + 6 + 2] = float("nan")
    elif case == "text":
        rows[0][1 + 12] = "abc"
    elif case == "time":
        rows[3][0] = 0.1
    elif case == "joints":
        rows = [[0.05 * i] + [0.1] * 25 for i in range(5)]
    elif case == "header":
        header = "t,q,qd"
    path = tmp_path / "bad.csv"
    if case == "empty":
        path.write_text("")
    else:
        write_rows(path, rows, header)
    with pytest.raises(LogError, match=pattern):
        read_log(path)


def test_bad_project_logs(tmp_path: Path) -> None:
    t = np.linspace(0, 1, 5)
    a = np.zeros((5, 6))
    write_robot_log(tmp_path / "r.csv", t, a, a, a, a)
    import pandas as pd

    df = pd.read_csv(tmp_path / "r.csv")
    df.drop(columns=["qd_meas_5"]).assign(extra=1.0).to_csv(tmp_path / "cols.csv", index=False)
    with pytest.raises(LogError, match=r"cols.csv:1: .*missing \['qd_meas_5'\], extra \['extra'\]"):
        read_log(tmp_path / "cols.csv")
    df.loc[2, "q_meas_1"] = float("nan")
    df.to_csv(tmp_path / "nan.csv", index=False)
    with pytest.raises(LogError, match=r"nan.csv:4: q_meas_1"):
        read_log(tmp_path / "nan.csv")


def test_cli_excite_diagnose_and_load_model(tmp_path: Path) -> None:
    over = ["env.sim.timestep=0.002", "sysid.excite.num_trajectories=4", "sysid.max_rounds=1"]
    run = [sys.executable, "-m", "np_throw.sysid"]
    out = subprocess.run(run + ["excite", "--out", str(tmp_path / "data"), "--simulate", "--inject",
                                "lag:tau=0.03", *over], capture_output=True, text=True, check=True)
    assert "wrote 4 excitation trajectories" in out.stdout
    assert len(list((tmp_path / "data" / "logs").glob("log_*.csv"))) == 4
    res = subprocess.run(run + ["diagnose", "--measured", str(tmp_path / "data" / "logs"), "--out", str(tmp_path / "d"),
                                "--quiet", *over], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert "missing effect: lag" in res.stdout
    rep = json.loads((tmp_path / "d" / "report.json").read_text())
    for key in ("effect", "params", "ranking", "gap_before", "gap_after", "where"):
        assert key in rep
    assert all(k in rep["ranking"][0] for k in ("effect", "heldout_gap", "delta_bic", "threshold", "near_miss"))
    assert all(set(r["quality"]) == {"at_bound", "unidentified", "correlated"} for r in rep["ranking"])
    assert "refit_frozen" in rep["ranking"][0] and "% / 10 %" in res.stdout  # improvement beside the threshold
    assert set(rep["sparse_regression"]["joints"]) == {"shoulder_lift", "elbow", "wrist_1"}
    assert "sparse regression of what is left" in res.stdout
    for png in ("fit_joints.png", "residuals.png"):
        assert (tmp_path / "d" / png).stat().st_size > 10_000
    env_cfg = load_env_config(tmp_path / "d" / "model.yaml")
    assert env_cfg.robot.effects[0]["name"] == "lag"
    assert load_config(tmp_path / "d" / "model.yaml").env.robot.effects == env_cfg.robot.effects
    fit = subprocess.run(run + ["fit", "--measured", str(tmp_path / "data" / "logs"), "--out", str(tmp_path / "f"),
                                *over, "sysid.gain_samples=8", "sysid.max_iter=2"], capture_output=True, text=True)
    assert fit.returncode == 0, fit.stderr
    gains = json.loads((tmp_path / "f" / "fit.json").read_text())
    assert gains["gap_after"]["combined"] <= gains["gap_before"]["combined"]
    assert load_env_config(tmp_path / "f" / "model.yaml").robot.stiffness == pytest.approx(gains["stiffness"])
    bad = subprocess.run(run + ["diagnose", "--measured", str(tmp_path / "nope.csv"), "--out", str(tmp_path / "x")],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "nope.csv: no such file" in bad.stderr


# ------------------------------------------------------------------ the object gap


def write_throw_set(tmp_path: Path, n: int, seed: int, truth: list) -> Path:
    from np_throw.sysid.throws import synthetic_throws, write_throws
    from np_throw.ur5e import write_trajectory

    cfg = load_sysid_run(None)
    throws, trajs = synthetic_throws(cfg.env, n, seed, truth)
    files = []
    for i, tr in enumerate(trajs):
        write_trajectory(tr, tmp_path / f"throw_{i:02d}")
        files.append(f"throw_{i:02d}/trajectory.csv")
    write_throws(tmp_path / "THROWS.csv", throws, files)
    return tmp_path / "THROWS.csv"


def test_diagnose_throws_recovers_hidden_dynamic_friction(tmp_path: Path) -> None:
    from np_throw.sysid.throws import DynamicFrictionError

    scale = float(np.random.default_rng(11).choice([np.random.default_rng(12).uniform(0.45, 0.7),
                                                    np.random.default_rng(13).uniform(1.4, 2.0)]))
    path = write_throw_set(tmp_path, 16, 5, [(DynamicFrictionError(), np.array([scale]))])
    res = subprocess.run([sys.executable, "-m", "np_throw.sysid", "diagnose-throws", "--measured", str(path),
                          "--out", str(tmp_path / "out"), "--quiet"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert rep["effect"] == "dynamic_friction", rep["ranking"]
    assert rep["params"]["values"]["mu_k_scale"] == pytest.approx(scale, rel=0.1)
    assert rep["gap_after"]["crossing_rms_m"] < 0.5 * rep["gap_before"]["crossing_rms_m"]
    assert load_env_config(tmp_path / "out" / "model.yaml").object.mu_k_scale == pytest.approx(
        rep["params"]["values"]["mu_k_scale"])
    assert (tmp_path / "out" / "throws.png").stat().st_size > 10_000


def test_diagnose_throws_control_and_bad_files(tmp_path: Path) -> None:
    from np_throw.sysid.throws import diagnose_throws, read_throws

    path = write_throw_set(tmp_path, 10, 6, [])
    rep = diagnose_throws(read_throws(path), load_sysid_run(None, ["sysid.throw_scan_points=9"]), tmp_path / "o",
                          progress=False)
    assert rep["effect"] is None
    import pandas as pd

    df = pd.read_csv(path)
    df.drop(columns=["crossing_x"]).to_csv(tmp_path / "cols.csv", index=False)
    with pytest.raises(LogError, match=r"cols.csv:1: .*missing \['crossing_x'\]"):
        read_throws(tmp_path / "cols.csv")
    bad = df.copy()
    bad.loc[3, "mu_k"] = float("nan")
    bad.to_csv(tmp_path / "nan.csv", index=False)
    with pytest.raises(LogError, match=r"nan.csv:5: mu_k is not a finite number"):
        read_throws(tmp_path / "nan.csv")
    bad = df.copy()
    bad.loc[1, "trajectory"] = "missing/trajectory.csv"
    bad.to_csv(tmp_path / "traj.csv", index=False)
    with pytest.raises(LogError, match=r"traj.csv:3: trajectory 'missing/trajectory.csv'"):
        read_throws(tmp_path / "traj.csv")


def test_sparse_regression_recovers_a_hidden_term() -> None:
    """STLSQ keeps the two true features of a synthetic residual and drops the rest; ``propose``
    names the velocity-tracking term hidden in fabricated logs."""
    from np_throw.sysid.dataset import Dataset
    from np_throw.sysid.sparse import propose, stlsq

    rng = np.random.default_rng(0)
    x = rng.normal(size=(2000, 8))
    y = 3.0 * x[:, 2] - 0.5 * x[:, 5] + 0.05 * rng.normal(size=2000)
    coef = stlsq(x, y, threshold=0.1)
    assert np.flatnonzero(coef).tolist() == [2, 5]
    np.testing.assert_allclose(coef[[2, 5]], [3.0, -0.5], rtol=0.05)

    n_logs, n = 6, 80
    t = np.tile(np.arange(n) * 0.05, (n_logs, 1))
    phase = rng.uniform(0, 6, (n_logs, 1, 3))
    qd_cmd = 1.5 * np.sin(2.0 * t[..., None] + phase)
    q_cmd = np.cumsum(qd_cmd, axis=1) * 0.05
    qd_meas = qd_cmd - 0.2 * np.sin(5.0 * t[..., None] + 2 * phase)  # a tracking error of its own
    q_meas = np.cumsum(qd_meas, axis=1) * 0.05
    e_qd = qd_cmd - qd_meas
    missed = 2.5 * e_qd  # the acceleration the model misses: velocity-error feedback
    qd_sim = qd_meas - np.cumsum(missed, axis=1) * 0.05
    mask = np.ones((n_logs, n), dtype=bool)
    mask[:, 0] = False
    zeros = np.zeros((n_logs, 1, 3))
    ds = Dataset([None] * n_logs, 0.001, zeros, zeros, zeros[:, 0], zeros[:, 0], t / 0.001, mask, q_meas, qd_meas,
                 q_cmd, qd_cmd, t)
    rep = propose(ds, qd_sim, train=[0, 1, 2, 3], test=[4, 5], qd_limit=3.0)
    for joint in ("shoulder_lift", "elbow", "wrist_1"):
        terms = {tm["feature"]: tm["coef"] for tm in rep["joints"][joint]["terms"]}
        assert max(terms, key=lambda k: abs(terms[k])) == "e_qd", terms
        assert terms["e_qd"] == pytest.approx(2.5, rel=0.15) and rep["joints"][joint]["r2_heldout"] > 0.8
    assert "velocity-error feedback" in rep["summary"]


def test_screen_holds_the_found_effects_and_the_joint_refit_moves_them() -> None:
    from np_throw.sysid.fitting import _bounds, fit_effect

    sc = load_sysid_run(None, []).sysid
    delay, visc = get_effect("delay")(), get_effect("viscous_friction")()
    (dlo, dhi), (vlo, vhi) = _bounds(delay), _bounds(visc)
    lo, span = np.concatenate([dlo, vlo]), np.concatenate([dhi - dlo, vhi - vlo])
    target = lo + np.array([0.3, 0.5, 0.4, 0.6]) * span
    coupling = np.eye(4) + 0.5 * np.eye(4, k=1) + 0.5 * np.eye(4, k=-1)  # the delay trades off with the shoulder

    def resid(free: list, x: np.ndarray) -> np.ndarray:  # a quadratic bowl in the stacked parameters
        assert [e.name for e in free] == ["delay", "viscous_friction"]
        return coupling @ ((x - target[:, None]) / span[:, None])

    found = [(delay, target[:1] * 0.5)]
    screen = fit_effect(resid, visc, sc, found, joint=False)
    assert not screen.joint and screen.found[0][1] == pytest.approx(target[0] * 0.5)  # held where it was
    assert np.isnan(screen.found_ci[0]).all() and np.isfinite(screen.ci).all()
    assert not np.allclose(screen.params, target[1:], rtol=1e-3)  # the held delay pulls the shoulder off
    joint = fit_effect(resid, visc, sc, found, screen=screen)
    assert joint.joint and joint.rss < 1e-3 * screen.rss
    np.testing.assert_allclose(np.concatenate([joint.found[0][1], joint.params]), target, rtol=1e-3)


def test_rounds_fitted_in_threads_rank_as_one_after_the_other() -> None:
    import time

    from np_throw.sysid.fitting import Fit, bic
    from np_throw.sysid.naming import Problem, name_effects

    sc = load_sysid_run(None, []).sysid
    # how much of the gap each candidate removes; pairs tie, and a tie ranks in the candidates' order
    worth = {name: 0.05 * (i // 2) for i, name in enumerate(EFFECTS)}
    m = 1000

    class FakeGap:
        def __init__(self, found: list) -> None:
            self.combined = 1.0 - sum(worth[e.name] for e, _ in found) / 2
            self.per_log = np.full(3, self.combined)

        def as_dict(self) -> dict:
            return {"combined": self.combined}

    def fit(eff, found, joint=True, screen=None, prior=None) -> Fit:
        time.sleep(float(np.random.default_rng().uniform(0, 0.02)))  # finish in any order
        rss = m * FakeGap(found + [(eff, None)]).combined ** 2
        p = eff.null(3)
        return Fit(eff, p, np.zeros_like(p), list(found), [], rss, m, bic(rss, m, p.size), None, joint, p, None)

    def problem(workers: int) -> Problem:
        return Problem(EFFECTS, fit, FakeGap, lambda found: m * FakeGap(found).combined ** 2, workers=workers)

    one_by_one = name_effects(problem(1), sc, progress=False)
    side_by_side = name_effects(problem(3), sc, progress=False)
    assert [r.ranking for r in side_by_side[0]] == [r.ranking for r in one_by_one[0]]
    named = [e.name for e, _ in one_by_one[1]]
    assert [e.name for e, _ in side_by_side[1]] == named and len(named) == 3


def test_learned_actuator_gradient_matches_autograd() -> None:
    from np_throw.envs.actuator_net import INPUT_CLIP, N_INPUTS
    from np_throw.sysid.learned import Windows, unroll_loss

    rng = np.random.default_rng(3)
    b, w, j = 4, 7, 3
    arrays = [rng.normal(0, 1, (b, w + 1, j)) for _ in range(5)]
    arrays[1] *= 8.0  # some accelerations far outside the input clip
    arrays[3] *= 8.0  # and deficits: the clip then cuts the unroll's feedback
    inside = (rng.uniform(size=(b, w + 1, 1)) > 0.2).astype(float)
    scale, out_h = rng.uniform(0.5, 2.0, (j, 5)), rng.uniform(0.01, 0.1, j)
    win = Windows(*arrays, inside, scale, out_h, 0.01, 1e-3, 1e-2)
    sizes = [N_INPUTS, 6, 5, 1]
    layers = [(rng.normal(0, 0.7, (sizes[k + 1], sizes[k])), rng.normal(0, 0.3, sizes[k + 1])) for k in range(3)]
    loss, grads = unroll_loss(layers, win)

    tl = [(torch.tensor(wt, requires_grad=True), torch.tensor(bias, requires_grad=True)) for wt, bias in layers]
    qd, qdd, lead, tq, tqd, m = (torch.tensor(a) for a in (*arrays, inside))
    dq, dqd, err = tq[:, 0], tqd[:, 0], 0.0
    for n in range(w):
        x = torch.stack([qd[:, n], qdd[:, n], dq, dqd, lead[:, n]], dim=2) / torch.tensor(scale)
        y = torch.cat([torch.clamp(x, -INPUT_CLIP, INPUT_CLIP), torch.eye(j).double().expand(b, j, j)], -1)
        for wt, bias in tl[:-1]:
            y = torch.tanh(y @ wt.T + bias)
        a_h = (y @ tl[-1][0].T + tl[-1][1])[..., 0] * torch.tensor(out_h)
        dq, dqd = dq + (dqd + 0.5 * a_h) * win.h, dqd + a_h
        err = err + (m[:, n + 1] * (((dq - tq[:, n + 1]) / 1e-3) ** 2 + ((dqd - tqd[:, n + 1]) / 1e-2) ** 2)).sum()
    ref = err / (float(m[:, 1:].sum()) * j * 2)
    ref.backward()
    assert loss == pytest.approx(float(ref.detach()), rel=1e-12)
    for (gw, gb), (tw, tb) in zip(grads, tl, strict=True):
        np.testing.assert_allclose(gw, tw.grad.numpy(), rtol=1e-9, atol=1e-12 * np.abs(tw.grad.numpy()).max())
        np.testing.assert_allclose(gb, tb.grad.numpy(), rtol=1e-9, atol=1e-12 * np.abs(tb.grad.numpy()).max())


def test_the_fold_check_gives_the_same_report_in_one_thread_as_in_two(setup) -> None:
    """The folds are independent: fold_check in one thread repeats diagnose's (sysid.workers = 2);
    with sysid.fold_learned each fold also scores the learned actuator model trained on it."""
    from dataclasses import replace

    from np_throw.sysid.folds import fold_check, fold_lines

    cfg, sim, streams = setup
    eff = get_effect("delay")()
    logs = simulate_logs(streams, sim, cfg.sysid.synthetic, [(eff, hidden("delay", 7)[None])])
    d = diagnose(logs, cfg, progress=False)
    assert d.folds is not None and d.folds["settled"]
    memo: dict = {}
    one = fold_check(d.sims["ds"], lambda: ArmSim(cfg.env), d.base, d.rounds, d.found, replace(cfg.sysid, workers=1),
                     memo)
    assert one == d.folds
    # a second call with the same memo (diagnose's redo after a last round that names an effect) refits
    # nothing it has already fitted, and reports the same
    kept = dict(memo)
    assert memo and fold_check(d.sims["ds"], lambda: ArmSim(cfg.env), d.base, d.rounds, d.found, cfg.sysid, memo) == one
    assert memo.keys() == kept.keys() and all(memo[k] is kept[k] for k in kept)
    # sysid.fold_learned: the learned actuator model trained and scored on each fold as well
    quick = replace(cfg.sysid, fold_learned=True, learned=replace(cfg.sysid.learned, iterations=20))
    full = fold_check(d.sims["ds"], lambda: ArmSim(cfg.env), d.base, d.rounds, d.found, quick)
    assert full["rounds"] == d.folds["rounds"]  # the effects' part is unchanged
    assert len(full["with_learned"]["pos_gap_reduction_per_fold"]) == full["folds"]
    assert all(np.isfinite(f["gap_learned"]["pos_rms_rad"]) for f in full["per_fold"])
    assert any("learned actuator model trained per fold" in line for line in fold_lines(full))


def test_a_fold_refit_from_the_shared_linearization_lands_where_its_own_fit_does(setup) -> None:
    """The folds share one Jacobian of a model over every log (``folds.linearize``): its rows of a
    subset of logs are that subset's residual and Jacobian, and the chord refit from them reaches
    the fit that takes its own Jacobian every iteration."""
    from dataclasses import replace

    from np_throw.sysid.dataset import Dataset
    from np_throw.sysid.folds import linearize, refit

    cfg, sim, streams = setup
    eff = get_effect("viscous_friction")()
    visc = hidden("viscous_friction", 3)
    ds = Dataset.of(simulate_logs(streams, sim, cfg.sysid.synthetic, [(eff, visc[None])]), sim.dt)
    loose = replace(cfg.sysid, fold_max_iter=25)
    start = refit(ds, sim, [], [(eff, 1.2 * visc)], loose)  # as named: fitted on every log
    idx = [0, 2, 3, 5]  # a fold's training logs, which move it
    train = ds.subset(idx)
    r0, jac = linearize(ds, sim, [], start, cfg.sysid)
    keep = ds.residual_rows(idx)
    assert keep.sum() == r0.size - ds.subset([1, 4]).mask.sum() * 6
    np.testing.assert_allclose(r0[keep], linearize(train, sim, [], start, cfg.sysid)[0], rtol=0, atol=1e-9)
    chord = refit(train, sim, [], start, loose, (r0[keep], jac[keep]))
    own = refit(train, sim, [], start, loose)
    test = ds.subset([1, 4])
    g_null, g_chord, g_own = (gap(test, sim, m, cfg.sysid)[0].combined for m in ([], chord, own))
    assert g_chord < 0.5 * g_null and g_chord == pytest.approx(g_own, rel=0.01), (g_null, g_chord, g_own)
    assert not np.allclose(chord[0][1], start[0][1], rtol=1e-3)  # the fold's logs moved it ...
    np.testing.assert_allclose(chord[0][1], own[0][1], rtol=0.01)  # ... to where its own fit goes


def test_folds_split_by_trajectory() -> None:
    from np_throw.sysid.folds import fold_indices

    folds = fold_indices(13, 5, seed=0)
    assert sorted(i for f in folds for i in f) == list(range(13)) and sorted(map(len, folds)) == [2, 2, 3, 3, 3]
    assert fold_indices(13, 5, seed=1) != folds
    with pytest.raises(ValueError, match="folds"):
        fold_indices(3, 5, seed=0)


def test_the_folds_verdict_confirms_flags_or_rejects_a_round() -> None:
    """An effect passing on most folds with no contender beating it there is confirmed; one that
    misses the bar or loses to a contender but still shrinks most folds' gaps by a near miss stays,
    flagged unsettled; one that does not is rejected (diagnose's model stops before it)."""
    from np_throw.sysid.config import SysidConfig
    from np_throw.sysid.folds import verdict

    cfg = SysidConfig()  # threshold 10 %, near miss 5 %
    imp = np.array([0.12, 0.15, 0.11, 0.06, 0.14])
    assert verdict(imp, {"lag": 0}, cfg) == "confirmed"
    assert verdict(imp, {"lag": 3}, cfg) == "unsettled"  # a contender explains most folds better
    assert verdict(np.array([0.098, 0.061, 0.143, 0.09, 0.12]), {}, cfg) == "unsettled"  # at the bar
    assert verdict(np.array([0.02, 0.03, 0.12, 0.01, 0.11]), {"lag": 0}, cfg) == "rejected"
    assert verdict(np.array([0.2, 0.2, 0.2, 0.0, 0.0]), {}, cfg) == "confirmed"  # 3 of 5 is most


def test_the_sysid_benchmark_names_where_two_reports_differ() -> None:
    """bench_sysid compares the runs' reports: the path of the first difference, or None."""
    from np_throw.tools.bench_sysid import first_difference

    rep = {"effects": [{"effect": "servo_gains", "params": {"k": [1.0, 2.0]}}], "gap": 0.5}
    assert first_difference(rep, json.loads(json.dumps(rep))) is None
    other = json.loads(json.dumps(rep))
    other["effects"][0]["params"]["k"][1] = 2.5
    assert first_difference(rep, other) == "/effects[0]/params/k[1] (2.0 against 2.5)"
    assert first_difference(rep, {"effects": []}) == "/effects (lengths 1 and 0)"
    assert first_difference(rep, {"effects": rep["effects"]}) == "/gap (only in one)"
