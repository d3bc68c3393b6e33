"""Bad inputs of ``python -m np_throw.sysid`` (excite, fit, diagnose, diagnose-throws): each refused
with one line ``error: ...`` naming the file, field or row, exit status 2, before anything is
written (issue 44)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
from test_deploy import swing

import np_throw.sysid.__main__ as sysid_cli
from np_throw.sysid.config import QualityConfig
from np_throw.sysid.logs import read_log
from np_throw.sysid.quality import check_tracking
from np_throw.ur5e import file_sha256, write_trajectory

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "ur5e_real"  # the 13 real UR5e logs (read only)
needs_real = pytest.mark.skipif(not REAL.is_dir(), reason=f"real logs not found at {REAL}")
# keep a run that is not refused short (the code before these checks fitted, then wrote)
QUICK = ["sysid.gain_samples=4", "sysid.max_iter=1", "sysid.max_rounds=1", "sysid.scan_points=2",
         "sysid.throw_scan_points=2", "sysid.learned.enabled=false", "sysid.excite.num_trajectories=1"]
THROWS_HEADER = "trajectory,width,height,mass,mu_s,mu_k,crossing_z,crossing_x"
THROW_ROWS = ["throw_00/trajectory.csv,0.08,0.06,0.4,0.6,0.4,0.5,1.2",
              "throw_00/trajectory.csv,0.09,0.06,0.3,0.6,0.4,0.5,1.1"]


def state(d: Path) -> dict[str, str]:
    """Every file (its sha256) and directory under ``d``: what a refused command must leave as it was."""
    return {str(p.relative_to(d)): "dir" if p.is_dir() else file_sha256(p) for p in sorted(d.rglob("*"))}


def refused(argv: list[str], capsys: pytest.CaptureFixture) -> str:
    """Run the sysid command line; assert exit status 2 and a single ``error:`` line on stderr; return it."""
    with pytest.raises(SystemExit) as exc:
        sysid_cli.main(argv)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert exc.value.code == 2, err
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


def real_logs(d: Path, n: int = 2) -> list[Path]:
    """Copies of the first ``n`` real logs in ``d``."""
    d.mkdir(parents=True, exist_ok=True)
    return [Path(shutil.copy(p, d)) for p in sorted(REAL.glob("*.csv"))[:n]]


def edit_columns(path: Path, edit: str) -> None:
    """A hardware-layout log with measured shoulder and elbow swapped (gtPos[1] <-> gtPos[2]) or the
    measured elbow's sign flipped."""
    lines = path.read_text().splitlines()
    out = [lines[0]]
    for line in lines[1:]:
        c = line.split(",")
        if edit == "swap":
            c[2], c[3] = c[3], c[2]
        else:
            c[3] = repr(-float(c[3]))
        out.append(",".join(c))
    path.write_text("\n".join(out) + "\n")


def throws_csv(d: Path, rows: list[str] | None, name: str = "THROWS.csv") -> Path:
    """A THROWS.csv in ``d`` (rows None: an empty file) and the trajectory its rows name."""
    write_trajectory(swing(), d / "throw_00")
    path = d / name
    path.write_text("" if rows is None else "\n".join([THROWS_HEADER, *rows]) + "\n")
    return path


# ------------------------------------------------------------------ 1. measured vs commanded


@needs_real
def test_every_real_log_follows_its_commands() -> None:
    logs = [read_log(p) for p in sorted(REAL.glob("*.csv"))]
    assert len(logs) == 13
    check_tracking(logs, QualityConfig())  # raises on a log that fails


@needs_real
@pytest.mark.parametrize("edit", ["swap", "sign"])
@pytest.mark.parametrize("command", ["fit", "diagnose"])
def test_a_log_whose_joints_do_not_follow_their_commands_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture, command: str, edit: str) -> None:
    good, bad = real_logs(tmp_path / "logs")
    edit_columns(bad, edit)
    before = state(tmp_path)
    line = refused([command, "--measured", str(tmp_path / "logs"), "--out", str(tmp_path / "out"), "--quiet", *QUICK],
                   capsys)
    assert str(bad) in line and good.name not in line
    assert "q_meas_2 (elbow)" in line and "sysid.quality." in line
    if edit == "swap":
        assert "q_meas_1 (shoulder)" in line and "nearer (RMS) to q_cmd_2 (elbow)" in line
    else:
        assert "correlates -1.00 with its command" in line
    assert state(tmp_path) == before


# ------------------------------------------------------------------ 2. excite --inject


