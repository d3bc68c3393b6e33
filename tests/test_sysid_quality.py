"""The quality check of measured logs (np_throw.sysid.quality) on copies of the real UR5e logs with
failures injected (np_throw.sysid.defects): each found, with its file and time, and handled as
docs/sysid.md says; the clean logs pass untouched."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import np_throw.sysid.__main__ as sysid_cli
from np_throw.sysid import defects
from np_throw.sysid.config import QualityConfig
from np_throw.sysid.logs import read_log
from np_throw.sysid.quality import check_logs, inspect_log, time_offset

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "ur5e_real"  # the 13 real UR5e logs (read only)
pytestmark = pytest.mark.skipif(not REAL.is_dir(), reason=f"real logs not found at {REAL}")
CFG = QualityConfig()


def real(i: int = 0):
    """Real log ``i`` (sorted by name), as the commands read it."""
    return read_log(sorted(REAL.glob("*.csv"))[i], strict=False)


def test_the_real_logs_pass_untouched() -> None:
    logs = [read_log(p, strict=False) for p in sorted(REAL.glob("*.csv"))]
    kept, reports = check_logs(logs, CFG)
    assert not any(r.affected for r in reports), [r.line() for r in reports if r.affected]
    for a, b in zip(logs, kept, strict=True):
        assert np.array_equal(a.time, b.time) and np.array_equal(a.q_meas, b.q_meas)
    offsets = [r.offset_s for r in reports]
    assert all(0 < o < 0.05 for o in offsets)  # the servo lag: the measurement follows the command


@pytest.mark.parametrize("name,what,action", [
    ("stop", "stop", "cut"), ("bad_row", "bad row", "kept"), ("repeat", "time", "kept"),
    ("time_back", "time", "kept"), ("glitch", "glitch", "kept"), ("gap", "gap", "kept"),
    ("dead_joint", "dead joint", "refused"),
])
def test_each_injected_failure_is_found_at_its_time_and_handled(name: str, what: str, action: str) -> None:
    log = real(3)
    bad = defects.DEFECTS[name](log)
    clean, rep = inspect_log(bad, CFG)
    assert [f["what"] for f in rep.found] == [what], rep.found
    assert rep.action == action, rep.line()
    at = defects.AT.get(name)
    # the sample the failure starts at (a gap: the last one before it)
    t_at = None if at is None else log.time[defects._row(log, at) - (name == "gap")]
    if at is not None:
        assert abs(rep.found[0]["t_s"] - t_at) < 1e-3, rep.found
    if action == "refused":
        assert clean is None and "never moves" in rep.why
        return
    assert np.isfinite(clean.q_meas).all() and (np.diff(clean.time) > 0).all()
    if name == "stop":  # kept before the freeze, less the braking margin
        assert t_at - CFG.stop_margin - 0.06 < clean.time[-1] < t_at - CFG.stop_margin
    elif name == "glitch":  # the glitched sample is gone, the others stay
        assert len(clean.time) == len(log.time) - 1
        assert np.abs(clean.q_meas - np.delete(log.q_meas, defects._row(log, at), axis=0)).max() == 0
    elif name in ("repeat", "time_back", "bad_row"):
        assert len(clean.time) == len(log.time) - (name == "bad_row")
    line = rep.line()
    assert line.startswith(log.path) and rep.found[0]["detail"] in line


def test_a_log_out_of_step_is_realigned_with_the_others() -> None:
    logs = [real(i) for i in range(5)]
    logs[2] = defects.offset(logs[2], late=0.1)
    assert time_offset(logs[2], CFG) == pytest.approx(time_offset(logs[1], CFG) + 0.1, abs=0.02)
    kept, reports = check_logs(logs, CFG)
    assert [r.affected for r in reports] == [False, False, True, False, False]
    assert reports[2].found[0]["what"] == "offset" and "realigned" in reports[2].line()
    assert abs(time_offset(kept[2], CFG) - np.median([r.offset_s for r in reports])) < 0.02


def test_a_log_cut_while_written_loses_its_last_line_only(tmp_path: Path) -> None:
    src = sorted(REAL.glob("*.csv"))[0]
    text = src.read_text().splitlines()
    path = tmp_path / src.name
    path.write_text("\n".join(text[:-1] + [text[-1][:40]]) + "\n")
    with pytest.raises(ValueError, match=":65: expected 31 numbers"):
        read_log(path)  # strict: the file as it is
    clean, rep = inspect_log(read_log(path, strict=False), CFG)
    assert rep.found[0]["what"] == "bad row" and rep.found[0]["line"] == len(text)
    assert len(clean.time) == len(text) - 2


def test_nothing_usable_is_an_error_naming_each_refusal() -> None:
    logs = [defects.dead_joint(real(0)), defects.stop(real(1), t=0.1)]
    with pytest.raises(ValueError, match="0 usable logs of 2") as err:
        check_logs(logs, CFG)
    assert "never moves" in str(err.value) and "s left" in str(err.value)


def test_fit_reports_every_log_and_says_which_were_affected(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture) -> None:
    logs = tmp_path / "logs"
    logs.mkdir()
    for p in sorted(REAL.glob("*.csv"))[:4]:
        shutil.copy(p, logs)
    done = defects.inject(logs, tmp_path / "bad", ["stop=0,1", "glitch=2"])
    assert [d["defect"] for d in done] == ["stop", "stop", "glitch"]
    sysid_cli.main(["fit", "--measured", str(tmp_path / "bad"), "--out", str(tmp_path / "out"), "--quiet",
                    "sysid.gain_samples=4", "sysid.max_iter=1"])
    out = capsys.readouterr().out.splitlines()
    affected = [ln for ln in out if ln.startswith(str(tmp_path))]
    assert len(affected) == 3 and all(str(tmp_path / "bad") in ln for ln in affected)
    assert sum("protective stop" in ln and "-> cut" in ln for ln in affected) == 2
    entries = json.loads((tmp_path / "out" / "fit.json").read_text())["logs"]
    assert [Path(e["file"]).name for e in entries] == sorted(p.name for p in logs.glob("*.csv"))
    assert [e["action"] for e in entries] == ["cut", "cut", "kept", "kept"]
    assert entries[3]["found"] == [] and entries[2]["found"][0]["what"] == "glitch"


@pytest.mark.slow
def test_diagnose_names_the_same_effects_with_stops_and_glitches(tmp_path: Path) -> None:
    """The issue's measurement (~4 min): the real logs clean and with two protective stops and
    the other failures injected give the same named effects and a held-out gap within 10 %."""
    results = {}
    for label, items in (("clean", []), ("failures", ["stop=0,1", "bad_row=2", "repeat=3", "time_back=4",
                                                      "glitch=5", "gap=6", "offset=8"])):
        measured = tmp_path / label
        defects.inject(REAL, measured, items)
        sysid_cli.main(["diagnose", "--measured", str(measured), "--out", str(tmp_path / f"out_{label}"), "--quiet",
                        "env.sim.timestep=0.001"])  # as docs/sysid.md runs it
        results[label] = json.loads((tmp_path / f"out_{label}" / "report.json").read_text())
    names = {k: [e["effect"] for e in r["effects"]] for k, r in results.items()}
    assert names["clean"] and names["clean"] == names["failures"], names
    for key in ("combined", "pos_rms_rad"):
        gaps = {k: r["gap_after"][key] for k, r in results.items()}
        assert abs(gaps["failures"] / gaps["clean"] - 1) < 0.1, (key, gaps)


def test_diagnose_throws_drops_an_unmeasured_or_repeated_throw_and_says_so(tmp_path: Path) -> None:
    import pandas as pd
    from test_sysid import write_throw_set

    from np_throw.sysid.logs import LogError
    from np_throw.sysid.throws import read_throws

    path = write_throw_set(tmp_path, 4, 6, [])
    df = pd.read_csv(path)
    df.loc[1, "crossing_x"] = float("nan")
    df = pd.concat([df, df.iloc[[2]]], ignore_index=True)
    df.to_csv(path, index=False)
    with pytest.raises(LogError, match=r"THROWS.csv:3: crossing_x is not a finite number"):
        read_throws(path)  # strict: the file as it is
    checked: list[dict] = []
    throws = read_throws(path, checked=checked)
    assert len(throws) == 3 and [c["line"] for c in checked] == [2, 3, 4, 5, 6]
    assert [c["action"] for c in checked] == ["kept", "dropped", "kept", "kept", "dropped"]
    assert "not measured" in checked[1]["found"] and "the same throw as line 4" in checked[4]["found"]


def test_a_log_that_stops_at_its_start_is_refused_with_nothing_left() -> None:
    log = real(2)
    clean, rep = inspect_log(defects.stop(log, t=0.0), CFG)
    assert clean is None and rep.action == "refused" and "s left" in rep.why
    assert rep.found[0]["what"] == "stop"


def test_the_defects_tool_without_a_defect_writes_the_control(tmp_path: Path) -> None:
    """No defect named: every log copied through the same writer (the control of a comparison),
    the same samples, nothing reported by the quality check, nothing in defects.json."""
    defects.main(["--measured", str(REAL), "--out", str(tmp_path / "clean")])
    files = sorted((tmp_path / "clean").glob("*.csv"))
    assert [f.name for f in files] == [f.name for f in sorted(REAL.glob("*.csv"))]
    assert json.loads((tmp_path / "clean" / "defects.json").read_text()) == []
    copy, orig = read_log(files[3], strict=False), real(3)
    np.testing.assert_allclose(copy.q_meas, orig.q_meas, atol=1e-6)
    np.testing.assert_allclose(copy.time, orig.time, atol=1e-6)
    _, reports = check_logs([read_log(f, strict=False) for f in files], CFG)
    assert not any(r.affected for r in reports)
