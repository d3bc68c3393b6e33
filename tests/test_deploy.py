"""Deployment loop against a fake ur_rtde interface: timing, start move, stop paths, log."""

from __future__ import annotations

import math

import numpy as np
import pytest

from np_throw.deploy import DeployError, SimulatedRobot, UrRtdeRobot, VirtualClock, stream
from np_throw.deploy.__main__ import main
from np_throw.deploy.config import DeployConfig
from np_throw.ur5e import ROBOT_LOG_COLUMNS, Trajectory, read_robot_log, write_trajectory

RATE = 500.0
Q0 = np.array([0.0, -0.8, 1.6, 2.3 - math.pi, math.pi / 2, 0.0])  # the paper wrist (the default model)


def swing(duration: float = 0.5, amp: float = 0.2) -> Trajectory:
    """A rest-to-rest swing of the elbow: qd = A w sin(w t) over one period."""
    t = np.arange(int(round(duration * RATE)) + 1) / RATE
    w = 2 * math.pi / duration
    q = np.repeat(Q0[None], len(t), 0)
    qd = np.zeros_like(q)
    qdd = np.zeros_like(q)
    q[:, 2] += amp * (1 - np.cos(w * t))
    qd[:, 2] = amp * w * np.sin(w * t)
    qdd[:, 2] = amp * w**2 * np.cos(w * t)
    return Trajectory(time=t, q=q, qd=qd, qdd=qdd, jerk=np.zeros_like(q))


class FakeControl:
    """ur_rtde RTDEControlInterface look-alike: records each call with the clock's time and
    moves a SimulatedRobot; can raise on the k-th speedJ."""

    def __init__(self, clock: VirtualClock, robot: SimulatedRobot, fail_at: int | None = None,
                 exc: BaseException | None = None, start_offset: float = 0.0):
        self.clock, self.robot = clock, robot
        self.calls: list[tuple] = []
        self.fail_at, self.exc, self.start_offset = fail_at, exc, start_offset
        self.n_speedj = 0

    def moveJ(self, q, speed, acceleration):  # noqa: N802 - ur_rtde's name
        self.calls.append(("moveJ", self.clock.t, list(q), speed, acceleration))
        self.robot.move_j(np.asarray(q) + self.start_offset, speed, acceleration)
        return True

    def speedJ(self, qd, acceleration, time):  # noqa: N802
        if self.fail_at is not None and self.n_speedj == self.fail_at:
            raise self.exc
        self.n_speedj += 1
        self.calls.append(("speedJ", self.clock.t, list(qd), acceleration, time))
        self.robot.speed_j(np.asarray(qd), acceleration, time)
        return True

    def speedStop(self, a):  # noqa: N802
        self.calls.append(("speedStop", self.clock.t, a))
        return True

    def stopScript(self):  # noqa: N802
        self.calls.append(("stopScript", self.clock.t))

    def disconnect(self):
        self.calls.append(("disconnect", self.clock.t))


class FakeReceive:
    def __init__(self, robot: SimulatedRobot):
        self.robot = robot

    def getActualQ(self):  # noqa: N802
        return self.robot.actual_q().tolist()

    def getActualQd(self):  # noqa: N802
        return self.robot.actual_qd().tolist()

    def disconnect(self):
        pass


def rig(**kw):
    clock = VirtualClock(cost=kw.pop("cost", 0.0))
    sim = SimulatedRobot(np.zeros(6), 1.0 / RATE)
    control = FakeControl(clock, sim, **kw)
    return UrRtdeRobot(control, FakeReceive(sim)), control, clock


def names(control: FakeControl) -> list[str]:
    return [c[0] for c in control.calls]


