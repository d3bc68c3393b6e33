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
from test_reliability import one_error_line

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


# ------------------------------------------------------------------ 2. counts, output paths, argument order


def test_evaluate_refuses_a_count_it_could_not_hold_and_an_out_it_could_not_write(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from np_throw.evaluate import main

    base = ["--checkpoint", str(CHECKPOINT)]
    for argv, match in [(["--num-configs", str(10**18)], "--num-configs: expected an integer in"),
                        (["--num-configs", "10**18"], "--num-configs: expected an integer, got '10**18'"),
                        (["--batch", "0"], "--batch: expected an integer in [1,")]:
        assert match in error_line(main, base + argv, capsys)
    a_file = tmp_path / "f"
    a_file.write_text("x")
    configs = tmp_path / "ev" / "episodes.csv"
    configs.parent.mkdir()
    configs.write_text("q1\n0\n")
    for out, extra, match in [(a_file, [], "--out " + str(a_file) + ": is a file, not a directory"),
                              (a_file / "ev", [], "is a file, not a directory"),
                              (configs.parent, ["--configs", str(configs)], "is the input")]:
        line = error_line(main, [*base, "--num-configs", "8", "--out", str(out), *extra], capsys)
        assert line.startswith("error: --out") and match in line, line
    assert a_file.read_text() == "x" and configs.read_text() == "q1\n0\n"


REAL = ROOT.parent / "shared" / "data" / "ur5e_real"  # the real UR5e logs (read only)


@pytest.mark.parametrize("argv", [
    ["np_throw.evaluate", "--checkpoint", str(CHECKPOINT), "--num-configs", "200000", "--batch", "256"],
    ["np_throw.sysid", "diagnose", "--measured", str(REAL), "--out", "OUT", "--quiet"],
], ids=["evaluate", "sysid"])
def test_a_command_on_ctrl_c_says_interrupted_without_a_traceback(argv: list[str], tmp_path: Path) -> None:
    if "np_throw.sysid" in argv and not REAL.is_dir():
        pytest.skip(f"real logs not found at {REAL}")
    argv = [str(tmp_path / "out") if a == "OUT" else a for a in argv]
    # a shell's background job starts with SIGINT ignored, and Python keeps that: restore it
    proc = subprocess.Popen([sys.executable, "-m", *argv], cwd=ROOT, env=ENV, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        time.sleep(25)  # past the imports: in the work
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 130, err[-2000:]
    assert err.strip().splitlines()[-1] == "interrupted" and "Traceback" not in err, err[-2000:]


def test_bench_without_the_gym_baseline(capsys: pytest.CaptureFixture) -> None:
    from np_throw.bench import main

    result = main(["--num-envs", "4", "--steps", "1", "--gym-steps", "0"])
    assert result["gym_steps_per_s"] is None and result["ratio_vs_gym"] is None
    assert result["env_steps_per_s"] > 0 and "skipped: --gym-steps 0" in capsys.readouterr().out
    assert "--steps: expected an integer in [1," in error_line(main, ["--steps", "0"], capsys)


@pytest.mark.parametrize("text,match", [
    ("", "empty progress file"),
    ("iteration,frames,wall_time_s,mean_return\n1,128,1.0,0.5\n", "missing columns ['success_rate']"),
    ("iteration,frames,wall_time_s,success_rate,mean_return\n", "header but no rows"),
    ("iteration,frames,wall_time_s,success_rate,mean_return\n1,128,1.0,x,0.5\n", "success_rate = 'x'"),
])
def test_plot_names_the_progress_file_and_column(tmp_path: Path, capsys: pytest.CaptureFixture, text: str,
                                                 match: str) -> None:
    from np_throw.plot import main

    (tmp_path / "progress.csv").write_text(text)
    line = error_line(main, [str(tmp_path)], capsys)
    assert str(tmp_path / "progress.csv") in line and match in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["progress.csv"]


def test_plot_checks_its_out_before_drawing(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from np_throw.plot import main

    (tmp_path / "progress.csv").write_text("iteration,frames,wall_time_s,success_rate,mean_return\n1,128,1.0,0.5,1\n")
    a_file = tmp_path / "f"
    a_file.write_text("x")
    assert "is a file, not a directory" in error_line(main, [str(tmp_path), "--out", str(a_file / "d")], capsys)
    code, _ = in_process(main, [str(tmp_path), "--out", str(tmp_path / "fig")], capsys)
    assert code == 0 and (tmp_path / "fig" / "learning_curves.png").is_file()


def test_study_takes_overrides_after_the_options_and_checks_its_out(tmp_path: Path,
                                                                    capsys: pytest.CaptureFixture) -> None:
    from np_throw.study.__main__ import main

    argv = ["performance", "--checkpoint", str(CHECKPOINT), "--out", str(tmp_path / "o"), "--num-configs", "4",
            "--seeds", "0", "--no-progress", "env.sim.timestep=0.002"]  # the order docs/studies.md gives
    summary = main(argv)
    assert summary["episodes"] == 4
    assert "env.sim.timestep=0.002" in (tmp_path / "o" / "performance.md").read_text()
    (tmp_path / "f").write_text("x")
    argv[4] = str(tmp_path / "f")
    assert "is a file, not a directory" in error_line(main, argv, capsys)
    assert "--num-configs: expected an integer in" in error_line(main, [*argv[:5], "--num-configs", str(10**18)],
                                                                 capsys)


def test_train_refuses_a_run_dir_that_is_a_file(tmp_path: Path) -> None:
    (tmp_path / "f").write_text("x")
    line = one_error_line(run("np_throw.train", "--config", TINY, "--run-dir", str(tmp_path / "f" / "run")))
    assert "--run-dir" in line and "is a file, not a directory" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]


# ------------------------------------------------------------------ 3. sweep cells


def _grid(tmp_path: Path, cells: str) -> Path:
    path = tmp_path / "grid.yaml"
    path.write_text(f"config: {TINY}\nseeds: [0]\neval: {{num_configs: 8}}\ncells:\n{cells}")
    return path


def test_a_sweep_cell_named_by_a_number_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from np_throw.sweep import main

    line = error_line(main, ["--grid", str(_grid(tmp_path, "  1: [train.lr=1e-3]\n")), "--out", str(tmp_path / "o")],
                      capsys)
    assert "grid.cells.1" in line and "in quotes" in line
    assert not (tmp_path / "o").exists()


def test_a_failing_sweep_cell_is_one_line_naming_the_cell_and_its_log(tmp_path: Path,
                                                                       capsys: pytest.CaptureFixture) -> None:
    from np_throw.sweep import main

    grid = _grid(tmp_path, "  bad: [train.no_such_key=1]\n")
    line = error_line(main, ["--grid", str(grid), "--out", str(tmp_path / "o"), "--no-progress"], capsys)
    log = tmp_path / "o" / "runs" / "bad_s0" / "train.log"
    assert "cell bad_s0" in line and "failed (exit 2)" in line and str(log) in line, line
    assert "no_such_key" in log.read_text()