@pytest.mark.parametrize("args, names", [
    (["--inject", "delay:delay=0.03"], ["'delay:delay=0.03'", "needs --simulate"]),
    (["--simulate", "--inject", "delay:delay=abc"], ["'delay:delay=abc'", "delay = 'abc' is not a number"]),
    (["--simulate", "--inject", "delay:foo=1"], ["'delay:foo=1'", "no parameter 'foo'"]),
    (["--simulate", "--inject", "dleay:delay=0.03"], ["'dleay:delay=0.03'", "unknown effect 'dleay'"]),
    (["--simulate", "--inject", "delay:delay=0.5"], ["'delay:delay=0.5'", "delay=0.5 outside"]),
    (["--simulate", "--inject", "delay"], ["'delay'", "null value"]),
    (["--simulate", "--inject="], ["--inject ''", "no effect name"]),
], ids=["no_simulate", "not_a_number", "unknown_parameter", "unknown_effect", "out_of_bounds", "no_value", "empty"])
def test_excite_refuses_an_inject_it_would_not_apply(tmp_path: Path, capsys: pytest.CaptureFixture,
                                                     args: list[str], names: list[str]) -> None:
    before = state(tmp_path)
    line = refused(["excite", "--out", str(tmp_path / "out"), *args, *QUICK], capsys)
    assert all(n in line for n in names), line
    assert state(tmp_path) == before


# ------------------------------------------------------------------ 3. diagnose-throws objects


@pytest.mark.parametrize("rows, names", [
    ([THROW_ROWS[0], THROW_ROWS[1].replace(",0.09,", ",0.9,")], [":3: width = 0.9", "tray"]),
    ([THROW_ROWS[0].replace(",0.4,0.6,", ",-0.4,0.6,"), THROW_ROWS[1]], [":2: mass = -0.4"]),
    ([THROW_ROWS[0], THROW_ROWS[1].replace(",0.6,0.4,", ",0.6,7.0,")], [":3: mu_k = 7"]),
    ([], ["header but no rows"]),
    (None, ["empty throws file"]),
], ids=["wider_than_tray", "negative_mass", "mu_k_too_high", "header_only", "empty_file"])
def test_diagnose_throws_refuses_an_impossible_object_or_no_throws(
        tmp_path: Path, capsys: pytest.CaptureFixture, rows: list[str] | None, names: list[str]) -> None:
    path = throws_csv(tmp_path, rows)
    before = state(tmp_path)
    line = refused(["diagnose-throws", "--measured", str(path), "--out", str(tmp_path / "out"), "--quiet", *QUICK],
                   capsys)
    assert line.startswith(f"error: {path}") and all(n in line for n in names), line
    assert state(tmp_path) == before


# ------------------------------------------------------------------ 4. output paths


def _command(tmp_path: Path, command: str) -> list[str]:
    """A command line that would run, less --out."""
    if command == "excite":
        return ["excite", "--simulate", "--inject", "delay:delay=0.03"]
    if command == "diagnose-throws":
        return ["diagnose-throws", "--measured", str(throws_csv(tmp_path / "in", THROW_ROWS)), "--quiet"]
    real_logs(tmp_path / "in")
    return [command, "--measured", str(tmp_path / "in"), "--quiet"]


@pytest.mark.parametrize("case", ["file_as_dir", "config_as_output", "output_is_a_dir", "unwritable"])
@pytest.mark.parametrize("command", ["excite", "fit", "diagnose", "diagnose-throws"])
def test_outputs_are_checked_before_work(tmp_path: Path, capsys: pytest.CaptureFixture, command: str,
                                         case: str) -> None:
    if command in ("fit", "diagnose") and not REAL.is_dir():
        pytest.skip(f"real logs not found at {REAL}")
    if case == "unwritable" and os.geteuid() == 0:
        pytest.skip("root writes into a read-only directory")
    argv = _command(tmp_path, command)
    out = tmp_path / "out"
    first = "logs/log_00.csv" if command == "excite" else "model.yaml"  # a file the command writes
    extra: list[str] = []
    if case == "file_as_dir":  # --out is a file (an input log, a trajectory): refused as a directory
        out.write_text("not a directory\n")
        named = f"--out {out}: is a file"
    elif case == "config_as_output":  # the --config would be written over
        out.mkdir()
        target = out / ("excite_00.csv" if command == "excite" else "model.yaml")
        target.write_text("sysid: {}\n")
        extra = ["--config", str(target)]
        named = f"--out {target}: is the input"
    elif case == "output_is_a_dir":
        (out / first).mkdir(parents=True)
        named = f"--out {out / first}: is a directory"
    else:
        out.mkdir()
        out.chmod(0o555)
        named = f"--out {out}: cannot write"
    before = state(tmp_path)
    try:
        line = refused([*argv, "--out", str(out), *extra, *QUICK], capsys)
    finally:
        if out.is_dir():
            out.chmod(0o755)
    assert line.startswith(f"error: {named}"), line
    assert state(tmp_path) == before