def test_stream_timing_start_move_and_log(tmp_path):
    traj = swing()
    robot, control, _ = rig()
    cfg = DeployConfig()
    res = stream(traj, robot, cfg, control.clock, log=tmp_path / "log.csv")
    assert res.status == "completed" and res.samples_sent == len(traj)
    # the start move comes first, slowly, to the first sample
    first = control.calls[0]
    assert first[0] == "moveJ" and np.allclose(first[2], traj.q[0])
    assert first[3] == cfg.start_speed and first[4] == cfg.start_acceleration
    # one speedJ per sample, on the absolute 500 Hz schedule, with the sample's velocity
    sj = [c for c in control.calls if c[0] == "speedJ"]
    assert len(sj) == len(traj)
    times = np.array([c[1] for c in sj])
    assert np.allclose(np.diff(times), 1.0 / RATE)
    assert np.allclose(np.array([c[2] for c in sj]), traj.qd)
    assert all(c[3] == cfg.speedj_acceleration and c[4] == pytest.approx(1.0 / RATE) for c in sj)
    # a clean stop at the end
    assert names(control)[-1] == "speedStop"
    log = read_robot_log(tmp_path / "log.csv")
    assert list(log.columns) == ROBOT_LOG_COLUMNS and len(log) == len(traj)
    assert np.allclose(log[[f"q_cmd_{i}" for i in range(6)]].to_numpy(), traj.q)
    assert np.allclose(log[[f"qd_cmd_{i}" for i in range(6)]].to_numpy(), traj.qd)
    assert np.allclose(log["time"].to_numpy(), traj.time)
    assert np.abs(log[[f"q_meas_{i}" for i in range(6)]].to_numpy() - traj.q).max() < 0.01


def test_late_period_aborts_and_stops(tmp_path):
    robot, control, _ = rig(cost=0.006)  # each clock read costs 6 ms: periods start late
    with pytest.raises(DeployError, match="late"):
        stream(swing(), robot, DeployConfig(max_late=0.005), control.clock, log=tmp_path / "log.csv")
    assert names(control)[-1] == "speedStop"


def test_start_pose_not_reached_refuses():
    robot, control, _ = rig(start_offset=0.05)
    with pytest.raises(DeployError, match="start pose"):
        stream(swing(), robot, DeployConfig(), control.clock)
    assert "speedJ" not in names(control) and names(control)[-1] == "speedStop"


@pytest.mark.parametrize("exc", [RuntimeError("link lost"), KeyboardInterrupt()])
def test_error_and_ctrl_c_stop_cleanly_and_keep_the_log(tmp_path, exc):
    robot, control, _ = rig(fail_at=10, exc=exc)
    with pytest.raises(type(exc)):
        stream(swing(), robot, DeployConfig(), control.clock, log=tmp_path / "log.csv")
    calls = names(control)
    assert calls.count("speedJ") == 10 and calls[-1] == "speedStop"
    log = read_robot_log(tmp_path / "log.csv")
    assert len(log) == 11  # the 11th period was measured before its speedJ failed


def test_tracking_error_aborts():
    traj = swing()
    traj.q[50:, 2] += 0.5  # the command jumps away from where the robot is
    robot, control, _ = rig()
    with pytest.raises(DeployError, match="tracking error"):
        stream(traj, robot, DeployConfig(), control.clock)
    assert names(control)[-1] == "speedStop"


def test_rate_mismatch_and_moving_start_are_refused():
    robot, control, _ = rig()
    with pytest.raises(DeployError, match="Hz"):
        stream(swing(), robot, DeployConfig(rate=125.0), control.clock)
    moving = swing()
    moving.qd[0, 2] = 0.1
    with pytest.raises(DeployError, match="rest"):
        stream(moving, robot, DeployConfig(), control.clock)
    assert "moveJ" not in names(control)


def test_close_stops_script_and_disconnects():
    robot, control, _ = rig()
    robot.close()
    assert names(control) == ["stopScript", "disconnect"]


def test_cli_dry_run_writes_the_log(tmp_path, capsys):
    csv, _ = write_trajectory(swing(), tmp_path)
    assert main(["--trajectory", str(csv), "--dry-run", "--unplanned"]) == 0
    log = read_robot_log(tmp_path / "robot_log_dry_run.csv")
    assert len(log) == len(swing())
    assert "completed" in capsys.readouterr().out


def test_cli_refuses_a_trajectory_over_the_velocity_limit(tmp_path, capsys):
    fast = swing(duration=0.25, amp=0.4)  # peak qd = A w = 10 rad/s
    csv, _ = write_trajectory(fast, tmp_path)
    assert main(["--trajectory", str(csv), "--dry-run", "--unplanned"]) == 1
    err = capsys.readouterr().err
    assert "joint velocity limit" in err and "elbow" in err and "did not move" in err
    assert not (tmp_path / "robot_log_dry_run.csv").exists()


def test_cli_bad_input(tmp_path, capsys):
    assert main(["--trajectory", str(tmp_path / "none.csv"), "--dry-run"]) == 2
    assert "not found" in capsys.readouterr().err
    csv, _ = write_trajectory(swing(), tmp_path)
    assert main(["--trajectory", str(csv)]) == 2
    assert "--robot-ip" in capsys.readouterr().err
