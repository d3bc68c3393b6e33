"""One training process per run directory: ``<run_dir>/train.lock``, held with ``fcntl.flock``.

The kernel releases a flock when its holder dies in any way (SIGKILL, a crash, the machine's
power), so a lock left by a killed run is never stale in the kernel's eyes: the next
``--resume`` simply gets it. The file also records who holds it (pid, host, start time) for the
message of the process that is refused, and is emptied on a clean release, so a non-empty file
found by the next holder tells it that a killed run held the directory before it. PIDs are only
reported, never trusted for liveness (a reused pid cannot keep a run dir locked).
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import time
from pathlib import Path
from typing import Any

LOCK_FILE = "train.lock"
READ_HOLDER_S = 1.0  # how long a refused process waits for the holder to write its pid


class RunDirBusy(ValueError):
    """The run directory is locked by another live training process."""


def _describe(info: dict[str, Any] | None) -> str:
    if not info or "pid" not in info:
        return "another process (its pid not yet written)"
    host = "" if info.get("host") in (None, socket.gethostname()) else f" on {info['host']}"
    since = f", started {info['started']}" if info.get("started") else ""
    return f"pid {info['pid']}{host}{since}"


def _read(fd: int) -> dict[str, Any] | None:
    """The holder record in the lock file ``fd`` (None when empty or unreadable)."""
    try:
        text = os.pread(fd, 4096, 0).decode(errors="replace").strip()
        data = json.loads(text) if text else None
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _alive(info: dict[str, Any] | None) -> bool:
    """Whether ``info`` names a process that exists here (or one on another host: unknown, so yes)."""
    if not info or not isinstance(info.get("pid"), int):
        return False
    if info.get("host") not in (None, socket.gethostname()):
        return True
    try:
        os.kill(info["pid"], 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class RunLock:
    """The lock of one run directory, held from :meth:`acquire` until :meth:`release` (or the
    process's end). ``previous``: the record a killed holder left behind, if any."""

    def __init__(self, run_dir: str | Path):
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / LOCK_FILE
        self.fd: int | None = None
        self.previous: dict[str, Any] | None = None

    def acquire(self) -> RunLock:
        """Take the lock or raise :class:`RunDirBusy` naming the run dir and the holder's pid;
        ``run_dir`` must exist."""
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        deadline = time.monotonic() + READ_HOLDER_S
        try:
            while True:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    info = _read(fd)
                    # a live holder is refused at once; an empty or dead record means the holder has
                    # only just taken the lock (or ``holder`` is probing it): look again for a moment
                    if _alive(info) or time.monotonic() >= deadline:
                        raise RunDirBusy(f"{self.run_dir}: another training process holds it ({_describe(info)}); "
                                         "wait for it to end (or stop it) before training here") from None
                    time.sleep(0.05)
        except BaseException:
            os.close(fd)
            raise
        self.previous = _read(fd)
        record = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.strftime("%Y-%m-%d %H:%M:%S")}
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(record) + "\n").encode(), 0)
        self.fd = fd
        return self

    def release(self) -> None:
        """Empty the lock file (a clean end) and unlock it; the file stays (removing it would let
        a process waiting on the old file and one creating a new file both hold "the" lock)."""
        if self.fd is None:
            return
        try:
            os.ftruncate(self.fd, 0)
        except OSError:
            pass
        os.close(self.fd)  # closing the only descriptor releases the flock
        self.fd = None

    def __enter__(self) -> RunLock:
        return self.acquire() if self.fd is None else self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def takeover_note(self) -> str | None:
        """A line saying whose stale lock was taken over, or None (the last holder ended cleanly)."""
        if not self.previous or self.previous.get("pid") == os.getpid():
            return None
        return f"{self.run_dir}: took over the lock of {_describe(self.previous)}, which ended without releasing it"


def holder(run_dir: str | Path) -> str | None:
    """Who holds ``run_dir``'s lock now (``pid N ...``), or None when nobody does (no lock file,
    or one that no live process holds). Takes and drops the lock to find out."""
    path = Path(run_dir) / LOCK_FILE
    if not path.is_file():
        return None
    try:
        fd = os.open(path, os.O_RDWR | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return _describe(_read(fd))
    finally:
        os.close(fd)
    return None
