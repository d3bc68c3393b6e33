"""Bad inputs and faults of the training and evaluation commands (train, evaluate, sweep, bench,
plot, study): each is one ``error:`` line naming the file, field or row and exit status 2 (or the
right behaviour) before any work starts, with nothing written."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from np_throw.checkpoint import SHIPPED_POLICY
from np_throw.cli import run_main

ROOT = Path(__file__).resolve().parents[1]
CHECKPOINT = ROOT / SHIPPED_POLICY
TINY = str(ROOT / "configs" / "tiny.yaml")
# train re-executes itself once without these; set, it starts in one import instead of two
MALLOC_ENV = {"MALLOC_MMAP_MAX_": "0", "MALLOC_TRIM_THRESHOLD_": "68719476736", "MALLOC_TOP_PAD_": "1073741824"}
ENV = {**os.environ, **MALLOC_ENV}


def run(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout,
                          env=ENV)


def one_error_line(res: subprocess.CompletedProcess) -> str:
    """The command failed as bad input: exit 2, one ``error:`` line and no traceback."""
    assert res.returncode == 2, (res.returncode, res.stderr[-2000:])
    assert "Traceback" not in res.stderr, res.stderr[-2000:]
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1, res.stderr
    return lines[0]


def in_process(main, argv: list[str], capsys: pytest.CaptureFixture) -> tuple[int, str]:
    """``main(argv)`` as its ``__main__`` runs it (through ``run_main``): exit code and stderr."""
    with pytest.raises(SystemExit) as exc:
        run_main(lambda: main(argv))
        raise SystemExit(0)
    return exc.value.code, capsys.readouterr().err


def error_line(main, argv: list[str], capsys: pytest.CaptureFixture) -> str:
    """The one ``error:`` line of ``main(argv)``, which must exit 2 (argparse's own errors:
    ``prog: error:``)."""
    code, err = in_process(main, argv, capsys)
    assert code == 2, err
    lines = [ln for ln in err.splitlines() if "error:" in ln]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# ------------------------------------------------------------------ 1. one trainer per run dir


def wait_for(cond, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.1)


def test_a_run_dir_trains_in_one_process_and_a_killed_holders_lock_is_taken_over(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    first = subprocess.Popen([sys.executable, "-m", "np_throw.train", "--config", TINY, "--run-dir", str(run_dir),
                              "train.total_frames=10000000"], cwd=ROOT, env=ENV,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        lock = run_dir / "train.lock"
        wait_for(lambda: lock.is_file() and f'"pid": {first.pid}' in lock.read_text())
        wait_for(lambda: (run_dir / "latest.pt").is_file())  # it trains
        for second in (["--run-dir", str(run_dir), "--resume"], ["--config", TINY, "--run-dir", str(run_dir)]):
            line = one_error_line(run("np_throw.train", *second))
            assert str(run_dir) in line and f"pid {first.pid}" in line, line
        assert first.poll() is None  # the holder trains on
        rows = (run_dir / "progress.csv").read_text().splitlines()[1:]
        iterations = [int(r.split(",")[0]) for r in rows]
        assert iterations == list(range(1, len(iterations) + 1))
    finally:
        first.send_signal(signal.SIGKILL)
        first.wait()
    third = run("np_throw.train", "--run-dir", str(run_dir), "--resume", "train.total_frames=128")
    assert third.returncode == 0, third.stderr[-2000:]
    assert f"took over the lock of pid {first.pid}" in third.stdout
    assert (run_dir / "train.lock").read_text() == ""  # released cleanly: the next one takes no stale lock
