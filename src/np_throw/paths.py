"""Output paths checked before any work starts: a command that would simulate for minutes (or
move a robot) and then fail to write its log, plot or video checks where it will write first.

Each check raises ``ValueError`` (a one-line ``error:`` and exit 2 through ``np_throw.cli``)
naming the option and the path; nothing is created.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable
from pathlib import Path


def _writable_dir(d: Path, what: str, path: Path) -> None:
    """Raise unless ``d`` (a directory that exists, or will be made under its nearest existing
    ancestor) can take new files."""
    probe = d
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise ValueError(f"{what} {path}: {probe} is a file, not a directory")
    try:
        with tempfile.NamedTemporaryFile(dir=probe, prefix=".np_throw_probe_"):
            pass
    except OSError as err:
        raise ValueError(f"{what} {path}: cannot write in {probe} ({err.strerror or err})") from None


def check_output_file(path: str | Path, what: str, suffixes: Iterable[str] | None = None,
                      protect: Iterable[str | Path] = ()) -> Path:
    """``path`` as a file the command may write: not a directory, with one of ``suffixes``
    (e.g. ``(".png", ".pdf")``) if given, in a directory that exists or can be made and takes
    files, writable if it exists, and none of the ``protect`` files (inputs that must never be
    written over, such as a trajectory or its seal). ``what`` names the option in errors."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{what} {path}: is a directory; give a file name")
    if suffixes is not None:
        allowed = tuple(suffixes)
        if path.suffix.lower() not in allowed:
            raise ValueError(f"{what} {path}: expected a file ending in {' or '.join(allowed)}")
    target = path.resolve()
    for p in protect:
        if Path(p).resolve() == target:
            raise ValueError(f"{what} {path}: is the input {p}; it is never written over (give another file)")
    if path.exists() and not os.access(path, os.W_OK):
        raise ValueError(f"{what} {path}: exists and is not writable")
    _writable_dir(path.parent if str(path.parent) else Path("."), what, path)
    return path


def check_output_dir(path: str | Path, what: str) -> Path:
    """``path`` as a directory the command may create or write into (not a file; its nearest
    existing ancestor a directory that takes files)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{what} {path}: is a file, not a directory")
    _writable_dir(path, what, path)
    return path
