"""Wall time of ``sysid diagnose`` on a set of logs, each run bracketed by a calibration of the
machine's speed (a fixed 27-arm rollout of the sysid arm, us per physics step), with the cores
the run used second by second: the benchmark of docs/sysid.md, "Speed". The machine's speed
drifts, so compare runs only with others measured beside them (``--src`` runs other source trees
in turn, e.g. a ``git worktree`` of an older commit's ``src``).

    python -m np_throw.tools.bench_sysid --measured ../shared/data/ur5e_real/ [--runs 2]
        [--src LABEL=DIR ...] [-- diagnose overrides, e.g. env.sim.timestep=0.001]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from np_throw.cli import fail, run_main
from np_throw.envs.config import EnvConfig
from np_throw.sysid.arm import ArmSim

CAL_SIMS, CAL_STEPS = 27, 3200  # the calibration rollout: 27 arms, 3.2 s at 1 kHz


def calibrate(repeats: int = 3) -> float:
    """us per physics step of a fixed 27-arm rollout (best of ``repeats``)."""
    sim = ArmSim(EnvConfig())
    t = np.arange(CAL_STEPS) * sim.dt
    q_ref = np.broadcast_to((0.3 * np.sin(2 * t))[None, :, None] + np.array([-1.0, 1.5, -0.5]),
                            (CAL_SIMS, CAL_STEPS, 3)).copy()
    qd_ref = np.broadcast_to((0.6 * np.cos(2 * t))[None, :, None], q_ref.shape).copy()
    sim.simulate(q_ref, qd_ref, q_ref[:, 0], qd_ref[:, 0])  # the batch's first use
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        sim.simulate(q_ref, qd_ref, q_ref[:, 0], qd_ref[:, 0])
        best = min(best, time.perf_counter() - t0)
    return best * 1e6 / (CAL_SIMS * CAL_STEPS)


def _cpu_seconds(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run_once(measured: str, overrides: list[str], src: str | None) -> tuple[float, float, list[float], dict]:
    """One ``diagnose`` in a fresh process: wall s, CPU s, cores used per second (Linux only) and
    its report.json (less ``seconds``; ``main`` prints its ``phases`` and compares the rest)."""
    env = dict(os.environ)
    if src:
        env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-m", "np_throw.sysid", "diagnose", "--measured", measured, "--out", out,
               "--quiet", *overrides]
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        cores: list[float] = []

        def sample() -> None:
            last_t, last_c = time.perf_counter(), 0.0
            while proc.poll() is None:
                time.sleep(1.0)
                c, t = _cpu_seconds(proc.pid), time.perf_counter()
                if c is not None:
                    cores.append((c - last_c) / (t - last_t))
                    last_t, last_c = t, c

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        _, err = proc.communicate()
        wall = time.perf_counter() - t0
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        sampler.join()
        if proc.returncode != 0:
            last = err.strip().splitlines()[-1] if err.strip() else "no output"
            fail(f"diagnose failed (exit {proc.returncode}: {' '.join(cmd)}): {last}")
        rep = json.loads(Path(out, "report.json").read_text().replace(out, "OUT"))  # its files' paths too
    rep.pop("seconds", None)
    return wall, (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime), cores, rep


def first_difference(a: object, b: object, where: str = "") -> str | None:
    """The path of the first value in which two reports differ (None: identical)."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                return f"{where}/{k} (only in one)"
            d = first_difference(a[k], b[k], f"{where}/{k}")
            if d:
                return d
        return None
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return f"{where} (lengths {len(a)} and {len(b)})"
        diffs = (first_difference(x, y, f"{where}[{i}]") for i, (x, y) in enumerate(zip(a, b, strict=True)))
        return next((d for d in diffs if d), None)
    return None if a == b else f"{where} ({a!r} against {b!r})"


def main(argv: list[str] | None = None) -> None:
    """Run the benchmark and print a line per run and the mean wall time per source tree."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--measured", required=True, help="the logs: a directory or a file, as diagnose takes them")
    p.add_argument("--runs", type=int, default=2, help="runs per source tree, interleaved")
    p.add_argument("--src", action="append", default=[], metavar="LABEL=DIR",
                   help="another source tree to time in turn (its src directory)")
    p.add_argument("--cores", action="store_true", help="also print the cores used second by second")
    p.add_argument("overrides", nargs="*", help="diagnose overrides (after --)")
    args = p.parse_args(argv)
    if args.runs < 1:
        p.error("--runs must be >= 1")
    trees = [("installed", None)]
    for item in args.src:
        label, sep, path = item.partition("=")
        if not sep or not Path(path, "np_throw").is_dir():
            p.error(f"--src {item!r}: give LABEL=DIR with DIR a source tree holding np_throw/")
        trees.append((label, path))
    if not Path(args.measured).exists() and not any(ch in args.measured for ch in "*?["):
        p.error(f"--measured {args.measured}: no such file or directory")
    walls: dict[str, list[float]] = {label: [] for label, _ in trees}
    reports: list[tuple[str, dict]] = []
    for k in range(args.runs):
        for label, src in trees:
            before = calibrate()
            wall, cpu, cores, rep = run_once(args.measured, args.overrides, src)
            after = calibrate()
            walls[label].append(wall)
            phases = rep.pop("phases", {})
            reports.append((f"run {k + 1} {label}", rep))
            print(f"run {k + 1} {label:<12} wall {wall:6.1f} s  cpu {cpu:6.1f} s ({cpu / wall:.2f} cores)  "
                  f"calibration {before:.3f} / {after:.3f} us per physics step", flush=True)
            if phases:
                print("  phases (s from the start): " + "; ".join(f"{n} {'-'.join(f'{t:.0f}' for t in span)}"
                                                               for n, span in phases.items()), flush=True)
            if args.cores:
                print("  cores used per second: " + " ".join(f"{c:.1f}" for c in cores), flush=True)
    for label, w in walls.items():
        print(f"{label:<12} mean {np.mean(w):6.1f} s  ({', '.join(f'{x:.1f}' for x in w)})")
    diffs = [(name, d) for name, rep in reports[1:] if (d := first_difference(reports[0][1], rep))]
    if len(reports) > 1:
        print("reports: identical in every run" if not diffs else "reports differ from " + reports[0][0] + ": "
              + "; ".join(f"{name} at {d}" for name, d in diffs))


if __name__ == "__main__":
    run_main(main)
