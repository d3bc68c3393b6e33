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
EXIT_INTERRUPTED = 130  # the shell's code for a process ended by SIGINT
MAX_CONFIGS = 1 << 20  # configurations one command evaluates (hours on 2 cores); more is a typo
MAX_ENVS = 1 << 16  # simulations one batched env holds (~100 kB each)
EXPECTED_ERRORS = (ConfigError, CheckpointError, FileNotFoundError, ValueError, OSError)


def fail(err: BaseException | str) -> NoReturn:
    """Print ``error: <err>`` to stderr and exit with status 2."""
    print(f"error: {err}", file=sys.stderr)
    sys.exit(EXIT_BAD_INPUT)


def run_main(main: Callable[[], Any]) -> None:
    """Run a command's ``main()``, turning an expected failure into ``fail`` and Ctrl-C into one
    line ``interrupted`` and exit status 130 (what was written before it stays)."""
    try:
        main()
    except EXPECTED_ERRORS as err:
        fail(err)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        sys.exit(EXIT_INTERRUPTED)


def bounded_int(low: int = 1, high: int | None = None) -> Callable[[str], int]:
    """An argparse type: an integer in ``[low, high]`` (a count of configurations, steps, envs);
    ``high`` keeps a typo such as ``10**18`` from becoming a MemoryError after start-up."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"expected an integer in [{low}, {high if high is not None else 'inf'}], "
                                             f"got {value}")
        return value
    parse.__name__ = "int"
    return parse


def int_list(text: str) -> list[int]:
    """An argparse type: comma-separated integers (``--seeds 0,1,2``), at least one."""
    try:
        values = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError("expected at least one integer")
    return values
