"""What every command line does with an expected failure (a bad config, file, checkpoint, disk
or permission): one line ``error: ...`` naming the file, field or line, and exit status 2; and
the argument types the commands share."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import Any, NoReturn

from np_throw.checkpoint import CheckpointError
from np_throw.config import ConfigError

EXIT_BAD_INPUT = 2
EXPECTED_ERRORS = (ConfigError, CheckpointError, FileNotFoundError, ValueError, OSError)


def fail(err: BaseException | str) -> NoReturn:
    """Print ``error: <err>`` to stderr and exit with status 2."""
    print(f"error: {err}", file=sys.stderr)
    sys.exit(EXIT_BAD_INPUT)


def run_main(main: Callable[[], Any]) -> None:
    """Run a command's ``main()``, turning an expected failure into ``fail``."""
    try:
        main()
    except EXPECTED_ERRORS as err:
        fail(err)


def int_list(text: str) -> list[int]:
    """An argparse type: comma-separated integers (``--seeds 0,1,2``), at least one."""
    try:
        values = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError("expected at least one integer")
    return values
