"""Bad inputs on the robot path (deploy, plan, sysid): each refused with one line naming the file,
field or row, before anything moves or is written (docs/reliability.md)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_deploy import swing

import np_throw.deploy.__main__ as deploy_cli
from np_throw.checkpoint import SHIPPED_POLICY
from np_throw.ur5e import SUMMARY_FILE, TRAJECTORY_COLUMNS, file_sha256, write_trajectory

ROOT = Path(__file__).resolve().parents[1]


def sealed(out: Path) -> Path:
    """A small export as ``plan --out`` leaves it (the trajectory files and the summary.json that
    seals them), without planning; returns the directory."""
    csv, npz = write_trajectory(swing(), out)
    summary = {"exported": True, "robot_wrist": "paper",
               "trajectory": {"rate_hz": 500.0, "sha256": {p.name: file_sha256(p) for p in (csv, npz)}}}
    (out / SUMMARY_FILE).write_text(json.dumps(summary, indent=2))
    return out


def hashes(d: Path) -> dict[str, str]:
    """sha256 of every file under ``d`` (relative names)."""
    return {str(p.relative_to(d)): file_sha256(p) for p in sorted(d.rglob("*")) if p.is_file()}


def one_line(err: str, prefix: str) -> str:
    """The single stderr line of a failed command, which starts with ``prefix``."""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(prefix), err
    return lines[0]


@pytest.fixture
def no_motion(monkeypatch: pytest.MonkeyPatch) -> list:
    """deploy's stream replaced by a recorder: a test asserts it was never reached."""
    calls: list = []

    def stream(*args: object, **kw: object) -> None:
        calls.append(args)
        raise AssertionError("the robot was commanded")

    monkeypatch.setattr(deploy_cli, "stream", stream)
    return calls


# ------------------------------------------------------------------ 1. deploy --log


@pytest.mark.parametrize("target", ["trajectory.csv", "trajectory.npz", SUMMARY_FILE, ".", "trajectory.csv/log.csv",
                                    "log.txt"])
@pytest.mark.parametrize("name", ["trajectory.csv", "trajectory.npz"])
def test_deploy_checks_the_log_before_motion_and_never_writes_over_the_export(
        tmp_path: Path, capsys: pytest.CaptureFixture, no_motion: list, name: str, target: str) -> None:
    out = sealed(tmp_path / "throw")
    before = hashes(out)
    log = out / target
    code = deploy_cli.main(["--trajectory", str(out / name), "--dry-run", "--log", str(log)])
    line = one_line(capsys.readouterr().err, "error: --log")
    assert code == 2 and str(log) in line
    assert no_motion == [] and hashes(out) == before  # nothing streamed, nothing written or overwritten


# ------------------------------------------------------------------ 2. the seal's JSON


def _edit(summary: dict, case: str) -> str:
    if case == "exported_string":
        summary["exported"] = "false"
    elif case == "exported_missing":
        del summary["exported"]
    elif case == "sha256_string":
        summary["trajectory"]["sha256"] = "82447cb9"
    elif case == "sha256_not_hex":
        summary["trajectory"]["sha256"]["trajectory.csv"] = 12345
    elif case == "trajectory_list":
        summary["trajectory"] = []
    elif case == "robot_wrist":
        summary["robot_wrist"] = ["paper"]
    elif case == "key_twice":
        return json.dumps(summary)[:-1] + ', "exported": false}'
    elif case == "not_an_object":
        summary = [summary]
    return json.dumps(summary)


@pytest.mark.parametrize("case, field", [
    ("exported_string", "'exported'"), ("exported_missing", "'exported'"), ("sha256_string", "'trajectory.sha256'"),
    ("sha256_not_hex", "'trajectory.sha256.trajectory.csv'"), ("trajectory_list", "'trajectory'"),
    ("robot_wrist", "'robot_wrist'"), ("key_twice", "'exported' given twice"), ("not_an_object", "JSON object"),
])
def test_deploy_refuses_a_seal_with_a_field_of_the_wrong_type(
        tmp_path: Path, capsys: pytest.CaptureFixture, no_motion: list, case: str, field: str) -> None:
    out = sealed(tmp_path / "throw")
    summary = out / SUMMARY_FILE
    summary.write_text(_edit(json.loads(summary.read_text()), case))
    before = hashes(out)
    for extra in ([], ["--unplanned"]):  # --unplanned never overrides a refusal
        code = deploy_cli.main(["--trajectory", str(out / "trajectory.csv"), "--dry-run", *extra])
        line = one_line(capsys.readouterr().err, "refused (the robot did not move):")
        assert code == 1 and str(summary) in line and field in line, line
    assert no_motion == [] and hashes(out) == before


