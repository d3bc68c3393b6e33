"""The input checks every command shares: YAML without repeated keys, the one strict CSV reader,
configuration tables, output paths checked before work, counts and Ctrl-C on the command line."""

from __future__ import annotations

import argparse
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from np_throw.cli import bounded_int
from np_throw.config import ConfigError, parse_override, read_yaml
from np_throw.envs.config import EnvConfig
from np_throw.paths import check_output_dir, check_output_file
from np_throw.rollout import CONFIG_COLUMNS, OBS_COLUMNS, read_configs
from np_throw.tables import read_csv, read_table

# ---------------------------------------------------------------- YAML


def test_a_yaml_key_given_twice_is_refused_with_both_lines(tmp_path: Path) -> None:
    p = tmp_path / "c.yaml"
    p.write_text("env:\n  sim:\n    timestep: 0.002\n    timestep: 0.001\n")
    with pytest.raises(ConfigError, match=r"c.yaml: .*key 'timestep' given twice \(lines 3 and 4\)"):
        read_yaml(p)
    p.write_text("env:\n  sim:\n    timestep: 0.002\nenv:\n  task: {}\n")  # a whole section twice
    with pytest.raises(ConfigError, match=r"key 'env' given twice \(lines 1 and 4\)"):
        read_yaml(p)
    p.write_text("env:\n  sim:\n    timestep: 0.002\n  task:\n    horizon: 32\n")  # the same name in two sections
    assert read_yaml(p)["env"]["sim"]["timestep"] == 0.002


def test_an_override_with_a_repeated_key_is_refused() -> None:
    with pytest.raises(ConfigError, match="given twice"):
        parse_override("env.sim={timestep: 0.002, timestep: 0.001}")
    assert parse_override("env.sim={timestep: 0.002, substeps: 4}")[1] == {"timestep": 0.002, "substeps": 4}


def test_a_sweep_grid_with_a_repeated_cell_is_refused(tmp_path: Path) -> None:
    from np_throw.sweep import read_yaml_any

    p = tmp_path / "grid.yaml"
    p.write_text("cells:\n  a: [train.lr=1e-3]\n  a: [train.lr=3e-4]\n")
    with pytest.raises(ConfigError, match="key 'a' given twice"):
        read_yaml_any(p)


# ---------------------------------------------------------------- tables


@pytest.mark.parametrize(("text", "match"), [
    ("", "empty test file"),
    ("\n\n", "empty test file"),
    ("a,b,a\n1,2,3\n", r":1: column 'a' given twice"),
    ("a,,b\n1,2,3\n", r":1: column 2 of the header has no name"),
    ("a,b\n", "has a header but no rows"),
])
def test_the_csv_reader_refuses_what_pandas_would_mend(tmp_path: Path, text: str, match: str) -> None:
    p = tmp_path / "t.csv"
    p.write_text(text)
    with pytest.raises(ValueError, match=match):
        read_csv(p, "test")
    assert list(read_csv(_write(tmp_path / "ok.csv", "a, b\n1,2\n"), "test").columns) == ["a", "b"]


def test_a_trajectory_with_a_repeated_column_is_refused_not_streamed_from_the_first(tmp_path: Path) -> None:
    from np_throw.ur5e import TRAJECTORY_COLUMNS, read_trajectory

    cols = [*TRAJECTORY_COLUMNS, "qd_3"]
    rows = "\n".join(",".join(["0.0" if c != "time" else str(k * 0.002) for c in cols]) for k in range(3))
    p = _write(tmp_path / "trajectory.csv", ",".join(cols) + "\n" + rows + "\n")
    with pytest.raises(ValueError, match=r"trajectory.csv:1: column 'qd_3' given twice"):
        read_trajectory(p)
    with pytest.raises(ValueError, match="given twice"):
        read_table(p, TRAJECTORY_COLUMNS, "trajectory")


def _configs_csv(path: Path, extra: dict[str, float] | None = None, row: dict[str, float] | None = None) -> Path:
    base = {"q1": -0.78, "q2": 1.57, "q3": -0.78, "r_t": 2.0, "z_t": 0.5, "mass": 0.5, "width": 0.1,
            "height": 0.1, "mu_s": 0.6, "mu_k": 0.5, **(row or {}), **(extra or {})}
    return _write(path, ",".join(base) + "\n" + ",".join(str(v) for v in base.values()) + "\n")


def test_configurations_check_the_observed_object_too(tmp_path: Path) -> None:
    cfg = EnvConfig()
    obs = {c: v for c, v in zip(OBS_COLUMNS, [0.5, 0.1, 0.1, 0.6, 0.5], strict=True)}
    assert len(read_configs(_configs_csv(tmp_path / "ok.csv", obs), cfg)) == 1
    with pytest.raises(ValueError, match=r"bad.csv:2: mass_obs = -0.5 is outside its physical range"):
        read_configs(_configs_csv(tmp_path / "bad.csv", {**obs, "mass_obs": -0.5}), cfg)
    with pytest.raises(ValueError, match=r"part.csv:1: has \['mass_obs'\] but not"):
        read_configs(_configs_csv(tmp_path / "part.csv", {"mass_obs": 0.5}), cfg)
    twice = _write(tmp_path / "twice.csv", ",".join([*CONFIG_COLUMNS, "mass"]) + "\n" + ",".join(["0.5"] * 11) + "\n")
    with pytest.raises(ValueError, match="column 'mass' given twice"):
        read_configs(twice, cfg)


# ---------------------------------------------------------------- output paths


def test_output_files_are_checked_before_work(tmp_path: Path) -> None:
    a_file = _write(tmp_path / "f.png", "x")
    for path, match in [(tmp_path, "is a directory"), (a_file / "plot.png", "f.png is a file, not a directory"),
                        (tmp_path / "plot.txt", r"expected a file ending in .png or .pdf"),
                        (a_file, "is the input")]:
        with pytest.raises(ValueError, match=f"--plot {path}: .*{match}"):
            check_output_file(path, "--plot", suffixes=(".png", ".pdf"), protect=[a_file])
    deep = tmp_path / "new" / "deeper" / "p.png"
    assert check_output_file(deep, "--plot", (".png",)) == deep
    assert not (tmp_path / "new").exists()  # nothing is created by the check
    with pytest.raises(ValueError, match="is a file, not a directory"):
        check_output_dir(a_file, "--out")
    with pytest.raises(ValueError, match="is a file, not a directory"):
        check_output_dir(a_file / "sub", "--out")
    assert check_output_dir(tmp_path / "run", "--run-dir") == tmp_path / "run"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.png"]  # no probe file left behind


# ---------------------------------------------------------------- command line


def test_bounded_int() -> None:
    parse = bounded_int(1, 1000)
    assert parse("7") == 7
    for text, match in [("0", r"in \[1, 1000\], got 0"), ("1001", "got 1001"), ("2.5", "expected an integer"),
                        ("10**18", "expected an integer")]:
        with pytest.raises(argparse.ArgumentTypeError, match=match):
            parse(text)


def test_ctrl_c_in_a_command_is_one_line_and_status_130(tmp_path: Path) -> None:
    code = textwrap.dedent("""
        from np_throw.cli import run_main
        def main():
            raise KeyboardInterrupt
        run_main(main)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 130 and out.stderr.strip() == "interrupted"


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path