# ------------------------------------------------------------------ 3. the trajectory's layout


def test_deploy_names_a_repeated_column_and_an_array_of_the_wrong_shape(
        tmp_path: Path, capsys: pytest.CaptureFixture, no_motion: list) -> None:
    traj = swing()
    data = np.column_stack([traj.time, traj.q, traj.qd])
    cases = {}
    twice = tmp_path / "twice" / "trajectory.csv"  # a second qd_3 (pandas would rename it qd_3.1)
    twice.parent.mkdir()
    cols = [*TRAJECTORY_COLUMNS, "qd_3"]
    twice.write_text(",".join(cols) + "\n" + "\n".join(",".join(f"{v:.10g}" for v in [*row, 1.0]) for row in data))
    cases[twice] = ["column 'qd_3' given twice"]
    extra = tmp_path / "extra" / "trajectory.csv"  # a column that would not be streamed
    extra.parent.mkdir()
    extra.write_text(",".join([*TRAJECTORY_COLUMNS, "qdd_3"]) + "\n"
                     + "\n".join(",".join(f"{v:.10g}" for v in [*row, 0.0]) for row in data))
    cases[extra] = ["unexpected columns ['qdd_3']"]
    n = len(traj)
    for name, arrays, want in [("time_column", {"time": traj.time[:, None]}, ["'time'", f"({n}, 1)", "(T,)"]),
                               ("q_five", {"q": traj.q[:, :5]}, ["'q'", f"({n}, 5)", f"({n}, 6)"]),
                               ("qdd_short", {"qdd": traj.qdd[:-1]}, ["'qdd'", f"({n - 1}, 6)", f"({n}, 6)"])]:
        path = tmp_path / name / "trajectory.npz"
        path.parent.mkdir()
        np.savez(path, **{"time": traj.time, "q": traj.q, "qd": traj.qd, "qdd": traj.qdd, **arrays})
        cases[path] = want
    for path, want in cases.items():
        before = hashes(path.parent)
        code = deploy_cli.main(["--trajectory", str(path), "--dry-run", "--unplanned"])
        line = one_line(capsys.readouterr().err, f"error: {path}")
        assert code == 2 and all(w in line for w in want), line
        assert hashes(path.parent) == before
    assert no_motion == []


# ------------------------------------------------------------------ 4. plan's outputs


@pytest.mark.parametrize("flag,name,match", [
    ("--plot", "throw.txt", "expected a file ending in"),
    ("--plot", "file.png/throw.png", "is a file, not a directory"),
    ("--plot", ".", "is a directory"),
    ("--video", "throw.avi", "expected a file ending in"),
    ("--out", "file.png", "is a file, not a directory"),
])
def test_plan_checks_its_outputs_before_it_simulates(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                      capsys: pytest.CaptureFixture, flag: str, name: str,
                                                      match: str) -> None:
    import np_throw.planning.plan as plan_cli

    def never(*args: object, **kw: object) -> None:
        raise AssertionError("simulated before the outputs were checked")

    monkeypatch.setattr(plan_cli, "plan_throw", never)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "file.png").write_text("a file")
    checkpoint = ROOT / SHIPPED_POLICY
    before = hashes(tmp_path)
    code = plan_cli.main(["--checkpoint", str(checkpoint), "--target", "2.0", "0.15", "--object", "wood_block",
                          "--candidates", "2", flag, name])
    assert code == 2
    line = one_line(capsys.readouterr().err, "error:")
    assert flag in line and match in line, line
    assert hashes(tmp_path) == before
